//! Voxel proxies of asset meshes, for the intersection tests of layout refinement (paper §3.4).
//!
//! A proxy is a solid occupancy grid over the mesh's bounding box in its canonical frame: the
//! voxels the surface passes through, plus every voxel the outside cannot reach (the interior of
//! closed parts). The grid's outer faces lie exactly on the bounding box, so two objects resting on
//! each other's bounding faces do not overlap; overlap is counted between voxel centres and occupied
//! voxels, which tolerates half a voxel of contact.

use std::sync::Arc;

use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};

use super::Aabb;
use crate::mesh::Mesh;
use crate::{Error, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VoxelGrid {
    pub dims: [u32; 3],
    /// Lower corner of the grid in the asset's canonical frame (metres).
    pub min: Vec3,
    /// Size of one voxel along each axis (metres).
    pub voxel: Vec3,
    /// Occupancy, x fastest, then y, then z.
    pub occupied: Vec<bool>,
    /// Per (x, y) column, the highest surface point of the mesh in it (canonical z; NaN where the
    /// column holds no surface): what things placed on the asset rest on.
    pub column_top: Vec<f32>,
}

impl VoxelGrid {
    /// Voxelises a mesh with at most `max_dim` voxels along its longest side.
    pub fn from_mesh(mesh: &Mesh, max_dim: u32) -> Result<VoxelGrid> {
        let bounds = mesh
            .bounds()
            .ok_or_else(|| Error::invalid("mesh", "empty mesh cannot be voxelised"))?;
        let size = bounds.size();
        let longest = size.max_element();
        if !(longest.is_finite() && longest > 0.0) {
            return Err(Error::invalid("mesh", "degenerate bounds cannot be voxelised"));
        }
        let target = longest / max_dim.max(1) as f32;
        let dims = size
            .to_array()
            .map(|s| ((s / target).ceil() as u32).clamp(1, max_dim.max(1)));
        // Voxels sized so the grid spans the bounds exactly (thin sides get one voxel of their own size).
        let voxel = Vec3::new(
            (size.x / dims[0] as f32).max(1e-6),
            (size.y / dims[1] as f32).max(1e-6),
            (size.z / dims[2] as f32).max(1e-6),
        );
        let mut grid = VoxelGrid {
            dims,
            min: bounds.min,
            voxel,
            occupied: vec![false; (dims[0] * dims[1] * dims[2]) as usize],
            column_top: vec![f32::NAN; (dims[0] * dims[1]) as usize],
        };
        grid.mark_surface(mesh);
        grid.fill_interior();
        Ok(grid)
    }

    pub fn len(&self) -> usize {
        self.occupied.len()
    }

    /// The box the grid spans, in the canonical frame.
    pub fn bounds(&self) -> Aabb {
        let dims = Vec3::new(self.dims[0] as f32, self.dims[1] as f32, self.dims[2] as f32);
        Aabb {
            min: self.min,
            max: self.min + dims * self.voxel,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.occupied.is_empty()
    }

    fn index(&self, c: [u32; 3]) -> usize {
        (c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])) as usize
    }

    /// The voxel holding a point of the canonical frame, if inside the grid.
    pub fn cell_of(&self, p: Vec3) -> Option<[u32; 3]> {
        let f = (p - self.min) / self.voxel;
        let mut c = [0u32; 3];
        for k in 0..3 {
            if f[k].is_nan() || f[k] < 0.0 || f[k] > self.dims[k] as f32 {
                return None;
            }
            c[k] = (f[k] as u32).min(self.dims[k] - 1);
        }
        Some(c)
    }

    /// Whether a point of the canonical frame lies in an occupied voxel and not above the highest
    /// surface of its column (a voxel holding a surface reaches up to a voxel above it; what rests
    /// on that surface must not count as inside).
    pub fn contains(&self, p: Vec3) -> bool {
        self.cell_of(p).is_some_and(|c| {
            self.occupied[self.index(c)] && {
                let top = self.column_top[(c[0] + self.dims[0] * c[1]) as usize];
                top.is_nan() || p.z <= top + 1e-4
            }
        })
    }

    /// The highest surface under a canonical-frame point (x, y), if the column has one.
    pub fn surface_top(&self, x: f32, y: f32) -> Option<f32> {
        let f = (glam::Vec2::new(x, y) - self.min.truncate()) / self.voxel.truncate();
        if f.is_nan() || f.x < 0.0 || f.y < 0.0 || f.x > self.dims[0] as f32 || f.y > self.dims[1] as f32 {
            return None;
        }
        let (cx, cy) = ((f.x as u32).min(self.dims[0] - 1), (f.y as u32).min(self.dims[1] - 1));
        let top = self.column_top[(cx + self.dims[0] * cy) as usize];
        top.is_finite().then_some(top)
    }

    /// A solid box grid over `[lo, hi]`: the proxy of an asset whose mesh could not be voxelised.
    pub fn solid_box(lo: Vec3, hi: Vec3, max_dim: u32) -> VoxelGrid {
        let size = (hi - lo).max(Vec3::splat(1e-3));
        let target = size.max_element() / max_dim.max(1) as f32;
        let dims = size
            .to_array()
            .map(|s| ((s / target).ceil() as u32).clamp(1, max_dim.max(1)));
        let n = (dims[0] * dims[1] * dims[2]) as usize;
        VoxelGrid {
            dims,
            min: lo,
            voxel: size / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32),
            occupied: vec![true; n],
            column_top: vec![lo.z + size.z; (dims[0] * dims[1]) as usize],
        }
    }

    /// Centres of the occupied voxels, in the canonical frame, each kept at or below its column's
    /// highest surface (the centre of the voxel holding a surface may lie above it).
    pub fn centers(&self) -> Vec<Vec3> {
        let mut out = Vec::new();
        for z in 0..self.dims[2] {
            for y in 0..self.dims[1] {
                for x in 0..self.dims[0] {
                    if self.occupied[self.index([x, y, z])] {
                        let mut c = self.min + (Vec3::new(x as f32, y as f32, z as f32) + 0.5) * self.voxel;
                        let top = self.column_top[(x + self.dims[0] * y) as usize];
                        if top.is_finite() {
                            c.z = c.z.min(top - 1e-3);
                        }
                        out.push(c);
                    }
                }
            }
        }
        out
    }

    pub fn occupied_count(&self) -> usize {
        self.occupied.iter().filter(|o| **o).count()
    }

    pub fn voxel_volume(&self) -> f32 {
        self.voxel.x * self.voxel.y * self.voxel.z
    }

    /// Solid volume in the canonical frame, m³.
    pub fn volume(&self) -> f32 {
        self.occupied_count() as f32 * self.voxel_volume()
    }

    /// Marks every voxel a triangle passes through, by sampling each triangle at under half a
    /// voxel's spacing.
    fn mark_surface(&mut self, mesh: &Mesh) {
        let step = 0.5 * self.voxel.min_element();
        for p in &mesh.primitives {
            for t in p.indices.chunks_exact(3) {
                let [a, b, c] = [t[0], t[1], t[2]].map(|i| Vec3::from(p.positions[i as usize]));
                let longest = (b - a).length().max((c - a).length()).max((c - b).length());
                let n = ((longest / step).ceil() as u32).clamp(1, 512);
                for i in 0..=n {
                    for j in 0..=(n - i) {
                        let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                        let q = a + u * (b - a) + v * (c - a);
                        if let Some(cell) = self.cell_of(q) {
                            let k = self.index(cell);
                            self.occupied[k] = true;
                            let top = &mut self.column_top[(cell[0] + self.dims[0] * cell[1]) as usize];
                            if top.is_nan() || *top < q.z {
                                *top = q.z;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Flood-fills the outside from the grid's border (6-connected); whatever it cannot reach is
    /// interior and becomes solid.
    fn fill_interior(&mut self) {
        let [nx, ny, nz] = self.dims;
        let mut outside = vec![false; self.occupied.len()];
        let mut stack: Vec<[u32; 3]> = Vec::new();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let border = x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1;
                    if border && !self.occupied[self.index([x, y, z])] {
                        let k = self.index([x, y, z]);
                        outside[k] = true;
                        stack.push([x, y, z]);
                    }
                }
            }
        }
        while let Some([x, y, z]) = stack.pop() {
            let neighbours = [
                (x > 0).then(|| [x - 1, y, z]),
                (x + 1 < nx).then(|| [x + 1, y, z]),
                (y > 0).then(|| [x, y - 1, z]),
                (y + 1 < ny).then(|| [x, y + 1, z]),
                (z > 0).then(|| [x, y, z - 1]),
                (z + 1 < nz).then(|| [x, y, z + 1]),
            ];
            for c in neighbours.into_iter().flatten() {
                let k = self.index(c);
                if !outside[k] && !self.occupied[k] {
                    outside[k] = true;
                    stack.push(c);
                }
            }
        }
        for (o, out) in self.occupied.iter_mut().zip(outside) {
            *o = !out;
        }
    }
}

/// A proxy placed in the world: its occupied centres already transformed, and the world AABB.
#[derive(Debug, Clone)]
pub struct PlacedVoxels {
    pub grid: Arc<VoxelGrid>,
    /// World from canonical (translation · rotation · scale).
    pub world_from_local: Mat4,
    pub local_from_world: Mat4,
    pub world_centers: Vec<Vec3>,
    pub aabb_min: Vec3,
    pub aabb_max: Vec3,
    /// World volume each tested centre stands for (one voxel, more when subsampled).
    pub voxel_volume: f32,
}

impl PlacedVoxels {
    /// `centers`: the (possibly subsampled) occupied centres to test, in the canonical frame.
    pub fn new(grid: Arc<VoxelGrid>, centers: &[Vec3], world_from_local: Mat4) -> PlacedVoxels {
        let world_centers: Vec<Vec3> = centers.iter().map(|c| world_from_local.transform_point3(*c)).collect();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for c in grid.bounds().corners() {
            let w = world_from_local.transform_point3(c);
            lo = lo.min(w);
            hi = hi.max(w);
        }
        let det = world_from_local.determinant().abs();
        PlacedVoxels {
            world_from_local,
            local_from_world: world_from_local.inverse(),
            world_centers,
            aabb_min: lo,
            aabb_max: hi,
            voxel_volume: grid.voxel_volume() * det * (grid.occupied_count() as f32 / centers.len().max(1) as f32),
            grid,
        }
    }

    pub fn volume(&self) -> f32 {
        self.world_centers.len() as f32 * self.voxel_volume
    }

    /// Moves the placement by a world translation (cheaper than rebuilding).
    pub fn translate(&mut self, d: Vec3) {
        for c in &mut self.world_centers {
            *c += d;
        }
        self.aabb_min += d;
        self.aabb_max += d;
        self.world_from_local = Mat4::from_translation(d) * self.world_from_local;
        self.local_from_world = self.world_from_local.inverse();
    }

    fn aabbs_overlap(&self, other: &PlacedVoxels) -> bool {
        self.aabb_min.cmplt(other.aabb_max).all() && other.aabb_min.cmplt(self.aabb_max).all()
    }

    /// Estimated overlap volume (m³): the mean of "my centres in your voxels" and the reverse.
    pub fn overlap_volume(&self, other: &PlacedVoxels) -> f32 {
        if !self.aabbs_overlap(other) {
            return 0.0;
        }
        let inside = |a: &PlacedVoxels, b: &PlacedVoxels| {
            a.world_centers
                .iter()
                .filter(|c| {
                    c.cmpgt(b.aabb_min).all()
                        && c.cmplt(b.aabb_max).all()
                        && b.grid.contains(b.local_from_world.transform_point3(**c))
                })
                .count() as f32
                * a.voxel_volume
        };
        0.5 * (inside(self, other) + inside(other, self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_mesh(lo: Vec3, hi: Vec3) -> Mesh {
        Mesh::closed_box(Aabb { min: lo, max: hi }, [1.0, 1.0, 1.0])
    }

    #[test]
    fn a_closed_box_is_solid_and_its_volume_is_right() {
        let g = VoxelGrid::from_mesh(&box_mesh(Vec3::new(-1.0, -0.5, 0.0), Vec3::new(1.0, 0.5, 1.0)), 16).unwrap();
        assert_eq!(g.dims, [16, 8, 8]);
        assert_eq!(g.occupied_count(), g.len(), "interior filled");
        assert!((g.volume() - 2.0).abs() < 1e-4);
        assert!(g.contains(Vec3::new(0.0, 0.0, 0.5)));
        assert!(!g.contains(Vec3::new(0.0, 0.0, 1.2)));
        assert_eq!(g.surface_top(0.3, 0.2), Some(1.0));
        assert_eq!(g.surface_top(1.3, 0.2), None);
    }

    #[test]
    fn a_bowl_open_at_the_top_stays_hollow() {
        // Five faces of a box (no lid): the inside is reachable from the outside.
        // Faces in order: bottom, top, ...; drop the top.
        let mut m = box_mesh(Vec3::ZERO, Vec3::ONE);
        m.primitives[0].indices.drain(6..12);
        let g = VoxelGrid::from_mesh(&m, 10).unwrap();
        assert!(!g.contains(Vec3::new(0.5, 0.5, 0.5)), "the hollow is empty");
        assert!(g.contains(Vec3::new(0.5, 0.5, 0.0)), "the bottom is there");
        assert!(
            !g.contains(Vec3::new(0.5, 0.5, 0.02)),
            "but nothing above it in its voxel"
        );
        assert!(g.occupied_count() < g.len() / 2);
        let top = g.surface_top(0.5, 0.5).unwrap();
        assert!(top < 0.06, "inside the bowl the highest surface is its bottom: {top}");
        assert!((g.surface_top(0.02, 0.5).unwrap() - 1.0).abs() < 1e-5, "the rim");
    }

    #[test]
    fn overlap_of_placed_boxes_matches_hand_computed_volumes() {
        let g = Arc::new(
            VoxelGrid::from_mesh(&box_mesh(Vec3::new(-0.5, -0.5, 0.0), Vec3::new(0.5, 0.5, 1.0)), 20).unwrap(),
        );
        let centers = g.centers();
        let a = PlacedVoxels::new(g.clone(), &centers, Mat4::IDENTITY);
        // Half a metre to the side: overlap 0.5 × 1 × 1.
        let b = PlacedVoxels::new(g.clone(), &centers, Mat4::from_translation(Vec3::new(0.5, 0.0, 0.0)));
        assert!((a.overlap_volume(&b) - 0.5).abs() < 0.03, "{}", a.overlap_volume(&b));
        // Stacked exactly on top: touching, no overlap.
        let c = PlacedVoxels::new(g.clone(), &centers, Mat4::from_translation(Vec3::new(0.2, 0.1, 1.0)));
        assert_eq!(a.overlap_volume(&c), 0.0);
        // Scaled ×2 and rotated 45° about Z, centred: overlaps the whole unit box (volume 1).
        let big = Mat4::from_rotation_z(std::f32::consts::FRAC_PI_4) * Mat4::from_scale(Vec3::new(2.0, 2.0, 1.0));
        let d = PlacedVoxels::new(g.clone(), &centers, big);
        assert!((d.volume() - 4.0).abs() < 0.01);
        // (A rotated lattice of 0.1 m spacing counts a 1 m square to within about a tenth.)
        assert!((a.overlap_volume(&d) - 1.0).abs() < 0.1, "{}", a.overlap_volume(&d));
        // Subsampled centres estimate the same overlap.
        let every_third: Vec<Vec3> = centers.iter().step_by(3).copied().collect();
        let s = PlacedVoxels::new(
            g.clone(),
            &every_third,
            Mat4::from_translation(Vec3::new(0.5, 0.0, 0.0)),
        );
        assert!((a.overlap_volume(&s) - 0.5).abs() < 0.05, "{}", a.overlap_volume(&s));
        let mut e = b.clone();
        e.translate(Vec3::new(0.5, 0.0, 0.0));
        assert_eq!(a.overlap_volume(&e), 0.0, "moved to touching");
    }
}
