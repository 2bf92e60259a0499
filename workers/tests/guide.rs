//! The procedural guide source: valid, deterministic scenes, and an observation that carries
//! nothing a perception stack could not see.

use imaginarium_tests::fixtures;

use std::path::PathBuf;

use imaginarium_shared::layout::Relation;
use imaginarium_workers::guide::GuideRequest;
use imaginarium_workers::guide::procedural::ProceduralGuide;

fn catalog() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let cat = fixtures::builtin_catalog(tmp.path());
    (tmp, cat)
}

#[test]
fn composed_rooms_are_valid_and_deterministic() {
    let (_tmp, cat) = catalog();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    for (prompt, must) in [
        (
            "a cozy bedroom with two nightstands and a reading lamp",
            &["bed", "nightstand", "table_lamp"][..],
        ),
        ("a living room with a sofa", &["sofa", "coffee_table"][..]),
        (
            "a dining room with six dining chairs",
            &["dining_table", "dining_chair"][..],
        ),
        ("a home office", &["desk", "office_chair"][..]),
        ("a small kitchen", &["kitchen_cabinet"][..]),
    ] {
        for seed in 0..3 {
            let request = GuideRequest {
                prompt: prompt.into(),
                seed,
                size: 64,
                ..Default::default()
            };
            let layout = source.compose(&request).unwrap();
            for c in must {
                assert!(
                    layout.objects.iter().any(|o| o.category == *c),
                    "{prompt} / {seed}: no {c}"
                );
            }
            if prompt.contains("two nightstands") {
                assert_eq!(layout.objects.iter().filter(|o| o.category == "nightstand").count(), 2);
            }
            // Nothing overlaps except a child and its parent, and rugs under things.
            let boxes: Vec<_> = layout
                .objects
                .iter()
                .map(|o| {
                    let e = glam::Vec3::from(source.library.record(&o.asset_id).unwrap().extent_m);
                    imaginarium_shared::geometry::Obb::new(
                        o.translation + o.rotation * glam::Vec3::new(0.0, 0.0, 0.5 * e.z),
                        0.5 * e,
                        o.rotation,
                    )
                })
                .collect();
            for i in 0..boxes.len() {
                for j in i + 1..boxes.len() {
                    let (a, b) = (&layout.objects[i], &layout.objects[j]);
                    let related = a.parent.as_ref() == Some(&b.id)
                        || b.parent.as_ref() == Some(&a.id)
                        || a.category == "rug"
                        || b.category == "rug";
                    if !related {
                        let v = boxes[i].intersection_volume(&boxes[j]);
                        assert!(
                            v < 1e-5,
                            "{prompt}/{seed}: {} ({}) overlaps {} ({}) by {v}",
                            a.id,
                            a.category,
                            b.id,
                            b.category
                        );
                    }
                }
            }
            // Children rest on their parent: the child's bottom is within the parent's height range.
            for o in layout.objects.iter().filter(|o| o.relation == Relation::On) {
                let p = layout
                    .objects
                    .iter()
                    .find(|p| Some(&p.id) == o.parent.as_ref())
                    .unwrap();
                let top = p.translation.z + source.library.record(&p.asset_id).unwrap().extent_m[2];
                assert!(
                    o.translation.z > p.translation.z && o.translation.z <= top + 1e-4,
                    "{} on {}",
                    o.category,
                    p.category
                );
            }
            assert_eq!(layout.scene_graph.edges.len(), layout.objects.len());
            let again = source.compose(&request).unwrap();
            assert_eq!(
                serde_json::to_string(&layout).unwrap(),
                serde_json::to_string(&again).unwrap(),
                "same prompt and seed, same layout"
            );
        }
    }
    let a = composed(&mut source, "a bedroom", 1);
    let b = composed(&mut source, "a bedroom", 2);
    assert_ne!(
        serde_json::to_string(&a.objects).unwrap(),
        serde_json::to_string(&b.objects).unwrap()
    );
}

