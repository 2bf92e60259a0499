//! Benchmarks people rerun: each reports medians over several runs, measured in one process.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;

use imaginarium_indexer::ann::{AnnBackend, AnnParams, FlatVectors, recall};
use imaginarium_indexer::index::{AssetIndex, IndexOptions, build_index};
use imaginarium_indexer::ingest::{IngestOptions, ingest};
use imaginarium_indexer::quality::{retrieval_quality, template_quality};
use rand::{Rng, SeedableRng};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Ingest throughput (assets/s) of a library, median over runs.
    Ingest {
        #[arg(default_value = "assets/builtin")]
        library: PathBuf,
        #[arg(long, default_value_t = 7)]
        runs: usize,
    },
    /// Full index build of a catalog (182 views per asset), median over runs, time split.
    Index {
        catalog: PathBuf,
        #[arg(long, default_value_t = 3)]
        runs: usize,
    },
    /// Retrieval from unseen random views: top-1/top-3 same asset and same category.
    Retrieval {
        catalog: PathBuf,
        index: PathBuf,
        #[arg(long, default_value_t = 20)]
        per_asset: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Template matching on random upright poses: best-of-162 within 15°, 30°, 45°.
    Templates {
        catalog: PathBuf,
        index: PathBuf,
        #[arg(long, default_value_t = 20)]
        per_asset: usize,
        #[arg(long, default_value_t = 2)]
        seed: u64,
    },
    /// Queue overhead: trivial jobs (each writes a small scene atomically) through RabbitMQ with 1
    /// and 2 consumers in this process and with 2 worker processes; jobs/s and ms per job.
    Queue {
        #[arg(
            long,
            default_value = "amqp://guest:guest@127.0.0.1:5672/%2f",
            env = "IMAGINARIUM_AMQP"
        )]
        amqp: String,
        #[arg(long, default_value_t = 2000)]
        jobs: usize,
    },
    /// One worker process of `bench queue` (started by it): consumes trivial jobs until SIGTERM.
    #[command(hide = true)]
    QueueConsumer {
        #[arg(long)]
        amqp: String,
        #[arg(long)]
        prefix: String,
        #[arg(long)]
        dataset: PathBuf,
    },
    /// Nearest-neighbour graphs against exact search: on an index's retrieval vectors, or on
    /// synthetic clustered data.
    Hnsw {
        /// Use this index's retrieval vectors instead of synthetic ones.
        #[arg(long)]
        index: Option<PathBuf>,
        #[arg(long, default_value_t = 1_000_000)]
        n: usize,
        #[arg(long, default_value_t = 384)]
        dim: usize,
        #[arg(long, default_value_t = 2000)]
        clusters: usize,
        /// Intrinsic dimension of each cluster.
        #[arg(long, default_value_t = 8)]
        intrinsic: usize,
        /// Standard deviation of the in-cluster coordinates (cluster centres are unit vectors).
        #[arg(long, default_value_t = 0.12)]
        spread: f32,
        #[arg(long, default_value_t = 200)]
        queries: usize,
        #[arg(long, default_value_t = 16)]
        max_connections: usize,
        #[arg(long, default_value_t = 100)]
        ef_construction: usize,
        /// Graph backends to measure, in this order.
        #[arg(long, value_delimiter = ',', default_value = "hnsw-rs,usearch")]
        backends: Vec<AnnBackend>,
        /// Also write the synthetic vectors and queries as `vectors.npy` and `queries.npy` (float32)
        /// into this folder, for the side-by-side run (tests/scripts/ann_side_by_side.py).
        #[arg(long)]
        export: Option<PathBuf>,
    },
    /// Exact search alone on `.npy` vectors and queries (those `bench hnsw --export` writes): the
    /// median rate of one query at a time and of one batch over `rounds` passes. The side-by-side
    /// script alternates it with NumPy on the same files, so both see the same machine.
    Exact {
        #[arg(long)]
        vectors: PathBuf,
        #[arg(long)]
        queries: PathBuf,
        #[arg(long, default_value_t = 3)]
        rounds: usize,
    },
}

fn unit(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
}

