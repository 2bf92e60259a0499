//! A DINOv2-style ViT run by ONNX Runtime (`ort`, loaded at run time from the user's
//! `libonnxruntime`): the object crop resized to the model's input with ImageNet normalisation,
//! the CLS token as the global vector and the patch tokens as the grid.
//!
//! No weights ship with the project and none can be downloaded: the model is a file the user
//! supplies (any export with input `[1, 3, S, S]` and output `[1, T, D]`). The tests run a small
//! ViT-shaped model that `tests/fixtures/onnx/make_tiny_vit.py` writes with the `onnx` package.

use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use ndarray::Array4;
use serde::{Deserialize, Serialize};

use super::crop::ObjectCrop;
use super::{FeatureError, FeatureExtractor, ViewFeatures, ViewInput};

const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Where the model is and how its tensors are named and shaped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OnnxConfig {
    pub model: PathBuf,
    #[serde(default = "default_input")]
    pub input: String,
    #[serde(default = "default_output")]
    pub output: String,
    /// Input side S in pixels (the model takes `[1, 3, S, S]`).
    #[serde(default = "default_size")]
    pub input_size: usize,
    /// Side of the patch grid (S / patch size: 16 for a ViT-*/14 at 224).
    #[serde(default = "default_grid")]
    pub grid: usize,
    /// Index of the first patch token (1 after CLS; 5 for DINOv2 with 4 registers).
    #[serde(default = "default_patch_start")]
    pub patch_start: usize,
    /// `libonnxruntime.so` to load; `ORT_DYLIB_PATH` when unset. The first extractor of a process
    /// decides which runtime the process uses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<PathBuf>,
}

fn default_input() -> String {
    "pixel_values".into()
}
fn default_output() -> String {
    "last_hidden_state".into()
}
fn default_size() -> usize {
    224
}
fn default_grid() -> usize {
    16
}
fn default_patch_start() -> usize {
    1
}

impl OnnxConfig {
    pub fn new(model: impl Into<PathBuf>) -> OnnxConfig {
        OnnxConfig {
            model: model.into(),
            input: default_input(),
            output: default_output(),
            input_size: default_size(),
            grid: default_grid(),
            patch_start: default_patch_start(),
            runtime: None,
        }
    }
}

/// The process's one ONNX Runtime environment, loaded from `runtime` or `ORT_DYLIB_PATH`; shared by
/// every model of the process (feature extractors, perception backends).
pub fn environment(runtime: Option<&std::path::Path>) -> Result<&'static ort::environment::Environment, FeatureError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = runtime.map(|p| p.as_os_str().to_owned()).or_else(|| std::env::var_os("ORT_DYLIB_PATH")).ok_or_else(|| {
            "ORT_DYLIB_PATH is not set: point it at libonnxruntime.so (pip install onnxruntime ships one in site-packages/onnxruntime/capi/)".to_string()
        })?;
        ort::init_from(&path)
            .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", PathBuf::from(&path).display()))?
            .with_name("imaginarium")
            .build()
            .map_err(|e| format!("ONNX Runtime environment: {e}"))
    })
    .as_ref()
    .map_err(|e| FeatureError::Model(e.clone()))
}

pub struct OnnxExtractor {
    config: OnnxConfig,
    session: Mutex<ort::session::Session>,
    dim: usize,
    model_hash: String,
}

impl OnnxExtractor {
    pub fn new(config: OnnxConfig) -> Result<OnnxExtractor, FeatureError> {
        let bytes = std::fs::read(&config.model)
            .map_err(|e| FeatureError::Model(format!("{}: cannot read ONNX model: {e}", config.model.display())))?;
        let env = environment(config.runtime.as_deref())?;
        let model_err = |e: ort::Error| FeatureError::Model(format!("{}: {e}", config.model.display()));
        let mut session = ort::session::Session::builder(env)
            .map_err(model_err)?
            .commit_from_memory(&bytes)
            .map_err(model_err)?;
        if !session.inputs().iter().any(|i| i.name() == config.input) {
            let names: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
            return Err(FeatureError::Model(format!(
                "{}: no input '{}' (inputs: {names:?})",
                config.model.display(),
                config.input
            )));
        }
        if !session.outputs().iter().any(|o| o.name() == config.output) {
            let names: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
            return Err(FeatureError::Model(format!(
                "{}: no output '{}' (outputs: {names:?})",
                config.model.display(),
                config.output
            )));
        }
        // One dry run finds the token dimension and checks the token count.
        let probe = Array4::<f32>::zeros((1, 3, config.input_size, config.input_size));
        let tokens = run(&mut session, &config, &probe)?;
        let dim = tokens.1;
        let model_hash = blake3::hash(&bytes).to_hex()[..16].to_string();
        Ok(OnnxExtractor {
            config,
            session: Mutex::new(session),
            dim,
            model_hash,
        })
    }

