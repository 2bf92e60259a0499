//! The two camera sets: `dodeca20` (retrieval, the Light Field Descriptor's cameras) and `pose162`
//! (rotation templates, a level-2 icosphere as Blender builds it).

use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use super::rotation::look_rotation;
use crate::{Error, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ViewSet {
    Dodeca20,
    Pose162,
}

impl ViewSet {
    pub const ALL: [ViewSet; 2] = [ViewSet::Dodeca20, ViewSet::Pose162];

    pub fn name(self) -> &'static str {
        match self {
            ViewSet::Dodeca20 => "dodeca20",
            ViewSet::Pose162 => "pose162",
        }
    }

    /// Unit directions from the object centre to each camera.
    pub fn directions(self) -> Vec<Vec3> {
        match self {
            ViewSet::Dodeca20 => dodecahedron_vertices(),
            ViewSet::Pose162 => icosphere(2),
        }
    }

    /// World-from-camera rotation (OpenCV axes) of each view: the camera at `direction · distance`
    /// looks back at the centre.
    pub fn camera_rotations(self) -> Vec<Quat> {
        self.directions().into_iter().map(|d| look_rotation(-d)).collect()
    }

    pub fn len(self) -> usize {
        match self {
            ViewSet::Dodeca20 => 20,
            ViewSet::Pose162 => 162,
        }
    }

    pub fn is_empty(self) -> bool {
        false
    }
}

impl fmt::Display for ViewSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ViewSet {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        ViewSet::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| Error::invalid("view_set", format!("'{s}' is not dodeca20 or pose162")))
    }
}

/// The 20 vertices of a regular dodecahedron: (±1, ±1, ±1), (0, ±1/φ, ±φ), (±1/φ, ±φ, 0),
/// (±φ, 0, ±1/φ), normalised.
pub fn dodecahedron_vertices() -> Vec<Vec3> {
    let phi = (1.0 + 5f32.sqrt()) / 2.0;
    let inv = 1.0 / phi;
    let mut v = Vec::with_capacity(20);
    for x in [-1.0, 1.0] {
        for y in [-1.0, 1.0] {
            for z in [-1.0, 1.0] {
                v.push(Vec3::new(x, y, z));
            }
        }
    }
    for a in [-1.0, 1.0] {
        for b in [-1.0, 1.0] {
            v.push(Vec3::new(0.0, a * inv, b * phi));
            v.push(Vec3::new(a * inv, b * phi, 0.0));
            v.push(Vec3::new(a * phi, 0.0, b * inv));
        }
    }
    v.into_iter().map(Vec3::normalize).collect()
}

/// An icosahedron with poles on ±Z (Blender's orientation) subdivided `level` times; vertex count
/// 10·4^level + 2.
pub fn icosphere(level: u32) -> Vec<Vec3> {
    let z = 1.0 / 5f32.sqrt();
    let r = 2.0 / 5f32.sqrt();
    let mut verts = vec![Vec3::Z];
    for k in 0..5 {
        let a = k as f32 * std::f32::consts::TAU / 5.0;
        verts.push(Vec3::new(r * a.cos(), r * a.sin(), z));
    }
    for k in 0..5 {
        let a = (k as f32 + 0.5) * std::f32::consts::TAU / 5.0;
        verts.push(Vec3::new(r * a.cos(), r * a.sin(), -z));
    }
    verts.push(Vec3::NEG_Z);
    let mut faces: Vec<[usize; 3]> = Vec::new();
    for k in 0..5 {
        let (u0, u1) = (1 + k, 1 + (k + 1) % 5);
        let (l0, l1) = (6 + k, 6 + (k + 1) % 5);
        faces.push([0, u0, u1]);
        faces.push([u0, l0, u1]);
        faces.push([u1, l0, l1]);
        faces.push([l0, 11, l1]);
    }
    for _ in 0..level {
        let mut midpoint: HashMap<(usize, usize), usize> = HashMap::new();
        let mut next = Vec::with_capacity(faces.len() * 4);
        let mut mid = |a: usize, b: usize, verts: &mut Vec<Vec3>| -> usize {
            let key = (a.min(b), a.max(b));
            *midpoint.entry(key).or_insert_with(|| {
                verts.push(((verts[a] + verts[b]) * 0.5).normalize());
                verts.len() - 1
            })
        };
        for [a, b, c] in faces {
            let ab = mid(a, b, &mut verts);
            let bc = mid(b, c, &mut verts);
            let ca = mid(c, a, &mut verts);
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        faces = next;
    }
    verts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn min_pair_angle(v: &[Vec3]) -> (f32, f32) {
        // Smallest and largest nearest-neighbour angle: an even spread keeps them close.
        let nn: Vec<f32> = v
            .iter()
            .enumerate()
            .map(|(i, a)| {
                v.iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, b)| a.angle_between(*b))
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        (
            nn.iter().cloned().fold(f32::INFINITY, f32::min),
            nn.iter().cloned().fold(0.0, f32::max),
        )
    }

    #[test]
    fn counts_unit_length_and_spread() {
        for (set, n) in [(ViewSet::Dodeca20, 20), (ViewSet::Pose162, 162)] {
            let d = set.directions();
            assert_eq!(d.len(), n);
            assert_eq!(set.len(), n);
            assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-6));
            let centroid = d.iter().copied().sum::<Vec3>() / n as f32;
            assert!(centroid.length() < 1e-5, "{set}: views are lopsided");
            assert_eq!(set.camera_rotations().len(), n);
        }
        // Dodecahedron: every vertex has three neighbours at the same angle, arccos(√5/3).
        let (lo, hi) = min_pair_angle(&ViewSet::Dodeca20.directions());
        let edge = (5f32.sqrt() / 3.0).acos();
        assert!((lo - edge).abs() < 1e-4 && (hi - edge).abs() < 1e-4);
        // Level-2 icosphere: nearest neighbours between ~15.9° and ~18.7°.
        let (lo, hi) = min_pair_angle(&ViewSet::Pose162.directions());
        assert!(
            lo.to_degrees() > 15.0 && hi.to_degrees() < 19.0,
            "{} {}",
            lo.to_degrees(),
            hi.to_degrees()
        );
    }

    #[test]
    fn pose162_covers_both_poles_and_cameras_look_inward() {
        let d = ViewSet::Pose162.directions();
        assert!(d.contains(&Vec3::Z) && d.contains(&Vec3::NEG_Z));
        for (dir, rot) in d.iter().zip(ViewSet::Pose162.camera_rotations()) {
            assert!((rot * Vec3::Z + *dir).length() < 1e-5);
        }
    }
}
