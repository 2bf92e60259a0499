//! The whole reconstruction on procedural scenes with known layouts: objects come back where they
//! were, deterministically, and bad inputs are named.

use imaginarium_tests::fixtures;

use std::path::PathBuf;

use imaginarium_shared::timings::Stage;
use imaginarium_workers::evaluate::score_layout;
use imaginarium_workers::guide::GuideRequest;
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::pipeline::Pipeline;
use imaginarium_workers::reconstruct::ReconstructOptions;

#[test]
fn procedural_scenes_are_reconstructed_close_to_the_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let (cat, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut pipeline = Pipeline::open(&cat, &index).unwrap();
    let mut library = imaginarium_workers::scene::AssetLibrary::open(&cat).unwrap();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let mut scores = Vec::new();
    let mut box_scores = Vec::new();
    // (true wall furniture against a wall, of which the estimate has against a wall)
    let mut wall_furniture = (0usize, 0usize);
    for (prompt, seed) in [("a cozy bedroom", 1), ("a dining room", 2), ("a living room", 3)] {
        let guide = source
            .draw(&GuideRequest {
                prompt: prompt.into(),
                seed,
                size: 384,
                ..Default::default()
            })
            .unwrap();
        let truth = guide.truth.as_ref().unwrap();
        let started = std::time::Instant::now();
        let (layout, choices) = pipeline.run(&guide.observation, seed, "test").unwrap();
        total_counts_each_stage_once(&layout, prompt, seed, started.elapsed().as_secs_f64() * 1e3);
        assert!(
            layout.provenance.violations.is_empty(),
            "{prompt}: {:?}",
            layout.provenance.violations
        );
        assert_eq!(layout.objects.len(), choices.len());
        // Same observation, seed and index: the same layout.
        let (again, _) = pipeline.run(&guide.observation, seed, "test").unwrap();
        assert_eq!(
            serde_json::to_string(&layout.objects).unwrap(),
            serde_json::to_string(&again.objects).unwrap()
        );
        let pixels = guide.observation.pixel_counts(truth.objects.len() + 1);
        let symmetry = |id: &str| source.library.record(id).map(|r| r.symmetry()).unwrap_or_default();
        scores.extend(score_layout(
            truth,
            &layout,
            |i| pixels[i + 1] >= imaginarium_workers::evaluate::MIN_VISIBLE_PIXELS,
            symmetry,
        ));
        // The same scene with the paper's box translation and scale instead of the depth fit.
        let fitted = *pipeline.options();
        pipeline.set_options(ReconstructOptions {
            depth_fit: false,
            ..fitted
        });
        let (boxed, _) = pipeline.run(&guide.observation, seed, "test").unwrap();
        pipeline.set_options(fitted);
        box_scores.extend(score_layout(
            truth,
            &boxed,
            |i| pixels[i + 1] >= imaginarium_workers::evaluate::MIN_VISIBLE_PIXELS,
            symmetry,
        ));
        // The scene's glTF passes the Khronos glTF-Validator (what Blender and three.js import).
        let glb = tmp.path().join(format!("scene-{seed}.glb"));
        imaginarium_workers::output::write_scene_glb(&glb, &layout, &mut library).unwrap();
        let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        let out = std::process::Command::new("node")
            .arg(repo.join("tests/fixtures/gltf/validate.js"))
            .arg(&glb)
            .env("NODE_PATH", repo.join(".ci/node/node_modules"))
            .output()
            .expect("node (the gltf-validator check; .ci/setup installs the validator)");
        let report = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && report.contains("\"errors\":0") && report.contains("\"warnings\":0"),
            "glTF-Validator on {}: {report}{}",
            glb.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            layout.provenance.stage_timings_ms.contains(Stage::Analysis)
                && layout.provenance.stage_timings_ms.contains(Stage::Retrieval)
        );
        // Wall furniture the truth stands against a wall is against a wall in the estimate too
        // (its seen box may stop short of the wall; its fitted shape does not).
        for (id, _) in &truth.scene_graph.against_wall {
            let i = truth.objects.iter().position(|o| &o.id == id).unwrap();
            let flagged = source
                .library
                .record(&truth.objects[i].asset_id)
                .unwrap()
                .meta
                .align_to_wall;
            if flagged && pixels[i + 1] >= 2000 {
                wall_furniture.0 += 1;
                let est = imaginarium_workers::reconstruct::object_id(i as u32 + 1);
                wall_furniture.1 += usize::from(layout.scene_graph.against_wall.iter().any(|(e, _)| *e == est));
            }
        }
        // Local refinement: what stands against a wall and is flagged align_to_wall faces away from it.
        for (id, w) in &layout.scene_graph.against_wall {
            let o = layout.objects.iter().find(|o| &o.id == id).unwrap();
            if pipeline.index().asset(&o.asset_id).unwrap().meta.align_to_wall {
                let front = o.rotation * glam::Vec3::NEG_Y;
                let n = layout.room.walls[*w].plane.normal;
                assert!(
                    front.dot(n) > 0.999,
                    "{} ({}) faces {front}, wall normal {n}",
                    o.id,
                    o.category
                );
            }
        }
    }
    assert!(
        wall_furniture.0 >= 5 && wall_furniture.1 == wall_furniture.0,
        "wall furniture against a wall: {} of {} found",
        wall_furniture.1,
        wall_furniture.0
    );
    let n = scores.len() as f32;
    assert!(n >= 20.0, "only {n} visible objects");
    let recovered = scores.iter().filter(|s| s.recovered).count() as f32 / n;
    let category = scores.iter().filter(|s| s.category_ok).count() as f32 / n;
    let mut trans: Vec<f32> = scores.iter().map(|s| s.translation_error).collect();
    let mut rot: Vec<f32> = scores.iter().map(|s| s.rotation_error).collect();
    trans.sort_by(f32::total_cmp);
    rot.sort_by(f32::total_cmp);
    assert!(recovered >= 0.95, "recovery {recovered}");
    assert!(category >= 0.85, "category {category}");
    assert!(
        trans[trans.len() / 2] < 0.1,
        "median translation error {} m",
        trans[trans.len() / 2]
    );
    assert!(
        rot[rot.len() / 2] < 15.0,
        "median rotation error {}°",
        rot[rot.len() / 2]
    );
    // Fitting the retrieved assets to the depth beats placing them by the boxes of what was seen.
    let mean_auc = |s: &[imaginarium_workers::evaluate::ObjectScore]| {
        imaginarium_workers::evaluate::auc(&s.iter().map(|s| s.translation_error).collect::<Vec<_>>(), 0.5)
    };
    let (fitted, boxed) = (mean_auc(&scores), mean_auc(&box_scores));
    assert!(
        fitted > boxed + 0.02,
        "translation AUC@0.5 m: depth fit {fitted}, box {boxed}"
    );
}

