//! A binary glTF 2.0 writer for meshes in the canonical (+Z up) frame.
//!
//! Mesh data is written as is and a root node turns the whole scene from +Z up to glTF's +Y up
//! (−90° about x), so Blender and three.js show it upright and readers that apply node
//! transforms get the glTF frame the spec asks for.
//!
//! [`GlbScene`] builds a node tree with metadata (`extras`), cameras and PBR materials; each mesh is
//! either embedded once per file or, as an [`ExternalGlb`], referenced in another GLB file by URI
//! (its binary chunk becomes a buffer of this file), so a dataset need not store every asset once
//! per scene.

use std::collections::HashMap;

use glam::{Mat4, Quat, Vec3};
use imaginarium_shared::mesh::{Material, Mesh, Texture};
use serde_json::{Value, json};

use crate::{IndexerError, Result};

/// One placed mesh: `transform` is canonical world-from-asset.
pub struct GlbNode<'a> {
    pub name: String,
    pub mesh: &'a Mesh,
    pub transform: Mat4,
}

/// Where a node's mesh comes from.
#[derive(Clone, Copy)]
pub enum MeshSource<'a> {
    /// Written into this file (once, however many nodes use it).
    Embedded(&'a Mesh),
    /// The single mesh of another GLB file, referenced by URI.
    External(&'a ExternalGlb),
}

/// A perspective camera as glTF has it (looking down its −Z, +Y up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerspectiveCamera {
    /// Vertical field of view, radians.
    pub yfov: f32,
    pub aspect_ratio: f32,
    pub znear: f32,
    pub zfar: f32,
}

/// One node of a [`GlbScene`]: a local transform, optionally a mesh or a camera, metadata.
pub struct SceneNode<'a> {
    pub name: String,
    pub translation: Vec3,
    pub rotation: Quat,
    pub scale: Vec3,
    pub mesh: Option<MeshSource<'a>>,
    pub camera: Option<PerspectiveCamera>,
    /// Written as the node's `extras` (three.js: `userData`; Blender: custom properties).
    pub extras: Option<Value>,
    children: Vec<usize>,
}

impl<'a> SceneNode<'a> {
    /// An empty node at the parent's origin.
    pub fn new(name: impl Into<String>) -> Self {
        SceneNode {
            name: name.into(),
            translation: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
            mesh: None,
            camera: None,
            extras: None,
            children: Vec::new(),
        }
    }

    pub fn with_mesh(mut self, mesh: MeshSource<'a>) -> Self {
        self.mesh = Some(mesh);
        self
    }

    pub fn with_extras(mut self, extras: Value) -> Self {
        self.extras = Some(extras);
        self
    }

    /// Sets the local transform from a matrix without shear.
    pub fn with_transform(mut self, m: Mat4) -> Self {
        (self.scale, self.rotation, self.translation) = m.to_scale_rotation_translation();
        self
    }
}

/// A node handle in a [`GlbScene`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeId(usize);

/// A glTF scene under construction: a tree of nodes under the +Z-up-to-+Y-up root.
#[derive(Default)]
pub struct GlbScene<'a> {
    nodes: Vec<SceneNode<'a>>,
    roots: Vec<usize>,
    extras: Option<Value>,
}

impl<'a> GlbScene<'a> {
    pub fn new() -> Self {
        GlbScene::default()
    }

    /// Adds a node under `parent` (under the root where `None`).
    pub fn add(&mut self, parent: Option<NodeId>, node: SceneNode<'a>) -> NodeId {
        let id = self.nodes.len();
        self.nodes.push(node);
        match parent {
            Some(NodeId(p)) => self.nodes[p].children.push(id),
            None => self.roots.push(id),
        }
        NodeId(id)
    }

    /// The scene's own `extras` (job, seed, versions).
    pub fn set_extras(&mut self, extras: Value) {
        self.extras = Some(extras);
    }

