//! Perception models, one stage at a time: a [`DepthEstimator`] turns the guide picture into metric
//! depth, a [`Segmenter`] into instance masks with class names. Each backend is configured by a
//! section of `imaginarium.toml` ([`DepthBackendConfig`], [`SegmentationBackendConfig`]) and
//! opened once per process; adding one is a file implementing the trait and a variant with its arm
//! in `open`. The `models` perception (`guide/models.rs`) puts the stages together.
//!
//! No model weights ship with the project. The tests run small models in the real export layouts
//! that `tests/fixtures/onnx/make_perception_models.py` writes.

pub mod batching;
pub mod http;
pub mod http_vlm;
pub mod onnx_depth;
pub mod onnx_model;
pub mod onnx_segmenter;
pub mod onnx_text;
pub mod yolo_seg;

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::Result;
use crate::guide::DepthSource;

/// The guide picture a backend sees: sRGB, row-major from the top.
pub struct Picture<'a> {
    pub width: u32,
    pub height: u32,
    /// RGBA8, `4 · width · height` bytes.
    pub rgba: &'a [u8],
}

impl Picture<'_> {
    /// The picture's RGB, checked against its size.
    pub fn rgb(&self) -> Result<image::RgbImage> {
        let n = self.width as usize * self.height as usize;
        if self.rgba.len() != 4 * n || n == 0 {
            return Err(crate::PipelineError::Input(format!(
                "the picture has {} bytes; a {}×{} RGBA picture has {}",
                self.rgba.len(),
                self.width,
                self.height,
                4 * n
            )));
        }
        let rgb: Vec<u8> = self.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        image::RgbImage::from_raw(self.width, self.height, rgb)
            .ok_or_else(|| crate::PipelineError::Input("the picture's size disagrees with its pixels".into()))
    }
}

/// Metric depth from a picture.
pub trait DepthEstimator: Send + Sync {
    /// What `provenance.backends.depth` records: the backend, the model file and its hash.
    fn describe(&self) -> String;
    /// Per pixel of the picture, what [`DepthEstimator::answers`] says; 0 where the model gave
    /// nothing usable.
    fn estimate(&self, picture: &Picture<'_>) -> Result<Vec<f32>>;
    /// What the answer is: metres along the optical axis ([`DepthSource::Estimated`]) or a
    /// relative model's inverse depth up to scale and shift ([`DepthSource::Relative`]).
    fn answers(&self) -> DepthSource {
        DepthSource::Estimated
    }
}

/// One object a segmenter found.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The model's class name.
    pub class: String,
    pub score: f32,
    /// Box in picture pixels, `[x0, y0, x1, y1]`.
    pub bounds: [f32; 4],
    /// The mask inside `window` (`[x0, y0, width, height]` in picture pixels), row-major.
    pub window: [u32; 4],
    pub mask: Vec<bool>,
}

impl Detection {
    /// Whether picture pixel (x, y) is in the mask.
    pub fn covers(&self, x: u32, y: u32) -> bool {
        let [x0, y0, w, h] = self.window;
        x >= x0 && y >= y0 && x < x0 + w && y < y0 + h && self.mask[((y - y0) * w + (x - x0)) as usize]
    }
}

/// Instance masks and class names from a picture.
pub trait Segmenter: Send + Sync {
    /// What `provenance.backends.segmentation` records.
    fn describe(&self) -> String;
    /// The detections, best score first.
    fn segment(&self, picture: &Picture<'_>) -> Result<Vec<Detection>>;
}

/// A depth backend and its settings, by `backend = "…"` in `[perception.depth]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum DepthBackendConfig {
    /// A monocular depth model exported to ONNX (the layout of a Depth Anything V2 export).
    Onnx(onnx_depth::OnnxDepthConfig),
}

impl DepthBackendConfig {
    pub fn open(&self) -> Result<Box<dyn DepthEstimator>> {
        Ok(match self {
            DepthBackendConfig::Onnx(c) => Box::new(onnx_depth::OnnxDepth::open(c.clone())?),
        })
    }

