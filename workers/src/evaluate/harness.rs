//! The paper's evaluation as a library: procedural guides whose true layout is known, run through
//! a [`Pipeline`] and scored into typed tables — fidelity (Tables 3 and 4), the rotation ablation
//! (Table 7) and the refinement ablation (Table 8). The `eval` command parses its arguments into
//! an [`EvalConfig`], calls these and prints what they return.

use std::path::{Path, PathBuf};

use imaginarium_shared::layout::{DepthCorrection, Layout, Relation};
use imaginarium_shared::timings::Stage;
use serde::Serialize;

use super::{FidelityRow, ObjectScore, auc, consistency, score_layout, summarise};
use crate::guide::noise::PerceptionNoise;
use crate::guide::perception::{
    DepthError, ErrorKind, PerceptionLevel, PerceptionModel, Vocabulary, depth_error, perturb,
};
use crate::guide::procedural::ProceduralGuide;
use crate::guide::{Guide, GuideRequest, Observation, RelationHint};
use crate::pipeline::Pipeline;
use crate::reconstruct::ReconstructOptions;
use crate::refine::{RefineOptions, refine};
use crate::validity::validity;
use crate::{PipelineError, Result};

/// The room prompts scene `s` cycles through (scene `s` gets prompt `s mod 5`).
pub const PROMPTS: [&str; 5] = [
    "a cozy bedroom",
    "a living room with a sofa",
    "a dining room",
    "a home office",
    "a kitchen",
];

/// What the evaluation's guides are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EvalLevel {
    /// The guides' assets are in the target library.
    Instance,
    /// One variant of every category (`*_02`) is held out of the target library and used alone
    /// for the guides.
    Category,
}

crate::names::named_enum!(EvalLevel, "an evaluation level", [Instance => "instance", Category => "category"]);

/// The catalogs and index an evaluation level runs on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EvalLibrary {
    /// The library the pipeline retrieves from, and its index.
    pub target: PathBuf,
    pub index: PathBuf,
    /// The library the guides are composed from.
    pub guides: PathBuf,
}

impl EvalLibrary {
    /// The level's catalogs from one full catalog: itself at instance level; at category level the
    /// `*_02` variants split off into `<catalog>.heldout` (the guides) and the rest into
    /// `<catalog>.target` (indexed at `<index>.target`), written once. The index is not built here.
    pub fn prepare(catalog: &Path, index: &Path, level: EvalLevel) -> Result<EvalLibrary> {
        Ok(match level {
            EvalLevel::Instance => EvalLibrary {
                target: catalog.to_path_buf(),
                index: index.to_path_buf(),
                guides: catalog.to_path_buf(),
            },
            EvalLevel::Category => {
                let held_out = |r: &imaginarium_shared::asset::AssetRecord| r.meta.id.ends_with("_02");
                let (target, guides) = (catalog.with_extension("target"), catalog.with_extension("heldout"));
                if !target.join("assets.parquet").is_file() {
                    imaginarium_indexer::ingest::write_subset(catalog, &target, |r| !held_out(r))?;
                    imaginarium_indexer::ingest::write_subset(catalog, &guides, held_out)?;
                }
                EvalLibrary {
                    target,
                    index: index.with_extension("target"),
                    guides,
                }
            }
        })
    }
}

/// What the pipeline sees of an evaluation's guides.
#[derive(Debug, Clone)]
pub enum EvalPerception {
    /// The guide's own depth and masks.
    Exact,
    /// The default noise model.
    Noise(PerceptionNoise),
    /// The perception-error model at a level, less the kinds switched off.
    Model {
        level: PerceptionLevel,
        model: PerceptionModel,
        off: Vec<ErrorKind>,
    },
}

impl EvalPerception {
    /// The perception-error model at `level` without the kinds in `off` (exact when `level` is).
    pub fn model(level: PerceptionLevel, off: Vec<ErrorKind>) -> EvalPerception {
        if level == PerceptionLevel::Exact {
            return EvalPerception::Exact;
        }
        let model = off.iter().fold(PerceptionModel::level(level), |m, &k| m.without(k));
        EvalPerception::Model { level, model, off }
    }

    /// The same perception with its depth handed on as a relative model answers it (inverse
    /// depth under an unknown scale and shift); exact perception becomes exactly that.
    pub fn relative(self) -> EvalPerception {
        let (level, model, off) = match self {
            Self::Exact => (
                PerceptionLevel::Exact,
                PerceptionModel::level(PerceptionLevel::Exact),
                Vec::new(),
            ),
            Self::Model { level, model, off } => (level, model, off),
            noise @ Self::Noise(_) => return noise,
        };
        EvalPerception::Model {
            level,
            model: PerceptionModel {
                relative_depth: true,
                ..model
            },
            off,
        }
    }

