//! RANSAC planes: the floor (any orientation a predicate accepts) and walls perpendicular to it.

use glam::Vec3;
use imaginarium_shared::geometry::Plane;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Best plane through at least 3 points by inlier count within `tolerance` metres, refined by least
/// squares on its inliers; `accept` filters candidate normals. Deterministic for a seed.
pub fn ransac_plane(
    points: &[Vec3],
    tolerance: f32,
    iterations: usize,
    seed: u64,
    accept: impl Fn(Vec3) -> bool,
) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sample: Vec<Vec3> = if points.len() > 20_000 {
        (0..20_000).map(|_| points[rng.random_range(0..points.len())]).collect()
    } else {
        points.to_vec()
    };
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..iterations {
        let (a, b, c) = (
            sample[rng.random_range(0..sample.len())],
            sample[rng.random_range(0..sample.len())],
            sample[rng.random_range(0..sample.len())],
        );
        let Some(p) = Plane::from_points(a, b, c) else { continue };
        if !accept(p.normal) {
            continue;
        }
        let inliers = sample
            .iter()
            .filter(|q| p.signed_distance(**q).abs() < tolerance)
            .count();
        if best.as_ref().is_none_or(|(n, _)| inliers > *n) {
            best = Some((inliers, p));
        }
    }
    let (_, p) = best?;
    let inliers: Vec<Vec3> = points
        .iter()
        .copied()
        .filter(|q| p.signed_distance(*q).abs() < tolerance)
        .collect();
    let refined = Plane::fit(&inliers).unwrap_or(p);
    Some(if refined.normal.dot(p.normal) < 0.0 {
        Plane {
            normal: -refined.normal,
            d: -refined.d,
        }
    } else {
        refined
    })
}

/// A plane containing the direction `up` (a wall), by two-point RANSAC.
pub fn ransac_vertical_plane(
    points: &[Vec3],
    up: Vec3,
    tolerance: f32,
    iterations: usize,
    seed: u64,
    accept: impl Fn(Vec3) -> bool,
) -> Option<(Plane, usize)> {
    if points.len() < 2 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..iterations {
        let (a, b) = (
            points[rng.random_range(0..points.len())],
            points[rng.random_range(0..points.len())],
        );
        let Some(n) = (b - a).cross(up).try_normalize() else {
            continue;
        };
        if !accept(n) {
            continue;
        }
        let p = Plane::from_point_normal(a, n);
        let inliers = points
            .iter()
            .filter(|q| p.signed_distance(**q).abs() < tolerance)
            .count();
        if best.as_ref().is_none_or(|(k, _)| inliers > *k) {
            best = Some((inliers, p));
        }
    }
    best.map(|(k, p)| (p, k))
}

/// Up to three walls, each perpendicular to the floor and parallel or perpendicular to the first,
/// normals facing the camera (at the origin).
pub fn perpendicular_walls(points: &[Vec3], up: Vec3, seed: u64) -> Vec<Plane> {
    let mut walls: Vec<Plane> = Vec::new();
    let mut remaining: Vec<Vec3> = points.to_vec();
    for k in 0..3 {
        if remaining.len() < 200 {
            break;
        }
        let first = walls.first().map(|w| w.normal);
        let accept = |n: Vec3| match first {
            None => true,
            Some(f) => {
                let c = n.dot(f).abs();
                !(0.25..=0.97).contains(&c)
            }
        };
        let Some((mut plane, inliers)) = ransac_vertical_plane(&remaining, up, 0.03, 300, seed.wrapping_add(k), accept)
        else {
            break;
        };
        if inliers < 200 {
            break;
        }
        // Snap to exactly parallel or perpendicular to the first wall.
        if let Some(f) = first {
            let fh = f.cross(up).normalize();
            let n = if plane.normal.dot(f).abs() > plane.normal.dot(fh).abs() {
                f * plane.normal.dot(f).signum()
            } else {
                fh * plane.normal.dot(fh).signum()
            };
            let on = -plane.d * plane.normal;
            plane = Plane::from_point_normal(on, n);
        }
        let plane = plane.facing(Vec3::ZERO);
        remaining.retain(|q| plane.signed_distance(*q).abs() >= 0.05);
        walls.push(plane);
    }
    walls
}
