//! The ONNX extractor on a small ViT-shaped model the project generates with the `onnx` package,
//! checked against onnxruntime's own Python API.

use std::path::{Path, PathBuf};

use glam::Vec3;
use imaginarium_indexer::features::{ExtractorSpec, FeatureExtractor, OnnxConfig, OnnxExtractor, ViewInput};
use ndarray::Array4;

/// Writes the model into `dir` and returns the runtime library Python's onnxruntime uses.
fn make_model(dir: &Path) -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/onnx/make_tiny_vit.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(dir)
        .output()
        .expect("python3 runs (.ci/run installs onnx and onnxruntime)");
    assert!(
        out.status.success(),
        "model script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lib = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert!(!lib.is_empty(), "onnxruntime wheel has no shared library");
    PathBuf::from(lib)
}

fn config(dir: &Path, runtime: &Path) -> OnnxConfig {
    OnnxConfig {
        input_size: 32,
        grid: 4,
        runtime: Some(runtime.to_path_buf()),
        ..OnnxConfig::new(dir.join("tiny_vit.onnx"))
    }
}

#[test]
fn onnx_extractor_matches_onnxruntime_python_and_reports_bad_models() {
    let tmp = tempfile::tempdir().unwrap();
    let runtime = make_model(tmp.path());
    let extractor = OnnxExtractor::new(config(tmp.path(), &runtime)).unwrap();
    assert_eq!(extractor.global_dim(), 16);
    assert_eq!(extractor.grid_shape(), [4, 4, 16]);

    // The same fixed input as the Python script: 2·sin(0.37·i).
    let input = Array4::from_shape_fn((1, 3, 32, 32), |(_, c, y, x)| {
        (2.0 * (0.37 * ((c * 32 + y) * 32 + x) as f64).sin()) as f32
    });
    let (tokens, dim) = extractor.run_tensor(&input).unwrap();
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("expected.json")).unwrap()).unwrap();
    assert_eq!(expected["shape"], serde_json::json!([1, 17, 16]));
    assert_eq!(dim, 16);
    let want: Vec<f32> = expected["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    assert_eq!(tokens.len(), want.len());
    let worst = tokens
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference from onnxruntime (Python): {worst}");

    // Features of a view: a square object in a 64 × 64 image.
    let n = 64 * 64;
    let mask: Vec<bool> = (0..n)
        .map(|i| (16..48).contains(&(i % 64)) && (16..48).contains(&(i / 64)))
        .collect();
    let rgba: Vec<u8> = (0..n).flat_map(|i| [(i % 251) as u8, 80, 160, 255]).collect();
    let view = ViewInput {
        width: 64,
        height: 64,
        rgba: &rgba,
        depth: &vec![2.0; n],
        normals: &vec![Vec3::NEG_Z; n],
        mask: &mask,
        focal_px: 60.0,
    };
    let f = extractor.extract(&view).unwrap();
    assert_eq!(f.global.len(), 16);
    assert_eq!(f.grid.len(), 4 * 4 * 16);
    assert!((f.global.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-4);

    // Bad models say what is wrong.
    let missing = OnnxExtractor::new(OnnxConfig {
        model: tmp.path().join("nope.onnx"),
        ..config(tmp.path(), &runtime)
    })
    .err()
    .unwrap()
    .to_string();
    assert!(
        missing.contains("nope.onnx") && missing.contains("cannot read"),
        "{missing}"
    );
    let wrong_output = OnnxExtractor::new(OnnxConfig {
        output: "features".into(),
        ..config(tmp.path(), &runtime)
    })
    .err()
    .unwrap()
    .to_string();
    assert!(
        wrong_output.contains("no output 'features'") && wrong_output.contains("last_hidden_state"),
        "{wrong_output}"
    );
    let wrong_grid = OnnxExtractor::new(OnnxConfig {
        grid: 16,
        ..config(tmp.path(), &runtime)
    })
    .err()
    .unwrap()
    .to_string();
    assert!(wrong_grid.contains("expected [1, ≥257, D]"), "{wrong_grid}");
    std::fs::write(tmp.path().join("garbage.onnx"), b"not a model").unwrap();
    let garbage = OnnxExtractor::new(OnnxConfig {
        model: tmp.path().join("garbage.onnx"),
        ..config(tmp.path(), &runtime)
    })
    .err()
    .unwrap()
    .to_string();
    assert!(garbage.contains("garbage.onnx"), "{garbage}");
    let no_model = ExtractorSpec::named("onnx", None).err().unwrap().to_string();
    assert!(no_model.contains("--onnx-model"), "{no_model}");

    // A whole index built with it: the manifest records the spec, so the reader rebuilds it.
    let lib = tmp.path().join("lib");
    imaginarium_indexer::library::write_library(&tmp.path().join("all")).unwrap();
    for id in ["vase_01", "vase_02"] {
        std::fs::create_dir_all(lib.join(id)).unwrap();
        for f in ["asset.json", "model.glb"] {
            std::fs::copy(tmp.path().join("all").join(id).join(f), lib.join(id).join(f)).unwrap();
        }
    }
    let cat = tmp.path().join("cat");
    imaginarium_indexer::ingest::ingest(&lib, &cat, &Default::default()).unwrap();
    let options = imaginarium_indexer::index::IndexOptions {
        extractor: ExtractorSpec::Onnx {
            onnx: config(tmp.path(), &runtime),
        },
        framing: imaginarium_indexer::render::Framing {
            size_px: 48,
            ..Default::default()
        },
        ..Default::default()
    };
    let out = tmp.path().join("index");
    let report = imaginarium_indexer::index::build_index(&cat, &out, &options, &|_, _| {}).unwrap();
    assert_eq!(report.indexed, 2, "{:?}", report.failures);
    let index = imaginarium_indexer::index::AssetIndex::open(&out, Some("onnx")).unwrap();
    let q = index.retrieval_vectors("vase_02")[3].to_vec();
    assert_eq!(index.search(&q, 1, None)[0].asset_id, "vase_02");
    assert_eq!(index.templates("vase_01").unwrap()[0].len(), 4 * 4 * 16);
}
