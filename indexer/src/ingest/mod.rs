//! Ingestion: an asset library in, a normalised catalog out (`assets.parquet`, one canonical GLB per
//! asset under `meshes/`, and `ingest-report.json`). Every bad asset is reported with its file and
//! the reason and skipped; the rest is ingested.

pub mod catalog;
pub mod classes;
pub mod confine;
pub mod fbx;
pub mod load;
pub mod normalize;
pub mod placement;
pub mod surfaces;
pub mod symmetry;
pub mod units;

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use imaginarium_shared::asset::{AssetRecord, ScalingStrategy, Symmetry, THIN_RATIO};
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
/// Where the assets' USD layers live in a catalog (their textures in `usd/textures/`).
pub const USD_DIR: &str = "usd";

/// The asset's USD layer, relative to the catalog: the normalised mesh as a stage whose default
/// prim a scene references (`scene.usda` with external meshes).
pub fn usd_layer_path(asset_id: &str) -> String {
    format!("{USD_DIR}/{asset_id}.usda")
}

/// Whether `file` (a name in `usd/textures/`) is one of `asset_id`'s textures:
/// `<asset id>_m<material>_<slot>.png`.
fn is_texture_of(file: &str, asset_id: &str) -> bool {
    let Some(rest) = file.strip_prefix(asset_id).and_then(|r| r.strip_prefix("_m")) else {
        return false;
    };
    let digits = rest.chars().take_while(char::is_ascii_digit).count();
    digits > 0 && matches!(&rest[digits..], "_base.png" | "_mr.png" | "_normal.png")
}

/// Writes the asset's USD layer and its textures under the catalog `out` (the folders exist).
fn write_usd_layer(out: &Path, mesh: &imaginarium_shared::mesh::Mesh, asset_id: &str) -> Result<()> {
    let (text, textures) = asset_layer(mesh, asset_id);
    let texture_dir = out.join(USD_DIR).join(TEXTURE_DIR);
    for t in &textures {
        write_atomic(&texture_dir.join(&t.file), &texture_png(t.texture)?)?;
    }
    write_atomic(&out.join(usd_layer_path(asset_id)), text.as_bytes())
}

#[derive(Debug, Clone)]
pub struct IngestOptions {
    /// Models with more triangles than this are rejected (templates need no more).
    pub max_triangles: usize,
    /// Whether to write each asset's USD layer beside its GLB (what `scene.usda` with external
    /// meshes references). About 2.5× the GLB's size on disk, as text.
    pub usd_layers: bool,
}

