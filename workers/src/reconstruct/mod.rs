//! From the analysed scene to library assets (paper §3.3, App. A.1.2–A.1.3): retrieval within the
//! object's retrieval class by feature similarity minus α·ΔS, rotation coarse to fine (best templates,
//! then the OBB's faces within τ), translation from the OBB, scale under the asset's strategy.

pub mod depth_scale;
pub mod fit;
mod groups;
mod rotation;
mod scale;

use std::collections::HashMap;
use std::time::Instant;

use glam::{Quat, Vec3};
use imaginarium_indexer::ann::dot;
use imaginarium_indexer::features::{ViewFeatures, ViewInput, normals_from_depth};
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::rotation::{look_rotation, yaw_of};
use imaginarium_shared::geometry::{Obb, ViewSet};
use imaginarium_shared::layout::{
    CameraRecord, GraphEdge, LAYOUT_VERSION, Layout, PlacedObject, Provenance, Relation, SceneGraph,
};
use serde::{Deserialize, Serialize};

use crate::analysis::{ObservedObject, SceneAnalysis, wall_behind};
use crate::guide::Observation;
use crate::refine::ShapeCache;
use crate::{PipelineError, Result};
use fit::{DepthView, FitModel, fit_pose, polish};
pub use groups::GroupOptions;
pub use rotation::{GridShape, fine_select};
pub use scale::fit_scale;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReconstructOptions {
    /// Weight of the aspect-ratio difference ΔS in retrieval.
    pub alpha: f32,
    /// Largest angle between the visual estimate and an OBB face for the face to win.
    pub tau: f32,
    /// Templates kept by the coarse feature match.
    pub top_templates: usize,
    /// Re-rank the coarse templates by their homography (fine selection).
    pub use_homography: bool,
    /// Candidates kept by the fine selection.
    pub fine_candidates: usize,
    /// Use the OBB faces at all (for the rotation ablation).
    pub use_obb: bool,
    /// Fit the retrieved asset to the object's depth points from every rotation candidate and keep
    /// the best fit's yaw and translation (ours, beyond the paper; see [`fit`]).
    pub depth_fit: bool,
    /// Weight of the template similarity near a fitted yaw against the fit's cost: what tells
    /// front from back where the shape cannot (a book, a picture).
    pub fit_appearance: f32,
    /// Largest share of unexplained points (see [`fit::Fit::unexplained`]) for which the fit also
    /// sets translation and scale; above it they come from the box, as in the paper.
    pub fit_max_unexplained: f32,
    /// Retrieval candidates fitted per object (the best-scoring ones within
    /// `fit_candidate_gap` of the best score); the fit's cost plus the score deficit decides.
    pub fit_candidates: usize,
    pub fit_candidate_gap: f32,
    /// Weight against fits that turn the back of wall furniture (assets flagged `align_to_wall`)
    /// toward the camera: such an object stands with its back to a wall and the camera is in the
    /// room, so the face it sees is not the back — even where the wall itself is out of view.
    pub wall_furniture_back: f32,
    /// Correct the depth map's scale (and shift) from the real heights of the retrieved assets
    /// before the pose estimate (see [`depth_scale`]).
    pub depth_scale: bool,
    /// Let repeated objects of one category that look alike share one asset and the medoid of
    /// their scales (see [`groups`]).
    pub groups: bool,
    pub group: GroupOptions,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        ReconstructOptions {
            alpha: 0.1,
            tau: std::f32::consts::PI / 5.0,
            top_templates: 10,
            // The homography over 8 × 8 classical grid cells lowers accuracy on our scenes (see
            // docs/benchmarks.md, rotation ablation): off by default, kept for the ablation.
            use_homography: false,
            fine_candidates: 4,
            use_obb: true,
            depth_fit: true,
            fit_appearance: 0.15,
            fit_max_unexplained: 0.25,
            fit_candidates: 3,
            fit_candidate_gap: 0.1,
            wall_furniture_back: 0.5,
            depth_scale: true,
            groups: true,
            group: GroupOptions::default(),
        }
    }
}

/// How each object was decided, for debugging and the evaluation's ablations.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectChoice {
    pub instance: u32,
    pub asset_id: String,
    pub retrieval_score: f32,
    pub template: usize,
    pub visual_yaw: f32,
    pub obb_used: bool,
    /// Cost of the depth fit that set the pose (unexplained points + surface in free space).
    pub fit_cost: Option<f32>,
}

/// Axes sharing one scale factor under a scaling strategy (for the depth fit).
fn scale_groups(strategy: imaginarium_shared::asset::ScalingStrategy) -> [usize; 3] {
    use imaginarium_shared::asset::ScalingStrategy::*;
    match strategy {
        Isotropic => [0, 0, 0],
        Radial => [0, 0, 1],
        AlignedAnisotropic | SortedAnisotropic => [0, 1, 2],
    }
}

