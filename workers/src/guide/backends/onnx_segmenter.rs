//! An instance-segmentation model exported to ONNX: the picture letterboxed into the square input
//! (RGB in [0, 1], grey padding as Ultralytics pads), the model run, its outputs handed to the
//! decoder of its `format`. The class names come from a file beside the model (`classes`) or from
//! the model's own `names` metadata, as Ultralytics exports write it.

use std::path::{Path, PathBuf};

use image::imageops::FilterType;
use ndarray::Array4;
use serde::{Deserialize, Serialize};

use super::batching::Batching;
use super::onnx_model::{ExecutionProvider, OnnxModel};
use super::yolo_seg::{DecodeParams, Letterbox};
use super::{Detection, Picture, Segmenter, parse_class_names};
use crate::{PipelineError, Result};

/// Ultralytics' letterbox padding grey, 114 of 255.
const PAD_GREY: u8 = 114;

/// Largest class-name list read.
const MAX_CLASSES_BYTES: u64 = 1 << 20;

/// How a model's outputs are laid out; each has its decoder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentationFormat {
    /// Ultralytics YOLOv8 / YOLO11 `-seg` (`guide/backends/yolo_seg.rs`).
    #[default]
    YoloSeg,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxSegmenterConfig {
    pub model: PathBuf,
    #[serde(default)]
    pub format: SegmentationFormat,
    /// Class names (a JSON list, or one per line); the model's `names` metadata when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub classes: Option<PathBuf>,
    #[serde(default = "default_input")]
    pub input: String,
    #[serde(default = "default_detections")]
    pub detections: String,
    #[serde(default = "default_prototypes")]
    pub prototypes: String,
    /// The square input's side in pixels.
    #[serde(default = "default_size")]
    pub input_size: u32,
    #[serde(default = "default_confidence")]
    pub confidence: f32,
    #[serde(default = "default_iou")]
    pub iou: f32,
    #[serde(default = "default_mask_threshold")]
    pub mask_threshold: f32,
    #[serde(default = "default_max_detections")]
    pub max_detections: usize,
    #[serde(default)]
    pub class_agnostic_nms: bool,
    /// Where the model runs (`cpu`, `cuda`).
    #[serde(default)]
    pub execution_provider: ExecutionProvider,
    /// Pictures of jobs running at once run together, up to this many (1: each alone); only for
    /// models whose input has a dynamic batch axis.
    #[serde(default = "default_max_batch")]
    pub max_batch: u32,
    /// How long a first picture waits for others before running (0: it runs with whatever is
    /// already waiting).
    #[serde(default)]
    pub batch_wait_ms: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<PathBuf>,
}

fn default_max_batch() -> u32 {
    1
}
fn default_input() -> String {
    "images".into()
}
fn default_detections() -> String {
    "output0".into()
}
fn default_prototypes() -> String {
    "output1".into()
}
fn default_size() -> u32 {
    640
}
fn default_confidence() -> f32 {
    0.25
}
fn default_iou() -> f32 {
    0.7
}
fn default_mask_threshold() -> f32 {
    0.5
}
fn default_max_detections() -> usize {
    100
}

impl OnnxSegmenterConfig {
    pub fn new(model: impl Into<PathBuf>) -> OnnxSegmenterConfig {
        OnnxSegmenterConfig {
            model: model.into(),
            format: SegmentationFormat::default(),
            classes: None,
            input: default_input(),
            detections: default_detections(),
            prototypes: default_prototypes(),
            input_size: default_size(),
            confidence: default_confidence(),
            iou: default_iou(),
            mask_threshold: default_mask_threshold(),
            max_detections: default_max_detections(),
            class_agnostic_nms: false,
            execution_provider: ExecutionProvider::default(),
            max_batch: default_max_batch(),
            batch_wait_ms: 0,
            runtime: None,
        }
    }

    pub(crate) fn resolve(&mut self, base: &Path) {
        super::resolve_path(&mut self.model, base);
        for p in [&mut self.classes, &mut self.runtime].into_iter().flatten() {
            super::resolve_path(p, base);
        }
    }

