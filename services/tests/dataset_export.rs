//! `dataset export` as ML users meet it: a dataset made by `run`, exported to Hugging Face Parquet
//! and WebDataset shards, loaded with `datasets`, polars, DuckDB and `webdataset` (from PyPI),
//! agrees with the scene folders (scenes written with external meshes export GLBs that stand
//! alone); a scene that cannot be read is reported and the rest exported.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use common::{exe, fixture, generate_job, repo, run_command};
use serde_json::Value;

fn export(dataset: &Path, out: &Path, format: &str, catalog: &Path, extra: &[&str]) -> (bool, Value, String) {
    let o = Command::new(exe())
        .args(["dataset", "export"])
        .arg(dataset)
        .args(["--format", format, "--json", "--shard-scenes", "2"])
        .arg("--out")
        .arg(out)
        .arg("--catalog")
        .arg(catalog)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let report = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    (
        o.status.success(),
        report,
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

#[test]
fn exported_datasets_load_in_datasets_polars_duckdb_and_webdataset() {
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    let (catalog, _) = fixture();
    let jobs = tmp.path().join("jobs.jsonl");
    let lines: Vec<String> = (0..3)
        .map(|seed| {
            let job = generate_job(
                &format!("export-{seed}"),
                "a bedroom with a bed and a lamp on a nightstand",
                seed,
            );
            serde_json::to_string(&job).unwrap()
        })
        .collect();
    std::fs::write(&jobs, lines.join("\n")).unwrap();
    let ok = run_command(&dataset)
        .arg("--jsonl")
        .arg(&jobs)
        // Scenes that reference the catalog's meshes: the exported samples must carry them.
        .args(["--meshes", "external"])
        .status()
        .unwrap();
    assert!(ok.success());
    // The truth per scene, from the folders.
    let mut truth = BTreeMap::new();
    for e in std::fs::read_dir(dataset.join("scenes")).unwrap().flatten() {
        let layout: Value = serde_json::from_slice(&std::fs::read(e.path().join("layout.json")).unwrap()).unwrap();
        let job: Value = serde_json::from_slice(&std::fs::read(e.path().join("job.json")).unwrap()).unwrap();
        truth.insert(
            job["job_id"].as_str().unwrap().to_owned(),
            layout["objects"].as_array().unwrap().len(),
        );
    }
    assert_eq!(truth.len(), 3);
    let objects: usize = truth.values().sum();

    let (hf_dir, wds_dir) = (tmp.path().join("hf"), tmp.path().join("wds"));
    let (ok, hf, err) = export(&dataset, &hf_dir, "hf", &catalog, &[]);
    assert!(ok, "{err}");
    assert_eq!(hf["scenes"], 3);
    assert_eq!(hf["objects"], objects);
    // Two shards of at most two scenes, and the card.
    assert_eq!(hf["files"].as_array().unwrap().len(), 3, "{hf}");
    let (ok, wds, err) = export(&dataset, &wds_dir, "webdataset", &catalog, &["--with-glb"]);
    assert!(ok, "{err}");
    assert_eq!(wds["scenes"], 3);

    let card = std::fs::read_to_string(hf_dir.join("README.md")).unwrap();
    assert!(card.contains("3 scenes"), "{card}");
    assert!(card.contains("## Licences of the assets used"), "{card}");
    assert!(
        !card.contains("unknown (asset not in the catalog"),
        "every asset's licence is known: {card}"
    );

    let out = Command::new("python3")
        .arg(repo().join("tests/scripts/dataset_load.py"))
        .arg("--hf")
        .arg(&hf_dir)
        .arg("--webdataset")
        .arg(&wds_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "dataset_load.py: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: Value = serde_json::from_slice(&out.stdout).unwrap();
    let h = &seen["hf"];
    assert_eq!(h["rows"], 3);
    assert_eq!(h["features"]["guide"], "Image", "{h}");
    assert_eq!(h["features"]["result"], "Image", "{h}");
    assert_eq!(h["guide_size"], serde_json::json!([128, 128]));
    assert_eq!(h["depth_mode"], "I;16", "16-bit depth survives: {h}");
    for (job, n) in &truth {
        assert_eq!(h["objects_per_scene"][job], *n, "{job}: {h}");
    }
    assert_eq!(h["first_object"]["translation"].as_array().unwrap().len(), 3);
    assert_eq!(h["first_object"]["rotation_wxyz"].as_array().unwrap().len(), 4);
    assert_eq!(h["schema_version"], "1");
    assert_eq!(h["polars_rows"], 3);
    assert!(
        h["polars_translation_dtype"]
            .as_str()
            .unwrap()
            .contains("Array(Float32, shape=(3,))"),
        "{h}"
    );
    assert_eq!(h["duckdb_rows"], 3);
    assert_eq!(h["duckdb_objects"], objects);
    assert_eq!(h["duckdb_translation_lengths"], serde_json::json!([3]));
    assert_eq!(h["card_has_yaml"], true);
    let samples = seen["webdataset"]["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 3);
    for s in samples {
        assert_eq!(s["objects"], truth[s["job_id"].as_str().unwrap()]);
        assert_eq!(s["has_result"], true);
        assert_eq!(s["has_glb"], true);
        assert_eq!(
            s["glb_standalone"], true,
            "the catalog meshes are copied into the sample's scene.glb"
        );
    }

    // One scene's layout broken, one's picture gone: reported, the rest exported, exit 1.
    let mut dirs: Vec<_> = std::fs::read_dir(dataset.join("scenes"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    dirs.sort();
    std::fs::write(dirs[0].join("layout.json"), b"{ not json").unwrap();
    std::fs::remove_file(dirs[1].join("result.png")).unwrap();
    let (ok, broken, _) = export(&dataset, &tmp.path().join("hf2"), "hf", &catalog, &[]);
    assert!(!ok);
    assert_eq!(broken["scenes"], 2);
    let skipped = broken["skipped"].to_string();
    assert!(skipped.contains("layout.json"), "{skipped}");
    assert!(broken["missing"].to_string().contains("result.png"), "{broken}");
}