#[test]
fn observation_holds_only_what_perception_could_give() {
    let (_tmp, cat) = catalog();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let guide = source
        .draw(&GuideRequest {
            prompt: "a living room".into(),
            seed: 4,
            size: 128,
            ..Default::default()
        })
        .unwrap();
    let o = &guide.observation;
    o.validate().unwrap();
    let truth = guide.truth.unwrap();
    // Labels are categories and room surfaces, never asset ids.
    for label in o.labels.values() {
        assert!(
            !source.library.records.iter().any(|r| &r.meta.id == label),
            "label {label} is an asset id"
        );
    }
    // Every visible instance is labelled with its true category.
    for (i, obj) in truth.objects.iter().enumerate() {
        assert_eq!(o.labels[&(i as u32 + 1)], obj.category);
    }
    assert!(o.instances.contains(&imaginarium_workers::scene::FLOOR_ID));
    assert!(o.depth.iter().any(|&d| d > 0.5));
    // The type itself has no room for poses or asset ids: a field added to it would fail here.
    let imaginarium_workers::guide::Observation {
        width: _,
        height: _,
        rgba: _,
        intrinsics: _,
        depth: _,
        instances: _,
        labels: _,
        relation_hints,
        provenance: _,
    } = o.clone();
    assert!(
        relation_hints.is_empty(),
        "a procedural guide has no perception to hint with"
    );
    // Bad inputs are named.
    let mut bad = o.clone();
    bad.depth.pop();
    assert!(bad.validate().unwrap_err().to_string().contains("depth map"));
    let mut bad = o.clone();
    bad.labels.remove(&1);
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("mask id 1 has no label")
    );
}