    pub fn describe(&self) -> String {
        let text = match self {
            Self::Exact => "exact perception".into(),
            Self::Noise(_) => "default perception noise".into(),
            Self::Model { level, off, .. } if off.is_empty() => format!("{level} perception"),
            Self::Model { level, off, .. } => format!(
                "{level} perception without {}",
                off.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
            ),
        };
        match self {
            Self::Model { model, .. } if model.relative_depth => format!("{text}, relative depth"),
            _ => text,
        }
    }

    /// What the pipeline sees of `observation`: itself, or a perturbed copy seeded by `seed`.
    pub fn observe(&self, observation: &Observation, vocabulary: &Vocabulary, seed: u64) -> Observation {
        match self {
            Self::Exact => observation.clone(),
            Self::Noise(noise) => crate::guide::noise::apply(observation, noise, &vocabulary.confusable, seed),
            Self::Model { model, .. } => perturb(observation, model, vocabulary, seed),
        }
    }
}

/// The hints a vision-language model that is always right gives: each true object's relation
/// and parent, by the guide's instance ids (true object `i` is instance `i + 1`). Objects
/// perception lost or merged have no mask to match, and their hints go unused.
pub fn truth_hints(truth: &Layout) -> Vec<RelationHint> {
    let instance = |id: &str| truth.objects.iter().position(|o| o.id == id).map(|i| i as u32 + 1);
    truth
        .objects
        .iter()
        .zip(1..)
        .filter_map(|(o, id)| {
            let parent = o.parent.as_deref().and_then(instance);
            let needs_parent = matches!(o.relation, Relation::On | Relation::Inside);
            (parent.is_some() == needs_parent).then_some(RelationHint {
                instance: id,
                relation: o.relation,
                parent,
            })
        })
        .collect()
}

/// Which scenes an evaluation runs and how they are seen and scored.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub level: EvalLevel,
    pub scenes: usize,
    /// Scene `s` is seeded `seed + s`.
    pub seed: u64,
    /// Guide side in pixels.
    pub size: u32,
    /// Objects with fewer guide pixels are not scored.
    pub min_pixels: usize,
    /// One prompt for every scene instead of [`PROMPTS`].
    pub prompt: Option<String>,
    pub perception: EvalPerception,
    /// Hand the pipeline scene-graph hints from the true layout, as a vision-language model that
    /// is always right would give them: the most `[perception.labels] relations` can buy.
    pub truth_hints: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            level: EvalLevel::Instance,
            scenes: 50,
            seed: 0,
            size: 512,
            min_pixels: super::MIN_VISIBLE_PIXELS,
            prompt: None,
            perception: EvalPerception::Exact,
            truth_hints: false,
        }
    }
}

/// The fidelity rows for all objects, primary (floor, wall, ceiling) and secondary ones.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FidelityTable {
    pub all: FidelityRow,
    pub primary: FidelityRow,
    pub secondary: FidelityRow,
}

impl FidelityTable {
    pub fn of(scores: &[ObjectScore]) -> FidelityTable {
        let pick = |f: &dyn Fn(&&ObjectScore) -> bool| scores.iter().filter(f).collect::<Vec<_>>();
        FidelityTable {
            all: summarise(&pick(&|_| true)),
            primary: summarise(&pick(&|s| s.primary)),
            secondary: summarise(&pick(&|s| !s.primary)),
        }
    }

    /// The rows with their names, in print order.
    pub fn rows(&self) -> [(&'static str, &FidelityRow); 3] {
        [
            ("all", &self.all),
            ("primary", &self.primary),
            ("secondary", &self.secondary),
        ]
    }
}

/// Of the groups of true objects sharing one asset, how many came back sharing one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Consistency {
    pub consistent: usize,
    pub groups: usize,
}

/// Objects over all scenes, how many stand supported, and intersecting pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PhysicalTotals {
    pub objects: usize,
    pub supported: usize,
    pub intersecting_pairs: usize,
}

