//! Per-worker Parquet part files of scene and object rows. A worker buffers the rows of the
//! scenes it finished and writes them as one part (`parts/<worker>-<seq>.objects.parquet`, then
//! `….scenes.parquet`, each atomically) every `flush_every` scenes and when it stops. A part counts
//! once its scenes file exists; rows still buffered when a worker is killed are rebuilt from the
//! scene folders by compaction.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use imaginarium_indexer::store::write_parquet;
use imaginarium_shared::dataset::{
    ObjectRow, SceneRow, objects_schema, objects_to_batch, scenes_schema, scenes_to_batch,
};

use crate::{PipelineError, Result};

pub const PARTS_DIR: &str = "parts";
pub const SCENES_SUFFIX: &str = ".scenes.parquet";
pub const OBJECTS_SUFFIX: &str = ".objects.parquet";

#[derive(Default)]
struct Buffer {
    scenes: Vec<SceneRow>,
    objects: Vec<ObjectRow>,
    next_part: u32,
}

pub struct PartWriter {
    dir: PathBuf,
    worker: String,
    pub flush_every: usize,
    buffer: Mutex<Buffer>,
}

/// A name no other worker process shares: process id and start time.
pub fn worker_name() -> String {
    let millis = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    format!("w{}-{millis}", std::process::id())
}

impl PartWriter {
    pub fn new(dataset_root: &Path, worker: impl Into<String>) -> PartWriter {
        PartWriter {
            dir: dataset_root.join(PARTS_DIR),
            worker: worker.into(),
            flush_every: 64,
            buffer: Mutex::new(Buffer::default()),
        }
    }

    /// Buffers one finished scene's rows; writes a part when enough have gathered.
    pub fn add(&self, scene: SceneRow, objects: Vec<ObjectRow>) -> Result<()> {
        let mut b = self.lock()?;
        b.scenes.push(scene);
        b.objects.extend(objects);
        if b.scenes.len() >= self.flush_every.max(1) {
            self.write(&mut b)?;
        }
        Ok(())
    }

    /// Writes whatever is buffered as a part.
    pub fn flush(&self) -> Result<()> {
        let mut b = self.lock()?;
        self.write(&mut b)
    }

    fn lock(&self) -> Result<std::sync::MutexGuard<'_, Buffer>> {
        self.buffer
            .lock()
            .map_err(|_| PipelineError::Other("part buffer poisoned".into()))
    }

    fn write(&self, b: &mut Buffer) -> Result<()> {
        if b.scenes.is_empty() {
            return Ok(());
        }
        std::fs::create_dir_all(&self.dir).map_err(|e| PipelineError::Other(format!("{}: {e}", self.dir.display())))?;
        let stem = format!("{}-{:06}", self.worker, b.next_part);
        let shared = |e: imaginarium_shared::Error| PipelineError::Other(e.to_string());
        write_parquet(
            &self.dir.join(format!("{stem}{OBJECTS_SUFFIX}")),
            &[objects_to_batch(&b.objects).map_err(shared)?],
            objects_schema(),
        )?;
        write_parquet(
            &self.dir.join(format!("{stem}{SCENES_SUFFIX}")),
            &[scenes_to_batch(&b.scenes).map_err(shared)?],
            scenes_schema(),
        )?;
        b.scenes.clear();
        b.objects.clear();
        b.next_part += 1;
        Ok(())
    }
}

impl Drop for PartWriter {
    fn drop(&mut self) {
        if let Err(e) = self.flush() {
            tracing::error!("rows of finished scenes not written to a part ({e}); compaction will rebuild them");
        }
    }
}
