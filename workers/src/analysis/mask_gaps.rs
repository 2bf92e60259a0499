//! Masks grown back over the unlabelled rim a segmenter leaves around an object (ours, beyond the
//! paper). Segmenters' outlines are off by a pixel or two, and where they fall inside the object
//! the pixels between the mask and its surroundings belong to no mask. Those pixels are the
//! object's own surface, so their depth continues the mask's; a pixel of the background beyond an
//! outline lies behind it. A mask that lost its rim makes everything after it read the object
//! small: the depth fit sees less of its surface, and the scene's scale, voted on by the fitted
//! sizes, comes out short by about a pixel of each mask's extent (docs/benchmarks.md, session 35).
//!
//! So an unlabelled pixel with depth is given to the mask beside it whose depth it continues
//! (within [`CONTINUITY`]), a few rounds outward ([`ROUNDS`]), and left alone where a room surface
//! beside it continues its depth too (a gap at the floor below an object is floor as likely as
//! object, and a rug is one surface with the floor: grown over such gaps, rugs turned by 45–90°)
//! or where another object's mask is within two pixels of it (the gap between two objects stays
//! open, so that neither grows into the other). Each round reads the masks as the round before
//! left them, so the result does not depend on the order pixels are visited in.

use crate::guide::{Observation, is_room_surface};

/// Rounds of growth: how many steps along the grid's 4-neighbours a rim pixel may lie from its
/// mask and be reclaimed (an outline eroded by one pixel comes back whole, by two all but the
/// outermost corner pixels). A segmenter's outline is off by up to two pixels at the `realistic`
/// level and three at `severe` (docs/perception.md).
pub const ROUNDS: usize = 3;

/// Largest depth difference (relative) between a gap pixel and the mask pixel beside it for the
/// two to count as one surface: about a depth model's per-pixel noise (1 %) between two pixels,
/// below the step to the background behind an object and most of the pixels a depth model blends
/// across that step. Tried on seed set 0 under `realistic` errors at 1, 1.5, 2 and 3 %
/// (docs/benchmarks.md, session 35): 1 % scored 0.4 point above 1.5 % there and 0.6 below it on
/// seed set 500; 1.5 % is kept because under a 1 % per-pixel noise two pixels of one surface
/// differ by more than 1 % about half the time (by more than 1.5 %, three times in ten).
pub const CONTINUITY: f32 = 0.015;

/// The observation with every object mask grown over the unlabelled pixels beside it that continue
/// its depth (see the module's notes), and the number of pixels given to a mask. Unlabelled pixels
/// without depth, or beside no object mask, stay unlabelled; so does everything of a guide whose
/// masks or depth are not the image's size.
pub fn reclaim_gaps(o: &Observation) -> (Observation, usize) {
    let (w, h) = (o.width as usize, o.height as usize);
    let mut out = o.clone();
    if w == 0 || h == 0 || o.instances.len() != w * h || o.depth.len() != w * h {
        return (out, 0);
    }
    // Who owns each pixel, read once (a label lookup per pixel would cost more than the growth).
    let mut owner = owners(o);
    let known = |d: f32| d > 0.0 && d.is_finite();
    let mut reclaimed = 0;
    for _ in 0..ROUNDS {
        let before = out.instances.clone();
        let owner_before = owner.clone();
        let mut grown = 0;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let d = o.depth[i];
                if before[i] != 0 || !known(d) {
                    continue;
                }
                // The object mask whose depth the pixel continues (the closest of its 4-neighbours),
                // and how closely a room surface beside it does.
                let mut continued: Option<(f32, u32)> = None;
                let mut best_room = f32::INFINITY;
                let neighbours = [
                    (x > 0).then(|| i - 1),
                    (x + 1 < w).then(|| i + 1),
                    (y > 0).then(|| i - w),
                    (y + 1 < h).then(|| i + w),
                ];
                for j in neighbours.into_iter().flatten() {
                    let n = o.depth[j];
                    if !known(n) {
                        continue;
                    }
                    let step = (d - n).abs() / n;
                    match owner_before[j] {
                        Owner::Object if step <= CONTINUITY && continued.is_none_or(|(closest, _)| step < closest) => {
                            continued = Some((step, before[j]));
                        }
                        Owner::Room => best_room = best_room.min(step),
                        _ => {}
                    }
                }
                let Some((_, id)) = continued else {
                    continue;
                };
                let room_continues = best_room <= CONTINUITY;
                // Two pixels out: both sides of a two-pixel gap would otherwise be given in one round.
                let beside_another = (y.saturating_sub(2)..(y + 3).min(h)).any(|ny| {
                    (x.saturating_sub(2)..(x + 3).min(w)).any(|nx| {
                        let j = ny * w + nx;
                        owner_before[j] == Owner::Object && before[j] != id
                    })
                });
                if !room_continues && !beside_another {
                    out.instances[i] = id;
                    owner[i] = Owner::Object;
                    grown += 1;
                }
            }
        }
        reclaimed += grown;
        if grown == 0 {
            break;
        }
    }
    (out, reclaimed)
}

/// What a pixel's instance is, as far as the growth is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Owner {
    /// No mask, or an id the labels do not name.
    Nothing,
    Object,
    /// Floor, wall or ceiling.
    Room,
}