    /// The scene as a GLB file.
    pub fn to_glb(&self) -> Result<Vec<u8>> {
        let mut w = Writer::default();
        let mut gltf_nodes = Vec::with_capacity(self.nodes.len() + 1);
        gltf_nodes.push(json!({
            "name": "z_up_to_y_up",
            "rotation": Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2).to_array(),
            "children": self.roots.iter().map(|r| r + 1).collect::<Vec<_>>(),
        }));
        for node in &self.nodes {
            let mut n = json!({ "name": node.name });
            if node.translation != Vec3::ZERO {
                n["translation"] = json!(node.translation.to_array());
            }
            if node.rotation != Quat::IDENTITY {
                n["rotation"] = json!(node.rotation.normalize().to_array());
            }
            if node.scale != Vec3::ONE {
                n["scale"] = json!(node.scale.to_array());
            }
            if let Some(mesh) = node.mesh {
                n["mesh"] = json!(w.mesh(mesh, &node.name)?);
            }
            if let Some(c) = node.camera {
                w.cameras.push(json!({
                    "type": "perspective",
                    "perspective": { "yfov": c.yfov, "aspectRatio": c.aspect_ratio, "znear": c.znear, "zfar": c.zfar },
                }));
                n["camera"] = json!(w.cameras.len() - 1);
            }
            if !node.children.is_empty() {
                n["children"] = json!(node.children.iter().map(|c| c + 1).collect::<Vec<_>>());
            }
            if let Some(extras) = &node.extras {
                n["extras"] = extras.clone();
            }
            gltf_nodes.push(n);
        }
        let mut scene = json!({ "nodes": [0] });
        if let Some(extras) = &self.extras {
            scene["extras"] = extras.clone();
        }
        w.finish(gltf_nodes, scene)
    }
}

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;

/// The document's arrays as they fill; buffer 0 is this file's binary chunk.
#[derive(Default)]
struct Writer {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
    meshes: Vec<Value>,
    materials: Vec<Value>,
    textures: Vec<Value>,
    images: Vec<Value>,
    samplers: Vec<Value>,
    cameras: Vec<Value>,
    /// Buffers after the first: the binary chunks of external GLBs.
    external_buffers: Vec<Value>,
    embedded: HashMap<*const Mesh, usize>,
    external: HashMap<String, usize>,
}

impl Writer {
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

    /// A texture reference (`{"index": i}`) for an embedded PNG.
    fn texture(&mut self, t: &Texture) -> Result<Value> {
        if self.samplers.is_empty() {
            self.samplers
                .push(json!({ "magFilter": 9729, "minFilter": 9729, "wrapS": 10497, "wrapT": 10497 }));
        }
        let png = super::texture_png(t)?;
        let view = self.view(&png, None);
        self.images.push(json!({ "bufferView": view, "mimeType": "image/png" }));
        self.textures
            .push(json!({ "source": self.images.len() - 1, "sampler": 0 }));
        Ok(json!({ "index": self.textures.len() - 1 }))
    }

    fn material(&mut self, m: &Material) -> Result<usize> {
        let mut pbr =
            json!({ "baseColorFactor": m.base_color, "metallicFactor": m.metallic, "roughnessFactor": m.roughness });
        if let Some(t) = &m.texture {
            pbr["baseColorTexture"] = self.texture(t)?;
        }
        if let Some(t) = &m.metallic_roughness_texture {
            pbr["metallicRoughnessTexture"] = self.texture(t)?;
        }
        let mut material = json!({ "name": m.name, "pbrMetallicRoughness": pbr });
        if let Some(t) = &m.normal_texture {
            material["normalTexture"] = self.texture(t)?;
        }
        if m.base_color[3] < 1.0 {
            material["alphaMode"] = json!("BLEND");
        }
        self.materials.push(material);
        Ok(self.materials.len() - 1)
    }

