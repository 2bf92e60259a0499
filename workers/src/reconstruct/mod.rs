//! From the analysed scene to library assets (paper §3.3, App. A.1.2–A.1.3). This module only
//! orchestrates, per object: [`retrieval`] (the class's assets by feature similarity minus α·ΔS),
//! [`pose`] (templates → homography → box faces → depth fit), placement and [`scale`]; then the
//! segmenter's mistakes the scene reveals ([`masks`]) and the [`groups`] of repeated objects.
//! [`depth_scale`] measures the depth's scale from the placed assets' real heights before the
//! fit; [`scene_scale`] what is left of it from the fitted scales after.

pub mod depth_scale;
mod groups;
mod masks;
mod pose;
mod retrieval;
mod scale;
pub mod scene_scale;
pub mod silhouette;

use std::collections::HashMap;
use std::time::Instant;

use glam::{Quat, Vec3};
use imaginarium_indexer::features::{ViewInput, normals_from_depth};
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::ViewSet;
use imaginarium_shared::layout::{
    CameraRecord, GraphEdge, LAYOUT_VERSION, Layout, PlacedObject, Provenance, Relation, SceneGraph,
};
use imaginarium_shared::timings::Stage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::analysis::{ObservedObject, SceneAnalysis, wall_behind};
use crate::guide::Observation;
use crate::shapes::ShapeCache;
use crate::{PipelineError, Result};
pub use depth_scale::{corrected_depth, height_evidence};
pub use groups::GroupOptions;
pub use masks::split_merged;
use masks::{duplicates, flat_class, lies_on_room_surface};
pub use pose::fit;
use pose::fit::DepthView;
pub use pose::{GridShape, fine_select};
use pose::{Pose, PoseContext, estimate_pose, surface_fit_possible};
pub use scale::fit_scale;
pub use scene_scale::SceneScale;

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
    /// Grow object masks over the unlabelled rim a segmenter left where its depth continues the
    /// mask's, before anything else reads them (see [`crate::analysis::mask_gaps`]).
    #[serde(default = "yes")]
    pub reclaim_mask_gaps: bool,
    /// After the fit, rescale the whole layout where the depth-fitted assets agree on a common
    /// size factor (see [`scene_scale`]): by default only where the depth is a model's estimate.
    #[serde(default)]
    pub scene_scale: SceneScale,
    /// Let repeated objects of one category that look alike share one asset and the medoid of
    /// their scales (see [`groups`]).
    pub groups: bool,
    pub group: GroupOptions,
}

fn yes() -> bool {
    true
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
            reclaim_mask_gaps: true,
            scene_scale: SceneScale::WhereEstimated,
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
    /// Translation and scale came from the depth fit (not the box).
    #[serde(default)]
    pub fitted: bool,
    /// Pixels of the object's mask (of its part, for a split mask).
    #[serde(default)]
    pub pixels: usize,
}

pub fn object_id(instance: u32) -> String {
    format!("obj_{instance:03}")
}

