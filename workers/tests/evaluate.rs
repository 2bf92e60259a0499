//! The paper's tables reproduced from Rust code, without the binary: the evaluation harness on a
//! few procedural scenes of the built-in library.

use imaginarium_tests::fixtures;

use imaginarium_indexer::ingest::read_catalog;
use imaginarium_workers::evaluate::harness::{EvalConfig, EvalLevel, EvalLibrary, Evaluation, ROTATION_ABLATION};
use imaginarium_workers::guide::procedural::ProceduralGuide;
use imaginarium_workers::pipeline::Pipeline;

#[test]
fn fidelity_and_both_ablations_come_back_as_typed_tables() {
    let (catalog, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let library = EvalLibrary::prepare(&catalog, &index, EvalLevel::Instance).unwrap();
    assert_eq!((&library.target, &library.guides), (&catalog, &catalog));
    let mut pipeline = Pipeline::open(&library.target, &library.index).unwrap();
    let mut guides = ProceduralGuide::new(&library.guides).unwrap();
    let config = EvalConfig {
        scenes: 2,
        seed: 7,
        size: 256,
        ..Default::default()
    };
    let mut evaluation = Evaluation::new(&mut pipeline, &mut guides, config);

    // Table 3: every visible true object scored once, split into primary and secondary rows.
    let report = evaluation.fidelity().unwrap();
    let t = &report.table;
    assert!(t.all.objects >= 6, "{t:?}");
    assert_eq!(t.all.objects, report.objects.len());
    assert_eq!(t.primary.objects + t.secondary.objects, t.all.objects);
    assert_eq!(report.object_seeds.len(), report.objects.len());
    assert!(report.object_seeds.iter().all(|s| [7, 8].contains(s)));
    assert_eq!(report.refinement, ["local", "global", "physics"]);
    assert!(t.all.recovery > 0.9, "{t:?}");
    assert!(t.all.rotation_auc_60 > 0.6 && t.all.translation_auc_05 > 0.5, "{t:?}");
    assert_eq!(report.reconstruction_ms.len(), 2);
    assert!(report.reconstruction_ms[0] <= report.reconstruction_ms[1]);
    assert!(report.physical.supported <= report.physical.objects);
    let json = report.to_json().unwrap();
    assert_eq!(json["objects"].as_array().unwrap().len(), report.objects.len());
    assert_eq!(json["rows"]["all"]["objects"], t.all.objects);
    assert_eq!(json["level"], "instance");
    // Same scenes, same index: the same scores.
    let again = evaluation.fidelity().unwrap();
    assert_eq!(again.to_json().unwrap()["objects"], json["objects"]);

    // Table 7: one row per combination of rotation stages, each over the recovered objects.
    let rows = evaluation.rotation_ablation().unwrap();
    assert_eq!(
        rows.iter().map(|r| r.name).collect::<Vec<_>>(),
        ROTATION_ABLATION.map(|r| r.0)
    );
    for r in &rows {
        assert!(!r.errors.is_empty(), "{}", r.name);
        assert!((0.0..=1.0).contains(&r.auc_60()), "{}", r.name);
        assert!(r.accuracy(5.0) <= r.accuracy(45.0), "{}", r.name);
    }
    let fit = rows.iter().find(|r| r.name == "geometry + fit").unwrap();
    assert!(fit.auc_60() > 0.6, "{}", fit.auc_60());

    // Table 8: the unrefined layout and each stage on the one before.
    let ablation = evaluation.refinement_ablation().unwrap();
    let names: Vec<&str> = ablation.rows.iter().map(|r| r.name).collect();
    assert_eq!(names, ["initial", "+ local", "+ global", "+ physics"]);
    assert!(
        ablation
            .rows
            .iter()
            .all(|r| r.ms.len() == 2 && r.objects == ablation.rows[0].objects)
    );
    assert!(ablation.rows[0].ms.iter().all(|&ms| ms == 0.0));
    let (initial, physics) = (&ablation.rows[0], &ablation.rows[3]);
    assert!(
        physics.supported >= initial.supported,
        "{} < {}",
        physics.supported,
        initial.supported
    );
    assert!(ablation.median_total_ms() > 0.0);
}

#[test]
fn category_level_holds_one_variant_of_every_category_out() {
    let tmp = tempfile::tempdir().unwrap();
    let catalog = fixtures::builtin_catalog(tmp.path());
    let library = EvalLibrary::prepare(&catalog, &tmp.path().join("index"), EvalLevel::Category).unwrap();
    let ids = |c: &std::path::Path| {
        read_catalog(c)
            .unwrap()
            .into_iter()
            .map(|r| r.meta.id)
            .collect::<Vec<_>>()
    };
    let (target, guides, all) = (ids(&library.target), ids(&library.guides), ids(&catalog));
    assert!(
        !guides.is_empty() && guides.iter().all(|id| id.ends_with("_02")),
        "{guides:?}"
    );
    assert!(target.iter().all(|id| !id.ends_with("_02")));
    assert_eq!(target.len() + guides.len(), all.len());
    assert_eq!(library.index, tmp.path().join("index.target"));
    assert_eq!("category".parse::<EvalLevel>().unwrap(), EvalLevel::Category);
    assert!("room".parse::<EvalLevel>().unwrap_err().contains("instance, category"));
}

#[test]
fn true_scene_graph_hints_are_the_guides_own_relations_and_cost_no_graph_score() {
    use imaginarium_workers::evaluate::harness::truth_hints;
    use imaginarium_workers::guide::GuideRequest;
    let (catalog, index) = fixtures::shared_builtin_index(std::path::Path::new(env!("CARGO_TARGET_TMPDIR")), 96);
    let mut guides = ProceduralGuide::new(&catalog).unwrap();
    let guide = guides
        .draw(&GuideRequest {
            prompt: "a living room with a sofa, a coffee table with a vase and a picture on the wall".into(),
            seed: 4,
            size: 256,
            ..Default::default()
        })
        .unwrap();
    let truth = guide.truth.unwrap();
    let hints = truth_hints(&truth);
    assert_eq!(hints.len(), truth.objects.len());
    for h in &hints {
        let o = &truth.objects[h.instance as usize - 1];
        assert_eq!(guide.observation.labels[&h.instance], o.category);
        assert_eq!(h.relation, o.relation);
        let parent = h.parent.map(|p| truth.objects[p as usize - 1].id.clone());
        assert_eq!(parent, o.parent, "{}", o.id);
    }

    let mut pipeline = Pipeline::open(&catalog, &index).unwrap();
    let mut graph = |truth_hints| {
        let config = EvalConfig {
            scenes: 2,
            seed: 7,
            size: 256,
            truth_hints,
            ..Default::default()
        };
        let report = Evaluation::new(&mut pipeline, &mut guides, config).fidelity().unwrap();
        assert_eq!(report.to_json().unwrap()["truth_hints"], truth_hints);
        report.table.all.scene_graph
    };
    let (plain, hinted) = (graph(false), graph(true));
    assert!(hinted >= plain, "{hinted} < {plain}");
}
