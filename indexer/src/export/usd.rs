//! USD text (`.usda`) for meshes: the pieces a stage is written from — prims, transforms,
//! meshes with `UsdPreviewSurface` materials — and [`asset_layer`], the one-asset layer the
//! catalog keeps beside each normalised GLB so that scenes can reference an asset instead of
//! copying it.
//!
//! Materials follow the glTF metallic-roughness model the meshes carry: base colour (factor ×
//! texture, sRGB), metallic and roughness (factors × the B and G channels of the
//! metallic-roughness texture, raw) and a tangent-space normal map (raw, mapped from [0, 1] to
//! [−1, 1]).

use std::collections::HashMap;
use std::fmt::Write as _;

use glam::Mat4;
use imaginarium_shared::mesh::{Material, Mesh, Texture};

/// The folder beside a layer that holds its textures.
pub const TEXTURE_DIR: &str = "textures";

/// A texture a layer refers to, to be written as PNG at `TEXTURE_DIR/file` beside it.
pub struct TextureFile<'m> {
    pub file: String,
    pub texture: &'m Texture,
}

/// USD text being written, indented four spaces per level.
#[derive(Default)]
pub struct UsdText {
    pub text: String,
}

impl UsdText {
    /// The layer header: Z up, metres, `default_prim` as what a reference to the layer brings in.
    pub fn header(default_prim: &str, custom: &[(&str, &str)]) -> UsdText {
        let mut usd = UsdText::default();
        let _ = write!(
            usd.text,
            "#usda 1.0\n(\n    defaultPrim = {}\n    metersPerUnit = 1\n    upAxis = \"Z\"\n",
            quote(default_prim)
        );
        if !custom.is_empty() {
            usd.text.push_str("    customLayerData = {\n");
            for (key, value) in custom {
                let _ = writeln!(usd.text, "        string {key} = {}", quote(value));
            }
            usd.text.push_str("    }\n");
        }
        usd.text.push_str(")\n\n");
        usd
    }

    pub fn line(&mut self, depth: usize, s: &str) {
        for _ in 0..depth {
            self.text.push_str("    ");
        }
        self.text.push_str(s);
        self.text.push('\n');
    }

    /// `name = [item, item, ...]` on one line, each item written by `item(out, index)`.
    fn array(&mut self, depth: usize, name: &str, len: usize, mut item: impl FnMut(&mut String, usize)) {
        for _ in 0..depth {
            self.text.push_str("    ");
        }
        self.text.push_str(name);
        self.text.push_str(" = [");
        for i in 0..len {
            if i > 0 {
                self.text.push_str(", ");
            }
            item(&mut self.text, i);
        }
        self.text.push_str("]\n");
    }

    /// Ends the array line just written with per-vertex interpolation metadata.
    fn vertex_interpolation(&mut self, depth: usize) {
        self.text.pop();
        self.text.push_str(" (\n");
        self.line(depth + 1, "interpolation = \"vertex\"");
        self.line(depth, ")");
    }

    /// `xformOp:transform` (USD matrices are row-vector: glam's columns are its rows).
    pub fn transform(&mut self, depth: usize, m: Mat4) {
        let rows: Vec<String> = (0..4)
            .map(|c| {
                let col = m.col(c);
                format!("({}, {}, {}, {})", num(col.x), num(col.y), num(col.z), num(col.w))
            })
            .collect();
        self.line(depth, &format!("matrix4d xformOp:transform = ( {} )", rows.join(", ")));
        self.line(depth, "uniform token[] xformOpOrder = [\"xformOp:transform\"]");
    }

