use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use imaginarium_indexer::index::{IndexOptions, build_index};
use imaginarium_indexer::render::{GpuContext, Renderer};
use imaginarium_workers::evaluate::{FidelityRow, score_layout, summarise};
use imaginarium_workers::guide::perception::{
    DepthError, ErrorKind, PerceptionLevel, PerceptionModel, Vocabulary, depth_error, perturb,
};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::guide::{GuideRequest, GuideSource};
use imaginarium_workers::output::write_layout;
use imaginarium_workers::pipeline::{Pipeline, write_scene};
use imaginarium_workers::refine::RefineOptions;
use imaginarium_workers::validity::validity;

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
    /// Library the guide scene is composed from (default: the target catalog). A catalog kept out
    /// of the target library reproduces the gap between what an image shows and what the library
    /// holds, as `eval --level category` does.
    #[arg(long)]
    guide_catalog: Option<PathBuf>,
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
    let mut source = ProceduralGuide::new(a.guide_catalog.as_ref().unwrap_or(&a.catalog))?;
    let guide = source.guide(&GuideRequest {
        prompt: a.prompt.clone(),
        seed: a.seed,
        size: a.size,
    })?;
    let job_id = format!("local-{}", a.seed);
    let generated = pipeline.generate(&guide.observation, a.seed, &job_id)?;
    let (layout, unrefined) = (generated.layout, generated.unrefined);
    let ctx = GpuContext::new()?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.75, 0.78, 0.82];
    let mut library = pipeline.library;
    write_scene(
        &a.out,
        &guide.observation,
        &layout,
        Some(&unrefined),
        &mut library,
        &ctx,
        &mut renderer,
    )
    .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(truth) = &guide.truth {
        write_layout(&a.out.join("truth_layout.json"), truth)?;
    }
    let t = &layout.provenance.stage_timings_ms;
    println!(
        "{} objects from '{}' (seed {}) → {}: layout.json, scene.glb, compare.png, refinement.png; analysis {:.0} ms, reconstruction {:.0} ms, refinement {:.0} ms",
        layout.objects.len(),
        a.prompt,
        a.seed,
        a.out.display(),
        t.get("analysis").copied().unwrap_or(0.0),
        t.get("reconstruct_total").copied().unwrap_or(0.0),
        imaginarium_workers::refine::TIMING_KEYS
            .iter()
            .filter_map(|k| t.get(*k))
            .fold(0.0, |a, b| a + b)
    );
    for v in &layout.provenance.violations {
        eprintln!("note: {v}");
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// `rotation`: the rotation ablation (the same as `--rotation-ablation`).
    #[arg(value_parser = ["rotation"])]
    table: Option<String>,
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
    /// `instance`: guide assets are in the target library; `category`: one variant of every
    /// category (`*_02`) is held out of the target library and used alone for the guides.
    #[arg(long, value_enum, default_value_t = EvalLevel::Instance)]
    level: EvalLevel,
    /// Apply the default perception-noise model to every guide.
    #[arg(long, conflicts_with = "perception")]
    noise: bool,
    /// Apply the perception-error model at this level (exact, mild, realistic, severe) to every
    /// guide: depth errors as a monocular depth model makes them, mask and label errors as a
    /// detector and segmenter do.
    #[arg(long)]
    perception: Option<PerceptionLevel>,
    /// Switch error kinds of `--perception` off (comma-separated: depth-scale, depth-shift,
    /// depth-warp, depth-noise, flying-pixels, depth-holes, mask-boundary, missed-small, merge,
    /// split, false-positive, confusion, out-of-vocabulary).
    #[arg(long, value_delimiter = ',')]
    perception_off: Vec<ErrorKind>,
    /// Score only objects with at least this many pixels in the guide.
    #[arg(long, default_value_t = imaginarium_workers::evaluate::MIN_VISIBLE_PIXELS)]
    min_pixels: usize,
    /// Trust the guide's depth scale (no correction from the assets' real heights).
    #[arg(long)]
    no_depth_scale: bool,
    /// Decide every object alone: no groups of repeated objects sharing one asset and scale.
    #[arg(long)]
    no_groups: bool,
    /// Largest shortfall of a group's asset below a member's own best retrieval score for the
    /// member to join (default 0.15).
    #[arg(long)]
    group_score_gap: Option<f32>,
    /// Skip every refinement stage, to measure reconstruction alone.
    #[arg(long)]
    no_refine: bool,
    /// Skip single refinement stages.
    #[arg(long)]
    no_local: bool,
    #[arg(long)]
    no_global: bool,
    #[arg(long)]
    no_physics: bool,
    /// Keep the paper's rotation and the box's translation instead of fitting the retrieved asset to
    /// the depth points.
    #[arg(long)]
    no_depth_fit: bool,
    /// Weight of template similarity when choosing among depth fits (default 0.15).
    #[arg(long)]
    fit_appearance: Option<f32>,
    /// Weight against fits showing the camera the back of wall furniture (default 0.5; 0 = off).
    #[arg(long)]
    wall_furniture_back: Option<f32>,
    /// Move objects against a wall into contact with it before they slide (off by default).
    #[arg(long)]
    wall_contact: bool,
    /// Use this prompt for every scene instead of the five built-in room prompts.
    #[arg(long)]
    prompt: Option<String>,
    /// Print the refinement ablation (initial; + local; + global; + physics: support, intersecting
    /// pairs, translation and rotation AUC, time) instead.
    #[arg(long)]
    refine_ablation: bool,
    /// Print the rotation ablation (features only; + homography; + geometry; all) instead.
    #[arg(long)]
    rotation_ablation: bool,
}

