//! Part-based generators for every category of the built-in library, in the canonical frame
//! (metres, +Z up, front toward −Y, origin at the bottom centre). Each takes a variant number
//! (0, 1, 2: visibly different designs) and a seeded generator for colours and small jitter.

use glam::{Quat, Vec2, Vec3, vec3};
use imaginarium_shared::asset::{Subspace, Symmetry};
use imaginarium_shared::mesh::Mesh;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::shapes::MeshBuilder;
use super::textures;

/// What one generator call makes.
pub struct Made {
    pub mesh: Mesh,
    pub caption: String,
    pub subspaces: Vec<Subspace>,
    /// Overrides the category's symmetry when a variant's design changes it.
    pub symmetry: Option<Symmetry>,
}

impl Made {
    fn new(b: MeshBuilder, caption: impl Into<String>) -> Made {
        Made {
            mesh: b.finish(),
            caption: caption.into(),
            subspaces: Vec::new(),
            symmetry: None,
        }
    }
    fn with_subspaces(mut self, s: Vec<Subspace>) -> Made {
        self.subspaces = s;
        self
    }
    fn with_symmetry(mut self, s: Symmetry) -> Made {
        self.symmetry = Some(s);
        self
    }
}

pub type Generator = fn(usize, &mut ChaCha8Rng) -> Made;

const WOODS: [(&str, [f32; 3]); 6] = [
    ("oak", [0.62, 0.45, 0.28]),
    ("walnut", [0.36, 0.24, 0.15]),
    ("birch", [0.82, 0.70, 0.52]),
    ("white", [0.90, 0.90, 0.88]),
    ("black", [0.13, 0.13, 0.14]),
    ("grey", [0.50, 0.50, 0.52]),
];
const FABRICS: [(&str, [f32; 3]); 8] = [
    ("navy", [0.15, 0.20, 0.40]),
    ("mustard", [0.80, 0.60, 0.15]),
    ("sage", [0.50, 0.60, 0.45]),
    ("terracotta", [0.70, 0.35, 0.25]),
    ("cream", [0.90, 0.86, 0.76]),
    ("charcoal", [0.25, 0.25, 0.27]),
    ("teal", [0.10, 0.45, 0.45]),
    ("rose", [0.80, 0.50, 0.55]),
];
const STEEL: [f32; 3] = [0.70, 0.70, 0.72];
const BRASS: [f32; 3] = [0.78, 0.62, 0.30];
const DARK_METAL: [f32; 3] = [0.10, 0.10, 0.11];

fn pick<'a>(palette: &'a [(&'a str, [f32; 3])], rng: &mut ChaCha8Rng) -> (&'a str, [f32; 3]) {
    palette[rng.random_range(0..palette.len())]
}

fn shade(c: [f32; 3], f: f32) -> [f32; 3] {
    c.map(|v| (v * f).clamp(0.0, 1.0))
}

fn jitter(rng: &mut ChaCha8Rng, v: f32, frac: f32) -> f32 {
    v * (1.0 + rng.random_range(-frac..frac))
}

fn sub(name: &str, center: Vec3, size: Vec3) -> Subspace {
    Subspace {
        name: name.into(),
        center: center.to_array(),
        size: size.to_array(),
    }
}

/// Four legs under a rectangle of size `w × d`, inset by `inset`, `h` tall.
fn four_legs(b: &mut MeshBuilder, m: usize, w: f32, d: f32, h: f32, t: f32, inset: f32) {
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            let c = vec3(
                sx * (0.5 * w - inset - 0.5 * t),
                sy * (0.5 * d - inset - 0.5 * t),
                0.5 * h,
            );
            b.cuboid(m, c, vec3(t, t, h));
        }
    }
}

/// Drawer front with a knob, on the −Y face at `y_front`: `at` is its centre (x, z), `size` its
/// width and height, `materials` the front's and the knob's.
fn drawer(b: &mut MeshBuilder, materials: (usize, usize), at: Vec2, size: Vec2, y_front: f32) {
    let ((front, knob), (x, z), (w, h)) = (materials, (at.x, at.y), (size.x, size.y));
    b.cuboid(front, vec3(x, y_front - 0.01, z), vec3(w - 0.02, 0.02, h - 0.02));
    b.rod(knob, vec3(x, y_front - 0.02, z), vec3(x, y_front - 0.045, z), 0.012, 8);
}

pub fn bed(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let (fab_name, fabric) = pick(&FABRICS, rng);
    let frame = b.material("frame", wood);
    let mattress = b.material("mattress", [0.93, 0.93, 0.9]);
    let blanket = b.material("blanket", fabric);
    let pillow = b.material("pillow", [0.96, 0.95, 0.92]);
    let w = [0.95, 1.45, 1.85][v] * jitter(rng, 1.0, 0.03);
    let l = [2.05, 2.10, 2.15][v];
    let frame_h = [0.35, 0.30, 0.22][v];
    let head_h = [0.95, 1.15, 0.85][v];
    let t = 0.06;
    match v {
        0 => {
            b.block(frame, vec3(-w / 2.0, -l / 2.0, 0.1), vec3(w / 2.0, l / 2.0, frame_h));
            b.block(frame, vec3(-w / 2.0, l / 2.0 - t, 0.0), vec3(w / 2.0, l / 2.0, head_h));
            b.block(frame, vec3(-w / 2.0, -l / 2.0, 0.0), vec3(w / 2.0, -l / 2.0 + t, 0.55));
            four_legs(&mut b, frame, w, l, 0.1, 0.07, 0.0);
        }
        1 => {
            let legs = b.material("legs", DARK_METAL);
            b.block(
                blanket,
                vec3(-w / 2.0, -l / 2.0, 0.12),
                vec3(w / 2.0, l / 2.0 - 0.1, frame_h),
            );
            b.block(
                blanket,
                vec3(-w / 2.0 - 0.04, l / 2.0 - 0.12, 0.12),
                vec3(w / 2.0 + 0.04, l / 2.0, head_h - 0.1),
            );
            b.ellipsoid(
                blanket,
                vec3(0.0, l / 2.0 - 0.06, head_h - 0.1),
                vec3(w / 2.0 + 0.04, 0.06, 0.1),
                16,
            );
            four_legs(&mut b, legs, w, l - 0.1, 0.12, 0.04, 0.05);
        }
        _ => {
            b.block(
                frame,
                vec3(-w / 2.0 - 0.1, -l / 2.0 - 0.05, 0.0),
                vec3(w / 2.0 + 0.1, l / 2.0, frame_h),
            );
            let slats = 7;
            for i in 0..slats {
                let x = -w / 2.0 + (i as f32 + 0.5) * w / slats as f32;
                b.block(
                    frame,
                    vec3(x - 0.04, l / 2.0 - 0.05, frame_h),
                    vec3(x + 0.04, l / 2.0, head_h),
                );
            }
            b.block(
                frame,
                vec3(-w / 2.0 - 0.1, l / 2.0 - 0.05, head_h - 0.05),
                vec3(w / 2.0 + 0.1, l / 2.0, head_h),
            );
        }
    }
    let top = frame_h + 0.22;
    b.block(
        mattress,
        vec3(-w / 2.0 + 0.02, -l / 2.0 + 0.04, frame_h),
        vec3(w / 2.0 - 0.02, l / 2.0 - 0.1, top),
    );
    b.block(
        blanket,
        vec3(-w / 2.0, -l / 2.0 + 0.02, top - 0.12),
        vec3(w / 2.0, l / 2.0 - 0.7, top + 0.03),
    );
    let pillows = if v == 0 { 1 } else { 2 };
    for i in 0..pillows {
        let x = if pillows == 1 { 0.0 } else { (i as f32 - 0.5) * w * 0.48 };
        b.ellipsoid(
            pillow,
            vec3(x, l / 2.0 - 0.35, top + 0.06),
            vec3(w / pillows as f32 * 0.4, 0.2, 0.07),
            14,
        );
    }
    let size = ["single", "double", "king-size"][v];
    let style = [
        "panel bed with a footboard",
        "upholstered bed with a rounded headboard",
        "low platform bed with a slatted headboard",
    ][v];
    Made::new(b, format!("A {size} {wood_name} {style} and a {fab_name} blanket"))
}

