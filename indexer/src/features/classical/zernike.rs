//! Zernike moment magnitudes of a silhouette on a square grid (the Light Field Descriptor's shape
//! part): rotation-invariant in the image plane, scale-invariant through the crop.

/// Precomputed basis `V_nm` (real and imaginary parts) over the pixels of a `size × size` grid
/// mapped to the unit disk that circumscribes it.
pub struct ZernikeBasis {
    size: usize,
    /// (n, m) pairs, n ≥ 1, 0 ≤ m ≤ n, n − m even.
    orders: Vec<(u32, u32)>,
    re: Vec<Vec<f32>>,
    im: Vec<Vec<f32>>,
}

fn factorial(n: u32) -> f64 {
    (1..=n).map(f64::from).product()
}

/// Radial polynomial R_nm(ρ).
fn radial(n: u32, m: u32, rho: f64) -> f64 {
    (0..=(n - m) / 2)
        .map(|k| {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sign * factorial(n - k) / (factorial(k) * factorial((n + m) / 2 - k) * factorial((n - m) / 2 - k))
                * rho.powi((n - 2 * k) as i32)
        })
        .sum()
}

impl ZernikeBasis {
    pub fn new(size: usize, max_order: u32) -> ZernikeBasis {
        let orders: Vec<(u32, u32)> = (1..=max_order)
            .flat_map(|n| (0..=n).filter(move |m| (n - m) % 2 == 0).map(move |m| (n, m)))
            .collect();
        let half = size as f64 / 2.0;
        let radius = half * std::f64::consts::SQRT_2;
        let mut re = vec![vec![0.0f32; size * size]; orders.len()];
        let mut im = vec![vec![0.0f32; size * size]; orders.len()];
        for y in 0..size {
            for x in 0..size {
                let (dx, dy) = ((x as f64 + 0.5 - half) / radius, (y as f64 + 0.5 - half) / radius);
                let rho = (dx * dx + dy * dy).sqrt();
                let theta = dy.atan2(dx);
                for (k, &(n, m)) in orders.iter().enumerate() {
                    let r = radial(n, m, rho) * f64::from(n + 1) / std::f64::consts::PI;
                    re[k][y * size + x] = (r * (f64::from(m) * theta).cos()) as f32;
                    im[k][y * size + x] = (-r * (f64::from(m) * theta).sin()) as f32;
                }
            }
        }
        ZernikeBasis { size, orders, re, im }
    }

    pub fn len(&self) -> usize {
        self.orders.len()
    }

    /// |A_nm| / A_00 for every order, for a mask image of the basis size.
    pub fn magnitudes(&self, mask: &[f32]) -> Vec<f32> {
        debug_assert_eq!(mask.len(), self.size * self.size);
        let area: f32 = mask.iter().sum::<f32>().max(1e-6);
        self.re
            .iter()
            .zip(&self.im)
            .map(|(re, im)| {
                let (mut a, mut b) = (0.0f32, 0.0f32);
                for ((m, r), i) in mask.iter().zip(re).zip(im) {
                    a += m * r;
                    b += m * i;
                }
                (a * a + b * b).sqrt() / area
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_rotation_invariance() {
        let z = ZernikeBasis::new(32, 10);
        assert_eq!(z.len(), 35);
        // A bar and the same bar turned 90° have the same magnitudes.
        let bar: Vec<f32> = (0..32 * 32)
            .map(|i| {
                if (i % 32) > 8 && (i % 32) < 24 && (i / 32) > 13 && (i / 32) < 18 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let turned: Vec<f32> = (0..32 * 32).map(|i| bar[(i % 32) * 32 + i / 32]).collect();
        let (a, b) = (z.magnitudes(&bar), z.magnitudes(&turned));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-4 * (1.0 + x.abs()), "{x} vs {y}");
        }
        // A disc has no m > 0 energy.
        let disc: Vec<f32> = (0..32 * 32)
            .map(|i| {
                if (((i % 32) as f32 - 15.5).powi(2) + ((i / 32) as f32 - 15.5).powi(2)) < 100.0 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let d = z.magnitudes(&disc);
        for (k, &(_, m)) in z.orders.iter().enumerate() {
            if m > 0 {
                assert!(d[k] < 0.02, "order m={m}: {}", d[k]);
            }
        }
    }
}
