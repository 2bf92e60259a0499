//! `imaginarium api`: the HTTP job API in front of the broker.
//!
//! - `POST /v1/jobs` — one job, an array of jobs or `{"jobs": [...]}`; every job is checked
//!   (schema, and every path it names against the input and output roots) before any is
//!   published; published with confirms; answered 202 with the ids.
//! - `GET /v1/jobs/{id}` — the job's state: `queued`, `retrying`, `done` or `failed` (with error).
//! - `GET /v1/queues` — messages waiting per queue.
//! - `GET /healthz`, `GET /metrics` (Prometheus), `GET /openapi.json` — no token needed.
//!
//! Every `/v1` route needs `Authorization: Bearer <token>`, the token coming only from the
//! environment; it is checked before a byte of the body is read. Bodies, headers, requests and
//! connections are bounded ([`serve::ServerLimits`]); every error is an RFC 9457 problem document. States are kept in an fsync'd log ([`store`]) fed by the workers' events queue,
//! so they survive a restart; a job whose scene is in the dataset reads `done` even if its event
//! was never seen.

mod contract;
pub(super) mod serve;
mod store;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use axum::Json;
use axum::extract::{Path as UrlPath, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use contract::{
    Accepted, BrokerLink, Health, HealthStatus, JOB_SCHEMA, PROBLEM_JSON, Problem, QueueDepths, Submission,
};
use futures_lite::StreamExt;
use imaginarium_shared::job::{Job, JobKind, JobState};
use imaginarium_workers::dataset::{INDEX_MARKER, SCENE_MARKER};
use imaginarium_workers::queue::amqp::Broker;
use imaginarium_workers::queue::{JobEvent, QueueConfig};
use imaginarium_workers::roots::Roots;
use lapin::options::{BasicAckOptions, BasicConsumeOptions};
use lapin::types::FieldTable;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::registry::Registry;
use serde_json::Value;
use tokio::sync::RwLock;
use utoipa::OpenApi as _;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::cluster::{BrokerArgs, metrics_response, terminated};
use store::{JobRecord, JobStore};

/// The document's frame; the paths come from the handlers' `#[utoipa::path]` as they are routed.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "Imaginarium job API",
        version = "1.0.0",
        description = "Submit generation and index-shard jobs to the cluster, follow their state, see queue depths. Every /v1 route needs a bearer token (set in the server's environment). Paths a job names must stay inside the server's input roots (guide images, catalogs) and dataset root (outputs). Every error is an RFC 9457 problem document."
    ),
    security(("bearer" = [])),
    modifiers(&BearerScheme)
)]
struct ApiDoc;

struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

/// Every route with its OpenAPI description, the ones behind the token apart: the router and
/// the document are built from this one list, so neither can name a route the other lacks.
fn api_routes() -> (OpenApiRouter<Shared>, OpenApiRouter<Shared>) {
    let authenticated = OpenApiRouter::new()
        .routes(routes!(submit))
        .routes(routes!(job_state))
        .routes(routes!(queues));
    let public = OpenApiRouter::new()
        .routes(routes!(health))
        .routes(routes!(metrics))
        .routes(routes!(openapi));
    (authenticated, public)
}

