//! Ingestion: an asset library in, a normalised catalog out (`assets.parquet`, one canonical GLB per
//! asset under `meshes/`, and `ingest-report.json`). Every bad asset is reported with its file and
//! the reason and skipped; the rest is ingested.

pub mod catalog;
pub mod confine;
pub mod fbx;
pub mod load;
pub mod normalize;

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::schema::{assets_from_batch, assets_schema, assets_to_batch};
use serde::{Deserialize, Serialize};

use crate::export::mesh_to_glb;
use crate::export::texture_png;
use crate::export::usd::{TEXTURE_DIR, asset_layer};
use crate::store::{read_parquet, write_atomic, write_parquet};
use crate::{IndexerError, Result};
pub use catalog::{CatalogEntry, discover};

pub const ASSETS_FILE: &str = "assets.parquet";
pub const REPORT_FILE: &str = "ingest-report.json";
pub const MESH_DIR: &str = "meshes";
/// Where each asset's USD layer lives in a catalog, one folder per asset (its textures beside it).
pub const USD_DIR: &str = "usd";

/// The asset's USD layer, relative to the catalog: the normalised mesh as a stage whose default
/// prim a scene references (`scene.usda` with external meshes).
pub fn usd_layer_path(asset_id: &str) -> String {
    format!("{USD_DIR}/{asset_id}/asset.usda")
}

/// Writes the asset's USD layer and its textures under the catalog `out`.
fn write_usd_layer(out: &Path, mesh: &imaginarium_shared::mesh::Mesh, asset_id: &str) -> Result<()> {
    let path = out.join(usd_layer_path(asset_id));
    let dir = path.parent().unwrap_or(out);
    let (text, textures) = asset_layer(mesh, asset_id);
    let texture_dir = dir.join(TEXTURE_DIR);
    std::fs::create_dir_all(if textures.is_empty() { dir } else { &texture_dir })
        .map_err(|e| IndexerError::io(&texture_dir, e))?;
    for t in &textures {
        write_atomic(&texture_dir.join(&t.file), &texture_png(t.texture)?)?;
    }
    write_atomic(&path, text.as_bytes())
}

#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Models with more triangles than this are rejected (templates need no more).
    pub max_triangles: usize,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions { max_triangles: 500_000 }
    }
}

/// One asset that was not ingested, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IngestFailure {
    pub asset: Option<String>,
    pub file: PathBuf,
    pub reason: String,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct IngestReport {
    pub library: PathBuf,
    pub ingested: Vec<String>,
    pub failures: Vec<IngestFailure>,
    /// Assets ingested with a value made usable (see [`catalog::Discovery::warnings`]).
    #[serde(default)]
    pub warnings: Vec<IngestFailure>,
    pub triangles: u64,
    pub seconds: f64,
}

impl IngestReport {
    pub fn assets_per_second(&self) -> f64 {
        self.ingested.len() as f64 / self.seconds.max(1e-9)
    }
}

/// Ingests every asset found in `library` into the catalog directory `out`.
///
/// Fails only when the output cannot be written; per-asset problems go into the report.
pub fn ingest(library: &Path, out: &Path, options: &IngestOptions) -> Result<IngestReport> {
    let start = Instant::now();
    let mesh_dir = out.join(MESH_DIR);
    std::fs::create_dir_all(&mesh_dir).map_err(|e| IndexerError::io(&mesh_dir, e))?;
    let discovery = discover(library);
    let mut report = IngestReport {
        library: library.to_path_buf(),
        failures: discovery.failures,
        warnings: discovery.warnings,
        ..Default::default()
    };
    let mut seen = HashSet::new();
    let mut records = Vec::new();
    for entry in discovery.entries {
        let id = entry.meta.id.clone();
        if !seen.insert(id.clone()) {
            report.failures.push(IngestFailure {
                asset: Some(id.clone()),
                file: PathBuf::from(&entry.meta_source),
                reason: format!("duplicate asset id '{id}' (the first one is kept)"),
            });
            continue;
        }
        // A panic in one asset (a parser bug we do not own) is that asset's failure, not the run's.
        let one = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            ingest_one(&entry, library, out, options)
        }))
        .unwrap_or_else(|_| Err("ingestion of this asset panicked; it is skipped".to_string()));
        match one {
            Ok(record) => {
                report.triangles += record.triangle_count;
                report.ingested.push(id);
                records.push(record);
            }
            Err(reason) => report.failures.push(IngestFailure {
                asset: Some(id),
                file: entry.model_path.clone(),
                reason,
            }),
        }
    }
    let batch = assets_to_batch(&records).map_err(|source| IndexerError::Arrow {
        path: out.join(ASSETS_FILE),
        source,
    })?;
    write_parquet(&out.join(ASSETS_FILE), &[batch], assets_schema())?;
    report.seconds = start.elapsed().as_secs_f64();
    let json = serde_json::to_vec_pretty(&report).map_err(|e| IndexerError::Other(e.to_string()))?;
    write_atomic(&out.join(REPORT_FILE), &json)?;
    Ok(report)
}

