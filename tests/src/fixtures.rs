//! Fixtures the integration tests share: the built-in library ingested, and indexed at a small
//! render size (the tests check behaviour, not retrieval at full resolution). Tests that only read
//! the catalog and index take [`shared_builtin_index`], built once per size and reused by every
//! test binary of a run; tests that change them build their own with [`builtin_index`].

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use imaginarium_indexer::index::{IndexOptions, build_index};
use imaginarium_indexer::render::Framing;

/// The built-in library, from the repository.
pub fn builtin_library() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/builtin")
}

/// The built-in library ingested into `dir/cat`; every asset ingests.
pub fn builtin_catalog(dir: &Path) -> PathBuf {
    let catalog = dir.join("cat");
    let report = imaginarium_indexer::ingest::ingest(&builtin_library(), &catalog, &Default::default()).unwrap();
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    catalog
}

/// The built-in catalog and its index in `dir/index`, rendered at `size_px`; every asset indexes.
pub fn builtin_index(dir: &Path, size_px: u32) -> (PathBuf, PathBuf) {
    let catalog = builtin_catalog(dir);
    let index = dir.join("index");
    index_catalog(&catalog, &index, size_px);
    (catalog, index)
}

fn index_catalog(catalog: &Path, index: &Path, size_px: u32) {
    let options = IndexOptions {
        framing: Framing {
            size_px,
            ..Framing::default()
        },
        ..Default::default()
    };
    let report = build_index(catalog, index, &options, &|_, _| {}).unwrap();
    assert!(report.failures.is_empty(), "{:?}", report.failures);
}

static SHARED: Mutex<Vec<u32>> = Mutex::new(Vec::new());

/// The built-in catalog and its index at `size_px` under `cache` (pass `CARGO_TARGET_TMPDIR`),
/// for tests that only read them. The first call of a process brings them up to date — ingest is
/// cheap and the index incremental, so after the first test binary of a run this costs a
/// fraction of a second — and later calls return them as they are.
pub fn shared_builtin_index(cache: &Path, size_px: u32) -> (PathBuf, PathBuf) {
    let dir = cache.join(format!("builtin-{size_px}px"));
    let (catalog, index) = (dir.join("cat"), dir.join("index"));
    let mut ready = SHARED.lock().unwrap_or_else(|e| e.into_inner());
    if !ready.contains(&size_px) {
        builtin_catalog(&dir);
        index_catalog(&catalog, &index, size_px);
        ready.push(size_px);
    }
    (catalog, index)
}