pub fn nightstand(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let body = b.material("body", wood);
    let front = b.material("front", shade(wood, 0.85));
    let knob = b.material("knob", BRASS);
    let (w, d, h) = ([0.45, 0.50, 0.55][v], 0.40, [0.58, 0.62, 0.52][v]);
    let y_front = -d / 2.0;
    let mut spaces = Vec::new();
    match v {
        0 => {
            b.block(body, vec3(-w / 2.0, -d / 2.0, 0.05), vec3(w / 2.0, d / 2.0, h));
            four_legs(&mut b, body, w, d, 0.05, 0.04, 0.01);
            let dh = (h - 0.05) / 2.0;
            for k in 0..2 {
                drawer(
                    &mut b,
                    (front, knob),
                    Vec2::new(0.0, 0.05 + dh * (k as f32 + 0.5)),
                    Vec2::new(w, dh),
                    y_front,
                );
            }
        }
        1 => {
            // A drawer on top, an open shelf below.
            b.block(body, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(-w / 2.0 + 0.02, d / 2.0, h));
            b.block(body, vec3(w / 2.0 - 0.02, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, h));
            b.block(body, vec3(-w / 2.0, d / 2.0 - 0.02, 0.0), vec3(w / 2.0, d / 2.0, h));
            b.block(body, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, 0.06));
            b.block(body, vec3(-w / 2.0, -d / 2.0, h * 0.6), vec3(w / 2.0, d / 2.0, h));
            drawer(
                &mut b,
                (front, knob),
                Vec2::new(0.0, h * 0.8),
                Vec2::new(w, h * 0.4),
                y_front,
            );
            spaces.push(sub(
                "shelf_0",
                vec3(0.0, 0.0, 0.06 + (h * 0.6 - 0.06) / 2.0),
                vec3(w - 0.04, d - 0.04, h * 0.6 - 0.06),
            ));
        }
        _ => {
            // Tapered legs, one drawer, an open cubby above it.
            let legs = b.material("legs", shade(wood, 0.7));
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    b.rod(
                        legs,
                        vec3(sx * (w / 2.0 - 0.03), sy * (d / 2.0 - 0.03), 0.0),
                        vec3(sx * (w / 2.0 - 0.05), sy * (d / 2.0 - 0.05), 0.2),
                        0.015,
                        8,
                    );
                }
            }
            b.block(body, vec3(-w / 2.0, -d / 2.0, 0.2), vec3(w / 2.0, d / 2.0, 0.36));
            drawer(&mut b, (front, knob), Vec2::new(0.0, 0.28), Vec2::new(w, 0.16), y_front);
            b.block(body, vec3(-w / 2.0, -d / 2.0, 0.36), vec3(-w / 2.0 + 0.02, d / 2.0, h));
            b.block(body, vec3(w / 2.0 - 0.02, -d / 2.0, 0.36), vec3(w / 2.0, d / 2.0, h));
            b.block(body, vec3(-w / 2.0, d / 2.0 - 0.02, 0.36), vec3(w / 2.0, d / 2.0, h));
            b.block(body, vec3(-w / 2.0, -d / 2.0, h - 0.02), vec3(w / 2.0, d / 2.0, h));
            spaces.push(sub(
                "cubby_0",
                vec3(0.0, 0.0, (0.36 + h - 0.02) / 2.0),
                vec3(w - 0.04, d - 0.04, h - 0.38),
            ));
        }
    }
    let style = [
        "with two drawers",
        "with a drawer over an open shelf",
        "on tapered legs with a drawer and an open cubby",
    ][v];
    Made::new(b, format!("A {wood_name} nightstand {style}")).with_subspaces(spaces)
}

pub fn wardrobe(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let body = b.material("body", wood);
    let door = b.material("door", shade(wood, 0.9));
    let handle = b.material("handle", if v == 1 { DARK_METAL } else { STEEL });
    let (w, d, h) = ([1.0, 1.2, 1.6][v], 0.6, [1.9, 2.0, 2.1][v]);
    let base = 0.08;
    b.block(body, vec3(-w / 2.0, -d / 2.0 + 0.02, base), vec3(w / 2.0, d / 2.0, h));
    b.block(
        body,
        vec3(-w / 2.0 + 0.03, -d / 2.0 + 0.04, 0.0),
        vec3(w / 2.0 - 0.03, d / 2.0 - 0.02, base),
    );
    let doors = [2, 2, 3][v];
    let door_bottom = base;
    let door_top = if v == 2 { h - 0.35 } else { h - 0.02 };
    let dw = w / doors as f32;
    for k in 0..doors {
        let x = -w / 2.0 + dw * (k as f32 + 0.5);
        b.block(
            door,
            vec3(x - dw / 2.0 + 0.005, -d / 2.0, door_bottom + 0.01),
            vec3(x + dw / 2.0 - 0.005, -d / 2.0 + 0.02, door_top),
        );
        let hx = if k % 2 == 0 {
            x + dw / 2.0 - 0.06
        } else {
            x - dw / 2.0 + 0.06
        };
        let zc = (door_bottom + door_top) / 2.0;
        b.rod(
            handle,
            vec3(hx, -d / 2.0 - 0.03, zc - 0.15),
            vec3(hx, -d / 2.0 - 0.03, zc + 0.15),
            0.01,
            8,
        );
    }
    if v == 2 {
        for k in 0..3 {
            let x = -w / 2.0 + dw * (k as f32 + 0.5);
            drawer(
                &mut b,
                (door, handle),
                Vec2::new(x, h - 0.18),
                Vec2::new(dw, 0.3),
                -d / 2.0 + 0.02,
            );
        }
    }
    if v == 1 {
        b.block(
            body,
            vec3(-w / 2.0 - 0.02, -d / 2.0, h - 0.02),
            vec3(w / 2.0 + 0.02, d / 2.0, h + 0.03),
        );
    }
    let inner_h = door_top - door_bottom;
    let shelves = 3;
    let spaces = (0..shelves)
        .map(|k| {
            let zc = door_bottom + inner_h * (k as f32 + 0.5) / shelves as f32;
            sub(
                &format!("shelf_{k}"),
                vec3(0.0, 0.02, zc),
                vec3(w - 0.08, d - 0.1, inner_h / shelves as f32 - 0.03),
            )
        })
        .collect();
    let style = ["two-door", "two-door with a crown top", "three-door with top drawers"][v];
    Made::new(b, format!("A {wood_name} {style} wardrobe")).with_subspaces(spaces)
}

pub fn bookshelf(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let body = b.material("body", wood);
    let back = b.material(
        "back",
        if v == 1 {
            pick(&FABRICS, rng).1
        } else {
            shade(wood, 0.8)
        },
    );
    let (w, d, h) = ([0.8, 1.0, 1.2][v], 0.32, [1.8, 2.0, 1.1][v]);
    let t = 0.025;
    b.block(body, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(-w / 2.0 + t, d / 2.0, h));
    b.block(body, vec3(w / 2.0 - t, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, h));
    b.block(
        back,
        vec3(-w / 2.0 + t, d / 2.0 - 0.01, 0.0),
        vec3(w / 2.0 - t, d / 2.0, h),
    );
    let shelves = [5, 6, 3][v];
    let columns = if v == 2 { 2 } else { 1 };
    let gap = (h - t) / shelves as f32;
    let mut spaces = Vec::new();
    for k in 0..=shelves {
        let z = k as f32 * gap;
        b.block(
            body,
            vec3(-w / 2.0 + t, -d / 2.0, z),
            vec3(w / 2.0 - t, d / 2.0 - 0.01, z + t),
        );
        if k < shelves {
            let inner_w = (w - 2.0 * t - (columns - 1) as f32 * t) / columns as f32;
            for c in 0..columns {
                let x = -w / 2.0 + t + inner_w * (c as f32 + 0.5) + c as f32 * t;
                spaces.push(sub(
                    &format!("shelf_{k}_{c}"),
                    vec3(x, -0.005, z + t + (gap - t) / 2.0),
                    vec3(inner_w - 0.01, d - 0.03, gap - t - 0.01),
                ));
            }
        }
    }
    if columns == 2 {
        b.block(body, vec3(-t / 2.0, -d / 2.0, 0.0), vec3(t / 2.0, d / 2.0 - 0.01, h));
    }
    let style = ["five-shelf", "tall six-shelf with a coloured back", "low two-column"][v];
    Made::new(b, format!("A {wood_name} {style} bookshelf")).with_subspaces(spaces)
}

pub fn desk(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let top = b.material("top", wood);
    let frame = b.material("frame", if v == 2 { DARK_METAL } else { shade(wood, 0.85) });
    let knob = b.material("knob", STEEL);
    let (w, d, h) = ([1.2, 1.4, 1.0][v], [0.6, 0.7, 0.55][v], 0.75);
    let t = [0.03, 0.04, 0.02][v];
    b.block(top, vec3(-w / 2.0, -d / 2.0, h - t), vec3(w / 2.0, d / 2.0, h));
    match v {
        0 => four_legs(&mut b, frame, w, d, h - t, 0.05, 0.02),
        1 => {
            b.block(
                frame,
                vec3(-w / 2.0, -d / 2.0 + 0.02, 0.0),
                vec3(-w / 2.0 + 0.03, d / 2.0 - 0.02, h - t),
            );
            b.block(
                frame,
                vec3(w / 2.0 - 0.45, -d / 2.0 + 0.02, 0.0),
                vec3(w / 2.0, d / 2.0 - 0.02, h - t),
            );
            b.block(
                frame,
                vec3(-w / 2.0 + 0.03, d / 2.0 - 0.05, 0.3),
                vec3(w / 2.0 - 0.45, d / 2.0 - 0.03, h - t),
            );
            for k in 0..3 {
                drawer(
                    &mut b,
                    (top, knob),
                    Vec2::new(w / 2.0 - 0.225, 0.12 + 0.22 * k as f32 + 0.11),
                    Vec2::new(0.45, 0.22),
                    -d / 2.0 + 0.02,
                );
            }
        }
        _ => {
            for sx in [-1.0f32, 1.0] {
                let x = sx * (w / 2.0 - 0.03);
                b.rod(
                    frame,
                    vec3(x, -d / 2.0 + 0.03, 0.0),
                    vec3(x, -d / 2.0 + 0.03, h - t),
                    0.015,
                    8,
                );
                b.rod(
                    frame,
                    vec3(x, d / 2.0 - 0.03, 0.0),
                    vec3(x, d / 2.0 - 0.03, h - t),
                    0.015,
                    8,
                );
                b.rod(
                    frame,
                    vec3(x, -d / 2.0 + 0.03, 0.02),
                    vec3(x, d / 2.0 - 0.03, 0.02),
                    0.012,
                    8,
                );
            }
            b.block(
                frame,
                vec3(-w / 2.0 + 0.05, d / 2.0 - 0.05, h - t - 0.2),
                vec3(w / 2.0 - 0.05, d / 2.0 - 0.03, h - t),
            );
            drawer(
                &mut b,
                (top, knob),
                Vec2::new(-w / 4.0, h - t - 0.05),
                Vec2::new(w * 0.4, 0.08),
                -d / 2.0 + 0.04,
            );
        }
    }
    let style = ["four-legged", "pedestal with three drawers", "metal-frame writing"][v];
    Made::new(b, format!("A {wood_name} {style} desk"))
}

