//! Model loaders: glTF/GLB through the `gltf` crate and OBJ+MTL through `tobj`, both producing a
//! [`Mesh`] in the file's own frame and units, plus the files it was read from (for hashing).

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Mat3, Mat4, Vec3};
use imaginarium_shared::mesh::{DEFAULT_ROUGHNESS, Material, Mesh, Primitive, Texture};

use super::confine::{AssetFolder, Unreadable, percent_decode};
use crate::{IndexerError, Result};

/// Largest texture side kept; bigger textures are downsampled on load (templates are 224–512 px).
pub const MAX_TEXTURE_SIDE: u32 = 1024;

/// A loaded model and every file that went into it.
pub struct LoadedModel {
    pub mesh: Mesh,
    pub files: Vec<PathBuf>,
}

/// What a loader may spend on one model, checked before the memory is allocated: a model file
/// bigger than `max_file_bytes`, a glTF buffer bigger than that, a texture of more than
/// `max_texture_pixels` decoded pixels, or more than `max_triangles` triangles is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadLimits {
    pub max_file_bytes: u64,
    pub max_triangles: usize,
    pub max_texture_pixels: u64,
}

impl Default for LoadLimits {
    fn default() -> Self {
        LoadLimits {
            max_file_bytes: 1 << 30,
            max_triangles: 2_000_000,
            max_texture_pixels: 64 * 1024 * 1024,
        }
    }
}

/// One model format.
pub trait ModelLoader {
    fn name(&self) -> &'static str;
    /// File extensions (lower case, no dot) this loader reads.
    fn extensions(&self) -> &'static [&'static str];
    /// Loads `path`, reading every file it names only from inside `folder`.
    fn load(&self, path: &Path, folder: &AssetFolder, limits: &LoadLimits) -> Result<LoadedModel>;
}

pub struct GltfLoader;
pub struct ObjLoader;

/// The loaders known to ingestion, tried by file extension. A new format is one file
/// implementing [`ModelLoader`] and one entry here.
pub fn loaders() -> [&'static dyn ModelLoader; 3] {
    [&GltfLoader, &ObjLoader, &super::fbx::FbxLoader]
}

/// Every extension some loader reads, lower case, in the loaders' order.
pub fn model_extensions() -> impl Iterator<Item = &'static str> {
    loaders().into_iter().flat_map(|l| l.extensions().iter().copied())
}

/// Loads a model whose files all lie in its own folder, with the default limits.
pub fn load_model(path: &Path) -> Result<LoadedModel> {
    let folder = AssetFolder::of_file(path).map_err(|e| IndexerError::model(path, e))?;
    load_model_in(path, &folder, &LoadLimits::default())
}

/// Loads a model with the loader its extension names, reading only from `folder`. A loader that
/// panics on a malformed file (a bug in a parser we do not own) is reported as that file's error.
pub fn load_model_in(path: &Path, folder: &AssetFolder, limits: &LoadLimits) -> Result<LoadedModel> {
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
                format!(
                    "unsupported model format '.{ext}' ({} are read)",
                    model_extensions().collect::<Vec<_>>().join(", ")
                ),
            )
        })?;
    if !path.is_file() {
        return Err(IndexerError::model(path, "file does not exist"));
    }
    let real = folder.check("model", path).map_err(|e| IndexerError::model(path, e))?;
    // Each loader reads the file through `read_bounded`, which refuses one over the size limit.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| loader.load(&real, folder, limits))).unwrap_or_else(
        |panic| {
            let what = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("unknown");
            Err(IndexerError::model(
                path,
                format!("the {} loader failed on this file: {what}", loader.name()),
            ))
        },
    )
}

/// Reads a whole file that the limits allow.
pub(super) fn read_bounded(path: &Path, limits: &LoadLimits) -> Result<Vec<u8>> {
    let size = std::fs::metadata(path).map_err(|e| IndexerError::io(path, e))?.len();
    if size > limits.max_file_bytes {
        return Err(IndexerError::model(
            path,
            format!("{size} bytes is more than the limit of {} bytes", limits.max_file_bytes),
        ));
    }
    std::fs::read(path).map_err(|e| IndexerError::io(path, e))
}

