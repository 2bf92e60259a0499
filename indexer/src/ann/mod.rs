//! Nearest-neighbour search over unit vectors: an approximate graph index saved next to the
//! index, and exact search as the fallback for small subsets and the reference for recall.
//!
//! [`AnnIndex`] is what a graph backend does; [`AnnBackend`] is the registry — one variant per
//! backend, and [`AnnBackend::build`] / [`AnnBackend::load`] the one place a name becomes an
//! index. Adding a backend is a file implementing [`AnnIndex`] and a variant with its arms here.
//! `hnsw-rs` (the hnsw_rs crate) is the default; `hnsw-rs-packed` searches the graph hnsw_rs
//! builds from hnswlib's memory layout; `packed` builds that layout itself by hnswlib's algorithm;
//! `usearch` (USearch's HNSW, C++ through cxx) builds faster than hnsw_rs (docs/benchmarks.md,
//! "Search side by side").

mod exact;
mod hnsw_rs;
mod kernel;
mod packed;
mod usearch;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use self::hnsw_rs::HnswRsIndex;
pub use self::packed::PackedHnsw;
pub use self::usearch::{Storage, UsearchIndex};
pub use exact::{FlatVectors, dot};

use crate::{IndexerError, Result};

/// Graph parameters, saved in the index manifest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnnParams {
    /// Manifests written before there was a choice were all hnsw-rs.
    #[serde(default)]
    pub backend: AnnBackend,
    pub max_connections: usize,
    pub ef_construction: usize,
    pub ef_search: usize,
}

impl Default for AnnParams {
    fn default() -> Self {
        AnnParams {
            backend: AnnBackend::default(),
            max_connections: 24,
            ef_construction: 200,
            ef_search: 64,
        }
    }
}

/// Which graph library builds and searches the retrieval vectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnnBackend {
    #[default]
    HnswRs,
    /// hnsw_rs's graph, searched from one buffer where each node's links precede its vector.
    HnswRsPacked,
    /// hnswlib's algorithm, built and searched here in the same layout as `HnswRsPacked`.
    Packed,
    Usearch,
    /// USearch's graph over vectors stored as half floats: half the memory and the bandwidth of
    /// every distance, for similarities good to about three decimals.
    UsearchF16,
}

impl AnnBackend {
    pub const ALL: &'static [AnnBackend] = &[
        AnnBackend::HnswRs,
        AnnBackend::HnswRsPacked,
        AnnBackend::Packed,
        AnnBackend::Usearch,
        AnnBackend::UsearchF16,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AnnBackend::HnswRs => "hnsw-rs",
            AnnBackend::HnswRsPacked => "hnsw-rs-packed",
            AnnBackend::Packed => "packed",
            AnnBackend::Usearch => "usearch",
            AnnBackend::UsearchF16 => "usearch-f16",
        }
    }

    /// Builds a graph over `vectors` with every core.
    pub fn build(self, vectors: &FlatVectors, params: AnnParams) -> Result<Box<dyn AnnIndex>> {
        Ok(match self {
            AnnBackend::HnswRs => Box::new(HnswRsIndex::build(vectors, params)),
            AnnBackend::HnswRsPacked => Box::new(PackedHnsw::build(vectors, params)?),
            AnnBackend::Packed => Box::new(PackedHnsw::build_native(vectors, params)?),
            AnnBackend::Usearch => Box::new(UsearchIndex::build(vectors, params, Storage::F32)?),
            AnnBackend::UsearchF16 => Box::new(UsearchIndex::build(vectors, params, Storage::F16)?),
        })
    }

    /// Opens the graph `basename` that this backend saved in `dir`.
    pub fn load(self, dir: &Path, basename: &str, params: AnnParams) -> Result<Box<dyn AnnIndex>> {
        Ok(match self {
            AnnBackend::HnswRs => Box::new(HnswRsIndex::load(dir, basename, params)?),
            AnnBackend::HnswRsPacked | AnnBackend::Packed => Box::new(PackedHnsw::load_file(
                &dir.join(format!("{basename}.hnswpack")),
                params.ef_search,
            )?),
            AnnBackend::Usearch => Box::new(UsearchIndex::load(dir, basename, params, Storage::F32)?),
            AnnBackend::UsearchF16 => Box::new(UsearchIndex::load(dir, basename, params, Storage::F16)?),
        })
    }

    /// The files a saved graph `basename` consists of.
    pub fn files(self, basename: &str) -> Vec<String> {
        match self {
            AnnBackend::HnswRs => self::hnsw_rs::files(basename),
            AnnBackend::HnswRsPacked | AnnBackend::Packed => self::packed::files(basename),
            AnnBackend::Usearch | AnnBackend::UsearchF16 => self::usearch::files(basename),
        }
    }
}

