//! The built-in guide source, needing no model weights: a room and objects composed from room
//! priors and the prompt, placed with support, wall and containment relations and no overlaps
//! (rejection sampling, as ProcTHOR and Holodeck's defaults do), rendered with depth, instance
//! masks and labels. It also returns the true layout, for evaluation only.

use std::collections::BTreeMap;
use std::f32::consts::{FRAC_PI_2, PI};
use std::path::Path;

use glam::{Quat, Vec2, Vec3};
use imaginarium_indexer::render::{GpuContext, Renderer, ViewCamera};
use imaginarium_shared::asset::Placement;
use imaginarium_shared::geometry::rotation::yaw_facing;
use imaginarium_shared::geometry::{CameraPose, Intrinsics, Obb, Plane};
use imaginarium_shared::layout::{
    CameraRecord, GraphEdge, LAYOUT_VERSION, Layout, PlacedObject, Provenance, Relation, Room, SceneGraph, Wall,
};
use imaginarium_shared::mesh::Mesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::prompt::{RoomType, Vocabulary, parse_with};
use super::roles::Casting;
use super::{Guide, GuideRequest, GuideSource, Observation};
use crate::scene::{AssetLibrary, FLOOR_ID, WALL_ID, render_layout};
use crate::{PipelineError, Result};

