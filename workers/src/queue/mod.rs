//! Job queues. The decision of what happens to a message — done, retry later, or dead-letter with
//! its error — is made once, in [`decide`], and applied by each transport: RabbitMQ ([`amqp`]) for
//! clusters, an in-process queue ([`memory`]) for one machine. A message is acknowledged only after
//! its outcome (outputs written, or the retry / dead-letter copy confirmed by the broker) is durable.

pub mod amqp;
pub mod memory;

use imaginarium_shared::job::{Job, JobSpec, JobState};
use serde::{Deserialize, Serialize};

/// Queue names and retry policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QueueConfig {
    /// Prefix of every queue name (`<prefix>.generate`, `.index`, their `.retry` queues, `.dead`,
    /// `.events`).
    pub prefix: String,
    /// Unacknowledged messages a worker holds at once.
    pub prefetch: u16,
    /// Attempts before a failing job is dead-lettered.
    pub max_attempts: u32,
    /// Back-off before the first retry; doubles each attempt.
    pub backoff_ms: u64,
}

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            prefix: "imaginarium".into(),
            prefetch: 1,
            max_attempts: 3,
            backoff_ms: 1000,
        }
    }
}

impl QueueConfig {
    pub fn generate_queue(&self) -> String {
        format!("{}.generate", self.prefix)
    }
    pub fn index_queue(&self) -> String {
        format!("{}.index", self.prefix)
    }
    /// The queue a job belongs to, by kind.
    pub fn work_queue(&self, job: &Job) -> String {
        match job.spec {
            JobSpec::Generate { .. } => self.generate_queue(),
            JobSpec::IndexShard { .. } => self.index_queue(),
        }
    }
    /// Where a failed message of `work_queue` waits out a back-off of `delay_ms` before returning
    /// there. One queue per delay, with the delay as the queue's TTL: RabbitMQ expires messages
    /// only at the head of a queue, so in one shared queue a 1 s retry would wait behind a 60 s one.
    pub fn retry_queue(&self, work_queue: &str, delay_ms: u64) -> String {
        format!("{work_queue}.retry.{delay_ms}ms")
    }
    /// Every back-off a retry can wait, shortest first (one per attempt that can still retry).
    pub fn retry_delays(&self) -> Vec<u64> {
        let mut delays: Vec<u64> = (1..self.max_attempts.max(1)).map(|a| self.backoff(a)).collect();
        delays.dedup();
        delays
    }
    pub fn dead_queue(&self) -> String {
        format!("{}.dead", self.prefix)
    }
    /// Job state changes (done, retrying, failed) for the job API.
    pub fn events_queue(&self) -> String {
        format!("{}.events", self.prefix)
    }
    /// Every queue of this configuration.
    pub fn all_queues(&self) -> Vec<String> {
        let (g, i) = (self.generate_queue(), self.index_queue());
        let mut queues: Vec<String> = self
            .retry_delays()
            .into_iter()
            .flat_map(|d| [self.retry_queue(&g, d), self.retry_queue(&i, d)])
            .collect();
        queues.extend([g, i, self.dead_queue(), self.events_queue()]);
        queues
    }
    /// Wait before retry number `attempt` (1-based).
    pub fn backoff(&self, attempt: u32) -> u64 {
        self.backoff_ms
            .saturating_mul(1u64 << attempt.saturating_sub(1).min(16))
    }
}

/// A job's state change, published by workers after each message is settled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobEvent {
    pub job_id: String,
    /// Never [`JobState::Queued`]: only the API queues jobs.
    pub state: JobState,
    pub attempt: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl JobEvent {
    /// The event for an outcome; `None` when the message had no readable job id.
    pub fn from_outcome(body: &[u8], outcome: &Outcome) -> Option<JobEvent> {
        let job_id = serde_json::from_slice::<serde_json::Value>(body)
            .ok()?
            .get("job_id")?
            .as_str()?
            .to_owned();
        let (attempt, error) = match outcome {
            Outcome::Done { .. } => (0, None),
            Outcome::Retry { attempt, error, .. } | Outcome::Dead { attempt, error } => (*attempt, Some(error.clone())),
        };
        Some(JobEvent {
            job_id,
            state: outcome.state(),
            attempt,
            error,
        })
    }
}

/// Why a job failed, and whether trying again can help.
#[derive(Debug, Clone, PartialEq)]
pub struct JobFailure {
    pub message: String,
    /// Bad input that no retry can fix.
    pub permanent: bool,
}

impl JobFailure {
    pub fn retryable(message: impl Into<String>) -> Self {
        JobFailure {
            message: message.into(),
            permanent: false,
        }
    }
    pub fn permanent(message: impl Into<String>) -> Self {
        JobFailure {
            message: message.into(),
            permanent: true,
        }
    }
}

