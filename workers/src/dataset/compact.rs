//! `dataset compact` and `dataset verify`: merge the workers' part files into one `scenes.parquet`
//! and `objects.parquet` (one row per scene, whatever was redelivered or lost), and check that
//! what the tables say matches the scene folders.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use imaginarium_indexer::store::{read_parquet, write_atomic, write_parquet};
use imaginarium_shared::dataset::{
    OBJECTS_FILE, ObjectRow, SCENES_FILE, SceneRow, objects_from_batch, objects_schema, objects_to_batch,
    rows_for_scene, scenes_from_batch, scenes_schema, scenes_to_batch,
};
use imaginarium_shared::job::{JOB_SCHEMA_VERSION, Job, JobSpec};
use imaginarium_shared::layout::Layout;
use serde::Serialize;

use super::parts::{OBJECTS_SUFFIX, PARTS_DIR, SCENES_SUFFIX};
use super::{JOB_FILE, SCENE_MARKER, temp_job_id};
use crate::{PipelineError, Result};

pub const MANIFEST_FILE: &str = "manifest.json";
pub const DATASET_VERSION: u32 = 1;

fn other(e: impl std::fmt::Display) -> PipelineError {
    PipelineError::Other(e.to_string())
}

/// A finished scene folder: its path relative to the dataset root and on disk.
#[derive(Debug, Clone)]
pub struct SceneFolder {
    pub rel: String,
    pub dir: PathBuf,
}

/// Every finished scene folder below `root` (hidden folders, in-flight temporaries and `parts/`
/// skipped), in path order.
pub fn scene_folders(root: &Path) -> Vec<SceneFolder> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<SceneFolder>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        let mut dirs: Vec<PathBuf> = entries
            .flatten()
            .filter(|e| e.file_type().map(|t| t.is_dir()).unwrap_or(false))
            .filter(|e| !e.file_name().to_string_lossy().starts_with('.'))
            .map(|e| e.path())
            .collect();
        dirs.sort();
        for d in dirs {
            if d.parent() == Some(root) && d.file_name().is_some_and(|n| n == PARTS_DIR) {
                continue;
            }
            if d.join(SCENE_MARKER).is_file() {
                let rel = d.strip_prefix(root).unwrap_or(&d).to_string_lossy().replace('\\', "/");
                out.push(SceneFolder { rel, dir: d });
            } else {
                walk(root, &d, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out
}

/// The rows of one scene folder, from its `job.json` (or, for folders written before jobs were
/// kept, from the layout's provenance) and `layout.json`.
pub fn rows_from_folder(folder: &SceneFolder) -> Result<(SceneRow, Vec<ObjectRow>)> {
    let read = |name: &str| std::fs::read(folder.dir.join(name));
    let layout: Layout = serde_json::from_slice(&read(SCENE_MARKER).map_err(other)?)
        .map_err(|e| PipelineError::Input(format!("{}/{SCENE_MARKER}: {e}", folder.rel)))?;
    let job: Job = match read(JOB_FILE) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .map_err(|e| PipelineError::Input(format!("{}/{JOB_FILE}: {e}", folder.rel)))?,
        Err(_) => Job {
            version: JOB_SCHEMA_VERSION,
            job_id: layout.provenance.job_id.clone(),
            spec: JobSpec::Generate {
                prompt: None,
                guide_image: None,
            },
            seed: layout.provenance.seed,
            options: Default::default(),
            output: String::new(),
        },
    };
    Ok(rows_for_scene(&job, &folder.rel, &layout))
}

/// What one compaction did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CompactReport {
    pub scenes: usize,
    pub objects: usize,
    pub parts_merged: usize,
    /// Rows met more than once (a job finished twice, or a part already merged) and kept once.
    pub duplicates_dropped: usize,
    /// Scenes with no row in any part (their worker was killed before writing it), rebuilt.
    pub rebuilt_from_folders: usize,
    /// Temporary folders of killed attempts whose job has since been finished, removed.
    pub stale_temp_removed: usize,
    /// Folders that could not be read, with the reason (they stay out of the tables).
    pub unreadable: Vec<String>,
}

#[derive(Serialize)]
struct Manifest<'a> {
    version: u32,
    scenes: usize,
    objects: usize,
    files: [&'a str; 2],
    scene_columns: Vec<String>,
    object_columns: Vec<String>,
}

fn read_scenes(path: &Path) -> Result<Vec<SceneRow>> {
    let mut rows = Vec::new();
    for b in read_parquet(path)? {
        rows.extend(scenes_from_batch(&b).map_err(|e| PipelineError::Input(format!("{}: {e}", path.display())))?);
    }
    Ok(rows)
}

fn read_objects(path: &Path) -> Result<Vec<ObjectRow>> {
    let mut rows = Vec::new();
    for b in read_parquet(path)? {
        rows.extend(objects_from_batch(&b).map_err(|e| PipelineError::Input(format!("{}: {e}", path.display())))?);
    }
    Ok(rows)
}

type Rows = BTreeMap<String, (SceneRow, Vec<ObjectRow>)>;

