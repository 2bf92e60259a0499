//! Cameras around one asset: the authors' framing rule applied to any direction.

use glam::Vec3;
use imaginarium_shared::geometry::camera::framing_distance;
use imaginarium_shared::geometry::{CameraPose, Intrinsics, ViewSet};

use super::ViewCamera;

/// Settings of asset-centred views.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Framing {
    /// Square image side in pixels (of every view, templates included, unless
    /// `template_size_px` says otherwise).
    pub size_px: u32,
    /// Side of the rotation templates (the `pose162` views) where it differs from `size_px`: an
    /// extractor that reads a small crop sees no more in a larger template, and 162 of an asset's
    /// 182 views are templates. `None` (every index before it existed): as large as `size_px`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub template_size_px: Option<u32>,
    /// Vertical field of view, radians (a 50 mm lens by default, as the authors used).
    pub fov: f32,
    /// Distance margin over the tight fit.
    pub margin: f32,
}

impl Default for Framing {
    fn default() -> Self {
        Framing {
            size_px: 224,
            template_size_px: None,
            fov: Intrinsics::fov_from_lens_mm(50.0),
            margin: 1.1,
        }
    }
}

impl Framing {
    /// A camera on `direction` from the centre of an asset of size `extent` (canonical frame:
    /// origin at the bottom centre), looking at that centre.
    pub fn camera(&self, extent: Vec3, direction: Vec3) -> ViewCamera {
        self.camera_of_size(self.size_px, extent, direction)
    }

    /// This framing with templates of `side` pixels, never larger than the retrieval views
    /// (where they would be equal, the field stays unset, as in indexes written before it).
    pub fn with_templates(self, side: u32) -> Framing {
        let side = side.clamp(1, self.size_px.max(1));
        Framing {
            template_size_px: (side != self.size_px).then_some(side),
            ..self
        }
    }

    /// The image side of `set`'s views.
    pub fn size_of(&self, set: ViewSet) -> u32 {
        match set {
            ViewSet::Dodeca20 => self.size_px,
            ViewSet::Pose162 => self.template_size_px.unwrap_or(self.size_px),
        }
    }

    /// The intrinsics of `set`'s views (one field of view, so only the pixel scale differs).
    pub fn intrinsics_of(&self, set: ViewSet) -> Intrinsics {
        let size = self.size_of(set);
        Intrinsics::from_fov(size, size, self.fov)
    }

    /// [`Framing::camera`] for a view of `set`.
    pub fn camera_in(&self, set: ViewSet, extent: Vec3, direction: Vec3) -> ViewCamera {
        self.camera_of_size(self.size_of(set), extent, direction)
    }

    fn camera_of_size(&self, size_px: u32, extent: Vec3, direction: Vec3) -> ViewCamera {
        let center = Vec3::new(0.0, 0.0, 0.5 * extent.z);
        let dist = framing_distance(extent.max(Vec3::splat(1e-3)), self.fov, self.margin);
        let eye = center + direction.normalize() * dist;
        let radius = 0.5 * extent.length();
        ViewCamera {
            intrinsics: Intrinsics::from_fov(size_px, size_px, self.fov),
            pose: CameraPose::look_at(eye, center),
            near: (dist - radius * 1.5).max(dist * 0.05),
            far: dist + radius * 1.5,
        }
    }
}
