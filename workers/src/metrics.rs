//! Prometheus metrics of a worker (or of the job API): jobs by queue and outcome, time per job,
//! per pipeline stage and per perception backend. Exposed as text by whoever serves `/metrics`.

use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use imaginarium_shared::job::JobState;
use imaginarium_shared::timings::{Stage, StageTimings};

use crate::queue::Outcome;

type Labels = Vec<(String, String)>;

/// 1 ms to about 65 s.
fn latency_histogram() -> Histogram {
    Histogram::new(exponential_buckets(0.001, 2.0, 17))
}

pub struct Metrics {
    registry: Registry,
    jobs: Family<Labels, Counter>,
    job_seconds: Family<Labels, Histogram, fn() -> Histogram>,
    stage_seconds: Family<Labels, Histogram, fn() -> Histogram>,
    backend_seconds: Family<Labels, Histogram, fn() -> Histogram>,
    pub in_flight: Gauge,
    pub connected: Gauge,
    /// 1 while the worker's catalog and index are usable (0: it fails every job with the reason).
    pub usable: Gauge,
    process: ProcessGauges,
}

/// The process's own figures, read from `/proc/self` at each scrape.
#[derive(Default)]
struct ProcessGauges {
    resident_bytes: Gauge,
    cpu_seconds: Gauge<f64, std::sync::atomic::AtomicU64>,
    open_fds: Gauge,
    threads: Gauge,
}

impl ProcessGauges {
    fn register(&self, registry: &mut Registry) {
        registry.register(
            "process_resident_memory_bytes",
            "Resident memory",
            self.resident_bytes.clone(),
        );
        registry.register(
            "process_cpu_seconds",
            "User and system CPU time",
            self.cpu_seconds.clone(),
        );
        registry.register("process_open_fds", "Open file descriptors", self.open_fds.clone());
        registry.register("process_threads", "Threads", self.threads.clone());
    }

