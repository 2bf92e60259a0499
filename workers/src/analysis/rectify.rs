//! The smooth warp of a depth model's output, measured on the room's own surfaces and taken out of
//! the depth (ours, beyond the paper). A depth map off by a factor `m(u, v)` that varies slowly over
//! the image bends the floor, the walls and the ceiling: a pixel of a plane at distance `s` from the
//! camera, seen at `m` times its depth, lies about `s·(m − 1)` off that plane — so every surface
//! pixel tells `m − 1` where it is, and dividing the depth by `m` straightens the surfaces and puts
//! the objects between them back where they were.
//!
//! Why one joint fit: measured against planes fitted to the warped depth, the warp hides — each
//! plane tilts to follow the part of the warp under it. So the room is fitted together with the
//! warp: one rigid frame (the floor level, the walls upright and at right angles, as the analysis
//! found them) that may turn as a whole about the camera, each plane free to move along its normal,
//! and the warp a smooth field (a bicubic B-spline over the image, its bending penalised) — a
//! Gauss–Newton fit with Tukey weights, since what stands against a surface is not that surface.
//! Only a constant factor stays: it is the depth's scale, which the assets' heights tell next.

use glam::{Mat3, Quat, Vec3};
use imaginarium_shared::geometry::linalg::{solve, tukey_weight};
use imaginarium_shared::layout::WarpField;

use super::SceneAnalysis;
use crate::guide::Observation;

/// Fewest sampled room-surface pixels for a correction.
const MIN_SAMPLES: usize = 200;
/// Tukey cut-offs on the relative residuals, one per Gauss–Newton round: wide while the warp is
/// still in the residuals, then tight.
const TUKEY_SCHEDULE: [f32; 8] = [0.12, 0.08, 0.05, 0.04, 0.03, 0.03, 0.03, 0.03];
/// Corrections whose largest deviation over the image is under this are not made.
const MIN_WARP: f32 = 0.01;
/// Typical relative distance of surface pixels from the rigid room below which they are flat.
const MIN_BEND: f32 = 0.003;
/// Share of that distance a warp must leave at most to be taken out.
const STRAIGHTENED: f32 = 0.95;
/// Pixels sampled (an even stride) for the fit.
const SAMPLES: usize = 20_000;
/// Spline intervals per image axis: a warp that changes direction within a third of the image
/// still bends within one interval.
const INTERVALS: usize = 4;
/// Weight (per used sample) of the field's squared second differences: how stiff the warp is.
const SMOOTHNESS: f64 = 1e-5;
/// Weight (per used sample) pulling every control value to zero: keeps the field where no surface
/// is seen at no warp, and fixes the constant factor (the depth's scale) at 1.
const RIDGE: f64 = 1e-5;
/// Planes nearer the camera than this (m) tell nothing about the warp.
const MIN_PLANE_DISTANCE_M: f32 = 0.3;
/// The factor the correction divides the depth by stays within 1 ± this.
const MAX_FACTOR_DEVIATION: f32 = 0.3;

/// The warp `m(u, v)` the room's surfaces showed: a [`WarpField`] and how to take it out.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthWarp {
    pub field: WarpField,
}

impl DepthWarp {
    /// The factor at pixel (x, y) of a `w × h` image.
    pub fn at(&self, x: usize, y: usize, w: usize, h: usize) -> f32 {
        let (u, v) = image_coordinates(x, y, w, h);
        self.field.factor(u, v)
    }

    /// How far the factor departs from 1 anywhere on a 9 × 9 grid over the image.
    pub fn largest_deviation(&self) -> f32 {
        (0..=8)
            .flat_map(|gy| (0..=8).map(move |gx| (gx, gy)))
            .map(|(gx, gy)| (self.field.factor(gx as f32 / 4.0 - 1.0, gy as f32 / 4.0 - 1.0) - 1.0).abs())
            .fold(0.0f32, f32::max)
    }

    /// The observation with its depth divided by the warp.
    pub fn apply(&self, o: &Observation) -> Observation {
        let (w, h) = (o.width as usize, o.height as usize);
        let mut out = o.clone();
        for (i, d) in out.depth.iter_mut().enumerate() {
            if *d > 0.0 {
                let m = self.at(i % w, i / w, w, h);
                *d /= m.clamp(1.0 - MAX_FACTOR_DEVIATION, 1.0 + MAX_FACTOR_DEVIATION);
            }
        }
        out
    }
}

