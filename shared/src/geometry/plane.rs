//! Infinite planes `n·x + d = 0` with a unit normal.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::linalg::{covariance, symmetric_eigen};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Plane {
    #[schemars(with = "[f32; 3]")]
    pub normal: Vec3,
    pub d: f32,
}

impl Plane {
    /// The plane through `point` with the given normal (normalised here).
    pub fn from_point_normal(point: Vec3, normal: Vec3) -> Plane {
        let normal = normal.normalize();
        Plane {
            normal,
            d: -normal.dot(point),
        }
    }

    /// Plane through three points, `None` when they are collinear.
    pub fn from_points(a: Vec3, b: Vec3, c: Vec3) -> Option<Plane> {
        let n = (b - a).cross(c - a).try_normalize()?;
        Some(Plane::from_point_normal(a, n))
    }

    /// Least-squares plane (smallest principal axis of the covariance); `None` under 3 points.
    pub fn fit(points: &[Vec3]) -> Option<Plane> {
        if points.len() < 3 {
            return None;
        }
        let (mean, cov) = covariance(points);
        let (_, vecs) = symmetric_eigen(cov);
        Some(Plane::from_point_normal(mean, vecs.col(2)))
    }

    pub fn signed_distance(&self, p: Vec3) -> f32 {
        self.normal.dot(p) + self.d
    }

    pub fn project(&self, p: Vec3) -> Vec3 {
        p - self.signed_distance(p) * self.normal
    }

    /// The same plane with its normal turned to face `p`.
    pub fn facing(self, p: Vec3) -> Plane {
        if self.signed_distance(p) < 0.0 {
            Plane {
                normal: -self.normal,
                d: -self.d,
            }
        } else {
            self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_tilted_plane_exactly() {
        let n = Vec3::new(0.2, -0.3, 1.0).normalize();
        let (u, v) = n.any_orthonormal_pair();
        let o = Vec3::new(1.0, 2.0, 3.0);
        let pts: Vec<Vec3> = (0..50)
            .map(|i| o + u * (i % 7) as f32 + v * (i / 7) as f32 * 0.5)
            .collect();
        let p = Plane::fit(&pts).unwrap().facing(o + n);
        assert!((p.normal - n).length() < 1e-4);
        assert!(p.signed_distance(o).abs() < 1e-4);
        assert!((p.signed_distance(o + 2.0 * n) - 2.0).abs() < 1e-4);
        assert!(Plane::from_points(Vec3::ZERO, Vec3::X, 2.0 * Vec3::X).is_none());
    }
}
