//! The depth's scale error that is left after the fit, measured on the fitted assets themselves
//! (ours, beyond the paper). [`super::depth_scale`] judges the depth's scale before the pose
//! estimate from the heights of the objects' boxes, which mask and depth errors blur by several
//! per cent; the depth fit then matches each retrieved asset's whole surface to its points, and
//! where the retrieved asset is the object itself its fitted size says how much the depth
//! magnifies the scene. A depth map `s` times too deep shows every object `s` times too large and
//! too far, so where the fitted assets agree on a common factor the scene is that factor too
//! large: the whole layout — objects, room and camera — shrinks by it about the floor's origin,
//! which leaves every object's image where it was.
//!
//! The same fitted sizes are what a library whose variants all run larger or smaller than the
//! guide's objects shows, so by default ([`SceneScale::WhereEstimated`]) the scene is rescaled
//! only where its depth is a model's estimate, whose scale is a few per cent off anyway: rendered
//! depth and depth files are taken as metric.

use std::collections::HashMap;

use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::layout::{Layout, PlacedObject, Relation};

use serde::{Deserialize, Serialize};

use super::ObjectChoice;
use super::depth_scale::{category_spreads, same_asset};
use crate::guide::DepthSource;

/// When the layout is rescaled by its fitted sizes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum SceneScale {
    /// Never: the depth's scale is trusted.
    Off,
    /// Where the observation's depth was estimated from the picture (`DepthSource::Estimated`).
    #[default]
    WhereEstimated,
    /// Always, also for rendered depth and depth files (a catalog that holds the very objects).
    On,
}

impl SceneScale {
    pub fn applies_to(self, depth: DepthSource) -> bool {
        match self {
            SceneScale::Off => false,
            SceneScale::WhereEstimated => matches!(depth, DepthSource::Estimated | DepthSource::Relative),
            SceneScale::On => true,
        }
    }
}

/// Largest share of a scene's vote weight one object carries in the estimate. A vote's weight
/// says how precise its fit is when the fit is right, not whether it is: a floor lamp fitted 11 %
/// too small with half of a scene's weight, or a refrigerator 7 % off with a third, decided their
/// scenes alone. Bounded, the others are heard. Chosen on seed set 0 under `realistic` errors
/// (docs/benchmarks.md, session 34: no bound, ½, 0.4 and 0.3 replayed from the logged votes).
const MAX_VOTE_SHARE: f32 = 0.4;

/// Least total weight of the votes for a correction: half of what one fit of a 1,000-pixel mask
/// whose asset is surely the object weighs. Where no retrieved asset is surely its object (a
/// library of other variants), four faint votes — or one, the others fainter still — would
/// otherwise decide the scene's scale. Chosen on seed set 0 (docs/benchmarks.md, session 28): the
/// instance-level scenes rescaled there had 0.52 or more, the category-level ones mostly far less.
const MIN_EVIDENCE: f32 = 0.5;

/// What the fitted sizes are known to run short by on a depth map of one kind, and the smallest
/// common factor acted on. The fit counts surface in front of the observed depth against a pose
/// but not surface behind it, and a mask's outline pixels are no points: so its sizes come out a
/// little small, more so where the depth is noisy, and by about as many pixels of the mask's
/// extent whatever the object's size — a larger share of a small object (a flat share, tried
/// through session 25, served noisy depth worse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Pixels of the mask's extent the fitted outline comes out short by: a vote of a mask of
    /// `p` pixels (extent about `√p`) adds `fit_shortfall_px / √p` to its log scale.
    pub fit_shortfall_px: f32,
    /// Common factors (log, after the shortfall) smaller than this are left alone.
    pub min_correction: f32,
    /// Fewest fitted objects that must vote.
    pub min_votes: usize,
}

