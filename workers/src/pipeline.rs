//! The whole generation for one guide: analysis → depth correction → reconstruction → refinement,
//! timed per stage. Writing the result is [`crate::output::folder`]'s.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use imaginarium_indexer::index::AssetIndex;
use imaginarium_indexer::ingest::read_catalog;
use imaginarium_shared::layout::{DepthCorrection, Layout, Provenance};
use imaginarium_shared::timings::Stage;

use crate::analysis::{PlacementPriors, analyse};
use crate::guide::{DepthSource, Observation};
use crate::reconstruct::{ObjectChoice, ReconstructOptions, reconstruct};
use crate::refine::{RefineOptions, RefineReport, refine};
use crate::scene::AssetLibrary;
use crate::shapes::ShapeCache;
use crate::{PipelineError, Result};

/// The generation of one worker: an index, its catalog's shapes and the options every stage runs
/// with. Built with [`Pipeline::builder`] (or [`Pipeline::open`] for the defaults); the options
/// change only through [`Pipeline::set_options`] and [`Pipeline::set_refine`].
pub struct Pipeline {
    index: AssetIndex,
    /// The target library for drawing and export, over the same shapes.
    library: AssetLibrary,
    /// Meshes, surface samples, voxels and convex parts of the target library, for reconstruction,
    /// refinement, physics and validity.
    shapes: Arc<ShapeCache>,
    priors: PlacementPriors,
    options: ReconstructOptions,
    refine: RefineOptions,
}

/// How a [`Pipeline`] is made: the index, the catalog its assets live in, and the options.
pub struct PipelineBuilder<'a> {
    catalog: &'a Path,
    index: &'a Path,
    options: ReconstructOptions,
    refine: RefineOptions,
}

impl PipelineBuilder<'_> {
    /// Reconstruction options (default: [`ReconstructOptions::default`]).
    pub fn options(mut self, options: ReconstructOptions) -> Self {
        self.options = options;
        self
    }

    /// Which refinement stages run, with their options (default: all).
    pub fn refine(mut self, refine: RefineOptions) -> Self {
        self.refine = refine;
        self
    }

    /// Opens the index and the catalog; every asset of the index must be in the catalog.
    pub fn open(self) -> Result<Pipeline> {
        let (catalog, index) = (self.catalog, self.index);
        let index = AssetIndex::open(index, None)?;
        let records = read_catalog(catalog)?;
        let shapes = Arc::new(ShapeCache::new(catalog.to_path_buf(), &records));
        let library = AssetLibrary::with_shapes(catalog, records, shapes.clone());
        if let Some(missing) = index.assets.iter().find(|a| library.record(&a.meta.id).is_none()) {
            return Err(PipelineError::Input(format!(
                "asset '{}' of the index is not in the catalog {}",
                missing.meta.id,
                catalog.display()
            )));
        }
        let mut priors = PlacementPriors::new();
        for a in &index.assets {
            priors.add(&a.meta.category, &a.meta.retrieval_class, a.placement());
        }
        Ok(Pipeline {
            index,
            library,
            shapes,
            priors,
            options: self.options,
            refine: self.refine,
        })
    }
}

/// A pipeline result with what refinement started from.
pub struct Generated {
    pub layout: Layout,
    /// The layout straight out of reconstruction, before any refinement.
    pub unrefined: Layout,
    pub choices: Vec<ObjectChoice>,
    pub refinement: RefineReport,
}

impl Pipeline {
    /// A builder over the index at `index` and the catalog its assets' meshes live in.
    pub fn builder<'a>(catalog: &'a Path, index: &'a Path) -> PipelineBuilder<'a> {
        PipelineBuilder {
            catalog,
            index,
            options: ReconstructOptions::default(),
            refine: RefineOptions::default(),
        }
    }

    /// The pipeline with default options.
    pub fn open(catalog: &Path, index: &Path) -> Result<Pipeline> {
        Pipeline::builder(catalog, index).open()
    }

