//! Rotations: the `[w, x, y, z]` wire format, geodesic distances (symmetry-aware) and camera
//! orientation helpers.

use glam::{Mat3, Quat, Vec3};

use crate::asset::Symmetry;

pub fn to_wxyz(q: Quat) -> [f32; 4] {
    [q.w, q.x, q.y, q.z]
}

pub fn from_wxyz(q: [f32; 4]) -> Quat {
    Quat::from_xyzw(q[1], q[2], q[3], q[0]).normalize()
}

/// Serde adapter storing a `Quat` as `[w, x, y, z]`: `#[serde(with = "rotation::wxyz")]`.
pub mod wxyz {
    use glam::Quat;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(q: &Quat, s: S) -> Result<S::Ok, S::Error> {
        super::to_wxyz(*q).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Quat, D::Error> {
        let q = <[f32; 4]>::deserialize(d)?;
        let norm = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        if !norm.is_finite() || norm < 1e-6 {
            return Err(serde::de::Error::custom(format!("quaternion {q:?} has no direction")));
        }
        Ok(super::from_wxyz(q))
    }
}

/// Geodesic angle between two rotations, in radians, in `[0, π]`.
pub fn geodesic_angle(a: Quat, b: Quat) -> f32 {
    let dot = a.normalize().dot(b.normalize()).abs().min(1.0);
    2.0 * dot.acos()
}

/// Geodesic angle modulo the object's symmetry about its own +Z axis.
///
/// For continuous symmetry the minimum over all yaws equals the angle between the two rotated up
/// axes, which is what is returned.
pub fn symmetric_geodesic_angle(estimate: Quat, truth: Quat, symmetry: Symmetry) -> f32 {
    match symmetry.period() {
        None => geodesic_angle(estimate, truth),
        Some(0.0) => (estimate * Vec3::Z).angle_between(truth * Vec3::Z),
        Some(p) => {
            let steps = (std::f32::consts::TAU / p).round() as usize;
            (0..steps)
                .map(|k| geodesic_angle(estimate, truth * Quat::from_rotation_z(k as f32 * p)))
                .fold(f32::INFINITY, f32::min)
        }
    }
}

/// World-from-camera rotation of an OpenCV camera (x right, y down, z forward) looking along
/// `forward`, with image "down" as close to world −Z as possible.
///
/// Looking straight up or down, world −Y stands in for down so the rotation stays defined.
pub fn look_rotation(forward: Vec3) -> Quat {
    let f = forward.normalize();
    let reference = if f.z.abs() > 0.999 { Vec3::NEG_Y } else { Vec3::NEG_Z };
    let down = (reference - reference.dot(f) * f).normalize();
    let right = down.cross(f);
    Quat::from_mat3(&Mat3::from_cols(right, down, f)).normalize()
}

/// The yaw that turns an asset's front (−Y in its canonical frame) toward the horizontal `dir`.
pub fn yaw_facing(dir: glam::Vec2) -> f32 {
    dir.x.atan2(-dir.y)
}

/// The yaw (rotation about +Z) closest to `q`, used to make rotations upright.
pub fn yaw_of(q: Quat) -> f32 {
    let x = q * Vec3::X;
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::{FRAC_PI_2, PI};

    #[test]
    fn geodesic_angles_by_hand() {
        let a = Quat::IDENTITY;
        assert!((geodesic_angle(a, Quat::from_rotation_z(0.5)) - 0.5).abs() < 1e-5);
        assert!((geodesic_angle(a, Quat::from_rotation_x(PI)) - PI).abs() < 1e-3);
        // q and −q are the same rotation.
        let q = Quat::from_rotation_y(0.3);
        assert!(geodesic_angle(q, -q) < 1e-3);
    }

    #[test]
    fn symmetry_folds_yaw_errors() {
        let truth = Quat::from_rotation_z(0.2);
        let half = truth * Quat::from_rotation_z(PI + 0.1);
        assert!((symmetric_geodesic_angle(half, truth, Symmetry::None) - (PI - 0.1)).abs() < 1e-3);
        assert!((symmetric_geodesic_angle(half, truth, Symmetry::Z2) - 0.1).abs() < 1e-3);
        let quarter = truth * Quat::from_rotation_z(FRAC_PI_2 - 0.05);
        assert!((symmetric_geodesic_angle(quarter, truth, Symmetry::Z4) - 0.05).abs() < 1e-3);
        let tilted = truth * Quat::from_rotation_z(2.0) * Quat::from_rotation_x(0.25);
        assert!((symmetric_geodesic_angle(tilted, truth, Symmetry::Zinf) - 0.25).abs() < 1e-4);
    }

    #[test]
    fn look_rotation_is_opencv() {
        // Camera on −Y looking along +Y: image x is world +X, image y (down) is world −Z.
        let r = look_rotation(Vec3::Y);
        assert!((r * Vec3::Z - Vec3::Y).length() < 1e-6);
        assert!((r * Vec3::Y - Vec3::NEG_Z).length() < 1e-6);
        assert!((r * Vec3::X - Vec3::X).length() < 1e-6);
        let top = look_rotation(Vec3::NEG_Z);
        assert!((top * Vec3::Z - Vec3::NEG_Z).length() < 1e-6);
        assert!(((top * Vec3::X).cross(top * Vec3::Y) - top * Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn yaw_round_trip() {
        assert!((yaw_of(Quat::from_rotation_z(1.2)) - 1.2).abs() < 1e-5);
    }
}