/// Where an object of a plan goes.
#[derive(Debug, Clone, Copy)]
enum Rule {
    /// Back against a wall (`None`: any of the three).
    Wall(Option<usize>),
    /// Left and right of the first object of a category, against the same wall.
    Beside(&'static str),
    /// In front of an object, facing the same way (`false`) or facing it (`true`).
    Front(&'static str, bool),
    /// Around a table, facing it.
    Around(&'static str),
    /// Near the middle of the room.
    Centre,
    /// Anywhere free on the floor.
    Free,
    /// Flat under an object (rugs).
    Under(&'static str),
    /// On a wall at eye height.
    Hung,
    /// From the ceiling, above an object when there is one.
    Ceiling(Option<&'static str>),
    /// On top of one of these.
    On(&'static [&'static str]),
    /// In a subspace of one of these.
    Inside(&'static [&'static str]),
}

/// (category, how many, rule) for each room type, primaries first.
fn room_plan(room: RoomType) -> Vec<(&'static str, usize, Rule)> {
    use Rule::*;
    match room {
        RoomType::Bedroom => vec![
            ("bed", 1, Wall(Some(0))),
            ("nightstand", 2, Beside("bed")),
            ("wardrobe", 1, Wall(None)),
            ("dresser", 1, Wall(None)),
            ("rug", 1, Under("bed")),
            ("picture", 1, Hung),
            ("curtain", 1, Hung),
            ("pendant_lamp", 1, Ceiling(None)),
            ("table_lamp", 2, On(&["nightstand"])),
            ("book", 2, On(&["nightstand", "dresser"])),
            ("vase", 1, On(&["dresser"])),
            ("potted_plant", 1, Free),
        ],
        RoomType::LivingRoom => vec![
            ("sofa", 1, Wall(Some(0))),
            ("coffee_table", 1, Front("sofa", false)),
            ("armchair", 1, Free),
            ("tv_stand", 1, Wall(None)),
            ("bookshelf", 1, Wall(None)),
            ("rug", 1, Under("coffee_table")),
            ("floor_lamp", 1, Free),
            ("picture", 2, Hung),
            ("pendant_lamp", 1, Ceiling(Some("coffee_table"))),
            ("television", 1, On(&["tv_stand"])),
            ("vase", 1, On(&["coffee_table", "tv_stand"])),
            ("book", 3, Inside(&["bookshelf"])),
            ("mug", 1, On(&["coffee_table"])),
            ("potted_plant", 1, Free),
        ],
        RoomType::DiningRoom => vec![
            ("dining_table", 1, Centre),
            ("dining_chair", 4, Around("dining_table")),
            ("tv_stand", 1, Wall(Some(0))),
            ("rug", 1, Under("dining_table")),
            ("pendant_lamp", 1, Ceiling(Some("dining_table"))),
            ("picture", 1, Hung),
            ("vase", 1, On(&["dining_table"])),
            ("mug", 2, On(&["dining_table"])),
            ("potted_plant", 1, Free),
        ],
        RoomType::Office => vec![
            ("desk", 1, Wall(Some(0))),
            ("office_chair", 1, Front("desk", true)),
            ("bookshelf", 2, Wall(None)),
            ("floor_lamp", 1, Free),
            ("picture", 1, Hung),
            ("laptop", 1, On(&["desk"])),
            ("table_lamp", 1, On(&["desk"])),
            ("mug", 1, On(&["desk"])),
            ("book", 4, Inside(&["bookshelf"])),
            ("potted_plant", 1, Free),
        ],
        RoomType::Kitchen => vec![
            ("kitchen_cabinet", 3, Wall(Some(0))),
            ("refrigerator", 1, Wall(None)),
            ("round_table", 1, Centre),
            ("stool", 2, Around("round_table")),
            ("pendant_lamp", 1, Ceiling(Some("round_table"))),
            ("mug", 2, On(&["kitchen_cabinet", "round_table"])),
            ("vase", 1, On(&["round_table"])),
            ("potted_plant", 1, Free),
        ],
    }
}

/// A rule for a category the prompt names that its room's plan lacks.
const SURFACES: &[&str] = &[
    "nightstand",
    "dresser",
    "desk",
    "coffee_table",
    "dining_table",
    "round_table",
    "tv_stand",
    "kitchen_cabinet",
];

/// The rule for a category the room's plan lacks: against a wall where another room's plan puts
/// it there or its metadata aligns it to a wall (a desk in a bedroom), else from its placement.
fn default_rule(category: &str, placement: &[Placement], align_to_wall: bool) -> Rule {
    let against_a_wall_elsewhere = RoomType::ALL
        .iter()
        .flat_map(|&room| room_plan(room))
        .any(|(c, _, rule)| c == category && matches!(rule, Rule::Wall(_)));
    match placement.first() {
        Some(Placement::Wall) => Rule::Hung,
        Some(Placement::Ceiling) => Rule::Ceiling(None),
        Some(Placement::On) | Some(Placement::Inside) => Rule::On(SURFACES),
        _ if category == "rug" => Rule::Under("bed"),
        _ if against_a_wall_elsewhere || align_to_wall => Rule::Wall(None),
        _ => Rule::Free,
    }
}

pub struct ProceduralGuide {
    ctx: GpuContext,
    renderer: Renderer,
    pub library: AssetLibrary,
    by_category: BTreeMap<String, Vec<String>>,
    /// The words prompts name the library's categories by.
    vocabulary: Vocabulary,
    /// Which of the library's categories plays each part of a room's plan.
    casting: Casting,
    /// The library's categories that play no part of any room's plan, in name order: each joins
    /// the rooms with a part of its class and placement, by that part's rule.
    extras: Vec<String>,
}

/// How often a room with a part like an extra category holds one: a user's library should show
/// its pieces without each of them crowding every room.
const EXTRA_CHANCE: f64 = 0.5;

/// What a placement rule asks for: an asset of a category with its size, and the built-in
/// category it plays in the room's plan (its `role`, what other rules name it by: a library's
/// `bedside_table` is the plan's `nightstand` that table lamps stand on).
#[derive(Clone, Copy)]
struct Item<'a> {
    asset: &'a str,
    category: &'a str,
    role: &'a str,
    extent: Vec3,
}

impl Item<'_> {
    /// The item placed at `translation`, turned by `yaw`.
    fn object(&self, translation: Vec3, yaw: f32, relation: Relation, parent: Option<String>) -> PlacedObject {
        PlacedObject {
            id: String::new(),
            asset_id: self.asset.to_owned(),
            category: self.category.to_owned(),
            rotation: Quat::from_rotation_z(yaw),
            translation,
            scale: Vec3::ONE,
            parent,
            relation,
            subspace: None,
        }
    }
}

/// One try of a placement rule.
#[allow(clippy::large_enum_variant)] // returned once per try and taken apart at once; no need to box
enum Proposal {
    /// The object, the wall it stands at, and whether it is off the floor.
    Object((PlacedObject, Option<usize>, bool)),
    /// Nothing this try (no room at the chosen spot); try again.
    Retry,
    /// The rule cannot be met in this room (no anchor, no container that fits).
    Impossible,
}

/// One placed object with what the composer needs to know about it.
struct Placed {
    object: PlacedObject,
    /// The plan's name for it ([`Item::role`]).
    role: String,
    extent: Vec3,
    obb: Obb,
    wall: Option<usize>,
    hung: bool,
}

/// Highest point of a mesh above `(x, y)` (canonical frame), for resting things on it.
fn surface_height(mesh: &Mesh, p: Vec2) -> Option<f32> {
    crate::validity::surface_below(mesh, p, f32::INFINITY)
}

impl ProceduralGuide {
    /// A composer drawing assets from the guide library at `catalog`.
    pub fn new(catalog: &Path) -> Result<ProceduralGuide> {
        let library = AssetLibrary::open(catalog)?;
        let mut by_category: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for r in &library.records {
            by_category
                .entry(r.meta.category.clone())
                .or_default()
                .push(r.meta.id.clone());
        }
        let vocabulary = Vocabulary::for_records(&library.records);
        let casting = Casting::new(&library.records, &vocabulary);
        let cast_somewhere: std::collections::BTreeSet<String> = RoomType::ALL
            .iter()
            .flat_map(|&room| {
                let parts: Vec<&'static str> = room_plan(room).into_iter().map(|(part, _, _)| part).collect();
                casting.cast(&parts).into_values()
            })
            .collect();
        let extras = casting
            .unnamed()
            .filter(|c| !cast_somewhere.contains(*c))
            .map(str::to_owned)
            .collect();
        let ctx = GpuContext::new()?;
        let mut renderer = Renderer::new(&ctx);
        renderer.settings.background = [0.75, 0.78, 0.82];
        Ok(ProceduralGuide {
            ctx,
            renderer,
            library,
            by_category,
            vocabulary,
            casting,
            extras,
        })
    }

