//! Heavy meshes brought down to a triangle budget before template rendering. On a software
//! rasteriser each of an asset's 182 views draws every triangle, so a 168k-triangle plant costs
//! forty times a 4k-triangle chair; at 224² a view has about 50k pixels, and a few thousand
//! triangles already draw the silhouette and shading the features see. The catalog keeps the full
//! mesh: only what the indexer renders is simplified (meshoptimizer's edge collapse, its sloppy
//! clustering where topology stops the collapse short).

use std::borrow::Cow;
use std::collections::HashMap;

use imaginarium_shared::mesh::{Mesh, Primitive};

/// Triangles an asset is rendered with at most when the index is built (`index --triangle-budget`).
/// On the Sweet Home 3D library, 10k against every triangle cost retrieval 0.7 points (same asset,
/// top-1) and templates 1.4 points (within 15°); 5k against 10k (with 128² templates) 0.2 and 0.9
/// points and the end-to-end eval nothing measurable, for 16 % less index time
/// (docs/benchmarks.md, sessions 13 and 19).
pub const DEFAULT_TRIANGLE_BUDGET: u32 = 5_000;

/// Relative error (of the mesh's extent) the edge collapse may reach.
const TARGET_ERROR: f32 = 0.01;

/// The mesh with at most about `budget` triangles: itself where it is already within it, else each
/// primitive simplified to its share of the budget.
pub fn within_budget(mesh: &Mesh, budget: u32) -> Cow<'_, Mesh> {
    let total = mesh.triangle_count();
    if budget == 0 || total <= budget as usize {
        return Cow::Borrowed(mesh);
    }
    let mut out = mesh.clone();
    for p in &mut out.primitives {
        let triangles = p.indices.len() / 3;
        let share = (triangles as f64 * f64::from(budget) / total as f64).ceil() as usize;
        if let Some(indices) = simplified(p, share.max(1)) {
            p.indices = indices;
        }
    }
    Cow::Owned(out)
}

/// One primitive's indices with about `target` triangles, or `None` where it cannot be simplified
/// (indices out of range: left as they are, the renderer's checks apply).
fn simplified(p: &Primitive, target: usize) -> Option<Vec<u32>> {
    if p.indices.len() / 3 <= target || p.indices.iter().any(|&i| i as usize >= p.positions.len()) {
        return None;
    }
    // Loaders split vertices at every texture seam and hard edge, which the edge collapse treats
    // as borders it must keep: collapse over positions alone (each position's first vertex stands
    // for all of them; a seam's texture coordinates may shift by a triangle, which a template
    // does not show).
    let mut first: HashMap<[u32; 3], u32> = HashMap::new();
    let welded: Vec<u32> = p
        .indices
        .iter()
        .map(|&i| {
            let key = p.positions[i as usize].map(f32::to_bits);
            *first.entry(key).or_insert(i)
        })
        .collect();
    let target_indices = target * 3;
    let mut indices = meshopt::simplify::simplify_decoder(
        &welded,
        &p.positions,
        target_indices,
        TARGET_ERROR,
        meshopt::SimplifyOptions::None,
        None,
    );
    if indices.len() > target_indices * 3 / 2 {
        indices =
            meshopt::simplify::simplify_sloppy_decoder(&welded, &p.positions, target_indices, TARGET_ERROR * 4.0, None);
    }
    (!indices.is_empty()).then_some(indices)
}

#[cfg(test)]
mod tests {
    use imaginarium_shared::mesh::Material;

    use super::*;

    /// A `n × n` grid of quads (two triangles each) bent into a bowl, with every triangle's corners
    /// as their own vertices (as a loader splitting at seams would leave them).
    fn bowl(n: usize) -> Mesh {
        let (mut positions, mut indices) = (Vec::new(), Vec::new());
        let at = |i: usize, j: usize| {
            let (x, y) = (i as f32 / n as f32 - 0.5, j as f32 / n as f32 - 0.5);
            [x, y, x * x + y * y]
        };
        for i in 0..n {
            for j in 0..n {
                for corner in [
                    at(i, j),
                    at(i + 1, j),
                    at(i + 1, j + 1),
                    at(i, j),
                    at(i + 1, j + 1),
                    at(i, j + 1),
                ] {
                    indices.push(positions.len() as u32);
                    positions.push(corner);
                }
            }
        }
        Mesh {
            primitives: vec![Primitive {
                positions,
                normals: Vec::new(),
                uvs: Vec::new(),
                indices,
                material: 0,
            }],
            materials: vec![Material::colored("m", [0.5; 3])],
        }
    }

    #[test]
    fn a_mesh_within_budget_is_left_as_it_is() {
        let mesh = bowl(10);
        assert!(matches!(within_budget(&mesh, 200), Cow::Borrowed(_)));
        assert!(
            matches!(within_budget(&mesh, 0), Cow::Borrowed(_)),
            "0 switches the budget off"
        );
    }

    #[test]
    fn a_heavy_mesh_comes_down_to_about_its_budget_and_keeps_its_extent() {
        let mesh = bowl(100); // 20,000 triangles
        let light = within_budget(&mesh, 2_000);
        let count = light.triangle_count();
        assert!((500..=3_000).contains(&count), "{count} triangles");
        // The surface drawn (the vertices its triangles use) spans what the full one does.
        let drawn = |m: &Mesh| {
            let p = &m.primitives[0];
            imaginarium_shared::geometry::Aabb::from_points(
                p.indices.iter().map(|&i| glam::Vec3::from(p.positions[i as usize])),
            )
            .unwrap()
            .size()
        };
        let (a, b) = (drawn(&mesh), drawn(&light));
        assert!((a - b).length() < 0.05, "{a:?} vs {b:?}");
        assert!(light.validate("simplified").is_ok());
    }

    #[test]
    fn out_of_range_indices_are_left_alone() {
        let mut mesh = bowl(40);
        mesh.primitives[0].indices[0] = u32::MAX;
        assert_eq!(within_budget(&mesh, 100).triangle_count(), mesh.triangle_count());
    }
}
