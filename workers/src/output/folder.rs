//! A scene's folder: the guide, the layout in every export format, and — where a renderer is at
//! hand — pictures of the result. The files need no GPU; only the pictures do.

use std::path::Path;

use imaginarium_indexer::render::{GpuContext, RenderedView, Renderer, ViewCamera};
use imaginarium_shared::layout::Layout;

use super::export::{SceneFormat, export_scene};
use super::scene_glb::SceneContext;
use super::{side_by_side, write_depth_png, write_ids_png, write_observation};
use crate::guide::Observation;
use crate::scene::{AssetLibrary, render_layout};
use crate::{PipelineError, Result};

/// Writes the guide (`guide.png`, its depth, mask and labels) and the layout in `formats` into
/// `dir`, creating it.
pub fn write_scene_files(
    dir: &Path,
    observation: &Observation,
    layout: &Layout,
    library: &mut AssetLibrary,
    formats: &[SceneFormat],
    context: &SceneContext,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| PipelineError::Other(format!("{}: {e}", dir.display())))?;
    write_observation(dir, observation)?;
    export_scene(dir, layout, library, formats, context)
}

/// Renders the layout from the guide's camera into `result.png` with `result_depth.png` (mm) and
/// `result_instances.png` (object k has id k + 1; floor and walls 60000 and 60001), and
/// `compare.png` (guide | result); given the layout before refinement, also
/// `result_unrefined.png` and `refinement.png` (before | after).
pub fn render_scene_pictures(
    dir: &Path,
    observation: &Observation,
    layout: &Layout,
    unrefined: Option<&Layout>,
    library: &mut AssetLibrary,
    ctx: &GpuContext,
    renderer: &mut Renderer,
) -> Result<()> {
    let cam = ViewCamera {
        intrinsics: layout.camera.intrinsics,
        pose: layout.camera.pose,
        near: 0.05,
        far: 30.0,
    };
    let view = render_one(ctx, renderer, library, layout, cam)?;
    let result = view.rgb_image();
    write_depth_png(&dir.join("result_depth.png"), view.width, view.height, &view.depth)?;
    write_ids_png(
        &dir.join("result_instances.png"),
        view.width,
        view.height,
        &view.instance,
    )?;
    let save = |img: &image::RgbImage, name: &str| {
        img.save(dir.join(name))
            .map_err(|e| PipelineError::Other(format!("{name}: {e}")))
    };
    save(&result, "result.png")?;
    let guide_rgb: Vec<u8> = observation
        .rgba
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    let guide = image::RgbImage::from_raw(observation.width, observation.height, guide_rgb).unwrap_or_default();
    save(&side_by_side(&guide, &result), "compare.png")?;
    if let Some(before) = unrefined {
        let before = render_one(ctx, renderer, library, before, cam)?.rgb_image();
        save(&before, "result_unrefined.png")?;
        save(&side_by_side(&before, &result), "refinement.png")?;
    }
    Ok(())
}

/// The layout seen from one camera.
fn render_one(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    library: &mut AssetLibrary,
    layout: &Layout,
    cam: ViewCamera,
) -> Result<RenderedView> {
    render_layout(ctx, renderer, library, &layout.room, &layout.objects, &[cam])?
        .into_iter()
        .next()
        .ok_or_else(|| PipelineError::Other("no render".into()))
}

/// What a scene folder holds: the layout and what to export it with.
pub struct SceneOutput<'a> {
    pub layout: &'a Layout,
    /// The layout before refinement, for the before/after picture.
    pub unrefined: Option<&'a Layout>,
    pub formats: &'a [SceneFormat],
    pub context: &'a SceneContext,
}

/// A whole scene folder: [`write_scene_files`], then [`render_scene_pictures`].
pub fn write_scene(
    dir: &Path,
    observation: &Observation,
    scene: &SceneOutput<'_>,
    library: &mut AssetLibrary,
    ctx: &GpuContext,
    renderer: &mut Renderer,
) -> Result<()> {
    let SceneOutput {
        layout,
        unrefined,
        formats,
        context,
    } = *scene;
    write_scene_files(dir, observation, layout, library, formats, context)?;
    render_scene_pictures(dir, observation, layout, unrefined, library, ctx, renderer)
}