/// The OpenAPI 3.1 document served at `/openapi.json` (and kept in `docs/schemas/`): paths and
/// answer schemas from the handlers, the job message's schema — one variant per job kind —
/// generated from `shared/src/job.rs`, so the published contract cannot drift from what the API
/// accepts and answers.
pub fn openapi_document() -> Value {
    let (authenticated, public) = api_routes();
    let api = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(authenticated)
        .merge(public)
        .into_openapi();
    let mut doc = serde_json::to_value(&api).unwrap_or_default();
    let (job, defs) = imaginarium_shared::contracts::job_schema_under("#/components/schemas/");
    let schemas = &mut doc["components"]["schemas"];
    schemas[JOB_SCHEMA] = job;
    for (name, schema) in defs {
        schemas[name] = schema;
    }
    doc
}

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "127.0.0.1:8080", env = "IMAGINARIUM_API_LISTEN")]
    listen: SocketAddr,
    #[command(flatten)]
    broker: BrokerArgs,
    /// Where job states are kept (they survive restarts).
    #[arg(long, default_value = "out/api", env = "IMAGINARIUM_API_STATE")]
    state: PathBuf,
    /// The dataset root the workers write into: job outputs must stay inside it.
    #[arg(long, default_value = "out/dataset", env = "IMAGINARIUM_DATASET")]
    dataset: PathBuf,
    /// Folders jobs may read guide images and catalogs from (comma-separated in the environment).
    #[arg(long = "input-root", env = "IMAGINARIUM_INPUT_ROOTS", value_delimiter = ',')]
    input_roots: Vec<PathBuf>,
    /// The environment variable that holds the bearer token.
    #[arg(long, default_value = "IMAGINARIUM_API_TOKEN")]
    token_env: String,
    /// Connections open at once; more clients wait in the listen backlog.
    #[arg(long, default_value_t = 512)]
    max_connections: usize,
    /// Seconds a client may take to send a request's headers (and to sit idle between requests).
    #[arg(long, default_value_t = 10.0)]
    header_timeout_secs: f64,
    /// Seconds one request may take, body included.
    #[arg(long, default_value_t = 30.0)]
    request_timeout_secs: f64,
    /// Seconds one connection may stay open, however busy.
    #[arg(long, default_value_t = 120.0)]
    connection_lifetime_secs: f64,
    /// Largest request body in bytes.
    #[arg(long, default_value_t = 4 << 20)]
    max_body_bytes: usize,
}

impl Args {
    fn limits(&self) -> anyhow::Result<serve::ServerLimits> {
        let secs = |name: &str, v: f64| {
            anyhow::ensure!(
                v.is_finite() && v > 0.0 && v <= 86_400.0,
                "--{name} must be in (0, 86400] seconds, not {v}"
            );
            Ok(Duration::from_secs_f64(v))
        };
        anyhow::ensure!(self.max_connections > 0, "--max-connections must be at least 1");
        Ok(serve::ServerLimits {
            max_connections: self.max_connections,
            header_timeout: secs("header-timeout-secs", self.header_timeout_secs)?,
            request_timeout: secs("request-timeout-secs", self.request_timeout_secs)?,
            connection_lifetime: secs("connection-lifetime-secs", self.connection_lifetime_secs)?,
            max_body_bytes: self.max_body_bytes,
        })
    }
}

struct ApiMetrics {
    registry: Registry,
    requests: Family<Vec<(String, String)>, Counter>,
    submitted: Counter,
    events: Family<Vec<(String, String)>, Counter>,
}

impl ApiMetrics {
    fn new() -> ApiMetrics {
        let mut registry = Registry::with_prefix("imaginarium_api");
        let requests = Family::<Vec<(String, String)>, Counter>::default();
        let events = Family::<Vec<(String, String)>, Counter>::default();
        let submitted = Counter::default();
        registry.register("requests", "HTTP requests by route and status", requests.clone());
        registry.register(
            "jobs_submitted",
            "Jobs accepted and confirmed by the broker",
            submitted.clone(),
        );
        registry.register("job_events", "Worker events applied, by state", events.clone());
        ApiMetrics {
            registry,
            requests,
            submitted,
            events,
        }
    }

    fn request(&self, route: &str, status: StatusCode) {
        self.requests
            .get_or_create(&vec![
                ("route".to_string(), route.to_string()),
                ("status".to_string(), status.as_u16().to_string()),
            ])
            .inc();
    }
}

struct AppState {
    store: JobStore,
    broker: RwLock<Option<Arc<Broker>>>,
    config: QueueConfig,
    roots: Roots,
    token: String,
    metrics: ApiMetrics,
}

type Shared = Arc<AppState>;

/// An error answer: a status and a problem document (RFC 9457) whose `detail` names what was
/// wrong; extension members (`errors`) carry the itemised reasons where there are several.
#[derive(Debug)]
struct ApiError(StatusCode, Problem);

