//! A sentence encoder exported to ONNX with its Hugging Face `tokenizer.json` (e.g.
//! sentence-transformers' all-MiniLM-L6-v2 through `optimum-cli export onnx`): a class name that
//! no catalog word, alias or synonym reads ("loveseat", "bedside cabinet") is taken as the
//! category whose name or alias is nearest to it in the encoder's space, when near enough.
//!
//! Inputs `input_ids` and `attention_mask` (and `token_type_ids` where the model has it), `[n, L]`
//! int64; the output either token states `[n, L, d]`, pooled here (mean over the real tokens, or
//! the first token), or a pooled `[n, d]`. Embeddings are compared by cosine.

use std::path::{Path, PathBuf};

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use super::onnx_model::{ExecutionProvider, OnnxModel, Tensor};
use crate::guide::prompt::Vocabulary;
use crate::{PipelineError, Result};

/// Longest tokenizer file read.
const MAX_TOKENIZER_BYTES: u64 = 64 << 20;
/// Tokens kept of a name (class names are a few words).
const MAX_TOKENS: usize = 32;

/// How token states become one vector.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pooling {
    /// The mean over the real (unpadded) tokens: sentence-transformers' default.
    #[default]
    Mean,
    /// The first token's state (`[CLS]`).
    Cls,
}

/// `[perception.text_encoder]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnnxTextConfig {
    pub model: PathBuf,
    /// The model's Hugging Face `tokenizer.json`.
    pub tokenizer: PathBuf,
    #[serde(default = "default_output")]
    pub output: String,
    #[serde(default)]
    pub pooling: Pooling,
    /// Cosine below which a name is left unread (and skipped, or asked of the labeller).
    #[serde(default = "default_min_similarity")]
    pub min_similarity: f32,
    #[serde(default)]
    pub execution_provider: ExecutionProvider,
    /// `libonnxruntime.so` to load; `ORT_DYLIB_PATH` when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<PathBuf>,
}

fn default_output() -> String {
    "last_hidden_state".into()
}
fn default_min_similarity() -> f32 {
    0.5
}

impl OnnxTextConfig {
    pub fn new(model: impl Into<PathBuf>, tokenizer: impl Into<PathBuf>) -> OnnxTextConfig {
        OnnxTextConfig {
            model: model.into(),
            tokenizer: tokenizer.into(),
            output: default_output(),
            pooling: Pooling::default(),
            min_similarity: default_min_similarity(),
            execution_provider: ExecutionProvider::default(),
            runtime: None,
        }
    }

    /// The same settings with relative paths taken from `base` (the config file's folder).
    pub fn resolved(mut self, base: &Path) -> Self {
        super::resolve_path(&mut self.model, base);
        super::resolve_path(&mut self.tokenizer, base);
        if let Some(r) = &mut self.runtime {
            super::resolve_path(r, base);
        }
        self
    }
}

pub struct TextEncoder {
    config: OnnxTextConfig,
    model: OnnxModel,
    tokenizer: tokenizers::Tokenizer,
    type_ids: bool,
}

impl TextEncoder {
    pub fn open(config: OnnxTextConfig) -> Result<TextEncoder> {
        let bad = |e: String| PipelineError::Backend(format!("text encoder {}: {e}", config.tokenizer.display()));
        if !(config.min_similarity.is_finite() && (-1.0..=1.0).contains(&config.min_similarity)) {
            return Err(bad(format!(
                "min_similarity {} must be a cosine, -1 … 1",
                config.min_similarity
            )));
        }
        let text = crate::files::read_capped(&config.tokenizer, MAX_TOKENIZER_BYTES)
            .map_err(|e| bad(format!("cannot read the tokenizer: {e}")))?;
        let tokenizer = tokenizers::Tokenizer::from_bytes(&text)
            .map_err(|e| bad(format!("not a Hugging Face tokenizer.json: {e}")))?;
        let model = OnnxModel::open(
            &config.model,
            config.runtime.as_deref(),
            config.execution_provider,
            "input_ids",
            &[&config.output],
            Default::default(),
        )?;
        if !model.has_input("attention_mask") {
            return Err(PipelineError::Backend(format!(
                "{}: no input 'attention_mask' (a text encoder takes input_ids and attention_mask)",
                config.model.display()
            )));
        }
        let type_ids = model.has_input("token_type_ids");
        Ok(TextEncoder {
            config,
            model,
            tokenizer,
            type_ids,
        })
    }

    pub fn describe(&self) -> String {
        self.model.describe("onnx text encoder")
    }

    /// One unit vector per text, in one run.
    pub fn embed(&self, texts: &[String]) -> Result<Vec<Vec<f32>>> {
        let bad = |e: String| PipelineError::Backend(format!("{}: {e}", self.config.model.display()));
        if texts.is_empty() {
            return Ok(Vec::new());
        }
        let encodings = texts
            .iter()
            .map(|t| self.tokenizer.encode(t.as_str(), true))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| bad(format!("tokenizing: {e}")))?;
        let longest = encodings
            .iter()
            .map(|e| e.get_ids().len())
            .max()
            .unwrap_or(0)
            .clamp(1, MAX_TOKENS);
        let mut ids = Array2::<i64>::zeros((texts.len(), longest));
        let mut mask = Array2::<i64>::zeros((texts.len(), longest));
        let mut types = Array2::<i64>::zeros((texts.len(), longest));
        for (row, e) in encodings.iter().enumerate() {
            for (col, ((&id, &m), &t)) in e
                .get_ids()
                .iter()
                .zip(e.get_attention_mask())
                .zip(e.get_type_ids())
                .take(longest)
                .enumerate()
            {
                ids[[row, col]] = i64::from(id);
                mask[[row, col]] = i64::from(m);
                types[[row, col]] = i64::from(t);
            }
        }
        let masks = mask.clone();
        let mut inputs = vec![("input_ids", ids), ("attention_mask", mask)];
        if self.type_ids {
            inputs.push(("token_type_ids", types));
        }
        let out = self
            .model
            .run_i64(inputs, &[&self.config.output])?
            .pop()
            .ok_or_else(|| bad("the model gave no output".into()))?;
        pooled(&out, &masks, self.config.pooling).map_err(|e| bad(format!("output '{}': {e}", self.config.output)))
    }
}