/// Fewest depth points for a depth fit.
const MIN_FIT_POINTS: usize = 30;

/// Signed angle a − b wrapped to (−π, π].
fn angle_between(a: f32, b: f32) -> f32 {
    (a - b + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI
}

pub fn object_id(instance: u32) -> String {
    format!("obj_{instance:03}")
}

/// The angle from `a` to the nearest of `b + k·π/2`, and that angle.
fn nearest_face(yaw: f32, obb_yaw: f32) -> (f32, f32) {
    (0..4)
        .map(|k| obb_yaw + k as f32 * std::f32::consts::FRAC_PI_2)
        .map(|c| (angle_between(yaw, c).abs(), c))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f32::INFINITY, yaw))
}

/// ΔS = |l/h − l'/h'| + |w/h − w'/h'| with extents sorted long to short in the horizontal plane.
fn aspect_difference(observed: Vec3, asset: Vec3) -> f32 {
    let norm = |e: Vec3| {
        let (l, w) = if e.x >= e.y { (e.x, e.y) } else { (e.y, e.x) };
        let h = e.z.max(1e-3);
        (l / h, w / h)
    };
    let (a, b) = (norm(observed), norm(asset));
    (a.0 - b.0).abs() + (a.1 - b.1).abs()
}

pub fn reconstruct(
    o: &Observation,
    analysis: &SceneAnalysis,
    index: &AssetIndex,
    shapes: &ShapeCache,
    options: &ReconstructOptions,
    provenance: Provenance,
) -> Result<(Layout, Vec<ObjectChoice>)> {
    let start = Instant::now();
    let class_of: HashMap<&str, &str> = index
        .assets
        .iter()
        .map(|a| (a.meta.category.as_str(), a.meta.retrieval_class.as_str()))
        .collect();
    let k = &o.intrinsics;
    let normals = normals_from_depth(&o.depth, o.width, o.height, [k.fx, k.fy, k.cx, k.cy]);
    let templates_views = index.views(ViewSet::Pose162);
    let mut provenance = provenance;
    let mut objects = Vec::new();
    let mut choices = Vec::new();
    let mut members = Vec::new();
    let mut edges = Vec::new();
    let mut against = Vec::new();
    let depth_view = DepthView {
        depth: &o.depth,
        instances: &o.instances,
        width: o.width,
        height: o.height,
        intrinsics: &o.intrinsics,
        camera: &analysis.camera,
    };
    // What every pose estimate needs besides the object and the asset: the same for the whole scene.
    let pose_context = PoseContext {
        index,
        shapes,
        options,
        analysis,
        depth_view: &depth_view,
        templates_views: &templates_views,
    };
    let (mut t_features, mut t_retrieval, mut t_rotation, mut t_fit) = (0.0, 0.0, 0.0, 0.0);
    // A ceiling the camera did not see sits on the tops of ceiling-hung objects; fitted whole,
    // they reach higher than their boxes did.
    let mut ceiling = analysis.room.ceiling_height;
    if analysis.objects.is_empty() {
        provenance
            .violations
            .push("no object in the guide: every mask pixel is 0, a room surface, or too small to fit".into());
    }
    if !(0.2..=10.0).contains(&analysis.camera.position.z) {
        provenance.violations.push(format!(
            "the camera stands {:.2} m above the floor the depth shows; is the depth in metres (16-bit PNG: millimetres)?",
            analysis.camera.position.z
        ));
    }
    // Objects still to place; a mask found to hold two objects comes back as its two parts.
    let mut work: Vec<ObservedObject> = analysis.objects.iter().rev().cloned().collect();
    let mut next_instance = o
        .instances
        .iter()
        .copied()
        .chain(analysis.objects.iter().map(|a| a.instance))
        .max()
        .unwrap_or(0)
        + 1;
    while let Some(obs) = work.pop() {
        let obs = &obs;
        // A label the catalog does not use (an open-vocabulary detector's "couch", "object"):
        // retrieval looks in every class and the appearance decides.
        let class = class_of.get(obs.category.as_str()).copied();
        if class.is_none() {
            provenance.violations.push(format!(
                "{}: label '{}' is no category of the index; retrieved by appearance from every class",
                object_id(obs.instance),
                obs.category
            ));
        }
        if let Some(surface) = lies_on_room_surface(obs, &analysis.room) {
            // A mask whose depth is a patch of floor or wall holds no object unless the object is
            // flat (a rug, a picture); which it is, retrieval tells below.
            if !class.is_some_and(|c| flat_class(index, c)) {
                provenance.violations.push(format!(
                    "{}: dropped: its depth lies on the {surface}, no '{}' is that flat (a false detection?)",
                    object_id(obs.instance),
                    obs.category
                ));
                continue;
            }
        }
        let t = Instant::now();
        let mask: Vec<bool> = o.instances.iter().map(|&i| i == obs.mask).collect();
        let view = ViewInput {
            width: o.width,
            height: o.height,
            rgba: &o.rgba,
            depth: &o.depth,
            normals: &normals,
            mask: &mask,
            focal_px: k.fx,
        };
        let features = index
            .extractor()
            .extract(&view)
            .map_err(|e| PipelineError::Other(format!("{}: {e}", object_id(obs.instance))))?;
        t_features += t.elapsed().as_secs_f64();

        let t = Instant::now();
        let observed = obs.obb.size();
        // Candidates: the class's assets (the inverse M⁻¹ of the merge map); where the label names
        // an asset category of that class exactly, M⁻¹ of it is just that category.
        let hits = index.search(&features.global, 64, class);
        let same_category = hits.iter().any(|h| h.category == obs.category);
        let mut candidates: Vec<(f32, &AssetRecord)> = hits
            .into_iter()
            .filter(|h| !same_category || h.category == obs.category)
            .filter_map(|h| {
                let a = index.asset(&h.asset_id)?;
                Some((
                    h.score - options.alpha * aspect_difference(observed, Vec3::from(a.extent_m)),
                    a,
                ))
            })
            .collect();
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        let Some(&(best_score, _)) = candidates.first() else {
            provenance.violations.push(format!(
                "{}: retrieval found nothing in class '{}'",
                object_id(obs.instance),
                class.unwrap_or("any")
            ));
            continue;
        };
        t_retrieval += t.elapsed().as_secs_f64();
        if let Some((a, b)) = split_merged(obs, candidates[0].1, index, next_instance) {
            provenance.violations.push(format!(
                "{}: its mask holds two '{}' side by side; placed as {} and {}",
                object_id(obs.instance),
                obs.category,
                object_id(a.instance),
                object_id(b.instance)
            ));
            next_instance += 1;
            work.push(b);
            work.push(a);
            continue;
        }

        // With the depth fit, the best-scoring few candidates are each fitted and the one whose
        // shape explains the object best (less its retrieval deficit) wins.
        let tried = if surface_fit_possible(options, obs) {
            options.fit_candidates.max(1)
        } else {
            1
        };
        // Each fitted candidate with its key: the fit's cost plus the retrieval deficit (infinite
        // without a fit, so the best-scoring candidate stands).
        let fits: Vec<(f32, &AssetRecord, Pose)> = candidates
            .iter()
            .take(tried)
            .filter(|(s, _)| *s >= best_score - options.fit_candidate_gap)
            .map(|&(s, a)| {
                let pose = estimate_pose(&pose_context, obs, &features, a);
                (pose.fit_cost.map_or(f32::INFINITY, |c| c + (best_score - s)), a, pose)
            })
            .collect();
        let (_, asset, pose) = *fits
            .iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("the best candidate is always tried");
        let score = candidates
            .iter()
            .find(|(_, a)| a.meta.id == asset.meta.id)
            .map_or(best_score, |(s, _)| *s);
        t_rotation += pose.rotation_s;
        t_fit += pose.fit_s;
        let Pose {
            yaw,
            translation,
            scale,
            template,
            visual_yaw,
            obb_used,
            fit_cost,
            fitted,
            ..
        } = pose;
        let extent = Vec3::from(asset.extent_m);
        let rotation = Quat::from_rotation_z(yaw);
        if obs.relation == Relation::Ceiling && fitted {
            ceiling = ceiling.max(translation.z + extent.z * scale.z);
        }
        let id = object_id(obs.instance);
        let placed = PlacedObject {
            id: id.clone(),
            asset_id: asset.meta.id.clone(),
            category: asset.meta.category.clone(),
            rotation,
            translation,
            scale,
            parent: obs.parent.map(object_id),
            relation: obs.relation,
            subspace: None,
        };
        // The box of what the camera saw of a wardrobe or a fridge is its front; the fitted shape
        // reaches back to the wall it stands against.
        let wall = match obs.wall {
            None if fitted && obs.relation == Relation::Floor => wall_behind(&placed.obb(extent), &analysis.room.walls),
            seen => seen,
        };
        objects.push(placed);
        edges.push(GraphEdge {
            child: id.clone(),
            parent: obs.parent.map(object_id),
            relation: obs.relation,
            wall,
        });
        if let (Some(w), Relation::Floor) = (wall, obs.relation) {
            against.push((id, w));
        }
        choices.push(ObjectChoice {
            instance: obs.instance,
            asset_id: asset.meta.id.clone(),
            retrieval_score: score,
            template,
            visual_yaw,
            obb_used,
            fit_cost,
        });
        members.push(groups::Member {
            obs: obs.clone(),
            features,
            candidates,
            fitted: fits,
        });
    }
    // One object in two masks (an occluder cut it): both fit the same asset in the same place.
    let pixels: HashMap<String, usize> = analysis
        .objects
        .iter()
        .map(|o| (object_id(o.instance), o.pixels))
        .collect();
    for (dropped, kept) in duplicates(&objects, index, &pixels) {
        provenance.violations.push(format!(
            "{dropped}: dropped: the same object as {kept} (one object in two masks?)"
        ));
        objects.retain(|o| o.id != dropped);
        edges.retain(|e| e.child != dropped);
        against.retain(|(id, _)| *id != dropped);
        choices.retain(|c| object_id(c.instance) != dropped);
        for o in objects
            .iter_mut()
            .filter(|o| o.parent.as_deref() == Some(dropped.as_str()))
        {
            o.parent = Some(kept.clone());
        }
        for e in edges
            .iter_mut()
            .filter(|e| e.parent.as_deref() == Some(dropped.as_str()))
        {
            e.parent = Some(kept.clone());
        }
    }
    let groups = if options.groups {
        groups::share(&pose_context, &members, &mut objects, &mut choices, &options.group)
    } else {
        Vec::new()
    };
    let ms = |s: f64| (s * 1e3 * 1000.0).round() / 1000.0;
    provenance.stage_timings_ms.insert("features".into(), ms(t_features));
    provenance.stage_timings_ms.insert("retrieval".into(), ms(t_retrieval));
    provenance.stage_timings_ms.insert("rotation".into(), ms(t_rotation));
    provenance.stage_timings_ms.insert("depth_fit".into(), ms(t_fit));
    provenance
        .stage_timings_ms
        .insert("reconstruct_total".into(), ms(start.elapsed().as_secs_f64()));
    provenance
        .backends
        .insert("features".into(), index.manifest.extractor.clone());
    let layout = Layout {
        version: LAYOUT_VERSION,
        room: imaginarium_shared::layout::Room {
            ceiling_height: ceiling,
            ..analysis.room.clone()
        },
        camera: CameraRecord {
            intrinsics: o.intrinsics,
            pose: analysis.camera,
        },
        objects,
        scene_graph: SceneGraph {
            edges,
            against_wall: against,
            groups,
        },
        provenance,
    };
    Ok((layout, choices))
}

