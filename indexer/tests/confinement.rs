//! Regression tests for ingestion under hostile libraries: no file outside an asset's folder is
//! read (glTF buffers and images, OBJ MTL libraries and textures, the model path itself, symlinked
//! folders), a model that would crash a loader is that asset's failure only, and a symlink loop in
//! the library is walked once.

use std::path::Path;

use imaginarium_indexer::ingest::{IngestOptions, ingest, read_catalog};

fn write(path: &Path, bytes: impl AsRef<[u8]>) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn sidecar(dir: &Path, id: &str, model: &str) {
    write(
        &dir.join(id).join("asset.json"),
        format!(
            r#"{{"id":"{id}","model":"{model}","category":"box","retrieval_class":"box","scaling_strategy":"ISOTROPIC"}}"#
        ),
    );
}

const TRIANGLE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n";

/// A tetrahedron as glTF with its buffer at `buffer_uri` (written by the caller), indices as
/// given, no normals, and optionally a base-colour texture at `image_uri`.
fn gltf_json(buffer_uri: &str, bin_len: usize, index_count: usize, image_uri: Option<&str>) -> String {
    let mut json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"uri": buffer_uri, "byteLength": bin_len}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": index_count * 4}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0]},
            {"bufferView": 1, "componentType": 5125, "count": index_count, "type": "SCALAR"}
        ]
    });
    if let Some(uri) = image_uri {
        json["images"] = serde_json::json!([{"uri": uri}]);
        json["textures"] = serde_json::json!([{"source": 0}]);
        json["materials"] = serde_json::json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]);
        json["meshes"][0]["primitives"][0]["material"] = serde_json::json!(0);
    }
    json.to_string()
}

fn tetra_bin(indices: &[u32]) -> Vec<u8> {
    let positions = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut bin: Vec<u8> = positions.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    bin.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    bin
}

const TETRA: [u32; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];

#[test]
fn no_asset_reads_a_file_outside_its_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    let outside = tmp.path().join("outside");
    let secret_png = outside.join("secret.png");
    write(&secret_png, []);
    image::RgbaImage::from_pixel(4, 4, image::Rgba([200, 10, 10, 255]))
        .save(&secret_png)
        .unwrap();
    let bin = tetra_bin(&TETRA);
    write(&outside.join("secret.bin"), &bin);
    write(&outside.join("secret.mtl"), "newmtl a\nKd 1 0 0\n");
    write(&outside.join("asset/m.obj"), TRIANGLE_OBJ);

    // A good glTF with its buffer and texture inside its folder.
    sidecar(&lib, "good_gltf", "m.gltf");
    write(&lib.join("good_gltf/m.bin"), &bin);
    write(&lib.join("good_gltf/tex dir/t.png"), []);
    image::RgbaImage::from_pixel(2, 2, image::Rgba([0, 200, 0, 255]))
        .save(lib.join("good_gltf/tex dir/t.png"))
        .unwrap();
    write(
        &lib.join("good_gltf/m.gltf"),
        gltf_json("m.bin", bin.len(), 12, Some("tex%20dir/t.png")),
    );
    sidecar(&lib, "good_obj", "m.obj");
    write(&lib.join("good_obj/m.obj"), TRIANGLE_OBJ);

    // Each way out, with the words its report must contain.
    sidecar(&lib, "buffer_parent", "m.gltf");
    write(
        &lib.join("buffer_parent/m.gltf"),
        gltf_json("../../outside/secret.bin", bin.len(), 12, None),
    );
    let abs_bin = outside.join("secret.bin");
    sidecar(&lib, "buffer_absolute", "m.gltf");
    write(
        &lib.join("buffer_absolute/m.gltf"),
        gltf_json(abs_bin.to_str().unwrap(), bin.len(), 12, None),
    );
    sidecar(&lib, "buffer_file_uri", "m.gltf");
    write(
        &lib.join("buffer_file_uri/m.gltf"),
        gltf_json(&format!("file://{}", abs_bin.display()), bin.len(), 12, None),
    );
    sidecar(&lib, "image_outside", "m.gltf");
    write(&lib.join("image_outside/m.bin"), &bin);
    write(
        &lib.join("image_outside/m.gltf"),
        gltf_json("m.bin", bin.len(), 12, Some(secret_png.to_str().unwrap())),
    );
    sidecar(&lib, "mtl_outside", "m.obj");
    write(
        &lib.join("mtl_outside/m.obj"),
        format!("mtllib ../../outside/secret.mtl\nusemtl a\n{TRIANGLE_OBJ}"),
    );
    sidecar(&lib, "texture_outside", "m.obj");
    write(
        &lib.join("texture_outside/m.mtl"),
        format!("newmtl a\nKd 1 1 1\nmap_Kd {}\n", secret_png.display()),
    );
    write(
        &lib.join("texture_outside/m.obj"),
        format!("mtllib m.mtl\nusemtl a\nvt 0 0\nvt 1 0\nvt 0 1\n{TRIANGLE_OBJ}"),
    );
    sidecar(&lib, "model_absolute", outside.join("asset/m.obj").to_str().unwrap());
    sidecar(&lib, "model_link", "m.obj");
    std::os::unix::fs::symlink(outside.join("asset/m.obj"), lib.join("model_link/m.obj")).unwrap();
    // A whole asset folder that is a symlink to the outside.
    write(
        &outside.join("linked/asset.json"),
        r#"{"id":"linked_folder","model":"m.obj","category":"box","retrieval_class":"box","scaling_strategy":"ISOTROPIC"}"#,
    );
    write(&outside.join("linked/m.obj"), TRIANGLE_OBJ);
    std::os::unix::fs::symlink(outside.join("linked"), lib.join("linked_folder")).unwrap();

    let out = tmp.path().join("cat");
    let report = ingest(&lib, &out, &IngestOptions::default()).unwrap();
    assert_eq!(report.ingested, vec!["good_gltf", "good_obj"], "{:#?}", report.failures);
    let reason_of = |needle: &str| -> String {
        report
            .failures
            .iter()
            .find(|f| f.asset.as_deref() == Some(needle) || f.file.to_string_lossy().contains(needle))
            .map(|f| f.reason.clone())
            .unwrap_or_else(|| panic!("no failure reported for {needle}: {:#?}", report.failures))
    };
    for (asset, words) in [
        ("buffer_parent", "resolves outside the asset's folder"),
        ("buffer_absolute", "absolute path"),
        ("buffer_file_uri", "is a URI"),
        ("mtl_outside", "resolves outside the asset's folder"),
        ("texture_outside", "absolute path"),
        ("model_absolute", "outside the asset's folder"),
        ("model_link", "outside the asset's folder"),
        ("linked_folder", "symlink leads outside the library"),
    ] {
        let reason = reason_of(asset);
        assert!(reason.contains(words), "{asset}: {reason}");
    }
    // The image outside is refused: its asset keeps its colour, and no outside pixel is copied.
    let records = read_catalog(&out).unwrap();
    assert_eq!(records.len(), 2);
    let glb = std::fs::read(out.join("meshes/good_gltf.glb")).unwrap();
    assert!(glb.len() > 100);
    assert!(
        !report.ingested.iter().any(|a| a == "image_outside"),
        "an asset naming an outside image is refused: {:#?}",
        report.failures
    );
    assert!(reason_of("image_outside").contains("absolute path"));
}

