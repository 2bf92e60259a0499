//! End-to-end tests live in `tests/tests/`. This library holds what the fuzz targets run
//! ([`fuzz`]), so the same code runs under `cargo fuzz` (`tests/fuzz/`) and, over the committed
//! corpus, in the ordinary test suite (`tests/tests/fuzz_corpus.rs`); and the fixtures the other
//! crates' integration tests share ([`fixtures`]).

pub mod fixtures;
pub mod http_server;

pub mod fuzz {
    //! One function per fuzz target. Each takes arbitrary bytes, must never panic, and asserts the
    //! invariant its parser promises (a confined path stays inside its root, a decoded guide obeys
    //! its pixel cap).

    use std::path::Path;

    use imaginarium_shared::job::Job;

    /// A job message: parse, validate, and confine its output folder. Whatever is accepted lies
    /// strictly inside the dataset root.
    pub fn job_json(data: &[u8]) {
        let Ok(job) = serde_json::from_slice::<Job>(data) else {
            return;
        };
        let _ = job.validate();
        let root = Path::new("/dataset");
        if let Ok(dir) = imaginarium_workers::roots::resolve_output(root, "output", &job.output) {
            assert!(
                dir.starts_with(root) && dir != root,
                "{:?} escaped to {}",
                job.output,
                dir.display()
            );
            assert!(
                dir.components().count() > root.components().count(),
                "{:?} names the root",
                job.output
            );
        }
    }

    /// A catalog CSV, in either column shape; rows lead to no file (the models are not there).
    pub fn catalog_csv(data: &[u8]) {
        let d = imaginarium_indexer::ingest::catalog::read_csv_from(Path::new("/nonexistent/catalog.csv"), data);
        for e in &d.entries {
            let _ = e.meta.validate();
        }
    }

    /// A guide's labels file.
    pub fn labels_json(data: &[u8]) {
        if let Ok(text) = std::str::from_utf8(data) {
            let _ = imaginarium_workers::guide::image::parse_labels(text);
        }
    }

    /// A segmenter's class-name list (a file beside the model, or the model's `names` metadata):
    /// whatever is accepted names at least one class.
    pub fn class_names(data: &[u8]) {
        if let Ok(text) = std::str::from_utf8(data)
            && let Ok(names) = imaginarium_workers::guide::backends::parse_class_names(text)
        {
            assert!(!names.is_empty(), "an empty class list was accepted: {text:?}");
        }
    }

    /// `imaginarium.toml`: whatever is accepted has its model paths under the config's folder
    /// or absolute.
    pub fn config_toml(data: &[u8]) {
        use imaginarium_workers::guide::backends::{DepthBackendConfig, SegmentationBackendConfig};
        let Ok(text) = std::str::from_utf8(data) else { return };
        let base = Path::new("/etc/imaginarium");
        if let Ok(config) = imaginarium_workers::config::Config::parse(text, base) {
            let p = &config.perception;
            let depth = p.depth.as_ref().map(|DepthBackendConfig::Onnx(c)| c.model.clone());
            let seg = p
                .segmentation
                .as_ref()
                .map(|SegmentationBackendConfig::Onnx(c)| c.model.clone());
            for model in depth.into_iter().chain(seg) {
                assert!(model.is_absolute(), "{} is relative after resolving", model.display());
            }
        }
    }

    /// The YOLO-seg decoder on tensors of any shape and values (NaN, infinities, huge boxes):
    /// detections stay within the limit and their masks within the picture.
    pub fn yolo_seg(data: &[u8]) {
        use imaginarium_workers::guide::backends::onnx_model::Tensor;
        use imaginarium_workers::guide::backends::yolo_seg::{DecodeParams, Letterbox, decode};
        let [a, b, c, d, e, f, rest @ ..] = data else { return };
        let (classes, m, n, p) = (
            1 + *a as usize % 3,
            1 + *b as usize % 3,
            1 + *c as usize % 4,
            1 + *d as usize % 6,
        );
        let (width, height, input) = (1 + u32::from(*e) % 48, 1 + u32::from(*f) % 48, 16 + u32::from(*a) % 48);
        let floats: Vec<f32> = rest
            .chunks_exact(4)
            .map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]]))
            .collect();
        let take = |k: usize| -> Vec<f32> {
            (0..k)
                .map(|i| floats.get(i % floats.len().max(1)).copied().unwrap_or(0.0))
                .collect()
        };
        let output0 = Tensor {
            shape: vec![1, 4 + classes + m, n],
            data: take((4 + classes + m) * n),
        };
        let protos = Tensor {
            shape: vec![1, m, p, p],
            data: take(m * p * p).into_iter().rev().collect(),
        };
        let names: Vec<String> = (0..classes).map(|i| format!("c{i}")).collect();
        let lb = Letterbox::fit(width, height, input);
        let params = DecodeParams {
            confidence: 0.25,
            iou: 0.5,
            mask_threshold: 0.5,
            max_detections: 3,
            class_agnostic: a & 1 == 1,
        };
        if let Ok(found) = decode(&output0, &protos, &names, &lb, &params) {
            assert!(found.len() <= 3);
            for det in found {
                let [x0, y0, w, h] = det.window;
                assert_eq!(det.mask.len(), (w * h) as usize);
                assert!(
                    x0 + w <= width && y0 + h <= height,
                    "{:?} outside {width}×{height}",
                    det.window
                );
            }
        }
    }

    /// Guide image decoding under a small pixel cap: nothing over the cap is decoded.
    pub fn guide_png(data: &[u8]) {
        const CAP: u64 = 512 * 512;
        if let Ok(img) = imaginarium_workers::guide::image::decode_image(data, CAP) {
            assert!(u64::from(img.width()) * u64::from(img.height()) <= CAP);
        }
    }

    /// An FBX model, loaded by the FBX loader itself (not through `load_model`, which turns a
    /// loader's panic into that file's error and would hide it from the fuzzer).
    pub fn fbx_model(data: &[u8]) {
        use imaginarium_indexer::ingest::confine::AssetFolder;
        use imaginarium_indexer::ingest::load::{LoadLimits, ModelLoader};
        let Ok(dir) = tempfile::tempdir() else { return };
        let path = dir.path().join("model.fbx");
        if std::fs::write(&path, data).is_err() {
            return;
        }
        let Ok(folder) = AssetFolder::new(dir.path()) else {
            return;
        };
        let limits = LoadLimits {
            max_file_bytes: 16 << 20,
            max_triangles: 100_000,
            ..LoadLimits::default()
        };
        if let Ok(model) = imaginarium_indexer::ingest::fbx::FbxLoader.load(&path, &folder, &limits) {
            assert!(model.mesh.triangle_count() <= limits.max_triangles);
            let _ = model.mesh.validate("fbx");
        }
    }

    /// A fuzz target: arbitrary bytes in, a panic on a broken promise.
    pub type Target = fn(&[u8]);

    /// Every target by name, for the corpus replay.
    pub const TARGETS: [(&str, Target); 8] = [
        ("job_json", job_json),
        ("class_names", class_names),
        ("config_toml", config_toml),
        ("yolo_seg", yolo_seg),
        ("catalog_csv", catalog_csv),
        ("labels_json", labels_json),
        ("guide_png", guide_png),
        ("fbx_model", fbx_model),
    ];
}
