//! Chaos soak: generation jobs submitted through the job API to the real broker, two workers
//! SIGKILLed and restarted at random every few seconds, the broker restarted once and the API
//! SIGKILLed and restarted once. At the end every scene is in the dataset exactly once (folders and
//! compacted tables), `dataset verify --jobs` passes and the API reads every job as `done`.
//!
//! CI runs a short form (10 jobs). The long form of the reliability issue, 300 jobs:
//! `IMAGINARIUM_SOAK_JOBS=300 cargo test --release -p imaginarium-services --test chaos_soak -- --nocapture`
//! Its own test binary: it takes the broker away from everything else for a while.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use rand::{Rng, SeedableRng};
use serde_json::Value;

const TOKEN: &str = "soak-token-0123456789abcdef";

fn rabbitmqctl(action: &str) {
    let out = Command::new("rabbitmqctl").arg(action).output().expect("rabbitmqctl");
    assert!(
        out.status.success(),
        "rabbitmqctl {action}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Time until the next kill: a few seconds, at random (a worker needs about two to start).
fn pause(rng: &mut impl Rng) -> Duration {
    Duration::from_millis(rng.random_range(3000..7000))
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

#[test]
fn jobs_survive_killed_workers_a_broker_restart_and_an_api_restart() {
    let jobs_n = env_or("IMAGINARIUM_SOAK_JOBS", 10) as usize;
    let seed = env_or("IMAGINARIUM_SOAK_SEED", 7);
    let limit = Duration::from_secs(env_or("IMAGINARIUM_SOAK_LIMIT_SECS", 900));
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    let state = tmp.path().join("api-state");
    let prefix = unique_prefix("soak");
    let port = free_port();
    fixture();
    let api_log = tmp.path().join("api.log");
    let mut api = start_api(port, &prefix, TOKEN, &state, &dataset, None, &api_log);

    let prompts = ["a bedroom", "an office", "a kitchen", "a living room", "a dining room"];
    let jobs: Vec<_> = (0..jobs_n)
        .map(|k| generate_job(&format!("soak-{k:04}"), prompts[k % prompts.len()], k as u64))
        .collect();
    for batch in jobs.chunks(50) {
        let (status, body) = http(
            port,
            "POST",
            "/v1/jobs",
            Some(TOKEN),
            Some(&serde_json::to_string(batch).unwrap()),
        )
        .unwrap();
        assert_eq!(status, 202, "{body}");
    }
    let ids: Vec<String> = jobs.iter().map(|j| j.job_id.clone()).collect();

    let worker_log = |slot: usize, life: usize| tmp.path().join(format!("worker{slot}-{life}.log"));
    let mut lives = [0usize; 2];
    let mut workers: Vec<Process> = (0..2)
        .map(|slot| spawn_worker(&prefix, &dataset, &worker_log(slot, 0), &[]))
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut kills, mut broker_restarts, mut api_restarts) = (0usize, 0usize, 0usize);
    let start = Instant::now();
    let mut next_kill = start + pause(&mut rng);
    loop {
        let done = finished_scenes(&dataset).len();
        if done >= jobs_n {
            break;
        }
        assert!(
            start.elapsed() < limit,
            "{done} of {jobs_n} scenes after {:?} ({kills} kills)",
            start.elapsed()
        );
        if broker_restarts == 0 && done >= jobs_n / 3 {
            rabbitmqctl("stop_app");
            std::thread::sleep(Duration::from_secs(2));
            rabbitmqctl("start_app");
            broker_restarts += 1;
        }
        if api_restarts == 0 && done >= 2 * jobs_n / 3 {
            api.kill();
            api = start_api(port, &prefix, TOKEN, &state, &dataset, None, &api_log);
            api_restarts += 1;
        }
        if Instant::now() >= next_kill {
            let slot = rng.random_range(0..2);
            workers[slot].kill();
            kills += 1;
            lives[slot] += 1;
            workers[slot] = spawn_worker(&prefix, &dataset, &worker_log(slot, lives[slot]), &[]);
            next_kill = Instant::now() + pause(&mut rng);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let took = start.elapsed();
    // A worker respawned a moment ago may not have installed its SIGTERM handler yet.
    for (slot, w) in workers.into_iter().enumerate() {
        let log = worker_log(slot, lives[slot]);
        wait_for(120, "the last worker to start consuming", || {
            std::fs::read_to_string(&log).is_ok_and(|t| t.contains("consuming"))
        });
        let status = terminate(w);
        assert!(
            status.success(),
            "a worker stops cleanly on SIGTERM ({status}):\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }
    let found = finished_scenes(&dataset);
    let mut unique = found.clone();
    unique.dedup();
    let duplicates = found.len() - unique.len();
    let lost: Vec<&String> = ids.iter().filter(|id| !unique.contains(id)).collect();
    assert_eq!(found, ids, "every scene exactly once on disk");
    assert_eq!(compact_verify_and_read(&dataset, &ids), ids, "and in the tables");
    let temporaries: Vec<String> = std::fs::read_dir(dataset.join("scenes"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(
        temporaries.is_empty(),
        "compaction removed the killed attempts' folders: {temporaries:?}"
    );
    // Every job reads `done` in the API (from its events, or from its scene in the dataset).
    let not_done: Vec<String> = ids
        .iter()
        .filter(|id| {
            let (status, body) = http(port, "GET", &format!("/v1/jobs/{id}"), Some(TOKEN), None).unwrap();
            status != 200 || serde_json::from_str::<Value>(&body).unwrap()["state"] != "done"
        })
        .cloned()
        .collect();
    assert!(not_done.is_empty(), "jobs not done in the API: {not_done:?}");
    println!(
        "chaos soak: {jobs_n} jobs, {kills} worker kills, {broker_restarts} broker restart, {api_restarts} API restart, \
         {} scenes found, {duplicates} duplicates, {} lost, in {:.1} s",
        unique.len(),
        lost.len(),
        took.as_secs_f64()
    );
    assert!(kills >= 1, "the run was long enough to kill a worker");
    api.kill();
    // The queues of this run.
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let config = imaginarium_workers::queue::QueueConfig {
            prefix,
            ..Default::default()
        };
        if let Ok(b) = imaginarium_workers::queue::amqp::Broker::connect(BROKER, config).await {
            let _ = b.delete_queues().await;
        }
    });
}
