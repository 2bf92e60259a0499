//! Contact sheets: many small renders on one PNG, so people can see a library or a view set.

use glam::{Mat4, Vec3};
use image::RgbImage;

use crate::render::{Framing, GpuContext, RenderError, Renderer, SceneInstance};
use imaginarium_shared::mesh::Mesh;

/// Tiles laid out row by row, `cols` wide, with a 2-pixel grey gutter.
pub fn grid(tiles: &[RgbImage], cols: u32) -> RgbImage {
    let Some(first) = tiles.first() else {
        return RgbImage::new(1, 1);
    };
    let (tw, th) = (first.width(), first.height());
    let cols = cols.max(1);
    let rows = (tiles.len() as u32).div_ceil(cols);
    let gap = 2;
    let mut sheet = RgbImage::from_pixel(
        cols * (tw + gap) + gap,
        rows * (th + gap) + gap,
        image::Rgb([170, 170, 170]),
    );
    for (i, t) in tiles.iter().enumerate() {
        let (x, y) = (
            (i as u32 % cols) * (tw + gap) + gap,
            (i as u32 / cols) * (th + gap) + gap,
        );
        image::imageops::replace(&mut sheet, t, i64::from(x), i64::from(y));
    }
    sheet
}

/// Direction of the "catalogue" view: front-left and above, so fronts and sides both show.
pub const CATALOGUE_VIEW: Vec3 = Vec3::new(-0.55, -1.0, 0.55);

/// One catalogue-view render per mesh, in order.
pub fn render_catalogue(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    meshes: &[&Mesh],
    framing: &Framing,
) -> Result<Vec<RgbImage>, RenderError> {
    meshes
        .iter()
        .map(|mesh| {
            let gpu = renderer.upload(ctx, mesh);
            let extent = mesh.bounds().map(|b| b.size()).unwrap_or(Vec3::ONE);
            let cam = framing.camera(extent, CATALOGUE_VIEW);
            let views = renderer.render(
                ctx,
                &[SceneInstance {
                    mesh: &gpu,
                    transform: Mat4::IDENTITY,
                    instance_id: 1,
                }],
                &[cam],
            )?;
            Ok(views.into_iter().next().map(|v| v.rgb_image()).unwrap_or_default())
        })
        .collect()
}

/// Images one above the other, left-aligned, on grey.
pub fn stack(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(RgbImage::width).max().unwrap_or(1);
    let h = images.iter().map(RgbImage::height).sum::<u32>().max(1);
    let mut out = RgbImage::from_pixel(w, h, image::Rgb([170, 170, 170]));
    let mut y = 0;
    for img in images {
        image::imageops::replace(&mut out, img, 0, i64::from(y));
        y += img.height();
    }
    out
}

/// The 20 retrieval views (two rows of 10) above the 162 template views (nine rows of 18) of one
/// asset, as the indexer renders them.
pub fn view_sheet(ctx: &GpuContext, renderer: &mut Renderer, mesh: &Mesh, tile: u32) -> Result<RgbImage, RenderError> {
    let framing = Framing {
        size_px: tile,
        ..Framing::default()
    };
    let extent = mesh.bounds().map(|b| b.size()).unwrap_or(Vec3::ONE);
    let gpu = renderer.upload(ctx, mesh);
    let instance = [SceneInstance {
        mesh: &gpu,
        transform: Mat4::IDENTITY,
        instance_id: 1,
    }];
    let mut parts = Vec::new();
    for (set, cols) in [
        (imaginarium_shared::geometry::ViewSet::Dodeca20, 10),
        (imaginarium_shared::geometry::ViewSet::Pose162, 18),
    ] {
        let cams: Vec<_> = set
            .directions()
            .into_iter()
            .map(|d| framing.camera(extent, d))
            .collect();
        let tiles: Vec<RgbImage> = renderer
            .render(ctx, &instance, &cams)?
            .iter()
            .map(|v| v.rgb_image())
            .collect();
        parts.push(grid(&tiles, cols));
    }
    Ok(stack(&parts))
}
