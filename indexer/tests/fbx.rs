//! FBX models from two exporters (Blender 3.4, assimp 5.2; `tests/fixtures/fbx/make_*.{py,sh}`)
//! against the chair every fixture holds: a seat 0.50 m wide, 0.40 m deep, 0.45 m high, and a back
//! 0.50 × 0.05 × 0.45 m on its rear edge. Loaded, each must come out in the loaders' frame
//! (+Y up, front +Z, metres) whatever the file's axes, unit and node transforms.

use std::path::{Path, PathBuf};

use glam::Vec3;
use imaginarium_indexer::ingest::load::load_model;
use imaginarium_indexer::ingest::{IngestOptions, ingest, read_catalog};
use imaginarium_shared::mesh::Mesh;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .join("tests/fixtures/fbx")
        .join(name)
}

fn bounds(mesh: &Mesh) -> (Vec3, Vec3) {
    let b = mesh.bounds().expect("a mesh with vertices");
    (b.min, b.max)
}

/// The centre of the vertices above the seat (the back's), relative to the bounds' centre.
fn back_offset(mesh: &Mesh) -> Vec3 {
    let (min, max) = bounds(mesh);
    let seat_top = min.y + 0.5 * (max.y - min.y) + 0.01;
    let above: Vec<Vec3> = mesh
        .primitives
        .iter()
        .flat_map(|p| p.positions.iter().map(|&v| Vec3::from(v)))
        .filter(|v| v.y > seat_top)
        .collect();
    assert!(!above.is_empty());
    above.iter().sum::<Vec3>() / above.len() as f32 - (min + max) * 0.5
}

fn assert_near(a: Vec3, b: Vec3, what: &str) {
    assert!((a - b).abs().max_element() < 2e-3, "{what}: {a} is not {b}");
}

