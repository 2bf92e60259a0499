//! Global translation optimisation (paper §3.4, App. A.1.4): hard constraints down the support
//! tree, then simulated annealing over the free translations that removes intersections while
//! staying close to the guide.
//!
//! Hard constraints: floor objects on the floor, supported objects on their parent's surface (from
//! the parent's voxel proxy), ceiling objects against the ceiling, objects against a wall only
//! allowed to slide along it (moved into contact first only with `wall_contact`; see the option). Annealing energy
//! (the authors' numbers): `100 · (Σ overlap + Σ out-of-room) + λ₁ Σ ‖t − t₀‖² + mask`, where an
//! overlap is the voxel overlap of a pair over the smaller volume, out-of-room is how far an
//! object pokes through a wall, and the mask term is the image-plane displacement of the object's
//! projected centre (normalised by the image width) — how far it drifts off its mask. T₀ = 100,
//! α = 0.99, up to 5,000 iterations within a time budget, steps shrinking from 0.4 m to 2 cm.
//! Each object moves only within the [`TrustRegion`] its mask and depth vouch for.

use std::time::Instant;

use glam::{Vec2, Vec3};
use imaginarium_shared::geometry::voxels::PlacedVoxels;
use imaginarium_shared::layout::{Layout, Relation, Wall};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::proxies::{ObjectProxy, box_corners, exempt_pairs, overlap_fraction, support_height};

#[derive(Debug, Clone)]
pub struct GlobalOptions {
    pub iterations: usize,
    /// Wall-clock budget for annealing; it stops early when spent.
    pub budget_ms: f64,
    pub t0: f64,
    pub cooling: f64,
    pub step_max_m: f32,
    pub step_min_m: f32,
    /// λ₁ on squared metres of movement: the paper's 0.1 per (10 cm)², i.e. 10 per m². (0.1 per m²
    /// let annealing push noisy objects 30 cm for a sliver of overlap: translation AUC@0.5 m
    /// 59.5 % against 61.5 % at 10, with 0.04 intersecting pairs per scene either way.)
    pub lambda_move: f64,
    /// Weight of overlaps and constraint violations.
    pub violation_weight: f64,
    /// An overlap above this fraction of the smaller object is reported as a violation.
    pub report_overlap: f32,
    /// Overlap (fraction of the smaller object) and wall penetration (m) the annealer leaves
    /// alone: within a voxel of the index proxies, touching and colliding look alike, and moving
    /// objects for it cost translation accuracy once reconstruction fits them to the depth.
    pub tolerated_overlap: f32,
    pub tolerated_out_of_room_m: f32,
    /// Move objects against a wall along its normal into contact before they slide (off by
    /// default: on the 50-scene eval it lowered translation AUC@0.5 m from 88.8 % to 86.8 %).
    pub wall_contact: bool,
    /// How far annealing may move an object from where reconstruction put it; `None`: anywhere.
    pub trust: Option<TrustRegion>,
    /// Largest vertical move that puts an object onto its support or up to the ceiling, and
    /// (in the local stage, which reads it here) the largest move of a wall-hung object onto its
    /// wall (m). The depth shows where an object is to a few centimetres; a support, ceiling or
    /// wall much further off is a wrong relation, a wrong parent, a wrong wall or a guessed
    /// ceiling, and the object stays (reported).
    pub max_snap_m: f32,
}

/// The region about an object's reconstructed position that the guide vouches for (ours, beyond
/// the paper). Its mask fixes where it is seen to a few centimetres; its depth fixes how far along
/// the camera ray only to a depth model's error, a few per cent of the distance. An overlap that
/// can only be removed by moving an object further than that is a wrong size, pose or retrieval,
/// not a wrong position: pushing its neighbours off their masks for it costs their accuracy
/// (measured: under `--perception realistic` annealing moved whole groups of correctly placed
/// objects by 0.5–1.2 m sideways), so it stays and is reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrustRegion {
    /// Horizontal movement across the camera ray (m).
    pub across_m: f32,
    /// Horizontal movement along the ray: this (m) plus `along_share` of the camera distance.
    pub along_m: f32,
    pub along_share: f32,
}

impl TrustRegion {
    /// Chosen on seed set 0 under `--perception realistic` (docs/benchmarks.md, session 25).
    pub const GUIDE: TrustRegion = TrustRegion {
        across_m: 0.05,
        along_m: 0.05,
        along_share: 0.05,
    };

