//! Joining shard indexes (built on several machines with `--shard i/n`) into one.

use std::collections::BTreeMap;
use std::path::Path;

use imaginarium_shared::asset::AssetRecord;

use super::build::{IndexOptions, write_index_files};
use super::feature_store::features_file;
use super::feature_stream::{FeatureStoreWriter, SortedStoreReader};
use super::manifest::Manifest;
use super::voxels::read_voxels;
use crate::ingest::read_catalog;
use crate::{IndexerError, Result};

/// Merges shard index folders into `out`; all shards must share renderer, extractor and framing.
/// Returns the number of assets in the merged index.
pub fn merge_shards(shards: &[&Path], out: &Path) -> Result<usize> {
    let mut manifests = Vec::new();
    for dir in shards {
        let m = Manifest::read(dir)?
            .ok_or_else(|| IndexerError::Other(format!("{}: not an index (no manifest.json)", dir.display())))?;
        manifests.push(m);
    }
    let Some(first) = manifests.first().cloned() else {
        return Err(IndexerError::Other("merge needs at least one shard".into()));
    };
    for (dir, m) in shards.iter().zip(&manifests) {
        if m.settings_key() != first.settings_key() {
            return Err(IndexerError::Other(format!(
                "{}: built with other settings ({} / {}) than {} ({} / {})",
                dir.display(),
                m.extractor,
                m.extractor_signature,
                shards[0].display(),
                first.extractor,
                first.extractor_signature
            )));
        }
    }
    let mut merged = Manifest {
        shard: None,
        assets: BTreeMap::new(),
        ..first.clone()
    };
    // Each asset from the first shard that holds it; the stores are read asset by asset.
    let mut owner: BTreeMap<String, (usize, AssetRecord)> = BTreeMap::new();
    let mut voxels = std::collections::HashMap::new();
    let mut stores = Vec::new();
    for (k, (dir, m)) in shards.iter().zip(&manifests).enumerate() {
        for rec in read_catalog(dir)? {
            if m.assets.contains_key(&rec.meta.id) {
                owner.entry(rec.meta.id.clone()).or_insert((k, rec));
            }
        }
        for (id, row) in read_voxels(dir)? {
            if m.assets.contains_key(&id) {
                voxels.entry(id).or_insert(row);
            }
        }
        stores.push(SortedStoreReader::open(&dir.join(features_file(&m.extractor)))?);
    }
    std::fs::create_dir_all(out).map_err(|e| IndexerError::io(out, e))?;
    let mut store = FeatureStoreWriter::create(&out.join(features_file(&merged.extractor)))?;
    let mut records = Vec::new();
    for (id, (k, rec)) in owner {
        store.push_asset(stores[k].take(&id)?)?;
        merged.assets.insert(id, rec.content_hash.clone());
        records.push(rec);
    }
    let retrieval = store.finish()?;
    let options = IndexOptions {
        extractor: first.extractor_spec.clone(),
        framing: first.framing,
        ann: first.ann,
        ..Default::default()
    };
    let voxels: Vec<_> = records.iter().filter_map(|r| voxels.remove(&r.meta.id)).collect();
    write_index_files(out, &merged, &records, &retrieval, &voxels, &options)?;
    Ok(records.len())
}
