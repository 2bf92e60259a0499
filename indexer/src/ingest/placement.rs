//! Where an asset goes in a room — floor, wall, ceiling or on another object — read from its
//! geometry where the metadata is silent. Real libraries seldom say (Sweet Home 3D's catalogs
//! give an elevation, most libraries nothing), and a silent asset that was taken to stand on the
//! floor put vases on the floor and pictures in the middle of the room.
//!
//! Three readings of the normalised mesh (canonical frame: +Z up, front −Y, metres), in order:
//! - **hangs on a wall**: flat front to back, [`WALL_DEPTH_RATIO`] of its smaller face side or
//!   less (a picture, a mirror, a curtain; a frame on a foot is as deep as it is wide and is not);
//! - **hangs from the ceiling**: its top [`CORD_BAND`] of the height is a cord, a rod or a
//!   ceiling rose, at most [`CORD_WIDTH_RATIO`] of the width of a body at least
//!   [`HANGING_MIN_WIDTH`] wide (a pendant lamp, a chandelier; a table or floor lamp's shade is as
//!   wide as the lamp, and a narrow-necked vase or a bottle is narrower than a lamp's shade);
//! - **lies on the floor**: flat and wide (a rug, a doormat);
//! - otherwise by size: small enough to stand on a table or a shelf goes **on** other objects (and
//!   **inside** shelves if it fits one), the rest on the **floor**.
//!
//! One asset's reading is then settled by its category ([`settle_by_category`]), as the composer
//! and the reconstruction's placement priors read a category as one: a silent asset takes the
//! placements its category's other assets state, else the reading most of them give.
//!
//! Some things the geometry cannot tell: a flush ceiling light is a disc like a plate, a shade
//! hung without its cord looks like a table lamp's, and size alone puts a tall table lamp on the
//! floor and a child's chair on a table. The thresholds and what they get right on two libraries
//! are in docs/benchmarks.md (session 33).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use glam::{Vec2, Vec3};
use imaginarium_shared::asset::{AssetRecord, Placement};
use imaginarium_shared::mesh::Mesh;

/// Depth at most this share of the smaller of width and height: a panel that hangs.
pub const WALL_DEPTH_RATIO: f32 = 0.12;
/// Width and height a wall piece has at least (a thin slab smaller than this is a small object).
const WALL_MIN_SIDE: f32 = 0.15;
/// The top share of the height read for a cord.
pub const CORD_BAND: f32 = 0.3;
/// Widest horizontal extent of that band, as a share of the asset's, for it to be a cord and
/// its rose: the Sweet Home 3D pendants' are 0.09–0.24, the narrowest table lamp's 0.68.
pub const CORD_WIDTH_RATIO: f32 = 0.25;
/// Height a hanging lamp has at least (the cord is part of it).
const CORD_MIN_HEIGHT: f32 = 0.3;
/// Width a hanging body has at least: a lamp's shade; vases and bottles are narrower.
pub const HANGING_MIN_WIDTH: f32 = 0.3;
/// Flat (at most this tall) and this long or longer: a floor covering.
const FLAT_HEIGHT: f32 = 0.03;
const FLAT_MIN_LENGTH: f32 = 0.5;
/// Objects on surfaces: at most this tall with a footprint of at most this many m² (a lamp, a
/// vase, a computer), or lower and up to a larger footprint (a microwave, a stereo). A
/// nightstand (0.55 m, 0.2 m²) or a pouf (0.4 m, 0.25 m²) stands on the floor.
const ON_TALL: (f32, f32) = (0.6, 0.12);
const ON_LOW: (f32, f32) = (0.35, 0.25);
/// What also fits in a bookcase's shelf (a book, a mug, a small vase).
const INSIDE_MAX: (f32, f32) = (0.35, 0.4);

