//! RabbitMQ through lapin: durable queues, persistent messages, publisher confirms, manual acks
//! after the outcome is durable, prefetch, retries through a TTL queue per work queue that
//! dead-letters back to it, a dead-letter queue whose messages carry their error, and an events
//! queue of job state changes.

use std::sync::Arc;
use std::time::Instant;

use futures_lite::StreamExt;
use lapin::message::Delivery;
use lapin::options::{
    BasicAckOptions, BasicConsumeOptions, BasicPublishOptions, BasicQosOptions, ConfirmSelectOptions,
    QueueDeclareOptions, QueueDeleteOptions,
};
use lapin::types::{AMQPValue, FieldTable, LongString};
use lapin::{BasicProperties, Channel, Connection, ConnectionProperties};
use tokio::sync::watch;
use tokio::task::JoinSet;

use super::{Handler, JobEvent, Outcome, QueueConfig, decide};
use crate::metrics::Metrics;
use imaginarium_shared::job::{Job, JobState};

pub const ATTEMPT_HEADER: &str = "x-imaginarium-attempt";
pub const ERROR_HEADER: &str = "x-imaginarium-error";
/// Events kept when nobody consumes them (the job API does); older ones are dropped first.
const EVENTS_MAX_LENGTH: i64 = 100_000;

/// How the messages one `work` call handled ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkSummary {
    pub done: usize,
    pub retrying: usize,
    pub failed: usize,
    pub end: Option<WorkEnd>,
}

/// When a worker stops by itself, for batch runs (a Kubernetes Job, a KEDA ScaledJob): after a
/// number of messages, or once no message has come for a while. Neither set: it runs until shut
/// down.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WorkLimits {
    pub max_messages: Option<usize>,
    pub exit_when_idle: Option<std::time::Duration>,
    /// Jobs run at once (0 and 1: one at a time). While one job's layout is optimised, another's
    /// picture is perceived, and the pictures of several go through a batched model together.
    /// The broker hands out no more than the prefetch, so that must be at least this.
    pub concurrency: usize,
}

/// Why [`Broker::work`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkEnd {
    /// Shutdown was asked for.
    Shutdown,
    /// `max_messages` were handled.
    MaxMessages,
    /// No message came for `exit_when_idle`.
    Idle,
    /// The broker cancelled the consumers.
    Cancelled,
}

impl WorkSummary {
    fn count(&mut self, outcome: &Outcome) {
        match outcome.state() {
            JobState::Done => self.done += 1,
            JobState::Retrying => self.retrying += 1,
            JobState::Failed | JobState::Queued => self.failed += 1,
        }
    }

    pub fn total(&self) -> usize {
        self.done + self.retrying + self.failed
    }
}

#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    #[error("broker {uri}: {source}")]
    Connect {
        uri: String,
        #[source]
        source: lapin::Error,
    },
    #[error("broker: {0}")]
    Amqp(#[from] lapin::Error),
    #[error("publish of {what} was not confirmed by the broker")]
    NotConfirmed { what: String },
    /// A job's task ended without an outcome; its message, never acknowledged, comes back.
    #[error("a job's task was lost: {0}")]
    TaskLost(String),
}

/// The attempt a delivery is (0 for a first delivery), from its header.
fn attempt_of(delivery: &Delivery) -> u32 {
    delivery
        .properties
        .headers()
        .as_ref()
        .and_then(|h| h.inner().get(ATTEMPT_HEADER).cloned())
        .and_then(|v| {
            if let AMQPValue::LongLongInt(n) = v {
                u32::try_from(n).ok()
            } else {
                None
            }
        })
        .unwrap_or(0)
}

/// The broker URL without its password, for messages and logs.
pub fn redact(uri: &str) -> String {
    match (uri.find("://"), uri.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let user_info = &uri[scheme + 3..at];
            let user = user_info.split(':').next().unwrap_or("");
            format!("{}{user}:***{}", &uri[..scheme + 3], &uri[at..])
        }
        _ => uri.to_owned(),
    }
}

