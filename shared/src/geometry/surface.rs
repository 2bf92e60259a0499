//! Points spread evenly over a mesh's surface, with a closest-point grid around them: what fitting
//! a model to depth points needs (the nearest surface point and its normal in constant time per
//! query, for thousands of queries per object).

use glam::Vec3;

use super::Aabb;
use crate::mesh::Mesh;
use crate::{Error, Result};

/// Cells along the longest side of the closest-point grid.
const GRID_CELLS: f32 = 96.0;

/// Surface samples of a mesh (its own frame) and, for every cell of a padded grid around it, the
/// sample nearest the cell's centre.
#[derive(Debug, Clone)]
pub struct SurfaceSamples {
    pub points: Vec<Vec3>,
    /// Unit face normals (sign as the triangle winds; fitting uses them as lines).
    pub normals: Vec<Vec3>,
    /// Typical distance between neighbouring samples, √(area / count): a point this far along the
    /// surface from its nearest sample may still lie on it.
    pub spacing: f32,
    origin: Vec3,
    cell: f32,
    dims: [usize; 3],
    nearest: Vec<u32>,
}

/// Length of an offset from a surface sample with unit normal `normal`: all of it along the normal,
/// along the surface only what exceeds `spacing`.
pub fn spacing_aware_distance(offset: Vec3, normal: Vec3, spacing: f32) -> f32 {
    let along_normal = normal.dot(offset);
    let tangential = (offset - along_normal * normal).length();
    along_normal.hypot((tangential - spacing).max(0.0))
}

/// The R2 low-discrepancy sequence (Roberts 2018): even, deterministic points in the unit square.
fn r2(k: usize) -> (f32, f32) {
    const G: f64 = 1.324_717_957_244_746;
    let (a1, a2) = (1.0 / G, 1.0 / (G * G));
    let k = k as f64;
    ((0.5 + a1 * k).fract() as f32, (0.5 + a2 * k).fract() as f32)
}

/// Where on the mesh a surface sample lies: its primitive, its triangle (the `triangle`-th three
/// indices of the primitive) and its barycentric coordinates `(u, v)` from the triangle's first
/// corner — what a caller needs to look up the colour or texture there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSpot {
    pub primitive: usize,
    pub triangle: usize,
    pub u: f32,
    pub v: f32,
}

/// About `count` points spread over the triangles in proportion to their area, on a fixed
/// low-discrepancy pattern (the same mesh, the same points), with their unit face normals and the
/// mesh's total area.
pub fn spread_over_surface(mesh: &Mesh, count: usize) -> Result<(Vec<Vec3>, Vec<Vec3>, f32)> {
    let spread = spread_over_surface_with_spots(mesh, count)?;
    Ok((spread.points, spread.normals, spread.area))
}

/// Points spread over a mesh's surface ([`spread_over_surface_with_spots`]).
#[derive(Debug, Clone)]
pub struct SurfaceSpread {
    pub points: Vec<Vec3>,
    /// Unit face normal at each point.
    pub normals: Vec<Vec3>,
    /// Where on the mesh each point lies.
    pub spots: Vec<SurfaceSpot>,
    /// The mesh's total surface area.
    pub area: f32,
}

/// [`spread_over_surface`], also saying where on the mesh each point lies.
pub fn spread_over_surface_with_spots(mesh: &Mesh, count: usize) -> Result<SurfaceSpread> {
    let triangles: Vec<(usize, usize, [Vec3; 3])> = mesh
        .primitives
        .iter()
        .enumerate()
        .flat_map(|(k, p)| {
            p.indices.chunks_exact(3).enumerate().filter_map(move |(j, t)| {
                let at = |i: u32| p.positions.get(i as usize).map(|v| Vec3::from(*v));
                Some((k, j, [at(t[0])?, at(t[1])?, at(t[2])?]))
            })
        })
        .collect();
    let area = |t: &[Vec3; 3]| 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
    let total: f32 = triangles.iter().map(|(_, _, t)| area(t)).sum();
    if total.is_nan() || total <= 1e-9 || !total.is_finite() {
        return Err(Error::invalid("mesh", "it has no surface to sample"));
    }
    let (mut points, mut normals, mut spots) = (
        Vec::with_capacity(count),
        Vec::with_capacity(count),
        Vec::with_capacity(count),
    );
    // Error diffusion: each triangle takes its share plus what smaller ones before it left over.
    let mut owed = 0.0f32;
    for (primitive, triangle, t) in &triangles {
        owed += area(t) / total * count as f32;
        let Some(normal) = (t[1] - t[0]).cross(t[2] - t[0]).try_normalize() else {
            continue;
        };
        while owed >= 1.0 {
            owed -= 1.0;
            let (mut u, mut v) = r2(points.len());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            points.push(t[0] + u * (t[1] - t[0]) + v * (t[2] - t[0]));
            normals.push(normal);
            spots.push(SurfaceSpot {
                primitive: *primitive,
                triangle: *triangle,
                u,
                v,
            });
        }
    }
    if points.is_empty() {
        return Err(Error::invalid("mesh", "it has no surface to sample"));
    }
    Ok(SurfaceSpread {
        points,
        normals,
        spots,
        area: total,
    })
}

