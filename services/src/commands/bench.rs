//! Benchmarks people rerun: each reports medians over several runs, measured in one process.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use imaginarium_indexer::ingest::{IngestOptions, ingest};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Ingest throughput (assets/s) of a library, median over runs.
    Ingest {
        #[arg(default_value = "assets/builtin")]
        library: PathBuf,
        #[arg(long, default_value_t = 7)]
        runs: usize,
    },
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

pub fn run(c: Command) -> anyhow::Result<ExitCode> {
    match c {
        Command::Ingest { library, runs } => {
            let mut secs = Vec::new();
            let mut assets = 0;
            let mut triangles = 0;
            for _ in 0..runs.max(1) {
                let out = tempfile::tempdir()?;
                let start = Instant::now();
                let report = ingest(&library, out.path(), &IngestOptions::default())?;
                secs.push(start.elapsed().as_secs_f64());
                assets = report.ingested.len();
                triangles = report.triangles;
            }
            let (lo, hi) = (
                secs.iter().cloned().fold(f64::INFINITY, f64::min),
                secs.iter().cloned().fold(0.0, f64::max),
            );
            let m = median(secs);
            println!(
                "ingest {}: {assets} assets, {triangles} triangles, {runs} runs",
                library.display()
            );
            println!(
                "  median {:.1} ms per library ({:.3} ms per asset), {:.0} assets/s [min {:.1} ms, max {:.1} ms]",
                m * 1e3,
                m * 1e3 / assets.max(1) as f64,
                assets as f64 / m,
                lo * 1e3,
                hi * 1e3
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
