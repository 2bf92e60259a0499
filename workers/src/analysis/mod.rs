//! Scene image analysis (paper §3.2, App. A.1.1): depth lifted to points with K, the floor and walls
//! found by RANSAC and kept perpendicular, a world frame built on them, an upright box per object,
//! and the scene graph (floor support tree with the ε test, containment with d_vertical, ceiling-hung,
//! against-wall), with floor-supported boxes extended down to the floor.

mod denoise;
pub mod mask_gaps;
mod planes;
mod rectify;
mod relative;

use std::collections::BTreeMap;

use glam::{Mat3, Quat, Vec3};
use imaginarium_shared::asset::Placement;
use imaginarium_shared::geometry::{CameraPose, Obb, Plane};
use imaginarium_shared::layout::{GraphEdge, Relation, Room, SceneGraph, Wall};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::guide::{Observation, RelationHint, is_room_surface};
use crate::{PipelineError, Result};
pub use denoise::denoise_depth;
pub use mask_gaps::reclaim_gaps;
pub use planes::{ransac_plane, ransac_vertical_plane};
pub use rectify::{DepthWarp, measure_warp};
pub use relative::{RelativeFit, metric_from_relative};

/// Support tests (metres): a top and a bottom closer than this touch.
pub const SUPPORT_EPSILON: f32 = 0.06;
/// Highest bottom (m) of a box that may stand on the floor: below it an object that allows the
/// floor is put there; above it, an object left without support is a raised one.
const FLOOR_CONTACT_M: f32 = 0.25;
/// How close a box face must be to a wall to stand against it.
pub const WALL_EPSILON: f32 = 0.2;

/// One object as the image shows it, in the estimated world frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObservedObject {
    /// The object's id (its layout id is `obj_<instance>`).
    pub instance: u32,
    /// The mask id its pixels carry: the instance, or for one of two objects found in one mask,
    /// that mask's id.
    pub mask: u32,
    pub category: String,
    pub obb: Obb,
    pub pixels: usize,
    pub relation: Relation,
    /// Instance id of the supporting or containing object.
    pub parent: Option<u32>,
    /// Wall index for wall-hung objects and objects standing against a wall.
    pub wall: Option<usize>,
    /// d_vertical: centre height above the parent's centre, over the parent's height.
    pub d_vertical: Option<f32>,
    /// Interior depth points (world frame, outliers trimmed), at most [`KEPT_POINTS`], for the
    /// depth fit of the retrieved asset.
    pub points: Vec<Vec3>,
}

/// Points kept per object (an even stride over its interior pixels).
pub const KEPT_POINTS: usize = 2000;

#[derive(Debug, Clone)]
pub struct SceneAnalysis {
    /// World-from-camera pose in the frame built on the floor (z up, origin below the camera,
    /// x along the first wall).
    pub camera: CameraPose,
    pub room: Room,
    pub objects: Vec<ObservedObject>,
    /// Labels the geometry corrected and perception's relation hints it did not allow, in words.
    pub notes: Vec<String>,
}

/// What the analysis may know about categories from the library's metadata: where each can stand
/// (the stand-in for the paper's VLM question "is this supported by the floor?") and its retrieval
/// class (which categories a segmenter may take for one another).
#[derive(Debug, Clone, Default)]
pub struct PlacementPriors {
    placements: BTreeMap<String, Vec<Placement>>,
    classes: BTreeMap<String, String>,
}

impl PlacementPriors {
    /// No priors: every category may stand anywhere.
    pub fn new() -> PlacementPriors {
        PlacementPriors::default()
    }

    /// Adds what one asset's metadata says of its category: its placements join the category's,
    /// and the first asset's retrieval class is the category's.
    pub fn add(&mut self, category: &str, class: &str, placements: &[Placement]) {
        let known = self.placements.entry(category.to_owned()).or_default();
        for p in placements {
            if !known.contains(p) {
                known.push(*p);
            }
        }
        self.classes
            .entry(category.to_owned())
            .or_insert_with(|| class.to_owned());
    }

    /// Where the category may stand; `None` for a category the library does not have.
    pub fn get(&self, category: &str) -> Option<&Vec<Placement>> {
        self.placements.get(category)
    }

    fn allows(&self, category: &str, p: Placement) -> bool {
        self.get(category).is_none_or(|v| v.contains(&p))
    }

    /// The one other category of `category`'s retrieval class that may stand at `p`, where
    /// exactly one does.
    fn sibling_at(&self, category: &str, p: Placement) -> Option<&str> {
        let class = self.classes.get(category)?;
        let mut siblings = self
            .classes
            .iter()
            .filter(|(c, k)| *k == class && c.as_str() != category && self.allows(c, p))
            .map(|(c, _)| c.as_str());
        let first = siblings.next()?;
        siblings.next().is_none().then_some(first)
    }
}

/// Fewest wall-labelled points taken as the guide's wall mask.
const MIN_WALL_POINTS: usize = 200;
/// Height above the floor from which unmasked points may be wall.
const OFF_FLOOR_M: f32 = 0.15;

/// Camera-space points of every usable pixel (depth known, no flying pixel), with instance ids.
fn lift(o: &Observation, flying: &[bool]) -> Vec<(Vec3, u32)> {
    let k = &o.intrinsics;
    let w = o.width as usize;
    o.depth
        .par_iter()
        .enumerate()
        .filter(|(i, d)| **d > 0.0 && d.is_finite() && !flying[*i])
        .map(|(i, &d)| {
            (
                k.back_project((i % w) as f32 + 0.5, (i / w) as f32 + 0.5, d),
                o.instances[i],
            )
        })
        .collect()
}

/// Relative depth difference within which a neighbour agrees with a pixel.
const NEIGHBOUR_AGREES: f32 = 0.03;

