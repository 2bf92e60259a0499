//! Layouts: what one scene is (`layout.json`; these types define it).

use std::collections::BTreeMap;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::geometry::rotation::wxyz;
use crate::geometry::{CameraPose, Intrinsics, Obb, Plane};
use crate::timings::StageTimings;

pub const LAYOUT_VERSION: u32 = 1;

/// How an object is held up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Relation {
    Floor,
    On,
    Inside,
    Ceiling,
    Wall,
}

impl Relation {
    /// The name it has in `layout.json` (and in every table and file written from it).
    pub fn name(self) -> &'static str {
        match self {
            Relation::Floor => "floor",
            Relation::On => "on",
            Relation::Inside => "inside",
            Relation::Ceiling => "ceiling",
            Relation::Wall => "wall",
        }
    }
}

/// A wall: its plane (normal pointing into the room) and its extent along the floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Wall {
    pub plane: Plane,
    /// Wall segment end points on the floor.
    #[schemars(with = "[f32; 3]")]
    pub start: Vec3,
    #[schemars(with = "[f32; 3]")]
    pub end: Vec3,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Room {
    pub floor: Plane,
    pub walls: Vec<Wall>,
    pub ceiling_height: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CameraRecord {
    pub intrinsics: Intrinsics,
    pub pose: CameraPose,
}

/// One library asset placed in the scene. The object's world transform is
/// `translation · rotation · scale` applied to the asset's canonical frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PlacedObject {
    pub id: String,
    pub asset_id: String,
    pub category: String,
    /// Unit quaternion `[w, x, y, z]`.
    #[serde(with = "wxyz")]
    #[schemars(with = "[f32; 4]")]
    pub rotation: Quat,
    /// Metres, +Z up; the asset's bottom centre.
    #[schemars(with = "[f32; 3]")]
    pub translation: Vec3,
    #[schemars(with = "[f32; 3]")]
    pub scale: Vec3,
    pub parent: Option<String>,
    pub relation: Relation,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subspace: Option<String>,
}

impl PlacedObject {
    /// The box the placed asset fills, for an asset of canonical size `extent` (its origin is the
    /// bottom centre of that box).
    pub fn obb(&self, extent: Vec3) -> Obb {
        let size = extent * self.scale;
        Obb::new(
            self.translation + self.rotation * Vec3::new(0.0, 0.0, 0.5 * size.z),
            0.5 * size,
            self.rotation,
        )
    }
}

/// One edge of the scene graph: `child` is held by `parent` (`None` = floor, ceiling or a wall).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct GraphEdge {
    pub child: String,
    pub parent: Option<String>,
    pub relation: Relation,
    /// Index into `Room::walls` for `against_wall` and wall-hung objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall: Option<usize>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SceneGraph {
    pub edges: Vec<GraphEdge>,
    /// Objects standing against a wall (by wall index), whatever holds them up.
    #[serde(default)]
    pub against_wall: Vec<(String, usize)>,
    /// Repeated objects that share one asset and one scale (four chairs around a table).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<ObjectGroup>,
}

/// Objects of one kind decided together: one asset, one scale (the medoid of theirs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ObjectGroup {
    /// Object ids, sorted.
    pub members: Vec<String>,
    pub asset_id: String,
    pub scale: [f32; 3],
}

impl SceneGraph {
    /// The wall each object stands against or hangs on, by object id.
    pub fn wall_of(&self) -> BTreeMap<String, usize> {
        self.edges
            .iter()
            .filter_map(|e| e.wall.map(|w| (e.child.clone(), w)))
            .chain(self.against_wall.iter().cloned())
            .collect()
    }
}

/// Where a layout came from, so any result can be traced and replayed.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Provenance {
    pub job_id: String,
    pub seed: u64,
    pub guide_hash: String,
    /// Backend chosen per stage (`guide`, `features`, ...).
    pub backends: BTreeMap<String, String>,
    pub versions: BTreeMap<String, String>,
    /// Wall-clock milliseconds per stage; the whole is [`StageTimings::total_ms`].
    pub stage_timings_ms: StageTimings,
    /// Constraints a refinement could not satisfy and objects left out, in words.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub violations: Vec<String>,
    /// How the guide's depth was corrected before the layout was built, where it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_correction: Option<DepthCorrection>,
}

impl Provenance {
    /// The time of every stage together, each counted once.
    pub fn total_ms(&self) -> f64 {
        self.stage_timings_ms.total_ms()
    }
}