/// What the pose estimate of one asset needs besides the object and the asset.
struct PoseContext<'a> {
    index: &'a AssetIndex,
    shapes: &'a ShapeCache,
    options: &'a ReconstructOptions,
    analysis: &'a SceneAnalysis,
    depth_view: &'a DepthView<'a>,
    templates_views: &'a [imaginarium_indexer::index::views::View],
}

/// One asset's pose for one object, how it was decided and what it cost.
#[derive(Debug, Clone, Copy)]
struct Pose {
    yaw: f32,
    translation: Vec3,
    scale: Vec3,
    template: usize,
    visual_yaw: f32,
    obb_used: bool,
    fit_cost: Option<f32>,
    /// Translation and scale come from the depth fit (not the box).
    fitted: bool,
    rotation_s: f64,
    fit_s: f64,
}

fn surface_fit_possible(options: &ReconstructOptions, obs: &ObservedObject) -> bool {
    options.depth_fit && obs.points.len() >= MIN_FIT_POINTS
}

/// Rotation coarse to fine (templates, optional homography, OBB faces), then the depth fit where
/// it can run; translation and scale from the fit or the box.
fn estimate_pose(ctx: &PoseContext, obs: &ObservedObject, features: &ViewFeatures, asset: &AssetRecord) -> Pose {
    let PoseContext {
        index,
        shapes,
        options,
        analysis,
        depth_view,
        templates_views,
    } = *ctx;
    let t = Instant::now();
    let templates = index.templates(&asset.meta.id).unwrap_or(&[]);
    let mut ranked: Vec<(usize, f32)> = templates
        .iter()
        .enumerate()
        .filter(|(_, g)| g.len() == features.grid.len())
        .map(|(i, g)| (i, dot(g, &features.grid)))
        .collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
    let top = &ranked[..ranked.len().min(options.top_templates.max(1))];
    let shape = GridShape {
        side: index.manifest.grid_shape[0],
        channels: index.manifest.grid_shape[2],
    };
    let candidates: Vec<usize> = if options.use_homography {
        fine_select(
            &features.grid,
            templates,
            top,
            shape,
            options.fine_candidates.max(1),
            u64::from(obs.instance),
        )
    } else {
        top.iter().take(1).map(|r| r.0).collect()
    };
    // Templates look straight at the asset's centre; an object off the optical axis is seen
    // along the ray from the camera to it, so the matched view turns into a rotation through a
    // virtual camera on that ray, not through the real camera's axis.
    let virtual_camera = look_rotation(obs.obb.center - analysis.camera.position);
    let yaw_of_template = |t: usize| {
        templates_views
            .get(t)
            .map(|v| yaw_of(virtual_camera * v.rotation.inverse()))
            .unwrap_or(0.0)
    };
    let template = candidates.first().copied().unwrap_or(0);
    let visual_yaw = yaw_of_template(template);
    let obb_yaw = yaw_of(obs.obb.rotation);
    // The OBB step: the candidate closest to one of the box's vertical faces, if within τ.
    let (gap, face_yaw) = candidates
        .iter()
        .map(|&t| nearest_face(yaw_of_template(t), obb_yaw))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f32::INFINITY, visual_yaw));
    let obb_used = options.use_obb && gap < options.tau;
    let mut yaw = if obb_used { face_yaw } else { visual_yaw };
    let rotation_s = t.elapsed().as_secs_f64();

    let extent = Vec3::from(asset.extent_m);
    let strategy = asset.meta.scaling_strategy;
    let (lo, hi) = obs.obb.z_range();
    let bottom = |scale: Vec3| match obs.relation {
        Relation::Floor => 0.0,
        Relation::Ceiling => hi - extent.z * scale.z,
        _ => lo,
    };
    let mut fit_cost = None;
    // Translation and scale, where the depth fit sets them.
    let mut fitted: Option<(Vec3, Vec3)> = None;
    let mut fit_s = 0.0;
    let surface = surface_fit_possible(options, obs)
        .then(|| shapes.surface(&asset.meta.id))
        .flatten();
    if let Some(surface) = surface {
        let t = Instant::now();
        // Starts: every coarse template's yaw and, with the OBB step, the box's four faces.
        let mut starts: Vec<f32> = Vec::new();
        let faces = (0..4).map(|k| obb_yaw + k as f32 * std::f32::consts::FRAC_PI_2);
        for y in top
            .iter()
            .map(|r| yaw_of_template(r.0))
            .chain(faces.filter(|_| options.use_obb))
        {
            if starts.iter().all(|s| angle_between(*s, y).abs() > 8f32.to_radians()) {
                starts.push(y);
            }
        }
        // Appearance near a yaw: the best template seen from within 20° of it, between the
        // median template (0) and the best one (1).
        let (best_sim, median_sim) = (
            ranked.first().map_or(0.0, |r| r.1),
            ranked.get(ranked.len() / 2).map_or(0.0, |r| r.1),
        );
        let seen_from: Vec<(f32, f32)> = ranked.iter().map(|&(t, sim)| (yaw_of_template(t), sim)).collect();
        let appearance = |y: f32| {
            let near = seen_from
                .iter()
                .filter(|(yaw, _)| angle_between(*yaw, y).abs() < 20f32.to_radians())
                .map(|(_, sim)| *sim)
                .fold(f32::NEG_INFINITY, f32::max);
            ((near - median_sim) / (best_sim - median_sim).max(1e-6)).clamp(0.0, 1.0)
        };
        // The fit starts at the asset's own size with its bottom where the box's is (the
        // paper's box-fitted scale shrinks the asset to the part the camera saw; a pendant
        // lamp's thin cord is not in the box at all).
        let model = FitModel {
            surface: &surface,
            scale: Vec3::ONE,
            scale_groups: Some(scale_groups(strategy)),
            prior_scale: Vec3::ONE,
            on_floor: obs.relation == Relation::Floor,
        };
        let start = obs
            .obb
            .center
            .with_z(if obs.relation == Relation::Floor { 0.0 } else { lo });
        // Wall furniture pays for showing the camera its back (+Y).
        let back_weight = if asset.meta.align_to_wall && obs.relation == Relation::Floor {
            options.wall_furniture_back
        } else {
            0.0
        };
        let best = starts
            .iter()
            .map(|&y0| {
                let fit = fit_pose(&obs.points, &model, depth_view, obs.mask, y0, start);
                let c = fit.cost()
                    + implausible_scale(fit.scale)
                    + options.fit_appearance * (1.0 - appearance(fit.yaw))
                    + back_weight * back_toward(fit.yaw, fit.translation, analysis.camera.position);
                (c, fit)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((cost, fit)) = best {
            let polished = polish(&obs.points, &model, depth_view, obs.mask, fit);
            let cost = cost - fit.cost() + polished.cost();
            let fit = polished;
            yaw = fit.yaw;
            fit_cost = Some(cost);
            // A shape unlike the object's (another variant of its category) still tells which
            // way it faces, but where its parts sit says little about where the object is.
            if fit.unexplained <= options.fit_max_unexplained && implausible_scale(fit.scale) < 0.5 {
                fitted = Some((fit.translation, fit.scale));
            }
        }
        fit_s = t.elapsed().as_secs_f64();
    }

    let (translation, scale) = fitted.unwrap_or_else(|| {
        let scale = fit_scale(&obs.obb, yaw, extent, strategy);
        (obs.obb.center.with_z(bottom(scale)), scale)
    });
    Pose {
        yaw,
        translation,
        scale,
        template,
        visual_yaw,
        obb_used,
        fit_cost,
        fitted: fitted.is_some(),
        rotation_s,
        fit_s,
    }
}

/// A box this many times as long as the longest asset of its category holds more than one object.
const MERGED_LENGTH: f32 = 1.7;

/// Longest horizontal side of a size.
fn footprint_length(size: Vec3) -> f32 {
    size.x.max(size.y)
}

/// The two objects a mask holds where a segmenter merged two touching instances of one category:
/// the mask's box is far longer than any asset of the category, and its points fall into two
/// groups along the box's long side each the size of such an asset. The first part keeps the
/// instance id, the second gets `new_instance`; both keep the mask's id for the depth checks.
pub fn split_merged(
    obs: &ObservedObject,
    best: &AssetRecord,
    index: &AssetIndex,
    new_instance: u32,
) -> Option<(ObservedObject, ObservedObject)> {
    let longest = index
        .assets
        .iter()
        .filter(|a| a.meta.category == best.meta.category)
        .map(|a| footprint_length(Vec3::from(a.extent_m)))
        .fold(0.0f32, f32::max);
    if longest <= 0.0
        || footprint_length(obs.obb.size()) < MERGED_LENGTH * longest
        || obs.points.len() < 2 * MIN_FIT_POINTS
    {
        return None;
    }
    // Two means along the box's long horizontal axis, started at its ends.
    let axes = glam::Mat3::from_quat(obs.obb.rotation);
    let along = if obs.obb.half_extents.x >= obs.obb.half_extents.y {
        axes.x_axis
    } else {
        axes.y_axis
    };
    let t: Vec<f32> = obs.points.iter().map(|p| (*p - obs.obb.center).dot(along)).collect();
    let (mut a, mut b) = (
        t.iter().copied().fold(f32::INFINITY, f32::min),
        t.iter().copied().fold(f32::NEG_INFINITY, f32::max),
    );
    for _ in 0..10 {
        let cut = 0.5 * (a + b);
        let mean = |f: &dyn Fn(f32) -> bool| {
            let v: Vec<f32> = t.iter().copied().filter(|x| f(*x)).collect();
            v.iter().sum::<f32>() / v.len().max(1) as f32
        };
        (a, b) = (mean(&|x| x < cut), mean(&|x| x >= cut));
    }
    let cut = 0.5 * (a + b);
    let part = |first: bool| -> Option<ObservedObject> {
        let pts: Vec<Vec3> = obs
            .points
            .iter()
            .zip(&t)
            .filter(|(_, x)| (**x < cut) == first)
            .map(|(p, _)| *p)
            .collect();
        if pts.len() < MIN_FIT_POINTS {
            return None;
        }
        let mut obb = Obb::fit_upright(&pts)?;
        let length = footprint_length(obb.size());
        if !(0.4 * longest..=1.3 * longest).contains(&length) {
            return None;
        }
        if obs.relation == Relation::Floor {
            let (_, hi) = obb.z_range();
            obb.center.z = 0.5 * hi;
            obb.half_extents.z = 0.5 * hi;
        }
        let share = pts.len() as f32 / obs.points.len() as f32;
        Some(ObservedObject {
            instance: if first { obs.instance } else { new_instance },
            obb,
            pixels: (obs.pixels as f32 * share) as usize,
            points: pts,
            ..obs.clone()
        })
    };
    Some((part(true)?, part(false)?))
}

/// Two placed objects of one category whose boxes overlap this much (intersection over union of
/// their world-axis bounds) are one object.
const DUPLICATE_IOU: f32 = 0.4;

/// Pairs (dropped, kept) of same-category objects placed on top of each other; the one with fewer
/// pixels goes.
fn duplicates(objects: &[PlacedObject], index: &AssetIndex, pixels: &HashMap<String, usize>) -> Vec<(String, String)> {
    let bounds: Vec<Option<(Vec3, Vec3)>> = objects
        .iter()
        .map(|o| {
            let extent = Vec3::from(index.asset(&o.asset_id)?.extent_m);
            let corners = o.obb(extent).corners();
            Some(
                corners
                    .iter()
                    .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), c| {
                        (lo.min(*c), hi.max(*c))
                    }),
            )
        })
        .collect();
    let volume = |lo: Vec3, hi: Vec3| (hi - lo).max(Vec3::ZERO).element_product();
    let mut gone = std::collections::HashSet::new();
    let mut out = Vec::new();
    for i in 0..objects.len() {
        for j in i + 1..objects.len() {
            let (a, b) = (&objects[i], &objects[j]);
            if a.category != b.category || gone.contains(&i) || gone.contains(&j) {
                continue;
            }
            let (Some((alo, ahi)), Some((blo, bhi))) = (bounds[i], bounds[j]) else {
                continue;
            };
            let inter = volume(alo.max(blo), ahi.min(bhi));
            let union = volume(alo, ahi) + volume(blo, bhi) - inter;
            if union > 0.0 && inter / union > DUPLICATE_IOU {
                let size = |o: &PlacedObject| pixels.get(&o.id).copied().unwrap_or(0);
                let (drop, keep) = if size(a) >= size(b) { (j, i) } else { (i, j) };
                gone.insert(drop);
                out.push((objects[drop].id.clone(), objects[keep].id.clone()));
            }
        }
    }
    out
}