/// Pixels whose depth agrees with none of their eight neighbours: depth models blend the two
/// sides of a discontinuity into points that belong to neither. A real surface, however thin (a
/// lamp's pole), continues in some direction.
fn flying_pixels(o: &Observation) -> Vec<bool> {
    let (w, h) = (o.width as usize, o.height as usize);
    let mut flying = vec![false; w * h];
    flying.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, is_flying) in row.iter_mut().enumerate() {
            let d = o.depth[y * w + x];
            if d <= 0.0 || !d.is_finite() {
                continue;
            }
            let (mut known, mut agree) = (0, false);
            for ny in y.saturating_sub(1)..(y + 2).min(h) {
                for nx in x.saturating_sub(1)..(x + 2).min(w) {
                    let n = o.depth[ny * w + nx];
                    if (nx, ny) == (x, y) || n <= 0.0 || !n.is_finite() {
                        continue;
                    }
                    known += 1;
                    agree |= (n - d).abs() <= NEIGHBOUR_AGREES * d;
                }
            }
            *is_flying = known > 0 && !agree;
        }
    });
    flying
}

/// Distance (capped at [`ERODE_PX`] + 1) from each pixel to its mask's outline: 1 on the outline
/// (a 4-neighbour of another instance, or the image border), then rings of 8-connected steps.
fn mask_depth(o: &Observation) -> Vec<u8> {
    let (w, h) = (o.width as usize, o.height as usize);
    let cap = ERODE_PX as u8 + 1;
    let mut dist = vec![cap; w * h];
    for y in 0..h {
        for x in 0..w {
            let id = o.instances[y * w + x];
            let edge = x == 0
                || y == 0
                || x + 1 == w
                || y + 1 == h
                || [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)]
                    .iter()
                    .any(|&(nx, ny)| o.instances[ny * w + nx] != id);
            if edge {
                dist[y * w + x] = 1;
            }
        }
    }
    // Two chamfer passes with unit steps in all eight directions.
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut d = dist[i];
            if x > 0 {
                d = d.min(dist[i - 1] + 1);
            }
            if y > 0 {
                d = d.min(dist[i - w] + 1);
                if x > 0 {
                    d = d.min(dist[i - w - 1] + 1);
                }
                if x + 1 < w {
                    d = d.min(dist[i - w + 1] + 1);
                }
            }
            dist[i] = d.min(cap);
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            let mut d = dist[i];
            if x + 1 < w {
                d = d.min(dist[i + 1] + 1);
            }
            if y + 1 < h {
                d = d.min(dist[i + w] + 1);
                if x + 1 < w {
                    d = d.min(dist[i + w + 1] + 1);
                }
                if x > 0 {
                    d = d.min(dist[i + w - 1] + 1);
                }
            }
            dist[i] = d.min(cap);
        }
    }
    dist
}

/// Pixels a mask's outline may be off by (segmenters err by a pixel or two).
pub const ERODE_PX: usize = 2;
/// Fewest points an object keeps before the doubtful ones near its outline count too.
const MIN_SURE_POINTS: usize = 40;
/// Relative depth step that makes a pixel the far side of a discontinuity.
const DEPTH_STEP: f32 = 0.05;

/// Whether, walking from a pixel in any of eight directions for up to [`ERODE_PX`] + 1 pixels of
/// its mask, the depth jumps nearer by more than [`DEPTH_STEP`] from one pixel to the next: then
/// the pixel lies behind a silhouette, on background its mask may have spilled onto. A surface
/// seen at a grazing angle deepens gradually and does not count.
fn behind_a_step(o: &Observation, i: usize) -> bool {
    let (w, h) = (o.width as i64, o.height as i64);
    let (x, y, id) = ((i as i64) % w, (i as i64) / w, o.instances[i]);
    const DIRECTIONS: [(i64, i64); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];
    DIRECTIONS.iter().any(|&(dx, dy)| {
        let mut previous = o.depth[i];
        for step in 1..=(ERODE_PX as i64 + 1) {
            let (nx, ny) = (x + dx * step, y + dy * step);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                return false;
            }
            let j = (ny * w + nx) as usize;
            let n = o.depth[j];
            if o.instances[j] != id || n <= 0.0 {
                return false;
            }
            if n < previous * (1.0 - DEPTH_STEP) {
                return true;
            }
            previous = n;
        }
        false
    })
}

