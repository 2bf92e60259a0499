//! The packed graph: an HNSW graph in hnswlib's memory layout, searched by the code here. Two
//! backends share it: `hnsw-rs-packed` freezes the graph hnsw_rs builds into it, `packed` builds
//! it here by hnswlib's algorithm (`packed/build.rs`); both save the same file.
//!
//! On the same graph quality hnsw_rs answers queries at a third of hnswlib's rate
//! (docs/benchmarks.md, "Search side by side"): every node is an `Arc` whose neighbour lists sit
//! behind a lock and whose vector is a separate allocation, and each query builds a hash set and
//! heaps of `Arc`s. Here, once built, the base layer is one buffer in which each node's links
//! sit right before its vector, so a hop costs one cache miss, not three; the visited set is an
//! array of epoch tags and the heaps are reused from query to query; while one neighbour's distance
//! is computed the next one's vector is prefetched, and the distance is the negated inner product
//! in wide lanes (`kernel.rs`). Upper layers (a few percent of the nodes) keep lists of
//! their own. Saved as `<basename>.hnswpack` (the format is [`PackedHnsw::save`]'s), which is
//! checked in full before it is used.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::sync::Mutex;

use hnsw_rs::prelude::{DistL2, Hnsw};

mod build;

use super::kernel::{inner_product, prefetch};
use super::{AnnIndex, AnnParams, FlatVectors, Hit, HnswRsIndex};
use crate::{IndexerError, Result};

const MAGIC: &[u8; 8] = b"IMHNSWPK";
const VERSION: u32 = 1;
/// Header words after the magic: version, dim, len, base_links, upper_links, max_level, entry.
const HEADER_WORDS: usize = 7;
/// Bounds a file's header must respect before anything is allocated from it.
const MAX_DIM: u32 = 1 << 16;
const MAX_LINKS: u32 = 1 << 12;
/// Below this share of the rows, [`AnnIndex::search_among`] scores the allowed rows directly:
/// a graph walk that may only return one row in ten visits ten times the nodes.
const EXACT_AMONG_FRACTION: usize = 10;

pub(super) fn files(basename: &str) -> Vec<String> {
    vec![format!("{basename}.hnswpack")]
}

pub struct PackedHnsw {
    dim: usize,
    len: usize,
    /// Link slots per node in the base layer (hnsw_rs allows twice the upper layers' count).
    base_links: usize,
    /// Link slots per node and upper layer.
    upper_links: usize,
    /// `base` words per node: the link count, `base_links` slots, the vector's bits.
    stride: usize,
    base: Vec<u32>,
    /// Each node's top layer.
    levels: Vec<u8>,
    /// Where each node's layer-1 list starts in `upper`; its higher layers follow.
    upper_start: Vec<usize>,
    /// Per node and upper layer: the link count, then `upper_links` slots.
    upper: Vec<u32>,
    entry: u32,
    max_level: u8,
    ef: usize,
    /// Search state handed from query to query (one per thread searching at once).
    scratch: Mutex<Vec<Scratch>>,
}

/// The sizes a graph's buffers are laid out by.
#[derive(Debug, Clone, Copy)]
struct Shape {
    dim: usize,
    base_links: usize,
    upper_links: usize,
}

/// A node reached by a search; ordered by distance, then by node, so that ties resolve the same
/// way every run.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    distance: f32,
    node: u32,
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.distance
            .total_cmp(&other.distance)
            .then(self.node.cmp(&other.node))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl From<Candidate> for Hit {
    fn from(c: Candidate) -> Hit {
        Hit {
            row: c.node as usize,
            similarity: -c.distance,
        }
    }
}

/// The visited set as a tag per node: a node is visited when its tag is the current epoch, so
/// starting a query is one increment, not clearing `len` entries.
struct Scratch {
    tags: Vec<u16>,
    epoch: u16,
    /// Nodes still to expand, nearest first.
    frontier: BinaryHeap<Reverse<Candidate>>,
    /// The best `ef` found, farthest on top.
    best: BinaryHeap<Candidate>,
    /// The neighbours of the node being expanded that were not visited before.
    fresh: Vec<u32>,
}