    /// An Xform `name` at prim path `at` holding one Mesh per primitive and the materials they
    /// bind; the textures it refers to are added to `textures`, named `<stem>_m<k>_<slot>.png`.
    pub fn mesh_xform<'m>(
        &mut self,
        depth: usize,
        (name, at): (&str, &str),
        stem: &str,
        mesh: &'m Mesh,
        textures: &mut Vec<TextureFile<'m>>,
    ) {
        self.line(depth, &format!("def Xform \"{name}\""));
        self.line(depth, "{");
        self.line(depth + 1, "def Scope \"Materials\"");
        self.line(depth + 1, "{");
        for (k, m) in mesh.materials.iter().enumerate() {
            let mut file_of = |slot: &str, t: &'m Option<Texture>| {
                t.as_ref().map(|texture| {
                    let file = format!("{stem}_m{k}_{slot}.png");
                    textures.push(TextureFile {
                        file: file.clone(),
                        texture,
                    });
                    file
                })
            };
            let maps = MaterialMaps {
                base_color: file_of("base", &m.texture),
                metallic_roughness: file_of("mr", &m.metallic_roughness_texture),
                normal: file_of("normal", &m.normal_texture),
            };
            self.material(depth + 2, &format!("{at}/Materials/m{k}"), k, m, &maps);
        }
        self.line(depth + 1, "}");
        for (k, p) in mesh.primitives.iter().enumerate() {
            if p.indices.is_empty() {
                continue;
            }
            self.line(depth + 1, &format!("def Mesh \"part{k}\" ("));
            self.line(depth + 2, "prepend apiSchemas = [\"MaterialBindingAPI\"]");
            self.line(depth + 1, ")");
            self.line(depth + 1, "{");
            self.line(depth + 2, "uniform token subdivisionScheme = \"none\"");
            self.line(depth + 2, "uniform bool doubleSided = 1");
            // The arrays are most of a layer's text: written straight into it, one number at a time.
            self.array(depth + 2, "int[] faceVertexCounts", p.indices.len() / 3, |out, _| {
                out.push('3')
            });
            self.array(depth + 2, "int[] faceVertexIndices", p.indices.len(), |out, i| {
                let _ = write!(out, "{}", p.indices[i]);
            });
            self.array(depth + 2, "point3f[] points", p.positions.len(), |out, i| {
                push_tuple(out, &p.positions[i]);
            });
            let (lo, hi) = bounds(&p.positions);
            self.array(depth + 2, "float3[] extent", 2, |out, i| {
                push_tuple(out, if i == 0 { &lo } else { &hi })
            });
            if p.normals.len() == p.positions.len() {
                self.array(depth + 2, "normal3f[] normals", p.normals.len(), |out, i| {
                    push_tuple(out, &p.normals[i]);
                });
                self.vertex_interpolation(depth + 2);
            }
            if p.uvs.len() == p.positions.len() {
                // USD's texture space has v up; the mesh's (glTF's) has v down.
                self.array(depth + 2, "texCoord2f[] primvars:st", p.uvs.len(), |out, i| {
                    let [u, v] = p.uvs[i];
                    push_tuple(out, &[u, 1.0 - v]);
                });
                self.vertex_interpolation(depth + 2);
            }
            self.line(
                depth + 2,
                &format!("rel material:binding = <{at}/Materials/m{}>", p.material),
            );
            self.line(depth + 1, "}");
        }
        self.line(depth, "}");
    }

    fn material(&mut self, depth: usize, at: &str, k: usize, m: &Material, maps: &MaterialMaps) {
        let [r, g, b, a] = m.base_color;
        self.line(depth, &format!("def Material \"m{k}\""));
        self.line(depth, "{");
        self.line(
            depth + 1,
            &format!("custom string imaginarium:name = {}", quote(&m.name)),
        );
        self.line(
            depth + 1,
            &format!("token outputs:surface.connect = <{at}/Surface.outputs:surface>"),
        );
        self.line(depth + 1, "def Shader \"Surface\"");
        self.line(depth + 1, "{");
        self.line(depth + 2, "uniform token info:id = \"UsdPreviewSurface\"");
        match maps.base_color {
            Some(_) => self.line(
                depth + 2,
                &format!("color3f inputs:diffuseColor.connect = <{at}/BaseColor.outputs:rgb>"),
            ),
            None => self.line(
                depth + 2,
                &format!("color3f inputs:diffuseColor = ({}, {}, {})", num(r), num(g), num(b)),
            ),
        }
        match maps.metallic_roughness {
            Some(_) => {
                self.line(
                    depth + 2,
                    &format!("float inputs:metallic.connect = <{at}/MetallicRoughness.outputs:b>"),
                );
                self.line(
                    depth + 2,
                    &format!("float inputs:roughness.connect = <{at}/MetallicRoughness.outputs:g>"),
                );
            }
            None => {
                self.line(depth + 2, &format!("float inputs:metallic = {}", num(m.metallic)));
                self.line(depth + 2, &format!("float inputs:roughness = {}", num(m.roughness)));
            }
        }
        if maps.normal.is_some() {
            self.line(
                depth + 2,
                &format!("normal3f inputs:normal.connect = <{at}/Normal.outputs:rgb>"),
            );
        }
        self.line(depth + 2, &format!("float inputs:opacity = {}", num(a)));
        self.line(depth + 2, "token outputs:surface");
        self.line(depth + 1, "}");
        let textured = [
            maps.base_color.as_deref().map(|f| TextureShader {
                name: "BaseColor",
                file: f,
                color_space: "sRGB",
                scale: [r, g, b, a],
                bias: [0.0; 4],
                outputs: &["float3 outputs:rgb"],
            }),
            maps.metallic_roughness.as_deref().map(|f| TextureShader {
                name: "MetallicRoughness",
                file: f,
                color_space: "raw",
                scale: [1.0, m.roughness, m.metallic, 1.0],
                bias: [0.0; 4],
                outputs: &["float outputs:g", "float outputs:b"],
            }),
            maps.normal.as_deref().map(|f| TextureShader {
                name: "Normal",
                file: f,
                color_space: "raw",
                scale: [2.0, 2.0, 2.0, 1.0],
                bias: [-1.0, -1.0, -1.0, 0.0],
                outputs: &["float3 outputs:rgb"],
            }),
        ];
        let mut any = false;
        for shader in textured.iter().flatten() {
            any = true;
            self.texture_shader(depth + 1, at, shader);
        }
        if any {
            self.line(depth + 1, "def Shader \"St\"");
            self.line(depth + 1, "{");
            self.line(depth + 2, "uniform token info:id = \"UsdPrimvarReader_float2\"");
            self.line(depth + 2, "string inputs:varname = \"st\"");
            self.line(depth + 2, "float2 outputs:result");
            self.line(depth + 1, "}");
        }
        self.line(depth, "}");
    }

    fn texture_shader(&mut self, depth: usize, at: &str, t: &TextureShader) {
        let vec4 = |v: [f32; 4]| format!("({}, {}, {}, {})", num(v[0]), num(v[1]), num(v[2]), num(v[3]));
        self.line(depth, &format!("def Shader \"{}\"", t.name));
        self.line(depth, "{");
        self.line(depth + 1, "uniform token info:id = \"UsdUVTexture\"");
        self.line(depth + 1, &format!("asset inputs:file = @./{TEXTURE_DIR}/{}@", t.file));
        self.line(
            depth + 1,
            &format!("token inputs:sourceColorSpace = \"{}\"", t.color_space),
        );
        self.line(
            depth + 1,
            &format!("float2 inputs:st.connect = <{at}/St.outputs:result>"),
        );
        self.line(depth + 1, &format!("float4 inputs:scale = {}", vec4(t.scale)));
        if t.bias != [0.0; 4] {
            self.line(depth + 1, &format!("float4 inputs:bias = {}", vec4(t.bias)));
        }
        self.line(depth + 1, "token inputs:wrapS = \"repeat\"");
        self.line(depth + 1, "token inputs:wrapT = \"repeat\"");
        for output in t.outputs {
            self.line(depth + 1, output);
        }
        self.line(depth, "}");
    }
}