/// Unit vectors from `[n, L, d]` token states (pooled under `mask`) or a pooled `[n, d]`.
fn pooled(out: &Tensor, mask: &Array2<i64>, pooling: Pooling) -> std::result::Result<Vec<Vec<f32>>, String> {
    let (n, length) = mask.dim();
    let vectors: Vec<Vec<f32>> = match out.shape.as_slice() {
        [rows, d] if *rows == n => out.data.chunks_exact((*d).max(1)).map(<[f32]>::to_vec).collect(),
        [rows, l, d] if *rows == n && *l == length => (0..n)
            .map(|row| {
                let state = |col: usize| &out.data[(row * l + col) * d..(row * l + col + 1) * d];
                match pooling {
                    Pooling::Cls => state(0).to_vec(),
                    Pooling::Mean => {
                        let mut sum = vec![0.0f32; *d];
                        let mut count = 0.0f32;
                        for col in (0..length).filter(|&c| mask[[row, c]] != 0) {
                            sum.iter_mut().zip(state(col)).for_each(|(s, v)| *s += v);
                            count += 1.0;
                        }
                        sum.iter().map(|s| s / count.max(1.0)).collect()
                    }
                }
            })
            .collect(),
        other => return Err(format!("shape {other:?}; expected [{n}, {length}, d] or [{n}, d]")),
    };
    Ok(vectors
        .into_iter()
        .map(|v| {
            let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            if norm > 0.0 && norm.is_finite() {
                v.iter().map(|x| x / norm).collect()
            } else {
                v
            }
        })
        .collect())
}

/// The catalog's phrases (category names and aliases), embedded once, and the nearest of them to
/// a name.
pub struct NearestCategory {
    encoder: TextEncoder,
    phrases: Vec<(String, String, Vec<f32>)>,
}

/// What the encoder made of a name.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    pub category: String,
    /// The catalog phrase it was nearest to.
    pub phrase: String,
    pub similarity: f32,
}

impl NearestCategory {
    pub fn new(encoder: TextEncoder, vocabulary: &Vocabulary) -> Result<NearestCategory> {
        let (texts, categories): (Vec<String>, Vec<String>) =
            vocabulary.phrases().map(|(p, c)| (p, c.to_owned())).unzip();
        let vectors = encoder.embed(&texts)?;
        Ok(NearestCategory {
            encoder,
            phrases: categories
                .into_iter()
                .zip(texts)
                .zip(vectors)
                .map(|((c, p), v)| (c, p, v))
                .collect(),
        })
    }

    pub fn describe(&self) -> String {
        self.encoder.describe()
    }

    /// For each name, the nearest catalog phrase's category if its cosine reaches
    /// `min_similarity` (the best reading either way, so a refusal can say how near it came).
    pub fn read(&self, names: &[String]) -> Result<Vec<(Option<Reading>, f32)>> {
        let vectors = self.encoder.embed(names)?;
        Ok(vectors
            .iter()
            .map(|v| {
                let best = self
                    .phrases
                    .iter()
                    .map(|(c, p, e)| (c, p, v.iter().zip(e).map(|(a, b)| a * b).sum::<f32>()))
                    .max_by(|a, b| a.2.total_cmp(&b.2));
                match best {
                    Some((c, p, s)) if s >= self.encoder.config.min_similarity => (
                        Some(Reading {
                            category: c.clone(),
                            phrase: p.clone(),
                            similarity: s,
                        }),
                        s,
                    ),
                    Some((_, _, s)) => (None, s),
                    None => (None, f32::NAN),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_states_are_mean_pooled_over_real_tokens_and_normalised() {
        // Two texts of up to 3 tokens, d = 2; the second's last token is padding.
        let out = Tensor {
            shape: vec![2, 3, 2],
            data: vec![1.0, 0.0, 3.0, 0.0, 2.0, 0.0, 0.0, 4.0, 0.0, 2.0, 9.0, 9.0],
        };
        let mask = Array2::from_shape_vec((2, 3), vec![1, 1, 1, 1, 1, 0]).unwrap();
        let v = pooled(&out, &mask, Pooling::Mean).unwrap();
        assert_eq!(v, vec![vec![1.0, 0.0], vec![0.0, 1.0]]);
        let v = pooled(&out, &mask, Pooling::Cls).unwrap();
        assert_eq!(v, vec![vec![1.0, 0.0], vec![0.0, 1.0]]);
        let pooled_already = Tensor {
            shape: vec![2, 2],
            data: vec![3.0, 4.0, 0.0, 2.0],
        };
        let v = pooled(&pooled_already, &mask, Pooling::Mean).unwrap();
        assert_eq!(v, vec![vec![0.6, 0.8], vec![0.0, 1.0]]);
        let wrong = Tensor {
            shape: vec![3, 2],
            data: vec![0.0; 6],
        };
        assert!(
            pooled(&wrong, &mask, Pooling::Mean)
                .unwrap_err()
                .contains("expected [2, 3, d]")
        );
    }
}
