//! How much larger the object's mask is than the fitted asset's outline (ours, beyond the paper):
//! the evidence of scale that depth cannot give. A depth map `s` times too deep shows every object
//! `s` times too far; the depth fit then finds the asset there, at its own size (its pull to the
//! asset's size decides what the points leave open) or `s` times larger. Either way the mask says
//! which: an asset of its real size `s` times too far projects `s` times smaller than its mask.
//! So `fitted size × mask extent / outline extent` is the factor by which the depth magnifies the
//! scene, whatever the fit did with the depth's scale.
//!
//! Only extents the picture shows whole count: a side of the mask that reaches the image border
//! or a nearer object may be cut short, so a width counts only where its left and right side are
//! both free, a height where its top and bottom are.

use std::collections::HashMap;

use imaginarium_shared::geometry::surface::SurfaceSamples;
use imaginarium_shared::layout::{CameraRecord, PlacedObject};

/// Fewest pixels an extent must span, in the mask and in the outline, to be measured: a
/// segmenter's outline a pixel or two off moves a smaller one by more than the scale error.
pub const MIN_EXTENT_PX: f32 = 24.0;
/// How much nearer (relative depth) a neighbouring pixel of another instance must be to hide the
/// object's side behind it.
const OCCLUDER_MARGIN: f32 = 0.03;

/// The guide's masks and depth, for the sides' occlusion test, with every mask's pixel box found in
/// one pass over the image (each object's vote then reads only its own box).
pub struct MaskView<'a> {
    instances: &'a [u32],
    depth: &'a [f32],
    width: u32,
    height: u32,
    /// Whether a mask id is one of the room's surfaces (floor, walls, ceiling), which hide nothing.
    is_room: &'a dyn Fn(u32) -> bool,
    /// Smallest and largest pixel `[u, v]` of each mask id.
    boxes: HashMap<u32, ([u32; 2], [u32; 2])>,
}

/// The mask's pixel bounds and whether each side shows whole: `[left, right, top, bottom]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MaskBounds {
    min: [u32; 2],
    max: [u32; 2],
    free: [bool; 4],
}

impl<'a> MaskView<'a> {
    pub fn new(
        instances: &'a [u32],
        depth: &'a [f32],
        width: u32,
        height: u32,
        is_room: &'a dyn Fn(u32) -> bool,
    ) -> MaskView<'a> {
        let w = width.max(1) as usize;
        let mut boxes: HashMap<u32, ([u32; 2], [u32; 2])> = HashMap::new();
        for (i, &id) in instances.iter().enumerate() {
            let (u, v) = ((i % w) as u32, (i / w) as u32);
            let (min, max) = boxes.entry(id).or_insert(([u, v], [u, v]));
            *min = [min[0].min(u), min[1].min(v)];
            *max = [max[0].max(u), max[1].max(v)];
        }
        MaskView {
            instances,
            depth,
            width,
            height,
            is_room,
            boxes,
        }
    }

    fn at(&self, u: i64, v: i64) -> Option<usize> {
        (u >= 0 && v >= 0 && u < i64::from(self.width) && v < i64::from(self.height))
            .then(|| v as usize * self.width as usize + u as usize)
    }

    /// Whether the pixel beside mask pixel `(u, v)` (offset `du, dv`) leaves the mask's side free: it
    /// is in the image, and it is the same mask, background, a room surface, or something farther.
    fn free_beside(&self, u: u32, v: u32, du: i64, dv: i64, own: u32) -> bool {
        let Some(j) = self.at(i64::from(u) + du, i64::from(v) + dv) else {
            return false;
        };
        let id = self.instances[j];
        if id == own || id == 0 || (self.is_room)(id) {
            return true;
        }
        let own_depth = self.depth[v as usize * self.width as usize + u as usize];
        let other = self.depth[j];
        // Unknown depth on either side: a hole at a depth step, most likely a nearer edge.
        own_depth > 0.0 && other > 0.0 && other >= own_depth * (1.0 - OCCLUDER_MARGIN)
    }

    fn bounds(&self, own: u32) -> Option<MaskBounds> {
        let w = self.width as usize;
        let &(min, max) = self.boxes.get(&own)?;
        // A side is free where every mask pixel on its extreme row or column has a free pixel
        // beyond it (two pixels out: the outline itself is the least sure part of a mask).
        let mut free = [true; 4];
        let inside = (min[1]..=max[1])
            .flat_map(|v| (min[0]..=max[0]).map(move |u| (u, v)))
            .filter(|&(u, v)| self.instances[v as usize * w + u as usize] == own);
        for (u, v) in inside {
            let sides = [
                (u == min[0], -2, 0),
                (u == max[0], 2, 0),
                (v == min[1], 0, -2),
                (v == max[1], 0, 2),
            ];
            for (k, (extreme, du, dv)) in sides.into_iter().enumerate() {
                if extreme && free[k] && !self.free_beside(u, v, du, dv, own) {
                    free[k] = false;
                }
            }
        }
        Some(MaskBounds { min, max, free })
    }
}

