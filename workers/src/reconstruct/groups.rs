//! Groups of repeated objects (the authors' scene-graph groups): instances of one category that
//! look alike and are alike in size — four dining chairs around a table — share one retrieved
//! asset and one scale, the medoid of their scales. Each instance alone may retrieve a different
//! chair (occlusion, a view from behind); the group decides together, which keeps the scene
//! consistent and lets the well-seen members carry the poorly seen ones.

use glam::{Quat, Vec3};
use imaginarium_indexer::features::ViewFeatures;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::layout::{ObjectGroup, PlacedObject};

use super::{ObjectChoice, Pose, PoseContext, estimate_pose, object_id};
use crate::analysis::ObservedObject;

/// What grouping needs to know of one placed object.
pub(super) struct Member<'a> {
    pub obs: ObservedObject,
    pub features: ViewFeatures,
    /// Retrieval candidates and their scores (after the aspect term), best first.
    pub candidates: Vec<(f32, &'a AssetRecord)>,
    /// The candidates fitted to the object, each with its key (fit cost plus retrieval deficit;
    /// lower is better) and its pose.
    pub fitted: Vec<(f32, &'a AssetRecord, Pose)>,
}

/// A fitted scale beyond this factor (or below its inverse) on some axis stretched the asset.
const STRETCHED: f32 = 1.5;

fn is_stretched(scale: Vec3) -> bool {
    scale.max_element() > STRETCHED || scale.min_element() < 1.0 / STRETCHED
}

/// How alike the members of a group must be.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupOptions {
    /// Largest shortfall of the shared asset's retrieval score below a member's own best, for a
    /// member its fit never tried: the appearance test (one that looks unlike it stays alone).
    pub score_gap: f32,
    /// Largest relative differences between a member's placed height, and its longer footprint
    /// side, and the group's typical (medoid) ones: the size test. The footprint is looser: a
    /// partly seen member's fit is often too narrow, and the group's asset is what mends it.
    pub height_tolerance: f32,
    pub footprint_tolerance: f32,
}

impl Default for GroupOptions {
    fn default() -> Self {
        GroupOptions {
            score_gap: 0.15,
            height_tolerance: 0.3,
            footprint_tolerance: 0.5,
        }
    }
}

