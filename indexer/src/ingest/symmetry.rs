//! Rotational symmetry about up, read from the geometry: the mesh's surface as voxels, compared
//! with itself turned by a half, a quarter and several odd angles about the vertical axis through
//! its footprint's centre. Voxels rather than a top view, so that a bookshelf open at the front is
//! not taken for one that looks the same from behind. Real libraries rarely say that a vase is
//! round: where the metadata is silent, ingestion takes the symmetry that the shape *and its
//! colours* have (each voxel keeps the mean base colour of the surface in it, so a dresser whose
//! front is painted unlike its back is not turned around); where the metadata speaks, it wins, and
//! ingestion reports where the shape disagrees.

use glam::{Vec2, Vec3};
use imaginarium_shared::asset::Symmetry;
use imaginarium_shared::geometry::surface::{SurfaceSpot, spread_over_surface_with_spots};
use imaginarium_shared::mesh::Mesh;

/// What a turned voxel must match besides lying on surface, and how much of the surface must.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Likeness {
    /// The shape alone, 90 % of it: what the metadata is checked against (looks may differ where
    /// shapes agree, and a claim is only doubted where the shape clearly disagrees).
    Shape,
    /// The shape and the base colour of its surface, 97 % of it: what is taken where the metadata
    /// is silent. Stricter, because details smaller than a voxel — a headboard's carving, a door
    /// handle — are all that tells a bed's or a wardrobe's front from its back (at 90 %, nine of
    /// seventeen beds of a real library came out z2).
    ShapeAndColour,
}

impl Likeness {
    fn alike(self) -> f32 {
        match self {
            Likeness::Shape => 0.9,
            Likeness::ShapeAndColour => 0.97,
        }
    }
}

/// What to tell a user whose metadata and geometry disagree, where it is worth telling: a symmetry
/// the metadata claims that the shape does not have (looks cannot add symmetry the shape lacks), or
/// a round shape the metadata does not call round. A box-shaped asset the metadata calls
/// asymmetric is left alone: its front may look unlike its back (a television, a picture).
pub fn disagreement(mesh: &Mesh, said: Symmetry) -> Option<String> {
    let (found, agreement) = infer_symmetry(mesh, Likeness::Shape);
    let turns = |s: Symmetry| -> &'static [u32] {
        match s {
            Symmetry::None => &[],
            Symmetry::Z2 => &[180],
            Symmetry::Z4 => &[90, 180],
            Symmetry::Zinf => &[30, 45, 60, 75, 90, 180],
        }
    };
    let claims_more = turns(said).iter().any(|t| !turns(found).contains(t));
    let round = found == Symmetry::Zinf && said != Symmetry::Zinf;
    (claims_more || round).then(|| {
        format!(
            "the metadata says symmetry {} but the shape is {} about up (its surface agrees with itself turned to {:.0} %); set \"symmetry\" in asset.json if the metadata is wrong",
            said.name(),
            found.name(),
            agreement * 100.0
        )
    })
}

/// Voxels along each axis.
const CELLS: usize = 32;
/// Surface samples taken from the mesh, spread by area (the pose fit's pattern).
const SAMPLES: usize = 24_000;
/// Largest difference of mean base colour (any channel, 0–1) between a voxel and the one it turns
/// onto for the two to look alike.
const COLOUR_TOLERANCE: f32 = 0.12;

/// The symmetry the geometry has (and, with [`Likeness::ShapeAndColour`], its colours too), with
/// its weakest agreement score for that symmetry's turns.
pub fn infer_symmetry(mesh: &Mesh, likeness: Likeness) -> (Symmetry, f32) {
    let Some(shell) = Shell::of(mesh, likeness) else {
        return (Symmetry::None, 0.0);
    };
    let score = |deg: f32| shell.agreement(deg.to_radians());
    let alike = likeness.alike();
    let half = score(180.0);
    if half < alike {
        return (Symmetry::None, half);
    }
    let quarter = score(90.0);
    if quarter < alike {
        return (Symmetry::Z2, half);
    }
    let odd = [30.0f32, 45.0, 60.0, 75.0]
        .map(score)
        .into_iter()
        .fold(f32::INFINITY, f32::min);
    if odd < alike {
        return (Symmetry::Z4, half.min(quarter));
    }
    (Symmetry::Zinf, half.min(quarter).min(odd))
}