/// Tables 3 and 4: the fidelity of every scene's layout, after and before refinement.
#[derive(Debug, Clone)]
pub struct FidelityReport {
    pub config: EvalConfig,
    /// The refinement stages that ran (`local`, `global`, `physics`).
    pub refinement: Vec<&'static str>,
    pub table: FidelityTable,
    pub unrefined: FidelityTable,
    /// Every scored object, and the seed of its scene.
    pub objects: Vec<ObjectScore>,
    pub object_seeds: Vec<u64>,
    /// Per scene, how far the perturbed depth is from the truth (empty with exact perception).
    pub depth_errors: Vec<DepthError>,
    /// Per scene, the depth correction the pipeline made, where it made one.
    pub depth_corrections: Vec<Option<DepthCorrection>>,
    pub consistency: Consistency,
    pub physical: PhysicalTotals,
    /// Per scene, analysis + reconstruction and refinement, in milliseconds, sorted.
    pub reconstruction_ms: Vec<f64>,
    pub refinement_ms: Vec<f64>,
    /// Per scene, the parts of `reconstruction_ms` (analysis, depth correction, reconstruction),
    /// each sorted on its own: where the time goes.
    pub reconstruction_parts_ms: [Vec<f64>; 3],
}

/// The middle of sorted values (the upper one of an even count), 0 when there are none.
pub fn median(sorted: &[f64]) -> f64 {
    sorted.get(sorted.len() / 2).copied().unwrap_or(0.0)
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

impl FidelityReport {
    /// The report as `eval --json` writes it: the configuration, both tables, the consistency and
    /// every object's score with its scene's seed.
    pub fn to_json(&self) -> serde_json::Result<serde_json::Value> {
        let objects = self
            .objects
            .iter()
            .zip(&self.object_seeds)
            .map(|(s, seed)| {
                serde_json::to_value(s).map(|mut v| {
                    v["seed"] = (*seed).into();
                    v
                })
            })
            .collect::<serde_json::Result<Vec<_>>>()?;
        let named = |t: &FidelityTable| {
            t.rows()
                .into_iter()
                .map(|(n, r)| (n.to_string(), r.clone()))
                .collect::<std::collections::BTreeMap<_, _>>()
        };
        let c = &self.config;
        Ok(serde_json::json!({
            "level": c.level,
            "perception": c.perception.describe(),
            "truth_hints": c.truth_hints,
            "min_pixels": c.min_pixels,
            "seed": c.seed,
            "scenes": c.scenes,
            "size": c.size,
            "rows": named(&self.table),
            "unrefined_rows": named(&self.unrefined),
            "consistency": self.consistency,
            "objects": objects,
        }))
    }
}

/// One row of the rotation ablation: which rotation stages ran, and the rotation errors (degrees)
/// of every recovered object.
#[derive(Debug, Clone)]
pub struct RotationRow {
    pub name: &'static str,
    pub homography: bool,
    pub obb: bool,
    pub depth_fit: bool,
    pub errors: Vec<f32>,
}

impl RotationRow {
    pub fn auc_60(&self) -> f64 {
        auc(&self.errors, 60.0)
    }

    /// Share of errors at most `degrees`.
    pub fn accuracy(&self, degrees: f32) -> f64 {
        self.errors.iter().filter(|&&e| e <= degrees).count() as f64 / self.errors.len().max(1) as f64
    }
}

/// The rows of the paper's Table 7 and ours: (name, homography, OBB geometry, depth fit).
pub const ROTATION_ABLATION: [(&str, bool, bool, bool); 6] = [
    ("features only", false, false, false),
    ("+ homography", true, false, false),
    ("+ geometry", false, true, false),
    ("all (paper)", true, true, false),
    ("+ depth fit", false, false, true),
    ("geometry + fit", false, true, true),
];

/// One stage of the refinement ablation, summed over scenes.
#[derive(Debug, Clone, Default)]
pub struct RefinementRow {
    pub name: &'static str,
    pub scores: Vec<ObjectScore>,
    pub objects: usize,
    pub supported: usize,
    pub intersecting_pairs: usize,
    /// The stage's own time per scene, in scene order.
    pub ms: Vec<f64>,
}

impl RefinementRow {
    pub fn fidelity(&self) -> FidelityRow {
        summarise(&self.scores.iter().collect::<Vec<_>>())
    }
}

/// Table 8: each refinement stage applied to the previous one's layout.
#[derive(Debug, Clone, Default)]
pub struct RefinementAblation {
    /// initial; + local; + global; + physics.
    pub rows: Vec<RefinementRow>,
    /// Bodies physics made dynamic, its largest displacement (m), and violations reported.
    pub dynamic: usize,
    pub largest_physics_m: f32,
    pub violations: usize,
}

impl RefinementAblation {
    /// Median over scenes of the three stages' time together.
    pub fn median_total_ms(&self) -> f64 {
        let scenes = self.rows.first().map_or(0, |r| r.ms.len());
        let cumulative = (0..scenes)
            .map(|s| self.rows.iter().map(|r| r.ms.get(s).copied().unwrap_or(0.0)).sum())
            .collect();
        median(&sorted(cumulative))
    }
}

/// One scene of an evaluation: its guide (with the truth) and what the pipeline sees of it.
struct EvalScene {
    seed: u64,
    guide: Guide,
    observation: Observation,
    /// Guide pixels per instance id.
    pixels: Vec<usize>,
}

impl EvalScene {
    fn truth(&self) -> Result<&Layout> {
        self.guide
            .truth
            .as_ref()
            .ok_or_else(|| PipelineError::Other("procedural guides carry their truth".into()))
    }
}

/// An evaluation of one pipeline on procedural guides from one library.
pub struct Evaluation<'a> {
    pipeline: &'a mut Pipeline,
    guides: &'a mut ProceduralGuide,
    config: EvalConfig,
    vocabulary: Vocabulary,
}

