//! The in-process queue for one machine: the same decisions as the broker, without one.

use std::collections::VecDeque;
use std::sync::Mutex;

use super::{Outcome, QueueConfig, decide};
use imaginarium_shared::job::Job;

/// A dead-lettered message and its reason.
#[derive(Debug, Clone)]
pub struct DeadLetter {
    pub body: Vec<u8>,
    pub attempt: u32,
    pub error: String,
}

#[derive(Default)]
pub struct MemoryQueue {
    pending: VecDeque<(Vec<u8>, u32)>,
    pub dead: Vec<DeadLetter>,
    pub done: Vec<String>,
}

impl MemoryQueue {
    pub fn push(&mut self, body: Vec<u8>) {
        self.pending.push_back((body, 0));
    }

    /// Runs every message to completion (retries go to the back of the queue; back-off is not
    /// slept, since nothing else competes for the machine).
    pub fn drain(&mut self, config: &QueueConfig, handle: &(dyn Fn(&Job) -> Result<(), super::JobFailure> + Sync)) {
        self.drain_at_once(config, handle, 1);
    }

    /// [`MemoryQueue::drain`] with up to `at_once` jobs running at a time, each on its own thread.
    /// A thread that finds the queue empty stops; one whose job is retried runs the retry itself,
    /// so no message is left behind.
    pub fn drain_at_once(
        &mut self,
        config: &QueueConfig,
        handle: &(dyn Fn(&Job) -> Result<(), super::JobFailure> + Sync),
        at_once: usize,
    ) {
        let shared = Mutex::new(std::mem::take(self));
        let work = || {
            loop {
                let Some((body, attempt)) = shared.lock().ok().and_then(|mut q| q.pending.pop_front()) else {
                    return;
                };
                let outcome = decide(&body, attempt, config, handle);
                let Ok(mut q) = shared.lock() else { return };
                match outcome {
                    Outcome::Done { job_id } => q.done.push(job_id),
                    Outcome::Retry { attempt, .. } => q.pending.push_back((body, attempt)),
                    Outcome::Dead { attempt, error } => q.dead.push(DeadLetter { body, attempt, error }),
                }
            }
        };
        std::thread::scope(|scope| {
            for _ in 1..at_once.max(1) {
                scope.spawn(work);
            }
            work();
        });
        *self = shared.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    }
}
