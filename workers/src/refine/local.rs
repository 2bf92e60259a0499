//! Local refinement along the scene graph: objects flagged `align_to_wall` turn to face away from
//! their wall (and wall-hung ones move into contact with it, where it is near); objects inside a
//! container take its orientation and sit on the nearest internal subspace by d_vertical, shrunk
//! to fit it.

use glam::{Quat, Vec3};
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::geometry::rotation::yaw_facing;
use imaginarium_shared::layout::{Layout, Relation};

/// Applies the local rules in place; returns how many objects changed. A wall-hung object whose
/// wall lies more than `max_snap_m` from its back stays where the depth put it, unturned, and the
/// layout's violations say so: under depth and mask errors such a wall is the wrong one (measured
/// under `--perception realistic`: pictures and curtains moved 0.7–2.8 m onto a side wall).
pub fn refine_local(layout: &mut Layout, index: &AssetIndex, max_snap_m: f32) -> usize {
    let mut changed = 0;
    let walls = layout.room.walls.clone();
    let wall_of = layout.scene_graph.wall_of();
    for o in layout.objects.iter_mut() {
        let Some(asset) = index.asset(&o.asset_id) else {
            continue;
        };
        let Some(wall) = wall_of.get(&o.id).and_then(|&w| walls.get(w)) else {
            continue;
        };
        if !asset.meta.align_to_wall && o.relation != Relation::Wall {
            continue;
        }
        let n = wall.plane.normal.truncate().normalize_or_zero();
        if n == glam::Vec2::ZERO {
            continue;
        }
        if o.relation == Relation::Wall {
            // Back (+Y in the asset frame) against the wall: centre half a depth in front of it.
            let depth = asset.extent_m[1] * o.scale.y;
            let gap = wall.plane.signed_distance(o.translation) - 0.5 * depth;
            if gap.abs() > max_snap_m {
                layout.provenance.violations.push(format!(
                    "{} left {:.2} m {} its wall: the depth puts it there",
                    o.id,
                    gap.abs(),
                    if gap > 0.0 { "in front of" } else { "behind" }
                ));
                continue;
            }
            o.translation -= wall.plane.normal * gap;
        }
        o.rotation = Quat::from_rotation_z(yaw_facing(n));
        changed += 1;
    }
    // Inside containers: the container's yaw, on the nearest subspace floor.
    let parents: Vec<(String, Quat, Vec3, Vec3, String)> = layout
        .objects
        .iter()
        .map(|p| (p.id.clone(), p.rotation, p.translation, p.scale, p.asset_id.clone()))
        .collect();
    for o in layout.objects.iter_mut().filter(|o| o.relation == Relation::Inside) {
        let Some((_, rot, pos, scale, asset_id)) = parents.iter().find(|p| Some(&p.0) == o.parent.as_ref()) else {
            continue;
        };
        let Some(container) = index.asset(asset_id) else {
            continue;
        };
        let local = rot.inverse() * (o.translation - *pos) / *scale;
        // The shelf it rests on: the highest subspace floor not above its bottom (a little slack
        // for depth noise), else the nearest by d_vertical.
        let floor_of = |s: &imaginarium_shared::asset::Subspace| s.center[2] - 0.5 * s.size[2];
        let subspaces = container.subspaces();
        let below = subspaces
            .iter()
            .filter(|s| floor_of(s) <= local.z + 0.03)
            .max_by(|a, b| floor_of(a).total_cmp(&floor_of(b)));
        let nearest = || {
            subspaces
                .iter()
                .min_by(|a, b| (floor_of(a) - local.z).abs().total_cmp(&(floor_of(b) - local.z).abs()))
        };
        let Some(sub) = below.or_else(nearest) else {
            continue;
        };
        let floor = sub.center[2] - 0.5 * sub.size[2];
        let inside = Vec3::new(
            local
                .x
                .clamp(sub.center[0] - 0.5 * sub.size[0], sub.center[0] + 0.5 * sub.size[0]),
            sub.center[1],
            floor,
        );
        o.translation = *pos + *rot * (inside * *scale);
        o.rotation = *rot;
        o.subspace = Some(sub.name.clone());
        if let Some(a) = index.asset(&o.asset_id) {
            let room = Vec3::from(sub.size) * *scale;
            let need = Vec3::from(a.extent_m) * o.scale;
            let shrink = (room / need.max(Vec3::splat(1e-4))).min_element();
            if shrink < 1.0 {
                o.scale *= shrink.max(0.1);
            }
        }
        changed += 1;
    }
    changed
}
