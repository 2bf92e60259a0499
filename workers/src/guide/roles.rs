//! Which of a library's categories plays each part of a room's plan.
//!
//! The composer's plans are written in the built-in library's categories (`nightstand`,
//! `wardrobe`); a user's library names its own. A part is played by, in order:
//! 1. the library's category of that name;
//! 2. the one its words or the built-in synonyms read as ([`Vocabulary::category_for_builtin`]:
//!    a `bedside_table` plays `nightstand`);
//! 3. else a category that no built-in word names, of the part's retrieval class and placement,
//!    whose size is nearest the part's: a `king_bed` plays `bed`, a `side_cabinet` the
//!    nightstands and a `clothes_closet` the wardrobe. Each such category plays one part of a
//!    room, and none plays a part whose size is far from its own.
//!
//! A category that plays no part of any room (a library's `photo_frame`, `bench`, `stereo`) is
//! still composed where it fits: [`Casting::part_like`] finds the part of a room's plan of its
//! retrieval class and placement, whose rule it follows (a stereo stands on the TV stand as the
//! television does, a bench around the dining table as the chairs do). A category of a class no
//! plan holds (a `piano`) joins a room only when a prompt names it.
//!
//! The built-in parts' classes, placements and sizes come from the built-in library's own table
//! and generators, so the casting follows them wherever they change.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::OnceLock;

use imaginarium_indexer::library::{KINDS, generate_library};
use imaginarium_shared::asset::{AssetRecord, Placement};

use super::prompt::Vocabulary;

/// What casting needs to know of a category: its retrieval class, where it stands, and its median
/// size.
#[derive(Debug, Clone, PartialEq)]
struct Profile {
    class: String,
    placement: Option<Placement>,
    /// Height, metres.
    height: f32,
    /// Diagonal of the footprint, metres.
    footprint: f32,
}

impl Profile {
    /// How unlike two sizes are: the log ratios of height and footprint, added.
    fn size_distance(&self, other: &Profile) -> f32 {
        let ratio = |a: f32, b: f32| (a.max(1e-3) / b.max(1e-3)).ln().abs();
        ratio(self.height, other.height) + ratio(self.footprint, other.footprint)
    }
}

/// Sizes further apart than this are another kind of thing. Among the built-in cabinets a
/// nightstand and a dresser are 0.8 apart, a dresser and a wardrobe 1.2, a nightstand and a
/// wardrobe 2.0: a dresser-sized cabinet may stand in for a nightstand, not for a wardrobe.
const MAX_SIZE_DISTANCE: f32 = 1.0;

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// The built-in categories' profiles, from the library's table and its generated meshes (built in
/// the canonical frame, Z up, as the catalog's extents are; the GLB export turns them Y up).
fn builtin_profiles() -> &'static BTreeMap<&'static str, Profile> {
    static PROFILES: OnceLock<BTreeMap<&'static str, Profile>> = OnceLock::new();
    PROFILES.get_or_init(|| {
        let mut sizes: BTreeMap<&str, Vec<glam::Vec3>> = BTreeMap::new();
        for asset in generate_library() {
            if let (Some(kind), Some(bounds)) = (
                KINDS.iter().find(|k| k.category == asset.meta.category),
                asset.mesh.bounds(),
            ) {
                sizes.entry(kind.category).or_default().push(bounds.size());
            }
        }
        KINDS
            .iter()
            .filter_map(|kind| {
                let sizes = sizes.get(kind.category)?;
                Some((
                    kind.category,
                    Profile {
                        class: kind.retrieval_class.to_owned(),
                        placement: kind.placement.first().copied(),
                        height: median(sizes.iter().map(|s| s.z).collect()),
                        footprint: median(sizes.iter().map(|s| s.x.hypot(s.y)).collect()),
                    },
                ))
            })
            .collect()
    })
}

/// The casting of one library: which category each built-in part is named by, and the profiles
/// of the categories no built-in word names.
pub struct Casting {
    /// Built-in category → the library's category of that name or read as it.
    named: BTreeMap<&'static str, String>,
    /// The library's categories that no built-in word names, with their profiles.
    unnamed: BTreeMap<String, Profile>,
}