impl ApiError {
    fn new(status: StatusCode, message: impl Into<String>) -> ApiError {
        ApiError(status, problem(status, message.into()))
    }
}

/// The RFC 9457 problem document for `status` with `detail`.
fn problem(status: StatusCode, detail: String) -> Problem {
    Problem {
        kind: "about:blank".into(),
        title: status.canonical_reason().unwrap_or("Error").into(),
        status: status.as_u16(),
        detail,
        errors: None,
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut response = (self.0, Json(self.1)).into_response();
        response
            .headers_mut()
            .insert(header::CONTENT_TYPE, header::HeaderValue::from_static(PROBLEM_JSON));
        response
    }
}

/// Constant-time comparison, so the token cannot be guessed byte by byte from response times.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Shortest bearer token accepted, in characters, none of them whitespace.
const MIN_TOKEN_CHARS: usize = 16;

/// Whether `token` is a usable secret: at least [`MIN_TOKEN_CHARS`] characters and no whitespace
/// (sixteen spaces are not a secret, and a header cannot carry them faithfully).
fn token_is_acceptable(token: &str) -> bool {
    token.chars().count() >= MIN_TOKEN_CHARS && !token.chars().any(char::is_whitespace)
}

fn authorize(state: &AppState, headers: &HeaderMap, route: &str) -> Result<(), ApiError> {
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    match given {
        Some(t) if same_secret(t.as_bytes(), state.token.as_bytes()) => Ok(()),
        _ => {
            state.metrics.request(route, StatusCode::UNAUTHORIZED);
            Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "missing or wrong bearer token (Authorization: Bearer <token>)",
            ))
        }
    }
}

/// Every `/v1` request: the token is checked from the headers alone, before the handler reads a
/// byte of the body, so an unauthenticated client cannot make the API buffer anything.
async fn require_token(
    State(state): State<Shared>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Result<Response, ApiError> {
    authorize(&state, request.headers(), "/v1")?;
    Ok(next.run(request).await)
}

/// Every request: answered 408 when it (body included) takes longer than the limit.
async fn request_deadline(
    State(limit): State<Duration>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Result<Response, ApiError> {
    tokio::time::timeout(limit, next.run(request)).await.map_err(|_| {
        ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            format!("the request took longer than {:.1} s", limit.as_secs_f64()),
        )
    })
}

async fn broker(state: &AppState) -> Result<Arc<Broker>, ApiError> {
    state.broker.read().await.clone().ok_or_else(|| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "the broker is not reachable; try again",
        )
    })
}

/// Every job of a submission, checked; all errors reported together, nothing published unless
/// every job is good.
fn parse_jobs(body: Value, roots: &Roots) -> Result<Vec<Job>, ApiError> {
    let items = match body {
        Value::Array(items) => items,
        Value::Object(mut o) if o.contains_key("jobs") => match o.remove("jobs") {
            Some(Value::Array(items)) => items,
            _ => {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "\"jobs\" must be an array of jobs",
                ));
            }
        },
        other => vec![other],
    };
    if items.is_empty() {
        return Err(ApiError::new(StatusCode::BAD_REQUEST, "no jobs in the request"));
    }
    let mut jobs = Vec::with_capacity(items.len());
    let mut errors = Vec::new();
    for (i, item) in items.into_iter().enumerate() {
        let checked = serde_json::from_value::<Job>(item)
            .map_err(|e| format!("job {i}: not a job message: {e}"))
            .and_then(|job| {
                job.validate().map_err(|e| format!("job {i} ({}): {e}", job.job_id))?;
                roots
                    .check_job(&job)
                    .map_err(|e| format!("job {i} ({}): {e}", job.job_id))?;
                Ok(job)
            });
        match checked {
            Ok(j) => jobs.push(j),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        let mut body = problem(StatusCode::BAD_REQUEST, errors.join("; "));
        body.errors = Some(errors);
        return Err(ApiError(StatusCode::BAD_REQUEST, body));
    }
    Ok(jobs)
}

