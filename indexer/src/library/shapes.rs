//! A small mesh builder for the built-in library: parts (boxes, cylinders, frusta, lathes,
//! ellipsoids, textured panels) appended into one primitive per material.

use glam::{Quat, Vec2, Vec3};
use imaginarium_shared::mesh::{Material, Mesh, Primitive, Texture};

#[derive(Default)]
pub struct MeshBuilder {
    mesh: Mesh,
}

impl MeshBuilder {
    /// Registers a plain material and returns its handle.
    pub fn material(&mut self, name: &str, rgb: [f32; 3]) -> usize {
        self.textured(name, rgb, None)
    }

    pub fn textured(&mut self, name: &str, rgb: [f32; 3], texture: Option<Texture>) -> usize {
        self.mesh.materials.push(Material {
            texture,
            ..Material::colored(name, rgb)
        });
        self.mesh.primitives.push(Primitive {
            material: self.mesh.materials.len() - 1,
            ..Default::default()
        });
        self.mesh.materials.len() - 1
    }

    pub fn finish(self) -> Mesh {
        let mut mesh = self.mesh;
        // Drop materials nothing was drawn with, re-indexing the rest.
        let keep: Vec<bool> = mesh.primitives.iter().map(|p| !p.indices.is_empty()).collect();
        let mut materials = Vec::new();
        let mut primitives = Vec::new();
        for (i, (mut p, m)) in mesh.primitives.drain(..).zip(mesh.materials.drain(..)).enumerate() {
            if keep[i] {
                p.material = materials.len();
                materials.push(m);
                primitives.push(p);
            }
        }
        Mesh { primitives, materials }
    }

    fn prim(&mut self, material: usize) -> &mut Primitive {
        &mut self.mesh.primitives[material]
    }