    fn check(&self) -> std::result::Result<(), String> {
        let unit = |v: f32| v.is_finite() && v > 0.0 && v < 1.0;
        if !(32..=4096).contains(&self.input_size) {
            return Err(format!("input_size {} must be 32 … 4096", self.input_size));
        }
        if !unit(self.confidence) || !unit(self.iou) || !unit(self.mask_threshold) {
            return Err("confidence, iou and mask_threshold must lie strictly between 0 and 1".into());
        }
        if !(1..=1000).contains(&self.max_detections) {
            return Err(format!("max_detections {} must be 1 … 1000", self.max_detections));
        }
        Ok(())
    }
}

pub struct OnnxSegmenter {
    config: OnnxSegmenterConfig,
    model: OnnxModel,
    class_names: Vec<String>,
}

impl OnnxSegmenter {
    pub fn open(config: OnnxSegmenterConfig) -> Result<OnnxSegmenter> {
        let bad = |e: String| PipelineError::Backend(format!("segmentation model {}: {e}", config.model.display()));
        config.check().map_err(bad)?;
        let batching = Batching::new(config.max_batch, config.batch_wait_ms).map_err(bad)?;
        let model = OnnxModel::open(
            &config.model,
            config.runtime.as_deref(),
            config.execution_provider,
            &config.input,
            &[&config.detections, &config.prototypes],
            batching,
        )?;
        let class_names = match &config.classes {
            Some(path) => {
                let text = crate::files::read_capped_text(path, MAX_CLASSES_BYTES)
                    .map_err(|e| bad(format!("classes {}: {e}", path.display())))?;
                parse_class_names(&text).map_err(|e| bad(format!("classes {}: {e}", path.display())))?
            }
            None => {
                let names = model.metadata("names").ok_or_else(|| {
                    bad("the model has no `names` metadata; give the class names with `classes = \"FILE\"`".into())
                })?;
                parse_class_names(&names).map_err(|e| bad(format!("its `names` metadata: {e}")))?
            }
        };
        Ok(OnnxSegmenter {
            config,
            model,
            class_names,
        })
    }

    pub fn class_names(&self) -> &[String] {
        &self.class_names
    }

    /// The picture letterboxed into the input, as NCHW RGB in [0, 1].
    fn input(&self, picture: &Picture<'_>) -> Result<(Array4<f32>, Letterbox)> {
        let rgb = picture.rgb()?;
        let size = self.config.input_size;
        let lb = Letterbox::fit(picture.width, picture.height, size);
        let (w, h) = lb.inner();
        let resized = if (w, h) == (picture.width, picture.height) {
            rgb
        } else {
            image::imageops::resize(&rgb, w, h, FilterType::Triangle)
        };
        let s = size as usize;
        let mut t = Array4::<f32>::from_elem((1, 3, s, s), f32::from(PAD_GREY) / 255.0);
        let (px, py) = (lb.pad_x as usize, lb.pad_y as usize);
        for (x, y, p) in resized.enumerate_pixels() {
            let (ix, iy) = (x as usize + px, y as usize + py);
            if ix < s && iy < s {
                for c in 0..3 {
                    t[[0, c, iy, ix]] = f32::from(p[c]) / 255.0;
                }
            }
        }
        Ok((t, lb))
    }
}

/// A class-name file, read under a small cap.
impl Segmenter for OnnxSegmenter {
    fn describe(&self) -> String {
        let format = match self.config.format {
            SegmentationFormat::YoloSeg => "yolo-seg",
        };
        self.model.describe(&format!("onnx {format}"))
    }

    fn segment(&self, picture: &Picture<'_>) -> Result<Vec<Detection>> {
        let (input, letterbox) = self.input(picture)?;
        let c = &self.config;
        let outputs = self.model.run(&c.input, &input, &[&c.detections, &c.prototypes])?;
        let params = DecodeParams {
            confidence: c.confidence,
            iou: c.iou,
            mask_threshold: c.mask_threshold,
            max_detections: c.max_detections,
            class_agnostic: c.class_agnostic_nms,
        };
        match c.format {
            SegmentationFormat::YoloSeg => {
                super::yolo_seg::decode(&outputs[0], &outputs[1], &self.class_names, &letterbox, &params)
            }
        }
        .map_err(|e| PipelineError::Backend(format!("{}: {e}", self.model.path().display())))
    }
}