/// The voxels the mesh's surface passes through, in a box whose footprint is a square centred on
/// the mesh's (wide enough for any turn of it): per voxel the summed colour of the surface samples
/// in it and their count (a voxel with samples is occupied).
struct Shell {
    samples: Vec<[f32; 4]>,
    likeness: Likeness,
    centre: Vec2,
    floor: f32,
    cell: Vec3,
}

/// The base colour of the surface at a sample: the material's colour times its texture there.
fn colour_at(mesh: &Mesh, spot: SurfaceSpot) -> [f32; 3] {
    let Some(p) = mesh.primitives.get(spot.primitive) else {
        return [0.5; 3];
    };
    let Some(m) = mesh.materials.get(p.material) else {
        return [0.5; 3];
    };
    let base = [m.base_color[0], m.base_color[1], m.base_color[2]];
    let corner = |k: usize| {
        p.indices
            .get(spot.triangle * 3 + k)
            .and_then(|&i| p.uvs.get(i as usize))
            .map(|uv| Vec2::from(*uv))
    };
    let (Some(t), Some(a), Some(b), Some(c)) = (&m.texture, corner(0), corner(1), corner(2)) else {
        return base;
    };
    if t.width == 0 || t.height == 0 {
        return base;
    }
    let uv = a + spot.u * (b - a) + spot.v * (c - a);
    // Nearest texel, the texture repeated (glTF's default wrap).
    let x = ((uv.x.rem_euclid(1.0) * t.width as f32) as u32).min(t.width - 1);
    let y = ((uv.y.rem_euclid(1.0) * t.height as f32) as u32).min(t.height - 1);
    let i = (y as usize * t.width as usize + x as usize) * 4;
    match t.rgba.get(i..i + 3) {
        Some(px) => [0, 1, 2].map(|k| base[k] * f32::from(px[k]) / 255.0),
        None => base,
    }
}

impl Shell {
    fn of(mesh: &Mesh, likeness: Likeness) -> Option<Shell> {
        let bounds = mesh.bounds()?;
        let size = bounds.size();
        let side = size.x.max(size.y) * std::f32::consts::SQRT_2;
        if !(side.is_finite() && side > 0.0 && size.z.is_finite()) {
            return None;
        }
        let cell = Vec3::new(side, side, size.z.max(side * 1e-3)) / CELLS as f32;
        let mut shell = Shell {
            samples: vec![[0.0; 4]; CELLS * CELLS * CELLS],
            likeness,
            centre: Vec2::new(bounds.min.x + 0.5 * size.x, bounds.min.y + 0.5 * size.y),
            floor: bounds.min.z,
            cell,
        };
        let spread = spread_over_surface_with_spots(mesh, SAMPLES).ok()?;
        for (p, spot) in spread.points.into_iter().zip(spread.spots) {
            shell.mark(p, colour_at(mesh, spot));
        }
        Some(shell)
    }

    fn voxel(&self, p: Vec3) -> Option<[usize; 3]> {
        let q = Vec3::new(
            (p.x - self.centre.x) / self.cell.x + CELLS as f32 / 2.0,
            (p.y - self.centre.y) / self.cell.y + CELLS as f32 / 2.0,
            (p.z - self.floor) / self.cell.z,
        );
        let inside = |v: f32| (0.0..CELLS as f32).contains(&v);
        (inside(q.x) && inside(q.y) && inside(q.z.min(CELLS as f32 - 0.5)))
            .then(|| [q.x as usize, q.y as usize, (q.z as usize).min(CELLS - 1)])
    }

    fn index([x, y, z]: [usize; 3]) -> usize {
        (z * CELLS + y) * CELLS + x
    }