    fn extent(&self, id: &str) -> Vec3 {
        self.library
            .record(id)
            .map(|r| Vec3::from(r.extent_m))
            .unwrap_or(Vec3::splat(0.3))
    }

    /// Composes a layout (room, objects, scene graph) and a camera for the request.
    pub fn compose(&mut self, request: &GuideRequest) -> Result<Layout> {
        let prompt_hash = blake3::hash(request.prompt.as_bytes());
        let mut rng = ChaCha8Rng::seed_from_u64(
            request.seed ^ u64::from_le_bytes(prompt_hash.as_bytes()[..8].try_into().unwrap_or([0; 8])),
        );
        let intent = parse_with(&request.prompt, &self.vocabulary);
        let room_type = intent
            .room
            .unwrap_or(RoomType::ALL[rng.random_range(0..RoomType::ALL.len())]);
        // (role, the library's category playing it, count, rule): the plan speaks of built-in
        // categories, a library may call them otherwise.
        let parts = room_plan(room_type);
        let roles: Vec<&'static str> = parts.iter().map(|(role, _, _)| *role).collect();
        let cast = self.casting.cast(&roles);
        let mut plan: Vec<(String, String, usize, Rule)> = parts
            .iter()
            .filter_map(|&(role, n, rule)| Some((role.to_owned(), cast.get(role)?.clone(), n, rule)))
            .collect();
        // The library's pieces no part casts: one of each, now and then, where the part of the
        // room like it goes (drawn only for libraries that have such pieces, so the built-in
        // library's rooms are what they were).
        for extra in &self.extras {
            let like = self.casting.part_like(extra, &roles);
            let Some(&(part, _, rule)) = parts.iter().find(|(role, _, _)| Some(*role) == like) else {
                continue;
            };
            // Asked for by the prompt: always, and as many as it says (below).
            let asked = intent.objects.iter().any(|(c, _)| c == extra);
            if asked || rng.random_bool(EXTRA_CHANCE) {
                plan.push((part.to_owned(), extra.clone(), 1, rule));
            }
        }
        // Objects the prompt asks for that the room would not have: placed anywhere free when the
        // walls are taken rather than left out.
        let mut asked_outside_the_plan: Vec<&str> = Vec::new();
        for (cat, count) in &intent.objects {
            match plan.iter_mut().find(|(_, c, _, _)| c == cat) {
                Some(entry) => entry.2 = *count,
                None => {
                    let record = self.by_category.get(cat).and_then(|ids| self.library.record(&ids[0]));
                    let placement = record.map(|r| r.placement().to_vec()).unwrap_or_default();
                    let rule = default_rule(cat, &placement, record.is_some_and(|r| r.meta.align_to_wall));
                    plan.push((cat.clone(), cat.clone(), *count, rule));
                    asked_outside_the_plan.push(cat.as_str());
                }
            }
        }
        let (w, d, h) = (rng.random_range(3.8..5.6f32), rng.random_range(3.4..5.0f32), 2.7f32);
        let corners = [
            Vec3::new(-w / 2.0, d / 2.0, 0.0),
            Vec3::new(w / 2.0, d / 2.0, 0.0),
            Vec3::new(-w / 2.0, -d / 2.0, 0.0),
            Vec3::new(w / 2.0, -d / 2.0, 0.0),
        ];
        let room = Room {
            floor: Plane::from_point_normal(Vec3::ZERO, Vec3::Z),
            walls: vec![
                Wall {
                    plane: Plane::from_point_normal(corners[0], Vec3::NEG_Y),
                    start: corners[0],
                    end: corners[1],
                },
                Wall {
                    plane: Plane::from_point_normal(corners[2], Vec3::X),
                    start: corners[2],
                    end: corners[0],
                },
                Wall {
                    plane: Plane::from_point_normal(corners[3], Vec3::NEG_X),
                    start: corners[1],
                    end: corners[3],
                },
            ],
            ceiling_height: h,
        };
        let mut placed: Vec<Placed> = Vec::new();
        let mut edges = Vec::new();
        let mut against = Vec::new();
        for (role, category, count, rule) in &plan {
            let (role, category, count, rule) = (role.as_str(), category.as_str(), *count, *rule);
            let Some(ids) = self.by_category.get(category).cloned() else {
                continue;
            };
            // Identical objects in a scene share one asset, as in the authors' scenes.
            let asset = ids[rng.random_range(0..ids.len())].clone();
            for k in 0..count {
                let n = placed.len();
                let fallback =
                    (matches!(rule, Rule::Wall(_)) && asked_outside_the_plan.contains(&category)).then_some(Rule::Free);
                let item = (asset.as_str(), category, role);
                let placement = self
                    .place(&mut rng, &room, &placed, item, rule, k)
                    .or_else(|| fallback.and_then(|r| self.place(&mut rng, &room, &placed, item, r, k)));
                if let Some(p) = placement {
                    let id = format!("obj_{n:02}");
                    let mut p = p;
                    p.object.id = id.clone();
                    if let Some(wi) = p.wall
                        && !p.hung
                    {
                        against.push((id.clone(), wi));
                    }
                    edges.push(GraphEdge {
                        child: id,
                        parent: p.object.parent.clone(),
                        relation: p.object.relation,
                        wall: p.wall,
                    });
                    placed.push(p);
                }
            }
        }
        let fov = rng.random_range(55f32..65.0).to_radians();
        // Frontal and high, from outside the open front of the room, as the paper's guides are.
        let eye = Vec3::new(
            rng.random_range(-0.25..0.25) * w,
            -d / 2.0 - rng.random_range(1.0..1.8),
            rng.random_range(2.5..3.1),
        );
        let target = Vec3::new(0.0, rng.random_range(0.0..0.5), 0.6);
        let camera = CameraRecord {
            intrinsics: Intrinsics::from_fov(request.size, request.size, fov),
            pose: CameraPose::look_at(eye, target),
        };
        let mut provenance = Provenance {
            seed: request.seed,
            ..Default::default()
        };
        provenance.backends.insert("guide".into(), "procedural".into());
        provenance.backends.insert("room".into(), room_type.name().into());
        Ok(Layout {
            version: LAYOUT_VERSION,
            room,
            camera,
            objects: placed.into_iter().map(|p| p.object).collect(),
            scene_graph: SceneGraph {
                edges,
                against_wall: against,
                groups: Vec::new(),
            },
            provenance,
        })
    }

