//! Writing a scene's files: `layout.json`, `scene.glb`, the guide's image, depth,
//! instance mask and labels, and pictures. Every file is written atomically. [`export`] holds the
//! formats other tools load ([`scene_glb`] the richest); [`folder`] writes a whole scene folder, with or without a renderer.

pub mod export;
pub mod folder;
pub mod interchange;
pub mod scene_glb;
mod support_tree;
pub mod usd;

use std::path::Path;

use imaginarium_indexer::store::write_atomic;
use imaginarium_shared::layout::Layout;

use crate::guide::Observation;
use crate::scene::AssetLibrary;
use crate::{PipelineError, Result};

fn png(img: &image::DynamicImage) -> Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| PipelineError::Other(format!("png encoding: {e}")))?;
    Ok(out.into_inner())
}

/// Metric depth as a 16-bit grey PNG in millimetres (0 = nothing there).
pub fn write_depth_png(path: &Path, width: u32, height: u32, depth: &[f32]) -> Result<()> {
    let mm: Vec<u16> = depth
        .iter()
        .map(|d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16)
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, mm)
        .ok_or_else(|| PipelineError::Other(format!("{}: depth size mismatch", path.display())))?;
    Ok(write_atomic(path, &png(&image::DynamicImage::ImageLuma16(img))?)?)
}

/// Instance ids as a 16-bit grey PNG (0 = nothing there).
pub fn write_ids_png(path: &Path, width: u32, height: u32, ids: &[u32]) -> Result<()> {
    let ids: Vec<u16> = ids.iter().map(|&i| i.min(65535) as u16).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, ids)
        .ok_or_else(|| PipelineError::Other(format!("{}: mask size mismatch", path.display())))?;
    Ok(write_atomic(path, &png(&image::DynamicImage::ImageLuma16(img))?)?)
}

/// `guide.png` (RGB), `guide_depth.png` (16-bit, millimetres, 0 = unknown), `guide_instances.png`
/// (16-bit instance ids) and `guide_labels.json` (id → category): the formats `reconstruct` reads.
/// A relative model's answer holds no millimetres: it is written as `guide_inverse_depth.png`
/// instead, its largest value at 65535.
pub fn write_observation(dir: &Path, o: &Observation) -> Result<()> {
    let rgb: Vec<u8> = o.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let image = image::RgbImage::from_raw(o.width, o.height, rgb)
        .ok_or_else(|| PipelineError::Other("image size mismatch".into()))?;
    write_atomic(&dir.join("guide.png"), &png(&image.into())?)?;
    if o.provenance.depth_source == crate::guide::DepthSource::Relative {
        let top = o.depth.iter().copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max);
        let scaled: Vec<f32> = o
            .depth
            .iter()
            .map(|v| v / top.max(f32::MIN_POSITIVE) * 65.535)
            .collect();
        write_depth_png(&dir.join("guide_inverse_depth.png"), o.width, o.height, &scaled)?;
    } else {
        write_depth_png(&dir.join("guide_depth.png"), o.width, o.height, &o.depth)?;
    }
    write_ids_png(&dir.join("guide_instances.png"), o.width, o.height, &o.instances)?;
    let labels = serde_json::json!({
        "labels": o.labels,
        "intrinsics": { "fx": o.intrinsics.fx, "fy": o.intrinsics.fy, "cx": o.intrinsics.cx, "cy": o.intrinsics.cy },
    });
    write_atomic(
        &dir.join("guide_labels.json"),
        serde_json::to_string_pretty(&labels).unwrap_or_default().as_bytes(),
    )?;
    Ok(())
}

pub fn write_layout(path: &Path, layout: &Layout) -> Result<()> {
    let json = serde_json::to_vec_pretty(layout).map_err(|e| PipelineError::Other(format!("layout json: {e}")))?;
    write_atomic(path, &json)?;
    Ok(())
}

/// The layout as `scene.glb` with its meshes embedded (see [`scene_glb`] for the rest).
pub fn write_scene_glb(path: &Path, layout: &Layout, library: &mut AssetLibrary) -> Result<()> {
    let glb = scene_glb::scene_glb(path, layout, library, &scene_glb::SceneContext::default())?;
    Ok(write_atomic(path, &glb)?)
}

/// Two pictures side by side (guide | result) at the same height.
pub fn side_by_side(left: &image::RgbImage, right: &image::RgbImage) -> image::RgbImage {
    let h = left.height().max(right.height());
    let mut out = image::RgbImage::from_pixel(left.width() + right.width() + 8, h, image::Rgb([255, 255, 255]));
    image::imageops::replace(&mut out, left, 0, 0);
    image::imageops::replace(&mut out, right, i64::from(left.width() + 8), 0);
    out
}