impl Casting {
    pub fn new(records: &[AssetRecord], vocabulary: &Vocabulary) -> Casting {
        let categories: BTreeSet<&str> = records.iter().map(|r| r.meta.category.as_str()).collect();
        let named: BTreeMap<&'static str, String> = KINDS
            .iter()
            .filter_map(|kind| {
                let category = if categories.contains(kind.category) {
                    Some(kind.category)
                } else {
                    vocabulary.category_for_builtin(kind.category)
                };
                Some((kind.category, category?.to_owned()))
            })
            .collect();
        let taken: BTreeSet<&str> = named.values().map(String::as_str).collect();
        let mut members: BTreeMap<&str, Vec<&AssetRecord>> = BTreeMap::new();
        for r in records {
            if !taken.contains(r.meta.category.as_str()) {
                members.entry(r.meta.category.as_str()).or_default().push(r);
            }
        }
        let unnamed = members
            .into_iter()
            .map(|(category, records)| {
                // The class most of its assets give (ties: the first in name order).
                let mut classes: BTreeMap<&str, usize> = BTreeMap::new();
                for r in &records {
                    *classes.entry(r.meta.retrieval_class.as_str()).or_default() += 1;
                }
                let class = classes
                    .iter()
                    .max_by_key(|&(c, n)| (*n, std::cmp::Reverse(*c)))
                    .map_or("", |(c, _)| c);
                let profile = Profile {
                    class: class.to_owned(),
                    placement: records[0].placement().first().copied(),
                    height: median(records.iter().map(|r| r.extent_m[2]).collect()),
                    footprint: median(records.iter().map(|r| r.extent_m[0].hypot(r.extent_m[1])).collect()),
                };
                (category.to_owned(), profile)
            })
            .collect();
        Casting { named, unnamed }
    }