pub fn analyse(o: &Observation, priors: &PlacementPriors, seed: u64) -> Result<SceneAnalysis> {
    o.validate()?;
    check_depth(o)?;
    let label = |id: u32| o.labels.get(&id).map(String::as_str).unwrap_or("");
    let flying = flying_pixels(o);
    let points = lift(o, &flying);
    let floor_pts: Vec<Vec3> = points
        .iter()
        .filter(|(_, id)| label(*id) == "floor")
        .map(|(p, _)| *p)
        .collect();
    let background: Vec<Vec3> = if floor_pts.len() >= 50 {
        floor_pts
    } else {
        // No floor mask: take the pixels that belong to no object.
        points
            .iter()
            .filter(|(_, id)| *id == 0 || is_room_surface(label(*id)))
            .map(|(p, _)| *p)
            .collect()
    };
    // The floor faces the camera from below: its normal has a negative image-y (up) component.
    let floor_cam = ransac_plane(&background, 0.02, 400, seed, |n| n.y.abs() > 0.35).ok_or_else(|| {
        PipelineError::Input(
            "no floor plane found: the depth map shows no large level surface; give a floor mask labelled 'floor'"
                .into(),
        )
    })?;
    let floor_cam = floor_cam.facing(Vec3::ZERO);
    let up_cam = floor_cam.normal;
    let labelled_walls: Vec<Vec3> = points
        .iter()
        .filter(|(_, id)| label(*id) == "wall")
        .map(|(p, _)| *p)
        .collect();
    let wall_pts = if labelled_walls.len() >= MIN_WALL_POINTS {
        labelled_walls
    } else {
        // No wall mask (a segmenter trained on COCO names no walls): the walls are among what no
        // mask covers, off the floor.
        points
            .iter()
            .filter(|(p, id)| *id == 0 && floor_cam.signed_distance(*p) > OFF_FLOOR_M)
            .map(|(p, _)| *p)
            .collect()
    };
    let walls_cam = planes::perpendicular_walls(&wall_pts, up_cam, seed);
    // World frame: z = up; x along the first wall (its normal is −y), or the camera's right.
    let x_dir = walls_cam
        .first()
        .map(|w| w.normal.cross(up_cam).normalize())
        .unwrap_or_else(|| (Vec3::X - Vec3::X.dot(up_cam) * up_cam).normalize());
    let y_dir = up_cam.cross(x_dir);
    let world_from_cam_rot = Mat3::from_cols(x_dir, y_dir, up_cam).transpose();
    let cam_height = floor_cam.signed_distance(Vec3::ZERO);
    let camera = CameraPose {
        rotation: Quat::from_mat3(&world_from_cam_rot).normalize(),
        position: Vec3::new(0.0, 0.0, cam_height),
    };
    let to_world = |p: Vec3| camera.camera_to_world(p);

    let walls: Vec<Wall> = walls_cam
        .iter()
        .map(|pl| {
            let n = (camera.rotation * pl.normal).with_z(0.0).normalize();
            let on = to_world(-pl.d * pl.normal);
            let plane = Plane::from_point_normal(on.with_z(0.0), n);
            let along = n.cross(Vec3::Z);
            let foot = plane.project(Vec3::ZERO);
            Wall {
                plane,
                start: foot - along * 3.0,
                end: foot + along * 3.0,
            }
        })
        .collect();
    let ceiling_height = points
        .iter()
        .filter(|(_, id)| label(*id) == "ceiling")
        .map(|(p, _)| to_world(*p).z)
        .fold(0.0f32, f32::max);

    // Objects: the points of each instance's mask in the world frame — never the outline (depth
    // there mixes surfaces), never a flying pixel, and not the far side of a depth step within
    // [`ERODE_PX`] of it inside the same mask: a mask dilated by a pixel or two reaches onto the
    // background behind the object, while thin near parts (a table's edge, a lamp's arm) stay.
    let w = o.width as usize;
    let inside = mask_depth(o);
    let mut per_instance: BTreeMap<u32, (Vec<Vec3>, Vec<Vec3>)> = BTreeMap::new();
    let mut pixels: BTreeMap<u32, usize> = BTreeMap::new();
    for (i, &id) in o.instances.iter().enumerate() {
        if id == 0 || is_room_surface(label(id)) {
            continue;
        }
        *pixels.entry(id).or_default() += 1;
        let d = o.depth[i];
        if d > 0.0 && d.is_finite() && inside[i] >= 2 && !flying[i] {
            let p = to_world(o.intrinsics.back_project((i % w) as f32 + 0.5, (i / w) as f32 + 0.5, d));
            let entry = per_instance.entry(id).or_default();
            if (inside[i] as usize) <= ERODE_PX && behind_a_step(o, i) {
                entry.1.push(p);
            } else {
                entry.0.push(p);
            }
        }
    }
    // Where the test leaves too few points (a small object all edge), the doubtful ones too.
    let per_instance: BTreeMap<u32, Vec<Vec3>> = per_instance
        .into_iter()
        .map(|(id, (mut sure, doubtful))| {
            if sure.len() < MIN_SURE_POINTS {
                sure.extend(doubtful);
            }
            (id, sure)
        })
        .collect();
    let mut objects: Vec<ObservedObject> = Vec::new();
    for (id, pts) in per_instance {
        if pts.len() < 8 {
            continue;
        }
        let pts = one_surface(pts, camera.position);
        let trimmed = trim_outliers(&pts);
        let Some(obb) = Obb::fit_upright(&trimmed) else {
            continue;
        };
        objects.push(ObservedObject {
            instance: id,
            mask: id,
            category: label(id).to_owned(),
            obb,
            pixels: pixels[&id],
            relation: Relation::Floor,
            parent: None,
            wall: None,
            d_vertical: None,
            points: trimmed
                .iter()
                .step_by(trimmed.len().div_ceil(KEPT_POINTS).max(1))
                .copied()
                .collect(),
        });
    }
    let mut notes = relabel_by_height(&mut objects, ceiling_height, priors);
    notes.extend(build_graph(
        &mut objects,
        &walls,
        ceiling_height,
        priors,
        &o.relation_hints,
    ));
    let ceiling_height = ceiling_or_guess(ceiling_height, &objects);
    Ok(SceneAnalysis {
        camera,
        room: Room {
            floor: Plane::from_point_normal(Vec3::ZERO, Vec3::Z),
            walls,
            ceiling_height,
        },
        objects,
        notes,
    })
}

/// How near the seen ceiling an object's top must come, and how far above the floor its bottom
/// must stay, for it to hang from the ceiling whatever its label says (metres). Looser than the
/// support test: a depth model's few per cent at the ceiling's distance.
const HANGS_TOP_M: f32 = 0.15;
const HANGS_BOTTOM_M: f32 = 1.0;
/// A bottom this far above the floor hangs whether the ceiling is seen or not (the guides'
/// cameras look down into the room and seldom see it): nothing standing on the floor shows one
/// unless something as tall hides all of it below.
const HANGS_ALONE_M: f32 = 1.6;
/// How near the floor the bottom of an object that stands must come, and how far below the
/// ceiling its top must stay (metres).
const STANDS_BOTTOM_M: f32 = 0.15;
const STANDS_TOP_M: f32 = 0.5;