fn absorb(rows: &mut Rows, scenes: Vec<SceneRow>, objects: Vec<ObjectRow>, duplicates: &mut usize) {
    let mut by_job: BTreeMap<String, Vec<ObjectRow>> = BTreeMap::new();
    for o in objects {
        by_job.entry(o.job_id.clone()).or_default().push(o);
    }
    for s in scenes {
        if rows.contains_key(&s.job_id) {
            *duplicates += 1;
            continue;
        }
        let objects = by_job.remove(&s.job_id).unwrap_or_default();
        rows.insert(s.job_id.clone(), (s, objects));
    }
}

/// Merges the compacted tables (if any), every complete part and any folder without a row into new
/// compacted tables, then removes the merged parts. Parts written while this runs are left for
/// the next compaction.
pub fn compact(root: &Path) -> Result<CompactReport> {
    let mut report = CompactReport::default();
    let mut rows = Rows::new();
    let (scenes_path, objects_path) = (root.join(SCENES_FILE), root.join(OBJECTS_FILE));
    if scenes_path.is_file() {
        absorb(
            &mut rows,
            read_scenes(&scenes_path)?,
            read_objects(&objects_path)?,
            &mut report.duplicates_dropped,
        );
    }
    let parts_dir = root.join(PARTS_DIR);
    let mut merged: Vec<PathBuf> = Vec::new();
    let mut names: Vec<String> = std::fs::read_dir(&parts_dir)
        .map(|it| {
            it.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    for name in &names {
        let Some(stem) = name.strip_suffix(SCENES_SUFFIX) else {
            continue;
        };
        let scenes = parts_dir.join(name);
        let objects = parts_dir.join(format!("{stem}{OBJECTS_SUFFIX}"));
        absorb(
            &mut rows,
            read_scenes(&scenes)?,
            read_objects(&objects)?,
            &mut report.duplicates_dropped,
        );
        merged.extend([scenes, objects]);
        report.parts_merged += 1;
    }
    let folders = scene_folders(root);
    let finished: BTreeSet<String> = folders
        .iter()
        .filter_map(|f| f.dir.file_name().map(|n| n.to_string_lossy().to_string()))
        .collect();
    for folder in &folders {
        let name = folder.dir.file_name().map(|n| n.to_string_lossy().to_string());
        if name.as_ref().is_some_and(|n| rows.contains_key(n)) {
            continue;
        }
        match rows_from_folder(folder) {
            Ok((scene, objects)) if !rows.contains_key(&scene.job_id) => {
                rows.insert(scene.job_id.clone(), (scene, objects));
                report.rebuilt_from_folders += 1;
            }
            Ok(_) => {}
            Err(e) => report.unreadable.push(e.to_string()),
        }
    }

    let (scenes, objects): (Vec<SceneRow>, Vec<Vec<ObjectRow>>) = rows.into_values().unzip();
    let objects: Vec<ObjectRow> = objects.into_iter().flatten().collect();
    report.scenes = scenes.len();
    report.objects = objects.len();
    write_parquet(
        &objects_path,
        &[objects_to_batch(&objects).map_err(other)?],
        objects_schema(),
    )?;
    write_parquet(
        &scenes_path,
        &[scenes_to_batch(&scenes).map_err(other)?],
        scenes_schema(),
    )?;
    let columns = |s: arrow::datatypes::SchemaRef| s.fields().iter().map(|f| f.name().clone()).collect();
    let manifest = Manifest {
        version: DATASET_VERSION,
        scenes: report.scenes,
        objects: report.objects,
        files: [SCENES_FILE, OBJECTS_FILE],
        scene_columns: columns(scenes_schema()),
        object_columns: columns(objects_schema()),
    };
    write_atomic(
        &root.join(MANIFEST_FILE),
        &serde_json::to_vec_pretty(&manifest).map_err(other)?,
    )?;
    for p in merged {
        let _ = std::fs::remove_file(p);
    }
    // Objects files whose scenes file never appeared: a worker died between the two writes; the
    // scenes they describe were rebuilt from their folders above.
    for name in &names {
        if let Some(stem) = name.strip_suffix(OBJECTS_SUFFIX)
            && !names.contains(&format!("{stem}{SCENES_SUFFIX}"))
        {
            let _ = std::fs::remove_file(parts_dir.join(name));
        }
    }
    report.stale_temp_removed = remove_stale_temporaries(root, &finished);
    Ok(report)
}

/// A temporary folder older than this belongs to no attempt still running (a job's write phase
/// takes seconds; an index shard minutes), whatever became of its job.
pub const STALE_TEMP_AGE: std::time::Duration = std::time::Duration::from_secs(6 * 3600);

/// Removes temporary folders left by killed attempts: those of jobs that have since been finished,
/// and any not touched for [`STALE_TEMP_AGE`] (a job that was killed and then dead-lettered).
fn remove_stale_temporaries(root: &Path, finished: &BTreeSet<String>) -> usize {
    fn stale(path: &Path) -> bool {
        std::fs::metadata(path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > STALE_TEMP_AGE)
    }
    fn walk(dir: &Path, finished: &BTreeSet<String>, removed: &mut usize, depth: usize) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let path = e.path();
            if !e.file_type().is_ok_and(|t| t.is_dir()) {
                continue;
            }
            // A temporary folder is one by its name, whatever it holds: a worker killed between
            // writing the last file and the rename leaves one with a complete layout.json.
            match temp_job_id(&name) {
                Some(id) if (finished.contains(id) || stale(&path)) && std::fs::remove_dir_all(&path).is_ok() => {
                    *removed += 1
                }
                Some(_) => {}
                None if depth < 8 && !name.starts_with('.') && !path.join(SCENE_MARKER).is_file() => {
                    walk(&path, finished, removed, depth + 1)
                }
                None => {}
            }
        }
    }
    let mut removed = 0;
    walk(root, finished, &mut removed, 0);
    removed
}

