//! Physics settle with rapier3d (paper §3.4; the authors used Blender's rigid bodies): objects that
//! are really floating (a 0.5 cm drop test against the voxel proxies) and whatever stands on them
//! become dynamic bodies with colliders from a convex decomposition (V-HACD) of their meshes; the
//! rest of the scene is static triangle meshes, the floor and the walls. Blender's settings carried
//! over: mass 10, friction 10, restitution 0, linear damping 1, 3 solver iterations, 3 substeps;
//! one second of simulation at 60 Hz, as the authors' implementation. A body that moves further
//! than `max_displacement_m` or tips over keeps its pre-physics pose and is reported.

use std::sync::Arc;

use glam::{Quat, Vec3};
use imaginarium_shared::layout::{Layout, Relation};
use imaginarium_shared::mesh::Mesh;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::*;

use super::proxies::{ObjectProxy, footprint};
use crate::scene::object_transform;
use crate::shapes::{Hulls, ShapeCache};

#[derive(Debug, Clone)]
pub struct PhysicsOptions {
    pub seconds: f32,
    pub hz: u32,
    pub substeps: u32,
    pub solver_iterations: usize,
    pub mass_kg: f32,
    pub friction: f32,
    pub restitution: f32,
    pub linear_damping: f32,
    /// A gap under an object larger than this makes it dynamic.
    pub drop_test_m: f32,
    pub max_displacement_m: f32,
}