/// Labels the geometry contradicts, corrected within the label's retrieval class: a segmenter
/// that takes a pendant lamp for a floor lamp names a lamp whose top touches the ceiling and whose
/// bottom is far off the floor, which a floor lamp cannot be (placed as one, it would be stretched
/// or dropped to the floor). Where the label's category may not be where the object is and exactly
/// one other category of its class may, the object takes that category; each change is named in
/// the returned notes. `ceiling` is the seen ceiling's height, 0 where it is not seen.
fn relabel_by_height(objects: &mut [ObservedObject], ceiling: f32, priors: &PlacementPriors) -> Vec<String> {
    let mut notes = Vec::new();
    let seen = ceiling > 0.0;
    for o in objects.iter_mut() {
        let (lo, hi) = o.obb.z_range();
        let hangs = (seen && ceiling - hi < HANGS_TOP_M && lo > HANGS_BOTTOM_M) || lo > HANGS_ALONE_M;
        let stands = seen && lo < STANDS_BOTTOM_M && ceiling - hi > STANDS_TOP_M;
        let wanted = if hangs {
            Placement::Ceiling
        } else if stands {
            Placement::Floor
        } else {
            continue;
        };
        if priors.allows(&o.category, wanted) {
            continue;
        }
        if let Some(sibling) = priors.sibling_at(&o.category, wanted) {
            notes.push(format!(
                "{} {}: relabelled {sibling}, its top {:.2} m and bottom {:.2} m above the floor",
                o.category, o.instance, hi, lo
            ));
            o.category = sibling.to_owned();
        }
    }
    notes
}

/// The ceiling's height: the seen one (`seen` > 0), else the tops of ceiling-hung objects, else a
/// typical room height above everything seen.
fn ceiling_or_guess(seen: f32, objects: &[ObservedObject]) -> f32 {
    if seen > 0.0 {
        seen
    } else if objects.iter().any(|o| o.relation == Relation::Ceiling) {
        objects
            .iter()
            .filter(|o| o.relation == Relation::Ceiling)
            .map(|o| o.obb.z_range().1)
            .fold(0.0f32, f32::max)
    } else {
        objects.iter().map(|o| o.obb.z_range().1).fold(2.5f32, f32::max)
    }
}

/// Refuses depth no scene can come from: almost no pixel with depth, or one value everywhere (a
/// depth model's failure, or the wrong file).
fn check_depth(o: &Observation) -> Result<()> {
    let mut known: Vec<f32> = o.depth.iter().copied().filter(|d| *d > 0.0 && d.is_finite()).collect();
    if known.len() < o.depth.len() / 100 + 3 {
        return Err(PipelineError::Input(format!(
            "the depth map has depth at only {} of {} pixels; give a depth map (0 means unknown)",
            known.len(),
            o.depth.len()
        )));
    }
    // Three order statistics, each selected within the part the one before left on its side.
    let (lo_at, mid_at, hi_at) = (known.len() / 100, known.len() / 2, known.len() - 1 - known.len() / 100);
    let (below, &mut median, above) = known.select_nth_unstable_by(mid_at, f32::total_cmp);
    let lo = if lo_at < mid_at {
        *below.select_nth_unstable_by(lo_at, f32::total_cmp).1
    } else {
        median
    };
    let hi = if hi_at > mid_at {
        *above.select_nth_unstable_by(hi_at - mid_at - 1, f32::total_cmp).1
    } else {
        median
    };
    if hi - lo < 0.01 * median {
        return Err(PipelineError::Input(format!(
            "the depth map is flat: 98 % of its pixels lie within {:.4} of {median:.3} m; a room's depth varies",
            hi - lo
        )));
    }
    Ok(())
}

/// Smallest gap in distance from the camera, in metres and as a share of the distance, that
/// parts a mask's points from a surface further back.
const SURFACE_GAP_M: f32 = 0.2;
const SURFACE_GAP_SHARE: f32 = 0.05;
/// Largest share of a mask's points that may lie on such a surface and be dropped.
const SPILL_SHARE: f32 = 0.45;

/// A mask's points without those on a surface well behind it: sorted by distance from the
/// camera, the points past the first gap beyond the median one wider than [`SURFACE_GAP_M`],
/// [`SURFACE_GAP_SHARE`] of the distance and the nearer half's width, if they are at most
/// [`SPILL_SHARE`] of the points. A
/// mask a segmenter drew a pixel or two too wide around a thin object (a pendant lamp's shade
/// and cord) holds the wall or ceiling far behind it; the object's own visible surface has no
/// such gap. Points in front are kept: an object seen in pieces between occluders (a rug under
/// a sofa and a table) has them at any depth.
fn one_surface(pts: Vec<Vec3>, eye: Vec3) -> Vec<Vec3> {
    if pts.len() < 16 {
        return pts;
    }
    let mut by_range: Vec<(f32, Vec3)> = pts.iter().map(|&p| (p.distance(eye), p)).collect();
    by_range.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mid = by_range.len() / 2;
    // No wider than the nearer half of the points spans across: the inside of a lampshade lies
    // a shade's width behind its rim.
    let (lo, hi) = by_range[..=mid]
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &(_, p)| {
            (lo.min(p), hi.max(p))
        });
    let span = (hi - lo).truncate().max_element();
    let gap = SURFACE_GAP_M.max(SURFACE_GAP_SHARE * by_range[mid].0).max(span);
    let end = (mid..by_range.len() - 1)
        .find(|&i| by_range[i + 1].0 - by_range[i].0 > gap)
        .map_or(by_range.len(), |i| i + 1);
    if end == by_range.len() || ((by_range.len() - end) as f32) > SPILL_SHARE * by_range.len() as f32 {
        return pts;
    }
    by_range[..end].iter().map(|&(_, p)| p).collect()
}

