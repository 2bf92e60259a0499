//! Model loaders: glTF/GLB through the `gltf` crate and OBJ+MTL through `tobj`, both producing a
//! [`Mesh`] in the file's own frame and units, plus the files it was read from (for hashing).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Mat4, Vec3};
use imaginarium_shared::mesh::{Material, Mesh, Primitive, Texture};

use crate::{IndexerError, Result};

/// Largest texture side kept; bigger textures are downsampled on load (templates are 224–512 px).
pub const MAX_TEXTURE_SIDE: u32 = 1024;

/// A loaded model and every file that went into it.
pub struct LoadedModel {
    pub mesh: Mesh,
    pub files: Vec<PathBuf>,
}

/// One model format.
pub trait ModelLoader {
    fn name(&self) -> &'static str;
    /// File extensions (lower case, no dot) this loader reads.
    fn extensions(&self) -> &'static [&'static str];
    fn load(&self, path: &Path) -> Result<LoadedModel>;
}

pub struct GltfLoader;
pub struct ObjLoader;

/// The loaders known to ingestion, tried by file extension.
pub fn loaders() -> [&'static dyn ModelLoader; 2] {
    [&GltfLoader, &ObjLoader]
}

/// Loads a model with the loader its extension names.
pub fn load_model(path: &Path) -> Result<LoadedModel> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let loader = loaders()
        .into_iter()
        .find(|l| l.extensions().contains(&ext.as_str()))
        .ok_or_else(|| {
            IndexerError::model(
                path,
                format!("unsupported model format '.{ext}' (glb, gltf and obj are read)"),
            )
        })?;
    if !path.is_file() {
        return Err(IndexerError::model(path, "file does not exist"));
    }
    loader.load(path)
}

fn limit_texture(width: u32, height: u32, rgba: Vec<u8>) -> Option<Texture> {
    let img = image::RgbaImage::from_raw(width, height, rgba)?;
    let img = if width.max(height) > MAX_TEXTURE_SIDE {
        let s = MAX_TEXTURE_SIDE as f32 / width.max(height) as f32;
        image::imageops::resize(
            &img,
            ((width as f32 * s) as u32).max(1),
            ((height as f32 * s) as u32).max(1),
            image::imageops::FilterType::Triangle,
        )
    } else {
        img
    };
    Some(Texture {
        width: img.width(),
        height: img.height(),
        rgba: img.into_raw(),
    })
}

fn gltf_texture(data: &gltf::image::Data) -> Option<Texture> {
    use gltf::image::Format;
    let px = data.pixels.as_slice();
    let rgba: Vec<u8> = match data.format {
        Format::R8G8B8A8 => px.to_vec(),
        Format::R8G8B8 => px.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect(),
        Format::R8G8 => px.chunks_exact(2).flat_map(|c| [c[0], c[0], c[0], c[1]]).collect(),
        Format::R8 => px.iter().flat_map(|&c| [c, c, c, 255]).collect(),
        Format::R16G16B16A16 => px.chunks_exact(8).flat_map(|c| [c[1], c[3], c[5], c[7]]).collect(),
        Format::R16G16B16 => px.chunks_exact(6).flat_map(|c| [c[1], c[3], c[5], 255]).collect(),
        _ => return None,
    };
    limit_texture(data.width, data.height, rgba)
}

