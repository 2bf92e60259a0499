//! Fixtures the integration tests share: the built-in library ingested, and indexed at a small
//! render size (the tests check behaviour, not retrieval at full resolution).

#![allow(dead_code)] // each test binary uses its own part

use std::path::{Path, PathBuf};

use imaginarium_indexer::index::{IndexOptions, build_index};
use imaginarium_indexer::render::Framing;

/// The built-in library ingested into `dir/cat`; every asset ingests.
pub fn builtin_catalog(dir: &Path) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/builtin");
    let catalog = dir.join("cat");
    let report = imaginarium_indexer::ingest::ingest(&root, &catalog, &Default::default()).unwrap();
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    catalog
}

/// The built-in catalog and its index in `dir/index`, rendered at `size_px`; every asset indexes.
pub fn builtin_index(dir: &Path, size_px: u32) -> (PathBuf, PathBuf) {
    let catalog = builtin_catalog(dir);
    let index = dir.join("index");
    let options = IndexOptions {
        framing: Framing {
            size_px,
            ..Framing::default()
        },
        ..Default::default()
    };
    let report = build_index(&catalog, &index, &options, &|_, _| {}).unwrap();
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    (catalog, index)
}
