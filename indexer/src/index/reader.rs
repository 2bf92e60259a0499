//! An index opened for queries: retrieval within a class and per-asset templates.

use imaginarium_shared::geometry::voxels::VoxelGrid;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::ViewSet;

use super::HNSW_BASENAME;
use super::feature_store::{features_file, features_from_batch};
use super::manifest::Manifest;
use super::views::{VIEWS_FILE, View, views_from_batch};
use super::voxels::read_voxels;
use crate::ann::{AnnIndex, FlatVectors};
use crate::features::FeatureExtractor;
use crate::ingest::read_catalog;
use crate::store::read_parquet;
use crate::{IndexerError, Result};

/// Classes smaller than this are searched exactly: it is faster than a filtered graph walk.
const EXACT_BELOW: usize = 4096;

#[derive(Debug, Clone, PartialEq)]
pub struct AssetHit {
    pub asset_id: String,
    pub category: String,
    /// Best cosine similarity over the asset's retrieval views.
    pub score: f32,
    pub best_view: u16,
}

pub struct AssetIndex {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub assets: Vec<AssetRecord>,
    asset_row: HashMap<String, usize>,
    extractor: Box<dyn FeatureExtractor>,
    views: Vec<View>,
    /// Retrieval vectors (dodeca20) and which (asset, view) each is.
    retrieval: FlatVectors,
    owners: Vec<(usize, u16)>,
    class_rows: HashMap<String, Vec<usize>>,
    /// `None` for an empty index.
    graph: Option<Box<dyn AnnIndex>>,
    /// Patch grids of the 162 template views, per asset, in view order.
    templates: Vec<Vec<Vec<f32>>>,
    /// Voxel proxies by asset id (empty for indexes built before proxies existed).
    pub voxels: HashMap<String, Arc<VoxelGrid>>,
}

impl AssetIndex {
    /// Opens an index; with `extractor`, refuses one built with another extractor.
    pub fn open(dir: &Path, extractor: Option<&str>) -> Result<AssetIndex> {
        let manifest = Manifest::read(dir)?.ok_or_else(|| {
            IndexerError::Other(format!(
                "{}: not an index (no manifest.json); build one with `imaginarium index`",
                dir.display()
            ))
        })?;
        if let Some(want) = extractor
            && want != manifest.extractor
        {
            return Err(IndexerError::Other(format!(
                "{}: index was built with the '{}' extractor, not '{want}'; rebuild it with --extractor {want} or choose '{}'",
                dir.display(),
                manifest.extractor,
                manifest.extractor
            )));
        }
        let extractor = manifest
            .extractor_spec
            .build()
            .map_err(|e| IndexerError::Other(format!("{}: {e}", dir.display())))?;
        if extractor.signature() != manifest.extractor_signature {
            return Err(IndexerError::Other(format!(
                "{}: features were computed by '{}' but this build computes '{}'; re-run `imaginarium index`",
                dir.display(),
                manifest.extractor_signature,
                extractor.signature()
            )));
        }
        let assets = read_catalog(dir)?;
        let asset_row: HashMap<String, usize> =
            assets.iter().enumerate().map(|(i, a)| (a.meta.id.clone(), i)).collect();
        let mut views = Vec::new();
        for b in read_parquet(&dir.join(VIEWS_FILE))? {
            views.extend(views_from_batch(&b)?);
        }
        let mut retrieval_rows = Vec::new();
        let mut owners = Vec::new();
        let mut templates = vec![vec![Vec::new(); ViewSet::Pose162.len()]; assets.len()];
        for b in read_parquet(&dir.join(features_file(&manifest.extractor)))? {
            for row in features_from_batch(&b)? {
                let Some(&a) = asset_row.get(&row.asset_id) else {
                    continue;
                };
                match row.view_set {
                    // Views that showed nothing have no vector (the writer skipped them too).
                    ViewSet::Dodeca20 if row.global.is_empty() => {}
                    ViewSet::Dodeca20 => {
                        owners.push((a, row.view_index));
                        retrieval_rows.push(row.global);
                    }
                    ViewSet::Pose162 => {
                        if let Some(slot) = templates[a].get_mut(row.view_index as usize) {
                            *slot = row.grid;
                        }
                    }
                }
            }
        }
        let mut class_rows: HashMap<String, Vec<usize>> = HashMap::new();
        for (row, &(a, _)) in owners.iter().enumerate() {
            class_rows
                .entry(assets[a].meta.retrieval_class.clone())
                .or_default()
                .push(row);
        }
        let graph = if retrieval_rows.is_empty() {
            None
        } else {
            manifest.check_graph_files(dir)?;
            Some(manifest.ann.backend.load(dir, HNSW_BASENAME, manifest.ann)?)
        };
        Ok(AssetIndex {
            dir: dir.to_path_buf(),
            manifest,
            assets,
            asset_row,
            extractor,
            views,
            retrieval: FlatVectors::from_rows(&retrieval_rows),
            owners,
            class_rows,
            graph,
            templates,
            voxels: read_voxels(dir)?
                .into_iter()
                .map(|(id, r)| (id, Arc::new(r.grid)))
                .collect(),
        })
    }

