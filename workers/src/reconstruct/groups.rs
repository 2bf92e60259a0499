//! Groups of repeated objects (the authors' scene-graph groups): instances of one category that
//! look alike and are alike in size — four dining chairs around a table — share one retrieved
//! asset and one scale, the medoid of their scales. Each instance alone may retrieve a different
//! chair (occlusion, a view from behind); the group decides together, which keeps the scene
//! consistent and lets the well-seen members carry the poorly seen ones.

use glam::{Quat, Vec3};
use imaginarium_indexer::features::ViewFeatures;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::layout::{ObjectGroup, PlacedObject};

use super::{ObjectChoice, PoseContext, estimate_pose, object_id};
use crate::analysis::ObservedObject;

/// What grouping needs to know of one placed object.
pub(super) struct Member<'a> {
    pub obs: ObservedObject,
    pub features: ViewFeatures,
    /// Retrieval candidates and their scores (after the aspect term), best first.
    pub candidates: Vec<(f32, &'a AssetRecord)>,
}

/// How alike the members of a group must be.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupOptions {
    /// Largest shortfall of the shared asset's retrieval score below a member's own best: the
    /// appearance test (a member that looks unlike the shared asset stays alone).
    pub score_gap: f32,
    /// Largest relative difference between a member's placed height and the group's median.
    pub height_tolerance: f32,
}

impl Default for GroupOptions {
    fn default() -> Self {
        GroupOptions {
            score_gap: 0.05,
            height_tolerance: 0.25,
        }
    }
}

/// Forms the groups among `objects` (placed from `members`, matched by id), gives every member of
/// a group the group's asset (re-estimating the pose of those that had another) and the medoid
/// scale, and returns the groups for the scene graph.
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
        if same.len() < 2 {
            continue;
        }
        let Some((asset, joined)) = shared_asset(members, &same, options) else {
            continue;
        };
        let mut group: Vec<usize> = Vec::new();
        for &m in &joined {
            let Some(at) = placed[m] else { continue };
            if objects[at].asset_id != asset.meta.id {
                let pose = estimate_pose(ctx, &members[m].obs, &members[m].features, asset);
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
                }
            }
            group.push(at);
        }
        // Alike in size too: a member far from the group's median height is another object.
        let extent = Vec3::from(asset.extent_m);
        let mut heights: Vec<f32> = group.iter().map(|&at| objects[at].scale.z * extent.z).collect();
        heights.sort_by(f32::total_cmp);
        let median = heights[heights.len() / 2];
        group.retain(|&at| ((objects[at].scale.z * extent.z) / median - 1.0).abs() <= options.height_tolerance);
        if group.len() < 2 {
            continue;
        }
        let pixels = |at: usize| {
            (0..members.len())
                .find(|&m| placed[m] == Some(at))
                .map_or(0, |m| members[m].obs.pixels)
        };
        let scale = medoid(
            &group
                .iter()
                .map(|&at| (objects[at].scale, pixels(at)))
                .collect::<Vec<_>>(),
        );
        for &at in &group {
            objects[at].scale = scale;
        }
        let mut ids: Vec<String> = group.iter().map(|&at| objects[at].id.clone()).collect();
        ids.sort();
        groups.push(ObjectGroup {
            members: ids,
            asset_id: asset.meta.id.clone(),
            scale: scale.to_array(),
        });
    }
    groups
}

/// The asset the members of one category agree on best — the largest sum of their scores among
/// the assets every member retrieved — and the members it is close enough to their own best for.
fn shared_asset<'a>(
    members: &[Member<'a>],
    same: &[usize],
    options: &GroupOptions,
) -> Option<(&'a AssetRecord, Vec<usize>)> {
    let score = |m: usize, id: &str| {
        members[m]
            .candidates
            .iter()
            .find(|(_, a)| a.meta.id == id)
            .map(|(s, _)| *s)
    };
    let best = |m: usize| members[m].candidates.first().map_or(f32::NEG_INFINITY, |c| c.0);
    let mut choice: Option<(f32, &'a AssetRecord)> = None;
    for &(_, asset) in members[same[0]].candidates.iter() {
        let scores: Option<Vec<f32>> = same.iter().map(|&m| score(m, &asset.meta.id)).collect();
        let Some(scores) = scores else { continue };
        let total: f32 = scores.iter().sum();
        if choice.is_none_or(|(t, _)| total > t) {
            choice = Some((total, asset));
        }
    }
    let (_, asset) = choice?;
    let joined: Vec<usize> = same
        .iter()
        .copied()
        .filter(|&m| score(m, &asset.meta.id).is_some_and(|s| s >= best(m) - options.score_gap))
        .collect();
    (joined.len() >= 2).then_some((asset, joined))
}

/// The scale nearest all others (least summed L1 distance); a tie (always, with two members)
/// goes to the member seen with the most pixels.
fn medoid(scales: &[(Vec3, usize)]) -> Vec3 {
    scales
        .iter()
        .map(|(s, pixels)| {
            (
                scales.iter().map(|(t, _)| (*s - *t).abs().element_sum()).sum::<f32>(),
                *pixels,
                *s,
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)))
        .map_or(Vec3::ONE, |(_, _, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medoid_is_the_member_nearest_the_rest() {
        let scales = [1.0, 1.1, 0.98, 1.6].map(|s| (Vec3::splat(s), 100));
        assert_eq!(medoid(&scales), Vec3::splat(1.0));
        assert_eq!(medoid(&[(Vec3::splat(2.0), 5)]), Vec3::splat(2.0));
        // Two members are always tied: the better seen one wins.
        assert_eq!(
            medoid(&[(Vec3::splat(1.2), 300), (Vec3::splat(0.9), 900)]),
            Vec3::splat(0.9)
        );
    }
}
