//! What a segmenter gets wrong, caught from the scene itself: a mask holding two touching
//! objects of one category ([`split_merged`]), one object in two masks ([`duplicates`]), and a
//! mask on a bare patch of floor or wall ([`lies_on_room_surface`]).

use std::collections::HashMap;

use glam::Vec3;
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::Obb;
use imaginarium_shared::layout::{PlacedObject, Relation};

use super::pose::MIN_FIT_POINTS;
use crate::analysis::ObservedObject;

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
pub(super) fn duplicates(
    objects: &[PlacedObject],
    index: &AssetIndex,
    pixels: &HashMap<String, usize>,
) -> Vec<(String, String)> {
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

/// Points within this distance of a room surface lie on it.
const ON_SURFACE_M: f32 = 0.025;
/// Share of an object's points that must lie on one floor or wall plane for its mask to be a patch
/// of that surface.
const ON_SURFACE_SHARE: f32 = 0.9;
/// Assets thinner than this (m) can lie flat on a surface.
const FLAT_M: f32 = 0.08;

/// The room surface (`floor` or `wall`) nearly all of an object's points lie on, if any.
pub(super) fn lies_on_room_surface(
    obs: &ObservedObject,
    room: &imaginarium_shared::layout::Room,
) -> Option<&'static str> {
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
pub(super) fn flat_class(index: &AssetIndex, class: &str) -> bool {
    index
        .assets
        .iter()
        .filter(|a| a.meta.retrieval_class == class)
        .any(|a| a.extent_m.iter().copied().fold(f32::INFINITY, f32::min) < FLAT_M)
}
