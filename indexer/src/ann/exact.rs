//! Exact search: every stored vector scored against the query. The small-library path and the
//! reference that ANN recall is measured against, so it has to be fast and bit-for-bit
//! reproducible.
//!
//! The scan is memory-bound (one pass over 4 × rows × dim bytes a query), so what matters is
//! touching nothing else: the best `k` are kept by a running selection ([`TopK`]) that rejects
//! almost every row with one comparison, instead of a hit per row collected and partially sorted
//! (a buffer the size of the library, page-faulted in for every query). Scoring four rows at once
//! against one query load, as BLAS kernels do, was measured slower here (docs/benchmarks.md); a
//! batch of queries is a matrix product, where BLAS's tiling does pay.

use ndarray::linalg::general_mat_mul;
use ndarray::{Array2, ArrayView2, s};

use super::Hit;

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
        let mut top = TopK::new(k);
        match allowed {
            Some(rows) => {
                for &row in rows {
                    top.offer(Hit {
                        row,
                        similarity: dot(self.row(row), query),
                    });
                }
            }
            None => self.score_rows(0..self.len(), query, &mut top),
        }
        top.into_sorted()
    }

    /// [`FlatVectors::exact_search`] over the whole set for many queries at once, as blocks of
    /// queries against blocks of rows in one matrix product each (ndarray's, which is
    /// matrixmultiply's packed SIMD sgemm on one thread): the vectors are read once per block of
    /// queries instead of once per query, and every load feeds many multiply-adds. `queries` has
    /// the vectors' dimension. The hits are one query at a time's up to rounding: the product sums
    /// in its own order, so a similarity may differ in its last bits and two rows tied to those
    /// bits may swap.
    pub fn exact_search_batch(&self, queries: &FlatVectors, k: usize) -> Vec<Vec<Hit>> {
        // 64 queries × 2048 rows of scores: 512 KiB, written and read back while in cache.
        const QUERY_BLOCK: usize = 64;
        const ROW_BLOCK: usize = 2048;
        let (n, dim) = (self.len(), self.dim);
        let mut best: Vec<TopK> = (0..queries.len()).map(|_| TopK::new(k)).collect();
        if n == 0 || dim == 0 || queries.dim != dim {
            return best.into_iter().map(TopK::into_sorted).collect();
        }
        let mut scores = Array2::<f32>::zeros((QUERY_BLOCK.min(queries.len()), ROW_BLOCK.min(n)));
        for (block, tops) in best.chunks_mut(QUERY_BLOCK).enumerate() {
            let first = block * QUERY_BLOCK;
            let query_rows = &queries.data[first * dim..(first + tops.len()) * dim];
            let q = ArrayView2::from_shape((tops.len(), dim), query_rows).expect("a whole number of query rows");
            for start in (0..n).step_by(ROW_BLOCK) {
                let end = (start + ROW_BLOCK).min(n);
                let r = ArrayView2::from_shape((end - start, dim), &self.data[start * dim..end * dim])
                    .expect("a whole number of stored rows");
                let mut block_scores = scores.slice_mut(s![..tops.len(), ..end - start]);
                general_mat_mul(1.0, &q, &r.t(), 0.0, &mut block_scores);
                for (top, sims) in tops.iter_mut().zip(block_scores.rows()) {
                    for (i, &similarity) in sims.iter().enumerate() {
                        top.offer(Hit {
                            row: start + i,
                            similarity,
                        });
                    }
                }
            }
        }
        best.into_iter().map(TopK::into_sorted).collect()
    }

    /// Offers the rows of a contiguous range to `top`.
    fn score_rows(&self, rows: std::ops::Range<usize>, query: &[f32], top: &mut TopK) {
        if self.dim == 0 {
            return;
        }
        let slab = &self.data[rows.start * self.dim..rows.end * self.dim];
        for (i, r) in slab.chunks_exact(self.dim).enumerate() {
            top.offer(Hit {
                row: rows.start + i,
                similarity: dot(r, query),
            });
        }
    }
}

/// Better first: higher similarity, then the lower row. A total order, so the best k are one set
/// however they are found.
fn better(a: &Hit, b: &Hit) -> std::cmp::Ordering {
    b.similarity.total_cmp(&a.similarity).then(a.row.cmp(&b.row))
}

/// The best `k` hits of a stream, in O(k) memory: hits are kept until there are 2k, then cut
/// back to the best k, whose worst becomes the bar a new hit must beat. Amortised O(1) a hit,
/// and one comparison for the great majority that do not come near the bar.
struct TopK {
    k: usize,
    hits: Vec<Hit>,
    bar: Option<Hit>,
}

impl TopK {
    fn new(k: usize) -> TopK {
        TopK {
            k,
            hits: Vec::with_capacity(2 * k),
            bar: None,
        }
    }

