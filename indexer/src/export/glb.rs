//! A small binary glTF 2.0 writer for meshes in the canonical (+Z up) frame.
//!
//! Mesh data is written as is and a root node turns the whole scene from +Z up to glTF's +Y up
//! (−90° about x), so Blender and three.js show it upright and readers that apply node
//! transforms get the glTF frame the spec asks for.

use std::collections::HashMap;
use std::io::Cursor;

use glam::{Mat4, Quat};
use imaginarium_shared::mesh::{Mesh, Texture};
use serde_json::{Value, json};

use crate::{IndexerError, Result};

/// One placed mesh: `transform` is canonical world-from-asset.
pub struct GlbNode<'a> {
    pub name: String,
    pub mesh: &'a Mesh,
    pub transform: Mat4,
}

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;

#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        pad_to_4(&mut self.bin, 0);
        let mut v = json!({ "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len() });
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn floats<const N: usize>(&mut self, data: &[[f32; N]], kind: &str, bounds: bool) -> usize {
        let bytes: Vec<u8> = data.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": kind });
        if bounds {
            let mut lo = [f32::INFINITY; N];
            let mut hi = [f32::NEG_INFINITY; N];
            for v in data {
                for k in 0..N {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            a["min"] = json!(lo.to_vec());
            a["max"] = json!(hi.to_vec());
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessors
            .push(json!({ "bufferView": view, "componentType": UNSIGNED_INT, "count": data.len(), "type": "SCALAR" }));
        self.accessors.len() - 1
    }
}

/// GLB chunks and buffer views start on 4-byte boundaries.
fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    bytes.resize(bytes.len().next_multiple_of(4), fill);
}

fn encode_png(t: &Texture) -> Result<Vec<u8>> {
    let img = image::RgbaImage::from_raw(t.width, t.height, t.rgba.clone())
        .ok_or_else(|| IndexerError::Other(format!("texture {}×{} has {} bytes", t.width, t.height, t.rgba.len())))?;
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|source| IndexerError::Image {
            path: "texture".into(),
            source,
        })?;
    Ok(out.into_inner())
}

/// Writes the nodes as one GLB scene.
pub fn write_glb(nodes: &[GlbNode<'_>]) -> Result<Vec<u8>> {
    let mut b = Builder::default();
    let (mut meshes, mut materials, mut textures, mut images) = (vec![], vec![], vec![], vec![]);
    let mut mesh_index: HashMap<*const Mesh, usize> = HashMap::new();
    let mut gltf_nodes = vec![];
    for node in nodes {
        let key = node.mesh as *const Mesh;
        let mesh = match mesh_index.get(&key) {
            Some(&m) => m,
            None => {
                let first_material = materials.len();
                for m in &node.mesh.materials {
                    let mut pbr =
                        json!({ "baseColorFactor": m.base_color, "metallicFactor": 0.0, "roughnessFactor": 0.8 });
                    if let Some(t) = &m.texture {
                        let png = encode_png(t)?;
                        let view = b.view(&png, None);
                        images.push(json!({ "bufferView": view, "mimeType": "image/png" }));
                        textures.push(json!({ "source": images.len() - 1, "sampler": 0 }));
                        pbr["baseColorTexture"] = json!({ "index": textures.len() - 1 });
                    }
                    materials.push(json!({ "name": m.name, "pbrMetallicRoughness": pbr }));
                }
                let mut prims = vec![];
                for p in &node.mesh.primitives {
                    let mut attributes = json!({ "POSITION": b.floats(&p.positions, "VEC3", true) });
                    if !p.normals.is_empty() {
                        attributes["NORMAL"] = json!(b.floats(&p.normals, "VEC3", false));
                    }
                    if !p.uvs.is_empty() {
                        attributes["TEXCOORD_0"] = json!(b.floats(&p.uvs, "VEC2", false));
                    }
                    let indices = b.indices(&p.indices);
                    prims.push(json!({ "attributes": attributes, "indices": indices, "material": first_material + p.material, "mode": 4 }));
                }
                meshes.push(json!({ "name": node.name, "primitives": prims }));
                mesh_index.insert(key, meshes.len() - 1);
                meshes.len() - 1
            }
        };
        let (scale, rotation, translation) = node.transform.to_scale_rotation_translation();
        gltf_nodes.push(json!({
            "name": node.name, "mesh": mesh,
            "translation": translation.to_array(), "rotation": rotation.to_array(), "scale": scale.to_array(),
        }));
    }
    let children: Vec<usize> = (1..=gltf_nodes.len()).collect();
    let root = json!({
        "name": "z_up_to_y_up",
        "rotation": Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2).to_array(),
        "children": children,
    });
    let mut all_nodes = vec![root];
    all_nodes.extend(gltf_nodes);
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": concat!("imaginarium ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": all_nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{ "byteLength": b.bin.len() }],
    });
    if !textures.is_empty() {
        doc["textures"] = json!(textures);
        doc["images"] = json!(images);
        doc["samplers"] = json!([{ "magFilter": 9729, "minFilter": 9729, "wrapS": 10497, "wrapT": 10497 }]);
    }
    let mut json_bytes = serde_json::to_vec(&doc).map_err(|e| IndexerError::Other(format!("glb json: {e}")))?;
    pad_to_4(&mut json_bytes, b' ');
    let mut bin = b.bin;
    pad_to_4(&mut bin, 0);
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    Ok(out)
}

/// One mesh at the origin, as a GLB file.
pub fn mesh_to_glb(mesh: &Mesh, name: &str) -> Result<Vec<u8>> {
    write_glb(&[GlbNode {
        name: name.to_owned(),
        mesh,
        transform: Mat4::IDENTITY,
    }])
}
