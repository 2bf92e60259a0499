//! The `packed` backend's construction: HNSW built straight into the packed layout by hnswlib's
//! algorithm (Malkov & Yashunin's insertion with their neighbour-selection heuristic), on every
//! core.
//!
//! hnsw_rs builds its graph in three to four times hnswlib's time (docs/benchmarks.md, "Search
//! side by side"): each insertion searches through the same locked, reference-counted nodes its
//! queries do. Here an insertion searches link lists kept as atomic words over the rows as they
//! lie, with the query search's visited tags, heaps and prefetching. A list is rewritten only
//! under its node's lock, and no thread ever holds two node locks, so there is no lock order to
//! get wrong; a reader takes no lock at all: a list another thread is rewriting reads as node ids,
//! old or new, which only makes that one step of the walk a little worse. With one thread the
//! build is deterministic; with more, which links win a race differs from run to run (as
//! hnsw_rs's parallel insertion does).

use std::cmp::Reverse;
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering::Relaxed};
use std::sync::{Mutex, MutexGuard};

use rand::{Rng, SeedableRng};

use super::{Candidate, PackedHnsw, Scratch, Shape, inner_product, prefetch};
use crate::ann::{AnnParams, FlatVectors};
use crate::{IndexerError, Result};

/// The layer draw's seed (hnswlib's default, for no reason but a fixed one).
const LEVEL_SEED: u64 = 100;
/// Layers above this are never drawn (a node reaches it with chance M^-16).
const MAX_LEVEL: u8 = 15;

/// Builds the graph over `vectors` (rows are node ids) with `params.max_connections` links per
/// node on the upper layers and twice that on the base layer, as hnsw_rs and hnswlib do.
pub(in crate::ann) fn build(vectors: &FlatVectors, params: AnnParams) -> Result<PackedHnsw> {
    let len = vectors.len();
    if len > u32::MAX as usize {
        return Err(IndexerError::Other(format!(
            "building the packed graph: {len} rows do not fit 32-bit node ids"
        )));
    }
    let builder = Builder::new(vectors, params);
    if len > 0 {
        builder.insert_all(rayon::current_num_threads().max(1));
    }
    builder.finish(params.ef_search)
}

/// The graph while nodes are being inserted.
struct Builder<'a> {
    vectors: &'a FlatVectors,
    /// Links chosen for a new node on every layer, and an upper layer's capacity.
    links: usize,
    /// A base-layer list's capacity.
    base_links: usize,
    ef_construction: usize,
    levels: Vec<u8>,
    /// Per node: the link count, then `base_links` slots.
    base: Vec<AtomicU32>,
    /// Where each node's layer-1 list starts in `upper`; its higher layers follow.
    upper_start: Vec<usize>,
    /// Per node and layer 1 to its top: the link count, then `links` slots.
    upper: Vec<AtomicU32>,
    /// Whoever rewrites a node's lists holds its lock.
    locks: Vec<Mutex<()>>,
    /// The entry point and the top layer; held for a whole insertion by a node that will
    /// become the new entry point, as hnswlib does.
    top: Mutex<Top>,
}

