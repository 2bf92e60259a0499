//! Joining shard indexes (built on several machines with `--shard i/n`) into one.

use std::collections::BTreeMap;
use std::path::Path;

use super::build::{IndexOptions, write_index_files};
use super::feature_store::{features_file, features_from_batch};
use super::manifest::Manifest;
use super::voxels::read_voxels;
use crate::ingest::read_catalog;
use crate::store::read_parquet;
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
    let (mut records, mut rows) = (Vec::new(), Vec::new());
    let mut voxels = std::collections::HashMap::new();
    for (dir, m) in shards.iter().zip(&manifests) {
        for rec in read_catalog(dir)? {
            if m.assets.contains_key(&rec.meta.id) && !merged.assets.contains_key(&rec.meta.id) {
                merged.assets.insert(rec.meta.id.clone(), rec.content_hash.clone());
                records.push(rec);
            }
        }
        for (id, row) in read_voxels(dir)? {
            if m.assets.contains_key(&id) {
                voxels.entry(id).or_insert(row);
            }
        }
        for batch in read_parquet(&dir.join(features_file(&m.extractor)))? {
            rows.extend(
                features_from_batch(&batch)?
                    .into_iter()
                    .filter(|r| m.assets.contains_key(&r.asset_id)),
            );
        }
    }
    // A row is kept once even if two shards both held the asset.
    records.sort_by(|a, b| a.meta.id.cmp(&b.meta.id));
    rows.sort_by(|a, b| {
        (&a.asset_id, a.view_set.name(), a.view_index).cmp(&(&b.asset_id, b.view_set.name(), b.view_index))
    });
    rows.dedup_by(|a, b| a.asset_id == b.asset_id && a.view_set == b.view_set && a.view_index == b.view_index);
    std::fs::create_dir_all(out).map_err(|e| IndexerError::io(out, e))?;
    let options = IndexOptions {
        extractor: first.extractor_spec.clone(),
        framing: first.framing,
        ann: first.ann,
        ..Default::default()
    };
    let voxels: Vec<_> = records.iter().filter_map(|r| voxels.remove(&r.meta.id)).collect();
    write_index_files(out, &merged, &records, &rows, &voxels, &options)?;
    Ok(records.len())
}
