//! Dynamic batching: the pictures that jobs running at once send to one model, run together.
//!
//! One thread per batched model takes the first waiting request, then every request already
//! waiting or arriving within `batch_wait_ms`, up to `max_batch`, and runs them as one tensor
//! (requests whose tensors differ in shape run as separate groups). Under light load a picture
//! runs alone and at once (with the default wait of 0); under load the model's own queue forms
//! the batches, as an inference server's dynamic batcher does. Each caller gets its own picture's
//! outputs back, with a batch axis of 1, exactly as from an unbatched run.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ndarray::{Array4, Axis};

use super::onnx_model::{Tensor, run_session};
use crate::{PipelineError, Result};

/// Largest batch a configuration may ask for.
pub const MAX_BATCH: u32 = 256;
/// Longest a first request may wait for company.
pub const MAX_BATCH_WAIT_MS: u32 = 1000;

/// How a model gathers pictures: `max_batch` ≤ 1 runs each picture alone.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Batching {
    pub max_batch: u32,
    pub wait: Duration,
}

impl Batching {
    /// The settings of a model's configuration, checked.
    pub fn new(max_batch: u32, wait_ms: u32) -> std::result::Result<Batching, String> {
        if max_batch > MAX_BATCH {
            return Err(format!("max_batch {max_batch} is more than {MAX_BATCH}"));
        }
        if wait_ms > MAX_BATCH_WAIT_MS {
            return Err(format!("batch_wait_ms {wait_ms} is more than {MAX_BATCH_WAIT_MS}"));
        }
        Ok(Batching {
            max_batch,
            wait: Duration::from_millis(u64::from(wait_ms)),
        })
    }
}

/// What a batched model has run: `pictures / runs` is its mean batch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchCounts {
    pub runs: u64,
    pub pictures: u64,
    pub largest: u64,
}

struct Request {
    input: String,
    outputs: Vec<String>,
    tensor: Array4<f32>,
    reply: mpsc::Sender<Result<Vec<Tensor>>>,
}

/// The front of a model's batching thread; the thread ends when this is dropped.
pub struct Batcher {
    requests: mpsc::Sender<Request>,
    counts: Arc<Mutex<BatchCounts>>,
    path: PathBuf,
}

impl Batcher {
    pub fn start(session: Arc<Mutex<ort::session::Session>>, path: &Path, batching: Batching) -> Result<Batcher> {
        let (requests, queue) = mpsc::channel();
        let counts = Arc::new(Mutex::new(BatchCounts::default()));
        let thread_counts = Arc::clone(&counts);
        let model = path.to_path_buf();
        std::thread::Builder::new()
            .name("onnx-batcher".into())
            .spawn(move || serve(&queue, &session, &model, batching, &thread_counts))
            .map_err(|e| {
                PipelineError::Backend(format!("{}: cannot start its batching thread: {e}", path.display()))
            })?;
        Ok(Batcher {
            requests,
            counts,
            path: path.to_path_buf(),
        })
    }

    /// `tensor` (one picture) run, alone or with others, and its outputs.
    pub fn run(&self, input: &str, tensor: &Array4<f32>, outputs: &[&str]) -> Result<Vec<Tensor>> {
        let stopped = || PipelineError::Backend(format!("{}: the batching thread has stopped", self.path.display()));
        let (reply, answer) = mpsc::channel();
        self.requests
            .send(Request {
                input: input.to_owned(),
                outputs: outputs.iter().map(|o| (*o).to_owned()).collect(),
                tensor: tensor.clone(),
                reply,
            })
            .map_err(|_| stopped())?;
        answer.recv().map_err(|_| stopped())?
    }

    pub fn counts(&self) -> BatchCounts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }
}

fn serve(
    queue: &mpsc::Receiver<Request>,
    session: &Mutex<ort::session::Session>,
    path: &Path,
    batching: Batching,
    counts: &Mutex<BatchCounts>,
) {
    while let Ok(first) = queue.recv() {
        let mut waiting = vec![first];
        let deadline = Instant::now() + batching.wait;
        while waiting.len() < batching.max_batch as usize {
            let left = deadline.saturating_duration_since(Instant::now());
            let next = if left.is_zero() {
                queue.try_recv().ok()
            } else {
                queue.recv_timeout(left).ok()
            };
            match next {
                Some(request) => waiting.push(request),
                None => break,
            }
        }
        for group in groups(waiting) {
            tracing::debug!(model = %path.display(), pictures = group.len(), "running a batch");
            if let Ok(mut c) = counts.lock() {
                c.runs += 1;
                c.pictures += group.len() as u64;
                c.largest = c.largest.max(group.len() as u64);
            }
            run_group(session, path, group);
        }
    }
}