    fn mesh(&mut self, source: MeshSource<'_>, name: &str) -> Result<usize> {
        match source {
            MeshSource::Embedded(mesh) => {
                let key = mesh as *const Mesh;
                if let Some(&m) = self.embedded.get(&key) {
                    return Ok(m);
                }
                let mut materials = Vec::with_capacity(mesh.materials.len());
                for m in &mesh.materials {
                    materials.push(self.material(m)?);
                }
                let mut prims = vec![];
                for p in &mesh.primitives {
                    let mut attributes = json!({ "POSITION": self.floats(&p.positions, "VEC3", true) });
                    if !p.normals.is_empty() {
                        attributes["NORMAL"] = json!(self.floats(&p.normals, "VEC3", false));
                    }
                    if !p.uvs.is_empty() {
                        attributes["TEXCOORD_0"] = json!(self.floats(&p.uvs, "VEC2", false));
                    }
                    let indices = self.indices(&p.indices);
                    let material = materials.get(p.material).copied().ok_or_else(|| {
                        IndexerError::Other(format!("mesh {name}: primitive names material {}", p.material))
                    })?;
                    prims
                        .push(json!({ "attributes": attributes, "indices": indices, "material": material, "mode": 4 }));
                }
                self.meshes.push(json!({ "name": name, "primitives": prims }));
                self.embedded.insert(key, self.meshes.len() - 1);
                Ok(self.meshes.len() - 1)
            }
            MeshSource::External(glb) => {
                if let Some(&m) = self.external.get(&glb.uri) {
                    return Ok(m);
                }
                let m = self.import(glb)?;
                self.external.insert(glb.uri.clone(), m);
                Ok(m)
            }
        }
    }

    /// Copies an external GLB's mesh with its accessors, views, materials, textures and images,
    /// renumbered into this document; its views point into a buffer that is the GLB file itself.
    fn import(&mut self, glb: &ExternalGlb) -> Result<usize> {
        let doc = &glb.json;
        let bad = |why: &str| IndexerError::Other(format!("external mesh {}: {why}", glb.uri));
        let list = |key: &str| doc.get(key).and_then(Value::as_array).cloned().unwrap_or_default();
        let buffer = 1 + self.external_buffers.len();
        self.external_buffers
            .push(json!({ "uri": glb.uri, "byteLength": glb.byte_length }));
        let view_base = self.views.len();
        for mut v in list("bufferViews") {
            if v.get("buffer").and_then(Value::as_u64) != Some(0) {
                return Err(bad("a buffer view is not in the binary chunk"));
            }
            let offset = v.get("byteOffset").and_then(Value::as_u64).unwrap_or(0);
            v["buffer"] = json!(buffer);
            v["byteOffset"] = json!(offset + glb.bin_offset as u64);
            self.views.push(v);
        }
        let shift = |v: &mut Value, key: &str, base: usize| -> Result<()> {
            if let Some(i) = v.get(key) {
                let i = i.as_u64().ok_or_else(|| bad(&format!("'{key}' is not an index")))?;
                v[key] = json!(i as usize + base);
            }
            Ok(())
        };
        let accessor_base = self.accessors.len();
        for mut a in list("accessors") {
            shift(&mut a, "bufferView", view_base)?;
            self.accessors.push(a);
        }
        let image_base = self.images.len();
        for mut i in list("images") {
            if i.get("uri").is_some() {
                return Err(bad("an image is a separate file"));
            }
            shift(&mut i, "bufferView", view_base)?;
            self.images.push(i);
        }
        let sampler_base = self.samplers.len();
        self.samplers.extend(list("samplers"));
        let texture_base = self.textures.len();
        for mut t in list("textures") {
            shift(&mut t, "source", image_base)?;
            shift(&mut t, "sampler", sampler_base)?;
            self.textures.push(t);
        }
        let material_base = self.materials.len();
        for mut m in list("materials") {
            for slot in ["normalTexture", "occlusionTexture", "emissiveTexture"] {
                if let Some(t) = m.get_mut(slot) {
                    shift(t, "index", texture_base)?;
                }
            }
            if let Some(pbr) = m.get_mut("pbrMetallicRoughness") {
                for slot in ["baseColorTexture", "metallicRoughnessTexture"] {
                    if let Some(t) = pbr.get_mut(slot) {
                        shift(t, "index", texture_base)?;
                    }
                }
            }
            self.materials.push(m);
        }
        let meshes = list("meshes");
        let [mut mesh] =
            <[Value; 1]>::try_from(meshes).map_err(|m| bad(&format!("has {} meshes, not one", m.len())))?;
        for p in mesh
            .get_mut("primitives")
            .and_then(Value::as_array_mut)
            .ok_or_else(|| bad("mesh has no primitives"))?
        {
            shift(p, "indices", accessor_base)?;
            shift(p, "material", material_base)?;
            let attributes = p
                .get_mut("attributes")
                .and_then(Value::as_object_mut)
                .ok_or_else(|| bad("primitive has no attributes"))?;
            for a in attributes.values_mut() {
                let i = a.as_u64().ok_or_else(|| bad("an attribute is not an index"))?;
                *a = json!(i as usize + accessor_base);
            }
        }
        self.meshes.push(mesh);
        Ok(self.meshes.len() - 1)
    }