    pub fn index(&self) -> &AssetIndex {
        &self.index
    }

    pub fn shapes(&self) -> &ShapeCache {
        &self.shapes
    }

    /// The target library, for drawing and exporting layouts.
    pub fn library_mut(&mut self) -> &mut AssetLibrary {
        &mut self.library
    }

    pub fn options(&self) -> &ReconstructOptions {
        &self.options
    }

    pub fn set_options(&mut self, options: ReconstructOptions) {
        self.options = options;
    }

    pub fn refine_options(&self) -> &RefineOptions {
        &self.refine
    }

    pub fn set_refine(&mut self, refine: RefineOptions) {
        self.refine = refine;
    }

    /// Observation in, layout out. Same observation, seed and index give the same layout.
    pub fn run(&self, observation: &Observation, seed: u64, job_id: &str) -> Result<(Layout, Vec<ObjectChoice>)> {
        let g = self.generate(observation, seed, job_id)?;
        Ok((g.layout, g.choices))
    }

    /// [`Pipeline::run`], keeping the unrefined layout and what refinement did.
    pub fn generate(&self, observation: &Observation, seed: u64, job_id: &str) -> Result<Generated> {
        let t = Instant::now();
        observation.validate()?;
        // A relative model's inverse depth is made metric from the room's angles and the objects'
        // typical heights first; what follows then treats it as a metric model's estimate.
        let metric;
        let observation = if observation.provenance.depth_source == DepthSource::Relative {
            let (made, fit) = crate::analysis::metric_from_relative(observation, &category_heights(&self.index), seed)?;
            tracing::debug!(seed, ?fit, "relative depth made metric");
            metric = made;
            &metric
        } else {
            observation
        };
        // What the pipeline works on: the guide with its masks grown over the rim a segmenter left
        // unlabelled (on the depth as it came: the denoising then reads the grown masks), its
        // depth denoised, then straightened where the floor and walls show a warp, then rescaled
        // where the assets' heights show a scale.
        let reclaimed;
        let observation = if self.options.reclaim_mask_gaps {
            let started = Instant::now();
            let (grown, pixels) = crate::analysis::reclaim_gaps(observation);
            let ms = started.elapsed().as_secs_f64() * 1e3;
            tracing::debug!(seed, pixels, ms, "mask gaps reclaimed");
            reclaimed = grown;
            &reclaimed
        } else {
            observation
        };
        let mut current = crate::analysis::denoise_depth(observation);
        let mut analysis = analyse(&current, &self.priors, seed)?;
        let analysis_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let mut depth_correction: Option<DepthCorrection> = None;
        if self.options.depth_scale {
            if let Some(warp) = crate::analysis::measure_warp(&current, &analysis) {
                tracing::debug!(seed, largest = warp.largest_deviation(), "depth warp measured");
                current = warp.apply(&current);
                analysis = analyse(&current, &self.priors, seed)?;
                depth_correction = Some(DepthCorrection {
                    warp: Some(warp.field),
                    ..DepthCorrection::IDENTITY
                });
            }
            // The depth's scale from the retrieved assets' real heights: a quick pass (retrieval
            // and templates, no depth fit), then the scene again on corrected depth where it is off.
            let quick = ReconstructOptions {
                depth_fit: false,
                groups: false,
                ..self.options
            };
            let (probe, probe_choices) = reconstruct(
                &current,
                &analysis,
                &self.index,
                &self.shapes,
                &quick,
                Provenance::default(),
            )?;
            let evidence =
                crate::reconstruct::height_evidence(&current, &analysis, &probe, &probe_choices, &self.index);
            for e in &evidence {
                tracing::debug!(
                    seed,
                    observed_m = e.observed_m,
                    real_m = e.real_m,
                    depth_m = e.depth_m,
                    score = e.retrieval_score,
                    "depth scale evidence"
                );
            }
            if let Some(c) = crate::reconstruct::depth_scale::estimate(&evidence) {
                tracing::debug!(
                    seed,
                    scale = c.scale,
                    shift_m = c.shift_m,
                    objects = c.objects,
                    "depth scale correction"
                );
                current = crate::reconstruct::corrected_depth(&current, &c);
                analysis = analyse(&current, &self.priors, seed)?;
                depth_correction = Some(DepthCorrection {
                    warp: depth_correction.take().and_then(|d| d.warp),
                    ..c
                });
            }
        }
        let observation = &current;
        let depth_scale_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut provenance = Provenance {
            job_id: job_id.to_owned(),
            seed,
            guide_hash: blake3::hash(&observation.rgba).to_hex().to_string(),
            depth_correction,
            backends: observation.provenance.backends.clone(),
            violations: observation.provenance.notes.clone(),
            stage_timings_ms: observation.provenance.timings.clone(),
            ..Default::default()
        };
        provenance.stage_timings_ms.insert_ms(Stage::Analysis, analysis_ms);
        if self.options.depth_scale {
            provenance.stage_timings_ms.insert_ms(Stage::DepthScale, depth_scale_ms);
        }
        provenance.violations.extend(analysis.notes.iter().cloned());
        provenance
            .versions
            .insert("imaginarium".into(), env!("CARGO_PKG_VERSION").into());
        provenance.versions.insert(
            "index_extractor".into(),
            self.index.manifest.extractor_signature.clone(),
        );
        let (mut layout, choices) = reconstruct(
            observation,
            &analysis,
            &self.index,
            &self.shapes,
            &self.options,
            provenance,
        )?;
        if self.options.scene_scale.applies_to(observation.provenance.depth_source) {
            // What is left of the depth's scale error, from the fitted assets' own sizes.
            let is_room = |id: u32| {
                observation
                    .labels
                    .get(&id)
                    .is_some_and(|l| crate::guide::is_room_surface(l))
            };
            let view = crate::reconstruct::silhouette::MaskView::new(
                &observation.instances,
                &observation.depth,
                observation.width,
                observation.height,
                &is_room,
            );
            let outline = |o: &imaginarium_shared::layout::PlacedObject, c: &crate::reconstruct::ObjectChoice| {
                let samples = self.shapes.surface(&o.asset_id)?;
                crate::reconstruct::silhouette::log_mask_over_outline(o, &samples, &layout.camera, &view, c.instance)
            };
            let votes = crate::reconstruct::scene_scale::votes(&layout, &choices, &self.index, outline);
            tracing::debug!(seed, ?votes, "scene scale votes");
            let calibration =
                crate::reconstruct::scene_scale::Calibration::for_depth(observation.provenance.depth_source);
            if let Some(factor) = crate::reconstruct::scene_scale::estimate(&votes, calibration) {
                tracing::debug!(seed, factor, votes = votes.len(), "scene rescaled by the fitted sizes");
                crate::reconstruct::scene_scale::rescale(&mut layout, factor);
                layout
                    .provenance
                    .depth_correction
                    .get_or_insert(DepthCorrection::IDENTITY)
                    .scale *= factor;
            }
        }
        let unrefined = layout.clone();
        let refinement = refine(&mut layout, &self.index, &self.shapes, &self.refine);
        Ok(Generated {
            layout,
            unrefined,
            choices,
            refinement,
        })
    }
}

/// The median height (m) of each category's assets: what an object of the category is expected to
/// measure before its asset is retrieved.
fn category_heights(index: &AssetIndex) -> BTreeMap<String, f32> {
    let mut heights: BTreeMap<String, Vec<f32>> = BTreeMap::new();
    for a in index.assets.iter().filter(|a| a.extent_m[2] > 0.0) {
        heights.entry(a.meta.category.clone()).or_default().push(a.extent_m[2]);
    }
    heights
        .into_iter()
        .map(|(category, hs)| (category, imaginarium_shared::geometry::linalg::median(hs)))
        .collect()
}