    /// Whether a total horizontal move `moved` of an object first placed at `start` stays inside
    /// the region, for a camera at `eye`.
    pub fn allows(&self, eye: Vec3, start: Vec3, moved: Vec3) -> bool {
        self.reach(eye, start, moved) >= 1.0
    }

    /// The largest share (0–1) of a horizontal move `moved` from `start` that stays inside the
    /// region, for a camera at `eye`.
    pub fn reach(&self, eye: Vec3, start: Vec3, moved: Vec3) -> f32 {
        let ray = start - eye;
        let dir = ray.with_z(0.0).normalize_or_zero();
        let moved = moved.with_z(0.0);
        let along = moved.dot(dir).abs();
        let across = (moved - dir * moved.dot(dir)).length();
        let limit = |moved: f32, allowed: f32| if moved > allowed { allowed / moved } else { 1.0 };
        limit(across, self.across_m).min(limit(along, self.along_m + self.along_share * ray.length()))
    }
}

impl Default for GlobalOptions {
    fn default() -> Self {
        GlobalOptions {
            iterations: 5000,
            budget_ms: 600.0,
            t0: 100.0,
            cooling: 0.99,
            step_max_m: 0.4,
            step_min_m: 0.02,
            lambda_move: 10.0,
            violation_weight: 100.0,
            report_overlap: 0.01,
            tolerated_overlap: 0.02,
            tolerated_out_of_room_m: 0.02,
            wall_contact: false,
            trust: Some(TrustRegion::GUIDE),
            max_snap_m: 0.3,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct GlobalReport {
    pub iterations: usize,
    pub accepted: usize,
    /// Σ overlap + Σ out-of-room before and after annealing.
    pub hard_before: f64,
    pub hard_after: f64,
    /// Largest horizontal distance an object was moved by annealing (m).
    pub largest_move_m: f32,
    pub violations: Vec<String>,
}

/// Parents before children; objects on a support cycle are reported and treated as unsupported.
fn tree_order(layout: &Layout, violations: &mut Vec<String>) -> (Vec<usize>, Vec<Option<usize>>) {
    let n = layout.objects.len();
    let index_of = |id: &str| layout.objects.iter().position(|o| o.id == id);
    let mut parent: Vec<Option<usize>> = layout
        .objects
        .iter()
        .map(|o| o.parent.as_deref().and_then(index_of))
        .collect();
    for i in 0..n {
        let mut seen = vec![i];
        let mut at = parent[i];
        while let Some(p) = at {
            if seen.contains(&p) {
                let names: Vec<&str> = seen.iter().map(|&k| layout.objects[k].id.as_str()).collect();
                violations.push(format!(
                    "support cycle {} → {}; {} treated as unsupported",
                    names.join(" → "),
                    layout.objects[p].id,
                    layout.objects[i].id
                ));
                parent[i] = None;
                break;
            }
            seen.push(p);
            at = parent[p];
        }
    }
    let depth = |mut i: usize| {
        let mut d = 0;
        while let Some(p) = parent[i] {
            d += 1;
            i = p;
        }
        d
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (depth(i), i));
    (order, parent)
}

fn descendants(children: &[Vec<usize>], i: usize) -> Vec<usize> {
    let mut out = vec![i];
    let mut k = 0;
    while k < out.len() {
        out.extend(children[out[k]].iter().copied());
        k += 1;
    }
    out
}

/// A wall's normal in the floor plane (zero for a degenerate wall).
fn horizontal_normal(wall: &Wall) -> Vec3 {
    Vec3::new(wall.plane.normal.x, wall.plane.normal.y, 0.0).normalize_or_zero()
}

/// Signed distance to `wall` of the box corner nearest it, after shifting the box by `shift`.
fn nearest_corner(corners: &[Vec3; 8], shift: Vec3, wall: &Wall) -> f32 {
    corners
        .iter()
        .map(|c| wall.plane.signed_distance(*c + shift))
        .fold(f32::INFINITY, f32::min)
}

/// Voxel proxies placed at the objects' poses (`full`: every voxel, else the coarse subset).
fn placements(layout: &Layout, proxies: &[Option<ObjectProxy>], full: bool) -> Vec<Option<PlacedVoxels>> {
    layout
        .objects
        .iter()
        .zip(proxies)
        .map(|(o, p)| p.as_ref().map(|p| p.place(o, full)))
        .collect()
}

/// How far an object pokes through the walls (m, summed over walls; deepest corner each).
fn out_of_room(layout: &Layout, i: usize, extent: Vec3) -> f32 {
    let corners = box_corners(&layout.objects[i], extent);
    layout
        .room
        .walls
        .iter()
        .map(|w| {
            corners
                .iter()
                .map(|c| -w.plane.signed_distance(*c))
                .fold(0.0f32, f32::max)
        })
        .sum()
}

struct State<'a> {
    layout: &'a mut Layout,
    proxies: &'a [Option<ObjectProxy>],
    placed: Vec<Option<PlacedVoxels>>,
    pair: Vec<Vec<f32>>,
    room: Vec<f32>,
    t0: Vec<Vec3>,
    /// Where reconstruction put each object, before the hard constraints: the trust region's
    /// centre, so that a push out of a wall and annealing together stay inside one region.
    reconstructed: Vec<Vec3>,
    px0: Vec<Option<Vec2>>,
    exempt: std::collections::HashSet<(usize, usize)>,
}

impl State<'_> {
    fn extent(&self, i: usize) -> Vec3 {
        self.proxies[i].as_ref().map_or(Vec3::ZERO, |p| p.extent)
    }

    fn collides(&self, i: usize, j: usize) -> bool {
        i != j
            && self.placed[i].is_some()
            && self.placed[j].is_some()
            && self.proxies[i].as_ref().is_some_and(|p| p.collides)
            && self.proxies[j].as_ref().is_some_and(|p| p.collides)
            && !self.exempt.contains(&(i.min(j), i.max(j)))
    }

    fn pixel(&self, p: Vec3) -> Option<Vec2> {
        let cam = &self.layout.camera;
        let c = cam.pose.world_to_camera(p);
        (c.z > 1e-3).then(|| cam.intrinsics.project(c)).flatten()
    }

    fn centre(&self, i: usize) -> Vec3 {
        let o = &self.layout.objects[i];
        o.translation + o.rotation * Vec3::new(0.0, 0.0, 0.5 * self.extent(i).z * o.scale.z)
    }

    /// The soft terms of one object: movement and mask drift.
    fn soft(&self, i: usize, lambda: f64) -> f64 {
        let d = self.layout.objects[i].translation - self.t0[i];
        let mut e = lambda * f64::from(d.length_squared());
        if let (Some(p0), Some(p)) = (self.px0[i], self.pixel(self.centre(i))) {
            let w = self.layout.camera.intrinsics.width.max(1) as f32;
            e += f64::from(((p - p0) / w).length_squared());
        }
        e
    }

    fn refresh(&mut self, moved: &[usize]) {
        let n = self.layout.objects.len();
        for &i in moved {
            self.room[i] = out_of_room(self.layout, i, self.extent(i));
            for j in 0..n {
                let v = if self.collides(i, j) {
                    match (&self.placed[i], &self.placed[j]) {
                        (Some(a), Some(b)) => overlap_fraction(a, b),
                        _ => 0.0,
                    }
                } else {
                    0.0
                };
                self.pair[i][j] = v;
                self.pair[j][i] = v;
            }
        }
    }

    fn hard(&self) -> f64 {
        let n = self.layout.objects.len();
        let mut e = 0.0;
        for i in 0..n {
            e += f64::from(self.room[i]);
            for j in i + 1..n {
                e += f64::from(self.pair[i][j]);
            }
        }
        e
    }

    /// The hard terms' excess over the tolerated overlap fraction and wall penetration (m).
    fn excess(&self, overlap: f32, room: f32) -> f64 {
        let n = self.layout.objects.len();
        let over = |v: f32, tolerated: f32| f64::from((v - tolerated).max(0.0));
        (0..n)
            .map(|i| over(self.room[i], room) + (i + 1..n).map(|j| over(self.pair[i][j], overlap)).sum::<f64>())
            .sum()
    }

    /// Hard terms touching `moved` (each pair once).
    fn hard_of(&self, moved: &[usize]) -> f64 {
        let n = self.layout.objects.len();
        let mut e = 0.0;
        for (k, &i) in moved.iter().enumerate() {
            e += f64::from(self.room[i]);
            for j in 0..n {
                // A pair inside the moved set is counted from its first member only.
                if let Some(pos) = moved.iter().position(|&m| m == j)
                    && pos <= k
                {
                    continue;
                }
                e += f64::from(self.pair[i][j]);
            }
        }
        e
    }

    /// Shifts object `i` with `moved` (it and its descendants) by `d`, keeping an object that
    /// stands on a parent on the parent's surface; the shift made, or `None` (and nothing moved)
    /// where the parent has no surface under it.
    fn shift_on_support(&mut self, i: usize, moved: &[usize], d: Vec3, parent: Option<usize>) -> Option<Vec3> {
        self.shift(moved, d);
        let mut d = d;
        if self.layout.objects[i].relation == Relation::On
            && let Some(p) = parent
        {
            let (o, po) = (&self.layout.objects[i], &self.layout.objects[p]);
            match self.proxies[p]
                .as_ref()
                .and_then(|pp| support_height(o, self.extent(i), po, pp))
            {
                Some(h) => {
                    let dz = Vec3::new(0.0, 0.0, h - o.translation.z);
                    self.shift(moved, dz);
                    d += dz;
                }
                None => {
                    self.shift(moved, -d);
                    return None;
                }
            }
        }
        Some(d)
    }

    fn shift(&mut self, moved: &[usize], d: Vec3) {
        for &i in moved {
            self.layout.objects[i].translation += d;
            if let Some(p) = self.placed[i].as_mut() {
                p.translate(d);
            }
        }
    }
}

/// Applies the hard constraints, then anneals; `layout` is changed in place. `proxies` are the
/// objects' voxel proxies in object order ([`super::proxies::layout_proxies`]).
pub fn refine_global(layout: &mut Layout, proxies: &[Option<ObjectProxy>], options: &GlobalOptions) -> GlobalReport {
    let mut report = GlobalReport::default();
    let n = layout.objects.len();
    let (order, mut parent) = tree_order(layout, &mut report.violations);
    let mut children = vec![Vec::new(); n];
    for (i, p) in parent.iter().enumerate() {
        if let Some(p) = p {
            children[*p].push(i);
        }
    }
    let reconstructed: Vec<Vec3> = layout.objects.iter().map(|o| o.translation).collect();
    let (slide, unsnapped) = apply_hard_constraints(layout, proxies, options, &order, &parent, &children, &mut report);
    // What stays off its support does not follow the support's surface while annealing.
    for i in unsnapped {
        parent[i] = None;
    }

    // Annealing over what is left in conflict.
    let placed = placements(layout, proxies, false);
    let t0: Vec<Vec3> = layout.objects.iter().map(|o| o.translation).collect();
    let exempt = exempt_pairs(layout);
    let mut s = State {
        layout,
        proxies,
        placed,
        pair: vec![vec![0.0; n]; n],
        room: vec![0.0; n],
        t0,
        reconstructed,
        px0: vec![None; n],
        exempt,
    };
    s.px0 = (0..n).map(|i| s.pixel(s.centre(i))).collect();
    let all: Vec<usize> = (0..n).collect();
    s.refresh(&all);
    report.hard_before = s.hard();
    let movable: Vec<usize> = (0..n)
        .filter(|&i| {
            matches!(
                s.layout.objects[i].relation,
                Relation::Floor | Relation::On | Relation::Ceiling | Relation::Wall
            ) && s.proxies[i].as_ref().is_some_and(|p| p.collides)
        })
        .collect();
    // Annealing starts only where something exceeds the tolerance, and then works on the exact terms.
    let needed = s.excess(options.tolerated_overlap, options.tolerated_out_of_room_m) > 1e-6;
    if needed && !movable.is_empty() {
        anneal(&mut s, options, &movable, &slide, &children, &parent, &mut report);
        s.placed = placements(s.layout, s.proxies, false);
        s.refresh(&all);
        undo_needless_moves(&mut s, &movable, &children, &parent);
        report.largest_move_m = s
            .layout
            .objects
            .iter()
            .zip(&s.t0)
            .map(|(o, t)| (o.translation - *t).truncate().length())
            .fold(0.0, f32::max);
    }

    // What stayed violated, measured with every voxel.
    s.placed = placements(s.layout, s.proxies, true);
    s.refresh(&all);
    report.hard_after = s.hard();
    for i in 0..n {
        for j in i + 1..n {
            if s.pair[i][j] > options.report_overlap {
                report.violations.push(format!(
                    "{} and {} still intersect ({:.0} % of the smaller)",
                    s.layout.objects[i].id,
                    s.layout.objects[j].id,
                    100.0 * s.pair[i][j]
                ));
            }
        }
        if s.room[i] > 0.02 {
            report.violations.push(format!(
                "{} extends {:.2} m through the walls",
                s.layout.objects[i].id, s.room[i]
            ));
        }
    }
    report
}

/// The hard constraints, parents first (descendants move with their parent): floor objects onto
/// the floor, supported ones onto their support, ceiling ones up to the ceiling, nothing through a
/// wall past the tolerance; objects against a wall may from then on only slide along it (their
/// slide direction, returned per object).
fn apply_hard_constraints(
    layout: &mut Layout,
    proxies: &[Option<ObjectProxy>],
    options: &GlobalOptions,
    order: &[usize],
    parent: &[Option<usize>],
    children: &[Vec<usize>],
    report: &mut GlobalReport,
) -> (Vec<Option<Vec3>>, Vec<usize>) {
    let n = layout.objects.len();
    let wall_of = layout.scene_graph.wall_of();
    let floor_z = |p: Vec3, layout: &Layout| {
        let f = &layout.room.floor;
        if f.normal.z.abs() > 1e-3 {
            (-f.d - f.normal.x * p.x - f.normal.y * p.y) / f.normal.z
        } else {
            0.0
        }
    };
    let mut slide: Vec<Option<Vec3>> = vec![None; n];
    let mut unsnapped = Vec::new();
    for &i in order {
        let Some(proxy) = proxies[i].as_ref() else { continue };
        let extent = proxy.extent;
        let o = &layout.objects[i];
        let dz = match o.relation {
            Relation::Floor => floor_z(o.translation, layout) - o.translation.z,
            Relation::On => match parent[i].and_then(|p| proxies[p].as_ref().map(|pp| (p, pp))) {
                Some((p, pp)) => match support_height(o, extent, &layout.objects[p], pp) {
                    Some(h) => h - o.translation.z,
                    None => {
                        report
                            .violations
                            .push(format!("{} is not over its support {}", o.id, layout.objects[p].id));
                        0.0
                    }
                },
                None => 0.0,
            },
            Relation::Ceiling => layout.room.ceiling_height - (o.translation.z + extent.z * o.scale.z),
            Relation::Wall | Relation::Inside => 0.0,
        };
        let dz = if matches!(o.relation, Relation::On | Relation::Ceiling) && dz.abs() > options.max_snap_m {
            report.violations.push(format!(
                "{} left {:.2} m {} its {}: the depth puts it there",
                o.id,
                dz.abs(),
                if dz > 0.0 { "below" } else { "above" },
                if o.relation == Relation::On {
                    "support"
                } else {
                    "ceiling"
                }
            ));
            unsnapped.push(i);
            0.0
        } else {
            dz
        };
        let mut d = Vec3::new(0.0, 0.0, dz);
        // Against a wall: from here on the object only slides along it. By default its distance
        // to the wall is kept: measured on procedural scenes, closing the gap lowered translation
        // accuracy (the gap is mostly the estimated wall plane's error, not the object's);
        // `wall_contact` moves it along the normal into contact first, as the paper does.
        let corners = box_corners(o, extent);
        if matches!(o.relation, Relation::Floor | Relation::Wall)
            && let Some(wall) = wall_of.get(&o.id).and_then(|&w| layout.room.walls.get(w))
        {
            let nrm = horizontal_normal(wall);
            if nrm != Vec3::ZERO {
                if options.wall_contact {
                    d -= nrm * nearest_corner(&corners, d, wall);
                }
                slide[i] = Some(Vec3::new(-nrm.y, nrm.x, 0.0));
            }
        }
        // Through a wall, it comes out: a fitted asset's hidden depth can reach past the
        // estimated wall, and a rug (which collides with nothing, so annealing leaves it) too.
        // Only what goes past the tolerance: the estimated walls are off by about that. And only
        // as far as the trust region reaches: an object deep in a wall under noisy depth is a
        // wrong wall or a wrong fit as often as a wrong position (what is left is reported).
        if matches!(o.relation, Relation::Floor | Relation::Wall) {
            let tolerance = options.tolerated_out_of_room_m;
            let mut out = Vec3::ZERO;
            for wall in &layout.room.walls {
                let nearest = nearest_corner(&corners, d + out, wall);
                if nearest < -tolerance {
                    out -= horizontal_normal(wall) * (nearest + tolerance);
                }
            }
            d += match options.trust {
                Some(trust) => out * trust.reach(layout.camera.pose.position, o.translation, out),
                None => out,
            };
        }
        for k in descendants(children, i) {
            layout.objects[k].translation += d;
        }
    }
    (slide, unsnapped)
}

/// Simulated annealing over the translations of the movable objects (mostly those in conflict),
/// within an iteration and time budget; leaves the best state found.
fn anneal(
    s: &mut State,
    options: &GlobalOptions,
    movable: &[usize],
    slide: &[Option<Vec3>],
    children: &[Vec<usize>],
    parent: &[Option<usize>],
    report: &mut GlobalReport,
) {
    let n = s.layout.objects.len();
    let start = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(s.layout.provenance.seed ^ 0x5eed_a11e);
    let mut temperature = options.t0;
    let energy =
        |s: &State| options.violation_weight * s.hard() + (0..n).map(|i| s.soft(i, options.lambda_move)).sum::<f64>();
    let mut current = energy(s);
    let mut best = (
        current,
        s.layout.objects.iter().map(|o| o.translation).collect::<Vec<_>>(),
    );
    for k in 0..options.iterations {
        if start.elapsed().as_secs_f64() * 1e3 > options.budget_ms {
            report.violations.push(format!(
                "annealing stopped at its time budget ({:.0} ms) after {k} iterations",
                options.budget_ms
            ));
            break;
        }
        report.iterations = k + 1;
        // Mostly move an object in conflict; sometimes any.
        let conflicted: Vec<usize> = movable
            .iter()
            .copied()
            .filter(|&i| s.room[i] > 0.0 || s.pair[i].iter().any(|v| *v > 0.0))
            .collect();
        let i = if !conflicted.is_empty() && rng.random::<f32>() < 0.8 {
            conflicted[rng.random_range(0..conflicted.len())]
        } else {
            movable[rng.random_range(0..movable.len())]
        };
        let frac = k as f32 / options.iterations.max(1) as f32;
        let step = options.step_max_m + (options.step_min_m - options.step_max_m) * frac;
        let mut d = Vec3::new(rng.random::<f32>() * 2.0 - 1.0, rng.random::<f32>() * 2.0 - 1.0, 0.0) * step;
        if let Some(t) = slide[i] {
            d = t * d.dot(t);
        }
        if let Some(trust) = options.trust {
            let eye = s.layout.camera.pose.position;
            let origin = s.reconstructed[i];
            if !trust.allows(eye, origin, s.layout.objects[i].translation + d - origin) {
                continue;
            }
        }
        let moved = descendants(children, i);
        let before_hard = s.hard_of(&moved);
        let before_soft: f64 = moved.iter().map(|&m| s.soft(m, options.lambda_move)).sum();
        let Some(d) = s.shift_on_support(i, &moved, d, parent[i]) else {
            continue;
        };
        s.refresh(&moved);
        let after_hard = s.hard_of(&moved);
        let after_soft: f64 = moved.iter().map(|&m| s.soft(m, options.lambda_move)).sum();
        let delta = options.violation_weight * (after_hard - before_hard) + (after_soft - before_soft);
        if delta <= 0.0 || rng.random::<f64>() < (-delta / temperature.max(1e-12)).exp() {
            current += delta;
            report.accepted += 1;
            if current < best.0 - 1e-12 {
                best = (current, s.layout.objects.iter().map(|o| o.translation).collect());
            }
        } else {
            s.shift(&moved, -d);
            s.refresh(&moved);
        }
        temperature *= options.cooling;
        if s.hard() < 1e-9 && frac > 0.2 {
            break;
        }
    }
    for (o, t) in s.layout.objects.iter_mut().zip(&best.1) {
        o.translation = *t;
    }
}

/// Undoes what annealing moved without need: each object goes back towards where the hard
/// constraints left it (all the way, half, a quarter) when that adds no conflict. Random moves of
/// objects not in conflict cost accuracy, not validity.
fn undo_needless_moves(s: &mut State, movable: &[usize], children: &[Vec<usize>], parent: &[Option<usize>]) {
    for &i in movable {
        for f in [1.0, 0.5, 0.25] {
            let back = (s.t0[i] - s.layout.objects[i].translation).with_z(0.0) * f;
            if back.length() < 1e-4 {
                break;
            }
            let moved = descendants(children, i);
            let before = s.hard_of(&moved);
            let Some(d) = s.shift_on_support(i, &moved, back, parent[i]) else {
                continue;
            };
            s.refresh(&moved);
            if s.hard_of(&moved) <= before + 1e-9 {
                break;
            }
            s.shift(&moved, -d);
            s.refresh(&moved);
        }
    }
}
