//! The job API against the real broker, with a real worker behind it: token authentication,
//! submissions checked whole (paths outside the roots refused with the reason), job states from
//! the workers' events (done, failed with its error), an index-shard job, queue depths, and job
//! states that survive a restart of the API; every answer matches the schema the served OpenAPI
//! document gives for its route and status, and schemathesis finds nothing against it either.

mod common;

use common::*;
use serde_json::{Value, json};

const TOKEN: &str = "test-token-0123456789";

fn state_of(port: u16, id: &str) -> Value {
    let (status, body) = http(port, "GET", &format!("/v1/jobs/{id}"), Some(TOKEN), None).unwrap();
    assert_eq!(status, 200, "{body}");
    serde_json::from_str(&body).unwrap()
}

/// Answers seen, to be checked against the OpenAPI document: route template, method, status, body.
#[derive(Default)]
struct Answers(Vec<Value>);

impl Answers {
    fn record(&mut self, route: &str, method: &str, status: u16, body: &str) {
        let body: Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{method} {route}: {e}: {body}"));
        self.0
            .push(json!({"route": route, "method": method, "status": status, "body": body}));
    }
}

#[test]
fn jobs_through_the_api() {
    let tmp = tempfile::tempdir().unwrap();
    let (catalog, _) = fixture();
    let inputs = catalog.parent().unwrap().to_path_buf();
    let dataset = tmp.path().join("dataset");
    let state = tmp.path().join("api-state");
    let prefix = unique_prefix("api");
    let port = free_port();
    let api = start_api(
        port,
        &prefix,
        TOKEN,
        &state,
        &dataset,
        Some(&inputs),
        &tmp.path().join("api.log"),
    );

    let mut answers = Answers::default();
    // Without the token, nothing.
    let (status, body) = http(port, "GET", "/v1/queues", None, None).unwrap();
    assert_eq!(status, 401);
    answers.record("/v1/queues", "get", status, &body);
    let (status, _) = http(port, "POST", "/v1/jobs", Some("wrong-token-0123456789"), Some("{}")).unwrap();
    assert_eq!(status, 401);

    // Paths outside the roots: the whole submission is refused, with every reason.
    let outside = tmp.path().join("elsewhere.png");
    std::fs::write(&outside, b"not an image").unwrap();
    std::os::unix::fs::symlink(tmp.path(), inputs.join(format!("link-out-{}", std::process::id()))).ok();
    let bad = json!([
        {"version": 1, "job_id": "ok-1", "kind": "generate", "prompt": "a bedroom", "seed": 1, "output": "scenes"},
        {"version": 1, "job_id": "escape", "kind": "generate", "prompt": "x", "seed": 1, "output": "../../tmp"},
        {"version": 1, "job_id": "abs", "kind": "generate", "guide_image": outside.to_str().unwrap(), "seed": 1, "output": "scenes"},
        {"version": 1, "job_id": "link", "kind": "generate", "guide_image": format!("link-out-{}/elsewhere.png", std::process::id()), "seed": 1, "output": "scenes"},
    ]);
    let (status, body) = http(port, "POST", "/v1/jobs", Some(TOKEN), Some(&bad.to_string())).unwrap();
    assert_eq!(status, 400, "{body}");
    answers.record("/v1/jobs", "post", status, &body);
    let errors: Value = serde_json::from_str(&body).unwrap();
    let errors: Vec<&str> = errors["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    assert_eq!(errors.len(), 3, "{errors:?}");
    assert!(
        errors[0].contains("escape") && errors[0].contains("relative path"),
        "{errors:?}"
    );
    assert!(
        errors[1].contains("abs") && errors[1].contains("outside the input roots"),
        "{errors:?}"
    );
    assert!(
        errors[2].contains("link") && errors[2].contains("outside the input roots"),
        "{errors:?}"
    );
    let _ = std::fs::remove_file(inputs.join(format!("link-out-{}", std::process::id())));
    let (status, body) = http(port, "GET", "/v1/jobs/ok-1", Some(TOKEN), None).unwrap();
    assert_eq!(status, 404, "nothing of a refused submission was accepted");
    answers.record("/v1/jobs/{id}", "get", status, &body);

    // Good jobs: two scenes, one guide image that is not an image (inside the roots, so
    // accepted, and failed by the worker with the reason), one index shard.
    let not_png = inputs.join(format!("not-a-png-{}.png", std::process::id()));
    std::fs::write(&not_png, b"this is text").unwrap();
    let mut scene_a = generate_job("api-a", "a bedroom", 1);
    scene_a.output = "api-scenes".into();
    let mut scene_b = generate_job("api-b", "an office", 2);
    scene_b.output = "api-scenes".into();
    let jobs = json!({"jobs": [
        scene_a,
        scene_b,
        {"version": 1, "job_id": "api-bad-image", "kind": "generate", "guide_image": not_png.file_name().unwrap().to_str().unwrap(), "seed": 0, "output": "api-scenes"},
        {"version": 1, "job_id": "api-shard", "kind": "index_shard", "catalog": "catalog", "shard": 1, "shards": 8, "seed": 0, "output": "shards", "options": {"size": 32}},
    ]});
    let (status, body) = http(port, "POST", "/v1/jobs", Some(TOKEN), Some(&jobs.to_string())).unwrap();
    assert_eq!(status, 202, "{body}");
    answers.record("/v1/jobs", "post", status, &body);
    assert_eq!(serde_json::from_str::<Value>(&body).unwrap()["accepted"], 4);
    assert_eq!(state_of(port, "api-a")["state"], "queued");
    let (status, body) = http(port, "GET", "/v1/queues", Some(TOKEN), None).unwrap();
    assert_eq!(status, 200);
    answers.record("/v1/queues", "get", status, &body);
    let depths: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(depths["queues"][format!("{prefix}.generate")], 3, "{depths}");
    assert_eq!(depths["queues"][format!("{prefix}.index")], 1, "{depths}");

    let worker = spawn_worker(
        &prefix,
        &dataset,
        &tmp.path().join("worker.log"),
        &["--input-root", inputs.to_str().unwrap()],
    );
    let finished = |id: &str| {
        let s = state_of(port, id);
        s["state"] == "done" || s["state"] == "failed"
    };
    wait_for(300, "all four jobs to finish", || {
        ["api-a", "api-b", "api-bad-image", "api-shard"]
            .iter()
            .all(|id| finished(id))
    });
    assert_eq!(state_of(port, "api-a")["state"], "done");
    assert_eq!(state_of(port, "api-shard")["state"], "done");
    assert!(dataset.join("shards/api-shard/manifest.json").is_file());
    let failed = state_of(port, "api-bad-image");
    answers.record("/v1/jobs/{id}", "get", 200, &failed.to_string());
    answers.record("/v1/jobs/{id}", "get", 200, &state_of(port, "api-a").to_string());
    assert_eq!(failed["state"], "failed", "{failed}");
    assert!(failed["error"].as_str().unwrap().contains("not-a-png"), "{failed}");
    assert!(terminate(worker).success());

    // The API restarts: what it knew, it still knows.
    assert!(terminate(api).success());
    let api = start_api(
        port,
        &prefix,
        TOKEN,
        &state,
        &dataset,
        Some(&inputs),
        &tmp.path().join("api2.log"),
    );
    assert_eq!(state_of(port, "api-b")["state"], "done");
    assert_eq!(state_of(port, "api-bad-image")["state"], "failed");
    let (status, body) = http(port, "GET", "/healthz", None, None).unwrap();
    answers.record("/healthz", "get", status, &body);
    let (status, doc) = http(port, "GET", "/openapi.json", None, None).unwrap();
    assert_eq!(status, 200);
    assert!(serde_json::from_str::<Value>(&doc).unwrap()["paths"]["/v1/jobs"].is_object());
    check_answers(tmp.path(), &doc, &answers);
    schemathesis(port);
    let (status, metrics) = http(port, "GET", "/metrics", None, None).unwrap();
    assert_eq!(status, 200);
    assert!(metrics.contains("imaginarium_api_requests_total"), "{metrics}");
    assert!(terminate(api).success());
    let _ = std::fs::remove_file(&not_png);

    // Tidy the broker.
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let config = imaginarium_workers::queue::QueueConfig {
            prefix,
            ..Default::default()
        };
        let b = imaginarium_workers::queue::amqp::Broker::connect(BROKER, config)
            .await
            .unwrap();
        b.delete_queues().await.unwrap();
    });
}

