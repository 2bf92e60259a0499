//! Index builds on a small catalog: incremental re-indexing, shards and merge, the feature store
//! read back by pyarrow, and clear errors.

use std::path::Path;

use imaginarium_indexer::ann::{AnnBackend, AnnParams};
use imaginarium_indexer::index::{AssetIndex, IndexOptions, Shard, build_index, merge_shards};
use imaginarium_indexer::ingest::{IngestOptions, ingest};
use imaginarium_indexer::library::write_library;
use imaginarium_indexer::render::Framing;

/// A catalog of a few built-in assets (two categories of one class, and others).
fn small_catalog(root: &Path, ids: &[&str]) -> std::path::PathBuf {
    let all = root.join("all");
    write_library(&all).unwrap();
    let lib = root.join("lib");
    for id in ids {
        let dst = lib.join(id);
        std::fs::create_dir_all(&dst).unwrap();
        for f in ["asset.json", "model.glb"] {
            std::fs::copy(all.join(id).join(f), dst.join(f)).unwrap();
        }
    }
    let cat = root.join("cat");
    let report = ingest(&lib, &cat, &IngestOptions::default()).unwrap();
    assert!(report.failures.is_empty());
    cat
}

fn options() -> IndexOptions {
    IndexOptions {
        framing: Framing {
            size_px: 64,
            ..Framing::default()
        },
        ..Default::default()
    }
}

/// The bytes of an index's feature store.
fn feature_store(index: &Path) -> Vec<u8> {
    std::fs::read(index.join("features-classical.parquet")).unwrap()
}

const IDS: [&str; 4] = ["dining_chair_01", "dining_chair_02", "office_chair_01", "sofa_01"];

