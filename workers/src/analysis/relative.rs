//! Relative depth made metric from the scene itself (ours, beyond the paper, which takes a metric
//! model). A relative (affine-invariant) depth model — Depth Anything V2's relative exports, MiDaS —
//! answers inverse depth up to an unknown scale and shift: `1/z = a·p + b`.
//!
//! Why the room's planes tell the shift: seen along the ray `r = (x, y, 1)` (x, y the pixel's
//! normalised image coordinates), a plane `n·X = c` has `1/z = n·r / c`, linear in x and y — and
//! still linear after any scale and shift of the inverse depth. So a plane fitted once to the
//! model's answer, `p = A·x + B·y + C`, is for every candidate shift `τ` the 3D plane with normal
//! `∝ (A, B, C + τ)`. The floor meets the walls at right angles, walls meet each other at right
//! angles or run parallel, and the ceiling is parallel to the floor only at the true shift: that
//! shift is chosen. The scale then comes from how tall the objects standing on the floor look
//! against the catalog's heights for their categories; the depth-scale step after the analysis
//! refines it from the retrieved assets' own heights.

use std::collections::BTreeMap;

use glam::{Mat3, Vec3};
use imaginarium_shared::geometry::linalg::{median, tukey_weight};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::guide::{DepthSource, Observation};
use crate::{PipelineError, Result};

/// A plane in the model's inverse depth: `p = a·x + b·y + c` over normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InversePlane {
    pub a: f32,
    pub b: f32,
    pub c: f32,
    /// Pixels that lie on it.
    pub support: usize,
}

impl InversePlane {
    /// The 3D normal (camera frame, unit) this plane has where the inverse depth is `p + shift`.
    pub fn normal(&self, shift: f32) -> Vec3 {
        Vec3::new(self.a, self.b, self.c + shift).normalize_or_zero()
    }

    fn at(&self, x: f32, y: f32) -> f32 {
        self.a * x + self.b * y + self.c
    }
}

/// What was found: the shift and scale that make the answer metric, `z = metres_per_unit / (p̂ + shift)`
/// for the answer `p̂` divided by its median.
#[derive(Debug, Clone, PartialEq)]
pub struct RelativeFit {
    pub shift: f32,
    pub metres_per_unit: f32,
    /// Walls (and a ceiling) whose angles to the floor fixed the shift; 0: no shift could be told.
    pub planes: usize,
    /// Mean angle (degrees) the room's right angles and parallels are off at the chosen shift.
    pub angle_error_deg: f32,
    /// Objects whose heights fixed the scale (their weighted median); 0: the camera-height prior did.
    pub objects: usize,
}

/// Camera height (m) assumed where no object tells the scale.
pub const CAMERA_HEIGHT_PRIOR_M: f32 = 1.6;
/// Relative tolerance of a pixel on a plane of inverse depth (RANSAC inliers).
const PLANE_TOLERANCE: f32 = 0.015;
/// Fewest pixels a plane needs.
const MIN_PLANE_PIXELS: usize = 300;
/// Pixels sampled per surface for the plane fits.
const SAMPLE: usize = 12_000;
/// Most walls looked for.
const MAX_WALLS: usize = 3;
/// Fewest objects for a scale from their heights.
const MIN_HEIGHT_OBJECTS: usize = 3;
/// Depth beyond this (m) is no room's and is left unknown.
const MAX_DEPTH_M: f32 = 50.0;

