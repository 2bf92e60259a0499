//! OpenAI-compatible HTTP endpoints, what local inference servers speak (vLLM, llama.cpp's
//! server, LocalAI, ComfyUI bridges): a JSON body posted with a bearer key taken from the
//! environment, the answer read under a size cap, retries with exponential back-off on 429 and
//! 5xx (honouring `Retry-After`), and errors that say which server answered what.
//!
//! `http://` for servers on the machine or its private network; `https://` through rustls, checked
//! against Mozilla's roots (webpki-roots) or, for a server with a private CA, only against the
//! certificates of `ca_file`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::{PipelineError, Result};

/// Longest wait between two tries, whatever `Retry-After` asks.
const MAX_BACKOFF: Duration = Duration::from_secs(60);

/// Where the server is and how to talk to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HttpEndpoint {
    /// The API root, e.g. `http://127.0.0.1:8000/v1`.
    pub base_url: String,
    pub model: String,
    /// The environment variable holding the API key (no key is sent when it is unset).
    #[serde(default = "default_key_env")]
    pub api_key_env: String,
    #[serde(default = "default_timeout")]
    pub timeout_s: f32,
    /// Tries after the first, on 429, 5xx and failed connections.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// The first back-off; each retry waits twice the one before.
    #[serde(default = "default_backoff")]
    pub backoff_s: f32,
    #[serde(default = "default_max_response")]
    pub max_response_bytes: u64,
    /// PEM certificates an `https://` server's chain must end in, instead of Mozilla's roots (a
    /// private inference server's own CA); relative to the config file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca_file: Option<PathBuf>,
}

/// Largest CA file read.
const MAX_CA_FILE_BYTES: u64 = 1 << 20;

fn default_key_env() -> String {
    "OPENAI_API_KEY".into()
}
fn default_timeout() -> f32 {
    120.0
}
fn default_retries() -> u32 {
    3
}
fn default_backoff() -> f32 {
    1.0
}
fn default_max_response() -> u64 {
    64 << 20
}

impl HttpEndpoint {
    pub fn new(base_url: impl Into<String>, model: impl Into<String>) -> HttpEndpoint {
        HttpEndpoint {
            base_url: base_url.into(),
            model: model.into(),
            api_key_env: default_key_env(),
            timeout_s: default_timeout(),
            retries: default_retries(),
            backoff_s: default_backoff(),
            max_response_bytes: default_max_response(),
            ca_file: None,
        }
    }

    /// The same endpoint with a relative `ca_file` taken from `base` (the config file's folder).
    pub fn resolved(mut self, base: &Path) -> Self {
        if let Some(path) = &mut self.ca_file {
            super::resolve_path(path, base);
        }
        self
    }

    fn check(&self) -> std::result::Result<(), String> {
        let https = self.base_url.starts_with("https://");
        if !https && !self.base_url.starts_with("http://") {
            return Err(format!(
                "base_url '{}' must be an http:// or https:// URL",
                self.base_url
            ));
        }
        if self.ca_file.is_some() && !https {
            return Err(format!(
                "ca_file is set but base_url '{}' is not https://",
                self.base_url
            ));
        }
        if self.model.trim().is_empty() {
            return Err("model is empty".into());
        }
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(self.timeout_s) || !positive(self.backoff_s) || self.retries > 10 {
            return Err("timeout_s and backoff_s must be positive and retries at most 10".into());
        }
        Ok(())
    }
}

/// One endpoint's client.
pub struct HttpClient {
    endpoint: HttpEndpoint,
    agent: ureq::Agent,
    key: Option<String>,
}