/// The rows of the paper's Table 7 and ours: (name, homography, OBB geometry, depth fit).
const ABLATION: [(&str, bool, bool, bool); 6] = [
    ("features only", false, false, false),
    ("+ homography", true, false, false),
    ("+ geometry", false, true, false),
    ("all (paper)", true, true, false),
    ("+ depth fit", false, false, true),
    ("geometry + fit", false, true, true),
];

const PROMPTS: [&str; 5] = [
    "a cozy bedroom",
    "a living room with a sofa",
    "a dining room",
    "a home office",
    "a kitchen",
];

/// What the evaluation's guides are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum EvalLevel {
    /// The guides' assets are in the target library.
    Instance,
    /// One variant of every category (`*_02`) is held out of the target library and used alone
    /// for the guides.
    Category,
}

impl std::fmt::Display for EvalLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EvalLevel::Instance => "instance",
            EvalLevel::Category => "category",
        })
    }
}

pub fn eval(mut a: EvalArgs) -> anyhow::Result<ExitCode> {
    a.rotation_ablation |= a.table.as_deref() == Some("rotation");
    ensure_catalog(&a.catalog)?;
    let (target, index, guides) = match a.level {
        EvalLevel::Instance => (a.catalog.clone(), a.index.clone(), a.catalog.clone()),
        EvalLevel::Category => {
            let held_out = |r: &imaginarium_shared::asset::AssetRecord| r.meta.id.ends_with("_02");
            let (target, guides) = (a.catalog.with_extension("target"), a.catalog.with_extension("heldout"));
            if !target.join("assets.parquet").is_file() {
                imaginarium_indexer::ingest::write_subset(&a.catalog, &target, |r| !held_out(r))?;
                imaginarium_indexer::ingest::write_subset(&a.catalog, &guides, held_out)?;
            }
            (target, a.index.with_extension("target"), guides)
        }
    };
    ensure_index(&target, &index)?;
    let mut pipeline = Pipeline::open(&target, &index)?;
    let mut source = ProceduralGuide::new(&guides)?;
    let mut ablation: Vec<Vec<f32>> = vec![Vec::new(); ABLATION.len()];
    pipeline.options.depth_fit = !a.no_depth_fit;
    if let Some(w) = a.fit_appearance {
        pipeline.options.fit_appearance = w;
    }
    if let Some(w) = a.wall_furniture_back {
        pipeline.options.wall_furniture_back = w;
    }
    pipeline.refine = if a.no_refine {
        RefineOptions::none()
    } else {
        RefineOptions {
            local: !a.no_local,
            global: !a.no_global,
            physics: !a.no_physics,
            global_options: imaginarium_workers::refine::GlobalOptions {
                wall_contact: a.wall_contact,
                ..Default::default()
            },
            ..Default::default()
        }
    };
    pipeline.options.depth_scale = !a.no_depth_scale;
    pipeline.options.groups = !a.no_groups;
    if let Some(gap) = a.group_score_gap {
        pipeline.options.group.score_gap = gap;
    }
    let perception = EvalPerception::from_args(&a)?;
    let vocabulary = Vocabulary::from_records(&pipeline.index.assets);
    if a.refine_ablation {
        return refine_ablation(&a, &mut pipeline, &mut source, &perception, &vocabulary);
    }
    let shown = |pixels: &[usize], i: usize| pixels.get(i + 1).is_some_and(|&p| p >= a.min_pixels);
    let mut unrefined_scores = Vec::new();
    let mut depth_errors = Vec::new();
    let mut corrections = Vec::new();
    let mut scores = Vec::new();
    // The scene (seed) of each score, for the JSON.
    let mut scene_of = Vec::new();
    let mut times = Vec::new();
    let mut refine_times = Vec::new();
    let mut physical = (0usize, 0usize, 0usize);
    let mut consistency = (0usize, 0usize);
    for s in 0..a.scenes {
        let seed = a.seed + s as u64;
        let (guide, observation) = eval_guide(&a, &mut source, s, &perception, &vocabulary)?;
        let truth = guide.truth.as_ref().context("procedural guides carry their truth")?;
        let pixels = guide.observation.pixel_counts(truth.objects.len() + 1);
        if !matches!(perception, EvalPerception::Exact) {
            depth_errors.push(depth_error(&observation.depth, &guide.observation.depth));
        }
        if a.rotation_ablation {
            for (k, (_, homography, obb, fit)) in ABLATION.iter().enumerate() {
                pipeline.options.use_homography = *homography;
                pipeline.options.use_obb = *obb;
                pipeline.options.depth_fit = *fit;
                let (layout, _) = pipeline.run(&observation, seed, &format!("eval-{seed}"))?;
                let symmetry = |id: &str| source.library.record(id).map(|r| r.meta.symmetry).unwrap_or_default();
                ablation[k].extend(
                    score_layout(truth, &layout, |i| shown(&pixels, i), symmetry)
                        .iter()
                        .filter(|s| s.recovered)
                        .map(|s| s.rotation_error),
                );
            }
            continue;
        }
        let generated = pipeline.generate(&observation, seed, &format!("eval-{seed}"))?;
        let layout = generated.layout;
        corrections.push(layout.provenance.depth_correction);
        let v = validity(&layout, &pipeline.shapes);
        physical.0 += v.objects;
        physical.1 += v.supported;
        physical.2 += v.intersecting_pairs;
        refine_times.push(
            imaginarium_workers::refine::TIMING_KEYS
                .iter()
                .filter_map(|k| layout.provenance.stage_timings_ms.get(*k))
                .fold(0.0, |a, b| a + b),
        );
        times.push(
            layout
                .provenance
                .stage_timings_ms
                .get("analysis")
                .copied()
                .unwrap_or(0.0)
                + ["depth_scale", "reconstruct_total"]
                    .iter()
                    .filter_map(|k| layout.provenance.stage_timings_ms.get(*k))
                    .sum::<f64>(),
        );
        let symmetry = |id: &str| source.library.record(id).map(|r| r.meta.symmetry).unwrap_or_default();
        unrefined_scores.extend(score_layout(
            truth,
            &generated.unrefined,
            |i| shown(&pixels, i),
            symmetry,
        ));
        let scored = score_layout(truth, &layout, |i| shown(&pixels, i), symmetry);
        let (same, groups) = imaginarium_workers::evaluate::consistency(&scored);
        consistency.0 += same;
        consistency.1 += groups;
        scene_of.extend(std::iter::repeat_n(seed, scored.len()));
        scores.extend(scored);
    }
    if a.rotation_ablation {
        println!(
            "rotation ablation{}, {} level, {} scenes ({}², seeds {}..{}), {} recovered objects:",
            if a.no_refine { " without refinement" } else { "" },
            a.level,
            a.scenes,
            a.size,
            a.seed,
            a.seed + a.scenes as u64,
            ablation[0].len()
        );
        println!(
            "{:<15} {:>9} {:>8} {:>8} {:>8}",
            "", "AUC@60°", "acc@5°", "acc@15°", "acc@45°"
        );
        for ((name, ..), errors) in ABLATION.iter().zip(&ablation) {
            let acc = |t: f32| 100.0 * errors.iter().filter(|&&e| e <= t).count() as f64 / errors.len().max(1) as f64;
            println!(
                "{name:<15} {:>8.2} % {:>6.2} % {:>6.2} % {:>6.2} %",
                100.0 * imaginarium_workers::evaluate::auc(errors, 60.0),
                acc(5.0),
                acc(15.0),
                acc(45.0)
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let table = |scores: &[imaginarium_workers::evaluate::ObjectScore]| {
        let pick = |f: &dyn Fn(&&imaginarium_workers::evaluate::ObjectScore) -> bool| {
            scores.iter().filter(f).collect::<Vec<_>>()
        };
        [
            ("all", summarise(&pick(&|_| true))),
            ("primary", summarise(&pick(&|s| s.primary))),
            ("secondary", summarise(&pick(&|s| !s.primary))),
        ]
    };
    let rows = table(&scores);
    let unrefined_rows = table(&unrefined_scores);
    times.sort_by(f64::total_cmp);
    let r = &pipeline.refine;
    let stages: Vec<&str> = [(r.local, "local"), (r.global, "global"), (r.physics, "physics")]
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, n)| *n)
        .collect();
    let refinement = if stages.is_empty() {
        "no refinement".to_string()
    } else {
        format!("refinement: {}", stages.join(" + "))
    };
    println!(
        "{} level, {}, {refinement}: {} scenes ({}², seeds {}..{}), {} visible objects (≥ {} px)",
        a.level,
        perception.describe(),
        a.scenes,
        a.size,
        a.seed,
        a.seed + a.scenes as u64,
        scores.len(),
        a.min_pixels
    );
    let print_rows = |rows: &[(&str, FidelityRow)]| {
        println!(
            "{:<10} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "objects", "count", "recovery", "category", "rot@60°", "trans@.5m", "graph"
        );
        let pct = |v: f64| format!("{:.2} %", 100.0 * v);
        for (name, r) in rows {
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
    };
    print_rows(&rows);
    if !stages.is_empty() {
        println!("before refinement:");
        print_rows(&unrefined_rows);
    }
    if !depth_errors.is_empty() {
        let mean = |f: &dyn Fn(&DepthError) -> f32| depth_errors.iter().map(f).sum::<f32>() / depth_errors.len() as f32;
        println!(
            "perturbed depth against the truth: AbsRel {:.3}, δ1 {:.3}, {:.2} % of pixels without depth (means over scenes)",
            mean(&|e| e.abs_rel),
            mean(&|e| e.delta1),
            100.0 * mean(&|e| e.missing)
        );
    }
    let corrected: Vec<f32> = corrections.iter().flatten().map(|c| c.scale).collect();
    if !corrected.is_empty() {
        println!(
            "depth scale corrected in {} of {} scenes (factors {:.3} … {:.3})",
            corrected.len(),
            corrections.len(),
            corrected.iter().copied().fold(f32::INFINITY, f32::min),
            corrected.iter().copied().fold(f32::NEG_INFINITY, f32::max)
        );
    }
    println!(
        "repeated objects: {} of {} groups of true objects sharing one asset came back sharing one ({:.2} %)",
        consistency.0,
        consistency.1,
        100.0 * consistency.0 as f64 / consistency.1.max(1) as f64
    );
    println!(
        "analysis + reconstruction: median {:.0} ms per scene",
        times.get(times.len() / 2).copied().unwrap_or(0.0)
    );
    refine_times.sort_by(f64::total_cmp);
    println!(
        "physical validity: {:.2} % of objects supported, {:.2} intersecting pairs per scene; refinement median {:.0} ms per scene",
        100.0 * physical.1 as f64 / physical.0.max(1) as f64,
        physical.2 as f64 / a.scenes.max(1) as f64,
        refine_times.get(refine_times.len() / 2).copied().unwrap_or(0.0)
    );
    if let Some(path) = a.json {
        let objects = scores
            .iter()
            .zip(&scene_of)
            .map(|(s, seed)| {
                serde_json::to_value(s).map(|mut v| {
                    v["seed"] = (*seed).into();
                    v
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let named = |rows: &[(&str, FidelityRow)]| {
            rows.iter()
                .map(|(n, r)| (n.to_string(), r.clone()))
                .collect::<std::collections::BTreeMap<_, _>>()
        };
        let json = serde_json::json!({ "level": a.level, "perception": perception.describe(), "min_pixels": a.min_pixels, "seed": a.seed, "scenes": a.scenes, "size": a.size, "rows": named(&rows), "unrefined_rows": named(&unrefined_rows), "consistency": { "consistent": consistency.0, "groups": consistency.1 }, "objects": objects });
        std::fs::write(&path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// What the pipeline sees of an evaluation's guides.
enum EvalPerception {
    Exact,
    /// The default noise model (`--noise`).
    Noise(imaginarium_workers::guide::noise::PerceptionNoise),
    /// The perception-error model at a level, less the kinds switched off.
    Model(PerceptionLevel, PerceptionModel, Vec<ErrorKind>),
}

impl EvalPerception {
    fn from_args(a: &EvalArgs) -> anyhow::Result<Self> {
        if a.noise {
            return Ok(Self::Noise(Default::default()));
        }
        let Some(level) = a.perception else {
            anyhow::ensure!(a.perception_off.is_empty(), "--perception-off needs --perception");
            return Ok(Self::Exact);
        };
        let off = a.perception_off.clone();
        let model = off.iter().fold(PerceptionModel::level(level), |m, &k| m.without(k));
        Ok(if level == PerceptionLevel::Exact {
            Self::Exact
        } else {
            Self::Model(level, model, off)
        })
    }

    fn describe(&self) -> String {
        match self {
            Self::Exact => "exact perception".into(),
            Self::Noise(_) => "default perception noise".into(),
            Self::Model(level, _, off) if off.is_empty() => format!("{level} perception"),
            Self::Model(level, _, off) => format!(
                "{level} perception without {}",
                off.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
            ),
        }
    }
}

/// Scene `s` of an evaluation: its procedural guide and what the pipeline sees of it (the guide's
/// own observation, or a perturbed copy).
fn eval_guide(
    a: &EvalArgs,
    source: &mut ProceduralGuide,
    s: usize,
    perception: &EvalPerception,
    vocabulary: &Vocabulary,
) -> anyhow::Result<(
    imaginarium_workers::guide::Guide,
    imaginarium_workers::guide::Observation,
)> {
    let seed = a.seed + s as u64;
    let guide = source.guide(&GuideRequest {
        prompt: a.prompt.clone().unwrap_or_else(|| PROMPTS[s % PROMPTS.len()].into()),
        seed,
        size: a.size,
    })?;
    let observation = match perception {
        EvalPerception::Exact => guide.observation.clone(),
        EvalPerception::Noise(noise) => {
            imaginarium_workers::guide::noise::apply(&guide.observation, noise, &vocabulary.confusable, seed)
        }
        EvalPerception::Model(_, model, _) => perturb(&guide.observation, model, vocabulary, seed),
    };
    Ok((guide, observation))
}

/// The paper's Table 8 on procedural scenes: each stage applied to the previous one's layout.
fn refine_ablation(
    a: &EvalArgs,
    pipeline: &mut Pipeline,
    source: &mut ProceduralGuide,
    perception: &EvalPerception,
    vocabulary: &Vocabulary,
) -> anyhow::Result<ExitCode> {
    use imaginarium_workers::refine::refine;
    const STAGES: [&str; 4] = ["initial", "+ local", "+ global", "+ physics"];
    /// One row of the table, summed over scenes.
    #[derive(Default)]
    struct StageRow {
        scores: Vec<imaginarium_workers::evaluate::ObjectScore>,
        objects: usize,
        supported: usize,
        pairs: usize,
        ms: Vec<f64>,
    }
    let mut rows: Vec<StageRow> = (0..4).map(|_| StageRow::default()).collect();
    let (mut largest_physics, mut dynamic, mut violations) = (0.0f32, 0usize, 0usize);
    let global_options = pipeline.refine.global_options.clone();
    pipeline.refine = RefineOptions::none();
    for s in 0..a.scenes {
        let seed = a.seed + s as u64;
        let (guide, observation) = eval_guide(a, source, s, perception, vocabulary)?;
        let truth = guide.truth.as_ref().context("procedural guides carry their truth")?;
        let pixels = guide.observation.pixel_counts(truth.objects.len() + 1);
        let g = pipeline.generate(&observation, seed, &format!("eval-{seed}"))?;
        // Each stage alone, through the pipeline's own `refine`, on the previous stage's layout.
        let mut layouts = vec![(g.unrefined.clone(), 0.0)];
        let mut l = g.unrefined;
        for (stage, key) in [(0, "refine_local"), (1, "refine_global"), (2, "refine_physics")] {
            let only = RefineOptions {
                local: stage == 0,
                global: stage == 1,
                physics: stage == 2,
                global_options: global_options.clone(),
                ..Default::default()
            };
            let report = refine(&mut l, &pipeline.index, &pipeline.shapes, &only);
            violations += report.global.violations.len() + report.physics.violations.len();
            largest_physics = largest_physics.max(report.physics.largest_displacement_m);
            dynamic += report.physics.dynamic;
            let t = &l.provenance.stage_timings_ms;
            let proxies = if stage > 0 {
                t.get("refine_proxies").copied().unwrap_or(0.0)
            } else {
                0.0
            };
            let ms = t.get(key).copied().unwrap_or(0.0) + proxies;
            layouts.push((l.clone(), ms));
        }
        let symmetry = |id: &str| source.library.record(id).map(|r| r.meta.symmetry).unwrap_or_default();
        for (k, (layout, ms)) in layouts.iter().enumerate() {
            let row = &mut rows[k];
            row.scores
                .extend(score_layout(truth, layout, |i| pixels[i + 1] >= a.min_pixels, symmetry));
            let v = validity(layout, &pipeline.shapes);
            row.objects += v.objects;
            row.supported += v.supported;
            row.pairs += v.intersecting_pairs;
            row.ms.push(*ms);
        }
    }
    println!(
        "refinement ablation, {} level, {}: {} scenes ({}², seeds {}..{})",
        a.level,
        perception.describe(),
        a.scenes,
        a.size,
        a.seed,
        a.seed + a.scenes as u64
    );
    println!(
        "{:<10} {:>9} {:>12} {:>10} {:>9} {:>12}",
        "stage", "support", "pairs/scene", "trans@.5m", "rot@60°", "stage ms"
    );
    let mut cumulative: Vec<f64> = vec![0.0; a.scenes];
    for (k, row) in rows.iter().enumerate() {
        let StageRow {
            scores,
            objects,
            supported,
            pairs,
            ms,
        } = row;
        let all: Vec<_> = scores.iter().collect();
        let f = summarise(&all);
        for (c, m) in cumulative.iter_mut().zip(ms) {
            *c += m;
        }
        let mut sorted = ms.clone();
        sorted.sort_by(f64::total_cmp);
        println!(
            "{:<10} {:>7.2} % {:>12.2} {:>8.2} % {:>7.2} % {:>12.1}",
            STAGES[k],
            100.0 * *supported as f64 / (*objects).max(1) as f64,
            *pairs as f64 / a.scenes.max(1) as f64,
            100.0 * f.translation_auc_05,
            100.0 * f.rotation_auc_60,
            sorted.get(sorted.len() / 2).copied().unwrap_or(0.0)
        );
    }
    cumulative.sort_by(f64::total_cmp);
    println!(
        "all three stages: median {:.0} ms per scene; physics made {dynamic} bodies dynamic, largest displacement {largest_physics:.3} m; {violations} violations reported",
        cumulative.get(cumulative.len() / 2).copied().unwrap_or(0.0)
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub struct ReconstructArgs {
    /// The guide image (PNG or JPEG).
    #[arg(long)]
    image: PathBuf,
    /// Metric depth, 16-bit grey PNG in millimetres.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Instance ids, 8- or 16-bit grey PNG.
    #[arg(long)]
    instances: Option<PathBuf>,
    /// JSON {"labels": {"1": "bed", ...}, "intrinsics": {"fx", "fy", "cx", "cy"}}.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Vertical field of view in degrees, if the labels file has no intrinsics.
    #[arg(long)]
    fov: Option<f32>,
    /// Largest guide image read, in pixels (width × height); bigger files are refused unread.
    #[arg(long, default_value_t = imaginarium_workers::guide::image::DEFAULT_MAX_GUIDE_PIXELS)]
    max_pixels: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value = "out/catalog")]
    catalog: PathBuf,
    #[arg(long, default_value = "out/index")]
    index: PathBuf,
}

pub fn reconstruct(a: ReconstructArgs) -> anyhow::Result<ExitCode> {
    use imaginarium_workers::guide::image::{ImageGuideFiles, load_observation};
    let files = ImageGuideFiles {
        image: a.image,
        depth: a.depth,
        instances: a.instances,
        labels: a.labels,
        fov_deg: a.fov,
        max_pixels: a.max_pixels,
    };
    let observation = load_observation(&files)?;
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let pipeline = Pipeline::open(&a.catalog, &a.index)?;
    let generated = pipeline.generate(&observation, a.seed, &format!("reconstruct-{}", a.seed))?;
    let (layout, unrefined) = (generated.layout, generated.unrefined);
    let ctx = GpuContext::new()?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.75, 0.78, 0.82];
    let mut library = pipeline.library;
    write_scene(
        &a.out,
        &observation,
        &layout,
        Some(&unrefined),
        &mut library,
        &ctx,
        &mut renderer,
    )?;
    println!(
        "{} objects → {}: layout.json, scene.glb, compare.png",
        layout.objects.len(),
        a.out.display()
    );
    for v in &layout.provenance.violations {
        eprintln!("note: {v}");
    }
    Ok(ExitCode::SUCCESS)
}