/// Every answer validates against its route's response schema in the served document
/// (`tests/scripts/check_openapi_answers.py`, JSON Schema 2020-12 as OpenAPI 3.1 uses it).
fn check_answers(tmp: &std::path::Path, doc: &str, answers: &Answers) {
    let (doc_file, answers_file) = (tmp.join("openapi.json"), tmp.join("answers.json"));
    std::fs::write(&doc_file, doc).unwrap();
    std::fs::write(&answers_file, serde_json::to_vec(&answers.0).unwrap()).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scripts/check_openapi_answers.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(&doc_file)
        .arg(&answers_file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "answers that do not match the OpenAPI document: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let checked: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(checked["checked"], answers.0.len(), "{checked}");
}

/// Schemathesis (PyPI) generates requests from the served document — schema-valid and not, with and
/// without the token — and checks every answer against it: documented status codes, media types and
/// bodies, no server errors. Its check that schema-valid jobs are accepted is left out: a job's
/// paths must also name files under the server's roots, which no schema can say.
fn schemathesis(port: u16) {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scripts/schemathesis_run.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg("run")
        .arg(format!("http://127.0.0.1:{port}/openapi.json"))
        .args(["--header", &format!("Authorization: Bearer {TOKEN}")])
        .args(["--max-examples", "25", "--seed", "20261216"])
        .args(["--exclude-checks", "positive_data_acceptance"])
        .env("NO_COLOR", "1")
        .output()
        .expect("python3 with schemathesis (.ci/setup installs it)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "schemathesis found answers that break the OpenAPI document:\n{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("passed"), "{stdout}");
}