    /// The library's category for each of a room's `parts` that one plays (parts without one are
    /// absent): by name first, then the unnamed categories by retrieval class, placement and
    /// size, the closest pairs first, each category one part.
    pub fn cast(&self, parts: &[&'static str]) -> BTreeMap<&'static str, String> {
        let mut cast: BTreeMap<&'static str, String> = parts
            .iter()
            .filter_map(|&part| Some((part, self.named.get(part)?.clone())))
            .collect();
        // Every part named, or nothing unnamed to cast: the built-in library is not generated.
        if self.unnamed.is_empty() || cast.len() == parts.len() {
            return cast;
        }
        let profiles = builtin_profiles();
        let mut pairs: Vec<(f32, &'static str, &str)> = Vec::new();
        for &part in parts.iter().filter(|p| !cast.contains_key(*p)) {
            let Some(wanted) = profiles.get(part) else { continue };
            for (category, profile) in &self.unnamed {
                let distance = wanted.size_distance(profile);
                if profile.class == wanted.class
                    && profile.placement == wanted.placement
                    && distance <= MAX_SIZE_DISTANCE
                {
                    pairs.push((distance, part, category));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)).then(a.2.cmp(b.2)));
        let mut used: BTreeSet<&str> = BTreeSet::new();
        for (_, part, category) in pairs {
            if !cast.contains_key(part) && used.insert(category) {
                cast.insert(part, category.to_owned());
            }
        }
        cast
    }

    /// The library's categories that no built-in word names, in name order.
    pub fn unnamed(&self) -> impl Iterator<Item = &str> {
        self.unnamed.keys().map(String::as_str)
    }

    /// The first of `parts` of the retrieval class and placement of the library's `category` (one
    /// no built-in word names): the part whose rule places it in a room of those parts.
    pub fn part_like(&self, category: &str, parts: &[&'static str]) -> Option<&'static str> {
        let profile = self.unnamed.get(category)?;
        let profiles = builtin_profiles();
        parts.iter().copied().find(|part| {
            profiles
                .get(part)
                .is_some_and(|p| p.class == profile.class && p.placement == profile.placement)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(id: &str, category: &str, class: &str, placement: Placement, extent: [f32; 3]) -> AssetRecord {
        let meta: imaginarium_shared::asset::AssetMeta = serde_json::from_value(serde_json::json!({
            "id": id, "model": "m.glb", "category": category, "retrieval_class": class,
            "caption": "", "placement": [placement], "scaling_strategy": "ALIGNED_ANISOTROPIC",
            "up_axis": "z", "front_axis": "-y", "license": "CC0-1.0", "source": "test", "author": "test",
        }))
        .unwrap();
        AssetRecord::unmeasured(meta, extent)
    }

    #[test]
    fn parts_no_word_names_go_to_the_nearest_size_of_their_class() {
        let records = vec![
            record("a", "king_bed", "bed", Placement::Floor, [1.8, 2.1, 1.0]),
            record("b", "side_cabinet", "cabinet", Placement::Floor, [0.5, 0.4, 0.55]),
            record("c", "clothes_closet", "cabinet", Placement::Floor, [1.2, 0.6, 2.0]),
            // Named by a built-in word: plays only its own part.
            record("d", "dresser", "cabinet", Placement::Floor, [1.2, 0.5, 0.8]),
            // The right class, but hung: not a floor part.
            record("e", "wall_cabinet", "cabinet", Placement::Wall, [0.6, 0.3, 0.5]),
            // The right class and placement, but far too large for anything but a wardrobe.
            record("f", "walk_in_closet", "cabinet", Placement::Floor, [4.0, 3.0, 2.6]),
        ];
        let vocabulary = Vocabulary::for_records(&records);
        // A class of one category names it; a class of several names none of them.
        assert_eq!(vocabulary.category_of("bed"), Some("king_bed"));
        assert_eq!(vocabulary.category_of("cabinet"), None);
        let casting = Casting::new(&records, &vocabulary);
        let cast = casting.cast(&["bed", "nightstand", "wardrobe", "dresser", "rug", "picture"]);
        let expected: BTreeMap<&str, String> = [
            ("bed", "king_bed"),
            ("nightstand", "side_cabinet"),
            ("wardrobe", "clothes_closet"),
            ("dresser", "dresser"),
        ]
        .into_iter()
        .map(|(p, c)| (p, c.to_owned()))
        .collect();
        assert_eq!(cast, expected);
        // Each unnamed category plays one part: without the closet, the nightstand's cabinet does
        // not also become the wardrobe, and the walk-in closet is too large to.
        let without_closet: Vec<AssetRecord> = records.iter().filter(|r| r.meta.id != "c").cloned().collect();
        let casting = Casting::new(&without_closet, &Vocabulary::for_records(&without_closet));
        let cast = casting.cast(&["nightstand", "wardrobe"]);
        assert_eq!(cast.get("nightstand").map(String::as_str), Some("side_cabinet"));
        assert_eq!(cast.get("wardrobe"), None);
    }

    #[test]
    fn a_category_that_plays_no_part_follows_the_part_of_its_class_and_placement() {
        let records = vec![
            record("a", "mug", "tableware", Placement::On, [0.1, 0.1, 0.1]),
            record("b", "bowl", "tableware", Placement::On, [0.3, 0.3, 0.12]),
            // Not the only chair: a class of one category is a word for it (it would play the
            // dining chairs).
            record("c", "bench", "chair", Placement::Floor, [1.2, 0.4, 0.45]),
            record("g", "dining_chair", "chair", Placement::Floor, [0.45, 0.5, 0.9]),
            record("h", "armchair", "chair", Placement::Floor, [0.8, 0.8, 0.9]),
            record("d", "stereo", "electronics", Placement::On, [0.5, 0.2, 0.2]),
            record("e", "piano", "instrument", Placement::Floor, [1.4, 0.55, 1.3]),
            // Decor, but hung: no plan hangs decor.
            record("f", "wall_clock", "decor", Placement::Wall, [0.3, 0.1, 0.3]),
        ];
        let casting = Casting::new(&records, &Vocabulary::for_records(&records));
        let unnamed: Vec<&str> = casting.unnamed().collect();
        assert_eq!(unnamed, ["bench", "bowl", "piano", "stereo", "wall_clock"]);
        let dining = ["dining_table", "dining_chair", "tv_stand", "vase", "mug"];
        assert_eq!(casting.part_like("bowl", &dining), Some("mug"));
        assert_eq!(casting.part_like("bench", &dining), Some("dining_chair"));
        let living = ["sofa", "armchair", "television", "vase"];
        assert_eq!(casting.part_like("bench", &living), Some("armchair"));
        assert_eq!(casting.part_like("stereo", &living), Some("television"));
        assert_eq!(casting.part_like("bowl", &living), None);
        for room in [&dining[..], &living[..]] {
            assert_eq!(casting.part_like("piano", room), None);
            assert_eq!(casting.part_like("wall_clock", room), None);
        }
        // A named category is no extra: it plays its own part.
        assert_eq!(casting.part_like("mug", &dining), None);
    }

    #[test]
    fn the_builtin_parts_have_profiles_of_their_own_sizes() {
        let p = builtin_profiles();
        assert_eq!(p.len(), KINDS.len());
        let (nightstand, wardrobe) = (&p["nightstand"], &p["wardrobe"]);
        assert_eq!(
            (nightstand.class.as_str(), nightstand.placement),
            ("cabinet", Some(Placement::Floor))
        );
        assert!(
            wardrobe.height > 1.5 && nightstand.height < 0.9,
            "{wardrobe:?} {nightstand:?}"
        );
        let dresser = &p["dresser"];
        assert!(nightstand.size_distance(dresser) < MAX_SIZE_DISTANCE);
        assert!(dresser.size_distance(wardrobe) > MAX_SIZE_DISTANCE);
        assert!(nightstand.size_distance(wardrobe) > MAX_SIZE_DISTANCE);
    }
}
