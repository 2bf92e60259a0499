//! The perception models through ONNX Runtime, on small models in the real export layouts that
//! `tests/fixtures/onnx/make_perception_models.py` writes (no real weights can be had here): a
//! depth model whose answer is known by hand, a YOLO-seg model that has memorised a mask, and both
//! memorising one procedural guide — with which the `models` perception, given the picture alone,
//! must hand the pipeline what the exact files give it (and, as a relative model's answer, a
//! layout near it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use imaginarium_tests::fixtures;
use imaginarium_workers::guide::backends::http::HttpEndpoint;
use imaginarium_workers::guide::backends::http_vlm::HttpVlmConfig;
use imaginarium_workers::guide::backends::onnx_depth::{DepthOutput, OnnxDepth, OnnxDepthConfig};
use imaginarium_workers::guide::backends::onnx_model::ExecutionProvider;
use imaginarium_workers::guide::backends::onnx_segmenter::{OnnxSegmenter, OnnxSegmenterConfig};
use imaginarium_workers::guide::backends::onnx_text::{OnnxTextConfig, TextEncoder};
use imaginarium_workers::guide::backends::{
    DepthBackendConfig, DepthEstimator, LabelsBackendConfig, Picture, SegmentationBackendConfig, Segmenter,
    TextEncoderBackendConfig,
};
use imaginarium_workers::guide::image::{DepthKind, ImageGuideFiles, load_observation};
use imaginarium_workers::guide::models::{
    Instances, ModelPerception, PerceptionConfig, PerceptionProfile, categories_of, instances_from,
};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::guide::prompt::Vocabulary;
use imaginarium_workers::guide::{DepthSource, GuideRequest, Perception};
use imaginarium_workers::pipeline::Pipeline;
use imaginarium_workers::reconstruct::{ReconstructOptions, SceneScale};

/// Runs the fixture script; returns nothing, panics with its stderr on failure.
fn make(args: &[&Path]) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/onnx/make_perception_models.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .args(args)
        .output()
        .expect("python3 runs (.ci/setup installs onnx)");
    assert!(
        out.status.success(),
        "model script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The ONNX Runtime library of Python's onnxruntime wheel.
fn runtime() -> PathBuf {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import onnxruntime, pathlib; print(sorted((pathlib.Path(onnxruntime.__file__).parent / 'capi').glob('libonnxruntime.so*'))[0])",
        ])
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

fn write_ids(path: &Path, width: u32, ids: &[u32]) {
    let ids: Vec<u16> = ids.iter().map(|&i| i as u16).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, ids.len() as u32 / width, ids).unwrap();
    img.save(path).unwrap();
}