/// Drops the 1 % extremes along each world axis (stray depth at silhouettes).
fn trim_outliers(pts: &[Vec3]) -> Vec<Vec3> {
    if pts.len() < 50 {
        return pts.to_vec();
    }
    let bounds: Vec<(f32, f32)> = (0..3)
        .map(|k| {
            let mut v: Vec<f32> = pts.iter().map(|p| p[k]).collect();
            v.sort_by(f32::total_cmp);
            (v[v.len() / 100], v[v.len() - 1 - v.len() / 100])
        })
        .collect();
    pts.iter()
        .copied()
        .filter(|p| (0..3).all(|k| p[k] >= bounds[k].0 - 1e-4 && p[k] <= bounds[k].1 + 1e-4))
        .collect()
}

/// How far a hinted support may stray from the geometric rule and still be taken: the child's
/// bottom within this of the parent's top, its centre within this of the parent's footprint. A
/// depth model's few centimetres of error break the strict rule ([`SUPPORT_EPSILON`]); a hint
/// whose objects lie further apart than this is not one the depth allows.
pub const HINT_SLACK_M: f32 = 0.15;

/// The scene graph: floor support tree first (objects the priors allow on the floor whose bottom
/// is near it), then, breadth-first down the tree, objects resting on (|z_max(a) − z_min(b)| < ε
/// within a's footprint) or inside (centre within a's box) those already placed; ceiling-hung and
/// wall-hung objects by prior and distance; boxes of floor objects extended to the floor.
///
/// Perception's relation `hints` (a vision-language model's) come first where the priors and the
/// geometry allow them, within [`HINT_SLACK_M`]: a lamp the depth shows 10 cm above its
/// nightstand is still on it, a frame whose foot reaches the floor still hangs on the wall, a
/// table whose legs the picture hides stands on the floor (its box is extended to it), not on the
/// rug below its top. A hint the geometry does not allow is left, and said in the returned notes.
fn build_graph(
    objects: &mut [ObservedObject],
    walls: &[Wall],
    ceiling: f32,
    priors: &PlacementPriors,
    hints: &[RelationHint],
) -> Vec<String> {
    let allows = |cat: &str, p: Placement| priors.allows(cat, p);
    let only = |cat: &str, p: Placement| priors.get(cat).is_some_and(|v| v.len() == 1 && v[0] == p);
    let n = objects.len();
    let mut assigned = vec![false; n];
    let (hinted, notes) = taken_hints(objects, walls, hints, &allows);
    for (i, o) in objects.iter_mut().enumerate() {
        if let Some(taken) = hinted[i] {
            match taken {
                Taken::Wall(w) => (o.relation, o.wall) = (Relation::Wall, Some(w)),
                Taken::Ceiling => o.relation = Relation::Ceiling,
                Taken::Floor => o.relation = Relation::Floor,
                // Placed under its parent by the breadth-first pass.
                Taken::Under(..) => continue,
            }
            assigned[i] = true;
            continue;
        }
        let (lo, hi) = o.obb.z_range();
        if only(&o.category, Placement::Ceiling)
            || (ceiling > 0.0 && (ceiling - hi) < SUPPORT_EPSILON && allows(&o.category, Placement::Ceiling))
        {
            o.relation = Relation::Ceiling;
            assigned[i] = true;
        } else if only(&o.category, Placement::Wall) {
            o.relation = Relation::Wall;
            o.wall = nearest_wall(&o.obb, walls).map(|(w, _)| w);
            assigned[i] = true;
        } else if allows(&o.category, Placement::Floor) && lo < FLOOR_CONTACT_M {
            o.relation = Relation::Floor;
            assigned[i] = true;
        }
    }
    // Breadth-first: children of already-placed objects.
    let mut frontier: Vec<usize> = (0..n)
        .filter(|&i| assigned[i] && objects[i].relation == Relation::Floor)
        .collect();
    while !frontier.is_empty() {
        let mut next = Vec::new();
        for &a in &frontier {
            for b in 0..n {
                if assigned[b] || a == b {
                    continue;
                }
                let (pa, pb) = (&objects[a].obb, &objects[b].obb);
                let (alo, ahi) = pa.z_range();
                let (blo, bhi) = pb.z_range();
                let centre_inside_xy = pa.contains(pb.center.with_z(pa.center.z), 0.02);
                let relation = if let Some(Taken::Under(parent, rel)) = hinted[b] {
                    (parent == a).then_some(rel)
                } else if centre_inside_xy && (ahi - blo).abs() < SUPPORT_EPSILON {
                    Some(Relation::On)
                } else if pa.contains(pb.center, 0.0) && blo >= alo - 0.01 && bhi <= ahi + 0.01 {
                    Some(Relation::Inside)
                } else {
                    None
                };
                if let Some(rel) = relation {
                    let d_vertical = (pb.center.z - pa.center.z) / (ahi - alo).max(1e-3);
                    let parent = objects[a].instance;
                    let o = &mut objects[b];
                    o.relation = rel;
                    o.parent = Some(parent);
                    o.d_vertical = Some(d_vertical);
                    assigned[b] = true;
                    next.push(b);
                }
            }
        }
        frontier = next;
    }
    // Whatever is left: the nearest surface below it, else the floor.
    for b in 0..n {
        if assigned[b] {
            continue;
        }
        let (blo, _) = objects[b].obb.z_range();
        // The objects under its centre, and of those the highest whose top it can rest on.
        let under: Vec<usize> = (0..n)
            .filter(|&a| {
                a != b
                    && objects[a]
                        .obb
                        .contains(objects[b].obb.center.with_z(objects[a].obb.center.z), 0.05)
            })
            .collect();
        let below = under
            .iter()
            .copied()
            .filter(|&a| objects[a].obb.z_range().1 <= blo + SUPPORT_EPSILON)
            .max_by(|&x, &y| objects[x].obb.z_range().1.total_cmp(&objects[y].obb.z_range().1));
        let parent = below.map(|a| objects[a].instance);
        if parent.is_none() && blo > FLOOR_CONTACT_M {
            // Why a raised object ends on the floor: what lies under its centre, and how far each
            // top is above the object's bottom (more than SUPPORT_EPSILON rules it out).
            let tops: Vec<(&str, f32)> = under
                .iter()
                .map(|&a| (objects[a].category.as_str(), objects[a].obb.z_range().1 - blo))
                .collect();
            tracing::debug!(category = %objects[b].category, bottom = blo, under = ?tops, "no support below a raised object: on the floor");
        }
        let o = &mut objects[b];
        o.relation = if parent.is_some() {
            Relation::On
        } else {
            Relation::Floor
        };
        o.parent = parent;
    }
    // Floor objects: boxes reach the floor; note the walls they stand against.
    for o in objects.iter_mut().filter(|o| o.relation == Relation::Floor) {
        let (_, hi) = o.obb.z_range();
        o.obb.center.z = 0.5 * hi;
        o.obb.half_extents.z = 0.5 * hi;
        if let Some(w) = wall_behind(&o.obb, walls) {
            o.wall = Some(w);
        }
    }
    notes
}