    fn finish(self, nodes: Vec<Value>, scene: Value) -> Result<Vec<u8>> {
        let mut buffers = vec![json!({ "byteLength": self.bin.len() })];
        buffers.extend(self.external_buffers);
        let mut doc = json!({
            "asset": { "version": "2.0", "generator": concat!("imaginarium ", env!("CARGO_PKG_VERSION")) },
            "scene": 0,
            "scenes": [scene],
            "nodes": nodes,
        });
        let arrays = [
            ("meshes", self.meshes),
            ("materials", self.materials),
            ("accessors", self.accessors),
            ("bufferViews", self.views),
            ("buffers", buffers),
            ("textures", self.textures),
            ("images", self.images),
            ("samplers", self.samplers),
            ("cameras", self.cameras),
        ];
        for (key, values) in arrays {
            if !values.is_empty() {
                doc[key] = Value::Array(values);
            }
        }
        assemble_glb(&doc, &self.bin)
    }
}

/// A GLB file from its JSON document and binary chunk (both padded to 4 bytes here).
pub fn assemble_glb(doc: &Value, bin: &[u8]) -> Result<Vec<u8>> {
    let mut json_bytes = serde_json::to_vec(doc).map_err(|e| IndexerError::Other(format!("glb json: {e}")))?;
    pad_to_4(&mut json_bytes, b' ');
    let padded_bin = bin.len().next_multiple_of(4);
    let total = 12 + 8 + json_bytes.len() + 8 + padded_bin;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(padded_bin as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out.resize(total, 0);
    Ok(out)
}

/// The GLB with every buffer that lives in another GLB file (external meshes) copied into its own
/// binary chunk, so that it opens on its own; `read` gives a buffer URI's bytes. Only the other
/// file's binary chunk is copied (its views address the file from its first byte, so their offsets
/// move by the difference); a buffer that is not a GLB file is refused, so nothing but mesh data is
/// pulled in. Unchanged when no buffer lives elsewhere.
pub fn embed_external_buffers(
    glb: &[u8],
    mut read: impl FnMut(&str) -> std::result::Result<Vec<u8>, String>,
) -> std::result::Result<Vec<u8>, String> {
    let (mut doc, bin) = read_glb(glb)?;
    let buffers = doc["buffers"].as_array().cloned().unwrap_or_default();
    if !buffers.iter().any(|b| b.get("uri").is_some()) {
        return Ok(glb.to_vec());
    }
    let mut out = bin.and_then(|r| glb.get(r)).unwrap_or_default().to_vec();
    // A view of buffer k moves from offset o to o + shift[k].
    let mut shift = vec![0i64; buffers.len()];
    for (k, buffer) in buffers.iter().enumerate() {
        let Some(uri) = buffer["uri"].as_str() else {
            if k > 0 {
                return Err(format!(
                    "buffer {k} has no uri (only the first buffer can be the binary chunk)"
                ));
            }
            continue;
        };
        let bytes = read(uri)?;
        let (_, other_bin) = read_glb(&bytes).map_err(|why| format!("buffer {k} ({uri}): {why}"))?;
        let range = other_bin.ok_or_else(|| format!("buffer {k} ({uri}) has no binary chunk"))?;
        pad_to_4(&mut out, 0);
        shift[k] = out.len() as i64 - range.start as i64;
        out.extend_from_slice(&bytes[range]);
    }
    for (v, view) in doc["bufferViews"].as_array_mut().into_iter().flatten().enumerate() {
        let k = view["buffer"].as_u64().unwrap_or(0) as usize;
        let offset = view["byteOffset"].as_i64().unwrap_or(0) + shift.get(k).copied().unwrap_or(0);
        if offset < 0 {
            return Err(format!("bufferView {v} starts before buffer {k}'s binary chunk"));
        }
        view["buffer"] = json!(0);
        view["byteOffset"] = json!(offset);
    }
    doc["buffers"] = json!([{ "byteLength": out.len() }]);
    assemble_glb(&doc, &out).map_err(|e| e.to_string())
}

/// The file a GLB buffer's URI names, relative to the folder `dir` of the GLB: `%XX` escapes
/// decoded, as glTF writes file names. A URI with a scheme, a query or a fragment names no file
/// beside the GLB and is refused.
pub fn buffer_file(dir: &std::path::Path, uri: &str) -> std::result::Result<std::path::PathBuf, String> {
    if uri.contains([':', '?', '#']) {
        return Err(format!("'{uri}' is not a relative file URI reference"));
    }
    Ok(dir.join(crate::ingest::confine::percent_decode(uri)?))
}

/// A GLB file's chunks: its JSON document and where its binary chunk's data lies in the bytes
/// (`None` without one). The error says what is wrong with the file.
pub fn read_glb(bytes: &[u8]) -> std::result::Result<(Value, Option<std::ops::Range<usize>>), String> {
    let word = |at: usize| -> Option<usize> {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    if bytes.get(..4) != Some(b"glTF") || word(4) != Some(2) {
        return Err("not a glTF 2.0 binary".into());
    }
    let json_len = word(12).ok_or("truncated header")?;
    if bytes.get(16..20) != Some(b"JSON") {
        return Err("first chunk is not JSON".into());
    }
    let json_bytes = bytes.get(20..20 + json_len).ok_or("truncated JSON chunk")?;
    let json = serde_json::from_slice(json_bytes).map_err(|e| format!("JSON chunk: {e}"))?;
    let bin_header = 20 + json_len;
    let bin = match (word(bin_header), bytes.get(bin_header + 4..bin_header + 8)) {
        (Some(len), Some(b"BIN\0")) => {
            let start = bin_header + 8;
            let end = start
                .checked_add(len)
                .filter(|&e| e <= bytes.len())
                .ok_or("truncated binary chunk")?;
            Some(start..end)
        }
        _ => None,
    };
    Ok((json, bin))
}

/// Another GLB file whose mesh a scene references instead of copying it.
#[derive(Debug, Clone)]
pub struct ExternalGlb {
    /// The file, relative to the scene file that references it.
    pub uri: String,
    byte_length: usize,
    /// Where its binary chunk's data starts in the file.
    bin_offset: usize,
    json: Value,
}

impl ExternalGlb {
    /// Reads the JSON chunk of a GLB file (the bytes) to be referenced as `uri`.
    pub fn parse(uri: impl Into<String>, bytes: &[u8]) -> Result<ExternalGlb> {
        let uri = uri.into();
        let bad = |why: &str| IndexerError::Other(format!("external mesh {uri}: {why}"));
        let (json, bin) = read_glb(bytes).map_err(|why| bad(&why))?;
        let bin = bin.ok_or_else(|| bad("has no binary chunk"))?;
        Ok(ExternalGlb {
            byte_length: bytes.len(),
            bin_offset: bin.start,
            json,
            uri,
        })
    }
}

/// GLB chunks and buffer views start on 4-byte boundaries.
fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    bytes.resize(bytes.len().next_multiple_of(4), fill);
}

/// Writes the nodes as one flat GLB scene, each mesh embedded once.
pub fn write_glb(nodes: &[GlbNode<'_>]) -> Result<Vec<u8>> {
    let mut scene = GlbScene::new();
    for node in nodes {
        scene.add(
            None,
            SceneNode::new(node.name.clone())
                .with_mesh(MeshSource::Embedded(node.mesh))
                .with_transform(node.transform),
        );
    }
    scene.to_glb()
}

/// One mesh at the origin, as a GLB file.
pub fn mesh_to_glb(mesh: &Mesh, name: &str) -> Result<Vec<u8>> {
    write_glb(&[GlbNode {
        name: name.to_owned(),
        mesh,
        transform: Mat4::IDENTITY,
    }])
}

#[cfg(test)]
mod tests {
    use imaginarium_shared::mesh::Primitive;

    use super::*;

    fn quad(material: Material) -> Mesh {
        Mesh {
            primitives: vec![Primitive {
                positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
                normals: vec![[0.0, 0.0, 1.0]; 4],
                uvs: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
                indices: vec![0, 1, 2, 0, 2, 3],
                material: 0,
            }],
            materials: vec![material],
        }
    }

    fn json_of(glb: &[u8]) -> Value {
        ExternalGlb::parse("x.glb", glb).unwrap().json
    }

    #[test]
    fn materials_keep_their_pbr_factors_and_textures() {
        let t = Texture {
            width: 2,
            height: 2,
            rgba: vec![128; 16],
        };
        let m = Material {
            metallic: 0.25,
            roughness: 0.5,
            texture: Some(t.clone()),
            metallic_roughness_texture: Some(t.clone()),
            normal_texture: Some(t),
            ..Material::colored("steel", [0.5, 0.5, 0.5])
        };
        let doc = json_of(&mesh_to_glb(&quad(m), "q").unwrap());
        let material = &doc["materials"][0];
        assert_eq!(material["pbrMetallicRoughness"]["metallicFactor"], 0.25);
        assert_eq!(material["pbrMetallicRoughness"]["roughnessFactor"], 0.5);
        assert_eq!(material["pbrMetallicRoughness"]["baseColorTexture"]["index"], 0);
        assert_eq!(material["pbrMetallicRoughness"]["metallicRoughnessTexture"]["index"], 1);
        assert_eq!(material["normalTexture"]["index"], 2);
        assert_eq!(doc["images"].as_array().unwrap().len(), 3);
    }

    #[test]
    fn nodes_nest_and_carry_extras_and_cameras() {
        let mesh = quad(Material::colored("red", [1.0, 0.0, 0.0]));
        let mut scene = GlbScene::new();
        let table = scene.add(
            None,
            SceneNode::new("table").with_extras(json!({ "asset_id": "table_01" })),
        );
        scene.add(
            Some(table),
            SceneNode::new("table mesh").with_mesh(MeshSource::Embedded(&mesh)),
        );
        let mut vase = SceneNode::new("vase").with_mesh(MeshSource::Embedded(&mesh));
        vase.translation = Vec3::new(0.0, 0.0, 0.75);
        scene.add(Some(table), vase);
        let mut cam = SceneNode::new("camera");
        cam.camera = Some(PerspectiveCamera {
            yfov: 1.0,
            aspect_ratio: 1.5,
            znear: 0.05,
            zfar: 30.0,
        });
        scene.add(None, cam);
        scene.set_extras(json!({ "seed": 3 }));
        let doc = json_of(&scene.to_glb().unwrap());
        // Root first, then the nodes in the order added, one shared mesh.
        assert_eq!(doc["nodes"][0]["children"], json!([1, 4]));
        assert_eq!(doc["nodes"][1]["children"], json!([2, 3]));
        assert_eq!(doc["nodes"][1]["extras"]["asset_id"], "table_01");
        assert_eq!(doc["nodes"][3]["translation"], json!([0.0, 0.0, 0.75]));
        assert_eq!(doc["nodes"][2]["mesh"], doc["nodes"][3]["mesh"]);
        assert_eq!(doc["meshes"].as_array().unwrap().len(), 1);
        assert_eq!(doc["nodes"][4]["camera"], 0);
        assert_eq!(doc["cameras"][0]["perspective"]["aspectRatio"], 1.5);
        assert_eq!(doc["scenes"][0]["extras"]["seed"], 3);
    }

    #[test]
    fn external_meshes_point_into_the_other_files_binary_chunk() {
        let t = Texture {
            width: 1,
            height: 1,
            rgba: vec![255; 4],
        };
        let asset = mesh_to_glb(
            &quad(Material {
                texture: Some(t),
                ..Material::colored("wood", [1.0, 1.0, 1.0])
            }),
            "chair",
        )
        .unwrap();
        let external = ExternalGlb::parse("../assets/chair.glb", &asset).unwrap();
        let plain = quad(Material::colored("floor", [0.5, 0.5, 0.5]));
        let mut scene = GlbScene::new();
        scene.add(None, SceneNode::new("floor").with_mesh(MeshSource::Embedded(&plain)));
        for name in ["chair a", "chair b"] {
            scene.add(None, SceneNode::new(name).with_mesh(MeshSource::External(&external)));
        }
        let doc = json_of(&scene.to_glb().unwrap());
        assert_eq!(doc["buffers"][1]["uri"], "../assets/chair.glb");
        assert_eq!(doc["buffers"][1]["byteLength"], asset.len());
        assert_eq!(doc["meshes"].as_array().unwrap().len(), 2, "the chair is imported once");
        assert_eq!(doc["nodes"][2]["mesh"], 1);
        assert_eq!(doc["nodes"][3]["mesh"], 1);
        // The imported position accessor reads the asset's own positions at the offset given.
        let position = doc["meshes"][1]["primitives"][0]["attributes"]["POSITION"]
            .as_u64()
            .unwrap() as usize;
        let view = &doc["bufferViews"][doc["accessors"][position]["bufferView"].as_u64().unwrap() as usize];
        assert_eq!(view["buffer"], 1);
        let at = view["byteOffset"].as_u64().unwrap() as usize;
        let x1 = f32::from_le_bytes(asset[at + 12..at + 16].try_into().unwrap());
        assert_eq!(x1, 1.0, "second vertex's x");
        // Its material's texture is the imported image, renumbered after nothing of this file's.
        let material = doc["meshes"][1]["primitives"][0]["material"].as_u64().unwrap() as usize;
        assert_eq!(material, 1);
        let texture = doc["materials"][1]["pbrMetallicRoughness"]["baseColorTexture"]["index"]
            .as_u64()
            .unwrap() as usize;
        let image = doc["textures"][texture]["source"].as_u64().unwrap() as usize;
        assert_eq!(
            doc["bufferViews"][doc["images"][image]["bufferView"].as_u64().unwrap() as usize]["buffer"],
            1
        );
    }

    #[test]
    fn external_buffers_embed_into_a_file_that_stands_alone() {
        let asset = mesh_to_glb(&quad(Material::colored("wood", [1.0, 1.0, 1.0])), "chair").unwrap();
        let external = ExternalGlb::parse("../assets/chair.glb", &asset).unwrap();
        let plain = quad(Material::colored("floor", [0.5, 0.5, 0.5]));
        let mut scene = GlbScene::new();
        scene.add(None, SceneNode::new("floor").with_mesh(MeshSource::Embedded(&plain)));
        scene.add(None, SceneNode::new("chair").with_mesh(MeshSource::External(&external)));
        let referencing = scene.to_glb().unwrap();
        let mut asked = Vec::new();
        let standalone = embed_external_buffers(&referencing, |uri| {
            asked.push(uri.to_owned());
            Ok(asset.clone())
        })
        .unwrap();
        assert_eq!(asked, ["../assets/chair.glb"]);
        let (doc, bin) = read_glb(&standalone).unwrap();
        let bin = &standalone[bin.unwrap()];
        assert_eq!(
            doc["buffers"],
            json!([{ "byteLength": doc["buffers"][0]["byteLength"] }])
        );
        assert!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize <= bin.len());
        // The chair's second vertex reads the same from the embedded copy.
        let position = doc["meshes"][1]["primitives"][0]["attributes"]["POSITION"]
            .as_u64()
            .unwrap() as usize;
        let view = &doc["bufferViews"][doc["accessors"][position]["bufferView"].as_u64().unwrap() as usize];
        assert_eq!(view["buffer"], 0);
        let at = view["byteOffset"].as_u64().unwrap() as usize;
        assert_eq!(f32::from_le_bytes(bin[at + 12..at + 16].try_into().unwrap()), 1.0);
        // Nothing that is not a GLB is pulled in; a file with nothing to embed is left alone.
        let err = embed_external_buffers(&referencing, |_| Ok(b"root:x:0:0".to_vec())).unwrap_err();
        assert!(err.contains("not a glTF 2.0 binary"), "{err}");
        assert_eq!(embed_external_buffers(&asset, |_| unreachable!()).unwrap(), asset);
    }

    #[test]
    fn external_files_that_are_not_glb_are_refused_by_name() {
        for bytes in [&b"glTF"[..], b"PK\x03\x04 not a glb at all", b""] {
            let e = ExternalGlb::parse("assets/x.glb", bytes).unwrap_err().to_string();
            assert!(e.contains("assets/x.glb"), "{e}");
        }
    }
}