/// Every object of the analysed scene placed as a library asset: retrieval, pose, placement and
/// scale per object ([`place_object`]), one object in two masks dropped, then the groups of
/// repeated objects decided together. Timed per part into the provenance.
pub fn reconstruct(
    o: &Observation,
    analysis: &SceneAnalysis,
    index: &AssetIndex,
    shapes: &ShapeCache,
    options: &ReconstructOptions,
    provenance: Provenance,
) -> Result<(Layout, Vec<ObjectChoice>)> {
    let start = Instant::now();
    let k = &o.intrinsics;
    let scene = Scene {
        o,
        analysis,
        index,
        options,
        normals: normals_from_depth(&o.depth, o.width, o.height, [k.fx, k.fy, k.cx, k.cy]),
        class_of: index
            .assets
            .iter()
            .map(|a| (a.meta.category.as_str(), a.meta.retrieval_class.as_str()))
            .collect(),
    };
    let templates_views = index.views(ViewSet::Pose162);
    let mut provenance = provenance;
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
    provenance.violations.extend(scene_warnings(analysis));
    // Objects are placed in parallel, each on its own (what one object's pose needs from the
    // scene is read-only), and settled in the analysis's order, so the layout is the one a single
    // thread would make.
    let first_free = o
        .instances
        .iter()
        .copied()
        .chain(analysis.objects.iter().map(|a| a.instance))
        .max()
        .unwrap_or(0)
        + 1;
    let mut settled = Settled {
        objects: Assembly::default(),
        times: PartTimes::default(),
        // A ceiling the camera did not see sits on the tops of ceiling-hung objects; fitted
        // whole, they reach higher than their boxes did.
        ceiling: analysis.room.ceiling_height,
        next_instance: first_free,
        violations: std::mem::take(&mut provenance.violations),
    };
    for outcome in place_all(&scene, &pose_context, &analysis.objects) {
        settled.settle(&scene, &pose_context, outcome)?;
    }
    let Settled {
        objects: mut scene_objects,
        times,
        ceiling,
        violations,
        ..
    } = settled;
    provenance.violations = violations;
    drop_duplicates(&mut scene_objects, analysis, index, &mut provenance.violations);
    let Assembly {
        mut objects,
        mut choices,
        members,
        edges,
        against,
    } = scene_objects;
    let groups = if options.groups {
        groups::share(&pose_context, &members, &mut objects, &mut choices, &options.group)
    } else {
        Vec::new()
    };
    let timings = &mut provenance.stage_timings_ms;
    for (stage, seconds) in [
        (Stage::Features, times.features),
        (Stage::Retrieval, times.retrieval),
        (Stage::Rotation, times.rotation),
        (Stage::DepthFit, times.fit),
    ] {
        timings.insert_ms(stage, seconds * 1e3);
    }
    timings.record(Stage::ReconstructTotal, start);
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

/// The scene-wide inputs of placing one object.
struct Scene<'a> {
    o: &'a Observation,
    analysis: &'a SceneAnalysis,
    index: &'a AssetIndex,
    options: &'a ReconstructOptions,
    /// Camera-space normals of the guide's depth, for the feature extractor.
    normals: Vec<Vec3>,
    /// Each category's retrieval class.
    class_of: HashMap<&'a str, &'a str>,
}

/// Seconds spent per part of reconstruction, summed over the scene's objects (placed in parallel,
/// so the sum is thread time and may exceed the scene's wall time).
#[derive(Debug, Default)]
struct PartTimes {
    features: f64,
    retrieval: f64,
    rotation: f64,
    fit: f64,
}

impl PartTimes {
    fn add(&mut self, other: &PartTimes) {
        self.features += other.features;
        self.retrieval += other.retrieval;
        self.rotation += other.rotation;
        self.fit += other.fit;
    }
}

/// The instance id of a split mask's second part until the scene numbers it.
const UNNUMBERED: u32 = u32::MAX;

/// One object's placement, with the reasons it gave and the time its parts took.
struct Outcome<'a> {
    step: Result<Step<'a>>,
    violations: Vec<String>,
    times: PartTimes,
}

/// Each object placed on its own, in parallel; the outcomes in the objects' order.
fn place_all<'a>(scene: &Scene<'a>, pose_context: &PoseContext<'_>, objects: &[ObservedObject]) -> Vec<Outcome<'a>> {
    objects
        .par_iter()
        .map(|obs| {
            let (mut violations, mut times) = (Vec::new(), PartTimes::default());
            let step = place_object(scene, pose_context, obs, &mut violations, &mut times);
            Outcome {
                step,
                violations,
                times,
            }
        })
        .collect()
}

/// The scene's placed objects so far, and what settling the next needs: the next free instance
/// id (a split mask's second part takes it) and the ceiling the fitted objects reach.
struct Settled<'a> {
    objects: Assembly<'a>,
    times: PartTimes,
    ceiling: f32,
    next_instance: u32,
    violations: Vec<String>,
}

impl<'a> Settled<'a> {
    /// Adds one object's outcome, in the analysis's order. A mask that held two objects has its
    /// second part numbered, and both parts are placed and settled in turn — the first and all
    /// that comes of it before the second, as one thread working down the list would.
    fn settle(&mut self, scene: &Scene<'a>, pose_context: &PoseContext<'_>, outcome: Outcome<'a>) -> Result<()> {
        self.violations.extend(outcome.violations);
        self.times.add(&outcome.times);
        match outcome.step? {
            Step::Dropped => {}
            Step::Split(a, mut b) => {
                b.instance = self.next_instance;
                self.next_instance += 1;
                self.violations.push(format!(
                    "{}: its mask holds two '{}' side by side; placed as {} and {}",
                    object_id(a.instance),
                    a.category,
                    object_id(a.instance),
                    object_id(b.instance)
                ));
                for part in place_all(scene, pose_context, &[a, b]) {
                    self.settle(scene, pose_context, part)?;
                }
            }
            Step::Placed(placed) => {
                if let Some(top) = placed.reaches {
                    self.ceiling = self.ceiling.max(top);
                }
                self.objects.add(*placed);
            }
        }
        Ok(())
    }
}