/// Log of how much larger the mask `own` is than the outline of `object` (its asset's surface
/// `samples`) seen from `camera`: the mean over the width and the height where each shows whole
/// and spans at least [`MIN_EXTENT_PX`]; `None` where neither does.
pub fn log_mask_over_outline(
    object: &PlacedObject,
    samples: &SurfaceSamples,
    camera: &CameraRecord,
    view: &MaskView,
    own: u32,
) -> Option<f32> {
    let bounds = view.bounds(own)?;
    // Every sample: the outline's extremes are where a sparser set falls short of the edges.
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    let to_world = crate::scene::object_transform(object);
    for q in &samples.points {
        let c = camera.pose.world_to_camera(to_world.transform_point3(*q));
        // An outline that reaches behind the camera has no extent to compare.
        let px = camera.intrinsics.project(c).filter(|_| c.z > 0.05)?;
        lo = [lo[0].min(px.x), lo[1].min(px.y)];
        hi = [hi[0].max(px.x), hi[1].max(px.y)];
    }
    let mut logs = Vec::with_capacity(2);
    for axis in 0..2 {
        let (a, b) = (2 * axis, 2 * axis + 1);
        if !(bounds.free[a] && bounds.free[b]) {
            continue;
        }
        // Pixel centres of the extreme mask pixels are a pixel's width inside its true extent.
        let mask = (bounds.max[axis] - bounds.min[axis] + 1) as f32;
        let outline = hi[axis] - lo[axis];
        if mask >= MIN_EXTENT_PX && outline >= MIN_EXTENT_PX {
            logs.push((mask / outline).ln());
        }
    }
    (!logs.is_empty()).then(|| logs.iter().sum::<f32>() / logs.len() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};
    use imaginarium_shared::geometry::{Aabb, CameraPose, Intrinsics};
    use imaginarium_shared::layout::Relation;
    use imaginarium_shared::mesh::Mesh;

    const SIZE: u32 = 200;
    const OWN: u32 = 5;
    const WALL: u32 = 1;

    /// A camera 4 m in front of a 1 m cube standing at the origin, at the cube's mid-height,
    /// looking at it: the cube shows its front face, 3.5 m away.
    fn camera() -> CameraRecord {
        CameraRecord {
            intrinsics: Intrinsics::from_fov(SIZE, SIZE, 0.8),
            pose: CameraPose::look_at(Vec3::new(0.0, -4.0, 0.5), Vec3::new(0.0, 0.0, 0.5)),
        }
    }

    fn cube() -> SurfaceSamples {
        let mesh = Mesh::closed_box(
            Aabb {
                min: Vec3::new(-0.5, -0.5, 0.0),
                max: Vec3::new(0.5, 0.5, 1.0),
            },
            [1.0, 1.0, 1.0],
        );
        SurfaceSamples::from_mesh(&mesh, 20_000).unwrap()
    }

    fn placed(y: f32) -> PlacedObject {
        PlacedObject {
            id: "obj_005".into(),
            asset_id: "cube".into(),
            category: "box".into(),
            rotation: Quat::IDENTITY,
            translation: Vec3::new(0.0, y, 0.0),
            scale: Vec3::ONE,
            parent: None,
            relation: Relation::Floor,
            subspace: None,
        }
    }

    /// The cube's true mask and depth (a wall 8 m away behind it), by casting each pixel's ray
    /// onto the front face.
    fn guide() -> (Vec<u32>, Vec<f32>) {
        let cam = camera();
        let (mut ids, mut depth) = (vec![WALL; (SIZE * SIZE) as usize], vec![8.0; (SIZE * SIZE) as usize]);
        for v in 0..SIZE {
            for u in 0..SIZE {
                let ray = cam.intrinsics.back_project(u as f32 + 0.5, v as f32 + 0.5, 3.5);
                let p = cam.pose.camera_to_world(ray);
                if p.x.abs() <= 0.5 && (0.0..=1.0).contains(&p.z) {
                    let i = (v * SIZE + u) as usize;
                    ids[i] = OWN;
                    depth[i] = 3.5;
                }
            }
        }
        (ids, depth)
    }

    fn ratio(ids: &[u32], depth: &[f32], object: &PlacedObject) -> Option<f32> {
        let is_room = |id: u32| id == WALL;
        let view = MaskView::new(ids, depth, SIZE, SIZE, &is_room);
        log_mask_over_outline(object, &cube(), &camera(), &view, OWN)
    }

    #[test]
    fn an_asset_placed_too_far_shows_its_mask_larger_by_the_same_factor() {
        let (ids, depth) = guide();
        // At the true pose the outline is the mask (within a pixel of ~50).
        let exact = ratio(&ids, &depth, &placed(0.0)).expect("both extents show whole");
        assert!(exact.abs() < 0.02, "{exact}");
        // Placed at its own size 10 % too far (front face at 3.85 m): the mask is 10 % larger.
        let far = ratio(&ids, &depth, &placed(0.35)).unwrap();
        assert!((far - 1.1f32.ln()).abs() < 0.02, "{far} against {}", 1.1f32.ln());
        // Twice its size at twice the distance projects as the mask does.
        let mut twice = placed(3.5 + 0.5);
        twice.translation.z = 0.5 - 1.0;
        twice.scale = Vec3::splat(2.0);
        let same = ratio(&ids, &depth, &twice).unwrap();
        assert!(same.abs() < 0.02, "{same}");
    }

    #[test]
    fn sides_cut_by_a_nearer_object_are_not_measured() {
        let (ids, depth) = guide();
        let far = placed(0.35);
        // A nearer object against the mask's right side: the width may be cut short, the height
        // still counts alone.
        let (mut occluded, mut occluded_depth) = (ids.clone(), depth.clone());
        let right = (0..SIZE)
            .filter(|u| ids[(SIZE / 2 * SIZE + u) as usize] == OWN)
            .max()
            .unwrap();
        for v in 0..SIZE {
            for u in right + 1..(right + 6).min(SIZE) {
                let i = (v * SIZE + u) as usize;
                occluded[i] = 9;
                occluded_depth[i] = 2.0;
            }
        }
        let height_only = ratio(&occluded, &occluded_depth, &far).unwrap();
        assert!((height_only - 1.1f32.ln()).abs() < 0.02, "{height_only}");
        // The same pixels farther than the object (something behind it) hide nothing.
        occluded_depth.iter_mut().filter(|d| **d == 2.0).for_each(|d| *d = 6.0);
        assert!(ratio(&occluded, &occluded_depth, &far).is_some());
        // Cut by nearer objects on the right and at the top: neither extent shows whole.
        let top = (0..SIZE).find(|v| ids[(v * SIZE + SIZE / 2) as usize] == OWN).unwrap();
        occluded_depth.iter_mut().filter(|d| **d == 6.0).for_each(|d| *d = 2.0);
        for u in 0..SIZE {
            let i = ((top - 2) * SIZE + u) as usize;
            occluded[i] = 9;
            occluded_depth[i] = 2.0;
        }
        assert_eq!(ratio(&occluded, &occluded_depth, &far), None);
        // No mask at all: nothing to compare.
        assert_eq!(ratio(&vec![WALL; ids.len()], &depth, &far), None);
    }
}
