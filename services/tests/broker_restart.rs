//! The broker restarted in the middle of a run (`rabbitmqctl stop_app` / `start_app`, which drops
//! every connection): the worker reconnects and finishes, and nothing is lost or duplicated.
//! Its own test binary, because it takes the broker away from everything else for a while.

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;
use imaginarium_workers::queue::QueueConfig;
use imaginarium_workers::queue::amqp::Broker;

fn rabbitmqctl(action: &str) {
    let out = Command::new("rabbitmqctl")
        .arg(action)
        .output()
        .expect("rabbitmqctl (installed with rabbitmq-server by .ci/setup)");
    assert!(
        out.status.success(),
        "rabbitmqctl {action}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

async fn connect(config: &QueueConfig) -> Broker {
    for _ in 0..120 {
        if let Ok(b) = Broker::connect(BROKER, config.clone()).await {
            return b;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    panic!("the broker did not come back within 60 s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_reconnect_after_a_broker_restart() {
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    let config = QueueConfig {
        prefix: unique_prefix("restart"),
        ..Default::default()
    };
    let broker = connect(&config).await;
    let prompts = ["a bedroom", "an office", "a kitchen", "a living room"];
    let jobs: Vec<_> = (0..12)
        .map(|k| {
            let mut j = generate_job(&format!("restart-{k:02}"), prompts[k % 4], k as u64);
            j.options.size = Some(256);
            j
        })
        .collect();
    assert_eq!(broker.submit_many(&jobs, 100, &|_| {}).await.unwrap(), jobs.len());
    drop(broker);
    fixture();

    let log = tmp.path().join("worker.log");
    let worker = spawn_worker(&config.prefix, &dataset, &log, &[]);
    wait_for(300, "the first scenes", || !finished_scenes(&dataset).is_empty());
    rabbitmqctl("stop_app");
    let during = finished_scenes(&dataset).len();
    tokio::time::sleep(Duration::from_secs(2)).await;
    rabbitmqctl("start_app");
    let broker = connect(&config).await;

    wait_for(300, "every scene after the restart", || {
        finished_scenes(&dataset).len() == jobs.len()
    });
    assert_eq!(broker.message_count(&config.generate_queue()).await.unwrap(), 0);
    assert!(terminate(worker).success());
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains("reconnecting") || text.contains("retrying in"),
        "the worker saw the broker go away:\n{text}"
    );
    assert!(
        during < jobs.len(),
        "the restart happened mid-run ({during} scenes done before it)"
    );
    let ids: Vec<String> = jobs.iter().map(|j| j.job_id.clone()).collect();
    assert_eq!(finished_scenes(&dataset), ids);
    assert_eq!(compact_verify_and_read(&dataset, &ids), ids, "every scene exactly once");
    broker.delete_queues().await.unwrap();
}
