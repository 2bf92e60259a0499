//! A user's guide: an image and, where they have them, a depth map, an instance mask and labels
//! with intrinsics, in the formats `imaginarium guide` and `generate` write:
//!
//! - image: PNG or JPEG, RGB or RGBA;
//! - depth: 16-bit grey PNG in millimetres (0 = unknown), same size as the image; or, with
//!   [`DepthKind::Relative`], a relative model's inverse depth as an 8- or 16-bit grey PNG in
//!   its own units (larger is nearer, 0 = unknown), such as `guide_inverse_depth.png`;
//! - instances: 8- or 16-bit grey PNG of instance ids (0 = no object), same size; the ids are the
//!   pixel values as stored (an 8-bit mask's 51 is id 51);
//! - labels: JSON `{"labels": {"1": "bed", ...}, "intrinsics": {"fx":…, "fy":…, "cx":…, "cy":…}}`;
//!   intrinsics may instead come from a vertical field of view.
//!
//! No depth-estimation or segmentation model ships with the project: without one configured
//! (`guide/models.rs`), a missing depth map, mask or labels file is an error that says what to add. Every file is read under limits: images
//! over [`ImageGuideFiles::max_pixels`] are refused from their header before they are decoded,
//! a labels file over [`MAX_LABELS_BYTES`] is refused unread.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use imaginarium_shared::geometry::Intrinsics;
pub use imaginarium_shared::job::DepthKind;
use serde::Deserialize;

use super::{Guide, GuideRequest, GuideSource, Observation, Perception};
use crate::{PipelineError, Result};

#[derive(Debug, Clone, Default)]
pub struct ImageGuideFiles {
    pub image: PathBuf,
    pub depth: Option<PathBuf>,
    pub instances: Option<PathBuf>,
    pub labels: Option<PathBuf>,
    /// What `depth` holds.
    pub depth_kind: DepthKind,
    /// The configured perception profile to see the picture through (`[perception.profiles.NAME]`);
    /// the default backends when `None`.
    pub profile: Option<String>,
    /// Vertical field of view in degrees, when the labels file has no intrinsics.
    pub fov_deg: Option<f32>,
    /// Largest image (width × height) read; 0 means [`DEFAULT_MAX_GUIDE_PIXELS`].
    pub max_pixels: u64,
}

/// Default pixel cap of a guide: 4096 × 4096.
pub const DEFAULT_MAX_GUIDE_PIXELS: u64 = 4096 * 4096;
/// Largest labels JSON read.
pub const MAX_LABELS_BYTES: u64 = 4 << 20;

#[derive(Deserialize)]
struct LabelsFile {
    labels: BTreeMap<String, String>,
    #[serde(default)]
    intrinsics: Option<K>,
}

#[derive(Deserialize)]
struct K {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

/// Decodes an image whose header says it has at most `max_pixels` pixels; a bigger one (a huge
/// guide, or a small file claiming a huge picture) is refused before its pixels are allocated.
fn open_image(path: &Path, what: &str, max_pixels: u64) -> Result<image::DynamicImage> {
    let bad = |e: String| PipelineError::Input(format!("{what} {}: {e}", path.display()));
    // An encoded image is never much bigger than its pixels.
    let max_bytes = max_pixels.saturating_mul(8).max(64 << 20);
    let size = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?.len();
    if size > max_bytes {
        return Err(bad(format!("{size} bytes is more than the limit of {max_bytes} bytes")));
    }
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    decode_image(&bytes, max_pixels).map_err(bad)
}

/// [`open_image`] on bytes already read. Public for the fuzz targets.
pub fn decode_image(bytes: &[u8], max_pixels: u64) -> std::result::Result<image::DynamicImage, String> {
    let open = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| e.to_string())
    };
    let (w, h) = open()?.into_dimensions().map_err(|e| e.to_string())?;
    if u64::from(w) * u64::from(h) > max_pixels {
        return Err(format!(
            "{w}×{h} is more than the limit of {max_pixels} pixels (downscale the guide, or raise the limit)"
        ));
    }
    let mut reader = open()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    limits.max_alloc = Some(max_pixels.saturating_mul(16));
    reader.limits(limits);
    reader.decode().map_err(|e| e.to_string())
}

/// What a labels file says: instance id → category, and the intrinsics `[fx, fy, cx, cy]` if given.
pub struct Labels {
    pub labels: BTreeMap<u32, String>,
    pub intrinsics: Option<[f32; 4]>,
}

/// Parses a labels file.
pub fn parse_labels(text: &str) -> std::result::Result<Labels, String> {
    let parsed: LabelsFile = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let mut labels = BTreeMap::new();
    for (id, category) in parsed.labels {
        let id: u32 = id.parse().map_err(|_| format!("'{id}' is not an instance id"))?;
        labels.insert(id, category);
    }
    Ok(Labels {
        labels,
        intrinsics: parsed.intrinsics.map(|k| [k.fx, k.fy, k.cx, k.cy]),
    })
}

impl ImageGuideFiles {
    /// The pixel cap these files are read under.
    pub fn pixel_limit(&self) -> u64 {
        if self.max_pixels == 0 {
            DEFAULT_MAX_GUIDE_PIXELS
        } else {
            self.max_pixels
        }
    }
}

/// The guide picture, as sRGB RGBA8.
pub fn read_picture(files: &ImageGuideFiles) -> Result<image::RgbaImage> {
    Ok(open_image(&files.image, "image", files.pixel_limit())?.to_rgba8())
}

