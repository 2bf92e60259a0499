//! The paper's fidelity metrics for a reconstructed layout against the true one:
//! object recovery, category preservation, rotation AUC@60° (geodesic, modulo symmetry),
//! translation AUC@0.5 m and scene-graph accuracy, for primary and secondary objects; and, in
//! [`harness`], the evaluation that runs a pipeline on procedural scenes and fills the tables.

pub mod harness;

use glam::Quat;
use imaginarium_shared::asset::Symmetry;
use imaginarium_shared::geometry::linalg::median;
use imaginarium_shared::geometry::rotation::symmetric_geodesic_angle;
use imaginarium_shared::layout::{Layout, Relation};
use serde::Serialize;

use crate::reconstruct::object_id;

/// One true object and how well it came back.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectScore {
    /// The true object's id, its asset, and the asset the estimate chose for it.
    pub object: String,
    pub asset_id: String,
    pub estimated_asset_id: Option<String>,
    pub relation: Relation,
    pub category: String,
    /// Floor-, wall- or ceiling-supported.
    pub primary: bool,
    pub recovered: bool,
    pub category_ok: bool,
    /// Degrees; infinite when not recovered.
    pub rotation_error: f32,
    /// Metres; infinite when not recovered.
    pub translation_error: f32,
    /// Estimate − truth in the true world frame (m), and the estimate's scale: where an error lies.
    pub translation_offset: Option<[f32; 3]>,
    pub scale: Option<[f32; 3]>,
    /// The true object's distance from the camera and the part of the offset along that ray
    /// (m, + farther): what a depth error moves, as against what a mask or a fit moves.
    pub distance_m: f32,
    pub range_offset_m: Option<f32>,
    pub relation_ok: bool,
}

/// Scores every true object. The estimate lives in its own world frame (built on the floor it
/// found); both frames share the guide camera, so `T = T_true_camera · T_est_camera⁻¹` maps one
/// onto the other — the evaluation may use the true camera, the pipeline never sees it.
/// Objects with fewer guide pixels than this are not in the picture and are not scored.
pub const MIN_VISIBLE_PIXELS: usize = 100;
/// Farthest an estimate without a true object's id may be from the true object it stands for.
pub const MATCH_RADIUS_M: f32 = 0.5;

