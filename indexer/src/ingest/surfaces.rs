//! Where things can be put on or in an asset, read from its geometry: the top surfaces a lamp can
//! stand on and the shelves a book can go in. Real libraries rarely name a bookcase's shelves; the
//! composer and the scene-graph refinement need them (`Inside` relations live in subspaces).
//!
//! The mesh (canonical frame: +Z up, metres) is rasterised from above into a grid of columns; each
//! column keeps the height of every surface crossing it and whether that surface is horizontal. A
//! horizontal surface with nothing above it is an open top; one with something at least
//! [`MIN_CLEARANCE`] above is a shelf of that clearance (the underside of a board, with its top a
//! board's thickness above, is neither). Neighbouring columns at one height join into a surface;
//! small, narrow or ragged ones are dropped, and so are shelves not closed by a board (soil under
//! leaves, a lamp's foot under its shade) and shelves that cannot be reached from the
//! front (−Y): the inside of a sofa's base, the space under a mattress, a cupboard behind its
//! doors — what a guide image never shows holding anything.

use std::collections::VecDeque;

use glam::{Vec2, Vec3};
use imaginarium_shared::asset::{SupportSurface, SurfaceKind};
use imaginarium_shared::mesh::Mesh;

/// Columns along the footprint's longer side.
const MAX_CELLS: usize = 64;
/// The smallest column side, metres: a mug's footprint needs no finer grid than this.
const MIN_CELL: f32 = 0.01;
/// |n·z| from which a triangle is horizontal.
const FLAT: f32 = 0.97;
/// Heights closer than this in one column are one surface (duplicated or coincident faces).
const SAME_HEIGHT: f32 = 0.005;
/// Columns of one surface differ in height by less than this.
const LEVEL_TOLERANCE: f32 = 0.01;
/// Room above a shelf for it to hold anything (a mug stands 0.1 m tall, a paperback 0.18 m).
pub const MIN_CLEARANCE: f32 = 0.12;
/// Rays from a shelf toward the front, across its width; most must leave the asset unhindered.
const FRONT_RAYS: usize = 5;
/// A surface this close to the floor is the asset's own foot (a lamp's or a pedestal table's base
/// is 2–4 cm tall), not a place to put things; a bookcase's lowest shelf stands higher.
const MIN_HEIGHT: f32 = 0.045;
/// A surface must be at least this large and this wide on both sides to hold a small object.
const MIN_AREA: f32 = 0.02;
const MIN_SIDE: f32 = 0.1;
/// Share of its bounding rectangle a surface must cover (a ring of armrests is not a shelf).
const MIN_FILL: f32 = 0.6;
/// Surfaces kept per asset, largest first.
const MAX_SURFACES: usize = 12;

/// One horizontal surface crossing a column.
#[derive(Debug, Clone, Copy)]
struct Crossing {
    z: f32,
    flat: bool,
}

/// A column's support candidate: a horizontal surface and the room above it (`None`: open), and
/// whether what closes that room is horizontal too (a board's underside, not foliage or a shade).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    z: f32,
    clearance: Option<f32>,
    flat_roof: bool,
}

/// The grid over the mesh's footprint.
struct Grid {
    origin: Vec2,
    cell: f32,
    nx: usize,
    ny: usize,
}

impl Grid {
    fn over(lo: Vec3, size: Vec3) -> Option<Grid> {
        let longer = size.x.max(size.y);
        if !(longer.is_finite() && longer > 0.0) {
            return None;
        }
        let cell = (longer / MAX_CELLS as f32).max(MIN_CELL);
        let cells = |side: f32| ((side / cell).ceil() as usize).clamp(1, MAX_CELLS);
        Some(Grid {
            origin: lo.truncate(),
            cell,
            nx: cells(size.x),
            ny: cells(size.y),
        })
    }

    fn centre(&self, x: usize, y: usize) -> Vec2 {
        self.origin + Vec2::new(x as f32 + 0.5, y as f32 + 0.5) * self.cell
    }

    /// The columns whose centres lie in `[lo, hi]`, as index ranges.
    fn span(&self, lo: Vec2, hi: Vec2) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let range = |lo: f32, hi: f32, n: usize| {
            let a = ((lo / self.cell - 0.5).ceil().max(0.0) as usize).min(n);
            let b = (((hi / self.cell - 0.5).floor() + 1.0).max(0.0) as usize).min(n);
            a..b.max(a)
        };
        let (lo, hi) = (lo - self.origin, hi - self.origin);
        (range(lo.x, hi.x, self.nx), range(lo.y, hi.y, self.ny))
    }
}

