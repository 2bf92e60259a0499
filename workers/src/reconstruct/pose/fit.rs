//! Depth fit of the retrieved asset (ours, beyond the paper): the asset is fitted to the object's
//! depth points by robust point-to-plane Gauss–Newton over yaw, translation and scale (grouped as
//! the asset's scaling strategy allows), started from every rotation candidate. A candidate is
//! judged by how well its surface explains the points and by how much of the surface the depth
//! contradicts: surface in front of what the camera saw (a chair turned back to front puts its back
//! rest where the camera saw the wall) or lying on another object's pixels (a rug slid onto the
//! floor it should have covered). Depth only shows an object's near side; a weak pull to the
//! asset's own size decides the depth the camera could not see, where the paper's box fit shrinks
//! the asset to the visible part.

use glam::{Quat, Vec3};
use imaginarium_shared::geometry::linalg::solve;
use imaginarium_shared::geometry::surface::{SurfaceSamples, spacing_aware_distance};
use imaginarium_shared::geometry::{CameraPose, Intrinsics};

/// Points used per fit (a stride over the object's points).
const FIT_POINTS: usize = 400;
/// Surface samples checked against the depth per candidate.
const CHECK_SAMPLES: usize = 600;
/// Distance at which a point stops counting as explained (m).
const EXPLAINED: f32 = 0.05;
const ITERATIONS: usize = 12;
/// Scale factors the fit may reach, as in the scaling strategies.
const SCALE_RANGE: (f32, f32) = (0.1, 5.0);

/// What the camera saw, in the frame the points live in: depth along the optical axis per pixel
/// (0 = none) and the instance id per pixel.
pub struct DepthView<'a> {
    pub depth: &'a [f32],
    pub instances: &'a [u32],
    pub width: u32,
    pub height: u32,
    pub intrinsics: &'a Intrinsics,
    pub camera: &'a CameraPose,
}

impl DepthView<'_> {
    /// Fraction of surface points (world frame) of object `own` that the depth contradicts: more
    /// than the depth's tolerance in front of the observed surface, or on it where the pixel shows
    /// another instance. Points off the image, without depth or behind the surface say nothing.
    fn contradicted(&self, points: impl Iterator<Item = Vec3>, own: u32) -> f32 {
        let (mut seen, mut wrong) = (0usize, 0usize);
        for p in points {
            let c = self.camera.world_to_camera(p);
            if c.z < 0.05 {
                continue;
            }
            let Some(px) = self.intrinsics.project(c) else {
                continue;
            };
            if px.x < 0.0 || px.y < 0.0 || px.x >= self.width as f32 || px.y >= self.height as f32 {
                continue;
            }
            let i = px.y as usize * self.width as usize + px.x as usize;
            let (Some(&d), Some(&id)) = (self.depth.get(i), self.instances.get(i)) else {
                continue;
            };
            if d.is_nan() || d <= 0.0 {
                continue;
            }
            let tolerance = 0.03 + 0.02 * d;
            if c.z > d + tolerance {
                continue;
            }
            seen += 1;
            if c.z < d - tolerance || (id != own && !self.near_own(px.x as usize, px.y as usize, own)) {
                wrong += 1;
            }
        }
        if seen == 0 { 0.0 } else { wrong as f32 / seen as f32 }
    }

    /// Whether a pixel of `own` lies within [`MASK_SLACK_PX`] of pixel (x, y): a segmenter's mask
    /// boundary is uncertain by a pixel or two, so surface landing just outside the mask is no
    /// evidence against the pose (it would pull every fit a little smaller).
    fn near_own(&self, x: usize, y: usize, own: u32) -> bool {
        let (w, h) = (self.width as usize, self.height as usize);
        pixels_within(x, y, MASK_SLACK_PX, w, h).any(|i| self.instances[i] == own)
    }
}

/// The indices of the pixels of a `w × h` image within `r` of pixel (x, y) (a square window,
/// cut at the image's edges).
fn pixels_within(x: usize, y: usize, r: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    (y.saturating_sub(r)..(y + r + 1).min(h))
        .flat_map(move |yy| (x.saturating_sub(r)..(x + r + 1).min(w)).map(move |xx| yy * w + xx))
}

/// How far (pixels) outside its own mask a surface sample may land without counting as
/// contradicted: the segmenter's boundary error. Without it, boundaries eroded or dilated by 2 px
/// made every fit about 1.4 % smaller on the eval scenes; with it the bias is that of exact masks.
const MASK_SLACK_PX: usize = 2;

