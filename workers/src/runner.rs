//! Running jobs: the handler a queue worker (or the in-process queue) calls for each job. It owns
//! the pipeline, the guide sources (chosen by name: one for prompts, the `image` source for user
//! images) and a renderer; it resolves every path a job names against the configured roots; it
//! writes the job's folder atomically and its rows to the worker's part files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use imaginarium_indexer::index::{IndexOptions, Shard, build_index};
use imaginarium_indexer::render::{Framing, GpuContext, Renderer};
use imaginarium_shared::dataset::rows_for_scene;
use imaginarium_shared::job::{Job, JobSpec};
use imaginarium_shared::timings::{Stage, StageTimings};

use crate::Result;
use crate::dataset::DatasetWriter;
use crate::dataset::parts::{PartWriter, worker_name};
use crate::guide::http_images::HttpImagesConfig;
use crate::guide::image::ImageGuideFiles;
use crate::guide::models::{ModelPerception, PerceptionConfig};
use crate::guide::registry::{GuideSourceKind, PerceptionKind, SourceConfig};
use crate::guide::{GuideRequest, GuideSource};
use crate::metrics::Metrics;
use crate::output::export::SceneFormat;
use crate::output::folder::{SceneOutput, write_scene};
use crate::output::scene_glb::{MeshStorage, SceneContext};
use crate::output::write_layout;
use crate::pipeline::Pipeline;
use crate::queue::{Handler, JobFailure};
use crate::roots::Roots;

/// What one job at a time uses: the pipeline (its asset library loads meshes as scenes need them)
/// and the renderer of the scene's pictures.
struct State {
    pipeline: Pipeline,
    ctx: GpuContext,
    renderer: Renderer,
}

/// Which guide source serves prompt jobs, and how the `image` source sees user images.
#[derive(Debug, Clone, PartialEq)]
pub struct GuideConfig {
    pub prompts: GuideSourceKind,
    pub perception: PerceptionKind,
    /// The models of the `models` perception, loaded once per runner.
    pub models: PerceptionConfig,
    /// The image generator of the `http-images` source.
    pub http_images: Option<HttpImagesConfig>,
}

impl Default for GuideConfig {
    fn default() -> Self {
        GuideConfig {
            prompts: GuideSourceKind::Procedural,
            perception: PerceptionKind::Models,
            models: PerceptionConfig::default(),
            http_images: None,
        }
    }
}

/// What the runner's guide sources are opened from.
struct Sources {
    catalog: PathBuf,
    perception: PerceptionKind,
    models: Arc<ModelPerception>,
    http_images: Option<HttpImagesConfig>,
    default_prompts: GuideSourceKind,
}

impl Sources {
    fn config(&self) -> SourceConfig<'_> {
        SourceConfig {
            catalog: &self.catalog,
            perception: self.perception,
            models: self.models.clone(),
            http_images: self.http_images.as_ref(),
        }
    }
}

pub struct JobRunner {
    state: Mutex<State>,
    /// Guides of prompt jobs, by source: the default opened at start, others when a job asks.
    /// Guides are made outside `state`, so that jobs running at once perceive their pictures
    /// together (a batched model runs them as one) while another job's layout is optimised.
    prompted: Mutex<BTreeMap<GuideSourceKind, Arc<dyn GuideSource>>>,
    /// Guides of image jobs.
    images: Box<dyn GuideSource>,
    /// What opens another guide source when a job asks for one.
    sources: Sources,
    pub dataset: DatasetWriter,
    pub parts: Arc<PartWriter>,
    /// Where jobs may read inputs from (guide images, catalogs to index).
    pub roots: Roots,
    /// Guide image side for jobs that do not say.
    pub size: u32,
    /// Largest user guide image read (0: the default cap).
    pub max_guide_pixels: u64,
    /// How each scene.glb holds the asset meshes.
    pub meshes: MeshStorage,
    /// The scene files each job writes (`layout-json`, what marks a finished scene, always).
    pub formats: Vec<SceneFormat>,
    pub metrics: Option<Arc<Metrics>>,
}

fn permanent(job: &Job) -> impl Fn(crate::PipelineError) -> JobFailure + '_ {
    move |e| JobFailure::permanent(format!("job {}: {e}", job.job_id))
}

fn retryable(job: &Job) -> impl Fn(crate::PipelineError) -> JobFailure + '_ {
    move |e| match e {
        // Bad input stays bad however often it is tried.
        crate::PipelineError::Input(_) => JobFailure::permanent(format!("job {}: {e}", job.job_id)),
        _ => JobFailure::retryable(format!("job {}: {e}", job.job_id)),
    }
}