impl<'a> Evaluation<'a> {
    pub fn new(pipeline: &'a mut Pipeline, guides: &'a mut ProceduralGuide, config: EvalConfig) -> Self {
        let vocabulary = Vocabulary::from_records(&pipeline.index().assets);
        Evaluation {
            pipeline,
            guides,
            config,
            vocabulary,
        }
    }

    fn scene(&mut self, s: usize) -> Result<EvalScene> {
        let seed = self.config.seed + s as u64;
        let prompt = (self.config.prompt.clone()).unwrap_or_else(|| PROMPTS[s % PROMPTS.len()].into());
        let guide = self.guides.draw(&GuideRequest {
            prompt,
            seed,
            size: self.config.size,
            ..Default::default()
        })?;
        let mut observation = self
            .config
            .perception
            .observe(&guide.observation, &self.vocabulary, seed);
        if self.config.truth_hints {
            observation.relation_hints = guide.truth.as_ref().map(truth_hints).unwrap_or_default();
        }
        let objects = guide.truth.as_ref().map_or(0, |t| t.objects.len());
        let pixels = guide.observation.pixel_counts(objects + 1);
        Ok(EvalScene {
            seed,
            guide,
            observation,
            pixels,
        })
    }

    /// The scores of `layout` against the scene's truth, for the objects the guide shows.
    fn score(&self, scene: &EvalScene, layout: &Layout) -> Result<Vec<ObjectScore>> {
        let min = self.config.min_pixels;
        let shown = |i: usize| scene.pixels.get(i + 1).is_some_and(|&p| p >= min);
        let library = &self.guides.library;
        let symmetry = |id: &str| library.record(id).map(|r| r.symmetry()).unwrap_or_default();
        Ok(score_layout(scene.truth()?, layout, shown, symmetry))
    }

    /// Tables 3 and 4 over the configured scenes.
    pub fn fidelity(&mut self) -> Result<FidelityReport> {
        let mut report = FidelityReport {
            config: self.config.clone(),
            refinement: self.pipeline.refine_options().stages(),
            table: FidelityTable::default(),
            unrefined: FidelityTable::default(),
            objects: Vec::new(),
            object_seeds: Vec::new(),
            depth_errors: Vec::new(),
            depth_corrections: Vec::new(),
            consistency: Consistency::default(),
            physical: PhysicalTotals::default(),
            reconstruction_ms: Vec::new(),
            reconstruction_parts_ms: Default::default(),
            refinement_ms: Vec::new(),
        };
        let mut unrefined_scores = Vec::new();
        for s in 0..self.config.scenes {
            let scene = self.scene(s)?;
            // A relative answer is no depth to score against the truth's.
            if !matches!(self.config.perception, EvalPerception::Exact)
                && scene.observation.provenance.depth_source != crate::guide::DepthSource::Relative
            {
                report
                    .depth_errors
                    .push(depth_error(&scene.observation.depth, &scene.guide.observation.depth));
            }
            let generated = self
                .pipeline
                .generate(&scene.observation, scene.seed, &format!("eval-{}", scene.seed))?;
            let layout = generated.layout;
            report
                .depth_corrections
                .push(layout.provenance.depth_correction.clone());
            let v = validity(&layout, self.pipeline.shapes());
            report.physical.objects += v.objects;
            report.physical.supported += v.supported;
            report.physical.intersecting_pairs += v.intersecting_pairs;
            let timings = &layout.provenance.stage_timings_ms;
            report.refinement_ms.push(timings.refinement_ms());
            report.reconstruction_ms.push(timings.reconstruction_ms());
            for (part, stage) in report.reconstruction_parts_ms.iter_mut().zip([
                Stage::Analysis,
                Stage::DepthScale,
                Stage::ReconstructTotal,
            ]) {
                part.push(timings.ms(stage));
            }
            unrefined_scores.extend(self.score(&scene, &generated.unrefined)?);
            let scored = self.score(&scene, &layout)?;
            let (same, groups) = consistency(&scored);
            report.consistency.consistent += same;
            report.consistency.groups += groups;
            report
                .object_seeds
                .extend(std::iter::repeat_n(scene.seed, scored.len()));
            report.objects.extend(scored);
        }
        report.table = FidelityTable::of(&report.objects);
        report.unrefined = FidelityTable::of(&unrefined_scores);
        report.reconstruction_ms = sorted(report.reconstruction_ms);
        report.refinement_ms = sorted(report.refinement_ms);
        report.reconstruction_parts_ms = report.reconstruction_parts_ms.map(sorted);
        Ok(report)
    }