    /// The same settings with relative paths taken from `base` (the config file's folder).
    pub fn resolved(mut self, base: &Path) -> Self {
        match &mut self {
            DepthBackendConfig::Onnx(c) => c.resolve(base),
        }
        self
    }

    /// The model file, for an override of just the path (`--depth-model`).
    pub fn with_model(self, model: &Path) -> Self {
        match self {
            DepthBackendConfig::Onnx(c) => DepthBackendConfig::Onnx(onnx_depth::OnnxDepthConfig {
                model: model.to_path_buf(),
                ..c
            }),
        }
    }
}

/// A segmentation backend and its settings, by `backend = "…"` in `[perception.segmentation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum SegmentationBackendConfig {
    /// An instance-segmentation model exported to ONNX, its outputs read by a decoder
    /// (`format`, the YOLO-seg layout by default).
    Onnx(onnx_segmenter::OnnxSegmenterConfig),
}

impl SegmentationBackendConfig {
    pub fn open(&self) -> Result<Box<dyn Segmenter>> {
        Ok(match self {
            SegmentationBackendConfig::Onnx(c) => Box::new(onnx_segmenter::OnnxSegmenter::open(c.clone())?),
        })
    }

    pub fn resolved(mut self, base: &Path) -> Self {
        match &mut self {
            SegmentationBackendConfig::Onnx(c) => c.resolve(base),
        }
        self
    }

    pub fn with_model(self, model: &Path) -> Self {
        match self {
            SegmentationBackendConfig::Onnx(c) => {
                SegmentationBackendConfig::Onnx(onnx_segmenter::OnnxSegmenterConfig {
                    model: model.to_path_buf(),
                    ..c
                })
            }
        }
    }
}

/// A text encoder, by `backend = "…"` in `[perception.text_encoder]`: it reads the class names no
/// catalog word does as the nearest catalog category.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum TextEncoderBackendConfig {
    /// A sentence encoder exported to ONNX, with its Hugging Face `tokenizer.json`.
    Onnx(onnx_text::OnnxTextConfig),
}

impl TextEncoderBackendConfig {
    pub fn open(&self) -> Result<onnx_text::TextEncoder> {
        match self {
            TextEncoderBackendConfig::Onnx(c) => onnx_text::TextEncoder::open(c.clone()),
        }
    }

    pub fn resolved(self, base: &Path) -> Self {
        match self {
            TextEncoderBackendConfig::Onnx(c) => TextEncoderBackendConfig::Onnx(c.resolved(base)),
        }
    }
}

/// A labelling backend, by `backend = "…"` in `[perception.labels]`: it names the masks whose
/// segmenter class is no word of the catalog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum LabelsBackendConfig {
    /// A vision-language model over an OpenAI-compatible `/chat/completions` endpoint.
    HttpVlm(http_vlm::HttpVlmConfig),
}

impl LabelsBackendConfig {
    pub fn open(&self) -> Result<http_vlm::HttpVlm> {
        match self {
            LabelsBackendConfig::HttpVlm(c) => http_vlm::HttpVlm::open(c),
        }
    }

    /// The same settings with relative paths taken from `base` (the config file's folder).
    pub fn resolved(self, base: &Path) -> Self {
        match self {
            LabelsBackendConfig::HttpVlm(mut c) => {
                c.endpoint = c.endpoint.resolved(base);
                LabelsBackendConfig::HttpVlm(c)
            }
        }
    }
}

/// `path` taken from `base` when it is relative.
pub(crate) fn resolve_path(path: &mut std::path::PathBuf, base: &Path) {
    if path.is_relative() {
        *path = base.join(&*path);
    }
}

/// Parses a class-name list: a JSON array of names, a JSON object of index → name, the Python
/// dict literal Ultralytics stores in a model's `names` metadata (`{0: 'person', 1: 'bicycle'}`),
/// or one name per line.
pub fn parse_class_names(text: &str) -> std::result::Result<Vec<String>, String> {
    let names = parse_names(text.trim())?;
    if names.is_empty() {
        return Err("no class names".into());
    }
    Ok(names)
}