pub fn office_chair(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (fab_name, fabric) = pick(&FABRICS, rng);
    let seat = b.material("upholstery", fabric);
    let metal = b.material("base", if v == 1 { STEEL } else { DARK_METAL });
    let plastic = b.material("plastic", [0.08, 0.08, 0.08]);
    let seat_h = 0.48;
    let r = 0.32;
    for k in 0..5 {
        let a = k as f32 / 5.0 * std::f32::consts::TAU + std::f32::consts::FRAC_PI_2;
        let tip = vec3(r * a.cos(), r * a.sin(), 0.06);
        b.rod(metal, vec3(0.0, 0.0, 0.08), tip, 0.018, 6);
        b.ellipsoid(plastic, vec3(tip.x, tip.y, 0.03), vec3(0.03, 0.03, 0.03), 8);
    }
    b.cylinder(metal, vec3(0.0, 0.0, 0.06), 0.03, seat_h - 0.12, 10);
    let (sw, sd) = ([0.5, 0.48, 0.54][v], 0.48);
    b.block(
        seat,
        vec3(-sw / 2.0, -sd / 2.0, seat_h - 0.08),
        vec3(sw / 2.0, sd / 2.0, seat_h),
    );
    let back_top = [0.95, 0.9, 1.25][v];
    let tilt = Quat::from_rotation_x(-0.12);
    let back_h = back_top - seat_h - 0.05;
    b.cuboid_rot(
        seat,
        vec3(0.0, sd / 2.0 + 0.02, seat_h + 0.05 + back_h / 2.0),
        vec3(sw * 0.95, 0.07, back_h),
        tilt,
    );
    b.rod(
        metal,
        vec3(0.0, sd / 2.0 - 0.05, seat_h - 0.06),
        vec3(0.0, sd / 2.0 + 0.02, seat_h + 0.12),
        0.02,
        6,
    );
    if v == 2 {
        b.cuboid_rot(
            seat,
            vec3(0.0, sd / 2.0 + 0.1, back_top + 0.05),
            vec3(0.3, 0.08, 0.14),
            tilt,
        );
    }
    if v != 1 {
        for sx in [-1.0f32, 1.0] {
            let x = sx * (sw / 2.0 + 0.02);
            b.rod(
                plastic,
                vec3(x, 0.0, seat_h - 0.05),
                vec3(x, 0.0, seat_h + 0.2),
                0.015,
                6,
            );
            b.block(
                plastic,
                vec3(x - 0.03, -0.18, seat_h + 0.2),
                vec3(x + 0.03, 0.12, seat_h + 0.23),
            );
        }
    }
    let style = [
        "task chair with armrests",
        "armless chrome-base chair",
        "high-back chair with a headrest",
    ][v];
    Made::new(b, format!("A {fab_name} office {style}"))
}

pub fn dining_chair(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let (fab_name, fabric) = pick(&FABRICS, rng);
    let frame = b.material("frame", wood);
    let cushion = b.material("seat", if v == 1 { fabric } else { shade(wood, 0.9) });
    let (w, d, seat_h) = ([0.44, 0.47, 0.45][v], [0.48, 0.52, 0.46][v], 0.46);
    let back_top = [0.9, 0.95, 1.0][v];
    let t = 0.04;
    // Front legs to seat height, back legs up to the top of the back.
    for sx in [-1.0f32, 1.0] {
        let x = sx * (w / 2.0 - t / 2.0);
        b.block(
            frame,
            vec3(x - t / 2.0, -d / 2.0, 0.0),
            vec3(x + t / 2.0, -d / 2.0 + t, seat_h - 0.04),
        );
        b.block(
            frame,
            vec3(x - t / 2.0, d / 2.0 - t, 0.0),
            vec3(x + t / 2.0, d / 2.0, back_top),
        );
    }
    b.block(
        cushion,
        vec3(-w / 2.0, -d / 2.0, seat_h - 0.05),
        vec3(w / 2.0, d / 2.0, seat_h),
    );
    let by = d / 2.0 - t / 2.0;
    match v {
        0 => {
            for k in 0..5 {
                let x = -w / 2.0 + t + (k as f32 + 0.5) * (w - 2.0 * t) / 5.0;
                b.block(
                    frame,
                    vec3(x - 0.015, by - 0.01, seat_h),
                    vec3(x + 0.015, by + 0.01, back_top - 0.06),
                );
            }
            b.block(
                frame,
                vec3(-w / 2.0, by - 0.015, back_top - 0.08),
                vec3(w / 2.0, by + 0.015, back_top),
            );
        }
        1 => {
            b.block(
                cushion,
                vec3(-w / 2.0 + t, by - 0.03, seat_h + 0.08),
                vec3(w / 2.0 - t, by + 0.02, back_top - 0.02),
            );
        }
        _ => {
            for k in 0..4 {
                let z = seat_h + 0.12 + k as f32 * (back_top - seat_h - 0.14) / 3.0;
                b.block(
                    frame,
                    vec3(-w / 2.0, by - 0.012, z - 0.025),
                    vec3(w / 2.0, by + 0.012, z + 0.025),
                );
            }
            for sy in [-1.0f32, 1.0] {
                b.block(
                    frame,
                    vec3(-w / 2.0, sy * (d / 2.0 - t / 2.0) - 0.01, 0.15),
                    vec3(w / 2.0, sy * (d / 2.0 - t / 2.0) + 0.01, 0.18),
                );
            }
        }
    }
    let style = [
        format!("{wood_name} dining chair with a spindle back"),
        format!("{wood_name} dining chair with a {fab_name} upholstered back"),
        format!("{wood_name} ladder-back dining chair"),
    ];
    Made::new(b, format!("A {}", style[v]))
}

pub fn dining_table(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let top = b.material("top", wood);
    let base = b.material("base", if v == 2 { DARK_METAL } else { shade(wood, 0.8) });
    let (w, d, h) = ([1.6, 1.9, 1.4][v], [0.9, 1.0, 0.8][v], 0.76);
    let t = 0.04;
    b.block(top, vec3(-w / 2.0, -d / 2.0, h - t), vec3(w / 2.0, d / 2.0, h));
    match v {
        0 => {
            four_legs(&mut b, base, w, d, h - t, 0.07, 0.05);
            b.block(
                base,
                vec3(-w / 2.0 + 0.06, -d / 2.0 + 0.06, h - t - 0.1),
                vec3(w / 2.0 - 0.06, -d / 2.0 + 0.08, h - t),
            );
            b.block(
                base,
                vec3(-w / 2.0 + 0.06, d / 2.0 - 0.08, h - t - 0.1),
                vec3(w / 2.0 - 0.06, d / 2.0 - 0.06, h - t),
            );
        }
        1 => {
            for sx in [-1.0f32, 1.0] {
                let x = sx * (w / 2.0 - 0.25);
                b.block(
                    base,
                    vec3(x - 0.05, -d / 2.0 + 0.12, h - t - 0.08),
                    vec3(x + 0.05, d / 2.0 - 0.12, h - t),
                );
                b.block(base, vec3(x - 0.04, -0.06, 0.08), vec3(x + 0.04, 0.06, h - t - 0.08));
                b.block(
                    base,
                    vec3(x - 0.06, -d / 2.0 + 0.1, 0.0),
                    vec3(x + 0.06, d / 2.0 - 0.1, 0.08),
                );
            }
            b.block(
                base,
                vec3(-w / 2.0 + 0.25, -0.03, 0.25),
                vec3(w / 2.0 - 0.25, 0.03, 0.31),
            );
        }
        _ => {
            for sx in [-1.0f32, 1.0] {
                for sy in [-1.0f32, 1.0] {
                    let foot = vec3(sx * (w / 2.0 - 0.06), sy * (d / 2.0 - 0.06), 0.0);
                    b.rod(
                        base,
                        foot,
                        vec3(sx * (w / 2.0 - 0.16), sy * (d / 2.0 - 0.12), h - t),
                        0.012,
                        6,
                    );
                    b.rod(
                        base,
                        foot,
                        vec3(sx * (w / 2.0 - 0.10), sy * (d / 2.0 - 0.22), h - t),
                        0.012,
                        6,
                    );
                }
            }
        }
    }
    let style = ["four-legged", "trestle", "hairpin-leg"][v];
    Made::new(b, format!("A rectangular {wood_name} {style} dining table"))
}