/// How implausible a fitted scale is against the asset's real size: 0 within ×1.5 either way,
/// rising to 1 at the clamp of the fit (×5 or ×0.2): a fit that needs an asset five times its
/// size explains the points with the wrong asset or the wrong pose.
fn implausible_scale(scale: Vec3) -> f32 {
    let log = (scale.x * scale.y * scale.z).max(1e-9).cbrt().ln().abs();
    ((log - 1.5f32.ln()) / (5f32.ln() - 1.5f32.ln())).clamp(0.0, 1.0)
}

/// Points within this distance of a room surface lie on it.
const ON_SURFACE_M: f32 = 0.025;
/// Share of an object's points that must lie on one floor or wall plane for its mask to be a patch
/// of that surface.
const ON_SURFACE_SHARE: f32 = 0.9;
/// Assets thinner than this (m) can lie flat on a surface.
const FLAT_M: f32 = 0.08;

/// The room surface (`floor` or `wall`) nearly all of an object's points lie on, if any.
fn lies_on_room_surface(obs: &ObservedObject, room: &imaginarium_shared::layout::Room) -> Option<&'static str> {
    let n = obs.points.len();
    if n < MIN_FIT_POINTS {
        return None;
    }
    let share =
        |f: &dyn Fn(Vec3) -> f32| obs.points.iter().filter(|p| f(**p).abs() < ON_SURFACE_M).count() as f32 / n as f32;
    if share(&|p| p.z) >= ON_SURFACE_SHARE {
        return Some("floor");
    }
    room.walls
        .iter()
        .any(|w| share(&|p| w.plane.signed_distance(p)) >= ON_SURFACE_SHARE)
        .then_some("wall")
}