    /// Table 7: every configured scene through each row's rotation stages. Leaves the pipeline
    /// with the last row's options.
    pub fn rotation_ablation(&mut self) -> Result<Vec<RotationRow>> {
        let mut rows: Vec<RotationRow> = ROTATION_ABLATION
            .iter()
            .map(|&(name, homography, obb, depth_fit)| RotationRow {
                name,
                homography,
                obb,
                depth_fit,
                errors: Vec::new(),
            })
            .collect();
        for s in 0..self.config.scenes {
            let scene = self.scene(s)?;
            for row in &mut rows {
                self.pipeline.set_options(ReconstructOptions {
                    use_homography: row.homography,
                    use_obb: row.obb,
                    depth_fit: row.depth_fit,
                    ..*self.pipeline.options()
                });
                let (layout, _) = self
                    .pipeline
                    .run(&scene.observation, scene.seed, &format!("eval-{}", scene.seed))?;
                let scores = self.score(&scene, &layout)?;
                row.errors
                    .extend(scores.iter().filter(|s| s.recovered).map(|s| s.rotation_error));
            }
        }
        Ok(rows)
    }

    /// Table 8: the unrefined layout, then each refinement stage alone on the previous stage's
    /// layout, through the pipeline's own `refine`. Leaves the pipeline without refinement.
    pub fn refinement_ablation(&mut self) -> Result<RefinementAblation> {
        const STAGES: [&str; 4] = ["initial", "+ local", "+ global", "+ physics"];
        let mut ablation = RefinementAblation {
            rows: STAGES
                .iter()
                .map(|&name| RefinementRow {
                    name,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        let global_options = self.pipeline.refine_options().global_options.clone();
        self.pipeline.set_refine(RefineOptions::none());
        for s in 0..self.config.scenes {
            let scene = self.scene(s)?;
            let g = self
                .pipeline
                .generate(&scene.observation, scene.seed, &format!("eval-{}", scene.seed))?;
            let mut layouts = vec![(g.unrefined.clone(), 0.0)];
            let mut l = g.unrefined;
            for (stage, key) in [Stage::RefineLocal, Stage::RefineGlobal, Stage::RefinePhysics]
                .into_iter()
                .enumerate()
            {
                let only = RefineOptions {
                    local: stage == 0,
                    global: stage == 1,
                    physics: stage == 2,
                    global_options: global_options.clone(),
                    ..Default::default()
                };
                let report = refine(&mut l, self.pipeline.index(), self.pipeline.shapes(), &only);
                ablation.violations += report.global.violations.len() + report.physics.violations.len();
                ablation.largest_physics_m = ablation.largest_physics_m.max(report.physics.largest_displacement_m);
                ablation.dynamic += report.physics.dynamic;
                // The stage's own time, with the proxies global and physics build first.
                let t = &l.provenance.stage_timings_ms;
                let proxies = if stage > 0 { t.ms(Stage::RefineProxies) } else { 0.0 };
                layouts.push((l.clone(), t.ms(key) + proxies));
            }
            for ((layout, ms), row) in layouts.iter().zip(&mut ablation.rows) {
                row.scores.extend(self.score(&scene, layout)?);
                let v = validity(layout, self.pipeline.shapes());
                row.objects += v.objects;
                row.supported += v.supported;
                row.intersecting_pairs += v.intersecting_pairs;
                row.ms.push(*ms);
            }
        }
        Ok(ablation)
    }
}