pub fn round_table(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let top = b.material("top", wood);
    let base = b.material("base", if v == 0 { DARK_METAL } else { shade(wood, 0.8) });
    let (r, h) = ([0.45, 0.6, 0.38][v], [0.74, 0.76, 0.55][v]);
    b.cylinder(top, vec3(0.0, 0.0, h - 0.035), r, 0.035, 32);
    let symmetry = match v {
        0 => {
            b.cylinder(base, Vec3::ZERO, r * 0.55, 0.03, 24);
            b.cylinder(base, vec3(0.0, 0.0, 0.03), 0.04, h - 0.065, 12);
            Symmetry::Zinf
        }
        1 => {
            for k in 0..4 {
                let a = k as f32 * std::f32::consts::FRAC_PI_2 + std::f32::consts::FRAC_PI_4;
                let p = vec3(r * 0.6 * a.cos(), r * 0.6 * a.sin(), 0.0);
                b.block(base, p - vec3(0.03, 0.03, 0.0), p + vec3(0.03, 0.03, h - 0.035));
            }
            Symmetry::Z4
        }
        _ => {
            for k in 0..3 {
                let a = k as f32 / 3.0 * std::f32::consts::TAU - std::f32::consts::FRAC_PI_2;
                let foot = vec3(r * 0.85 * a.cos(), r * 0.85 * a.sin(), 0.0);
                b.rod(
                    base,
                    foot,
                    vec3(r * 0.45 * a.cos(), r * 0.45 * a.sin(), h - 0.035),
                    0.02,
                    8,
                );
            }
            Symmetry::None
        }
    };
    let style = ["pedestal", "four-legged", "three-legged side"][v];
    Made::new(b, format!("A round {wood_name} {style} table")).with_symmetry(symmetry)
}

/// Base, back, arms and cushions of a sofa-like seat of footprint `size` (width, depth);
/// `materials` are fabric, cushion and legs.
fn sofa_body(b: &mut MeshBuilder, v: usize, size: Vec2, materials: [usize; 3], seats: usize) {
    let ((w, d), [fabric, cushion, legs]) = ((size.x, size.y), materials);
    let (seat_h, back_h) = ([0.45, 0.4, 0.44][v], [0.85, 0.75, 0.82][v]);
    let arm_w = [0.18, 0.08, 0.15][v];
    let arm_h = [0.65, 0.55, 0.6][v];
    let leg_h = if v == 1 { 0.15 } else { 0.08 };
    four_legs(b, legs, w, d, leg_h, 0.05, 0.04);
    b.block(
        fabric,
        vec3(-w / 2.0, -d / 2.0, leg_h),
        vec3(w / 2.0, d / 2.0, seat_h - 0.12),
    );
    b.block(
        fabric,
        vec3(-w / 2.0, d / 2.0 - 0.2, seat_h - 0.12),
        vec3(w / 2.0, d / 2.0, back_h),
    );
    b.block(
        fabric,
        vec3(-w / 2.0, -d / 2.0, leg_h),
        vec3(-w / 2.0 + arm_w, d / 2.0, arm_h),
    );
    b.block(
        fabric,
        vec3(w / 2.0 - arm_w, -d / 2.0, leg_h),
        vec3(w / 2.0, d / 2.0, arm_h),
    );
    let inner = w - 2.0 * arm_w;
    let cw = inner / seats as f32;
    for k in 0..seats {
        let x = -inner / 2.0 + cw * (k as f32 + 0.5);
        b.block(
            cushion,
            vec3(x - cw / 2.0 + 0.01, -d / 2.0 + 0.02, seat_h - 0.12),
            vec3(x + cw / 2.0 - 0.01, d / 2.0 - 0.2, seat_h),
        );
        b.block(
            cushion,
            vec3(x - cw / 2.0 + 0.02, d / 2.0 - 0.32, seat_h),
            vec3(x + cw / 2.0 - 0.02, d / 2.0 - 0.2, back_h - 0.05),
        );
    }
}

pub fn sofa(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (fab_name, fab) = pick(&FABRICS, rng);
    let fabric = b.material("fabric", fab);
    let cushion = b.material("cushion", shade(fab, 1.12));
    let legs = b.material("legs", WOODS[1].1);
    let (w, d) = ([2.0, 1.8, 2.4][v], [0.9, 0.85, 0.95][v]);
    let seats = [3, 2, 3][v];
    sofa_body(&mut b, v, Vec2::new(w, d), [fabric, cushion, legs], seats);
    if v == 2 {
        // A chaise on the right (+x) reaching forward: the sofa is no longer mirror-symmetric.
        let arm_w = 0.15;
        let cw = (w - 2.0 * arm_w) / 3.0;
        b.block(
            fabric,
            vec3(w / 2.0 - arm_w - cw, -d / 2.0 - 0.7, 0.08),
            vec3(w / 2.0, -d / 2.0, 0.32),
        );
        b.block(
            cushion,
            vec3(w / 2.0 - arm_w - cw + 0.01, -d / 2.0 - 0.68, 0.32),
            vec3(w / 2.0 - arm_w - 0.01, -d / 2.0, 0.44),
        );
        b.block(
            fabric,
            vec3(w / 2.0 - arm_w, -d / 2.0 - 0.7, 0.32),
            vec3(w / 2.0, -d / 2.0, 0.6),
        );
    }
    let style = [
        "three-seat sofa with rolled arms",
        "low two-seat sofa on tall legs",
        "sectional sofa with a right-hand chaise",
    ][v];
    Made::new(b, format!("A {fab_name} {style}"))
}

pub fn armchair(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (fab_name, fab) = pick(&FABRICS, rng);
    let fabric = b.material("fabric", fab);
    let cushion = b.material("cushion", shade(fab, 1.1));
    let wood = b.material("wood", WOODS[rng.random_range(0..3)].1);
    match v {
        0 => sofa_body(&mut b, 0, Vec2::new(0.85, 0.85), [fabric, cushion, wood], 1),
        1 => {
            sofa_body(&mut b, 2, Vec2::new(0.8, 0.85), [fabric, cushion, wood], 1);
            // Wings and a tall back.
            b.block(fabric, vec3(-0.4, 0.22, 0.82), vec3(0.4, 0.425, 1.1));
            b.block(fabric, vec3(-0.4, 0.0, 0.6), vec3(-0.34, 0.425, 1.05));
            b.block(fabric, vec3(0.34, 0.0, 0.6), vec3(0.4, 0.425, 1.05));
        }
        _ => {
            // A lounge chair: wooden frame arms, slung seat and back.
            for sx in [-1.0f32, 1.0] {
                let x = sx * 0.36;
                b.block(wood, vec3(x - 0.025, -0.4, 0.0), vec3(x + 0.025, -0.35, 0.55));
                b.block(wood, vec3(x - 0.025, 0.3, 0.0), vec3(x + 0.025, 0.35, 0.55));
                b.block(wood, vec3(x - 0.035, -0.42, 0.55), vec3(x + 0.035, 0.37, 0.58));
            }
            b.block(cushion, vec3(-0.33, -0.38, 0.28), vec3(0.33, 0.3, 0.4));
            b.cuboid_rot(
                cushion,
                vec3(0.0, 0.3, 0.62),
                vec3(0.66, 0.1, 0.55),
                Quat::from_rotation_x(-0.3),
            );
        }
    }
    let style = ["club armchair", "wingback armchair", "lounge chair with a wooden frame"][v];
    Made::new(b, format!("A {fab_name} {style}"))
}

pub fn coffee_table(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let top = b.material("top", wood);
    let frame = b.material("frame", if v == 1 { DARK_METAL } else { shade(wood, 0.8) });
    let knob = b.material("knob", BRASS);
    let (w, d, h) = ([1.1, 1.2, 1.0][v], [0.6, 0.55, 0.6][v], [0.42, 0.38, 0.45][v]);
    b.block(top, vec3(-w / 2.0, -d / 2.0, h - 0.04), vec3(w / 2.0, d / 2.0, h));
    let mut spaces = Vec::new();
    match v {
        0 => {
            four_legs(&mut b, frame, w, d, h - 0.04, 0.05, 0.03);
            b.block(
                top,
                vec3(-w / 2.0 + 0.05, -d / 2.0 + 0.05, 0.1),
                vec3(w / 2.0 - 0.05, d / 2.0 - 0.05, 0.13),
            );
            spaces.push(sub(
                "shelf_0",
                vec3(0.0, 0.0, 0.13 + (h - 0.17) / 2.0),
                vec3(w - 0.2, d - 0.12, h - 0.18),
            ));
        }
        1 => {
            for sx in [-1.0f32, 1.0] {
                b.block(
                    frame,
                    vec3(sx * w / 2.0 - 0.015 * (1.0 + sx), -d / 2.0, 0.0),
                    vec3(sx * w / 2.0 + 0.015 * (1.0 - sx), d / 2.0, h - 0.04),
                );
            }
        }
        _ => {
            b.block(frame, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, h - 0.04));
            drawer(
                &mut b,
                (top, knob),
                Vec2::new(-w / 4.0, h - 0.14),
                Vec2::new(w / 2.0, 0.16),
                -d / 2.0,
            );
            drawer(
                &mut b,
                (top, knob),
                Vec2::new(w / 4.0, h - 0.14),
                Vec2::new(w / 2.0, 0.16),
                -d / 2.0,
            );
        }
    }
    let style = [
        "coffee table with a lower shelf",
        "sled coffee table",
        "block coffee table with drawers at the front",
    ][v];
    Made::new(b, format!("A {wood_name} {style}")).with_subspaces(spaces)
}