/// Decodes an encoded image (PNG or JPEG) under the pixel limit, so a small file that claims a
/// huge picture (a decompression bomb) is refused before its pixels are allocated.
pub fn decode_texture(bytes: &[u8], limits: &LoadLimits) -> std::result::Result<Texture, String> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let (w, h) = reader.into_dimensions().map_err(|e| e.to_string())?;
    if u64::from(w) * u64::from(h) > limits.max_texture_pixels {
        return Err(format!(
            "{w}x{h} pixels is more than the limit of {} pixels",
            limits.max_texture_pixels
        ));
    }
    reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let mut image_limits = image::Limits::default();
    image_limits.max_image_width = Some(w);
    image_limits.max_image_height = Some(h);
    image_limits.max_alloc = Some(limits.max_texture_pixels.saturating_mul(8));
    reader.limits(image_limits);
    let img = reader.decode().map_err(|e| e.to_string())?.to_rgba8();
    limit_texture(img.width(), img.height(), img.into_raw()).ok_or_else(|| "texture has no pixels".into())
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

/// The glTF buffers, each read from the GLB's binary chunk, a `data:` URI or a file inside the
/// asset's folder, and each at least as long as the document says.
fn gltf_buffers(
    doc: &gltf::Document,
    mut blob: Option<Vec<u8>>,
    path: &Path,
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> Result<Vec<gltf::buffer::Data>> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for buffer in doc.buffers() {
        if buffer.length() as u64 > limits.max_file_bytes {
            return Err(IndexerError::model(
                path,
                format!(
                    "buffer {} of {} bytes is over the limit",
                    buffer.index(),
                    buffer.length()
                ),
            ));
        }
        let mut data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| IndexerError::model(path, "a buffer names the binary chunk, which is missing"))?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                gltf::buffer::Data::from_source(buffer.source(), None)
                    .map_err(|e| IndexerError::model(path, format!("buffer {}: {e}", buffer.index())))?
                    .0
            }
            gltf::buffer::Source::Uri(uri) => {
                let name = percent_decode(uri).map_err(|e| IndexerError::model(path, e))?;
                let file = folder
                    .resolve("buffer", dir, &name)
                    .map_err(|e| IndexerError::model(path, e.to_string()))?;
                let bytes = read_bounded(&file, limits)?;
                files.push(file);
                bytes
            }
        };
        if data.len() < buffer.length() {
            return Err(IndexerError::model(
                path,
                format!(
                    "buffer {} holds {} bytes, fewer than its declared {}",
                    buffer.index(),
                    data.len(),
                    buffer.length()
                ),
            ));
        }
        while data.len() % 4 != 0 {
            data.push(0);
        }
        out.push(gltf::buffer::Data(data));
    }
    Ok(out)
}

