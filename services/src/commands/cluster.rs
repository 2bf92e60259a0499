//! Bulk generation: `run` (in-process queue, one machine), `submit` and `worker` (RabbitMQ).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use imaginarium_shared::job::{JOB_SCHEMA_VERSION, Job, JobSpec};
use imaginarium_workers::queue::QueueConfig;
use imaginarium_workers::queue::amqp::Broker;
use imaginarium_workers::queue::memory::MemoryQueue;
use imaginarium_workers::runner::JobRunner;
use indicatif::ProgressBar;

use super::generate::ensure_index;
use super::guide::ensure_catalog;

#[derive(clap::Args)]
pub struct JobsArgs {
    /// A text file with one prompt per line.
    #[arg(long)]
    prompts: Option<PathBuf>,
    /// A JSONL file of complete job messages (overrides --prompts).
    #[arg(long)]
    jsonl: Option<PathBuf>,
    #[arg(long, default_value = "a cozy bedroom")]
    prompt: String,
    /// Jobs to make (seeds seed..seed+count, prompts in turn).
    #[arg(long, default_value_t = 10)]
    count: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder inside the dataset the scenes go to.
    #[arg(long, default_value = "scenes")]
    output: String,
}

impl JobsArgs {
    /// The jobs, with ids fixed by prompt and seed so resubmitting never duplicates a scene.
    fn jobs(&self) -> anyhow::Result<Vec<Job>> {
        if let Some(path) = &self.jsonl {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            return text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
                .map(|(i, l)| {
                    serde_json::from_str::<Job>(l)
                        .with_context(|| format!("{}:{}: not a job message", path.display(), i + 1))
                })
                .collect();
        }
        let prompts: Vec<String> = match &self.prompts {
            Some(p) => std::fs::read_to_string(p)
                .with_context(|| format!("reading {}", p.display()))?
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(str::to_owned)
                .collect(),
            None => vec![self.prompt.clone()],
        };
        anyhow::ensure!(!prompts.is_empty(), "no prompts");
        Ok((0..self.count)
            .map(|k| {
                let seed = self.seed + k;
                let prompt = prompts[(k as usize) % prompts.len()].clone();
                let id = blake3::hash(format!("{prompt}\u{0}{seed}").as_bytes()).to_hex()[..16].to_string();
                Job {
                    version: JOB_SCHEMA_VERSION,
                    job_id: id,
                    spec: JobSpec::Generate {
                        prompt: Some(prompt),
                        guide_image: None,
                    },
                    seed,
                    options: Default::default(),
                    output: self.output.clone(),
                }
            })
            .collect())
    }
}

#[derive(clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    jobs: JobsArgs,
    #[arg(long, default_value = "out/dataset")]
    dataset: PathBuf,
    #[arg(long, default_value = "out/catalog")]
    catalog: PathBuf,
    #[arg(long, default_value = "out/index")]
    index: PathBuf,
}

pub fn run(a: RunArgs) -> anyhow::Result<ExitCode> {
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let jobs = a.jobs.jobs()?;
    let handler = JobRunner::new(&a.catalog, &a.index, &a.dataset)?.into_handler();
    let mut queue = MemoryQueue::default();
    for j in &jobs {
        queue.push(serde_json::to_vec(j)?);
    }
    let start = Instant::now();
    queue.drain(&QueueConfig::default(), handler.as_ref());
    for d in &queue.dead {
        eprintln!("dead-lettered after {} attempts: {}", d.attempt, d.error);
    }
    println!(
        "{} jobs done, {} failed, in {:.1} s → {}",
        queue.done.len(),
        queue.dead.len(),
        start.elapsed().as_secs_f64(),
        a.dataset.display()
    );
    Ok(if queue.dead.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

#[derive(clap::Args)]
pub struct SubmitArgs {
    #[command(flatten)]
    jobs: JobsArgs,
    #[arg(
        long,
        default_value = "amqp://guest:guest@127.0.0.1:5672/%2f",
        env = "IMAGINARIUM_AMQP"
    )]
    amqp: String,
    #[arg(long, default_value = "imaginarium")]
    queue_prefix: String,
}

pub fn submit(a: SubmitArgs) -> anyhow::Result<ExitCode> {
    let jobs = a.jobs.jobs()?;
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let broker = Broker::connect(
            &a.amqp,
            QueueConfig {
                prefix: a.queue_prefix.clone(),
                ..Default::default()
            },
        )
        .await?;
        let bar = ProgressBar::new(jobs.len() as u64);
        let start = Instant::now();
        for j in &jobs {
            j.validate()?;
        }
        let confirmed = broker.submit_many(&jobs, 1000, &|n| bar.set_position(n as u64)).await?;
        bar.finish_and_clear();
        let s = start.elapsed().as_secs_f64();
        println!(
            "{confirmed} jobs confirmed by the broker in {s:.2} s ({:.0} jobs/s)",
            confirmed as f64 / s.max(1e-9)
        );
        Ok(ExitCode::SUCCESS)
    })
}

#[derive(clap::Args)]
pub struct WorkerArgs {
    #[arg(
        long,
        default_value = "amqp://guest:guest@127.0.0.1:5672/%2f",
        env = "IMAGINARIUM_AMQP"
    )]
    amqp: String,
    #[arg(long, default_value = "imaginarium")]
    queue_prefix: String,
    #[arg(long, default_value_t = 1)]
    prefetch: u16,
    #[arg(long, default_value = "out/dataset")]
    dataset: PathBuf,
    #[arg(long, default_value = "out/catalog")]
    catalog: PathBuf,
    #[arg(long, default_value = "out/index")]
    index: PathBuf,
}

pub fn worker(a: WorkerArgs) -> anyhow::Result<ExitCode> {
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let handler = JobRunner::new(&a.catalog, &a.index, &a.dataset)?.into_handler();
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let config = QueueConfig { prefix: a.queue_prefix.clone(), prefetch: a.prefetch, ..Default::default() };
        let (stop, stopped) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { if let Some(t) = term.as_mut() { t.recv().await; } else { std::future::pending::<()>().await } } => {}
            }
            eprintln!("stopping after the job in flight");
            let _ = stop.send(true);
        });
        let tag = format!("worker-{}", std::process::id());
        let mut handled = 0;
        let mut backoff = std::time::Duration::from_millis(500);
        // Reconnect whenever the broker goes away; unacknowledged jobs are redelivered by it.
        while !*stopped.borrow() {
            match Broker::connect(&a.amqp, config.clone()).await {
                Ok(broker) => {
                    backoff = std::time::Duration::from_millis(500);
                    eprintln!("worker {tag} consuming {} (prefetch {})", broker.config.generate_queue(), broker.config.prefetch);
                    match broker.work(&tag, handler.clone(), stopped.clone()).await {
                        Ok(outcomes) => handled += outcomes.len(),
                        Err(e) => eprintln!("worker {tag}: connection lost ({e}); reconnecting"),
                    }
                }
                Err(e) => {
                    eprintln!("worker {tag}: {e}; retrying in {:.1} s", backoff.as_secs_f64());
                    let mut s = stopped.clone();
                    tokio::select! {
                        _ = tokio::time::sleep(backoff) => {}
                        _ = s.changed() => {}
                    }
                    backoff = (backoff * 2).min(std::time::Duration::from_secs(30));
                }
            }
        }
        println!("worker {tag}: {handled} messages handled");
        Ok(ExitCode::SUCCESS)
    })
}
