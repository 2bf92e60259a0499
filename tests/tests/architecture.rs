//! docs/ARCHITECTURE.md stays true: every repository path it names exists.

use std::path::PathBuf;

const TOP_LEVEL: [&str; 9] = [
    "shared/",
    "indexer/",
    "workers/",
    "services/",
    "tests/",
    "docs/",
    "deploy/",
    "assets/",
    ".ci/",
];

#[test]
fn every_path_the_architecture_map_names_exists() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(repo.join("docs/ARCHITECTURE.md")).unwrap();
    let named: Vec<&str> = text
        .split('`')
        .skip(1)
        .step_by(2)
        .filter(|t| TOP_LEVEL.iter().any(|p| t.starts_with(p)) && !t.contains(' '))
        .collect();
    assert!(named.len() > 20, "only {} paths found: {named:?}", named.len());
    let missing: Vec<&&str> = named.iter().filter(|p| !repo.join(p).exists()).collect();
    assert!(
        missing.is_empty(),
        "docs/ARCHITECTURE.md names paths that do not exist: {missing:?}"
    );
}