/// The texture files a material's slots use, where it has them.
struct MaterialMaps {
    base_color: Option<String>,
    metallic_roughness: Option<String>,
    normal: Option<String>,
}

/// One `UsdUVTexture`: its file, how its texels are read and what it outputs.
struct TextureShader<'a> {
    name: &'a str,
    file: &'a str,
    color_space: &'a str,
    scale: [f32; 4],
    bias: [f32; 4],
    outputs: &'a [&'a str],
}

/// A one-asset layer: the canonical mesh (Z up, metres, the floor contact at z = 0) as the Xform
/// `/Asset`, its default prim, with its materials; and the textures it refers to (in `textures/`
/// beside the layer, named after the asset so that one folder can hold every asset's).
pub fn asset_layer<'m>(mesh: &'m Mesh, asset_id: &str) -> (String, Vec<TextureFile<'m>>) {
    let mut usd = UsdText::header(
        "Asset",
        &[
            ("asset_id", asset_id),
            ("generator", concat!("imaginarium ", env!("CARGO_PKG_VERSION"))),
        ],
    );
    let mut textures = Vec::new();
    usd.mesh_xform(0, ("Asset", "/Asset"), asset_id, mesh, &mut textures);
    (usd.text, textures)
}

/// Prim names unique within one parent: USD identifiers (`[A-Za-z_][A-Za-z0-9_]*`).
#[derive(Default)]
pub struct PrimNames(HashMap<String, usize>);

impl PrimNames {
    pub fn unique(&mut self, raw: &str) -> String {
        let mut name: String = raw
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        if !name.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
            name.insert(0, '_');
        }
        let n = self.0.entry(name.clone()).or_insert(0);
        *n += 1;
        if *n == 1 { name } else { format!("{name}_{n}") }
    }
}