/// Points near a few thousand low-dimensional patches, as image features are: each cluster is a
/// centre plus Gaussian coordinates in its own random `intrinsic`-dimensional subspace.
fn clustered(n: usize, dim: usize, clusters: usize, intrinsic: usize, spread: f32, seed: u64) -> FlatVectors {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = move || -> f32 {
        let (u, v): (f32, f32) = (rng.random_range(1e-7..1.0), rng.random_range(0.0..1.0));
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    };
    let centres: Vec<Vec<f32>> = (0..clusters)
        .map(|_| {
            let mut c: Vec<f32> = (0..dim).map(|_| gauss()).collect();
            unit(&mut c);
            c
        })
        .collect();
    let bases: Vec<Vec<f32>> = (0..clusters)
        .map(|_| (0..intrinsic * dim).map(|_| gauss() / (dim as f32).sqrt()).collect())
        .collect();
    let mut data = Vec::with_capacity(n * dim);
    for i in 0..n {
        let c = i % clusters;
        let coeffs: Vec<f32> = (0..intrinsic).map(|_| spread * gauss()).collect();
        let mut v = centres[c].clone();
        for (k, a) in coeffs.iter().enumerate() {
            for (d, x) in v.iter_mut().enumerate() {
                *x += a * bases[c][k * dim + d];
            }
        }
        unit(&mut v);
        data.extend(v);
    }
    FlatVectors { dim, data }
}

fn hnsw_curve(
    vectors: &FlatVectors,
    queries: &FlatVectors,
    params: AnnParams,
    backends: &[AnnBackend],
) -> anyhow::Result<()> {
    let ExactPass {
        answers: exact,
        one_qps: exact_qps,
        batch_qps,
        batch_agrees,
    } = exact_pass(vectors, queries);
    say!("  exact search: {exact_qps:.1} queries/s (one query at a time, single thread)");
    say!(
        "  exact search, all {} queries in one batch: {batch_qps:.1} queries/s ({})",
        queries.len(),
        if batch_agrees {
            "the same answers, to rounding"
        } else {
            "ANSWERS DIFFER"
        }
    );
    for &backend in backends {
        let t = Instant::now();
        let mut index = backend.build(vectors, AnnParams { backend, ..params })?;
        let threads = std::thread::available_parallelism().map_or(1, usize::from);
        say!(
            "  {backend} build: {} vectors × {} dims in {:.1} s (M = {}, ef_construction = {}, {threads} threads)",
            vectors.len(),
            vectors.dim,
            t.elapsed().as_secs_f64(),
            params.max_connections,
            params.ef_construction,
        );
        say!(
            "  {:>5} {:>10} {:>12} {:>9} {:>14}",
            "ef",
            "recall@10",
            "queries/s",
            "speed-up",
            format!("batch q/s ({threads}t)")
        );
        for ef in [10, 12, 16, 20, 24, 32, 48, 64, 128, 256, 512] {
            index.set_ef(ef);
            // Median of three passes over the queries (the answers are the same each pass).
            let mut found = Vec::new();
            let mut rates = Vec::new();
            for _ in 0..3 {
                let t = Instant::now();
                found = (0..queries.len()).map(|q| index.search(queries.row(q), 10)).collect();
                rates.push(queries.len() as f64 / t.elapsed().as_secs_f64());
            }
            let qps = median(rates);
            // All the queries as one batch over every thread (median of three passes too).
            let mut batch_rates = Vec::new();
            for _ in 0..3 {
                let t = Instant::now();
                let answers = index.search_batch(queries, 10);
                batch_rates.push(queries.len() as f64 / t.elapsed().as_secs_f64());
                anyhow::ensure!(answers == found, "{backend}: a batched search answered otherwise");
            }
            let r = found
                .iter()
                .zip(&exact)
                .map(|(a, e)| f64::from(recall(a, e)))
                .sum::<f64>()
                / queries.len() as f64;
            say!(
                "  {ef:>5} {r:>10.4} {qps:>12.0} {:>8.1}× {:>14.0}",
                qps / exact_qps,
                median(batch_rates)
            );
        }
    }
    Ok(())
}

/// One timed pass of exact search over every query: one at a time, then as one batch.
struct ExactPass {
    /// The top 10 of each query, one at a time.
    answers: Vec<Vec<imaginarium_indexer::ann::Hit>>,
    one_qps: f64,
    batch_qps: f64,
    /// Whether the batch answered as one query at a time: at every rank of every query, a
    /// similarity equal to rounding (a row tied to rounding may stand in for another).
    batch_agrees: bool,
}

fn exact_pass(vectors: &FlatVectors, queries: &FlatVectors) -> ExactPass {
    let t = Instant::now();
    let answers: Vec<_> = (0..queries.len())
        .map(|q| vectors.exact_search(queries.row(q), 10, None))
        .collect();
    let one_qps = queries.len() as f64 / t.elapsed().as_secs_f64();
    let t = Instant::now();
    let batched = vectors.exact_search_batch(queries, 10);
    let batch_qps = queries.len() as f64 / t.elapsed().as_secs_f64();
    ExactPass {
        batch_agrees: batched.len() == answers.len()
            && batched.iter().zip(&answers).all(|(b, a)| {
                b.len() == a.len()
                    && b.iter()
                        .zip(a)
                        .all(|(b, a)| (b.similarity - a.similarity).abs() <= 1e-5)
            }),
        answers,
        one_qps,
        batch_qps,
    }
}