#[test]
fn reindexing_skips_unchanged_assets_and_redoes_changed_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &IDS);
    let out = tmp.path().join("index");
    let first = build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    assert_eq!((first.indexed, first.rendered, first.reused), (4, 4, 0));
    assert!(first.failures.is_empty(), "{:?}", first.failures);
    assert_eq!(first.views_rendered, 4 * 182);

    let again = build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    assert!(again.up_to_date);
    assert_eq!(again.views_rendered, 0);

    // Change one asset's metadata (its content hash changes) and re-ingest: one between unchanged
    // ones, so that the new store interleaves rows copied from the old store with rendered ones.
    let sidecar = tmp.path().join("lib/dining_chair_02/asset.json");
    let text = std::fs::read_to_string(&sidecar)
        .unwrap()
        .replace("\"caption\": \"", "\"caption\": \"Changed: ");
    std::fs::write(&sidecar, text).unwrap();
    ingest(&tmp.path().join("lib"), &cat, &IngestOptions::default()).unwrap();
    let changed = build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    assert_eq!((changed.rendered, changed.reused, changed.views_rendered), (1, 3, 182));
    let fresh = tmp.path().join("fresh");
    build_index(&cat, &fresh, &options(), &|_, _| {}).unwrap();
    assert!(
        feature_store(&out) == feature_store(&fresh),
        "the incremental store is the one a fresh build writes"
    );

    let forced = build_index(
        &cat,
        &out,
        &IndexOptions {
            force: true,
            ..options()
        },
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(forced.rendered, 4);

    // Other render settings invalidate everything.
    let resized = build_index(
        &cat,
        &out,
        &IndexOptions {
            framing: Framing {
                size_px: 48,
                ..Framing::default()
            },
            ..options()
        },
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(resized.rendered, 4);
}

#[test]
fn the_graph_backend_is_chosen_at_build_and_a_damaged_graph_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &IDS);
    let out = tmp.path().join("index");
    build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    assert!(out.join("retrieval.hnsw.graph").is_file() && out.join("retrieval.hnsw.data").is_file());
    let with = |backend| IndexOptions {
        ann: AnnParams {
            backend,
            ..AnnParams::default()
        },
        ..options()
    };
    // Another backend on the same features: only the graph is rebuilt, the old one's files go.
    let switched = build_index(&cat, &out, &with(AnnBackend::Usearch), &|_, _| {}).unwrap();
    assert_eq!((switched.rendered, switched.views_rendered), (0, 0));
    assert!(out.join("retrieval.usearch").is_file());
    assert!(!out.join("retrieval.hnsw.graph").exists() && !out.join("retrieval.hnsw.data").exists());
    let index = AssetIndex::open(&out, None).unwrap();
    assert_eq!(index.manifest.ann.backend, AnnBackend::Usearch);
    let graph = index.graph().unwrap();
    assert_eq!(graph.len(), 4 * 20);
    for id in IDS {
        let q = index.retrieval_vectors(id)[3];
        let best = graph.search(q, 1)[0];
        assert!((best.similarity - 1.0).abs() < 1e-4, "{id}: {best:?}");
        assert_eq!(index.retrieval().row(best.row), q);
    }
    assert!(
        build_index(&cat, &out, &with(AnnBackend::Usearch), &|_, _| {})
            .unwrap()
            .up_to_date
    );
    // Many queries at once, over every thread: each its own answer, in order.
    let queries = imaginarium_indexer::ann::FlatVectors::from_rows(
        &IDS.iter()
            .map(|id| index.retrieval_vectors(id)[5].to_vec())
            .collect::<Vec<_>>(),
    );
    let one_by_one: Vec<_> = (0..queries.len()).map(|q| graph.search(queries.row(q), 3)).collect();
    assert_eq!(graph.search_batch(&queries, 3), one_by_one);
    // Half floats: the graph is rebuilt (the manifest names the storage), the same rows are found,
    // with similarities good to about three decimals.
    let half = build_index(&cat, &out, &with(AnnBackend::UsearchF16), &|_, _| {}).unwrap();
    assert!(!half.up_to_date && half.rendered == 0, "{half:?}");
    let index = AssetIndex::open(&out, None).unwrap();
    assert_eq!(index.manifest.ann.backend, AnnBackend::UsearchF16);
    let graph = index.graph().unwrap();
    for id in IDS {
        let q = index.retrieval_vectors(id)[3];
        let best = graph.search(q, 1)[0];
        assert!((best.similarity - 1.0).abs() < 3e-3, "{id}: {best:?}");
        assert_eq!(index.retrieval().row(best.row), q);
    }

    // A damaged graph of any backend is refused by name, before its library reads it (hnsw_rs
    // would panic, or exit the process, on a truncated file).
    for (backend, file) in [
        (AnnBackend::Usearch, "retrieval.usearch"),
        (AnnBackend::HnswRsPacked, "retrieval.hnswpack"),
        (AnnBackend::HnswRs, "retrieval.hnsw.data"),
        (AnnBackend::HnswRs, "retrieval.hnsw.graph"),
    ] {
        build_index(&cat, &out, &with(backend), &|_, _| {}).unwrap();
        let path = out.join(file);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = AssetIndex::open(&out, None).err().expect("damaged graph").to_string();
        assert!(err.contains(file) && err.contains("damaged"), "{err}");
        // Indexing again notices the damage and rebuilds the graph, not the features.
        let again = build_index(&cat, &out, &with(backend), &|_, _| {}).unwrap();
        assert!(!again.up_to_date && again.rendered == 0, "{again:?}");
        AssetIndex::open(&out, None).unwrap();
    }
}