impl std::fmt::Display for AnnBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for AnnBackend {
    type Err = IndexerError;
    fn from_str(s: &str) -> Result<Self> {
        AnnBackend::ALL.iter().copied().find(|b| b.name() == s).ok_or_else(|| {
            let known: Vec<&str> = AnnBackend::ALL.iter().map(|b| b.name()).collect();
            IndexerError::Other(format!(
                "'{s}' is not a nearest-neighbour backend (known: {})",
                known.join(", ")
            ))
        })
    }
}

/// An approximate nearest-neighbour graph over unit vectors whose ids are row numbers.
/// Searches take `&self` and may run on many threads at once.
pub trait AnnIndex: Send + Sync {
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The candidate-list size of later searches (a search for `k` uses at least `k`).
    fn set_ef(&mut self, ef: usize);

    /// About the `k` rows most similar to `query`, best first.
    fn search(&self, query: &[f32], k: usize) -> Vec<Hit>;

    /// [`AnnIndex::search`] among `allowed` rows only (sorted ascending).
    fn search_among(&self, query: &[f32], k: usize, allowed: &[usize]) -> Vec<Hit>;

    /// [`AnnIndex::search`] for every row of `queries`, spread over rayon's threads; the answers
    /// are each query's own, in order.
    fn search_batch(&self, queries: &FlatVectors, k: usize) -> Vec<Vec<Hit>> {
        use rayon::prelude::*;
        (0..queries.len())
            .into_par_iter()
            .map(|q| self.search(queries.row(q), k))
            .collect()
    }

    /// Writes the graph into `dir` as the files [`AnnBackend::files`] names.
    fn save(&self, dir: &Path, basename: &str) -> Result<()>;
}

