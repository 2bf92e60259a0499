//! The dataset on disk (`DESIGN.md` §4). Each job's outputs are one folder keyed by its job id,
//! written whole into a temporary folder and renamed into place, so a redelivered job finds its
//! folder and never writes it twice. Next to the folders, each worker appends scene and object rows
//! to Parquet part files ([`parts`]); [`compact`] merges them into `scenes.parquet` and
//! `objects.parquet` and [`verify`] checks the result against the folders.
//!
//! The folders are the truth: a row lost with a killed worker is rebuilt from its folder's
//! `job.json` and `layout.json` at compaction.

pub mod compact;
pub mod parts;

use std::path::{Path, PathBuf};

use imaginarium_shared::job::{Job, JobSpec};

use crate::roots::resolve_output;
use crate::{PipelineError, Result};

/// The job message, kept in every output folder so its rows can be rebuilt.
pub const JOB_FILE: &str = "job.json";
/// The file whose presence marks a finished scene.
pub const SCENE_MARKER: &str = "layout.json";
/// The file whose presence marks a finished index shard.
pub const INDEX_MARKER: &str = "manifest.json";

/// Prefix of the temporary folders of jobs in flight (hidden, so listings skip them).
const TEMP_PREFIX: &str = ".";
const TEMP_INFIX: &str = ".tmp-";

pub struct DatasetWriter {
    pub root: PathBuf,
}

/// The file that says a job's outputs are complete.
pub fn completion_marker(job: &Job) -> &'static str {
    match job.spec {
        JobSpec::Generate { .. } => SCENE_MARKER,
        JobSpec::IndexShard { .. } => INDEX_MARKER,
    }
}

/// Whether a folder name is a temporary folder of a job in flight, and of which job.
pub fn temp_job_id(name: &str) -> Option<&str> {
    let rest = name.strip_prefix(TEMP_PREFIX)?;
    rest.find(TEMP_INFIX).map(|i| &rest[..i])
}

impl DatasetWriter {
    pub fn new(root: impl Into<PathBuf>) -> DatasetWriter {
        DatasetWriter { root: root.into() }
    }

    /// Where a job's outputs go: `<root>/<job.output>/<job_id>`, refused when `output` leaves the root.
    pub fn job_dir(&self, job: &Job) -> Result<PathBuf> {
        Ok(resolve_output(&self.root, "output", &job.output)
            .map_err(|e| PipelineError::Input(e.to_string()))?
            .join(&job.job_id))
    }

    /// Whether the job's outputs are already complete.
    pub fn exists(&self, job: &Job) -> Result<bool> {
        Ok(self.job_dir(job)?.join(completion_marker(job)).is_file())
    }

    /// How many scenes under `output` are complete (temporary folders of jobs in flight excluded).
    pub fn completed(&self, output: &str) -> Result<usize> {
        let dir = resolve_output(&self.root, "output", output).map_err(|e| PipelineError::Input(e.to_string()))?;
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Ok(0);
        };
        Ok(entries
            .flatten()
            .filter(|e| e.path().join(SCENE_MARKER).is_file())
            .count())
    }

    /// Runs `write` into a fresh temporary folder (which gets `job.json` first) and renames it
    /// into place. Returns false when the outputs already existed (a redelivery), in which case
    /// nothing changes.
    pub fn write_outputs(&self, job: &Job, write: impl FnOnce(&Path) -> Result<()>) -> Result<bool> {
        let dir = self.job_dir(job)?;
        let marker = completion_marker(job);
        if dir.join(marker).is_file() {
            return Ok(false);
        }
        let io = |p: &Path, e: std::io::Error| PipelineError::Other(format!("{}: {e}", p.display()));
        let parent = dir.parent().unwrap_or(&self.root).to_path_buf();
        std::fs::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
        let tmp = parent.join(format!("{TEMP_PREFIX}{}{TEMP_INFIX}{}", job.job_id, std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
        let message = serde_json::to_vec_pretty(job).map_err(|e| PipelineError::Other(e.to_string()))?;
        std::fs::write(tmp.join(JOB_FILE), message).map_err(|e| io(&tmp, e))?;
        write(&tmp)?;
        // A folder left by an earlier, killed attempt is incomplete (no marker): replace it.
        if dir.is_dir() && !dir.join(marker).is_file() {
            let _ = std::fs::remove_dir_all(&dir);
        }
        match std::fs::rename(&tmp, &dir) {
            Ok(()) => Ok(true),
            // Another worker finished the same job first: keep theirs.
            Err(_) if dir.join(marker).is_file() => {
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(false)
            }
            Err(e) => Err(io(&dir, e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str, output: &str) -> Job {
        serde_json::from_value(serde_json::json!({
            "version": 1, "job_id": id, "kind": "generate", "prompt": "a room", "seed": 1, "output": output
        }))
        .unwrap()
    }

    #[test]
    fn outputs_are_written_once_and_stay_inside_the_dataset() {
        let tmp = tempfile::tempdir().unwrap();
        let w = DatasetWriter::new(tmp.path());
        let j = job("a1", "scenes");
        let write =
            |dir: &Path| std::fs::write(dir.join(SCENE_MARKER), b"{}").map_err(|e| PipelineError::Other(e.to_string()));
        assert!(w.write_outputs(&j, write).unwrap());
        assert!(
            !w.write_outputs(&j, |_| panic!("a finished job is not run again"))
                .unwrap()
        );
        assert!(tmp.path().join("scenes/a1/job.json").is_file());
        assert_eq!(w.completed("scenes").unwrap(), 1);
        for bad in ["../escape", "/etc", "a/../../b"] {
            let e = w.write_outputs(&job("b", bad), write).unwrap_err().to_string();
            assert!(e.contains("relative path"), "{bad}: {e}");
        }
        assert_eq!(temp_job_id(".a1.tmp-42"), Some("a1"));
        assert_eq!(temp_job_id("a1"), None);
    }
}