/// A glTF image's encoded bytes: from a buffer view, a `data:` URI or a file inside the folder.
fn gltf_image_bytes(
    image: &gltf::Image,
    buffers: &[gltf::buffer::Data],
    path: &Path,
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> std::result::Result<Vec<u8>, Unreadable> {
    let missing = |why: &str| Unreadable::Missing(format!("image {}: {why}", image.index()));
    match image.source() {
        gltf::image::Source::View { view, .. } => {
            let data = buffers
                .get(view.buffer().index())
                .ok_or_else(|| missing("names a missing buffer"))?;
            data.0
                .get(view.offset()..view.offset().saturating_add(view.length()))
                .map(<[u8]>::to_vec)
                .ok_or_else(|| missing("its buffer view lies outside its buffer"))
        }
        gltf::image::Source::Uri { uri, .. } if uri.starts_with("data:") => {
            use base64::Engine as _;
            let payload = uri
                .split_once(";base64,")
                .map(|(_, b)| b)
                .ok_or_else(|| missing("data URI is not base64"))?;
            base64::engine::general_purpose::STANDARD
                .decode(payload)
                .map_err(|e| missing(&format!("data URI: {e}")))
        }
        gltf::image::Source::Uri { uri, .. } => {
            let name = percent_decode(uri).map_err(Unreadable::Refused)?;
            let file = folder.resolve("image", path.parent().unwrap_or(Path::new(".")), &name)?;
            let bytes = read_bounded(&file, limits).map_err(|e| Unreadable::Missing(e.to_string()))?;
            files.push(file);
            Ok(bytes)
        }
    }
}

/// The textures the materials use (base colour, metallic-roughness, normal), decoded once each: a missing or undecodable image
/// costs only its texture (the material keeps its colour); one that leads out of the folder
/// fails the model.
fn gltf_textures(
    doc: &gltf::Document,
    buffers: &[gltf::buffer::Data],
    path: &Path,
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> Result<HashMap<usize, Texture>> {
    let mut out = HashMap::new();
    let mut tried = std::collections::HashSet::new();
    let used = doc.materials().flat_map(|m| {
        let pbr = m.pbr_metallic_roughness();
        [
            pbr.base_color_texture().map(|t| t.texture()),
            pbr.metallic_roughness_texture().map(|t| t.texture()),
            m.normal_texture().map(|t| t.texture()),
        ]
    });
    for texture in used.flatten() {
        let image = texture.source();
        if !tried.insert(image.index()) {
            continue;
        }
        let decoded = gltf_image_bytes(&image, buffers, path, folder, limits, files)
            .and_then(|bytes| decode_texture(&bytes, limits).map_err(Unreadable::Missing));
        match decoded {
            Ok(t) => {
                out.insert(image.index(), t);
            }
            Err(Unreadable::Refused(reason)) => return Err(IndexerError::model(path, reason)),
            Err(Unreadable::Missing(reason)) => {
                tracing::warn!(model = %path.display(), error = %reason, "texture unreadable; using its colour");
            }
        }
    }
    Ok(out)
}

/// Blinn-Phong's specular exponent (MTL `Ns`, 0–1000) as PBR roughness: the usual mapping
/// α = √(2 / (Ns + 2)) of the exponent to a GGX width, and roughness = √α.
/// The OBJ text with every face corner reduced to its vertex (`f 1/2/3 …` → `f 1 …`): what is
/// left of a file whose faces index texture coordinates or normals it does not have.
fn faces_without_attributes(text: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len());
    for line in text.split_inclusive(|&b| b == b'\n') {
        let body = line.trim_ascii_start();
        if !body.starts_with(b"f ") && !body.starts_with(b"f\t") {
            out.extend_from_slice(line);
            continue;
        }
        out.push(b'f');
        for corner in body[1..].split(|b| b.is_ascii_whitespace()).filter(|c| !c.is_empty()) {
            out.push(b' ');
            out.extend_from_slice(corner.split(|&b| b == b'/').next().unwrap_or_default());
        }
        out.push(b'\n');
    }
    out
}

/// One texture slot of an MTL material, read from inside the asset's folder (`model` is the OBJ
/// file and its folder). A missing or undecodable file falls back to the factors with a warning; a
/// reference out of the folder fails the asset.
fn read_mtl_texture(
    key: &'static str,
    spec: Option<&str>,
    (model, dir): (&Path, &Path),
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> Result<Option<Texture>> {
    let Some(name) = spec.map(mtl_texture_file).filter(|n| !n.is_empty()) else {
        return Ok(None);
    };
    match folder.resolve(key, dir, name) {
        Ok(tex_path) => {
            files.push(tex_path.clone());
            Ok(read_bounded(&tex_path, limits)
                .map_err(|e| e.to_string())
                .and_then(|bytes| decode_texture(&bytes, limits))
                .map_err(|e| {
                    tracing::warn!(texture = %tex_path.display(), slot = key, error = %e, "texture unreadable; using the factors");
                })
                .ok())
        }
        Err(Unreadable::Missing(e)) => {
            tracing::warn!(model = %model.display(), slot = key, error = %e, "texture missing; using the factors");
            Ok(None)
        }
        Err(Unreadable::Refused(e)) => Err(IndexerError::model(model, e)),
    }
}

/// The file of an MTL texture statement: the statement's options (`-bm 1.0 normal.png`) come
/// first, the file name last.
fn mtl_texture_file(spec: &str) -> &str {
    let spec = spec.trim();
    if spec.starts_with('-') {
        spec.rsplit(char::is_whitespace).next().unwrap_or("")
    } else {
        spec
    }
}

/// glTF's metallic-roughness texture (G roughness, B metallic) from MTL's separate greyscale maps;
/// a missing map reads as 1 (the factor alone), the metallic map is resampled to the roughness
/// map's size where they differ.
fn metallic_roughness_texture(roughness: Option<&Texture>, metallic: Option<&Texture>) -> Option<Texture> {
    let base = roughness.or(metallic)?;
    let (w, h) = (base.width, base.height);
    let sample = |t: Option<&Texture>, x: u32, y: u32| -> u8 {
        t.map_or(255, |t| {
            let (sx, sy) = (
                (u64::from(x) * u64::from(t.width) / u64::from(w)) as usize,
                (u64::from(y) * u64::from(t.height) / u64::from(h)) as usize,
            );
            t.rgba.get((sy * t.width as usize + sx) * 4).copied().unwrap_or(255)
        })
    };
    let mut rgba = Vec::with_capacity(w as usize * h as usize * 4);
    for y in 0..h {
        for x in 0..w {
            rgba.extend_from_slice(&[0, sample(roughness, x, y), sample(metallic, x, y), 255]);
        }
    }
    Some(Texture {
        width: w,
        height: h,
        rgba,
    })
}

fn roughness_from_shininess(ns: f32) -> f32 {
    if !ns.is_finite() || ns < 0.0 {
        return DEFAULT_ROUGHNESS;
    }
    (2.0 / (ns + 2.0)).sqrt().sqrt().clamp(0.0, 1.0)
}

impl ModelLoader for GltfLoader {
    fn name(&self) -> &'static str {
        "gltf"
    }

    fn extensions(&self) -> &'static [&'static str] {
        &["glb", "gltf"]
    }

    fn load(&self, path: &Path, folder: &AssetFolder, limits: &LoadLimits) -> Result<LoadedModel> {
        let bytes = read_bounded(path, limits)?;
        let gltf::Gltf { document: doc, blob } =
            gltf::Gltf::from_slice(&bytes).map_err(|e| IndexerError::model(path, e.to_string()))?;
        drop(bytes);
        let mut files = vec![path.to_path_buf()];
        let buffers = gltf_buffers(&doc, blob, path, folder, limits, &mut files)?;
        let scene = doc.default_scene().or_else(|| doc.scenes().next());
        let Some(scene) = scene else {
            return Err(IndexerError::model(path, "file has no scene"));
        };
        // Triangles counted from the accessors before any is read.
        let mut triangles = 0usize;
        for m in doc.meshes() {
            for prim in m.primitives() {
                let n = prim
                    .indices()
                    .map(|a| a.count())
                    .or_else(|| prim.get(&gltf::Semantic::Positions).map(|a| a.count()))
                    .unwrap_or(0);
                triangles = triangles.saturating_add(n / 3);
            }
        }
        if triangles > limits.max_triangles {
            return Err(IndexerError::model(
                path,
                format!(
                    "{triangles} triangles is more than the limit of {}",
                    limits.max_triangles
                ),
            ));
        }
        let textures = gltf_textures(&doc, &buffers, path, folder, limits, &mut files)?;
        let mut mesh = Mesh::default();
        let mut material_of: HashMap<Option<usize>, usize> = HashMap::new();
        let mut stack: Vec<(gltf::Node, Mat4, usize)> = scene.nodes().map(|n| (n, Mat4::IDENTITY, 0)).collect();
        let mut visited = 0usize;
        while let Some((node, parent, depth)) = stack.pop() {
            visited += 1;
            if depth > 64 || visited > 100_000 {
                return Err(IndexerError::model(path, "node hierarchy is too deep or too large"));
            }
            let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
            stack.extend(node.children().map(|c| (c, world, depth + 1)));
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
                    let decoded = |t: Option<gltf::Texture>| t.and_then(|t| textures.get(&t.source().index()).cloned());
                    mesh.materials.push(Material {
                        name: gmat.name().unwrap_or("material").to_owned(),
                        base_color: pbr.base_color_factor(),
                        texture: decoded(pbr.base_color_texture().map(|i| i.texture())),
                        metallic: pbr.metallic_factor().clamp(0.0, 1.0),
                        roughness: pbr.roughness_factor().clamp(0.0, 1.0),
                        metallic_roughness_texture: decoded(pbr.metallic_roughness_texture().map(|i| i.texture())),
                        normal_texture: decoded(gmat.normal_texture().map(|i| i.texture())),
                    });
                    mesh.materials.len() - 1
                });
                let has_texture = mesh.materials[material].is_textured();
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
                check_indices(&p).map_err(|e| IndexerError::model(path, e))?;
                if p.normals.len() != p.positions.len() {
                    p.compute_normals();
                }
                mesh.primitives.push(p);
            }
        }
        Ok(LoadedModel { mesh, files })
    }
}