#[test]
fn image_guides_round_trip_and_say_what_is_missing() {
    use imaginarium_workers::guide::DepthSource;
    use imaginarium_workers::guide::image::{DepthKind, ImageGuideFiles, load_observation};
    use imaginarium_workers::guide::noise::{PerceptionNoise, apply};
    let (tmp, cat) = catalog();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let o = source
        .draw(&GuideRequest {
            prompt: "a dining room".into(),
            seed: 2,
            size: 96,
            ..Default::default()
        })
        .unwrap()
        .observation;
    let dir = tmp.path().join("guide");
    std::fs::create_dir_all(&dir).unwrap();
    imaginarium_workers::output::write_observation(&dir, &o).unwrap();
    let files = ImageGuideFiles {
        image: dir.join("guide.png"),
        depth: Some(dir.join("guide_depth.png")),
        instances: Some(dir.join("guide_instances.png")),
        labels: Some(dir.join("guide_labels.json")),
        fov_deg: None,
        max_pixels: 0,
        ..Default::default()
    };
    let back = load_observation(&files).unwrap();
    assert_eq!(back.instances, o.instances);
    assert_eq!(back.labels, o.labels);
    assert!(
        back.depth
            .iter()
            .zip(&o.depth)
            .all(|(a, b)| (a - b).abs() <= 0.0005 + 1e-6),
        "millimetre depth"
    );
    assert!((back.intrinsics.fx - o.intrinsics.fx).abs() < 1e-3);
    let err = load_observation(&ImageGuideFiles {
        depth: None,
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("--depth"), "{err}");
    let err = load_observation(&ImageGuideFiles {
        labels: None,
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("--labels"), "{err}");
    // A depth map of another size.
    let small = image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(10, 10, image::Luma([1000u16]));
    small.save(dir.join("small_depth.png")).unwrap();
    let err = load_observation(&ImageGuideFiles {
        depth: Some(dir.join("small_depth.png")),
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("10×10") && err.contains("96×96"), "{err}");
    // An 8-bit mask reads as the ids it stores (it was read × 257: "mask id 51657 has no label").
    let small: std::collections::BTreeMap<u32, u8> = o
        .labels
        .keys()
        .enumerate()
        .map(|(k, &id)| (id, 200 + k as u8))
        .collect();
    let ids8 = image::GrayImage::from_raw(
        96,
        96,
        o.instances.iter().map(|i| small.get(i).copied().unwrap_or(0)).collect(),
    )
    .unwrap();
    ids8.save(dir.join("ids8.png")).unwrap();
    let mut labels8: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("guide_labels.json")).unwrap()).unwrap();
    labels8["labels"] = o
        .labels
        .iter()
        .map(|(id, c)| (small[id].to_string(), serde_json::json!(c)))
        .collect();
    std::fs::write(dir.join("labels8.json"), labels8.to_string()).unwrap();
    let back8 = load_observation(&ImageGuideFiles {
        instances: Some(dir.join("ids8.png")),
        labels: Some(dir.join("labels8.json")),
        ..files.clone()
    })
    .unwrap();
    let expected: Vec<u32> = o
        .instances
        .iter()
        .map(|i| small.get(i).map_or(0, |&v| u32::from(v)))
        .collect();
    assert_eq!(back8.instances, expected);
    assert!(
        back8.labels.keys().all(|&id| (200..=255).contains(&id)),
        "ids above 199 stay as stored"
    );
    // An empty mask is an error, not a scene with no objects.
    image::GrayImage::new(96, 96).save(dir.join("empty.png")).unwrap();
    let err = load_observation(&ImageGuideFiles {
        instances: Some(dir.join("empty.png")),
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("holds no object"), "{err}");
    // A relative depth file: an 8-bit one is read as stored (larger is nearer), and an empty or
    // colour one is refused with what it must be.
    let inverse = image::GrayImage::from_fn(96, 96, |x, _| image::Luma([(x + 1) as u8]));
    inverse.save(dir.join("inverse8.png")).unwrap();
    let relative = |depth: &str| {
        load_observation(&ImageGuideFiles {
            depth: Some(dir.join(depth)),
            depth_kind: DepthKind::Relative,
            ..files.clone()
        })
    };
    let back = relative("inverse8.png").unwrap();
    assert_eq!(back.provenance.depth_source, DepthSource::Relative);
    assert_eq!((back.depth[0], back.depth[95], back.depth[96]), (1.0, 96.0, 1.0));
    let err = relative("empty.png").unwrap_err().to_string();
    assert!(err.contains("holds no answer"), "{err}");
    let err = relative("guide.png").unwrap_err().to_string();
    assert!(err.contains("8- or 16-bit grey PNG of inverse depth"), "{err}");
    // A guide over the pixel cap is refused from its header.
    let err = load_observation(&ImageGuideFiles {
        max_pixels: 96 * 95,
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("more than the limit of 9120 pixels"), "{err}");
    // Intrinsics off the image.
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("guide_labels.json")).unwrap()).unwrap();
    let mut far = labels.clone();
    far["intrinsics"]["cx"] = serde_json::json!(1e9);
    std::fs::write(dir.join("far.json"), far.to_string()).unwrap();
    let err = load_observation(&ImageGuideFiles {
        labels: Some(dir.join("far.json")),
        ..files.clone()
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("outside the 96×96 image"), "{err}");
    // Noise changes depth and masks but keeps the observation valid.
    let noisy = apply(&o, &PerceptionNoise::default(), &Default::default(), 1);
    noisy.validate().unwrap();
    assert_ne!(noisy.depth, o.depth);
    assert!(noisy.labels.len() <= o.labels.len());
}

/// The built-in library written under `dir` with each `asset.json` edited by `edit`, ingested, and
/// a composer over it.
fn builtin_library_renamed(dir: &std::path::Path, edit: impl Fn(&mut serde_json::Value)) -> ProceduralGuide {
    let library = dir.join("lib");
    imaginarium_indexer::library::write_library(&library).unwrap();
    for entry in std::fs::read_dir(&library).unwrap().flatten() {
        let meta = entry.path().join("asset.json");
        let mut asset: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
        edit(&mut asset);
        std::fs::write(&meta, serde_json::to_vec(&asset).unwrap()).unwrap();
    }
    let catalog = dir.join("cat");
    let report = imaginarium_indexer::ingest::ingest(&library, &catalog, &Default::default()).unwrap();
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    ProceduralGuide::new(&catalog).unwrap()
}

/// The layout `source` composes for `prompt` and `seed`, at the small size these tests render.
fn composed(source: &mut ProceduralGuide, prompt: &str, seed: u64) -> imaginarium_shared::layout::Layout {
    source
        .compose(&GuideRequest {
            prompt: prompt.into(),
            seed,
            size: 64,
            ..Default::default()
        })
        .unwrap()
}

/// The category of the object `o` stands on or in, if any.
fn parent_category(
    layout: &imaginarium_shared::layout::Layout,
    o: &imaginarium_shared::layout::PlacedObject,
) -> Option<String> {
    let parent = o.parent.as_deref()?;
    layout
        .objects
        .iter()
        .find(|p| p.id == parent)
        .map(|p| p.category.clone())
}

/// A library whose category names are not the built-in ones: the prompt is read in its words
/// (its `chair` is a chair, its alias `workbench` a desk), and a desk named in a bedroom prompt
/// stands against a wall, as desks do in the rooms that plan one, where a wall is free.
#[test]
fn prompts_are_read_in_the_librarys_own_words() {
    let tmp = tempfile::tempdir().unwrap();
    let mut source = builtin_library_renamed(tmp.path(), |asset| match asset["category"].as_str().unwrap() {
        "office_chair" | "dining_chair" => asset["category"] = "chair".into(),
        "desk" => asset["aliases"] = serde_json::json!(["workbench"]),
        _ => {}
    });
    let mut against_a_wall = 0;
    for seed in 0..4 {
        let layout = composed(
            &mut source,
            "a bedroom with a bed, a wardrobe, a workbench and two chairs",
            seed,
        );
        let of = |category: &str| layout.objects.iter().filter(|o| o.category == category).count();
        assert_eq!(of("chair"), 2, "seed {seed}: {:?}", layout.objects);
        assert_eq!(of("desk"), 1, "seed {seed}");
        let desk = layout.objects.iter().find(|o| o.category == "desk").unwrap();
        against_a_wall += usize::from(layout.scene_graph.against_wall.iter().any(|(id, _)| *id == desk.id));
    }
    // Against a wall where one is free; anywhere free when the bed, wardrobe and dresser took them.
    assert!(
        against_a_wall >= 2,
        "the desk stood against a wall in {against_a_wall} of 4 rooms"
    );
}

/// A library that names the plan's furniture otherwise (`bedside_table`, `bookcase`): rooms are
/// still composed from their plans — bedside tables beside the bed with lamps on them, bookcases
/// against the walls with books inside — in the library's own categories.
#[test]
fn room_plans_are_composed_from_a_librarys_own_categories() {
    let tmp = tempfile::tempdir().unwrap();
    let mut source = builtin_library_renamed(tmp.path(), |asset| match asset["category"].as_str().unwrap() {
        "nightstand" => asset["category"] = "bedside_table".into(),
        "bookshelf" => asset["category"] = "bookcase".into(),
        _ => {}
    });
    let (mut lamps_on_bedside_tables, mut books_in_bookcases) = (0, 0);
    for seed in 0..3 {
        let bedroom = composed(&mut source, "a bedroom", seed);
        let of = |layout: &imaginarium_shared::layout::Layout, c: &str| {
            layout.objects.iter().filter(|o| o.category == c).count()
        };
        assert!(of(&bedroom, "bedside_table") >= 1, "seed {seed}: {:?}", bedroom.objects);
        assert_eq!(of(&bedroom, "nightstand"), 0);
        lamps_on_bedside_tables += bedroom
            .objects
            .iter()
            .filter(|o| o.category == "table_lamp" && parent_category(&bedroom, o).as_deref() == Some("bedside_table"))
            .count();
        let office = composed(&mut source, "an office", seed);
        assert!(of(&office, "bookcase") >= 1, "seed {seed}: {:?}", office.objects);
        books_in_bookcases += office
            .objects
            .iter()
            .filter(|o| {
                o.category == "book"
                    && o.relation == imaginarium_shared::layout::Relation::Inside
                    && parent_category(&office, o).as_deref() == Some("bookcase")
            })
            .count();
    }
    assert!(
        lamps_on_bedside_tables >= 2,
        "{lamps_on_bedside_tables} lamps on bedside tables in 3 bedrooms"
    );
    assert!(
        books_in_bookcases >= 3,
        "{books_in_bookcases} books in bookcases in 3 offices"
    );
}

/// A library whose names no built-in word reads (`king_bed`, `side_cabinet`, `clothes_closet`):
/// each part of the bedroom's plan goes to the library's category of its retrieval class and
/// placement nearest its size, so the bed stands against a wall with a side cabinet beside it
/// holding a lamp, the closet against a wall — and "a bed" in a prompt is the king bed.
#[test]
fn rooms_are_cast_from_categories_no_builtin_word_names() {
    let tmp = tempfile::tempdir().unwrap();
    let mut source = builtin_library_renamed(tmp.path(), |asset| {
        let renamed = match asset["category"].as_str().unwrap() {
            "bed" => "king_bed",
            "nightstand" => "side_cabinet",
            "wardrobe" => "clothes_closet",
            _ => return,
        };
        asset["category"] = renamed.into();
    });
    let (mut lamps_on_side_cabinets, mut closets_against_a_wall) = (0, 0);
    for seed in 0..3 {
        let bedroom = composed(&mut source, "a bedroom with a bed", seed);
        let of = |c: &str| bedroom.objects.iter().filter(|o| o.category == c).count();
        assert_eq!(of("king_bed"), 1, "seed {seed}: {:?}", bedroom.objects);
        assert!(of("side_cabinet") >= 1, "seed {seed}: {:?}", bedroom.objects);
        assert_eq!(of("clothes_closet"), 1, "seed {seed}: {:?}", bedroom.objects);
        let bed = bedroom.objects.iter().find(|o| o.category == "king_bed").unwrap();
        let against = |id: &str| bedroom.scene_graph.against_wall.iter().any(|(a, _)| a == id);
        assert!(against(&bed.id), "seed {seed}: the bed is not against a wall");
        let closet = bedroom.objects.iter().find(|o| o.category == "clothes_closet").unwrap();
        closets_against_a_wall += usize::from(against(&closet.id));
        let side_cabinets: Vec<&str> = bedroom
            .objects
            .iter()
            .filter(|o| o.category == "side_cabinet")
            .map(|o| o.id.as_str())
            .collect();
        lamps_on_side_cabinets += bedroom
            .objects
            .iter()
            .filter(|o| o.category == "table_lamp" && o.parent.as_deref().is_some_and(|p| side_cabinets.contains(&p)))
            .count();
    }
    assert!(
        closets_against_a_wall >= 2,
        "{closets_against_a_wall} of 3 closets against a wall"
    );
    assert!(
        lamps_on_side_cabinets >= 2,
        "{lamps_on_side_cabinets} lamps on side cabinets in 3 bedrooms"
    );
}

/// A library with pieces no part of any room's plan casts: its `bowl` (tableware, as mugs are)
/// joins the rooms that plan a mug, now and then, on the surfaces mugs stand on there; its
/// `trophy`, of a class no plan holds, only the rooms a prompt puts it in.
#[test]
fn pieces_no_plan_casts_join_the_rooms_with_a_part_like_them() {
    let tmp = tempfile::tempdir().unwrap();
    let mut source = builtin_library_renamed(tmp.path(), |asset| match asset["id"].as_str().unwrap() {
        "mug_03" => asset["category"] = "bowl".into(),
        "vase_03" => {
            asset["category"] = "trophy".into();
            asset["retrieval_class"] = "trophy".into();
        }
        _ => {}
    });
    // Where mugs go in each room's plan.
    let rooms = [
        ("a living room", &["coffee_table"][..]),
        ("a dining room", &["dining_table"][..]),
        ("an office", &["desk"][..]),
        ("a kitchen", &["kitchen_cabinet", "round_table"][..]),
    ];
    let (mut with_a_bowl, mut rooms_with_a_mug) = (0, 0);
    for seed in 0..6 {
        for (prompt, surfaces) in rooms {
            let layout = composed(&mut source, prompt, seed);
            rooms_with_a_mug += 1;
            let bowls: Vec<_> = layout.objects.iter().filter(|o| o.category == "bowl").collect();
            assert!(bowls.len() <= 1, "seed {seed}, {prompt}: {bowls:?}");
            for bowl in &bowls {
                let on = parent_category(&layout, bowl);
                assert!(
                    bowl.relation == imaginarium_shared::layout::Relation::On
                        && on.as_deref().is_some_and(|c| surfaces.contains(&c)),
                    "seed {seed}, {prompt}: a bowl on {on:?}"
                );
            }
            with_a_bowl += bowls.len();
            assert!(
                layout.objects.iter().all(|o| o.category != "trophy"),
                "seed {seed}, {prompt}"
            );
        }
        let bedroom = composed(&mut source, "a bedroom", seed);
        assert!(
            bedroom.objects.iter().all(|o| o.category != "bowl"),
            "seed {seed}: a bowl in a bedroom, which plans no mug"
        );
        let asked = composed(&mut source, "a living room with a trophy", seed);
        assert_eq!(
            asked.objects.iter().filter(|o| o.category == "trophy").count(),
            1,
            "seed {seed}: {:?}",
            asked.objects
        );
    }
    // Now and then: in some rooms that plan a mug, not in all.
    assert!(
        (3..rooms_with_a_mug - 3).contains(&with_a_bowl),
        "a bowl in {with_a_bowl} of {rooms_with_a_mug} rooms"
    );
}