/// A relation hint the geometry allows, by object index.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Taken {
    Floor,
    Ceiling,
    /// On the wall of this index.
    Wall(usize),
    /// `On` or `Inside` the object of this index.
    Under(usize, Relation),
}

/// Which `hints` the priors and the geometry allow, per object, and notes on the rest.
fn taken_hints(
    objects: &[ObservedObject],
    walls: &[Wall],
    hints: &[RelationHint],
    allows: &dyn Fn(&str, Placement) -> bool,
) -> (Vec<Option<Taken>>, Vec<String>) {
    let mut taken = vec![None; objects.len()];
    let mut notes = Vec::new();
    let index = |id: u32| objects.iter().position(|o| o.instance == id);
    for hint in hints {
        let Some(b) = index(hint.instance) else {
            continue;
        };
        let o = &objects[b];
        let what = format!("{} {}", o.category, hint.instance);
        let verdict: std::result::Result<Taken, String> = match hint.relation {
            Relation::Floor if !allows(&o.category, Placement::Floor) => {
                Err("a floor placement the library does not allow".into())
            }
            Relation::Floor => Ok(Taken::Floor),
            Relation::Ceiling if !allows(&o.category, Placement::Ceiling) => {
                Err("a ceiling placement the library does not allow".into())
            }
            Relation::Ceiling => Ok(Taken::Ceiling),
            Relation::Wall if !allows(&o.category, Placement::Wall) => {
                Err("a wall placement the library does not allow".into())
            }
            Relation::Wall => match nearest_wall(&o.obb, walls) {
                Some((w, d)) if d < WALL_EPSILON + HINT_SLACK_M => Ok(Taken::Wall(w)),
                Some((_, d)) => Err(format!("on a wall, but the nearest is {d:.2} m away")),
                None => Err("on a wall, but the guide shows none".into()),
            },
            Relation::On | Relation::Inside => match hint.parent.and_then(index) {
                Some(a) if a != b => {
                    let pa = &objects[a].obb;
                    let (alo, ahi) = pa.z_range();
                    let (blo, bhi) = o.obb.z_range();
                    let over = pa.contains(o.obb.center.with_z(pa.center.z), HINT_SLACK_M);
                    let fits = match hint.relation {
                        Relation::On => over && (ahi - blo).abs() < HINT_SLACK_M,
                        _ => over && blo >= alo - HINT_SLACK_M && bhi <= ahi + HINT_SLACK_M,
                    };
                    if fits {
                        Ok(Taken::Under(a, hint.relation))
                    } else {
                        Err(format!(
                            "{} {} {}, which the depth puts apart",
                            hint.relation.name(),
                            objects[a].category,
                            objects[a].instance
                        ))
                    }
                }
                _ => Err(format!("{} an object the guide does not have", hint.relation.name())),
            },
        };
        match verdict {
            Ok(t) => taken[b] = Some(t),
            Err(why) => notes.push(format!("scene graph: the hint for {what} was not taken ({why})")),
        }
    }
    // Hints that go round in a circle support nothing: the first of each circle is left.
    for b in 0..objects.len() {
        let mut p = b;
        for _ in 0..objects.len() {
            let Some(Taken::Under(next, _)) = taken[p] else {
                break;
            };
            p = next;
            if p == b {
                taken[b] = None;
                notes.push(format!(
                    "scene graph: the hint for {} {} was not taken (its supports go round in a circle)",
                    objects[b].category, objects[b].instance
                ));
                break;
            }
        }
    }
    (taken, notes)
}

/// The wall a floor object's box stands against: the nearest, if within [`WALL_EPSILON`].
pub fn wall_behind(obb: &Obb, walls: &[Wall]) -> Option<usize> {
    nearest_wall(obb, walls)
        .filter(|&(_, d)| d < WALL_EPSILON)
        .map(|(w, _)| w)
}

/// Distance from a wall plane to a box's closest corner.
fn distance_to_wall(obb: &Obb, wall: &Wall) -> f32 {
    obb.corners()
        .iter()
        .map(|c| wall.plane.signed_distance(*c))
        .fold(f32::INFINITY, f32::min)
        .abs()
}