    #[inline]
    fn offer(&mut self, hit: Hit) {
        if let Some(bar) = &self.bar {
            // Fast reject on the similarity alone; ties are settled by the full order.
            if hit.similarity < bar.similarity || better(&hit, bar).is_ge() {
                return;
            }
        }
        if self.k == 0 {
            return;
        }
        self.hits.push(hit);
        if self.hits.len() >= 2 * self.k {
            keep_best(&mut self.hits, self.k);
            self.bar = self.hits.iter().copied().max_by(better);
        }
    }

    /// The kept hits, best first.
    fn into_sorted(mut self) -> Vec<Hit> {
        keep_best(&mut self.hits, self.k);
        self.hits.sort_by(better);
        self.hits
    }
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

/// The dot product in eight lanes, each summed in order, then the lanes in order: what two 4-wide
/// (or one 8-wide) SIMD registers compute without fast-math, so the compiler vectorises it on
/// any target and the result is the same bit for bit everywhere.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    lane_sum::<8>(a, b)
}

/// The dot product in `N` lanes, each summed in order, then the lanes in order, then the tail.
/// Fixed-size chunks leave no bounds checks in the loop, and the lanes no addition waiting on the
/// one before.
#[inline(always)]
pub(super) fn lane_sum<const N: usize>(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ra) = a.as_chunks::<N>();
    let (cb, rb) = b.as_chunks::<N>();
    let mut acc = [0.0f32; N];
    for (x, y) in ca.iter().zip(cb) {
        for k in 0..N {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ann::tests::unit;
    use rand::SeedableRng;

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
    fn the_running_selection_keeps_the_best_k_of_any_order() {
        // Ties on similarity are broken by the lower row, whatever order the hits come in.
        let sims = [0.5, 0.9, 0.1, 0.9, 0.7, 0.5, 0.3, 0.9, 0.2, 0.6];
        let hits: Vec<Hit> = sims
            .iter()
            .enumerate()
            .map(|(row, &similarity)| Hit { row, similarity })
            .collect();
        for reversed in [false, true] {
            let mut top = TopK::new(4);
            let order: Vec<Hit> = if reversed {
                hits.iter().rev().copied().collect()
            } else {
                hits.clone()
            };
            order.into_iter().for_each(|h| top.offer(h));
            let rows: Vec<usize> = top.into_sorted().iter().map(|h| h.row).collect();
            assert_eq!(rows, [1, 3, 7, 4], "reversed {reversed}");
        }
        let mut none = TopK::new(0);
        none.offer(hits[0]);
        assert!(none.into_sorted().is_empty());
    }

    #[test]
    fn exact_search_scans_every_row_and_every_allowed_row() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let rows: Vec<Vec<f32>> = (0..1003).map(|_| unit(&mut rng, 24)).collect();
        let flat = FlatVectors::from_rows(&rows);
        let q = unit(&mut rng, 24);
        let mut all: Vec<Hit> = (0..rows.len())
            .map(|row| Hit {
                row,
                similarity: dot(&rows[row], &q),
            })
            .collect();
        all.sort_by(better);
        assert_eq!(flat.exact_search(&q, 7, None), all[..7]);
        assert_eq!(flat.exact_search(&q, 5000, None).len(), 1003);
        let allowed: Vec<usize> = (0..1003).filter(|r| r % 3 == 2).collect();
        let expected: Vec<Hit> = all.iter().filter(|h| h.row % 3 == 2).take(6).copied().collect();
        assert_eq!(flat.exact_search(&q, 6, Some(&allowed)), expected);
        assert!(flat.exact_search(&q, 0, None).is_empty());
    }

    #[test]
    fn batched_exact_search_answers_as_one_query_at_a_time() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // Past one block of rows and one of queries, with ragged last blocks of both.
        let rows: Vec<Vec<f32>> = (0..5000).map(|_| unit(&mut rng, 48)).collect();
        let flat = FlatVectors::from_rows(&rows);
        let queries = FlatVectors::from_rows(&(0..70).map(|_| unit(&mut rng, 48)).collect::<Vec<_>>());
        let batch = flat.exact_search_batch(&queries, 10);
        assert_eq!(batch.len(), 70);
        for (q, hits) in batch.iter().enumerate() {
            let one = flat.exact_search(queries.row(q), 10, None);
            let rows = |h: &[Hit]| h.iter().map(|h| h.row).collect::<Vec<_>>();
            assert_eq!(rows(hits), rows(&one), "query {q}");
            for (b, o) in hits.iter().zip(&one) {
                assert!((b.similarity - o.similarity).abs() < 1e-5, "query {q}: {b:?} vs {o:?}");
            }
            assert!(hits.windows(2).all(|w| w[0].similarity >= w[1].similarity));
        }
        assert!(
            FlatVectors::from_rows(&[])
                .exact_search_batch(&queries, 5)
                .iter()
                .all(Vec::is_empty)
        );
        assert!(flat.exact_search_batch(&queries, 0).iter().all(Vec::is_empty));
    }
}
