//! `manifest.json`: what an index was built from and with, so re-indexing can skip what has not
//! changed and readers can refuse an index built with another extractor.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::ann::AnnParams;
use crate::render::Framing;
use crate::store::write_atomic;
use crate::{IndexerError, Result};

pub const MANIFEST_FILE: &str = "manifest.json";
pub const MANIFEST_VERSION: u32 = 1;
/// Bump when the renderer's output changes (shading, framing rule, how views share an atlas), to
/// invalidate templates. v2: an index draws 32 views to a pass, not all 182; float rounding of the
/// tile offsets moves a few edge pixels. v3: 8 views of 224² (24 of 128²) a pass, for the same reason.
pub const RENDERER_VERSION: &str = "atlas-lambert-v3";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub version: u32,
    pub indexer_version: String,
    pub renderer: String,
    pub extractor: String,
    pub extractor_signature: String,
    /// Everything needed to build the same extractor again (readers use it for queries).
    pub extractor_spec: crate::features::ExtractorSpec,
    pub framing: Framing,
    pub ann: AnnParams,
    /// Which slice of the catalog this index holds (`[i, n]`), `None` for all of it.
    pub shard: Option<[u32; 2]>,
    /// Asset id → content hash of what was rendered.
    pub assets: BTreeMap<String, String>,
    pub global_dim: usize,
    pub grid_shape: [usize; 3],
    /// Triangles an asset was rendered with at most (0: every triangle); see `render::budget`.
    #[serde(default)]
    pub triangle_budget: u32,
    /// The nearest-neighbour graph's files → their BLAKE3 hashes, checked before the graph is
    /// loaded: graph libraries trust their files (hnsw_rs panics or exits on a truncated one),
    /// so a damaged graph must be caught here. Empty in manifests written before the check.
    #[serde(default)]
    pub graph_files: BTreeMap<String, String>,
}

impl Manifest {
    /// What must match for an asset's old features to be reused.
    pub fn settings_key(&self) -> String {
        let key = serde_json::json!([
            self.renderer,
            self.extractor,
            self.extractor_signature,
            self.framing,
            self.triangle_budget
        ]);
        blake3::hash(key.to_string().as_bytes()).to_hex().to_string()
    }

    pub fn read(dir: &Path) -> Result<Option<Manifest>> {
        let path = dir.join(MANIFEST_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| IndexerError::io(&path, e))?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| IndexerError::metadata(&path, e.to_string()))
    }

    /// Refuses graph files whose content is not what the build wrote.
    pub fn check_graph_files(&self, dir: &Path) -> Result<()> {
        for (name, want) in &self.graph_files {
            let path = dir.join(name);
            if file_hash(&path)? != *want {
                return Err(IndexerError::Other(format!(
                    "{}: the nearest-neighbour graph is damaged (its content differs from what the build wrote); `imaginarium index` on the same catalog rebuilds it (the features are kept)",
                    path.display()
                )));
            }
        }
        Ok(())
    }

    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| IndexerError::Other(e.to_string()))?;
        write_atomic(&dir.join(MANIFEST_FILE), &json)
    }
}

/// BLAKE3 of a file's bytes, hex, read in pieces (a graph can be gigabytes).
pub fn file_hash(path: &Path) -> Result<String> {
    let mut hasher = blake3::Hasher::new();
    hasher
        .update_reader(std::fs::File::open(path).map_err(|e| IndexerError::io(path, e))?)
        .map_err(|e| IndexerError::io(path, e))?;
    Ok(hasher.finalize().to_hex().to_string())
}