#[test]
fn templates_are_rendered_as_large_as_the_extractor_reads_and_still_find_their_pose() {
    use imaginarium_indexer::features::ExtractorSpec;
    use imaginarium_indexer::render::{GpuContext, Renderer};
    use imaginarium_shared::geometry::ViewSet;

    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &["sofa_01"]);
    let at = |size_px, template_size| IndexOptions {
        framing: Framing {
            size_px,
            ..Framing::default()
        },
        template_size,
        ..Default::default()
    };
    // The classical extractor reads a 64² crop: its templates are rendered at 128², the retrieval
    // views at the asked 256²; views.parquet records each view's own camera.
    let out = tmp.path().join("index");
    build_index(&cat, &out, &at(256, None), &|_, _| {}).unwrap();
    let index = AssetIndex::open(&out, Some("classical")).unwrap();
    let framing = index.manifest.framing;
    assert_eq!(framing.template_size_px, Some(128));
    assert_eq!(
        (framing.size_of(ViewSet::Dodeca20), framing.size_of(ViewSet::Pose162)),
        (256, 128)
    );
    let views = std::process::Command::new("python3")
        .args(["-c", "import pyarrow.parquet as pq, sys; t = pq.read_table(sys.argv[1]).to_pydict(); print(sorted(set(zip(t['view_set'], t['image_size'], [round(f) for f in t['fx']]))))"])
        .arg(out.join("views.parquet"))
        .output()
        .unwrap();
    let views = String::from_utf8_lossy(&views.stdout);
    let fx = |side| imaginarium_shared::geometry::Intrinsics::from_fov(side, side, framing.fov).fx;
    assert_eq!(
        views.trim(),
        format!(
            "[('dodeca20', 256, {}), ('pose162', 128, {})]",
            fx(256).round(),
            fx(128).round()
        ),
    );

    // A query seen at 256² from a template's direction matches that template (or one as close).
    let rec = &index.assets[0];
    let mesh = imaginarium_indexer::ingest::load_canonical_mesh(&cat, rec).unwrap();
    let extent = mesh.bounds().unwrap().size();
    let ctx = GpuContext::new().unwrap();
    let mut renderer = Renderer::new(&ctx);
    renderer.settings.background = [0.0; 3];
    let extractor = ExtractorSpec::Classical.build().unwrap();
    let templates = index.templates("sofa_01").unwrap();
    let poses = index.views(ViewSet::Pose162);
    for k in [3, 40, 97, 150] {
        let cam = framing.camera(extent, poses[k].direction);
        let view = imaginarium_indexer::index::render_asset(&ctx, &mut renderer, &mesh, &[cam]).unwrap();
        let grid = imaginarium_indexer::index::view_features(extractor.as_ref(), &view[0], cam.intrinsics.fx)
            .unwrap()
            .grid;
        let (best, _) = imaginarium_indexer::quality::best_template(templates, &grid).unwrap();
        let angle = poses[best].direction.angle_between(poses[k].direction).to_degrees();
        assert!(angle < 20.0, "view {k}: best template {best} is {angle:.1}° away");
    }

    // Asked for explicitly, and never larger than the retrieval views.
    let other = tmp.path().join("index-64");
    build_index(&cat, &other, &at(96, Some(64)), &|_, _| {}).unwrap();
    assert_eq!(
        AssetIndex::open(&other, None)
            .unwrap()
            .manifest
            .framing
            .template_size_px,
        Some(64)
    );
    let clamped = tmp.path().join("index-clamped");
    build_index(&cat, &clamped, &at(96, None), &|_, _| {}).unwrap();
    assert_eq!(
        AssetIndex::open(&clamped, None)
            .unwrap()
            .manifest
            .framing
            .template_size_px,
        None,
        "templates as large as the retrieval views leave the field unset, as older indexes did"
    );
}

