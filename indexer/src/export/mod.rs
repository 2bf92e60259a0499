//! Writing models and scenes other tools can open.

pub mod glb;
pub mod usd;

pub use glb::{
    ExternalGlb, GlbNode, GlbScene, MeshSource, NodeId, PerspectiveCamera, SceneNode, assemble_glb, buffer_file,
    embed_external_buffers, mesh_to_glb, read_glb, write_glb,
};

use imaginarium_shared::mesh::Texture;

use crate::{IndexerError, Result};

/// A texture as PNG bytes, as glTF images and USD texture files hold it.
pub fn texture_png(t: &Texture) -> Result<Vec<u8>> {
    let img = image::RgbaImage::from_raw(t.width, t.height, t.rgba.clone())
        .ok_or_else(|| IndexerError::Other(format!("texture {}×{} has {} bytes", t.width, t.height, t.rgba.len())))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|source| IndexerError::Image {
            path: "texture".into(),
            source,
        })?;
    Ok(png.into_inner())
}
