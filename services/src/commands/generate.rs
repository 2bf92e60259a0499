use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use imaginarium_indexer::index::{IndexOptions, build_index};
use imaginarium_indexer::render::{GpuContext, Renderer};
use imaginarium_workers::evaluate::{FidelityRow, score_layout, summarise};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::guide::{GuideRequest, GuideSource};
use imaginarium_workers::output::write_layout;
use imaginarium_workers::pipeline::{Pipeline, write_scene};

use super::guide::ensure_catalog;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "a cozy bedroom with two nightstands and a reading lamp")]
    prompt: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "out/scene")]
    out: PathBuf,
    #[arg(long, default_value_t = 1024)]
    size: u32,
    /// Target library catalog (the built-in library is ingested here if missing).
    #[arg(long, default_value = "out/catalog")]
    catalog: PathBuf,
    /// Index of the catalog (built here if missing).
    #[arg(long, default_value = "out/index")]
    index: PathBuf,
}

/// The catalog's index, built on first use.
pub fn ensure_index(catalog: &Path, index: &Path) -> anyhow::Result<()> {
    if index.join("manifest.json").is_file() {
        return Ok(());
    }
    eprintln!(
        "building the index of {} in {} (once)",
        catalog.display(),
        index.display()
    );
    let report = build_index(catalog, index, &IndexOptions::default(), &|_, _| {})?;
    eprintln!("indexed {} assets in {:.1} s", report.indexed, report.total_s);
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let pipeline = Pipeline::open(&a.catalog, &a.index)?;
    let mut source = ProceduralGuide::new(&a.catalog)?;
    let guide = source.guide(&GuideRequest {
        prompt: a.prompt.clone(),
        seed: a.seed,
        size: a.size,
    })?;
    let job_id = format!("local-{}", a.seed);
    let (layout, _) = pipeline.run(&guide.observation, a.seed, &job_id)?;
    let ctx = GpuContext::new()?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.75, 0.78, 0.82];
    let mut library = pipeline.library;
    write_scene(&a.out, &guide.observation, &layout, &mut library, &ctx, &mut renderer)
        .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(truth) = &guide.truth {
        write_layout(&a.out.join("truth_layout.json"), truth)?;
    }
    let t = &layout.provenance.stage_timings_ms;
    println!(
        "{} objects from '{}' (seed {}) → {}: layout.json, scene.glb, compare.png; analysis {:.0} ms, reconstruction {:.0} ms",
        layout.objects.len(),
        a.prompt,
        a.seed,
        a.out.display(),
        t.get("analysis").copied().unwrap_or(0.0),
        t.get("reconstruct_total").copied().unwrap_or(0.0)
    );
    for v in &layout.provenance.violations {
        eprintln!("note: {v}");
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(long, default_value_t = 50)]
    scenes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 512)]
    size: u32,
    #[arg(long, default_value = "out/catalog")]
    catalog: PathBuf,
    #[arg(long, default_value = "out/index")]
    index: PathBuf,
    /// Also write the per-object scores and the table as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

const PROMPTS: [&str; 5] = [
    "a cozy bedroom",
    "a living room with a sofa",
    "a dining room",
    "a home office",
    "a kitchen",
];

pub fn eval(a: EvalArgs) -> anyhow::Result<ExitCode> {
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let pipeline = Pipeline::open(&a.catalog, &a.index)?;
    let mut source = ProceduralGuide::new(&a.catalog)?;
    let mut scores = Vec::new();
    let mut times = Vec::new();
    for s in 0..a.scenes {
        let seed = a.seed + s as u64;
        let guide = source.guide(&GuideRequest {
            prompt: PROMPTS[s % PROMPTS.len()].into(),
            seed,
            size: a.size,
        })?;
        let truth = guide.truth.as_ref().context("procedural guides carry their truth")?;
        let (layout, _) = pipeline.run(&guide.observation, seed, &format!("eval-{seed}"))?;
        times.push(
            layout
                .provenance
                .stage_timings_ms
                .get("analysis")
                .copied()
                .unwrap_or(0.0)
                + layout
                    .provenance
                    .stage_timings_ms
                    .get("reconstruct_total")
                    .copied()
                    .unwrap_or(0.0),
        );
        let symmetry = |id: &str| source.library.record(id).map(|r| r.meta.symmetry).unwrap_or_default();
        let mut pixels = vec![0usize; truth.objects.len() + 1];
        for &id in &guide.observation.instances {
            if let Some(p) = pixels.get_mut(id as usize) {
                *p += 1;
            }
        }
        scores.extend(score_layout(truth, &layout, |i| pixels[i + 1], symmetry));
    }
    let all: Vec<_> = scores.iter().collect();
    let primary: Vec<_> = scores.iter().filter(|s| s.primary).collect();
    let secondary: Vec<_> = scores.iter().filter(|s| !s.primary).collect();
    let rows = [
        ("all", summarise(&all)),
        ("primary", summarise(&primary)),
        ("secondary", summarise(&secondary)),
    ];
    times.sort_by(f64::total_cmp);
    println!(
        "instance level, exact perception: {} scenes ({}², seeds {}..{}), {} visible objects (≥ 100 px)",
        a.scenes,
        a.size,
        a.seed,
        a.seed + a.scenes as u64,
        scores.len()
    );
    println!(
        "{:<10} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "objects", "count", "recovery", "category", "rot@60°", "trans@.5m", "graph"
    );
    let pct = |v: f64| format!("{:.2} %", 100.0 * v);
    for (name, r) in &rows {
        let FidelityRow {
            objects,
            recovery,
            category,
            rotation_auc_60,
            translation_auc_05,
            scene_graph,
        } = r;
        println!(
            "{name:<10} {objects:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
            pct(*recovery),
            pct(*category),
            pct(*rotation_auc_60),
            pct(*translation_auc_05),
            pct(*scene_graph)
        );
    }
    println!(
        "analysis + reconstruction: median {:.0} ms per scene",
        times.get(times.len() / 2).copied().unwrap_or(0.0)
    );
    if let Some(path) = a.json {
        let json = serde_json::json!({ "seed": a.seed, "scenes": a.scenes, "size": a.size, "rows": rows.iter().map(|(n, r)| (n.to_string(), r)).collect::<std::collections::BTreeMap<_, _>>(), "objects": scores });
        std::fs::write(&path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
