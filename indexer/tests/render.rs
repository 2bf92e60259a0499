//! The renderer against hand-computed answers: a box seen from a known camera.

use glam::{Mat4, Quat, Vec3};
use imaginarium_indexer::library::shapes::MeshBuilder;
use imaginarium_indexer::render::{GpuContext, Renderer, SceneInstance, ViewCamera};
use imaginarium_shared::geometry::{CameraPose, Intrinsics};

fn unit_box(rgb: [f32; 3]) -> imaginarium_shared::mesh::Mesh {
    let mut b = MeshBuilder::default();
    let m = b.material("m", rgb);
    b.cuboid(m, Vec3::new(0.0, 0.0, 0.5), Vec3::ONE);
    b.finish()
}

fn camera(eye: Vec3, target: Vec3, size: u32) -> ViewCamera {
    ViewCamera {
        intrinsics: Intrinsics::from_fov(size, size, 40f32.to_radians()),
        pose: CameraPose::look_at(eye, target),
        near: 0.1,
        far: 20.0,
    }
}

#[test]
fn depth_ids_and_normals_of_a_box_match_the_hand_computed_values() {
    let ctx = GpuContext::new().expect("a graphics adapter (lavapipe is installed by .ci/run)");
    let mut renderer = Renderer::new(&ctx);
    let red = renderer.upload(&ctx, &unit_box([1.0, 0.0, 0.0]));
    let green = renderer.upload(&ctx, &unit_box([0.0, 1.0, 0.0]));
    // Camera 5 m in front (−Y) of the red box at the height of its centre, looking along +Y.
    // A green box 3 m to the right (+X) is out of this view's frustum only partly.
    let cams = [
        camera(Vec3::new(0.0, -5.0, 0.5), Vec3::new(0.0, 0.0, 0.5), 64),
        camera(Vec3::new(0.0, 0.0, 12.0), Vec3::ZERO, 64),
    ];
    let instances = [
        SceneInstance {
            mesh: &red,
            transform: Mat4::IDENTITY,
            instance_id: 7,
        },
        SceneInstance {
            mesh: &green,
            transform: Mat4::from_translation(Vec3::new(3.0, 0.0, 0.0)),
            instance_id: 9,
        },
    ];
    let views = renderer.render(&ctx, &instances, &cams).unwrap();
    assert_eq!(views.len(), 2);
    let front = &views[0];
    let centre = (32 * 64 + 32) as usize;
    // The front face is at y = −0.5: 4.5 m from the camera along its axis.
    assert!(
        (front.depth[centre] - 4.5).abs() < 1e-3,
        "depth {}",
        front.depth[centre]
    );
    assert_eq!(front.instance[centre], 7);
    assert_eq!(front.instance[0], 0, "corner is background");
    assert_eq!(front.depth[0], 0.0);
    // The face looks straight back at the camera: camera-space normal (0, 0, −1).
    let n = front.normal_at(centre);
    assert!((n - Vec3::new(0.0, 0.0, -1.0)).length() < 0.03, "normal {n}");
    // Red dominates its pixel, lit.
    let px = &front.rgba[4 * centre..4 * centre + 3];
    assert!(px[0] > 150 && px[1] < 30 && px[2] < 30, "{px:?}");
    // The box spans 1 m at 4.5 m: width in pixels = f · 1 / 4.5 with f = 32 / tan(20°).
    let f = 32.0 / 20f32.to_radians().tan();
    let row = &front.instance[32 * 64..33 * 64];
    let width = row.iter().filter(|&&i| i == 7).count() as f32;
    assert!((width - f / 4.5).abs() <= 2.0, "width {width} vs {}", f / 4.5);
    // Right of the image is +X: the green box, 3 m to the right at 5.5 m depth, lies beyond the
    // 20° half-angle (3/5.5 = tan 28.6°), so it is not drawn in the front view.
    assert!(!front.instance.contains(&9));
    // From 12 m above both boxes show: their tops at 11 m depth, green (3/11 = tan 15°) to the
    // right of red, since looking down the image's right is world +X.
    let top = &views[1];
    assert!((top.depth[centre] - 11.0).abs() < 1e-3);
    let green_pixels: Vec<usize> = (0..64 * 64).filter(|&i| top.instance[i] == 9).collect();
    assert!(!green_pixels.is_empty());
    assert!(
        green_pixels.iter().all(|&i| i % 64 > 32),
        "green lies on the image's right"
    );
}

#[test]
fn many_views_in_one_request_equal_single_renders() {
    let ctx = GpuContext::new().expect("a graphics adapter");
    let mut renderer = Renderer::new(&ctx);
    let mesh = renderer.upload(&ctx, &unit_box([0.2, 0.4, 0.9]));
    let inst = [SceneInstance {
        mesh: &mesh,
        transform: Mat4::from_quat(Quat::from_rotation_z(0.4)),
        instance_id: 1,
    }];
    let cams = circle_of_cameras();
    let batch = renderer.render(&ctx, &inst, &cams).unwrap();
    for k in [0usize, 13, 29] {
        let single = renderer.render(&ctx, &inst, &cams[k..k + 1]).unwrap();
        assert_eq!(single[0].instance, batch[k].instance, "view {k}");
        assert_eq!(single[0].rgba, batch[k].rgba, "view {k}");
    }
}