/// A hit: the vector's row and its cosine similarity to the query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub row: usize,
    pub similarity: f32,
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

    /// A random unit vector (also the exact search's tests' source of vectors).
    pub(super) fn unit(rng: &mut impl Rng, dim: usize) -> Vec<f32> {
        let mut v: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter_mut().for_each(|x| *x /= n);
        v
    }

    /// 4000 points near 40 centres.
    fn clustered() -> Vec<Vec<f32>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let centres: Vec<Vec<f32>> = (0..40).map(|_| unit(&mut rng, 32)).collect();
        (0..4000)
            .map(|i| {
                let c = &centres[i % 40];
                let noise = unit(&mut rng, 32);
                let mut v: Vec<f32> = c.iter().zip(&noise).map(|(a, b)| a + 0.3 * b).collect();
                let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
                v.iter_mut().for_each(|x| *x /= n);
                v
            })
            .collect()
    }

    #[test]
    fn every_backend_agrees_with_exact_search_and_survives_a_reload() {
        let rows = clustered();
        let flat = FlatVectors::from_rows(&rows);
        for &backend in AnnBackend::ALL {
            let params = AnnParams {
                backend,
                ..AnnParams::default()
            };
            let mut index = backend.build(&flat, params).unwrap();
            assert_eq!(index.len(), 4000, "{backend}");
            // Half floats round each similarity to about three decimals.
            let tolerance = match backend {
                AnnBackend::UsearchF16 => 3e-3,
                AnnBackend::HnswRs | AnnBackend::HnswRsPacked | AnnBackend::Packed | AnnBackend::Usearch => 1e-4,
            };
            // The graphs are built by every thread at once, so which rows a search misses differs
            // from run to run: the exact nearest is asked of nearly every query, not of each one.
            let mut total = 0.0;
            let mut nearest_found = 0;
            for q in 0..50 {
                let query = &rows[q * 13];
                let exact = flat.exact_search(query, 10, None);
                assert_eq!(exact[0].row, q * 13);
                let found = index.search(query, 10);
                assert!(
                    found.windows(2).all(|w| w[0].similarity >= w[1].similarity),
                    "{backend}"
                );
                if found[0].row == exact[0].row {
                    nearest_found += 1;
                    assert!(
                        (found[0].similarity - exact[0].similarity).abs() < tolerance,
                        "{backend}: {} vs {}",
                        found[0].similarity,
                        exact[0].similarity
                    );
                }
                total += recall(&found, &exact);
            }
            assert!(
                nearest_found >= 48,
                "{backend}: the nearest row for {nearest_found} of 50"
            );
            assert!(total / 50.0 > 0.95, "{backend}: recall {}", total / 50.0);

            let dir = tempfile::tempdir().unwrap();
            index.save(dir.path(), "test").unwrap();
            for file in backend.files("test") {
                assert!(dir.path().join(&file).is_file(), "{backend}: {file}");
            }
            let mut loaded = backend.load(dir.path(), "test", params).unwrap();
            // The reloaded graph is the saved one: every answer is the same, row and similarity.
            index.set_ef(128);
            loaded.set_ef(128);
            for q in (0..4000).step_by(97) {
                let (before, after) = (index.search(&rows[q], 10), loaded.search(&rows[q], 10));
                assert_eq!(before.len(), 10, "{backend}");
                assert_eq!(before, after, "{backend}: row {q} before and after the reload");
            }
            let q = &rows[7];
            // Filtered search only returns allowed rows.
            let allowed: Vec<usize> = (0..4000).filter(|r| r % 2 == 1).collect();
            let hits = loaded.search_among(q, 5, &allowed);
            assert!(!hits.is_empty() && hits.iter().all(|h| h.row % 2 == 1), "{backend}");
            let err = backend.load(dir.path(), "absent", params).err().expect("absent graph");
            assert!(err.to_string().contains("absent"), "{backend}: {err}");
        }
    }

    #[test]
    fn usearch_refuses_a_truncated_graph_file() {
        // (hnsw_rs trusts its files; the index checks their hashes before it loads them.)
        let rows = clustered();
        let flat = FlatVectors::from_rows(&rows[..500]);
        let params = AnnParams {
            backend: AnnBackend::Usearch,
            ..AnnParams::default()
        };
        let dir = tempfile::tempdir().unwrap();
        AnnBackend::Usearch
            .build(&flat, params)
            .unwrap()
            .save(dir.path(), "g")
            .unwrap();
        let path = dir.path().join("g.usearch");
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 3]).unwrap();
        let err = AnnBackend::Usearch
            .load(dir.path(), "g", params)
            .err()
            .expect("truncated graph");
        assert!(err.to_string().contains("g.usearch"), "{err}");
    }

    #[test]
    fn backends_are_named_for_the_cli_and_the_manifest() {
        for &b in AnnBackend::ALL {
            assert_eq!(b.name().parse::<AnnBackend>().unwrap(), b);
            assert_eq!(serde_json::to_value(b).unwrap(), b.name());
        }
        let err = "faiss".parse::<AnnBackend>().unwrap_err().to_string();
        assert!(
            err.contains("faiss") && err.contains("hnsw-rs, hnsw-rs-packed, packed, usearch"),
            "{err}"
        );
        // A manifest from before the choice existed reads as hnsw-rs.
        let old: AnnParams =
            serde_json::from_str(r#"{"max_connections": 24, "ef_construction": 200, "ef_search": 64}"#).unwrap();
        assert_eq!(old, AnnParams::default());
    }
}