/// The observation with the relative model's inverse depth made metric, and what was found. Its
/// depth source becomes [`DepthSource::Estimated`]: what follows treats it as a metric model's.
/// `category_heights` is the typical (median) height in metres of each catalog category's assets.
pub fn metric_from_relative(
    o: &Observation,
    category_heights: &BTreeMap<String, f32>,
    seed: u64,
) -> Result<(Observation, RelativeFit)> {
    let n = (o.width as usize) * (o.height as usize);
    if o.depth.len() != n {
        return Err(PipelineError::Input(format!(
            "the relative depth has {} values for a {}×{} image",
            o.depth.len(),
            o.width,
            o.height
        )));
    }
    let mut known: Vec<f32> = o.depth.iter().copied().filter(|p| *p > 0.0 && p.is_finite()).collect();
    if known.len() < n / 100 + 3 {
        return Err(PipelineError::Input(format!(
            "the relative depth has an answer at only {} of {n} pixels",
            known.len()
        )));
    }
    // The farthest pixels (the 0.5 % of least inverse depth) bound the shift from below: inverse
    // depth must stay positive.
    let far_at = known.len() / 200;
    let farthest = *known.select_nth_unstable_by(far_at, f32::total_cmp).1;
    let centre = median(known);
    let far = farthest / centre;
    let w = o.width as usize;
    let k = &o.intrinsics;
    let pixel = |i: usize| -> Option<(f32, f32, f32)> {
        let p = o.depth[i];
        (p > 0.0 && p.is_finite()).then(|| {
            let r = k.back_project((i % w) as f32 + 0.5, (i / w) as f32 + 0.5, 1.0);
            (r.x, r.y, p / centre)
        })
    };
    let label = |id: u32| o.labels.get(&id).map(String::as_str).unwrap_or("");
    let of_label = |name: &str| -> Vec<(f32, f32, f32)> {
        (0..n)
            .filter(|&i| label(o.instances[i]) == name)
            .filter_map(pixel)
            .collect()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut floor_pixels = of_label("floor");
    let labelled_floor = floor_pixels.len() >= MIN_PLANE_PIXELS;
    if !labelled_floor {
        floor_pixels = (0..n)
            .filter(|&i| o.instances[i] == 0 || crate::guide::is_room_surface(label(o.instances[i])))
            .filter_map(pixel)
            .collect();
    }
    // The floor's inverse depth grows towards the image's bottom (its normal's image-y is large):
    // what tells it from a wall where no mask names it.
    let floor = fit_plane(&floor_pixels, &mut rng, |p| {
        labelled_floor || (p.b > 0.0 && p.a.abs() < p.b)
    })
    .ok_or_else(|| {
        PipelineError::Input(
            "relative depth: no floor plane found to make it metric; give a floor mask labelled 'floor'".into(),
        )
    })?;
    let mut wall_pixels = of_label("wall");
    if wall_pixels.len() < MIN_PLANE_PIXELS {
        // No wall mask: the walls are among what no mask covers, off the floor.
        wall_pixels = (0..n)
            .filter(|&i| o.instances[i] == 0)
            .filter_map(pixel)
            .filter(|&(x, y, p)| ((p - floor.at(x, y)) / p).abs() > 4.0 * PLANE_TOLERANCE)
            .collect();
    }
    let mut walls = Vec::new();
    while walls.len() < MAX_WALLS {
        let Some(wall) = fit_plane(&wall_pixels, &mut rng, |_| true) else {
            break;
        };
        wall_pixels.retain(|&(x, y, p)| ((p - wall.at(x, y)) / p).abs() > PLANE_TOLERANCE);
        walls.push(wall);
    }
    let ceiling = fit_plane(&of_label("ceiling"), &mut rng, |_| true);

    let cost = |shift: f32| room_angle_cost(&floor, &walls, ceiling.as_ref(), shift);
    let planes = walls.len() + usize::from(ceiling.is_some());
    let shift = if planes == 0 { 0.0 } else { best_shift(&cost, far) };
    let angle_error_deg = if planes == 0 {
        0.0
    } else {
        (cost(shift) / planes as f32).sqrt().min(1.0).asin().to_degrees()
    };
    // Camera height in units of `metres_per_unit`: the floor is `n·X = 1/|(A, B, C + τ)|`.
    let floor_normal = Vec3::new(floor.a, floor.b, floor.c + shift);
    let unit_height = 1.0 / floor_normal.length();
    let up = -floor_normal.normalize();
    let ratios = object_height_ratios(o, category_heights, |i| {
        pixel(i)
            .filter(|&(_, _, p)| p + shift > 0.0)
            .map(|(x, y, p)| unit_height + up.dot(Vec3::new(x, y, 1.0) / (p + shift)))
    });
    let (metres_per_unit, objects) = if ratios.len() >= MIN_HEIGHT_OBJECTS {
        (weighted_median(&ratios).exp(), ratios.len())
    } else {
        (CAMERA_HEIGHT_PRIOR_M / unit_height, 0)
    };
    let mut out = o.clone();
    for v in out.depth.iter_mut() {
        let inverse = *v / centre + shift;
        let z = metres_per_unit / inverse;
        *v = if *v > 0.0 && v.is_finite() && inverse > 0.0 && z < MAX_DEPTH_M {
            z
        } else {
            0.0
        };
    }
    out.provenance.depth_source = DepthSource::Estimated;
    let fit = RelativeFit {
        shift,
        metres_per_unit,
        planes,
        angle_error_deg,
        objects,
    };
    out.provenance.notes.push(describe(&fit));
    Ok((out, fit))
}

fn describe(fit: &RelativeFit) -> String {
    let shift = if fit.planes == 0 {
        "no wall or ceiling showed the shift, taken as 0".to_owned()
    } else {
        format!(
            "shift {:.3} from {} wall/ceiling plane(s) (right angles off by {:.1}°)",
            fit.shift, fit.planes, fit.angle_error_deg
        )
    };
    let scale = if fit.objects == 0 {
        format!("scale from a {CAMERA_HEIGHT_PRIOR_M} m camera height (no objects to measure)")
    } else {
        format!("scale from {} objects' heights", fit.objects)
    };
    format!("relative depth made metric: {shift}; {scale}")
}

/// How far the room is from its right angles and parallels at `shift`: the floor square-cosine
/// to each wall, each pair of walls' distance from parallel or perpendicular, the ceiling's
/// square-sine to the floor.
fn room_angle_cost(floor: &InversePlane, walls: &[InversePlane], ceiling: Option<&InversePlane>, shift: f32) -> f32 {
    let f = floor.normal(shift);
    let normals: Vec<Vec3> = walls.iter().map(|w| w.normal(shift)).collect();
    let mut cost: f32 = normals.iter().map(|n| f.dot(*n).powi(2)).sum();
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            let c2 = a.dot(*b).powi(2);
            cost += c2.min(1.0 - c2);
        }
    }
    if let Some(c) = ceiling {
        cost += 1.0 - f.dot(c.normal(shift)).powi(2);
    }
    cost
}

