//! A monocular metric depth model exported to ONNX, by default in the layout of a Hugging Face
//! Depth Anything V2 export: input `pixel_values` `[1, 3, h, w]` (RGB in [0, 1], ImageNet mean and
//! std), output `predicted_depth` `[1, h, w]` (or `[1, 1, h, w]`, or `[h, w]`) in metres. The
//! picture is resized to the model's input (stretched, or keeping its aspect at a multiple of the
//! patch size for models with dynamic input), and the answer bilinearly back to the picture.
//!
//! `output_kind = "relative"` reads a relative (affine-invariant) export — Depth Anything V2's
//! relative models, MiDaS — whose answer is inverse depth up to an unknown scale and shift: the
//! pipeline makes it metric from the room's angles and the objects' heights
//! (`crate::analysis::metric_from_relative`).

use std::path::{Path, PathBuf};

use image::imageops::FilterType;
use ndarray::Array4;
use serde::{Deserialize, Serialize};

use super::batching::Batching;
use super::onnx_model::{ExecutionProvider, OnnxModel, Tensor};
use super::{DepthEstimator, Picture};
use crate::guide::DepthSource;
use crate::{PipelineError, Result};

/// ImageNet normalisation, what DINOv2-based depth models were trained with.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// How the picture becomes the model's input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Resize {
    /// To exactly `input_size`, whatever the picture's aspect.
    #[default]
    Stretch,
    /// The shorter side to the smaller of `input_size`, the longer in proportion, both rounded to
    /// `multiple_of` (for exports with dynamic height and width).
    KeepAspect,
}

/// What the model's output means.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthOutput {
    /// Depth along the optical axis, `unit_m` metres per unit.
    #[default]
    Metric,
    /// Inverse depth up to an unknown scale and shift (larger is nearer); `unit_m` and
    /// `max_depth_m` do not apply.
    Relative,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxDepthConfig {
    pub model: PathBuf,
    #[serde(default = "default_input")]
    pub input: String,
    #[serde(default = "default_output")]
    pub output: String,
    /// Model input `[width, height]` in pixels.
    #[serde(default = "default_input_size")]
    pub input_size: [u32; 2],
    #[serde(default)]
    pub resize: Resize,
    /// The patch size input sides are rounded to under `keep-aspect`.
    #[serde(default = "default_multiple")]
    pub multiple_of: u32,
    #[serde(default = "default_mean")]
    pub mean: [f32; 3],
    #[serde(default = "default_std")]
    pub std: [f32; 3],
    #[serde(default)]
    pub output_kind: DepthOutput,
    /// Metres per output unit (0.001 for a model that answers millimetres).
    #[serde(default = "default_unit")]
    pub unit_m: f32,
    /// Depth beyond this is no room's and is dropped (0, unknown).
    #[serde(default = "default_max_depth")]
    pub max_depth_m: f32,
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
    /// `libonnxruntime.so` to load; `ORT_DYLIB_PATH` when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<PathBuf>,
}

fn default_max_batch() -> u32 {
    1
}
fn default_input() -> String {
    "pixel_values".into()
}
fn default_output() -> String {
    "predicted_depth".into()
}
fn default_input_size() -> [u32; 2] {
    [518, 518]
}
fn default_multiple() -> u32 {
    14
}
fn default_mean() -> [f32; 3] {
    IMAGENET_MEAN
}
fn default_std() -> [f32; 3] {
    IMAGENET_STD
}
fn default_unit() -> f32 {
    1.0
}
fn default_max_depth() -> f32 {
    20.0
}

impl OnnxDepthConfig {
    /// The defaults for a model file.
    pub fn new(model: impl Into<PathBuf>) -> OnnxDepthConfig {
        OnnxDepthConfig {
            model: model.into(),
            input: default_input(),
            output: default_output(),
            input_size: default_input_size(),
            resize: Resize::default(),
            multiple_of: default_multiple(),
            mean: default_mean(),
            std: default_std(),
            output_kind: DepthOutput::default(),
            unit_m: default_unit(),
            max_depth_m: default_max_depth(),
            execution_provider: ExecutionProvider::default(),
            max_batch: default_max_batch(),
            batch_wait_ms: 0,
            runtime: None,
        }
    }

    pub(crate) fn resolve(&mut self, base: &Path) {
        super::resolve_path(&mut self.model, base);
        if let Some(r) = &mut self.runtime {
            super::resolve_path(r, base);
        }
    }