impl Calibration {
    pub fn for_depth(depth: DepthSource) -> Calibration {
        match depth {
            // Chosen on seed set 0 (docs/benchmarks.md, sessions 15, 25 and 26): the fitted sizes
            // run short by 3.6–6.3 % under 1,000 mask pixels, 1–3.6 % at 1,000–2,000 and about
            // 1 % above (`--noise` and `--perception realistic`), as a fixed loss of pixels at the
            // outline makes them; half a pixel of the extent, with no share common to all sizes,
            // served both error models better than any one share (0.75 %: realistic 67.5 % and
            // `--noise` 85.4 % before refinement; half a pixel: 68.1 and 85.8 %). A depth model's
            // scale is a few per cent off anyway, so the votes are nearer than the depth even
            // where they agree on little: a band of half a per cent (1 % and four votes cost 0.5
            // point of translation on seed set 0, session 34; none at all 0.1 point more, but then
            // exact depth handed on by a depth model moved by the 0.4 % its fits scatter by), and
            // two votes with enough weight between them decide.
            DepthSource::Estimated | DepthSource::Relative => Calibration {
                fit_shortfall_px: 0.5,
                min_correction: 0.005,
                min_votes: 2,
            },
            // Fits of exact depth scatter by up to 2–3 % (their median 0.5–1 % under 1 on the eval
            // scenes), and with a 2 % band two of 50 exact scenes were rescaled, wrongly.
            DepthSource::Rendered | DepthSource::File => Calibration {
                fit_shortfall_px: 0.0,
                min_correction: 0.03,
                min_votes: 4,
            },
        }
    }
}

/// Fitted scales further from 1 than this (log of about 1.22) are another variant, a wrong
/// retrieval or a poor fit rather than the depth's scale (a depth model's scale error is a few
/// per cent, rarely ten).
const PLAUSIBLE_LOG: f32 = 0.2;

/// Spread of a category's sizes (log) at which its objects count half: where variants differ by
/// more, the retrieved one may not be the object. Bounded so that no one category outvotes the
/// rest (weights by inverse variance let one category of identical variants decide the scene).
const VARIANT_SPREAD: f32 = 0.05;

/// How a vote's weight grows with the object's mask (weight ∝ pixels^this). A segmenter's outline
/// is off by a pixel or two whatever the object's size, so a small object's fitted size is the
/// less sure; other errors (the depth's warp, another variant) do not shrink with size, so the
/// weight grows more slowly than the inverse variance of the outline error alone (exponent 1).
/// Chosen on seed set 0 (docs/benchmarks.md, session 17: 0, ¼, ½, ¾ and 1 tried).
const PIXEL_WEIGHT_EXPONENT: f32 = 0.25;

/// Share of the mask's evidence ([`super::silhouette`]) in a vote: a fitted size follows the
/// depth's scale error only part of the way (its pull to the asset's own size), and the mask
/// says how far the outline falls short; but an outline a pixel or two off per side moves the
/// mask's extent by several per cent. Chosen on seed set 0 under `--perception realistic`
/// (docs/benchmarks.md, session 25: 0, ¼, ½, ¾ and 1 tried, and larger minimum extents: ½), and
/// again once the warp was fitted with the room and no vote could decide a scene alone (session
/// 34, replayed from the logged votes: 0.1 to 0.4 in steps of 0.05 and ½; 0.3).
const SILHOUETTE_WEIGHT: f32 = 0.3;

/// Spread (log) of a fit's factors across the asset's axes at which its vote counts half. Where
/// the retrieved asset is the object, a depth off by one factor makes all three agree (their
/// spread is a few per cent); another variant has to be stretched more along some axes than along
/// others (a 1.9 m table fitted with a 1.4 m one of the same height), so its size says little.
const ANISOTROPY_SPREAD: f32 = 0.1;

/// Asset extent (m) below which an axis's factor is left out of its anisotropy: the depth does not
/// resolve a rug's or a picture's thickness.
const MIN_AXIS_EXTENT_M: f32 = 0.1;