impl ModelLoader for GltfLoader {
    fn name(&self) -> &'static str {
        "gltf"
    }

    fn extensions(&self) -> &'static [&'static str] {
        &["glb", "gltf"]
    }

    fn load(&self, path: &Path) -> Result<LoadedModel> {
        let (doc, buffers, images) = gltf::import(path).map_err(|e| IndexerError::model(path, e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut files = vec![path.to_path_buf()];
        for b in doc.buffers() {
            if let gltf::buffer::Source::Uri(uri) = b.source()
                && !uri.starts_with("data:")
            {
                files.push(dir.join(uri));
            }
        }
        for i in doc.images() {
            if let gltf::image::Source::Uri { uri, .. } = i.source()
                && !uri.starts_with("data:")
            {
                files.push(dir.join(uri));
            }
        }
        let mut mesh = Mesh::default();
        let mut material_of: HashMap<Option<usize>, usize> = HashMap::new();
        let scene = doc.default_scene().or_else(|| doc.scenes().next());
        let Some(scene) = scene else {
            return Err(IndexerError::model(path, "file has no scene"));
        };
        let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
        while let Some((node, parent)) = stack.pop() {
            let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
            stack.extend(node.children().map(|c| (c, world)));
            let Some(gmesh) = node.mesh() else { continue };
            let normal_m = Mat3::from_mat4(world).inverse().transpose();
            for prim in gmesh.primitives() {
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    continue;
                }
                let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.0.as_slice()));
                let Some(positions) = reader.read_positions() else {
                    continue;
                };
                let positions: Vec<[f32; 3]> = positions
                    .map(|p| world.transform_point3(Vec3::from(p)).to_array())
                    .collect();
                let normals: Vec<[f32; 3]> = reader
                    .read_normals()
                    .map(|n| {
                        n.map(|n| (normal_m * Vec3::from(n)).normalize_or_zero().to_array())
                            .collect()
                    })
                    .unwrap_or_default();
                let indices: Vec<u32> = match reader.read_indices() {
                    Some(i) => i.into_u32().collect(),
                    None => (0..positions.len() as u32).collect(),
                };
                let gmat = prim.material();
                let key = gmat.index();
                let material = *material_of.entry(key).or_insert_with(|| {
                    let pbr = gmat.pbr_metallic_roughness();
                    let texture = pbr
                        .base_color_texture()
                        .and_then(|info| images.get(info.texture().source().index()))
                        .and_then(gltf_texture);
                    mesh.materials.push(Material {
                        name: gmat.name().unwrap_or("material").to_owned(),
                        base_color: pbr.base_color_factor(),
                        texture,
                    });
                    mesh.materials.len() - 1
                });
                let has_texture = mesh.materials[material].texture.is_some();
                let uvs: Vec<[f32; 2]> = if has_texture {
                    reader
                        .read_tex_coords(0)
                        .map(|t| t.into_f32().collect())
                        .unwrap_or_default()
                } else {
                    Vec::new()
                };
                let mut p = Primitive {
                    positions,
                    normals,
                    uvs,
                    indices,
                    material,
                };
                if p.uvs.len() != p.positions.len() {
                    p.uvs.clear();
                }
                if p.normals.len() != p.positions.len() {
                    p.compute_normals();
                }
                mesh.primitives.push(p);
            }
        }
        Ok(LoadedModel { mesh, files })
    }
}

impl ModelLoader for ObjLoader {
    fn name(&self) -> &'static str {
        "obj"
    }

    fn extensions(&self) -> &'static [&'static str] {
        &["obj"]
    }

    fn load(&self, path: &Path) -> Result<LoadedModel> {
        let options = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let (models, materials) =
            tobj::load_obj(path, &options).map_err(|e| IndexerError::model(path, e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut files = vec![path.to_path_buf()];
        let text = std::fs::read_to_string(path).unwrap_or_default();
        for line in text.lines() {
            if let Some(rest) = line.trim().strip_prefix("mtllib ") {
                files.push(dir.join(rest.trim()));
            }
        }
        let obj_materials = materials.unwrap_or_else(|e| {
            tracing::warn!(path = %path.display(), error = %e, "materials unreadable; using grey");
            Vec::new()
        });
        let mut mesh = Mesh::default();
        for m in &obj_materials {
            let texture = m.diffuse_texture.as_ref().and_then(|name| {
                let tex_path = dir.join(name);
                files.push(tex_path.clone());
                match image::open(&tex_path) {
                    Ok(img) => {
                        let img = img.to_rgba8();
                        limit_texture(img.width(), img.height(), img.into_raw())
                    }
                    Err(e) => {
                        tracing::warn!(texture = %tex_path.display(), error = %e, "texture unreadable; using its colour");
                        None
                    }
                }
            });
            let d = m.diffuse.unwrap_or([0.8, 0.8, 0.8]);
            mesh.materials.push(Material {
                name: m.name.clone(),
                base_color: [d[0], d[1], d[2], m.dissolve.unwrap_or(1.0)],
                texture,
            });
        }
        let default_material = mesh.materials.len();
        mesh.materials.push(Material::colored("default", [0.8, 0.8, 0.8]));
        for model in models {
            let m = model.mesh;
            let positions: Vec<[f32; 3]> = m.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let material = m
                .material_id
                .filter(|&i| i < obj_materials.len())
                .unwrap_or(default_material);
            let mut p = Primitive {
                normals: if m.normals.len() == m.positions.len() {
                    m.normals.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
                } else {
                    Vec::new()
                },
                // OBJ's v runs bottom-up, glTF's (and ours) top-down.
                uvs: if mesh.materials[material].texture.is_some() && m.texcoords.len() / 2 == positions.len() {
                    m.texcoords.chunks_exact(2).map(|c| [c[0], 1.0 - c[1]]).collect()
                } else {
                    Vec::new()
                },
                positions,
                indices: m.indices,
                material,
            };
            if p.normals.is_empty() {
                p.compute_normals();
            }
            mesh.primitives.push(p);
        }
        Ok(LoadedModel { mesh, files })
    }
}
