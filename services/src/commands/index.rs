use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use imaginarium_indexer::ann::{AnnBackend, AnnParams};
use imaginarium_indexer::features::{ExtractorSpec, OnnxConfig};
use imaginarium_indexer::index::{IndexOptions, Shard, build_index, merge_shards};
use imaginarium_indexer::render::Framing;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(clap::Args)]
pub struct Args {
    /// A catalog written by `imaginarium ingest`.
    catalog: PathBuf,
    /// The index folder (created; an existing index there is brought up to date).
    #[arg(long)]
    out: PathBuf,
    /// Feature extractor: classical (no weights needed) or onnx (with --onnx-model).
    #[arg(long, default_value = "classical")]
    extractor: String,
    /// ONNX model of a DINOv2-style ViT (input [1, 3, S, S], output [1, T, D]).
    #[arg(long)]
    onnx_model: Option<PathBuf>,
    #[arg(long, default_value = "pixel_values")]
    onnx_input: String,
    #[arg(long, default_value = "last_hidden_state")]
    onnx_output: String,
    #[arg(long, default_value_t = 224)]
    onnx_size: usize,
    /// Patch grid side (S / patch size).
    #[arg(long, default_value_t = 16)]
    onnx_grid: usize,
    /// Index of the first patch token (1 after CLS; 5 with 4 register tokens).
    #[arg(long, default_value_t = 1)]
    onnx_patch_start: usize,
    /// Index only the deterministic slice i of n (e.g. 0/4); join slices with `index-merge`.
    #[arg(long)]
    shard: Option<Shard>,
    /// Re-render every asset even if nothing changed.
    #[arg(long)]
    force: bool,
    /// Image side in pixels of the retrieval views (and of the templates, up to --template-size).
    #[arg(long, default_value_t = Framing::default().size_px)]
    size: u32,
    /// Image side of the 162 rotation templates; by default what the extractor reads (classical:
    /// 128, twice its 64² crop; onnx: its input size), never more than --size.
    #[arg(long)]
    template_size: Option<u32>,
    /// Render each asset with at most this many triangles (heavier meshes are simplified for the
    /// templates only; the catalog keeps them whole). 0 renders every triangle.
    #[arg(long, default_value_t = imaginarium_indexer::render::budget::DEFAULT_TRIANGLE_BUDGET)]
    triangle_budget: u32,
    /// Nearest-neighbour graph over the retrieval vectors: hnsw-rs, hnsw-rs-packed, packed,
    /// usearch or usearch-f16 (docs/benchmarks.md, "Search side by side"). Readers follow what
    /// the index was built with; changing it on an existing index rebuilds only the graph.
    #[arg(long, default_value_t = AnnBackend::default())]
    ann_backend: AnnBackend,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let onnx = a.onnx_model.map(|model| OnnxConfig {
        model,
        input: a.onnx_input,
        output: a.onnx_output,
        input_size: a.onnx_size,
        grid: a.onnx_grid,
        patch_start: a.onnx_patch_start,
        runtime: None,
    });
    let options = IndexOptions {
        extractor: ExtractorSpec::named(&a.extractor, onnx)?,
        framing: Framing {
            size_px: a.size,
            ..Framing::default()
        },
        shard: a.shard,
        force: a.force,
        triangle_budget: a.triangle_budget,
        template_size: a.template_size,
        ann: AnnParams {
            backend: a.ann_backend,
            ..AnnParams::default()
        },
    };
    let bar = ProgressBar::new(0)
        .with_style(
            ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} assets [{elapsed_precise} < {eta}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        )
        .with_message("indexing");
    let report = build_index(&a.catalog, &a.out, &options, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("indexing {} into {}", a.catalog.display(), a.out.display()))?;
    bar.finish_and_clear();
    for f in &report.failures {
        eprintln!("failed {}: {}", f.asset, f.reason);
    }
    if report.up_to_date {
        say!(
            "index {} is up to date ({} assets, {:.3} s)",
            a.out.display(),
            report.indexed,
            report.total_s
        );
    } else {
        let per = report.rendered.max(1) as f64;
        say!(
            "indexed {} assets ({} rendered, {} reused, {} resumed, {} failed) in {:.2} s: render {:.2} s, features {:.2} s, write {:.2} s; {:.2} assets/s, {:.0} views/s; {} triangles, {} drawn",
            report.indexed,
            report.rendered,
            report.reused,
            report.resumed,
            report.failures.len(),
            report.total_s,
            report.render_s,
            report.features_s,
            report.write_s,
            per / (report.total_s - report.write_s).max(1e-9),
            report.views_rendered as f64 / (report.total_s - report.write_s).max(1e-9),
            report.triangles,
            report.triangles_drawn
        );
    }
    Ok(if report.indexed == 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// Shard index folders.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    #[arg(long)]
    out: PathBuf,
}

pub fn merge(a: MergeArgs) -> anyhow::Result<ExitCode> {
    let dirs: Vec<&std::path::Path> = a.shards.iter().map(PathBuf::as_path).collect();
    let n = merge_shards(&dirs, &a.out)?;
    say!("merged {} shards: {n} assets in {}", dirs.len(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
