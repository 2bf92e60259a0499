//! A perception-error model for guides with exact depth and masks: what a monocular depth model and
//! an instance segmenter get wrong, so that robustness can be measured (and a user's own guide can
//! be perturbed the same way, see `imaginarium perturb`).
//!
//! Each error kind ([`ErrorKind`]) can be switched off on its own; [`PerceptionLevel`] picks the
//! severity. The `realistic` level is calibrated to published figures (see
//! `docs/perception.md`): a metric depth model such as Depth Anything V2 reaches AbsRel ≈ 0.05–0.07
//! and δ1 ≈ 0.97–0.98 on indoor benchmarks, most of it a global scale error plus smooth warps, with
//! flying pixels and holes at depth discontinuities; detectors lose small objects first (COCO
//! AP_small is far below AP_large), boundaries are off by a pixel or two, adjacent instances of one
//! class merge, occluders split instances, and open-vocabulary labels are not always the catalog's.
//!
//! Instance ids of the objects the guide shows are kept (an evaluation matches them back to the
//! truth); split-off parts and false positives get ids above every existing one.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Observation, is_room_surface};

/// How bad perception is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum PerceptionLevel {
    /// No error: the guide's own depth and masks.
    Exact,
    Mild,
    /// Calibrated to a current metric depth model and a detector + SAM.
    Realistic,
    Severe,
}

impl PerceptionLevel {
    pub const ALL: [PerceptionLevel; 4] = [Self::Exact, Self::Mild, Self::Realistic, Self::Severe];

    pub fn name(self) -> &'static str {
        match self {
            Self::Exact => "exact",
            Self::Mild => "mild",
            Self::Realistic => "realistic",
            Self::Severe => "severe",
        }
    }
}

impl fmt::Display for PerceptionLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PerceptionLevel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| format!("'{s}' is not a perception level (exact, mild, realistic, severe)"))
    }
}

/// One kind of perception error, for switching it off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum ErrorKind {
    /// One scale factor on the whole depth map (metric models get the scene's scale wrong).
    DepthScale,
    /// A constant added to the depth (the affine ambiguity of relative-depth models).
    DepthShift,
    /// A smooth low-frequency multiplicative warp.
    DepthWarp,
    /// Independent per-pixel noise.
    DepthNoise,
    /// Depth blended across discontinuities.
    FlyingPixels,
    /// Pixels without depth at discontinuities and in small blobs.
    DepthHoles,
    /// Mask boundaries eroded or dilated.
    MaskBoundary,
    /// Small objects missed (recall falls with size).
    MissedSmall,
    /// Touching instances of one category merged into one mask.
    Merge,
    /// An instance cut in two by an occluder.
    Split,
    /// Masks on the background that are no object.
    FalsePositive,
    /// A label swapped for another category of the same retrieval class.
    Confusion,
    /// A label outside the catalog's vocabulary.
    OutOfVocabulary,
}

impl ErrorKind {
    pub const ALL: [ErrorKind; 13] = [
        Self::DepthScale,
        Self::DepthShift,
        Self::DepthWarp,
        Self::DepthNoise,
        Self::FlyingPixels,
        Self::DepthHoles,
        Self::MaskBoundary,
        Self::MissedSmall,
        Self::Merge,
        Self::Split,
        Self::FalsePositive,
        Self::Confusion,
        Self::OutOfVocabulary,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::DepthScale => "depth-scale",
            Self::DepthShift => "depth-shift",
            Self::DepthWarp => "depth-warp",
            Self::DepthNoise => "depth-noise",
            Self::FlyingPixels => "flying-pixels",
            Self::DepthHoles => "depth-holes",
            Self::MaskBoundary => "mask-boundary",
            Self::MissedSmall => "missed-small",
            Self::Merge => "merge",
            Self::Split => "split",
            Self::FalsePositive => "false-positive",
            Self::Confusion => "confusion",
            Self::OutOfVocabulary => "out-of-vocabulary",
        }
    }
}

impl FromStr for ErrorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            let known: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
            format!("'{s}' is not a perception error kind ({})", known.join(", "))
        })
    }
}

/// Labels an open-vocabulary detector may give that no catalog uses.
pub const OUT_OF_VOCABULARY: [&str; 4] = ["object", "furniture", "item", "decoration"];