    /// Inside the room and clear of everything placed except `parent` (which it may touch) and
    /// rugs (which lie flat under things).
    fn free(room: &Room, placed: &[Placed], obb: &Obb, parent: Option<&String>) -> bool {
        let (w, d) = (
            room.walls[0].end.x - room.walls[0].start.x,
            room.walls[0].start.y - room.walls[1].start.y,
        );
        let inside = obb
            .corners()
            .iter()
            .all(|c| c.x.abs() <= w / 2.0 + 1e-3 && c.y.abs() <= d / 2.0 + 1e-3 && c.z <= room.ceiling_height + 1e-3);
        inside
            && placed
                .iter()
                .filter(|p| p.role != "rug" && Some(&p.object.id) != parent)
                .all(|p| p.obb.intersection_volume(obb) < 1e-6)
    }

    /// One object placed by its rule among those already placed, clear of them and inside the room;
    /// `None` when the rule cannot be met (no anchor, no room) within 80 tries.
    fn place(
        &mut self,
        rng: &mut ChaCha8Rng,
        room: &Room,
        placed: &[Placed],
        (asset, category, role): (&str, &str, &str),
        rule: Rule,
        k: usize,
    ) -> Option<Placed> {
        let item = Item {
            asset,
            category,
            role,
            extent: self.extent(asset),
        };
        for _attempt in 0..80 {
            let (object, wall, hung) = match self.propose(rng, room, placed, &item, rule, k) {
                Proposal::Object(candidate) => candidate,
                Proposal::Retry => continue,
                Proposal::Impossible => return None,
            };
            let extent = item.extent;
            let obb = object.obb(extent);
            let clear = if role == "rug" {
                Self::free(room, &[], &obb, None)
            } else {
                Self::free(room, placed, &obb, object.parent.as_ref())
            };
            if clear {
                return Some(Placed {
                    object,
                    role: role.to_owned(),
                    extent,
                    obb,
                    wall,
                    hung,
                });
            }
        }
        None
    }