/// How unequal a fit's factors are along the asset's axes it resolves (log of the largest over the
/// smallest; 0 where fewer than two axes count).
fn anisotropy(scale: [f32; 3], extent_m: [f32; 3]) -> f32 {
    let logs = (0..3)
        .filter(|&axis| extent_m[axis] >= MIN_AXIS_EXTENT_M)
        .map(|axis| scale[axis].max(1e-9).ln());
    let (lo, hi) = logs.fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), l| (lo.min(l), hi.max(l)));
    if hi >= lo { hi - lo } else { 0.0 }
}

/// A vote's weight: the chance the asset is the object, less where its category's sizes spread
/// (`spread`, log) or its fit had to stretch it unequally (`anisotropy`, log), shared by the
/// `in_category` voters of its category, more for a larger mask.
fn vote_weight(same_asset: f32, spread: f32, anisotropy: f32, in_category: f32, pixels: usize) -> f32 {
    let mask = (pixels.max(1) as f32 / 1000.0).powf(PIXEL_WEIGHT_EXPONENT);
    let variant = (1.0 + (spread / VARIANT_SPREAD).powi(2)) * (1.0 + (anisotropy / ANISOTROPY_SPREAD).powi(2));
    mask * same_asset / (variant * in_category)
}

/// One fitted object's vote: the log of its fitted size against the asset's, its weight, and the
/// pixels of its mask (what its fit's shortfall depends on).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleVote {
    pub log_scale: f32,
    pub weight: f32,
    pub pixels: usize,
    /// What went into the weight, for the logs: the retrieval's score and the fit's anisotropy.
    pub retrieval_score: f32,
    pub anisotropy: f32,
}

impl ScaleVote {
    /// The log scale with what a fit of this mask's size runs short by added back.
    fn calibrated(&self, calibration: Calibration) -> f32 {
        self.log_scale + calibration.fit_shortfall_px / (self.pixels.max(1) as f32).sqrt()
    }
}

/// The votes of the objects whose translation and scale came from the depth fit: the log of the
/// geometric mean of their scale factors plus [`SILHOUETTE_WEIGHT`] of how much larger the mask is
/// than the fitted outline (`mask_over_outline`, log; `None` where the picture does not show it
/// whole), weighted by how likely the asset is the object itself (its retrieval score), by how
/// much its category's sizes vary, by the size of its mask, and one category one piece of
/// evidence.
pub fn votes(
    layout: &Layout,
    choices: &[ObjectChoice],
    index: &AssetIndex,
    mask_over_outline: impl Fn(&PlacedObject, &ObjectChoice) -> Option<f32>,
) -> Vec<ScaleVote> {
    let spreads = category_spreads(index);
    let by_id: HashMap<String, &ObjectChoice> = choices
        .iter()
        .filter(|c| c.fitted)
        .map(|c| (super::object_id(c.instance), c))
        .collect();
    let voting: Vec<(&str, f32, f32, &ObjectChoice)> = layout
        .objects
        .iter()
        // What sits inside a container was shrunk to fit it.
        .filter(|o| o.relation != Relation::Inside)
        .filter_map(|o| {
            let choice = by_id.get(&o.id)?;
            let silhouette = mask_over_outline(o, choice);
            let log_scale = (o.scale.x * o.scale.y * o.scale.z).max(1e-9).ln() / 3.0
                + SILHOUETTE_WEIGHT * silhouette.unwrap_or(0.0);
            let extent_m = index.asset(&o.asset_id).map(|a| a.extent_m).unwrap_or([1.0; 3]);
            let anisotropy = anisotropy(o.scale.to_array(), extent_m);
            tracing::trace!(object = %o.id, log_scale, ?silhouette, anisotropy, pixels = choice.pixels, "scale vote");
            (log_scale.abs() < PLAUSIBLE_LOG).then_some((o.category.as_str(), log_scale, anisotropy, *choice))
        })
        .collect();
    let mut per_category: HashMap<&str, f32> = HashMap::new();
    for (category, ..) in &voting {
        *per_category.entry(category).or_default() += 1.0;
    }
    voting
        .iter()
        .map(|&(category, log_scale, anisotropy, choice)| {
            let spread = spreads.get(category).copied().unwrap_or(0.0);
            ScaleVote {
                log_scale,
                pixels: choice.pixels,
                weight: vote_weight(
                    same_asset(choice.retrieval_score),
                    spread,
                    anisotropy,
                    per_category[category],
                    choice.pixels,
                ),
                retrieval_score: choice.retrieval_score,
                anisotropy,
            }
        })
        .collect()
}