/// The asset to fit: its surface (canonical frame), how it may scale, where it stands.
pub struct FitModel<'a> {
    pub surface: &'a SurfaceSamples,
    /// Starting scale per canonical axis.
    pub scale: Vec3,
    /// Which axes share a scale factor (the strategy: `[0, 0, 0]` isotropic, `[0, 0, 1]` radial,
    /// `[0, 1, 2]` anisotropic); `None` keeps the scale.
    pub scale_groups: Option<[usize; 3]>,
    /// The scale the fit is pulled towards where the points say nothing (the asset's own size).
    pub prior_scale: Vec3,
    pub on_floor: bool,
}

/// A fitted pose and how well it explains what was seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub yaw: f32,
    /// Bottom centre of the asset, world frame.
    pub translation: Vec3,
    pub scale: Vec3,
    /// Mean of min(distance / 5 cm, 1) over the points: 0 when every point lies on the surface.
    pub unexplained: f32,
    /// Fraction of the visible-side surface the depth contradicts.
    pub contradicted: f32,
}

impl Fit {
    pub fn cost(&self) -> f32 {
        self.unexplained + self.contradicted
    }
}

fn strided<T: Copy>(v: &[T], n: usize) -> impl Iterator<Item = T> + '_ {
    let step = v.len().div_ceil(n.max(1)).max(1);
    v.iter().step_by(step).copied()
}

/// Point in the scaled model frame → the nearest surface point there, the normal, and the point in
/// the canonical frame.
fn closest(surface: &SurfaceSamples, scale: Vec3, p_m: Vec3) -> (Vec3, Vec3, Vec3) {
    let j = surface.nearest(p_m / scale);
    let q_c = surface.points[j];
    let n = (surface.normals[j] / scale).normalize_or_zero();
    (q_c * scale, n, q_c)
}

/// Distance from a scaled-model-frame point to the surface (within the sample spacing along it).
fn surface_distance(surface: &SurfaceSamples, scale: Vec3, p_m: Vec3) -> f32 {
    let p_c = p_m / scale;
    // Measured in the canonical frame and brought back by the mean scale: exact for isotropic
    // scales, close for the mild anisotropy fits reach.
    surface.distance_near(surface.nearest(p_c), p_c) * (scale.x * scale.y * scale.z).cbrt()
}

