//! The queue against the real broker on 127.0.0.1:5672 (started by .ci/run): every good job is
//! done once, a failing job is retried with back-off and dead-lettered with its error after the
//! configured attempts, a malformed message is dead-lettered at once, and the others are unaffected.

use imaginarium_tests::fixtures;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use imaginarium_shared::job::{JOB_SCHEMA_VERSION, Job, JobSpec};
use imaginarium_workers::queue::amqp::{Broker, ERROR_HEADER, WorkLimits};
use imaginarium_workers::queue::memory::MemoryQueue;
use imaginarium_workers::queue::{JobFailure, QueueConfig};
use lapin::options::BasicGetOptions;
use lapin::types::AMQPValue;

const BROKER: &str = "amqp://guest:guest@127.0.0.1:5672/%2f";

fn job(id: &str, prompt: &str) -> Job {
    Job {
        version: JOB_SCHEMA_VERSION,
        job_id: id.into(),
        spec: JobSpec::Generate {
            prompt: Some(prompt.into()),
            guide_image: None,
        },
        seed: 1,
        options: Default::default(),
        output: "scenes".into(),
    }
}

fn handler(seen: Arc<Mutex<Vec<String>>>) -> imaginarium_workers::queue::Handler {
    Arc::new(move |j: &Job| {
        let JobSpec::Generate { prompt: Some(p), .. } = &j.spec else {
            return Err(JobFailure::permanent("not a generate job"));
        };
        match p.as_str() {
            "always fails" => Err(JobFailure::retryable("the renderer fell over")),
            "bad input" => Err(JobFailure::permanent("asset 'unicorn' is not in the library")),
            _ => {
                seen.lock().unwrap().push(j.job_id.clone());
                Ok(())
            }
        }
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_retries_and_dead_letters_through_rabbitmq() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let prefix = format!("imaginarium-test-{}-{nanos}", std::process::id());
    let config = QueueConfig {
        prefix,
        prefetch: 4,
        max_attempts: 3,
        backoff_ms: 50,
    };
    let broker = Broker::connect(BROKER, config.clone())
        .await
        .expect("RabbitMQ on 127.0.0.1:5672 (.ci/run starts it)");
    let good: Vec<Job> = (0..20).map(|i| job(&format!("job-{i:02}"), "a bedroom")).collect();
    assert_eq!(broker.submit_many(&good, 7, &|_| {}).await.unwrap(), 20);
    broker.submit(&job("flaky", "always fails")).await.unwrap();
    broker.submit(&job("hopeless", "bad input")).await.unwrap();
    broker
        .publish(
            &config.generate_queue(),
            b"{\"version\": 1, \"job_id\": ",
            Default::default(),
        )
        .await
        .unwrap();

    let seen = Arc::new(Mutex::new(Vec::new()));
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let worker = {
        let broker = Broker::connect(BROKER, config.clone()).await.unwrap();
        let h = handler(Arc::clone(&seen));
        tokio::spawn(async move { broker.work("test-worker", h, stopped, None, Default::default()).await })
    };
    // 20 done + malformed + permanent + 3 attempts of the flaky job.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let dead = broker.message_count(&config.dead_queue()).await.unwrap();
        if dead >= 3 && seen.lock().unwrap().len() >= 20 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "timed out: {} done, {} dead",
            seen.lock().unwrap().len(),
            dead
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    stop.send(true).unwrap();
    let summary = worker.await.unwrap().unwrap();
    let done: Vec<String> = seen.lock().unwrap().clone();
    let mut unique = done.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), 20, "every good job once");
    assert_eq!(done.len(), 20, "and no good job twice");
    assert_eq!(summary.retrying, 2, "{summary:?}");
    assert_eq!(summary.done, 20, "{summary:?}");

    let mut errors = BTreeMap::new();
    while let Some(msg) = broker
        .channel
        .basic_get(config.dead_queue().as_str().into(), BasicGetOptions { no_ack: true })
        .await
        .unwrap()
    {
        let error = msg
            .delivery
            .properties
            .headers()
            .as_ref()
            .and_then(|h| h.inner().get(ERROR_HEADER).cloned());
        let error = match error {
            Some(AMQPValue::LongString(s)) => String::from_utf8_lossy(s.as_bytes()).to_string(),
            other => format!("{other:?}"),
        };
        let body = String::from_utf8_lossy(&msg.delivery.data).to_string();
        errors.insert(body.chars().take(60).collect::<String>(), error);
    }
    assert_eq!(errors.len(), 3, "{errors:#?}");
    assert!(
        errors.values().any(|e| e.contains("malformed job message")),
        "{errors:#?}"
    );
    assert!(
        errors
            .values()
            .any(|e| e.contains("failed 3 times") && e.contains("renderer fell over")),
        "{errors:#?}"
    );
    assert!(errors.values().any(|e| e.contains("unicorn")), "{errors:#?}");
    broker.delete_queues().await.unwrap();
}