    /// Linux only; elsewhere the gauges stay at 0.
    fn refresh(&self) {
        if let Ok(status) = std::fs::read_to_string("/proc/self/status") {
            let field = |name: &str| {
                status
                    .lines()
                    .find_map(|l| l.strip_prefix(name))
                    .and_then(|v| v.split_whitespace().next()?.parse::<i64>().ok())
            };
            if let Some(kib) = field("VmRSS:") {
                self.resident_bytes.set(kib * 1024);
            }
            if let Some(n) = field("Threads:") {
                self.threads.set(n);
            }
        }
        // Fields 14 and 15 of /proc/self/stat (after the parenthesised name) are utime and stime
        // in clock ticks, 100 per second on Linux.
        if let Ok(stat) = std::fs::read_to_string("/proc/self/stat")
            && let Some((_, rest)) = stat.rsplit_once(')')
        {
            let fields: Vec<&str> = rest.split_whitespace().collect();
            let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
            self.cpu_seconds.set((ticks(11) + ticks(12)) / 100.0);
        }
        if let Ok(fds) = std::fs::read_dir("/proc/self/fd") {
            self.open_fds.set(fds.count() as i64);
        }
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Metrics {
        let jobs = Family::<Labels, Counter>::default();
        let job_seconds = Family::<Labels, Histogram, fn() -> Histogram>::new_with_constructor(latency_histogram);
        let stage_seconds = Family::<Labels, Histogram, fn() -> Histogram>::new_with_constructor(latency_histogram);
        let backend_seconds = Family::<Labels, Histogram, fn() -> Histogram>::new_with_constructor(latency_histogram);
        let (in_flight, connected) = (Gauge::default(), Gauge::default());
        let mut registry = Registry::with_prefix("imaginarium");
        registry.register(
            "jobs",
            "Messages handled, by queue and the state they left the job in (done, retrying, failed)",
            jobs.clone(),
        );
        registry.register(
            "job_seconds",
            "Time to handle one message, outputs written",
            job_seconds.clone(),
        );
        registry.register(
            "stage_seconds",
            "Pipeline stage latencies, from each layout's provenance",
            stage_seconds.clone(),
        );
        registry.register(
            "backend_seconds",
            "Guide and perception backend latencies, by stage and backend (model file and hash, as provenance.backends names it)",
            backend_seconds.clone(),
        );
        registry.register("jobs_in_flight", "Messages being handled now", in_flight.clone());
        registry.register("broker_connected", "1 while connected to the broker", connected.clone());
        let usable = Gauge::default();
        usable.set(1);
        registry.register(
            "worker_usable",
            "1 while the catalog and index are usable",
            usable.clone(),
        );
        let build_info = Family::<Labels, Gauge>::default();
        build_info
            .get_or_create(&vec![
                ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                ("package".to_string(), env!("CARGO_PKG_NAME").to_string()),
            ])
            .set(1);
        registry.register("build_info", "The build: 1, labelled with its version", build_info);
        let process = ProcessGauges::default();
        process.register(&mut registry);
        Metrics {
            registry,
            jobs,
            job_seconds,
            stage_seconds,
            backend_seconds,
            in_flight,
            connected,
            usable,
            process,
        }
    }

    pub fn observe_outcome(&self, queue: &str, outcome: &Outcome, took: Duration) {
        let labels = vec![
            ("queue".to_string(), queue.to_string()),
            ("outcome".to_string(), outcome.state().name().to_string()),
        ];
        self.jobs.get_or_create(&labels).inc();
        self.job_seconds
            .get_or_create(&vec![("queue".to_string(), queue.to_string())])
            .observe(took.as_secs_f64());
    }

    /// Stage timings in milliseconds, as a layout's provenance records them.
    pub fn observe_stages(&self, timings: &StageTimings) {
        for (stage, ms) in timings.iter() {
            self.stage_seconds
                .get_or_create(&vec![("stage".to_string(), stage.name().to_string())])
                .observe(ms / 1e3);
        }
    }

    /// The guide and perception stages' times by the backend that ran them (`backends`: a
    /// layout's `provenance.backends`), so two profiles' models of one stage are told apart.
    pub fn observe_backends(&self, timings: &StageTimings, backends: &std::collections::BTreeMap<String, String>) {
        for (stage, ms) in timings.iter() {
            let Some(backend) = backend_key(stage).and_then(|k| backends.get(k)) else {
                continue;
            };
            self.backend_seconds
                .get_or_create(&vec![
                    ("stage".to_string(), stage.name().to_string()),
                    ("backend".to_string(), backend.clone()),
                ])
                .observe(ms / 1e3);
        }
    }

    /// How many messages of `queue` left their job in `state`.
    pub fn count(&self, queue: &str, state: JobState) -> u64 {
        let labels = vec![
            ("queue".to_string(), queue.to_string()),
            ("outcome".to_string(), state.name().to_string()),
        ];
        self.jobs.get_or_create(&labels).get()
    }

    /// The Prometheus text exposition.
    pub fn encode(&self) -> String {
        self.process.refresh();
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = encode(&mut out, &self.registry);
        out
    }
}

/// The key in `provenance.backends` of the backend a stage's time belongs to.
fn backend_key(stage: Stage) -> Option<&'static str> {
    match stage {
        Stage::Guide => Some("guide"),
        Stage::PerceptionDepth => Some("depth"),
        Stage::PerceptionSegmentation => Some("segmentation"),
        Stage::PerceptionLabels => Some("labels"),
        Stage::PerceptionRelations => Some("relations"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes_and_stages_appear_in_the_exposition() {
        let m = Metrics::new();
        m.observe_outcome(
            "generate",
            &Outcome::Done { job_id: "a".into() },
            Duration::from_millis(40),
        );
        m.observe_outcome(
            "generate",
            &Outcome::Dead {
                attempt: 1,
                error: "x".into(),
            },
            Duration::from_millis(1),
        );
        let mut timings = StageTimings::default();
        timings.insert_ms(Stage::Analysis, 12.0);
        timings.insert_ms(Stage::PerceptionDepth, 30.0);
        m.observe_stages(&timings);
        let backends = [
            ("depth", "onnx small.onnx blake3:ab12 on cpu"),
            ("segmentation", "files"),
        ]
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .into();
        m.observe_backends(&timings, &backends);
        let text = m.encode();
        assert!(text.contains("imaginarium_build_info{version="), "{text}");
        let rss_line = text
            .lines()
            .find(|l| l.starts_with("imaginarium_process_resident_memory_bytes "))
            .expect("resident memory exported");
        assert!(
            rss_line.split(' ').nth(1).unwrap().parse::<i64>().unwrap() > 1 << 20,
            "{rss_line}"
        );
        assert!(
            text.contains(r#"imaginarium_jobs_total{queue="generate",outcome="done"} 1"#),
            "{text}"
        );
        assert!(
            text.contains(r#"imaginarium_stage_seconds_count{stage="analysis"} 1"#),
            "{text}"
        );
        assert!(
            text.contains(
                r#"imaginarium_backend_seconds_count{stage="perception_depth",backend="onnx small.onnx blake3:ab12 on cpu"} 1"#
            ),
            "{text}"
        );
        // A stage with no backend of its own (analysis), or no time (segmentation), is not there.
        assert_eq!(text.matches("imaginarium_backend_seconds_count").count(), 1, "{text}");
        assert_eq!(m.count("generate", JobState::Failed), 1);
        assert_eq!(m.count("index", JobState::Done), 0);
    }
}
