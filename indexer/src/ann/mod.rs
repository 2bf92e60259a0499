//! Nearest-neighbour search over unit vectors: an HNSW graph (hnsw_rs) saved next to the index,
//! and exact search as the fallback for small subsets and the reference for recall.

use std::path::Path;

use hnsw_rs::prelude::{AnnT, DistL2, Hnsw, HnswIo};
use serde::{Deserialize, Serialize};

use crate::{IndexerError, Result};

/// HNSW parameters, saved in the index manifest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnnParams {
    pub max_connections: usize,
    pub ef_construction: usize,
    pub ef_search: usize,
}

impl Default for AnnParams {
    fn default() -> Self {
        AnnParams {
            max_connections: 24,
            ef_construction: 200,
            ef_search: 64,
        }
    }
}

/// A hit: the vector's row and its cosine similarity to the query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub row: usize,
    pub similarity: f32,
}

/// Vectors stored row-major in one buffer, for exact search.
pub struct FlatVectors {
    pub dim: usize,
    pub data: Vec<f32>,
}

impl FlatVectors {
    pub fn from_rows(rows: &[Vec<f32>]) -> FlatVectors {
        let dim = rows.first().map_or(0, Vec::len);
        FlatVectors {
            dim,
            data: rows.iter().flatten().copied().collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The `k` most similar rows (by dot product), optionally only among `allowed` rows.
    pub fn exact_search(&self, query: &[f32], k: usize, allowed: Option<&[usize]>) -> Vec<Hit> {
        let score = |row: usize| Hit {
            row,
            similarity: dot(self.row(row), query),
        };
        let hits: Vec<Hit> = match allowed {
            Some(rows) => rows.iter().map(|&r| score(r)).collect(),
            None => (0..self.len()).map(score).collect(),
        };
        top_k(hits, k)
    }

    /// [`FlatVectors::exact_search`] over the whole set for many queries at once: the rows are
    /// walked in blocks that stay in cache while every query is scored against them, so the
    /// vectors are read from memory once per batch instead of once per query. The answers are
    /// exactly those of one query at a time.
    pub fn exact_search_batch(&self, queries: &FlatVectors, k: usize) -> Vec<Vec<Hit>> {
        // 256 rows of 384 floats: 384 KiB, within a core's L2.
        const BLOCK_BYTES: usize = 384 << 10;
        let n = self.len();
        let block = (BLOCK_BYTES / (4 * self.dim.max(1))).clamp(1, n.max(1));
        // Each query keeps its best hits so far, cut back to the best k whenever it doubles: the
        // memory stays O(queries × k) whatever the number of rows.
        let mut best: Vec<Vec<Hit>> = (0..queries.len()).map(|_| Vec::with_capacity(2 * k + block)).collect();
        for start in (0..n).step_by(block) {
            let rows = start..(start + block).min(n);
            for (q, out) in best.iter_mut().enumerate() {
                let query = queries.row(q);
                out.extend(rows.clone().map(|row| Hit {
                    row,
                    similarity: dot(self.row(row), query),
                }));
                if out.len() >= 2 * k.max(1) + block {
                    keep_best(out, k);
                }
            }
        }
        best.into_iter().map(|hits| top_k(hits, k)).collect()
    }
}

/// Better first: higher similarity, then the lower row. A total order, so the best k are one set
/// however they are found.
fn better(a: &Hit, b: &Hit) -> std::cmp::Ordering {
    b.similarity.total_cmp(&a.similarity).then(a.row.cmp(&b.row))
}

/// Cuts `hits` to its best `k` (in no particular order).
fn keep_best(hits: &mut Vec<Hit>, k: usize) {
    if k == 0 {
        hits.clear();
    } else if hits.len() > k {
        hits.select_nth_unstable_by(k - 1, better);
        hits.truncate(k);
    }
}

/// The `k` best hits, best first.
fn top_k(mut hits: Vec<Hit>, k: usize) -> Vec<Hit> {
    keep_best(&mut hits, k);
    hits.sort_by(better);
    hits
}

/// The dot product in eight lanes, each summed in order, then the lanes in order: what two 4-wide
/// (or one 8-wide) SIMD registers compute without fast-math, so the compiler vectorises it on
/// any target and the result is the same bit for bit everywhere. Fixed-size chunks leave no
/// bounds checks in the loop.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ra) = a.as_chunks::<8>();
    let (cb, rb) = b.as_chunks::<8>();
    let mut acc = [0.0f32; 8];
    for (x, y) in ca.iter().zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// An HNSW graph over unit vectors; data ids are row numbers. Euclidean distance on unit vectors
/// orders neighbours exactly as cosine similarity does (‖a − b‖² = 2 − 2 cos).
pub struct HnswIndex {
    graph: Hnsw<'static, f32, DistL2>,
    pub params: AnnParams,
}

impl HnswIndex {
    /// Builds the graph with all cores (insertion order does not change which rows exist; the
    /// graph itself may differ run to run, search results agree up to ANN error).
    pub fn build(vectors: &FlatVectors, params: AnnParams) -> HnswIndex {
        let n = vectors.len().max(1);
        // hnsw_rs only saves graphs built with its maximum of 16 layers; unused layers cost nothing.
        let graph = Hnsw::<f32, DistL2>::new(params.max_connections, n, 16, params.ef_construction, DistL2 {});
        let rows: Vec<(&[f32], usize)> = (0..vectors.len()).map(|i| (vectors.row(i), i)).collect();
        graph.parallel_insert_slice(&rows);
        let mut index = HnswIndex { graph, params };
        index.graph.set_searching_mode(true);
        index
    }

    pub fn len(&self) -> usize {
        self.graph.get_nb_point()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn search(&self, query: &[f32], k: usize, ef: usize) -> Vec<Hit> {
        self.to_hits(self.graph.search(query, k, ef.max(k)))
    }

    /// Search restricted to `allowed` rows (sorted ascending).
    pub fn search_among(&self, query: &[f32], k: usize, ef: usize, allowed: &Vec<usize>) -> Vec<Hit> {
        self.to_hits(self.graph.search_filter(query, k, ef.max(k), Some(allowed)))
    }

    fn to_hits(&self, found: Vec<hnsw_rs::prelude::Neighbour>) -> Vec<Hit> {
        found
            .into_iter()
            .map(|n| Hit {
                row: n.d_id,
                similarity: 1.0 - 0.5 * n.distance * n.distance,
            })
            .collect()
    }

    /// Writes `<basename>.hnsw.graph` and `<basename>.hnsw.data` into `dir`.
    pub fn save(&self, dir: &Path, basename: &str) -> Result<()> {
        self.graph
            .file_dump(dir, basename)
            .map_err(|e| IndexerError::Other(format!("{}: cannot write HNSW '{basename}': {e}", dir.display())))?;
        Ok(())
    }

    pub fn load(dir: &Path, basename: &str, params: AnnParams) -> Result<HnswIndex> {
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
        Ok(HnswIndex { graph, params })
    }
}

/// Fraction of the exact top-k that an approximate answer found.
pub fn recall(approx: &[Hit], exact: &[Hit]) -> f32 {
    if exact.is_empty() {
        return 1.0;
    }
    let found = exact.iter().filter(|e| approx.iter().any(|a| a.row == e.row)).count();
    found as f32 / exact.len() as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn unit(rng: &mut impl Rng, dim: usize) -> Vec<f32> {
        let mut v: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter_mut().for_each(|x| *x /= n);
        v
    }

    #[test]
    fn dot_by_hand_and_as_the_plain_sum_in_eight_lanes() {
        let a: Vec<f32> = (0..19).map(|i| i as f32 * 0.5).collect();
        let b: Vec<f32> = (0..19).map(|i| 1.0 - i as f32 * 0.1).collect();
        let plain: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - plain).abs() < 1e-4, "{} vs {plain}", dot(&a, &b));
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]), 32.0);
        assert_eq!(dot(&[], &[]), 0.0);
        // The lane order, written out: lane k sums elements k, k + 8, …; then lanes 0..8; then the tail.
        let mut lanes = [0.0f32; 8];
        for i in 0..16 {
            lanes[i % 8] += a[i] * b[i];
        }
        let expected = lanes.iter().sum::<f32>() + a[16] * b[16] + a[17] * b[17] + a[18] * b[18];
        assert_eq!(dot(&a, &b).to_bits(), expected.to_bits());
    }

    #[test]
    fn batched_exact_search_answers_as_one_query_at_a_time() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let rows: Vec<Vec<f32>> = (0..3000).map(|_| unit(&mut rng, 48)).collect();
        let flat = FlatVectors::from_rows(&rows);
        let queries = FlatVectors::from_rows(&(0..17).map(|_| unit(&mut rng, 48)).collect::<Vec<_>>());
        let batch = flat.exact_search_batch(&queries, 10);
        assert_eq!(batch.len(), 17);
        for (q, hits) in batch.iter().enumerate() {
            assert_eq!(hits, &flat.exact_search(queries.row(q), 10, None));
            assert!(hits.windows(2).all(|w| w[0].similarity >= w[1].similarity));
        }
        assert!(
            FlatVectors::from_rows(&[])
                .exact_search_batch(&queries, 5)
                .iter()
                .all(Vec::is_empty)
        );
    }

    #[test]
    fn hnsw_agrees_with_exact_search_and_survives_a_reload() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Clustered data: 40 centres, points near them.
        let centres: Vec<Vec<f32>> = (0..40).map(|_| unit(&mut rng, 32)).collect();
        let rows: Vec<Vec<f32>> = (0..4000)
            .map(|i| {
                let c = &centres[i % 40];
                let noise = unit(&mut rng, 32);
                let mut v: Vec<f32> = c.iter().zip(&noise).map(|(a, b)| a + 0.3 * b).collect();
                let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
                v.iter_mut().for_each(|x| *x /= n);
                v
            })
            .collect();
        let flat = FlatVectors::from_rows(&rows);
        let index = HnswIndex::build(&flat, AnnParams::default());
        assert_eq!(index.len(), 4000);
        let mut total = 0.0;
        for q in 0..50 {
            let query = &rows[q * 13];
            let exact = flat.exact_search(query, 10, None);
            assert_eq!(exact[0].row, q * 13);
            total += recall(&index.search(query, 10, 64), &exact);
        }
        assert!(total / 50.0 > 0.95, "recall {}", total / 50.0);

        let dir = tempfile::tempdir().unwrap();
        index.save(dir.path(), "test").unwrap();
        let loaded = HnswIndex::load(dir.path(), "test", AnnParams::default()).unwrap();
        let q = &rows[7];
        assert_eq!(loaded.search(q, 1, 64)[0].row, 7);
        // Filtered search only returns allowed rows.
        let allowed: Vec<usize> = (0..4000).filter(|r| r % 2 == 1).collect();
        let hits = loaded.search_among(q, 5, 64, &allowed);
        assert!(!hits.is_empty() && hits.iter().all(|h| h.row % 2 == 1));
        assert!(HnswIndex::load(dir.path(), "absent", AnnParams::default()).is_err());
    }
}