#[test]
fn memory_queue_makes_the_same_decisions() {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let h = handler(Arc::clone(&seen));
    let mut q = MemoryQueue::default();
    for i in 0..5 {
        q.push(serde_json::to_vec(&job(&format!("m{i}"), "a room")).unwrap());
    }
    q.push(serde_json::to_vec(&job("flaky", "always fails")).unwrap());
    q.push(b"garbage".to_vec());
    q.drain(&QueueConfig::default(), h.as_ref());
    assert_eq!(q.done.len(), 5);
    assert_eq!(q.dead.len(), 2);
    assert!(
        q.dead
            .iter()
            .any(|d| d.attempt == 3 && d.error.contains("failed 3 times"))
    );
}

/// Layouts without their wall-clock timings, which differ run to run.
fn layouts(dir: &std::path::Path) -> BTreeMap<String, serde_json::Value> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(e.path().join("layout.json")).unwrap()).unwrap();
        v["provenance"]["stage_timings_ms"] = serde_json::Value::Null;
        out.insert(e.file_name().to_string_lossy().to_string(), v);
    }
    out
}

/// The compacted tables, without wall-clock timings.
fn tables(root: &std::path::Path) -> (Vec<String>, Vec<String>) {
    use imaginarium_shared::dataset::{objects_from_batch, scenes_from_batch};
    let report = imaginarium_workers::dataset::compact::compact(root).unwrap();
    assert_eq!(report.rebuilt_from_folders, 0, "every row came from a part: {report:?}");
    let read = |name: &str| imaginarium_indexer::store::read_parquet(&root.join(name)).unwrap();
    let scenes = read("scenes.parquet")
        .iter()
        .flat_map(|b| scenes_from_batch(b).unwrap())
        .map(|mut s| {
            s.total_ms = 0.0;
            format!("{s:?}")
        })
        .collect();
    let objects = read("objects.parquet")
        .iter()
        .flat_map(|b| objects_from_batch(b).unwrap())
        .map(|o| format!("{o:?}"))
        .collect();
    (scenes, objects)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_process_run_and_broker_worker_write_identical_datasets() {
    use imaginarium_workers::runner::JobRunner;
    let tmp = tempfile::tempdir().unwrap();
    let (cat, index) = fixtures::builtin_index(tmp.path(), 64);
    let jobs: Vec<Job> = (0..3)
        .map(|k| Job {
            seed: k,
            ..job(
                &format!("scene-{k}"),
                ["a bedroom", "an office", "a kitchen"][k as usize],
            )
        })
        .collect();

    // In process.
    let mut runner = JobRunner::new(&cat, &index, &tmp.path().join("run"), Default::default()).unwrap();
    runner.size = 128;
    let run_parts = Arc::clone(&runner.parts);
    let handler = runner.into_handler();
    let mut q = MemoryQueue::default();
    for j in &jobs {
        q.push(serde_json::to_vec(j).unwrap());
    }
    q.drain(&QueueConfig::default(), handler.as_ref());
    assert_eq!(q.done.len(), 3, "{:?}", q.dead);
    run_parts.flush().unwrap();

    // Through the broker, each job delivered twice: the second delivery finds its scene and skips,
    // or, running beside the first, loses the race to it and keeps its folder.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let config = QueueConfig {
        prefix: format!("imaginarium-test-ds-{}-{nanos}", std::process::id()),
        ..Default::default()
    };
    let broker = Broker::connect(BROKER, config.clone())
        .await
        .expect("RabbitMQ on 127.0.0.1:5672");
    for j in jobs.iter().chain(jobs.iter()) {
        broker.submit(j).await.unwrap();
    }
    let mut runner = JobRunner::new(&cat, &index, &tmp.path().join("worker"), Default::default()).unwrap();
    runner.size = 128;
    let worker_parts = Arc::clone(&runner.parts);
    let handler = runner.into_handler();
    let (stop, stopped) = tokio::sync::watch::channel(false);
    // Three jobs at once, so both deliveries of a job may run side by side in one process.
    let consumer = Broker::connect(
        BROKER,
        QueueConfig {
            prefetch: 3,
            ..config.clone()
        },
    )
    .await
    .unwrap();
    let limits = WorkLimits {
        concurrency: 3,
        ..Default::default()
    };
    let work = tokio::spawn(async move { consumer.work("ds-worker", handler, stopped, None, limits).await });
    let scenes = tmp.path().join("worker/scenes");
    let writer = imaginarium_workers::dataset::DatasetWriter::new(tmp.path().join("worker"));
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let waiting = broker.message_count(&config.generate_queue()).await.unwrap();
        let written = writer.completed("scenes").unwrap();
        if written == 3 && waiting == 0 {
            break;
        }
        assert!(Instant::now() < deadline, "timed out with {written} scenes");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    stop.send(true).unwrap();
    let summary = work.await.unwrap().unwrap();
    assert_eq!(
        summary.done, 6,
        "both deliveries of every job acknowledged: {summary:?}"
    );
    worker_parts.flush().unwrap();
    assert_eq!(
        layouts(&tmp.path().join("run/scenes")),
        layouts(&scenes),
        "same jobs, same seeds, same layouts"
    );
    assert_eq!(
        tables(&tmp.path().join("run")),
        tables(&tmp.path().join("worker")),
        "and the same dataset tables"
    );
    broker.delete_queues().await.unwrap();
}