#[test]
fn bad_observations_get_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = fixtures::builtin_catalog(tmp.path());
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let o = source
        .draw(&GuideRequest {
            prompt: "an office".into(),
            seed: 5,
            size: 96,
            ..Default::default()
        })
        .unwrap()
        .observation;
    let priors = Default::default();
    let mut wrong_depth = o.clone();
    wrong_depth.depth.truncate(10);
    let e = imaginarium_workers::analysis::analyse(&wrong_depth, &priors, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("depth map has 10 values") && e.contains("96×96"), "{e}");
    let mut empty = o.clone();
    empty.width = 0;
    assert!(
        imaginarium_workers::analysis::analyse(&empty, &priors, 0)
            .unwrap_err()
            .to_string()
            .contains("empty")
    );
    let mut no_k = o.clone();
    no_k.intrinsics.fx = 0.0;
    assert!(
        imaginarium_workers::analysis::analyse(&no_k, &priors, 0)
            .unwrap_err()
            .to_string()
            .contains("intrinsics")
    );
    let mut unlabeled = o.clone();
    unlabeled.labels.clear();
    assert!(
        imaginarium_workers::analysis::analyse(&unlabeled, &priors, 0)
            .unwrap_err()
            .to_string()
            .contains("has no label")
    );
    let analyse_err = |o: &imaginarium_workers::guide::Observation| {
        imaginarium_workers::analysis::analyse(o, &priors, 0)
            .unwrap_err()
            .to_string()
    };
    let mut zeros = o.clone();
    zeros.depth.iter_mut().for_each(|d| *d = 0.0);
    let e = analyse_err(&zeros);
    assert!(e.contains("depth at only 0 of 9216 pixels"), "{e}");
    let mut constant = o.clone();
    constant.depth.iter_mut().for_each(|d| *d = 2.5);
    let e = analyse_err(&constant);
    assert!(e.contains("depth map is flat") && e.contains("2.500 m"), "{e}");
    // One mask over the whole image: nothing is floor.
    let mut whole = o.clone();
    whole.instances.iter_mut().for_each(|i| *i = 1);
    let e = analyse_err(&whole);
    assert!(e.contains("no floor plane"), "{e}");
    // No object masks at all: the room is found and no object (the reconstruction says so in the
    // provenance, see tests/perception.rs).
    let mut no_objects = o.clone();
    no_objects.instances.iter_mut().for_each(|i| *i = 0);
    let a = imaginarium_workers::analysis::analyse(&no_objects, &priors, 0).unwrap();
    assert!(a.objects.is_empty());
}

/// A dataset row's time counts each stage once: never more than the run took (summing
/// reconstruction's parts with its total would nearly double it), never less than reconstruction.
fn total_counts_each_stage_once(layout: &imaginarium_shared::layout::Layout, prompt: &str, seed: u64, wall_ms: f64) {
    let job = imaginarium_shared::job::Job {
        version: imaginarium_shared::job::JOB_SCHEMA_VERSION,
        job_id: "test".into(),
        spec: imaginarium_shared::job::JobSpec::Generate {
            prompt: Some(prompt.into()),
            guide_image: None,
        },
        seed,
        options: Default::default(),
        output: "scenes".into(),
    };
    let (row, _) = imaginarium_shared::dataset::rows_for_scene(&job, "scenes/test", layout);
    assert!(
        f64::from(row.total_ms) <= wall_ms + 1.0,
        "{} ms counted in {wall_ms:.1} ms",
        row.total_ms
    );
    assert!(f64::from(row.total_ms) + 0.01 >= layout.provenance.stage_timings_ms.ms(Stage::ReconstructTotal));
}