impl Default for PhysicsOptions {
    fn default() -> Self {
        PhysicsOptions {
            seconds: 1.0,
            hz: 60,
            substeps: 3,
            solver_iterations: 3,
            mass_kg: 10.0,
            friction: 10.0,
            restitution: 0.0,
            linear_damping: 1.0,
            drop_test_m: 0.005,
            max_displacement_m: 0.25,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct PhysicsReport {
    pub dynamic: usize,
    /// Largest displacement of a body the settle kept (m).
    pub largest_displacement_m: f32,
    pub violations: Vec<String>,
}

fn to_vector(v: Vec3) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn triangles(mesh: &Mesh, m: glam::Mat4) -> (Vec<Vector>, Vec<[u32; 3]>) {
    let (mut vertices, mut indices) = (Vec::new(), Vec::new());
    for p in &mesh.primitives {
        let base = vertices.len() as u32;
        vertices.extend(
            p.positions
                .iter()
                .map(|v| to_vector(m.transform_point3(Vec3::from(*v)))),
        );
        indices.extend(
            p.indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    (vertices, indices)
}

impl ShapeCache {
    /// The convex parts of an asset (canonical frame), by V-HACD at a modest resolution.
    pub(crate) fn hulls(&self, id: &str) -> Option<Hulls> {
        crate::shapes::derived(&self.hulls, id, || {
            self.mesh(id).and_then(|mesh| {
                let (vertices, indices) = triangles(&mesh, glam::Mat4::IDENTITY);
                if indices.is_empty() {
                    return None;
                }
                let params = VHACDParameters {
                    resolution: 32,
                    max_convex_hulls: 16,
                    ..Default::default()
                };
                let hulls: Vec<Vec<Vec3>> = VHACD::decompose(&params, &vertices, &indices, true)
                    .compute_exact_convex_hulls(&vertices, &indices)
                    .into_iter()
                    .map(|(points, _)| points.iter().map(|p| Vec3::new(p.x, p.y, p.z)).collect())
                    .filter(|p: &Vec<Vec3>| p.len() >= 4)
                    .collect();
                (!hulls.is_empty()).then(|| Arc::new(hulls))
            })
        })
    }
}

/// Highest support surface under an object (the floor, or any other object's proxy), world z.
fn support_below(layout: &Layout, proxies: &[Option<ObjectProxy>], i: usize) -> f32 {
    let o = &layout.objects[i];
    let Some(extent) = proxies[i].as_ref().map(|p| p.extent) else {
        return 0.0;
    };
    let bottom = o.translation.z;
    let mut best = 0.0f32;
    for (j, other) in layout.objects.iter().enumerate() {
        let Some(pj) = proxies[j].as_ref().filter(|_| j != i) else {
            continue;
        };
        for p in footprint(o, extent) {
            if let Some(h) = pj.surface_under(other, p)
                && h <= bottom + 0.02
            {
                best = best.max(h);
            }
        }
    }
    best
}

fn orientation(q: Quat) -> Rotation {
    Rotation::from_xyzw(q.x, q.y, q.z, q.w)
}

/// Settles floating objects; `layout` is changed in place.
pub fn settle(
    layout: &mut Layout,
    proxies: &[Option<ObjectProxy>],
    cache: &ShapeCache,
    options: &PhysicsOptions,
) -> PhysicsReport {
    let mut report = PhysicsReport::default();
    let n = layout.objects.len();
    let index_of = |id: &str| layout.objects.iter().position(|o| o.id == id);
    let parent: Vec<Option<usize>> = layout
        .objects
        .iter()
        .map(|o| o.parent.as_deref().and_then(index_of))
        .collect();
    let mut dynamic = vec![false; n];
    for i in 0..n {
        let o = &layout.objects[i];
        if !matches!(o.relation, Relation::Floor | Relation::On) || proxies[i].is_none() {
            continue;
        }
        let gap = o.translation.z - support_below(layout, proxies, i);
        dynamic[i] = gap > options.drop_test_m;
    }
    // Whatever stands on a falling object falls with it.
    for i in 0..n {
        let mut at = parent[i];
        let mut hops = 0;
        while let Some(p) = at {
            if dynamic[p] && layout.objects[i].relation != Relation::Inside {
                dynamic[i] = true;
            }
            at = parent[p];
            hops += 1;
            if hops > n {
                break;
            }
        }
    }
    report.dynamic = dynamic.iter().filter(|d| **d).count();
    if report.dynamic == 0 {
        return report;
    }

    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = 1.0 / (options.hz * options.substeps.max(1)) as f32;
    world.integration_parameters.num_solver_iterations = options.solver_iterations.max(1);
    world.colliders.insert(
        ColliderBuilder::cuboid(50.0, 50.0, 0.5)
            .translation(Vector::new(0.0, 0.0, -0.5))
            .friction(options.friction),
    );
    for w in &layout.room.walls {
        let along = (w.end - w.start).truncate();
        let len = along.length().max(0.1);
        let centre = 0.5 * (w.start + w.end) - w.plane.normal * 0.1;
        let yaw = along.y.atan2(along.x);
        world.colliders.insert(
            ColliderBuilder::cuboid(0.5 * len + 0.2, 0.1, 3.0)
                .position(Pose::from_parts(
                    Vector::new(centre.x, centre.y, 1.5),
                    orientation(Quat::from_rotation_z(yaw)),
                ))
                .friction(options.friction),
        );
    }
    let mut bodies = Vec::new();
    for (i, o) in layout.objects.iter().enumerate() {
        if dynamic[i] {
            let scale = o.scale;
            let parts: Vec<(Pose, SharedShape)> = cache
                .hulls(&o.asset_id)
                .map(|hulls| {
                    hulls
                        .iter()
                        .filter_map(|h| {
                            let pts: Vec<Vector> = h.iter().map(|p| to_vector(*p * scale)).collect();
                            SharedShape::convex_hull(&pts).map(|s| (Pose::IDENTITY, s))
                        })
                        .collect()
                })
                .unwrap_or_default();
            let shape = if parts.is_empty() {
                // No decomposition: the scaled bounding box.
                let e = proxies[i].as_ref().map_or(Vec3::splat(0.1), |p| p.extent) * scale;
                SharedShape::compound(vec![(
                    Pose::from_translation(Vector::new(0.0, 0.0, 0.5 * e.z)),
                    SharedShape::cuboid(0.5 * e.x, 0.5 * e.y, 0.5 * e.z),
                )])
            } else {
                SharedShape::compound(parts)
            };
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(to_vector(o.translation), orientation(o.rotation)))
                    .linear_damping(options.linear_damping),
            );
            world.colliders.insert_with_parent(
                ColliderBuilder::new(shape)
                    .mass(options.mass_kg)
                    .friction(options.friction)
                    .restitution(options.restitution),
                body,
                &mut world.bodies,
            );
            bodies.push((i, body));
        } else if let Some(mesh) = cache.mesh(&o.asset_id) {
            let (vertices, indices) = triangles(&mesh, object_transform(o));
            if let Ok(c) = ColliderBuilder::trimesh(vertices, indices) {
                world.colliders.insert(c.friction(options.friction));
            }
        }
    }
    let steps = (options.seconds * (options.hz * options.substeps.max(1)) as f32).round() as usize;
    for _ in 0..steps {
        world.step();
    }
    for (i, body) in bodies {
        let Some(b) = world.bodies.get(body) else { continue };
        let t = b.translation();
        let r = b.rotation();
        let (t, r) = (Vec3::new(t.x, t.y, t.z), Quat::from_xyzw(r.x, r.y, r.z, r.w));
        let o = &mut layout.objects[i];
        let moved = (t - o.translation).length();
        let tilt = (r * Vec3::Z).angle_between(Vec3::Z).to_degrees();
        if !moved.is_finite() || moved > options.max_displacement_m || tilt > 30.0 {
            report.violations.push(format!(
                "physics would move {} by {:.2} m (tilt {:.0}°); its pre-physics pose is kept",
                o.id, moved, tilt
            ));
            continue;
        }
        report.largest_displacement_m = report.largest_displacement_m.max(moved);
        o.translation = t;
        o.rotation = r;
    }
    report
}
