//! Cheap fuzzing of every parser that reads user files: random and mutated bytes must give errors,
//! never panics. Deterministic (seeded), so a failure reproduces.

use std::path::Path;

use imaginarium_indexer::ingest::{IngestOptions, ingest, load::load_model};
use imaginarium_indexer::library::write_library;
use rand::{Rng, SeedableRng};

fn mutate(bytes: &[u8], rng: &mut impl Rng) -> Vec<u8> {
    let mut out = bytes.to_vec();
    match rng.random_range(0..4) {
        0 => out.truncate(rng.random_range(0..=out.len())),
        1 => {
            for _ in 0..rng.random_range(1..16) {
                if !out.is_empty() {
                    let i = rng.random_range(0..out.len());
                    out[i] = rng.random();
                }
            }
        }
        2 => {
            let at = rng.random_range(0..=out.len());
            let junk: Vec<u8> = (0..rng.random_range(1..64)).map(|_| rng.random()).collect();
            out.splice(at..at, junk);
        }
        _ => out = (0..rng.random_range(0..256)).map(|_| rng.random()).collect(),
    }
    out
}

fn try_load(dir: &Path, name: &str, bytes: &[u8]) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    // Ok or Err both fine; a panic fails the test.
    let _ = load_model(&path).map(|m| m.mesh.validate("fuzz"));
}

#[test]
fn mutated_models_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let lib = tmp.path().join("lib");
    write_library(&lib).unwrap();
    let glb = std::fs::read(lib.join("office_chair_01/model.glb")).unwrap();
    let obj =
        b"mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nusemtl a\nf 1/1/1 2/2/1 3/3/1\n"
            .to_vec();
    std::fs::write(
        tmp.path().join("m.mtl"),
        "newmtl a\nKd 0.5 0.2 0.1\nmap_Kd missing.png\n",
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    for i in 0..300 {
        try_load(tmp.path(), &format!("f{i}.glb"), &mutate(&glb, &mut rng));
        try_load(tmp.path(), &format!("f{i}.obj"), &mutate(&obj, &mut rng));
    }
}

#[test]
fn mutated_metadata_and_catalogs_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let sidecar = br#"{"id":"a","model":"m.obj","category":"c","retrieval_class":"r","scaling_strategy":"ISOTROPIC","size_m":[1,2,3],"subspaces":[{"name":"s","center":[0,0,0],"size":[1,1,1]}]}"#.to_vec();
    let csv = b"id,name_en,bbx,caption_en,class_en,retrieval_class_en,scaling_strategy,inner_placement,alignToWallNormal,license\na,A,\"[1,2,3]\",x,c,r,RADIAL,\"[[0,0,0,1,1,1]]\",True,CC0\n".to_vec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for i in 0..150 {
        let dir = tmp.path().join(format!("lib{i}"));
        std::fs::create_dir_all(dir.join("a")).unwrap();
        std::fs::write(dir.join("a/asset.json"), mutate(&sidecar, &mut rng)).unwrap();
        std::fs::write(dir.join("a/m.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let _ = ingest(&dir, &tmp.path().join(format!("cat{i}")), &IngestOptions::default()).unwrap();
        let cdir = tmp.path().join(format!("csv{i}"));
        std::fs::create_dir_all(&cdir).unwrap();
        std::fs::write(cdir.join("catalog.csv"), mutate(&csv, &mut rng)).unwrap();
        std::fs::write(cdir.join("a.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let _ = ingest(&cdir, &tmp.path().join(format!("ccat{i}")), &IngestOptions::default()).unwrap();
    }
}

#[test]
fn obj_with_a_texture_keeps_it_and_flips_v() {
    let tmp = tempfile::tempdir().unwrap();
    let img = image::RgbaImage::from_fn(4, 4, |x, y| image::Rgba([(x * 60) as u8, (y * 60) as u8, 0, 255]));
    img.save(tmp.path().join("tex.png")).unwrap();
    std::fs::write(tmp.path().join("m.mtl"), "newmtl a\nKd 1 1 1\nmap_Kd tex.png\n").unwrap();
    std::fs::write(
        tmp.path().join("m.obj"),
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl a\nf 1/1 2/2 3/3\n",
    )
    .unwrap();
    let model = load_model(&tmp.path().join("m.obj")).unwrap();
    let prim = &model.mesh.primitives[0];
    let tex = model.mesh.materials[prim.material]
        .texture
        .as_ref()
        .expect("texture loaded");
    assert_eq!((tex.width, tex.height), (4, 4));
    // OBJ v runs bottom-up; ours top-down.
    assert_eq!(prim.uvs[0], [0.0, 1.0]);
    assert_eq!(prim.uvs[2], [0.0, 0.0]);
    assert!(
        model.files.iter().any(|f| f.ends_with("tex.png")),
        "the texture is part of the content hash"
    );
}