/// A USD string literal.
pub fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if c.is_control() => {}
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A float as USD reads it (finite; `-0` written as `0`).
pub fn num(v: f32) -> String {
    let mut out = String::new();
    push_num(&mut out, v);
    out
}

/// Appends [`num`] of `v` without allocating.
fn push_num(out: &mut String, v: f32) {
    let v = if v.is_finite() && v != 0.0 { v } else { 0.0 };
    let _ = write!(out, "{v}");
}

/// Appends `(a, b, ...)`.
fn push_tuple(out: &mut String, values: &[f32]) {
    out.push('(');
    for (k, &v) in values.iter().enumerate() {
        if k > 0 {
            out.push_str(", ");
        }
        push_num(out, v);
    }
    out.push(')');
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if points.is_empty() {
        ([0.0; 3], [0.0; 3])
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prim_names_are_identifiers_and_unique() {
        let mut names = PrimNames::default();
        assert_eq!(names.unique("bed_01"), "bed_01");
        assert_eq!(names.unique("3d-chair"), "_3d_chair");
        assert_eq!(names.unique("bed-01"), "bed_01_2");
    }

    #[test]
    fn strings_and_numbers_are_usd_literals() {
        assert_eq!(quote("a \"b\"\\c\nd"), "\"a \\\"b\\\"\\\\c\\nd\"");
        assert_eq!(num(-0.0), "0");
        assert_eq!(num(f32::NAN), "0");
        assert_eq!(num(1.5), "1.5");
    }

    #[test]
    fn arrays_carry_per_vertex_interpolation_where_asked() {
        let mut usd = UsdText::default();
        usd.array(1, "normal3f[] normals", 2, |out, i| {
            push_tuple(out, &[i as f32, -0.0, 0.5])
        });
        usd.vertex_interpolation(1);
        assert_eq!(
            usd.text,
            "    normal3f[] normals = [(0, 0, 0.5), (1, 0, 0.5)] (\n        interpolation = \"vertex\"\n    )\n"
        );
    }

    #[test]
    fn matrices_are_written_row_vector() {
        let mut usd = UsdText::default();
        usd.transform(0, Mat4::from_translation(glam::Vec3::new(1.0, 2.0, 3.0)));
        assert!(
            usd.text
                .contains("(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (1, 2, 3, 1)"),
            "{}",
            usd.text
        );
    }

    #[test]
    fn every_material_slot_becomes_a_preview_surface_input() {
        use imaginarium_shared::mesh::Primitive;
        let texture = Texture {
            width: 1,
            height: 1,
            rgba: vec![255; 4],
        };
        let material = Material {
            name: "m".into(),
            base_color: [1.0, 0.5, 0.25, 1.0],
            texture: Some(texture.clone()),
            metallic: 0.9,
            roughness: 0.3,
            metallic_roughness_texture: Some(texture.clone()),
            normal_texture: Some(texture),
        };
        let mesh = Mesh {
            primitives: vec![Primitive {
                positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                normals: vec![[0.0, 0.0, 1.0]; 3],
                uvs: vec![[0.0; 2]; 3],
                indices: vec![0, 1, 2],
                material: 0,
            }],
            materials: vec![material],
        };
        let (text, textures) = asset_layer(&mesh, "chair_01");
        assert!(
            text.contains("defaultPrim = \"Asset\"") && text.contains("upAxis = \"Z\""),
            "{text}"
        );
        for needed in [
            "inputs:diffuseColor.connect = </Asset/Materials/m0/BaseColor.outputs:rgb>",
            "inputs:metallic.connect = </Asset/Materials/m0/MetallicRoughness.outputs:b>",
            "inputs:roughness.connect = </Asset/Materials/m0/MetallicRoughness.outputs:g>",
            "inputs:normal.connect = </Asset/Materials/m0/Normal.outputs:rgb>",
            "float4 inputs:scale = (1, 0.3, 0.9, 1)",
            "float4 inputs:bias = (-1, -1, -1, 0)",
        ] {
            assert!(text.contains(needed), "missing {needed}:\n{text}");
        }
        let files: Vec<&str> = textures.iter().map(|t| t.file.as_str()).collect();
        assert_eq!(
            files,
            ["chair_01_m0_base.png", "chair_01_m0_mr.png", "chair_01_m0_normal.png"]
        );
    }
}