#[test]
fn mismatched_camera_sizes_are_rejected() {
    let ctx = GpuContext::new().expect("a graphics adapter");
    let mut renderer = Renderer::new(&ctx);
    let cams = [
        camera(Vec3::Y * 3.0, Vec3::ZERO, 32),
        camera(Vec3::Y * 3.0, Vec3::ZERO, 48),
    ];
    let err = renderer.render(&ctx, &[], &cams).unwrap_err().to_string();
    assert!(err.contains("share an image size"), "{err}");
}

/// 30 cameras circling a unit box at 48², rising as they go.
fn circle_of_cameras() -> Vec<ViewCamera> {
    (0..30)
        .map(|i| {
            let a = i as f32 * 0.21;
            camera(
                Vec3::new(4.0 * a.cos(), 4.0 * a.sin(), 1.5 + 0.1 * i as f32),
                Vec3::new(0.0, 0.0, 0.5),
                48,
            )
        })
        .collect()
}

#[test]
fn a_single_instance_without_an_id_target_matches_one_drawn_with_ids() {
    // One instance is drawn without the id target (its ids are where depth was written); adding
    // a second instance far behind every camera forces the id target. Every output must agree.
    let ctx = GpuContext::new().expect("a graphics adapter");
    let mut renderer = Renderer::new(&ctx);
    let mesh = renderer.upload(&ctx, &unit_box([0.2, 0.4, 0.9]));
    let box_at_centre = || SceneInstance {
        mesh: &mesh,
        transform: Mat4::from_quat(Quat::from_rotation_z(0.4)),
        instance_id: 5,
    };
    let far_away = SceneInstance {
        mesh: &mesh,
        transform: Mat4::from_translation(Vec3::new(0.0, 0.0, -500.0)),
        instance_id: 6,
    };
    let cams = circle_of_cameras();
    let single = renderer.render(&ctx, &[box_at_centre()], &cams).unwrap();
    let with_ids = renderer.render(&ctx, &[box_at_centre(), far_away], &cams).unwrap();
    for (k, (a, b)) in single.iter().zip(&with_ids).enumerate() {
        assert!(a.instance.contains(&5), "view {k} shows the box");
        assert!(a.instance.iter().all(|&i| i == 0 || i == 5), "view {k}");
        assert_eq!(a.instance, b.instance, "view {k}");
        assert_eq!(a.depth, b.depth, "view {k}");
        assert_eq!(a.rgba, b.rgba, "view {k}");
        assert_eq!(a.normal, b.normal, "view {k}");
    }
}

#[test]
fn passes_drawn_ahead_of_their_read_back_arrive_in_order_and_equal_each_pass_alone() {
    let ctx = GpuContext::new().expect("a graphics adapter");
    let mut renderer = Renderer::new(&ctx);
    let mesh = renderer.upload(&ctx, &unit_box([0.9, 0.4, 0.2]));
    let inst = [SceneInstance {
        mesh: &mesh,
        transform: Mat4::from_quat(Quat::from_rotation_z(-0.3)),
        instance_id: 1,
    }];
    let cams = circle_of_cameras();
    // Each pass alone, one request at a time (the same atlas layout as its pass below).
    let one_at_a_time: Vec<_> = cams
        .chunks(7)
        .flat_map(|chunk| renderer.render(&ctx, &inst, chunk).unwrap())
        .collect();
    // Passes of 7, 7, 7, 7 and 2 views, so both target sets are used and resized in turn.
    let mut got: Vec<(usize, Vec<imaginarium_indexer::render::RenderedView>)> = Vec::new();
    renderer
        .render_passes(&ctx, &inst, cams.chunks(7), |k, views| {
            got.push((k, views));
            true
        })
        .unwrap();
    assert_eq!(
        got.iter().map(|(k, v)| (*k, v.len())).collect::<Vec<_>>(),
        [(0, 7), (1, 7), (2, 7), (3, 7), (4, 2)]
    );
    let flat: Vec<_> = got.into_iter().flat_map(|(_, v)| v).collect();
    assert_eq!(flat.len(), one_at_a_time.len());
    for (k, (a, b)) in flat.iter().zip(&one_at_a_time).enumerate() {
        assert_eq!(a.rgba, b.rgba, "view {k}");
        assert_eq!(a.depth, b.depth, "view {k}");
        assert_eq!(a.instance, b.instance, "view {k}");
    }
    // Stopping after the second pass delivers no more.
    let mut seen = Vec::new();
    renderer
        .render_passes(&ctx, &inst, cams.chunks(7), |k, _| {
            seen.push(k);
            k < 1
        })
        .unwrap();
    assert_eq!(seen, [0, 1]);
}
