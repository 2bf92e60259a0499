//! `dataset export`: a dataset in the formats ML users load — Hugging Face `datasets` (Parquet
//! shards with the images embedded and the features in the file metadata) and WebDataset (tar
//! shards, one sample per scene) — with a dataset card (`README.md`) saying what is in it, under
//! which licences, and how it was made.
//!
//! Scenes are read one folder at a time and written a shard at a time, so memory is bounded by one
//! shard. A scene whose `layout.json` or `job.json` cannot be read is reported and left out; a
//! missing picture leaves its column empty for that scene and is reported; the rest is exported.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, ListArray, RecordBatch, StringArray, StructArray,
    UInt32Array, UInt64Array,
};
use arrow::buffer::OffsetBuffer;
use arrow::datatypes::{DataType, Field, Fields, Schema, SchemaRef};
use imaginarium_indexer::store::{read_parquet, write_atomic, write_parquet};
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::dataset::{SCENES_FILE, scenes_from_batch};
use imaginarium_shared::job::{Job, JobSpec};
use imaginarium_shared::layout::Layout;
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::JOB_FILE;
use super::compact::{SceneFolder, scene_folders};
use crate::{PipelineError, Result};

/// The version of the exported row layout, in every file's metadata (`imaginarium.schema_version`).
pub const EXPORT_SCHEMA_VERSION: u32 = 1;

/// A format to export a dataset to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum DatasetFormat {
    /// Parquet shards `data/train-NNNNN-of-NNNNN.parquet` that `datasets.load_dataset(DIR)`,
    /// DuckDB and polars read; images embedded.
    Hf,
    /// Tar shards `shards/scenes-NNNNNN.tar`, one sample per scene (`webdataset`).
    Webdataset,
}

crate::names::named_enum!(DatasetFormat, "a dataset format", [Hf => "hf", Webdataset => "webdataset"]);

/// The pictures of a scene folder that are exported, as (column / extension, file).
const PICTURES: [(&str, &str); 4] = [
    ("guide", "guide.png"),
    ("guide_depth", "guide_depth.png"),
    ("guide_instances", "guide_instances.png"),
    ("result", "result.png"),
];

#[derive(Debug, Clone)]
pub struct ExportOptions {
    pub format: DatasetFormat,
    /// Scenes per shard.
    pub shard_scenes: usize,
    /// Also put each scene's `scene.glb` into the WebDataset samples.
    pub with_glb: bool,
    /// The catalog the scenes' assets came from, for the card's licences (none: listed as unknown).
    pub catalog: Option<Vec<AssetRecord>>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            format: DatasetFormat::Hf,
            shard_scenes: 256,
            with_glb: false,
            catalog: None,
        }
    }
}

/// What an export did: files written, scenes exported, and every problem met.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ExportReport {
    pub scenes: usize,
    pub objects: usize,
    pub files: Vec<PathBuf>,
    /// Scenes left out, with the reason.
    pub skipped: Vec<String>,
    /// Parts missing from exported scenes (their column is empty).
    pub missing: Vec<String>,
}

/// One scene, read from its folder.
struct Scene {
    rel: String,
    job: Job,
    layout: Layout,
    /// The pictures' bytes by column, `None` where the file is missing.
    pictures: Vec<Option<Vec<u8>>>,
    glb: Option<Vec<u8>>,
}

impl Scene {
    fn prompt(&self) -> Option<&str> {
        match &self.job.spec {
            JobSpec::Generate { prompt, .. } => prompt.as_deref(),
            JobSpec::IndexShard { .. } => None,
        }
    }

    /// The sample key: unique in the dataset, without the dots WebDataset splits names at.
    fn key(&self) -> String {
        self.rel.replace(['.', '/', '\\'], "_")
    }
}

