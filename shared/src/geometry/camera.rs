//! Pinhole cameras in the OpenCV convention (x right, y down, z forward; pixels from the top left).

use glam::{Mat3, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::rotation::wxyz;
use crate::{Error, Result};

/// Intrinsics K in pixels, with the image size they belong to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, vertical field of view `fov_y` (radians).
    pub fn from_fov(width: u32, height: u32, fov_y: f32) -> Intrinsics {
        let f = 0.5 * height as f32 / (0.5 * fov_y).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: 0.5 * width as f32,
            cy: 0.5 * height as f32,
            width,
            height,
        }
    }

    /// Field of view of a full-frame (36 × 24 mm) camera's longer side with this focal length, as
    /// Blender uses it for a square image: a 50 mm lens gives about 39.6°.
    pub fn fov_from_lens_mm(focal_mm: f32) -> f32 {
        2.0 * (18.0 / focal_mm).atan()
    }

    pub fn fov_y(&self) -> f32 {
        2.0 * (0.5 * self.height as f32 / self.fy).atan()
    }

    pub fn matrix(&self) -> Mat3 {
        Mat3::from_cols(
            Vec3::new(self.fx, 0.0, 0.0),
            Vec3::new(0.0, self.fy, 0.0),
            Vec3::new(self.cx, self.cy, 1.0),
        )
    }

    /// Checks that K could belong to a real camera and image.
    pub fn validate(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0;
        if !ok {
            return Err(Error::invalid(
                "intrinsics",
                format!("{self:?} needs positive focal lengths and a non-empty image"),
            ));
        }
        // The principal point lies on the image, and the field of view is one a camera has
        // (between about 0.6° and 179° across the longer side).
        let (w, h) = (self.width as f32, self.height as f32);
        if !(0.0..=w).contains(&self.cx) || !(0.0..=h).contains(&self.cy) {
            return Err(Error::invalid(
                "intrinsics",
                format!(
                    "principal point ({}, {}) lies outside the {}×{} image",
                    self.cx, self.cy, self.width, self.height
                ),
            ));
        }
        let side = w.max(h);
        if self.fx.max(self.fy) > 100.0 * side || self.fx.min(self.fy) < side / 200.0 {
            return Err(Error::invalid(
                "intrinsics",
                format!(
                    "focal lengths fx {} / fy {} are implausible for a {}×{} image",
                    self.fx, self.fy, self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    /// Pixel of a camera-space point, `None` behind the camera.
    pub fn project(&self, p: Vec3) -> Option<Vec2> {
        (p.z > 1e-9).then(|| Vec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Camera-space point at pixel `(u, v)` (pixel centres at +0.5) with depth `z` along the axis.
    pub fn back_project(&self, u: f32, v: f32, z: f32) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// The same camera for an image scaled to `width × height`.
    pub fn scaled(&self, width: u32, height: u32) -> Intrinsics {
        let (sx, sy) = (width as f32 / self.width as f32, height as f32 / self.height as f32);
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            width,
            height,
        }
    }
}

/// Where a camera is: world-from-camera rotation (OpenCV axes) and position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CameraPose {
    /// Unit quaternion `[w, x, y, z]`.
    #[serde(with = "wxyz")]
    #[schemars(with = "[f32; 4]")]
    pub rotation: Quat,
    #[schemars(with = "[f32; 3]")]
    pub position: Vec3,
}

impl CameraPose {
    /// A camera at `eye` looking at `target`.
    pub fn look_at(eye: Vec3, target: Vec3) -> CameraPose {
        CameraPose {
            rotation: super::rotation::look_rotation(target - eye),
            position: eye,
        }
    }

    pub fn camera_to_world(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.position
    }

    pub fn world_to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation.inverse() * (p - self.position)
    }
}

/// Distance at which a camera with vertical field of view `fov` sees a box of the given size whole,
/// by the authors' rule `size / tan(fov/2) · margin`, where size is half the box diagonal.
pub fn framing_distance(box_size: Vec3, fov: f32, margin: f32) -> f32 {
    0.5 * box_size.length() / (0.5 * fov).tan() * margin
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_round_trip_by_hand() {
        let k = Intrinsics::from_fov(640, 480, std::f32::consts::FRAC_PI_2);
        // 90° vertical fov: f = 240 px.
        assert!((k.fy - 240.0).abs() < 1e-3);
        let p = Vec3::new(0.5, -0.25, 2.0);
        let px = k.project(p).unwrap();
        assert!((px - Vec2::new(320.0 + 60.0, 240.0 - 30.0)).length() < 1e-3);
        let back = k.back_project(px.x, px.y, 2.0);
        assert!((back - p).length() < 1e-5);
        assert!(k.project(Vec3::new(0.0, 0.0, -1.0)).is_none());
        assert!((Intrinsics::fov_from_lens_mm(50.0).to_degrees() - 39.6).abs() < 0.1);
    }

    #[test]
    fn pose_round_trip_and_looking() {
        let pose = CameraPose::look_at(Vec3::new(0.0, -3.0, 1.0), Vec3::new(0.0, 0.0, 1.0));
        let target_cam = pose.world_to_camera(Vec3::new(0.0, 0.0, 1.0));
        assert!((target_cam - Vec3::new(0.0, 0.0, 3.0)).length() < 1e-5);
        // A point above the target is "up" in the image: negative camera y.
        assert!(pose.world_to_camera(Vec3::new(0.0, 0.0, 2.0)).y < 0.0);
        let w = Vec3::new(0.3, 0.2, 0.1);
        assert!((pose.camera_to_world(pose.world_to_camera(w)) - w).length() < 1e-5);
    }
}