pub fn tv_stand(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (wood_name, wood) = pick(&WOODS, rng);
    let body = b.material("body", wood);
    let door = b.material("door", shade(wood, 0.82));
    let knob = b.material("knob", STEEL);
    let (w, d, h) = ([1.6, 1.8, 1.4][v], 0.42, [0.5, 0.45, 0.6][v]);
    let base = if v == 2 { 0.15 } else { 0.05 };
    let mut spaces = Vec::new();
    b.block(body, vec3(-w / 2.0, -d / 2.0, h - 0.03), vec3(w / 2.0, d / 2.0, h));
    b.block(
        body,
        vec3(-w / 2.0, -d / 2.0, base),
        vec3(w / 2.0, d / 2.0, base + 0.03),
    );
    b.block(body, vec3(-w / 2.0, d / 2.0 - 0.02, base), vec3(w / 2.0, d / 2.0, h));
    let parts = 3;
    for k in 0..=parts {
        let x = -w / 2.0 + k as f32 * w / parts as f32;
        b.block(
            body,
            vec3((x - 0.015).max(-w / 2.0), -d / 2.0, base),
            vec3((x + 0.015).min(w / 2.0), d / 2.0, h),
        );
    }
    let cw = w / parts as f32;
    for k in 0..parts {
        let x = -w / 2.0 + cw * (k as f32 + 0.5);
        let closed = match v {
            0 => k != 1,
            1 => false,
            _ => true,
        };
        if closed {
            if v == 2 {
                drawer(
                    &mut b,
                    (door, knob),
                    Vec2::new(x, (base + h) / 2.0),
                    Vec2::new(cw, h - base - 0.04),
                    -d / 2.0,
                );
            } else {
                b.block(
                    door,
                    vec3(x - cw / 2.0 + 0.02, -d / 2.0 - 0.015, base + 0.035),
                    vec3(x + cw / 2.0 - 0.02, -d / 2.0, h - 0.035),
                );
                b.rod(
                    knob,
                    vec3(x, -d / 2.0 - 0.02, h - 0.08),
                    vec3(x, -d / 2.0 - 0.04, h - 0.08),
                    0.01,
                    6,
                );
            }
        } else {
            spaces.push(sub(
                &format!("compartment_{k}"),
                vec3(x, 0.0, (base + h) / 2.0),
                vec3(cw - 0.05, d - 0.05, h - base - 0.07),
            ));
        }
    }
    if base > 0.1 {
        four_legs(&mut b, door, w, d, base, 0.04, 0.05);
    } else {
        b.block(
            body,
            vec3(-w / 2.0 + 0.03, -d / 2.0 + 0.03, 0.0),
            vec3(w / 2.0 - 0.03, d / 2.0 - 0.03, base),
        );
    }
    let style = [
        "with two doors and an open middle",
        "with three open compartments",
        "on legs with three drawers",
    ][v];
    Made::new(b, format!("A {wood_name} TV stand {style}")).with_subspaces(spaces)
}

pub fn floor_lamp(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (fab_name, fab) = pick(&FABRICS, rng);
    let metal = b.material("metal", [BRASS, DARK_METAL, STEEL][v]);
    let shade_m = b.material("shade", shade(fab, 1.2));
    let symmetry = match v {
        0 => {
            b.cylinder(metal, Vec3::ZERO, 0.16, 0.03, 24);
            b.cylinder(metal, vec3(0.0, 0.0, 0.03), 0.012, 1.35, 8);
            b.frustum(shade_m, vec3(0.0, 0.0, 1.3), 0.22, 0.2, 0.3, 24);
            Symmetry::Zinf
        }
        1 => {
            // An arc lamp: the shade hangs forward (−y) of the base.
            b.block(metal, vec3(-0.15, 0.2, 0.0), vec3(0.15, 0.5, 0.06));
            let pts: Vec<Vec3> = (0..=10)
                .map(|i| {
                    let t = i as f32 / 10.0 * std::f32::consts::PI * 0.75;
                    vec3(0.0, 0.35 - 0.6 * (1.0 - t.cos()), 0.06 + 1.6 * t.sin())
                })
                .collect();
            for w in pts.windows(2) {
                b.rod(metal, w[0], w[1], 0.015, 8);
            }
            let end = *pts.last().unwrap_or(&Vec3::ZERO);
            b.lathe(
                shade_m,
                vec3(end.x, end.y, end.z - 0.3),
                &[(0.0, 0.0), (0.25, 0.0), (0.22, 0.12), (0.08, 0.28), (0.0, 0.3)],
                24,
            );
            Symmetry::None
        }
        _ => {
            for k in 0..3 {
                let a = k as f32 / 3.0 * std::f32::consts::TAU + std::f32::consts::FRAC_PI_2;
                b.rod(
                    metal,
                    vec3(0.3 * a.cos(), 0.3 * a.sin(), 0.0),
                    vec3(0.0, 0.0, 1.1),
                    0.014,
                    6,
                );
            }
            b.frustum(shade_m, vec3(0.0, 0.0, 1.08), 0.25, 0.12, 0.35, 24);
            Symmetry::None
        }
    };
    let style = [
        "brass floor lamp with a drum shade",
        "arc floor lamp",
        "tripod floor lamp",
    ][v];
    Made::new(b, format!("A {style}, {fab_name} shade")).with_symmetry(symmetry)
}

pub fn table_lamp(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (fab_name, fab) = pick(&FABRICS, rng);
    let body = b.material("body", [shade(fab, 0.6), [0.85, 0.82, 0.75], DARK_METAL][v]);
    let shade_m = b.material("shade", [0.95, 0.92, 0.85]);
    let symmetry = match v {
        0 => {
            b.cylinder(body, Vec3::ZERO, 0.08, 0.03, 20);
            b.cylinder(body, vec3(0.0, 0.0, 0.03), 0.012, 0.3, 8);
            b.frustum(shade_m, vec3(0.0, 0.0, 0.28), 0.15, 0.12, 0.2, 24);
            Symmetry::Zinf
        }
        1 => {
            b.lathe(
                body,
                Vec3::ZERO,
                &[
                    (0.0, 0.0),
                    (0.06, 0.0),
                    (0.11, 0.08),
                    (0.1, 0.2),
                    (0.03, 0.28),
                    (0.0, 0.28),
                ],
                20,
            );
            b.frustum(shade_m, vec3(0.0, 0.0, 0.28), 0.18, 0.08, 0.2, 24);
            Symmetry::Zinf
        }
        _ => {
            // A desk lamp whose head points forward (−y).
            b.cylinder(body, vec3(0.0, 0.05, 0.0), 0.08, 0.025, 20);
            b.rod(body, vec3(0.0, 0.05, 0.025), vec3(0.0, 0.12, 0.3), 0.01, 8);
            b.rod(body, vec3(0.0, 0.12, 0.3), vec3(0.0, -0.12, 0.42), 0.01, 8);
            b.lathe(
                shade_m,
                vec3(0.0, -0.14, 0.32),
                &[(0.0, 0.0), (0.07, 0.0), (0.04, 0.08), (0.0, 0.1)],
                16,
            );
            Symmetry::None
        }
    };
    let style = ["stem table lamp", "ceramic table lamp", "articulated desk lamp"][v];
    Made::new(b, format!("A {style} in {fab_name} tones")).with_symmetry(symmetry)
}