/// The scene's GLB standing alone: meshes it references in the catalog (`--meshes external`)
/// copied in, since an exported sample travels without the catalog.
fn standalone_glb(dir: &Path, glb: &[u8]) -> std::result::Result<Vec<u8>, String> {
    imaginarium_indexer::export::embed_external_buffers(glb, |uri| {
        let path = imaginarium_indexer::export::buffer_file(dir, uri)?;
        std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))
    })
}

fn read_scene(folder: &SceneFolder, with_glb: bool, report: &mut ExportReport) -> std::result::Result<Scene, String> {
    let read = |name: &str| std::fs::read(folder.dir.join(name));
    let layout: Layout = read("layout.json")
        .map_err(|e| format!("layout.json: {e}"))
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("layout.json: {e}")))?;
    let job: Job = read(JOB_FILE)
        .map_err(|e| format!("{JOB_FILE}: {e}"))
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("{JOB_FILE}: {e}")))?;
    let mut pictures = Vec::with_capacity(PICTURES.len());
    for (_, file) in PICTURES {
        match read(file) {
            Ok(bytes) => pictures.push(Some(bytes)),
            Err(e) => {
                report.missing.push(format!("{}/{file}: {e}", folder.rel));
                pictures.push(None);
            }
        }
    }
    let glb = if with_glb {
        read("scene.glb")
            .map_err(|e| e.to_string())
            .and_then(|bytes| standalone_glb(&folder.dir, &bytes))
            .map_err(|e| report.missing.push(format!("{}/scene.glb: {e}", folder.rel)))
            .ok()
    } else {
        None
    };
    Ok(Scene {
        rel: folder.rel.clone(),
        job,
        layout,
        pictures,
        glb,
    })
}

/// Exports the dataset at `root` into `out` (created; existing shards of the format replaced).
pub fn export_dataset(root: &Path, out: &Path, options: &ExportOptions) -> Result<ExportReport> {
    let io = |p: &Path, e: std::io::Error| PipelineError::Io(format!("{}: {e}", p.display()));
    if !root.is_dir() {
        return Err(PipelineError::Input(format!(
            "{} is not a dataset folder",
            root.display()
        )));
    }
    let folders = scene_folders(root);
    let mut report = ExportReport::default();
    report.skipped.extend(listed_without_folder(root, &folders));
    let shard_scenes = options.shard_scenes.max(1);
    let shards = folders.len().div_ceil(shard_scenes).max(1);
    let data_dir = out.join(match options.format {
        DatasetFormat::Hf => "data",
        DatasetFormat::Webdataset => "shards",
    });
    std::fs::create_dir_all(&data_dir).map_err(|e| io(&data_dir, e))?;
    let mut card = CardFacts::default();
    for (k, chunk) in folders.chunks(shard_scenes).enumerate() {
        let mut scenes = Vec::with_capacity(chunk.len());
        for folder in chunk {
            match read_scene(folder, options.with_glb, &mut report) {
                Ok(scene) => scenes.push(scene),
                Err(why) => report.skipped.push(format!("{}: {why}", folder.rel)),
            }
        }
        for s in &scenes {
            card.add(s);
        }
        report.scenes += scenes.len();
        report.objects += scenes.iter().map(|s| s.layout.objects.len()).sum::<usize>();
        let file = match options.format {
            DatasetFormat::Hf => {
                let file = data_dir.join(format!("train-{k:05}-of-{shards:05}.parquet"));
                let batch = scenes_batch(&scenes)?;
                write_parquet(&file, &[batch], hf_schema())?;
                file
            }
            DatasetFormat::Webdataset => {
                let file = data_dir.join(format!("scenes-{k:06}.tar"));
                write_atomic(&file, &tar_shard(&scenes)?)?;
                file
            }
        };
        report.files.push(file);
    }
    if folders.is_empty() {
        // An empty dataset still loads: one empty shard.
        let file = match options.format {
            DatasetFormat::Hf => {
                let file = data_dir.join("train-00000-of-00001.parquet");
                write_parquet(&file, &[scenes_batch(&[])?], hf_schema())?;
                file
            }
            DatasetFormat::Webdataset => {
                let file = data_dir.join("scenes-000000.tar");
                write_atomic(&file, &tar_shard(&[])?)?;
                file
            }
        };
        report.files.push(file);
    }
    remove_stale_shards(&data_dir, &report.files)?;
    let card_path = out.join("README.md");
    write_atomic(&card_path, card.render(root, options, &report).as_bytes())?;
    report.files.push(card_path);
    Ok(report)
}