    /// Appends one flat quad (corners counter-clockwise seen from the front) with optional uvs.
    fn quad(&mut self, material: usize, corners: [Vec3; 4], uv: Option<[Vec2; 4]>) {
        let n = (corners[1] - corners[0])
            .cross(corners[2] - corners[0])
            .normalize_or_zero();
        let p = self.prim(material);
        let base = p.positions.len() as u32;
        for (k, c) in corners.iter().enumerate() {
            p.positions.push(c.to_array());
            p.normals.push(n.to_array());
            if let Some(uv) = uv {
                p.uvs.push(uv[k].to_array());
            }
        }
        p.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// A box with the given centre and size, turned by `rotation` about its centre.
    pub fn cuboid_rot(&mut self, material: usize, center: Vec3, size: Vec3, rotation: Quat) {
        let h = 0.5 * size;
        let c = |x: f32, y: f32, z: f32| center + rotation * Vec3::new(x * h.x, y * h.y, z * h.z);
        let faces = [
            [c(-1., -1., -1.), c(1., -1., -1.), c(1., -1., 1.), c(-1., -1., 1.)], // front (−Y)
            [c(1., 1., -1.), c(-1., 1., -1.), c(-1., 1., 1.), c(1., 1., 1.)],     // back (+Y)
            [c(-1., 1., -1.), c(-1., -1., -1.), c(-1., -1., 1.), c(-1., 1., 1.)], // left (−X)
            [c(1., -1., -1.), c(1., 1., -1.), c(1., 1., 1.), c(1., -1., 1.)],     // right (+X)
            [c(-1., -1., 1.), c(1., -1., 1.), c(1., 1., 1.), c(-1., 1., 1.)],     // top
            [c(-1., 1., -1.), c(1., 1., -1.), c(1., -1., -1.), c(-1., -1., -1.)], // bottom
        ];
        for f in faces {
            self.quad(material, f, None);
        }
    }

    pub fn cuboid(&mut self, material: usize, center: Vec3, size: Vec3) {
        self.cuboid_rot(material, center, size, Quat::IDENTITY);
    }

    /// A box given by its minimum and maximum corners.
    pub fn block(&mut self, material: usize, min: Vec3, max: Vec3) {
        self.cuboid(material, 0.5 * (min + max), max - min);
    }

    /// A textured rectangle facing `normal`, `size.x` wide and `size.y` tall (tall along +Z unless
    /// the panel faces up, then along +Y).
    pub fn panel(&mut self, material: usize, center: Vec3, size: Vec2, normal: Vec3) {
        let n = normal.normalize();
        let up = if n.z.abs() > 0.9 { Vec3::Y } else { Vec3::Z };
        let right = up.cross(n).normalize();
        let up = n.cross(right);
        let (hx, hy) = (0.5 * size.x * right, 0.5 * size.y * up);
        let corners = [center - hx - hy, center + hx - hy, center + hx + hy, center - hx + hy];
        let uv = [
            Vec2::new(0.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 0.0),
        ];
        self.quad(material, corners, Some(uv));
    }

    /// A surface of revolution about the vertical axis through `base`: `profile` is a list of
    /// (radius, height) from bottom to top; a zero radius closes the end.
    pub fn lathe(&mut self, material: usize, base: Vec3, profile: &[(f32, f32)], segments: u32) {
        let seg = segments.max(3);
        for w in profile.windows(2) {
            let ((r0, z0), (r1, z1)) = (w[0], w[1]);
            for s in 0..seg {
                let a0 = s as f32 / seg as f32 * std::f32::consts::TAU;
                let a1 = (s + 1) as f32 / seg as f32 * std::f32::consts::TAU;
                let p = |r: f32, z: f32, a: f32| base + Vec3::new(r * a.cos(), r * a.sin(), z);
                let corners = [p(r0, z0, a0), p(r0, z0, a1), p(r1, z1, a1), p(r1, z1, a0)];
                if (corners[1] - corners[0]).length_squared() < 1e-12
                    && (corners[2] - corners[3]).length_squared() < 1e-12
                {
                    continue;
                }
                self.smooth_quad(material, corners, base);
            }
        }
    }

    /// A quad on a surface of revolution with normals pointing away from the axis (or along it
    /// for caps).
    fn smooth_quad(&mut self, material: usize, corners: [Vec3; 4], axis_base: Vec3) {
        let face_n = (corners[1] - corners[0])
            .cross(corners[3] - corners[0])
            .normalize_or_zero();
        let face_n = if face_n == Vec3::ZERO {
            (corners[2] - corners[1])
                .cross(corners[3] - corners[1])
                .normalize_or_zero()
        } else {
            face_n
        };
        let p = self.prim(material);
        let base = p.positions.len() as u32;
        for c in corners {
            let radial = Vec3::new(c.x - axis_base.x, c.y - axis_base.y, 0.0);
            // Blend the radial direction with the face normal: smooth around, faceted along.
            let n = if face_n.z.abs() > 0.98 || radial.length() < 1e-6 {
                face_n
            } else {
                (radial.normalize() * (1.0 - face_n.z.abs()) + Vec3::Z * face_n.z).normalize()
            };
            p.positions.push(c.to_array());
            p.normals.push(n.to_array());
        }
        p.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// A closed vertical cylinder standing on `base`.
    pub fn cylinder(&mut self, material: usize, base: Vec3, radius: f32, height: f32, segments: u32) {
        self.frustum(material, base, radius, radius, height, segments);
    }

    /// A closed cone frustum standing on `base`.
    pub fn frustum(&mut self, material: usize, base: Vec3, r_bottom: f32, r_top: f32, height: f32, segments: u32) {
        self.lathe(
            material,
            base,
            &[(0.0, 0.0), (r_bottom, 0.0), (r_top, height), (0.0, height)],
            segments,
        );
    }

    /// A cylinder from `a` to `b` (legs, rods, struts).
    pub fn rod(&mut self, material: usize, a: Vec3, b: Vec3, radius: f32, segments: u32) {
        let d = b - a;
        let len = d.length();
        if len < 1e-6 {
            return;
        }
        let rot = Quat::from_rotation_arc(Vec3::Z, d / len);
        let before = self.prim(material).positions.len();
        self.cylinder(material, Vec3::ZERO, radius, len, segments);
        let p = self.prim(material);
        for v in &mut p.positions[before..] {
            *v = (a + rot * Vec3::from(*v)).to_array();
        }
        for n in &mut p.normals[before..] {
            *n = (rot * Vec3::from(*n)).to_array();
        }
    }

    /// An ellipsoid (cushions, foliage, pillows).
    pub fn ellipsoid(&mut self, material: usize, center: Vec3, radii: Vec3, segments: u32) {
        let rings = (segments / 2).max(3);
        let seg = segments.max(4);
        let p = self.prim(material);
        let base = p.positions.len() as u32;
        for i in 0..=rings {
            let theta = i as f32 / rings as f32 * std::f32::consts::PI;
            for j in 0..=seg {
                let phi = j as f32 / seg as f32 * std::f32::consts::TAU;
                let unit = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                p.positions.push((center + unit * radii).to_array());
                p.normals.push((unit / radii).normalize().to_array());
            }
        }
        for i in 0..rings {
            for j in 0..seg {
                let a = base + i * (seg + 1) + j;
                let b = a + seg + 1;
                p.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
            }
        }
    }
}
