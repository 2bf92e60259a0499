//! The folders a job may touch. A job names its inputs (a guide image, a catalog) and its output
//! folder as paths; those paths come from whoever submitted the job, so each is resolved here and
//! refused unless it stays inside a configured root — `..`, absolute paths elsewhere and symlinks
//! that lead out are all caught, because the check is made on the canonical path.

use std::path::{Component, Path, PathBuf};

use imaginarium_shared::job::{Job, JobSpec};

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} '{path}' {reason}")]
pub struct PathRejected {
    pub what: String,
    pub path: String,
    pub reason: String,
}

/// Input roots (read only) and the output root (the dataset).
#[derive(Debug, Clone)]
pub struct Roots {
    pub inputs: Vec<PathBuf>,
    pub output: PathBuf,
}

fn canonical_or_self(p: &Path) -> PathBuf {
    p.canonicalize().unwrap_or_else(|_| p.to_path_buf())
}

/// The canonical form of `p` where it exists, with the not-yet-existing tail appended: what `p`
/// will really be once created.
fn canonical_prefix(p: &Path) -> PathBuf {
    let mut existing = p.to_path_buf();
    let mut tail = Vec::new();
    while !existing.exists() {
        match (existing.file_name(), existing.parent()) {
            (Some(name), Some(parent)) => {
                tail.push(name.to_os_string());
                existing = parent.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = canonical_or_self(&existing);
    out.extend(tail.iter().rev());
    out
}

impl Roots {
    pub fn new(inputs: Vec<PathBuf>, output: PathBuf) -> Roots {
        Roots { inputs, output }
    }

    /// An input file or folder: relative to an input root (tried in order) or absolute; it must
    /// exist and its canonical path must lie inside an input root.
    pub fn input(&self, what: &str, path: &str) -> Result<PathBuf, PathRejected> {
        let reject = |reason: String| PathRejected {
            what: what.into(),
            path: path.into(),
            reason,
        };
        if path.is_empty() {
            return Err(reject("is empty".into()));
        }
        let candidates: Vec<PathBuf> = if Path::new(path).is_absolute() {
            vec![PathBuf::from(path)]
        } else {
            self.inputs.iter().map(|r| r.join(path)).collect()
        };
        let roots: Vec<PathBuf> = self.inputs.iter().map(|r| canonical_or_self(r)).collect();
        let listed = || {
            self.inputs
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut found_outside = false;
        for c in candidates {
            let Ok(real) = c.canonicalize() else { continue };
            if roots.iter().any(|r| real.starts_with(r)) {
                return Ok(real);
            }
            found_outside = true;
        }
        Err(reject(if found_outside {
            format!("resolves outside the input roots ({})", listed())
        } else {
            format!("does not exist under the input roots ({})", listed())
        }))
    }

    /// Every path a job names, checked without reading anything: what the job API does before it
    /// accepts a job (workers resolve the same paths again when they run it).
    pub fn check_job(&self, job: &Job) -> Result<(), PathRejected> {
        self.output("output", &job.output)?;
        match &job.spec {
            JobSpec::Generate { guide_image, .. } => {
                if let Some(image) = guide_image {
                    self.input("guide_image", image)?;
                }
                for key in ["depth", "instances", "labels"] {
                    match job.options.get(key) {
                        None => {}
                        Some(serde_json::Value::String(p)) => {
                            self.input(key, p)?;
                        }
                        Some(other) => {
                            return Err(PathRejected {
                                what: key.into(),
                                path: other.to_string(),
                                reason: "must be a path string".into(),
                            });
                        }
                    }
                }
            }
            JobSpec::IndexShard { catalog, .. } => {
                self.input("catalog", catalog)?;
            }
        }
        Ok(())
    }

    /// An output folder inside the output root; see [`resolve_output`].
    pub fn output(&self, what: &str, path: &str) -> Result<PathBuf, PathRejected> {
        resolve_output(&self.output, what, path)
    }
}

/// An output folder below `root`: relative, without `..`, and not leading out of `root` through a
/// symlink.
pub fn resolve_output(root: &Path, what: &str, path: &str) -> Result<PathBuf, PathRejected> {
    let reject = |reason: &str| PathRejected {
        what: what.into(),
        path: path.into(),
        reason: reason.into(),
    };
    let rel = Path::new(path);
    if rel
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(reject(
            "must be a relative path inside the dataset (no '..', no absolute path)",
        ));
    }
    let joined = root.join(rel);
    if !canonical_prefix(&joined).starts_with(canonical_prefix(root)) {
        return Err(reject("leads out of the dataset through a symlink"));
    }
    Ok(joined)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_outside_the_roots_are_refused_with_the_reason() {
        let tmp = tempfile::tempdir().unwrap();
        let inputs = tmp.path().join("inputs");
        let data = tmp.path().join("data");
        let secret = tmp.path().join("secret");
        for d in [&inputs, &data, &secret] {
            std::fs::create_dir_all(d).unwrap();
        }
        std::fs::write(inputs.join("guide.png"), b"png").unwrap();
        std::fs::write(secret.join("key"), b"k").unwrap();
        std::os::unix::fs::symlink(&secret, inputs.join("escape")).unwrap();
        std::os::unix::fs::symlink(&secret, data.join("out")).unwrap();
        let roots = Roots::new(vec![inputs.clone()], data.clone());

        assert!(roots.input("guide_image", "guide.png").unwrap().ends_with("guide.png"));
        let abs = inputs.join("guide.png");
        assert!(roots.input("guide_image", abs.to_str().unwrap()).is_ok());
        for bad in ["../secret/key", "escape/key"] {
            let e = roots.input("guide_image", bad).unwrap_err();
            assert!(e.reason.contains("outside the input roots"), "{bad}: {e}");
        }
        let e = roots
            .input("catalog", secret.join("key").to_str().unwrap())
            .unwrap_err();
        assert!(e.reason.contains("outside"), "{e}");
        assert!(
            roots
                .input("guide_image", "missing.png")
                .unwrap_err()
                .reason
                .contains("does not exist")
        );

        assert_eq!(roots.output("output", "scenes/a").unwrap(), data.join("scenes/a"));
        for bad in ["../x", "/etc", "a/../../b"] {
            assert!(
                roots
                    .output("output", bad)
                    .unwrap_err()
                    .reason
                    .contains("relative path"),
                "{bad}"
            );
        }
        let e = roots.output("output", "out/scenes").unwrap_err();
        assert!(e.reason.contains("symlink"), "{e}");
    }
}