/// At most this many values in a `.npy` file `bench exact` reads: 4 GB of float32.
const MAX_NPY_VALUES: usize = 1 << 30;

fn bench_exact(vectors: &Path, queries: &Path, rounds: usize) -> anyhow::Result<()> {
    let read = |path: &Path| -> anyhow::Result<FlatVectors> {
        let (_, dim, data) = super::npy::read(path, MAX_NPY_VALUES)?;
        Ok(FlatVectors { dim, data })
    };
    let (vectors, queries) = (read(vectors)?, read(queries)?);
    anyhow::ensure!(
        vectors.dim == queries.dim,
        "vectors have {} dimensions, queries {}",
        vectors.dim,
        queries.dim
    );
    let (mut one, mut batch) = (Vec::new(), Vec::new());
    for _ in 0..rounds.max(1) {
        let pass = exact_pass(&vectors, &queries);
        anyhow::ensure!(pass.batch_agrees, "the batched exact search answered otherwise");
        one.push(pass.one_qps);
        batch.push(pass.batch_qps);
    }
    say!(
        "exact search on {} × {} vectors, {} queries, {} rounds: one at a time {:.1} queries/s, one batch {:.1} queries/s (medians)",
        vectors.len(),
        vectors.dim,
        queries.len(),
        rounds.max(1),
        median(one),
        median(batch)
    );
    Ok(())
}

/// Ingest throughput, with the per-asset USD layers and without them (the baseline), the two
/// alternating run by run so both see the same machine.
fn bench_ingest(library: &Path, runs: usize) -> anyhow::Result<()> {
    let variants = [("with USD layers", true), ("GLB only (--no-usd-layers)", false)];
    let mut secs = vec![Vec::new(); variants.len()];
    let mut assets = 0;
    let mut triangles = 0;
    for _ in 0..runs.max(1) {
        for (k, &(_, usd_layers)) in variants.iter().enumerate() {
            let out = tempfile::tempdir()?;
            let options = IngestOptions {
                usd_layers,
                ..IngestOptions::default()
            };
            let start = Instant::now();
            let report = ingest(library, out.path(), &options)?;
            secs[k].push(start.elapsed().as_secs_f64());
            assets = report.ingested.len();
            triangles = report.triangles;
        }
    }
    say!(
        "ingest {}: {assets} assets, {triangles} triangles, {runs} runs",
        library.display()
    );
    let medians: Vec<f64> = secs.iter().map(|s| median(s.clone())).collect();
    for ((name, _), s) in variants.iter().zip(secs) {
        let (lo, hi) = (
            s.iter().cloned().fold(f64::INFINITY, f64::min),
            s.iter().cloned().fold(0.0, f64::max),
        );
        let m = median(s);
        say!(
            "  {name}: median {:.1} ms per library ({:.3} ms per asset), {:.0} assets/s [min {:.1} ms, max {:.1} ms]",
            m * 1e3,
            m * 1e3 / assets.max(1) as f64,
            assets as f64 / m,
            lo * 1e3,
            hi * 1e3
        );
    }
    say!(
        "  USD layers cost {:.2}× the GLB-only time",
        medians[0] / medians[1].max(1e-9)
    );
    Ok(())
}

fn bench_index(catalog: &Path, runs: usize) -> anyhow::Result<()> {
    let mut totals = Vec::new();
    let mut last = None;
    for _ in 0..runs.max(1) {
        let out = tempfile::tempdir()?;
        let r = build_index(catalog, out.path(), &IndexOptions::default(), &|_, _| {})?;
        totals.push(r.total_s);
        last = Some(r);
    }
    let r = last.unwrap_or_default();
    let m = median(totals);
    say!(
        "index {}: {} assets, {} views, {runs} runs",
        catalog.display(),
        r.indexed,
        r.views_rendered
    );
    say!(
        "  median {m:.2} s: {:.2} assets/s, {:.0} views/s",
        r.indexed as f64 / m,
        r.views_rendered as f64 / m
    );
    say!(
        "  last run split: render {:.2} s (own thread), features {:.2} s, write {:.2} s, total {:.2} s",
        r.render_s,
        r.features_s,
        r.write_s,
        r.total_s
    );
    Ok(())
}

/// The synthetic vectors of `bench hnsw` without an index.
struct Synthetic {
    n: usize,
    dim: usize,
    clusters: usize,
    intrinsic: usize,
    spread: f32,
}