/// The placements the geometry suggests, and why, in words for the ingest report; `None` for a
/// mesh with no vertices.
pub fn infer_placement(mesh: &Mesh) -> Option<(Vec<Placement>, String)> {
    let bounds = mesh.bounds()?;
    let size = bounds.max - bounds.min;
    let (w, d, h) = (size.x, size.y, size.z);
    if d <= WALL_DEPTH_RATIO * w.min(h) && w.min(h) >= WALL_MIN_SIDE {
        return Some((
            vec![Placement::Wall],
            format!(
                "flat front to back ({:.0} cm deep, {:.2} × {:.2} m): it hangs on a wall",
                d * 100.0,
                w,
                h
            ),
        ));
    }
    let widest = w.max(d);
    if h >= CORD_MIN_HEIGHT && widest >= HANGING_MIN_WIDTH {
        let cut = bounds.max.z - CORD_BAND * h;
        let band = horizontal_extent_above(mesh, cut);
        if band <= CORD_WIDTH_RATIO * widest {
            return Some((
                vec![Placement::Ceiling],
                format!(
                    "its top {:.0} % is a cord {:.0} mm across under a body {:.2} m wide: it hangs from the ceiling",
                    CORD_BAND * 100.0,
                    band * 1000.0,
                    widest
                ),
            ));
        }
    }
    if h <= FLAT_HEIGHT && widest >= FLAT_MIN_LENGTH {
        return Some((
            vec![Placement::Floor],
            format!(
                "flat ({:.0} mm tall, {w:.2} × {d:.2} m): it lies on the floor",
                h * 1000.0
            ),
        ));
    }
    let footprint = w * d;
    let on = (h <= ON_TALL.0 && footprint <= ON_TALL.1) || (h <= ON_LOW.0 && footprint <= ON_LOW.1);
    let dims = format!("{w:.2} × {d:.2} × {h:.2} m");
    Some(if !on {
        (vec![Placement::Floor], format!("{dims}: it stands on the floor"))
    } else if h <= INSIDE_MAX.0 && widest <= INSIDE_MAX.1 {
        (
            vec![Placement::On, Placement::Inside],
            format!("{dims}: it stands on other objects or in their shelves"),
        )
    } else {
        (vec![Placement::On], format!("{dims}: it stands on other objects"))
    })
}

/// Settles the placements ingestion read for the silent assets of `records` by their
/// categories: an asset takes the placements most of its category's annotated assets state (ties:
/// the first list in order), else, where more than half of the category's silent assets read the
/// same first placement, that one and the others those assets read — a flush ceiling light read
/// as a plate hangs with the category's pendants, a tall table lamp stands with the others on
/// tables. Returns a note for each asset changed: its index in `records` and what was done.
pub fn settle_by_category(records: &mut [AssetRecord]) -> Vec<(usize, String)> {
    let mut stated: HashMap<&str, BTreeMap<&[Placement], usize>> = HashMap::new();
    // Per category: per first placement read, how many assets read it and all they read.
    let mut read: HashMap<&str, BTreeMap<Placement, (usize, BTreeSet<Placement>)>> = HashMap::new();
    for r in records.iter() {
        let category = r.meta.category.as_str();
        if !r.meta.placement.is_empty() {
            *stated
                .entry(category)
                .or_default()
                .entry(&r.meta.placement)
                .or_default() += 1;
        } else if let Some(&first) = r.inferred_placement.first() {
            let entry = read.entry(category).or_default().entry(first).or_default();
            entry.0 += 1;
            entry.1.extend(r.inferred_placement.iter().copied());
        }
    }
    // Owned, so that the records can be changed below.
    let settled: HashMap<String, (Vec<Placement>, String)> = read
        .iter()
        .filter_map(|(&category, readings)| {
            if let Some(list) = stated.get(category).and_then(super::classes::most_named) {
                let why = format!("what the other '{category}' assets state");
                return Some((category.to_owned(), (list.to_vec(), why)));
            }
            let silent: usize = readings.values().map(|(n, _)| n).sum();
            let (&first, (n, all)) = readings.iter().max_by_key(|&(p, (n, _))| (*n, std::cmp::Reverse(*p)))?;
            (2 * n > silent).then(|| {
                let list = std::iter::once(first)
                    .chain(all.iter().copied().filter(|&p| p != first))
                    .collect();
                let why = format!("what {n} of the {silent} '{category}' assets' geometry reads");
                (category.to_owned(), (list, why))
            })
        })
        .collect();
    let mut notes = Vec::new();
    for (i, r) in records
        .iter_mut()
        .enumerate()
        .filter(|(_, r)| r.meta.placement.is_empty())
    {
        let Some((list, why)) = settled.get(&r.meta.category) else {
            continue;
        };
        if *list != r.inferred_placement {
            notes.push((
                i,
                format!(
                    "placement {} from its category ({why}), not its own geometry's {}; set \"placement\" in asset.json to say otherwise",
                    names(list),
                    names(&r.inferred_placement)
                ),
            ));
            r.inferred_placement = list.clone();
        }
    }
    notes
}

