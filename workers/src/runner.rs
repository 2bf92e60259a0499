//! Running generation jobs: the handler a queue worker (or the in-process queue) calls for each
//! job, owning the pipeline, the guide source and a renderer.

use std::path::Path;
use std::sync::{Arc, Mutex};

use imaginarium_indexer::render::{GpuContext, Renderer};
use imaginarium_shared::job::{Job, JobSpec};

use crate::Result;
use crate::dataset::DatasetWriter;
use crate::guide::procedural::ProceduralGuide;
use crate::guide::{GuideRequest, GuideSource};
use crate::output::write_layout;
use crate::pipeline::{Pipeline, write_scene};
use crate::queue::{Handler, JobFailure};

struct State {
    pipeline: Pipeline,
    guides: ProceduralGuide,
    ctx: GpuContext,
    renderer: Renderer,
}

pub struct JobRunner {
    state: Mutex<State>,
    pub dataset: DatasetWriter,
    /// Guide image side for jobs that do not say.
    pub size: u32,
}

impl JobRunner {
    pub fn new(catalog: &Path, index: &Path, dataset: &Path) -> Result<JobRunner> {
        let pipeline = Pipeline::open(catalog, index)?;
        let guides = ProceduralGuide::new(catalog)?;
        let ctx = GpuContext::new()?;
        let mut renderer = Renderer::new(&ctx);
        renderer.settings.background = [0.75, 0.78, 0.82];
        Ok(JobRunner {
            state: Mutex::new(State {
                pipeline,
                guides,
                ctx,
                renderer,
            }),
            dataset: DatasetWriter::new(dataset),
            size: 512,
        })
    }

    /// One job: skipped when its scene exists; bad jobs fail permanently, anything else retryably.
    pub fn run(&self, job: &Job) -> std::result::Result<(), JobFailure> {
        let permanent = |e: crate::PipelineError| JobFailure::permanent(format!("job {}: {e}", job.job_id));
        if self.dataset.exists(job).map_err(permanent)? {
            return Ok(());
        }
        let JobSpec::Generate { prompt, guide_image } = &job.spec else {
            return Err(JobFailure::permanent(format!(
                "job {}: index-shard jobs are not handled by this worker yet",
                job.job_id
            )));
        };
        let Some(prompt) = prompt else {
            let image = guide_image.as_deref().unwrap_or("");
            return Err(JobFailure::permanent(format!(
                "job {}: guide_image jobs ({image}) are not handled by queue workers yet; use `imaginarium reconstruct`",
                job.job_id
            )));
        };
        let size = job
            .options
            .get("size")
            .and_then(|v| v.as_u64())
            .map(|v| v as u32)
            .unwrap_or(self.size);
        let mut state = self
            .state
            .lock()
            .map_err(|_| JobFailure::retryable("worker state poisoned"))?;
        let State {
            pipeline,
            guides,
            ctx,
            renderer,
        } = &mut *state;
        let guide = guides
            .guide(&GuideRequest {
                prompt: prompt.clone(),
                seed: job.seed,
                size,
            })
            .map_err(|e| JobFailure::retryable(e.to_string()))?;
        let (layout, _) = pipeline
            .run(&guide.observation, job.seed, &job.job_id)
            .map_err(|e| JobFailure::retryable(e.to_string()))?;
        let library = &mut pipeline.library;
        self.dataset
            .write_scene(job, |dir| {
                write_scene(dir, &guide.observation, &layout, library, ctx, renderer)?;
                if let Some(truth) = &guide.truth {
                    write_layout(&dir.join("truth_layout.json"), truth)?;
                }
                Ok(())
            })
            .map_err(|e| JobFailure::retryable(e.to_string()))?;
        Ok(())
    }

    pub fn into_handler(self) -> Handler {
        let runner = Arc::new(self);
        Arc::new(move |job: &Job| runner.run(job))
    }
}