    fn check(&self) -> std::result::Result<(), String> {
        let [w, h] = self.input_size;
        if !(1..=8192).contains(&w) || !(1..=8192).contains(&h) {
            return Err(format!("input_size {w}×{h} must be 1 … 8192 on each side"));
        }
        if self.multiple_of == 0 || self.multiple_of > 64 {
            return Err(format!("multiple_of {} must be 1 … 64", self.multiple_of));
        }
        if self.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) || self.mean.iter().any(|m| !m.is_finite()) {
            return Err("mean must be finite and std positive".into());
        }
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(self.unit_m) || !positive(self.max_depth_m) {
            return Err("unit_m and max_depth_m must be positive".into());
        }
        Ok(())
    }

    /// The model input `(width, height)` for a `width`×`height` picture.
    pub fn input_for(&self, width: u32, height: u32) -> (u32, u32) {
        let [iw, ih] = self.input_size;
        match self.resize {
            Resize::Stretch => (iw, ih),
            Resize::KeepAspect => {
                let m = self.multiple_of as f32;
                let short = iw.min(ih) as f32;
                let scale = short / width.min(height).max(1) as f32;
                let round = |side: u32| (((side as f32 * scale) / m).round().max(1.0) * m) as u32;
                (round(width), round(height))
            }
        }
    }
}

pub struct OnnxDepth {
    config: OnnxDepthConfig,
    model: OnnxModel,
}

impl OnnxDepth {
    pub fn open(config: OnnxDepthConfig) -> Result<OnnxDepth> {
        let bad = |e: String| PipelineError::Backend(format!("depth model {}: {e}", config.model.display()));
        config.check().map_err(bad)?;
        let batching = Batching::new(config.max_batch, config.batch_wait_ms).map_err(bad)?;
        let model = OnnxModel::open(
            &config.model,
            config.runtime.as_deref(),
            config.execution_provider,
            &config.input,
            &[&config.output],
            batching,
        )?;
        Ok(OnnxDepth { config, model })
    }

    /// Whether pictures sent at once run together (asked for, and the model's batch axis is
    /// dynamic).
    pub fn batches(&self) -> bool {
        self.model.batches()
    }

    /// What batching has gathered so far (all zero when it is off).
    pub fn batch_counts(&self) -> super::batching::BatchCounts {
        self.model.batch_counts()
    }

    /// The picture as the model's input: resized, normalised, NCHW.
    fn input(&self, picture: &Picture<'_>) -> Result<Array4<f32>> {
        let rgb = picture.rgb()?;
        let (w, h) = self.config.input_for(picture.width, picture.height);
        let resized = if (w, h) == (picture.width, picture.height) {
            rgb
        } else {
            image::imageops::resize(&rgb, w, h, FilterType::Triangle)
        };
        let (mean, std) = (self.config.mean, self.config.std);
        let mut t = Array4::<f32>::zeros((1, 3, h as usize, w as usize));
        for (x, y, p) in resized.enumerate_pixels() {
            for c in 0..3 {
                t[[0, c, y as usize, x as usize]] = (f32::from(p[c]) / 255.0 - mean[c]) / std[c];
            }
        }
        Ok(t)
    }

    /// The model's answer as a picture-sized metric map.
    fn to_picture(&self, out: Tensor, width: u32, height: u32) -> Result<Vec<f32>> {
        let (oh, ow) = match out.shape.as_slice() {
            [1, 1, h, w] | [1, h, w] | [h, w] => (*h, *w),
            other => {
                return Err(PipelineError::Backend(format!(
                    "{}: output '{}' has shape {other:?}; expected [1, H, W], [1, 1, H, W] or [H, W]",
                    self.model.path().display(),
                    self.config.output
                )));
            }
        };
        if oh == 0 || ow == 0 || oh > 16384 || ow > 16384 {
            return Err(PipelineError::Backend(format!(
                "{}: output '{}' is {ow}×{oh}",
                self.model.path().display(),
                self.config.output
            )));
        }
        if out.data.len() != ow * oh {
            return Err(PipelineError::Backend(
                "depth output size disagrees with its shape".into(),
            ));
        }
        let map = if (ow as u32, oh as u32) == (width, height) {
            out.data
        } else {
            resize_bilinear(&out.data, ow, oh, width as usize, height as usize)
        };
        let (unit, max) = match self.config.output_kind {
            DepthOutput::Metric => (self.config.unit_m, self.config.max_depth_m),
            DepthOutput::Relative => (1.0, f32::MAX),
        };
        Ok(map
            .into_iter()
            .map(|v| {
                let d = v * unit;
                if d.is_finite() && d > 0.0 && d <= max { d } else { 0.0 }
            })
            .collect())
    }
}