/// Scores every true object the guide shows (`shown(i)` for true object `i`; callers usually ask
/// for at least [`MIN_VISIBLE_PIXELS`] pixels).
pub fn score_layout(
    truth: &Layout,
    estimate: &Layout,
    shown: impl Fn(usize) -> bool,
    symmetry: impl Fn(&str) -> Symmetry,
) -> Vec<ObjectScore> {
    let align_rot: Quat = truth.camera.pose.rotation * estimate.camera.pose.rotation.inverse();
    let align = |p: glam::Vec3| {
        truth
            .camera
            .pose
            .camera_to_world(estimate.camera.pose.world_to_camera(p))
    };
    // Estimates match true objects by mask id; an estimate of no true object's id (a part split
    // off a mask, a mask the segmenter added) stands for the nearest unmatched true object of its
    // category within [`MATCH_RADIUS_M`], as a position-based evaluation would count it.
    let mut matched: Vec<Option<&imaginarium_shared::layout::PlacedObject>> = truth
        .objects
        .iter()
        .enumerate()
        .map(|(i, _)| estimate.objects.iter().find(|o| o.id == object_id(i as u32 + 1)))
        .collect();
    let truth_ids: std::collections::HashSet<String> =
        (0..truth.objects.len()).map(|i| object_id(i as u32 + 1)).collect();
    let mut extra: Vec<&imaginarium_shared::layout::PlacedObject> =
        estimate.objects.iter().filter(|o| !truth_ids.contains(&o.id)).collect();
    for (i, t) in truth.objects.iter().enumerate() {
        if matched[i].is_some() || !shown(i) {
            continue;
        }
        let nearest = extra
            .iter()
            .enumerate()
            .filter(|(_, e)| e.category == t.category)
            .map(|(k, e)| (k, (align(e.translation) - t.translation).length()))
            .filter(|&(_, d)| d < MATCH_RADIUS_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = nearest {
            matched[i] = Some(extra.remove(k));
        }
    }
    truth
        .objects
        .iter()
        .enumerate()
        .filter(|(i, _)| shown(*i))
        .map(|(i, t)| {
            let primary = matches!(t.relation, Relation::Floor | Relation::Wall | Relation::Ceiling);
            let est = matched[i];
            let ray = t.translation - truth.camera.pose.position;
            match est {
                None => ObjectScore {
                    object: t.id.clone(),
                    asset_id: t.asset_id.clone(),
                    estimated_asset_id: None,
                    relation: t.relation,
                    category: t.category.clone(),
                    primary,
                    recovered: false,
                    category_ok: false,
                    rotation_error: f32::INFINITY,
                    translation_error: f32::INFINITY,
                    translation_offset: None,
                    scale: None,
                    distance_m: ray.length(),
                    range_offset_m: None,
                    relation_ok: false,
                },
                Some(e) => {
                    let truth_parent = t
                        .parent
                        .as_ref()
                        .and_then(|p| truth.objects.iter().position(|o| &o.id == p))
                        .map(|k| object_id(k as u32 + 1));
                    let offset = align(e.translation) - t.translation;
                    ObjectScore {
                        object: t.id.clone(),
                        asset_id: t.asset_id.clone(),
                        estimated_asset_id: Some(e.asset_id.clone()),
                        relation: t.relation,
                        category: t.category.clone(),
                        primary,
                        recovered: true,
                        category_ok: e.category == t.category,
                        rotation_error: symmetric_geodesic_angle(
                            align_rot * e.rotation,
                            t.rotation,
                            symmetry(&t.asset_id),
                        )
                        .to_degrees(),
                        translation_error: offset.length(),
                        translation_offset: Some(offset.to_array()),
                        scale: Some(e.scale.to_array()),
                        distance_m: ray.length(),
                        range_offset_m: Some(offset.dot(ray.normalize_or_zero())),
                        relation_ok: e.relation == t.relation && e.parent == truth_parent,
                    }
                }
            }
        })
        .collect()
}

/// Scene consistency over one scene's scores: of the groups of recovered true objects that share
/// one asset (two or more), how many came back sharing one asset too — (consistent, groups).
pub fn consistency(scene: &[ObjectScore]) -> (usize, usize) {
    let mut by_asset: std::collections::BTreeMap<&str, Vec<Option<&str>>> = Default::default();
    for s in scene.iter().filter(|s| s.recovered) {
        by_asset
            .entry(s.asset_id.as_str())
            .or_default()
            .push(s.estimated_asset_id.as_deref());
    }
    let groups: Vec<&Vec<Option<&str>>> = by_asset.values().filter(|v| v.len() >= 2).collect();
    let consistent = groups.iter().filter(|v| v.iter().all(|e| *e == v[0])).count();
    (consistent, groups.len())
}

/// Area under the accuracy-vs-threshold curve from 0 to `max`, normalised to [0, 1].
pub fn auc(errors: &[f32], max: f32) -> f64 {
    if errors.is_empty() {
        return f64::NAN;
    }
    errors.iter().map(|&e| f64::from((1.0 - e / max).max(0.0))).sum::<f64>() / errors.len() as f64
}

/// One row of the fidelity table.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FidelityRow {
    pub objects: usize,
    pub recovery: f64,
    pub category: f64,
    pub rotation_auc_60: f64,
    pub translation_auc_05: f64,
    pub scene_graph: f64,
}

pub fn summarise(scores: &[&ObjectScore]) -> FidelityRow {
    let n = scores.len().max(1) as f64;
    let frac = |f: &dyn Fn(&ObjectScore) -> bool| scores.iter().filter(|s| f(s)).count() as f64 / n;
    let rot: Vec<f32> = scores.iter().map(|s| s.rotation_error).collect();
    let trans: Vec<f32> = scores.iter().map(|s| s.translation_error).collect();
    FidelityRow {
        objects: scores.len(),
        recovery: frac(&|s| s.recovered),
        category: frac(&|s| s.category_ok),
        rotation_auc_60: auc(&rot, 60.0),
        translation_auc_05: auc(&trans, 0.5),
        scene_graph: frac(&|s| s.relation_ok),
    }
}