/// Which grey PNGs a reader takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GreyBits {
    Sixteen,
    EightOrSixteen,
}

/// The stored values of a grey PNG the size of the `width`×`height` picture. `what` names the
/// file in errors, `must` says what it must be. Values are as stored: widening an 8-bit file to
/// 16 bits would multiply them by 257.
fn read_grey(
    path: &Path,
    what: &str,
    must: &str,
    bits: GreyBits,
    (width, height): (u32, u32),
    max_pixels: u64,
) -> Result<Vec<u16>> {
    let img = open_image(path, what, max_pixels)?;
    if img.width() != width || img.height() != height {
        return Err(PipelineError::Input(format!(
            "{what} {} is {}×{} but the image is {width}×{height}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    match (&img, bits) {
        (image::DynamicImage::ImageLuma16(d), _) => Ok(d.pixels().map(|p| p[0]).collect()),
        (image::DynamicImage::ImageLuma8(d), GreyBits::EightOrSixteen) => {
            Ok(d.pixels().map(|p| u16::from(p[0])).collect())
        }
        (other, _) => Err(PipelineError::Input(format!(
            "{what} {} is {:?}; it must be {must}",
            path.display(),
            other.color()
        ))),
    }
}

/// A metric depth map (16-bit grey PNG in millimetres) for a `width`×`height` picture, in metres.
pub fn read_depth(path: &Path, width: u32, height: u32, max_pixels: u64) -> Result<Vec<f32>> {
    let mm = read_grey(
        path,
        "depth map",
        "a 16-bit grey PNG in millimetres",
        GreyBits::Sixteen,
        (width, height),
        max_pixels,
    )?;
    Ok(mm.into_iter().map(|v| f32::from(v) / 1000.0).collect())
}

/// A relative model's inverse depth (8- or 16-bit grey PNG, larger is nearer, 0 = no answer) for
/// a `width`×`height` picture, in the file's own units.
pub fn read_relative_depth(path: &Path, width: u32, height: u32, max_pixels: u64) -> Result<Vec<f32>> {
    let inverse = read_grey(
        path,
        "relative depth map",
        "an 8- or 16-bit grey PNG of inverse depth",
        GreyBits::EightOrSixteen,
        (width, height),
        max_pixels,
    )?;
    if inverse.iter().all(|&v| v == 0) {
        return Err(PipelineError::Input(format!(
            "relative depth map {} holds no answer (every pixel is 0)",
            path.display()
        )));
    }
    Ok(inverse.into_iter().map(f32::from).collect())
}

/// An instance mask (8- or 16-bit grey PNG of ids) for a `width`×`height` picture; an 8-bit
/// mask's 51 is id 51.
pub fn read_instances(path: &Path, width: u32, height: u32, max_pixels: u64) -> Result<Vec<u32>> {
    let ids = read_grey(
        path,
        "instance mask",
        "an 8- or 16-bit grey PNG of ids",
        GreyBits::EightOrSixteen,
        (width, height),
        max_pixels,
    )?;
    if ids.iter().all(|&i| i == 0) {
        return Err(PipelineError::Input(format!(
            "instance mask {} holds no object (every pixel is 0)",
            path.display()
        )));
    }
    Ok(ids.into_iter().map(u32::from).collect())
}

/// A labels file, read under [`MAX_LABELS_BYTES`].
pub fn read_labels(path: &Path) -> Result<Labels> {
    let bad = |e: String| PipelineError::Input(format!("labels {}: {e}", path.display()));
    let text = crate::files::read_capped_text(path, MAX_LABELS_BYTES).map_err(bad)?;
    parse_labels(&text).map_err(bad)
}

/// The camera of a `width`×`height` guide: the labels file's intrinsics, else a vertical field of
/// view in degrees.
pub fn camera(intrinsics: Option<[f32; 4]>, fov_deg: Option<f32>, width: u32, height: u32) -> Option<Intrinsics> {
    match (intrinsics, fov_deg) {
        (Some([fx, fy, cx, cy]), _) => Some(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        }),
        (None, Some(fov)) => Some(Intrinsics::from_fov(width, height, fov.to_radians())),
        (None, None) => None,
    }
}

/// Reads a user's guide into an observation, checking sizes, ids and intrinsics: the `models`
/// perception with no model, so every stage must come from a file.
pub fn load_observation(files: &ImageGuideFiles) -> Result<Observation> {
    super::models::ModelPerception::files_only().perceive(files)
}

/// The `exact-files` perception: depth, masks, labels and intrinsics read from the files the user
/// supplied, exactly as given ([`load_observation`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct ExactFiles;

impl Perception for ExactFiles {
    fn name(&self) -> &'static str {
        "exact-files"
    }

    fn perceive(&self, files: &ImageGuideFiles) -> Result<Observation> {
        load_observation(files)
    }
}

/// The `image` guide source: a user's image, seen through a perception backend.
pub struct ImageGuide {
    pub perception: Box<dyn Perception>,
}

impl GuideSource for ImageGuide {
    fn name(&self) -> &'static str {
        "image"
    }

    fn guide(&self, request: &GuideRequest) -> Result<Guide> {
        let files = request
            .image
            .as_ref()
            .ok_or_else(|| PipelineError::Input("the image guide source needs a guide image".into()))?;
        Ok(Guide {
            observation: self.perception.perceive(files)?,
            truth: None,
        })
    }
}