    /// Runs the model on a prepared `[1, 3, S, S]` tensor: (tokens row-major, dim).
    pub fn run_tensor(&self, input: &Array4<f32>) -> Result<(Vec<f32>, usize), FeatureError> {
        let mut session = self
            .session
            .lock()
            .map_err(|_| FeatureError::Model("ONNX session poisoned".into()))?;
        run(&mut session, &self.config, input)
    }

    /// The object crop as the model's input: RGB in [0, 1], black outside the object, ImageNet
    /// normalisation, NCHW.
    pub fn preprocess(&self, crop: &ObjectCrop) -> Array4<f32> {
        let s = crop.size;
        let mut t = Array4::<f32>::zeros((1, 3, s, s));
        for y in 0..s {
            for x in 0..s {
                let i = y * s + x;
                let m = crop.mask[i];
                for c in 0..3 {
                    t[[0, c, y, x]] = (crop.rgb[i][c] * m - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
                }
            }
        }
        t
    }
}

fn run(
    session: &mut ort::session::Session,
    config: &OnnxConfig,
    input: &Array4<f32>,
) -> Result<(Vec<f32>, usize), FeatureError> {
    let err = |e: ort::Error| FeatureError::Model(format!("{}: {e}", config.model.display()));
    let tensor = ort::value::TensorRef::from_array_view(input.view()).map_err(err)?;
    let outputs = session
        .run(ort::inputs![config.input.as_str() => tensor])
        .map_err(err)?;
    let out = outputs[config.output.as_str()]
        .try_extract_array::<f32>()
        .map_err(err)?;
    let shape = out.shape().to_vec();
    let want_tokens = config.patch_start + config.grid * config.grid;
    if shape.len() != 3 || shape[0] != 1 || shape[1] < want_tokens {
        return Err(FeatureError::Model(format!(
            "{}: output '{}' has shape {shape:?}; expected [1, ≥{want_tokens}, D] for a {0}×{0} patch grid starting at token {1}",
            config.model.display(),
            config.output,
        ).replace("{0}", &config.grid.to_string()).replace("{1}", &config.patch_start.to_string())));
    }
    Ok((out.iter().copied().collect(), shape[2]))
}

fn unit(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

impl FeatureExtractor for OnnxExtractor {
    fn name(&self) -> &'static str {
        "onnx"
    }

    fn signature(&self) -> String {
        let c = &self.config;
        format!(
            "onnx-v1 model={} in={}:{} out={} grid={} start={}",
            self.model_hash, c.input, c.input_size, c.output, c.grid, c.patch_start
        )
    }

    fn global_dim(&self) -> usize {
        self.dim
    }

    /// The model's input side: the crop is resampled to it, so a template that large loses
    /// nothing to the resampling.
    fn template_side(&self) -> u32 {
        self.config.input_size as u32
    }

    fn grid_shape(&self) -> [usize; 3] {
        [self.config.grid, self.config.grid, self.dim]
    }

    fn extract(&self, view: &ViewInput<'_>) -> Result<ViewFeatures, FeatureError> {
        let crop = ObjectCrop::new(view, self.config.input_size, 0.9)?;
        let (tokens, dim) = self.run_tensor(&self.preprocess(&crop))?;
        let mut global = tokens[..dim].to_vec();
        unit(&mut global);
        let g = self.config.grid;
        let cell = self.config.input_size / g;
        let mut grid = Vec::with_capacity(g * g * dim);
        for p in 0..g * g {
            let start = (self.config.patch_start + p) * dim;
            let mut token = tokens[start..start + dim].to_vec();
            unit(&mut token);
            // Weight each patch by how much of it is object, as the classical grid does.
            let (py, px) = (p / g, p % g);
            let mut occ = 0.0;
            for y in py * cell..(py + 1) * cell {
                for x in px * cell..(px + 1) * cell {
                    occ += crop.mask[y * crop.size + x];
                }
            }
            let occ = occ / (cell * cell).max(1) as f32;
            grid.extend(token.iter().map(|v| v * occ));
        }
        unit(&mut grid);
        Ok(ViewFeatures { global, grid })
    }
}