/// The strength of every error kind; 0 switches a kind off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerceptionModel {
    /// Standard deviation of the log of the global depth scale.
    pub depth_scale_sigma: f32,
    /// Standard deviation of the global depth shift (m).
    pub depth_shift_sigma_m: f32,
    /// Largest relative depth change of the smooth warp.
    pub depth_warp: f32,
    /// Per-pixel relative depth noise (standard deviation).
    pub depth_noise: f32,
    /// Chance that a pixel at a depth discontinuity takes a blend of both sides.
    pub flying_pixels: f32,
    /// How many pixels from a discontinuity flying pixels reach.
    pub flying_width_px: u32,
    /// Chance that a pixel at a discontinuity has no depth.
    pub edge_holes: f32,
    /// Small blobs without depth per image.
    pub hole_blobs: u32,
    /// Each mask is eroded or dilated by up to this many pixels.
    pub mask_boundary_px: u32,
    /// Size (pixels) at which an object is found half the time; recall is
    /// `1 / (1 + (half / pixels)⁴)`.
    pub recall_half_px: f32,
    /// Chance that two touching instances of one category come as one mask.
    pub merge: f32,
    /// Chance that an instance of at least [`SPLIT_MIN_PX`] pixels comes as two masks.
    pub split: f32,
    /// Expected false-positive masks per image.
    pub false_positives: f32,
    /// Chance that a label is another category of its retrieval class.
    pub confusion: f32,
    /// Chance that a label is outside the catalog's vocabulary.
    pub out_of_vocabulary: f32,
    /// Hand the depth on as a relative model answers it: inverse depth under a random scale and
    /// shift ([`to_relative`]), after every other depth error.
    #[serde(default)]
    pub relative_depth: bool,
}

/// Instances smaller than this are never split.
pub const SPLIT_MIN_PX: usize = 1500;
/// Relative depth step between neighbours that counts as a discontinuity.
const EDGE_STEP: f32 = 0.05;

impl PerceptionModel {
    pub fn level(level: PerceptionLevel) -> Self {
        let none = PerceptionModel {
            depth_scale_sigma: 0.0,
            depth_shift_sigma_m: 0.0,
            depth_warp: 0.0,
            depth_noise: 0.0,
            flying_pixels: 0.0,
            flying_width_px: 1,
            edge_holes: 0.0,
            hole_blobs: 0,
            mask_boundary_px: 0,
            recall_half_px: 0.0,
            merge: 0.0,
            split: 0.0,
            false_positives: 0.0,
            confusion: 0.0,
            out_of_vocabulary: 0.0,
            relative_depth: false,
        };
        match level {
            PerceptionLevel::Exact => none,
            PerceptionLevel::Mild => PerceptionModel {
                depth_scale_sigma: 0.02,
                depth_shift_sigma_m: 0.0,
                depth_warp: 0.01,
                depth_noise: 0.005,
                flying_pixels: 0.3,
                flying_width_px: 1,
                edge_holes: 0.05,
                hole_blobs: 0,
                mask_boundary_px: 1,
                recall_half_px: 60.0,
                merge: 0.1,
                split: 0.05,
                false_positives: 0.1,
                confusion: 0.02,
                out_of_vocabulary: 0.01,
                relative_depth: false,
            },
            PerceptionLevel::Realistic => PerceptionModel {
                depth_scale_sigma: 0.05,
                depth_shift_sigma_m: 0.02,
                depth_warp: 0.03,
                depth_noise: 0.01,
                flying_pixels: 0.6,
                flying_width_px: 1,
                edge_holes: 0.1,
                hole_blobs: 2,
                mask_boundary_px: 2,
                recall_half_px: 120.0,
                merge: 0.3,
                split: 0.1,
                false_positives: 0.3,
                confusion: 0.05,
                out_of_vocabulary: 0.03,
                relative_depth: false,
            },
            PerceptionLevel::Severe => PerceptionModel {
                depth_scale_sigma: 0.10,
                depth_shift_sigma_m: 0.08,
                depth_warp: 0.06,
                depth_noise: 0.02,
                flying_pixels: 0.9,
                flying_width_px: 2,
                edge_holes: 0.2,
                hole_blobs: 5,
                mask_boundary_px: 3,
                recall_half_px: 250.0,
                merge: 0.6,
                split: 0.2,
                false_positives: 1.0,
                confusion: 0.10,
                out_of_vocabulary: 0.08,
                relative_depth: false,
            },
        }
    }

    /// The same model with one kind of error switched off.
    pub fn without(mut self, kind: ErrorKind) -> Self {
        match kind {
            ErrorKind::DepthScale => self.depth_scale_sigma = 0.0,
            ErrorKind::DepthShift => self.depth_shift_sigma_m = 0.0,
            ErrorKind::DepthWarp => self.depth_warp = 0.0,
            ErrorKind::DepthNoise => self.depth_noise = 0.0,
            ErrorKind::FlyingPixels => self.flying_pixels = 0.0,
            ErrorKind::DepthHoles => {
                self.edge_holes = 0.0;
                self.hole_blobs = 0;
            }
            ErrorKind::MaskBoundary => self.mask_boundary_px = 0,
            ErrorKind::MissedSmall => self.recall_half_px = 0.0,
            ErrorKind::Merge => self.merge = 0.0,
            ErrorKind::Split => self.split = 0.0,
            ErrorKind::FalsePositive => self.false_positives = 0.0,
            ErrorKind::Confusion => self.confusion = 0.0,
            ErrorKind::OutOfVocabulary => self.out_of_vocabulary = 0.0,
        }
        self
    }

    /// Only one kind of error, at this model's strength.
    pub fn only(self, kind: ErrorKind) -> Self {
        ErrorKind::ALL
            .into_iter()
            .filter(|&k| k != kind)
            .fold(self, PerceptionModel::without)
    }
}