/// Scenes the compacted table lists whose folder is gone (nothing to export for them).
fn listed_without_folder(root: &Path, folders: &[SceneFolder]) -> Vec<String> {
    let table = root.join(SCENES_FILE);
    if !table.is_file() {
        return Vec::new();
    }
    let rows = match read_parquet(&table).map_err(|e| e.to_string()).and_then(|batches| {
        batches
            .iter()
            .map(|b| scenes_from_batch(b).map_err(|e| e.to_string()))
            .collect::<std::result::Result<Vec<_>, _>>()
    }) {
        Ok(rows) => rows,
        Err(e) => {
            return vec![format!(
                "{SCENES_FILE}: unreadable ({e}); exported the scene folders alone"
            )];
        }
    };
    let present: BTreeSet<&str> = folders.iter().map(|f| f.rel.as_str()).collect();
    rows.iter()
        .flatten()
        .filter(|r| !present.contains(r.scene_path.as_str()))
        .map(|r| format!("{}: listed in {SCENES_FILE} but its folder is missing", r.scene_path))
        .collect()
}

/// Shards of an earlier, larger export that this one did not rewrite.
fn remove_stale_shards(dir: &Path, written: &[PathBuf]) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| PipelineError::Io(format!("{}: {e}", dir.display())))?;
    for e in entries.flatten() {
        let path = e.path();
        let ours = path.extension().is_some_and(|x| x == "parquet" || x == "tar");
        if ours && !written.contains(&path) {
            std::fs::remove_file(&path).map_err(|e| PipelineError::Io(format!("{}: {e}", path.display())))?;
        }
    }
    Ok(())
}

// ---- Hugging Face Parquet --------------------------------------------------------------------

fn f32_list(n: i32) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("element", DataType::Float32, false)), n)
}

fn image_type() -> DataType {
    DataType::Struct(Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]))
}

fn camera_fields() -> Fields {
    Fields::from(vec![
        Field::new("fx", DataType::Float32, false),
        Field::new("fy", DataType::Float32, false),
        Field::new("cx", DataType::Float32, false),
        Field::new("cy", DataType::Float32, false),
        Field::new("width", DataType::UInt32, false),
        Field::new("height", DataType::UInt32, false),
        Field::new("position", f32_list(3), false),
        Field::new("rotation_wxyz", f32_list(4), false),
    ])
}

fn wall_fields() -> Fields {
    Fields::from(vec![
        Field::new("start", f32_list(3), false),
        Field::new("end", f32_list(3), false),
        Field::new("normal", f32_list(3), false),
    ])
}

fn object_fields() -> Fields {
    Fields::from(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("asset_id", DataType::Utf8, false),
        Field::new("category", DataType::Utf8, false),
        Field::new("parent", DataType::Utf8, true),
        Field::new("relation", DataType::Utf8, false),
        Field::new("translation", f32_list(3), false),
        Field::new("rotation_wxyz", f32_list(4), false),
        Field::new("scale", f32_list(3), false),
    ])
}

fn list_of(fields: Fields) -> DataType {
    DataType::List(Arc::new(Field::new("element", DataType::Struct(fields), false)))
}

