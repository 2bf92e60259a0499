//! CPU triangle meshes in the canonical asset frame. Loaders fill them, the renderer uploads them,
//! the exporter writes them; none of those concerns lives here.

use glam::{Mat3, Mat4, Vec3};
use serde::{Deserialize, Serialize};

use crate::geometry::Aabb;
use crate::{Error, Result};

/// An RGBA8 texture, row-major, top row first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

/// A PBR material as glTF's metallic-roughness model has it. The renderer and the features use
/// the base colour and its texture; the rest is carried so exported scenes keep the source look.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub name: String,
    /// Linear RGBA multiplier of the texture (or the colour itself when there is none).
    pub base_color: [f32; 4],
    pub texture: Option<Texture>,
    /// Metalness, 0 (dielectric) to 1.
    #[serde(default)]
    pub metallic: f32,
    /// Perceptual roughness, 0 (mirror) to 1.
    #[serde(default = "default_roughness")]
    pub roughness: f32,
    /// Roughness in green, metalness in blue (glTF's packing), multiplied by the factors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metallic_roughness_texture: Option<Texture>,
    /// Tangent-space normal map (+Y up in the texture, as glTF).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal_texture: Option<Texture>,
}

/// A matte dielectric is what a model that says nothing about its surface most likely shows.
pub const DEFAULT_ROUGHNESS: f32 = 0.8;

fn default_roughness() -> f32 {
    DEFAULT_ROUGHNESS
}

impl Material {
    /// A plain matte colour.
    pub fn colored(name: impl Into<String>, rgb: [f32; 3]) -> Self {
        Material {
            name: name.into(),
            base_color: [rgb[0], rgb[1], rgb[2], 1.0],
            texture: None,
            metallic: 0.0,
            roughness: DEFAULT_ROUGHNESS,
            metallic_roughness_texture: None,
            normal_texture: None,
        }
    }

    /// Whether any texture is sampled, so the primitives need texture coordinates.
    pub fn is_textured(&self) -> bool {
        self.texture.is_some() || self.metallic_roughness_texture.is_some() || self.normal_texture.is_some()
    }
}

/// One indexed triangle list drawn with one material.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Primitive {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates; empty when the material has no texture.
    pub uvs: Vec<[f32; 2]>,
    pub indices: Vec<u32>,
    pub material: usize,
}

impl Primitive {
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// The corners of each triangle; a triangle naming a vertex that is not there is left out
    /// (`validate` reports it).
    pub fn triangles(&self) -> impl Iterator<Item = [Vec3; 3]> + '_ {
        self.indices.chunks_exact(3).filter_map(|t| {
            let at = |i: u32| self.positions.get(i as usize).map(|v| Vec3::from(*v));
            Some([at(t[0])?, at(t[1])?, at(t[2])?])
        })
    }

    /// Flat per-corner normals are what a faceted model needs; this fills normals when a file has
    /// none by averaging the face normals around each vertex (area-weighted).
    pub fn compute_normals(&mut self) {
        let mut normals = vec![Vec3::ZERO; self.positions.len()];
        for tri in self.indices.chunks_exact(3) {
            // A triangle naming a vertex that is not there is left out (`validate` reports it).
            let vertex = |i: u32| self.positions.get(i as usize).map(|&p| Vec3::from(p));
            let (Some(a), Some(b), Some(c)) = (vertex(tri[0]), vertex(tri[1]), vertex(tri[2])) else {
                continue;
            };
            let n = (b - a).cross(c - a);
            for &i in tri {
                normals[i as usize] += n;
            }
        }
        self.normals = normals
            .into_iter()
            .map(|n| n.try_normalize().unwrap_or(Vec3::Z).to_array())
            .collect();
    }
}

/// A model: primitives plus the materials they index.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    pub primitives: Vec<Primitive>,
    pub materials: Vec<Material>,
}

impl Mesh {
    /// A closed axis-aligned box of one colour (outward faces; normals left to the consumer), for
    /// tests and stand-ins.
    pub fn closed_box(bounds: Aabb, rgb: [f32; 3]) -> Mesh {
        let positions: Vec<[f32; 3]> = bounds.corners().map(|c| c.to_array()).to_vec();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let indices = quads
            .iter()
            .flat_map(|q| [q[0], q[1], q[2], q[0], q[2], q[3]])
            .collect();
        Mesh {
            primitives: vec![Primitive {
                positions,
                normals: vec![],
                uvs: vec![],
                indices,
                material: 0,
            }],
            materials: vec![Material::colored("box", rgb)],
        }
    }

    pub fn triangle_count(&self) -> usize {
        self.primitives.iter().map(Primitive::triangle_count).sum()
    }