/// The factor the scene is too large by — the weighted mean of the middle half of the votes (by
/// weight, none above [`MAX_VOTE_SHARE`] of it), each with what its fit runs short by added back,
/// which neither one heavy vote nor a few stray fits move far — where enough objects vote, with
/// enough weight between them ([`MIN_EVIDENCE`]), and it is beyond what the fits scatter by.
pub fn estimate(votes: &[ScaleVote], calibration: Calibration) -> Option<f32> {
    let mut usable: Vec<(f32, f32)> = votes
        .iter()
        .filter(|v| v.weight > 0.0 && v.log_scale.is_finite())
        .map(|v| (v.calibrated(calibration), v.weight))
        .collect();
    if usable.len() < calibration.min_votes {
        return None;
    }
    usable.sort_by(|a, b| a.0.total_cmp(&b.0));
    if usable.iter().map(|v| v.1).sum::<f32>() < MIN_EVIDENCE {
        return None;
    }
    bound_shares(&mut usable, MAX_VOTE_SHARE);
    let total: f32 = usable.iter().map(|v| v.1).sum();
    // Each vote's share of the weight between the first and the third quartile.
    let (mut below, mut sum, mut weight) = (0.0f32, 0.0f32, 0.0f32);
    for &(log_scale, vote_weight) in &usable {
        let (from, to) = (below, below + vote_weight);
        below = to;
        let kept = (to.min(0.75 * total) - from.max(0.25 * total)).max(0.0);
        sum += kept * log_scale;
        weight += kept;
    }
    let centre = if weight > 0.0 { sum / weight } else { 0.0 };
    (centre.abs() > calibration.min_correction).then(|| centre.exp())
}

/// Lowers the heaviest weights to one bound `c` such that none is above `share` of the new total:
/// with the `k` heaviest at `c` and the rest summing to `R`, `c = share · (k·c + R)`, so
/// `c = share · R / (1 − share · k)` for the smallest `k` it leaves no other weight above. Where
/// no bound can (fewer than `1 / share` votes), every weight is lowered to the smallest: equal
/// shares are the least any vote can have.
fn bound_shares(votes: &mut [(f32, f32)], share: f32) {
    let mut heaviest: Vec<f32> = votes.iter().map(|v| v.1).collect();
    heaviest.sort_by(|a, b| b.total_cmp(a));
    let total: f32 = heaviest.iter().sum();
    let Some(&lightest) = heaviest.last() else {
        return;
    };
    if heaviest[0] <= share * total {
        return;
    }
    let bound = (1..heaviest.len())
        .take_while(|&k| share * (k as f32) < 1.0)
        .find_map(|k| {
            let rest: f32 = heaviest[k..].iter().sum();
            let c = share * rest / (1.0 - share * k as f32);
            (c >= heaviest[k] && c <= heaviest[k - 1]).then_some(c)
        })
        .unwrap_or(lightest);
    for v in votes.iter_mut() {
        v.1 = v.1.min(bound);
    }
}