#[derive(Debug, Clone, Copy)]
struct Top {
    entry: u32,
    level: u8,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn atomics(count: usize) -> Vec<AtomicU32> {
    (0..count).map(|_| AtomicU32::new(0)).collect()
}

impl<'a> Builder<'a> {
    fn new(vectors: &'a FlatVectors, params: AnnParams) -> Builder<'a> {
        let len = vectors.len();
        let links = params.max_connections.max(2);
        let base_links = 2 * links;
        // Each node's top layer: ⌊−ln U / ln M⌋, HNSW's exponentially thinning layers.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(LEVEL_SEED);
        let scale = 1.0 / (links as f64).ln();
        let levels: Vec<u8> = (0..len)
            .map(|_| {
                let u: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
                (-u.ln() * scale).min(MAX_LEVEL as f64) as u8
            })
            .collect();
        let mut upper_start = Vec::with_capacity(len);
        let mut at = 0;
        for &level in &levels {
            upper_start.push(at);
            at += level as usize * (1 + links);
        }
        let entry_level = levels.first().copied().unwrap_or(0);
        Builder {
            vectors,
            links,
            base_links,
            ef_construction: params.ef_construction.max(links),
            base: atomics(len * (1 + base_links)),
            upper: atomics(at),
            upper_start,
            locks: (0..len).map(|_| Mutex::new(())).collect(),
            levels,
            top: Mutex::new(Top {
                entry: 0,
                level: entry_level,
            }),
        }
    }

    /// Node 0 is the first entry point; the others are inserted by `threads` threads taking
    /// the next row in turn.
    fn insert_all(&self, threads: usize) {
        let next = AtomicUsize::new(1);
        let work = || {
            let mut scratch = Scratch::new(self.vectors.len());
            let mut links = Vec::new();
            loop {
                let node = next.fetch_add(1, Relaxed);
                if node >= self.vectors.len() {
                    break;
                }
                self.insert(node as u32, &mut scratch, &mut links);
            }
        };
        if threads == 1 {
            work();
        } else {
            std::thread::scope(|scope| {
                for _ in 0..threads {
                    scope.spawn(work);
                }
            });
        }
    }

    #[inline]
    fn distance(&self, a: &[f32], node: u32) -> f32 {
        -inner_product(a, self.vectors.row(node as usize))
    }

    /// `node`'s list on `level` (its count, then its slots); none above the node's top layer.
    fn list(&self, node: u32, level: u8) -> &[AtomicU32] {
        if level > self.levels[node as usize] {
            return &[];
        }
        if level == 0 {
            let start = node as usize * (1 + self.base_links);
            &self.base[start..start + 1 + self.base_links]
        } else {
            let start = self.upper_start[node as usize] + (level as usize - 1) * (1 + self.links);
            &self.upper[start..start + 1 + self.links]
        }
    }

    /// Copies `node`'s links on `level` into `out`.
    fn read_links(&self, node: u32, level: u8, out: &mut Vec<u32>) {
        out.clear();
        let list = self.list(node, level);
        if let Some((count, slots)) = list.split_first() {
            let count = (count.load(Relaxed) as usize).min(slots.len());
            out.extend(slots[..count].iter().map(|slot| slot.load(Relaxed)));
        }
    }

    /// Sets `node`'s links on `level`; the caller holds the node's lock.
    fn write_links(&self, node: u32, level: u8, links: &[u32]) {
        if let Some((count, slots)) = self.list(node, level).split_first() {
            let links = &links[..links.len().min(slots.len())];
            for (slot, &n) in slots.iter().zip(links) {
                slot.store(n, Relaxed);
            }
            count.store(links.len() as u32, Relaxed);
        }
    }

    fn insert(&self, node: u32, scratch: &mut Scratch, links: &mut Vec<u32>) {
        let level = self.levels[node as usize];
        let query = self.vectors.row(node as usize);
        let guard = lock(&self.top);
        let top = *guard;
        let promoted = (level > top.level).then_some(guard);
        let mut nearest = Candidate {
            distance: self.distance(query, top.entry),
            node: top.entry,
        };
        for l in (level + 1..=top.level).rev() {
            nearest = self.greedy(query, nearest, l, links);
        }
        for l in (0..=level.min(top.level)).rev() {
            let found = self.search_layer(query, nearest, l, scratch, links);
            let chosen = self.select(&found, self.links);
            if let Some(&first) = found.first() {
                nearest = first;
            }
            self.connect(node, l, &chosen, links);
        }
        if let Some(mut guard) = promoted {
            *guard = Top { entry: node, level };
        }
    }

    /// Moves from `from` to whichever neighbour on `level` is nearer, until none is.
    fn greedy(&self, query: &[f32], mut from: Candidate, level: u8, links: &mut Vec<u32>) -> Candidate {
        let mut moved = true;
        while moved {
            moved = false;
            self.read_links(from.node, level, links);
            for &n in links.iter() {
                let distance = self.distance(query, n);
                if distance < from.distance {
                    from = Candidate { distance, node: n };
                    moved = true;
                }
            }
        }
        from
    }

    /// The `ef_construction` nearest nodes on `level` that a best-first walk from `start` finds,
    /// nearest first (the query search's walk, over the lists as they stand).
    fn search_layer(
        &self,
        query: &[f32],
        start: Candidate,
        level: u8,
        scratch: &mut Scratch,
        links: &mut Vec<u32>,
    ) -> Vec<Candidate> {
        let ef = self.ef_construction;
        scratch.start();
        scratch.visit(start.node);
        scratch.frontier.push(Reverse(start));
        scratch.best.push(start);
        while let Some(Reverse(current)) = scratch.frontier.pop() {
            let bound = scratch.best.peek().map_or(f32::INFINITY, |w| w.distance);
            if current.distance > bound && scratch.best.len() >= ef {
                break;
            }
            self.read_links(current.node, level, links);
            scratch.fresh.clear();
            for &n in links.iter() {
                if scratch.visit(n) {
                    scratch.fresh.push(n);
                }
            }
            for &n in &scratch.fresh {
                for line in self.vectors.row(n as usize).chunks(16) {
                    prefetch(line);
                }
            }
            for i in 0..scratch.fresh.len() {
                let n = scratch.fresh[i];
                let distance = self.distance(query, n);
                scratch.offer(Candidate { distance, node: n }, ef, true);
            }
        }
        let mut found: Vec<Candidate> = scratch.best.drain().collect();
        found.sort_unstable();
        found
    }

    /// HNSW's neighbour-selection heuristic over `candidates` (nearest first): a candidate is
    /// kept unless it is nearer to one already kept than to the node itself, so the links point
    /// in different directions instead of all into the nearest cluster; at most `keep`.
    fn select(&self, candidates: &[Candidate], keep: usize) -> Vec<u32> {
        if candidates.len() < keep {
            return candidates.iter().map(|c| c.node).collect();
        }
        let mut chosen: Vec<u32> = Vec::with_capacity(keep);
        for c in candidates {
            if chosen.len() >= keep {
                break;
            }
            let row = self.vectors.row(c.node as usize);
            if chosen.iter().all(|&r| self.distance(row, r) >= c.distance) {
                chosen.push(c.node);
            }
        }
        chosen
    }

    /// Gives `node` its `chosen` links on `level`, and each of them a link back: appended while
    /// its list has room, else the list is chosen anew from its links and `node`.
    fn connect(&self, node: u32, level: u8, chosen: &[u32], links: &mut Vec<u32>) {
        {
            let _held = lock(&self.locks[node as usize]);
            self.write_links(node, level, chosen);
        }
        let capacity = if level == 0 { self.base_links } else { self.links };
        for &n in chosen {
            if n == node {
                continue;
            }
            let _held = lock(&self.locks[n as usize]);
            self.read_links(n, level, links);
            if links.contains(&node) {
                continue;
            }
            if links.len() < capacity {
                links.push(node);
                self.write_links(n, level, links);
            } else {
                let row = self.vectors.row(n as usize);
                let mut candidates: Vec<Candidate> = links
                    .iter()
                    .chain([&node])
                    .map(|&m| Candidate {
                        distance: self.distance(row, m),
                        node: m,
                    })
                    .collect();
                candidates.sort_unstable();
                let kept = self.select(&candidates, capacity);
                self.write_links(n, level, &kept);
            }
        }
    }

    /// The finished graph in the packed layout (each node's base list beside its vector).
    fn finish(self, ef: usize) -> Result<PackedHnsw> {
        let dim = self.vectors.dim;
        let len = self.vectors.len();
        let Top { entry, level } = *lock(&self.top);
        let mut base = Vec::with_capacity(len * (1 + self.base_links + dim));
        for (node, list) in self.base.chunks(1 + self.base_links).enumerate() {
            base.extend(list.iter().map(|w| w.load(Relaxed)));
            base.extend(self.vectors.row(node).iter().map(|x| x.to_bits()));
        }
        let upper = self.upper.into_iter().map(AtomicU32::into_inner).collect();
        let shape = Shape {
            dim,
            base_links: self.base_links,
            upper_links: self.links,
        };
        PackedHnsw::assemble(shape, base, self.levels, upper, entry, level, ef)
            .map_err(|reason| IndexerError::Other(format!("building the packed graph: {reason}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ann::tests::unit;
    use crate::ann::{AnnIndex, recall};

    fn vectors(rows: usize, dim: usize) -> FlatVectors {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        FlatVectors::from_rows(&(0..rows).map(|_| unit(&mut rng, dim)).collect::<Vec<_>>())
    }

    fn params(max_connections: usize) -> AnnParams {
        AnnParams {
            max_connections,
            ef_construction: 64,
            ..AnnParams::default()
        }
    }

    #[test]
    fn the_graph_keeps_hnsw_s_invariants() {
        let flat = vectors(1500, 16);
        let p = params(8);
        let builder = Builder::new(&flat, p);
        builder.insert_all(2);
        let top = *lock(&builder.top);
        let mut links = Vec::new();
        // Layers thin out by about M each.
        let on = |l: u8| builder.levels.iter().filter(|&&x| x >= l).count();
        assert!(on(1) > 1500 / 8 / 2 && on(1) < 1500 * 2 / 8, "{} on layer 1", on(1));
        assert_eq!(builder.levels[top.entry as usize], top.level);
        assert_eq!(top.level, *builder.levels.iter().max().unwrap());
        for node in 0..1500u32 {
            for level in 0..=builder.levels[node as usize] {
                builder.read_links(node, level, &mut links);
                let capacity = if level == 0 { 16 } else { 8 };
                assert!(links.len() <= capacity, "node {node} layer {level}");
                assert!(
                    !links.is_empty() || on(level) == 1,
                    "node {node} alone on layer {level}"
                );
                assert!(!links.contains(&node), "node {node} links to itself");
                for &n in &links {
                    assert!(builder.levels[n as usize] >= level, "{node} → {n} on layer {level}");
                }
                let mut unique = links.clone();
                unique.sort_unstable();
                unique.dedup();
                assert_eq!(unique.len(), links.len(), "node {node}: a link twice");
            }
        }
        // The base layer holds together: from the entry point a walk reaches (nearly) every node.
        let mut seen = vec![false; 1500];
        let mut stack = vec![top.entry];
        seen[top.entry as usize] = true;
        while let Some(n) = stack.pop() {
            builder.read_links(n, 0, &mut links);
            for &m in &links {
                if !std::mem::replace(&mut seen[m as usize], true) {
                    stack.push(m);
                }
            }
        }
        // Pruned links are one-way, so a few nodes may be left only reachable from above, as in
        // hnswlib; two threads insert in a different order each run: 1,490–1,500 of 1,500 reached
        // over 41 runs (a bound of 1,495 failed one run in eight).
        let reached = seen.iter().filter(|&&s| s).count();
        assert!(reached >= 1485, "{reached} of 1500 reachable");
    }

    #[test]
    fn the_heuristic_keeps_links_in_different_directions() {
        // Node 0 along e0; 1 and 2 close together towards e1, 3 farther, towards e2.
        let s = 0.6f32;
        let c = (1.0 - s * s).sqrt();
        let rows = vec![
            vec![1.0, 0.0, 0.0],
            vec![c, s, 0.0],
            vec![
                c * 0.99,
                s * 1.01,
                (1.0 - (c * 0.99).powi(2) - (s * 1.01).powi(2)).sqrt(),
            ],
            vec![0.7, 0.0, 0.51f32.sqrt()],
        ];
        let flat = FlatVectors::from_rows(&rows);
        let builder = Builder::new(&flat, params(2));
        let q = flat.row(0);
        let mut candidates: Vec<Candidate> = (1..4u32)
            .map(|n| Candidate {
                distance: builder.distance(q, n),
                node: n,
            })
            .collect();
        candidates.sort_unstable();
        // 2 lies nearer to 1 than to 0, so it is left for 3, the other direction.
        assert_eq!(builder.select(&candidates, 2), vec![1, 3]);
        // Fewer candidates than links: all kept.
        assert_eq!(builder.select(&candidates[..1], 2), vec![1]);
    }

    #[test]
    fn one_thread_builds_the_same_graph_every_time_and_finds_the_neighbours() {
        let flat = vectors(2000, 24);
        let once = |threads| {
            let builder = Builder::new(&flat, params(12));
            builder.insert_all(threads);
            builder.finish(64).unwrap()
        };
        let (a, b) = (once(1), once(1));
        assert_eq!((&a.base, &a.upper, a.entry), (&b.base, &b.upper, b.entry));
        for graph in [a, once(2)] {
            let mut total = 0.0;
            for q in (0..2000).step_by(40) {
                let exact = flat.exact_search(flat.row(q), 10, None);
                let found = graph.search(flat.row(q), 10);
                assert_eq!(found[0].row, q);
                total += recall(&found, &exact);
            }
            assert!(total / 50.0 > 0.95, "recall {}", total / 50.0);
        }
        let empty = build(&FlatVectors { dim: 8, data: vec![] }, params(8)).unwrap();
        assert!(empty.search(&[0.0; 8], 3).is_empty());
    }
}