/// The wall nearest to a box (distance from the wall plane to the box's closest corner).
fn nearest_wall(obb: &Obb, walls: &[Wall]) -> Option<(usize, f32)> {
    walls
        .iter()
        .enumerate()
        .map(|(i, w)| (i, distance_to_wall(obb, w)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Summary used in provenance and tests.
pub fn describe(graph: &SceneGraph) -> String {
    graph
        .edges
        .iter()
        .map(|e: &GraphEdge| format!("{} {:?} {:?}", e.child, e.relation, e.parent))
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(point: Vec3, normal: Vec3) -> Wall {
        Wall {
            plane: Plane::from_point_normal(point, normal),
            start: point,
            end: point,
        }
    }

    #[test]
    fn a_mask_spilled_onto_the_wall_behind_keeps_only_the_object_s_surface() {
        let eye = Vec3::new(0.0, 0.0, 1.5);
        // A lamp shade 3 m away (a 30 cm block of points), its mask spilled onto a wall 2.5 m
        // further back (a quarter of the points) and onto the edge of a sofa 1 m in front.
        let at = |range: f32, i: usize| eye + Vec3::new((i % 10) as f32 * 0.03, range, (i / 10) as f32 * 0.03);
        let mut pts: Vec<Vec3> = (0..100).map(|i| at(3.0 + (i % 7) as f32 * 0.04, i)).collect();
        pts.extend((0..40).map(|i| at(5.5 + (i % 3) as f32 * 0.01, i)));
        pts.extend((0..10).map(|i| at(2.0, i)));
        let kept = one_surface(pts, eye);
        assert_eq!(kept.len(), 110, "the wall dropped, the sofa's edge in front kept");
        assert!(kept.iter().all(|p| p.distance(eye) < 3.5));
        // A rug seen at a grazing angle runs 3 m away from the camera without a gap: kept whole.
        let rug: Vec<Vec3> = (0..300)
            .map(|i| eye + Vec3::new(0.0, 3.0 + i as f32 * 0.01, -1.5))
            .collect();
        assert_eq!(one_surface(rug.clone(), eye), rug);
        // A far piece too large to be spill (half the points): nothing is dropped.
        let pieces: Vec<Vec3> = (0..100).map(|i| at(if i < 50 { 3.0 } else { 4.0 }, i)).collect();
        assert_eq!(one_surface(pieces.clone(), eye), pieces);
        // A gap no wider than the object itself (the far inside of a 1 m lampshade): kept.
        let shade: Vec<Vec3> = (0..100)
            .map(|i| eye + Vec3::new((i % 10) as f32 * 0.11, if i < 70 { 3.0 } else { 3.8 }, 0.0))
            .collect();
        assert_eq!(one_surface(shade.clone(), eye).len(), 100);
    }

    #[test]
    fn the_wall_behind_a_box_is_the_nearest_within_epsilon() {
        // A back wall at y = 2 (normal −y) and a side wall at x = −3 (normal +x).
        let walls = [
            wall(Vec3::new(0.0, 2.0, 0.0), Vec3::NEG_Y),
            wall(Vec3::new(-3.0, 0.0, 0.0), Vec3::X),
        ];
        // A 1 m × 0.6 m box whose back face is 0.15 m from the back wall, 1.5 m from the side wall.
        let near_back = Obb::new(Vec3::new(0.0, 1.55, 0.5), Vec3::new(0.5, 0.3, 0.5), Quat::IDENTITY);
        assert_eq!(wall_behind(&near_back, &walls), Some(0));
        // 0.25 m off: not against it.
        let off = Obb::new(Vec3::new(0.0, 1.45, 0.5), Vec3::new(0.5, 0.3, 0.5), Quat::IDENTITY);
        assert_eq!(wall_behind(&off, &walls), None);
        // In the corner, the closer wall wins: 0.05 m from the side wall, 0.15 m from the back.
        let corner = Obb::new(Vec3::new(-2.45, 1.55, 0.5), Vec3::new(0.5, 0.3, 0.5), Quat::IDENTITY);
        assert_eq!(wall_behind(&corner, &walls), Some(1));
    }

    fn object(instance: u32, category: &str, center: Vec3, half: Vec3) -> ObservedObject {
        ObservedObject {
            instance,
            mask: instance,
            category: category.into(),
            obb: Obb::new(center, half, Quat::IDENTITY),
            pixels: 1000,
            relation: Relation::Floor,
            parent: None,
            wall: None,
            d_vertical: None,
            points: Vec::new(),
        }
    }

    /// A nightstand (top at 0.6 m), a lamp the depth sinks 10 cm into it, a vase 1 m from it, and
    /// a frame whose foot reaches 0.2 m off the floor, 0.1 m from the back wall. By geometry alone
    /// the lamp and the vase rest on nothing (so on the floor) and the frame stands on the floor.
    fn room() -> (Vec<ObservedObject>, Vec<Wall>) {
        let objects = vec![
            object(1, "nightstand", Vec3::new(0.0, 1.5, 0.3), Vec3::new(0.25, 0.2, 0.3)),
            object(2, "lamp", Vec3::new(0.0, 1.5, 0.7), Vec3::new(0.1, 0.1, 0.2)),
            object(3, "vase", Vec3::new(1.0, 0.0, 0.9), Vec3::new(0.1, 0.1, 0.2)),
            object(
                4,
                "picture_frame",
                Vec3::new(-1.0, 1.85, 0.8),
                Vec3::new(0.3, 0.05, 0.6),
            ),
        ];
        (objects, vec![wall(Vec3::new(0.0, 2.0, 0.0), Vec3::NEG_Y)])
    }

    #[test]
    fn hints_the_geometry_allows_set_the_graph_and_the_rest_are_named() {
        let priors = PlacementPriors::new();
        let (mut plain, walls) = room();
        assert!(build_graph(&mut plain, &walls, 0.0, &priors, &[]).is_empty());
        // 10 cm into the nightstand's top is beyond the strict 6 cm rule.
        assert_eq!((plain[1].relation, plain[1].parent), (Relation::Floor, None));
        assert_eq!(plain[3].relation, Relation::Floor);

        let hint = |instance, relation, parent| RelationHint {
            instance,
            relation,
            parent,
        };
        let hints = [
            hint(2, Relation::On, Some(1)),
            // The vase is 1 m from the nightstand: not a support the depth allows.
            hint(3, Relation::On, Some(1)),
            hint(4, Relation::Wall, None),
            // A hint about an object the guide does not have is ignored.
            hint(9, Relation::Floor, None),
        ];
        let (mut hinted, walls) = room();
        let notes = build_graph(&mut hinted, &walls, 0.0, &priors, &hints);
        assert_eq!((hinted[1].relation, hinted[1].parent), (Relation::On, Some(1)));
        assert!(hinted[1].d_vertical.is_some());
        assert_eq!((hinted[3].relation, hinted[3].wall), (Relation::Wall, Some(0)));
        assert_eq!((hinted[2].relation, hinted[2].parent), (Relation::Floor, None));
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(
            notes[0].contains("vase 3") && notes[0].contains("on nightstand 1, which the depth puts apart"),
            "{notes:?}"
        );

        // The library's priors win over a hint: a nightstand cannot hang on a wall.
        let mut floor_only = PlacementPriors::new();
        floor_only.add("nightstand", "cabinet", &[Placement::Floor]);
        let (mut objects, walls) = room();
        let notes = build_graph(&mut objects, &walls, 0.0, &floor_only, &[hint(1, Relation::Wall, None)]);
        assert_eq!(objects[0].relation, Relation::Floor);
        assert!(notes[0].contains("the library does not allow"), "{notes:?}");

        // A table whose legs the picture hides (only its top seen, 0.42 m up) over a rug: by
        // geometry it rests on the rug; said to stand on the floor, it does, its box down to it.
        let (mut objects, walls) = room();
        objects.push(object(
            7,
            "coffee_table",
            Vec3::new(2.5, 0.0, 0.45),
            Vec3::new(0.4, 0.3, 0.03),
        ));
        objects.push(object(8, "rug", Vec3::new(2.5, 0.0, 0.005), Vec3::new(1.0, 0.8, 0.005)));
        let mut plain = objects.clone();
        build_graph(&mut plain, &walls, 0.0, &priors, &[]);
        assert_eq!((plain[4].relation, plain[4].parent), (Relation::On, Some(8)));
        let notes = build_graph(&mut objects, &walls, 0.0, &priors, &[hint(7, Relation::Floor, None)]);
        assert!(notes.is_empty(), "{notes:?}");
        assert_eq!((objects[4].relation, objects[4].parent), (Relation::Floor, None));
        assert!((objects[4].obb.z_range().0).abs() < 1e-6);

        // Supports in a circle are not taken: two boxes in one place, each said to be inside the
        // other, which the geometry allows both ways.
        let (mut objects, walls) = room();
        objects.push(object(5, "book", Vec3::new(2.0, 0.0, 0.5), Vec3::splat(0.1)));
        objects.push(object(6, "book", Vec3::new(2.0, 0.0, 0.52), Vec3::splat(0.1)));
        let circle = [hint(5, Relation::Inside, Some(6)), hint(6, Relation::Inside, Some(5))];
        let notes = build_graph(&mut objects, &walls, 0.0, &priors, &circle);
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(
            notes[0].contains("book 5") && notes[0].contains("round in a circle"),
            "{notes:?}"
        );
        assert_ne!((objects[4].parent, objects[5].parent), (Some(6), Some(5)));
    }

    /// The built-in library's three lamps: one class, one placement each.
    fn lamp_priors() -> PlacementPriors {
        let mut priors = PlacementPriors::new();
        priors.add("floor_lamp", "lamp", &[Placement::Floor]);
        priors.add("table_lamp", "lamp", &[Placement::On]);
        priors.add("pendant_lamp", "lamp", &[Placement::Ceiling]);
        priors.add("nightstand", "cabinet", &[Placement::Floor]);
        priors
    }

    #[test]
    fn a_label_the_height_contradicts_takes_the_one_category_of_its_class_that_fits() {
        let priors = lamp_priors();
        let mut objects = vec![
            // Called a floor lamp, but hanging 1.9–2.4 m up: the pendant lamp.
            object(1, "floor_lamp", Vec3::new(0.0, 1.0, 2.15), Vec3::new(0.2, 0.2, 0.25)),
            // A floor lamp that is one (0–1.6 m).
            object(2, "floor_lamp", Vec3::new(1.0, 1.0, 0.8), Vec3::new(0.2, 0.2, 0.8)),
            // Called a pendant lamp, standing on the floor 2 m under the ceiling: the floor lamp.
            object(3, "pendant_lamp", Vec3::new(-1.0, 1.0, 0.75), Vec3::new(0.2, 0.2, 0.75)),
            // A nightstand seen only above 1.7 m has no other category of its class to be.
            object(4, "nightstand", Vec3::new(0.0, 0.0, 1.9), Vec3::new(0.25, 0.2, 0.2)),
        ];
        let notes = relabel_by_height(&mut objects, 0.0, &priors);
        // Without a seen ceiling only the object hanging far above the floor is relabelled.
        let categories = |o: &[ObservedObject]| o.iter().map(|o| o.category.clone()).collect::<Vec<_>>();
        assert_eq!(
            categories(&objects),
            ["pendant_lamp", "floor_lamp", "pendant_lamp", "nightstand"]
        );
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(
            notes[0].starts_with("floor_lamp 1: relabelled pendant_lamp"),
            "{notes:?}"
        );
        // With the ceiling seen at 2.7 m the standing "pendant lamp" is the floor lamp too.
        let notes = relabel_by_height(&mut objects, 2.7, &priors);
        assert_eq!(
            categories(&objects),
            ["pendant_lamp", "floor_lamp", "floor_lamp", "nightstand"]
        );
        assert_eq!(notes.len(), 1, "{notes:?}");
        // Two categories of the class that may hang: no guess between them.
        let mut two = lamp_priors();
        two.add("chandelier", "lamp", &[Placement::Ceiling]);
        let mut hanging = vec![object(
            1,
            "floor_lamp",
            Vec3::new(0.0, 1.0, 2.15),
            Vec3::new(0.2, 0.2, 0.25),
        )];
        assert!(relabel_by_height(&mut hanging, 0.0, &two).is_empty());
        assert_eq!(hanging[0].category, "floor_lamp");
    }
}
