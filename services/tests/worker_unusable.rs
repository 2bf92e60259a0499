//! A worker whose catalog is corrupt does not crash-loop: it stays up, answers `/healthz`, reports
//! not ready on `/readyz`, fails the jobs it is given with the reason, and stops on SIGTERM.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;
use imaginarium_workers::queue::QueueConfig;
use imaginarium_workers::queue::amqp::{Broker, ERROR_HEADER};
use lapin::options::BasicGetOptions;
use lapin::types::AMQPValue;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_with_a_corrupt_catalog_fails_its_jobs_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let catalog = tmp.path().join("catalog");
    std::fs::create_dir_all(&catalog).unwrap();
    std::fs::write(catalog.join("assets.parquet"), b"this is not parquet").unwrap();
    let prefix = unique_prefix("unusable");
    let config = QueueConfig {
        prefix: prefix.clone(),
        ..Default::default()
    };
    let broker = Broker::connect(BROKER, config.clone())
        .await
        .expect("RabbitMQ on 127.0.0.1:5672");
    let port = free_port();
    let worker = Process::new(
        Command::new(exe())
            .args([
                "worker",
                "--amqp",
                BROKER,
                "--queue-prefix",
                &prefix,
                "--max-attempts",
                "1",
            ])
            .args(["--metrics-listen", &format!("127.0.0.1:{port}")])
            .arg("--dataset")
            .arg(tmp.path().join("dataset"))
            .arg("--catalog")
            .arg(&catalog)
            .arg("--index")
            .arg(tmp.path().join("index"))
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(tmp.path().join("worker.log")).unwrap())
            .spawn()
            .unwrap(),
    );
    wait_for(60, "the worker's probes", || {
        http(port, "GET", "/healthz", None, None).is_some()
    });
    let (status, body) = http(port, "GET", "/readyz", None, None).unwrap();
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("unusable"), "{body}");
    broker.submit(&generate_job("doomed", "a bedroom", 1)).await.unwrap();
    let mut error = String::new();
    for _ in 0..300 {
        if let Some(msg) = broker
            .channel
            .basic_get(config.dead_queue().as_str().into(), BasicGetOptions { no_ack: true })
            .await
            .unwrap()
        {
            if let Some(AMQPValue::LongString(s)) = msg
                .delivery
                .properties
                .headers()
                .as_ref()
                .and_then(|h| h.inner().get(ERROR_HEADER).cloned())
            {
                error = String::from_utf8_lossy(s.as_bytes()).to_string();
            }
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(error.contains("this worker cannot run jobs"), "{error:?}");
    assert!(error.contains("assets.parquet"), "the reason names the file: {error}");
    assert!(http(port, "GET", "/healthz", None, None).is_some(), "still up");
    assert!(terminate(worker).success());
    broker.delete_queues().await.unwrap();
}