impl Default for IngestOptions {
    fn default() -> Self {
        IngestOptions {
            max_triangles: 500_000,
            usd_layers: true,
        }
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
    /// What ingestion read from the geometry: rotational symmetry about up where the metadata
    /// says otherwise (reported only, the metadata wins) and where it is silent (taken, recorded as
    /// the record's `inferred_symmetry`); the unit a model without `size_m` was written in, where
    /// metres are implausible (taken: the catalog is in metres); the shelves a container without
    /// `subspaces` has (taken, the record's `inferred_surfaces`); the scaling strategy of one
    /// whose metadata names none (taken, the record's `inferred_scaling`).
    #[serde(default)]
    pub inferred: Vec<IngestFailure>,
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
    for dir in [out.join(MESH_DIR), out.join(USD_DIR).join(TEXTURE_DIR)] {
        std::fs::create_dir_all(&dir).map_err(|e| IndexerError::io(&dir, e))?;
    }
    let discovery = discover(library);
    let mut report = IngestReport {
        library: library.to_path_buf(),
        failures: discovery.failures,
        warnings: discovery.warnings,
        ..Default::default()
    };
    let mut seen = HashSet::new();
    let mut records = Vec::new();
    let stated_classes = classes::StatedClasses::of(discovery.entries.iter().map(|e| &e.meta));
    for mut entry in discovery.entries {
        let class_note = stated_classes.complete(&mut entry.meta);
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
            Ok((record, inferred)) => {
                for reason in class_note.into_iter().chain(inferred) {
                    report.inferred.push(IngestFailure {
                        asset: Some(id.clone()),
                        file: entry.model_path.clone(),
                        reason,
                    });
                }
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
    for (i, reason) in placement::settle_by_category(&mut records) {
        report.inferred.push(IngestFailure {
            asset: Some(records[i].meta.id.clone()),
            file: library.join(&records[i].source_model),
            reason,
        });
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

/// Ingests one asset, with what its geometry says that its metadata does not; the error string
/// says what was wrong with it.
fn ingest_one(
    entry: &CatalogEntry,
    library: &Path,
    out: &Path,
    options: &IngestOptions,
) -> Result<(AssetRecord, Vec<String>), String> {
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
    let mut notes = Vec::new();
    let longest = normalized.extent.max_element();
    match normalized.size_reading {
        Some(units::SizeReading::Unit(unit)) => notes.push(format!(
            "no size_m, and {:.4} units is implausible in metres for its longest side: read as {} ({longest:.2} m); set \"size_m\" in asset.json to say otherwise",
            longest / unit.factor(),
            unit.name()
        )),
        Some(units::SizeReading::Implausible) => notes.push(format!(
            "no size_m, and a longest side of {longest:.4} units is implausible in metres and in every common unit (a room's objects are {}–{} m); kept as it is: set \"size_m\" in asset.json",
            units::SHORTEST_PLAUSIBLE,
            units::LONGEST_PLAUSIBLE
        )),
        _ => {}
    }
    // The metadata's symmetry wins, checked against the shape; where it is silent, the shape and
    // its colours decide.
    let (inferred_symmetry, inferred) = match meta.symmetry {
        Some(said) => (None, symmetry::disagreement(&normalized.mesh, said)),
        None => {
            let (found, agreement) = symmetry::infer_symmetry(&normalized.mesh, symmetry::Likeness::ShapeAndColour);
            let note = (found != Symmetry::None).then(|| {
                format!(
                    "symmetry {} inferred from the shape and its colours (they agree with themselves turned to {:.0} %); set \"symmetry\" in asset.json to say otherwise",
                    found.name(),
                    agreement * 100.0
                )
            });
            (Some(found), note)
        }
    };
    notes.extend(inferred);
    // Where the metadata names no scaling strategy, the shape's proportions and its symmetry do.
    let inferred_scaling = meta.scaling_strategy.is_none().then(|| {
        let symmetry = meta.symmetry.or(inferred_symmetry).unwrap_or_default();
        let strategy = ScalingStrategy::infer(normalized.extent.to_array(), symmetry);
        let why = match strategy {
            ScalingStrategy::SortedAnisotropic => {
                format!("thin: its longest side is over {THIN_RATIO} times its shortest")
            }
            ScalingStrategy::Radial => "round about up".to_owned(),
            _ => "neither thin nor round".to_owned(),
        };
        notes.push(format!(
            "scaling strategy {} read from the shape ({why}); set \"scaling_strategy\" in asset.json to say otherwise",
            strategy.as_str()
        ));
        strategy
    });
    // Where the metadata names no placement, the geometry says whether it hangs or stands, and
    // on what.
    let inferred_placement = if meta.placement.is_empty() {
        placement::infer_placement(&normalized.mesh).map_or_else(Vec::new, |(found, why)| {
            notes.push(format!(
                "placement {} read from the geometry ({why}); set \"placement\" in asset.json to say otherwise",
                placement::names(&found)
            ));
            found
        })
    } else {
        Vec::new()
    };
    let inferred_surfaces = surfaces::support_surfaces(&normalized.mesh);
    let shelf_heights: Vec<String> = inferred_surfaces
        .iter()
        .filter(|s| s.kind == imaginarium_shared::asset::SurfaceKind::Shelf)
        .map(|s| format!("{:.2} m", s.height))
        .collect();
    if meta.subspaces.is_empty() && !shelf_heights.is_empty() {
        notes.push(format!(
            "{} {} read from the geometry (at {}); taken as its subspaces shelf_0…; set \"subspaces\" in asset.json to say otherwise",
            shelf_heights.len(),
            if shelf_heights.len() == 1 { "shelf" } else { "shelves" },
            shelf_heights.join(", ")
        ));
    }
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
    if options.usd_layers {
        write_usd_layer(out, &normalized.mesh, &meta.id).map_err(|e| e.to_string())?;
    }
    let source_model = entry
        .model_path
        .strip_prefix(library)
        .unwrap_or(&entry.model_path)
        .display()
        .to_string();
    let record = AssetRecord {
        meta: meta.clone(),
        mesh_path,
        source_model,
        triangle_count: triangles as u64,
        vertex_count: normalized.mesh.vertex_count() as u64,
        extent_m: normalized.extent.to_array(),
        content_hash: hasher.finalize().to_hex().to_string(),
        inferred_symmetry,
        inferred_surfaces,
        inferred_scaling,
        inferred_placement,
    };
    Ok((record, notes))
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

/// Copies an asset's USD layer and its textures (a catalog ingested before USD layers has none:
/// nothing to copy).
fn copy_usd_layer(catalog: &Path, out: &Path, asset_id: &str) -> Result<()> {
    let layer = usd_layer_path(asset_id);
    if !catalog.join(&layer).is_file() {
        return Ok(());
    }
    let copy = |rel: &Path| {
        let (from, to) = (catalog.join(rel), out.join(rel));
        std::fs::copy(&from, &to)
            .map(|_| ())
            .map_err(|e| IndexerError::io(&from, e))
    };
    copy(Path::new(&layer))?;
    let textures = Path::new(USD_DIR).join(TEXTURE_DIR);
    let listing = catalog.join(&textures);
    for entry in std::fs::read_dir(&listing).map_err(|e| IndexerError::io(&listing, e))? {
        let name = entry.map_err(|e| IndexerError::io(&listing, e))?.file_name();
        if name.to_str().is_some_and(|n| is_texture_of(n, asset_id)) {
            copy(&textures.join(name))?;
        }
    }
    Ok(())
}

/// Writes a catalog holding only the assets `keep` accepts (their normalised meshes copied), for
/// splits such as a guide library kept out of the target library.
pub fn write_subset(catalog: &Path, out: &Path, keep: impl Fn(&AssetRecord) -> bool) -> Result<usize> {
    let records: Vec<AssetRecord> = read_catalog(catalog)?.into_iter().filter(|r| keep(r)).collect();
    for dir in [out.join(MESH_DIR), out.join(USD_DIR).join(TEXTURE_DIR)] {
        std::fs::create_dir_all(&dir).map_err(|e| IndexerError::io(&dir, e))?;
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_assets_textures_are_told_apart_from_a_longer_ids() {
        assert!(is_texture_of("chair_m0_base.png", "chair"));
        assert!(is_texture_of("chair_m12_normal.png", "chair"));
        assert!(!is_texture_of("chair_mini_m0_base.png", "chair"));
        assert!(!is_texture_of("chair_m0_base.png.tmp", "chair"));
        assert!(!is_texture_of("chair_m_base.png", "chair"));
        assert_eq!(usd_layer_path("chair"), "usd/chair.usda");
    }
}