/// Gauss–Newton with Huber weights from a start pose; tz stays 0 on the floor. Object `own`'s
/// pixels are the ones its surface may lie on.
pub fn fit_pose(points: &[Vec3], model: &FitModel, view: &DepthView, own: u32, yaw: f32, translation: Vec3) -> Fit {
    let pts: Vec<Vec3> = strided(points, FIT_POINTS).collect();
    let (mut yaw, mut t, mut scale) = (yaw, translation, model.scale);
    let (yaw0, t0) = (yaw, translation);
    let groups = model.scale_groups.map_or(0, |g| g.iter().max().map_or(0, |m| m + 1));
    let n = 4 + groups;
    // Weak pulls keep what the points do not constrain (a flat face seen head-on slides freely;
    // the hidden depth of a box) where the start and the asset's own size put it.
    let pull_t = pts.len() as f64 * 1e-3;
    let pull_s = pts.len() as f64 * 2.5e-3;
    for it in 0..ITERATIONS {
        let spacing = model.surface.spacing * (scale.x * scale.y * scale.z).cbrt();
        let huber = (0.1 * 0.6f32.powi(it as i32)).max(0.015);
        let to_model = Quat::from_rotation_z(-yaw);
        let to_world = Quat::from_rotation_z(yaw);
        let mut h = vec![0f64; n * n];
        let mut g = vec![0f64; n];
        let mut jac = vec![0f64; n];
        for &p in &pts {
            let p_m = to_model * (p - t);
            let (q, normal, q_c) = closest(model.surface, scale, p_m);
            let e = p_m - q;
            let d = spacing_aware_distance(e, normal, spacing);
            if d > 0.3 || normal == Vec3::ZERO {
                continue;
            }
            let w = f64::from(if d < huber { 1.0 } else { huber / d });
            let r = f64::from(normal.dot(e));
            let jt = -(to_world * normal);
            jac[..4].copy_from_slice(&[
                f64::from(jt.x),
                f64::from(jt.y),
                f64::from(jt.z),
                f64::from(-Vec3::Z.cross(p_m).dot(normal)),
            ]);
            jac[4..].fill(0.0);
            if let Some(gr) = model.scale_groups {
                for k in 0..3 {
                    jac[4 + gr[k]] -= f64::from(normal[k] * scale[k] * q_c[k]);
                }
            }
            for a in 0..n {
                g[a] += w * jac[a] * r;
                for b in 0..n {
                    h[a * n + b] += w * jac[a] * jac[b];
                }
            }
        }
        let dt = t - t0;
        for k in 0..3 {
            h[k * n + k] += pull_t;
            g[k] += pull_t * f64::from(dt[k]);
        }
        h[3 * n + 3] += 0.1 * pull_t;
        g[3] += 0.1 * pull_t * f64::from(yaw - yaw0);
        if let Some(gr) = model.scale_groups {
            for grp in 0..groups {
                let axes: Vec<usize> = (0..3).filter(|&k| gr[k] == grp).collect();
                let off = axes
                    .iter()
                    .map(|&k| f64::from((scale[k] / model.prior_scale[k].max(1e-3)).ln()))
                    .sum::<f64>()
                    / axes.len() as f64;
                h[(4 + grp) * n + 4 + grp] += pull_s;
                g[4 + grp] += pull_s * off;
            }
        }
        if model.on_floor {
            for k in 0..n {
                h[2 * n + k] = 0.0;
                h[k * n + 2] = 0.0;
            }
            h[2 * n + 2] = 1.0;
            g[2] = 0.0;
        }
        let Some(step) = solve(&h, &g.iter().map(|v| -v).collect::<Vec<_>>(), n) else {
            break;
        };
        let dt = Vec3::new(step[0] as f32, step[1] as f32, step[2] as f32).clamp_length_max(0.1);
        let dyaw = (step[3] as f32).clamp(-0.2, 0.2);
        t += dt;
        yaw += dyaw;
        let mut ds = 0f32;
        if let Some(gr) = model.scale_groups {
            for k in 0..3 {
                let f = (step[4 + gr[k]] as f32).clamp(-0.1, 0.1);
                ds = ds.max(f.abs());
                scale[k] = (scale[k] * f.exp()).clamp(SCALE_RANGE.0, SCALE_RANGE.1);
            }
        }
        if dt.length() < 1e-4 && dyaw.abs() < 1e-4 && ds < 1e-4 {
            break;
        }
    }
    if model.on_floor {
        t.z = 0.0;
    }
    score(&pts, model, view, own, yaw, t, scale)
}

/// A pose's fit: explained points and contradicted surface.
fn score(pts: &[Vec3], model: &FitModel, view: &DepthView, own: u32, yaw: f32, t: Vec3, scale: Vec3) -> Fit {
    let to_model = Quat::from_rotation_z(-yaw);
    let unexplained = pts
        .iter()
        .map(|&p| {
            let p_m = to_model * (p - t);
            (surface_distance(model.surface, scale, p_m) / EXPLAINED).min(1.0)
        })
        .sum::<f32>()
        / pts.len().max(1) as f32;
    let to_world = Quat::from_rotation_z(yaw);
    let contradicted = view.contradicted(
        strided(&model.surface.points, CHECK_SAMPLES).map(|q| t + to_world * (q * scale)),
        own,
    );
    Fit {
        yaw: yaw.rem_euclid(std::f32::consts::TAU),
        translation: t,
        scale,
        unexplained,
        contradicted,
    }
}