/// Every surface of the mesh that crosses each column, from above.
fn crossings(mesh: &Mesh, grid: &Grid) -> Vec<Vec<Crossing>> {
    let mut columns = vec![Vec::new(); grid.nx * grid.ny];
    for p in &mesh.primitives {
        for [a, b, c] in p.triangles() {
            let normal = (b - a).cross(c - a);
            let twice_area = normal.z;
            // Seen from above, a vertical triangle covers no column centre.
            if twice_area.abs() < 1e-12 {
                continue;
            }
            let flat = normal.z.abs() >= FLAT * normal.length();
            let (lo, hi) = (a.min(b).min(c).truncate(), a.max(b).max(c).truncate());
            let (xs, ys) = grid.span(lo, hi);
            for y in ys {
                for x in xs.clone() {
                    let q = grid.centre(x, y);
                    // Barycentric coordinates of q in the triangle's footprint.
                    let edge = |u: Vec3, v: Vec3| (v.x - u.x) * (q.y - u.y) - (v.y - u.y) * (q.x - u.x);
                    let (wa, wb, wc) = (
                        edge(b, c) / twice_area,
                        edge(c, a) / twice_area,
                        edge(a, b) / twice_area,
                    );
                    if wa < -1e-5 || wb < -1e-5 || wc < -1e-5 {
                        continue;
                    }
                    let z = wa * a.z + wb * b.z + wc * c.z;
                    columns[y * grid.nx + x].push(Crossing { z, flat });
                }
            }
        }
    }
    columns
}

/// A column's horizontal surfaces with room above them.
fn candidates(mut column: Vec<Crossing>, floor: f32) -> Vec<Candidate> {
    column.sort_by(|a, b| a.z.total_cmp(&b.z));
    let mut out = Vec::new();
    for (i, c) in column.iter().enumerate() {
        if !c.flat || c.z - floor < MIN_HEIGHT {
            continue;
        }
        // A coincident crossing just above is the same surface: only the highest of a run counts.
        if column.get(i + 1).is_some_and(|n| n.z - c.z < SAME_HEIGHT) {
            continue;
        }
        let roof = column[i + 1..].iter().find(|n| n.z - c.z >= SAME_HEIGHT);
        let above = roof.map(|n| n.z - c.z);
        if above.is_none_or(|room| room >= MIN_CLEARANCE) {
            out.push(Candidate {
                z: c.z,
                clearance: above,
                flat_roof: roof.is_some_and(|n| n.flat),
            });
        }
    }
    out
}

/// The support surfaces of a mesh in its canonical frame, largest first.
pub fn support_surfaces(mesh: &Mesh) -> Vec<SupportSurface> {
    let Some(bounds) = mesh.bounds() else {
        return Vec::new();
    };
    let Some(grid) = Grid::over(bounds.min, bounds.size()) else {
        return Vec::new();
    };
    let per_column: Vec<Vec<Candidate>> = crossings(mesh, &grid)
        .into_iter()
        .map(|c| candidates(c, bounds.min.z))
        .collect();
    let mut seen: Vec<Vec<bool>> = per_column.iter().map(|c| vec![false; c.len()]).collect();
    let mut surfaces = Vec::new();
    for start in 0..per_column.len() {
        for k in 0..per_column[start].len() {
            if seen[start][k] {
                continue;
            }
            let members = flood(&grid, &per_column, &mut seen, (start, k));
            if let Some(s) = surface_of(&grid, &per_column, &members)
                && (s.kind == SurfaceKind::Top || open_to_the_front(mesh, &s, bounds.min.y))
            {
                surfaces.push(s);
            }
        }
    }
    surfaces.sort_by(|a: &SupportSurface, b| {
        (b.size[0] * b.size[1])
            .total_cmp(&(a.size[0] * a.size[1]))
            .then(a.height.total_cmp(&b.height))
    });
    surfaces.truncate(MAX_SURFACES);
    surfaces
}

