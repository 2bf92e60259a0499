//! An index from an older renderer is brought up to date, with its own settings, by the commands
//! that otherwise only build a missing one (`generate`, `eval`, the cluster's workers).

mod common;

use std::path::Path;
use std::process::Command;

fn manifest(index: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(index.join("manifest.json")).unwrap()).unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// `generate` on the fixture's catalog with `index`, a small picture and only the GLB.
fn generate(catalog: &Path, index: &Path, out: &Path) -> std::process::Output {
    Command::new(common::exe())
        .arg("generate")
        .arg("--catalog")
        .arg(catalog)
        .arg("--index")
        .arg(index)
        .arg("--out")
        .arg(out)
        .args(["--size", "128", "--formats", "glb"])
        .output()
        .unwrap()
}

#[test]
fn generate_renders_an_index_of_an_older_renderer_again_with_its_own_settings() {
    let (catalog, fixture_index) = common::fixture();
    let dir = tempfile::tempdir().unwrap();
    let index = dir.path().join("index");
    copy_dir(&fixture_index, &index);
    let mut old = manifest(&index);
    let current = old["renderer"].as_str().unwrap().to_owned();
    old["renderer"] = "atlas-lambert-v0".into();
    std::fs::write(index.join("manifest.json"), old.to_string()).unwrap();

    let out = generate(&catalog, &index, &dir.path().join("scene"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("was rendered by atlas-lambert-v0; rendering it again"),
        "{stderr}"
    );
    let now = manifest(&index);
    assert_eq!(now["renderer"], current.as_str());
    // The fixture's 64 px views, not the default 224 px: the index keeps the settings it had.
    assert_eq!(now["framing"], manifest(&fixture_index)["framing"]);
    assert_eq!(now["assets"], manifest(&fixture_index)["assets"]);

    // A second run finds it current and says nothing about the index.
    let again = generate(&catalog, &index, &dir.path().join("scene2"));
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(
        !stderr.contains("rendering it again") && !stderr.contains("building the index"),
        "{stderr}"
    );
}