/// Submit one job, an array of jobs, or `{"jobs": [...]}`
///
/// Every job is validated (schema version, job id, spec, and every path against the roots)
/// before any is published; a submission with any bad job is refused whole, with one reason per
/// bad job. Jobs are published with publisher confirms to the queue of their kind. Resubmitting a
/// job id never duplicates its outputs.
#[utoipa::path(
    post,
    path = "/v1/jobs",
    operation_id = "submitJobs",
    request_body(content = Submission, content_type = "application/json"),
    responses(
        (status = 202, description = "Accepted and confirmed by the broker", body = Accepted),
        (status = 400, description = "A job is malformed or names a path outside the roots; `errors` has one reason per bad job", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or wrong bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "The body is larger than the server's limit", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The broker is not reachable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn submit(
    State(state): State<Shared>,
    body: Result<axum::body::Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Response, ApiError> {
    const ROUTE: &str = "/v1/jobs";
    let result = async {
        let body =
            body.map_err(|e| ApiError::new(e.status(), format!("the body could not be read: {}", e.body_text())))?;
        let body: Value = serde_json::from_slice(&body)
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("the body is not JSON: {e}")))?;
        let jobs = parse_jobs(body, &state.roots)?;
        let broker = broker(&state).await?;
        // Published first, recorded second: a job the API forgets to record still runs, and its
        // scene in the dataset still reads as done.
        let confirmed = broker
            .submit_many(&jobs, 1000, &|_| {})
            .await
            .map_err(|e| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string()))?;
        let records: Vec<(String, JobKind, String)> = jobs
            .iter()
            .map(|j| (j.job_id.clone(), j.spec.kind(), j.output.clone()))
            .collect();
        state
            .store
            .queued(&records)
            .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("job state log: {e}")))?;
        state.metrics.submitted.inc_by(confirmed as u64);
        let accepted = Accepted {
            accepted: confirmed,
            job_ids: jobs.iter().map(|j| j.job_id.clone()).collect(),
        };
        Ok::<_, ApiError>((StatusCode::ACCEPTED, Json(accepted)).into_response())
    }
    .await;
    state
        .metrics
        .request(ROUTE, result.as_ref().map(|r| r.status()).unwrap_or_else(|e| e.0));
    result
}

/// The job's record, promoted to `done` when its outputs are in the dataset.
fn current_state(state: &AppState, id: &str) -> Option<JobRecord> {
    let mut record = state.store.get(id)?;
    if record.state != JobState::Done {
        let marker = if record.kind == Some(JobKind::IndexShard) {
            INDEX_MARKER
        } else {
            SCENE_MARKER
        };
        let finished = state
            .roots
            .output("output", &record.output)
            .map(|dir| dir.join(id).join(marker).is_file())
            .unwrap_or(false);
        if finished {
            record.state = JobState::Done;
            record.error = None;
        }
    }
    Some(record)
}

/// A job's state
///
/// `done` as soon as the job's outputs are in the dataset, even if the worker's event was lost.
#[utoipa::path(
    get,
    path = "/v1/jobs/{id}",
    operation_id = "getJob",
    params(("id" = String, Path, description = "The job id given at submission", pattern = r"^[A-Za-z0-9_-]{1,64}$")),
    responses(
        (status = 200, description = "The job's state", body = JobRecord),
        (status = 401, description = "Missing or wrong bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job was submitted here", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_state(State(state): State<Shared>, UrlPath(id): UrlPath<String>) -> Result<Response, ApiError> {
    const ROUTE: &str = "/v1/jobs/{id}";
    let result = match current_state(&state, &id) {
        Some(r) => Ok(Json(r).into_response()),
        None => Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no job '{id}' was submitted here"),
        )),
    };
    state
        .metrics
        .request(ROUTE, result.as_ref().map(|r| r.status()).unwrap_or_else(|e| e.0));
    result
}