/// RabbitMQ expires messages only at the head of a queue: with one shared retry queue a 1 s retry
/// waited behind a 64 s one. Each back-off has its own queue now, so it does not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_retry_is_not_held_up_by_a_long_one() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let config = QueueConfig {
        prefix: format!("imaginarium-test-retry-{}-{nanos}", std::process::id()),
        prefetch: 1,
        max_attempts: 8,
        backoff_ms: 1000,
    };
    assert_eq!(config.retry_delays(), vec![1000, 2000, 4000, 8000, 16000, 32000, 64000]);
    let broker = Broker::connect(BROKER, config.clone())
        .await
        .expect("RabbitMQ on 127.0.0.1:5672");
    // A job already waiting out the longest back-off, ahead of everything else.
    let parked = serde_json::to_vec(&job("parked", "a bedroom")).unwrap();
    let long_queue = config.retry_queue(&config.generate_queue(), 64000);
    broker
        .publish(
            &long_queue,
            &parked,
            lapin::BasicProperties::default().with_delivery_mode(2),
        )
        .await
        .unwrap();
    // Then a job that fails once and succeeds on its retry (back-off 1 s).
    broker.submit(&job("flaky-once", "fails once")).await.unwrap();
    let tries = Arc::new(Mutex::new(BTreeMap::<String, u32>::new()));
    let handle: imaginarium_workers::queue::Handler = {
        let tries = Arc::clone(&tries);
        Arc::new(move |j: &Job| {
            let mut t = tries.lock().unwrap();
            let n = t.entry(j.job_id.clone()).or_default();
            *n += 1;
            if j.job_id == "flaky-once" && *n == 1 {
                Err(JobFailure::retryable("transient"))
            } else {
                Ok(())
            }
        })
    };
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let worker = {
        let broker = Broker::connect(BROKER, config.clone()).await.unwrap();
        tokio::spawn(async move {
            broker
                .work("retry-worker", handle, stopped, None, Default::default())
                .await
        })
    };
    let start = Instant::now();
    while tries.lock().unwrap().get("flaky-once").copied().unwrap_or(0) < 2 {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the 1 s retry waited {:?} (behind the 64 s one?)",
            start.elapsed()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let waited = start.elapsed();
    assert!(
        waited >= Duration::from_millis(900),
        "the back-off was kept: {waited:?}"
    );
    assert!(
        !tries.lock().unwrap().contains_key("parked"),
        "the 64 s retry is still waiting"
    );
    assert_eq!(broker.message_count(&long_queue).await.unwrap(), 1);
    stop.send(true).unwrap();
    worker.await.unwrap().unwrap();
    broker.delete_queues().await.unwrap();
}
