//! Prometheus metrics of a worker (or of the job API): jobs by queue and outcome, time per job and
//! per pipeline stage. Exposed as text by whoever serves `/metrics`.

use std::collections::BTreeMap;
use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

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
    pub in_flight: Gauge,
    pub connected: Gauge,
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
        let (in_flight, connected) = (Gauge::default(), Gauge::default());
        let mut registry = Registry::with_prefix("imaginarium");
        registry.register(
            "jobs",
            "Messages handled, by queue and outcome (done, retried, dead)",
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
        registry.register("jobs_in_flight", "Messages being handled now", in_flight.clone());
        registry.register("broker_connected", "1 while connected to the broker", connected.clone());
        Metrics {
            registry,
            jobs,
            job_seconds,
            stage_seconds,
            in_flight,
            connected,
        }
    }

    pub fn observe_outcome(&self, queue: &str, outcome: &Outcome, took: Duration) {
        let name = match outcome {
            Outcome::Done { .. } => "done",
            Outcome::Retry { .. } => "retried",
            Outcome::Dead { .. } => "dead",
        };
        let labels = vec![
            ("queue".to_string(), queue.to_string()),
            ("outcome".to_string(), name.to_string()),
        ];
        self.jobs.get_or_create(&labels).inc();
        self.job_seconds
            .get_or_create(&vec![("queue".to_string(), queue.to_string())])
            .observe(took.as_secs_f64());
    }

    /// Stage timings in milliseconds, as a layout's provenance records them.
    pub fn observe_stages(&self, timings_ms: &BTreeMap<String, f64>) {
        for (stage, ms) in timings_ms {
            self.stage_seconds
                .get_or_create(&vec![("stage".to_string(), stage.clone())])
                .observe(ms / 1e3);
        }
    }

    /// How many messages of `queue` ended with `outcome` (`done`, `retried`, `dead`).
    pub fn count(&self, queue: &str, outcome: &str) -> u64 {
        let labels = vec![
            ("queue".to_string(), queue.to_string()),
            ("outcome".to_string(), outcome.to_string()),
        ];
        self.jobs.get_or_create(&labels).get()
    }

    /// The Prometheus text exposition.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = encode(&mut out, &self.registry);
        out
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
        m.observe_stages(&[("analysis".to_string(), 12.0)].into());
        let text = m.encode();
        assert!(
            text.contains(r#"imaginarium_jobs_total{queue="generate",outcome="done"} 1"#),
            "{text}"
        );
        assert!(
            text.contains(r#"imaginarium_stage_seconds_count{stage="analysis"} 1"#),
            "{text}"
        );
        assert_eq!(m.count("generate", "dead"), 1);
        assert_eq!(m.count("index", "done"), 0);
    }
}