/// The candidates reachable from `start` through 4-neighbouring columns at the same height.
fn flood(
    grid: &Grid,
    per_column: &[Vec<Candidate>],
    seen: &mut [Vec<bool>],
    start: (usize, usize),
) -> Vec<(usize, usize)> {
    let mut members = Vec::new();
    let mut queue = VecDeque::from([start]);
    seen[start.0][start.1] = true;
    while let Some((col, k)) = queue.pop_front() {
        members.push((col, k));
        let z = per_column[col][k].z;
        let (x, y) = (col % grid.nx, col / grid.nx);
        let neighbours = [
            (x > 0).then(|| col - 1),
            (x + 1 < grid.nx).then(|| col + 1),
            (y > 0).then(|| col - grid.nx),
            (y + 1 < grid.ny).then(|| col + grid.nx),
        ];
        for n in neighbours.into_iter().flatten() {
            for (j, c) in per_column[n].iter().enumerate() {
                if !seen[n][j] && (c.z - z).abs() < LEVEL_TOLERANCE {
                    seen[n][j] = true;
                    queue.push_back((n, j));
                }
            }
        }
    }
    members
}

/// The surface a group of columns makes, if it is large, wide and solid enough.
fn surface_of(grid: &Grid, per_column: &[Vec<Candidate>], members: &[(usize, usize)]) -> Option<SupportSurface> {
    let cell_area = grid.cell * grid.cell;
    let area = members.len() as f32 * cell_area;
    if area < MIN_AREA {
        return None;
    }
    let (mut lo, mut hi) = ((usize::MAX, usize::MAX), (0, 0));
    for &(col, _) in members {
        let (x, y) = (col % grid.nx, col / grid.nx);
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let size = Vec2::new((hi.0 - lo.0 + 1) as f32, (hi.1 - lo.1 + 1) as f32) * grid.cell;
    if size.min_element() < MIN_SIDE || area < MIN_FILL * size.x * size.y {
        return None;
    }
    let mut heights: Vec<f32> = members.iter().map(|&(c, k)| per_column[c][k].z).collect();
    let mid = heights.len() / 2;
    let height = *heights.select_nth_unstable_by(mid, f32::total_cmp).1;
    let mut rooms: Vec<f32> = members
        .iter()
        .filter_map(|&(c, k)| per_column[c][k].clearance)
        .collect();
    // Mostly open above: a top. Otherwise a shelf, as tall as all but its lowest quarter allows.
    let kind = if 2 * rooms.len() < members.len() {
        SurfaceKind::Top
    } else {
        SurfaceKind::Shelf
    };
    // A shelf is closed by a board: under foliage or a lampshade there is no shelf, nor a top.
    let flat_roofs = members.iter().filter(|&&(c, k)| per_column[c][k].flat_roof).count();
    if kind == SurfaceKind::Shelf && 2 * flat_roofs < rooms.len() {
        return None;
    }
    let clearance = match kind {
        SurfaceKind::Top => None,
        SurfaceKind::Shelf => {
            let q = rooms.len() / 4;
            Some(*rooms.select_nth_unstable_by(q, f32::total_cmp).1)
        }
    };
    let centre = grid.origin + (Vec2::new(lo.0 as f32, lo.1 as f32) * grid.cell) + 0.5 * size;
    Some(SupportSurface {
        kind,
        height,
        center: centre.to_array(),
        size: size.to_array(),
        clearance,
    })
}

/// Whether most of a shelf can be reached from the front: rays level with the lower part of its
/// room, from its middle toward −Y, leave the asset's box without crossing a triangle.
fn open_to_the_front(mesh: &Mesh, shelf: &SupportSurface, front: f32) -> bool {
    let Some(room) = shelf.clearance else {
        return true;
    };
    let z = shelf.height + (0.5 * room).min(0.1);
    let (cx, cy) = (shelf.center[0], shelf.center[1]);
    let starts: Vec<Vec2> = (0..FRONT_RAYS)
        .map(|k| {
            let t = (k as f32 + 0.5) / FRONT_RAYS as f32 - 0.5;
            Vec2::new(cx + 0.9 * t * shelf.size[0], cy)
        })
        .collect();
    let mut blocked = [false; FRONT_RAYS];
    for p in &mesh.primitives {
        for [a, b, c] in p.triangles() {
            // Only triangles straddling the rays' height and lying in front of their start.
            if a.z.min(b.z).min(c.z) > z || a.z.max(b.z).max(c.z) < z || a.y.min(b.y).min(c.y) > cy {
                continue;
            }
            for (k, s) in starts.iter().enumerate() {
                if !blocked[k] && ray_hits(Vec3::new(s.x, s.y, z), cy - front, [a, b, c]) {
                    blocked[k] = true;
                }
            }
        }
    }
    2 * blocked.iter().filter(|&&b| b).count() < FRONT_RAYS
}

/// Whether the ray from `o` toward −Y, `length` long, crosses the triangle (Möller–Trumbore).
fn ray_hits(o: Vec3, length: f32, [a, b, c]: [Vec3; 3]) -> bool {
    let dir = Vec3::NEG_Y;
    let (e1, e2) = (b - a, c - a);
    let p = dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return false;
    }
    let s = o - a;
    let u = s.dot(p) / det;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = dir.dot(q) / det;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = e2.dot(q) / det;
    t > 1e-4 && t <= length + 1e-4
}