impl Scratch {
    fn new(len: usize) -> Scratch {
        Scratch {
            tags: vec![0; len],
            epoch: 0,
            frontier: BinaryHeap::new(),
            best: BinaryHeap::new(),
            fresh: Vec::new(),
        }
    }

    fn start(&mut self) {
        self.frontier.clear();
        self.best.clear();
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.tags.fill(0);
            self.epoch = 1;
        }
    }

    /// Marks `node` visited; false when it already was.
    #[inline]
    fn visit(&mut self, node: u32) -> bool {
        let tag = &mut self.tags[node as usize];
        let fresh = *tag != self.epoch;
        *tag = self.epoch;
        fresh
    }

    /// A node the walk reached: expanded later if it is among the best `ef` so far, and counted
    /// among them if it may be an answer (`answer`; a filtered search walks through the rest).
    #[inline]
    fn offer(&mut self, reached: Candidate, ef: usize, answer: bool) {
        let bound = self.best.peek().map_or(f32::INFINITY, |w| w.distance);
        if self.best.len() < ef || reached.distance < bound {
            self.frontier.push(Reverse(reached));
            if answer {
                self.best.push(reached);
                if self.best.len() > ef {
                    self.best.pop();
                }
            }
        }
    }
}

fn corrupt(path: &Path, reason: impl std::fmt::Display) -> IndexerError {
    IndexerError::Other(format!("{}: not a packed HNSW graph: {reason}", path.display()))
}

impl PackedHnsw {
    /// Builds the graph with hnsw_rs (every core), then packs it.
    pub fn build(vectors: &FlatVectors, params: AnnParams) -> Result<PackedHnsw> {
        let built = HnswRsIndex::build(vectors, params);
        Self::pack(built.graph(), vectors, params.ef_search)
    }

    /// Builds the graph in this layout by hnswlib's algorithm (the `packed` backend; `build.rs`).
    pub fn build_native(vectors: &FlatVectors, params: AnnParams) -> Result<PackedHnsw> {
        build::build(vectors, params)
    }

    /// Freezes hnsw_rs's graph over `vectors` (its data ids being their rows).
    pub fn pack(graph: &Hnsw<'_, f32, DistL2>, vectors: &FlatVectors, ef: usize) -> Result<PackedHnsw> {
        let (dim, len) = (vectors.dim, vectors.len());
        let fail = |reason: String| IndexerError::Other(format!("packing the hnsw_rs graph: {reason}"));
        if len > u32::MAX as usize {
            return Err(fail(format!("{len} rows do not fit 32-bit node ids")));
        }
        // Each row's top layer and its neighbour rows on every layer up to it.
        let mut lists: Vec<Option<(u8, Vec<Vec<u32>>)>> = vec![None; len];
        for point in graph.get_point_indexation() {
            let row = point.get_origin_id();
            let level = point.get_point_id().0;
            let slot = lists
                .get_mut(row)
                .ok_or_else(|| fail(format!("the graph holds row {row} of {len}")))?;
            let layers: Vec<Vec<u32>> = point
                .get_neighborhood_id()
                .into_iter()
                .take(level as usize + 1)
                .map(|layer| layer.iter().map(|n| n.d_id as u32).collect())
                .collect();
            if layers.iter().flatten().any(|&n| n as usize >= len) {
                return Err(fail(format!("row {row} links to a row past {len}")));
            }
            *slot = Some((level, layers));
        }
        let lists: Vec<(u8, Vec<Vec<u32>>)> = lists
            .into_iter()
            .enumerate()
            .map(|(row, l)| l.ok_or_else(|| fail(format!("row {row} is not in the graph"))))
            .collect::<Result<_>>()?;
        let max_level = graph.get_max_level_observed();
        let entry = match graph
            .get_point_indexation()
            .get_layer_iterator(max_level as usize)
            .next()
        {
            Some(point) => point.get_origin_id() as u32,
            None if len == 0 => 0,
            None => return Err(fail(format!("no node on the top layer {max_level}"))),
        };
        let count = |layer: Option<&Vec<u32>>| layer.map_or(0, Vec::len);
        let base_links = lists.iter().map(|(_, l)| count(l.first())).max().unwrap_or(0);
        let upper_links = lists
            .iter()
            .flat_map(|(_, l)| l.iter().skip(1).map(Vec::len))
            .max()
            .unwrap_or(0);
        let stride = 1 + base_links + dim;
        let mut base = vec![0u32; len * stride];
        let mut levels = Vec::with_capacity(len);
        let mut upper = Vec::new();
        for (row, (level, layers)) in lists.iter().enumerate() {
            let block = &mut base[row * stride..(row + 1) * stride];
            let links = layers.first().map_or(&[][..], Vec::as_slice);
            block[0] = links.len() as u32;
            block[1..1 + links.len()].copy_from_slice(links);
            for (word, x) in block[1 + base_links..].iter_mut().zip(vectors.row(row)) {
                *word = x.to_bits();
            }
            levels.push(*level);
            for l in 1..=*level as usize {
                let links = layers.get(l).map_or(&[][..], Vec::as_slice);
                upper.push(links.len() as u32);
                upper.extend_from_slice(links);
                upper.resize(upper.len() + upper_links - links.len(), 0);
            }
        }
        let shape = Shape {
            dim,
            base_links,
            upper_links,
        };
        Self::assemble(shape, base, levels, upper, entry, max_level, ef).map_err(fail)
    }