/// Pattern search over position and scale on a fit's full cost: what the points cannot pin down
/// the depth contradiction can — a rug is explained anywhere over its visible part but must not
/// cover floor the camera saw; a bookshelf seen from the front is explained at any height by its
/// front face, but its top must not stand in front of the wall above it.
pub fn polish(points: &[Vec3], model: &FitModel, view: &DepthView, own: u32, fit: Fit) -> Fit {
    let pts: Vec<Vec3> = strided(points, FIT_POINTS).collect();
    let groups = model.scale_groups.map_or(0, |g| g.iter().max().map_or(0, |m| m + 1));
    // Moves: ±x, ±y (and ±z off the floor) in metres, ± each scale group in log-scale.
    let mut moves: Vec<(Vec3, Vec3)> = vec![(Vec3::X, Vec3::ZERO), (Vec3::Y, Vec3::ZERO)];
    if !model.on_floor {
        moves.push((Vec3::Z, Vec3::ZERO));
    }
    if let Some(gr) = model.scale_groups {
        for grp in 0..groups {
            moves.push((
                Vec3::ZERO,
                Vec3::from_array(gr.map(|g| if g == grp { 1.0 } else { 0.0 })),
            ));
        }
    }
    let mut best = fit;
    for step in [0.16f32, 0.08, 0.04, 0.02, 0.01] {
        for _ in 0..8 {
            let trial = moves
                .iter()
                .flat_map(|&(dt, ds)| [(dt, ds), (-dt, -ds)])
                .map(|(dt, ds)| {
                    let scale =
                        (best.scale * (ds * step).exp()).clamp(Vec3::splat(SCALE_RANGE.0), Vec3::splat(SCALE_RANGE.1));
                    score(&pts, model, view, own, best.yaw, best.translation + dt * step, scale)
                })
                .min_by(|a, b| a.cost().total_cmp(&b.cost()));
            match trial {
                Some(t) if t.cost() < best.cost() - 1e-4 => best = t,
                _ => break,
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::Aabb;
    use imaginarium_shared::mesh::Mesh;

    /// An L-shaped "chair" (seat box and a back rest at +y, the back), canonical frame.
    fn chair() -> Mesh {
        let seat = Mesh::closed_box(
            Aabb {
                min: Vec3::new(-0.25, -0.25, 0.0),
                max: Vec3::new(0.25, 0.25, 0.45),
            },
            [1.0; 3],
        );
        let back = Mesh::closed_box(
            Aabb {
                min: Vec3::new(-0.25, 0.2, 0.45),
                max: Vec3::new(0.25, 0.25, 0.9),
            },
            [1.0; 3],
        );
        let mut m = seat;
        m.primitives.extend(back.primitives);
        m
    }

    /// Renders the depth of `mesh` placed at (yaw, t) by splatting dense surface samples into the
    /// image, with a wall 1 m behind it: the depth and ids the fit sees (the object is instance 1),
    /// and the object's visible world points.
    fn observe(mesh: &Mesh, yaw: f32, t: Vec3, k: &Intrinsics, cam: &CameraPose) -> (Vec<f32>, Vec<u32>, Vec<Vec3>) {
        let dense = SurfaceSamples::from_mesh(mesh, 200_000).unwrap();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![0f32; w * h];
        let mut who = vec![None; w * h];
        for q in &dense.points {
            let p = t + Quat::from_rotation_z(yaw) * *q;
            let c = cam.world_to_camera(p);
            if let Some(px) = k.project(c).filter(|px| px.x >= 0.0 && px.y >= 0.0) {
                let (x, y) = (px.x as usize, px.y as usize);
                if x < w && y < h && (depth[y * w + x] == 0.0 || c.z < depth[y * w + x]) {
                    depth[y * w + x] = c.z;
                    who[y * w + x] = Some(p);
                }
            }
        }
        let ids = who.iter().map(|p| u32::from(p.is_some())).collect();
        let wall = cam.world_to_camera(t + Vec3::new(0.0, 1.0, 0.0)).z;
        for d in depth.iter_mut().filter(|d| **d == 0.0) {
            *d = wall;
        }
        (depth, ids, who.into_iter().flatten().collect())
    }

    /// The chair turned by `yaw` at `t`, its surface samples, and the camera that sees it.
    struct ChairScene {
        mesh: Mesh,
        surface: SurfaceSamples,
        k: Intrinsics,
        cam: CameraPose,
        yaw: f32,
        t: Vec3,
    }

    fn chair_scene() -> ChairScene {
        let mesh = chair();
        ChairScene {
            surface: SurfaceSamples::from_mesh(&mesh, 3000).unwrap(),
            mesh,
            k: Intrinsics::from_fov(160, 120, 0.9),
            cam: CameraPose::look_at(Vec3::new(0.4, -2.5, 1.6), Vec3::new(0.0, 0.0, 0.4)),
            yaw: 0.3,
            t: Vec3::new(0.1, 0.2, 0.0),
        }
    }

    #[test]
    fn the_fit_recovers_pose_and_size_and_tells_back_from_front() {
        let ChairScene {
            mesh,
            surface,
            k,
            cam,
            yaw,
            t,
        } = chair_scene();
        let (depth, ids, points) = observe(&mesh, yaw, t, &k, &cam);
        assert!(points.len() > 500, "{}", points.len());
        let view = DepthView {
            depth: &depth,
            instances: &ids,
            width: k.width,
            height: k.height,
            intrinsics: &k,
            camera: &cam,
        };
        let model = |scale: Vec3, groups: Option<[usize; 3]>| FitModel {
            surface: &surface,
            scale,
            scale_groups: groups,
            prior_scale: Vec3::ONE,
            on_floor: true,
        };
        // From 8 cm and 11° off, the fit lands on the pose.
        let fixed = model(Vec3::ONE, None);
        let good = fit_pose(&points, &fixed, &view, 1, yaw + 0.2, t + Vec3::new(0.06, -0.05, 0.0));
        assert!((good.yaw - yaw).abs() < 0.03, "{good:?}");
        assert!(good.translation.distance(t) < 0.015, "{good:?}");
        assert!(good.unexplained < 0.1 && good.contradicted < 0.05, "{good:?}");
        // Turned back to front, the best it can do explains less and is contradicted.
        let flipped = fit_pose(&points, &fixed, &view, 1, yaw + std::f32::consts::PI, t);
        assert!(flipped.cost() > good.cost() + 0.1, "{flipped:?} vs {good:?}");
        // An object 12 % larger than the asset (another variant of its category): from the asset's
        // own size, the fit and the pattern search on its cost find the size.
        let mut big = mesh.clone();
        big.transform(glam::Mat4::from_scale(Vec3::splat(1.12)));
        let (big_depth, big_ids, big_points) = observe(&big, yaw, t, &k, &cam);
        let big_view = DepthView {
            depth: &big_depth,
            instances: &big_ids,
            ..view
        };
        let free = model(Vec3::ONE, Some([0, 0, 0]));
        let fitted = fit_pose(&big_points, &free, &big_view, 1, yaw + 0.1, t);
        let grown = polish(&big_points, &free, &big_view, 1, fitted);
        assert!((grown.scale.x - 1.12).abs() < 0.03, "{grown:?}");
        assert!(
            grown.translation.distance(t) < 0.03 && (grown.yaw - yaw).abs() < 0.03,
            "{grown:?}"
        );
        // The wrong instance's pixels contradict the surface.
        let others = vec![7u32; ids.len()];
        let elsewhere = DepthView {
            instances: &others,
            ..view
        };
        let on_other = fit_pose(&points, &fixed, &elsewhere, 1, yaw, t);
        assert!(on_other.contradicted > 0.9, "{on_other:?}");
    }

    /// `ids` with the mask of instance 1 eroded by `r` pixels (Chebyshev), the pixels taken given
    /// to instance 7 — a segmenter's boundary error where a neighbour's mask bleeds over.
    fn eroded(ids: &[u32], w: usize, h: usize, r: usize) -> Vec<u32> {
        (0..w * h)
            .map(|i| {
                let inside = ids[i] == 1 && pixels_within(i % w, i / w, r, w, h).all(|j| ids[j] == 1);
                if ids[i] == 1 && !inside { 7 } else { ids[i] }
            })
            .collect()
    }

    #[test]
    fn a_mask_boundary_off_by_two_pixels_does_not_contradict_the_true_pose() {
        let ChairScene {
            mesh,
            surface,
            k,
            cam,
            yaw,
            t,
        } = chair_scene();
        let (depth, ids, _) = observe(&mesh, yaw, t, &k, &cam);
        let (w, h) = (k.width as usize, k.height as usize);
        let at_truth = || surface.points.iter().map(|q| t + Quat::from_rotation_z(yaw) * *q);
        let contradicted = |instances: &[u32]| {
            DepthView {
                depth: &depth,
                instances,
                width: k.width,
                height: k.height,
                intrinsics: &k,
                camera: &cam,
            }
            .contradicted(at_truth(), 1)
        };
        let exact = contradicted(&ids);
        assert!(exact < 0.02, "{exact}");
        // Eroded by the slack: the surface just outside the mask is no evidence against the pose.
        let within = contradicted(&eroded(&ids, w, h, MASK_SLACK_PX));
        assert!(within < exact + 0.01, "{within} vs {exact}");
        // Eroded by twice as much, the outer ring of the surface lies on the neighbour.
        let beyond = contradicted(&eroded(&ids, w, h, 2 * MASK_SLACK_PX));
        assert!(beyond > exact + 0.05, "{beyond} vs {exact}");
    }
}