    pub fn extractor(&self) -> &dyn FeatureExtractor {
        self.extractor.as_ref()
    }

    pub fn asset(&self, id: &str) -> Option<&AssetRecord> {
        self.asset_row.get(id).map(|&i| &self.assets[i])
    }

    /// Views of one set, in index order.
    pub fn views(&self, set: ViewSet) -> Vec<View> {
        let mut v: Vec<View> = self.views.iter().filter(|v| v.set == set).copied().collect();
        v.sort_by_key(|v| v.index);
        v
    }

    /// The 162 template grids of an asset.
    pub fn templates(&self, asset_id: &str) -> Option<&[Vec<f32>]> {
        self.asset_row.get(asset_id).map(|&i| self.templates[i].as_slice())
    }

    /// The retrieval vectors of an asset (one per dodeca20 view).
    pub fn retrieval_vectors(&self, asset_id: &str) -> Vec<&[f32]> {
        let Some(&a) = self.asset_row.get(asset_id) else {
            return Vec::new();
        };
        self.owners
            .iter()
            .enumerate()
            .filter(|(_, (o, _))| *o == a)
            .map(|(r, _)| self.retrieval.row(r))
            .collect()
    }

    pub fn classes(&self) -> impl Iterator<Item = &str> {
        self.class_rows.keys().map(String::as_str)
    }

    /// The `k` assets whose retrieval views are most similar to `query`, optionally within one
    /// retrieval class.
    pub fn search(&self, query: &[f32], k: usize, class: Option<&str>) -> Vec<AssetHit> {
        let views_wanted = (k + 2) * ViewSet::Dodeca20.len();
        // The graph searches with the manifest's ef, or `views_wanted` where that is larger.
        let hits = match (class, &self.graph) {
            (_, None) => Vec::new(),
            (Some(c), Some(graph)) => match self.class_rows.get(c) {
                None => Vec::new(),
                Some(rows) if rows.len() < EXACT_BELOW => self.retrieval.exact_search(query, views_wanted, Some(rows)),
                Some(rows) => graph.search_among(query, views_wanted, rows),
            },
            (None, Some(_)) if self.retrieval.len() < EXACT_BELOW => {
                self.retrieval.exact_search(query, views_wanted, None)
            }
            (None, Some(graph)) => graph.search(query, views_wanted),
        };
        let mut best: HashMap<usize, (f32, u16)> = HashMap::new();
        for h in hits {
            let (a, v) = self.owners[h.row];
            let e = best.entry(a).or_insert((f32::NEG_INFINITY, v));
            if h.similarity > e.0 {
                *e = (h.similarity, v);
            }
        }
        let mut out: Vec<AssetHit> = best
            .into_iter()
            .map(|(a, (score, best_view))| AssetHit {
                asset_id: self.assets[a].meta.id.clone(),
                category: self.assets[a].meta.category.clone(),
                score,
                best_view,
            })
            .collect();
        out.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.asset_id.cmp(&b.asset_id)));
        out.truncate(k);
        out
    }

    /// The nearest-neighbour graph alone (for measuring it against exact search); `None` when
    /// empty.
    pub fn graph(&self) -> Option<&dyn AnnIndex> {
        self.graph.as_deref()
    }

    pub fn retrieval(&self) -> &FlatVectors {
        &self.retrieval
    }
}