#[cfg(test)]
mod tests {
    use super::*;
    use imaginarium_shared::geometry::Aabb;

    /// Boxes, each closed (12 triangles), in one mesh.
    fn boxes(parts: &[(Vec3, Vec3)]) -> Mesh {
        let mut mesh = Mesh::closed_box(
            Aabb {
                min: parts[0].0,
                max: parts[0].1,
            },
            [0.5; 3],
        );
        for &(min, max) in &parts[1..] {
            let b = Mesh::closed_box(Aabb { min, max }, [0.5; 3]);
            mesh.primitives.extend(b.primitives);
        }
        mesh
    }

    /// A bookcase 0.8 wide, 0.3 deep, 1.2 tall: two sides and a back 2 cm thick, boards between
    /// them at 0.04, 0.4 and 0.8, and a top board over everything at 1.18–1.2.
    fn bookcase() -> Mesh {
        let (w, d, t) = (0.4, 0.15, 0.02);
        let board = |z: f32| (Vec3::new(-w + t, -d, z), Vec3::new(w - t, d - t, z + t));
        boxes(&[
            (Vec3::new(-w, -d, 0.0), Vec3::new(-w + t, d, 1.2)),
            (Vec3::new(w - t, -d, 0.0), Vec3::new(w, d, 1.2)),
            (Vec3::new(-w, d - t, 0.0), Vec3::new(w, d, 1.2)),
            board(0.04),
            board(0.4),
            board(0.8),
            (Vec3::new(-w, -d, 1.18), Vec3::new(w, d, 1.2)),
        ])
    }

    #[test]
    fn a_bookcase_has_three_shelves_and_a_top() {
        let found = support_surfaces(&bookcase());
        let mut shelves: Vec<_> = found.iter().filter(|s| s.kind == SurfaceKind::Shelf).collect();
        shelves.sort_by(|a, b| a.height.total_cmp(&b.height));
        let heights: Vec<f32> = shelves.iter().map(|s| s.height).collect();
        assert_eq!(shelves.len(), 3, "{found:?}");
        for (got, want) in heights.iter().zip([0.06, 0.42, 0.82]) {
            assert!((got - want).abs() < 1e-4, "{heights:?}");
        }
        // Room up to the next board's underside: 0.34, 0.38, 0.36.
        for (s, want) in shelves.iter().zip([0.34, 0.38, 0.36]) {
            assert!((s.clearance.unwrap() - want).abs() < 1e-4, "{s:?}");
            // The shelf lies between the sides and in front of the back (cells of 1.25 cm).
            assert!((s.size[0] - 0.76).abs() <= 0.0126 + 1e-4, "{s:?}");
            assert!((s.size[1] - 0.28).abs() <= 0.0126 + 1e-4, "{s:?}");
        }
        let tops: Vec<_> = found.iter().filter(|s| s.kind == SurfaceKind::Top).collect();
        assert_eq!(tops.len(), 1, "{found:?}");
        assert!((tops[0].height - 1.2).abs() < 1e-4 && tops[0].clearance.is_none());
    }