/// A job handler shared by worker threads.
pub type Handler = std::sync::Arc<dyn Fn(&Job) -> Result<(), JobFailure> + Send + Sync>;

/// What to do with one delivered message.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Done {
        job_id: String,
    },
    /// Publish again after `delay_ms` with this attempt number.
    Retry {
        attempt: u32,
        delay_ms: u64,
        error: String,
    },
    /// To the dead-letter queue, with the reason.
    Dead {
        attempt: u32,
        error: String,
    },
}

impl Outcome {
    /// The job's state once this outcome is applied.
    pub fn state(&self) -> JobState {
        match self {
            Outcome::Done { .. } => JobState::Done,
            Outcome::Retry { .. } => JobState::Retrying,
            Outcome::Dead { .. } => JobState::Failed,
        }
    }
}

/// Largest job message read; a job is a few hundred bytes.
pub const MAX_MESSAGE_BYTES: usize = 1 << 20;

/// Decodes and validates a message body.
pub fn decode(body: &[u8]) -> Result<Job, String> {
    if body.len() > MAX_MESSAGE_BYTES {
        return Err(format!(
            "malformed job message: {} bytes is more than the limit of {MAX_MESSAGE_BYTES}",
            body.len()
        ));
    }
    let job: Job = serde_json::from_slice(body).map_err(|e| format!("malformed job message: {e}"))?;
    job.validate().map_err(|e| format!("invalid job {}: {e}", job.job_id))?;
    Ok(job)
}

/// The one place that decides a message's fate. `attempt` is how many times it was tried before.
pub fn decide(
    body: &[u8],
    attempt: u32,
    config: &QueueConfig,
    handle: &dyn Fn(&Job) -> Result<(), JobFailure>,
) -> Outcome {
    let job = match decode(body) {
        Ok(job) => job,
        Err(error) => return Outcome::Dead { attempt, error },
    };
    match handle(&job) {
        Ok(()) => Outcome::Done { job_id: job.job_id },
        Err(f) if f.permanent => Outcome::Dead {
            attempt: attempt + 1,
            error: f.message,
        },
        Err(f) if attempt + 1 >= config.max_attempts => Outcome::Dead {
            attempt: attempt + 1,
            error: format!("failed {} times; last error: {}", attempt + 1, f.message),
        },
        Err(f) => Outcome::Retry {
            attempt: attempt + 1,
            delay_ms: config.backoff(attempt + 1),
            error: f.message,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str) -> Vec<u8> {
        format!(r#"{{"version":1,"job_id":"{id}","kind":"generate","prompt":"a bedroom","seed":1,"output":"scenes"}}"#)
            .into_bytes()
    }

    #[test]
    fn decisions() {
        let c = QueueConfig::default();
        assert_eq!(
            decide(&job("a"), 0, &c, &|_| Ok(())),
            Outcome::Done { job_id: "a".into() }
        );
        match decide(b"{not json", 0, &c, &|_| Ok(())) {
            Outcome::Dead { error, .. } => assert!(error.contains("malformed")),
            other => panic!("{other:?}"),
        }
        let huge = vec![b' '; MAX_MESSAGE_BYTES + 1];
        match decide(&huge, 0, &c, &|_| panic!("never run")) {
            Outcome::Dead { error, .. } => assert!(error.contains("more than the limit"), "{error}"),
            other => panic!("{other:?}"),
        }
        let fail = |_: &Job| Err(JobFailure::retryable("boom"));
        assert_eq!(
            decide(&job("b"), 0, &c, &fail),
            Outcome::Retry {
                attempt: 1,
                delay_ms: 1000,
                error: "boom".into()
            }
        );
        assert_eq!(
            decide(&job("b"), 1, &c, &fail),
            Outcome::Retry {
                attempt: 2,
                delay_ms: 2000,
                error: "boom".into()
            }
        );
        match decide(&job("b"), 2, &c, &fail) {
            Outcome::Dead { attempt: 3, error } => assert!(error.contains("failed 3 times") && error.contains("boom")),
            other => panic!("{other:?}"),
        }
        assert_eq!(c.retry_delays(), vec![1000, 2000], "one retry queue per back-off");
        assert_eq!(c.retry_queue("p.generate", 2000), "p.generate.retry.2000ms");
        let bad = |_: &Job| Err(JobFailure::permanent("no such asset"));
        assert!(matches!(
            decide(&job("c"), 0, &c, &bad),
            Outcome::Dead { attempt: 1, .. }
        ));
    }
}
