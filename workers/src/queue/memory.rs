//! The in-process queue for one machine: the same decisions as the broker, without one.

use std::collections::VecDeque;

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
    pub fn drain(&mut self, config: &QueueConfig, handle: &dyn Fn(&Job) -> Result<(), super::JobFailure>) {
        while let Some((body, attempt)) = self.pending.pop_front() {
            match decide(&body, attempt, config, handle) {
                Outcome::Done { job_id } => self.done.push(job_id),
                Outcome::Retry { attempt, .. } => self.pending.push_back((body, attempt)),
                Outcome::Dead { attempt, error } => self.dead.push(DeadLetter { body, attempt, error }),
            }
        }
    }
}