/// What the segmenter's labels can be: every category of the catalog and, per category, the
/// others of its retrieval class.
#[derive(Debug, Clone, Default)]
pub struct Vocabulary {
    pub categories: Vec<String>,
    pub confusable: BTreeMap<String, Vec<String>>,
}

impl Vocabulary {
    /// Every category of a catalog's or an index's assets.
    pub fn from_records<'a>(records: impl IntoIterator<Item = &'a imaginarium_shared::asset::AssetRecord>) -> Self {
        Self::new(
            records
                .into_iter()
                .map(|r| (r.meta.category.as_str(), r.meta.retrieval_class.as_str())),
        )
    }

    /// From `(category, retrieval class)` pairs.
    pub fn new<'a>(pairs: impl IntoIterator<Item = (&'a str, &'a str)>) -> Self {
        let pairs: BTreeSet<(&str, &str)> = pairs.into_iter().collect();
        let mut confusable: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for &(cat, class) in &pairs {
            let others: Vec<String> = pairs
                .iter()
                .filter(|&&(c, k)| k == class && c != cat)
                .map(|&(c, _)| c.to_owned())
                .collect();
            confusable.insert(cat.to_owned(), others);
        }
        let categories = pairs
            .iter()
            .map(|&(c, _)| c.to_owned())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        Vocabulary { categories, confusable }
    }
}

/// A standard normal sample (Box–Muller).
pub(super) fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let (u, v): (f32, f32) = (rng.random_range(1e-7..1.0), rng.random_range(0.0..1.0));
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

/// A perturbed copy of an observation. Deterministic for a seed.
pub fn perturb(o: &Observation, model: &PerceptionModel, vocabulary: &Vocabulary, seed: u64) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7065_7263_6570_7469);
    let mut out = o.clone();
    let (w, h) = (o.width as usize, o.height as usize);
    // Masks first, on the true instance map; then depth, on the true depth.
    merge_touching(&mut out, model.merge, &mut rng);
    split_instances(&mut out, model.split, &mut rng);
    if model.mask_boundary_px > 0 {
        for id in object_ids(&out) {
            let steps = rng.random_range(0..=model.mask_boundary_px);
            let grow = rng.random_bool(0.5);
            for _ in 0..steps {
                morph(&mut out.instances, w, h, id, grow);
            }
        }
    }
    if model.recall_half_px > 0.0 {
        let counts = pixel_counts(&out.instances);
        for id in object_ids(&out) {
            let px = counts.get(&id).copied().unwrap_or(0) as f32;
            let recall = 1.0 / (1.0 + (model.recall_half_px / px.max(1.0)).powi(4));
            if rng.random::<f32>() >= recall {
                remove_instance(&mut out, id);
            }
        }
    }
    add_false_positives(&mut out, model.false_positives, vocabulary, &mut rng);
    for id in object_ids(&out) {
        let Some(label) = out.labels.get(&id).cloned() else {
            continue;
        };
        if rng.random::<f32>() < model.out_of_vocabulary {
            let name = OUT_OF_VOCABULARY[rng.random_range(0..OUT_OF_VOCABULARY.len())];
            out.labels.insert(id, name.to_owned());
        } else if rng.random::<f32>() < model.confusion
            && let Some(others) = vocabulary.confusable.get(&label).filter(|v| !v.is_empty())
        {
            out.labels.insert(id, others[rng.random_range(0..others.len())].clone());
        }
    }
    let present: BTreeSet<u32> = out.instances.iter().copied().collect();
    out.labels
        .retain(|id, label| present.contains(id) || is_room_surface(label));

    perturb_depth(&mut out, model, &mut rng);
    if model.depth_scale_sigma > 0.0 || model.depth_shift_sigma_m > 0.0 || model.depth_warp > 0.0 {
        // As a depth model's would be, the scale is no longer the scene's own.
        out.provenance.depth_source = super::DepthSource::Estimated;
    }
    if model.relative_depth {
        // Its own stream, so the other errors are the same with and without it.
        to_relative(&mut out, &mut ChaCha8Rng::seed_from_u64(seed ^ 0x7265_6c61_7469_7665));
    }
    out
}

/// Range of the relative answer's scale: any positive factor (log-uniform over two decades).
const RELATIVE_SCALE: (f32, f32) = (0.5, 50.0);
/// Range of its shift, as a share of the median inverse depth: Depth Anything V2's relative
/// answers keep the far wall above zero and need not pass through it.
const RELATIVE_SHIFT: (f32, f32) = (-0.2, 0.6);

/// The depth as a relative (affine-invariant) model answers: `a/d + b·a·median(1/d)`, with `a`
/// drawn from [`RELATIVE_SCALE`] and `b` from [`RELATIVE_SHIFT`]; unknown depth stays 0.
pub fn to_relative(o: &mut Observation, rng: &mut ChaCha8Rng) {
    let inverse: Vec<f32> = o.depth.iter().filter(|d| **d > 0.0).map(|d| 1.0 / d).collect();
    if inverse.is_empty() {
        return;
    }
    let centre = imaginarium_shared::geometry::linalg::median(inverse);
    let a = rng.random_range(RELATIVE_SCALE.0.ln()..RELATIVE_SCALE.1.ln()).exp();
    let b = rng.random_range(RELATIVE_SHIFT.0..RELATIVE_SHIFT.1) * a * centre;
    tracing::debug!(scale = a, shift = b, "perception: relative depth drawn");
    for d in o.depth.iter_mut().filter(|d| **d > 0.0) {
        let p = a / *d + b;
        *d = if p > 0.0 { p } else { 0.0 };
    }
    o.provenance.depth_source = super::DepthSource::Relative;
}