    /// Where the rule puts the `k`-th object of its kind this try (with the wall it stands at and
    /// whether it is off the floor).
    fn propose(
        &mut self,
        rng: &mut ChaCha8Rng,
        room: &Room,
        placed: &[Placed],
        item: &Item<'_>,
        rule: Rule,
        k: usize,
    ) -> Proposal {
        let Item { role, extent, .. } = *item;
        let (w, d) = (
            room.walls[0].end.x - room.walls[0].start.x,
            room.walls[0].start.y - room.walls[1].start.y,
        );
        let first = |role: &str| placed.iter().find(|p| p.role == role);
        // Wall i: (middle of the wall on the floor, along-wall direction, length, inward normal).
        let wall_frame = |i: usize| -> (Vec2, Vec2, f32, Vec2) {
            match i {
                0 => (Vec2::new(0.0, d / 2.0), Vec2::X, w, Vec2::NEG_Y),
                1 => (Vec2::new(-w / 2.0, 0.0), Vec2::Y, d, Vec2::X),
                _ => (Vec2::new(w / 2.0, 0.0), Vec2::Y, d, Vec2::NEG_X),
            }
        };
        match rule {
            Rule::Wall(which) => {
                let wi = which.unwrap_or_else(|| rng.random_range(0..3));
                let (centre, along, len, inward) = wall_frame(wi);
                let room_left = 0.5 * (len - extent.x) - 0.05;
                if room_left < 0.0 {
                    return Proposal::Retry;
                }
                let s = rng.random_range(-room_left..=room_left);
                let p = centre + along * s + inward * (0.5 * extent.y + 0.01);
                Proposal::Object((
                    item.object(p.extend(0.0), yaw_facing(inward), Relation::Floor, None),
                    Some(wi),
                    false,
                ))
            }
            Rule::Beside(anchor) => {
                let Some(a) = first(anchor) else {
                    return Proposal::Impossible;
                };
                let side = if k.is_multiple_of(2) { -1.0 } else { 1.0 };
                let yaw = a.object.rotation.to_euler(glam::EulerRot::ZYX).0;
                let right = Vec2::from_angle(yaw);
                let back = Vec2::from_angle(yaw).perp();
                let offset = side * (0.5 * a.extent.x + 0.5 * extent.x + rng.random_range(0.03..0.12));
                let p = a.object.translation.truncate() + right * offset + back * (0.5 * a.extent.y - 0.5 * extent.y);
                Proposal::Object((item.object(p.extend(0.0), yaw, Relation::Floor, None), a.wall, false))
            }
            Rule::Front(anchor, face_it) => {
                let Some(a) = first(anchor) else {
                    return Proposal::Impossible;
                };
                let yaw = a.object.rotation.to_euler(glam::EulerRot::ZYX).0;
                let forward = -Vec2::from_angle(yaw).perp();
                let gap = rng.random_range(0.25..0.6);
                let p = a.object.translation.truncate() + forward * (0.5 * a.extent.y + gap + 0.5 * extent.y);
                Proposal::Object((
                    item.object(
                        p.extend(0.0),
                        if face_it { yaw + PI } else { yaw },
                        Relation::Floor,
                        None,
                    ),
                    None,
                    false,
                ))
            }
            Rule::Around(anchor) => {
                let Some(a) = first(anchor) else {
                    return Proposal::Impossible;
                };
                let centre = a.object.translation.truncate();
                let angle = a.object.rotation.to_euler(glam::EulerRot::ZYX).0
                    + k as f32 * std::f32::consts::TAU / 4.0
                    + if k >= 4 { 0.6 } else { 0.0 };
                let dir = Vec2::from_angle(angle);
                let reach = 0.5 * (a.extent.x * dir.x.abs() + a.extent.y * dir.y.abs()) + 0.5 * extent.y + 0.06;
                let p = centre + dir * reach;
                Proposal::Object((
                    item.object(p.extend(0.0), yaw_facing(centre - p), Relation::Floor, None),
                    None,
                    false,
                ))
            }
            Rule::Centre => {
                let p = Vec2::new(
                    rng.random_range(-0.3..0.3) * w * 0.5,
                    rng.random_range(-0.3..0.3) * d * 0.5,
                );
                let yaw = if rng.random_bool(0.5) { 0.0 } else { FRAC_PI_2 };
                Proposal::Object((item.object(p.extend(0.0), yaw, Relation::Floor, None), None, false))
            }
            Rule::Free => {
                let p = Vec2::new(rng.random_range(-w / 2.0..w / 2.0), rng.random_range(-d / 2.0..d / 2.0));
                Proposal::Object((
                    item.object(p.extend(0.0), yaw_facing(-p), Relation::Floor, None),
                    None,
                    false,
                ))
            }
            Rule::Under(anchor) => {
                let Some(a) = first(anchor).or_else(|| {
                    placed
                        .iter()
                        .find(|p| p.object.relation == Relation::Floor && p.role != "rug")
                }) else {
                    return Proposal::Impossible;
                };
                let yaw = a.object.rotation.to_euler(glam::EulerRot::ZYX).0;
                let forward = -Vec2::from_angle(yaw).perp();
                let p = a.object.translation.truncate() + forward * (0.25 * a.extent.y);
                Proposal::Object((item.object(p.extend(0.0), yaw, Relation::Floor, None), None, false))
            }
            Rule::Hung => {
                let wi = rng.random_range(0..3);
                let (centre, along, len, inward) = wall_frame(wi);
                let room_left = 0.5 * (len - extent.x) - 0.1;
                if room_left < 0.0 {
                    return Proposal::Retry;
                }
                let s = rng.random_range(-room_left..=room_left);
                let yaw = yaw_facing(inward);
                let p = centre + along * s + inward * (0.5 * extent.y + 0.005);
                let z = if role == "curtain" {
                    room.ceiling_height - extent.z - 0.05
                } else {
                    rng.random_range(1.35..1.65) - 0.5 * extent.z
                };
                Proposal::Object((
                    item.object(p.extend(z.max(0.05)), yaw, Relation::Wall, None),
                    Some(wi),
                    true,
                ))
            }
            Rule::Ceiling(anchor) => {
                let p = anchor
                    .and_then(first)
                    .map(|a| a.object.translation.truncate())
                    .unwrap_or(Vec2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)));
                Proposal::Object((
                    item.object(p.extend(room.ceiling_height - extent.z), 0.0, Relation::Ceiling, None),
                    None,
                    true,
                ))
            }
            Rule::On(supporters) => self.propose_on(rng, placed, item, supporters),
            Rule::Inside(containers) => self.propose_inside(rng, placed, item, containers),
        }
    }

    /// On one of the supporters placed, where its surface holds the item's corners.
    fn propose_on(
        &mut self,
        rng: &mut ChaCha8Rng,
        placed: &[Placed],
        item: &Item<'_>,
        supporters: &[&str],
    ) -> Proposal {
        let extent = item.extent;
        let Some(s) = pick_of(rng, placed, supporters) else {
            return Proposal::Impossible;
        };
        let room_x = 0.5 * (s.extent.x - extent.x) - 0.02;
        let room_y = 0.5 * (s.extent.y - extent.y) - 0.02;
        if room_x < 0.0 || room_y < 0.0 {
            return Proposal::Retry;
        }
        let local = Vec2::new(rng.random_range(-room_x..=room_x), rng.random_range(-room_y..=room_y));
        let Ok(mesh) = self.library.mesh(&s.object.asset_id) else {
            return Proposal::Impossible;
        };
        let corners = [
            Vec2::ZERO,
            Vec2::new(1.0, 1.0),
            Vec2::new(-1.0, 1.0),
            Vec2::new(1.0, -1.0),
            Vec2::new(-1.0, -1.0),
        ];
        let z = corners
            .iter()
            .filter_map(|c| surface_height(mesh, local + *c * 0.45 * extent.truncate()))
            .fold(f32::NEG_INFINITY, f32::max);
        if !z.is_finite() {
            return Proposal::Retry;
        }
        let syaw = s.object.rotation.to_euler(glam::EulerRot::ZYX).0;
        let p = s.object.translation + Quat::from_rotation_z(syaw) * local.extend(z);
        Proposal::Object((
            item.object(
                p,
                syaw + rng.random_range(-0.4..0.4),
                Relation::On,
                Some(s.object.id.clone()),
            ),
            None,
            true,
        ))
    }

    /// In a subspace (a shelf, a drawer) of one of the containers placed that the item fits.
    fn propose_inside(
        &self,
        rng: &mut ChaCha8Rng,
        placed: &[Placed],
        item: &Item<'_>,
        containers: &[&str],
    ) -> Proposal {
        let extent = item.extent;
        let Some(c) = pick_of(rng, placed, containers) else {
            return Proposal::Impossible;
        };
        let Some(rec) = self.library.record(&c.object.asset_id) else {
            return Proposal::Impossible;
        };
        let subspaces = rec.subspaces();
        let fits: Vec<_> = subspaces
            .iter()
            .filter(|s| s.size[0] > extent.x + 0.02 && s.size[1] > extent.y && s.size[2] > extent.z + 0.01)
            .collect();
        if fits.is_empty() {
            return Proposal::Impossible;
        }
        let sub = fits[rng.random_range(0..fits.len())];
        let span = 0.5 * (sub.size[0] - extent.x) - 0.01;
        let local = Vec3::new(
            sub.center[0] + rng.random_range(-span..=span),
            sub.center[1],
            sub.center[2] - 0.5 * sub.size[2],
        );
        let p = c.object.translation + c.object.rotation * local;
        let mut o = item.object(
            p,
            c.object.rotation.to_euler(glam::EulerRot::ZYX).0,
            Relation::Inside,
            Some(c.object.id.clone()),
        );
        o.subspace = Some(sub.name.clone());
        Proposal::Object((o, None, true))
    }
}

