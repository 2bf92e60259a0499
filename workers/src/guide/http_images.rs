//! The paper's first stage over HTTP: a prompt becomes a guide picture drawn by an
//! OpenAI-compatible image generator (`POST {base_url}/images/generations` with
//! `response_format: "b64_json"`), and the picture becomes an observation through the `models`
//! perception (a depth model and a segmenter must be configured). No true layout comes along.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::backends::http::{HttpClient, HttpEndpoint};
use super::image::{DEFAULT_MAX_GUIDE_PIXELS, ImageGuideFiles, decode_image};
use super::models::ModelPerception;
use super::{Guide, GuideRequest, GuideSource};
use crate::{PipelineError, Result};

/// `[guide.http-images]`: the endpoint, and whether the job's seed is sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HttpImagesConfig {
    #[serde(flatten)]
    pub endpoint: HttpEndpoint,
    /// Send the job's seed as `seed` (servers that take one draw the same picture again; OpenAI's
    /// own API refuses the field).
    #[serde(default)]
    pub send_seed: bool,
    /// Sides the server can draw, as `size` is sent (`1024x1024`); the job's size must be one.
    #[serde(default = "default_sizes")]
    pub sizes: Vec<u32>,
}

fn default_sizes() -> Vec<u32> {
    vec![256, 512, 1024]
}

pub struct HttpImageGuide {
    client: HttpClient,
    config: HttpImagesConfig,
    perception: Arc<ModelPerception>,
}

impl HttpImageGuide {
    pub fn open(config: &HttpImagesConfig, perception: Arc<ModelPerception>) -> Result<HttpImageGuide> {
        Ok(HttpImageGuide {
            client: HttpClient::new(config.endpoint.clone())?,
            config: config.clone(),
            perception,
        })
    }

    /// The picture the server draws for `prompt` at `size`².
    pub fn picture(&self, prompt: &str, size: u32, seed: u64) -> Result<image::RgbaImage> {
        if !self.config.sizes.contains(&size) {
            return Err(PipelineError::Input(format!(
                "the image generator draws sides {:?}, not {size}",
                self.config.sizes
            )));
        }
        let mut body = serde_json::json!({
            "model": self.config.endpoint.model,
            "prompt": prompt,
            "n": 1,
            "size": format!("{size}x{size}"),
            "response_format": "b64_json",
        });
        if self.config.send_seed {
            body["seed"] = seed.into();
        }
        let answer = self.client.post_json("images/generations", &body)?;
        let bad = |e: &str| {
            PipelineError::Backend(format!(
                "{}/images/generations answered {e}",
                self.config.endpoint.base_url.trim_end_matches('/')
            ))
        };
        let encoded = answer
            .pointer("/data/0/b64_json")
            .and_then(|v| v.as_str())
            .ok_or_else(|| bad("no data[0].b64_json (is it an OpenAI-compatible image endpoint?)"))?;
        use base64::Engine as _;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(encoded.trim())
            .map_err(|e| bad(&format!("b64_json that is not base64: {e}")))?;
        let img = decode_image(&bytes, DEFAULT_MAX_GUIDE_PIXELS)
            .map_err(|e| bad(&format!("an image that does not decode: {e}")))?;
        if (img.width(), img.height()) != (size, size) {
            return Err(bad(&format!(
                "a {}×{} picture for a {size}×{size} request",
                img.width(),
                img.height()
            )));
        }
        Ok(img.to_rgba8())
    }
}

impl GuideSource for HttpImageGuide {
    fn name(&self) -> &'static str {
        "http-images"
    }

    fn guide(&self, request: &GuideRequest) -> Result<Guide> {
        if request.prompt.trim().is_empty() {
            return Err(PipelineError::Input(
                "the http-images guide source needs a prompt".into(),
            ));
        }
        let t = std::time::Instant::now();
        let picture = self.picture(&request.prompt, request.size, request.seed)?;
        let drawn_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut observation = self.perception.perceive_picture(
            picture,
            &ImageGuideFiles {
                profile: request.perception.clone(),
                ..Default::default()
            },
        )?;
        observation
            .provenance
            .timings
            .insert_ms(imaginarium_shared::timings::Stage::Guide, drawn_ms);
        let e = &self.config.endpoint;
        observation
            .provenance
            .backends
            .insert("guide".into(), format!("http-images {} at {}", e.model, e.base_url));
        Ok(Guide {
            observation,
            truth: None,
        })
    }
}