    fn at(&self, v: [usize; 3]) -> bool {
        self.samples[Self::index(v)][3] > 0.0
    }

    fn mark(&mut self, p: Vec3, rgb: [f32; 3]) {
        if let Some(v) = self.voxel(p) {
            let c = &mut self.samples[Self::index(v)];
            for k in 0..3 {
                c[k] += rgb[k];
            }
            c[3] += 1.0;
        }
    }

    fn mean_colour(&self, v: [usize; 3]) -> [f32; 3] {
        let c = self.samples[Self::index(v)];
        let n = c[3].max(1.0);
        [c[0] / n, c[1] / n, c[2] / n]
    }

    /// Whether a voxel or one of its 26 neighbours is occupied (a turned surface lands within a
    /// voxel of where it was) by surface that looks like `rgb` where colours count.
    fn near(&self, [x, y, z]: [usize; 3], rgb: [f32; 3]) -> bool {
        let span = |c: usize| c.saturating_sub(1)..=(c + 1).min(CELLS - 1);
        let alike = |v: [usize; 3]| {
            self.at(v)
                && (self.likeness == Likeness::Shape
                    || self
                        .mean_colour(v)
                        .iter()
                        .zip(rgb)
                        .all(|(a, b)| (a - b).abs() <= COLOUR_TOLERANCE))
        };
        span(z).any(|k| span(y).any(|j| span(x).any(|i| alike([i, j, k]))))
    }