/// Pixel (x, y) of a `w × h` image → coordinates in [−1, 1].
fn image_coordinates(x: usize, y: usize, w: usize, h: usize) -> (f32, f32) {
    (
        2.0 * (x as f32 + 0.5) / w as f32 - 1.0,
        2.0 * (y as f32 + 0.5) / h as f32 - 1.0,
    )
}

/// One surface pixel: where it is in the image, the ray to it (world frame, unit camera depth),
/// the depth the guide gives it and the room plane it belongs to.
struct Sample {
    u: f32,
    v: f32,
    ray: Vec3,
    depth: f32,
    plane: usize,
}

/// The rigid room and the warp being fitted.
struct Fit {
    /// Turn of the whole room about the camera (applied to the camera's rays).
    turn: Mat3,
    /// Each plane's normal (world) and offset, `n·p + d = 0`.
    planes: Vec<(Vec3, f32)>,
    /// The field's control values.
    field: WarpField,
}

impl Fit {
    /// The sample's point under the current turn and warp, and the warp's factor there.
    fn point(&self, s: &Sample, camera: Vec3) -> (Vec3, f32) {
        let m = self.field.factor(s.u, s.v);
        (camera + self.turn * (s.ray * (s.depth / m)), m)
    }

    /// Relative distance of a sample from its plane: about `m_true / m − 1`.
    fn residual(&self, s: &Sample, camera: Vec3, scale: &[f32]) -> f32 {
        let (p, _) = self.point(s, camera);
        let (n, d) = self.planes[s.plane];
        (n.dot(p) + d) / scale[s.plane]
    }
}

/// The warp the analysed room's floor, walls and ceiling show, if it is large enough to correct.
pub fn measure_warp(o: &Observation, analysis: &SceneAnalysis) -> Option<DepthWarp> {
    let (w, h) = (o.width as usize, o.height as usize);
    let camera = analysis.camera.position;
    let ceiling_seen = o.labels.values().any(|l| l == "ceiling");
    let mut planes: Vec<(Vec3, f32)> = vec![(Vec3::Z, 0.0)];
    let walls_from = planes.len();
    planes.extend(analysis.room.walls.iter().map(|wall| (wall.plane.normal, wall.plane.d)));
    let ceiling = ceiling_seen.then(|| {
        planes.push((Vec3::Z, -analysis.room.ceiling_height));
        planes.len() - 1
    });
    let step = (w * h).div_ceil(SAMPLES).max(1);
    let mut samples: Vec<Sample> = Vec::new();
    for i in (0..w * h).step_by(step) {
        let depth = o.depth[i];
        if depth <= 0.0 || !depth.is_finite() {
            continue;
        }
        let (x, y) = (i % w, i / w);
        let ray = analysis.camera.rotation * o.intrinsics.back_project(x as f32 + 0.5, y as f32 + 0.5, 1.0);
        let p = camera + ray * depth;
        let plane = match o.labels.get(&o.instances[i]).map(String::as_str) {
            Some("floor") => Some(0),
            Some("ceiling") => ceiling,
            Some("wall") => (walls_from..walls_from + analysis.room.walls.len()).min_by(|&a, &b| {
                let dist = |k: usize| (planes[k].0.dot(p) + planes[k].1).abs();
                dist(a).total_cmp(&dist(b))
            }),
            _ => None,
        };
        let Some(plane) = plane else { continue };
        let (u, v) = image_coordinates(x, y, w, h);
        samples.push(Sample {
            u,
            v,
            ray,
            depth,
            plane,
        });
    }
    // Each plane's distance from the camera turns a residual in metres into a relative one.
    let scale: Vec<f32> = planes.iter().map(|(n, d)| (n.dot(camera) + d).abs()).collect();
    samples.retain(|s| scale[s.plane] > MIN_PLANE_DISTANCE_M);
    if samples.len() < MIN_SAMPLES {
        return None;
    }
    let mut fit = Fit {
        turn: Mat3::IDENTITY,
        planes,
        field: WarpField::flat(INTERVALS),
    };
    // The rigid room alone first: how bent the surfaces are before any warp is taken out.
    fit_room(&mut fit, &samples, camera, &scale, false)?;
    let before = median_abs_residual(&fit, &samples, camera, &scale);
    fit_room(&mut fit, &samples, camera, &scale, true)?;
    let after = median_abs_residual(&fit, &samples, camera, &scale);
    if before < MIN_BEND || after > STRAIGHTENED * before {
        return None;
    }
    let warp = DepthWarp { field: fit.field };
    (warp.largest_deviation() >= MIN_WARP).then_some(warp)
}

