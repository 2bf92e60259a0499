//! Feature extractors behind one trait: a global vector per view (retrieval) and a patch grid per
//! view (template matching).
//!
//! [`ExtractorSpec`] is the registry: one variant per extractor, carrying its settings, and
//! [`ExtractorSpec::build`] the one place a spec becomes an extractor. Adding an extractor is a
//! file implementing [`FeatureExtractor`] and a variant with its arm here. `classical` needs no
//! model weights and is the default; `onnx` runs a DINOv2-style ViT the user supplies as a file.

pub mod classical;
pub mod crop;
pub mod onnx;

use glam::Vec3;

pub use classical::Classical;
pub use crop::ObjectCrop;
pub use onnx::{OnnxConfig, OnnxExtractor};

#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    #[error("the view has no object pixels (empty mask)")]
    EmptyMask,
    #[error("view buffers disagree: {0}")]
    Shape(String),
    #[error("unknown feature extractor '{0}' (known: {known})", known = ExtractorSpec::NAMES.join(", "))]
    Unknown(String),
    #[error("{0}")]
    Model(String),
}

/// Which extractor, with its settings: what an index records (as `{"name": "onnx", "onnx": {…}}`)
/// so readers rebuild the same one.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum ExtractorSpec {
    /// Colour, shape and depth-relief features computed by hand; no weights.
    Classical,
    /// A ViT exported to ONNX.
    Onnx { onnx: OnnxConfig },
}

impl ExtractorSpec {
    /// Every extractor's name, for help texts and errors.
    pub const NAMES: [&'static str; 2] = ["classical", "onnx"];

    pub fn name(&self) -> &'static str {
        match self {
            ExtractorSpec::Classical => "classical",
            ExtractorSpec::Onnx { .. } => "onnx",
        }
    }

    /// The spec a user names, with the ONNX settings they gave (needed by `onnx`, ignored by the
    /// others).
    pub fn named(name: &str, onnx: Option<OnnxConfig>) -> Result<ExtractorSpec, FeatureError> {
        match (name, onnx) {
            ("classical", _) => Ok(ExtractorSpec::Classical),
            ("onnx", Some(onnx)) => Ok(ExtractorSpec::Onnx { onnx }),
            ("onnx", None) => Err(FeatureError::Model(
                "the onnx extractor needs a model file (--onnx-model PATH)".into(),
            )),
            (other, _) => Err(FeatureError::Unknown(other.to_owned())),
        }
    }

    /// The extractor this spec describes.
    pub fn build(&self) -> Result<Box<dyn FeatureExtractor>, FeatureError> {
        Ok(match self {
            ExtractorSpec::Classical => Box::new(Classical::default()),
            ExtractorSpec::Onnx { onnx } => Box::new(OnnxExtractor::new(onnx.clone())?),
        })
    }
}

/// What an extractor sees of one view of one object. All buffers are `width × height`, row-major.
pub struct ViewInput<'a> {
    pub width: u32,
    pub height: u32,
    /// sRGB RGBA8.
    pub rgba: &'a [u8],
    /// Metres along the optical axis, 0 where unknown.
    pub depth: &'a [f32],
    /// Camera-space unit normals (OpenCV axes); derive them from depth when a source has none.
    pub normals: &'a [Vec3],
    /// Which pixels belong to the object.
    pub mask: &'a [bool],
    /// Focal length in pixels (fx of K), to turn depth relief into object-relative units.
    pub focal_px: f32,
}

impl ViewInput<'_> {
    pub fn check(&self) -> Result<(), FeatureError> {
        let n = (self.width * self.height) as usize;
        if self.rgba.len() != 4 * n || self.depth.len() != n || self.normals.len() != n || self.mask.len() != n {
            return Err(FeatureError::Shape(format!(
                "{}×{} needs {n} pixels; got rgba {}, depth {}, normals {}, mask {}",
                self.width,
                self.height,
                self.rgba.len() / 4,
                self.depth.len(),
                self.normals.len(),
                self.mask.len()
            )));
        }
        Ok(())
    }
}

/// Features of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFeatures {
    /// Unit-length retrieval vector; similarity is the dot product.
    pub global: Vec<f32>,
    /// `rows × cols × channels` patch descriptors, each cell scaled by how much of it the object
    /// covers (zero when empty); the whole grid has unit length.
    pub grid: Vec<f32>,
}

/// A feature extractor. `signature()` goes into the index manifest: change it whenever the
/// features it computes change, so stale indexes are rebuilt.
pub trait FeatureExtractor: Send + Sync {
    fn name(&self) -> &'static str;
    fn signature(&self) -> String;
    fn global_dim(&self) -> usize;
    /// `[rows, cols, channels]` of the patch grid.
    fn grid_shape(&self) -> [usize; 3];
    /// Side in pixels of the rotation templates this extractor wants rendered: past it, it sees
    /// nothing more (its crop is smaller), and a template costs the renderer its pixels.
    fn template_side(&self) -> u32;
    fn extract(&self, view: &ViewInput<'_>) -> Result<ViewFeatures, FeatureError>;
}

/// Normals from a depth map by central differences of back-projected points (OpenCV camera with
/// focal lengths `fx, fy` and principal point `cx, cy`); zero where depth is missing.
pub fn normals_from_depth(depth: &[f32], width: u32, height: u32, k: [f32; 4]) -> Vec<Vec3> {
    let [fx, fy, cx, cy] = k;
    let (w, h) = (width as usize, height as usize);
    let point = |x: usize, y: usize| -> Option<Vec3> {
        let z = depth[y * w + x];
        (z > 0.0).then(|| Vec3::new((x as f32 + 0.5 - cx) / fx * z, (y as f32 + 0.5 - cy) / fy * z, z))
    };
    let mut out = vec![Vec3::ZERO; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            if let (Some(c), Some(l), Some(r), Some(u), Some(d)) = (
                point(x, y),
                point(x - 1, y),
                point(x + 1, y),
                point(x, y - 1),
                point(x, y + 1),
            ) {
                // Use the one-sided difference with the smaller depth jump, so edges stay sharp.
                let dx = if (r - c).z.abs() < (c - l).z.abs() {
                    r - c
                } else {
                    c - l
                };
                let dy = if (d - c).z.abs() < (c - u).z.abs() {
                    d - c
                } else {
                    c - u
                };
                let n = dx.cross(dy).normalize_or_zero();
                out[y * w + x] = if n.dot(c) > 0.0 { -n } else { n };
            }
        }
    }
    out
}