/// The requests in runs of one input name, output names and tensor shape, in arrival order.
fn groups(requests: Vec<Request>) -> Vec<Vec<Request>> {
    let mut groups: Vec<Vec<Request>> = Vec::new();
    for request in requests {
        let same = |g: &&mut Vec<Request>| {
            let head = &g[0];
            head.input == request.input
                && head.outputs == request.outputs
                && head.tensor.shape() == request.tensor.shape()
        };
        match groups.iter_mut().find(same) {
            Some(group) => group.push(request),
            None => groups.push(vec![request]),
        }
    }
    groups
}

fn run_group(session: &Mutex<ort::session::Session>, path: &Path, group: Vec<Request>) {
    let head = &group[0];
    let outputs: Vec<&str> = head.outputs.iter().map(String::as_str).collect();
    let answers = if group.len() == 1 {
        vec![run_session(session, path, &head.input, &head.tensor, &outputs)]
    } else {
        let views: Vec<_> = group.iter().map(|r| r.tensor.view()).collect();
        let stacked = ndarray::concatenate(Axis(0), &views)
            .map_err(|e| PipelineError::Backend(format!("{}: cannot stack a batch: {e}", path.display())));
        match stacked.and_then(|t| run_session(session, path, &head.input, &t, &outputs)) {
            Ok(tensors) => match split(tensors, group.len(), &outputs) {
                Ok(each) => each.into_iter().map(Ok).collect(),
                Err(e) => failed(path, group.len(), &e),
            },
            Err(e) => failed(path, group.len(), &e.to_string()),
        }
    };
    for (request, answer) in group.into_iter().zip(answers) {
        // A caller that gave up is no one's loss.
        let _ = request.reply.send(answer);
    }
}

fn failed(path: &Path, n: usize, error: &str) -> Vec<Result<Vec<Tensor>>> {
    (0..n)
        .map(|_| {
            Err(PipelineError::Backend(format!(
                "{} (in a batch of {n}): {error}",
                path.display()
            )))
        })
        .collect()
}

/// A batched run's outputs cut into each picture's, each with a batch axis of 1.
fn split(tensors: Vec<Tensor>, n: usize, names: &[&str]) -> std::result::Result<Vec<Vec<Tensor>>, String> {
    let mut each: Vec<Vec<Tensor>> = (0..n).map(|_| Vec::with_capacity(tensors.len())).collect();
    for (tensor, name) in tensors.into_iter().zip(names) {
        if tensor.shape.first() != Some(&n) || tensor.data.len() % n != 0 {
            return Err(format!(
                "output '{name}' has shape {:?} for a batch of {n}: the model does not batch along its first axis; set max_batch = 1",
                tensor.shape
            ));
        }
        let mut shape = tensor.shape.clone();
        shape[0] = 1;
        let part = tensor.data.len() / n;
        for (i, chunk) in tensor.data.chunks_exact(part.max(1)).take(n).enumerate() {
            each[i].push(Tensor {
                shape: shape.clone(),
                data: chunk.to_vec(),
            });
        }
    }
    Ok(each)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_is_cut_back_into_its_pictures() {
        // Two outputs of a batch of 3: [3, 2] and [3, 1, 2, 2].
        let a = Tensor {
            shape: vec![3, 2],
            data: vec![0.0, 1.0, 10.0, 11.0, 20.0, 21.0],
        };
        let b = Tensor {
            shape: vec![3, 1, 2, 2],
            data: (0..12).map(|v| v as f32).collect(),
        };
        let each = split(vec![a, b], 3, &["a", "b"]).unwrap();
        assert_eq!(each.len(), 3);
        assert_eq!(
            each[1][0],
            Tensor {
                shape: vec![1, 2],
                data: vec![10.0, 11.0]
            }
        );
        assert_eq!(
            each[2][1],
            Tensor {
                shape: vec![1, 1, 2, 2],
                data: vec![8.0, 9.0, 10.0, 11.0]
            }
        );
    }

    #[test]
    fn an_output_without_the_batch_axis_is_refused() {
        let flat = Tensor {
            shape: vec![4, 4],
            data: vec![0.0; 16],
        };
        let e = split(vec![flat], 3, &["depth"]).unwrap_err();
        assert!(e.contains("'depth'") && e.contains("max_batch = 1"), "{e}");
    }

    #[test]
    fn requests_group_by_shape_in_arrival_order() {
        let request = |h: usize| Request {
            input: "x".into(),
            outputs: vec!["y".into()],
            tensor: Array4::zeros((1, 3, h, 4)),
            reply: mpsc::channel().0,
        };
        let g = groups(vec![request(2), request(5), request(2), request(2), request(5)]);
        let heights: Vec<Vec<usize>> = g
            .iter()
            .map(|g| g.iter().map(|r| r.tensor.shape()[2]).collect())
            .collect();
        assert_eq!(heights, vec![vec![2, 2, 2], vec![5, 5]]);
    }

    #[test]
    fn settings_are_bounded() {
        assert!(Batching::new(MAX_BATCH + 1, 0).is_err());
        assert!(Batching::new(8, MAX_BATCH_WAIT_MS + 1).is_err());
        assert_eq!(Batching::new(8, 5).unwrap().wait, Duration::from_millis(5));
    }
}