/// Messages waiting per queue
#[utoipa::path(
    get,
    path = "/v1/queues",
    operation_id = "getQueues",
    responses(
        (status = 200, description = "Depths of the job, retry, dead-letter and events queues", body = QueueDepths),
        (status = 401, description = "Missing or wrong bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The broker is not reachable", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn queues(State(state): State<Shared>) -> Result<Response, ApiError> {
    const ROUTE: &str = "/v1/queues";
    let broker = broker(&state).await?;
    let mut queues = std::collections::BTreeMap::new();
    for q in state.config.all_queues() {
        let n = broker
            .message_count(&q)
            .await
            .map_err(|e| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string()))?;
        queues.insert(q, n);
    }
    state.metrics.request(ROUTE, StatusCode::OK);
    Ok(Json(QueueDepths { queues }).into_response())
}

/// Liveness and broker connection
#[utoipa::path(
    get,
    path = "/healthz",
    operation_id = "health",
    security(()),
    responses(
        (status = 200, description = "Connected to the broker", body = Health),
        (status = 503, description = "Running, but the broker is not reachable", body = Health),
    )
)]
async fn health(State(state): State<Shared>) -> Response {
    let connected = state.broker.read().await.is_some();
    let (status, health, broker) = if connected {
        (StatusCode::OK, HealthStatus::Ok, BrokerLink::Connected)
    } else {
        (
            StatusCode::SERVICE_UNAVAILABLE,
            HealthStatus::Degraded,
            BrokerLink::Disconnected,
        )
    };
    let body = Health {
        status: health,
        broker,
        jobs_known: state.store.len(),
    };
    (status, Json(body)).into_response()
}

/// Prometheus metrics of the API
#[utoipa::path(
    get,
    path = "/metrics",
    operation_id = "metrics",
    security(()),
    responses((status = 200, description = "OpenMetrics text", body = String, content_type = "application/openmetrics-text"))
)]
async fn metrics(State(state): State<Shared>) -> impl IntoResponse {
    let mut text = String::new();
    let _ = prometheus_client::encoding::text::encode(&mut text, &state.metrics.registry);
    metrics_response(text)
}

/// This document
#[utoipa::path(
    get,
    path = "/openapi.json",
    operation_id = "openapi",
    security(()),
    responses((status = 200, description = "The OpenAPI 3.1 description of this API", body = Object))
)]
async fn openapi() -> impl IntoResponse {
    static DOC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    let doc = DOC.get_or_init(|| openapi_document().to_string());
    ([(header::CONTENT_TYPE, "application/json")], doc.as_str())
}

fn router(state: Shared, limits: &serve::ServerLimits) -> axum::Router {
    let (authenticated, public) = api_routes();
    let authenticated =
        authenticated.route_layer(axum::middleware::from_fn_with_state(Arc::clone(&state), require_token));
    let (routes, _) = authenticated.merge(public).split_for_parts();
    routes
        .fallback(|| async { ApiError::new(StatusCode::NOT_FOUND, "no such route") })
        .layer(axum::extract::DefaultBodyLimit::max(limits.max_body_bytes))
        .layer(axum::middleware::from_fn_with_state(
            limits.request_timeout,
            request_deadline,
        ))
        .with_state(state)
}

/// Keeps a broker connection, consuming the events queue into the store; reconnects when the
/// broker goes away. Events are applied in batches (one fsync each) and acked after.
async fn follow_events(state: Shared, amqp: String, stop: tokio::sync::watch::Receiver<bool>) {
    let mut backoff = Duration::from_millis(500);
    while !*stop.borrow() {
        let config = QueueConfig {
            prefetch: 256,
            ..state.config.clone()
        };
        let broker = match Broker::connect(&amqp, config).await {
            Ok(b) => Arc::new(b),
            Err(e) => {
                tracing::warn!("api: {e}; retrying in {:.1} s", backoff.as_secs_f64());
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(30));
                continue;
            }
        };
        backoff = Duration::from_millis(500);
        *state.broker.write().await = Some(Arc::clone(&broker));
        tracing::info!("api: connected to the broker");
        if let Err(e) = consume_events(&state, &broker, stop.clone()).await {
            tracing::warn!("api: broker connection lost ({e}); reconnecting");
        }
        *state.broker.write().await = None;
    }
}

