use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use imaginarium_indexer::index::{IndexOptions, Manifest, RENDERER_VERSION, build_index};
use imaginarium_indexer::render::{GpuContext, Renderer};
use imaginarium_shared::timings::Stage;
use imaginarium_workers::evaluate::harness::{
    EvalConfig, EvalLevel, EvalLibrary, EvalPerception, Evaluation, FidelityReport, FidelityTable, RefinementAblation,
    RotationRow, median,
};
use imaginarium_workers::guide::GuideRequest;
use imaginarium_workers::guide::perception::{DepthError, ErrorKind, PerceptionLevel};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::guide::registry::{GuideSourceKind, PerceptionKind, SourceConfig};
use imaginarium_workers::output::export::SceneFormat;
use imaginarium_workers::output::folder::{SceneOutput, write_scene};
use imaginarium_workers::output::scene_glb::{MeshStorage, SceneContext};
use imaginarium_workers::output::write_layout;
use imaginarium_workers::pipeline::Pipeline;
use imaginarium_workers::reconstruct::ReconstructOptions;
use imaginarium_workers::reconstruct::SceneScale;
use imaginarium_workers::refine::RefineOptions;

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
    /// How scene.glb holds the asset meshes: a copy each, or references to the catalog's GLBs.
    #[arg(long, value_enum, default_value_t = MeshStorage::Embedded)]
    meshes: MeshStorage,
    /// Scene files to write (comma-separated); layout.json is always written.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = SceneFormat::DEFAULT.to_vec())]
    formats: Vec<SceneFormat>,
    /// Where the guide comes from: the procedural composer (default: `[guide] source` of
    /// imaginarium.toml, else procedural), or `http-images`, an OpenAI-compatible image generator
    /// whose picture the configured perception models read (docs/backends.md).
    #[arg(long, value_enum, env = "IMAGINARIUM_GUIDE_SOURCE")]
    guide_source: Option<GuideSourceKind>,
    /// The perception profile (`[perception.profiles.NAME]`) that reads an http-images guide;
    /// the default backends when unset.
    #[arg(long)]
    perception_profile: Option<String>,
    #[command(flatten)]
    backends: super::perception_args::PerceptionArgs,
}

/// The catalog's index, built on first use, and rendered again (with the settings it was built
/// with) where a newer renderer than its own would draw the guides' assets.
pub fn ensure_index(catalog: &Path, index: &Path) -> anyhow::Result<()> {
    let options = match Manifest::read(index) {
        Ok(Some(manifest)) if manifest.renderer == RENDERER_VERSION => return Ok(()),
        Ok(Some(manifest)) => {
            eprintln!(
                "the index in {} was rendered by {}; rendering it again with {} (once)",
                index.display(),
                manifest.renderer,
                RENDERER_VERSION
            );
            IndexOptions::of_manifest(&manifest)
        }
        // No index, or a manifest this version cannot read: built afresh.
        Ok(None) | Err(_) => {
            eprintln!(
                "building the index of {} in {} (once)",
                catalog.display(),
                index.display()
            );
            IndexOptions::default()
        }
    };
    let report = build_index(catalog, index, &options, &|_, _| {})?;
    eprintln!("indexed {} assets in {:.1} s", report.indexed, report.total_s);
    Ok(())
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let mut pipeline = Pipeline::open(&a.catalog, &a.index)?;
    let config = a.backends.load()?;
    let kind = config.guide.source_or(a.guide_source);
    let models = imaginarium_workers::guide::models::ModelPerception::open(&config.perception, &a.catalog)?;
    let source = kind.open(&SourceConfig {
        catalog: a.guide_catalog.as_ref().unwrap_or(&a.catalog),
        perception: PerceptionKind::Models,
        models: std::sync::Arc::new(models),
        http_images: config.guide.http_images.as_ref(),
    })?;
    let guide = source.guide(&GuideRequest {
        prompt: a.prompt.clone(),
        seed: a.seed,
        size: a.size,
        perception: a.perception_profile.clone(),
        ..Default::default()
    })?;
    let job_id = format!("local-{}", a.seed);
    let generated = pipeline.generate(&guide.observation, a.seed, &job_id)?;
    let (layout, unrefined) = (generated.layout, generated.unrefined);
    let ctx = GpuContext::new()?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.75, 0.78, 0.82];
    let context = SceneContext {
        meshes: a.meshes,
        prompt: Some(a.prompt.clone()),
    };
    let scene = SceneOutput {
        layout: &layout,
        unrefined: Some(&unrefined),
        formats: &SceneFormat::with_layout(&a.formats),
        context: &context,
    };
    write_scene(
        &a.out,
        &guide.observation,
        &scene,
        pipeline.library_mut(),
        &ctx,
        &mut renderer,
    )
    .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(truth) = &guide.truth {
        write_layout(&a.out.join("truth_layout.json"), truth)?;
    }
    let t = &layout.provenance.stage_timings_ms;
    say!(
        "{} objects from '{}' (seed {}) → {}: {}, compare.png, refinement.png; analysis {:.0} ms, reconstruction {:.0} ms, refinement {:.0} ms",
        layout.objects.len(),
        a.prompt,
        a.seed,
        a.out.display(),
        scene_files(&a.formats),
        t.ms(Stage::Analysis),
        t.ms(Stage::ReconstructTotal),
        t.refinement_ms()
    );
    for v in &layout.provenance.violations {
        eprintln!("note: {v}");
    }
    Ok(ExitCode::SUCCESS)
}

