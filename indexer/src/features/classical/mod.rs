//! The weight-free extractor: Light-Field-Descriptor-style shape coefficients (Zernike moments and
//! Fourier coefficients of the silhouette) with colour, normal, relief and layout statistics for
//! retrieval, and a LINEMOD-style patch grid (gradient orientations, normals, colour, relief,
//! occupancy per cell) for template matching.

mod zernike;

use glam::Vec3;

use super::crop::ObjectCrop;
use super::{FeatureError, FeatureExtractor, ViewFeatures, ViewInput};
use zernike::ZernikeBasis;

/// Crop resolution the descriptors are computed at.
const CROP: usize = 64;
/// Object's longer side as a fraction of the crop.
const FILL: f32 = 0.9;
/// Patch grid size (cells per side) and channels per cell.
pub const GRID: usize = 8;
pub const GRID_CHANNELS: usize = 16;
const LAYOUT: usize = 8;
const FOURIER_SAMPLES: usize = 64;
const FOURIER_TERMS: usize = 10;
const ORIENTATION_BINS: usize = 8;

pub struct Classical {
    zernike: ZernikeBasis,
}

impl Default for Classical {
    fn default() -> Self {
        Classical {
            zernike: ZernikeBasis::new(CROP, 10),
        }
    }
}

/// Scales a block to unit length times `weight` and appends it.
fn push_block(out: &mut Vec<f32>, block: &[f32], weight: f32) {
    let norm = block.iter().map(|v| v * v).sum::<f32>().sqrt();
    let s = if norm > 1e-12 { weight / norm } else { 0.0 };
    out.extend(block.iter().map(|v| v * s));
}

fn normalize(v: &mut [f32]) {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm > 1e-12 {
        v.iter_mut().for_each(|x| *x /= norm);
    }
}

/// Radial extent of the silhouette along `FOURIER_SAMPLES` rays from its centroid, and the
/// magnitudes of its first Fourier harmonics divided by the mean radius (scale-invariant).
fn fourier_signature(crop: &ObjectCrop) -> Vec<f32> {
    let s = crop.size;
    let (mut cx, mut cy, mut m) = (0.0f32, 0.0f32, 0.0f32);
    for y in 0..s {
        for x in 0..s {
            let w = crop.mask[y * s + x];
            cx += w * (x as f32 + 0.5);
            cy += w * (y as f32 + 0.5);
            m += w;
        }
    }
    let (cx, cy) = (cx / m.max(1e-6), cy / m.max(1e-6));
    let radii: Vec<f32> = (0..FOURIER_SAMPLES)
        .map(|k| {
            let a = k as f32 / FOURIER_SAMPLES as f32 * std::f32::consts::TAU;
            let (dy, dx) = a.sin_cos();
            let mut r = 0.0;
            let mut t = 0.0;
            while t < s as f32 {
                let (x, y) = (cx + dx * t, cy + dy * t);
                if x < 0.0 || y < 0.0 || x >= s as f32 || y >= s as f32 {
                    break;
                }
                if crop.mask[y as usize * s + x as usize] > 0.5 {
                    r = t;
                }
                t += 0.5;
            }
            r
        })
        .collect();
    let mean = radii.iter().sum::<f32>() / FOURIER_SAMPLES as f32;
    (1..=FOURIER_TERMS)
        .map(|h| {
            let (mut re, mut im) = (0.0f32, 0.0f32);
            for (k, r) in radii.iter().enumerate() {
                let a = h as f32 * k as f32 / FOURIER_SAMPLES as f32 * std::f32::consts::TAU;
                re += r * a.cos();
                im -= r * a.sin();
            }
            (re * re + im * im).sqrt() / (FOURIER_SAMPLES as f32 * mean.max(1e-6))
        })
        .collect()
}

/// Sobel gradients of the object's grey image (background black, so the silhouette counts).
fn gradients(crop: &ObjectCrop) -> (Vec<f32>, Vec<f32>) {
    let s = crop.size;
    let g = |x: usize, y: usize| crop.grey[y * s + x] * crop.mask[y * s + x] + 0.25 * crop.mask[y * s + x];
    let mut mag = vec![0.0; s * s];
    let mut ori = vec![0.0; s * s];
    for y in 1..s - 1 {
        for x in 1..s - 1 {
            let gx = g(x + 1, y - 1) + 2.0 * g(x + 1, y) + g(x + 1, y + 1)
                - g(x - 1, y - 1)
                - 2.0 * g(x - 1, y)
                - g(x - 1, y + 1);
            let gy = g(x - 1, y + 1) + 2.0 * g(x, y + 1) + g(x + 1, y + 1)
                - g(x - 1, y - 1)
                - 2.0 * g(x, y - 1)
                - g(x + 1, y - 1);
            mag[y * s + x] = (gx * gx + gy * gy).sqrt();
            // Unsigned orientation in [0, π): robust to light/dark reversals, as in LINEMOD.
            ori[y * s + x] = gy.atan2(gx).rem_euclid(std::f32::consts::PI);
        }
    }
    (mag, ori)
}

