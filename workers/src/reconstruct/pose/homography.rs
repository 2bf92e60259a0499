//! The homography step of rotation (paper §3.3, App. A.1.3): for each of the top-k templates, fit
//! a homography between template and query from patch-cell correspondences by RANSAC and keep the
//! few whose homography is closest to a rotation-free warp (smallest ‖UVᵀ − I‖²_F, H = UΣVᵀ). The
//! rest of the rotation estimate is [`super::estimate_pose`]'s.

use glam::{Mat3, Vec2, Vec3};
use imaginarium_indexer::ann::dot;
use imaginarium_shared::geometry::linalg::symmetric_eigen;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Shape of a patch grid: cells per side and channels per cell.
#[derive(Debug, Clone, Copy)]
pub struct GridShape {
    pub side: usize,
    pub channels: usize,
}

fn cell(grid: &[f32], shape: GridShape, i: usize) -> &[f32] {
    &grid[i * shape.channels..(i + 1) * shape.channels]
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

/// Mutual nearest-neighbour cell matches (by cosine) between two grids, as point pairs in cell
/// units (query → template).
pub fn correspondences(query: &[f32], template: &[f32], shape: GridShape) -> Vec<(Vec2, Vec2)> {
    let n = shape.side * shape.side;
    let live = |g: &[f32], i: usize| norm(cell(g, shape, i)) > 1e-3;
    let best = |from: &[f32], to: &[f32], i: usize| -> Option<(usize, f32)> {
        let a = cell(from, shape, i);
        let na = norm(a);
        (0..n)
            .filter(|&j| live(to, j))
            .map(|j| {
                let b = cell(to, shape, j);
                (j, dot(a, b) / (na * norm(b)).max(1e-9))
            })
            .max_by(|x, y| x.1.total_cmp(&y.1))
    };
    let at = |i: usize| Vec2::new((i % shape.side) as f32 + 0.5, (i / shape.side) as f32 + 0.5);
    (0..n)
        .filter(|&i| live(query, i))
        .filter_map(|i| {
            let (j, s) = best(query, template, i)?;
            let (back, _) = best(template, query, j)?;
            (back == i && s > 0.5).then(|| (at(i), at(j)))
        })
        .collect()
}

/// Solves the 8 × 8 system of the four-point homography (h33 = 1) by Gaussian elimination.
#[allow(clippy::needless_range_loop)] // row operations read best with explicit indices
fn homography_from_4(pairs: &[(Vec2, Vec2); 4]) -> Option<Mat3> {
    let mut a = [[0f64; 9]; 8];
    for (k, (p, q)) in pairs.iter().enumerate() {
        let (x, y, u, v) = (f64::from(p.x), f64::from(p.y), f64::from(q.x), f64::from(q.y));
        a[2 * k] = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, u];
        a[2 * k + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, v];
    }
    for col in 0..8 {
        let pivot = (col..8).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-9 {
            return None;
        }
        a.swap(col, pivot);
        for row in 0..8 {
            if row != col {
                let f = a[row][col] / a[col][col];
                for c in col..9 {
                    a[row][c] -= f * a[col][c];
                }
            }
        }
    }
    let h: Vec<f32> = (0..8).map(|i| (a[i][8] / a[i][i]) as f32).collect();
    Some(Mat3::from_cols(
        Vec3::new(h[0], h[3], h[6]),
        Vec3::new(h[1], h[4], h[7]),
        Vec3::new(h[2], h[5], 1.0),
    ))
}

fn apply(h: &Mat3, p: Vec2) -> Option<Vec2> {
    let q = *h * p.extend(1.0);
    (q.z.abs() > 1e-9).then(|| q.truncate() / q.z)
}

/// RANSAC homography query → template in cell units; `None` with fewer than 4 matches.
pub fn ransac_homography(
    pairs: &[(Vec2, Vec2)],
    iterations: usize,
    tolerance: f32,
    seed: u64,
) -> Option<(Mat3, usize)> {
    if pairs.len() < 4 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(Mat3, usize)> = None;
    for _ in 0..iterations {
        let pick: [usize; 4] = std::array::from_fn(|_| rng.random_range(0..pairs.len()));
        if (0..4).any(|a| (a + 1..4).any(|b| pick[a] == pick[b])) {
            continue;
        }
        let Some(h) = homography_from_4(&pick.map(|i| pairs[i])) else {
            continue;
        };
        let inliers = pairs
            .iter()
            .filter(|(p, q)| apply(&h, *p).is_some_and(|r| r.distance(*q) < tolerance))
            .count();
        if best.as_ref().is_none_or(|(_, n)| inliers > *n) {
            best = Some((h, inliers));
        }
    }
    best
}

/// ‖UVᵀ − I‖²_F for H = UΣVᵀ, i.e. how far the rotation part of the homography (its polar
/// factor H·(HᵀH)^(−1/2)) is from the identity.
pub fn rotation_part_distance(h: &Mat3) -> f32 {
    let (values, v) = symmetric_eigen(h.transpose() * *h);
    if values.iter().any(|&s| s <= 1e-12) {
        return f32::INFINITY;
    }
    let inv_sqrt = Mat3::from_diagonal(Vec3::new(
        values[0].sqrt().recip(),
        values[1].sqrt().recip(),
        values[2].sqrt().recip(),
    ));
    let r = *h * v * inv_sqrt * v.transpose();
    let d = r - Mat3::IDENTITY;
    d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()
}

/// Fine selection: of the coarse candidates (template index, similarity), the `keep` whose
/// homography is nearest a pure warp, best first. Candidates without one go last, in their order.
pub fn fine_select(
    query: &[f32],
    templates: &[Vec<f32>],
    coarse: &[(usize, f32)],
    shape: GridShape,
    keep: usize,
    seed: u64,
) -> Vec<usize> {
    let mut scored: Vec<(usize, f32, usize)> = coarse
        .iter()
        .enumerate()
        .map(|(rank, &(t, _))| {
            let pairs = correspondences(query, &templates[t], shape);
            let distance = ransac_homography(&pairs, 64, 1.0, seed.wrapping_add(t as u64))
                .map_or(f32::INFINITY, |(h, _)| rotation_part_distance(&h));
            (t, distance, rank)
        })
        .collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
    scored.into_iter().take(keep).map(|(t, _, _)| t).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_of_a_shift_and_its_rotation_part() {
        let pts = [
            Vec2::new(0.0, 0.0),
            Vec2::new(4.0, 0.0),
            Vec2::new(4.0, 3.0),
            Vec2::new(0.0, 3.0),
            Vec2::new(2.0, 1.0),
        ];
        let shift: Vec<(Vec2, Vec2)> = pts.iter().map(|p| (*p, *p + Vec2::new(1.0, -0.5))).collect();
        let (h, inliers) = ransac_homography(&shift, 50, 0.1, 1).unwrap();
        assert_eq!(inliers, 5);
        assert!(apply(&h, Vec2::new(3.0, 2.0)).unwrap().distance(Vec2::new(4.0, 1.5)) < 1e-4);
        // A mirror (x → −x) is as far from a rotation-free warp as it gets; a shift is close.
        let mirror: Vec<(Vec2, Vec2)> = pts.iter().map(|p| (*p, Vec2::new(8.0 - p.x, p.y))).collect();
        let (hm, _) = ransac_homography(&mirror, 50, 0.1, 1).unwrap();
        assert!(rotation_part_distance(&hm) > rotation_part_distance(&h) + 1.0);
        assert!(rotation_part_distance(&Mat3::IDENTITY) < 1e-6);
    }
}
