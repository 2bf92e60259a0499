//! The pipeline under perception errors: a known depth-scale error is found and undone (before the
//! fit from the heights, after it from the fitted sizes), scores stay
//! above a floor under the `realistic` error model, a mask holding two chairs becomes two chairs,
//! and guides without objects or with depth in the wrong unit come back with the reason recorded.

use imaginarium_tests::fixtures;

use imaginarium_workers::evaluate::{MIN_VISIBLE_PIXELS, ObjectScore, auc, score_layout};
use imaginarium_workers::guide::DepthSource;
use imaginarium_workers::guide::GuideRequest;
use imaginarium_workers::guide::perception::{PerceptionLevel, PerceptionModel, Vocabulary, perturb};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::pipeline::Pipeline;
use imaginarium_workers::reconstruct::{ReconstructOptions, SceneScale, scene_scale};

/// The procedural guide of `prompt` and `seed` at 384², the size every test here reads.
fn guide(source: &mut ProceduralGuide, prompt: &str, seed: u64) -> imaginarium_workers::guide::Guide {
    source
        .draw(&GuideRequest {
            prompt: prompt.into(),
            seed,
            size: 384,
            ..Default::default()
        })
        .unwrap()
}

#[test]
fn the_pipeline_survives_realistic_perception() {
    let (cat, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut pipeline = Pipeline::open(&cat, &index).unwrap();
    let mut source = ProceduralGuide::new(&cat).unwrap();

    // A depth map 8 % too deep everywhere: the assets' real heights say by how much.
    let g = guide(&mut source, "a living room", 3);
    let mut deep = g.observation.clone();
    deep.depth.iter_mut().for_each(|d| *d *= 1.08);
    let (layout, _) = pipeline.run(&deep, 3, "scaled").unwrap();
    let c = layout.provenance.depth_correction.expect("a depth correction");
    assert!((c.scale / 1.08 - 1.0).abs() < 0.01, "{c:?}");
    assert!(c.objects >= 3);
    // Exact depth needs none.
    let (exact, choices) = pipeline.run(&g.observation, 3, "exact").unwrap();
    assert_eq!(exact.provenance.depth_correction, None);
    // The scale left after the fit: the exact layout blown up 6 % (objects, room and camera, so
    // its image is unchanged) is found too large by about that from the fitted sizes, and shrunk
    // back to where it was.
    let mut blown = exact.clone();
    scene_scale::rescale(&mut blown, 1.0 / 1.06);
    // Blown up whole, it projects as the exact layout does, so the masks' evidence would add
    // nothing (`reconstruct::silhouette` has its own tests): the fitted sizes alone vote.
    let no_masks = |_: &_, _: &_| None;
    let votes = scene_scale::votes(&blown, &choices, pipeline.index(), no_masks);
    let metric = scene_scale::Calibration::for_depth(DepthSource::File);
    assert!(votes.len() >= metric.min_votes, "{votes:?}");
    let factor = scene_scale::estimate(&votes, metric).expect("a factor");
    assert!((factor / 1.06 - 1.0).abs() < 0.015, "{factor}");
    scene_scale::rescale(&mut blown, factor);
    for (back, was) in blown.objects.iter().zip(&exact.objects) {
        assert!(back.translation.distance(was.translation) < 0.05, "{back:?} vs {was:?}");
    }
    // The exact layout itself is left as it is, also by the pipeline with the option on.
    assert_eq!(
        scene_scale::estimate(
            &scene_scale::votes(&exact, &choices, pipeline.index(), no_masks),
            metric
        ),
        None
    );
    let defaults = *pipeline.options();
    pipeline.set_options(ReconstructOptions {
        scene_scale: SceneScale::On,
        ..defaults
    });
    let (kept, _) = pipeline.run(&g.observation, 3, "exact").unwrap();
    assert_eq!(
        (&kept.objects, &kept.room, &kept.camera),
        (&exact.objects, &exact.room, &exact.camera)
    );
    pipeline.set_options(defaults);

    // The realistic error model over a few scenes: a floor under each score.
    let vocabulary = Vocabulary::from_records(&pipeline.index().assets);
    let model = PerceptionModel::level(PerceptionLevel::Realistic);
    let mut scores: Vec<ObjectScore> = Vec::new();
    for (prompt, seed) in [
        ("a cozy bedroom", 1),
        ("a dining room", 2),
        ("a living room", 3),
        ("a home office", 4),
    ] {
        let g = guide(&mut source, prompt, seed);
        let truth = g.truth.as_ref().unwrap();
        let seen = perturb(&g.observation, &model, &vocabulary, seed);
        assert_eq!(
            (g.observation.provenance.depth_source, seen.provenance.depth_source),
            (DepthSource::Rendered, DepthSource::Estimated),
            "perturbed depth is no longer the scene's own"
        );
        let (layout, _) = pipeline.run(&seen, seed, "realistic").unwrap();
        let pixels = g.observation.pixel_counts(truth.objects.len() + 1);
        let symmetry = |id: &str| source.library.record(id).map(|r| r.symmetry()).unwrap_or_default();
        scores.extend(score_layout(
            truth,
            &layout,
            |i| pixels[i + 1] >= 3 * MIN_VISIBLE_PIXELS,
            symmetry,
        ));
    }
    let n = scores.len() as f64;
    assert!(n >= 30.0, "only {n} objects");
    let recovered = scores.iter().filter(|s| s.recovered).count() as f64 / n;
    let rotation = auc(&scores.iter().map(|s| s.rotation_error).collect::<Vec<_>>(), 60.0);
    let translation = auc(&scores.iter().map(|s| s.translation_error).collect::<Vec<_>>(), 0.5);
    eprintln!("realistic: recovery {recovered}, rotation {rotation}, translation {translation} over {n} objects");
    assert!(recovered >= 0.85, "recovery {recovered}");
    assert!(rotation >= 0.6, "rotation AUC@60° {rotation}");
    // Far below the 85 % target (see docs/perception.md): a floor, so it cannot get worse
    // unseen. 0.62 before session 35 grew masks over their unlabelled rim, 0.32 since: in two of
    // these four scenes (the bedroom and the dining room) the whole masks make three objects'
    // heights agree on a depth scale that is wrong (docs/benchmarks.md, session 35), while over 50
    // scenes at 512² on four seed sets the growth gains 0.6–1.5 points.
    assert!(translation >= 0.30, "translation AUC@0.5 m {translation}");

    merged_chairs_are_split(pipeline.index());

    // No object masks: a layout of the room that says why it is empty.
    let mut bare = g.observation.clone();
    let surfaces: Vec<u32> = bare
        .labels
        .iter()
        .filter(|(_, l)| matches!(l.as_str(), "floor" | "wall" | "ceiling"))
        .map(|(id, _)| *id)
        .collect();
    bare.instances
        .iter_mut()
        .filter(|i| !surfaces.contains(i))
        .for_each(|i| *i = 0);
    bare.labels.retain(|id, _| surfaces.contains(id));
    let (layout, _) = pipeline.run(&bare, 3, "bare").unwrap();
    assert!(layout.objects.is_empty());
    assert!(
        layout
            .provenance
            .violations
            .iter()
            .any(|v| v.contains("no object in the guide")),
        "{:?}",
        layout.provenance.violations
    );
    // Millimetres read as metres: the scale correction cannot be trusted that far, the camera
    // height gives it away.
    let mut millimetres = g.observation.clone();
    millimetres.depth.iter_mut().for_each(|d| *d *= 1000.0);
    let (layout, _) = pipeline.run(&millimetres, 3, "mm").unwrap();
    let noted = layout
        .provenance
        .violations
        .iter()
        .any(|v| v.contains("is the depth in metres"));
    let corrected = layout
        .provenance
        .depth_correction
        .as_ref()
        .is_some_and(|c| (c.scale / 1000.0 - 1.0).abs() < 0.05);
    assert!(
        noted || corrected,
        "{:?} {:?}",
        layout.provenance.violations,
        layout.provenance.depth_correction
    );
}

/// A relative model's answer — inverse depth under a scale and shift nobody knows — made metric
/// from the room's right angles and the objects' heights: the layout lands where the exact
/// depth's does, up to the scale the heights can tell.
#[test]
fn a_relative_depth_answer_gives_the_metric_layout() {
    let (cat, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let pipeline = Pipeline::open(&cat, &index).unwrap();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    for (prompt, seed, scale, shift) in [("a living room", 3, 7.0, 0.3), ("a cozy bedroom", 1, 0.8, -0.15)] {
        let g = guide(&mut source, prompt, seed);
        let mut relative = g.observation.clone();
        let inverse: Vec<f32> = relative.depth.iter().filter(|d| **d > 0.0).map(|d| 1.0 / d).collect();
        let centre = inverse.iter().sum::<f32>() / inverse.len() as f32;
        for d in relative.depth.iter_mut().filter(|d| **d > 0.0) {
            *d = scale / *d + shift * scale * centre;
        }
        relative.provenance.depth_source = DepthSource::Relative;
        let (exact, _) = pipeline.run(&g.observation, seed, "exact").unwrap();
        let (layout, _) = pipeline.run(&relative, seed, "relative").unwrap();
        assert!(
            layout
                .provenance
                .violations
                .iter()
                .any(|v| v.contains("relative depth made metric") && v.contains("objects' heights")),
            "{:?}",
            layout.provenance.violations
        );
        let height = layout.camera.pose.position.z / exact.camera.pose.position.z;
        eprintln!("{prompt}: camera height {height} of the exact layout's");
        assert!(
            (height - 1.0).abs() < 0.03,
            "{prompt}: camera height {height} of the exact layout's"
        );
        let mut offsets: Vec<f32> = layout
            .objects
            .iter()
            .filter_map(|o| {
                let e = exact.objects.iter().find(|e| e.id == o.id)?;
                Some(o.translation.distance(e.translation))
            })
            .collect();
        assert!(offsets.len() + 1 >= exact.objects.len(), "{prompt}: objects lost");
        offsets.sort_by(f32::total_cmp);
        let median = offsets[offsets.len() / 2];
        eprintln!("{prompt}: objects {median} m from the exact layout's (median)");
        assert!(
            median < 0.12,
            "{prompt}: objects {median} m from the exact layout's (median)"
        );
    }
}

/// A depth map bent by a smooth factor (3 % at most, turning about once across the image, as a
/// depth model's low-frequency error does): the room's floor, walls and ceiling show the warp, and
/// dividing it out leaves the objects' pixels at their true depth up to one constant factor (the
/// depth's scale, which the assets' heights tell next). Exact depth shows no warp.
#[test]
fn a_smooth_depth_warp_is_measured_on_the_room_and_taken_out() {
    use imaginarium_workers::analysis::{PlacementPriors, analyse, measure_warp};
    let (cat, _) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let priors = PlacementPriors::new();
    for (prompt, seed) in [("a living room", 3), ("a cozy bedroom", 1)] {
        let g = guide(&mut source, prompt, seed);
        let exact = &g.observation;
        let (w, h) = (exact.width as usize, exact.height as usize);
        let truth = |i: usize| {
            let (u, v) = ((i % w) as f32 / w as f32, (i / w) as f32 / h as f32);
            1.0 + 0.03 * (std::f32::consts::TAU * (0.6 * u - 0.5 * v) + 0.7).cos()
        };
        assert!(
            measure_warp(exact, &analyse(exact, &priors, seed).unwrap()).is_none(),
            "{prompt}"
        );
        let mut warped = exact.clone();
        for (i, d) in warped.depth.iter_mut().enumerate() {
            *d *= truth(i);
        }
        let warp = measure_warp(&warped, &analyse(&warped, &priors, seed).unwrap()).expect("a warp");
        let straightened = warp.apply(&warped);
        // The depth left over at object pixels, relative to the truth, before and after.
        let spread = |o: &imaginarium_workers::guide::Observation| {
            let mut r: Vec<f32> = (0..w * h)
                .filter(|&i| {
                    exact.depth[i] > 0.0
                        && exact.instances[i] != 0
                        && !imaginarium_workers::guide::is_room_surface(&exact.labels[&exact.instances[i]])
                })
                .map(|i| (o.depth[i] / exact.depth[i]).ln())
                .collect();
            r.sort_by(f32::total_cmp);
            let at = |q: f32| r[((r.len() - 1) as f32 * q) as usize];
            at(0.95) - at(0.05)
        };
        let (before, after) = (spread(&warped), spread(&straightened));
        eprintln!("{prompt}: object depth spread {before:.4} warped, {after:.4} straightened");
        assert!(after < 0.35 * before, "{prompt}: {before} → {after}");
    }
}

/// Four dining chairs around a table: the truth gives them one asset. Each reconstructed alone
/// under realistic perception errors they may not agree; as a group they share one asset and
/// one scale, recorded in the scene graph.
#[test]
fn four_chairs_around_a_table_share_one_asset_and_scale() {
    let (cat, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut pipeline = Pipeline::open(&cat, &index).unwrap();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let vocabulary = Vocabulary::from_records(&pipeline.index().assets);
    let model = PerceptionModel::level(PerceptionLevel::Realistic);
    // The first dining room (by seed) whose four chairs all show.
    let (seed, g) = (0..40u64)
        .map(|seed| (seed, guide(&mut source, "a dining room", seed)))
        .find(|(_, g)| {
            let truth = g.truth.as_ref().unwrap();
            let pixels = g.observation.pixel_counts(truth.objects.len() + 1);
            let chairs: Vec<usize> = (0..truth.objects.len())
                .filter(|&i| truth.objects[i].category == "dining_chair")
                .collect();
            chairs.len() == 4 && chairs.iter().all(|&i| pixels[i + 1] >= 3 * MIN_VISIBLE_PIXELS)
        })
        .expect("a dining room with four visible chairs");
    let truth = g.truth.as_ref().unwrap();
    let chair_asset = truth
        .objects
        .iter()
        .find(|o| o.category == "dining_chair")
        .unwrap()
        .asset_id
        .clone();
    let chairs: Vec<String> = (0..truth.objects.len())
        .filter(|&i| truth.objects[i].category == "dining_chair")
        .map(|i| imaginarium_workers::reconstruct::object_id(i as u32 + 1))
        .collect();
    for (what, observation) in [
        ("exact", g.observation.clone()),
        ("realistic", perturb(&g.observation, &model, &vocabulary, seed)),
    ] {
        let (layout, _) = pipeline.run(&observation, seed, what).unwrap();
        let group = layout
            .scene_graph
            .groups
            .iter()
            .find(|gr| gr.members.iter().any(|m| chairs.contains(m)))
            .unwrap_or_else(|| panic!("{what}: no group of chairs in {:?}", layout.scene_graph.groups));
        assert_eq!(
            group.asset_id, chair_asset,
            "{what}: the group's asset is the true chair"
        );
        let placed_chairs: Vec<_> = layout.objects.iter().filter(|o| chairs.contains(&o.id)).collect();
        assert!(
            placed_chairs.len() >= 3,
            "{what}: {} chairs placed",
            placed_chairs.len()
        );
        for o in &placed_chairs {
            assert!(
                group.members.contains(&o.id),
                "{what}: {} is outside the group {:?}",
                o.id,
                group.members
            );
            assert_eq!(o.asset_id, chair_asset, "{what}: {}", o.id);
            assert_eq!(
                o.scale.to_array(),
                group.scale,
                "{what}: {} has the group's scale",
                o.id
            );
        }
    }
    // Without groups the scene graph has none.
    pipeline.set_options(ReconstructOptions {
        groups: false,
        ..*pipeline.options()
    });
    let (alone, _) = pipeline.run(&g.observation, seed, "alone").unwrap();
    assert!(alone.scene_graph.groups.is_empty());
}

/// One mask holding two dining chairs side by side (a segmenter's merge): two objects come back,
/// each where one chair stands; one chair alone stays one.
fn merged_chairs_are_split(index: &imaginarium_indexer::index::AssetIndex) {
    let chair = index
        .assets
        .iter()
        .find(|a| a.meta.category == "dining_chair")
        .expect("a dining chair in the built-in library");
    // Box-shaped stand-ins of the chair's size, long side along x.
    let size = glam::Vec3::new(
        chair.extent_m[0].max(chair.extent_m[1]),
        chair.extent_m[0].min(chair.extent_m[1]),
        chair.extent_m[2],
    );
    let gap = 0.05;
    let centres = [
        glam::Vec3::new(1.0, 3.0, 0.0),
        glam::Vec3::new(1.0 + size.x + gap, 3.0, 0.0),
    ];
    let surface = |centre: glam::Vec3| -> Vec<glam::Vec3> {
        // The front face and the top of a box of the chair's size, on a 2-cm grid.
        let mut pts = Vec::new();
        let (nx, nz) = ((size.x / 0.02) as i32, (size.z / 0.02) as i32);
        for i in 0..=nx {
            for k in 0..=nz {
                pts.push(centre + glam::Vec3::new(-0.5 * size.x + 0.02 * i as f32, -0.5 * size.y, 0.02 * k as f32));
            }
        }
        pts
    };
    let observed = |points: Vec<glam::Vec3>| {
        let mut obb = imaginarium_shared::geometry::Obb::fit_upright(&points).unwrap();
        let (_, hi) = obb.z_range();
        obb.center.z = 0.5 * hi;
        obb.half_extents.z = 0.5 * hi;
        imaginarium_workers::analysis::ObservedObject {
            instance: 5,
            mask: 5,
            category: "dining_chair".into(),
            obb,
            pixels: points.len(),
            relation: imaginarium_shared::layout::Relation::Floor,
            parent: None,
            wall: None,
            d_vertical: None,
            points,
        }
    };
    let both: Vec<glam::Vec3> = centres.iter().flat_map(|c| surface(*c)).collect();
    let (a, b) = imaginarium_workers::reconstruct::split_merged(&observed(both), chair, index, 77)
        .expect("two chairs in one mask are split");
    assert_eq!((a.instance, b.instance, a.mask, b.mask), (5, 77, 5, 5));
    for (part, centre) in [(&a, centres[0]), (&b, centres[1])] {
        let offset = (part.obb.center - centre).truncate().x.abs();
        assert!(offset < 0.05, "part at {} for a chair at {centre}", part.obb.center);
    }
    assert!(imaginarium_workers::reconstruct::split_merged(&observed(surface(centres[0])), chair, index, 77).is_none());
}
