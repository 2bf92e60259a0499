//! A perception-noise model for guides that carry exact depth and masks, so robustness can be
//! measured: depth noise and a global scale error (as a monocular metric depth model makes), masks
//! eroded or dilated, small objects dropped, and categories confused within a retrieval class.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::Observation;
use super::perception::{gauss, morph};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerceptionNoise {
    /// Per-pixel relative depth noise (standard deviation).
    pub depth_sigma: f32,
    /// Relative error of the whole depth map's scale (standard deviation).
    pub depth_scale_sigma: f32,
    /// Each mask is eroded or dilated by up to this many pixels.
    pub mask_px: u32,
    /// Objects smaller than this many pixels are missed.
    pub drop_below_px: usize,
    /// Chance that an object's label is another category of its retrieval class.
    pub confusion: f32,
}

impl Default for PerceptionNoise {
    fn default() -> Self {
        PerceptionNoise {
            depth_sigma: 0.01,
            depth_scale_sigma: 0.03,
            mask_px: 1,
            drop_below_px: 150,
            confusion: 0.03,
        }
    }
}

/// A noisy copy of an observation; `confusable` lists, per category, the others of its class.
pub fn apply(
    o: &Observation,
    noise: &PerceptionNoise,
    confusable: &BTreeMap<String, Vec<String>>,
    seed: u64,
) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x006e_6f69_7365);
    let mut out = o.clone();
    let scale = 1.0 + noise.depth_scale_sigma * gauss(&mut rng);
    if noise.depth_scale_sigma > 0.0 {
        out.provenance.depth_source = super::DepthSource::Estimated;
    }
    for d in out.depth.iter_mut().filter(|d| **d > 0.0) {
        *d *= scale * (1.0 + noise.depth_sigma * gauss(&mut rng));
    }
    let (w, h) = (o.width as usize, o.height as usize);
    let objects: Vec<u32> = o
        .labels
        .iter()
        .filter(|(_, c)| !super::is_room_surface(c))
        .map(|(id, _)| *id)
        .collect();
    for &id in &objects {
        for _ in 0..rng.random_range(0..=noise.mask_px) {
            morph(&mut out.instances, w, h, id, rng.random_bool(0.5));
        }
        let pixels = out.instances.iter().filter(|&&i| i == id).count();
        if pixels < noise.drop_below_px {
            out.instances.iter_mut().filter(|i| **i == id).for_each(|i| *i = 0);
            out.labels.remove(&id);
            continue;
        }
        if let Some(others) = out
            .labels
            .get(&id)
            .and_then(|c| confusable.get(c))
            .filter(|v| !v.is_empty())
            && rng.random::<f32>() < noise.confusion
        {
            let other = others[rng.random_range(0..others.len())].clone();
            out.labels.insert(id, other);
        }
    }
    // Ids the morphology wiped out entirely lose their labels too.
    let present: std::collections::BTreeSet<u32> = out.instances.iter().copied().collect();
    out.labels.retain(|id, _| present.contains(id));
    out
}