/// Shrinks the whole layout by `factor` about the world origin (on the floor): object positions
/// and sizes (and the shared scale of each group of repeated objects), the room and the camera's
/// position. The camera's orientation and intrinsics stay,
/// so every object projects where it did.
pub fn rescale(layout: &mut Layout, factor: f32) {
    let k = 1.0 / factor;
    for o in &mut layout.objects {
        o.translation *= k;
        o.scale *= k;
    }
    let room = &mut layout.room;
    room.floor.d *= k;
    room.ceiling_height *= k;
    for wall in &mut room.walls {
        wall.plane.d *= k;
        wall.start *= k;
        wall.end *= k;
    }
    layout.camera.pose.position *= k;
    // Groups of repeated objects record the scale their members share.
    for group in &mut layout.scene_graph.groups {
        group.scale = group.scale.map(|s| s * k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};
    use imaginarium_shared::geometry::{CameraPose, Intrinsics, Plane};
    use imaginarium_shared::layout::{CameraRecord, PlacedObject, Room, Wall};

    fn vote(log_scale: f32) -> ScaleVote {
        ScaleVote {
            log_scale,
            weight: 1.0,
            pixels: 2500,
            retrieval_score: 1.0,
            anisotropy: 0.0,
        }
    }

    #[test]
    fn a_common_factor_is_found_and_outvotes_a_stray_fit() {
        // Five fits 6 % large, one 20 % small (another variant): the scene is 6 % too large.
        let v: Vec<ScaleVote> = [0.06, 0.058, 0.062, 0.061, 0.059, -0.2].map(|l: f32| vote(l)).to_vec();
        let metric = Calibration::for_depth(DepthSource::File);
        let f = estimate(&v, metric).expect("a correction");
        assert!((f.ln() - 0.06).abs() < 0.003, "{f}");
        // Within what exact fits scatter by, or too few voters: nothing.
        assert_eq!(estimate(&[0.02, -0.005, 0.025, 0.018].map(vote), metric), None);
        assert_eq!(estimate(&[0.06, 0.06, 0.06].map(vote), metric), None);
        // Votes without weight (retrievals that are not the object) do not count.
        let mut weak = v.clone();
        weak.iter_mut().take(5).for_each(|x| x.weight = 0.0);
        assert_eq!(estimate(&weak, metric), None);
        // Nor do faint ones, however well they agree: the same six votes at a tenth of a certain
        // vote's weight each (0.6 in all) decide, at a twentieth (0.3) they do not.
        let faint = |w: f32| v.iter().map(|x| ScaleVote { weight: w, ..*x }).collect::<Vec<_>>();
        assert!(estimate(&faint(0.1), metric).is_some());
        assert_eq!(estimate(&faint(0.05), metric), None);
    }

    #[test]
    fn no_one_vote_decides_a_scene_alone() {
        let plain = Calibration {
            fit_shortfall_px: 0.0,
            min_correction: 0.0,
            min_votes: 2,
        };
        // A fit 11 % small with three times the weight of four that say 5 % large together:
        // unbounded, the middle half of the weight (4 to 12 of 16) is all the heavy vote.
        let mut v: Vec<ScaleVote> = [0.05, 0.05, 0.05, 0.05, -0.11].map(vote).to_vec();
        v[4].weight = 12.0;
        let mut weights: Vec<(f32, f32)> = v.iter().map(|x| (x.log_scale, x.weight)).collect();
        bound_shares(&mut weights, MAX_VOTE_SHARE);
        // Bounded to 40 % of the total: w = 0.4 (4 + w), so w = 8/3 of 20/3.
        assert!((weights[4].1 - 8.0 / 3.0).abs() < 1e-5, "{weights:?}");
        // The middle half (5/3 to 5) holds 1 of the heavy vote and 7/3 of the others.
        let expected = (-0.11 + 7.0 / 3.0 * 0.05) / (10.0 / 3.0);
        let f = estimate(&v, plain).expect("a correction");
        assert!((f.ln() - expected).abs() < 1e-3, "{f} vs {}", expected.exp());
        // Bounding changes nothing where no vote is above the share.
        let mut even = [(0.1, 1.0), (0.2, 1.0), (0.3, 1.0)];
        bound_shares(&mut even, MAX_VOTE_SHARE);
        assert_eq!(even, [(0.1, 1.0), (0.2, 1.0), (0.3, 1.0)]);
        // Two votes cannot be bounded below half each: they come out equal.
        let mut two = [(0.1, 3.0), (0.2, 1.0)];
        bound_shares(&mut two, MAX_VOTE_SHARE);
        assert_eq!(two, [(0.1, 1.0), (0.2, 1.0)]);
        // Two heavy votes of seven: both at the bound, c = 0.4 · (2c + 5), so c = 10.
        let mut pair = [
            (0.0, 30.0),
            (0.1, 20.0),
            (0.2, 1.0),
            (0.3, 1.0),
            (0.4, 1.0),
            (0.5, 1.0),
            (0.6, 1.0),
        ];
        bound_shares(&mut pair, MAX_VOTE_SHARE);
        assert!(
            (pair[0].1 - 10.0).abs() < 1e-4 && (pair[1].1 - 10.0).abs() < 1e-4,
            "{pair:?}"
        );
        assert!(pair[2..].iter().all(|v| v.1 == 1.0), "{pair:?}");
    }

    #[test]
    fn a_fit_stretched_unequally_is_another_variant() {
        // One factor on every axis: what a depth's scale error does to the very asset.
        assert_eq!(anisotropy([1.1, 1.1, 1.1], [1.6, 0.9, 0.76]), 0.0);
        // A 1.9 x 1.0 m table fitted with a 1.4 x 0.8 m one of the same height.
        let table = anisotropy([1.9 / 1.4, 1.0 / 0.8, 1.0], [1.4, 0.8, 0.76]);
        assert!((table - (1.9f32 / 1.4).ln()).abs() < 1e-5, "{table}");
        // A rug's thickness is not resolved, so its factor there does not count.
        assert!(anisotropy([1.05, 1.02, 3.0], [2.0, 1.4, 0.01]) < 0.04);
        // At ANISOTROPY_SPREAD a vote counts half.
        let even = vote_weight(1.0, 0.0, 0.0, 1.0, 1000);
        assert!((vote_weight(1.0, 0.0, ANISOTROPY_SPREAD, 1.0, 1000) * 2.0 - even).abs() < 1e-6);
    }

    #[test]
    fn larger_masks_weigh_more_and_categories_share_one_vote() {
        // A mask 16 times larger weighs twice as much (16^¼): its outline error is the smaller part.
        let small = vote_weight(1.0, 0.0, 0.0, 1.0, 500);
        assert!((vote_weight(1.0, 0.0, 0.0, 1.0, 8000) / small - 2.0).abs() < 1e-5);
        // Three voters of one category share its weight; a category whose variants spread by
        // VARIANT_SPREAD counts half; a retrieval unlike the object counts for nothing.
        assert!((vote_weight(1.0, 0.0, 0.0, 3.0, 500) * 3.0 - small).abs() < 1e-6);
        assert!((vote_weight(1.0, VARIANT_SPREAD, 0.0, 1.0, 500) * 2.0 - small).abs() < 1e-6);
        assert_eq!(vote_weight(0.0, 0.0, 0.0, 1.0, 500), 0.0);
        // A choice without a pixel count (an old record) still votes.
        assert!(vote_weight(1.0, 0.0, 0.0, 1.0, 0) > 0.0);
    }

    #[test]
    fn estimated_depth_counts_what_the_fits_run_short_by() {
        let estimated = Calibration::for_depth(DepthSource::Estimated);
        // Masks of 2,500 pixels (50 across): half a pixel short is 1 %, what a correct scale looks
        // like on a depth model's depth...
        let short = [-0.011, -0.009, -0.010, -0.012, -0.008].map(vote);
        assert_eq!(estimate(&short, estimated), None);
        // ...so fits 0.5 % larger than the asset say the depth is 1.5 % too deep, beyond the band.
        let f = estimate(&[0.006, 0.004, 0.005, 0.007, 0.003].map(vote), estimated).expect("a correction");
        assert!((f.ln() - 0.015).abs() < 0.001, "{f}");
        // The same fits 1 % short on masks of 400 pixels (20 across, 2.5 % short): 1.5 % too deep.
        let small = short.map(|v| ScaleVote { pixels: 400, ..v });
        let f = estimate(&small, estimated).expect("a correction");
        assert!((f.ln() - 0.015).abs() < 0.001, "{f}");
        // Two votes with enough weight decide on a model's depth; one does not.
        assert!(estimate(&[0.03, 0.03].map(vote), estimated).is_some());
        assert_eq!(estimate(&[0.03].map(vote), estimated), None);
        // On metric depth the same fits are left alone.
        assert_eq!(
            estimate(
                &[0.006, 0.004, 0.005, 0.007, 0.003].map(vote),
                Calibration::for_depth(DepthSource::File)
            ),
            None
        );
    }

    #[test]
    fn rescaling_keeps_every_object_where_the_camera_sees_it() {
        let k = Intrinsics::from_fov(64, 48, 1.0);
        let camera = CameraPose::look_at(Vec3::new(0.5, -3.0, 1.5), Vec3::new(0.0, 0.0, 0.5));
        let object = PlacedObject {
            id: "obj_001".into(),
            asset_id: "a".into(),
            category: "chair".into(),
            rotation: Quat::from_rotation_z(0.4),
            translation: Vec3::new(0.3, 0.8, 0.0),
            scale: Vec3::splat(1.06),
            parent: None,
            relation: Relation::Floor,
            subspace: None,
        };
        let wall_plane = Plane::from_point_normal(Vec3::new(0.0, 2.0, 0.0), Vec3::new(0.0, -1.0, 0.0));
        let mut layout = Layout {
            version: imaginarium_shared::layout::LAYOUT_VERSION,
            room: Room {
                floor: Plane::from_point_normal(Vec3::ZERO, Vec3::Z),
                walls: vec![Wall {
                    plane: wall_plane,
                    start: Vec3::new(-2.0, 2.0, 0.0),
                    end: Vec3::new(2.0, 2.0, 0.0),
                }],
                ceiling_height: 2.65,
            },
            camera: CameraRecord {
                intrinsics: k,
                pose: camera,
            },
            objects: vec![object],
            scene_graph: Default::default(),
            provenance: Default::default(),
        };
        let top = |l: &Layout| l.objects[0].translation + Vec3::new(0.0, 0.0, 0.8 * l.objects[0].scale.z);
        let seen = |l: &Layout, p: Vec3| k.project(l.camera.pose.world_to_camera(p)).unwrap();
        let (foot, head) = (
            seen(&layout, layout.objects[0].translation),
            seen(&layout, top(&layout)),
        );
        rescale(&mut layout, 1.06);
        let o = &layout.objects[0];
        assert!((o.scale - Vec3::ONE).length() < 1e-5, "{:?}", o.scale);
        assert!((o.translation - Vec3::new(0.3, 0.8, 0.0) / 1.06).length() < 1e-5);
        assert!((layout.room.ceiling_height - 2.5).abs() < 1e-5);
        assert!(
            (layout.room.walls[0]
                .plane
                .signed_distance(Vec3::new(0.0, 2.0 / 1.06, 0.0)))
            .abs()
                < 1e-5
        );
        assert!(layout.room.floor.signed_distance(Vec3::ZERO).abs() < 1e-6);
        // The object's foot and head project to the same pixels.
        assert!((seen(&layout, o.translation) - foot).length() < 1e-3);
        assert!((seen(&layout, top(&layout)) - head).length() < 1e-3);
    }
}