/// The exported row: one scene, its pictures, camera, room and objects.
pub fn hf_schema() -> SchemaRef {
    let mut fields = vec![
        Field::new("job_id", DataType::Utf8, false),
        Field::new("scene_path", DataType::Utf8, false),
        Field::new("prompt", DataType::Utf8, true),
        Field::new("seed", DataType::UInt64, false),
    ];
    fields.extend(PICTURES.iter().map(|(name, _)| Field::new(*name, image_type(), true)));
    fields.extend([
        Field::new("camera", DataType::Struct(camera_fields()), false),
        Field::new("ceiling_height_m", DataType::Float32, false),
        Field::new("walls", list_of(wall_fields()), false),
        Field::new("objects", list_of(object_fields()), false),
        Field::new(
            "violations",
            DataType::List(Arc::new(Field::new("element", DataType::Utf8, false))),
            false,
        ),
        Field::new("total_ms", DataType::Float32, false),
    ]);
    let metadata = [
        ("huggingface".to_owned(), hf_features().to_string()),
        (
            "imaginarium.schema_version".to_owned(),
            EXPORT_SCHEMA_VERSION.to_string(),
        ),
    ];
    Arc::new(Schema::new(fields).with_metadata(metadata.into_iter().collect::<std::collections::HashMap<_, _>>()))
}

/// The `datasets` features of [`hf_schema`] (what `datasets` ≥ 4 writes in the `huggingface`
/// metadata): images as `Image`, fixed-size lists with their length.
fn hf_features() -> serde_json::Value {
    let value = |dtype: &str| json!({ "dtype": dtype, "_type": "Value" });
    let floats = |n: usize| json!({ "feature": value("float32"), "length": n, "_type": "List" });
    let mut features = json!({
        "job_id": value("string"),
        "scene_path": value("string"),
        "prompt": value("string"),
        "seed": value("uint64"),
    });
    for (name, _) in PICTURES {
        features[name] = json!({ "_type": "Image" });
    }
    features["camera"] = json!({
        "fx": value("float32"), "fy": value("float32"), "cx": value("float32"), "cy": value("float32"),
        "width": value("uint32"), "height": value("uint32"),
        "position": floats(3), "rotation_wxyz": floats(4),
    });
    features["ceiling_height_m"] = value("float32");
    features["walls"] = json!({
        "feature": { "start": floats(3), "end": floats(3), "normal": floats(3) }, "_type": "List",
    });
    features["objects"] = json!({
        "feature": {
            "object_id": value("string"), "asset_id": value("string"), "category": value("string"),
            "parent": value("string"), "relation": value("string"),
            "translation": floats(3), "rotation_wxyz": floats(4), "scale": floats(3),
        },
        "_type": "List",
    });
    features["violations"] = json!({ "feature": value("string"), "_type": "List" });
    features["total_ms"] = value("float32");
    json!({ "info": { "features": features } })
}

/// A fixed-size list column from rows of `N` floats.
fn fixed_floats<const N: usize>(rows: impl Iterator<Item = [f32; N]>) -> Result<ArrayRef> {
    let values: Vec<f32> = rows.flatten().collect();
    let field = Arc::new(Field::new("element", DataType::Float32, false));
    Ok(Arc::new(
        FixedSizeListArray::try_new(field, N as i32, Arc::new(Float32Array::from(values)), None)
            .map_err(arrow_error)?,
    ))
}

fn arrow_error(e: arrow::error::ArrowError) -> PipelineError {
    PipelineError::Other(format!("export batch: {e}"))
}

/// A list column: row `i` holds `lengths[i]` entries of the flat `values`.
fn list_column(item: DataType, lengths: impl Iterator<Item = usize>, values: ArrayRef) -> Result<ArrayRef> {
    let field = Arc::new(Field::new("element", item, false));
    Ok(Arc::new(
        ListArray::try_new(field, OffsetBuffer::from_lengths(lengths), values, None).map_err(arrow_error)?,
    ))
}

fn struct_column(fields: Fields, columns: Vec<ArrayRef>) -> Result<ArrayRef> {
    Ok(Arc::new(
        StructArray::try_new(fields, columns, None).map_err(arrow_error)?,
    ))
}

fn strings<'a>(values: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(values))
}