impl HttpClient {
    pub fn new(endpoint: HttpEndpoint) -> Result<HttpClient> {
        endpoint
            .check()
            .map_err(|e| PipelineError::Backend(format!("HTTP endpoint: {e}")))?;
        let tls = tls_config(endpoint.ca_file.as_deref())?;
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs_f32(endpoint.timeout_s)))
            .http_status_as_error(false)
            .tls_config(tls)
            .build()
            .into();
        let key = std::env::var(&endpoint.api_key_env).ok().filter(|k| !k.is_empty());
        Ok(HttpClient { endpoint, agent, key })
    }

    pub fn endpoint(&self) -> &HttpEndpoint {
        &self.endpoint
    }

    /// Posts `body` to `path` under the API root and returns the JSON answer.
    pub fn post_json(&self, path: &str, body: &serde_json::Value) -> Result<serde_json::Value> {
        let url = format!(
            "{}/{}",
            self.endpoint.base_url.trim_end_matches('/'),
            path.trim_start_matches('/')
        );
        let bad = |e: String| PipelineError::Backend(format!("{url}: {e}"));
        let payload = serde_json::to_vec(body).map_err(|e| bad(e.to_string()))?;
        let mut wait = Duration::from_secs_f32(self.endpoint.backoff_s);
        let mut attempt = 0;
        loop {
            match self.try_once(&url, &payload) {
                Attempt::Done(v) => return Ok(v),
                Attempt::Refused(e) => return Err(bad(e)),
                Attempt::Again { reason, .. } if attempt >= self.endpoint.retries => {
                    return Err(bad(format!("{reason} (after {} tries)", attempt + 1)));
                }
                Attempt::Again { reason, retry_after } => {
                    let pause = retry_after.unwrap_or(wait).min(MAX_BACKOFF);
                    tracing::warn!(%url, %reason, attempt, pause_s = pause.as_secs_f32(), "HTTP backend: trying again");
                    std::thread::sleep(pause);
                    wait = (wait * 2).min(MAX_BACKOFF);
                    attempt += 1;
                }
            }
        }
    }

    fn try_once(&self, url: &str, payload: &[u8]) -> Attempt {
        let mut request = self.agent.post(url).header("Content-Type", "application/json");
        if let Some(key) = &self.key {
            request = request.header("Authorization", format!("Bearer {key}"));
        }
        let mut response = match request.send(payload) {
            Ok(r) => r,
            Err(e) => {
                return Attempt::Again {
                    reason: format!("no answer: {e}"),
                    retry_after: None,
                };
            }
        };
        let status = response.status().as_u16();
        let retry_after = response
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f32>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0)
            .map(Duration::from_secs_f32);
        let limit = self.endpoint.max_response_bytes;
        let mut text = Vec::new();
        let read = response.body_mut().as_reader().take(limit + 1).read_to_end(&mut text);
        if let Err(e) = read {
            return Attempt::Again {
                reason: format!("HTTP {status}, the answer broke off: {e}"),
                retry_after,
            };
        }
        if text.len() as u64 > limit {
            return Attempt::Refused(format!("HTTP {status}: the answer is over the limit of {limit} bytes"));
        }
        let parsed: std::result::Result<serde_json::Value, _> = serde_json::from_slice(&text);
        match status {
            200..=299 => match parsed {
                Ok(v) => Attempt::Done(v),
                Err(e) => Attempt::Refused(format!(
                    "HTTP {status} with an answer that is not JSON ({e}): {}",
                    preview(&text)
                )),
            },
            429 | 500..=599 => Attempt::Again {
                reason: format!("HTTP {status}: {}", server_message(parsed.ok().as_ref(), &text)),
                retry_after,
            },
            _ => Attempt::Refused(format!(
                "HTTP {status}: {}",
                server_message(parsed.ok().as_ref(), &text)
            )),
        }
    }
}

/// rustls on ring, trusting Mozilla's roots or only `ca_file`'s certificates.
fn tls_config(ca_file: Option<&Path>) -> Result<ureq::tls::TlsConfig> {
    let builder = ureq::tls::TlsConfig::builder()
        .provider(ureq::tls::TlsProvider::Rustls)
        .unversioned_rustls_crypto_provider(Arc::new(ring_provider()));
    let Some(path) = ca_file else {
        return Ok(builder.root_certs(ureq::tls::RootCerts::WebPki).build());
    };
    let bad = |e: String| PipelineError::Backend(format!("HTTP endpoint: ca_file {}: {e}", path.display()));
    let pem = crate::files::read_capped(path, MAX_CA_FILE_BYTES).map_err(bad)?;
    let mut certificates = Vec::new();
    for item in ureq::tls::parse_pem(&pem) {
        match item.map_err(|e| bad(format!("not PEM: {e}")))? {
            ureq::tls::PemItem::Certificate(c) => certificates.push(c),
            _ => return Err(bad("holds something other than certificates (a private key?)".into())),
        }
    }
    if certificates.is_empty() {
        return Err(bad("holds no PEM certificate".into()));
    }
    Ok(builder
        .root_certs(ureq::tls::RootCerts::Specific(Arc::new(certificates)))
        .build())
}

/// rustls 0.23.48 deprecated its ring provider for lacking post-quantum key exchange, steering to
/// aws-lc-rs. Ring is kept: the broker client builds it already, where aws-lc-rs would add a C
/// library's build to every CI run, and X25519 / P-256 key exchange is what inference servers on a
/// private network are reached with today. Revisit when ring or rustls offers ML-KEM on ring.
#[allow(deprecated)]
pub fn ring_provider() -> rustls::crypto::CryptoProvider {
    rustls::crypto::ring::default_provider()
}

enum Attempt {
    Done(serde_json::Value),
    /// Worth another try, after the server's `Retry-After` where it gave one.
    Again {
        reason: String,
        retry_after: Option<Duration>,
    },
    Refused(String),
}

/// The `error.message` of an OpenAI-style error answer, else the start of the body.
fn server_message(parsed: Option<&serde_json::Value>, body: &[u8]) -> String {
    parsed
        .and_then(|v| {
            v.pointer("/error/message")
                .or_else(|| v.get("error"))
                .or_else(|| v.get("detail"))
        })
        .map(|m| m.as_str().map(str::to_owned).unwrap_or_else(|| m.to_string()))
        .unwrap_or_else(|| preview(body))
}

/// The first 200 characters of a body, for an error message.
fn preview(body: &[u8]) -> String {
    let text = String::from_utf8_lossy(body);
    let short: String = text.chars().take(200).collect();
    if short.len() < text.len() {
        format!("{short}…")
    } else if short.is_empty() {
        "(empty)".into()
    } else {
        short
    }
}