pub fn pendant_lamp(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let colour = pick(&FABRICS, rng).1;
    let metal = b.material("metal", [DARK_METAL, BRASS, STEEL][v]);
    let shade_m = b.material("shade", colour);
    let cord = 0.6;
    let symmetry = match v {
        0 => {
            b.lathe(
                shade_m,
                Vec3::ZERO,
                &[(0.0, 0.02), (0.2, 0.0), (0.17, 0.12), (0.06, 0.22), (0.0, 0.24)],
                24,
            );
            b.cylinder(metal, vec3(0.0, 0.0, 0.24), 0.006, cord, 6);
            Symmetry::Zinf
        }
        1 => {
            b.frustum(shade_m, Vec3::ZERO, 0.18, 0.18, 0.22, 24);
            b.cylinder(metal, vec3(0.0, 0.0, 0.22), 0.006, cord, 6);
            Symmetry::Zinf
        }
        _ => {
            b.cylinder(metal, vec3(0.0, 0.0, 0.15), 0.03, 0.1, 12);
            for k in 0..4 {
                let a = k as f32 * std::f32::consts::FRAC_PI_2;
                let tip = vec3(0.3 * a.cos(), 0.3 * a.sin(), 0.12);
                b.rod(metal, vec3(0.0, 0.0, 0.2), tip, 0.01, 6);
                b.frustum(shade_m, tip - vec3(0.0, 0.0, 0.12), 0.06, 0.04, 0.12, 12);
            }
            b.cylinder(metal, vec3(0.0, 0.0, 0.25), 0.006, cord, 6);
            Symmetry::Z4
        }
    };
    let style = ["dome pendant lamp", "drum pendant lamp", "four-arm chandelier"][v];
    Made::new(b, format!("A {style}")).with_symmetry(symmetry)
}

pub fn rug(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (a_name, a) = pick(&FABRICS, rng);
    let (_, c) = pick(&FABRICS, rng);
    let tex = b.textured("rug", [1.0; 3], Some(textures::rug(v, a, shade(c, 0.8))));
    let edge = b.material("edge", shade(a, 0.7));
    let t = 0.012;
    let symmetry = if v == 2 {
        let r = 0.8;
        b.cylinder(edge, Vec3::ZERO, r, t * 0.9, 40);
        b.panel(tex, vec3(0.0, 0.0, t), Vec2::splat(2.0 * r * 0.7), Vec3::Z);
        Symmetry::Zinf
    } else {
        let (w, d) = ([2.0, 2.4][v], [1.4, 1.7][v]);
        b.block(edge, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, t * 0.9));
        b.panel(tex, vec3(0.0, 0.0, t), Vec2::new(w, d), Vec3::Z);
        Symmetry::Z2
    };
    let style = [
        "striped rectangular rug",
        "bordered rug with a medallion",
        "round rug with rings",
    ][v];
    Made::new(b, format!("A {a_name} {style}")).with_symmetry(symmetry)
}

pub fn picture(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let frame_c = [WOODS[4].1, BRASS, WOODS[2].1][v];
    let frame = b.material("frame", frame_c);
    let art = b.textured("canvas", [1.0; 3], Some(textures::painting(v, rng)));
    let (w, h) = ([0.6, 0.9, 0.5][v], [0.8, 0.6, 0.5][v]);
    let (d, f) = (0.035, 0.04);
    // Frame bars, the canvas set back a little on the front (−y).
    b.block(frame, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, f));
    b.block(frame, vec3(-w / 2.0, -d / 2.0, h - f), vec3(w / 2.0, d / 2.0, h));
    b.block(frame, vec3(-w / 2.0, -d / 2.0, f), vec3(-w / 2.0 + f, d / 2.0, h - f));
    b.block(frame, vec3(w / 2.0 - f, -d / 2.0, f), vec3(w / 2.0, d / 2.0, h - f));
    let back = b.material("back", [0.55, 0.45, 0.35]);
    b.block(back, vec3(-w / 2.0 + f, 0.0, f), vec3(w / 2.0 - f, d / 2.0, h - f));
    b.panel(
        art,
        vec3(0.0, -0.001, h / 2.0),
        Vec2::new(w - 2.0 * f, h - 2.0 * f),
        Vec3::NEG_Y,
    );
    let style = [
        "portrait landscape painting in a black frame",
        "colour-field print in a brass frame",
        "square abstract print in a birch frame",
    ][v];
    Made::new(b, format!("A {style}"))
}

pub fn mirror(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let frame = b.material("frame", pick(&WOODS, rng).1);
    let glass = b.material("glass", [0.75, 0.82, 0.88]);
    let symmetry = match v {
        0 => {
            let (w, h) = (0.6, 1.6);
            b.block(frame, vec3(-w / 2.0, -0.02, 0.0), vec3(w / 2.0, 0.02, h));
            b.block(
                glass,
                vec3(-w / 2.0 + 0.05, -0.025, 0.05),
                vec3(w / 2.0 - 0.05, -0.02, h - 0.05),
            );
            Symmetry::None
        }
        1 => {
            let r = 0.4;
            b.rod(frame, vec3(0.0, 0.02, r), vec3(0.0, -0.02, r), r, 32);
            b.rod(glass, vec3(0.0, -0.02, r), vec3(0.0, -0.025, r), r - 0.04, 32);
            Symmetry::None
        }
        _ => {
            let (w, h) = (0.8, 0.6);
            b.block(frame, vec3(-w / 2.0, -0.02, 0.1), vec3(w / 2.0, 0.02, h));
            b.block(
                glass,
                vec3(-w / 2.0 + 0.04, -0.025, 0.14),
                vec3(w / 2.0 - 0.04, -0.02, h - 0.04),
            );
            b.block(frame, vec3(-w / 2.0, -0.12, 0.0), vec3(w / 2.0, 0.02, 0.03));
            b.block(frame, vec3(-w / 2.0, -0.02, 0.0), vec3(w / 2.0, 0.02, 0.1));
            Symmetry::None
        }
    };
    let style = [
        "tall rectangular wall mirror",
        "round wall mirror",
        "wall mirror with a shelf",
    ][v];
    Made::new(b, format!("A {style}")).with_symmetry(symmetry)
}

pub fn potted_plant(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let pot_c = [[0.7, 0.4, 0.28], [0.9, 0.9, 0.88], [0.2, 0.22, 0.25]][v];
    let pot = b.material("pot", pot_c);
    let leaf = b.material("leaves", [[0.2, 0.5, 0.2], [0.15, 0.4, 0.18], [0.35, 0.55, 0.3]][v]);
    let soil = b.material("soil", [0.25, 0.18, 0.12]);
    let (pr, ph) = ([0.15, 0.12, 0.1][v], [0.3, 0.35, 0.18][v]);
    b.lathe(
        pot,
        Vec3::ZERO,
        &[
            (0.0, 0.0),
            (pr * 0.75, 0.0),
            (pr, ph),
            (pr * 0.92, ph),
            (pr * 0.92, ph - 0.02),
            (0.0, ph - 0.02),
        ],
        20,
    );
    b.cylinder(soil, vec3(0.0, 0.0, ph - 0.03), pr * 0.9, 0.01, 16);
    match v {
        0 => {
            for _ in 0..9 {
                let c = vec3(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.15..0.15),
                    ph + rng.random_range(0.1..0.4),
                );
                b.ellipsoid(leaf, c, Vec3::splat(rng.random_range(0.1..0.16)), 10);
            }
        }
        1 => {
            let stem = b.material("stem", [0.4, 0.3, 0.2]);
            b.rod(stem, vec3(0.0, 0.0, ph - 0.02), vec3(0.02, 0.0, ph + 1.0), 0.015, 6);
            for k in 0..12 {
                let z = ph + 0.4 + k as f32 * 0.05;
                let a = k as f32 * 2.4;
                let dir = vec3(a.cos(), a.sin(), 0.4).normalize();
                b.cuboid_rot(
                    leaf,
                    vec3(0.0, 0.0, z) + dir * 0.15,
                    vec3(0.28, 0.1, 0.01),
                    Quat::from_rotation_arc(Vec3::X, dir),
                );
            }
        }
        _ => {
            b.ellipsoid(leaf, vec3(0.0, 0.0, ph + 0.18), vec3(0.06, 0.06, 0.2), 12);
            b.ellipsoid(leaf, vec3(0.07, 0.0, ph + 0.2), vec3(0.03, 0.03, 0.08), 10);
            b.ellipsoid(leaf, vec3(-0.06, 0.02, ph + 0.12), vec3(0.03, 0.03, 0.07), 10);
        }
    }
    let style = [
        "bushy potted plant in a terracotta pot",
        "tall leafy plant in a white pot",
        "small cactus in a dark pot",
    ][v];
    Made::new(b, format!("A {style}"))
}

pub fn vase(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&FABRICS, rng);
    let m = b.material("ceramic", c);
    let profile: &[(f32, f32)] = match v {
        0 => &[
            (0.0, 0.0),
            (0.05, 0.0),
            (0.09, 0.08),
            (0.08, 0.18),
            (0.035, 0.26),
            (0.045, 0.3),
            (0.0, 0.3),
        ],
        1 => &[(0.0, 0.0), (0.06, 0.0), (0.07, 0.3), (0.06, 0.45), (0.0, 0.45)],
        _ => &[
            (0.0, 0.0),
            (0.04, 0.0),
            (0.12, 0.1),
            (0.1, 0.16),
            (0.05, 0.18),
            (0.0, 0.18),
        ],
    };
    b.lathe(m, Vec3::ZERO, profile, 24);
    let style = ["bottle vase", "tall cylinder vase", "squat bowl vase"][v];
    Made::new(b, format!("A {name} ceramic {style}"))
}