fn scenes_batch(scenes: &[Scene]) -> Result<RecordBatch> {
    let mut columns: Vec<ArrayRef> = vec![
        strings(scenes.iter().map(|s| s.job.job_id.as_str())),
        strings(scenes.iter().map(|s| s.rel.as_str())),
        Arc::new(StringArray::from_iter(scenes.iter().map(Scene::prompt))),
        Arc::new(UInt64Array::from_iter_values(scenes.iter().map(|s| s.job.seed))),
    ];
    for (k, (_, file)) in PICTURES.iter().enumerate() {
        let bytes = BinaryArray::from_iter(scenes.iter().map(|s| s.pictures[k].as_deref()));
        let paths = StringArray::from_iter(
            scenes
                .iter()
                .map(|s| s.pictures[k].as_ref().map(|_| format!("{}/{file}", s.rel))),
        );
        let DataType::Struct(fields) = image_type() else {
            unreachable!()
        };
        let nulls = arrow::buffer::NullBuffer::from(scenes.iter().map(|s| s.pictures[k].is_some()).collect::<Vec<_>>());
        columns.push(Arc::new(
            StructArray::try_new(fields, vec![Arc::new(bytes), Arc::new(paths)], Some(nulls)).map_err(arrow_error)?,
        ));
    }
    let cams: Vec<_> = scenes.iter().map(|s| &s.layout.camera).collect();
    let k = |f: fn(&imaginarium_shared::geometry::Intrinsics) -> f32| -> ArrayRef {
        Arc::new(Float32Array::from_iter_values(cams.iter().map(|c| f(&c.intrinsics))))
    };
    columns.push(struct_column(
        camera_fields(),
        vec![
            k(|i| i.fx),
            k(|i| i.fy),
            k(|i| i.cx),
            k(|i| i.cy),
            Arc::new(UInt32Array::from_iter_values(cams.iter().map(|c| c.intrinsics.width))),
            Arc::new(UInt32Array::from_iter_values(cams.iter().map(|c| c.intrinsics.height))),
            fixed_floats(cams.iter().map(|c| c.pose.position.to_array()))?,
            fixed_floats(cams.iter().map(|c| {
                let q = c.pose.rotation;
                [q.w, q.x, q.y, q.z]
            }))?,
        ],
    )?);
    columns.push(Arc::new(Float32Array::from_iter_values(
        scenes.iter().map(|s| s.layout.room.ceiling_height),
    )));
    let walls: Vec<_> = scenes.iter().flat_map(|s| &s.layout.room.walls).collect();
    let wall_structs = struct_column(
        wall_fields(),
        vec![
            fixed_floats(walls.iter().map(|w| w.start.to_array()))?,
            fixed_floats(walls.iter().map(|w| w.end.to_array()))?,
            fixed_floats(walls.iter().map(|w| w.plane.normal.to_array()))?,
        ],
    )?;
    columns.push(list_column(
        DataType::Struct(wall_fields()),
        scenes.iter().map(|s| s.layout.room.walls.len()),
        wall_structs,
    )?);
    let objects: Vec<_> = scenes.iter().flat_map(|s| &s.layout.objects).collect();
    let object_structs = struct_column(
        object_fields(),
        vec![
            strings(objects.iter().map(|o| o.id.as_str())),
            strings(objects.iter().map(|o| o.asset_id.as_str())),
            strings(objects.iter().map(|o| o.category.as_str())),
            Arc::new(StringArray::from_iter(objects.iter().map(|o| o.parent.as_deref()))),
            strings(objects.iter().map(|o| o.relation.name())),
            fixed_floats(objects.iter().map(|o| o.translation.to_array()))?,
            fixed_floats(
                objects
                    .iter()
                    .map(|o| [o.rotation.w, o.rotation.x, o.rotation.y, o.rotation.z]),
            )?,
            fixed_floats(objects.iter().map(|o| o.scale.to_array()))?,
        ],
    )?;
    columns.push(list_column(
        DataType::Struct(object_fields()),
        scenes.iter().map(|s| s.layout.objects.len()),
        object_structs,
    )?);
    let violations = strings(
        scenes
            .iter()
            .flat_map(|s| s.layout.provenance.violations.iter().map(String::as_str)),
    );
    columns.push(list_column(
        DataType::Utf8,
        scenes.iter().map(|s| s.layout.provenance.violations.len()),
        violations,
    )?);
    columns.push(Arc::new(Float32Array::from_iter_values(
        scenes.iter().map(|s| s.layout.provenance.total_ms() as f32),
    )));
    RecordBatch::try_new(hf_schema(), columns).map_err(arrow_error)
}