/// The shift of least cost above `-far` (the farthest pixels' normalised inverse depth): a dense
/// grid in `ln(far + shift)`, then golden-section search in the best cell.
fn best_shift(cost: &impl Fn(f32) -> f32, far: f32) -> f32 {
    const STEPS: usize = 400;
    let (lo, hi) = ((0.02 * far).ln(), (far + 20.0).ln());
    let shift_at = |t: f32| t.exp() - far;
    let grid: Vec<f32> = (0..=STEPS).map(|s| lo + (hi - lo) * s as f32 / STEPS as f32).collect();
    let best = (0..grid.len())
        .min_by(|&a, &b| cost(shift_at(grid[a])).total_cmp(&cost(shift_at(grid[b]))))
        .unwrap_or(0);
    let (mut a, mut b) = (grid[best.saturating_sub(1)], grid[(best + 1).min(STEPS)]);
    let ratio = 0.5 * (5f32.sqrt() - 1.0);
    for _ in 0..40 {
        let (c, d) = (b - ratio * (b - a), a + ratio * (b - a));
        if cost(shift_at(c)) < cost(shift_at(d)) {
            b = d;
        } else {
            a = c;
        }
    }
    shift_at(0.5 * (a + b))
}

/// Each object the image does not cut off, as (log of its category's typical height over the
/// height its pixels show, weight) — `height_of` a pixel is in the fit's units. An object standing
/// on the floor shows its height as its top and counts fully; any other (on a table, on a wall) as
/// its top less its bottom, which an edge in front may hide, and counts [`NOT_STANDING_WEIGHT`].
/// (Weighting by how much a category's assets vary, or letting a category's objects share one
/// vote, made the scale worse on seed set 0: docs/benchmarks.md.)
fn object_height_ratios(
    o: &Observation,
    category_heights: &BTreeMap<String, f32>,
    height_of: impl Fn(usize) -> Option<f32>,
) -> Vec<(f32, f32)> {
    let cut_off = o.cut_off_instances();
    let mut heights: BTreeMap<u32, Vec<f32>> = BTreeMap::new();
    for (i, &id) in o.instances.iter().enumerate() {
        if id == 0 {
            continue;
        }
        if let Some(z) = height_of(i) {
            heights.entry(id).or_default().push(z);
        }
    }
    heights
        .into_iter()
        .filter(|(id, hs)| !cut_off.contains(id) && hs.len() >= 50)
        .filter_map(|(id, mut hs)| {
            let typical = *category_heights.get(o.labels.get(&id)?)?;
            hs.sort_by(f32::total_cmp);
            let (bottom, top) = (hs[hs.len() / 50], hs[hs.len() - 1 - hs.len() / 50]);
            let (shown, weight) = if bottom < 0.15 * top {
                (top, 1.0)
            } else {
                (top - bottom, NOT_STANDING_WEIGHT)
            };
            (shown > 0.0 && typical >= 0.1).then(|| ((typical / shown).ln(), weight))
        })
        .collect()
}

/// The weight of an object that does not stand on the floor, against one that does (chosen on
/// seed set 0 among 0, ½ and 1).
const NOT_STANDING_WEIGHT: f32 = 0.5;