/// Indices that name a vertex the primitive does not have make the file unusable; said before
/// anything (normals, bounds) is computed from them.
fn check_indices(p: &Primitive) -> std::result::Result<(), String> {
    let n = p.positions.len();
    match p.indices.iter().position(|&i| i as usize >= n) {
        Some(at) => Err(format!(
            "index {} at position {at} names a vertex past the {n} it has",
            p.indices[at]
        )),
        None => Ok(()),
    }
}

impl ModelLoader for ObjLoader {
    fn name(&self) -> &'static str {
        "obj"
    }

    fn extensions(&self) -> &'static [&'static str] {
        &["obj"]
    }

    fn load(&self, path: &Path, folder: &AssetFolder, limits: &LoadLimits) -> Result<LoadedModel> {
        let options = tobj::LoadOptions {
            triangulate: true,
            single_index: true,
            ..Default::default()
        };
        let text = read_bounded(path, limits)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut files = vec![path.to_path_buf()];
        // MTL libraries are opened here, inside the asset's folder only; a refused one fails the
        // asset (it names a file it must not read), a missing one only loses its colours.
        let refused: RefCell<Option<String>> = RefCell::new(None);
        let mtl_files: RefCell<Vec<PathBuf>> = RefCell::new(Vec::new());
        let load_mtl = |name: &Path| {
            let reference = name.to_string_lossy();
            match folder.resolve("mtllib", dir, &reference) {
                Ok(file) => {
                    let bytes = read_bounded(&file, limits).map_err(|_| tobj::LoadError::OpenFileFailed)?;
                    mtl_files.borrow_mut().push(file);
                    tobj::load_mtl_buf(&mut std::io::Cursor::new(bytes))
                }
                Err(Unreadable::Missing(_)) => Err(tobj::LoadError::OpenFileFailed),
                Err(Unreadable::Refused(e)) => {
                    refused.borrow_mut().get_or_insert(e);
                    Err(tobj::LoadError::OpenFileFailed)
                }
            }
        };
        let parse = |text: &[u8]| tobj::load_obj_buf(&mut std::io::Cursor::new(text), &options, load_mtl);
        // Faces that point past the texture coordinates or normals the file has: Blender loads such
        // files without those attributes, and so do we (normals are recomputed, the texture lost).
        let (models, materials) = match parse(&text) {
            Err(e @ (tobj::LoadError::FaceTexCoordOutOfBounds | tobj::LoadError::FaceNormalOutOfBounds)) => {
                tracing::warn!(model = %path.display(), error = %e, "face attributes out of range; loading without them");
                parse(&faces_without_attributes(&text))
            }
            other => other,
        }
        .map_err(|e| IndexerError::model(path, e.to_string()))?;
        if let Some(reason) = refused.into_inner() {
            return Err(IndexerError::model(path, reason));
        }
        files.extend(mtl_files.into_inner());
        let obj_materials = materials.unwrap_or_else(|e| {
            tracing::warn!(path = %path.display(), error = %e, "materials unreadable; using grey");
            Vec::new()
        });
        let mut mesh = Mesh::default();
        for m in &obj_materials {
            let mut slot = |key: &'static str, spec: Option<&str>| -> Result<Option<Texture>> {
                read_mtl_texture(key, spec, (path, dir), folder, limits, &mut files)
            };
            let texture = slot("map_Kd", m.diffuse_texture.as_deref())?;
            // The PBR extension of MTL: `Pr` / `Pm` factors, `map_Pr` / `map_Pm` greyscale maps
            // (combined into glTF's metallic-roughness texture: G roughness, B metallic), `norm`
            // for a normal map — or `map_Bump`, which Blender's importer takes as one.
            let param = |key: &str| m.unknown_param.get(key).map(String::as_str);
            let factor = |key: &str| {
                param(key)
                    .and_then(|v| v.trim().parse::<f32>().ok())
                    .filter(|v| v.is_finite())
            };
            let roughness_map = slot("map_Pr", param("map_Pr"))?;
            let metallic_map = slot("map_Pm", param("map_Pm"))?;
            let normal_texture = match param("norm") {
                Some(spec) => slot("norm", Some(spec))?,
                None => slot("map_Bump", m.normal_texture.as_deref())?,
            };
            let roughness = match (&roughness_map, factor("Pr")) {
                (Some(_), _) => 1.0,
                (None, Some(pr)) => pr.clamp(0.0, 1.0),
                (None, None) => m.shininess.map_or(DEFAULT_ROUGHNESS, roughness_from_shininess),
            };
            let metallic = match (&metallic_map, factor("Pm")) {
                (Some(_), _) => 1.0,
                (None, pm) => pm.unwrap_or(0.0).clamp(0.0, 1.0),
            };
            let d = m.diffuse.unwrap_or([0.8, 0.8, 0.8]);
            mesh.materials.push(Material {
                base_color: [d[0], d[1], d[2], m.dissolve.unwrap_or(1.0)],
                texture,
                roughness,
                metallic,
                metallic_roughness_texture: metallic_roughness_texture(roughness_map.as_ref(), metallic_map.as_ref()),
                normal_texture,
                ..Material::colored(m.name.clone(), d)
            });
        }
        let default_material = mesh.materials.len();
        mesh.materials.push(Material::colored("default", [0.8, 0.8, 0.8]));
        let triangles: usize = models.iter().map(|m| m.mesh.indices.len() / 3).sum();
        if triangles > limits.max_triangles {
            return Err(IndexerError::model(
                path,
                format!(
                    "{triangles} triangles is more than the limit of {}",
                    limits.max_triangles
                ),
            ));
        }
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
                uvs: if mesh.materials[material].is_textured() && m.texcoords.len() / 2 == positions.len() {
                    m.texcoords.chunks_exact(2).map(|c| [c[0], 1.0 - c[1]]).collect()
                } else {
                    Vec::new()
                },
                positions,
                indices: m.indices,
                material,
            };
            check_indices(&p).map_err(|e| IndexerError::model(path, e))?;
            if p.normals.is_empty() {
                p.compute_normals();
            }
            mesh.primitives.push(p);
        }
        Ok(LoadedModel { mesh, files })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_lose_their_attribute_indices_and_nothing_else() {
        let text = b"v 0 0 0\nvt 0 0\nf 1/1/1 2/5/2 3//3\n  f\t4/4 5/5 6/6\nusemtl a\n";
        assert_eq!(
            String::from_utf8(faces_without_attributes(text)).unwrap(),
            "v 0 0 0\nvt 0 0\nf 1 2 3\nf 4 5 6\nusemtl a\n"
        );
    }

    #[test]
    fn mtl_texture_statements_are_read_by_their_file_name() {
        assert_eq!(mtl_texture_file("wood.png"), "wood.png");
        assert_eq!(mtl_texture_file(" -bm 0.5 -o 1 1 1 normal map.png"), "map.png");
        assert_eq!(mtl_texture_file("my wood.png"), "my wood.png");
    }
}