#[test]
fn the_depth_backend_reads_a_depth_anything_layout_and_resizes_its_answer_back() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("depth_rg.onnx");
    make(&[Path::new("depth-rg"), &model]);
    let config = OnnxDepthConfig {
        input_size: [8, 6],
        max_depth_m: 100.0,
        runtime: Some(runtime()),
        ..OnnxDepthConfig::new(&model)
    };
    let depth = OnnxDepth::open(config.clone()).unwrap();
    assert!(
        depth.describe().starts_with("onnx depth_rg.onnx blake3:"),
        "{}",
        depth.describe()
    );
    // At the model's own size: depth = (256·R + G) / 1000 m, by hand.
    let rgba: Vec<u8> = (0..6u8)
        .flat_map(|y| (0..8u8).map(move |x| [10 * x + y, 37 * y + 3 * x, 200, 255]))
        .flatten()
        .collect();
    let got = depth
        .estimate(&Picture {
            width: 8,
            height: 6,
            rgba: &rgba,
        })
        .unwrap();
    for (i, p) in rgba.chunks_exact(4).enumerate() {
        let want = (256.0 * f32::from(p[0]) + f32::from(p[1])) / 1000.0;
        assert!((got[i] - want).abs() < 1e-3, "pixel {i}: {} vs {want}", got[i]);
    }
    // A 16×12 picture of four flat quadrants goes in at 8×6 and its answer comes back at 16×12:
    // inside each quadrant the depth is the quadrant's.
    let quadrant = |x: u32, y: u32| -> [u8; 4] {
        match (x < 8, y < 6) {
            (true, true) => [4, 0, 0, 255],
            (false, true) => [8, 100, 0, 255],
            (true, false) => [12, 50, 0, 255],
            (false, false) => [2, 250, 0, 255],
        }
    };
    let rgba: Vec<u8> = (0..12)
        .flat_map(|y| (0..16).map(move |x| quadrant(x, y)))
        .flatten()
        .collect();
    let got = depth
        .estimate(&Picture {
            width: 16,
            height: 12,
            rgba: &rgba,
        })
        .unwrap();
    assert_eq!(got.len(), 16 * 12);
    for (x, y) in [(2, 2), (13, 2), (2, 9), (13, 9)] {
        let p = quadrant(x, y);
        let want = (256.0 * f32::from(p[0]) + f32::from(p[1])) / 1000.0;
        let d = got[(y * 16 + x) as usize];
        assert!((d - want).abs() < 2e-3, "({x}, {y}): {d} vs {want}");
    }
    // Bad models are named with what is wrong.
    let e = OnnxDepth::open(OnnxDepthConfig {
        output: "depth".into(),
        ..config.clone()
    })
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("no output 'depth'") && e.contains("predicted_depth"), "{e}");
    let junk = tmp.path().join("junk.onnx");
    std::fs::write(&junk, b"not a model at all").unwrap();
    let e = OnnxDepth::open(OnnxDepthConfig {
        model: junk,
        ..config.clone()
    })
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("junk.onnx") && e.contains("not a model"), "{e}");
    // Asked for the GPU: used where the runtime has CUDA and a GPU, else refused with the reason
    // (never run on the CPU unnoticed).
    match OnnxDepth::open(OnnxDepthConfig {
        execution_provider: ExecutionProvider::Cuda,
        ..config.clone()
    }) {
        Ok(on_gpu) => assert!(on_gpu.describe().ends_with(" on cuda"), "{}", on_gpu.describe()),
        Err(e) => assert!(e.to_string().contains("CUDA execution provider"), "{e}"),
    }
    let e = OnnxDepth::open(OnnxDepthConfig {
        model: tmp.path().join("missing.onnx"),
        ..config
    })
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("missing.onnx"), "{e}");
}

