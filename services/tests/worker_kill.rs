//! A worker killed with SIGKILL in the middle of a job: the broker redelivers the job to another
//! worker, and the dataset ends with every scene exactly once (folders, compacted tables, pyarrow).
//! The surviving worker's Prometheus metrics count what it did; it stops cleanly on SIGTERM. An
//! index build killed half-way resumes from its checkpoint.

mod common;

use std::time::Duration;

use common::*;
use imaginarium_workers::queue::QueueConfig;
use imaginarium_workers::queue::amqp::Broker;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_worker_loses_nothing_and_duplicates_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    let prefix = unique_prefix("kill");
    let config = QueueConfig {
        prefix: prefix.clone(),
        ..Default::default()
    };
    let broker = Broker::connect(BROKER, config.clone())
        .await
        .expect("RabbitMQ on 127.0.0.1:5672 (.ci/run starts it)");
    let prompts = ["a bedroom", "an office", "a kitchen", "a living room"];
    let jobs: Vec<_> = (0..6)
        .map(|k| {
            let mut j = generate_job(&format!("kill-{k}"), prompts[k % 4], k as u64);
            // Bigger renders: a longer write phase to be killed in.
            j.options.size = Some(256);
            j
        })
        .collect();
    let n = jobs.len();
    assert_eq!(broker.submit_many(&jobs, 100, &|_| {}).await.unwrap(), n);
    fixture();

    // Worker A is killed while it writes a scene: its temporary scene folder exists.
    let mut a = spawn_worker(&prefix, &dataset, &tmp.path().join("a.log"), &[]);
    // `.JOB.tmp-PID-ATTEMPT`: each attempt's own temporary folder.
    let marker = format!(".tmp-{}-", a.id());
    let scenes = dataset.join("scenes");
    let deadline = std::time::Instant::now() + Duration::from_secs(300);
    let in_flight = loop {
        let found = std::fs::read_dir(&scenes).ok().and_then(|it| {
            it.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .find(|n| n.contains(&marker))
        });
        if let Some(name) = found {
            a.kill(); // SIGKILL
            break name;
        }
        assert!(std::time::Instant::now() < deadline, "worker A never started a job");
        std::thread::sleep(Duration::from_millis(2));
    };
    let job_in_flight = in_flight
        .trim_start_matches('.')
        .split(".tmp-")
        .next()
        .unwrap()
        .to_string();
    assert!(
        !scenes.join(&job_in_flight).join("layout.json").exists(),
        "A was killed in the middle of {job_in_flight}"
    );
    let done_by_a = finished_scenes(&dataset).len();

    let port = free_port();
    let b = spawn_worker(
        &prefix,
        &dataset,
        &tmp.path().join("b.log"),
        &["--metrics-listen", &format!("127.0.0.1:{port}")],
    );
    wait_for(300, "every scene", || finished_scenes(&dataset).len() == n);
    let waiting = broker.message_count(&config.generate_queue()).await.unwrap();
    assert_eq!(waiting, 0);
    // B counts a job once its outcome is settled, a moment after the scene lands.
    let done_by_b = |metrics: &str| -> f64 {
        metrics
            .lines()
            .find(|l| l.starts_with(r#"imaginarium_jobs_total{queue="generate",outcome="done"}"#))
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0)
    };
    let mut metrics = String::new();
    wait_for(30, "worker B's metrics to count its jobs", || {
        let (status, text) = http(port, "GET", "/metrics", None, None).expect("worker B serves metrics");
        assert_eq!(status, 200);
        metrics = text;
        done_by_b(&metrics) >= (n - done_by_a) as f64
    });
    assert!(metrics.contains("imaginarium_stage_seconds"), "{metrics}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(terminate(b).success(), "worker B stops cleanly on SIGTERM");

    let ids: Vec<String> = jobs.iter().map(|j| j.job_id.clone()).collect();
    assert_eq!(finished_scenes(&dataset), ids, "every scene exactly once on disk");
    assert_eq!(compact_verify_and_read(&dataset, &ids), ids, "and in the tables");
    assert!(
        !std::fs::read_dir(&scenes)
            .unwrap()
            .flatten()
            .any(|e| e.file_name().to_string_lossy().contains(".tmp-")),
        "the killed attempt's temporary folder was cleaned up"
    );
    broker.delete_queues().await.unwrap();
}

/// `imaginarium index` killed with SIGKILL half-way: started again, it renders only the assets it
/// had not finished (the rest come from its checkpoint) and writes the same feature store as an
/// uninterrupted build.
#[test]
fn a_killed_index_resumes_without_rendering_the_finished_assets_again() {
    let tmp = tempfile::tempdir().unwrap();
    let (catalog, _) = fixture();
    let index = |out: &std::path::Path| {
        let mut command = std::process::Command::new(exe());
        command
            .arg("index")
            .arg(&catalog)
            .arg("--out")
            .arg(out)
            .args(["--size", "48"])
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null());
        command
    };
    let resumed = tmp.path().join("resumed");
    let mut first = Process::new(index(&resumed).spawn().unwrap());
    let state = resumed.join(imaginarium_indexer::index::PARTIAL_DIR).join("state.json");
    wait_for(120, "the first checkpoint flush", || state.is_file());
    first.kill();
    assert!(
        !resumed.join("manifest.json").is_file(),
        "killed before the index was written"
    );

    let out = index(&resumed).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let count = |what: &str| -> usize {
        stdout
            .split(&format!(" {what}"))
            .next()
            .and_then(|s| s.rsplit(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no '{what}' count in: {stdout}"))
    };
    let (rendered, resumed_assets) = (count("rendered"), count("resumed"));
    assert!(resumed_assets >= 8, "at least one flushed part was resumed: {stdout}");
    assert_eq!(rendered + resumed_assets, 93, "{stdout}");
    assert!(
        !resumed.join(imaginarium_indexer::index::PARTIAL_DIR).exists(),
        "the checkpoint goes once the index is written"
    );

    let whole = tmp.path().join("whole");
    assert!(index(&whole).output().unwrap().status.success());
    let features = "features-classical.parquet";
    assert!(
        std::fs::read(resumed.join(features)).unwrap() == std::fs::read(whole.join(features)).unwrap(),
        "the resumed build's feature store is the uninterrupted one's"
    );
}