impl JobRunner {
    /// A runner over the catalog and its index writing into `dataset`; jobs may read from the
    /// catalog's folder (add more to [`JobRunner::roots`]).
    pub fn new(catalog: &Path, index: &Path, dataset: &Path, guides: GuideConfig) -> Result<JobRunner> {
        let pipeline = Pipeline::open(catalog, index)?;
        let sources = Sources {
            catalog: catalog.to_path_buf(),
            perception: guides.perception,
            models: Arc::new(ModelPerception::open(&guides.models, catalog)?),
            http_images: guides.http_images,
            default_prompts: guides.prompts,
        };
        let prompted = BTreeMap::from([(guides.prompts, Arc::from(guides.prompts.open(&sources.config())?))]);
        let images = GuideSourceKind::Image.open(&sources.config())?;
        let ctx = GpuContext::new()?;
        let mut renderer = Renderer::new(&ctx);
        renderer.settings.background = [0.75, 0.78, 0.82];
        let inputs = vec![
            catalog
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_else(|| PathBuf::from(".")),
        ];
        Ok(JobRunner {
            sources,
            state: Mutex::new(State {
                pipeline,
                ctx,
                renderer,
            }),
            prompted: Mutex::new(prompted),
            images,
            dataset: DatasetWriter::new(dataset),
            parts: Arc::new(PartWriter::new(dataset, worker_name())),
            roots: Roots::new(inputs, dataset.to_path_buf()),
            size: 512,
            max_guide_pixels: 0,
            meshes: MeshStorage::Embedded,
            formats: SceneFormat::DEFAULT.to_vec(),
            metrics: None,
        })
    }

    /// One job: skipped when its outputs exist; bad input fails permanently, anything else
    /// retryably.
    pub fn run(&self, job: &Job) -> std::result::Result<(), JobFailure> {
        let _span = tracing::info_span!("job", job_id = %job.job_id).entered();
        if self.dataset.exists(job).map_err(permanent(job))? {
            return Ok(());
        }
        match &job.spec {
            JobSpec::Generate { prompt, guide_image } => self.generate(job, prompt.as_deref(), guide_image.as_deref()),
            JobSpec::IndexShard { catalog, shard, shards } => self.index_shard(job, catalog, *shard, *shards),
        }
    }

    fn path_option(
        &self,
        job: &Job,
        key: &str,
        path: Option<&str>,
    ) -> std::result::Result<Option<PathBuf>, JobFailure> {
        path.map(|p| {
            self.roots
                .input(key, p)
                .map_err(|e| JobFailure::permanent(format!("job {}: {e}", job.job_id)))
        })
        .transpose()
    }

    /// The files of a user's image job, every one resolved inside the input roots.
    fn image_files(&self, job: &Job, image: &str) -> std::result::Result<ImageGuideFiles, JobFailure> {
        Ok(ImageGuideFiles {
            image: self
                .roots
                .input("guide_image", image)
                .map_err(|e| JobFailure::permanent(format!("job {}: {e}", job.job_id)))?,
            depth: self.path_option(job, "depth", job.options.depth.as_deref())?,
            instances: self.path_option(job, "instances", job.options.instances.as_deref())?,
            labels: self.path_option(job, "labels", job.options.labels.as_deref())?,
            depth_kind: job.options.depth_kind.unwrap_or_default(),
            profile: job.options.perception.clone(),
            fov_deg: job.options.fov_deg,
            max_pixels: self.max_guide_pixels,
        })
    }

