//! One ONNX model file run by ONNX Runtime (loaded at run time from the user's `libonnxruntime`,
//! the process's one environment, shared with the indexer's extractors): read and hashed once, its
//! tensor names checked when it is opened, run on one NCHW input. A model whose batch axis is
//! dynamic can gather the pictures of jobs running at once into one run ([`super::batching`]).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use ndarray::{Array2, Array4};
use serde::{Deserialize, Serialize};

use super::batching::{BatchCounts, Batcher, Batching};
use crate::{PipelineError, Result};

/// Largest model file read: a ViT-L depth model is ≈ 1.3 GB.
pub const MAX_MODEL_BYTES: u64 = 4 << 30;

/// Where ONNX Runtime runs a model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExecutionProvider {
    #[default]
    Cpu,
    /// NVIDIA GPUs (the runtime must be a CUDA build, e.g. the `onnxruntime-gpu` wheel's); a model
    /// that cannot be put there is refused rather than run on the CPU unnoticed.
    Cuda,
}

impl ExecutionProvider {
    fn name(self) -> &'static str {
        match self {
            ExecutionProvider::Cpu => "cpu",
            ExecutionProvider::Cuda => "cuda",
        }
    }
}

/// An output tensor: its shape and values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

pub struct OnnxModel {
    path: PathBuf,
    session: Arc<Mutex<ort::session::Session>>,
    /// The first 16 hex digits of the file's BLAKE3 hash.
    pub hash: String,
    provider: ExecutionProvider,
    /// Present when batching was asked for and the model's batch axis is dynamic.
    batcher: Option<Batcher>,
}