/// HNSW recall and speed against exact search, on an index's retrieval vectors or on synthetic
/// clustered ones.
fn bench_hnsw(
    index: Option<&Path>,
    synthetic: &Synthetic,
    queries: usize,
    params: AnnParams,
    backends: &[AnnBackend],
    export: Option<&Path>,
) -> anyhow::Result<()> {
    let Synthetic {
        n,
        dim,
        clusters,
        intrinsic,
        spread,
    } = *synthetic;
    match index {
        Some(dir) => {
            let idx = AssetIndex::open(dir, None)?;
            let vectors = idx.retrieval();
            // Queries: every 7th stored vector, lightly perturbed so none is its own answer.
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let mut data = Vec::new();
            for r in (0..vectors.len()).step_by(7).take(queries) {
                let mut v: Vec<f32> = vectors
                    .row(r)
                    .iter()
                    .map(|x| x + rng.random_range(-0.02..0.02))
                    .collect();
                unit(&mut v);
                data.extend(v);
            }
            say!("nearest neighbours on {} retrieval vectors:", dir.display());
            hnsw_curve(
                vectors,
                &FlatVectors { dim: vectors.dim, data },
                AnnParams::default(),
                backends,
            )?;
        }
        None => {
            let t = Instant::now();
            // Queries come from the same clusters but are not in the index.
            let mut all = clustered(n + queries, dim, clusters, intrinsic, spread, 1);
            let queries = FlatVectors {
                dim,
                data: all.data.split_off(n * dim),
            };
            let vectors = all;
            if let Some(dir) = export {
                std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
                super::npy::write(&dir.join("vectors.npy"), vectors.len(), dim, &vectors.data)?;
                super::npy::write(&dir.join("queries.npy"), queries.len(), dim, &queries.data)?;
            }
            say!(
                "nearest neighbours on {n} synthetic {dim}-d vectors ({clusters} clusters of intrinsic dimension {intrinsic}, spread {spread}), generated in {:.1} s:",
                t.elapsed().as_secs_f64()
            );
            hnsw_curve(&vectors, &queries, params, backends)?;
        }
    }
    Ok(())
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

pub fn run(c: Command) -> anyhow::Result<ExitCode> {
    match c {
        Command::Ingest { library, runs } => bench_ingest(&library, runs)?,
        Command::Index { catalog, runs } => bench_index(&catalog, runs)?,
        Command::Queue { amqp, jobs } => super::bench_queue::run(&amqp, jobs)?,
        Command::QueueConsumer { amqp, prefix, dataset } => super::bench_queue::consumer(&amqp, &prefix, &dataset)?,
        Command::Retrieval {
            catalog,
            index,
            per_asset,
            seed,
        } => {
            let idx = AssetIndex::open(&index, None)?;
            let q = retrieval_quality(&catalog, &idx, per_asset, seed)?;
            say!(
                "retrieval, {} unseen random views ({per_asset} per asset, seed {seed}), whole index:",
                q.queries
            );
            say!(
                "  same asset:    top-1 {:.1} %, top-3 {:.1} %",
                100.0 * q.top1_asset,
                100.0 * q.top3_asset
            );
            say!(
                "  same category: top-1 {:.1} %, top-3 {:.1} %",
                100.0 * q.top1_category,
                100.0 * q.top3_category
            );
        }
        Command::Templates {
            catalog,
            index,
            per_asset,
            seed,
        } => {
            let idx = AssetIndex::open(&index, None)?;
            let q = template_quality(&catalog, &idx, per_asset, seed)?;
            say!(
                "templates, {} random upright poses ({per_asset} per asset, seed {seed}), best of 162:",
                q.queries
            );
            say!(
                "  within 15°: {:.1} %, 30°: {:.1} %, 45°: {:.1} %; median error {:.1}°",
                100.0 * q.within_15,
                100.0 * q.within_30,
                100.0 * q.within_45,
                q.median_error_deg
            );
        }
        Command::Exact {
            vectors,
            queries,
            rounds,
        } => bench_exact(&vectors, &queries, rounds)?,
        Command::Hnsw {
            index,
            n,
            dim,
            clusters,
            intrinsic,
            spread,
            queries,
            max_connections,
            ef_construction,
            backends,
            export,
        } => {
            let params = AnnParams {
                max_connections,
                ef_construction,
                ..AnnParams::default()
            };
            let synthetic = Synthetic {
                n,
                dim,
                clusters,
                intrinsic,
                spread,
            };
            bench_hnsw(
                index.as_deref(),
                &synthetic,
                queries,
                params,
                &backends,
                export.as_deref(),
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
