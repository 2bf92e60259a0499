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
    pub const TARGETS: [(&str, Target); 5] = [
        ("job_json", job_json),
        ("catalog_csv", catalog_csv),
        ("labels_json", labels_json),
        ("guide_png", guide_png),
        ("fbx_model", fbx_model),
    ];
}