/// A connected channel with publisher confirms on and the topology declared.
pub struct Broker {
    pub connection: Connection,
    pub channel: Channel,
    pub config: QueueConfig,
}

fn persistent() -> BasicProperties {
    BasicProperties::default()
        .with_delivery_mode(2)
        .with_content_type("application/json".into())
}

impl Broker {
    pub async fn connect(uri: &str, config: QueueConfig) -> Result<Broker, QueueError> {
        let connection = Connection::connect(
            uri,
            ConnectionProperties::default().with_connection_name("imaginarium".into()),
        )
        .await
        .map_err(|source| QueueError::Connect {
            uri: uri.to_owned(),
            source,
        })?;
        let channel = connection.create_channel().await?;
        channel.confirm_select(ConfirmSelectOptions::default()).await?;
        channel.basic_qos(config.prefetch, BasicQosOptions::default()).await?;
        let broker = Broker {
            connection,
            channel,
            config,
        };
        broker.declare().await?;
        Ok(broker)
    }

    /// Work queues, their retry queues (one per back-off; expired messages return to the work queue), the
    /// dead-letter queue and the events queue (bounded: old events are dropped first), all durable.
    async fn declare(&self) -> Result<(), QueueError> {
        let c = &self.config;
        for q in [c.generate_queue(), c.index_queue(), c.dead_queue()] {
            self.channel
                .queue_declare(q.as_str().into(), QueueDeclareOptions::durable(), FieldTable::default())
                .await?;
        }
        let mut events_args = FieldTable::default();
        events_args.insert("x-max-length".into(), AMQPValue::LongLongInt(EVENTS_MAX_LENGTH));
        self.channel
            .queue_declare(
                c.events_queue().as_str().into(),
                QueueDeclareOptions::durable(),
                events_args,
            )
            .await?;
        for work in [c.generate_queue(), c.index_queue()] {
            for delay_ms in c.retry_delays() {
                let mut retry_args = FieldTable::default();
                retry_args.insert(
                    "x-dead-letter-exchange".into(),
                    AMQPValue::LongString(LongString::from("")),
                );
                retry_args.insert(
                    "x-dead-letter-routing-key".into(),
                    AMQPValue::LongString(LongString::from(work.as_str())),
                );
                retry_args.insert(
                    "x-message-ttl".into(),
                    AMQPValue::LongLongInt(i64::try_from(delay_ms).unwrap_or(i64::MAX)),
                );
                self.channel
                    .queue_declare(
                        c.retry_queue(&work, delay_ms).as_str().into(),
                        QueueDeclareOptions::durable(),
                        retry_args,
                    )
                    .await?;
            }
        }
        Ok(())
    }

    /// Publishes persistently and waits for the broker's confirm.
    pub async fn publish(&self, queue: &str, body: &[u8], properties: BasicProperties) -> Result<(), QueueError> {
        let confirm = self
            .channel
            .basic_publish(
                "".into(),
                queue.into(),
                BasicPublishOptions::default(),
                body,
                properties,
            )
            .await?
            .await?;
        if confirm.is_nack() {
            return Err(QueueError::NotConfirmed {
                what: format!("a message to {queue}"),
            });
        }
        Ok(())
    }

