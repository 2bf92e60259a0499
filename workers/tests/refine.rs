//! Refinement on hand-made layouts of built-in assets with known answers: floating and overlapping
//! objects are put on their supports and pulled apart, impossible scenes end with their violations
//! named (never a hang), support cycles are reported, physics drops a floating object onto the
//! floor without drifting, and the same layout refines to the same result.

use imaginarium_tests::fixtures;

use std::path::PathBuf;
use std::sync::OnceLock;

use glam::{Quat, Vec3};
use imaginarium_indexer::index::AssetIndex;
use imaginarium_shared::geometry::{CameraPose, Intrinsics, Plane};
use imaginarium_shared::layout::{
    CameraRecord, LAYOUT_VERSION, Layout, PlacedObject, Provenance, Relation, Room, SceneGraph, Wall,
};
use imaginarium_shared::timings::Stage;
use imaginarium_workers::refine::proxies::layout_proxies;
use imaginarium_workers::refine::{
    GlobalOptions, GlobalReport, RefineOptions, TrustRegion, refine, refine_global, settle,
};
use imaginarium_workers::shapes::ShapeCache;
use imaginarium_workers::validity::validity;

struct Fixture {
    _dir: tempfile::TempDir,
    catalog: PathBuf,
    index: AssetIndex,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (catalog, index_dir) = fixtures::builtin_index(dir.path(), 32);
        let index = AssetIndex::open(&index_dir, None).unwrap();
        assert_eq!(index.voxels.len(), 93, "every asset got a voxel proxy at index time");
        Fixture {
            _dir: dir,
            catalog,
            index,
        }
    })
}

fn shapes() -> ShapeCache {
    let f = fixture();
    ShapeCache::new(f.catalog.clone(), &f.index.assets)
}

fn extent(asset: &str) -> Vec3 {
    Vec3::from(fixture().index.asset(asset).unwrap().extent_m)
}

/// A `w` × `d` room centred on the origin, walls facing in.
fn room(w: f32, d: f32) -> Room {
    let wall = |p: Vec3, n: Vec3| {
        let along = n.cross(Vec3::Z);
        let half = if n.x.abs() > 0.5 { 0.5 * d } else { 0.5 * w };
        Wall {
            plane: Plane::from_point_normal(p, n),
            start: p - along * half,
            end: p + along * half,
        }
    };
    Room {
        floor: Plane::from_point_normal(Vec3::ZERO, Vec3::Z),
        walls: vec![
            wall(Vec3::new(0.0, 0.5 * d, 0.0), -Vec3::Y),
            wall(Vec3::new(0.5 * w, 0.0, 0.0), -Vec3::X),
            wall(Vec3::new(-0.5 * w, 0.0, 0.0), Vec3::X),
            wall(Vec3::new(0.0, -0.5 * d, 0.0), Vec3::Y),
        ],
        ceiling_height: 2.7,
    }
}

fn object(id: &str, asset: &str, at: Vec3, relation: Relation, parent: Option<&str>) -> PlacedObject {
    PlacedObject {
        id: id.into(),
        asset_id: asset.into(),
        category: asset.rsplit_once('_').map(|(c, _)| c.to_string()).unwrap_or_default(),
        rotation: Quat::IDENTITY,
        translation: at,
        scale: Vec3::ONE,
        parent: parent.map(str::to_owned),
        relation,
        subspace: None,
    }
}

fn layout(room: Room, objects: Vec<PlacedObject>) -> Layout {
    Layout {
        version: LAYOUT_VERSION,
        room,
        camera: CameraRecord {
            intrinsics: Intrinsics::from_fov(256, 256, 1.0),
            pose: CameraPose::look_at(Vec3::new(0.0, -2.4, 1.8), Vec3::new(0.0, 0.5, 0.5)),
        },
        objects,
        scene_graph: SceneGraph::default(),
        provenance: Provenance {
            seed: 7,
            ..Default::default()
        },
    }
}

/// Global refinement with the fixture index's proxies.
fn global(l: &mut Layout, options: &GlobalOptions) -> GlobalReport {
    let proxies = layout_proxies(&fixture().index, l);
    refine_global(l, &proxies, options)
}