    /// The graph from its buffers, with what follows from them (the node count, the base-layer
    /// stride, where each node's upper lists start), checked by [`PackedHnsw::validated`].
    fn assemble(
        shape: Shape,
        base: Vec<u32>,
        levels: Vec<u8>,
        upper: Vec<u32>,
        entry: u32,
        max_level: u8,
        ef: usize,
    ) -> std::result::Result<PackedHnsw, String> {
        let Shape {
            dim,
            base_links,
            upper_links,
        } = shape;
        let mut upper_start = Vec::with_capacity(levels.len());
        let mut at = 0;
        for &level in &levels {
            upper_start.push(at);
            at += level as usize * (1 + upper_links);
        }
        PackedHnsw {
            dim,
            len: levels.len(),
            base_links,
            upper_links,
            stride: 1 + base_links + dim,
            base,
            levels,
            upper_start,
            upper,
            entry,
            max_level,
            ef,
            scratch: Mutex::new(Vec::new()),
        }
        .validated()
    }

    #[inline]
    fn vector(&self, node: u32) -> &[f32] {
        let start = node as usize * self.stride + 1 + self.base_links;
        bytemuck::cast_slice(&self.base[start..start + self.dim])
    }

    #[inline]
    fn base_neighbours(&self, node: u32) -> &[u32] {
        let start = node as usize * self.stride;
        &self.base[start + 1..start + 1 + self.base[start] as usize]
    }

    /// `node`'s links on `level` ≥ 1; none above its own top layer (hnsw_rs links a node to the
    /// entry point on the way up, whatever layer that point stops at).
    fn upper_neighbours(&self, node: u32, level: u8) -> &[u32] {
        if self.levels[node as usize] < level {
            return &[];
        }
        let start = self.upper_list(node, level);
        &self.upper[start + 1..start + 1 + self.upper[start] as usize]
    }

    /// Where `node`'s list on `level` ≥ 1 (its count, then its slots) starts in `upper`.
    fn upper_list(&self, node: u32, level: u8) -> usize {
        self.upper_start[node as usize] + (level as usize - 1) * (1 + self.upper_links)
    }

    /// Starts fetching `node`'s vector, every cache line of it.
    #[inline]
    fn prefetch_vector(&self, node: u32) {
        let start = node as usize * self.stride + 1 + self.base_links;
        for line in self.base[start..start + self.dim].chunks(16) {
            prefetch(line);
        }
    }

    #[inline]
    fn distance(&self, query: &[f32], node: u32) -> f32 {
        -inner_product(query, self.vector(node))
    }

