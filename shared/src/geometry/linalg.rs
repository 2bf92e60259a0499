//! Small dense linear algebra that glam does not provide.

use glam::{Mat3, Vec3};

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations.
///
/// Returns eigenvalues in descending order and the matching unit eigenvectors as the columns of a
/// proper rotation (determinant +1). Accurate to float precision in a handful of sweeps.
#[allow(clippy::needless_range_loop)] // index loops read like the textbook algorithm
pub fn symmetric_eigen(m: Mat3) -> ([f32; 3], Mat3) {
    let mut a = [[0f64; 3]; 3];
    for (i, row) in a.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = f64::from(m.col(j)[i]);
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0f64]];
    for _sweep in 0..32 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        if off < 1e-30 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in &mut v {
                let (vkp, vkq) = (row[p], row[q]);
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let values = order.map(|i| a[i][i] as f32);
    let cols = order.map(|i| Vec3::new(v[0][i] as f32, v[1][i] as f32, v[2][i] as f32).normalize());
    let third = cols[0].cross(cols[1]);
    (values, Mat3::from_cols(cols[0], cols[1], third))
}

/// Tukey's biweight of a residual: (1 − (r/c)²)² within the cut-off `c`, 0 beyond it — the weight
/// robust fits give a point, so that outliers count for nothing and near misses for little.
pub fn tukey_weight(residual: f32, cutoff: f32) -> f32 {
    let u = residual / cutoff;
    if u.abs() < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 }
}

/// The median of `values` (the mean of the middle two for an even count; NaN for none).
pub fn median(mut values: Vec<f32>) -> f32 {
    values.sort_by(f32::total_cmp);
    match values.len() {
        0 => f32::NAN,
        n if n % 2 == 1 => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

/// Covariance (population) and mean of a point set.
pub fn covariance(points: &[Vec3]) -> (Vec3, Mat3) {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(glam::DVec3::ZERO, |s, p| s + p.as_dvec3()) / n;
    let mut c = [[0f64; 3]; 3];
    for p in points {
        let d = p.as_dvec3() - mean;
        let d = [d.x, d.y, d.z];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] += d[i] * d[j];
            }
        }
    }
    let col = |j: usize| Vec3::new((c[0][j] / n) as f32, (c[1][j] / n) as f32, (c[2][j] / n) as f32);
    (mean.as_vec3(), Mat3::from_cols(col(0), col(1), col(2)))
}

/// Solves the n × n system `a · x = b` (row-major `a`) by Gaussian elimination with partial
/// pivoting; `None` when it is singular.
#[allow(clippy::needless_range_loop)] // row operations read best with explicit indices
pub fn solve(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    if a.len() != n * n || b.len() != n {
        return None;
    }
    let mut m: Vec<Vec<f64>> = (0..n)
        .map(|i| a[i * n..(i + 1) * n].iter().copied().chain([b[i]]).collect())
        .collect();
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, pivot);
        for row in 0..n {
            if row != col {
                let f = m[row][col] / m[col][col];
                for c in col..=n {
                    m[row][c] -= f * m[col][c];
                }
            }
        }
    }
    Some((0..n).map(|i| m[i][n] / m[i][i]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_system_by_hand() {
        // 2x + y = 5, x + 3y = 10 → x = 1, y = 3; the zero pivot forces a row swap.
        let x = solve(
            &[0.0, 1.0, 0.0, 2.0, 1.0, 0.0, 1.0, 3.0, 1.0],
            &[3.0, 5.0, 10.0 + 0.0],
            3,
        );
        let x = x.unwrap();
        assert!((x[0] - 1.0).abs() < 1e-12 && (x[1] - 3.0).abs() < 1e-12, "{x:?}");
        assert!((x[2] - 0.0).abs() < 1e-12, "{x:?}");
        assert!(solve(&[1.0, 2.0, 2.0, 4.0], &[1.0, 2.0], 2).is_none());
        assert!(solve(&[1.0], &[1.0, 2.0], 1).is_none());
    }

    #[test]
    fn tukey_weights_by_hand() {
        assert_eq!(tukey_weight(0.0, 1.0), 1.0);
        // (1 − 0.25)² at half the cut-off, either sign.
        assert_eq!(tukey_weight(0.5, 1.0), 0.5625);
        assert_eq!(tukey_weight(-0.05, 0.1), tukey_weight(0.05, 0.1));
        assert_eq!(tukey_weight(1.0, 1.0), 0.0);
        assert_eq!(tukey_weight(-3.0, 1.0), 0.0);
    }

    #[test]
    fn eigen_of_diagonal_and_rotated_matrices() {
        let d = Mat3::from_diagonal(Vec3::new(1.0, 5.0, 3.0));
        let (vals, _) = symmetric_eigen(d);
        assert_eq!(vals, [5.0, 3.0, 1.0]);
        let r = Mat3::from_quat(glam::Quat::from_euler(glam::EulerRot::ZYX, 0.3, -0.7, 1.1));
        let m = r * d * r.transpose();
        let (vals, vecs) = symmetric_eigen(m);
        for (k, want) in [5.0f32, 3.0, 1.0].into_iter().enumerate() {
            assert!((vals[k] - want).abs() < 1e-4);
            let v = vecs.col(k);
            assert!((m * v - want * v).length() < 1e-4);
        }
        assert!((vecs.determinant() - 1.0).abs() < 1e-5);
    }
}