pub fn book(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&FABRICS, rng);
    let cover = b.material("cover", c);
    let pages = b.material("pages", [0.95, 0.93, 0.85]);
    let spine_band = b.material("band", BRASS);
    // Standing on a shelf: thickness along x, spine facing front (−y).
    let (t, d, h) = ([0.03, 0.045, 0.06][v], [0.16, 0.2, 0.24][v], [0.22, 0.26, 0.31][v]);
    b.block(cover, vec3(-t / 2.0, -d / 2.0, 0.0), vec3(t / 2.0, d / 2.0 - 0.005, h));
    b.block(
        pages,
        vec3(-t / 2.0 + 0.003, -d / 2.0 + 0.01, 0.005),
        vec3(t / 2.0 - 0.003, d / 2.0, h - 0.005),
    );
    b.block(
        spine_band,
        vec3(-t / 2.0 - 0.001, -d / 2.0 - 0.001, h * 0.8),
        vec3(t / 2.0 + 0.001, -d / 2.0 + 0.01, h * 0.85),
    );
    let style = ["slim paperback", "hardback", "thick hardback"][v];
    Made::new(b, format!("A {name} {style} book"))
}

pub fn mug(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&FABRICS, rng);
    let m = b.material("ceramic", c);
    let symmetry = match v {
        0 => {
            b.lathe(
                m,
                Vec3::ZERO,
                &[
                    (0.0, 0.0),
                    (0.04, 0.0),
                    (0.042, 0.1),
                    (0.038, 0.1),
                    (0.036, 0.01),
                    (0.0, 0.01),
                ],
                20,
            );
            b.rod(m, vec3(0.04, 0.0, 0.08), vec3(0.07, 0.0, 0.07), 0.008, 6);
            b.rod(m, vec3(0.07, 0.0, 0.07), vec3(0.07, 0.0, 0.03), 0.008, 6);
            b.rod(m, vec3(0.07, 0.0, 0.03), vec3(0.04, 0.0, 0.02), 0.008, 6);
            Symmetry::None
        }
        1 => {
            let saucer = b.material("saucer", [0.95, 0.95, 0.93]);
            b.lathe(
                saucer,
                Vec3::ZERO,
                &[(0.0, 0.0), (0.06, 0.0), (0.075, 0.012), (0.0, 0.012)],
                24,
            );
            b.lathe(
                m,
                vec3(0.0, 0.0, 0.012),
                &[(0.0, 0.0), (0.025, 0.0), (0.045, 0.055), (0.04, 0.055), (0.0, 0.01)],
                20,
            );
            b.rod(m, vec3(0.04, 0.0, 0.055), vec3(0.06, 0.0, 0.045), 0.006, 6);
            b.rod(m, vec3(0.06, 0.0, 0.045), vec3(0.035, 0.0, 0.025), 0.006, 6);
            Symmetry::None
        }
        _ => {
            let lid = b.material("lid", DARK_METAL);
            b.lathe(
                m,
                Vec3::ZERO,
                &[(0.0, 0.0), (0.03, 0.0), (0.042, 0.16), (0.0, 0.16)],
                20,
            );
            b.cylinder(lid, vec3(0.0, 0.0, 0.16), 0.044, 0.02, 20);
            Symmetry::Zinf
        }
    };
    let style = ["mug", "tea cup on a saucer", "travel tumbler"][v];
    Made::new(b, format!("A {name} {style}")).with_symmetry(symmetry)
}

pub fn laptop(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let shell_c = [[0.75, 0.75, 0.78], [0.15, 0.15, 0.17], pick(&FABRICS, rng).1][v];
    let shell = b.material("shell", shell_c);
    let keys = b.material("keys", [0.08, 0.08, 0.09]);
    let screen = b.textured("screen", [1.0; 3], Some(textures::screen()));
    let (w, d) = ([0.32, 0.36, 0.3][v], [0.22, 0.25, 0.21][v]);
    let t = 0.018;
    b.block(shell, vec3(-w / 2.0, -d / 2.0, 0.0), vec3(w / 2.0, d / 2.0, t));
    b.block(
        keys,
        vec3(-w / 2.0 + 0.02, -0.01, t),
        vec3(w / 2.0 - 0.02, d / 2.0 - 0.02, t + 0.002),
    );
    b.block(keys, vec3(-0.05, -d / 2.0 + 0.015, t), vec3(0.05, -0.03, t + 0.001));
    // The lid stands at the back, leaning back by 15° to 25°; the screen faces the user at −y.
    let lean = [0.26, 0.35, 0.44][v];
    let rot = Quat::from_rotation_x(-lean);
    let hinge = vec3(0.0, d / 2.0, t);
    let centre = hinge + rot * vec3(0.0, 0.006, d / 2.0);
    b.cuboid_rot(shell, centre, vec3(w, 0.008, d), rot);
    b.panel(
        screen,
        hinge + rot * vec3(0.0, -0.0015, d / 2.0),
        Vec2::new(w - 0.03, d - 0.03),
        rot * Vec3::NEG_Y,
    );
    let style = ["silver laptop", "black laptop", "coloured laptop"][v];
    Made::new(b, format!("An open {style}"))
}

pub fn cushion(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&FABRICS, rng);
    let m = b.material("fabric", c);
    let piping = b.material("piping", shade(c, 0.6));
    let symmetry = match v {
        0 => {
            b.ellipsoid(m, vec3(0.0, 0.0, 0.22), vec3(0.23, 0.08, 0.22), 20);
            b.block(piping, vec3(-0.04, -0.09, 0.18), vec3(0.04, -0.07, 0.26));
            Symmetry::None
        }
        1 => {
            b.ellipsoid(m, vec3(0.0, 0.0, 0.15), vec3(0.3, 0.07, 0.15), 20);
            Symmetry::Z2
        }
        _ => {
            b.rod(m, vec3(0.0, -0.06, 0.2), vec3(0.0, 0.06, 0.2), 0.2, 24);
            b.rod(piping, vec3(0.0, -0.065, 0.2), vec3(0.0, -0.06, 0.2), 0.04, 12);
            Symmetry::None
        }
    };
    let style = ["square cushion with a button", "lumbar cushion", "round cushion"][v];
    Made::new(b, format!("A {name} {style}")).with_symmetry(symmetry)
}

pub fn curtain(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&FABRICS, rng);
    let cloth = b.material("cloth", c);
    let rod_m = b.material("rod", [DARK_METAL, BRASS, STEEL][v]);
    let (w, h) = ([1.4, 1.8, 2.2][v], [2.2, 2.4, 1.6][v]);
    let folds = [10, 14, 18][v];
    let panels = if v == 2 { 1 } else { 2 };
    b.rod(
        rod_m,
        vec3(-w / 2.0 - 0.05, 0.04, h),
        vec3(w / 2.0 + 0.05, 0.04, h),
        0.015,
        8,
    );
    for p in 0..panels {
        let (x0, x1) = if panels == 1 {
            (-w / 2.0, w / 2.0)
        } else if p == 0 {
            (-w / 2.0, -w * 0.1)
        } else {
            (w * 0.1, w / 2.0)
        };
        let fw = (x1 - x0) / folds as f32;
        for k in 0..folds {
            let x = x0 + fw * (k as f32 + 0.5);
            let y = if k % 2 == 0 { -0.03 } else { 0.03 };
            b.cuboid_rot(
                cloth,
                vec3(x, y, h / 2.0 - 0.02),
                vec3(fw * 1.15, 0.01, h - 0.04),
                Quat::from_rotation_z(if k % 2 == 0 { 0.5 } else { -0.5 }),
            );
        }
    }
    let style = ["pair of curtains", "pair of long curtains", "single wide curtain"][v];
    Made::new(b, format!("A {name} {style} on a rod"))
}

pub fn television(v: usize, _rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let body = b.material("body", [[0.08, 0.08, 0.09], [0.2, 0.2, 0.22], [0.7, 0.7, 0.72]][v]);
    let screen = b.textured("screen", [1.0; 3], Some(textures::screen()));
    let (w, h) = ([1.0, 1.25, 0.8][v], [0.58, 0.72, 0.47][v]);
    let lift = 0.08;
    b.block(body, vec3(-w / 2.0, -0.02, lift), vec3(w / 2.0, 0.03, lift + h));
    b.panel(
        screen,
        vec3(0.0, -0.021, lift + h / 2.0),
        Vec2::new(w - 0.03, h - 0.03),
        Vec3::NEG_Y,
    );
    match v {
        0 => {
            b.block(body, vec3(-0.15, -0.1, 0.0), vec3(0.15, 0.1, 0.015));
            b.block(body, vec3(-0.04, 0.0, 0.015), vec3(0.04, 0.03, lift));
        }
        _ => {
            for sx in [-1.0f32, 1.0] {
                let x = sx * (w / 2.0 - 0.1);
                b.block(body, vec3(x - 0.02, -0.12, 0.0), vec3(x + 0.02, 0.1, 0.015));
                b.block(body, vec3(x - 0.015, 0.0, 0.015), vec3(x + 0.015, 0.02, lift));
            }
        }
    }
    let style = ["40-inch", "55-inch", "32-inch"][v];
    Made::new(b, format!("A {style} flat television on feet"))
}