// ---- WebDataset ------------------------------------------------------------------------------

/// One tar shard: per scene `KEY.json` (job, prompt, seed), `KEY.layout.json`, the pictures as
/// `KEY.<column>.png` and, where asked, `KEY.scene.glb`.
fn tar_shard(scenes: &[Scene]) -> Result<Vec<u8>> {
    let mut tar = tar::Builder::new(Vec::new());
    let tar_error = |e: std::io::Error| PipelineError::Other(format!("tar shard: {e}"));
    let add = |tar: &mut tar::Builder<Vec<u8>>, name: String, bytes: &[u8]| -> Result<()> {
        let mut header = tar::Header::new_gnu();
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_mtime(0);
        header.set_cksum();
        tar.append_data(&mut header, name, bytes).map_err(tar_error)
    };
    for s in scenes {
        let key = s.key();
        let meta = json!({
            "job_id": s.job.job_id, "scene_path": s.rel, "prompt": s.prompt(), "seed": s.job.seed,
            "objects": s.layout.objects.len(), "schema_version": EXPORT_SCHEMA_VERSION,
        });
        add(&mut tar, format!("{key}.json"), meta.to_string().as_bytes())?;
        let layout = serde_json::to_vec(&s.layout).map_err(|e| PipelineError::Other(e.to_string()))?;
        add(&mut tar, format!("{key}.layout.json"), &layout)?;
        for (k, (column, _)) in PICTURES.iter().enumerate() {
            if let Some(bytes) = &s.pictures[k] {
                add(&mut tar, format!("{key}.{column}.png"), bytes)?;
            }
        }
        if let Some(glb) = &s.glb {
            add(&mut tar, format!("{key}.scene.glb"), glb)?;
        }
    }
    tar.into_inner().map_err(tar_error)
}

// ---- The dataset card ------------------------------------------------------------------------

/// What the card counts, gathered scene by scene.
#[derive(Default)]
struct CardFacts {
    prompts: BTreeMap<String, usize>,
    categories: BTreeMap<String, usize>,
    /// Objects per asset.
    assets: BTreeMap<String, usize>,
    seeds: BTreeSet<u64>,
    versions: BTreeSet<String>,
    backends: BTreeSet<String>,
    violations: usize,
}

impl CardFacts {
    fn add(&mut self, s: &Scene) {
        *self
            .prompts
            .entry(s.prompt().unwrap_or("(image job)").to_owned())
            .or_default() += 1;
        for o in &s.layout.objects {
            *self.categories.entry(o.category.clone()).or_default() += 1;
            *self.assets.entry(o.asset_id.clone()).or_default() += 1;
        }
        self.seeds.insert(s.job.seed);
        let p = &s.layout.provenance;
        self.versions.extend(p.versions.iter().map(|(k, v)| format!("{k} {v}")));
        self.backends
            .extend(p.backends.iter().map(|(k, v)| format!("{k}: {v}")));
        self.violations += p.violations.len();
    }