#[test]
fn floating_and_overlapping_objects_are_supported_and_separated() {
    let shapes = shapes();
    let bed = extent("bed_01");
    let stand = extent("nightstand_01");
    // The nightstand overlaps the bed's side by half its width; the bed floats 12 cm; the lamp
    // floats 5 cm above the nightstand.
    let stand_at = Vec3::new(0.5 * bed.x, 0.0, 0.0);
    let scene = || {
        layout(
            room(5.0, 5.0),
            vec![
                object("bed", "bed_01", Vec3::new(0.0, 0.0, 0.12), Relation::Floor, None),
                object("stand", "nightstand_01", stand_at, Relation::Floor, None),
                object(
                    "lamp",
                    "table_lamp_01",
                    stand_at + Vec3::new(0.0, 0.0, stand.z + 0.05),
                    Relation::On,
                    Some("stand"),
                ),
            ],
        )
    };
    let mut l = scene();
    let before = validity(&l, &shapes);
    assert!(
        before.intersecting.contains(&("bed".to_string(), "stand".to_string())),
        "{before:?}"
    );
    assert_eq!(before.supported, 1, "only the nightstand stands: {before:?}");

    // The paper's annealing, free to move objects anywhere: this overlap lies across the camera
    // ray, which the default trust region does not let it clear (the next test).
    let unbounded = GlobalOptions {
        trust: None,
        ..Default::default()
    };
    let report = global(&mut l, &unbounded);
    let after = validity(&l, &shapes);
    assert_eq!(after.intersecting_pairs, 0, "{after:?} {report:?}");
    assert_eq!(after.supported, 3, "{after:?}");
    assert!(l.objects[0].translation.z.abs() < 1e-4, "the bed is on the floor");
    let lamp = &l.objects[2];
    let stand_now = &l.objects[1];
    assert!(
        (lamp.translation.z - stand.z).abs() < 0.01,
        "the lamp sits on the nightstand top: {} vs {}",
        lamp.translation.z,
        stand.z
    );
    assert!(
        (lamp.translation.truncate() - stand_now.translation.truncate()).length() < 0.5 * stand.x,
        "and stayed over it"
    );
    assert!(
        report.hard_after < report.hard_before && report.hard_after < 1e-6,
        "{report:?}"
    );
    assert!(report.largest_move_m < 1.0, "{report:?}");
    assert!(report.violations.is_empty(), "{:?}", report.violations);

    // Determinism: the same layout refines to the same result.
    let mut again = scene();
    global(&mut again, &unbounded);
    assert_eq!(again.objects, l.objects);
}

#[test]
fn annealing_moves_objects_only_as_far_as_the_guide_vouches() {
    let shapes = shapes();
    let bed = extent("bed_01");
    let stand = extent("nightstand_01");
    let trust = TrustRegion::GUIDE;
    let scene = |stand_at: Vec3| {
        layout(
            room(6.0, 6.0),
            vec![
                object("bed", "bed_01", Vec3::ZERO, Relation::Floor, None),
                object("stand", "nightstand_01", stand_at, Relation::Floor, None),
            ],
        )
    };
    let eye = scene(Vec3::ZERO).camera.pose.position;
    let moved = |l: &Layout, i: usize, from: Vec3| {
        let d = (l.objects[i].translation - from).with_z(0.0);
        let ray = (from - eye).with_z(0.0).normalize();
        (d.dot(ray).abs(), (d - ray * d.dot(ray)).length())
    };

    // 6 cm of overlap along the camera ray (the stand just behind the bed's foot, as a depth
    // error puts it): cleared, by moves along the ray within the depth's error.
    let behind = Vec3::new(0.0, 0.5 * (bed.y + stand.y) - 0.06, 0.0);
    let mut l = scene(behind);
    assert!(validity(&l, &shapes).intersecting_pairs > 0);
    let report = global(&mut l, &GlobalOptions::default());
    assert_eq!(validity(&l, &shapes).intersecting_pairs, 0, "{report:?}");
    for (i, from) in [(0, Vec3::ZERO), (1, behind)] {
        let (along, across) = moved(&l, i, from);
        let distance = (from - eye).length();
        assert!(across <= trust.across_m + 1e-4, "{i}: {across} m across the ray");
        assert!(
            along <= trust.along_m + trust.along_share * distance + 1e-4,
            "{i}: {along} m along"
        );
    }

    // Half the stand's width into the bed's side, across the ray: clearing it would push the
    // stand or the bed off their masks, so both stay within the region and the overlap is named.
    let beside = Vec3::new(0.5 * bed.x, 0.0, 0.0);
    let mut l = scene(beside);
    let report = global(&mut l, &GlobalOptions::default());
    for (i, from) in [(0, Vec3::ZERO), (1, beside)] {
        assert!(
            moved(&l, i, from).1 <= trust.across_m + 1e-4,
            "{i} moved {:?}",
            moved(&l, i, from)
        );
    }
    assert!(
        report
            .violations
            .iter()
            .any(|v| v.contains("bed and stand still intersect")),
        "{:?}",
        report.violations
    );
}

