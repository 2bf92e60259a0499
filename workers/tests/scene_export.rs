//! `scene.glb` as other tools see it: the Khronos glTF-Validator finds nothing wrong, with the
//! meshes embedded and with references to the catalog's GLBs, and three.js's GLTFLoader (what a
//! web page uses) loads the node tree of the support tree with the layout's metadata; the USD stage
//! opens in Pixar's USD with nothing its validators object to, with its meshes in the stage and
//! referenced from the catalog's per-asset layers.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use imaginarium_shared::layout::Layout;
use imaginarium_tests::fixtures;
use imaginarium_workers::guide::GuideRequest;
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::output::scene_glb::{MeshStorage, SceneContext, scene_glb};
use imaginarium_workers::pipeline::Pipeline;
use imaginarium_workers::scene::AssetLibrary;
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs one of the Node scripts of `tests/fixtures/gltf` on a file and parses what it prints.
fn node(script: &str, file: &Path) -> Value {
    let out = Command::new("node")
        .arg(repo().join("tests/fixtures/gltf").join(script))
        .arg(file)
        .env("NODE_PATH", repo().join(".ci/node/node_modules"))
        .output()
        .expect("node (.ci/setup installs gltf-validator and three into .ci/node)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{script} {}: {stdout}{}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{script}: {e}: {stdout}"))
}