    fn licences(&self, catalog: Option<&[AssetRecord]>) -> BTreeMap<String, (BTreeSet<String>, usize)> {
        let by_id: BTreeMap<&str, &AssetRecord> = catalog
            .unwrap_or_default()
            .iter()
            .map(|r| (r.meta.id.as_str(), r))
            .collect();
        let mut out: BTreeMap<String, (BTreeSet<String>, usize)> = BTreeMap::new();
        for (asset, &n) in &self.assets {
            let licence = match by_id.get(asset.as_str()) {
                Some(r) if !r.meta.license.is_empty() => r.meta.license.clone(),
                Some(_) => "not stated in the catalog".to_owned(),
                None => "unknown (asset not in the catalog given)".to_owned(),
            };
            let entry = out.entry(licence).or_default();
            entry.0.insert(asset.clone());
            entry.1 += n;
        }
        out
    }

    fn render(&self, root: &Path, options: &ExportOptions, report: &ExportReport) -> String {
        let name = root
            .file_name()
            .map_or("dataset".into(), |n| n.to_string_lossy().to_string());
        let licences = self.licences(options.catalog.as_deref());
        let licence_tag = match licences.keys().collect::<Vec<_>>()[..] {
            [one] if !one.contains(' ') => one.to_lowercase(),
            _ => "other".to_owned(),
        };
        let (data_files, loading) = match options.format {
            DatasetFormat::Hf => (
                "data/train-*.parquet",
                "```python\nfrom datasets import load_dataset\nds = load_dataset(\"path/to/this/folder\", split=\"train\")\nds[0][\"guide\"]  # a PIL image\n```\n\n```sql\n-- DuckDB\nSELECT job_id, prompt, len(objects) FROM 'data/*.parquet';\n```",
            ),
            DatasetFormat::Webdataset => (
                "shards/scenes-*.tar",
                "```python\nimport webdataset as wds\nfor sample in wds.WebDataset(\"shards/scenes-{000000..000000}.tar\").decode(\"pil\"):\n    sample[\"guide.png\"], sample[\"layout.json\"]\n```",
            ),
        };
        let mut md = format!(
            "---\nlicense: {licence_tag}\npretty_name: Imaginarium layouts ({name})\ntags:\n- 3d\n- scene-layout\n- synthetic\nconfigs:\n- config_name: default\n  data_files:\n  - split: train\n    path: {data_files}\n---\n\n"
        );
        md += &format!(
            "# Imaginarium layouts: {name}\n\n{} scenes, {} placed objects of {} assets in {} categories, exported as {} ({} shard{}). Each scene is a guide image and the 3D layout of library assets that an Imaginarium pipeline reconstructed from it: per object the asset, its pose (translation in metres, rotation as a w-x-y-z quaternion, per-axis scale), what holds it up, and the room (walls, ceiling height) and guide camera.\n\n",
            report.scenes,
            report.objects,
            self.assets.len(),
            self.categories.len(),
            options.format,
            report.files.len(),
            if report.files.len() == 1 { "" } else { "s" },
        );
        md += &format!("## Loading\n\n{loading}\n\n");
        md += "## Fields\n\n| field | type | meaning |\n| --- | --- | --- |\n";
        for (field, ty, meaning) in FIELD_DOCS {
            md += &format!("| `{field}` | {ty} | {meaning} |\n");
        }
        md += &format!(
            "\nFrame: +Z up, metres; the floor is z = 0. Schema version {EXPORT_SCHEMA_VERSION} (`imaginarium.schema_version` in each file's metadata).\n\n"
        );
        md += "## Licences of the assets used\n\nThe layouts reference library assets; the assets keep their own licences:\n\n| licence | assets | objects |\n| --- | --- | --- |\n";
        for (licence, (assets, objects)) in &licences {
            md += &format!("| {licence} | {} | {objects} |\n", assets.len());
        }
        md += "\n## Prompts\n\n| prompt | scenes |\n| --- | --- |\n";
        let mut prompts: Vec<_> = self.prompts.iter().collect();
        prompts.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
        for (prompt, n) in prompts.iter().take(20) {
            md += &format!("| {} | {n} |\n", prompt.replace('|', "\\|"));
        }
        if prompts.len() > 20 {
            md += &format!("| … {} more | |\n", prompts.len() - 20);
        }
        md += "\n## Categories\n\n| category | objects |\n| --- | --- |\n";
        for (category, n) in &self.categories {
            md += &format!("| {category} | {n} |\n");
        }
        md += &format!(
            "\n## How it was made\n\nGenerated by Imaginarium (guide image → scene analysis → retrieval → rotation, translation and scale estimation → scene-graph refinement → optimisation → physics) and exported with `imaginarium dataset export --format {}`. Seeds: {}. Versions: {}. Backends: {}. Constraints the refinement could not satisfy, over all scenes: {}.\n",
            options.format,
            seed_ranges(&self.seeds),
            join_or_none(&self.versions),
            join_or_none(&self.backends),
            self.violations,
        );
        if !report.skipped.is_empty() || !report.missing.is_empty() {
            md += &format!(
                "\nLeft out: {} scene(s) that could not be read; {} picture(s) missing (their field is empty).\n",
                report.skipped.len(),
                report.missing.len()
            );
        }
        md
    }
}