/// What `dataset verify` found. Empty problem lists mean the dataset is whole.
#[derive(Debug, Clone, Default, Serialize)]
pub struct VerifyReport {
    pub scenes: usize,
    pub objects: usize,
    pub folders: usize,
    pub duplicate_scenes: Vec<String>,
    pub duplicate_objects: Vec<String>,
    /// Scene folders with no row.
    pub folders_without_rows: Vec<String>,
    /// Rows whose folder is gone or unfinished.
    pub rows_without_folders: Vec<String>,
    /// Scenes whose object rows disagree with their row or their layout.
    pub object_count_mismatches: Vec<String>,
    /// Jobs that were expected (`--jobs`) and have no scene.
    pub missing_jobs: Vec<String>,
    /// Part files not yet compacted (not a problem; they are listed so nobody is surprised).
    pub pending_parts: usize,
}

impl VerifyReport {
    pub fn ok(&self) -> bool {
        self.duplicate_scenes.is_empty()
            && self.duplicate_objects.is_empty()
            && self.folders_without_rows.is_empty()
            && self.rows_without_folders.is_empty()
            && self.object_count_mismatches.is_empty()
            && self.missing_jobs.is_empty()
    }
}

/// Checks the compacted tables against the scene folders and, when given, the jobs that were
/// submitted. Schema errors are errors; everything else is reported.
pub fn verify(root: &Path, expected_jobs: Option<&[String]>) -> Result<VerifyReport> {
    let scenes_path = root.join(SCENES_FILE);
    if !scenes_path.is_file() {
        return Err(PipelineError::Input(format!(
            "{} is missing: run `imaginarium dataset compact {}` first",
            scenes_path.display(),
            root.display()
        )));
    }
    let scenes = read_scenes(&scenes_path)?;
    let objects = read_objects(&root.join(OBJECTS_FILE))?;
    let mut r = VerifyReport {
        scenes: scenes.len(),
        objects: objects.len(),
        ..Default::default()
    };
    let mut seen = BTreeSet::new();
    for s in &scenes {
        if !seen.insert(s.job_id.clone()) {
            r.duplicate_scenes.push(s.job_id.clone());
        }
    }
    let mut per_scene: BTreeMap<&str, usize> = BTreeMap::new();
    let mut object_keys = BTreeSet::new();
    for o in &objects {
        *per_scene.entry(o.job_id.as_str()).or_default() += 1;
        if !object_keys.insert((o.job_id.as_str(), o.object_id.as_str())) {
            r.duplicate_objects.push(format!("{}/{}", o.job_id, o.object_id));
        }
    }
    let folders = scene_folders(root);
    r.folders = folders.len();
    let rel_paths: BTreeSet<&str> = folders.iter().map(|f| f.rel.as_str()).collect();
    let row_paths: BTreeSet<&str> = scenes.iter().map(|s| s.scene_path.as_str()).collect();
    r.folders_without_rows = rel_paths.difference(&row_paths).map(|s| s.to_string()).collect();
    for s in &scenes {
        if !rel_paths.contains(s.scene_path.as_str()) {
            r.rows_without_folders.push(s.scene_path.clone());
            continue;
        }
        let rows = per_scene.get(s.job_id.as_str()).copied().unwrap_or(0);
        let layout_objects = std::fs::read(root.join(&s.scene_path).join(SCENE_MARKER))
            .ok()
            .and_then(|b| serde_json::from_slice::<Layout>(&b).ok())
            .map(|l| l.objects.len());
        if rows != s.object_count as usize || layout_objects != Some(rows) {
            r.object_count_mismatches.push(format!(
                "{}: {} object rows, scene row says {}, layout has {}",
                s.job_id,
                rows,
                s.object_count,
                layout_objects.map_or("no readable layout".to_string(), |n| n.to_string())
            ));
        }
    }
    if let Some(expected) = expected_jobs {
        r.missing_jobs = expected.iter().filter(|j| !seen.contains(*j)).cloned().collect();
    }
    r.pending_parts = std::fs::read_dir(root.join(PARTS_DIR))
        .map(|it| {
            it.flatten()
                .filter(|e| e.file_name().to_string_lossy().ends_with(SCENES_SUFFIX))
                .count()
        })
        .unwrap_or(0);
    Ok(r)
}