impl OnnxModel {
    /// Loads `path` onto `provider` and checks that it has the input and outputs named.
    pub fn open(
        path: &Path,
        runtime: Option<&Path>,
        provider: ExecutionProvider,
        input: &str,
        outputs: &[&str],
        batching: Batching,
    ) -> Result<OnnxModel> {
        let bad = |e: String| PipelineError::Backend(format!("{}: {e}", path.display()));
        let bytes = crate::files::read_capped(path, MAX_MODEL_BYTES)
            .map_err(|e| bad(format!("cannot read the ONNX model: {e}")))?;
        let env = imaginarium_indexer::features::onnx::environment(runtime).map_err(|e| bad(e.to_string()))?;
        let mut builder = ort::session::Session::builder(env).map_err(|e| bad(e.to_string()))?;
        if provider == ExecutionProvider::Cuda {
            builder = builder
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| bad(format!("the CUDA execution provider cannot be used: {e}")))?;
        }
        let session = builder
            .commit_from_memory(&bytes)
            .map_err(|e| bad(format!("not a model ONNX Runtime can load: {e}")))?;
        if !session.inputs().iter().any(|i| i.name() == input) {
            let names: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
            return Err(bad(format!("no input '{input}' (inputs: {names:?})")));
        }
        for output in outputs {
            if !session.outputs().iter().any(|o| o.name() == *output) {
                let names: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
                return Err(bad(format!("no output '{output}' (outputs: {names:?})")));
            }
        }
        let batch_axis = session
            .inputs()
            .iter()
            .find(|i| i.name() == input)
            .and_then(|i| i.dtype().tensor_shape().and_then(|s| s.first().copied()));
        let session = Arc::new(Mutex::new(session));
        let batcher = match (batching.max_batch, batch_axis) {
            (0 | 1, _) => None,
            // A dynamic first axis (-1) takes any batch; a fixed one (an export with `batch=1`)
            // only its own, and batching is off for it.
            (_, Some(-1)) => Some(Batcher::start(Arc::clone(&session), path, batching)?),
            (_, axis) => {
                tracing::warn!(
                    model = %path.display(),
                    "max_batch = {} asked, but input '{input}' has a fixed batch axis ({axis:?}); running one picture at a time",
                    batching.max_batch
                );
                None
            }
        };
        Ok(OnnxModel {
            path: path.to_path_buf(),
            session,
            hash: blake3::hash(&bytes).to_hex()[..16].to_string(),
            provider,
            batcher,
        })
    }

    /// Whether pictures of concurrent calls are run together.
    pub fn batches(&self) -> bool {
        self.batcher.is_some()
    }

    /// Runs so far and the pictures they held (their ratio is the mean batch).
    pub fn batch_counts(&self) -> BatchCounts {
        self.batcher.as_ref().map(Batcher::counts).unwrap_or_default()
    }

    /// The model file and its hash, as provenance records it.
    pub fn describe(&self, backend: &str) -> String {
        let file = self.path.file_name().map(|f| f.to_string_lossy()).unwrap_or_default();
        match self.provider {
            ExecutionProvider::Cpu => format!("{backend} {file} blake3:{}", self.hash),
            other => format!("{backend} {file} blake3:{} on {}", self.hash, other.name()),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A value of the model's custom metadata (Ultralytics stores class names under `names`).
    pub fn metadata(&self, key: &str) -> Option<String> {
        let session = self.session.lock().ok()?;
        session.metadata().ok()?.custom(key)
    }

    /// Whether the model has an input of this name (text encoders differ in `token_type_ids`).
    pub fn has_input(&self, name: &str) -> bool {
        self.session
            .lock()
            .is_ok_and(|s| s.inputs().iter().any(|i| i.name() == name))
    }

    /// Runs the model on named integer tensors (a tokenizer's ids and masks) and returns the named
    /// outputs, in order.
    pub fn run_i64(&self, inputs: Vec<(&str, Array2<i64>)>, outputs: &[&str]) -> Result<Vec<Tensor>> {
        let values = inputs
            .iter()
            .map(|(name, array)| {
                ort::value::TensorRef::from_array_view(array.view())
                    .map(|v| (*name, v.into()))
                    .map_err(|e| PipelineError::Backend(format!("{}: input '{name}': {e}", self.path.display())))
            })
            .collect::<Result<Vec<_>>>()?;
        run_values(&self.session, &self.path, values, outputs)
    }

    /// Runs the model on `tensor` as `input` and returns the named outputs, in order. With
    /// batching on, a one-picture `tensor` may run together with other callers' pictures; the
    /// answer is this picture's alone, with a batch axis of 1, as without batching.
    pub fn run(&self, input: &str, tensor: &Array4<f32>, outputs: &[&str]) -> Result<Vec<Tensor>> {
        match &self.batcher {
            Some(batcher) if tensor.shape()[0] == 1 => batcher.run(input, tensor, outputs),
            _ => run_session(&self.session, &self.path, input, tensor, outputs),
        }
    }
}

/// One run of the session on `tensor`.
pub(super) fn run_session(
    session: &Mutex<ort::session::Session>,
    path: &Path,
    input: &str,
    tensor: &Array4<f32>,
    outputs: &[&str],
) -> Result<Vec<Tensor>> {
    let value = ort::value::TensorRef::from_array_view(tensor.view())
        .map_err(|e| PipelineError::Backend(format!("{}: {e}", path.display())))?;
    run_values(session, path, vec![(input, value.into())], outputs)
}

/// One run of the session on named inputs, and its named f32 outputs.
fn run_values(
    session: &Mutex<ort::session::Session>,
    path: &Path,
    inputs: Vec<(&str, ort::session::SessionInputValue<'_>)>,
    outputs: &[&str],
) -> Result<Vec<Tensor>> {
    let bad = |e: String| PipelineError::Backend(format!("{}: {e}", path.display()));
    let mut session = session.lock().map_err(|_| bad("the ONNX session is poisoned".into()))?;
    let results = session.run(inputs).map_err(|e| bad(format!("inference failed: {e}")))?;
    outputs
        .iter()
        .map(|name| {
            let array = results[*name]
                .try_extract_array::<f32>()
                .map_err(|e| bad(format!("output '{name}': {e}")))?;
            Ok(Tensor {
                shape: array.shape().to_vec(),
                data: array.iter().copied().collect(),
            })
        })
        .collect()
}