/// Whether a retrieval class has assets thin enough to lie flat on a floor or hang flat on a wall.
fn flat_class(index: &AssetIndex, class: &str) -> bool {
    index
        .assets
        .iter()
        .filter(|a| a.meta.retrieval_class == class)
        .any(|a| a.extent_m.iter().copied().fold(f32::INFINITY, f32::min) < FLAT_M)
}

/// How squarely an asset at `at` turned by `yaw` shows its back (+Y) to a camera at `camera`, seen
/// from above: 1 back-on, 0 side-on or from the front.
fn back_toward(yaw: f32, at: Vec3, camera: Vec3) -> f32 {
    let to_camera = (camera - at).truncate().normalize_or_zero();
    glam::Vec2::from_angle(yaw).perp().dot(to_camera).max(0.0)
}

/// Each placed object's evidence on the depth's scale (see [`depth_scale`]): objects the image
/// does not cut off, standing on the floor or hung on a wall, with an asset at least 10 cm tall;
/// the height the box shows against the asset's.
pub fn height_evidence(
    o: &Observation,
    analysis: &SceneAnalysis,
    layout: &Layout,
    choices: &[ObjectChoice],
    index: &AssetIndex,
) -> Vec<depth_scale::HeightEvidence> {
    let score_of: HashMap<u32, f32> = choices.iter().map(|c| (c.instance, c.retrieval_score)).collect();
    let (w, h) = (o.width as usize, o.height as usize);
    let mut cut_off = std::collections::HashSet::new();
    for (i, &id) in o.instances.iter().enumerate() {
        let (x, y) = (i % w, i / w);
        if id != 0 && (x == 0 || y == 0 || x + 1 == w || y + 1 == h) {
            cut_off.insert(id);
        }
    }
    let placed: HashMap<&str, &PlacedObject> = layout.objects.iter().map(|p| (p.id.as_str(), p)).collect();
    let category_number: HashMap<&str, u32> = {
        let mut names: Vec<&str> = index.assets.iter().map(|a| a.meta.category.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        names.into_iter().zip(0..).collect()
    };
    // How much each category's asset heights vary (standard deviation of their logs).
    let mut logs_of: HashMap<&str, Vec<f32>> = HashMap::new();
    for a in index.assets.iter().filter(|a| a.extent_m[2] > 0.0) {
        logs_of
            .entry(a.meta.category.as_str())
            .or_default()
            .push(a.extent_m[2].ln());
    }
    let spread_of: HashMap<&str, f32> = logs_of
        .into_iter()
        .map(|(category, logs)| {
            let mean = logs.iter().sum::<f32>() / logs.len() as f32;
            let var = logs.iter().map(|l| (l - mean).powi(2)).sum::<f32>() / logs.len() as f32;
            (category, var.sqrt())
        })
        .collect();
    analysis
        .objects
        .iter()
        .filter(|obs| !cut_off.contains(&obs.mask) && obs.points.len() >= MIN_FIT_POINTS)
        .filter_map(|obs| {
            let asset = index.asset(&placed.get(object_id(obs.instance).as_str())?.asset_id)?;
            let real_m = asset.extent_m[2];
            let (lo, hi) = obs.obb.z_range();
            // Floor objects stand at 0, so their top is their height; the bottom of what stands
            // on another object hides behind its edge, what hangs from the ceiling has a cord.
            let observed_m = match obs.relation {
                Relation::Floor => hi,
                Relation::Wall => hi - lo,
                Relation::On | Relation::Inside | Relation::Ceiling => return None,
            };
            (real_m >= 0.1).then(|| depth_scale::HeightEvidence {
                observed_m,
                real_m,
                depth_m: analysis.camera.world_to_camera(obs.obb.center).z,
                category_spread: spread_of.get(asset.meta.category.as_str()).copied().unwrap_or(0.0),
                category: category_number[asset.meta.category.as_str()],
                retrieval_score: score_of.get(&obs.instance).copied().unwrap_or(0.0),
            })
        })
        .collect()
}

/// The observation with its depth corrected: `(d − shift) / scale`, unknown depth left unknown.
pub fn corrected_depth(o: &Observation, c: &imaginarium_shared::layout::DepthCorrection) -> Observation {
    let mut out = o.clone();
    for d in out.depth.iter_mut().filter(|d| **d > 0.0) {
        let v = (*d - c.shift_m) / c.scale;
        *d = if v > 0.0 && v.is_finite() { v } else { 0.0 };
    }
    out
}

/// Observed objects by instance, for callers matching layouts back to masks.
pub fn by_instance(analysis: &SceneAnalysis) -> HashMap<u32, &ObservedObject> {
    analysis.objects.iter().map(|o| (o.instance, o)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backs_toward_the_camera_by_hand() {
        let camera = Vec3::new(0.0, 5.0, 1.5);
        // Unturned, the back (+Y) faces a camera on +Y.
        assert!((back_toward(0.0, Vec3::ZERO, camera) - 1.0).abs() < 1e-6);
        // Turned half round, the camera sees the front.
        assert_eq!(back_toward(std::f32::consts::PI, Vec3::ZERO, camera), 0.0);
        // A quarter turn shows a side; 45° shows the back at cos 45°.
        assert!(back_toward(std::f32::consts::FRAC_PI_2, Vec3::ZERO, camera) < 1e-6);
        assert!((back_toward(std::f32::consts::FRAC_PI_4, Vec3::ZERO, camera) - 0.5f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn faces_and_aspects_by_hand() {
        // Faces of a box at yaw 1.6 lie every quarter turn; the nearest to 0.1 is 1.6 − π/2 ≈ 0.029.
        let (gap, face) = nearest_face(0.1, 1.6);
        let wrapped = (face - (1.6 - std::f32::consts::FRAC_PI_2)).rem_euclid(std::f32::consts::TAU);
        assert!(!(1e-4..=std::f32::consts::TAU - 1e-4).contains(&wrapped), "{face}");
        assert!(
            (gap - (0.1 - (1.6 - std::f32::consts::FRAC_PI_2))).abs() < 1e-4,
            "{gap}"
        );
        assert!(aspect_difference(Vec3::new(2.0, 1.0, 1.0), Vec3::new(1.0, 2.0, 1.0)) < 1e-6);
        assert!((aspect_difference(Vec3::new(2.0, 1.0, 1.0), Vec3::new(1.0, 1.0, 1.0)) - 1.0).abs() < 1e-6);
    }
}