    #[test]
    fn a_cupboard_behind_its_door_or_a_closed_box_inside_has_no_shelf() {
        // The bookcase with a door over its front (y −0.17 to −0.15, floor to top).
        let mut cupboard = bookcase();
        let door = boxes(&[(Vec3::new(-0.4, -0.17, 0.0), Vec3::new(0.4, -0.15, 1.2))]);
        cupboard.primitives.extend(door.primitives);
        let found = support_surfaces(&cupboard);
        assert!(found.iter().all(|s| s.kind == SurfaceKind::Top), "{found:?}");
        // A door over the left half only leaves the shelves open on the right: most rays escape?
        // No — three of five rays start behind it; the shelves count as closed.
        let mut half = bookcase();
        let door = boxes(&[(Vec3::new(-0.4, -0.17, 0.0), Vec3::new(0.05, -0.15, 1.2))]);
        half.primitives.extend(door.primitives);
        assert!(support_surfaces(&half).iter().all(|s| s.kind == SurfaceKind::Top));
        let mut open = bookcase();
        let door = boxes(&[(Vec3::new(-0.4, -0.17, 0.0), Vec3::new(-0.15, -0.15, 1.2))]);
        open.primitives.extend(door.primitives);
        let shelves = support_surfaces(&open)
            .into_iter()
            .filter(|s| s.kind == SurfaceKind::Shelf)
            .count();
        assert_eq!(
            shelves, 3,
            "a door over a third of the width leaves the shelves reachable"
        );
    }

    #[test]
    fn a_table_has_its_top_and_nothing_under_it() {
        let leg = |x: f32, y: f32| (Vec3::new(x, y, 0.0), Vec3::new(x + 0.05, y + 0.05, 0.72));
        let table = boxes(&[
            (Vec3::new(-0.6, -0.4, 0.72), Vec3::new(0.6, 0.4, 0.75)),
            leg(-0.6, -0.4),
            leg(0.55, -0.4),
            leg(-0.6, 0.35),
            leg(0.55, 0.35),
        ]);
        let found = support_surfaces(&table);
        assert_eq!(found.len(), 1, "{found:?}");
        let top = &found[0];
        assert_eq!(top.kind, SurfaceKind::Top);
        assert!((top.height - 0.75).abs() < 1e-4);
        assert!(
            (top.size[0] - 1.2).abs() < 0.02 && (top.size[1] - 0.8).abs() < 0.02,
            "{top:?}"
        );
    }

    #[test]
    fn a_low_gap_or_a_narrow_ledge_holds_nothing() {
        // Boards 5 cm apart (a drawer's runners) and a 5 cm ledge: no shelf, and a single top.
        let mesh = boxes(&[
            (Vec3::new(-0.4, -0.2, 0.0), Vec3::new(0.4, 0.2, 0.3)),
            (Vec3::new(-0.4, -0.2, 0.35), Vec3::new(0.4, 0.2, 0.37)),
            (Vec3::new(-0.4, 0.2, 0.0), Vec3::new(0.4, 0.25, 0.9)),
        ]);
        let found = support_surfaces(&mesh);
        assert!(found.iter().all(|s| s.kind == SurfaceKind::Top), "{found:?}");
        assert_eq!(found.len(), 1, "{found:?}");
        assert!((found[0].height - 0.37).abs() < 1e-4, "{found:?}");
    }

    #[test]
    fn a_foot_under_a_shade_is_no_shelf() {
        // A lamp: a 0.3 m square foot 3 cm tall under a pyramid shade from 0.3 to 0.5 m.
        let mut lamp = boxes(&[(Vec3::new(-0.15, -0.15, 0.0), Vec3::new(0.15, 0.15, 0.03))]);
        let (r, apex) = (0.25, [0.0, 0.0, 0.5]);
        lamp.primitives.push(imaginarium_shared::mesh::Primitive {
            positions: vec![[-r, -r, 0.3], [r, -r, 0.3], [r, r, 0.3], [-r, r, 0.3], apex],
            indices: vec![0, 1, 4, 1, 2, 4, 2, 3, 4, 3, 0, 4],
            ..Default::default()
        });
        let found = support_surfaces(&lamp);
        assert!(found.iter().all(|s| s.kind != SurfaceKind::Shelf), "{found:?}");
    }

    #[test]
    fn a_sphere_or_nothing_has_no_surface() {
        assert!(support_surfaces(&Mesh::default()).is_empty());
        // A closed box seen from above has one top only; a lone triangle standing upright, none.
        let upright = Mesh {
            primitives: vec![imaginarium_shared::mesh::Primitive {
                positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                indices: vec![0, 1, 2],
                ..Default::default()
            }],
            ..Default::default()
        };
        assert!(support_surfaces(&upright).is_empty());
    }
}