/// Each pixel's owner; neighbouring pixels mostly share an id, so the label is looked up once a run.
fn owners(o: &Observation) -> Vec<Owner> {
    let owner_of = |id: u32| match o.labels.get(&id) {
        _ if id == 0 => Owner::Nothing,
        Some(label) if is_room_surface(label) => Owner::Room,
        Some(_) => Owner::Object,
        None => Owner::Nothing,
    };
    let mut last = (0, Owner::Nothing);
    o.instances
        .iter()
        .map(|&id| {
            if id != last.0 {
                last = (id, owner_of(id));
            }
            last.1
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    const W: usize = 20;
    const H: usize = 20;
    const OBJECT: u32 = 5;
    const FLOOR: u32 = 1;

    /// A 20 × 20 guide: a square object (ids `OBJECT`, depth 2 m) over a floor 4 m away, with the
    /// object's mask eroded by `eroded` pixels (those left unlabelled).
    fn guide(eroded: usize) -> Observation {
        let (lo, hi) = (6, 14); // the object covers 6..14 on both axes
        let mut depth = vec![4.0f32; W * H];
        let mut instances = vec![FLOOR; W * H];
        for y in lo..hi {
            for x in lo..hi {
                let i = y * W + x;
                depth[i] = 2.0 + 0.001 * x as f32; // a surface sloping gently
                let inner = (lo + eroded..hi - eroded).contains(&x) && (lo + eroded..hi - eroded).contains(&y);
                instances[i] = if inner { OBJECT } else { 0 };
            }
        }
        let labels = BTreeMap::from([(FLOOR, "floor".to_owned()), (OBJECT, "chair".to_owned())]);
        Observation {
            width: W as u32,
            height: H as u32,
            rgba: vec![0; W * H * 4],
            intrinsics: imaginarium_shared::geometry::Intrinsics::from_fov(W as u32, H as u32, 1.0),
            depth,
            instances,
            labels,
            relation_hints: Vec::new(),
            provenance: Default::default(),
        }
    }

    fn count(o: &Observation, id: u32) -> usize {
        o.instances.iter().filter(|&&i| i == id).count()
    }

    #[test]
    fn an_eroded_rim_that_continues_the_depth_is_given_back_as_far_as_three_steps_reach() {
        // Growth runs along the grid's 4-neighbours, so in three rounds it reaches the rim's pixels
        // within three steps of the inner square (counted by hand on the 8 × 8 square): a rim of one
        // pixel whole, of two all but the four outermost corners, of three 40 of the 64 pixels.
        for (eroded, whole) in [(1, 64), (2, 60), (3, 40)] {
            let (out, reclaimed) = reclaim_gaps(&guide(eroded));
            assert_eq!(count(&out, OBJECT), whole, "eroded by {eroded}");
            assert_eq!(reclaimed, whole - (8 - 2 * eroded).pow(2));
            // The floor around it keeps every pixel; what three steps do not reach stays unlabelled.
            assert_eq!(count(&out, FLOOR), W * H - 64);
            assert_eq!(count(&out, 0), 64 - whole);
        }
    }

    #[test]
    fn a_gap_whose_depth_steps_away_stays_unlabelled() {
        let mut o = guide(1);
        // The rim's depth is the background's (a flying pixel or the floor seen past the edge).
        for (i, id) in o.instances.clone().into_iter().enumerate() {
            if id == 0 {
                o.depth[i] = 4.0;
            }
        }
        let (out, reclaimed) = reclaim_gaps(&o);
        assert_eq!(reclaimed, 0);
        assert_eq!(out.instances, o.instances);
    }

    #[test]
    fn a_gap_the_floor_continues_too_is_left_to_the_floor() {
        // One rim pixel between the object and the floor continues both: the floor beside it as
        // closely as the object, then less closely but still within the band.
        for floor_depth in [2.01, 2.01 * (1.0 + 0.8 * CONTINUITY)] {
            let mut o = guide(1);
            let i = 6 * W + 10; // top rim row, beside the floor above it at row 5
            o.depth[i] = 2.01;
            o.depth[i - W] = floor_depth;
            let (out, _) = reclaim_gaps(&o);
            assert_eq!(out.instances[i], 0, "floor at {floor_depth}");
        }
    }

    #[test]
    fn the_gap_between_two_objects_never_closes() {
        // Two objects side by side at one depth, `gap` unlabelled columns between them.
        for gap in 1..=5usize {
            let mut o = guide(0);
            let (a, b) = (OBJECT, OBJECT + 1);
            o.labels.insert(b, "desk".to_owned());
            let right = 2 + 6 + gap; // first column of the second object
            for y in 0..H {
                for x in 0..W {
                    let i = y * W + x;
                    o.depth[i] = 2.0;
                    o.instances[i] = match x {
                        2..8 => a,
                        x if (right..right + 6).contains(&x) => b,
                        _ if (8..right).contains(&x) => 0,
                        _ => FLOOR,
                    };
                }
            }
            let (out, _) = reclaim_gaps(&o);
            let row = &out.instances[10 * W..11 * W];
            let still_open = row[8..right].iter().filter(|&&id| id == 0).count();
            // A gap of up to two pixels stays whole; a wider one is shared, one or two kept open.
            assert_eq!(still_open, [1, 2, 1, 2, 1][gap - 1], "gap {gap}");
            assert!(
                row[8..right].windows(2).all(|p| !(p[0] == a && p[1] == b)),
                "gap {gap}: {row:?}"
            );
        }
    }

    #[test]
    fn pixels_without_depth_and_guides_without_gaps_are_untouched() {
        let mut o = guide(2);
        let holes: Vec<usize> = (0..W * H).filter(|&i| o.instances[i] == 0).collect();
        for &i in &holes {
            o.depth[i] = 0.0;
        }
        assert_eq!(reclaim_gaps(&o).1, 0);
        let whole = guide(0);
        let (out, reclaimed) = reclaim_gaps(&whole);
        assert_eq!((reclaimed, out.instances), (0, whole.instances));
    }
}
