//! RANSAC planes: the floor (any orientation a predicate accepts) and walls perpendicular to it.

use glam::Vec3;
use imaginarium_shared::geometry::Plane;
use imaginarium_shared::geometry::linalg::tukey_weight;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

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
    let hypotheses: Vec<Option<Plane>> = (0..iterations)
        .map(|_| {
            let (a, b, c) = (
                sample[rng.random_range(0..sample.len())],
                sample[rng.random_range(0..sample.len())],
                sample[rng.random_range(0..sample.len())],
            );
            Plane::from_points(a, b, c).filter(|p| accept(p.normal))
        })
        .collect();
    let (_, p) = most_inliers(&hypotheses, &sample, tolerance)?;
    let inliers: Vec<Vec3> = points
        .iter()
        .copied()
        .filter(|q| p.signed_distance(*q).abs() < tolerance)
        .collect();
    // Most points within the tolerance: a flat surface, fitted on them. Fewer: a surface the depth
    // bent, fitted as a whole.
    let refined = if inliers.len() as f32 >= FLAT_SHARE * points.len() as f32 {
        Plane::fit(&inliers).unwrap_or(p)
    } else {
        refine_tukey(points, p, 4.0 * tolerance)
    };
    Some(if refined.normal.dot(p.normal) < 0.0 {
        Plane {
            normal: -refined.normal,
            d: -refined.d,
        }
    } else {
        refined
    })
}

/// Share of a surface's points within RANSAC's tolerance above which it is taken as flat.
const FLAT_SHARE: f32 = 0.9;

/// Least squares with Tukey's biweight (cut-off `c` metres), three rounds from `start`: every
/// point within `c` counts, the nearer the more, so a floor that a depth model bent slightly is
/// fitted as a whole rather than by the thin band RANSAC's tolerance kept, and what lies on it
/// (a rug's edge, flying pixels) weighs little.
pub fn refine_tukey(points: &[Vec3], start: Plane, c: f32) -> Plane {
    let mut plane = start;
    for _ in 0..3 {
        let (mut sw, mut mean) = (0f64, [0f64; 3]);
        let weights: Vec<f64> = points
            .iter()
            .map(|q| f64::from(tukey_weight(plane.signed_distance(*q), c)))
            .collect();
        for (q, &w) in points.iter().zip(&weights) {
            sw += w;
            for k in 0..3 {
                mean[k] += w * f64::from(q[k]);
            }
        }
        if sw < 3.0 {
            break;
        }
        let mean = Vec3::new((mean[0] / sw) as f32, (mean[1] / sw) as f32, (mean[2] / sw) as f32);
        let mut cov = [[0f64; 3]; 3];
        for (q, &w) in points.iter().zip(&weights) {
            let e = *q - mean;
            for a in 0..3 {
                for b in 0..3 {
                    cov[a][b] += w * f64::from(e[a] * e[b]);
                }
            }
        }
        let m = glam::Mat3::from_cols_array_2d(&cov.map(|row| row.map(|v| (v / sw) as f32)));
        let (_, vecs) = imaginarium_shared::geometry::linalg::symmetric_eigen(m);
        let normal = vecs.col(2);
        let normal = if normal.dot(start.normal) < 0.0 {
            -normal
        } else {
            normal
        };
        plane = Plane::from_point_normal(mean, normal);
    }
    plane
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
    let hypotheses: Vec<Option<Plane>> = (0..iterations)
        .map(|_| {
            let (a, b) = (
                points[rng.random_range(0..points.len())],
                points[rng.random_range(0..points.len())],
            );
            let n = (b - a).cross(up).try_normalize().filter(|n| accept(*n))?;
            Some(Plane::from_point_normal(a, n))
        })
        .collect();
    most_inliers(&hypotheses, points, tolerance).map(|(k, p)| (p, k))
}

/// The hypothesis with the most points within `tolerance`, and that count; the first of equals
/// wins. The hypotheses are drawn one after another from the seeded generator and counted in
/// parallel, so the answer is the one a single thread would give.
fn most_inliers(hypotheses: &[Option<Plane>], points: &[Vec3], tolerance: f32) -> Option<(usize, Plane)> {
    let counts: Vec<Option<usize>> = hypotheses
        .par_iter()
        .map(|h| {
            h.map(|p| {
                points
                    .iter()
                    .filter(|q| p.signed_distance(**q).abs() < tolerance)
                    .count()
            })
        })
        .collect();
    let mut best: Option<(usize, Plane)> = None;
    for (p, inliers) in hypotheses.iter().zip(counts) {
        if let (Some(p), Some(inliers)) = (p, inliers)
            && best.as_ref().is_none_or(|(k, _)| inliers > *k)
        {
            best = Some((inliers, *p));
        }
    }
    best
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
        // The offset from the median distance of the points near it: two sampled points fix it
        // only to within the noise of the depth.
        let mut near: Vec<f32> = remaining
            .iter()
            .map(|q| plane.signed_distance(*q))
            .filter(|r| r.abs() < 0.03)
            .collect();
        if !near.is_empty() {
            near.sort_by(f32::total_cmp);
            plane.d -= near[near.len() / 2];
        }
        let plane = plane.facing(Vec3::ZERO);
        remaining.retain(|q| plane.signed_distance(*q).abs() >= 0.05);
        walls.push(plane);
    }
    walls
}