#[test]
fn a_support_far_from_where_the_depth_puts_an_object_is_not_snapped_to() {
    // A lamp whose support is a nightstand a metre below it (a wrong parent, or a pendant lamp
    // read as standing on something): it stays where it is, and the report says so; 10 cm above
    // the same nightstand, it is put on it.
    let stand = extent("nightstand_01");
    for (gap, snapped) in [(1.0, false), (0.1, true)] {
        let mut l = layout(
            room(5.0, 5.0),
            vec![
                object("stand", "nightstand_01", Vec3::ZERO, Relation::Floor, None),
                object(
                    "lamp",
                    "table_lamp_01",
                    Vec3::new(0.0, 0.0, stand.z + gap),
                    Relation::On,
                    Some("stand"),
                ),
            ],
        );
        let report = global(&mut l, &GlobalOptions::default());
        let z = l.objects[1].translation.z;
        let left = report
            .violations
            .iter()
            .any(|v| v.starts_with("lamp left 1.00 m above its support"));
        if snapped {
            assert!((z - stand.z).abs() < 0.01, "on the nightstand: {z}");
            assert!(!left, "{:?}", report.violations);
        } else {
            assert!((z - stand.z - gap).abs() < 1e-4, "where it was: {z}");
            assert!(left, "{:?}", report.violations);
        }
    }
}

#[test]
fn a_wall_hung_object_far_from_its_wall_stays_where_the_depth_puts_it() {
    // A picture recorded as hanging on the right wall (x = 2.5) but 1 m in front of it — the wrong
    // wall under noisy depth: it is neither moved nor turned, and the layout says so; 10 cm in
    // front of the same wall it is put against it.
    let depth = extent("picture_01").y;
    let only_local = RefineOptions {
        global: false,
        physics: false,
        ..Default::default()
    };
    for (gap, snapped) in [(1.0, false), (0.1, true)] {
        let x = 2.5 - gap - 0.5 * depth;
        let mut l = layout(
            room(5.0, 5.0),
            vec![object(
                "pic",
                "picture_01",
                Vec3::new(x, 0.5, 1.4),
                Relation::Wall,
                None,
            )],
        );
        l.scene_graph.against_wall.push(("pic".into(), 1));
        refine(&mut l, &fixture().index, &shapes(), &only_local);
        let o = &l.objects[0];
        let left = l
            .provenance
            .violations
            .iter()
            .any(|v| v.starts_with("pic left 1.00 m in front of its wall"));
        if snapped {
            assert!(
                (o.translation.x - (2.5 - 0.5 * depth)).abs() < 1e-4,
                "against the wall: {o:?}"
            );
            assert!(
                o.rotation.angle_between(Quat::IDENTITY) > 0.1,
                "turned to face the room"
            );
            assert!(!left, "{:?}", l.provenance.violations);
        } else {
            assert!(
                (o.translation.x - x).abs() < 1e-6 && o.rotation == Quat::IDENTITY,
                "{o:?}"
            );
            assert!(left, "{:?}", l.provenance.violations);
        }
    }
}

#[test]
fn an_object_through_a_wall_comes_out_only_as_far_as_the_guide_vouches() {
    // A bed 0.3 m through the right wall, seen obliquely: most of the way out is across the camera
    // ray, which its mask fixes. With the trust region, the push out of the wall and annealing
    // together keep it inside the region about where it was reconstructed, and the wall it is
    // still in is named; the paper's unbounded refinement takes it all the way out.
    let bed = extent("bed_01");
    let start = Vec3::new(2.5 - 0.5 * bed.x + 0.3, 0.0, 0.0);
    for trust in [Some(TrustRegion::GUIDE), None] {
        let mut l = layout(
            room(5.0, 5.0),
            vec![object("bed", "bed_01", start, Relation::Floor, None)],
        );
        let eye = l.camera.pose.position;
        let report = global(
            &mut l,
            &GlobalOptions {
                trust,
                ..Default::default()
            },
        );
        let end = l.objects[0].translation;
        let named = report.violations.iter().any(|v| v.starts_with("bed extends"));
        if let Some(trust) = trust {
            assert!(start.x - end.x > 0.03, "it came out by some: {end}");
            assert!(trust.allows(eye, start, end - start), "{start} → {end}");
            assert!(named, "{:?}", report.violations);
        } else {
            assert!(start.x - end.x > 0.25, "all the way out: {end}");
            assert!(!named, "{:?}", report.violations);
        }
    }
}