    /// Publishes many jobs, each to its kind's queue, with confirms pipelined: every publish is sent, then the confirms are
    /// awaited in windows of `window`, so throughput is not bound by one round trip per job.
    /// Returns how many were confirmed; a nack is an error naming the job.
    pub async fn submit_many(
        &self,
        jobs: &[Job],
        window: usize,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<usize, QueueError> {
        let mut confirmed = 0;
        for chunk in jobs.chunks(window.max(1)) {
            let mut pending = Vec::with_capacity(chunk.len());
            for job in chunk {
                let body = serde_json::to_vec(job).unwrap_or_default();
                let confirm = self
                    .channel
                    .basic_publish(
                        "".into(),
                        self.config.work_queue(job).as_str().into(),
                        BasicPublishOptions::default(),
                        &body,
                        persistent(),
                    )
                    .await?;
                pending.push((job.job_id.clone(), confirm));
            }
            for (id, confirm) in pending {
                if confirm.await?.is_nack() {
                    return Err(QueueError::NotConfirmed {
                        what: format!("job {id}"),
                    });
                }
                confirmed += 1;
            }
            progress(confirmed);
        }
        Ok(confirmed)
    }

    pub async fn submit(&self, job: &Job) -> Result<(), QueueError> {
        let body = serde_json::to_vec(job).unwrap_or_default();
        self.publish(&self.config.work_queue(job), &body, persistent()).await
    }

    /// Applies an outcome of a message from `queue`; the caller acks only after this returns Ok.
    async fn settle(&self, queue: &str, body: &[u8], outcome: &Outcome) -> Result<(), QueueError> {
        let headers = |attempt: u32, error: &str| {
            let mut h = FieldTable::default();
            h.insert(ATTEMPT_HEADER.into(), AMQPValue::LongLongInt(i64::from(attempt)));
            h.insert(ERROR_HEADER.into(), AMQPValue::LongString(LongString::from(error)));
            h
        };
        match outcome {
            Outcome::Done { .. } => Ok(()),
            Outcome::Retry {
                attempt,
                delay_ms,
                error,
            } => {
                // The delay is the retry queue's own TTL ([`QueueConfig::retry_delays`] holds
                // every delay `decide` can choose, and `declare` made a queue for each).
                let props = persistent().with_headers(headers(*attempt, error));
                self.publish(&self.config.retry_queue(queue, *delay_ms), body, props)
                    .await
            }
            Outcome::Dead { attempt, error } => {
                self.publish(
                    &self.config.dead_queue(),
                    body,
                    persistent().with_headers(headers(*attempt, error)),
                )
                .await
            }
        }
    }

    /// Consumes both work queues until `shutdown` turns true (or a [`WorkLimits`] is reached):
    /// each message is decided, its outcome made durable, its event published, then it is
    /// acknowledged. A job in flight at shutdown is finished first.
    pub async fn work(
        &self,
        consumer_tag: &str,
        handle: Handler,
        mut shutdown: watch::Receiver<bool>,
        metrics: Option<Arc<Metrics>>,
        limits: WorkLimits,
    ) -> Result<WorkSummary, QueueError> {
        let consume = |queue: String| {
            let tag = format!("{consumer_tag}-{queue}");
            async move {
                let consumer = self
                    .channel
                    .basic_consume(
                        queue.as_str().into(),
                        tag.as_str().into(),
                        BasicConsumeOptions::default(),
                        FieldTable::default(),
                    )
                    .await?;
                Ok::<_, QueueError>(consumer.map(move |d| (queue.clone(), d)))
            }
        };
        let generate = consume(self.config.generate_queue()).await?;
        let index = consume(self.config.index_queue()).await?;
        let mut deliveries = generate.or(index);
        if let Some(m) = &metrics {
            m.connected.set(1);
        }
        let mut summary = WorkSummary::default();
        let idle = limits.exit_when_idle.unwrap_or(std::time::Duration::MAX);
        let at_once = limits.concurrency.max(1);
        let mut running: JoinSet<(String, Delivery, Outcome, Instant)> = JoinSet::new();
        // Whether new deliveries are taken; once not, the jobs in flight finish and the loop ends.
        let mut taking = true;
        loop {
            if taking
                && limits
                    .max_messages
                    .is_some_and(|n| summary.total() + running.len() >= n)
            {
                summary.end = Some(WorkEnd::MaxMessages);
                taking = false;
            }
            if !taking && running.is_empty() {
                break;
            }
            tokio::select! {
                next = deliveries.next(), if taking && running.len() < at_once => {
                    let Some((queue, delivery)) = next else {
                        summary.end.get_or_insert(WorkEnd::Cancelled);
                        taking = false;
                        continue;
                    };
                    let delivery = delivery?;
                    if let Some(m) = &metrics {
                        m.in_flight.inc();
                    }
                    let (config, h) = (self.config.clone(), Arc::clone(&handle));
                    running.spawn(async move {
                        let start = Instant::now();
                        let attempt = attempt_of(&delivery);
                        let body = delivery.data.clone();
                        let backoff = config.backoff(attempt + 1);
                        let outcome = tokio::task::spawn_blocking(move || decide(&body, attempt, &config, h.as_ref()))
                            .await
                            .unwrap_or_else(|e| Outcome::Retry {
                                attempt: attempt + 1,
                                delay_ms: backoff,
                                error: format!("worker task failed: {e}"),
                            });
                        (queue, delivery, outcome, start)
                    });
                }
                finished = running.join_next(), if !running.is_empty() => {
                    let Some(finished) = finished else { continue };
                    let (queue, delivery, outcome, start) =
                        finished.map_err(|e| QueueError::TaskLost(e.to_string()))?;
                    if let Some(m) = &metrics {
                        m.in_flight.dec();
                        m.observe_outcome(queue.rsplit('.').next().unwrap_or(&queue), &outcome, start.elapsed());
                    }
                    self.settle(&queue, &delivery.data, &outcome).await?;
                    if let Some(event) = JobEvent::from_outcome(&delivery.data, &outcome) {
                        self.publish_event(&event).await?;
                    }
                    delivery.ack(BasicAckOptions::default()).await?;
                    summary.count(&outcome);
                }
                _ = shutdown.changed(), if taking => {
                    summary.end = Some(WorkEnd::Shutdown);
                    taking = false;
                }
                _ = tokio::time::sleep(idle), if taking && running.is_empty() => {
                    summary.end = Some(WorkEnd::Idle);
                    taking = false;
                }
            }
            if taking && *shutdown.borrow() {
                summary.end = Some(WorkEnd::Shutdown);
                taking = false;
            }
        }
        if let Some(m) = &metrics {
            m.connected.set(0);
        }
        Ok(summary)
    }

    /// Sends a job event without waiting for its confirm: events are advisory (the dataset and the
    /// dead-letter queue are the truth), so the job's ack does not wait on them; a nack is logged.
    async fn publish_event(&self, event: &JobEvent) -> Result<(), QueueError> {
        let body = serde_json::to_vec(event).unwrap_or_default();
        let confirm = self
            .channel
            .basic_publish(
                "".into(),
                self.config.events_queue().as_str().into(),
                BasicPublishOptions::default(),
                &body,
                persistent(),
            )
            .await?;
        let job_id = event.job_id.clone();
        tokio::spawn(async move {
            match confirm.await {
                Ok(c) if c.is_nack() => tracing::warn!(job = %job_id, "job event not confirmed by the broker"),
                Err(e) => tracing::warn!(job = %job_id, "job event lost: {e}"),
                Ok(_) => {}
            }
        });
        Ok(())
    }

    /// Messages waiting in a queue (it must exist).
    pub async fn message_count(&self, queue: &str) -> Result<u32, QueueError> {
        let options = QueueDeclareOptions {
            passive: true,
            ..Default::default()
        };
        Ok(self
            .channel
            .queue_declare(queue.into(), options, FieldTable::default())
            .await?
            .message_count())
    }

    /// Removes this configuration's queues (tests and tear-down).
    pub async fn delete_queues(&self) -> Result<(), QueueError> {
        for q in self.config.all_queues() {
            self.channel
                .queue_delete(q.as_str().into(), QueueDeleteOptions::default())
                .await?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn passwords_never_reach_messages() {
        assert_eq!(
            super::redact("amqp://bob:s3cret@host:5672/%2f"),
            "amqp://bob:***@host:5672/%2f"
        );
        assert_eq!(super::redact("amqp://host:5672"), "amqp://host:5672");
    }
}