/// The typical sample's relative distance from its plane.
fn median_abs_residual(fit: &Fit, samples: &[Sample], camera: Vec3, scale: &[f32]) -> f32 {
    let mut r: Vec<f32> = samples.iter().map(|s| fit.residual(s, camera, scale).abs()).collect();
    let mid = r.len() / 2;
    *r.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// Gauss–Newton rounds on the room's turn and plane offsets, and the warp's control values where
/// `with_warp`. `None` when the normal equations are singular or too few samples carry weight.
fn fit_room(fit: &mut Fit, samples: &[Sample], camera: Vec3, scale: &[f32], with_warp: bool) -> Option<()> {
    let controls = fit.field.values.len();
    let field_unknowns = if with_warp { controls } else { 0 };
    let rot = field_unknowns;
    let offsets = rot + 3;
    let n = offsets + fit.planes.len();
    for &cutoff in &TUKEY_SCHEDULE {
        let (mut ata, mut atb) = (vec![0f64; n * n], vec![0f64; n]);
        let mut used = 0usize;
        let mut row: Vec<(usize, f64)> = Vec::with_capacity(20);
        for s in samples {
            let (p, m) = fit.point(s, camera);
            let (normal, d) = fit.planes[s.plane];
            let k = f64::from(scale[s.plane]);
            let e = f64::from(normal.dot(p) + d) / k;
            let weight = f64::from(tukey_weight(e as f32, cutoff));
            if weight <= 0.0 {
                continue;
            }
            used += 1;
            row.clear();
            let q = p - camera;
            if with_warp {
                // d e / d φ_g = −(n·q)·B_g / m / k
                let along = -f64::from(normal.dot(q)) / f64::from(m) / k;
                fit.field
                    .for_each_weight(s.u, s.v, |g, b| row.push((g, along * f64::from(b))));
            }
            let turn = q.cross(normal);
            for a in 0..3 {
                row.push((rot + a, f64::from(turn[a]) / k));
            }
            row.push((offsets + s.plane, 1.0 / k));
            for &(a, ja) in &row {
                atb[a] -= weight * ja * e;
                for &(b, jb) in &row {
                    ata[a * n + b] += weight * ja * jb;
                }
            }
        }
        if used < MIN_SAMPLES {
            return None;
        }
        let used = used as f64;
        if with_warp {
            let size = fit.field.size();
            let mut penalise = |terms: &[(usize, f64)], weight: f64, values: &[f32]| {
                let current: f64 = terms.iter().map(|&(g, c)| c * f64::from(values[g])).sum();
                for &(a, ca) in terms {
                    atb[a] -= weight * ca * current;
                    for &(b, cb) in terms {
                        ata[a * n + b] += weight * ca * cb;
                    }
                }
            };
            let values = fit.field.values.clone();
            for j in 0..size {
                for i in 0..size {
                    let g = j * size + i;
                    penalise(&[(g, 1.0)], RIDGE * used, &values);
                    if i + 2 < size {
                        penalise(&[(g, 1.0), (g + 1, -2.0), (g + 2, 1.0)], SMOOTHNESS * used, &values);
                    }
                    if j + 2 < size {
                        penalise(
                            &[(g, 1.0), (g + size, -2.0), (g + 2 * size, 1.0)],
                            SMOOTHNESS * used,
                            &values,
                        );
                    }
                    if i + 1 < size && j + 1 < size {
                        penalise(
                            &[(g, 1.0), (g + 1, -1.0), (g + size, -1.0), (g + size + 1, 1.0)],
                            2.0 * SMOOTHNESS * used,
                            &values,
                        );
                    }
                }
            }
        }
        // A touch of damping on every unknown: a plane no sample lies on stays where it is.
        for a in 0..n {
            ata[a * n + a] += 1e-9 * used;
        }
        let step = solve(&ata, &atb, n)?;
        for (value, change) in fit.field.values.iter_mut().zip(&step[..field_unknowns]) {
            *value += *change as f32;
        }
        let turn = Vec3::new(step[rot] as f32, step[rot + 1] as f32, step[rot + 2] as f32);
        fit.turn = Mat3::from_quat(Quat::from_scaled_axis(turn)) * fit.turn;
        for (k, plane) in fit.planes.iter_mut().enumerate() {
            plane.1 += step[offsets + k] as f32;
        }
    }
    Some(())
}