/// What became of one observed object.
#[allow(clippy::large_enum_variant)] // one per object, taken apart at once; no need to box the split
enum Step<'a> {
    Placed(Box<Placed<'a>>),
    /// Left out, with the reason in the violations.
    Dropped,
    /// Its mask held two objects: these two, to place instead.
    Split(ObservedObject, ObservedObject),
}

/// One placed object with its scene-graph entries and how it was decided.
struct Placed<'a> {
    object: PlacedObject,
    edge: GraphEdge,
    /// The wall a floor object stands against.
    against: Option<(String, usize)>,
    choice: ObjectChoice,
    member: groups::Member<'a>,
    /// How high a fitted ceiling-hung object reaches (the ceiling is at least there).
    reaches: Option<f32>,
}

/// The placed objects of a scene so far, in placement order.
#[derive(Default)]
struct Assembly<'a> {
    objects: Vec<PlacedObject>,
    choices: Vec<ObjectChoice>,
    members: Vec<groups::Member<'a>>,
    edges: Vec<GraphEdge>,
    against: Vec<(String, usize)>,
}

impl<'a> Assembly<'a> {
    fn add(&mut self, p: Placed<'a>) {
        self.objects.push(p.object);
        self.edges.push(p.edge);
        self.against.extend(p.against);
        self.choices.push(p.choice);
        self.members.push(p.member);
    }
}

/// What is wrong with the scene as a whole, in words.
fn scene_warnings(analysis: &SceneAnalysis) -> Vec<String> {
    let mut warnings = Vec::new();
    if analysis.objects.is_empty() {
        warnings.push("no object in the guide: every mask pixel is 0, a room surface, or too small to fit".into());
    }
    if !(0.2..=10.0).contains(&analysis.camera.position.z) {
        warnings.push(format!(
            "the camera stands {:.2} m above the floor the depth shows; is the depth in metres (16-bit PNG: millimetres)?",
            analysis.camera.position.z
        ));
    }
    warnings
}

