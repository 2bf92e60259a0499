//! The smooth warp of a depth model's output, measured on the room's own surfaces and taken out of
//! the depth (ours, beyond the paper). A depth map off by a factor `m(u, v)` that varies slowly over
//! the image bends the floor and the walls: a point of a plane seen at `m` times its depth lies
//! `s·(1 − m)`-ish off that plane, where `s` is the camera's distance to it — so every floor and wall
//! pixel tells `m = 1 − distance / camera distance` where it is. A quadratic in the image
//! coordinates, fitted to those with Tukey weights (what stands on the floor is not floor), is the
//! warp; dividing the depth by it straightens floor and walls and puts the objects between them back
//! where they were. The part of a warp that only tilts or moves a plane is indistinguishable from a
//! camera pose and stays.

use glam::Vec3;
use imaginarium_shared::geometry::linalg::{solve, tukey_weight};

use super::SceneAnalysis;
use crate::guide::Observation;

/// Fewest sampled room-surface pixels for a correction.
const MIN_SAMPLES: usize = 200;
/// Tukey cut-off on `m − 1` residuals.
const TUKEY_C: f32 = 0.03;
/// Corrections whose largest deviation over the image is under this are not made.
const MIN_WARP: f32 = 0.01;
/// Typical relative distance of floor and wall pixels from flat below which they are flat.
const MIN_BEND: f32 = 0.003;
/// Share of that distance a warp must leave at most to be taken out.
const STRAIGHTENED: f32 = 0.95;
/// Pixels sampled (an even stride) for the fit.
const SAMPLES: usize = 20_000;

/// One surface pixel: its quadratic terms and the `m − 1` it shows.
type Sample = ([f32; 6], f32);

/// Image coordinates in [−1, 1] → the six quadratic terms.
fn terms(u: f32, v: f32) -> [f32; 6] {
    [1.0, u, v, u * u, u * v, v * v]
}

/// The warp `m(u, v)` as quadratic coefficients, where the floor and walls show one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthWarp {
    pub coefficients: [f32; 6],
}

impl DepthWarp {
    /// The factor at pixel (x, y) of a `w × h` image.
    pub fn at(&self, x: usize, y: usize, w: usize, h: usize) -> f32 {
        let (u, v) = (
            2.0 * (x as f32 + 0.5) / w as f32 - 1.0,
            2.0 * (y as f32 + 0.5) / h as f32 - 1.0,
        );
        1.0 + terms(u, v)
            .iter()
            .zip(&self.coefficients)
            .map(|(t, c)| t * c)
            .sum::<f32>()
    }

    /// The observation with its depth divided by the warp.
    pub fn apply(&self, o: &Observation) -> Observation {
        let (w, h) = (o.width as usize, o.height as usize);
        let mut out = o.clone();
        for (i, d) in out.depth.iter_mut().enumerate() {
            if *d > 0.0 {
                *d /= self.at(i % w, i / w, w, h).max(0.5);
            }
        }
        out
    }
}

/// The warp the analysed room's floor and walls show, if it is large enough to correct.
pub fn measure_warp(o: &Observation, analysis: &SceneAnalysis) -> Option<DepthWarp> {
    let (w, h) = (o.width as usize, o.height as usize);
    let camera = analysis.camera.position;
    let floor = imaginarium_shared::geometry::Plane::from_point_normal(Vec3::ZERO, Vec3::Z);
    let planes: Vec<_> = std::iter::once(("floor", floor))
        .chain(analysis.room.walls.iter().map(|wall| ("wall", wall.plane)))
        .collect();
    let step = (w * h).div_ceil(SAMPLES).max(1);
    let mut samples: Vec<Sample> = Vec::new();
    for i in (0..w * h).step_by(step) {
        let d = o.depth[i];
        if d <= 0.0 || !d.is_finite() {
            continue;
        }
        let Some(label) = o.labels.get(&o.instances[i]) else {
            continue;
        };
        if label != "floor" && label != "wall" {
            continue;
        }
        let (x, y) = (i % w, i / w);
        let p = analysis
            .camera
            .camera_to_world(o.intrinsics.back_project(x as f32 + 0.5, y as f32 + 0.5, d));
        // The nearest plane of the pixel's kind.
        let Some((s, s_camera)) = planes
            .iter()
            .filter(|(kind, _)| kind == label)
            .map(|(_, pl)| (pl.signed_distance(p), pl.signed_distance(camera)))
            .filter(|(_, sc)| sc.abs() > 0.3)
            .min_by(|a, b| a.0.abs().total_cmp(&b.0.abs()))
        else {
            continue;
        };
        let m = 1.0 - s / s_camera;
        let (u, v) = (
            2.0 * (x as f32 + 0.5) / w as f32 - 1.0,
            2.0 * (y as f32 + 0.5) / h as f32 - 1.0,
        );
        samples.push((terms(u, v), m - 1.0));
    }
    if samples.len() < MIN_SAMPLES {
        return None;
    }
    let mut c = [0f32; 6];
    for _ in 0..6 {
        let (mut ata, mut atb) = (vec![0f64; 36], vec![0f64; 6]);
        let mut used = 0usize;
        for (t, r) in &samples {
            let predicted: f32 = t.iter().zip(&c).map(|(a, b)| a * b).sum();
            let wgt = f64::from(tukey_weight(r - predicted, TUKEY_C));
            if wgt <= 0.0 {
                continue;
            }
            used += 1;
            for a in 0..6 {
                atb[a] += wgt * f64::from(t[a] * r);
                for b in 0..6 {
                    ata[a * 6 + b] += wgt * f64::from(t[a] * t[b]);
                }
            }
        }
        if used < MIN_SAMPLES {
            return None;
        }
        // A little ridge keeps terms the surfaces do not constrain (no wall in view) at zero.
        for a in 0..6 {
            ata[a * 6 + a] += 1e-3 * used as f64;
        }
        let solution = solve(&ata, &atb, 6)?;
        c = std::array::from_fn(|k| solution[k] as f32);
    }
    // The surfaces must be bent to begin with, and the warp must straighten them: the typical
    // pixel's distance from flat shrinks by a good part.
    let median_abs = |f: &dyn Fn(&Sample) -> f32| {
        let mut v: Vec<f32> = samples.iter().map(|s| f(s).abs()).collect();
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let before = median_abs(&|(_, r)| *r);
    let after = median_abs(&|(t, r)| r - t.iter().zip(&c).map(|(a, b)| a * b).sum::<f32>());
    if before < MIN_BEND || after > STRAIGHTENED * before {
        return None;
    }
    let warp = DepthWarp { coefficients: c };
    // How far the warp departs from 1 anywhere on a coarse grid of the image.
    let largest = (0..=8)
        .flat_map(|gy| (0..=8).map(move |gx| (gx, gy)))
        .map(|(gx, gy)| (warp.at(gx * (w - 1) / 8, gy * (h - 1) / 8, w, h) - 1.0).abs())
        .fold(0.0f32, f32::max);
    (largest >= MIN_WARP).then_some(warp)
}