impl SurfaceSamples {
    /// About `count` points, spread over the triangles in proportion to their area.
    pub fn from_mesh(mesh: &Mesh, count: usize) -> Result<SurfaceSamples> {
        let (points, normals, total) = spread_over_surface(mesh, count)?;
        let spacing = (total / points.len() as f32).sqrt();
        Ok(Self::with_grid(points, normals, spacing))
    }

    /// Distance from `p` to the surface near sample `j`: the offset along the sample's normal,
    /// and along the surface only what exceeds the sample spacing.
    pub fn distance_near(&self, j: usize, p: Vec3) -> f32 {
        spacing_aware_distance(p - self.points[j], self.normals[j], self.spacing)
    }

    fn with_grid(points: Vec<Vec3>, normals: Vec<Vec3>, spacing: f32) -> SurfaceSamples {
        let bounds = Aabb::from_points(points.iter().copied()).unwrap_or(Aabb {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
        });
        let pad = 0.15 * bounds.size().max_element() + 0.1;
        let origin = bounds.min - Vec3::splat(pad);
        let size = bounds.size() + Vec3::splat(2.0 * pad);
        let cell = size.max_element() / GRID_CELLS;
        let dims = [0, 1, 2].map(|k| ((size[k] / cell).ceil() as usize).max(1));
        let mut s = SurfaceSamples {
            points,
            normals,
            spacing,
            origin,
            cell,
            dims,
            nearest: vec![u32::MAX; dims[0] * dims[1] * dims[2]],
        };
        s.fill_grid();
        s
    }

    fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    fn cell_of(&self, p: Vec3) -> [usize; 3] {
        let f = (p - self.origin) / self.cell;
        [0, 1, 2].map(|k| (f[k].max(0.0) as usize).min(self.dims[k] - 1))
    }