async fn consume_events(
    state: &AppState,
    broker: &Broker,
    mut stop: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let mut consumer = broker
        .channel
        .basic_consume(
            state.config.events_queue().as_str().into(),
            format!("api-{}", std::process::id()).as_str().into(),
            BasicConsumeOptions::default(),
            FieldTable::default(),
        )
        .await?;
    loop {
        let first = tokio::select! {
            d = consumer.next() => d,
            _ = stop.changed() => return Ok(()),
        };
        let Some(first) = first else {
            anyhow::bail!("the events consumer was cancelled")
        };
        let mut batch = vec![first?];
        while batch.len() < 256 {
            match futures_lite::future::poll_once(consumer.next()).await {
                Some(Some(d)) => batch.push(d?),
                _ => break,
            }
        }
        let events: Vec<JobEvent> = batch
            .iter()
            .filter_map(|d| serde_json::from_slice(&d.data).ok())
            .collect();
        state.store.apply(&events).context("job state log")?;
        for e in &events {
            state
                .metrics
                .events
                .get_or_create(&vec![("state".to_string(), e.state.name().to_string())])
                .inc();
        }
        if let Some(last) = batch.last() {
            last.ack(BasicAckOptions { multiple: true }).await?;
        }
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let token = std::env::var(&a.token_env).unwrap_or_default();
    anyhow::ensure!(
        token_is_acceptable(&token),
        "set {} to a bearer token of at least {MIN_TOKEN_CHARS} characters, none of them whitespace (secrets come only from the environment)",
        a.token_env
    );
    let limits = a.limits()?;
    let store = JobStore::open(&a.state).with_context(|| format!("job state in {}", a.state.display()))?;
    if !a.dataset.is_dir() {
        tracing::warn!(
            "dataset root {} does not exist yet; jobs read as done once workers create it",
            a.dataset.display()
        );
    }
    let state = Arc::new(AppState {
        store,
        broker: RwLock::new(None),
        config: a.broker.config(),
        roots: Roots::new(a.input_roots.clone(), a.dataset.clone()),
        token,
        metrics: ApiMetrics::new(),
    });
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let (stop, stopped) = tokio::sync::watch::channel(false);
        let events = tokio::spawn(follow_events(Arc::clone(&state), a.broker.amqp.clone(), stopped));
        let listener = tokio::net::TcpListener::bind(a.listen)
            .await
            .with_context(|| format!("listen address {}", a.listen))?;
        tracing::info!(
            "job API at http://{} (state {}, {} jobs known)",
            listener.local_addr()?,
            state.store.path().display(),
            state.store.len()
        );
        serve::serve(listener, router(Arc::clone(&state), &limits), limits, terminated()).await?;
        let _ = stop.send(true);
        let _ = tokio::time::timeout(Duration::from_secs(5), events).await;
        Ok(ExitCode::SUCCESS)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn openapi_describes_every_route() {
        let doc = openapi_document();
        assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
        let paths: Vec<&String> = doc["paths"].as_object().unwrap().keys().collect();
        for route in [
            "/v1/jobs",
            "/v1/jobs/{id}",
            "/v1/queues",
            "/healthz",
            "/metrics",
            "/openapi.json",
        ] {
            assert!(paths.iter().any(|p| p.as_str() == route), "{route} not in openapi.json");
        }
        assert_eq!(paths.len(), 6, "a route in openapi.json that the router does not serve");
        assert!(doc["components"]["securitySchemes"]["bearer"].is_object());
    }

    #[test]
    fn the_job_schema_is_generated_with_a_variant_per_kind() {
        let doc = openapi_document();
        let job = &doc["components"]["schemas"]["Job"];
        let kinds: Vec<&str> = job["oneOf"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v["properties"]["kind"]["const"].as_str().unwrap())
            .collect();
        assert_eq!(kinds, ["generate", "index_shard"]);
        assert_eq!(job["properties"]["options"]["$ref"], "#/components/schemas/JobOptions");
        assert_eq!(
            doc["components"]["schemas"]["JobOptions"]["additionalProperties"],
            false
        );
        assert_eq!(job["properties"]["job_id"]["pattern"], "^[A-Za-z0-9_-]{1,64}$");
        // Every reference resolves inside the document.
        let text = doc.to_string();
        for r in text.split("\"$ref\":\"#/components/schemas/").skip(1) {
            let name = r.split('"').next().unwrap();
            assert!(doc["components"]["schemas"][name].is_object(), "dangling $ref {name}");
        }
    }

    #[test]
    fn answers_are_described_by_the_types_that_write_them() {
        let doc = openapi_document();
        let schemas = &doc["components"]["schemas"];
        let names = |v: &Value| -> Vec<String> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|n| n.as_str().unwrap().to_owned())
                .collect()
        };
        assert_eq!(
            names(&schemas["JobRecord"]["properties"]["state"]["enum"]),
            JobState::ALL.map(|s| s.name().to_owned())
        );
        assert_eq!(
            names(&schemas["JobRecord"]["properties"]["kind"]["enum"]),
            ["", "generate", "index_shard"]
        );
        assert_eq!(schemas["Problem"]["properties"]["type"]["type"], "string");
        let submit = &doc["paths"]["/v1/jobs"]["post"];
        assert_eq!(
            submit["responses"]["400"]["content"]["application/problem+json"]["schema"]["$ref"],
            "#/components/schemas/Problem"
        );
        assert_eq!(
            submit["requestBody"]["content"]["application/json"]["schema"]["$ref"],
            "#/components/schemas/Submission"
        );
        // The token applies to every route but the public ones.
        assert_eq!(doc["security"], json!([{"bearer": []}]));
        assert_eq!(doc["paths"]["/healthz"]["get"]["security"], json!([{}]));
        assert!(doc["paths"]["/v1/queues"]["get"].get("security").is_none());
    }

    #[test]
    fn a_submission_is_refused_whole_with_every_reason() {
        let tmp = tempfile::tempdir().unwrap();
        let roots = Roots::new(vec![tmp.path().join("in")], tmp.path().join("data"));
        let good =
            json!({"version": 1, "job_id": "a", "kind": "generate", "prompt": "a room", "seed": 1, "output": "scenes"});
        assert_eq!(parse_jobs(json!([good.clone()]), &roots).unwrap().len(), 1);
        assert_eq!(parse_jobs(json!({"jobs": [good.clone()]}), &roots).unwrap().len(), 1);
        let escape =
            json!({"version": 1, "job_id": "b", "kind": "generate", "prompt": "x", "seed": 1, "output": "../../etc"});
        let image = json!({"version": 1, "job_id": "c", "kind": "generate", "guide_image": "/etc/passwd", "seed": 1, "output": "s"});
        let ApiError(status, body) = parse_jobs(json!([good, escape, image, {"nonsense": true}]), &roots).unwrap_err();
        assert_eq!(status, StatusCode::BAD_REQUEST);
        let errors = body.errors.clone().unwrap_or_default();
        assert_eq!(errors.len(), 3, "{body:?}");
        assert!(errors[0].contains("relative path"), "{body:?}");
        assert!(errors[1].contains("/etc/passwd"), "{body:?}");
        assert!(errors[2].contains("not a job message"), "{body:?}");
        assert!(same_secret(b"abc", b"abc") && !same_secret(b"abc", b"abd") && !same_secret(b"ab", b"abc"));
        let body = serde_json::to_value(&body).unwrap();
        assert_eq!(body["type"], "about:blank");
        assert_eq!(body["status"], 400);
        assert_eq!(body["title"], "Bad Request");
        assert!(body["detail"].as_str().unwrap().contains("relative path"), "{body}");
    }

    #[test]
    fn tokens_need_sixteen_characters_and_no_whitespace() {
        assert!(token_is_acceptable("0123456789abcdef"));
        assert!(!token_is_acceptable("0123456789abcde"));
        assert!(!token_is_acceptable(&" ".repeat(16)));
        assert!(!token_is_acceptable("0123456789 abcdef"));
        assert!(!token_is_acceptable("\t0123456789abcdef"));
    }
}
