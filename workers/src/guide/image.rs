//! A user's guide: an image and, where they have them, a depth map, an instance mask and labels
//! with intrinsics, in the formats `imaginarium guide` and `generate` write:
//!
//! - image: PNG or JPEG, RGB or RGBA;
//! - depth: 16-bit grey PNG in millimetres (0 = unknown), same size as the image;
//! - instances: 8- or 16-bit grey PNG of instance ids (0 = no object), same size;
//! - labels: JSON `{"labels": {"1": "bed", ...}, "intrinsics": {"fx":…, "fy":…, "cx":…, "cy":…}}`;
//!   intrinsics may instead come from a vertical field of view.
//!
//! No depth-estimation or segmentation model ships with the project, so a missing depth map,
//! mask or labels file is an error that says what to add.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use imaginarium_shared::geometry::Intrinsics;
use serde::Deserialize;

use super::{Guide, GuideRequest, GuideSource, Observation};
use crate::{PipelineError, Result};

#[derive(Debug, Clone, Default)]
pub struct ImageGuideFiles {
    pub image: PathBuf,
    pub depth: Option<PathBuf>,
    pub instances: Option<PathBuf>,
    pub labels: Option<PathBuf>,
    /// Vertical field of view in degrees, when the labels file has no intrinsics.
    pub fov_deg: Option<f32>,
}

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

fn open_image(path: &Path, what: &str) -> Result<image::DynamicImage> {
    image::open(path).map_err(|e| PipelineError::Input(format!("{what} {}: {e}", path.display())))
}

fn need<'a>(p: &'a Option<PathBuf>, what: &str, flag: &str, format: &str) -> Result<&'a PathBuf> {
    p.as_ref().ok_or_else(|| {
        PipelineError::Input(format!(
            "the pipeline needs {what}, and no backend here can estimate it: add {flag} FILE ({format})"
        ))
    })
}

/// Reads a user's guide into an observation, checking sizes, ids and intrinsics.
pub fn load_observation(files: &ImageGuideFiles) -> Result<Observation> {
    let img = open_image(&files.image, "image")?.to_rgba8();
    let (width, height) = img.dimensions();
    let depth_path = need(&files.depth, "metric depth", "--depth", "16-bit PNG in millimetres")?;
    let depth_img = open_image(depth_path, "depth map")?;
    let depth: Vec<f32> = match &depth_img {
        image::DynamicImage::ImageLuma16(d) => d.pixels().map(|p| p[0] as f32 / 1000.0).collect(),
        other => {
            return Err(PipelineError::Input(format!(
                "depth map {} is {:?}; it must be a 16-bit grey PNG in millimetres",
                depth_path.display(),
                other.color()
            )));
        }
    };
    if depth_img.width() != width || depth_img.height() != height {
        return Err(PipelineError::Input(format!(
            "depth map {} is {}×{} but the image is {width}×{height}",
            depth_path.display(),
            depth_img.width(),
            depth_img.height()
        )));
    }
    let mask_path = need(
        &files.instances,
        "instance masks",
        "--instances",
        "8- or 16-bit grey PNG of instance ids",
    )?;
    let mask_img = open_image(mask_path, "instance mask")?;
    if mask_img.width() != width || mask_img.height() != height {
        return Err(PipelineError::Input(format!(
            "instance mask {} is {}×{} but the image is {width}×{height}",
            mask_path.display(),
            mask_img.width(),
            mask_img.height()
        )));
    }
    let instances: Vec<u32> = mask_img.to_luma16().pixels().map(|p| u32::from(p[0])).collect();
    let labels_path = need(
        &files.labels,
        "category labels",
        "--labels",
        "JSON {\"labels\": {\"1\": \"bed\"}}",
    )?;
    let text = std::fs::read_to_string(labels_path)
        .map_err(|e| PipelineError::Input(format!("labels {}: {e}", labels_path.display())))?;
    let parsed: LabelsFile = serde_json::from_str(&text)
        .map_err(|e| PipelineError::Input(format!("labels {}: {e}", labels_path.display())))?;
    let mut labels = BTreeMap::new();
    for (id, category) in parsed.labels {
        let id: u32 = id.parse().map_err(|_| {
            PipelineError::Input(format!(
                "labels {}: '{id}' is not an instance id",
                labels_path.display()
            ))
        })?;
        labels.insert(id, category);
    }
    let intrinsics = match (parsed.intrinsics, files.fov_deg) {
        (Some(k), _) => Intrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width,
            height,
        },
        (None, Some(fov)) => Intrinsics::from_fov(width, height, fov.to_radians()),
        (None, None) => {
            return Err(PipelineError::Input(format!(
                "no camera intrinsics: add \"intrinsics\": {{\"fx\", \"fy\", \"cx\", \"cy\"}} to {} or give --fov DEGREES",
                labels_path.display()
            )));
        }
    };
    let o = Observation {
        width,
        height,
        rgba: img.into_raw(),
        intrinsics,
        depth,
        instances,
        labels,
    };
    o.validate()?;
    Ok(o)
}

/// The `image` guide source: the user's files, the same for every request.
pub struct ImageGuide {
    pub files: ImageGuideFiles,
}

impl GuideSource for ImageGuide {
    fn name(&self) -> &'static str {
        "image"
    }

    fn guide(&mut self, _request: &GuideRequest) -> Result<Guide> {
        Ok(Guide {
            observation: load_observation(&self.files)?,
            truth: None,
        })
    }
}