/// Forms the groups among `objects` (placed from `members`, matched by id), gives every member of
/// a group the group's asset (with the pose fitted for it, or a fresh estimate where it was not
/// fitted) and the medoid scale, and returns the groups for the scene graph.
pub(super) fn share(
    ctx: &PoseContext<'_>,
    members: &[Member<'_>],
    objects: &mut [PlacedObject],
    choices: &mut [ObjectChoice],
    options: &GroupOptions,
) -> Vec<ObjectGroup> {
    // Where each member was placed (a member dropped as a duplicate is nowhere).
    let placed: Vec<Option<usize>> = members
        .iter()
        .map(|m| objects.iter().position(|o| o.id == object_id(m.obs.instance)))
        .collect();
    let size_of = |objects: &[PlacedObject], m: usize| {
        let o = &objects[placed[m].expect("only placed members are grouped")];
        let asset = members[m].candidates.iter().find(|(_, a)| a.meta.id == o.asset_id);
        asset.map_or(o.scale, |(_, a)| Vec3::from(a.extent_m) * o.scale)
    };
    let mut left: Vec<usize> = (0..members.len()).filter(|&i| placed[i].is_some()).collect();
    let mut groups = Vec::new();
    while let Some(first) = left.first().copied() {
        let category = &members[first].obs.category;
        let same: Vec<usize> = left
            .iter()
            .copied()
            .filter(|&i| members[i].obs.category == *category)
            .collect();
        left.retain(|i| !same.contains(i));
        // Alike in size: the members whose placed height and longer footprint side lie near the
        // typical (medoid) ones. The shorter side is left out: it is what a partly seen object
        // (a book edge-on) and another variant of the category (a squarer stool) get wrong. A
        // member whose fit stretched its asset far on some axis is no evidence of its size (the
        // fit failed, which is what the group mends): it is judged by appearance alone.
        let stretched = |m: usize| is_stretched(objects[placed[m].expect("only placed members are grouped")].scale);
        let sizes: Vec<(Vec3, usize)> = same
            .iter()
            .map(|&m| {
                let s = size_of(objects, m);
                (Vec3::new(s.x.max(s.y), 0.0, s.z), members[m].obs.pixels)
            })
            .collect();
        let sound: Vec<(Vec3, usize)> = same
            .iter()
            .zip(&sizes)
            .filter(|(m, _)| !stretched(**m))
            .map(|(_, s)| *s)
            .collect();
        let typical = medoid(if sound.is_empty() { &sizes } else { &sound });
        let alike: Vec<usize> = same
            .iter()
            .zip(&sizes)
            .filter(|(m, (size, _))| {
                let off = (*size - typical).abs() / typical.max(Vec3::splat(1e-3));
                stretched(**m) || (off.z <= options.height_tolerance && off.x <= options.footprint_tolerance)
            })
            .map(|(&m, _)| m)
            .collect();
        tracing::debug!(category = %category, sizes = ?sizes, typical = %typical, alike = ?alike, "group sizes");
        if alike.len() < 2 {
            continue;
        }
        let Some((asset, joined)) = shared_asset(members, &alike, options) else {
            continue;
        };
        let mut group: Vec<(usize, usize)> = Vec::new();
        for &m in &joined {
            let Some(at) = placed[m] else { continue };
            if objects[at].asset_id != asset.meta.id {
                // The pose fitted with this asset already, or a fresh estimate.
                let pose = members[m]
                    .fitted
                    .iter()
                    .find(|(_, a, _)| a.meta.id == asset.meta.id)
                    .map(|(_, _, p)| *p)
                    .unwrap_or_else(|| estimate_pose(ctx, &members[m].obs, &members[m].features, asset));
                let o = &mut objects[at];
                o.asset_id = asset.meta.id.clone();
                o.category = asset.meta.category.clone();
                o.rotation = Quat::from_rotation_z(pose.yaw);
                o.translation = pose.translation;
                o.scale = pose.scale;
                if let Some(c) = choices.iter_mut().find(|c| c.instance == members[m].obs.instance) {
                    c.asset_id = asset.meta.id.clone();
                    c.template = pose.template;
                    c.visual_yaw = pose.visual_yaw;
                    c.obb_used = pose.obb_used;
                    c.fit_cost = pose.fit_cost;
                    c.fitted = pose.fitted;
                }
            }
            group.push((at, members[m].obs.pixels));
        }
        // The shared scale comes from the members whose fit did not stretch the group's asset
        // (a mask holding two chairs is big and would otherwise outvote the rest).
        let scales: Vec<(Vec3, usize)> = group.iter().map(|&(at, pixels)| (objects[at].scale, pixels)).collect();
        let sound: Vec<(Vec3, usize)> = scales.iter().copied().filter(|(s, _)| !is_stretched(*s)).collect();
        let scale = medoid(if sound.is_empty() { &scales } else { &sound });
        for &(at, _) in &group {
            objects[at].scale = scale;
        }
        let mut ids: Vec<String> = group.iter().map(|&(at, _)| objects[at].id.clone()).collect();
        ids.sort();
        groups.push(ObjectGroup {
            members: ids,
            asset_id: asset.meta.id.clone(),
            scale: scale.to_array(),
        });
    }
    groups
}

/// The asset that explains the members best together: of the assets fitted to the most members,
/// the one with the least summed key (fit cost plus retrieval deficit; a tie, as between members
/// without a fit, goes to the asset the better-seen members chose). The members that join it:
/// those it was fitted to, and those whose retrieval score for it is close to their own best.
fn shared_asset<'a>(
    members: &[Member<'a>],
    alike: &[usize],
    options: &GroupOptions,
) -> Option<(&'a AssetRecord, Vec<usize>)> {
    // (asset, members fitted with it, summed key, pixels of the members that chose it)
    let mut tally: Vec<(&'a AssetRecord, usize, f32, usize)> = Vec::new();
    for &m in alike {
        let best_key = members[m].fitted.iter().map(|f| f.0).fold(f32::INFINITY, f32::min);
        for &(key, asset, _) in &members[m].fitted {
            let chose = if key <= best_key { members[m].obs.pixels } else { 0 };
            let key = if key.is_finite() { key } else { 1e3 };
            match tally.iter_mut().find(|t| t.0.meta.id == asset.meta.id) {
                Some(t) => {
                    t.1 += 1;
                    t.2 += key;
                    t.3 += chose;
                }
                None => tally.push((asset, 1, key, chose)),
            }
        }
    }
    let &(asset, ..) = tally.iter().max_by(|a, b| {
        a.1.cmp(&b.1)
            .then(b.2.total_cmp(&a.2))
            .then(a.3.cmp(&b.3))
            .then(b.0.meta.id.cmp(&a.0.meta.id))
    })?;
    let score = |m: usize| {
        members[m]
            .candidates
            .iter()
            .find(|(_, a)| a.meta.id == asset.meta.id)
            .map(|(s, _)| *s)
    };
    let best = |m: usize| members[m].candidates.first().map_or(f32::NEG_INFINITY, |c| c.0);
    let joined: Vec<usize> = alike
        .iter()
        .copied()
        .filter(|&m| {
            members[m].fitted.iter().any(|(_, a, _)| a.meta.id == asset.meta.id)
                || score(m).is_some_and(|s| s >= best(m) - options.score_gap)
        })
        .collect();
    (joined.len() >= 2).then_some((asset, joined))
}

/// The value nearest all others (least L1 distance, each other member's distance weighted by its
/// pixels, so the well-seen count most); a tie goes to the member seen with the most pixels.
fn medoid(scales: &[(Vec3, usize)]) -> Vec3 {
    scales
        .iter()
        .map(|(s, pixels)| {
            let cost: f32 = scales
                .iter()
                .map(|(t, w)| (*s - *t).abs().element_sum() * *w as f32)
                .sum();
            (cost, *pixels, *s)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)))
        .map_or(Vec3::ONE, |(_, _, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medoid_is_the_member_nearest_the_rest() {
        let scales = [1.0, 1.1, 0.98, 1.6, 0.95].map(|s| (Vec3::splat(s), 100));
        assert_eq!(medoid(&scales), Vec3::splat(1.0));
        // A well-seen member pulls the medoid to itself.
        let weighted = [
            (Vec3::splat(1.0), 100),
            (Vec3::splat(1.1), 100),
            (Vec3::splat(1.3), 1000),
        ];
        assert_eq!(medoid(&weighted), Vec3::splat(1.3));
        assert_eq!(medoid(&[(Vec3::splat(2.0), 5)]), Vec3::splat(2.0));
        // Two members are always tied: the better seen one wins.
        assert_eq!(
            medoid(&[(Vec3::splat(1.2), 300), (Vec3::splat(0.9), 900)]),
            Vec3::splat(0.9)
        );
    }
}