/// `--scene-scale`, shared by `eval` and `reconstruct`.
#[derive(clap::Args, Debug, Clone, Copy)]
struct SceneScaleArg {
    /// Rescale the scene where the depth-fitted assets agree it is too large or too small
    /// (`reconstruct/scene_scale.rs`). By default only where the depth was estimated from the
    /// picture (a depth model, `--perception`, `--noise`): a library whose variants all run larger
    /// or smaller than the guide's objects looks the same, so rendered depth and depth files are
    /// trusted unless `on` is given.
    #[arg(long = "scene-scale", value_name = "SCENE_SCALE", value_enum, default_value_t = SceneScale::WhereEstimated)]
    value: SceneScale,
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
    #[arg(long, value_enum)]
    perception: Option<PerceptionLevel>,
    /// Switch error kinds of `--perception` off (comma-separated: depth-scale, depth-shift,
    /// depth-warp, depth-noise, flying-pixels, depth-holes, mask-boundary, missed-small, merge,
    /// split, false-positive, confusion, out-of-vocabulary).
    #[arg(long, value_enum, value_delimiter = ',')]
    perception_off: Vec<ErrorKind>,
    /// Hand the depth on as a relative (affine-invariant) model answers it: inverse depth under
    /// a random scale and shift, which the pipeline recovers from the scene.
    #[arg(long, conflicts_with = "noise")]
    relative_depth: bool,
    /// Give the pipeline scene-graph hints from the true layout, as a vision-language model that
    /// is always right would (`[perception.labels] relations`): what such hints can buy.
    #[arg(long)]
    truth_hints: bool,
    /// Score only objects with at least this many pixels in the guide.
    #[arg(long, default_value_t = imaginarium_workers::evaluate::MIN_VISIBLE_PIXELS)]
    min_pixels: usize,
    /// Trust the guide's depth scale (no correction from the assets' real heights).
    #[arg(long)]
    no_depth_scale: bool,
    /// Leave the masks as perception gave them (no growing over the unlabelled rim beside them).
    #[arg(long)]
    no_mask_gaps: bool,
    #[command(flatten)]
    scene_scale: SceneScaleArg,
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

pub fn eval(mut a: EvalArgs) -> anyhow::Result<ExitCode> {
    a.rotation_ablation |= a.table.as_deref() == Some("rotation");
    ensure_catalog(&a.catalog)?;
    let library = EvalLibrary::prepare(&a.catalog, &a.index, a.level)?;
    ensure_index(&library.target, &library.index)?;
    let (reconstruct, refine) = options(&a);
    let mut pipeline = Pipeline::builder(&library.target, &library.index)
        .options(reconstruct)
        .refine(refine)
        .open()?;
    let mut guides = ProceduralGuide::new(&library.guides)?;
    let config = EvalConfig {
        level: a.level,
        scenes: a.scenes,
        seed: a.seed,
        size: a.size,
        min_pixels: a.min_pixels,
        prompt: a.prompt.clone(),
        perception: perception(&a)?,
        truth_hints: a.truth_hints,
    };
    let mut evaluation = Evaluation::new(&mut pipeline, &mut guides, config.clone());
    if a.refine_ablation {
        let ablation = evaluation.refinement_ablation()?;
        print_refinement_ablation(&config, &ablation);
    } else if a.rotation_ablation {
        let rows = evaluation.rotation_ablation()?;
        print_rotation_ablation(&config, a.no_refine, &rows);
    } else {
        let report = evaluation.fidelity()?;
        print_fidelity(&report);
        if let Some(path) = &a.json {
            std::fs::write(path, serde_json::to_string_pretty(&report.to_json()?)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The pipeline's reconstruction and refinement options from the command line.
fn options(a: &EvalArgs) -> (ReconstructOptions, RefineOptions) {
    let defaults = ReconstructOptions::default();
    let mut reconstruct = ReconstructOptions {
        depth_fit: !a.no_depth_fit,
        fit_appearance: a.fit_appearance.unwrap_or(defaults.fit_appearance),
        wall_furniture_back: a.wall_furniture_back.unwrap_or(defaults.wall_furniture_back),
        depth_scale: !a.no_depth_scale,
        reclaim_mask_gaps: !a.no_mask_gaps,
        scene_scale: a.scene_scale.value,
        groups: !a.no_groups,
        ..defaults
    };
    if let Some(gap) = a.group_score_gap {
        reconstruct.group.score_gap = gap;
    }
    let refine = if a.no_refine {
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
    (reconstruct, refine)
}

fn perception(a: &EvalArgs) -> anyhow::Result<EvalPerception> {
    if a.noise {
        return Ok(EvalPerception::Noise(Default::default()));
    }
    let seen = match a.perception {
        Some(level) => EvalPerception::model(level, a.perception_off.clone()),
        None => {
            anyhow::ensure!(a.perception_off.is_empty(), "--perception-off needs --perception");
            EvalPerception::Exact
        }
    };
    Ok(if a.relative_depth { seen.relative() } else { seen })
}

/// "N scenes (size², seeds a..b)" of a configuration.
fn scenes_line(c: &EvalConfig) -> String {
    format!(
        "{} scenes ({}², seeds {}..{})",
        c.scenes,
        c.size,
        c.seed,
        c.seed + c.scenes as u64
    )
}

fn print_rotation_ablation(c: &EvalConfig, no_refine: bool, rows: &[RotationRow]) {
    say!(
        "rotation ablation{}, {} level, {}, {} recovered objects:",
        if no_refine { " without refinement" } else { "" },
        c.level,
        scenes_line(c),
        rows.first().map_or(0, |r| r.errors.len())
    );
    say!(
        "{:<15} {:>9} {:>8} {:>8} {:>8}",
        "",
        "AUC@60°",
        "acc@5°",
        "acc@15°",
        "acc@45°"
    );
    for row in rows {
        say!(
            "{:<15} {:>8.2} % {:>6.2} % {:>6.2} % {:>6.2} %",
            row.name,
            100.0 * row.auc_60(),
            100.0 * row.accuracy(5.0),
            100.0 * row.accuracy(15.0),
            100.0 * row.accuracy(45.0)
        );
    }
}

fn print_table(table: &FidelityTable) {
    say!(
        "{:<10} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "objects",
        "count",
        "recovery",
        "category",
        "rot@60°",
        "trans@.5m",
        "graph"
    );
    let pct = |v: f64| format!("{:.2} %", 100.0 * v);
    for (name, r) in table.rows() {
        say!(
            "{name:<10} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}",
            r.objects,
            pct(r.recovery),
            pct(r.category),
            pct(r.rotation_auc_60),
            pct(r.translation_auc_05),
            pct(r.scene_graph)
        );
    }
}

fn print_fidelity(r: &FidelityReport) {
    let c = &r.config;
    let refinement = if r.refinement.is_empty() {
        "no refinement".to_string()
    } else {
        format!("refinement: {}", r.refinement.join(" + "))
    };
    say!(
        "{} level, {}{}, {refinement}: {}, {} visible objects (≥ {} px)",
        c.level,
        c.perception.describe(),
        if c.truth_hints { ", true scene-graph hints" } else { "" },
        scenes_line(c),
        r.objects.len(),
        c.min_pixels
    );
    print_table(&r.table);
    if !r.refinement.is_empty() {
        say!("before refinement:");
        print_table(&r.unrefined);
    }
    if !r.depth_errors.is_empty() {
        let n = r.depth_errors.len() as f32;
        let mean = |f: &dyn Fn(&DepthError) -> f32| r.depth_errors.iter().map(f).sum::<f32>() / n;
        say!(
            "perturbed depth against the truth: AbsRel {:.3}, δ1 {:.3}, {:.2} % of pixels without depth (means over scenes)",
            mean(&|e| e.abs_rel),
            mean(&|e| e.delta1),
            100.0 * mean(&|e| e.missing)
        );
    }
    let corrected: Vec<f32> = r.depth_corrections.iter().flatten().map(|c| c.scale).collect();
    if !corrected.is_empty() {
        say!(
            "depth scale corrected in {} of {} scenes (factors {:.3} … {:.3})",
            corrected.len(),
            r.depth_corrections.len(),
            corrected.iter().copied().fold(f32::INFINITY, f32::min),
            corrected.iter().copied().fold(f32::NEG_INFINITY, f32::max)
        );
    }
    if let Some(t) = imaginarium_workers::evaluate::translation_split(&r.objects, &r.object_seeds) {
        say!(
            "translation error along the camera ray: median {:.3} m ({:.1} % of the distance), across it {:.3} m; common to a scene: median {:.1} %",
            t.along_ray_m,
            100.0 * t.along_ray_share,
            t.across_ray_m,
            100.0 * t.scene_common_share
        );
    }
    let k = r.consistency;
    say!(
        "repeated objects: {} of {} groups of true objects sharing one asset came back sharing one ({:.2} %)",
        k.consistent,
        k.groups,
        100.0 * k.consistent as f64 / k.groups.max(1) as f64
    );
    let [analysis_ms, correction_ms, reconstruct_ms] = r.reconstruction_parts_ms.each_ref().map(|p| median(p));
    say!(
        "analysis + reconstruction: median {:.0} ms per scene (medians of the parts: analysis {analysis_ms:.0}, depth correction {correction_ms:.0}, reconstruction {reconstruct_ms:.0})",
        median(&r.reconstruction_ms)
    );
    let p = r.physical;
    say!(
        "physical validity: {:.2} % of objects supported, {:.2} intersecting pairs per scene; refinement median {:.0} ms per scene",
        100.0 * p.supported as f64 / p.objects.max(1) as f64,
        p.intersecting_pairs as f64 / c.scenes.max(1) as f64,
        median(&r.refinement_ms)
    );
}

fn print_refinement_ablation(c: &EvalConfig, ablation: &RefinementAblation) {
    say!(
        "refinement ablation, {} level, {}: {}",
        c.level,
        c.perception.describe(),
        scenes_line(c)
    );
    say!(
        "{:<10} {:>9} {:>12} {:>10} {:>9} {:>12}",
        "stage",
        "support",
        "pairs/scene",
        "trans@.5m",
        "rot@60°",
        "stage ms"
    );
    for row in &ablation.rows {
        let f = row.fidelity();
        let mut ms = row.ms.clone();
        ms.sort_by(f64::total_cmp);
        say!(
            "{:<10} {:>7.2} % {:>12.2} {:>8.2} % {:>7.2} % {:>12.1}",
            row.name,
            100.0 * row.supported as f64 / row.objects.max(1) as f64,
            row.intersecting_pairs as f64 / c.scenes.max(1) as f64,
            100.0 * f.translation_auc_05,
            100.0 * f.rotation_auc_60,
            median(&ms)
        );
    }
    say!(
        "all three stages: median {:.0} ms per scene; physics made {} bodies dynamic, largest displacement {:.3} m; {} violations reported",
        ablation.median_total_ms(),
        ablation.dynamic,
        ablation.largest_physics_m,
        ablation.violations
    );
}

#[derive(clap::Args)]
pub struct ReconstructArgs {
    /// The guide image (PNG or JPEG).
    #[arg(long)]
    image: PathBuf,
    /// Metric depth, 16-bit grey PNG in millimetres (or, with --relative-depth, inverse depth).
    #[arg(long)]
    depth: Option<PathBuf>,
    /// The --depth file is a relative model's inverse depth (8- or 16-bit grey PNG, larger is
    /// nearer, 0 = no answer, such as guide_inverse_depth.png): scale and shift are found from
    /// the scene.
    #[arg(long, requires = "depth")]
    relative_depth: bool,
    /// The perception profile (`[perception.profiles.NAME]` of imaginarium.toml) for the stages
    /// no file gives; the default backends when unset.
    #[arg(long)]
    perception_profile: Option<String>,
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
    /// How scene.glb holds the asset meshes: a copy each, or references to the catalog's GLBs.
    #[arg(long, value_enum, default_value_t = MeshStorage::Embedded)]
    meshes: MeshStorage,
    /// Scene files to write (comma-separated); layout.json is always written.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = SceneFormat::DEFAULT.to_vec())]
    formats: Vec<SceneFormat>,
    #[command(flatten)]
    scene_scale: SceneScaleArg,
    #[command(flatten)]
    perception: super::perception_args::PerceptionArgs,
}

pub fn reconstruct(a: ReconstructArgs) -> anyhow::Result<ExitCode> {
    use imaginarium_workers::guide::Perception;
    use imaginarium_workers::guide::image::ImageGuideFiles;
    use imaginarium_workers::guide::models::ModelPerception;
    let files = ImageGuideFiles {
        image: a.image,
        depth: a.depth,
        instances: a.instances,
        labels: a.labels,
        depth_kind: if a.relative_depth {
            imaginarium_workers::guide::image::DepthKind::Relative
        } else {
            imaginarium_workers::guide::image::DepthKind::Metric
        },
        profile: a.perception_profile,
        fov_deg: a.fov,
        max_pixels: a.max_pixels,
    };
    ensure_catalog(&a.catalog)?;
    ensure_index(&a.catalog, &a.index)?;
    let perception = ModelPerception::open(&a.perception.perception()?, &a.catalog)?;
    let observation = perception.perceive(&files)?;
    let mut pipeline = Pipeline::open(&a.catalog, &a.index)?;
    pipeline.set_options(imaginarium_workers::reconstruct::ReconstructOptions {
        scene_scale: a.scene_scale.value,
        ..*pipeline.options()
    });
    let generated = pipeline.generate(&observation, a.seed, &format!("reconstruct-{}", a.seed))?;
    let (layout, unrefined) = (generated.layout, generated.unrefined);
    let ctx = GpuContext::new()?;
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.75, 0.78, 0.82];
    let context = SceneContext {
        meshes: a.meshes,
        prompt: None,
    };
    let scene = SceneOutput {
        layout: &layout,
        unrefined: Some(&unrefined),
        formats: &SceneFormat::with_layout(&a.formats),
        context: &context,
    };
    write_scene(
        &a.out,
        &observation,
        &scene,
        pipeline.library_mut(),
        &ctx,
        &mut renderer,
    )?;
    say!(
        "{} objects → {}: {}, compare.png",
        layout.objects.len(),
        a.out.display(),
        scene_files(&a.formats)
    );
    for v in &layout.provenance.violations {
        eprintln!("note: {v}");
    }
    Ok(ExitCode::SUCCESS)
}

/// The scene files `formats` write, as the summary line lists them.
fn scene_files(formats: &[SceneFormat]) -> String {
    SceneFormat::with_layout(formats)
        .iter()
        .map(|f| f.exporter().file_name())
        .collect::<Vec<_>>()
        .join(", ")
}