fn parse_names(text: &str) -> std::result::Result<Vec<String>, String> {
    if let Ok(list) = serde_json::from_str::<Vec<String>>(text) {
        return Ok(list);
    }
    if let Ok(map) = serde_json::from_str::<BTreeMap<String, String>>(text) {
        return indexed_names(map.into_iter());
    }
    if text.starts_with('{') && text.ends_with('}') {
        let body = &text[1..text.len() - 1];
        let mut pairs = Vec::new();
        for entry in split_dict_entries(body) {
            let (index, name) = entry
                .split_once(':')
                .ok_or_else(|| format!("'{entry}' is no `index: 'name'` pair"))?;
            let name = name.trim();
            let unquoted = name
                .strip_prefix('\'')
                .and_then(|n| n.strip_suffix('\''))
                .or_else(|| name.strip_prefix('"').and_then(|n| n.strip_suffix('"')))
                .ok_or_else(|| format!("class name {name} is not quoted"))?;
            pairs.push((index.trim().to_owned(), unquoted.to_owned()));
        }
        return indexed_names(pairs.into_iter());
    }
    let lines: Vec<String> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect();
    if lines.is_empty() {
        return Err("no class names".into());
    }
    Ok(lines)
}

/// The entries of a dict body, split at commas outside quotes.
fn split_dict_entries(body: &str) -> Vec<&str> {
    let mut entries = Vec::new();
    let (mut start, mut quote) = (0, None);
    for (i, c) in body.char_indices() {
        match (quote, c) {
            (None, '\'' | '"') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, ',') => {
                entries.push(body[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    entries.push(body[start..].trim());
    entries.retain(|e| !e.is_empty());
    entries
}

/// Names given by index, checked to run 0, 1, … without gaps.
fn indexed_names(pairs: impl Iterator<Item = (String, String)>) -> std::result::Result<Vec<String>, String> {
    let mut by_index = BTreeMap::new();
    for (index, name) in pairs {
        let i: usize = index.parse().map_err(|_| format!("'{index}' is not a class index"))?;
        by_index.insert(i, name);
    }
    if by_index.keys().copied().ne(0..by_index.len()) {
        return Err(format!(
            "class indices {:?} do not run 0, 1, 2, …",
            by_index.keys().collect::<Vec<_>>()
        ));
    }
    Ok(by_index.into_values().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_names_read_from_every_layout_models_ship_them_in() {
        let want = vec![
            "person".to_owned(),
            "potted plant".to_owned(),
            "chair, folding".to_owned(),
        ];
        assert_eq!(
            parse_class_names(r#"["person", "potted plant", "chair, folding"]"#).unwrap(),
            want
        );
        assert_eq!(
            parse_class_names(r#"{"1": "potted plant", "0": "person", "2": "chair, folding"}"#).unwrap(),
            want
        );
        assert_eq!(
            parse_class_names("{0: 'person', 1: 'potted plant', 2: \"chair, folding\"}").unwrap(),
            want
        );
        assert_eq!(
            parse_class_names("person\npotted plant\n\nchair, folding\n").unwrap(),
            want
        );
        let e = parse_class_names("{0: 'person', 2: 'chair'}").unwrap_err();
        assert!(e.contains("do not run"), "{e}");
        assert!(parse_class_names("{0: person}").unwrap_err().contains("not quoted"));
        assert!(parse_class_names("  ").is_err());
        assert!(parse_class_names("[]").is_err() && parse_class_names("{}").is_err());
    }

    #[test]
    fn a_detection_covers_its_mask_inside_its_window_only() {
        let d = Detection {
            class: "chair".into(),
            score: 0.9,
            bounds: [2.0, 3.0, 4.0, 5.0],
            window: [2, 3, 2, 2],
            mask: vec![true, false, false, true],
        };
        assert!(d.covers(2, 3) && !d.covers(3, 3) && !d.covers(2, 4) && d.covers(3, 4));
        assert!(!d.covers(1, 3) && !d.covers(4, 4) && !d.covers(3, 5));
    }
}
