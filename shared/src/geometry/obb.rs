//! Oriented bounding boxes: fitting from points (full and upright), volume, exact intersection
//! volume of two boxes by convex clipping, and IoU.

use glam::{Mat3, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::Aabb;
use super::linalg::{covariance, symmetric_eigen};
use super::rotation::wxyz;

/// A box with centre, half extents along its local axes, and the rotation of those axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obb {
    pub center: Vec3,
    pub half_extents: Vec3,
    #[serde(with = "wxyz")]
    pub rotation: Quat,
}

impl Obb {
    pub fn new(center: Vec3, half_extents: Vec3, rotation: Quat) -> Obb {
        Obb {
            center,
            half_extents,
            rotation: rotation.normalize(),
        }
    }

    /// Local axes in world space, as columns.
    pub fn axes(&self) -> Mat3 {
        Mat3::from_quat(self.rotation)
    }

    pub fn size(&self) -> Vec3 {
        2.0 * self.half_extents
    }

    pub fn volume(&self) -> f32 {
        8.0 * self.half_extents.x * self.half_extents.y * self.half_extents.z
    }

    pub fn corners(&self) -> [Vec3; 8] {
        let a = self.axes();
        let h = self.half_extents;
        Aabb { min: -h, max: h }.corners().map(|c| self.center + a * c)
    }

    pub fn contains(&self, p: Vec3, tolerance: f32) -> bool {
        let local = self.rotation.inverse() * (p - self.center);
        local.abs().cmple(self.half_extents + Vec3::splat(tolerance)).all()
    }

    /// Lowest and highest world z of the box.
    pub fn z_range(&self) -> (f32, f32) {
        let c = self.corners();
        let lo = c.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        let hi = c.iter().map(|p| p.z).fold(f32::NEG_INFINITY, f32::max);
        (lo, hi)
    }

    /// Tight box of a point set; `None` for an empty set.
    ///
    /// Starts from the principal axes (PCA), then alternately holds one axis fixed and finds the
    /// minimum-area rectangle of the points projected on the plane across it, keeping whatever
    /// shrinks the volume. PCA alone is biased by uneven sampling; the refinement makes the fit
    /// exact for box-shaped sets.
    pub fn fit(points: &[Vec3]) -> Option<Obb> {
        if points.is_empty() {
            return None;
        }
        let (_, cov) = covariance(points);
        let (_, mut axes) = symmetric_eigen(cov);
        let mut best = Self::enclose(points, axes);
        for _round in 0..3 {
            for k in 0..3 {
                let fixed = axes.col(k);
                let (u, v) = (axes.col((k + 1) % 3), axes.col((k + 2) % 3));
                let projected: Vec<Vec2> = points.iter().map(|p| Vec2::new(p.dot(u), p.dot(v))).collect();
                let angle = min_area_rect_angle(&projected);
                let (s, c) = angle.sin_cos();
                let (u2, v2) = (c * u + s * v, -s * u + c * v);
                let candidate_axes = match k {
                    0 => Mat3::from_cols(fixed, u2, v2),
                    1 => Mat3::from_cols(v2, fixed, u2),
                    _ => Mat3::from_cols(u2, v2, fixed),
                };
                let candidate = Self::enclose(points, candidate_axes);
                if candidate.volume() < best.volume() * (1.0 - 1e-6) {
                    best = candidate;
                    axes = candidate_axes;
                }
            }
        }
        Some(best)
    }

    /// Tight box whose local z is world +Z; the yaw is the minimum-area rectangle of the points'
    /// footprint (rotating calipers over the 2-D convex hull), which is exact for box-shaped sets.
    pub fn fit_upright(points: &[Vec3]) -> Option<Obb> {
        if points.is_empty() {
            return None;
        }
        let footprint: Vec<Vec2> = points.iter().map(|p| p.truncate()).collect();
        // Normalise the yaw to (−π/4, π/4] so the same box always gets the same rotation.
        let mut yaw = min_area_rect_angle(&footprint);
        let quarter = std::f32::consts::FRAC_PI_2;
        yaw -= (yaw / quarter).round() * quarter;
        Some(Self::enclose(points, Mat3::from_rotation_z(yaw)))
    }

    /// The box with the given axes that encloses all points.
    pub fn enclose(points: &[Vec3], axes: Mat3) -> Obb {
        let inv = axes.transpose();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for p in points {
            let q = inv * *p;
            lo = lo.min(q);
            hi = hi.max(q);
        }
        Obb::new(axes * (0.5 * (lo + hi)), 0.5 * (hi - lo), Quat::from_mat3(&axes))
    }

