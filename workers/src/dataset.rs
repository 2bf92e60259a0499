//! The dataset on disk: one folder per scene keyed by job id, written whole into a temporary
//! folder and renamed into place, so a redelivered job finds its scene and never writes it twice.

use std::path::{Component, Path, PathBuf};

use imaginarium_shared::job::Job;

use crate::{PipelineError, Result};

pub struct DatasetWriter {
    pub root: PathBuf,
}

/// A relative path that stays below its root: no `..`, no absolute parts.
fn safe_relative(p: &str) -> Result<PathBuf> {
    let path = Path::new(p);
    if path
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(PipelineError::Input(format!(
            "output '{p}' must be a relative path inside the dataset (no '..', no absolute path)"
        )));
    }
    Ok(path.to_path_buf())
}

impl DatasetWriter {
    pub fn new(root: impl Into<PathBuf>) -> DatasetWriter {
        DatasetWriter { root: root.into() }
    }

    pub fn scene_dir(&self, job: &Job) -> Result<PathBuf> {
        Ok(self.root.join(safe_relative(&job.output)?).join(&job.job_id))
    }

    /// Whether the job's scene is already complete.
    pub fn exists(&self, job: &Job) -> Result<bool> {
        Ok(self.scene_dir(job)?.join("layout.json").is_file())
    }

    /// How many scenes under `output` are complete (temporary folders of jobs in flight excluded).
    pub fn completed(&self, output: &str) -> Result<usize> {
        let dir = self.root.join(safe_relative(output)?);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Ok(0);
        };
        Ok(entries
            .flatten()
            .filter(|e| e.path().join("layout.json").is_file())
            .count())
    }

    /// Runs `write` into a fresh temporary folder and renames it into place. Returns false when
    /// the scene already existed (a redelivery), in which case nothing changes.
    pub fn write_scene(&self, job: &Job, write: impl FnOnce(&Path) -> Result<()>) -> Result<bool> {
        let dir = self.scene_dir(job)?;
        if dir.join("layout.json").is_file() {
            return Ok(false);
        }
        let parent = dir.parent().unwrap_or(&self.root).to_path_buf();
        std::fs::create_dir_all(&parent).map_err(|e| PipelineError::Other(format!("{}: {e}", parent.display())))?;
        let tmp = parent.join(format!(".{}.tmp-{}", job.job_id, std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        write(&tmp)?;
        match std::fs::rename(&tmp, &dir) {
            Ok(()) => Ok(true),
            // Another worker finished the same job first: keep theirs.
            Err(_) if dir.join("layout.json").is_file() => {
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(false)
            }
            Err(e) => Err(PipelineError::Other(format!("{}: {e}", dir.display()))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_stay_inside_the_dataset() {
        assert!(safe_relative("scenes/bedrooms").is_ok());
        for bad in ["../escape", "/etc", "a/../../b"] {
            assert!(
                safe_relative(bad).unwrap_err().to_string().contains("relative path"),
                "{bad}"
            );
        }
    }
}