fn object_ids(o: &Observation) -> Vec<u32> {
    o.labels
        .iter()
        .filter(|(_, c)| !is_room_surface(c))
        .map(|(id, _)| *id)
        .collect()
}

fn pixel_counts(ids: &[u32]) -> BTreeMap<u32, usize> {
    let mut counts = BTreeMap::new();
    for &id in ids {
        *counts.entry(id).or_default() += 1;
    }
    counts
}

/// The lowest id above every mask id and label of an observation.
fn next_free_id(o: &Observation) -> u32 {
    let in_masks = o.instances.iter().copied().max().unwrap_or(0);
    let labelled = o.labels.keys().copied().max().unwrap_or(0);
    in_masks.max(labelled) + 1
}

fn remove_instance(o: &mut Observation, id: u32) {
    o.instances.iter_mut().filter(|i| **i == id).for_each(|i| *i = 0);
    o.labels.remove(&id);
}

/// Grows (`grow`) or shrinks one instance's mask by a pixel (4-neighbourhood).
pub(super) fn morph(ids: &mut [u32], w: usize, h: usize, id: u32, grow: bool) {
    let before = ids.to_vec();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let around = [i - 1, i + 1, i - w, i + w];
            if grow && before[i] != id && around.iter().any(|&j| before[j] == id) {
                ids[i] = id;
            } else if !grow && before[i] == id && around.iter().any(|&j| before[j] != id) {
                ids[i] = 0;
            }
        }
    }
}

/// Touching pairs of object instances with one label, each merged with chance `p` (the lower id
/// keeps the mask).
fn merge_touching(o: &mut Observation, p: f32, rng: &mut ChaCha8Rng) {
    if p <= 0.0 {
        return;
    }
    let (w, h) = (o.width as usize, o.height as usize);
    let mut pairs: BTreeSet<(u32, u32)> = BTreeSet::new();
    for y in 0..h {
        for x in 0..w {
            let a = o.instances[y * w + x];
            for (nx, ny) in [(x + 1, y), (x, y + 1)] {
                if nx >= w || ny >= h {
                    continue;
                }
                let b = o.instances[ny * w + nx];
                if a != b && a != 0 && b != 0 {
                    pairs.insert((a.min(b), a.max(b)));
                }
            }
        }
    }
    // Merges follow each other: a chain of three may become one.
    let mut into: BTreeMap<u32, u32> = BTreeMap::new();
    let root = |into: &BTreeMap<u32, u32>, mut id: u32| {
        while let Some(&next) = into.get(&id) {
            id = next;
        }
        id
    };
    for (a, b) in pairs {
        let (la, lb) = (o.labels.get(&a), o.labels.get(&b));
        if la.is_none() || la != lb || la.is_some_and(|l| is_room_surface(l)) {
            continue;
        }
        if rng.random::<f32>() < p {
            let (ra, rb) = (root(&into, a), root(&into, b));
            if ra != rb {
                into.insert(ra.max(rb), ra.min(rb));
            }
        }
    }
    if into.is_empty() {
        return;
    }
    for id in o.instances.iter_mut() {
        *id = root(&into, *id);
    }
    for gone in into.keys() {
        o.labels.remove(gone);
    }
}

/// Instances of at least [`SPLIT_MIN_PX`] pixels cut with chance `p` by a 2-pixel vertical band
/// (an occluder's silhouette) somewhere in their middle; the right part gets a new id.
fn split_instances(o: &mut Observation, p: f32, rng: &mut ChaCha8Rng) {
    if p <= 0.0 {
        return;
    }
    let w = o.width as usize;
    let counts = pixel_counts(&o.instances);
    let mut next = next_free_id(o);
    for id in object_ids(o) {
        if counts.get(&id).copied().unwrap_or(0) < SPLIT_MIN_PX || rng.random::<f32>() >= p {
            continue;
        }
        let xs: Vec<usize> = o
            .instances
            .iter()
            .enumerate()
            .filter(|(_, i)| **i == id)
            .map(|(k, _)| k % w)
            .collect();
        let (lo, hi) = (
            xs.iter().copied().min().unwrap_or(0),
            xs.iter().copied().max().unwrap_or(0),
        );
        let span = hi - lo;
        if span < 10 {
            continue;
        }
        let cut = lo + (span as f32 * rng.random_range(0.35..0.65)) as usize;
        let label = o.labels[&id].clone();
        for (k, i) in o.instances.iter_mut().enumerate() {
            if *i == id {
                let x = k % w;
                if x == cut || x == cut + 1 {
                    *i = 0;
                } else if x > cut + 1 {
                    *i = next;
                }
            }
        }
        o.labels.insert(next, label);
        next += 1;
    }
}