    /// The graph search of HNSW: a greedy descent through the upper layers, then a best-first
    /// walk of the base layer keeping the `ef` nearest. Only `allowed` nodes are returned, but
    /// every node may be walked through. The answer is nearest first.
    fn search_graph(&self, query: &[f32], ef: usize, allowed: Option<&dyn Fn(u32) -> bool>) -> Vec<Candidate> {
        let mut node = self.entry;
        let mut nearest = self.distance(query, node);
        for level in (1..=self.max_level).rev() {
            let mut moved = true;
            while moved {
                moved = false;
                for &n in self.upper_neighbours(node, level) {
                    let d = self.distance(query, n);
                    if d < nearest {
                        (nearest, node, moved) = (d, n, true);
                    }
                }
            }
        }

        let mut scratch = self
            .scratch
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .pop()
            .unwrap_or_else(|| Scratch::new(self.len));
        scratch.start();
        let keep = |n: u32| allowed.is_none_or(|f| f(n));
        let start = Candidate {
            distance: nearest,
            node,
        };
        scratch.visit(node);
        scratch.frontier.push(Reverse(start));
        if keep(node) {
            scratch.best.push(start);
        }
        while let Some(Reverse(current)) = scratch.frontier.pop() {
            let bound = scratch.best.peek().map_or(f32::INFINITY, |w| w.distance);
            if current.distance > bound && scratch.best.len() >= ef {
                break;
            }
            // The unvisited neighbours first, their vectors all asked of memory at once, then
            // scored: the fetches overlap instead of each waiting for the one before.
            scratch.fresh.clear();
            for &n in self.base_neighbours(current.node) {
                if scratch.visit(n) {
                    scratch.fresh.push(n);
                }
            }
            for &n in &scratch.fresh {
                self.prefetch_vector(n);
            }
            for i in 0..scratch.fresh.len() {
                let n = scratch.fresh[i];
                let distance = self.distance(query, n);
                scratch.offer(Candidate { distance, node: n }, ef, keep(n));
            }
        }
        let mut found: Vec<Candidate> = scratch.best.drain().collect();
        found.sort_unstable();
        self.scratch
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .push(scratch);
        found
    }

    /// Whether `query` has the graph's dimension (only a query from another extractor has not).
    fn fits(&self, query: &[f32]) -> bool {
        let fits = query.len() == self.dim;
        if !fits {
            tracing::error!(
                query = query.len(),
                dimensions = self.dim,
                "packed HNSW search of another dimension"
            );
        }
        fits
    }

    fn answer(&self, query: &[f32], k: usize, allowed: Option<&dyn Fn(u32) -> bool>) -> Vec<Hit> {
        if self.len == 0 || k == 0 {
            return Vec::new();
        }
        if !self.fits(query) {
            return Vec::new();
        }
        let mut found = self.search_graph(query, self.ef.max(k), allowed);
        found.truncate(k);
        found.into_iter().map(Hit::from).collect()
    }

