//! The deployment files parse as YAML and name things that exist: the subcommands they run, the
//! queues the autoscaler watches, settings the binary reads from its environment, and no secret
//! written into a manifest.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::Command;

fn deploy() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// Every YAML document of a file, as JSON, through PyYAML (installed by .ci/setup).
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

/// The environment variables a subcommand reads, from its --help.
fn env_vars(subcommand: &str) -> BTreeSet<String> {
    let out = Command::new(env!("CARGO_BIN_EXE_imaginarium"))
        .args([subcommand, "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8_lossy(&out.stdout)
        .split("[env: ")
        .skip(1)
        .filter_map(|s| s.split([']', '=']).next())
        .map(str::to_owned)
        .collect()
}

#[test]
fn compose_and_kubernetes_manifests_parse_and_match_the_binary() {
    let compose = &documents("compose.yaml")[0];
    assert_eq!(compose["services"]["worker"]["command"][0], "worker");
    assert_eq!(compose["services"]["api"]["command"][0], "api");
    assert!(
        compose["services"]["rabbitmq"]["image"]
            .as_str()
            .unwrap()
            .starts_with("rabbitmq")
    );
    let files = [
        "k8s/config.yaml",
        "k8s/storage.yaml",
        "k8s/rabbitmq.yaml",
        "k8s/worker.yaml",
        "k8s/worker-gpu.yaml",
        "k8s/api.yaml",
    ];
    let kinds: Vec<String> = files
        .iter()
        .flat_map(|f| documents(f))
        .map(|d| d["kind"].as_str().unwrap_or_default().to_owned())
        .collect();
    assert_eq!(
        kinds,
        [
            "ConfigMap",
            "PersistentVolumeClaim",
            "PersistentVolumeClaim",
            "StatefulSet",
            "Service",
            "Deployment",
            "ScaledObject",
            "ScaledJob",
            "Deployment",
            "Service",
            "PersistentVolumeClaim"
        ]
    );
    // Every pod: a pinned image, not root, and probes on the routes the binary serves.
    let pods: Vec<serde_json::Value> = files
        .iter()
        .flat_map(|f| documents(f))
        .filter_map(|d| match d["kind"].as_str() {
            Some("Deployment" | "StatefulSet") => Some(d["spec"]["template"]["spec"].clone()),
            Some("ScaledJob") => Some(d["spec"]["jobTargetRef"]["template"]["spec"].clone()),
            _ => None,
        })
        .collect();
    assert_eq!(pods.len(), 4);
    for pod in &pods {
        let container = &pod["containers"][0];
        let image = container["image"].as_str().unwrap();
        assert!(
            image.contains(':') && !image.ends_with(":latest") && !image.ends_with(":3-management"),
            "{image} is not pinned"
        );
        if image.starts_with("imaginarium") {
            assert_eq!(pod["securityContext"]["runAsNonRoot"], true, "{image}");
            assert!(
                container["readinessProbe"].is_object() && container["livenessProbe"].is_object(),
                "{image}"
            );
        }
    }
    let gpu = &documents("k8s/worker-gpu.yaml")[0]["spec"]["jobTargetRef"]["template"]["spec"]["containers"][0];
    assert_eq!(gpu["resources"]["limits"]["nvidia.com/gpu"], 1);
    let args: Vec<&str> = gpu["args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert!(
        args.contains(&"--max-jobs") && args.contains(&"--exit-when-idle"),
        "{args:?}"
    );
    // The GPU workers read their perception models' configuration from the models volume, and
    // the example there is one the binary accepts.
    let mounts = gpu["volumeMounts"].as_array().unwrap();
    assert!(
        mounts
            .iter()
            .any(|m| m["mountPath"] == "/models" && m["readOnly"] == true),
        "{mounts:?}"
    );
    let config_env = gpu["env"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "IMAGINARIUM_CONFIG");
    assert_eq!(config_env.unwrap()["value"], "/models/imaginarium.toml");
    let example = std::fs::read_to_string(deploy().join("imaginarium.toml")).unwrap();
    let example = imaginarium_workers::config::Config::parse(&example, std::path::Path::new("/models")).unwrap();
    assert!(example.perception.depth.is_some() && example.perception.segmentation.is_some());
    assert!(example.perception.profiles["relative"].depth.is_some());
    // The GPU workers run jobs at once, and the depth model batches their pictures.
    let concurrency = gpu["env"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["name"] == "IMAGINARIUM_CONCURRENCY");
    assert_eq!(concurrency.unwrap()["value"], "4");
    let Some(imaginarium_workers::guide::backends::DepthBackendConfig::Onnx(depth)) = &example.perception.depth else {
        panic!("an ONNX depth model")
    };
    assert_eq!(depth.max_batch, 4);
    let gpu_image = std::fs::read_to_string(deploy().join("Containerfile.gpu")).unwrap();
    assert!(gpu_image.contains("NVIDIA_DRIVER_CAPABILITIES=graphics,compute,utility"));
    assert!(gpu_image.contains("libonnxruntime") && gpu_image.contains("USER 10001"));
    let worker = &documents("k8s/worker.yaml");
    assert_eq!(
        worker[0]["spec"]["template"]["spec"]["containers"][0]["args"][0],
        "worker"
    );
    let api = &documents("k8s/api.yaml");
    assert_eq!(api[0]["spec"]["template"]["spec"]["containers"][0]["args"][0], "api");
    // The autoscaler watches the queues the workers consume (QueueConfig::default()).
    let queues: Vec<&str> = worker[1]["spec"]["triggers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["metadata"]["queueName"].as_str().unwrap())
        .collect();
    assert_eq!(queues, ["imaginarium.generate", "imaginarium.index"]);

    // Every setting in the ConfigMap and in imaginarium.env is read by the worker or the API.
    let known: BTreeSet<String> = env_vars("worker").union(&env_vars("api")).cloned().collect();
    let config = &documents("k8s/config.yaml")[0]["data"];
    let mut keys: Vec<String> = config.as_object().unwrap().keys().cloned().collect();
    let env_file = std::fs::read_to_string(deploy().join("imaginarium.env")).unwrap();
    let mut file_keys: Vec<String> = env_file
        .lines()
        .filter(|l| !l.starts_with('#') && l.contains('='))
        .map(|l| l.split('=').next().unwrap().to_owned())
        .collect();
    file_keys.sort();
    assert_eq!(
        file_keys, keys,
        "imaginarium.env and the ConfigMap hold the same settings"
    );
    keys.extend(["IMAGINARIUM_AMQP".to_string(), "IMAGINARIUM_API_TOKEN".to_string()]);
    for k in &keys {
        assert!(
            known.contains(k) || k == "IMAGINARIUM_API_TOKEN",
            "{k} is not read by `imaginarium worker` or `imaginarium api` (they read {known:?})"
        );
    }

    // Secrets only from the environment: no credentials in a manifest or in the settings file.
    for f in files.iter().chain(["imaginarium.env"].iter()) {
        let text = std::fs::read_to_string(deploy().join(f)).unwrap();
        assert!(!text.contains("guest:guest"), "{f}");
        assert!(!text.to_lowercase().contains("password:"), "{f}");
    }
}
