//! The depth map's metric scale (and shift), from the scene itself (ours, beyond the paper, which
//! trusts metric depth): the library knows how tall each retrieved asset really is, so the heights
//! the depth shows, over all objects, say how far off the depth model's scale is.
//!
//! A depth map off by `d = s·D + t` (scale `s`, shift `t`) magnifies what lies at true depth `D` by
//! `s + t/D`: an object of real height `H` seen at depth `d` appears `(s + t/D)·H` tall. Each object
//! gives one ratio `observed / real`; the peak of their density over objects is the scale, and
//! where enough objects at spread-out depths agree, a line in `1/D` gives scale and shift.
//! Objects the image cuts off, flat objects and objects with few points give no evidence; one
//! wrong retrieval or an unusually tall variant is an outlier the median ignores.

use imaginarium_shared::geometry::linalg::{median, tukey_weight};
use std::collections::HashMap;

use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::layout::{DepthCorrection, Layout, PlacedObject, Relation};

use super::pose::MIN_FIT_POINTS;
use super::{ObjectChoice, object_id};
use crate::analysis::SceneAnalysis;
use crate::guide::Observation;

/// One object's evidence: the height its depth points show, the real height of the asset
/// retrieved for it, and its depth (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightEvidence {
    pub observed_m: f32,
    pub real_m: f32,
    pub depth_m: f32,
    /// How much the heights of the category's assets vary (standard deviation of their log):
    /// where the retrieved asset may be another variant than the object, its height says less.
    pub category_spread: f32,
    /// The retrieved asset's category: objects of one category (four chairs of a set) are one
    /// piece of evidence, not four.
    pub category: u32,
    /// How well the retrieved asset matched the object's appearance.
    pub retrieval_score: f32,
}

/// Retrieval scores from which an object's asset starts to count (0) and counts fully (1): the
/// classical features score the very asset at 0.8–0.97 and another variant at 0.4–0.85.
pub(super) const SCORE_RAMP: (f32, f32) = (0.7, 0.85);
/// Spread (log height) every object's ratio has besides its category's: the box's own error.
const BASE_SPREAD: f32 = 0.02;
/// Share of the evidence's weight the peak must hold for a correction: ratios that do not pile
/// up anywhere (variants of different heights) say nothing about the scale.
const MIN_PEAK_SUPPORT: f32 = 0.4;
/// Log-ratio distance from the peak within which an object supports it.
const SUPPORT_WINDOW: f32 = 0.05;

/// Fewest objects for any correction.
pub const MIN_OBJECTS: usize = 3;
/// Fewest objects for a shift as well as a scale.
pub const MIN_OBJECTS_FOR_SHIFT: usize = 8;
/// Spread of 1/depth (1/m) the objects must cover for a shift to be told from a scale.
const MIN_INVERSE_DEPTH_SPREAD: f32 = 0.15;
/// Corrections smaller than this (relative) are left alone: within what the evidence can tell.
const MIN_CORRECTION: f32 = 0.01;
/// Tukey cut-off for the log ratios (an object more than ~10 % off the consensus counts nothing).
const TUKEY_C: f32 = 0.1;
/// Density at ratio 1, as a share of the peak's, above which no scale correction is made.
const UNIT_DENSITY_SHARE: f32 = 0.5;
/// Kernel width (log ratio) of the density whose peak is the estimate.
const MODE_BANDWIDTH: f32 = 0.015;

/// How likely an object's retrieved asset is the object itself, from its appearance score: 0 below
/// [`SCORE_RAMP`], 1 above.
pub(super) fn same_asset(retrieval_score: f32) -> f32 {
    ((retrieval_score - SCORE_RAMP.0) / (SCORE_RAMP.1 - SCORE_RAMP.0)).clamp(0.0, 1.0)
}

/// How much each category's asset heights vary (standard deviation of their logs).
pub(super) fn category_spreads(index: &AssetIndex) -> HashMap<&str, f32> {
    let mut logs_of: HashMap<&str, Vec<f32>> = HashMap::new();
    for a in index.assets.iter().filter(|a| a.extent_m[2] > 0.0) {
        logs_of
            .entry(a.meta.category.as_str())
            .or_default()
            .push(a.extent_m[2].ln());
    }
    logs_of
        .into_iter()
        .map(|(category, logs)| {
            let mean = logs.iter().sum::<f32>() / logs.len() as f32;
            let var = logs.iter().map(|l| (l - mean).powi(2)).sum::<f32>() / logs.len() as f32;
            (category, var.sqrt())
        })
        .collect()
}

fn tukey(r: f32) -> f32 {
    tukey_weight(r, TUKEY_C)
}