    /// Exact volume of the intersection of two boxes.
    pub fn intersection_volume(&self, other: &Obb) -> f32 {
        let mut poly = ConvexPolyhedron::from_obb(self);
        let axes = other.axes();
        for k in 0..3 {
            let n = axes.col(k);
            let c = n.dot(other.center);
            let h = other.half_extents[k];
            // Keep n·x ≤ c + h and −n·x ≤ −c + h.
            poly = poly.clip(n, c + h);
            poly = poly.clip(-n, -c + h);
            if poly.faces.is_empty() {
                return 0.0;
            }
        }
        poly.volume()
    }

    pub fn iou(&self, other: &Obb) -> f32 {
        let inter = self.intersection_volume(other);
        let union = self.volume() + other.volume() - inter;
        if union <= 0.0 {
            0.0
        } else {
            (inter / union).clamp(0.0, 1.0)
        }
    }
}

/// Direction (radians from +x) of one side of the minimum-area rectangle enclosing the points, by
/// rotating calipers over the convex hull: the optimal rectangle has a side on a hull edge.
pub fn min_area_rect_angle(points: &[Vec2]) -> f32 {
    let hull = convex_hull(points);
    let mut best = (f32::INFINITY, 0.0f32);
    for i in 0..hull.len() {
        let e = hull[(i + 1) % hull.len()] - hull[i];
        if e.length_squared() < 1e-18 {
            continue;
        }
        let angle = e.y.atan2(e.x);
        let (s, c) = angle.sin_cos();
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for p in &hull {
            let q = Vec2::new(c * p.x + s * p.y, -s * p.x + c * p.y);
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let area = (hi - lo).x * (hi - lo).y;
        if area < best.0 - 1e-12 {
            best = (area, angle);
        }
    }
    best.1
}

/// Andrew's monotone chain, counter-clockwise, without collinear points.
pub fn convex_hull(points: &[Vec2]) -> Vec<Vec2> {
    let mut pts: Vec<Vec2> = points.to_vec();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<Vec2> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vec2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// A convex polyhedron as a list of convex polygon faces, for clipping.
struct ConvexPolyhedron {
    faces: Vec<Vec<Vec3>>,
}

impl ConvexPolyhedron {
    fn from_obb(b: &Obb) -> Self {
        let c = b.corners();
        // Corner index bits: 1 = +x, 2 = +y, 4 = +z.
        let quads = [
            [0, 2, 6, 4],
            [1, 5, 7, 3],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 1, 3, 2],
            [4, 6, 7, 5],
        ];
        ConvexPolyhedron {
            faces: quads.iter().map(|q| q.iter().map(|&i| c[i]).collect()).collect(),
        }
    }

    /// Keeps the part with `n·x ≤ offset`, closing the cut with a new face.
    fn clip(self, n: Vec3, offset: f32) -> Self {
        let eps = 1e-6 * (1.0 + offset.abs());
        // Wholly on the kept side (this also covers a plane lying on one of the faces, which would
        // otherwise add that face a second time as the cap).
        if self.faces.iter().flatten().all(|p| n.dot(*p) - offset <= eps) {
            return self;
        }
        let mut faces = Vec::with_capacity(self.faces.len() + 1);
        let mut cut: Vec<Vec3> = Vec::new();
        for face in self.faces {
            let mut out = Vec::with_capacity(face.len() + 2);
            for i in 0..face.len() {
                let (a, b) = (face[i], face[(i + 1) % face.len()]);
                let (da, db) = (n.dot(a) - offset, n.dot(b) - offset);
                if da <= eps {
                    out.push(a);
                    if da.abs() <= eps {
                        cut.push(a);
                    }
                }
                if (da < -eps && db > eps) || (da > eps && db < -eps) {
                    let p = a + (b - a) * (da / (da - db));
                    out.push(p);
                    cut.push(p);
                }
            }
            if out.len() >= 3 {
                faces.push(out);
            }
        }
        if cut.len() >= 3 {
            let centroid = cut.iter().copied().sum::<Vec3>() / cut.len() as f32;
            let (u, v) = n.any_orthonormal_pair();
            cut.sort_by(|a, b| {
                let (pa, pb) = (*a - centroid, *b - centroid);
                pa.dot(v).atan2(pa.dot(u)).total_cmp(&pb.dot(v).atan2(pb.dot(u)))
            });
            cut.dedup_by(|a, b| a.distance_squared(*b) < 1e-14);
            if cut.len() >= 3 {
                faces.push(cut);
            }
        }
        if faces.len() < 4 {
            faces.clear();
        }
        ConvexPolyhedron { faces }
    }

    fn volume(&self) -> f32 {
        let n: usize = self.faces.iter().map(Vec::len).sum();
        if n == 0 {
            return 0.0;
        }
        let inner = self.faces.iter().flatten().copied().sum::<Vec3>() / n as f32;
        let mut vol = 0.0f64;
        for f in &self.faces {
            for i in 1..f.len().saturating_sub(1) {
                let (a, b, c) = (f[0] - inner, f[i] - inner, f[i + 1] - inner);
                vol += f64::from(a.dot(b.cross(c)).abs()) / 6.0;
            }
        }
        vol as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn box_surface_points(obb: &Obb, n: usize, rng: &mut impl Rng) -> Vec<Vec3> {
        let a = obb.axes();
        (0..n)
            .map(|i| {
                let mut s = Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                s[i % 3] = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                obb.center + a * (s * obb.half_extents)
            })
            .chain(obb.corners())
            .collect()
    }

    #[test]
    fn fits_rotated_boxes_exactly() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        let truth = Obb::new(
            Vec3::new(1.0, -2.0, 0.5),
            Vec3::new(1.5, 0.6, 0.25),
            Quat::from_euler(glam::EulerRot::ZYX, 0.7, 0.3, -0.2),
        );
        let pts = box_surface_points(&truth, 3000, &mut rng);
        let fit = Obb::fit(&pts).unwrap();
        assert!((fit.volume() - truth.volume()).abs() / truth.volume() < 0.02, "{fit:?}");
        assert!(fit.iou(&truth) > 0.97, "iou {}", fit.iou(&truth));

        let upright = Obb::new(
            Vec3::new(0.0, 0.0, 0.4),
            Vec3::new(0.8, 0.3, 0.4),
            Quat::from_rotation_z(0.5),
        );
        let pts = box_surface_points(&upright, 2000, &mut rng);
        let fit = Obb::fit_upright(&pts).unwrap();
        assert!((fit.center - upright.center).length() < 1e-4);
        // 0.5 rad is within (−π/4, π/4], so the yaw comes back as is.
        assert!((super::super::rotation::yaw_of(fit.rotation) - 0.5).abs() < 1e-4);
        assert!((fit.half_extents - upright.half_extents).length() < 1e-4);
    }

    #[test]
    fn fits_noisy_points_closely() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(11);
        let truth = Obb::new(
            Vec3::new(0.0, 1.0, 0.45),
            Vec3::new(1.0, 0.45, 0.45),
            Quat::from_rotation_z(-1.0),
        );
        let pts: Vec<Vec3> = box_surface_points(&truth, 4000, &mut rng)
            .into_iter()
            .map(|p| {
                p + Vec3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                )
            })
            .collect();
        let fit = Obb::fit_upright(&pts).unwrap();
        assert!(fit.iou(&truth) > 0.93, "iou {}", fit.iou(&truth));
        assert!((fit.center - truth.center).length() < 0.02);
    }

    #[test]
    fn intersection_volumes_by_hand() {
        let unit = Obb::new(Vec3::ZERO, Vec3::splat(0.5), Quat::IDENTITY);
        assert!((unit.intersection_volume(&unit) - 1.0).abs() < 1e-5);
        // Shifted by half a side along x: half the volume overlaps.
        let shifted = Obb::new(Vec3::new(0.5, 0.0, 0.0), Vec3::splat(0.5), Quat::IDENTITY);
        assert!((unit.intersection_volume(&shifted) - 0.5).abs() < 1e-5);
        assert!((unit.iou(&shifted) - 0.5 / 1.5).abs() < 1e-5);
        // Disjoint.
        let far = Obb::new(Vec3::new(3.0, 0.0, 0.0), Vec3::splat(0.5), Quat::IDENTITY);
        assert_eq!(unit.intersection_volume(&far), 0.0);
        // A unit cube turned 45° about z lies wholly inside a cube of side 2.
        let turned = Obb::new(
            Vec3::ZERO,
            Vec3::splat(0.5),
            Quat::from_rotation_z(std::f32::consts::FRAC_PI_4),
        );
        let big = Obb::new(Vec3::ZERO, Vec3::splat(1.0), Quat::IDENTITY);
        assert!((turned.intersection_volume(&big) - 1.0).abs() < 1e-5);
        // Two unit cubes, one turned 45° about z: the overlap is a regular-octagon prism of unit
        // height; the square loses four corner triangles with legs 1 − 1/√2, so 2(√2 − 1) ≈ 0.8284.
        let octagon = 2.0 * (2f32.sqrt() - 1.0);
        assert!(
            (unit.intersection_volume(&turned) - octagon).abs() < 1e-4,
            "{}",
            unit.intersection_volume(&turned)
        );
    }

    #[test]
    fn hull_of_square_with_interior_points() {
        let pts = [
            Vec2::ZERO,
            Vec2::X,
            Vec2::ONE,
            Vec2::Y,
            Vec2::splat(0.5),
            Vec2::new(0.5, 0.0),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
    }
}
