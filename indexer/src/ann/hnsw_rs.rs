//! The `hnsw-rs` backend: an HNSW graph built and searched by the hnsw_rs crate, saved as
//! `<basename>.hnsw.graph` and `<basename>.hnsw.data`.

use std::path::Path;

use hnsw_rs::prelude::{AnnT, DistL2, Hnsw, HnswIo, Neighbour};

use super::{AnnIndex, AnnParams, FlatVectors, Hit};
use crate::{IndexerError, Result};

/// Euclidean distance on unit vectors orders neighbours exactly as cosine similarity does
/// (‖a − b‖² = 2 − 2 cos). hnsw_rs's dot-product distance would skip a subtraction, but it
/// asserts that every vector is a unit vector to within 2e-6 and panics otherwise, which a
/// query from a model's output cannot promise (not measured; see docs/benchmarks.md, "Search side
/// by side").
pub struct HnswRsIndex {
    graph: Hnsw<'static, f32, DistL2>,
    ef: usize,
}

pub(super) fn files(basename: &str) -> Vec<String> {
    vec![format!("{basename}.hnsw.graph"), format!("{basename}.hnsw.data")]
}

impl HnswRsIndex {
    /// Builds the graph with all cores (insertion order does not change which rows exist; the
    /// graph itself may differ run to run, search results agree up to ANN error).
    pub fn build(vectors: &FlatVectors, params: AnnParams) -> HnswRsIndex {
        let n = vectors.len().max(1);
        // hnsw_rs only saves graphs built with its maximum of 16 layers; unused layers cost nothing.
        let graph = Hnsw::<f32, DistL2>::new(params.max_connections, n, 16, params.ef_construction, DistL2 {});
        let rows: Vec<(&[f32], usize)> = (0..vectors.len()).map(|i| (vectors.row(i), i)).collect();
        graph.parallel_insert_slice(&rows);
        let mut index = HnswRsIndex {
            graph,
            ef: params.ef_search,
        };
        index.graph.set_searching_mode(true);
        index
    }

    pub fn load(dir: &Path, basename: &str, params: AnnParams) -> Result<HnswRsIndex> {
        let graph_file = dir.join(format!("{basename}.hnsw.graph"));
        if !graph_file.is_file() {
            return Err(IndexerError::Other(format!(
                "{}: HNSW graph is missing",
                graph_file.display()
            )));
        }
        // hnsw_rs ties a loaded graph's lifetime to its loader; an index lives as long as the
        // process that opened it, so the loader is given that lifetime.
        let io: &'static mut HnswIo = Box::leak(Box::new(HnswIo::new(dir, basename)));
        let mut graph = io
            .load_hnsw::<f32, DistL2>()
            .map_err(|e| IndexerError::Other(format!("{}: cannot load HNSW '{basename}': {e}", dir.display())))?;
        graph.set_searching_mode(true);
        Ok(HnswRsIndex {
            graph,
            ef: params.ef_search,
        })
    }

    /// The graph itself, for [`super::PackedHnsw::pack`].
    pub(super) fn graph(&self) -> &Hnsw<'static, f32, DistL2> {
        &self.graph
    }

    fn to_hits(found: Vec<Neighbour>) -> Vec<Hit> {
        found
            .into_iter()
            .map(|n| Hit {
                row: n.d_id,
                similarity: 1.0 - 0.5 * n.distance * n.distance,
            })
            .collect()
    }
}

impl AnnIndex for HnswRsIndex {
    fn len(&self) -> usize {
        self.graph.get_nb_point()
    }

    fn set_ef(&mut self, ef: usize) {
        self.ef = ef;
    }

    fn search(&self, query: &[f32], k: usize) -> Vec<Hit> {
        Self::to_hits(self.graph.search(query, k, self.ef.max(k)))
    }

    fn search_among(&self, query: &[f32], k: usize, allowed: &[usize]) -> Vec<Hit> {
        let filter = |id: &usize| allowed.binary_search(id).is_ok();
        Self::to_hits(self.graph.search_filter(query, k, self.ef.max(k), Some(&filter)))
    }

    fn save(&self, dir: &Path, basename: &str) -> Result<()> {
        self.graph
            .file_dump(dir, basename)
            .map_err(|e| IndexerError::Other(format!("{}: cannot write HNSW '{basename}': {e}", dir.display())))?;
        Ok(())
    }
}