/// Where the translation error of the recovered objects lies (medians): along the camera ray —
/// what a depth error moves — and across it; and the part of the along-ray error that a scene's
/// objects share (the median per scene of along-ray error over distance), which is what a depth
/// scale error leaves and a per-scene scale correction can remove.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TranslationSplit {
    pub along_ray_m: f32,
    pub along_ray_share: f32,
    pub across_ray_m: f32,
    pub scene_common_share: f32,
}

/// [`TranslationSplit`] over scores, `seeds[i]` naming the scene of `scores[i]`.
pub fn translation_split(scores: &[ObjectScore], seeds: &[u64]) -> Option<TranslationSplit> {
    let recovered: Vec<(f32, f32, f32, u64)> = scores
        .iter()
        .zip(seeds)
        .filter_map(|(s, &seed)| {
            let (offset, along) = (s.translation_offset?, s.range_offset_m?);
            let total2: f32 = offset.iter().map(|v| v * v).sum();
            Some((along, (total2 - along * along).max(0.0).sqrt(), s.distance_m, seed))
        })
        .collect();
    if recovered.is_empty() {
        return None;
    }
    let mut per_scene: std::collections::BTreeMap<u64, Vec<f32>> = Default::default();
    for &(along, _, distance, seed) in &recovered {
        per_scene.entry(seed).or_default().push(along / distance.max(1e-3));
    }
    Some(TranslationSplit {
        along_ray_m: median(recovered.iter().map(|r| r.0.abs()).collect()),
        along_ray_share: median(recovered.iter().map(|r| (r.0 / r.2.max(1e-3)).abs()).collect()),
        across_ray_m: median(recovered.iter().map(|r| r.1).collect()),
        scene_common_share: median(per_scene.into_values().map(|v| median(v).abs()).collect()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(offset: [f32; 3], along: f32, distance: f32) -> ObjectScore {
        ObjectScore {
            object: "obj_001".into(),
            asset_id: "a".into(),
            estimated_asset_id: Some("a".into()),
            relation: Relation::Floor,
            category: "c".into(),
            primary: true,
            recovered: true,
            category_ok: true,
            rotation_error: 0.0,
            translation_error: offset.iter().map(|v| v * v).sum::<f32>().sqrt(),
            translation_offset: Some(offset),
            scale: Some([1.0; 3]),
            distance_m: distance,
            range_offset_m: Some(along),
            relation_ok: true,
        }
    }

    #[test]
    fn translation_split_by_hand() {
        // Scene 1: two objects 4 % too far (0.12 m at 3 m, 0.2 m at 5 m), one of them also 0.05 m
        // off sideways; scene 2: one object 2 % too near.
        let scores = [
            score([0.12, 0.0, 0.0], 0.12, 3.0),
            score([0.2, 0.05, 0.0], 0.2, 5.0),
            score([-0.08, 0.0, 0.0], -0.08, 4.0),
        ];
        let split = translation_split(&scores, &[1, 1, 2]).unwrap();
        assert!((split.along_ray_m - 0.12).abs() < 1e-6, "{split:?}");
        assert!((split.along_ray_share - 0.04).abs() < 1e-6);
        assert!(
            split.across_ray_m.abs() < 1e-6,
            "the median object is off along the ray only"
        );
        // Per scene: 4 % and 2 %; their median 3 %.
        assert!((split.scene_common_share - 0.03).abs() < 1e-6);
        let mut lost = score([0.0; 3], 0.0, 1.0);
        lost.translation_offset = None;
        lost.range_offset_m = None;
        assert_eq!(translation_split(&[lost], &[0]), None);
    }

    #[test]
    fn auc_by_hand() {
        assert!((auc(&[0.0, 30.0, 90.0, f32::INFINITY], 60.0) - (1.0 + 0.5) / 4.0).abs() < 1e-9);
    }
}