    /// The share of surface voxels that land near surface when the shell is turned by `angle`.
    fn agreement(&self, angle: f32) -> f32 {
        let (sin, cos) = angle.sin_cos();
        let (mut matched, mut total) = (0usize, 0usize);
        for z in 0..CELLS {
            for y in 0..CELLS {
                for x in 0..CELLS {
                    if !self.at([x, y, z]) {
                        continue;
                    }
                    total += 1;
                    let d =
                        (Vec2::new(x as f32, y as f32) + Vec2::splat(0.5 - CELLS as f32 / 2.0)) * self.cell.truncate();
                    let turned = self.centre + Vec2::new(cos * d.x - sin * d.y, sin * d.x + cos * d.y);
                    let p = turned.extend(self.floor + (z as f32 + 0.5) * self.cell.z);
                    let rgb = self.mean_colour([x, y, z]);
                    if self.voxel(p).is_some_and(|v| self.near(v, rgb)) {
                        matched += 1;
                    }
                }
            }
        }
        if total > 0 { matched as f32 / total as f32 } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use imaginarium_shared::mesh::{Material, Primitive};

    use super::*;

    /// A closed prism over the polygon `outline` (counter-clockwise, xy), `height` tall.
    fn prism(outline: &[Vec2], height: f32) -> Mesh {
        let n = outline.len() as u32;
        let mut positions = Vec::new();
        for z in [0.0, height] {
            positions.extend(outline.iter().map(|p| [p.x, p.y, z]));
        }
        let centroid = outline.iter().copied().sum::<Vec2>() / outline.len() as f32;
        positions.push([centroid.x, centroid.y, height]);
        let mut indices = Vec::new();
        for i in 0..n {
            let j = (i + 1) % n;
            indices.extend([i, j, n + j, i, n + j, n + i, n + i, n + j, 2 * n]);
        }
        Mesh {
            primitives: vec![Primitive {
                normals: Vec::new(),
                uvs: Vec::new(),
                positions,
                indices,
                material: 0,
            }],
            materials: vec![Material::colored("m", [0.5; 3])],
        }
    }

    fn polygon(points: &[(f32, f32)]) -> Vec<Vec2> {
        points.iter().map(|&(x, y)| Vec2::new(x, y)).collect()
    }

    #[test]
    fn round_square_oblong_and_lopsided_shapes_are_told_apart() {
        let circle: Vec<Vec2> = (0..64)
            .map(|k| {
                let a = k as f32 / 64.0 * std::f32::consts::TAU;
                Vec2::new(0.3 * a.cos(), 0.3 * a.sin())
            })
            .collect();
        let square = polygon(&[(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]);
        let oblong = polygon(&[(-1.0, -0.4), (1.0, -0.4), (1.0, 0.4), (-1.0, 0.4)]);
        let lopsided = polygon(&[
            (-0.5, -0.5),
            (0.5, -0.5),
            (0.5, 0.0),
            (0.0, 0.0),
            (0.0, 0.5),
            (-0.5, 0.5),
        ]);
        for (outline, expected) in [
            (circle, Symmetry::Zinf),
            (square, Symmetry::Z4),
            (oblong, Symmetry::Z2),
            (lopsided, Symmetry::None),
        ] {
            let (found, score) = infer_symmetry(&prism(&outline, 0.8), Likeness::ShapeAndColour);
            assert_eq!(found, expected, "score {score}");
        }
    }

    #[test]
    fn a_shelf_open_at_the_front_is_not_the_same_from_behind() {
        // Back panel and two side panels, no front: square from above, not from the side.
        let panel = |outline: &[(f32, f32)]| prism(&polygon(outline), 1.5);
        let mut shelf = panel(&[(-0.5, 0.2), (0.5, 0.2), (0.5, 0.25), (-0.5, 0.25)]);
        for side in [
            panel(&[(-0.5, -0.25), (-0.45, -0.25), (-0.45, 0.2), (-0.5, 0.2)]),
            panel(&[(0.45, -0.25), (0.5, -0.25), (0.5, 0.2), (0.45, 0.2)]),
        ] {
            shelf.primitives.extend(side.primitives);
        }
        let (found, score) = infer_symmetry(&shelf, Likeness::Shape);
        assert_eq!(found, Symmetry::None, "score {score}");
    }

    #[test]
    fn a_box_painted_unlike_at_front_and_back_keeps_its_front_where_colours_count() {
        // An oblong box: z2 by shape; its front half red, its back half blue.
        let half = |y0: f32, y1: f32| prism(&polygon(&[(-1.0, y0), (1.0, y0), (1.0, y1), (-1.0, y1)]), 0.8);
        let mut painted = half(-0.4, 0.0);
        let mut back = half(0.0, 0.4);
        back.primitives[0].material = 1;
        painted.primitives.extend(back.primitives);
        painted.materials = vec![
            Material::colored("red", [0.8, 0.1, 0.1]),
            Material::colored("blue", [0.1, 0.1, 0.8]),
        ];
        assert_eq!(infer_symmetry(&painted, Likeness::Shape).0, Symmetry::Z2);
        let (found, score) = infer_symmetry(&painted, Likeness::ShapeAndColour);
        assert_eq!(found, Symmetry::None, "score {score}");
        // The same box in one colour is z2 either way.
        painted.materials[1] = painted.materials[0].clone();
        assert_eq!(infer_symmetry(&painted, Likeness::ShapeAndColour).0, Symmetry::Z2);
    }

    #[test]
    fn only_disagreements_worth_telling_are_told() {
        let square = prism(&polygon(&[(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]), 0.8);
        assert_eq!(
            disagreement(&square, Symmetry::None),
            None,
            "a square box may look different from behind"
        );
        assert_eq!(disagreement(&square, Symmetry::Z4), None);
        assert!(
            disagreement(&square, Symmetry::Zinf)
                .unwrap()
                .contains("says symmetry zinf but the shape is z4")
        );
        let circle: Vec<Vec2> = (0..64)
            .map(|k| {
                let a = k as f32 / 64.0 * std::f32::consts::TAU;
                Vec2::new(0.3 * a.cos(), 0.3 * a.sin())
            })
            .collect();
        assert!(
            disagreement(&prism(&circle, 0.5), Symmetry::None)
                .unwrap()
                .contains("the shape is zinf")
        );
    }

    #[test]
    fn empty_or_flat_meshes_have_no_symmetry_to_report() {
        let empty = Mesh::default();
        assert_eq!(infer_symmetry(&empty, Likeness::ShapeAndColour).0, Symmetry::None);
    }
}