    /// Writes the graph as one little-endian file:
    ///
    /// | field | size |
    /// | --- | --- |
    /// | magic `IMHNSWPK` | 8 bytes |
    /// | version (1), dim, len, base_links, upper_links, max_level, entry | 7 × u32 |
    /// | each node's top layer | len × u8 |
    /// | base layer: per node the link count, `base_links` slots, `dim` f32 | len × (1 + base_links + dim) × 4 bytes |
    /// | upper layers: per node, layers 1 to its top: the link count, `upper_links` slots | 4 bytes each |
    pub fn save_file(&self, path: &Path) -> Result<()> {
        let io = |e| IndexerError::io(path, e);
        let mut out = BufWriter::new(std::fs::File::create(path).map_err(io)?);
        out.write_all(MAGIC).map_err(io)?;
        let header = [
            VERSION,
            self.dim as u32,
            self.len as u32,
            self.base_links as u32,
            self.upper_links as u32,
            self.max_level as u32,
            self.entry,
        ];
        write_words(&mut out, &header).map_err(io)?;
        out.write_all(&self.levels).map_err(io)?;
        write_words(&mut out, &self.base).map_err(io)?;
        write_words(&mut out, &self.upper).map_err(io)?;
        out.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)
    }

    /// Reads a file [`PackedHnsw::save_file`] wrote, refusing any that is not one: its size is
    /// checked against the header before anything is allocated, then every count, link, layer and
    /// float.
    pub fn load_file(path: &Path, ef: usize) -> Result<PackedHnsw> {
        let io = |e| IndexerError::io(path, e);
        let file = std::fs::File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut input = BufReader::new(file);
        let mut magic = [0u8; 8];
        let header_bytes = (MAGIC.len() + 4 * HEADER_WORDS) as u64;
        if file_len < header_bytes {
            return Err(corrupt(path, format!("{file_len} bytes, shorter than the header")));
        }
        input.read_exact(&mut magic).map_err(io)?;
        if &magic != MAGIC {
            return Err(corrupt(path, "wrong magic bytes"));
        }
        let header = read_words(&mut input, HEADER_WORDS).map_err(io)?;
        let (version, dim, len, base_links, upper_links, max_level, entry) = (
            header[0], header[1], header[2], header[3], header[4], header[5], header[6],
        );
        if version != VERSION {
            return Err(corrupt(path, format!("version {version}, this build reads {VERSION}")));
        }
        if dim == 0 || dim > MAX_DIM || base_links > MAX_LINKS || upper_links > MAX_LINKS || max_level > u8::MAX as u32
        {
            return Err(corrupt(
                path,
                format!("implausible header (dim {dim}, links {base_links}/{upper_links}, top layer {max_level})"),
            ));
        }
        if if len == 0 {
            entry != 0 || max_level != 0
        } else {
            entry >= len
        } {
            return Err(corrupt(path, format!("entry node {entry} of {len}")));
        }
        let (dim, len, base_links, upper_links) =
            (dim as usize, len as usize, base_links as usize, upper_links as usize);
        let stride = 1 + base_links + dim;
        // Sizes in u64: a header cannot overflow them (every field is below 2^32).
        let fixed = header_bytes + len as u64 * (1 + 4 * stride as u64);
        if file_len < fixed {
            return Err(corrupt(
                path,
                format!("{file_len} bytes, the header needs at least {fixed}"),
            ));
        }
        let mut levels = vec![0u8; len];
        input.read_exact(&mut levels).map_err(io)?;
        if let Some(l) = levels.iter().find(|&&l| l as u32 > max_level) {
            return Err(corrupt(
                path,
                format!("a node on layer {l}, above the top layer {max_level}"),
            ));
        }
        if len > 0 && levels[entry as usize] as u32 != max_level {
            return Err(corrupt(path, "the entry node is not on the top layer"));
        }
        let upper_lists: u64 = levels.iter().map(|&l| l as u64).sum();
        let expected = fixed + upper_lists * 4 * (1 + upper_links as u64);
        if file_len != expected {
            return Err(corrupt(
                path,
                format!("{file_len} bytes where the header and layers say {expected}"),
            ));
        }
        let base = read_words(&mut input, len * stride).map_err(io)?;
        let upper = read_words(&mut input, upper_lists as usize * (1 + upper_links)).map_err(io)?;
        let shape = Shape {
            dim,
            base_links,
            upper_links,
        };
        Self::assemble(shape, base, levels, upper, entry, max_level as u8, ef).map_err(|reason| corrupt(path, reason))
    }

    /// Itself, if every link list fits its slots and names nodes, and every vector is finite:
    /// what the search relies on to stay in bounds.
    fn validated(self) -> std::result::Result<PackedHnsw, String> {
        for node in 0..self.len as u32 {
            let block = &self.base[node as usize * self.stride..][..1 + self.base_links];
            self.check_list(block, node, 0)?;
            if !self.vector(node).iter().all(|x| x.is_finite()) {
                return Err(format!("node {node}'s vector is not finite"));
            }
            for layer in 1..=self.levels[node as usize] {
                let start = self.upper_list(node, layer);
                self.check_list(&self.upper[start..start + 1 + self.upper_links], node, layer)?;
            }
        }
        Ok(self)
    }

    /// A link list (its count, then its slots) of `node` on `layer`.
    fn check_list(&self, list: &[u32], node: u32, layer: u8) -> std::result::Result<(), String> {
        let count = list[0] as usize;
        if count > list.len() - 1 {
            return Err(format!(
                "node {node} has {count} links on layer {layer}, past its slots"
            ));
        }
        match list[1..1 + count].iter().find(|&&n| n as usize >= self.len) {
            Some(bad) => Err(format!(
                "node {node} links to node {bad} of {} on layer {layer}",
                self.len
            )),
            None => Ok(()),
        }
    }
}

fn write_words(out: &mut impl Write, words: &[u32]) -> std::io::Result<()> {
    for chunk in words.chunks(1 << 14) {
        let bytes: Vec<u8> = chunk.iter().flat_map(|w| w.to_le_bytes()).collect();
        out.write_all(&bytes)?;
    }
    Ok(())
}