/// Regression: out-of-range indices with no normals panicked in `compute_normals`, before
/// validation, and took every other asset of the run with it.
#[test]
fn a_model_with_out_of_range_indices_fails_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    let mut bad_indices = TETRA;
    bad_indices[5] = 4000;
    let bin = tetra_bin(&bad_indices);
    sidecar(&lib, "bad_gltf", "m.gltf");
    write(&lib.join("bad_gltf/m.bin"), &bin);
    write(&lib.join("bad_gltf/m.gltf"), gltf_json("m.bin", bin.len(), 12, None));
    sidecar(&lib, "bad_obj", "m.obj");
    write(&lib.join("bad_obj/m.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n");
    sidecar(&lib, "bad_uri", "m.gltf");
    write(
        &lib.join("bad_uri/m.gltf"),
        gltf_json("%FF%FE.bin", bin.len(), 12, None),
    );
    sidecar(&lib, "good", "m.obj");
    write(&lib.join("good/m.obj"), TRIANGLE_OBJ);
    let report = ingest(&lib, &tmp.path().join("cat"), &IngestOptions::default()).unwrap();
    assert_eq!(report.ingested, vec!["good"], "{:#?}", report.failures);
    let reasons: Vec<String> = report.failures.iter().map(|f| f.reason.clone()).collect();
    assert!(
        reasons.iter().any(|r| r.contains("names a vertex past the 4")),
        "{reasons:#?}"
    );
    assert!(reasons.iter().any(|r| r.contains("UTF-8")), "{reasons:#?}");
    assert_eq!(report.failures.len(), 3, "{reasons:#?}");
}

#[test]
fn a_symlink_loop_in_the_library_is_walked_once() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    sidecar(&lib, "good", "m.obj");
    write(&lib.join("good/m.obj"), TRIANGLE_OBJ);
    std::os::unix::fs::symlink(".", lib.join("good/again")).unwrap();
    std::os::unix::fs::symlink("..", lib.join("good/up")).unwrap();
    std::os::unix::fs::symlink(".", lib.join("self")).unwrap();
    let report = ingest(&lib, &tmp.path().join("cat"), &IngestOptions::default()).unwrap();
    assert_eq!(report.ingested, vec!["good"], "{:#?}", report.failures);
    assert!(report.failures.is_empty(), "{:#?}", report.failures);
}