    fn generate(&self, job: &Job, prompt: Option<&str>, image: Option<&str>) -> std::result::Result<(), JobFailure> {
        let size = job.options.size.unwrap_or(self.size);
        let guide = match (prompt, image) {
            // What is wrong with a user's files stays wrong (permanent); a model that failed to
            // run may run on another try.
            (_, Some(image)) => self
                .images
                .guide(&GuideRequest {
                    seed: job.seed,
                    size,
                    image: Some(self.image_files(job, image)?),
                    ..Default::default()
                })
                .map_err(retryable(job))?,
            (Some(prompt), None) => {
                let kind = job
                    .options
                    .guide
                    .map_or(self.sources.default_prompts, GuideSourceKind::from);
                self.prompt_source(job, kind)?
                    .guide(&GuideRequest {
                        prompt: prompt.to_owned(),
                        seed: job.seed,
                        size,
                        perception: job.options.perception.clone(),
                        ..Default::default()
                    })
                    .map_err(retryable(job))?
            }
            (None, None) => {
                return Err(JobFailure::permanent(format!(
                    "job {}: no prompt and no guide_image",
                    job.job_id
                )));
            }
        };
        let (observation, truth) = (guide.observation, guide.truth);
        let mut state = self
            .state
            .lock()
            .map_err(|_| JobFailure::retryable("worker state poisoned"))?;
        let State {
            pipeline,
            ctx,
            renderer,
        } = &mut *state;
        let generated = pipeline
            .generate(&observation, job.seed, &job.job_id)
            .map_err(retryable(job))?;
        let (layout, unrefined) = (generated.layout, generated.unrefined);
        let library = pipeline.library_mut();
        let written = self
            .dataset
            .write_outputs(job, |dir| {
                let context = SceneContext {
                    meshes: self.meshes,
                    prompt: prompt.map(str::to_owned),
                };
                let scene = SceneOutput {
                    layout: &layout,
                    unrefined: Some(&unrefined),
                    formats: &SceneFormat::with_layout(&self.formats),
                    context: &context,
                };
                write_scene(dir, &observation, &scene, library, ctx, renderer)?;
                if let Some(truth) = &truth {
                    write_layout(&dir.join("truth_layout.json"), truth)?;
                }
                Ok(())
            })
            .map_err(retryable(job))?;
        if let Some(m) = &self.metrics {
            m.observe_stages(&layout.provenance.stage_timings_ms);
            m.observe_backends(&layout.provenance.stage_timings_ms, &layout.provenance.backends);
        }
        if written {
            let dir = self.dataset.job_dir(job).map_err(permanent(job))?;
            let rel = dir
                .strip_prefix(&self.dataset.root)
                .unwrap_or(&dir)
                .to_string_lossy()
                .to_string();
            let (scene, objects) = rows_for_scene(job, &rel, &layout);
            // The folder is durable already; a row that fails to write is rebuilt at compaction.
            if let Err(e) = self.parts.add(scene, objects) {
                tracing::warn!(
                    "job {}: part file not written ({e}); compaction will rebuild its row",
                    job.job_id
                );
            }
        }
        Ok(())
    }

    /// The guide source of prompt jobs of `kind`, opened when a job first asks for it; one this
    /// worker cannot open (it has no configuration for it) fails the job for good, with the reason.
    fn prompt_source(&self, job: &Job, kind: GuideSourceKind) -> std::result::Result<Arc<dyn GuideSource>, JobFailure> {
        let mut prompted = self
            .prompted
            .lock()
            .map_err(|_| JobFailure::retryable("worker guide sources poisoned"))?;
        if let Some(source) = prompted.get(&kind) {
            return Ok(Arc::clone(source));
        }
        let source: Arc<dyn GuideSource> = Arc::from(kind.open(&self.sources.config()).map_err(permanent(job))?);
        prompted.insert(kind, Arc::clone(&source));
        Ok(source)
    }

    /// Indexes one shard of a catalog into the job's folder (merge shards with `index-merge`).
    fn index_shard(&self, job: &Job, catalog: &str, shard: u32, shards: u32) -> std::result::Result<(), JobFailure> {
        let catalog = self
            .roots
            .input("catalog", catalog)
            .map_err(|e| JobFailure::permanent(format!("job {}: {e}", job.job_id)))?;
        let size = job.options.size;
        let options = IndexOptions {
            shard: Some(Shard {
                index: shard,
                count: shards,
            }),
            framing: Framing {
                size_px: size.unwrap_or(Framing::default().size_px),
                ..Default::default()
            },
            ..Default::default()
        };
        let start = std::time::Instant::now();
        self.dataset
            .write_outputs(job, |dir| {
                let report = build_index(&catalog, dir, &options, &|_, _| {})?;
                if !report.failures.is_empty() {
                    tracing::warn!("job {}: {} assets not indexed", job.job_id, report.failures.len());
                }
                Ok(())
            })
            .map_err(retryable(job))?;
        if let Some(m) = &self.metrics {
            let mut timings = StageTimings::default();
            timings.record(Stage::IndexShard, start);
            m.observe_stages(&timings);
        }
        Ok(())
    }

    pub fn into_handler(self) -> Handler {
        let runner = Arc::new(self);
        Arc::new(move |job: &Job| runner.run(job))
    }
}