    fn cell_center(&self, c: [usize; 3]) -> Vec3 {
        self.origin + (Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) + 0.5) * self.cell
    }

    /// Seeds the cells holding samples, then propagates the nearest sample through the grid with a
    /// forward and a backward sweep over all 26 neighbours (as Danielsson's distance transform).
    fn fill_grid(&mut self) {
        for (i, p) in self.points.iter().enumerate() {
            let c = self.cell_of(*p);
            let k = self.cell_index(c);
            let centre = self.cell_center(c);
            let current = self.nearest[k];
            if current == u32::MAX
                || p.distance_squared(centre) < self.points[current as usize].distance_squared(centre)
            {
                self.nearest[k] = i as u32;
            }
        }
        let [nx, ny, nz] = self.dims;
        // The 27 cells around a cell (itself included), z outermost as the sweep visits them, as
        // offsets in the flat grid: inside the border every one exists, so the sweep reads them
        // without bounds checks (the border's cells take the checked path; both see the same
        // neighbours in the same order, so the grid is the same).
        let neighbours: Vec<([i64; 3], isize)> = (-1i64..=1)
            .flat_map(|dz| (-1i64..=1).flat_map(move |dy| (-1i64..=1).map(move |dx| [dx, dy, dz])))
            .map(|d| (d, (d[2] * (nx * ny) as i64 + d[1] * nx as i64 + d[0]) as isize))
            .collect();
        for backward in [false, true, false, true] {
            for step in 0..nx * ny * nz {
                let k = if backward { nx * ny * nz - 1 - step } else { step };
                let c = [k % nx, (k / nx) % ny, k / (nx * ny)];
                let centre = self.cell_center(c);
                let mut best = self.nearest[k];
                let mut best_d = if best == u32::MAX {
                    f32::INFINITY
                } else {
                    self.points[best as usize].distance_squared(centre)
                };
                let interior = (0..3).all(|a| c[a] >= 1 && c[a] + 1 < self.dims[a]);
                // Neighbouring cells mostly hold the same sample: one already weighed cannot win
                // again (a win needs strictly nearer), so it is not weighed twice in a row.
                let mut weighed = best;
                for &(d, offset) in &neighbours {
                    let j = if interior {
                        self.nearest[(k as isize + offset) as usize]
                    } else {
                        let n = [0, 1, 2].map(|a| c[a] as i64 + d[a]);
                        if n.iter().zip(&self.dims).any(|(&v, &size)| v < 0 || v >= size as i64) {
                            continue;
                        }
                        self.nearest[self.cell_index(n.map(|v| v as usize))]
                    };
                    if j != u32::MAX && j != weighed {
                        weighed = j;
                        let d = self.points[j as usize].distance_squared(centre);
                        if d < best_d {
                            (best, best_d) = (j, d);
                        }
                    }
                }
                self.nearest[k] = best;
            }
        }
    }

    /// Index of the sample nearest `p` (the best of its cell's and the six face neighbours'
    /// entries; points outside the grid use its border cells).
    pub fn nearest(&self, p: Vec3) -> usize {
        let c = self.cell_of(p);
        let mut best = (f32::INFINITY, 0usize);
        let offsets = [
            [0, 0, 0],
            [-1, 0, 0],
            [1, 0, 0],
            [0, -1, 0],
            [0, 1, 0],
            [0, 0, -1],
            [0, 0, 1],
        ];
        for o in offsets {
            let n = [0, 1, 2].map(|k| c[k] as i64 + o[k]);
            if n.iter().zip(&self.dims).any(|(&v, &d)| v < 0 || v >= d as i64) {
                continue;
            }
            let j = self.nearest[self.cell_index(n.map(|v| v as usize))] as usize;
            if let Some(q) = self.points.get(j) {
                let d = q.distance_squared(p);
                if d < best.0 {
                    best = (d, j);
                }
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_cover_a_box_evenly_and_the_grid_finds_the_nearest() {
        let b = Aabb {
            min: Vec3::new(-0.5, -0.25, 0.0),
            max: Vec3::new(0.5, 0.25, 1.0),
        };
        let s = SurfaceSamples::from_mesh(&Mesh::closed_box(b, [1.0; 3]), 2000).unwrap();
        assert!((1990..=2000).contains(&s.points.len()), "{}", s.points.len());
        // Every sample on a face, with that face's normal.
        for (p, n) in s.points.iter().zip(&s.normals) {
            let on_x = (p.x.abs() - 0.5).abs() < 1e-5 && n.x.abs() > 0.999;
            let on_y = (p.y.abs() - 0.25).abs() < 1e-5 && n.y.abs() > 0.999;
            let on_z = (p.z.abs() < 1e-5 || (p.z - 1.0).abs() < 1e-5) && n.z.abs() > 0.999;
            assert!(on_x || on_y || on_z, "{p} {n}");
        }
        // Area-proportional: the top (0.5 m² of 4 m²) holds an eighth of the samples.
        let top = s.points.iter().filter(|p| (p.z - 1.0).abs() < 1e-5).count() as f32;
        assert!((top / s.points.len() as f32 - 0.125).abs() < 0.01, "{top}");
        // 20 cm above the top: the nearest sample is on the top, about straight below.
        // Spacing: √(4 m² / 2000) ≈ 4.5 cm; on the surface between samples the distance is 0.
        assert!((s.spacing - (4.0f32 / s.points.len() as f32).sqrt()).abs() < 1e-4);
        let on_top = Vec3::new(0.1, 0.05, 1.0);
        assert!(s.distance_near(s.nearest(on_top), on_top) < 1e-5);
        let above = Vec3::new(0.1, 0.05, 1.03);
        assert!((s.distance_near(s.nearest(above), above) - 0.03).abs() < 1e-4);
        let q = s.points[s.nearest(Vec3::new(0.1, 0.05, 1.2))];
        assert!(
            (q.z - 1.0).abs() < 1e-5 && q.truncate().distance(glam::Vec2::new(0.1, 0.05)) < 0.06,
            "{q}"
        );
        // Beside a side face, and far outside the grid.
        let q = s.points[s.nearest(Vec3::new(0.55, 0.0, 0.5))];
        assert!((q.x - 0.5).abs() < 1e-5 && (q.z - 0.5).abs() < 0.06, "{q}");
        let q = s.points[s.nearest(Vec3::new(0.0, 0.0, 10.0))];
        assert!((q.z - 1.0).abs() < 1e-5, "{q}");
        // Against brute force over a spread of points near the box: within a sample spacing.
        for k in 0..200 {
            let (u, v) = r2(k);
            let p = Vec3::new(u * 1.6 - 0.8, v * 1.0 - 0.5, (u + v).fract() * 1.4 - 0.2);
            let got = s.points[s.nearest(p)].distance(p);
            let exact = s.points.iter().map(|q| q.distance(p)).fold(f32::INFINITY, f32::min);
            assert!(got <= exact + 0.03, "{p}: {got} vs {exact}");
        }
    }

    /// The closest-point grid as the sweep makes it with every neighbour bounds-checked: what the
    /// unchecked interior path must reproduce cell for cell.
    fn checked_grid(s: &SurfaceSamples) -> Vec<u32> {
        let mut nearest = vec![u32::MAX; s.nearest.len()];
        for (i, p) in s.points.iter().enumerate() {
            let c = s.cell_of(*p);
            let (k, centre) = (s.cell_index(c), s.cell_center(c));
            let current = nearest[k];
            if current == u32::MAX || p.distance_squared(centre) < s.points[current as usize].distance_squared(centre) {
                nearest[k] = i as u32;
            }
        }
        let [nx, ny, nz] = s.dims;
        for backward in [false, true, false, true] {
            for step in 0..nx * ny * nz {
                let k = if backward { nx * ny * nz - 1 - step } else { step };
                let c = [k % nx, (k / nx) % ny, k / (nx * ny)];
                let centre = s.cell_center(c);
                let mut best = (nearest[k], f32::INFINITY);
                if best.0 != u32::MAX {
                    best.1 = s.points[best.0 as usize].distance_squared(centre);
                }
                for dz in -1i64..=1 {
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let n = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                            if n.iter().zip(&s.dims).any(|(&v, &d)| v < 0 || v >= d as i64) {
                                continue;
                            }
                            let j = nearest[s.cell_index(n.map(|v| v as usize))];
                            if j != u32::MAX && s.points[j as usize].distance_squared(centre) < best.1 {
                                best = (j, s.points[j as usize].distance_squared(centre));
                            }
                        }
                    }
                }
                nearest[k] = best.0;
            }
        }
        nearest
    }

    #[test]
    fn the_grid_is_the_checked_sweeps_cell_for_cell() {
        // A cube, a flat slab (a grid only a few cells thick) and two boxes apart (empty cells
        // between): the unchecked interior path must agree with the checked sweep everywhere.
        let boxed = |min: [f32; 3], max: [f32; 3]| {
            Mesh::closed_box(
                Aabb {
                    min: Vec3::from(min),
                    max: Vec3::from(max),
                },
                [1.0; 3],
            )
        };
        let mut apart = boxed([0.0, 0.0, 0.0], [0.3, 0.3, 0.3]);
        apart
            .primitives
            .extend(boxed([1.0, 0.2, 0.5], [1.2, 0.6, 0.9]).primitives);
        for mesh in [
            boxed([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0]),
            boxed([0.0, 0.0, 0.0], [2.0, 1.5, 0.01]),
            apart,
        ] {
            let s = SurfaceSamples::from_mesh(&mesh, 3000).unwrap();
            assert!(s.nearest.iter().all(|&j| j != u32::MAX));
            assert_eq!(s.nearest, checked_grid(&s));
        }
    }

    #[test]
    fn a_mesh_without_area_is_refused() {
        let flat = Aabb {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
        };
        assert!(SurfaceSamples::from_mesh(&Mesh::closed_box(flat, [1.0; 3]), 100).is_err());
        assert!(SurfaceSamples::from_mesh(&Mesh::default(), 100).is_err());
    }
}
