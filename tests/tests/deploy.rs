//! The deployment files parse as YAML and name things that exist: the worker subcommand and the
//! queue the autoscaler watches.

use std::path::PathBuf;
use std::process::Command;

fn deploy() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// Every YAML document of a file, as JSON, through PyYAML (installed by .ci/run).
fn documents(file: &str) -> Vec<serde_json::Value> {
    let script = "import json, sys, yaml\nprint(json.dumps([d for d in yaml.safe_load_all(open(sys.argv[1])) if d is not None]))";
    let out = Command::new("python3")
        .args(["-c", script])
        .arg(deploy().join(file))
        .output()
        .expect("python3 with PyYAML");
    assert!(out.status.success(), "{file}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn compose_and_kubernetes_manifests_parse() {
    let compose = &documents("compose.yaml")[0];
    assert_eq!(compose["services"]["worker"]["command"][0], "worker");
    assert!(
        compose["services"]["rabbitmq"]["image"]
            .as_str()
            .unwrap()
            .starts_with("rabbitmq")
    );
    let kinds: Vec<String> = ["k8s/rabbitmq.yaml", "k8s/worker.yaml"]
        .iter()
        .flat_map(|f| documents(f))
        .map(|d| d["kind"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(kinds, ["StatefulSet", "Service", "Deployment", "ScaledObject"]);
    let worker = &documents("k8s/worker.yaml");
    assert_eq!(
        worker[0]["spec"]["template"]["spec"]["containers"][0]["args"][0],
        "worker"
    );
    // The autoscaler watches the queue the workers consume (QueueConfig::default()).
    assert_eq!(
        worker[1]["spec"]["triggers"][0]["metadata"]["queueName"],
        "imaginarium.generate"
    );
    // Secrets only from the environment: no password literal in the worker manifest.
    let text = std::fs::read_to_string(deploy().join("k8s/worker.yaml")).unwrap();
    assert!(!text.contains("guest:guest"));
}