/// Ingests one asset; the error string says what was wrong with it.
fn ingest_one(
    entry: &CatalogEntry,
    library: &Path,
    out: &Path,
    options: &IngestOptions,
) -> Result<AssetRecord, String> {
    let meta = &entry.meta;
    meta.validate()
        .map_err(|e| format!("metadata {}: {e}", entry.meta_source))?;
    let folder = confine::AssetFolder::new(&entry.folder)?;
    let limits = load::LoadLimits {
        max_triangles: options.max_triangles,
        ..load::LoadLimits::default()
    };
    let loaded = load::load_model_in(&entry.model_path, &folder, &limits).map_err(|e| e.to_string())?;
    let triangles = loaded.mesh.triangle_count();
    if triangles > options.max_triangles {
        return Err(format!(
            "{triangles} triangles is more than the limit of {}",
            options.max_triangles
        ));
    }
    loaded.mesh.validate("mesh").map_err(|e| e.to_string())?;
    let normalized = normalize::normalize(loaded.mesh, meta).map_err(|e| e.to_string())?;
    let mut hasher = blake3::Hasher::new();
    for f in &loaded.files {
        let bytes = std::fs::read(f).map_err(|e| format!("{}: {e}", f.display()))?;
        hasher.update(&(bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    hasher.update(serde_json::to_string(meta).unwrap_or_default().as_bytes());
    let glb = mesh_to_glb(&normalized.mesh, &meta.id).map_err(|e| e.to_string())?;
    let mesh_path = format!("{MESH_DIR}/{}.glb", meta.id);
    write_atomic(&out.join(&mesh_path), &glb).map_err(|e| e.to_string())?;
    write_usd_layer(out, &normalized.mesh, &meta.id).map_err(|e| e.to_string())?;
    let source_model = entry
        .model_path
        .strip_prefix(library)
        .unwrap_or(&entry.model_path)
        .display()
        .to_string();
    Ok(AssetRecord {
        meta: meta.clone(),
        mesh_path,
        source_model,
        triangle_count: triangles as u64,
        vertex_count: normalized.mesh.vertex_count() as u64,
        extent_m: normalized.extent.to_array(),
        content_hash: hasher.finalize().to_hex().to_string(),
    })
}

/// Reads a catalog written by [`ingest`].
pub fn read_catalog(catalog: &Path) -> Result<Vec<AssetRecord>> {
    let path = catalog.join(ASSETS_FILE);
    let mut out = Vec::new();
    for batch in read_parquet(&path)? {
        out.extend(assets_from_batch(&batch).map_err(|source| IndexerError::Arrow {
            path: path.clone(),
            source,
        })?);
    }
    Ok(out)
}

/// Loads an ingested asset's canonical mesh.
pub fn load_canonical_mesh(catalog: &Path, record: &AssetRecord) -> Result<imaginarium_shared::mesh::Mesh> {
    let path = catalog.join(&record.mesh_path);
    let mut mesh = load::load_model(&path)?.mesh;
    // The GLB holds the canonical mesh under a +Z-up → +Y-up root node, which the loader applied.
    let back = imaginarium_shared::asset::canonical_rotation(
        imaginarium_shared::asset::Axis::PosY,
        imaginarium_shared::asset::Axis::PosZ,
    )
    .map_err(|source| IndexerError::Invalid {
        what: record.meta.id.clone(),
        source,
    })?;
    mesh.transform(glam::Mat4::from_mat3(back));
    Ok(mesh)
}

/// Copies an asset's USD layer folder (a catalog ingested before USD layers has none: skipped).
fn copy_usd_layer(catalog: &Path, out: &Path, asset_id: &str) -> Result<()> {
    let layer = usd_layer_path(asset_id);
    let Some(folder) = Path::new(&layer).parent() else {
        return Ok(());
    };
    let from = catalog.join(folder);
    if !from.is_dir() {
        return Ok(());
    }
    for entry in walk_files(&from)? {
        let rel = entry.strip_prefix(&from).unwrap_or(&entry);
        let to = out.join(folder).join(rel);
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent).map_err(|e| IndexerError::io(parent, e))?;
        }
        std::fs::copy(&entry, &to).map_err(|e| IndexerError::io(&entry, e))?;
    }
    Ok(())
}

/// Every regular file under `dir` (two levels: the layer and its textures folder).
fn walk_files(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut files = Vec::new();
    let mut pending = vec![(dir.to_path_buf(), 0)];
    while let Some((at, depth)) = pending.pop() {
        for entry in std::fs::read_dir(&at).map_err(|e| IndexerError::io(&at, e))? {
            let entry = entry.map_err(|e| IndexerError::io(&at, e))?;
            let kind = entry.file_type().map_err(|e| IndexerError::io(entry.path(), e))?;
            if kind.is_file() {
                files.push(entry.path());
            } else if kind.is_dir() && depth < 1 {
                pending.push((entry.path(), depth + 1));
            }
        }
    }
    files.sort();
    Ok(files)
}

/// Writes a catalog holding only the assets `keep` accepts (their normalised meshes copied), for
/// splits such as a guide library kept out of the target library.
pub fn write_subset(catalog: &Path, out: &Path, keep: impl Fn(&AssetRecord) -> bool) -> Result<usize> {
    let records: Vec<AssetRecord> = read_catalog(catalog)?.into_iter().filter(|r| keep(r)).collect();
    let mesh_dir = out.join(MESH_DIR);
    std::fs::create_dir_all(&mesh_dir).map_err(|e| IndexerError::io(&mesh_dir, e))?;
    for r in &records {
        let (from, to) = (catalog.join(&r.mesh_path), out.join(&r.mesh_path));
        std::fs::copy(&from, &to).map_err(|e| IndexerError::io(&from, e))?;
        copy_usd_layer(catalog, out, &r.meta.id)?;
    }
    let batch = assets_to_batch(&records).map_err(|source| IndexerError::Arrow {
        path: out.join(ASSETS_FILE),
        source,
    })?;
    write_parquet(&out.join(ASSETS_FILE), &[batch], assets_schema())?;
    Ok(records.len())
}