/// False-positive masks: blobs of 8–20 px radius on the background (pixels of no object, or of a
/// floor or wall), labelled with a random category of the vocabulary.
fn add_false_positives(o: &mut Observation, expected: f32, vocabulary: &Vocabulary, rng: &mut ChaCha8Rng) {
    if expected <= 0.0 || vocabulary.categories.is_empty() {
        return;
    }
    let count = expected.floor() as usize + usize::from(rng.random::<f32>() < expected.fract());
    let (w, h) = (o.width as usize, o.height as usize);
    let background = |o: &Observation, i: usize| {
        let id = o.instances[i];
        id == 0 || o.labels.get(&id).is_some_and(|l| is_room_surface(l))
    };
    let mut next = next_free_id(o);
    for _ in 0..count {
        // A few tries for a centre on the background.
        for _ in 0..20 {
            let r = rng.random_range(8.0..20.0f32);
            let (cx, cy) = (rng.random_range(0.0..w as f32), rng.random_range(0.0..h as f32));
            let centre = cy as usize * w + cx as usize;
            if centre >= w * h || !background(o, centre) {
                continue;
            }
            let ri = r.ceil() as i64;
            let mut painted = 0;
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 || ((dx * dx + dy * dy) as f32) > r * r {
                        continue;
                    }
                    let i = y as usize * w + x as usize;
                    if background(o, i) {
                        o.instances[i] = next;
                        painted += 1;
                    }
                }
            }
            if painted > 0 {
                let label = vocabulary.categories[rng.random_range(0..vocabulary.categories.len())].clone();
                o.labels.insert(next, label);
                next += 1;
            }
            break;
        }
    }
}

/// Depth errors: flying pixels and holes at discontinuities (found on the true depth), hole blobs,
/// the smooth warp, per-pixel noise, then the global scale and shift.
fn perturb_depth(o: &mut Observation, m: &PerceptionModel, rng: &mut ChaCha8Rng) {
    let (w, h) = (o.width as usize, o.height as usize);
    let truth = o.depth.clone();
    // The far side of each pixel's largest step to a 4-neighbour, where that step is an edge.
    let step_to = |i: usize| -> Option<f32> {
        let d = truth[i];
        if d <= 0.0 {
            return None;
        }
        let (x, y) = (i % w, i / w);
        let mut best: Option<f32> = None;
        for (nx, ny) in [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)] {
            if nx >= w || ny >= h {
                continue;
            }
            let n = truth[ny * w + nx];
            if n > 0.0 && (n - d).abs() > EDGE_STEP * d.min(n) && best.is_none_or(|b| (n - d).abs() > (b - d).abs()) {
                best = Some(n);
            }
        }
        best
    };
    if m.flying_pixels > 0.0 || m.edge_holes > 0.0 {
        let edges: Vec<(usize, f32)> = (0..w * h).filter_map(|i| step_to(i).map(|n| (i, n))).collect();
        // Pixels up to `flying_width_px` from an edge pixel blend towards its far side.
        let mut touched = vec![false; w * h];
        for &(i, far) in &edges {
            let reach = m.flying_width_px.max(1) as i64 - 1;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (px, py) = (x + dx, y + dy);
                    if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
                        continue;
                    }
                    let j = py as usize * w + px as usize;
                    if touched[j] || truth[j] <= 0.0 {
                        continue;
                    }
                    touched[j] = true;
                    if rng.random::<f32>() < m.edge_holes {
                        o.depth[j] = 0.0;
                    } else if rng.random::<f32>() < m.flying_pixels {
                        let t = rng.random_range(0.2..0.8f32);
                        o.depth[j] = truth[j] + t * (far - truth[j]);
                    }
                }
            }
        }
    }
    for _ in 0..m.hole_blobs {
        let r = rng.random_range(3.0..10.0f32);
        let (cx, cy) = (rng.random_range(0.0..w as f32), rng.random_range(0.0..h as f32));
        for (i, d) in o.depth.iter_mut().enumerate() {
            let (x, y) = ((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
            if (x - cx).powi(2) + (y - cy).powi(2) <= r * r {
                *d = 0.0;
            }
        }
    }
    if m.depth_warp > 0.0 {
        // Three low-frequency waves (at most 1.5 cycles across the image), normalised so the
        // warp's extremes are ±depth_warp.
        let waves: Vec<(f32, f32, f32, f32)> = (0..3)
            .map(|_| {
                (
                    rng.random_range(0.2..1.0f32),
                    rng.random_range(-1.5..1.5f32),
                    rng.random_range(-1.5..1.5f32),
                    rng.random_range(0.0..std::f32::consts::TAU),
                )
            })
            .collect();
        let total: f32 = waves.iter().map(|w| w.0).sum();
        for (i, d) in o.depth.iter_mut().enumerate() {
            if *d <= 0.0 {
                continue;
            }
            let (u, v) = ((i % w) as f32 / w as f32, (i / w) as f32 / h as f32);
            let field: f32 = waves
                .iter()
                .map(|&(a, fu, fv, phase)| a * (std::f32::consts::TAU * (fu * u + fv * v) + phase).cos())
                .sum::<f32>()
                / total;
            *d *= 1.0 + m.depth_warp * field;
        }
    }
    if m.depth_noise > 0.0 {
        for d in o.depth.iter_mut().filter(|d| **d > 0.0) {
            *d *= 1.0 + m.depth_noise * gauss(rng);
        }
    }
    let scale = (m.depth_scale_sigma * gauss(rng)).exp();
    let shift = m.depth_shift_sigma_m * gauss(rng);
    tracing::debug!(scale, shift_m = shift, "perception: depth scale and shift drawn");
    for d in o.depth.iter_mut().filter(|d| **d > 0.0) {
        let v = scale * *d + shift;
        *d = if v > 0.0 { v } else { 0.0 };
    }
}

/// How far a depth map is from the truth, as depth models are scored: AbsRel (mean |d − d*| / d*)
/// and δ1 (share of pixels with max(d/d*, d*/d) < 1.25), over pixels where both have depth; and the
/// share of the truth's pixels that lost their depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DepthError {
    pub abs_rel: f32,
    pub delta1: f32,
    pub missing: f32,
}

