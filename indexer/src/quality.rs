//! Measuring an index on views it has never seen: retrieval (same asset, same category) and
//! template matching (is the best of the 162 templates close to the true rotation?).

use std::path::Path;

use glam::{Quat, Vec3};
use imaginarium_shared::geometry::CameraPose;
use imaginarium_shared::geometry::rotation::symmetric_geodesic_angle;
use imaginarium_shared::geometry::{Intrinsics, ViewSet};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::ann::dot;
use crate::index::{AssetIndex, render_asset, view_features};
use crate::ingest::load_canonical_mesh;
use crate::render::{GpuContext, Renderer, ViewCamera};
use crate::{IndexerError, Result};

#[derive(Debug, Clone, Default, Serialize)]
pub struct RetrievalQuality {
    pub queries: usize,
    pub top1_asset: f64,
    pub top3_asset: f64,
    pub top1_category: f64,
    pub top3_category: f64,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct TemplateQuality {
    pub queries: usize,
    pub within_15: f64,
    pub within_30: f64,
    pub within_45: f64,
    pub median_error_deg: f64,
}

fn random_direction(rng: &mut ChaCha8Rng) -> Vec3 {
    let z: f32 = rng.random_range(-1.0..1.0);
    let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let r = (1.0 - z * z).sqrt();
    Vec3::new(r * a.cos(), r * a.sin(), z)
}

/// The index's best template for a query grid: (view index, similarity).
pub fn best_template(templates: &[Vec<f32>], grid: &[f32]) -> Option<(usize, f32)> {
    templates
        .iter()
        .enumerate()
        .filter(|(_, t)| t.len() == grid.len())
        .map(|(i, t)| (i, dot(t, grid)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

fn render_queries(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    catalog: &Path,
    index: &AssetIndex,
    id: &str,
    cams: &[ViewCamera],
) -> Result<Vec<crate::render::RenderedView>> {
    let rec = index
        .asset(id)
        .ok_or_else(|| IndexerError::Other(format!("asset {id} not in index")))?;
    let mesh = load_canonical_mesh(catalog, rec)?;
    render_asset(ctx, renderer, &mesh, cams)
}

/// Renders every asset from `per_asset` random directions over the whole sphere (seeded) and
/// searches the whole index with each view.
pub fn retrieval_quality(catalog: &Path, index: &AssetIndex, per_asset: usize, seed: u64) -> Result<RetrievalQuality> {
    let ctx = GpuContext::new().map_err(|e| IndexerError::Other(e.to_string()))?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.0; 3];
    let framing = index.manifest.framing;
    let focal = Intrinsics::from_fov(framing.size_px, framing.size_px, framing.fov).fx;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut q = RetrievalQuality::default();
    for rec in &index.assets {
        let extent = Vec3::from(rec.extent_m);
        let cams: Vec<ViewCamera> = (0..per_asset)
            .map(|_| framing.camera(extent, random_direction(&mut rng)))
            .collect();
        for view in render_queries(&ctx, &mut renderer, catalog, index, &rec.meta.id, &cams)? {
            let Ok(f) = view_features(index.extractor(), &view, focal) else {
                continue;
            };
            let hits = index.search(&f.global, 3, None);
            q.queries += 1;
            let same = |h: &crate::index::AssetHit| h.asset_id == rec.meta.id;
            let cat = |h: &crate::index::AssetHit| h.category == rec.meta.category;
            q.top1_asset += f64::from(u8::from(hits.first().is_some_and(same)));
            q.top3_asset += f64::from(u8::from(hits.iter().any(same)));
            q.top1_category += f64::from(u8::from(hits.first().is_some_and(cat)));
            q.top3_category += f64::from(u8::from(hits.iter().any(cat)));
        }
    }
    let n = q.queries.max(1) as f64;
    q.top1_asset /= n;
    q.top3_asset /= n;
    q.top1_category /= n;
    q.top3_category /= n;
    Ok(q)
}

/// For each asset, `per_asset` random poses as a layout shows them: a random yaw of the object and
/// a camera above it (elevation 5°–60°). The estimate from the best template is
/// `R = R_camera · R_templateᵀ`; its error is the geodesic angle to the truth modulo the asset's
/// symmetry.
pub fn template_quality(catalog: &Path, index: &AssetIndex, per_asset: usize, seed: u64) -> Result<TemplateQuality> {
    let ctx = GpuContext::new().map_err(|e| IndexerError::Other(e.to_string()))?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.0; 3];
    let framing = index.manifest.framing;
    let focal = Intrinsics::from_fov(framing.size_px, framing.size_px, framing.fov).fx;
    let template_views = index.views(ViewSet::Pose162);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut errors = Vec::new();
    for rec in &index.assets {
        let extent = Vec3::from(rec.extent_m);
        let Some(templates) = index.templates(&rec.meta.id) else {
            continue;
        };
        // The object turned by `yaw` seen by camera C looks exactly like the unturned object seen
        // by Rz(−yaw)·C (lighting is camera-relative), so all queries render in one batch.
        let mut truths = Vec::new();
        let mut cams = Vec::new();
        for _ in 0..per_asset {
            let yaw: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let elevation: f32 = rng.random_range(5f32.to_radians()..60f32.to_radians());
            let azimuth: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let dir = Vec3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            );
            let world = framing.camera(extent, dir);
            let turn = Quat::from_rotation_z(-yaw);
            let center = Vec3::new(0.0, 0.0, 0.5 * extent.z);
            let pose = CameraPose {
                rotation: turn * world.pose.rotation,
                position: center + turn * (world.pose.position - center),
            };
            cams.push(ViewCamera { pose, ..world });
            truths.push((Quat::from_rotation_z(yaw), world.pose.rotation));
        }
        for (view, (truth, camera_rotation)) in
            render_queries(&ctx, &mut renderer, catalog, index, &rec.meta.id, &cams)?
                .iter()
                .zip(truths)
        {
            let Ok(f) = view_features(index.extractor(), view, focal) else {
                continue;
            };
            let Some((best, _)) = best_template(templates, &f.grid) else {
                continue;
            };
            let estimate = camera_rotation * template_views[best].rotation.inverse();
            errors.push(symmetric_geodesic_angle(estimate, truth, rec.symmetry()).to_degrees() as f64);
        }
    }
    let n = errors.len().max(1) as f64;
    let within = |t: f64| errors.iter().filter(|&&e| e <= t).count() as f64 / n;
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    Ok(TemplateQuality {
        queries: errors.len(),
        within_15: within(15.0),
        within_30: within(30.0),
        within_45: within(45.0),
        median_error_deg: sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN),
    })
}