/// One of the placed objects playing one of `roles`, at random; `None` when there is none.
fn pick_of<'p>(rng: &mut ChaCha8Rng, placed: &'p [Placed], roles: &[&str]) -> Option<&'p Placed> {
    let options: Vec<&Placed> = placed.iter().filter(|p| roles.contains(&p.role.as_str())).collect();
    (!options.is_empty()).then(|| options[rng.random_range(0..options.len())])
}

/// Jobs running at once take turns at the composer and its renderer.
impl GuideSource for std::sync::Mutex<ProceduralGuide> {
    fn name(&self) -> &'static str {
        "procedural"
    }

    fn guide(&self, request: &GuideRequest) -> Result<Guide> {
        self.lock()
            .map_err(|_| PipelineError::Other("the procedural guide source is poisoned".into()))?
            .draw(request)
    }
}

impl ProceduralGuide {
    /// A room composed for the prompt, rendered, with its exact depth, masks and labels, and the
    /// layout it was drawn from as the truth.
    pub fn draw(&mut self, request: &GuideRequest) -> Result<Guide> {
        if let Some(profile) = &request.perception {
            return Err(PipelineError::Input(format!(
                "perception profile '{profile}' was asked of the procedural guide source, whose guides come with exact depth and masks; profiles apply to image and http-images guides"
            )));
        }
        let mut layout = self.compose(request)?;
        let cam = ViewCamera {
            intrinsics: layout.camera.intrinsics,
            pose: layout.camera.pose,
            near: 0.05,
            far: 30.0,
        };
        let view = render_layout(
            &self.ctx,
            &mut self.renderer,
            &mut self.library,
            &layout.room,
            &layout.objects,
            &[cam],
        )?
        .into_iter()
        .next()
        .ok_or_else(|| PipelineError::Other("renderer returned no view".into()))?;
        let mut labels: BTreeMap<u32, String> = layout
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| (i as u32 + 1, o.category.clone()))
            .collect();
        labels.insert(FLOOR_ID, "floor".into());
        labels.insert(WALL_ID, "wall".into());
        let observation = Observation {
            width: view.width,
            height: view.height,
            rgba: view.rgba,
            intrinsics: layout.camera.intrinsics,
            depth: view.depth,
            instances: view.instance,
            labels,
            relation_hints: Vec::new(),
            provenance: super::ObservationProvenance {
                backends: [
                    ("guide", "procedural"),
                    ("depth", "renderer"),
                    ("segmentation", "renderer"),
                    ("labels", "renderer"),
                ]
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .into(),
                depth_source: super::DepthSource::Rendered,
                ..Default::default()
            },
        };
        layout.provenance.guide_hash = blake3::hash(&observation.rgba).to_hex().to_string();
        Ok(Guide {
            observation,
            truth: Some(layout),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_height_of_a_box_top() {
        let mut b = imaginarium_indexer::library::shapes::MeshBuilder::default();
        let m = b.material("m", [1.0; 3]);
        b.block(m, Vec3::new(-0.5, -0.5, 0.0), Vec3::new(0.5, 0.5, 0.7));
        let mesh = b.finish();
        assert!((surface_height(&mesh, Vec2::new(0.1, -0.2)).unwrap() - 0.7).abs() < 1e-6);
        assert!(surface_height(&mesh, Vec2::new(0.9, 0.0)).is_none());
    }

    #[test]
    fn facing_turns_front_toward_direction() {
        for dir in [Vec2::X, Vec2::Y, Vec2::NEG_X, Vec2::new(1.0, -1.0).normalize()] {
            let front = Quat::from_rotation_z(yaw_facing(dir)) * Vec3::NEG_Y;
            assert!((front.truncate() - dir).length() < 1e-5, "{dir} → {front}");
        }
    }
}