/// A grey `width`×`height` picture through the segmenter: the detections' classes, best first,
/// and their instance mask in the built-in library's words.
/// Pictures that jobs send at once to a model with a dynamic batch axis run as one batch, and
/// each caller gets exactly its own picture's answer, bit for bit what it gets alone.
#[test]
fn pictures_sent_at_once_run_as_one_batch_each_with_its_own_answer() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("depth_rg.onnx");
    make(&[Path::new("depth-rg"), &model]);
    let alone = OnnxDepthConfig {
        input_size: [8, 6],
        max_depth_m: 100.0,
        runtime: Some(runtime()),
        ..OnnxDepthConfig::new(&model)
    };
    // The first picture waits up to a second for the other three, so the four make one batch.
    let batched = std::sync::Arc::new(
        OnnxDepth::open(OnnxDepthConfig {
            max_batch: 4,
            batch_wait_ms: 1000,
            ..alone.clone()
        })
        .unwrap(),
    );
    let alone = OnnxDepth::open(alone).unwrap();
    let byte = |v: u32| (v % 251) as u8;
    let pictures: Vec<Vec<u8>> = (0..4u32)
        .map(|k| {
            (0..6u32)
                .flat_map(|y| {
                    (0..8u32).map(move |x| [byte(10 * x + y + k), byte(37 * y + 3 * x + 50 * k), byte(7 * k), 255])
                })
                .flatten()
                .collect()
        })
        .collect();
    let picture = |rgba: &[u8]| -> Vec<f32> {
        alone
            .estimate(&Picture {
                width: 8,
                height: 6,
                rgba,
            })
            .unwrap()
    };
    let expected: Vec<Vec<f32>> = pictures.iter().map(|p| picture(p)).collect();
    let start = std::sync::Arc::new(std::sync::Barrier::new(pictures.len()));
    let answers: Vec<Vec<f32>> = std::thread::scope(|scope| {
        let threads: Vec<_> = pictures
            .iter()
            .map(|rgba| {
                let (batched, start) = (std::sync::Arc::clone(&batched), std::sync::Arc::clone(&start));
                scope.spawn(move || {
                    start.wait();
                    batched
                        .estimate(&Picture {
                            width: 8,
                            height: 6,
                            rgba,
                        })
                        .unwrap()
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    for (k, (got, want)) in answers.iter().zip(&expected).enumerate() {
        assert!(
            got.iter().map(|v| v.to_bits()).eq(want.iter().map(|v| v.to_bits())),
            "picture {k}: its batched answer differs from its own"
        );
    }
    assert_ne!(
        expected[0], expected[1],
        "the pictures' answers differ, so a mix-up would show"
    );
    let counts = batched.batch_counts();
    assert_eq!((counts.runs, counts.pictures, counts.largest), (1, 4, 4), "{counts:?}");
    assert!(batched.batches() && !alone.batches());
    // Alone, a picture waits out the window and runs by itself.
    let one = batched
        .estimate(&Picture {
            width: 8,
            height: 6,
            rgba: &pictures[2],
        })
        .unwrap();
    assert_eq!(one, expected[2]);
    assert_eq!(batched.batch_counts().runs, 2);
}

fn segment_and_paint(segmenter: &OnnxSegmenter, width: u32, height: u32) -> (Vec<String>, Instances) {
    let grey = vec![128u8; (width * height * 4) as usize];
    let found = segmenter
        .segment(&Picture {
            width,
            height,
            rgba: &grey,
        })
        .unwrap();
    let classes = found.iter().map(|d| d.class.clone()).collect();
    (
        classes,
        instances_from(
            &found,
            &categories_of(&found, &Vocabulary::builtin()),
            width,
            height,
            16,
        ),
    )
}

/// With a text encoder, a class no catalog word reads is taken as the nearest catalog name
/// ("loveseat" is "sofa" in its space), before any labeller is asked; one near nothing
/// ("spaceship") is skipped, saying how near it came. `dir` holds the grey 64² picture and depth.
fn names_read_by_a_text_encoder(dir: &Path, config: &OnnxSegmenterConfig) {
    let encoder = dir.join("text.onnx");
    let tokenizer = dir.join("tokenizer.json");
    make(&[Path::new("text-encoder"), &encoder, &tokenizer]);
    let strange = dir.join("strange.json");
    std::fs::write(&strange, r#"["chair", "loveseat", "spaceship", "person"]"#).unwrap();
    let with_encoder = PerceptionConfig {
        segmentation: Some(SegmentationBackendConfig::Onnx(OnnxSegmenterConfig {
            classes: Some(strange),
            ..config.clone()
        })),
        text_encoder: Some(TextEncoderBackendConfig::Onnx(OnnxTextConfig {
            runtime: Some(runtime()),
            ..OnnxTextConfig::new(&encoder, &tokenizer)
        })),
        min_mask_pixels: 16,
        ..Default::default()
    };
    let perception = ModelPerception::with_vocabulary(&with_encoder, Vocabulary::builtin()).unwrap();
    let grey_guide = ImageGuideFiles {
        image: dir.join("grey.png"),
        depth: Some(dir.join("depth.png")),
        fov_deg: Some(60.0),
        ..Default::default()
    };
    let seen = perception.perceive(&grey_guide).unwrap();
    assert_eq!(
        seen.labels,
        BTreeMap::from([(1, "sofa".into()), (2, "dining_chair".into())])
    );
    let labels_by = &seen.provenance.backends["labels"];
    assert!(
        labels_by.starts_with("catalog vocabulary, then onnx text encoder text.onnx blake3:"),
        "{labels_by}"
    );
    let notes = seen.provenance.notes.join("\n");
    assert!(
        notes.contains("'loveseat' read as 'sofa' by the text encoder (nearest to 'sofa', cosine 1.00)"),
        "{notes}"
    );
    assert!(notes.contains("'spaceship' is near no catalog name"), "{notes}");
    // A tokenizer file that is not one is named.
    std::fs::write(dir.join("junk.json"), "{}").unwrap();
    let e = TextEncoder::open(OnnxTextConfig {
        runtime: Some(runtime()),
        ..OnnxTextConfig::new(&encoder, dir.join("junk.json"))
    })
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("junk.json") && e.contains("not a Hugging Face tokenizer.json"),
        "{e}"
    );
}

#[test]
fn the_segmenter_decodes_a_yolo_seg_export_through_its_letterbox() {
    let tmp = tempfile::tempdir().unwrap();
    // A 64×64 mask: a couch, a chair and a vase.
    let mut ids = vec![0u32; 64 * 64];
    for (id, (x0, x1, y0, y1)) in [(1, (4, 30, 10, 40)), (2, (34, 60, 20, 50)), (3, (5, 20, 45, 60))] {
        for y in y0..y1 {
            for x in x0..x1 {
                ids[y * 64 + x] = id;
            }
        }
    }
    let (mask, labels, model) = (
        tmp.path().join("mask.png"),
        tmp.path().join("labels.json"),
        tmp.path().join("seg.onnx"),
    );
    write_ids(&mask, 64, &ids);
    std::fs::write(&labels, r#"{"labels": {"1": "couch", "2": "chair", "3": "vase"}}"#).unwrap();
    make(&[Path::new("yolo-seg-memorised"), &mask, &labels, &model]);
    let config = OnnxSegmenterConfig {
        input_size: 64,
        runtime: Some(runtime()),
        ..OnnxSegmenterConfig::new(&model)
    };
    // Class names from the model's metadata, or from the file beside it: the same.
    let segmenter = OnnxSegmenter::open(config.clone()).unwrap();
    assert_eq!(segmenter.class_names(), ["chair", "couch", "vase", "person"]);
    let beside = OnnxSegmenter::open(OnnxSegmenterConfig {
        classes: Some(tmp.path().join("seg.onnx.names.json")),
        ..config.clone()
    })
    .unwrap();
    assert_eq!(beside.class_names(), segmenter.class_names());

    let grey = vec![128u8; 64 * 64 * 4];
    let (classes, painted) = segment_and_paint(&segmenter, 64, 64);
    // The duplicate is suppressed and the person is below the confidence threshold.
    assert_eq!(classes, ["couch", "chair", "vase"]);
    assert_eq!(
        painted.labels,
        BTreeMap::from([(1, "sofa".into()), (2, "dining_chair".into()), (3, "vase".into())])
    );
    assert_eq!(painted.instances, ids);
    assert!(painted.notes.is_empty(), "{:?}", painted.notes);

    // A 64×48 picture sits in the input at rows 8 … 56: its pixel (x, y) is input pixel (x, y + 8).
    let (_, painted) = segment_and_paint(&segmenter, 64, 48);
    for y in 0..48 {
        for x in 0..64 {
            assert_eq!(painted.instances[y * 64 + x], ids[(y + 8) * 64 + x], "({x}, {y})");
        }
    }
    // A class no catalog word matches goes to the vision-language model, which names it.
    let unknown = tmp.path().join("unknown.json");
    std::fs::write(&unknown, r#"["chair", "couch", "thingamajig", "person"]"#).unwrap();
    let server = imaginarium_tests::http_server::serve(vec![
        imaginarium_tests::http_server::json(
            200,
            serde_json::json!({"choices": [{"message": {"content": "{\"objects\": [{\"id\": 3, \"category\": \"vase\"}]}"}}]}),
        ),
        // And, asked how the objects rest: the vase is on the sofa.
        imaginarium_tests::http_server::json(
            200,
            serde_json::json!({"choices": [{"message": {"content": "{\"relations\": [{\"id\": 3, \"relation\": \"on\", \"parent\": 1}, {\"id\": 1, \"relation\": \"floor\"}]}"}}]}),
        ),
    ]);
    let with_vlm = PerceptionConfig {
        segmentation: Some(SegmentationBackendConfig::Onnx(OnnxSegmenterConfig {
            classes: Some(unknown),
            ..config.clone()
        })),
        labels: Some(LabelsBackendConfig::HttpVlm(HttpVlmConfig {
            endpoint: HttpEndpoint::new(&server.url, "test-vlm"),
            max_boxes: 8,
            relations: true,
        })),
        min_mask_pixels: 16,
        ..Default::default()
    };
    let perception = ModelPerception::with_vocabulary(&with_vlm, Vocabulary::builtin()).unwrap();
    let picture_file = tmp.path().join("grey.png");
    image::RgbImage::from_pixel(64, 64, image::Rgb([128, 128, 128]))
        .save(&picture_file)
        .unwrap();
    let depth_file = tmp.path().join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(64, 64, image::Luma([2000u16]))
        .save(&depth_file)
        .unwrap();
    let seen = perception
        .perceive(&ImageGuideFiles {
            image: picture_file,
            depth: Some(depth_file),
            fov_deg: Some(60.0),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(
        seen.labels,
        BTreeMap::from([(1, "sofa".into()), (2, "dining_chair".into()), (3, "vase".into())])
    );
    assert_eq!(seen.instances, ids);
    assert!(
        seen.provenance.backends["labels"].contains("http-vlm test-vlm"),
        "{:?}",
        seen.provenance
    );
    let asked: serde_json::Value = serde_json::from_str(&server.requests()[0].body).unwrap();
    let text = asked["messages"][1]["content"][0]["text"].as_str().unwrap();
    assert!(text.contains("'thingamajig'") && !text.contains("'couch'"), "{text}");
    // The scene-graph question goes out once the masks have their names, and its answer comes
    // back as hints, with its time and backend recorded.
    use imaginarium_shared::layout::Relation;
    let relations: serde_json::Value = serde_json::from_str(&server.requests()[1].body).unwrap();
    let text = relations["messages"][1]["content"][0]["text"].as_str().unwrap();
    assert!(
        text.contains("3: vase in box [") && text.contains("1: sofa in box ["),
        "{text}"
    );
    assert_eq!(
        seen.relation_hints
            .iter()
            .map(|h| (h.instance, h.relation, h.parent))
            .collect::<Vec<_>>(),
        [(3, Relation::On, Some(1)), (1, Relation::Floor, None)]
    );
    assert!(seen.provenance.backends["relations"].contains("http-vlm test-vlm"));
    assert!(
        seen.provenance
            .timings
            .get(imaginarium_shared::timings::Stage::PerceptionRelations)
            .is_some()
    );

    names_read_by_a_text_encoder(tmp.path(), &config);

    // A wrong class list is named against the model's outputs.
    let three = tmp.path().join("three.txt");
    std::fs::write(&three, "a\nb\nc\n").unwrap();
    let wrong = OnnxSegmenter::open(OnnxSegmenterConfig {
        classes: Some(three),
        ..config
    })
    .unwrap();
    let e = wrong
        .segment(&Picture {
            width: 64,
            height: 64,
            rgba: &grey,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 class names"), "{e}");
}

#[test]
fn the_picture_alone_through_memorising_models_gives_the_layout_the_exact_files_give() {
    let (cat, index) = fixtures::shared_builtin_index(Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let g = source
        .draw(&GuideRequest {
            prompt: "a living room".into(),
            seed: 5,
            size: 256,
            ..Default::default()
        })
        .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    imaginarium_workers::output::write_observation(dir, &g.observation).unwrap();
    let (depth_model, seg_model) = (dir.join("depth.onnx"), dir.join("seg.onnx"));
    make(&[Path::new("depth-memorised"), &dir.join("guide_depth.png"), &depth_model]);
    make(&[
        Path::new("yolo-seg-memorised"),
        &dir.join("guide_instances.png"),
        &dir.join("guide_labels.json"),
        &seg_model,
    ]);
    let runtime = runtime();
    let config = PerceptionConfig {
        depth: Some(DepthBackendConfig::Onnx(OnnxDepthConfig {
            input_size: [256, 256],
            runtime: Some(runtime.clone()),
            ..OnnxDepthConfig::new(&depth_model)
        })),
        segmentation: Some(SegmentationBackendConfig::Onnx(OnnxSegmenterConfig {
            input_size: 256,
            runtime: Some(runtime),
            ..OnnxSegmenterConfig::new(&seg_model)
        })),
        // The exact mask keeps every sliver; so must the segmenter's, for the layouts to agree.
        min_mask_pixels: 1,
        ..Default::default()
    };
    let k = g.observation.intrinsics;
    let fov = (2.0 * (k.height as f32 / 2.0 / k.fy).atan()).to_degrees();
    let records = imaginarium_indexer::ingest::read_catalog(&cat).unwrap();
    let perception = ModelPerception::with_vocabulary(&config, Vocabulary::for_records(&records)).unwrap();
    let seen = perception
        .perceive(&ImageGuideFiles {
            image: dir.join("guide.png"),
            fov_deg: Some(fov),
            ..Default::default()
        })
        .unwrap();
    let exact = load_observation(&ImageGuideFiles {
        image: dir.join("guide.png"),
        depth: Some(dir.join("guide_depth.png")),
        instances: Some(dir.join("guide_instances.png")),
        labels: Some(dir.join("guide_labels.json")),
        ..Default::default()
    })
    .unwrap();

    // The same depth, the same masks under ids in score order, the same categories.
    assert!(seen.depth.iter().zip(&exact.depth).all(|(a, b)| (a - b).abs() < 1e-5));
    let present: Vec<u32> = exact
        .labels
        .keys()
        .copied()
        .filter(|id| exact.instances.contains(id))
        .collect();
    let rank: BTreeMap<u32, u32> = present.iter().enumerate().map(|(r, &id)| (id, r as u32 + 1)).collect();
    for (i, (&s, &e)) in seen.instances.iter().zip(&exact.instances).enumerate() {
        assert_eq!(s, rank.get(&e).copied().unwrap_or(0), "pixel {i}");
    }
    for (id, r) in &rank {
        assert_eq!(seen.labels[r], exact.labels[id], "instance {id}");
    }
    assert!((seen.intrinsics.fx - exact.intrinsics.fx).abs() < 1e-3);

    let pipeline = Pipeline::open(&cat, &index).unwrap();
    // The scene scale is calibrated per depth source by design: a model's estimate is taken to run
    // short as noisy depth does (half a pixel of each mask), depth files to be metric — so on this
    // exact depth the two paths differ by it (1.5 %), and they are compared without it.
    let same_scale = Pipeline::builder(&cat, &index)
        .options(ReconstructOptions {
            scene_scale: SceneScale::Off,
            ..Default::default()
        })
        .open()
        .unwrap();
    let (from_files, _) = same_scale.run(&exact, 5, "files").unwrap();
    let (from_models, _) = same_scale.run(&seen, 5, "models").unwrap();
    let placed = |l: &imaginarium_shared::layout::Layout| {
        let mut v: Vec<(String, String, [i64; 3])> = l
            .objects
            .iter()
            .map(|o| {
                let t = o.translation;
                let mm = |v: f32| (v * 1000.0).round() as i64;
                (o.category.clone(), o.asset_id.clone(), [mm(t.x), mm(t.y), mm(t.z)])
            })
            .collect();
        v.sort();
        v
    };
    assert!(from_files.objects.len() >= 3);
    let (a, b) = (placed(&from_files), placed(&from_models));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((&x.0, &x.1), (&y.0, &y.1));
        assert!(x.2.iter().zip(&y.2).all(|(p, q)| (p - q).abs() <= 2), "{x:?} vs {y:?}");
    }
    let backends = &from_models.provenance.backends;
    assert!(backends["depth"].starts_with("onnx depth.onnx blake3:"), "{backends:?}");
    assert!(
        backends["segmentation"].starts_with("onnx yolo-seg seg.onnx blake3:"),
        "{backends:?}"
    );
    assert_eq!(backends["labels"], "catalog vocabulary");
    assert_eq!(from_files.provenance.backends["depth"], "files");

    let (from_models, _) = pipeline.run(&seen, 5, "models").unwrap();
    a_relative_answer_lands_near_the_metric_one(dir, &config, &records, fov, &pipeline, &from_models);

    // Without a model or a file for a stage, the error says what to add or configure.
    let none = ModelPerception::with_vocabulary(&PerceptionConfig::default(), Vocabulary::builtin()).unwrap();
    let e = none
        .perceive(&ImageGuideFiles {
            image: dir.join("guide.png"),
            fov_deg: Some(60.0),
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("--depth FILE") && e.contains("[perception.depth]"), "{e}");
}

/// A relative model's answer for the guide in `dir` (inverse depth under a scale and shift),
/// segmented as `config` does: made metric from the room and the objects, the layout lands near
/// the one the metric model's answer gave (`from_metric`, same segmenter, so the same object ids).
fn a_relative_answer_lands_near_the_metric_one(
    dir: &Path,
    config: &PerceptionConfig,
    records: &[imaginarium_shared::asset::AssetRecord],
    fov: f32,
    pipeline: &Pipeline,
    from_metric: &imaginarium_shared::layout::Layout,
) {
    let relative_model = dir.join("depth-relative.onnx");
    make(&[
        Path::new("depth-memorised-relative"),
        &dir.join("guide_depth.png"),
        &relative_model,
    ]);
    // The relative model is a profile beside the metric default: a job picks it by name, and the
    // stages it does not name (the segmenter) stay the default's.
    let profiled = PerceptionConfig {
        profiles: BTreeMap::from([(
            "relative".to_owned(),
            PerceptionProfile {
                depth: Some(DepthBackendConfig::Onnx(OnnxDepthConfig {
                    input_size: [256, 256],
                    output_kind: DepthOutput::Relative,
                    runtime: Some(runtime()),
                    ..OnnxDepthConfig::new(&relative_model)
                })),
                ..Default::default()
            },
        )]),
        ..config.clone()
    };
    let perception = ModelPerception::with_vocabulary(&profiled, Vocabulary::for_records(records)).unwrap();
    assert_eq!(perception.profiles().collect::<Vec<_>>(), ["relative"]);
    let files = |profile: Option<&str>| ImageGuideFiles {
        image: dir.join("guide.png"),
        fov_deg: Some(fov),
        profile: profile.map(str::to_owned),
        ..Default::default()
    };
    let by_default = perception.perceive(&files(None)).unwrap();
    assert_eq!(by_default.provenance.depth_source, DepthSource::Estimated);
    assert!(!by_default.provenance.backends.contains_key("profile"));
    let relative = perception.perceive(&files(Some("relative"))).unwrap();
    assert_eq!(relative.provenance.depth_source, DepthSource::Relative);
    let backends = &relative.provenance.backends;
    assert_eq!(backends["profile"], "relative");
    assert!(
        backends["depth"].starts_with("onnx depth-relative.onnx blake3:"),
        "{backends:?}"
    );
    assert_eq!(backends["segmentation"], by_default.provenance.backends["segmentation"]);
    let e = perception.perceive(&files(Some("huge"))).unwrap_err().to_string();
    assert!(
        e.contains("'huge' is not configured") && e.contains("configured: relative"),
        "{e}"
    );
    // Written out, the answer is no depth in millimetres and is not named as one; read back as a
    // relative file it is the same answer, to the file's 16 bits.
    let written = tempfile::tempdir().unwrap();
    imaginarium_workers::output::write_observation(written.path(), &relative).unwrap();
    let inverse_file = written.path().join("guide_inverse_depth.png");
    assert!(inverse_file.is_file());
    assert!(!written.path().join("guide_depth.png").exists());
    let read_back = load_observation(&ImageGuideFiles {
        image: written.path().join("guide.png"),
        depth: Some(inverse_file),
        depth_kind: DepthKind::Relative,
        instances: Some(written.path().join("guide_instances.png")),
        labels: Some(written.path().join("guide_labels.json")),
        ..Default::default()
    })
    .unwrap();
    assert_eq!(read_back.provenance.depth_source, DepthSource::Relative);
    assert_eq!(read_back.provenance.backends["depth"], "files (relative)");
    let top = relative.depth.iter().copied().fold(0.0f32, f32::max);
    let ratio = 65535.0 / top;
    for (file, model) in read_back.depth.iter().zip(&relative.depth) {
        assert!((file - model * ratio).abs() <= 0.51, "{file} vs {model} × {ratio}");
    }
    for (name, observation) in [("relative", &relative), ("relative-file", &read_back)] {
        let (from_relative, _) = pipeline.run(observation, 5, name).unwrap();
        assert!(
            from_relative
                .provenance
                .violations
                .iter()
                .any(|v| v.contains("relative depth made metric")),
            "{name}: {:?}",
            from_relative.provenance.violations
        );
        the_objects_lie_near(&from_relative, from_metric, name);
    }
}

/// Every object of `from_metric` but at most one is in `layout`, and their median offset is
/// under 15 cm.
fn the_objects_lie_near(
    layout: &imaginarium_shared::layout::Layout,
    from_metric: &imaginarium_shared::layout::Layout,
    name: &str,
) {
    let from_relative = layout;
    let mut offsets: Vec<f32> = from_relative
        .objects
        .iter()
        .filter_map(|o| {
            let e = from_metric.objects.iter().find(|e| e.id == o.id)?;
            Some(o.translation.distance(e.translation))
        })
        .collect();
    assert!(
        offsets.len() + 1 >= from_metric.objects.len(),
        "{name}: objects lost: {offsets:?}"
    );
    offsets.sort_by(f32::total_cmp);
    assert!(offsets[offsets.len() / 2] < 0.15, "{name}: {offsets:?}");
}

#[test]
fn a_guide_whose_segmenter_names_no_room_surfaces_still_has_its_floor_and_walls() {
    use imaginarium_workers::scene::{FLOOR_ID, WALL_ID};
    let (cat, _) = fixtures::shared_builtin_index(Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut source = ProceduralGuide::new(&cat).unwrap();
    for (prompt, seed) in [("a bedroom", 2), ("an office with a desk and a bookshelf", 7)] {
        let g = source
            .draw(&GuideRequest {
                prompt: prompt.into(),
                seed,
                size: 256,
                ..Default::default()
            })
            .unwrap();
        // What a COCO segmenter sees: objects only; floor and walls are unmasked background.
        let mut bare = g.observation.clone();
        for id in bare.instances.iter_mut() {
            if *id == FLOOR_ID || *id == WALL_ID {
                *id = 0;
            }
        }
        bare.labels.retain(|_, l| l != "floor" && l != "wall");
        let priors = Default::default();
        let full = imaginarium_workers::analysis::analyse(&g.observation, &priors, seed).unwrap();
        let seen = imaginarium_workers::analysis::analyse(&bare, &priors, seed).unwrap();
        assert!(
            (full.camera.position.z - seen.camera.position.z).abs() < 0.02,
            "{prompt}"
        );
        assert!(!full.room.walls.is_empty(), "{prompt}");
        // Each wall as the camera sees it (the world frame follows the first wall found): its
        // normal in camera axes and its distance from the camera.
        let as_seen = |a: &imaginarium_workers::analysis::SceneAnalysis| -> Vec<(glam::Vec3, f32)> {
            a.room
                .walls
                .iter()
                .map(|w| {
                    let n = a.camera.rotation.inverse() * w.plane.normal;
                    (n, w.plane.signed_distance(a.camera.position))
                })
                .collect()
        };
        let walls = as_seen(&seen);
        for (n, d) in as_seen(&full) {
            let twin = walls
                .iter()
                .any(|(m, e)| m.dot(n) > 5f32.to_radians().cos() && (e - d).abs() < 0.05);
            assert!(twin, "{prompt}: wall {n} at {d} m not among {walls:?}");
        }
    }
}