/// The correction the evidence supports, or `None` where it is too thin or says the depth is
/// already right to within [`MIN_CORRECTION`] and its own spread.
pub fn estimate(evidence: &[HeightEvidence]) -> Option<DepthCorrection> {
    let usable: Vec<HeightEvidence> = evidence
        .iter()
        .copied()
        .filter(|e| e.observed_m > 0.0 && e.real_m > 0.0 && e.depth_m > 0.0 && e.observed_m.is_finite())
        .filter(|e| e.retrieval_score > SCORE_RAMP.0)
        .collect();
    if usable.len() < MIN_OBJECTS {
        return None;
    }
    let logs: Vec<f32> = usable.iter().map(|e| (e.observed_m / e.real_m).ln()).collect();
    let mut per_category: std::collections::HashMap<u32, f32> = std::collections::HashMap::new();
    for e in &usable {
        *per_category.entry(e.category).or_default() += 1.0;
    }
    // An object counts by how likely its retrieved asset is the object itself (its appearance
    // score: another variant of the category may be taller or shorter), by how much its
    // category's heights vary, and shares its weight with the other objects of its category.
    let weights: Vec<f32> = usable
        .iter()
        .map(|e| {
            same_asset(e.retrieval_score)
                / ((e.category_spread.powi(2) + BASE_SPREAD.powi(2)) * per_category[&e.category])
        })
        .collect();
    let total: f32 = weights.iter().sum();
    // Scale alone: the peak of the ratios' density (mean shift from the densest ratio). Neither
    // the median nor a mean: a box shows an object's full height or less (its top hidden behind
    // something nearer), seldom more, so the ratios pile up at the true scale with a tail below.
    let kernel = |l: f32, c: f32| (-(l - c).powi(2) / (2.0 * MODE_BANDWIDTH * MODE_BANDWIDTH)).exp();
    let density = |c: f32| logs.iter().zip(&weights).map(|(&l, &w)| w * kernel(l, c)).sum::<f32>();
    let mut log_s = logs
        .iter()
        .copied()
        .max_by(|a, b| density(*a).total_cmp(&density(*b)))
        .unwrap_or(0.0);
    for _ in 0..20 {
        let (sw, sx) = logs.iter().zip(&weights).fold((0.0f32, 0.0f32), |(sw, sx), (&l, &w)| {
            let k = w * kernel(l, log_s);
            (sw + k, sx + k * l)
        });
        if sw <= 0.0 {
            break;
        }
        log_s = sx / sw;
    }
    let inliers: Vec<usize> = (0..usable.len()).filter(|&k| tukey(logs[k] - log_s) > 0.0).collect();
    if inliers.len() < MIN_OBJECTS {
        return None;
    }
    let spread = median(inliers.iter().map(|&k| (logs[k] - log_s).abs()).collect()) * 1.4826;
    let stderr = spread / (inliers.len() as f32).sqrt();
    let mut scale = log_s.exp();
    let mut shift = 0.0f32;
    // Scale and shift: r = s + t/D by Tukey-weighted least squares in 1/D (the true depth
    // D = (d − t)/s, from the perceived d and the current estimate), kept where it explains the
    // ratios clearly better than the scale alone.
    let ratios: Vec<f32> = usable.iter().map(|e| e.observed_m / e.real_m).collect();
    let inverse_depth = |s: f32, t: f32| -> Vec<f32> { usable.iter().map(|e| s / (e.depth_m - t).max(0.05)).collect() };
    let residual = |s: f32, t: f32| {
        let inv = inverse_depth(s, t);
        median(
            inliers
                .iter()
                .map(|&k| (ratios[k] / (s + t * inv[k]).max(1e-3)).ln().abs())
                .collect(),
        )
    };
    let inv0 = inverse_depth(scale, 0.0);
    let (lo, hi) = inliers.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &k| {
        (lo.min(inv0[k]), hi.max(inv0[k]))
    });
    if inliers.len() >= MIN_OBJECTS_FOR_SHIFT && hi - lo >= MIN_INVERSE_DEPTH_SPREAD {
        let (mut s, mut t) = (scale, 0.0f32);
        for _ in 0..8 {
            let inv = inverse_depth(s, t);
            let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0f32, 0.0, 0.0, 0.0, 0.0);
            for k in 0..usable.len() {
                let w = tukey((ratios[k] / (s + t * inv[k]).max(1e-3)).ln());
                sw += w;
                sx += w * inv[k];
                sy += w * ratios[k];
                sxx += w * inv[k] * inv[k];
                sxy += w * inv[k] * ratios[k];
            }
            let det = sw * sxx - sx * sx;
            if sw <= 0.0 || det.abs() < 1e-9 {
                break;
            }
            t = (sw * sxy - sx * sy) / det;
            s = (sy - t * sx) / sw;
        }
        if s > 0.2 && residual(s, t) < 0.7 * residual(scale, 0.0) {
            scale = s;
            shift = t;
        }
    }
    // Where the ratios are nearly as dense at 1 as at their peak, the depth may well be right: a
    // few objects whose tops hide slightly lower move the peak, not the scale.
    let plausibly_right = density(0.0) >= UNIT_DENSITY_SHARE * density(log_s);
    // Support: the weight within SUPPORT_WINDOW of the peak, from at least two categories.
    let near: Vec<usize> = (0..usable.len())
        .filter(|&k| (logs[k] - log_s).abs() < SUPPORT_WINDOW)
        .collect();
    let near_weight: f32 = near.iter().map(|&k| weights[k]).sum();
    let near_categories: std::collections::HashSet<u32> = near.iter().map(|&k| usable[k].category).collect();
    let supported = near_weight >= MIN_PEAK_SUPPORT * total && near_categories.len() >= 2;
    let significant = supported
        && (shift != 0.0 || (scale.ln().abs() > MIN_CORRECTION && scale.ln().abs() > 2.0 * stderr && !plausibly_right));
    significant.then_some(DepthCorrection {
        scale,
        shift_m: shift,
        objects: inliers.len(),
        warp: None,
    })
}

