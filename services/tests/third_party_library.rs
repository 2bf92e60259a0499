//! A library nobody on the project made (issue 16): the committed subset of Sweet Home 3D's
//! furniture (`assets/sweethome3d/subset`, 32 OBJ models of 32 categories from Debian's
//! `sweethome3d-furniture`) through the binary — ingest, index, eval — and the conversion script
//! that made it, on a hand-made catalog with known answers.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{exe, repo, succeeded};
use imaginarium_shared::asset::Symmetry;

#[test]
fn the_conversion_script_reads_a_sweet_home_catalog_as_documented() {
    let script = repo().join("assets/sweethome3d/test_convert.py");
    succeeded(&script, Command::new("python3").arg(&script).output().unwrap());
}

#[test]
fn the_sweet_home_subset_ingests_indexes_and_reconstructs() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("sweethome3d-subset");
    let _ = std::fs::remove_dir_all(&dir);
    let (catalog, index, scores) = (dir.join("catalog"), dir.join("index"), dir.join("scores.json"));
    let run = |args: &[&std::ffi::OsStr]| succeeded(args, Command::new(exe()).args(args).output().unwrap());
    let library = repo().join("assets/sweethome3d/subset");
    run(&[
        "ingest".as_ref(),
        library.as_os_str(),
        "--out".as_ref(),
        catalog.as_os_str(),
    ]);
    let records = imaginarium_indexer::ingest::read_catalog(&catalog).unwrap();
    assert_eq!(records.len(), 32, "every model of the subset ingests");
    // The catalog says nothing about symmetry: the shape decides, and round things come out round.
    assert!(records.iter().all(|r| r.meta.symmetry.is_none()));
    let round: Vec<&str> = records
        .iter()
        .filter(|r| r.inferred_symmetry == Some(Symmetry::Zinf))
        .map(|r| r.meta.category.as_str())
        .collect();
    assert!(round.contains(&"pendant_lamp"), "round: {round:?}");
    for front_facing in ["sofa", "armchair", "bed", "dining_chair"] {
        let r = records.iter().find(|r| r.meta.category == front_facing).unwrap();
        assert_eq!(r.inferred_symmetry, Some(Symmetry::None), "{}", r.meta.id);
    }
    run(&[
        "index".as_ref(),
        catalog.as_os_str(),
        "--out".as_ref(),
        index.as_os_str(),
        "--size".as_ref(),
        "64".as_ref(),
    ]);
    run(&[
        "eval".as_ref(),
        "--catalog".as_ref(),
        catalog.as_os_str(),
        "--index".as_ref(),
        index.as_os_str(),
        "--scenes".as_ref(),
        "3".as_ref(),
        "--size".as_ref(),
        "256".as_ref(),
        "--min-pixels".as_ref(),
        "100".as_ref(),
        "--json".as_ref(),
        scores.as_os_str(),
    ]);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&scores).unwrap()).unwrap();
    let all = &report["rows"]["all"];
    let value = |k: &str| all[k].as_f64().unwrap();
    // Floors well under what the subset reaches (release, 4 scenes at 512²: recovery 100 %, rotation
    // 96.6 %, translation 94.7 %), so that only a broken stage fails them.
    assert!(value("objects") >= 10.0, "{all}");
    assert!(value("recovery") >= 0.9, "{all}");
    assert!(value("rotation_auc_60") >= 0.6, "{all}");
    assert!(value("translation_auc_05") >= 0.6, "{all}");
}