impl Classical {
    fn global(&self, crop: &ObjectCrop) -> Vec<f32> {
        let s = crop.size;
        let mut out = Vec::with_capacity(self.global_dim());
        push_block(&mut out, &self.zernike.magnitudes(&crop.mask), 1.0);
        push_block(&mut out, &fourier_signature(crop), 0.6);
        // Joint RGB histogram 4 × 4 × 4 over object pixels, square-rooted (Hellinger).
        let mut hist = [0.0f32; 64];
        let mut normals = [0.0f32; 9];
        let mut relief = [0.0f32; 6];
        for i in 0..s * s {
            let w = crop.mask[i];
            if w <= 0.0 {
                continue;
            }
            let q = crop.rgb[i].map(|c| ((c * 4.0) as usize).min(3));
            hist[q[0] * 16 + q[1] * 4 + q[2]] += w;
            let n = crop.normal[i];
            let planar = (n.x * n.x + n.y * n.y).sqrt();
            let bin = ((n.y.atan2(n.x).rem_euclid(std::f32::consts::TAU)) / std::f32::consts::TAU * 8.0) as usize % 8;
            normals[bin] += w * planar;
            normals[8] += w * n.z.abs();
            relief[((crop.rel_depth[i] / 0.25) as usize).min(5)] += w;
        }
        hist.iter_mut().for_each(|v| *v = v.sqrt());
        push_block(&mut out, &hist, 1.0);
        push_block(&mut out, &normals, 0.5);
        push_block(&mut out, &relief, 0.4);
        out.push(0.3 * crop.aspect.max(1e-3).ln().clamp(-3.0, 3.0) / 3.0);
        // Coarse layout: what is where, in an 8 × 8 grid.
        let cell = s / LAYOUT;
        let mut layout = vec![0.0f32; LAYOUT * LAYOUT * 5];
        for y in 0..s {
            for x in 0..s {
                let i = y * s + x;
                let j = ((y / cell) * LAYOUT + x / cell) * 5;
                let w = crop.mask[i];
                layout[j] += w;
                layout[j + 1] += w * crop.grey[i];
                let n = crop.normal[i];
                layout[j + 2] += w * n.x;
                layout[j + 3] += w * n.y;
                layout[j + 4] += w * n.z;
            }
        }
        push_block(&mut out, &layout, 1.0);
        normalize(&mut out);
        out
    }

    fn grid(&self, crop: &ObjectCrop) -> Vec<f32> {
        let s = crop.size;
        let cell = s / GRID;
        let (mag, ori) = gradients(crop);
        let mut grid = vec![0.0f32; GRID * GRID * GRID_CHANNELS];
        for gy in 0..GRID {
            for gx in 0..GRID {
                let mut occ = 0.0;
                let mut hist = [0.0f32; ORIENTATION_BINS];
                let (mut n, mut rgb, mut depth) = (Vec3::ZERO, Vec3::ZERO, 0.0);
                for y in gy * cell..(gy + 1) * cell {
                    for x in gx * cell..(gx + 1) * cell {
                        let i = y * s + x;
                        let w = crop.mask[i];
                        occ += w;
                        let b = ((ori[i] / std::f32::consts::PI * ORIENTATION_BINS as f32) as usize)
                            .min(ORIENTATION_BINS - 1);
                        hist[b] += mag[i];
                        n += w * crop.normal[i];
                        rgb += w * Vec3::from(crop.rgb[i]);
                        depth += w * crop.rel_depth[i];
                    }
                }
                let base = (gy * GRID + gx) * GRID_CHANNELS;
                let area = (cell * cell) as f32;
                let occupancy = occ / area;
                let c = &mut grid[base..base + GRID_CHANNELS];
                c[0] = occupancy;
                let hsum: f32 = hist.iter().sum();
                if hsum > 1e-6 {
                    for (k, h) in hist.iter().enumerate() {
                        c[1 + k] = h / hsum * (occupancy + 0.25).min(1.0);
                    }
                }
                if occ > 0.0 {
                    let (n, rgb, depth) = (n / area, rgb / occ * occupancy, depth / occ * occupancy);
                    c[9] = n.x;
                    c[10] = n.y;
                    c[11] = n.z;
                    c[12] = 0.5 * rgb.x;
                    c[13] = 0.5 * rgb.y;
                    c[14] = 0.5 * rgb.z;
                    c[15] = 0.5 * depth.min(2.0);
                }
            }
        }
        normalize(&mut grid);
        grid
    }
}

impl FeatureExtractor for Classical {
    fn name(&self) -> &'static str {
        "classical"
    }

    fn signature(&self) -> String {
        format!("classical-v1 crop{CROP} fill{FILL} grid{GRID}x{GRID}x{GRID_CHANNELS} zernike10 fourier{FOURIER_TERMS}")
    }

    fn global_dim(&self) -> usize {
        self.zernike.len() + FOURIER_TERMS + 64 + 9 + 6 + 1 + LAYOUT * LAYOUT * 5
    }

    fn grid_shape(&self) -> [usize; 3] {
        [GRID, GRID, GRID_CHANNELS]
    }

    /// Two view pixels per crop pixel: the crop averages up to four a side, so a template twice
    /// its size gives it about what a larger one would, for a third of the pixels of 224² (on
    /// Sweet Home 3D: best-of-162 within 15° 90.4 % against 90.0 %, end-to-end rotation AUC
    /// 0.3–0.5 points lower; docs/benchmarks.md, session 19).
    fn template_side(&self) -> u32 {
        2 * CROP as u32
    }

    fn extract(&self, view: &ViewInput<'_>) -> Result<ViewFeatures, FeatureError> {
        let crop = ObjectCrop::new(view, CROP, FILL)?;
        Ok(ViewFeatures {
            global: self.global(&crop),
            grid: self.grid(&crop),
        })
    }
}
