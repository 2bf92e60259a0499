//! Depth denoising before anything is lifted to 3D: a median over each pixel's 5 × 5 window,
//! taken only over pixels of the same mask. A depth model's per-pixel noise of 1 % is 5 cm at
//! 5 m, as much as an object's fit can tell apart; the median takes it to a quarter of that. It
//! keeps planes exactly (the window is kept symmetric about the pixel, so a plane's values in it
//! are symmetric about the pixel's own), keeps
//! steps inside a mask (a chair's seat in front of its back), and never mixes depth across masks.

use rayon::prelude::*;

use crate::guide::Observation;

/// Half the window's side.
const RADIUS: usize = 2;
/// Fewest same-mask pixels with depth for a median; fewer keep their own value.
const MIN_SUPPORT: usize = 9;

/// The observation with its depth median-filtered within masks where the depth is noisy (the
/// filter moves one pixel in ten by more than [`NOISE_FLOOR`]); unknown depth stays unknown.
pub fn denoise_depth(o: &Observation) -> Observation {
    let (w, h) = (o.width as usize, o.height as usize);
    let mut out = o.clone();
    // Each row's medians read only the input depth: rows in parallel give the same map.
    out.depth.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let mut window = Vec::with_capacity((2 * RADIUS + 1).pow(2));
        for (x, value) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let (d, id) = (o.depth[i], o.instances[i]);
            if d <= 0.0 || !d.is_finite() {
                continue;
            }
            // Offsets in pairs (+d and −d) so the window stays symmetric about the pixel at image
            // borders and mask outlines: a plane keeps its value there too.
            let usable = |dx: i64, dy: i64| -> Option<f32> {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    return None;
                }
                let j = ny as usize * w + nx as usize;
                let n = o.depth[j];
                (o.instances[j] == id && n > 0.0 && n.is_finite()).then_some(n)
            };
            window.clear();
            window.push(d);
            let r = RADIUS as i64;
            for dy in 0..=r {
                for dx in -r..=r {
                    if dy == 0 && dx <= 0 {
                        continue;
                    }
                    if let (Some(a), Some(b)) = (usable(dx, dy), usable(-dx, -dy)) {
                        window.push(a);
                        window.push(b);
                    }
                }
            }
            if window.len() >= MIN_SUPPORT {
                let mid = window.len() / 2;
                *value = *window.select_nth_unstable_by(mid, f32::total_cmp).1;
            }
        }
    });
    // Depth that is already smooth (rendered, or a model's smooth output) keeps every value: the
    // median would only round its curved surfaces.
    let mut change: Vec<f32> = o
        .depth
        .iter()
        .zip(&out.depth)
        .filter(|(d, _)| **d > 0.0 && d.is_finite())
        .map(|(d, m)| (d - m).abs() / d)
        .collect();
    if change.is_empty() {
        return out;
    }
    let k = change.len() * 9 / 10;
    let high = *change.select_nth_unstable_by(k, f32::total_cmp).1;
    if high < NOISE_FLOOR { o.clone() } else { out }
}

/// Relative change of the 90th-percentile pixel below which the depth counts as noise-free.
const NOISE_FLOOR: f32 = 0.002;

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::Intrinsics;
    use std::collections::BTreeMap;

    fn observation(depth: Vec<f32>, instances: Vec<u32>) -> Observation {
        Observation {
            width: 20,
            height: 20,
            rgba: vec![0; 4 * 400],
            intrinsics: Intrinsics::from_fov(20, 20, 1.0),
            depth,
            instances,
            labels: BTreeMap::new(),
            relation_hints: Vec::new(),
            provenance: Default::default(),
        }
    }

    #[test]
    fn planes_stay_steps_across_masks_stay_and_spikes_go() {
        // A tilted plane is smooth: unchanged.
        let plane: Vec<f32> = (0..400)
            .map(|i| 2.0 + 0.01 * (i % 20) as f32 + 0.02 * (i / 20) as f32)
            .collect();
        assert_eq!(denoise_depth(&observation(plane.clone(), vec![0; 400])).depth, plane);
        // The plane with ±1 % noise: back within 0.5 % of it inside, where full windows fit.
        let noisy: Vec<f32> = plane
            .iter()
            .enumerate()
            .map(|(i, d)| d * (1.0 + 0.01 * [1.0, -1.0, 0.5, -0.5, 0.0][i * 7 % 5]))
            .collect();
        let out = denoise_depth(&observation(noisy, vec![0; 400]));
        for y in 2..18 {
            for x in 2..18 {
                let i = y * 20 + x;
                assert!(
                    (out.depth[i] / plane[i] - 1.0).abs() < 0.005,
                    "{} vs {}",
                    out.depth[i],
                    plane[i]
                );
            }
        }
        // Two masks side by side at 2 m and 4 m: no pixel takes the other side's depth.
        let ids: Vec<u32> = (0..400).map(|i| u32::from(i % 20 >= 10)).collect();
        let step: Vec<f32> = ids.iter().map(|&id| if id == 1 { 4.0 } else { 2.0 }).collect();
        assert_eq!(denoise_depth(&observation(step.clone(), ids.clone())).depth, step);
        // Spikes in a flat mask go; an unknown pixel stays unknown.
        let mut spiky = vec![3.0f32; 400];
        for i in (0..400).step_by(3) {
            spiky[i] = 3.1;
        }
        spiky[5 * 20 + 5] = 0.0;
        let out = denoise_depth(&observation(spiky, vec![0; 400]));
        assert_eq!(out.depth[10 * 20 + 10], 3.0);
        assert_eq!(out.depth[5 * 20 + 5], 0.0);
    }
}