#[test]
fn an_impossible_scene_ends_with_its_violations_named() {
    // Three double beds in a 2 × 2 m room.
    let mut l = layout(
        room(2.0, 2.0),
        (0..3)
            .map(|k| {
                object(
                    &format!("bed{k}"),
                    "bed_01",
                    Vec3::new(0.1 * k as f32, 0.0, 0.0),
                    Relation::Floor,
                    None,
                )
            })
            .collect(),
    );
    let options = GlobalOptions {
        budget_ms: 2000.0,
        ..Default::default()
    };
    let report = global(&mut l, &options);
    assert!(report.iterations <= options.iterations);
    assert!(
        report
            .violations
            .iter()
            .any(|v| v.contains("still intersect") || v.contains("through the walls")),
        "{:?}",
        report.violations
    );
    assert!(l.objects.iter().all(|o| o.translation.is_finite()));

    // An object larger than the room: a wardrobe in a 0.5 × 0.5 m room.
    let mut big = layout(
        room(0.5, 0.5),
        vec![object("w", "wardrobe_01", Vec3::ZERO, Relation::Floor, None)],
    );
    let report = global(&mut big, &options);
    assert!(
        report
            .violations
            .iter()
            .any(|v| v.starts_with("w extends") && v.contains("through the walls")),
        "{:?}",
        report.violations
    );

    // A support cycle: each object on the other.
    let mut cyc = layout(
        room(5.0, 5.0),
        vec![
            object("a", "book_01", Vec3::new(0.0, 0.0, 0.5), Relation::On, Some("b")),
            object("b", "book_02", Vec3::new(1.0, 0.0, 0.5), Relation::On, Some("a")),
        ],
    );
    let report = global(&mut cyc, &GlobalOptions::default());
    assert!(
        report.violations.iter().any(|v| v.contains("support cycle")),
        "{:?}",
        report.violations
    );
}

#[test]
fn physics_drops_a_floating_object_and_leaves_the_rest() {
    let f = fixture();
    let shapes = shapes();
    let mut l = layout(
        room(5.0, 5.0),
        vec![
            object("vase", "vase_01", Vec3::new(0.0, 0.0, 0.15), Relation::Floor, None),
            object(
                "stand",
                "nightstand_01",
                Vec3::new(1.5, 0.0, 0.0),
                Relation::Floor,
                None,
            ),
        ],
    );
    let proxies = layout_proxies(&f.index, &l);
    let report = settle(&mut l, &proxies, &shapes, &Default::default());
    assert_eq!(report.dynamic, 1, "{report:?}");
    let vase = &l.objects[0];
    assert!(vase.translation.z.abs() < 0.02, "on the floor: {}", vase.translation.z);
    assert!(
        (vase.translation.truncate()).length() < 0.05,
        "no drift: {:?}",
        vase.translation
    );
    assert!((vase.rotation * Vec3::Z).angle_between(Vec3::Z).to_degrees() < 5.0);
    assert!((report.largest_displacement_m - 0.15).abs() < 0.03, "{report:?}");
    assert_eq!(
        l.objects[1].translation,
        Vec3::new(1.5, 0.0, 0.0),
        "the standing one is untouched"
    );
}

#[test]
fn every_stage_records_its_time_and_can_be_switched_off() {
    let f = fixture();
    let shapes = shapes();
    let base = layout(
        room(5.0, 5.0),
        vec![object("bed", "bed_01", Vec3::new(0.0, 0.0, 0.2), Relation::Floor, None)],
    );
    let mut all = base.clone();
    refine(&mut all, &f.index, &shapes, &RefineOptions::default());
    for stage in [Stage::RefineLocal, Stage::RefineGlobal, Stage::RefinePhysics] {
        assert!(all.provenance.stage_timings_ms.contains(stage), "{stage}");
    }
    assert!(all.objects[0].translation.z.abs() < 1e-4);
    let mut none = base.clone();
    refine(&mut none, &f.index, &shapes, &RefineOptions::none());
    assert_eq!(none.objects, base.objects);
    assert!(none.provenance.stage_timings_ms.is_empty());
}
