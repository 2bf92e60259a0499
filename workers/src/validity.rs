//! Physical validity of a layout, measured on the assets' meshes (not on the index's voxel
//! proxies the optimiser uses): how many objects are supported, and how many pairs intersect.
//!
//! - An object on the floor, on another object or inside one is *supported* when the highest mesh
//!   surface under its footprint (3 × 3 points; the floor counts) that is at most 2 cm above its
//!   bottom is at most 2 cm below it. A wall-hung object must touch its wall (±2 cm), a
//!   ceiling-hung one the ceiling.
//! - Two objects *intersect* when their fine voxel grids (40 voxels along the longest side, built
//!   from the meshes) overlap by more than 1 % of the smaller one and 0.1 litre. Flat objects
//!   (rugs, under 3 cm) and an object with the container it is inside are never counted.

use glam::{Vec2, Vec3};
use imaginarium_shared::geometry::voxels::PlacedVoxels;
use imaginarium_shared::layout::{Layout, Relation};
use imaginarium_shared::mesh::Mesh;
use serde::Serialize;

use crate::refine::proxies::{FLAT_M, box_corners, exempt_pairs, footprint};
use crate::scene::object_transform;
use crate::shapes::ShapeCache;

pub const SUPPORT_TOLERANCE_M: f32 = 0.02;
const MIN_OVERLAP_FRACTION: f32 = 0.01;
const MIN_OVERLAP_M3: f32 = 1e-4;

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Validity {
    pub objects: usize,
    pub supported: usize,
    pub intersecting_pairs: usize,
    /// The ids of objects not supported, and of intersecting pairs.
    pub unsupported: Vec<String>,
    pub intersecting: Vec<(String, String)>,
}

/// The highest surface of a mesh above canonical point `p` that is not above `z_max`.
pub fn surface_below(mesh: &Mesh, p: Vec2, z_max: f32) -> Option<f32> {
    let mut best: Option<f32> = None;
    for prim in &mesh.primitives {
        for t in prim.indices.chunks_exact(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| Vec3::from(prim.positions[i as usize]));
            let (a2, b2, c2) = (a.truncate(), b.truncate(), c.truncate());
            let d = (b2 - a2).perp_dot(c2 - a2);
            if d.abs() < 1e-12 {
                continue;
            }
            let u = (p - a2).perp_dot(c2 - a2) / d;
            let v = (b2 - a2).perp_dot(p - a2) / d;
            if u >= 0.0 && v >= 0.0 && u + v <= 1.0 {
                let z = a.z + u * (b.z - a.z) + v * (c.z - a.z);
                if z <= z_max && best.is_none_or(|bz| z > bz) {
                    best = Some(z);
                }
            }
        }
    }
    best
}

fn extent(shapes: &ShapeCache, id: &str) -> Option<Vec3> {
    shapes.mesh(id).and_then(|m| m.bounds()).map(|b| b.size())
}

fn supported(layout: &Layout, shapes: &ShapeCache, i: usize) -> bool {
    let o = &layout.objects[i];
    let Some(size) = extent(shapes, &o.asset_id) else {
        return false;
    };
    let tol = SUPPORT_TOLERANCE_M;
    let corners = box_corners(o, size);
    match o.relation {
        Relation::Wall => layout.room.walls.iter().any(|w| {
            let d = corners
                .iter()
                .map(|c| w.plane.signed_distance(*c))
                .fold(f32::INFINITY, f32::min);
            d.abs() <= tol
        }),
        Relation::Ceiling => {
            let top = corners.iter().map(|c| c.z).fold(f32::NEG_INFINITY, f32::max);
            (top - layout.room.ceiling_height).abs() <= tol
        }
        Relation::Floor | Relation::On | Relation::Inside => {
            let bottom = corners.iter().map(|c| c.z).fold(f32::INFINITY, f32::min);
            let mut best = if bottom <= tol { Some(0.0f32) } else { None };
            for (j, other) in layout.objects.iter().enumerate() {
                if j == i {
                    continue;
                }
                let Some(mesh) = shapes.mesh(&other.asset_id) else {
                    continue;
                };
                let to_local = object_transform(other).inverse();
                let s = other.scale.z.max(1e-6);
                for p in footprint(o, size) {
                    let local = to_local.transform_point3(p);
                    let z_max = (bottom + tol - other.translation.z) / s;
                    if let Some(z) = surface_below(&mesh, local.truncate(), z_max) {
                        let world = other.translation.z + z * s;
                        best = Some(best.map_or(world, |b: f32| b.max(world)));
                    }
                }
            }
            best.is_some_and(|b| bottom - b <= tol)
        }
    }
}

/// Support and intersections of a layout.
pub fn validity(layout: &Layout, shapes: &ShapeCache) -> Validity {
    let n = layout.objects.len();
    let unsupported: Vec<String> = (0..n)
        .filter(|&i| !supported(layout, shapes, i))
        .map(|i| layout.objects[i].id.clone())
        .collect();
    let placed: Vec<Option<PlacedVoxels>> = layout
        .objects
        .iter()
        .map(|o| {
            let grid = shapes.fine_grid(&o.asset_id)?;
            let size = Vec3::from(grid.dims.map(|d| d as f32)) * grid.voxel;
            (size.z >= FLAT_M).then(|| {
                let centres = grid.centers();
                PlacedVoxels::new(grid, &centres, object_transform(o))
            })
        })
        .collect();
    let exempt = exempt_pairs(layout);
    let mut intersecting = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if exempt.contains(&(i, j)) {
                continue;
            }
            if let (Some(a), Some(b)) = (&placed[i], &placed[j]) {
                let v = a.overlap_volume(b);
                if v > MIN_OVERLAP_M3 && v > MIN_OVERLAP_FRACTION * a.volume().min(b.volume()) {
                    intersecting.push((layout.objects[i].id.clone(), layout.objects[j].id.clone()));
                }
            }
        }
    }
    Validity {
        objects: n,
        supported: n - unsupported.len(),
        intersecting_pairs: intersecting.len(),
        unsupported,
        intersecting,
    }
}