/// The chair standing upright, facing +Z, in metres.
fn assert_upright_facing_z(name: &str) -> Mesh {
    let mesh = load_model(&fixture(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .mesh;
    let (min, max) = bounds(&mesh);
    assert_near(max - min, Vec3::new(0.50, 0.90, 0.40), &format!("{name} size"));
    assert!(
        back_offset(&mesh).z < -0.15,
        "{name}: the back is not behind (−Z): {}",
        back_offset(&mesh)
    );
    mesh
}

#[test]
fn blender_y_up_metres_with_an_embedded_texture() {
    let mesh = assert_upright_facing_z("blender_yup_m.fbx");
    let wood = mesh
        .materials
        .iter()
        .find(|m| m.name == "wood")
        .expect("material 'wood'");
    assert_near(
        Vec3::from_slice(&wood.base_color[..3]),
        Vec3::new(0.8, 0.2, 0.1),
        "wood colour",
    );
    let fabric = mesh
        .materials
        .iter()
        .find(|m| m.name == "fabric")
        .expect("material 'fabric'");
    let texture = fabric.texture.as_ref().expect("the embedded 2 × 2 texture");
    assert_eq!((texture.width, texture.height), (2, 2));
    assert_eq!(&texture.rgba[..4], &[255, 0, 0, 255], "its first pixel is red");
    let textured = mesh
        .primitives
        .iter()
        .find(|p| mesh.materials[p.material].name == "fabric")
        .unwrap();
    assert_eq!(
        textured.uvs.len(),
        textured.positions.len(),
        "UVs for the textured part"
    );
}

#[test]
fn blender_z_up_centimetres() {
    assert_upright_facing_z("blender_zup_cm.fbx");
}

#[test]
fn assimp_centimetres_from_an_obj() {
    let mesh = assert_upright_facing_z("assimp_cm.fbx");
    let colour = |name: &str| {
        let m = mesh
            .materials
            .iter()
            .find(|m| m.name == name)
            .unwrap_or_else(|| panic!("material {name}"));
        Vec3::from_slice(&m.base_color[..3])
    };
    assert_near(colour("wood"), Vec3::new(0.8, 0.2, 0.1), "wood");
    assert_near(colour("fabric"), Vec3::new(0.1, 0.3, 0.9), "fabric");
    // Outward normals: every triangle's winding agrees with its stored normal.
    for p in &mesh.primitives {
        for t in p.indices.chunks_exact(3) {
            let v = |i: u32| Vec3::from(p.positions[i as usize]);
            let face = (v(t[1]) - v(t[0])).cross(v(t[2]) - v(t[0]));
            let stored = Vec3::from(p.normals[t[0] as usize]);
            assert!(face.dot(stored) > 0.0, "winding against the normal");
        }
    }
}

/// Both parts are children of an empty at Blender (1, 2, 0), turned +90° about Blender's up and
/// scaled 2 (the parts are half size): the chair faces Blender's +X, which is +X here, and stands
/// at x = 1, z = −2 (Blender's +Y is −Z here).
#[test]
fn node_transforms_are_applied() {
    let mesh = load_model(&fixture("blender_parented.fbx")).unwrap().mesh;
    let (min, max) = bounds(&mesh);
    assert_near(max - min, Vec3::new(0.40, 0.90, 0.50), "size of the turned chair");
    assert_near((min + max) * 0.5, Vec3::new(1.0, 0.45, -2.0), "where it stands");
    assert!(back_offset(&mesh).x < -0.15, "faces +X: {}", back_offset(&mesh));
}

#[test]
fn ascii_fbx_is_refused_with_the_reason() {
    let err = load_model(&fixture("assimp_ascii.fbx"))
        .err()
        .expect("ASCII is not read")
        .to_string();
    assert!(err.contains("ASCII FBX"), "{err}");
}

#[test]
fn truncated_and_bomb_files_fail_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("blender_yup_m.fbx")).unwrap();
    for cut in [30, bytes.len() / 3, bytes.len() / 2, bytes.len() - 200] {
        let path = tmp.path().join(format!("cut_{cut}.fbx"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        assert!(load_model(&path).is_err(), "a file cut at {cut} bytes loads");
    }
    // Flip bytes through the middle of the file: an error or a mesh, never a panic.
    for at in (100..bytes.len()).step_by(997) {
        let mut bad = bytes.clone();
        bad[at] ^= 0xA5;
        let path = tmp.path().join("flipped.fbx");
        std::fs::write(&path, &bad).unwrap();
        let _ = load_model(&path);
    }
}

#[test]
fn an_fbx_asset_is_ingested_at_its_own_units() {
    let lib = tempfile::tempdir().unwrap();
    let dir = lib.path().join("chair_fbx");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(fixture("assimp_cm.fbx"), dir.join("chair.fbx")).unwrap();
    std::fs::write(
        dir.join("asset.json"),
        r#"{"id":"chair_fbx","model":"chair.fbx","category":"chair","retrieval_class":"chair","scaling_strategy":"ISOTROPIC"}"#,
    )
    .unwrap();
    let out = tempfile::tempdir().unwrap();
    let report = ingest(lib.path(), out.path(), &IngestOptions::default()).unwrap();
    assert!(report.failures.is_empty(), "{:#?}", report.failures);
    let record = &read_catalog(out.path()).unwrap()[0];
    // The canonical frame is x width, y depth, z height; no size_m, so the file's unit decides.
    assert_near(
        Vec3::from(record.extent_m),
        Vec3::new(0.50, 0.40, 0.90),
        "canonical extent",
    );
}

/// A concave n-gon (Blender keeps it as one polygon): covered exactly once, in one winding.
#[test]
fn concave_polygons_are_triangulated_inside_their_outline() {
    let mesh = load_model(&fixture("blender_ngon.fbx")).unwrap().mesh;
    let p = &mesh.primitives[0];
    let corner = |i: u32| Vec3::from(p.positions[i as usize]);
    let normals: Vec<Vec3> = p
        .indices
        .chunks_exact(3)
        .map(|t| (corner(t[1]) - corner(t[0])).cross(corner(t[2]) - corner(t[0])))
        .collect();
    let area: f32 = normals.iter().map(|n| 0.5 * n.length()).sum();
    // The "C": 0.3 × 0.3 m less a 0.2 × 0.1 m notch = 0.07 m²; a fan from its first corner covers 0.11.
    assert!((area - 0.07).abs() < 1e-4, "area {area}");
    assert!(normals.iter().all(|n| n.dot(normals[0]) > 0.0), "one winding");
    // Blender's +Z (the C's normal) is +Y here.
    assert!(normals[0].normalize().y > 0.99, "{}", normals[0]);
}

/// One geometry with two materials: the material layer assigns each polygon its slot.
#[test]
fn polygons_get_the_material_their_layer_names() {
    let mesh = load_model(&fixture("blender_two_materials.fbx")).unwrap().mesh;
    let named = |p: &imaginarium_shared::mesh::Primitive| mesh.materials[p.material].name.clone();
    let red: Vec<_> = mesh.primitives.iter().filter(|p| named(p) == "red").collect();
    let grey: Vec<_> = mesh.primitives.iter().filter(|p| named(p) == "grey").collect();
    assert_eq!(red.iter().map(|p| p.triangle_count()).sum::<usize>(), 2, "the top face");
    assert_eq!(
        grey.iter().map(|p| p.triangle_count()).sum::<usize>(),
        10,
        "the other five"
    );
    // The red face is the top: Blender's +Z is +Y here.
    assert!(
        red[0].positions.iter().all(|v| (v[1] - 0.5).abs() < 1e-4),
        "{:?}",
        red[0].positions
    );
}