pub fn depth_error(estimate: &[f32], truth: &[f32]) -> DepthError {
    let (mut n, mut rel, mut good, mut known, mut missing) = (0usize, 0f64, 0usize, 0usize, 0usize);
    for (&e, &t) in estimate.iter().zip(truth) {
        if t <= 0.0 {
            continue;
        }
        known += 1;
        if e <= 0.0 {
            missing += 1;
            continue;
        }
        n += 1;
        rel += f64::from((e - t).abs() / t);
        if (e / t).max(t / e) < 1.25 {
            good += 1;
        }
    }
    DepthError {
        abs_rel: (rel / n.max(1) as f64) as f32,
        delta1: good as f32 / n.max(1) as f32,
        missing: missing as f32 / known.max(1) as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::Intrinsics;

    /// A 40 × 40 guide: a wall at 4 m, object 1 (a "chair", x 5..15, y 10..30) at 2 m and object 2
    /// (also a chair, x 15..25 touching it) at 2 m, object 3 (a "lamp", x 30..34) at 3 m.
    fn scene() -> Observation {
        let (w, h) = (40usize, 40usize);
        let mut depth = vec![4.0f32; w * h];
        let mut instances = vec![0u32; w * h];
        for y in 10..30 {
            for x in 5..34 {
                let (id, d) = match x {
                    5..15 => (1, 2.0),
                    15..25 => (2, 2.0),
                    30..34 => (3, 3.0),
                    _ => continue,
                };
                instances[y * w + x] = id;
                depth[y * w + x] = d;
            }
        }
        Observation {
            width: w as u32,
            height: h as u32,
            rgba: vec![128; 4 * w * h],
            intrinsics: Intrinsics::from_fov(w as u32, h as u32, 60f32.to_radians()),
            depth,
            instances,
            labels: BTreeMap::from([(1, "chair".into()), (2, "chair".into()), (3, "lamp".into())]),
            relation_hints: Vec::new(),
            provenance: Default::default(),
        }
    }

    fn vocabulary() -> Vocabulary {
        Vocabulary::new([("chair", "seating"), ("stool", "seating"), ("lamp", "lighting")])
    }

    fn none() -> PerceptionModel {
        PerceptionModel::level(PerceptionLevel::Exact)
    }

    #[test]
    fn exact_changes_nothing_and_levels_parse() {
        let o = scene();
        let p = perturb(&o, &none(), &vocabulary(), 7);
        assert_eq!((p.depth, p.instances, p.labels), (o.depth, o.instances, o.labels));
        for l in PerceptionLevel::ALL {
            assert_eq!(l.name().parse::<PerceptionLevel>(), Ok(l));
        }
        for k in ErrorKind::ALL {
            assert_eq!(k.name().parse::<ErrorKind>(), Ok(k));
            // Switching a kind off of the severe model leaves the rest.
            let m = PerceptionModel::level(PerceptionLevel::Severe);
            assert_ne!(m.without(k), m, "{k:?}");
        }
        assert!("noisy".parse::<PerceptionLevel>().is_err());
    }

    #[test]
    fn global_scale_and_shift_are_one_affine_map() {
        let o = scene();
        let m = PerceptionModel {
            depth_scale_sigma: 0.1,
            depth_shift_sigma_m: 0.1,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 3);
        // d' = s·d + t on every pixel: two depths fix s and t, the third checks them.
        let (a, b) = ((p.depth[0], o.depth[0]), (p.depth[10 * 40 + 6], o.depth[10 * 40 + 6]));
        let s = (a.0 - b.0) / (a.1 - b.1);
        let t = a.0 - s * a.1;
        assert!((s - 1.0).abs() > 1e-3 && s > 0.5 && s < 2.0, "scale {s}");
        let lamp = 15 * 40 + 31;
        assert!((p.depth[lamp] - (s * 3.0 + t)).abs() < 1e-4);
        assert_eq!(p.instances, o.instances);
    }

    #[test]
    fn a_relative_answer_is_affine_in_inverse_depth() {
        let o = scene();
        let m = PerceptionModel {
            relative_depth: true,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 3);
        assert_eq!(p.provenance.depth_source, crate::guide::DepthSource::Relative);
        // p = a/d + b: two pixels fix a and b, a third checks them.
        let (x, y) = (
            (p.depth[0], 1.0 / o.depth[0]),
            (p.depth[15 * 40 + 31], 1.0 / o.depth[15 * 40 + 31]),
        );
        let a = (x.0 - y.0) / (x.1 - y.1);
        let b = x.0 - a * x.1;
        assert!((RELATIVE_SCALE.0..RELATIVE_SCALE.1).contains(&a), "scale {a}");
        let centre = imaginarium_shared::geometry::linalg::median(
            o.depth.iter().filter(|d| **d > 0.0).map(|d| 1.0 / d).collect(),
        );
        let share = b / (a * centre);
        assert!((RELATIVE_SHIFT.0..RELATIVE_SHIFT.1).contains(&share), "shift {share}");
        let k = 10 * 40 + 6;
        assert!((p.depth[k] - (a / o.depth[k] + b)).abs() < 1e-3 * p.depth[k]);
        // The other errors are drawn apart: with relative depth on, masks are the same.
        assert_eq!(p.instances, o.instances);
    }

    #[test]
    fn the_warp_is_smooth_and_bounded() {
        let o = scene();
        let m = PerceptionModel {
            depth_warp: 0.04,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 5);
        let ratios: Vec<f32> = p.depth.iter().zip(&o.depth).map(|(a, b)| a / b).collect();
        assert!(ratios.iter().all(|r| (r - 1.0).abs() <= 0.04 + 1e-5));
        assert!(ratios.iter().any(|r| (r - 1.0).abs() > 0.005), "the warp moved nothing");
        // Neighbours differ by far less than the warp's range: it is low-frequency.
        let step = (0..40 * 40)
            .filter(|i| i % 40 < 39)
            .map(|i| (ratios[i] - ratios[i + 1]).abs())
            .fold(0.0f32, f32::max);
        assert!(step < 0.04 * 0.5, "{step}");
    }

    #[test]
    fn pixel_noise_has_its_standard_deviation() {
        let o = scene();
        let m = PerceptionModel {
            depth_noise: 0.02,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 9);
        let rel: Vec<f32> = p.depth.iter().zip(&o.depth).map(|(a, b)| a / b - 1.0).collect();
        let sd = (rel.iter().map(|r| r * r).sum::<f32>() / rel.len() as f32).sqrt();
        assert!((sd - 0.02).abs() < 0.003, "{sd}");
    }

    #[test]
    fn flying_pixels_and_holes_sit_on_discontinuities() {
        let o = scene();
        let m = PerceptionModel {
            flying_pixels: 1.0,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 1);
        let changed: Vec<usize> = (0..1600).filter(|&i| p.depth[i] != o.depth[i]).collect();
        assert!(!changed.is_empty());
        for &i in &changed {
            let (x, y) = (i % 40, i / 40);
            // Every changed pixel is on an object's outline or the wall pixel beside it, and lies
            // strictly between the two sides (2 and 4 m, or 3 and 4 m).
            let near_outline = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)]
                .iter()
                .any(|&(nx, ny)| nx < 40 && ny < 40 && o.instances[ny * 40 + nx] != o.instances[i]);
            assert!(near_outline, "pixel {x},{y} is not at an edge");
            assert!(p.depth[i] > 2.0 && p.depth[i] < 4.0, "{}", p.depth[i]);
        }
        // The inner pixels of object 1 and the far wall are untouched.
        assert_eq!(p.depth[20 * 40 + 10], 2.0);
        assert_eq!(p.depth[2 * 40 + 2], 4.0);
        let holes = perturb(
            &o,
            &PerceptionModel {
                edge_holes: 1.0,
                ..none()
            },
            &vocabulary(),
            1,
        );
        let zeros: Vec<usize> = (0..1600).filter(|&i| holes.depth[i] == 0.0).collect();
        assert_eq!(zeros, changed, "holes fall on the same edge pixels");
    }

    #[test]
    fn boundaries_move_by_at_most_the_set_pixels() {
        let o = scene();
        let m = PerceptionModel {
            mask_boundary_px: 2,
            ..none()
        };
        let p = perturb(&o, &m, &vocabulary(), 4);
        for id in [1u32, 2, 3] {
            let before = o.instances.iter().filter(|&&i| i == id).count();
            let after = p.instances.iter().filter(|&&i| i == id).count();
            assert_ne!(after, 0, "instance {id} vanished");
            // Object 3 is 4 × 20: two rings off either way changes at most 2·2·(4+20)+16 pixels.
            if id == 3 {
                assert!(after.abs_diff(before) <= 2 * 2 * 24 + 16, "{before} → {after}");
            }
        }
        // The inner of object 1 stays itself whatever the seed.
        assert_eq!(p.instances[20 * 40 + 10], 1);
    }

    #[test]
    fn recall_falls_with_size() {
        // At a half-recall size of 80 px the 80-px lamp is found about half the time, the 200-px
        // chairs almost always (1 / (1 + 0.4⁴) ≈ 97.5 %).
        let o = scene();
        let m = PerceptionModel {
            recall_half_px: 80.0,
            ..none()
        };
        let (mut lamp, mut chair) = (0, 0);
        for seed in 0..400 {
            let p = perturb(&o, &m, &vocabulary(), seed);
            lamp += usize::from(p.labels.contains_key(&3));
            chair += usize::from(p.labels.contains_key(&1));
            // A missed object loses its mask with its label.
            assert_eq!(p.labels.contains_key(&3), p.instances.contains(&3));
        }
        assert!((160..=240).contains(&lamp), "lamp found {lamp} / 400");
        assert!(chair >= 380, "chair found {chair} / 400");
    }

    #[test]
    fn touching_chairs_merge_and_the_lamp_does_not() {
        let o = scene();
        let p = perturb(&o, &PerceptionModel { merge: 1.0, ..none() }, &vocabulary(), 2);
        assert!(!p.instances.contains(&2) && !p.labels.contains_key(&2));
        assert_eq!(p.instances.iter().filter(|&&i| i == 1).count(), 400);
        assert_eq!(p.instances.iter().filter(|&&i| i == 3).count(), 80);
    }

    #[test]
    fn a_split_leaves_two_masks_with_one_label() {
        // An 80 × 40 guide whose left 60 columns are one chair (2400 px, above SPLIT_MIN_PX).
        let mut o = scene();
        let (w, h) = (80usize, 40usize);
        o.width = w as u32;
        o.height = h as u32;
        o.rgba = vec![0; 4 * w * h];
        o.intrinsics = Intrinsics::from_fov(w as u32, h as u32, 60f32.to_radians());
        o.depth = vec![3.0; w * h];
        o.instances = (0..w * h).map(|i| if i % w < 60 { 1 } else { 0 }).collect();
        o.labels = BTreeMap::from([(1, "chair".into())]);
        let p = perturb(&o, &PerceptionModel { split: 1.0, ..none() }, &vocabulary(), 6);
        let left = p.instances.iter().filter(|&&i| i == 1).count();
        let right = p.instances.iter().filter(|&&i| i == 2).count();
        assert_eq!(p.labels.get(&2).map(String::as_str), Some("chair"));
        assert_eq!(left + right + 2 * h, 60 * h, "the cut is a 2-px band");
        assert!(left >= 20 * h && right >= 20 * h, "{left} | {right}");
    }

    #[test]
    fn false_positives_land_on_the_background_with_catalog_labels() {
        let o = scene();
        let p = perturb(
            &o,
            &PerceptionModel {
                false_positives: 2.0,
                ..none()
            },
            &vocabulary(),
            8,
        );
        let new: Vec<u32> = p.labels.keys().copied().filter(|&id| id > 3).collect();
        assert_eq!(new.len(), 2);
        for id in new {
            assert!(vocabulary().categories.contains(&p.labels[&id]));
            // Never on a real object's pixels.
            for (i, &v) in p.instances.iter().enumerate() {
                if v == id {
                    assert_eq!(o.instances[i], 0);
                }
            }
        }
        assert_eq!(p.depth, o.depth);
    }

    #[test]
    fn labels_are_confused_within_their_class_or_leave_the_vocabulary() {
        let o = scene();
        let p = perturb(
            &o,
            &PerceptionModel {
                confusion: 1.0,
                ..none()
            },
            &vocabulary(),
            0,
        );
        assert_eq!(p.labels[&1], "stool");
        // The lamp has no other category in its class.
        assert_eq!(p.labels[&3], "lamp");
        let p = perturb(
            &o,
            &PerceptionModel {
                out_of_vocabulary: 1.0,
                ..none()
            },
            &vocabulary(),
            0,
        );
        assert!(p.labels.values().all(|l| OUT_OF_VOCABULARY.contains(&l.as_str())));
    }

    #[test]
    fn the_same_seed_gives_the_same_copy() {
        let o = scene();
        let m = PerceptionModel::level(PerceptionLevel::Severe);
        let (a, b) = (perturb(&o, &m, &vocabulary(), 11), perturb(&o, &m, &vocabulary(), 11));
        assert_eq!((a.depth, a.instances, a.labels), (b.depth, b.instances, b.labels));
    }

    #[test]
    fn depth_error_by_hand() {
        // 1.1 vs 1 and 0.5 vs 1: AbsRel (0.1 + 0.5) / 2, δ1 one of two; one of three pixels lost.
        let e = depth_error(&[1.1, 0.5, 0.0, 7.0], &[1.0, 1.0, 1.0, 0.0]);
        assert!((e.abs_rel - 0.3).abs() < 1e-6);
        assert_eq!(e.delta1, 0.5);
        assert!((e.missing - 1.0 / 3.0).abs() < 1e-6);
    }
}