/// A correction of the guide's depth found from the scene itself: the true depth is
/// `(d / warp(u, v) − shift_m) / scale` for a guide depth `d` at pixel (u, v) (both in −1..1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DepthCorrection {
    /// From the real heights of the retrieved assets (1 where none was made).
    pub scale: f32,
    pub shift_m: f32,
    /// Objects whose heights agreed on the scale.
    pub objects: usize,
    /// The smooth warp the floor, walls and ceiling showed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warp: Option<WarpField>,
}

/// A smooth factor over the image, `1 + f(u, v)` with `f` a uniform bicubic B-spline on
/// `intervals × intervals` cells over u, v in −1..1: (intervals + 3)² control values, row by row
/// (v outer, u inner), control value `(j, i)` centred at `u = −1 + (i − 1)·2/intervals` (and
/// likewise v). B-splines, not a polynomial: a warp that turns within a part of the image stays
/// local, and nothing blows up at the image's corners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WarpField {
    pub intervals: usize,
    pub values: Vec<f32>,
}

impl WarpField {
    /// No warp: every factor 1.
    pub fn flat(intervals: usize) -> WarpField {
        let intervals = intervals.max(1);
        WarpField {
            intervals,
            values: vec![0.0; (intervals + 3) * (intervals + 3)],
        }
    }

    /// Control values per row (and rows).
    pub fn size(&self) -> usize {
        self.intervals + 3
    }

    /// The factor at image coordinates (u, v) in −1..1 (clamped there); 1 for a malformed field.
    pub fn factor(&self, u: f32, v: f32) -> f32 {
        let mut f = 0.0;
        self.for_each_weight(u, v, |g, b| f += b * self.values[g]);
        1.0 + f
    }

    /// Each control value's index and weight at (u, v): the 16 that are not zero there.
    pub fn for_each_weight(&self, u: f32, v: f32, mut visit: impl FnMut(usize, f32)) {
        let size = self.size();
        if self.intervals == 0 || self.values.len() != size * size {
            return;
        }
        let (iu, wu) = cubic_bspline(u, self.intervals);
        let (iv, wv) = cubic_bspline(v, self.intervals);
        for (b, wvb) in wv.iter().enumerate() {
            for (a, wua) in wu.iter().enumerate() {
                visit((iv + b) * size + iu + a, wvb * wua);
            }
        }
    }
}

/// The first of the four control values a uniform cubic B-spline on `intervals` cells over
/// −1..1 weighs at `x`, and their weights (summing to 1).
fn cubic_bspline(x: f32, intervals: usize) -> (usize, [f32; 4]) {
    let s = ((x.clamp(-1.0, 1.0) + 1.0) * 0.5 * intervals as f32).clamp(0.0, intervals as f32);
    let cell = (s.floor() as usize).min(intervals - 1);
    let t = s - cell as f32;
    let (t2, t3) = (t * t, t * t * t);
    (
        cell,
        [
            (1.0 - t).powi(3) / 6.0,
            (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
            (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
            t3 / 6.0,
        ],
    )
}

impl DepthCorrection {
    /// No correction at all: what a later step starts from.
    pub const IDENTITY: DepthCorrection = DepthCorrection {
        scale: 1.0,
        shift_m: 0.0,
        objects: 0,
        warp: None,
    };
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Layout {
    pub version: u32,
    pub room: Room,
    pub camera: CameraRecord,
    pub objects: Vec<PlacedObject>,
    pub scene_graph: SceneGraph,
    pub provenance: Provenance,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_json_round_trip_keeps_wxyz() {
        let obj = PlacedObject {
            id: "o1".into(),
            asset_id: "bed_01".into(),
            category: "bed".into(),
            rotation: Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
            translation: Vec3::new(1.0, 2.0, 0.0),
            scale: Vec3::ONE,
            parent: None,
            relation: Relation::Floor,
            subspace: None,
        };
        let json = serde_json::to_value(&obj).unwrap();
        let r = json["rotation"].as_array().unwrap();
        assert!((r[0].as_f64().unwrap() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        assert!((r[3].as_f64().unwrap() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        assert_eq!(json["relation"], "floor");
        for r in [
            Relation::Floor,
            Relation::On,
            Relation::Inside,
            Relation::Ceiling,
            Relation::Wall,
        ] {
            assert_eq!(serde_json::to_value(r).unwrap(), r.name());
        }
        let back: PlacedObject = serde_json::from_value(json).unwrap();
        assert!(back.rotation.abs_diff_eq(obj.rotation, 1e-6));
    }
}