/// Placements as asset.json writes them, joined.
pub fn names(placements: &[Placement]) -> String {
    placements.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
}

/// The larger horizontal side of the part of the mesh above height `cut`: the bounding rectangle
/// of its vertices above the cut and of the points where its triangles' edges cross it (a cone's
/// apex alone would otherwise read as a cord).
fn horizontal_extent_above(mesh: &Mesh, cut: f32) -> f32 {
    let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    let mut take = |p: Vec3| {
        lo = lo.min(p.truncate());
        hi = hi.max(p.truncate());
    };
    for primitive in &mesh.primitives {
        for [a, b, c] in primitive.triangles() {
            for (p, q) in [(a, b), (b, c), (c, a)] {
                if p.z >= cut {
                    take(p);
                }
                if (p.z - cut) * (q.z - cut) < 0.0 {
                    take(p.lerp(q, (cut - p.z) / (q.z - p.z)));
                }
            }
        }
    }
    if lo.x > hi.x {
        return 0.0;
    }
    (hi - lo).max_element()
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::aabb::Aabb;

    fn cuboid(min: [f32; 3], max: [f32; 3]) -> Mesh {
        Mesh::closed_box(
            Aabb {
                min: Vec3::from(min),
                max: Vec3::from(max),
            },
            [0.5; 3],
        )
    }

    fn placements(mesh: &Mesh) -> Vec<Placement> {
        infer_placement(mesh).unwrap().0
    }

    #[test]
    fn a_panel_hangs_and_a_frame_on_a_foot_stands() {
        // A picture 0.6 × 0.4 m, 3 cm deep: 0.03 ≤ 0.12 × 0.4.
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [0.6, 0.03, 0.4])),
            [Placement::Wall]
        );
        // A curtain 1.4 × 2.5 m, 15 cm of folds: 0.15 ≤ 0.12 × 1.4 = 0.168.
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [1.4, 0.15, 2.5])),
            [Placement::Wall]
        );
        // The Scopia frame on its foot, 14.5 × 14.5 × 19.6 cm: on a surface, in a shelf too.
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [0.145, 0.145, 0.196])),
            [Placement::On, Placement::Inside]
        );
        // A rug and a doormat are thin in height, not in depth: they lie on the floor; a book
        // lying flat is too short for a floor covering.
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [2.0, 1.4, 0.01])),
            [Placement::Floor]
        );
        let (p, why) = infer_placement(&cuboid([0.0, 0.0, 0.0], [0.6, 0.3, 0.01])).unwrap();
        assert_eq!((p, why.contains("lies on the floor")), (vec![Placement::Floor], true));
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [0.28, 0.18, 0.02])),
            [Placement::On, Placement::Inside]
        );
    }

    #[test]
    fn a_shade_under_a_cord_hangs_from_the_ceiling_and_a_cone_does_not() {
        // A shade 0.4 m wide and 0.25 m tall under a 1 cm cord reaching 0.8 m: the top 0.24 m is
        // the cord alone.
        let mut pendant = cuboid([0.0, 0.0, 0.0], [0.4, 0.4, 0.25]);
        pendant
            .primitives
            .extend(cuboid([0.195, 0.195, 0.25], [0.205, 0.205, 0.8]).primitives);
        let (p, why) = infer_placement(&pendant).unwrap();
        assert_eq!(p, [Placement::Ceiling], "{why}");
        assert!(why.contains("10 mm"), "{why}");

        // A narrow-necked vase 0.2 m wide and 0.4 m tall: its neck is as narrow for its width
        // as a pendant's rose (0.04 / 0.2), but no lamp's shade is so narrow: it stands.
        let mut vase = cuboid([0.0, 0.0, 0.0], [0.2, 0.2, 0.15]);
        vase.primitives
            .extend(cuboid([0.08, 0.08, 0.15], [0.12, 0.12, 0.4]).primitives);
        assert_eq!(placements(&vase), [Placement::On]);

        // A cone 0.5 m wide and 0.8 m tall, apex up: its top band is 0.3 × 0.5 = 0.15 m across
        // where the edges cross the cut, though its only vertex up there is the apex.
        let cone = Mesh {
            primitives: vec![imaginarium_shared::mesh::Primitive {
                positions: vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.25, 0.5, 0.0], [0.25, 0.25, 0.8]],
                indices: vec![0, 1, 3, 1, 2, 3, 2, 0, 3, 0, 2, 1],
                ..Default::default()
            }],
            materials: Vec::new(),
        };
        assert!((horizontal_extent_above(&cone, 0.56) - 0.15).abs() < 1e-5);
        assert_eq!(placements(&cone), [Placement::Floor]);
    }

    fn record(id: &str, category: &str, stated: &[Placement], read: &[Placement]) -> AssetRecord {
        let mut meta: imaginarium_shared::asset::AssetMeta = serde_json::from_value(serde_json::json!({
            "id": id, "model": "m.glb", "category": category, "retrieval_class": category,
        }))
        .unwrap();
        meta.placement = stated.to_vec();
        AssetRecord {
            inferred_placement: read.to_vec(),
            ..AssetRecord::unmeasured(meta, [0.3; 3])
        }
    }

    #[test]
    fn a_category_settles_its_silent_assets_by_what_others_state_else_by_most() {
        use Placement::*;
        let mut records = vec![
            record("pendant_1", "pendant_lamp", &[], &[Ceiling]),
            record("pendant_2", "pendant_lamp", &[], &[Ceiling]),
            record("pendant_3", "pendant_lamp", &[], &[Ceiling]),
            record("flush", "pendant_lamp", &[], &[On, Inside]),
            record("vase_said", "vase", &[On, Inside], &[]),
            record("floor_vase", "vase", &[], &[Floor]),
            record("table_a", "table", &[], &[Floor]),
            record("table_b", "table", &[], &[On]),
        ];
        let notes = settle_by_category(&mut records);
        let of = |id: &str| records.iter().find(|r| r.meta.id == id).unwrap().placement().to_vec();
        // Three of four read a cord: the flush light hangs with them.
        assert_eq!(of("flush"), [Ceiling]);
        assert_eq!(of("pendant_1"), [Ceiling]);
        // What another asset of the category states wins over the geometry; the stated one is
        // left as it is.
        assert_eq!(of("floor_vase"), [On, Inside]);
        assert_eq!(of("vase_said"), [On, Inside]);
        // One of two is no majority: each keeps its own reading.
        assert_eq!((of("table_a"), of("table_b")), (vec![Floor], vec![On]));
        let ids: Vec<&str> = notes.iter().map(|&(i, _)| records[i].meta.id.as_str()).collect();
        assert_eq!(ids.len(), 2, "{notes:?}");
        assert!(ids.contains(&"flush") && ids.contains(&"floor_vase"), "{notes:?}");
        let flush = &notes.iter().find(|&&(i, _)| records[i].meta.id == "flush").unwrap().1;
        assert!(
            flush.contains("3 of the 4 'pendant_lamp'") && flush.contains("not its own geometry's on, inside"),
            "{flush}"
        );
    }

    #[test]
    fn size_decides_between_the_floor_and_other_objects() {
        // A table lamp 0.3 × 0.3 × 0.55 m: 0.09 m² ≤ 0.12 under 0.6 m, too tall for a shelf.
        assert_eq!(placements(&cuboid([0.0, 0.0, 0.0], [0.3, 0.3, 0.55])), [Placement::On]);
        // A microwave 0.5 × 0.35 × 0.3 m: 0.175 m², low.
        assert_eq!(placements(&cuboid([0.0, 0.0, 0.0], [0.5, 0.35, 0.3])), [Placement::On]);
        // A nightstand 0.5 × 0.4 × 0.55 m and a pouf 0.5 × 0.5 × 0.4 m stand on the floor.
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [0.5, 0.4, 0.55])),
            [Placement::Floor]
        );
        assert_eq!(
            placements(&cuboid([0.0, 0.0, 0.0], [0.5, 0.5, 0.4])),
            [Placement::Floor]
        );
        assert!(infer_placement(&Mesh::default()).is_none());
    }
}