/// `count` little-endian words (the caller has checked that the file holds them).
fn read_words(input: &mut impl Read, count: usize) -> std::io::Result<Vec<u32>> {
    let mut words = vec![0u32; count];
    input.read_exact(bytemuck::cast_slice_mut(&mut words))?;
    for w in &mut words {
        *w = u32::from_le(*w);
    }
    Ok(words)
}

impl AnnIndex for PackedHnsw {
    fn len(&self) -> usize {
        self.len
    }

    fn set_ef(&mut self, ef: usize) {
        self.ef = ef;
    }

    fn search(&self, query: &[f32], k: usize) -> Vec<Hit> {
        self.answer(query, k, None)
    }

    fn search_among(&self, query: &[f32], k: usize, allowed: &[usize]) -> Vec<Hit> {
        if allowed.len().saturating_mul(EXACT_AMONG_FRACTION) > self.len {
            let keep = |n: u32| allowed.binary_search(&(n as usize)).is_ok();
            return self.answer(query, k, Some(&keep));
        }
        if !self.fits(query) {
            return Vec::new();
        }
        let mut hits: Vec<Candidate> = allowed
            .iter()
            .filter(|&&row| row < self.len)
            .map(|&row| Candidate {
                distance: self.distance(query, row as u32),
                node: row as u32,
            })
            .collect();
        hits.sort_unstable();
        hits.dedup();
        hits.truncate(k);
        hits.into_iter().map(Hit::from).collect()
    }