    /// Total triangle area (m² for a canonical asset).
    pub fn surface_area(&self) -> f32 {
        self.primitives
            .iter()
            .flat_map(Primitive::triangles)
            .map(|[a, b, c]| 0.5 * (b - a).cross(c - a).length())
            .sum()
    }

    pub fn vertex_count(&self) -> usize {
        self.primitives.iter().map(|p| p.positions.len()).sum()
    }

    /// Bounds of all vertices; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<Aabb> {
        Aabb::from_points(
            self.primitives
                .iter()
                .flat_map(|p| p.positions.iter().map(|v| Vec3::from(*v))),
        )
    }

    /// Applies an affine transform to positions, and its inverse transpose to normals.
    pub fn transform(&mut self, m: Mat4) {
        let normal_m = Mat3::from_mat4(m).inverse().transpose();
        for p in &mut self.primitives {
            for v in &mut p.positions {
                *v = m.transform_point3(Vec3::from(*v)).to_array();
            }
            for n in &mut p.normals {
                *n = (normal_m * Vec3::from(*n))
                    .try_normalize()
                    .unwrap_or(Vec3::Z)
                    .to_array();
            }
        }
    }

    /// Checks what every consumer relies on: finite vertices, indices in range, a material for each
    /// primitive and a non-zero surface. `what` names the mesh in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.triangle_count() == 0 {
            return Err(Error::invalid(what, "mesh has no triangles"));
        }
        let mut area = 0.0f64;
        for (pi, p) in self.primitives.iter().enumerate() {
            if p.material >= self.materials.len() {
                return Err(Error::invalid(
                    what,
                    format!("primitive {pi} names missing material {}", p.material),
                ));
            }
            if let Some(bad) = p.positions.iter().position(|v| v.iter().any(|c| !c.is_finite())) {
                return Err(Error::invalid(
                    what,
                    format!("primitive {pi} vertex {bad} is not finite: {:?}", p.positions[bad]),
                ));
            }
            if !p.normals.is_empty() && p.normals.len() != p.positions.len() {
                return Err(Error::invalid(
                    what,
                    format!(
                        "primitive {pi} has {} normals for {} vertices",
                        p.normals.len(),
                        p.positions.len()
                    ),
                ));
            }
            if !p.uvs.is_empty() && p.uvs.len() != p.positions.len() {
                return Err(Error::invalid(
                    what,
                    format!(
                        "primitive {pi} has {} uvs for {} vertices",
                        p.uvs.len(),
                        p.positions.len()
                    ),
                ));
            }
            if p.indices.len() % 3 != 0 {
                return Err(Error::invalid(
                    what,
                    format!("primitive {pi} index count {} is not a multiple of 3", p.indices.len()),
                ));
            }
            if let Some(&i) = p.indices.iter().find(|&&i| i as usize >= p.positions.len()) {
                return Err(Error::invalid(
                    what,
                    format!(
                        "primitive {pi} index {i} is out of range ({} vertices)",
                        p.positions.len()
                    ),
                ));
            }
            for tri in p.indices.chunks_exact(3) {
                let [a, b, c] = [tri[0], tri[1], tri[2]].map(|i| Vec3::from(p.positions[i as usize]));
                area += 0.5 * f64::from((b - a).cross(c - a).length());
            }
        }
        let extent = self.bounds().map(|b| b.size()).unwrap_or(Vec3::ZERO);
        if area <= 1e-12 || extent.max_element() <= 1e-9 {
            return Err(Error::invalid(what, "mesh is degenerate: all triangles have zero area"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle(a: [f32; 3]) -> Mesh {
        Mesh {
            primitives: vec![Primitive {
                positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], a],
                indices: vec![0, 1, 2],
                ..Default::default()
            }],
            materials: vec![Material::colored("m", [1.0, 1.0, 1.0])],
        }
    }

    #[test]
    fn validation_names_the_problem() {
        assert!(triangle([0.0, 1.0, 0.0]).validate("t").is_ok());
        let e = triangle([2.0, 0.0, 0.0]).validate("t").unwrap_err().to_string();
        assert!(e.contains("degenerate"), "{e}");
        let e = triangle([f32::NAN, 0.0, 0.0]).validate("t").unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
        let mut m = triangle([0.0, 1.0, 0.0]);
        m.primitives[0].indices[2] = 7;
        assert!(m.validate("t").unwrap_err().to_string().contains("out of range"));
    }

    #[test]
    fn transform_moves_points_and_keeps_normals_unit() {
        let mut m = triangle([0.0, 1.0, 0.0]);
        m.primitives[0].compute_normals();
        m.transform(Mat4::from_scale(Vec3::new(2.0, 1.0, 1.0)));
        assert_eq!(m.primitives[0].positions[1], [2.0, 0.0, 0.0]);
        let n = Vec3::from(m.primitives[0].normals[0]);
        assert!((n - Vec3::Z).length() < 1e-6);
    }
}