/// A `sw`×`sh` map resampled to `dw`×`dh` by bilinear interpolation between pixel centres (the
/// `image` crate's resize clamps float pixels to [0, 1], which metres are not).
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    let axis = |d: usize, s: usize, n: usize| -> (usize, usize, f32) {
        let c = ((d as f32 + 0.5) * s as f32 / n as f32 - 0.5).clamp(0.0, (s - 1) as f32);
        let i = c.floor() as usize;
        (i, (i + 1).min(s - 1), c - i as f32)
    };
    let columns: Vec<(usize, usize, f32)> = (0..dw).map(|x| axis(x, sw, dw)).collect();
    let mut out = Vec::with_capacity(dw * dh);
    for y in 0..dh {
        let (y0, y1, fy) = axis(y, sh, dh);
        let (r0, r1) = (&src[y0 * sw..(y0 + 1) * sw], &src[y1 * sw..(y1 + 1) * sw]);
        for &(x0, x1, fx) in &columns {
            let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
            let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
            out.push(top + (bottom - top) * fy);
        }
    }
    out
}

impl DepthEstimator for OnnxDepth {
    fn describe(&self) -> String {
        self.model.describe("onnx")
    }

    fn estimate(&self, picture: &Picture<'_>) -> Result<Vec<f32>> {
        let input = self.input(picture)?;
        let mut outputs = self.model.run(&self.config.input, &input, &[&self.config.output])?;
        let out = outputs
            .pop()
            .ok_or_else(|| PipelineError::Backend("the model gave no output".into()))?;
        let depth = self.to_picture(out, picture.width, picture.height)?;
        if depth.iter().all(|&d| d == 0.0) {
            return Err(PipelineError::Backend(format!(
                "{}: no pixel got a depth in (0, {} m]; is output_kind/unit_m right for this model?",
                self.model.path().display(),
                self.config.max_depth_m
            )));
        }
        Ok(depth)
    }

    fn answers(&self) -> DepthSource {
        match self.config.output_kind {
            DepthOutput::Metric => DepthSource::Estimated,
            DepthOutput::Relative => DepthSource::Relative,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_aspect_rounds_both_sides_to_the_patch_size() {
        let c = OnnxDepthConfig {
            resize: Resize::KeepAspect,
            ..OnnxDepthConfig::new("m.onnx")
        };
        // 640×480: the short side to 518 (a multiple of 14 already), the long to 690.7 → 686.
        assert_eq!(c.input_for(640, 480), (686, 518));
        assert_eq!(c.input_for(512, 512), (518, 518));
        let stretch = OnnxDepthConfig::new("m.onnx");
        assert_eq!(stretch.input_for(640, 480), (518, 518));
    }

    #[test]
    fn bilinear_resampling_keeps_metres_and_interpolates_between_centres() {
        // 2×1 → 4×1: centres of the output at 0.5, 1.5, 2.5, 3.5 sample the input at −0.25
        // (clamped to 0), 0.25, 0.75, 1.25 (clamped to 1).
        assert_eq!(resize_bilinear(&[2.0, 6.0], 2, 1, 4, 1), vec![2.0, 3.0, 5.0, 6.0]);
        // A constant far beyond 1 stays itself, whatever the sizes.
        let big = resize_bilinear(&[7.5; 12], 4, 3, 9, 5);
        assert!(big.iter().all(|&v| v == 7.5) && big.len() == 45);
        assert_eq!(resize_bilinear(&[1.0, 3.0, 5.0, 7.0], 4, 1, 2, 1), vec![2.0, 6.0]);
    }

    #[test]
    fn settings_are_checked_and_unknown_keys_refused() {
        let mut c = OnnxDepthConfig::new("m.onnx");
        assert!(c.check().is_ok());
        c.std = [0.2, 0.0, 0.2];
        assert!(c.check().is_err());
        let e = toml::from_str::<OnnxDepthConfig>("model = 'm.onnx'\nouput = 'x'").unwrap_err();
        assert!(e.to_string().contains("ouput"), "{e}");
        let relative = toml::from_str::<OnnxDepthConfig>("model = 'm.onnx'\noutput_kind = 'relative'").unwrap();
        assert_eq!(relative.output_kind, DepthOutput::Relative);
        let e = toml::from_str::<OnnxDepthConfig>("model = 'm.onnx'\noutput_kind = 'disparity'").unwrap_err();
        assert!(e.to_string().contains("metric"), "{e}");
    }
}