    fn save(&self, dir: &Path, basename: &str) -> Result<()> {
        self.save_file(&dir.join(format!("{basename}.hnswpack")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ann::tests::unit;
    use rand::{Rng, SeedableRng};

    fn graph(rows: usize, dim: usize) -> (FlatVectors, PackedHnsw) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let vectors = FlatVectors::from_rows(&(0..rows).map(|_| unit(&mut rng, dim)).collect::<Vec<_>>());
        let packed = PackedHnsw::build(&vectors, AnnParams::default()).unwrap();
        (vectors, packed)
    }

    #[test]
    fn the_packed_graph_keeps_every_row_and_link_of_hnsw_rs() {
        let (vectors, packed) = graph(600, 12);
        let source = HnswRsIndex::build(&vectors, AnnParams::default());
        // Packing another build of the same rows: the structure, not the answers, is compared.
        let repacked = PackedHnsw::pack(source.graph(), &vectors, 64).unwrap();
        for p in [&packed, &repacked] {
            assert_eq!(p.len, 600);
            for row in 0..600u32 {
                assert_eq!(p.vector(row), vectors.row(row as usize));
                assert!(!p.base_neighbours(row).contains(&row));
            }
            assert_eq!(p.levels[p.entry as usize], p.max_level);
            assert!(p.base_links <= 2 * AnnParams::default().max_connections);
        }
        for point in source.graph().get_point_indexation() {
            let row = point.get_origin_id() as u32;
            let links: Vec<u32> = point.get_neighborhood_id()[0].iter().map(|n| n.d_id as u32).collect();
            assert_eq!(repacked.base_neighbours(row), links.as_slice());
        }
        // Each search's answer is nearest first and its own similarities are exact inner products.
        let found = packed.search(vectors.row(5), 10);
        assert_eq!(found[0].row, 5);
        assert!(found.windows(2).all(|w| w[0].similarity >= w[1].similarity));
        for h in &found {
            assert!((h.similarity - super::super::dot(vectors.row(5), vectors.row(h.row))).abs() < 1e-5);
        }
    }

    #[test]
    fn search_among_a_few_rows_scores_them_all() {
        let (vectors, packed) = graph(500, 8);
        let q = vectors.row(3).to_vec();
        // Twelve rows, under a tenth: scored one by one, so the answer is the exact one.
        let allowed: Vec<usize> = (0..500).filter(|r| r % 41 == 7).collect();
        let exact = vectors.exact_search(&q, 4, Some(&allowed));
        let rows = |hits: &[Hit]| hits.iter().map(|h| h.row).collect::<Vec<_>>();
        assert_eq!(rows(&packed.search_among(&q, 4, &allowed)), rows(&exact));
        assert!(packed.search_among(&q, 4, &[]).is_empty());
        assert!(
            packed.search_among(&q, 4, &[9999]).is_empty(),
            "a row past the end is none"
        );
        assert!(packed.search(&[0.0; 3], 4).is_empty(), "a query of another dimension");
    }

    type Damage<'a> = Box<dyn Fn(&mut Vec<u8>) + 'a>;

    /// Saves `packed`, lets `damage` change the bytes, and loads them again.
    fn reload_damaged(packed: &PackedHnsw, damage: impl Fn(&mut Vec<u8>)) -> Result<PackedHnsw> {
        let (_dir, path) = damaged_copy(packed, damage);
        PackedHnsw::load_file(&path, 64)
    }

    fn damaged_copy(packed: &PackedHnsw, damage: impl Fn(&mut Vec<u8>)) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.hnswpack");
        packed.save_file(&path).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        damage(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        (dir, path)
    }

    #[test]
    fn a_damaged_file_is_refused_with_what_is_wrong() {
        let (_, packed) = graph(300, 8);
        let (stride, len) = (packed.stride, packed.len);
        let base_at = move |node: usize, word: usize| 8 + 4 * HEADER_WORDS + len + 4 * (node * stride + word);
        let put = |bytes: &mut Vec<u8>, at: usize, w: u32| bytes[at..at + 4].copy_from_slice(&w.to_le_bytes());
        let refusals: Vec<(&str, Damage)> = vec![
            ("wrong magic", Box::new(|b| b[0] = b'X')),
            ("shorter than the header", Box::new(|b| b.truncate(20))),
            ("version 7", Box::new(|b| b[8] = 7)),
            (
                "implausible header",
                Box::new(|b| b[12..16].copy_from_slice(&0u32.to_le_bytes())),
            ),
            (
                "bytes where the header and layers say",
                Box::new(|b| b.truncate(b.len() - 4)),
            ),
            (
                "bytes where the header and layers say",
                Box::new(|b| b.extend_from_slice(&[0; 4])),
            ),
            ("past its slots", Box::new(move |b| put(b, base_at(4, 0), 1000))),
            (
                "links to node 300 of 300",
                Box::new(move |b| put(b, base_at(4, 1), 300)),
            ),
            (
                "is not finite",
                Box::new(move |b| put(b, base_at(9, stride - 1), f32::NAN.to_bits())),
            ),
            (
                "entry node",
                Box::new(|b| b[8 + 4 * 6..8 + 4 * 7].copy_from_slice(&300u32.to_le_bytes())),
            ),
        ];
        for (expected, damage) in &refusals {
            let err = reload_damaged(&packed, damage).err().expect(expected).to_string();
            assert!(
                err.contains("g.hnswpack") && err.contains(expected),
                "{expected}: {err}"
            );
        }
        // Undamaged, it is the same graph.
        let same = reload_damaged(&packed, |_| {}).unwrap();
        assert_eq!(
            (same.base, same.upper, same.levels, same.entry),
            (
                packed.base.clone(),
                packed.upper.clone(),
                packed.levels.clone(),
                packed.entry
            )
        );
    }

    #[test]
    fn any_damage_loads_or_is_refused_and_never_panics() {
        let (vectors, packed) = graph(200, 8);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.hnswpack");
        packed.save_file(&path).unwrap();
        let original = std::fs::read(&path).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(29);
        let (mut loaded, mut refused) = (0, 0);
        for _ in 0..300 {
            let mut bytes = original.clone();
            for _ in 0..rng.random_range(1..8) {
                let at = rng.random_range(0..bytes.len());
                match rng.random_range(0..3) {
                    0 => bytes[at] = rng.random(),
                    1 => bytes.truncate(at.max(1)),
                    _ => bytes[at] ^= 1 << rng.random_range(0..8),
                }
            }
            std::fs::write(&path, &bytes).unwrap();
            match PackedHnsw::load_file(&path, 16) {
                // Links, counts and layers were checked: a search stays in bounds.
                Ok(graph) => {
                    loaded += 1;
                    graph.search(vectors.row(0), 5);
                }
                Err(e) => {
                    refused += 1;
                    assert!(e.to_string().contains("g.hnswpack"), "{e}");
                }
            }
        }
        assert!(loaded > 0 && refused > 0, "{loaded} loaded, {refused} refused");
    }
}
