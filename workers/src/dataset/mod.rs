//! The dataset on disk. Each job's outputs are one folder keyed by its job id,
//! written whole into a temporary folder and renamed into place, so a redelivered job finds its
//! folder and never writes it twice. Next to the folders, each worker appends scene and object rows
//! to Parquet part files ([`parts`]); [`compact`] merges them into `scenes.parquet` and
//! `objects.parquet` and [`verify`] checks the result against the folders.
//!
//! The folders are the truth: a row lost with a killed worker is rebuilt from its folder's
//! `job.json` and `layout.json` at compaction.

pub mod compact;
pub mod export;
pub mod parts;

use std::path::{Path, PathBuf};

use imaginarium_shared::job::{Job, JobSpec};

use imaginarium_indexer::store::{durable, write_atomic};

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

    /// Where a job's outputs go: `<root>/<job.output>/<job_id>`, refused when `output` leaves the
    /// root, names the root itself, or lies inside another job's folder.
    pub fn job_dir(&self, job: &Job) -> Result<PathBuf> {
        let parent =
            resolve_output(&self.root, "output", &job.output).map_err(|e| PipelineError::Input(e.to_string()))?;
        let mut inside = parent.as_path();
        while inside != self.root && inside.starts_with(&self.root) {
            if inside.join(JOB_FILE).is_file() {
                return Err(PipelineError::Input(format!(
                    "output '{}' lies inside the folder of job '{}'; give a folder of its own",
                    job.output,
                    inside.file_name().unwrap_or_default().to_string_lossy()
                )));
            }
            let Some(up) = inside.parent() else { break };
            inside = up;
        }
        Ok(parent.join(&job.job_id))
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
            .filter(|e| temp_job_id(&e.file_name().to_string_lossy()).is_none())
            .filter(|e| e.path().join(SCENE_MARKER).is_file())
            .count())
    }

    /// Runs `write` into a fresh temporary folder (which gets `job.json` first) and renames it
    /// into place. Returns false when the outputs already existed (a redelivery), in which case
    /// nothing changes.
    ///
    /// Durable before it returns (and so before the message is acked): every file was fsync'd as
    /// it was written, the folder is fsync'd, renamed into place, and its parent fsync'd. Nothing
    /// the writer did not create is ever removed: a folder in the way that is not an unfinished
    /// attempt of this same job is an error, not something to replace.
    pub fn write_outputs(&self, job: &Job, write: impl FnOnce(&Path) -> Result<()>) -> Result<bool> {
        let dir = self.job_dir(job)?;
        let marker = completion_marker(job);
        if dir.join(marker).is_file() {
            return Ok(false);
        }
        let io = |p: &Path, e: std::io::Error| PipelineError::Io(format!("{}: {e}", p.display()));
        let parent = dir.parent().unwrap_or(&self.root).to_path_buf();
        durable::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
        if dir.exists() && !is_unfinished_attempt_of(&dir, job) {
            return Err(PipelineError::Input(format!(
                "{} exists and is not an output folder of job '{}'; refusing to replace it",
                dir.display(),
                job.job_id
            )));
        }
        // Each attempt its own folder, even two of one job at once in one process (a message
        // delivered twice to a worker running jobs concurrently); the first to finish is kept.
        static ATTEMPTS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let attempt = ATTEMPTS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = parent.join(format!(
            "{TEMP_PREFIX}{}{TEMP_INFIX}{}-{attempt}",
            job.job_id,
            std::process::id()
        ));
        // A leftover of an earlier process with this id and count.
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir(&tmp).map_err(|e| io(&tmp, e))?;
        let filled = (|| {
            let message = serde_json::to_vec_pretty(job).map_err(|e| PipelineError::Other(e.to_string()))?;
            write_atomic(&tmp.join(JOB_FILE), &message).map_err(|e| PipelineError::Io(e.to_string()))?;
            write(&tmp)?;
            durable::sync_dir(&tmp).map_err(|e| io(&tmp, e))
        })();
        if let Err(e) = filled {
            // A full disk, a failed render: nothing of this attempt stays behind.
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        // An unfinished attempt of this job (its own job.json, no marker) is replaced.
        if dir.is_dir() && is_unfinished_attempt_of(&dir, job) {
            let _ = std::fs::remove_dir_all(&dir);
        }
        match durable::rename(&tmp, &dir) {
            Ok(()) => {
                durable::sync_dir(&parent).map_err(|e| io(&parent, e))?;
                Ok(true)
            }
            // Another worker finished the same job first: keep theirs.
            Err(_) if dir.join(marker).is_file() => {
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(false)
            }
            Err(e) => {
                let _ = std::fs::remove_dir_all(&tmp);
                Err(io(&dir, e))
            }
        }
    }
}