/// The value at half the total weight of `(value, weight)` pairs.
fn weighted_median(pairs: &[(f32, f32)]) -> f32 {
    let mut sorted = pairs.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let half = 0.5 * sorted.iter().map(|p| p.1).sum::<f32>();
    let mut seen = 0.0;
    for &(value, weight) in &sorted {
        seen += weight;
        if seen >= half {
            return value;
        }
    }
    sorted.last().map_or(0.0, |p| p.0)
}

/// The plane of most inliers (relative tolerance [`PLANE_TOLERANCE`]) among `pixels` (x, y, p),
/// then refined by Tukey-weighted least squares; `None` under [`MIN_PLANE_PIXELS`] inliers.
fn fit_plane(
    pixels: &[(f32, f32, f32)],
    rng: &mut ChaCha8Rng,
    accept: impl Fn(&InversePlane) -> bool,
) -> Option<InversePlane> {
    if pixels.len() < MIN_PLANE_PIXELS {
        return None;
    }
    let sample: Vec<(f32, f32, f32)> = if pixels.len() > SAMPLE {
        (0..SAMPLE).map(|_| pixels[rng.random_range(0..pixels.len())]).collect()
    } else {
        pixels.to_vec()
    };
    let inliers = |pl: &InversePlane| {
        sample
            .iter()
            .filter(|&&(x, y, p)| ((p - pl.at(x, y)) / p).abs() < PLANE_TOLERANCE)
            .count()
    };
    let mut best: Option<(usize, InversePlane)> = None;
    for _ in 0..300 {
        let picks = [0; 3].map(|_| sample[rng.random_range(0..sample.len())]);
        let Some(pl) = solve(&picks.map(|q| (q, 1.0))) else {
            continue;
        };
        if !accept(&pl) {
            continue;
        }
        let count = inliers(&pl);
        if best.is_none_or(|(c, _)| count > c) {
            best = Some((count, pl));
        }
    }
    let (_, mut plane) = best?;
    for _ in 0..4 {
        let weighted: Vec<((f32, f32, f32), f32)> = sample
            .iter()
            .map(|&q| (q, tukey_weight((q.2 - plane.at(q.0, q.1)) / q.2, 3.0 * PLANE_TOLERANCE)))
            .filter(|(_, w)| *w > 0.0)
            .collect();
        match solve(&weighted) {
            Some(p) => plane = p,
            None => break,
        }
    }
    let support = inliers(&plane) * pixels.len() / sample.len();
    (support >= MIN_PLANE_PIXELS && accept(&plane)).then_some(InversePlane { support, ..plane })
}

