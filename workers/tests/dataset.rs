//! The dataset writer, part files and compaction on real files: rows of scenes whose worker died
//! before writing its part are rebuilt from the folders, redelivered jobs leave one row, stale
//! temporaries are removed, `verify` finds what is wrong, and pyarrow reads the compacted tables.

use std::path::Path;

use glam::{Quat, Vec3};
use imaginarium_shared::dataset::rows_for_scene;
use imaginarium_shared::geometry::{CameraPose, Intrinsics, Plane};
use imaginarium_shared::job::Job;
use imaginarium_shared::layout::{
    CameraRecord, LAYOUT_VERSION, Layout, PlacedObject, Provenance, Relation, Room, SceneGraph,
};
use imaginarium_workers::PipelineError;
use imaginarium_workers::dataset::DatasetWriter;
use imaginarium_workers::dataset::compact::{compact, verify};
use imaginarium_workers::dataset::parts::PartWriter;

fn job(id: &str, seed: u64) -> Job {
    serde_json::from_value(serde_json::json!({
        "version": 1, "job_id": id, "kind": "generate", "prompt": "a bedroom", "seed": seed, "output": "scenes"
    }))
    .unwrap()
}

fn layout(job: &Job, objects: usize) -> Layout {
    Layout {
        version: LAYOUT_VERSION,
        room: Room {
            floor: Plane {
                normal: Vec3::Z,
                d: 0.0,
            },
            walls: vec![],
            ceiling_height: 2.7,
        },
        camera: CameraRecord {
            intrinsics: Intrinsics {
                fx: 100.0,
                fy: 100.0,
                cx: 64.0,
                cy: 64.0,
                width: 128,
                height: 128,
            },
            pose: CameraPose::look_at(Vec3::new(0.0, -4.0, 2.0), Vec3::ZERO),
        },
        objects: (0..objects)
            .map(|i| PlacedObject {
                id: format!("o{i}"),
                asset_id: "bed_01".into(),
                category: "bed".into(),
                rotation: Quat::from_rotation_z(i as f32),
                translation: Vec3::new(i as f32, 0.0, 0.0),
                scale: Vec3::ONE,
                parent: (i > 0).then(|| "o0".to_string()),
                relation: if i == 0 { Relation::Floor } else { Relation::On },
                subspace: None,
            })
            .collect(),
        scene_graph: SceneGraph::default(),
        provenance: Provenance {
            job_id: job.job_id.clone(),
            seed: job.seed,
            ..Default::default()
        },
    }
}

/// What a worker does for one job: the folder, then the rows.
fn finish(writer: &DatasetWriter, parts: &PartWriter, job: &Job, objects: usize) {
    let l = layout(job, objects);
    let written = writer
        .write_outputs(job, |dir| {
            std::fs::write(dir.join("layout.json"), serde_json::to_vec(&l).unwrap())
                .map_err(|e| PipelineError::Other(e.to_string()))
        })
        .unwrap();
    if written {
        let (scene, objects) = rows_for_scene(job, &format!("scenes/{}", job.job_id), &l);
        parts.add(scene, objects).unwrap();
    }
}