/// Whether `dir` is what an interrupted attempt of `job` would leave: its own `job.json`, no
/// completion marker and no sub-folders (another job's folder is never inside one).
fn is_unfinished_attempt_of(dir: &Path, job: &Job) -> bool {
    let ours = std::fs::read(dir.join(JOB_FILE))
        .ok()
        .and_then(|b| serde_json::from_slice::<Job>(&b).ok())
        .is_some_and(|j| j.job_id == job.job_id);
    let has_subfolders = std::fs::read_dir(dir)
        .map(|entries| entries.flatten().any(|e| e.file_type().is_ok_and(|t| t.is_dir())))
        .unwrap_or(true);
    ours && !has_subfolders && !dir.join(completion_marker(job)).exists()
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

    fn write_marker(dir: &Path) -> Result<()> {
        std::fs::write(dir.join(SCENE_MARKER), b"{}").map_err(|e| PipelineError::Other(e.to_string()))
    }

    /// Regression: a job with output "." (or "") and an id naming the folder other jobs write into
    /// replaced that folder, and every scene in it was lost.
    #[test]
    fn no_job_replaces_the_dataset_or_another_jobs_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let w = DatasetWriter::new(tmp.path());
        for id in ["s1", "s2", "s3"] {
            assert!(w.write_outputs(&job(id, "scenes"), write_marker).unwrap());
        }
        for root_itself in [".", "", "./"] {
            let e = w
                .write_outputs(&job("scenes", root_itself), |_| panic!("refused before running"))
                .unwrap_err();
            assert!(matches!(e, PipelineError::Input(_)), "{root_itself:?}: {e}");
            assert!(e.to_string().contains("dataset root itself"), "{e}");
        }
        // A job folder in the way of other jobs' output folder, and one inside another job's.
        let e = w.write_outputs(&job("scenes", "x/.."), write_marker).unwrap_err();
        assert!(e.to_string().contains("relative path"), "{e}");
        std::fs::create_dir_all(tmp.path().join("a/b/c1")).unwrap();
        std::fs::write(tmp.path().join("a/b/c1/notes.txt"), b"someone's").unwrap();
        let e = w.write_outputs(&job("b", "a"), write_marker).unwrap_err();
        assert!(e.to_string().contains("refusing to replace"), "{e}");
        let e = w.write_outputs(&job("inner", "scenes/s1"), write_marker).unwrap_err();
        assert!(e.to_string().contains("inside the folder of job 's1'"), "{e}");
        assert_eq!(w.completed("scenes").unwrap(), 3, "every scene is still there");
        assert!(tmp.path().join("a/b/c1/notes.txt").is_file());
        // An unfinished attempt of the same job (its job.json, no marker) is replaced.
        let stale = tmp.path().join("scenes/s4");
        std::fs::create_dir_all(&stale).unwrap();
        std::fs::write(stale.join(JOB_FILE), serde_json::to_vec(&job("s4", "scenes")).unwrap()).unwrap();
        assert!(w.write_outputs(&job("s4", "scenes"), write_marker).unwrap());
        assert_eq!(w.completed("scenes").unwrap(), 4);
    }

    /// Durability before the ack: every file of the folder fsync'd before the folder is renamed
    /// into place, the folder itself before, and its parent after.
    #[test]
    fn a_scene_folder_is_durable_when_the_writer_returns() {
        use imaginarium_indexer::store::durable::{FsOp, record};
        let tmp = tempfile::tempdir().unwrap();
        let w = DatasetWriter::new(tmp.path());
        let j = job("d1", "scenes");
        let (result, trace) = record(|| {
            w.write_outputs(&j, |dir| {
                write_atomic(&dir.join("scene.glb"), b"glb").map_err(|e| PipelineError::Io(e.to_string()))?;
                write_atomic(&dir.join(SCENE_MARKER), b"{}").map_err(|e| PipelineError::Io(e.to_string()))
            })
        });
        assert!(result.unwrap());
        let final_dir = tmp.path().join("scenes/d1");
        let rename = trace
            .iter()
            .position(|op| matches!(op, FsOp::Rename { to, .. } if *to == final_dir))
            .expect("the folder is renamed into place");
        let FsOp::Rename { from: tmp_dir, .. } = &trace[rename] else {
            unreachable!()
        };
        for file in std::fs::read_dir(&final_dir).unwrap().flatten() {
            let name = file.file_name();
            let synced = trace[..rename].iter().position(|op| {
                matches!(op, FsOp::SyncFile(p) if p.parent() == Some(tmp_dir.as_path())
                    && p.file_name().is_some_and(|n| n.to_string_lossy().trim_end_matches(".tmp") == name.to_string_lossy()))
            });
            assert!(
                synced.is_some(),
                "{name:?} was not fsync'd before the rename: {trace:?}"
            );
        }
        assert!(
            trace[..rename].contains(&FsOp::SyncDir(tmp_dir.clone())),
            "the folder's entries are synced before it is renamed: {trace:?}"
        );
        assert_eq!(
            trace.last(),
            Some(&FsOp::SyncDir(tmp.path().join("scenes"))),
            "the parent is synced last: {trace:?}"
        );
    }
}