pub fn kitchen_cabinet(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&WOODS, rng);
    let body = b.material("body", c);
    let top = b.material("counter", [[0.9, 0.9, 0.88], [0.2, 0.2, 0.22], [0.6, 0.55, 0.5]][v]);
    let handle = b.material("handle", STEEL);
    let (w, d, h) = ([0.6, 0.9, 1.2][v], 0.6, 0.9);
    let kick = 0.1;
    b.block(body, vec3(-w / 2.0, -d / 2.0 + 0.06, 0.0), vec3(w / 2.0, d / 2.0, kick));
    b.block(
        body,
        vec3(-w / 2.0, -d / 2.0 + 0.02, kick),
        vec3(w / 2.0, d / 2.0, h - 0.04),
    );
    b.block(
        top,
        vec3(-w / 2.0, -d / 2.0 - 0.02, h - 0.04),
        vec3(w / 2.0, d / 2.0, h),
    );
    let front = -d / 2.0 + 0.02;
    match v {
        0 => {
            drawer(
                &mut b,
                (body, handle),
                Vec2::new(0.0, h - 0.14),
                Vec2::new(w, 0.16),
                front,
            );
            b.block(
                body,
                vec3(-w / 2.0 + 0.01, front - 0.02, kick + 0.01),
                vec3(w / 2.0 - 0.01, front, h - 0.23),
            );
            b.rod(
                handle,
                vec3(w / 2.0 - 0.06, front - 0.03, h - 0.3),
                vec3(w / 2.0 - 0.06, front - 0.03, h - 0.45),
                0.008,
                6,
            );
        }
        1 => {
            for k in 0..3 {
                let hh = (h - 0.04 - kick) / 3.0;
                drawer(
                    &mut b,
                    (body, handle),
                    Vec2::new(0.0, kick + hh * (k as f32 + 0.5)),
                    Vec2::new(w, hh),
                    front,
                );
            }
        }
        _ => {
            for sx in [-1.0f32, 1.0] {
                let x = sx * w / 4.0;
                b.block(
                    body,
                    vec3(x - w / 4.0 + 0.01, front - 0.02, kick + 0.01),
                    vec3(x + w / 4.0 - 0.01, front, h - 0.06),
                );
                b.rod(
                    handle,
                    vec3(-sx * 0.04, front - 0.03, h - 0.15),
                    vec3(-sx * 0.04, front - 0.03, h - 0.3),
                    0.008,
                    6,
                );
            }
            let sink = b.material("sink", STEEL);
            b.block(sink, vec3(-0.3, -0.2, h - 0.001), vec3(0.3, 0.2, h + 0.002));
            b.rod(sink, vec3(0.0, 0.25, h), vec3(0.0, 0.25, h + 0.3), 0.012, 8);
            b.rod(sink, vec3(0.0, 0.25, h + 0.3), vec3(0.0, 0.08, h + 0.3), 0.012, 8);
        }
    }
    let style = [
        "single base cabinet with a drawer",
        "three-drawer base cabinet",
        "double sink cabinet",
    ][v];
    Made::new(b, format!("A {name} kitchen {style}"))
}

pub fn refrigerator(v: usize, _rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let body = b.material("body", [[0.92, 0.92, 0.92], [0.7, 0.7, 0.72], [0.15, 0.15, 0.16]][v]);
    let door_c = b.material("door", [[0.95, 0.95, 0.95], [0.75, 0.75, 0.77], [0.2, 0.2, 0.21]][v]);
    let handle = b.material("handle", if v == 2 { STEEL } else { DARK_METAL });
    let (w, d, h) = ([0.6, 0.9, 0.7][v], 0.65, [1.8, 1.85, 1.95][v]);
    b.block(body, vec3(-w / 2.0, -d / 2.0 + 0.05, 0.0), vec3(w / 2.0, d / 2.0, h));
    let front = -d / 2.0 + 0.05;
    match v {
        0 | 2 => {
            let split = if v == 0 { h * 0.68 } else { h * 0.35 };
            b.block(
                door_c,
                vec3(-w / 2.0, front - 0.05, 0.02),
                vec3(w / 2.0, front, split - 0.01),
            );
            b.block(
                door_c,
                vec3(-w / 2.0, front - 0.05, split + 0.01),
                vec3(w / 2.0, front, h - 0.01),
            );
            b.rod(
                handle,
                vec3(w / 2.0 - 0.05, front - 0.08, split + 0.1),
                vec3(w / 2.0 - 0.05, front - 0.08, split + 0.4),
                0.012,
                8,
            );
            b.rod(
                handle,
                vec3(w / 2.0 - 0.05, front - 0.08, split - 0.1),
                vec3(w / 2.0 - 0.05, front - 0.08, split - 0.3),
                0.012,
                8,
            );
        }
        _ => {
            for sx in [-1.0f32, 1.0] {
                b.block(
                    door_c,
                    vec3(if sx < 0.0 { -w / 2.0 } else { 0.005 }, front - 0.05, 0.02),
                    vec3(if sx < 0.0 { -0.005 } else { w / 2.0 }, front, h - 0.01),
                );
                b.rod(
                    handle,
                    vec3(sx * 0.04, front - 0.08, h * 0.45),
                    vec3(sx * 0.04, front - 0.08, h * 0.75),
                    0.012,
                    8,
                );
            }
        }
    }
    let style = [
        "white top-freezer refrigerator",
        "steel side-by-side refrigerator",
        "black bottom-freezer refrigerator",
    ][v];
    Made::new(b, format!("A {style}"))
}

pub fn stool(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&WOODS, rng);
    let wood = b.material("wood", c);
    let metal = b.material("metal", DARK_METAL);
    let symmetry = match v {
        0 => {
            let h = 0.45;
            b.cylinder(wood, vec3(0.0, 0.0, h - 0.04), 0.17, 0.04, 24);
            for k in 0..3 {
                let a = k as f32 / 3.0 * std::f32::consts::TAU + std::f32::consts::FRAC_PI_2;
                b.rod(
                    wood,
                    vec3(0.18 * a.cos(), 0.18 * a.sin(), 0.0),
                    vec3(0.1 * a.cos(), 0.1 * a.sin(), h - 0.04),
                    0.018,
                    8,
                );
            }
            Symmetry::None
        }
        1 => {
            let h = 0.75;
            b.cylinder(wood, vec3(0.0, 0.0, h - 0.05), 0.19, 0.05, 24);
            for k in 0..4 {
                let a = k as f32 * std::f32::consts::FRAC_PI_2 + std::f32::consts::FRAC_PI_4;
                b.rod(
                    metal,
                    vec3(0.2 * a.cos(), 0.2 * a.sin(), 0.0),
                    vec3(0.13 * a.cos(), 0.13 * a.sin(), h - 0.05),
                    0.012,
                    8,
                );
                let a2 = a + std::f32::consts::FRAC_PI_2;
                b.rod(
                    metal,
                    vec3(0.17 * a.cos(), 0.17 * a.sin(), 0.25),
                    vec3(0.17 * a2.cos(), 0.17 * a2.sin(), 0.25),
                    0.01,
                    6,
                );
            }
            Symmetry::Z4
        }
        _ => {
            let h = 0.46;
            b.block(wood, vec3(-0.2, -0.15, h - 0.04), vec3(0.2, 0.15, h));
            four_legs(&mut b, wood, 0.4, 0.3, h - 0.04, 0.035, 0.02);
            b.block(wood, vec3(-0.17, -0.01, 0.15), vec3(0.17, 0.01, 0.18));
            Symmetry::Z2
        }
    };
    let style = [
        "round three-legged stool",
        "bar stool with a footrest",
        "rectangular bench stool",
    ][v];
    Made::new(b, format!("A {name} {style}")).with_symmetry(symmetry)
}

pub fn dresser(v: usize, rng: &mut ChaCha8Rng) -> Made {
    let mut b = MeshBuilder::default();
    let (name, c) = pick(&WOODS, rng);
    let body = b.material("body", c);
    let front = b.material("front", shade(c, 0.88));
    let knob = b.material("knob", [BRASS, STEEL, DARK_METAL][v]);
    let (w, d, h) = ([0.9, 1.2, 0.8][v], 0.5, [0.85, 0.8, 1.2][v]);
    let (rows, cols) = [(3, 2), (3, 3), (5, 1)][v];
    let base = 0.1;
    b.block(body, vec3(-w / 2.0, -d / 2.0 + 0.02, base), vec3(w / 2.0, d / 2.0, h));
    four_legs(&mut b, body, w, d, base, 0.05, 0.02);
    let (cw, rh) = (w / cols as f32, (h - base - 0.03) / rows as f32);
    for r in 0..rows {
        for c2 in 0..cols {
            let x = -w / 2.0 + cw * (c2 as f32 + 0.5);
            drawer(
                &mut b,
                (front, knob),
                Vec2::new(x, base + rh * (r as f32 + 0.5)),
                Vec2::new(cw, rh),
                -d / 2.0 + 0.02,
            );
        }
    }
    let style = [
        "six-drawer dresser",
        "wide nine-drawer dresser",
        "tall five-drawer chest",
    ][v];
    Made::new(b, format!("A {name} {style}"))
}
