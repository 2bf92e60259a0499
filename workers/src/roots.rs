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
                for (key, path) in job.options.paths() {
                    self.input(key, path)?;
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

/// Top-level names of the dataset root that belong to the dataset itself (Parquet parts, the
/// compacted tables and their manifest), never to a job's output folder.
pub const RESERVED_OUTPUT_NAMES: [&str; 4] = ["parts", "scenes.parquet", "objects.parquet", "manifest.json"];

/// Most folder levels an output path may have, and the longest name of one level.
const MAX_OUTPUT_DEPTH: usize = 8;
const MAX_OUTPUT_NAME: usize = 128;

/// An output folder below `root`: a relative path of at least one real folder name (never the
/// dataset root itself), without `..`, without hidden names (temporary folders of jobs in flight
/// start with a dot), not one of [`RESERVED_OUTPUT_NAMES`], and not leading out of `root` through a
/// symlink.
pub fn resolve_output(root: &Path, what: &str, path: &str) -> Result<PathBuf, PathRejected> {
    let reject = |reason: String| PathRejected {
        what: what.into(),
        path: path.into(),
        reason,
    };
    let rel = Path::new(path);
    if rel
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(reject(
            "must be a relative path inside the dataset (no '..', no absolute path)".into(),
        ));
    }
    let names: Vec<&str> = rel
        .components()
        .filter_map(|c| match c {
            Component::Normal(n) => Some(n.to_str().unwrap_or("\u{fffd}")),
            _ => None,
        })
        .collect();
    let Some(first) = names.first() else {
        return Err(reject(
            "names the dataset root itself; give a folder inside it (e.g. \"scenes\")".into(),
        ));
    };
    if names.len() > MAX_OUTPUT_DEPTH {
        return Err(reject(format!("has more than {MAX_OUTPUT_DEPTH} folder levels")));
    }
    if let Some(bad) = names
        .iter()
        .find(|n| n.starts_with('.') || n.len() > MAX_OUTPUT_NAME || n.contains('\u{fffd}'))
    {
        return Err(reject(format!(
            "folder name '{bad}' is hidden, not UTF-8 or longer than {MAX_OUTPUT_NAME} bytes"
        )));
    }
    if RESERVED_OUTPUT_NAMES.contains(first) {
        return Err(reject(format!("'{first}' belongs to the dataset's own tables")));
    }
    let joined = names.iter().fold(root.to_path_buf(), |p, n| p.join(n));
    if !canonical_prefix(&joined).starts_with(canonical_prefix(root)) {
        return Err(reject("leads out of the dataset through a symlink".into()));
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
        // The dataset root itself, in every spelling, and the dataset's own names.
        for root_itself in ["", ".", "./", "./.", "."] {
            let e = roots.output("output", root_itself).unwrap_err();
            assert!(e.reason.contains("dataset root itself"), "{root_itself:?}: {e}");
        }
        for reserved in ["parts", "parts/x", "./manifest.json", "scenes.parquet"] {
            let e = roots.output("output", reserved).unwrap_err();
            assert!(e.reason.contains("dataset's own"), "{reserved}: {e}");
        }
        for hidden in [".a1.tmp-3", "scenes/.hidden"] {
            let e = roots.output("output", hidden).unwrap_err();
            assert!(e.reason.contains("hidden"), "{hidden}: {e}");
        }
        assert_eq!(roots.output("output", "./scenes/").unwrap(), data.join("scenes"));
    }
}