fn pyarrow_counts(root: &Path) -> String {
    let script = format!(
        "import pyarrow.parquet as pq\n\
         s = pq.read_table('{0}/scenes.parquet'); o = pq.read_table('{0}/objects.parquet')\n\
         ids = s.column('job_id').to_pylist()\n\
         assert len(ids) == len(set(ids)), 'duplicate scenes'\n\
         print(s.num_rows, o.num_rows, sum(s.column('object_count').to_pylist()), s.column('prompt')[0])",
        root.display()
    );
    let out = std::process::Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3 with pyarrow (.ci/setup installs it)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

#[test]
fn compaction_keeps_every_scene_exactly_once() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let writer = DatasetWriter::new(root);

    // Worker A: flushes a part every 2 scenes, then dies (no final flush) with scene a4's row
    // still in memory, and leaves a temporary folder of a job it was in the middle of.
    let a = PartWriter::new(root, "worker-a");
    let mut a = a;
    a.flush_every = 2;
    for k in 0..5 {
        finish(&writer, &a, &job(&format!("a{k}"), k), 1 + k as usize % 3);
    }
    std::mem::forget(a);
    std::fs::create_dir_all(root.join("scenes/.b0.tmp-999")).unwrap();

    // Worker B: gets b0 (redelivered from A) and a2 again (a duplicate delivery: skipped).
    let b = PartWriter::new(root, "worker-b");
    finish(&writer, &b, &job("b0", 10), 2);
    finish(&writer, &b, &job("a2", 2), 3);
    b.flush().unwrap();
    assert!(std::fs::read_dir(root.join("parts")).unwrap().count() >= 6);

    let report = compact(root).unwrap();
    assert_eq!(report.scenes, 6, "{report:?}");
    assert_eq!(
        report.rebuilt_from_folders, 1,
        "a4's row came from its folder: {report:?}"
    );
    assert_eq!(report.parts_merged, 3, "{report:?}");
    assert_eq!(report.stale_temp_removed, 1, "{report:?}");
    assert!(!root.join("scenes/.b0.tmp-999").exists());
    assert_eq!(
        std::fs::read_dir(root.join("parts")).unwrap().count(),
        0,
        "merged parts removed"
    );
    let expected: Vec<String> = ["a0", "a1", "a2", "a3", "a4", "b0"].map(String::from).to_vec();
    let v = verify(root, Some(&expected)).unwrap();
    assert!(v.ok(), "{v:?}");
    assert_eq!(v.objects, 1 + 2 + 3 + 1 + 2 + 2);
    assert_eq!(pyarrow_counts(root), "6 11 11 a bedroom");

    // Compaction again, with a new part: incremental, still once each.
    let c = PartWriter::new(root, "worker-c");
    finish(&writer, &c, &job("c0", 20), 1);
    drop(c);
    // A temporary folder of a job that never finished (killed, then dead-lettered) goes once it
    // is older than any attempt could be; a fresh one of a job in flight stays.
    for name in [".gone.tmp-5", ".running.tmp-6", ".c0.tmp-8"] {
        std::fs::create_dir_all(root.join("scenes").join(name)).unwrap();
    }
    // Killed between its last file and the rename: a complete layout.json in a temporary folder
    // of a job (c0) that another worker finished.
    std::fs::write(root.join("scenes/.c0.tmp-8/layout.json"), b"{}").unwrap();
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(7 * 3600);
    std::fs::File::open(root.join("scenes/.gone.tmp-5"))
        .unwrap()
        .set_modified(old)
        .unwrap();
    let report = compact(root).unwrap();
    assert_eq!((report.scenes, report.duplicates_dropped), (7, 0), "{report:?}");
    assert_eq!(report.stale_temp_removed, 2, "{report:?}");
    assert!(!root.join("scenes/.gone.tmp-5").exists());
    assert!(
        !root.join("scenes/.c0.tmp-8").exists(),
        "a finished job's temporary folder, layout.json and all"
    );
    assert!(root.join("scenes/.running.tmp-6").exists());

    // What verify catches: a missing job, and a scene folder that disappeared.
    let mut more = expected.clone();
    more.push("never-ran".into());
    std::fs::remove_dir_all(root.join("scenes/a1")).unwrap();
    let v = verify(root, Some(&more)).unwrap();
    assert!(!v.ok());
    assert_eq!(v.missing_jobs, vec!["never-ran".to_string()]);
    assert_eq!(v.rows_without_folders, vec!["scenes/a1".to_string()]);
}

#[test]
fn verify_needs_a_compacted_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let e = verify(tmp.path(), None).unwrap_err().to_string();
    assert!(e.contains("dataset compact"), "{e}");
}