/// Each placed object's evidence on the depth's scale : objects the image
/// does not cut off, standing on the floor or hung on a wall, with an asset at least 10 cm tall;
/// the height the box shows against the asset's.
pub fn height_evidence(
    o: &Observation,
    analysis: &SceneAnalysis,
    layout: &Layout,
    choices: &[ObjectChoice],
    index: &AssetIndex,
) -> Vec<HeightEvidence> {
    let score_of: HashMap<u32, f32> = choices.iter().map(|c| (c.instance, c.retrieval_score)).collect();
    let cut_off = o.cut_off_instances();
    let placed: HashMap<&str, &PlacedObject> = layout.objects.iter().map(|p| (p.id.as_str(), p)).collect();
    let category_number: HashMap<&str, u32> = {
        let mut names: Vec<&str> = index.assets.iter().map(|a| a.meta.category.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        names.into_iter().zip(0..).collect()
    };
    let spread_of = category_spreads(index);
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
            (real_m >= 0.1).then(|| HeightEvidence {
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
pub fn corrected_depth(o: &Observation, c: &DepthCorrection) -> Observation {
    let mut out = o.clone();
    for d in out.depth.iter_mut().filter(|d| **d > 0.0) {
        let v = (*d - c.shift_m) / c.scale;
        *d = if v > 0.0 && v.is_finite() { v } else { 0.0 };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn objects(scale: f32, shift: f32, depths: &[f32]) -> Vec<HeightEvidence> {
        // Real heights 0.4 … 2 m; a perceived depth d = s·D + t magnifies by s + t/D.
        depths
            .iter()
            .enumerate()
            .map(|(k, &depth)| {
                let real = 0.4 + 0.2 * k as f32;
                HeightEvidence {
                    observed_m: real * (scale + shift / depth),
                    real_m: real,
                    depth_m: scale * depth + shift,
                    category_spread: 0.0,
                    category: k as u32,
                    retrieval_score: 1.0,
                }
            })
            .collect()
    }

    #[test]
    fn a_known_scale_error_is_recovered_within_a_percent() {
        let c = estimate(&objects(1.07, 0.0, &[2.0, 2.5, 3.0, 3.5, 4.0])).expect("a correction");
        assert!((c.scale / 1.07 - 1.0).abs() < 0.01, "{c:?}");
        assert_eq!(c.shift_m, 0.0);
        assert_eq!(c.objects, 5);
    }

    #[test]
    fn an_outlier_object_does_not_move_the_scale() {
        let mut e = objects(0.93, 0.0, &[2.0, 2.5, 3.0, 3.5, 4.0, 4.5]);
        // A wrong retrieval: an asset half as tall as the object.
        e[2].real_m *= 0.5;
        let c = estimate(&e).expect("a correction");
        assert!((c.scale / 0.93 - 1.0).abs() < 0.01, "{c:?}");
        assert_eq!(c.objects, 5);
    }

    #[test]
    fn right_depth_and_thin_evidence_give_no_correction() {
        assert_eq!(estimate(&objects(1.0, 0.0, &[2.0, 3.0, 4.0, 5.0])), None);
        assert_eq!(estimate(&objects(1.2, 0.0, &[2.0, 3.0])), None);
        // Half a percent is within what heights can tell.
        assert_eq!(estimate(&objects(1.005, 0.0, &[2.0, 3.0, 4.0, 5.0])), None);
    }

    #[test]
    fn a_set_of_one_category_counts_once() {
        // Four chairs of one set, all a variant 18 % taller than the retrieved asset; three other
        // objects of three categories at their real height: the depth is right.
        let mut e = objects(1.0, 0.0, &[2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]);
        for x in e.iter_mut().take(4) {
            x.observed_m *= 1.18;
            x.category = 99;
        }
        assert_eq!(estimate(&e), None);
    }

    #[test]
    fn ratios_that_pile_up_nowhere_give_no_correction() {
        // Variants 10–20 % off the retrieved asset's height, spread both ways.
        let mut e = objects(1.0, 0.0, &[2.0, 2.5, 3.0, 3.5, 4.0, 4.5]);
        for (k, f) in [0.85f32, 1.12, 0.9, 1.18, 0.8, 1.1].iter().enumerate() {
            e[k].observed_m *= f;
            e[k].category_spread = 0.15;
        }
        assert_eq!(estimate(&e), None);
    }

    #[test]
    fn scale_and_shift_from_objects_at_spread_depths() {
        let depths = [1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5];
        let c = estimate(&objects(0.95, 0.15, &depths)).expect("a correction");
        assert!(
            (c.scale - 0.95).abs() < 0.01 && (c.shift_m - 0.15).abs() < 0.02,
            "{c:?}"
        );
    }
}