#[test]
fn index_search_and_templates_work_and_errors_are_clear() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &IDS);
    let out = tmp.path().join("index");
    build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    let index = AssetIndex::open(&out, Some("classical")).unwrap();
    assert_eq!(index.assets.len(), 4);
    // Every asset's own retrieval views find it first.
    for id in IDS {
        for q in index.retrieval_vectors(id) {
            let hits = index.search(q, 2, None);
            assert_eq!(hits[0].asset_id, id);
            assert!((hits[0].score - 1.0).abs() < 1e-4);
        }
    }
    // Within a class only that class comes back.
    let q = index.retrieval_vectors("sofa_01")[0].to_vec();
    let chairs = index.search(&q, 5, Some("chair"));
    assert_eq!(chairs.len(), 3);
    assert!(chairs.iter().all(|h| h.asset_id.contains("chair")));
    assert_eq!(index.templates("sofa_01").unwrap().len(), 162);
    assert!(
        index
            .templates("sofa_01")
            .unwrap()
            .iter()
            .all(|g| g.len() == 8 * 8 * 16)
    );
    assert_eq!(index.views(imaginarium_shared::geometry::ViewSet::Pose162).len(), 162);

    let err = AssetIndex::open(&out, Some("onnx"))
        .err()
        .expect("extractor mismatch is an error")
        .to_string();
    assert!(err.contains("built with the 'classical' extractor"), "{err}");
    let err = AssetIndex::open(tmp.path(), None)
        .err()
        .expect("not an index")
        .to_string();
    assert!(err.contains("not an index"), "{err}");
    let err = imaginarium_indexer::features::ExtractorSpec::named("sift", None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown feature extractor 'sift'"), "{err}");
    // A manifest naming an extractor this build does not know is refused with the known ones.
    let err = serde_json::from_str::<imaginarium_indexer::features::ExtractorSpec>(r#"{"name":"sift"}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("sift") && err.contains("classical"), "{err}");
    let blocker = tmp.path().join("blocker");
    std::fs::write(&blocker, "x").unwrap();
    let err = build_index(&cat, &blocker.join("index"), &options(), &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("blocker"), "{err}");
}

#[test]
fn shards_partition_the_catalog_and_merge_into_the_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &IDS);
    let mut dirs = Vec::new();
    let mut total = 0;
    for i in 0..3 {
        let dir = tmp.path().join(format!("shard{i}"));
        let shard = Shard { index: i, count: 3 };
        let r = build_index(
            &cat,
            &dir,
            &IndexOptions {
                shard: Some(shard),
                ..options()
            },
            &|_, _| {},
        )
        .unwrap();
        total += r.indexed;
        if r.indexed > 0 {
            dirs.push(dir);
        }
    }
    assert_eq!(total, 4, "every asset in exactly one shard");
    let merged = tmp.path().join("merged");
    let paths: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
    assert_eq!(merge_shards(&paths, &merged).unwrap(), 4);
    let whole = tmp.path().join("whole");
    build_index(&cat, &whole, &options(), &|_, _| {}).unwrap();
    assert!(
        feature_store(&merged) == feature_store(&whole),
        "the merged store is the whole catalog's"
    );
    let index = AssetIndex::open(&merged, None).unwrap();
    assert_eq!(index.assets.len(), 4);
    assert!(index.manifest.shard.is_none());
    assert!("3/3".parse::<Shard>().is_err() && "1/0".parse::<Shard>().is_err() && "x".parse::<Shard>().is_err());
}

#[test]
fn feature_store_is_readable_by_pyarrow() {
    let tmp = tempfile::tempdir().unwrap();
    let cat = small_catalog(tmp.path(), &IDS[..1]);
    let out = tmp.path().join("index");
    build_index(&cat, &out, &options(), &|_, _| {}).unwrap();
    let script = "import sys, pyarrow.parquet as pq\n\
        f = pq.read_table(sys.argv[1] + '/features-classical.parquet')\n\
        v = pq.read_table(sys.argv[1] + '/views.parquet')\n\
        sets = f.column('view_set').to_pylist()\n\
        print(f.num_rows, sets.count('dodeca20'), sets.count('pose162'), len(f.column('grid')[40].as_py()), v.num_rows)";
    let out = std::process::Command::new("python3")
        .args(["-c", script])
        .arg(&out)
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "182 20 162 1024 182");
}