const FIELD_DOCS: [(&str, &str, &str); 15] = [
    ("job_id", "string", "the generation job"),
    ("scene_path", "string", "the scene's folder in the source dataset"),
    (
        "prompt",
        "string or null",
        "the prompt the guide was made from (null for image jobs)",
    ),
    ("seed", "uint64", "the job's seed"),
    ("guide", "image (PNG)", "the guide image, RGB"),
    (
        "guide_depth",
        "image (16-bit PNG)",
        "the guide's metric depth in millimetres, 0 = unknown",
    ),
    (
        "guide_instances",
        "image (16-bit PNG)",
        "the guide's instance ids, 0 = none",
    ),
    ("result", "image (PNG)", "the layout rendered from the guide camera"),
    (
        "camera",
        "struct",
        "guide camera: pinhole intrinsics (pixels), position, world-from-camera rotation (OpenCV axes)",
    ),
    ("ceiling_height_m", "float32", "room height"),
    (
        "walls",
        "list of struct",
        "wall segments on the floor and their inward normals",
    ),
    (
        "objects",
        "list of struct",
        "placed assets: ids, category, support parent and relation, translation, rotation_wxyz, scale",
    ),
    (
        "violations",
        "list of string",
        "constraints the refinement could not satisfy, in words",
    ),
    ("total_ms", "float32", "time the pipeline took for the scene"),
    (
        "(WebDataset)",
        "files",
        "`KEY.json`, `KEY.layout.json` (the full layout), `KEY.<picture>.png`, optionally `KEY.scene.glb`",
    ),
];

fn join_or_none(items: &BTreeSet<String>) -> String {
    if items.is_empty() {
        "not recorded".to_owned()
    } else {
        items.iter().cloned().collect::<Vec<_>>().join(", ")
    }
}

/// `0–9, 100` for the seeds {0, …, 9, 100}.
fn seed_ranges(seeds: &BTreeSet<u64>) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut it = seeds.iter().copied().peekable();
    while let Some(start) = it.next() {
        let mut end = start;
        while it.peek() == Some(&(end + 1)) {
            end = it.next().unwrap_or(end);
        }
        parts.push(if end == start {
            start.to_string()
        } else {
            format!("{start}–{end}")
        });
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_ranges_collapse_runs() {
        let seeds: BTreeSet<u64> = [0, 1, 2, 3, 7, 9, 10].into_iter().collect();
        assert_eq!(seed_ranges(&seeds), "0–3, 7, 9–10");
        assert_eq!(seed_ranges(&BTreeSet::new()), "none");
    }

    #[test]
    fn an_empty_batch_has_the_schema_and_features_name_every_column() {
        let batch = scenes_batch(&[]).unwrap();
        assert_eq!(batch.num_rows(), 0);
        let features = hf_features();
        for field in hf_schema().fields() {
            assert!(
                features["info"]["features"].get(field.name()).is_some(),
                "no feature for {}",
                field.name()
            );
        }
    }
}