/// One observed object as a library asset: its features, the retrieval candidates, and the pose of
/// the best few (with the depth fit, the one whose shape explains the object best, less its
/// retrieval deficit, wins). A mask on a bare room surface is dropped (the reason in
/// `violations`) and a mask holding two objects comes back as its two parts.
fn place_object<'a>(
    scene: &Scene<'a>,
    pose_context: &PoseContext<'_>,
    obs: &ObservedObject,
    violations: &mut Vec<String>,
    times: &mut PartTimes,
) -> Result<Step<'a>> {
    let Scene {
        o,
        analysis,
        index,
        options,
        ..
    } = *scene;
    // A label the catalog does not use (an open-vocabulary detector's "couch", "object"):
    // retrieval looks in every class and the appearance decides.
    let class = scene.class_of.get(obs.category.as_str()).copied();
    if class.is_none() {
        violations.push(format!(
            "{}: label '{}' is no category of the index; retrieved by appearance from every class",
            object_id(obs.instance),
            obs.category
        ));
    }
    if let Some(surface) = lies_on_room_surface(obs, &analysis.room) {
        // A mask whose depth is a patch of floor or wall holds no object unless the object is
        // flat (a rug, a picture); which it is, retrieval tells below.
        if !class.is_some_and(|c| flat_class(index, c)) {
            violations.push(format!(
                "{}: dropped: its depth lies on the {surface}, no '{}' is that flat (a false detection?)",
                object_id(obs.instance),
                obs.category
            ));
            return Ok(Step::Dropped);
        }
    }
    let t = Instant::now();
    let mask: Vec<bool> = o.instances.iter().map(|&i| i == obs.mask).collect();
    let view = ViewInput {
        width: o.width,
        height: o.height,
        rgba: &o.rgba,
        depth: &o.depth,
        normals: &scene.normals,
        mask: &mask,
        focal_px: o.intrinsics.fx,
    };
    let features = index
        .extractor()
        .extract(&view)
        .map_err(|e| PipelineError::Other(format!("{}: {e}", object_id(obs.instance))))?;
    times.features += t.elapsed().as_secs_f64();

    let t = Instant::now();
    let candidates = retrieval::candidates(index, &features.global, obs, class, options.alpha);
    let Some(&(best_score, _)) = candidates.first() else {
        violations.push(format!(
            "{}: retrieval found nothing in class '{}'",
            object_id(obs.instance),
            class.unwrap_or("any")
        ));
        return Ok(Step::Dropped);
    };
    times.retrieval += t.elapsed().as_secs_f64();
    // The second part is numbered when the scene settles it (`Settled::settle`).
    if let Some((a, b)) = split_merged(obs, candidates[0].1, index, UNNUMBERED) {
        return Ok(Step::Split(a, b));
    }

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
            let pose = estimate_pose(pose_context, obs, &features, a);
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
    times.rotation += pose.rotation_s;
    times.fit += pose.fit_s;
    let extent = Vec3::from(asset.extent_m);
    let reaches =
        (obs.relation == Relation::Ceiling && pose.fitted).then_some(pose.translation.z + extent.z * pose.scale.z);
    let id = object_id(obs.instance);
    let object = PlacedObject {
        id: id.clone(),
        asset_id: asset.meta.id.clone(),
        category: asset.meta.category.clone(),
        rotation: Quat::from_rotation_z(pose.yaw),
        translation: pose.translation,
        scale: pose.scale,
        parent: obs.parent.map(object_id),
        relation: obs.relation,
        subspace: None,
    };
    // The box of what the camera saw of a wardrobe or a fridge is its front; the fitted shape
    // reaches back to the wall it stands against.
    let wall = match obs.wall {
        None if pose.fitted && obs.relation == Relation::Floor => {
            wall_behind(&object.obb(extent), &analysis.room.walls)
        }
        seen => seen,
    };
    Ok(Step::Placed(Box::new(Placed {
        object,
        edge: GraphEdge {
            child: id.clone(),
            parent: obs.parent.map(object_id),
            relation: obs.relation,
            wall,
        },
        against: wall.filter(|_| obs.relation == Relation::Floor).map(|w| (id, w)),
        choice: ObjectChoice {
            instance: obs.instance,
            asset_id: asset.meta.id.clone(),
            retrieval_score: score,
            template: pose.template,
            visual_yaw: pose.visual_yaw,
            obb_used: pose.obb_used,
            fit_cost: pose.fit_cost,
            fitted: pose.fitted,
            pixels: obs.pixels,
        },
        member: groups::Member {
            obs: obs.clone(),
            features,
            candidates,
            fitted: fits,
        },
        reaches,
    })))
}

/// One object in two masks (an occluder cut it): both fit the same asset in the same place; the
/// one with fewer pixels goes, and its children move to the one kept.
fn drop_duplicates(
    scene: &mut Assembly<'_>,
    analysis: &SceneAnalysis,
    index: &AssetIndex,
    violations: &mut Vec<String>,
) {
    let pixels: HashMap<String, usize> = analysis
        .objects
        .iter()
        .map(|o| (object_id(o.instance), o.pixels))
        .collect();
    for (dropped, kept) in duplicates(&scene.objects, index, &pixels) {
        violations.push(format!(
            "{dropped}: dropped: the same object as {kept} (one object in two masks?)"
        ));
        scene.objects.retain(|o| o.id != dropped);
        scene.edges.retain(|e| e.child != dropped);
        scene.against.retain(|(id, _)| *id != dropped);
        scene.choices.retain(|c| object_id(c.instance) != dropped);
        for o in scene
            .objects
            .iter_mut()
            .filter(|o| o.parent.as_deref() == Some(dropped.as_str()))
        {
            o.parent = Some(kept.clone());
        }
        for e in scene
            .edges
            .iter_mut()
            .filter(|e| e.parent.as_deref() == Some(dropped.as_str()))
        {
            e.parent = Some(kept.clone());
        }
    }
}

/// Observed objects by instance, for callers matching layouts back to masks.
pub fn by_instance(analysis: &SceneAnalysis) -> HashMap<u32, &ObservedObject> {
    analysis.objects.iter().map(|o| (o.instance, o)).collect()
}