/// A JSON array of numbers.
fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn scene_glb_is_valid_nested_and_loads_in_three_js() {
    let tmp = tempfile::tempdir().unwrap();
    let (cat, index) = fixtures::shared_builtin_index(Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let pipeline = Pipeline::open(&cat, &index).unwrap();
    let mut library = AssetLibrary::open(&cat).unwrap();
    let mut source = ProceduralGuide::new(&cat).unwrap();
    let prompt = "a living room with a coffee table, two vases, a sofa and books on a bookshelf";
    let guide = source
        .draw(&GuideRequest {
            prompt: prompt.into(),
            seed: 4,
            size: 256,
            ..Default::default()
        })
        .unwrap();
    let (layout, _) = pipeline.run(&guide.observation, 4, "export-test").unwrap();
    let held: Vec<_> = layout.objects.iter().filter(|o| o.parent.is_some()).collect();
    assert!(!held.is_empty(), "the scene has objects standing on others");

    check_glb(tmp.path(), &layout, &mut library, prompt);
    check_schemas(tmp.path(), &layout);
    check_interchange(&layout, &library);
    check_usd(tmp.path(), &layout, &mut library);
}

/// Both mesh storages: valid, and loaded by three.js with the support tree and the metadata.
fn check_glb(tmp: &Path, layout: &Layout, library: &mut AssetLibrary, prompt: &str) {
    let mut sizes = HashMap::new();
    for meshes in [MeshStorage::Embedded, MeshStorage::External] {
        let dir = tmp.join("dataset").join(meshes.name());
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("scene.glb");
        let context = SceneContext {
            meshes,
            prompt: Some(prompt.into()),
        };
        let glb = scene_glb(&file, layout, library, &context).unwrap();
        sizes.insert(meshes, glb.len());
        std::fs::write(&file, &glb).unwrap();

        let report = node("validate.js", &file);
        assert_eq!(report["errors"], 0, "{meshes}: {report}");
        assert_eq!(report["warnings"], 0, "{meshes}: {report}");

        let loaded = node("three_load.mjs", &file);
        assert_eq!(loaded["cameras"], 1, "the guide camera");
        assert_eq!(loaded["sceneExtras"]["prompt"], prompt);
        assert_eq!(loaded["sceneExtras"]["job_id"], "export-test");
        assert_eq!(loaded["sceneExtras"]["seed"], 4);
        let objects = loaded["objects"].as_array().unwrap();
        let by_name: HashMap<&str, &Value> = objects.iter().map(|o| (o["name"].as_str().unwrap(), o)).collect();
        for o in &layout.objects {
            let node = by_name
                .get(o.id.as_str())
                .unwrap_or_else(|| panic!("{meshes}: no node {}", o.id));
            let extras = &node["userData"];
            assert_eq!(extras["asset_id"], o.asset_id.as_str());
            assert_eq!(extras["category"], o.category.as_str());
            assert_eq!(extras["relation"], serde_json::to_value(o.relation).unwrap());
            let record = library.record(&o.asset_id).unwrap();
            assert_eq!(extras["license"], record.meta.license.as_str());
            assert_eq!(extras["retrieval_class"], record.meta.retrieval_class.as_str());
            // The support tree is the node tree.
            let expected_parent = o.parent.as_deref().unwrap_or("z_up_to_y_up");
            assert_eq!(node["parent"], expected_parent, "{meshes}: parent of {}", o.id);
            // World positions are the layout's, in glTF's +Y up: (x, z, −y).
            let w = floats(&node["world"]);
            let t = o.translation;
            let expected = [t.x, t.z, -t.y];
            for k in 0..3 {
                assert!(
                    (w[k] - f64::from(expected[k])).abs() < 1e-3,
                    "{meshes}: {} at {w:?}, expected {expected:?}",
                    o.id
                );
            }
            // Its mesh hangs under it with the asset's materials.
            let mesh = objects
                .iter()
                .find(|m| {
                    m["parent"] == o.id.as_str() && m["name"].as_str().unwrap().ends_with(&format!("({})", o.asset_id))
                })
                .unwrap_or_else(|| panic!("{meshes}: no mesh under {}", o.id));
            let mesh_objects: Vec<&Value> = if mesh["type"] == "Mesh" {
                vec![mesh]
            } else {
                objects
                    .iter()
                    .filter(|m| m["parent"] == mesh["name"] && m["type"] == "Mesh")
                    .collect()
            };
            assert!(!mesh_objects.is_empty(), "{meshes}: {} has no mesh: {mesh}", o.id);
            for m in mesh_objects {
                for material in m["materials"].as_array().unwrap() {
                    assert_eq!(material["type"], "MeshStandardMaterial");
                }
            }
        }
    }
    assert!(
        sizes[&MeshStorage::External] * 3 < sizes[&MeshStorage::Embedded],
        "referencing the catalog's meshes keeps the file small: {sizes:?}"
    );
    // The external scene with its references copied in (what `dataset export --with-glb` ships)
    // is valid glTF on its own, far from the catalog.
    let external_dir = tmp.join("dataset").join(MeshStorage::External.name());
    let referencing = std::fs::read(external_dir.join("scene.glb")).unwrap();
    let standalone = imaginarium_indexer::export::embed_external_buffers(&referencing, |uri| {
        std::fs::read(external_dir.join(uri)).map_err(|e| format!("{uri}: {e}"))
    })
    .unwrap();
    let alone = tmp.join("standalone.glb");
    std::fs::write(&alone, &standalone).unwrap();
    let report = node("validate.js", &alone);
    assert_eq!(report["errors"], 0, "standalone: {report}");
    assert_eq!(report["warnings"], 0, "standalone: {report}");
    let loaded = node("three_load.mjs", &alone);
    assert_eq!(
        loaded["objects"].as_array().unwrap().len(),
        node("three_load.mjs", &external_dir.join("scene.glb"))["objects"]
            .as_array()
            .unwrap()
            .len()
    );
}

fn check_schemas(tmp: &Path, layout: &Layout) {
    // layout.json, the built-in asset.json files and a job message meet the published JSON Schemas.
    let layout_file = tmp.join("layout.json");
    std::fs::write(&layout_file, serde_json::to_vec_pretty(layout).unwrap()).unwrap();
    let job_file = tmp.join("job.json");
    std::fs::write(
        &job_file,
        r#"{"version": 1, "job_id": "j1", "kind": "generate", "prompt": "a bedroom", "seed": 3, "options": {"size": 256}, "output": "scenes"}"#,
    )
    .unwrap();
    let assets: Vec<PathBuf> = std::fs::read_dir(fixtures::builtin_library())
        .unwrap()
        .flatten()
        .map(|e| e.path().join("asset.json"))
        .filter(|p| p.is_file())
        .collect();
    assert!(assets.len() > 50);
    for (schema, files) in [
        ("layout.schema.json", vec![layout_file]),
        ("job.schema.json", vec![job_file]),
        ("asset.schema.json", assets),
    ] {
        let out = Command::new("python3")
            .arg(repo().join("tests/scripts/check_schemas.py"))
            .arg(repo().join("docs/schemas").join(schema))
            .args(&files)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{schema}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

fn check_interchange(layout: &Layout, library: &AssetLibrary) {
    // The interchange JSON files read back as the layout's objects.
    let state = imaginarium_workers::output::interchange::scene_state(layout);
    let house = imaginarium_workers::output::interchange::front_house(layout, library);
    for (format, back) in [
        (
            "sceneState",
            imaginarium_workers::output::interchange::objects_from_scene_state(&state).unwrap(),
        ),
        (
            "3D-FRONT",
            imaginarium_workers::output::interchange::objects_from_front_house(&house).unwrap(),
        ),
    ] {
        assert_eq!(back.len(), layout.objects.len(), "{format}");
        for (a, b) in layout.objects.iter().zip(&back) {
            assert_eq!(
                (&a.id, &a.asset_id, &a.category, &a.parent, a.relation),
                (&b.id, &b.asset_id, &b.category, &b.parent, b.relation),
                "{format}"
            );
            assert!(
                a.translation.abs_diff_eq(b.translation, 1e-4),
                "{format} {}: {} vs {}",
                a.id,
                a.translation,
                b.translation
            );
            assert!(
                a.rotation.dot(b.rotation).abs() > 1.0 - 1e-5,
                "{format} {}: {} vs {}",
                a.id,
                a.rotation,
                b.rotation
            );
            assert!(
                a.scale.abs_diff_eq(b.scale, 1e-4),
                "{format} {}: {} vs {}",
                a.id,
                a.scale,
                b.scale
            );
        }
    }
    assert_eq!(
        state["scene"]["arch"]["elements"].as_array().unwrap().len(),
        layout.room.walls.len() + 1
    );
}

fn check_usd(tmp: &Path, layout: &Layout, library: &mut AssetLibrary) {
    // The same layout as a USD stage, opened and validated by Pixar's USD (usd-core), with the
    // meshes in the stage and referenced from the catalog's per-asset layers.
    let mut sizes = HashMap::new();
    for meshes in [MeshStorage::Embedded, MeshStorage::External] {
        let usda = tmp.join("dataset").join(meshes.name()).join("scene.usda");
        std::fs::create_dir_all(usda.parent().unwrap()).unwrap();
        let context = SceneContext { meshes, prompt: None };
        imaginarium_workers::output::usd::write_usda(&usda, layout, library, &context).unwrap();
        sizes.insert(meshes, std::fs::metadata(&usda).unwrap().len());
        let out = Command::new("python3")
            .arg(repo().join("tests/scripts/usd_check.py"))
            .arg(&usda)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "usd_check.py: {stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let usd: Value = serde_json::from_str(stdout.trim()).unwrap();
        let what = meshes.name();
        assert_eq!(usd["up_axis"], "Z");
        assert_eq!(usd["meters_per_unit"], 1.0);
        assert_eq!(usd["default_prim"], "/Scene");
        assert_eq!(usd["errors"], serde_json::json!([]), "{what}: {usd}");
        assert_eq!(usd["warnings"], serde_json::json!([]), "{what}: {usd}");
        assert_eq!(usd["composition_errors"], serde_json::json!([]), "{what}: {usd}");
        assert_eq!(usd["cameras"], 1);
        for t in usd["textures"].as_array().unwrap() {
            assert_eq!(t["resolved"], true, "{what}: texture {t} does not resolve");
        }
        let layers = usd["layers"].as_array().unwrap();
        let assets_used: std::collections::BTreeSet<&str> =
            layout.objects.iter().map(|o| o.asset_id.as_str()).collect();
        match meshes {
            MeshStorage::Embedded => assert_eq!(layers.len(), 1, "{layers:?}"),
            MeshStorage::External => {
                assert_eq!(
                    layers.len(),
                    1 + assets_used.len(),
                    "one layer per asset used: {layers:?}"
                );
                assert!(
                    layout.objects.iter().all(|o| layers
                        .iter()
                        .any(|l| l.as_str().unwrap().ends_with(&format!("/usd/{}.usda", o.asset_id)))),
                    "{layers:?}"
                );
            }
        }
        let objects = usd["objects"].as_array().unwrap();
        assert_eq!(objects.len(), layout.objects.len(), "one Xform per object");
        for o in &layout.objects {
            let prim = objects.iter().find(|p| p["object_id"] == o.id.as_str()).unwrap();
            assert_eq!(prim["asset_id"], o.asset_id.as_str());
            assert_eq!(prim["category"], o.category.as_str());
            assert_eq!(prim["parent_object"].as_str(), o.parent.as_deref(), "{}", o.id);
            assert!(
                prim["bound_meshes"].as_u64().unwrap() > 0,
                "{what}: {} has geometry",
                o.id
            );
            let w = floats(&prim["world"]);
            let t = o.translation;
            for (k, e) in [t.x, t.y, t.z].into_iter().enumerate() {
                assert!((w[k] - f64::from(e)).abs() < 1e-3, "{} at {w:?}, expected {t}", o.id);
            }
        }
    }
    assert!(
        sizes[&MeshStorage::External] * 2 < sizes[&MeshStorage::Embedded],
        "references keep the stage small: {sizes:?}"
    );
}
