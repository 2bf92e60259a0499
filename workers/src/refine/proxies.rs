//! The voxel proxies of a layout's objects, placed in the world, and the questions refinement asks
//! of them: how much two objects overlap, and how high the surface under a point of a parent is.

use std::collections::HashSet;
use std::sync::Arc;

use glam::{Mat4, Vec3};
use imaginarium_indexer::index::AssetIndex;
use imaginarium_indexer::index::voxels::VOXEL_MAX_DIM;
use imaginarium_shared::geometry::Aabb;
use imaginarium_shared::geometry::voxels::{PlacedVoxels, VoxelGrid};
use imaginarium_shared::layout::{Layout, PlacedObject, Relation};

use crate::scene::object_transform;

/// Objects thinner than this (rugs, posters lying flat) never collide: furniture stands on them.
pub const FLAT_M: f32 = 0.03;
/// Voxel centres tested per object during annealing (a uniform subsample; the final check uses all).
pub const SAMPLED_CENTRES: usize = 600;

/// One object's proxy and what refinement needs to know about it.
pub struct ObjectProxy {
    pub grid: Arc<VoxelGrid>,
    /// All occupied centres (canonical frame) and an even subsample of them.
    pub centres: Vec<Vec3>,
    pub sampled: Vec<Vec3>,
    /// Canonical size of the asset.
    pub extent: Vec3,
    pub collides: bool,
}

/// The proxy of an asset: from the index when it has one, else a solid box of its extent.
pub fn asset_proxy(index: &AssetIndex, asset_id: &str) -> Option<ObjectProxy> {
    let asset = index.asset(asset_id)?;
    let extent = Vec3::from(asset.extent_m);
    let grid = index.voxels.get(asset_id).cloned().unwrap_or_else(|| {
        let b = Aabb::canonical(extent);
        Arc::new(VoxelGrid::solid_box(b.min, b.max, VOXEL_MAX_DIM))
    });
    let centres = grid.centers();
    let stride = centres.len().div_ceil(SAMPLED_CENTRES).max(1);
    let sampled = centres.iter().step_by(stride).copied().collect();
    Some(ObjectProxy {
        grid,
        centres,
        sampled,
        extent,
        collides: extent.z >= FLAT_M,
    })
}

impl ObjectProxy {
    /// Placed with an object's transform; `full` tests every centre, else the subsample.
    pub fn place(&self, o: &PlacedObject, full: bool) -> PlacedVoxels {
        let centres = if full { &self.centres } else { &self.sampled };
        PlacedVoxels::new(Arc::clone(&self.grid), centres, object_transform(o))
    }

    /// World height of the surface under world point `p` (x, y), where the proxy has one.
    pub fn surface_under(&self, o: &PlacedObject, p: Vec3) -> Option<f32> {
        let world_from_local = object_transform(o);
        let local = world_from_local.inverse().transform_point3(p);
        let top = self.grid.surface_top(local.x, local.y)?;
        Some(world_from_local.transform_point3(Vec3::new(local.x, local.y, top)).z)
    }
}

/// The proxies of a layout's objects, in object order (`None` for an asset not in the index).
pub fn layout_proxies(index: &AssetIndex, layout: &Layout) -> Vec<Option<ObjectProxy>> {
    layout.objects.iter().map(|o| asset_proxy(index, &o.asset_id)).collect()
}

/// The 8 corners of an object's box (its asset's canonical extent, placed), in the world.
pub fn box_corners(o: &PlacedObject, extent: Vec3) -> [Vec3; 8] {
    let m = object_transform(o);
    Aabb::canonical(extent).corners().map(|c| m.transform_point3(c))
}

/// Bottom footprint sample points of an object (3 × 3, inset to 80 %; the centre is index 4), in
/// the world.
pub fn footprint(o: &PlacedObject, extent: Vec3) -> Vec<Vec3> {
    let m: Mat4 = object_transform(o);
    let mut out = Vec::with_capacity(9);
    for i in [-0.4f32, 0.0, 0.4] {
        for j in [-0.4f32, 0.0, 0.4] {
            out.push(m.transform_point3(Vec3::new(i * extent.x, j * extent.y, 0.0)));
        }
    }
    out
}

/// The highest surface of `parent` under the child's footprint; `None` unless the child's centre
/// is over the parent (what stands on an edge with its centre off it would tip).
pub fn support_height(
    child: &PlacedObject,
    child_extent: Vec3,
    parent: &PlacedObject,
    proxy: &ObjectProxy,
) -> Option<f32> {
    let points = footprint(child, child_extent);
    proxy.surface_under(parent, points[4])?;
    points
        .into_iter()
        .filter_map(|p| proxy.surface_under(parent, p))
        .reduce(f32::max)
}

/// Pairs that are meant to share space and are never counted as intersecting: an object and the
/// container it is inside.
pub fn exempt_pairs(layout: &Layout) -> HashSet<(usize, usize)> {
    let index_of = |id: &str| layout.objects.iter().position(|o| o.id == id);
    let mut out = HashSet::new();
    for (i, o) in layout.objects.iter().enumerate() {
        if o.relation == Relation::Inside
            && let Some(p) = o.parent.as_deref().and_then(index_of)
        {
            out.insert((i.min(p), i.max(p)));
        }
    }
    out
}

/// Overlap as a fraction of the smaller object's volume.
pub fn overlap_fraction(a: &PlacedVoxels, b: &PlacedVoxels) -> f32 {
    let v = a.overlap_volume(b);
    if v <= 0.0 {
        return 0.0;
    }
    v / a.volume().min(b.volume()).max(1e-6)
}
