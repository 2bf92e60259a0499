//! The `usearch` and `usearch-f16` backends: USearch's HNSW (C++, through its cxx bindings),
//! inner-product metric on vectors stored as f32 or as half floats, saved as one file
//! `<basename>.usearch`.
//!
//! USearch keeps a search's candidate lists in per-thread contexts allocated once, where hnsw_rs
//! builds a heap of `Arc`s and a hash set per query and locks each neighbour list it reads; that
//! difference in query cost is why this backend exists (docs/benchmarks.md).

use std::path::Path;

use rayon::prelude::*;
use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

use super::{AnnIndex, AnnParams, FlatVectors, Hit};
use crate::{IndexerError, Result};

pub struct UsearchIndex {
    index: Index,
}

/// How the graph stores its vectors (queries are f32 either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Storage {
    F32,
    F16,
}

impl Storage {
    fn scalar(self) -> ScalarKind {
        match self {
            Storage::F32 => ScalarKind::F32,
            Storage::F16 => ScalarKind::F16,
        }
    }
}

pub(super) fn files(basename: &str) -> Vec<String> {
    vec![format!("{basename}.usearch")]
}

fn error(what: impl std::fmt::Display, e: impl std::fmt::Display) -> IndexerError {
    IndexerError::Other(format!("{what}: usearch: {e}"))
}

fn graph_path(dir: &Path, basename: &str) -> Result<String> {
    let path = dir.join(format!("{basename}.usearch"));
    path.to_str()
        .map(str::to_owned)
        .ok_or_else(|| error(path.display(), "the path is not UTF-8, which USearch needs"))
}

impl UsearchIndex {
    /// Builds the graph with every rayon thread (each add takes one of the index's thread
    /// contexts; the graph may differ run to run, search results agree up to ANN error).
    pub fn build(vectors: &FlatVectors, params: AnnParams, storage: Storage) -> Result<UsearchIndex> {
        let options = IndexOptions {
            dimensions: vectors.dim,
            metric: MetricKind::IP,
            quantization: storage.scalar(),
            connectivity: params.max_connections,
            expansion_add: params.ef_construction,
            expansion_search: params.ef_search,
            multi: false,
        };
        let index = Index::new(&options).map_err(|e| error("new index", e))?;
        index
            .reserve_capacity_and_threads(vectors.len(), rayon::current_num_threads())
            .map_err(|e| error(format!("reserving {} vectors", vectors.len()), e))?;
        (0..vectors.len())
            .into_par_iter()
            .try_for_each(|row| index.add(row as u64, vectors.row(row)))
            .map_err(|e| error("adding a vector", e))?;
        Ok(UsearchIndex { index })
    }

    pub fn load(dir: &Path, basename: &str, params: AnnParams, storage: Storage) -> Result<UsearchIndex> {
        let path = graph_path(dir, basename)?;
        if !Path::new(&path).is_file() {
            return Err(error(&path, "the graph file is missing"));
        }
        let index = Index::restore(&path).map_err(|e| error(&path, e))?;
        if index.metric_kind() != MetricKind::IP || index.scalar_kind() != storage.scalar() {
            return Err(error(
                &path,
                format!("not an inner-product graph of {storage:?} vectors, as the manifest says"),
            ));
        }
        index.change_expansion_search(params.ef_search);
        Ok(UsearchIndex { index })
    }

    fn to_hits(&self, found: std::result::Result<usearch::ffi::Matches, impl std::fmt::Display>) -> Vec<Hit> {
        match found {
            Ok(m) => m
                .keys
                .iter()
                .zip(&m.distances)
                .map(|(&key, &distance)| Hit {
                    row: key as usize,
                    similarity: 1.0 - distance,
                })
                .collect(),
            // Only a query of another dimension gets here; the index's own extractor makes them.
            Err(e) => {
                tracing::error!(error = %e, dimensions = self.index.dimensions(), "usearch search failed");
                Vec::new()
            }
        }
    }
}

impl AnnIndex for UsearchIndex {
    fn len(&self) -> usize {
        self.index.size()
    }

    fn set_ef(&mut self, ef: usize) {
        self.index.change_expansion_search(ef);
    }

    fn search(&self, query: &[f32], k: usize) -> Vec<Hit> {
        self.to_hits(self.index.search(query, k))
    }

    fn search_among(&self, query: &[f32], k: usize, allowed: &[usize]) -> Vec<Hit> {
        self.to_hits(
            self.index
                .filtered_search(query, k, |key| allowed.binary_search(&(key as usize)).is_ok()),
        )
    }

    fn save(&self, dir: &Path, basename: &str) -> Result<()> {
        let path = graph_path(dir, basename)?;
        self.index.save(&path).map_err(|e| error(&path, e))
    }
}
