//! Cameras around one asset: the authors' framing rule applied to any direction.

use glam::Vec3;
use imaginarium_shared::geometry::camera::framing_distance;
use imaginarium_shared::geometry::{CameraPose, Intrinsics};

use super::ViewCamera;

/// Settings of asset-centred views.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Framing {
    /// Square image side in pixels.
    pub size_px: u32,
    /// Vertical field of view, radians (a 50 mm lens by default, as the authors used).
    pub fov: f32,
    /// Distance margin over the tight fit.
    pub margin: f32,
}

impl Default for Framing {
    fn default() -> Self {
        Framing {
            size_px: 224,
            fov: Intrinsics::fov_from_lens_mm(50.0),
            margin: 1.1,
        }
    }
}

impl Framing {
    /// A camera on `direction` from the centre of an asset of size `extent` (canonical frame:
    /// origin at the bottom centre), looking at that centre.
    pub fn camera(&self, extent: Vec3, direction: Vec3) -> ViewCamera {
        let center = Vec3::new(0.0, 0.0, 0.5 * extent.z);
        let dist = framing_distance(extent.max(Vec3::splat(1e-3)), self.fov, self.margin);
        let eye = center + direction.normalize() * dist;
        let radius = 0.5 * extent.length();
        ViewCamera {
            intrinsics: Intrinsics::from_fov(self.size_px, self.size_px, self.fov),
            pose: CameraPose::look_at(eye, center),
            near: (dist - radius * 1.5).max(dist * 0.05),
            far: dist + radius * 1.5,
        }
    }
}