/// Weighted least squares `p = a·x + b·y + c` (exact through three points).
fn solve(points: &[((f32, f32, f32), f32)]) -> Option<InversePlane> {
    let (mut m, mut rhs) = (Mat3::ZERO, Vec3::ZERO);
    for &((x, y, p), w) in points {
        let r = Vec3::new(x, y, 1.0);
        m += Mat3::from_cols(r * r.x, r * r.y, r * r.z) * w;
        rhs += r * (w * p);
    }
    if m.determinant().abs() < 1e-12 {
        return None;
    }
    let s = m.inverse() * rhs;
    s.is_finite().then_some(InversePlane {
        a: s.x,
        b: s.y,
        c: s.z,
        support: points.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::Intrinsics;

    /// A camera 1.5 m above the floor, pitched down 20°, facing a wall 4 m ahead with a side wall
    /// 1.5 m to the left: the inverse depth of each pixel's nearest surface.
    fn room(width: u32) -> (Intrinsics, Vec<f32>, Vec<u32>) {
        let k = Intrinsics::from_fov(width, width, 60f32.to_radians());
        let pitch = 20f32.to_radians();
        // Camera frame: x right, y down, z forward; world up is -y rotated by the pitch.
        let up = Vec3::new(0.0, -pitch.cos(), -pitch.sin());
        let forward = Vec3::new(0.0, -pitch.sin(), pitch.cos());
        let right = Vec3::X;
        // Planes n·X = c with n pointing away from the camera.
        let planes = [(-up, 1.5, 1u32), (forward, 4.0, 2), (-right, 1.5, 3)];
        let mut inverse = Vec::new();
        let mut ids = Vec::new();
        for v in 0..width {
            for u in 0..width {
                let r = k.back_project(u as f32 + 0.5, v as f32 + 0.5, 1.0);
                let (z, id) = planes
                    .iter()
                    .filter_map(|&(n, c, id)| {
                        let along = n.dot(r);
                        (along > 1e-4).then(|| (c / along, id))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap();
                inverse.push(1.0 / z);
                ids.push(id);
            }
        }
        (k, inverse, ids)
    }

    fn observation(k: Intrinsics, depth: Vec<f32>, ids: Vec<u32>) -> Observation {
        let n = depth.len();
        Observation {
            width: k.width,
            height: k.height,
            rgba: vec![0; n * 4],
            intrinsics: k,
            depth,
            instances: ids,
            labels: [(1, "floor"), (2, "wall"), (3, "wall")]
                .into_iter()
                .map(|(i, s)| (i, s.to_owned()))
                .collect(),
            relation_hints: Vec::new(),
            provenance: Default::default(),
        }
    }

    #[test]
    fn a_plane_of_inverse_depth_is_the_plane_for_every_shift() {
        // The floor 1.5 m below a level camera: 1/z = y / 1.5, so p = 2·(1/z) + 0.3 fits
        // (0, 4/3, 0.3) and at shift −0.3 its normal is straight down the image.
        let pl = InversePlane {
            a: 0.0,
            b: 2.0 / 1.5,
            c: 0.3,
            support: 0,
        };
        assert!((pl.normal(-0.3) - Vec3::Y).length() < 1e-6);
        assert!(pl.normal(0.0).z > 0.2, "a wrong shift tilts it");
    }

    #[test]
    fn shift_and_scale_of_a_relative_answer_are_recovered() {
        let (k, inverse, ids) = room(128);
        let truth: Vec<f32> = inverse.iter().map(|i| 1.0 / i).collect();
        // A relative model's answer: 7·(1/z) + 0.9.
        let answer: Vec<f32> = inverse.iter().map(|i| 7.0 * i + 0.9).collect();
        let (metric, fit) = metric_from_relative(&observation(k, answer, ids), &BTreeMap::new(), 0).unwrap();
        assert_eq!(fit.planes, 2);
        assert!(fit.angle_error_deg < 0.5, "{fit:?}");
        assert_eq!(fit.objects, 0);
        assert_eq!(metric.provenance.depth_source, DepthSource::Estimated);
        // No objects: the scale is the camera-height prior's, so the depth is the truth times
        // 1.6 / 1.5 everywhere — the shape is exact.
        let expected = CAMERA_HEIGHT_PRIOR_M / 1.5;
        for (z, t) in metric.depth.iter().zip(&truth) {
            assert!((z / t / expected - 1.0).abs() < 0.01, "{z} against {t}");
        }
    }

    #[test]
    fn objects_of_known_height_give_the_scale() {
        let (k, inverse, mut ids) = room(160);
        let mut answer: Vec<f32> = inverse.iter().map(|i| 3.0 * i - 0.2).collect();
        // Three boxes standing on the floor, 0.8 m tall: paint each as a front face 2.5 m ahead.
        let pitch = 20f32.to_radians();
        let up = Vec3::new(0.0, -pitch.cos(), -pitch.sin());
        let forward = Vec3::new(0.0, -pitch.sin(), pitch.cos());
        for (b, x0) in [(10u32, -0.9f32), (11, -0.1), (12, 0.6)] {
            for i in 0..answer.len() {
                let r = k.back_project((i % 160) as f32 + 0.5, (i / 160) as f32 + 0.5, 1.0);
                // Face: points X with forward·X = 2.5 (horizontal distance), height 0..0.8 above
                // the floor (1.5 m below the camera), across x0..x0+0.3.
                let t = 2.5 / forward.dot(r);
                let p = r * t;
                let height = 1.5 + up.dot(p);
                if t > 0.0 && (0.0..0.8).contains(&height) && (x0..x0 + 0.3).contains(&p.x) && t < 1.0 / inverse[i] {
                    answer[i] = 3.0 / t - 0.2;
                    ids[i] = b;
                }
            }
        }
        let mut o = observation(k, answer, ids);
        for b in 10..13 {
            o.labels.insert(b, "crate".into());
        }
        let heights: BTreeMap<String, f32> = [("crate".to_owned(), 0.8)].into();
        let (metric, fit) = metric_from_relative(&o, &heights, 0).unwrap();
        assert_eq!(fit.objects, 3, "{fit:?}");
        let floor_pixel = o.instances.iter().position(|&id| id == 1).unwrap();
        let z = metric.depth[floor_pixel];
        let truth = 1.0 / inverse[floor_pixel];
        assert!((z / truth - 1.0).abs() < 0.03, "{z} against {truth}");
    }

    #[test]
    fn an_answer_with_nothing_in_it_is_refused() {
        let (k, _, ids) = room(64);
        let o = observation(k, vec![0.0; 64 * 64], ids);
        let e = metric_from_relative(&o, &BTreeMap::new(), 0).unwrap_err();
        assert!(e.to_string().contains("relative depth"), "{e}");
    }
}
