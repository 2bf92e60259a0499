//! `scene.usda`: the layout as a USD stage for Isaac Sim, Omniverse and other USD tools — Z up,
//! metres, one Xform per object nested along the support tree with the layout's metadata as
//! `imaginarium:*` custom attributes, each object referencing its asset's prototype (one per asset
//! used, in the abstract `/Prototypes` class, so repeated assets are stored once), materials as
//! `UsdPreviewSurface` with the base-colour textures written beside the stage in `textures/`.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::Path;

use glam::Mat4;
use imaginarium_indexer::store::write_atomic;
use imaginarium_shared::layout::{Layout, PlacedObject};
use imaginarium_shared::mesh::{Material, Mesh, Texture};

use super::scene_glb::rigid;
use crate::scene::{AssetLibrary, room_meshes};
use crate::{PipelineError, Result};

/// The folder beside the stage that holds its textures.
pub const TEXTURE_DIR: &str = "textures";

/// Writes the stage at `path` (and its textures in `textures/` beside it).
pub fn write_usda(path: &Path, layout: &Layout, library: &mut AssetLibrary) -> Result<()> {
    for o in &layout.objects {
        library.mesh(&o.asset_id)?;
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut stage = Stage::default();
    let mut textures: Vec<(String, &Texture)> = Vec::new();
    let library = &*library;
    let p = &layout.provenance;
    let _ = write!(
        stage.text,
        "#usda 1.0\n(\n    defaultPrim = \"Scene\"\n    metersPerUnit = 1\n    upAxis = \"Z\"\n    customLayerData = {{\n        string generator = \"imaginarium {}\"\n        string job_id = {}\n        string seed = \"{}\"\n        string guide_hash = {}\n    }}\n)\n\n",
        env!("CARGO_PKG_VERSION"),
        quote(&p.job_id),
        p.seed,
        quote(&p.guide_hash)
    );
    // Prototypes: one per asset, in a class so only the objects that reference them are drawn.
    stage.line(0, "class \"Prototypes\"");
    stage.line(0, "{");
    let mut prototypes: BTreeMap<&str, String> = BTreeMap::new();
    let mut names = Names::default();
    for o in &layout.objects {
        if prototypes.contains_key(o.asset_id.as_str()) {
            continue;
        }
        let name = names.unique(&o.asset_id);
        let mesh = library
            .cached(&o.asset_id)
            .ok_or_else(|| PipelineError::Other(format!("asset {} not loaded", o.asset_id)))?;
        let at = format!("/Prototypes/{name}");
        stage.mesh_xform(1, &name, &at, mesh, &mut textures);
        prototypes.insert(&o.asset_id, at);
    }
    stage.line(0, "}");
    stage.line(0, "");

    stage.line(0, "def Xform \"Scene\" (");
    stage.line(1, "kind = \"assembly\"");
    stage.line(0, ")");
    stage.line(0, "{");
    let (floor, walls) = room_meshes(&layout.room);
    stage.line(1, "def Xform \"Room\"");
    stage.line(1, "{");
    let _ = writeln!(
        stage.text,
        "        custom float imaginarium:ceiling_height_m = {}",
        num(layout.room.ceiling_height)
    );
    stage.mesh_xform(2, "Floor", "/Scene/Room/Floor", &floor, &mut textures);
    stage.mesh_xform(2, "Walls", "/Scene/Room/Walls", &walls, &mut textures);
    stage.line(1, "}");
    stage.camera(1, layout);

    let by_id: HashMap<&str, usize> = layout
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| (o.id.as_str(), i))
        .collect();
    let mut children: BTreeMap<Option<usize>, Vec<usize>> = BTreeMap::new();
    for (i, o) in layout.objects.iter().enumerate() {
        let parent = o
            .parent
            .as_deref()
            .and_then(|p| by_id.get(p).copied())
            .filter(|&p| !holds_up(&layout.objects, &by_id, i, p));
        children.entry(parent).or_default().push(i);
    }
    let mut object_names = Names::default();
    let tree = ObjectTree {
        layout,
        library,
        children: &children,
        prototypes: &prototypes,
    };
    for &i in children.get(&None).into_iter().flatten() {
        tree.write(&mut stage, &mut object_names, i, None, 1);
    }
    stage.line(0, "}");

    if !textures.is_empty() {
        let tex_dir = dir.join(TEXTURE_DIR);
        std::fs::create_dir_all(&tex_dir).map_err(|e| PipelineError::Io(format!("{}: {e}", tex_dir.display())))?;
        for (name, t) in textures {
            let img = image::RgbaImage::from_raw(t.width, t.height, t.rgba.clone())
                .ok_or_else(|| PipelineError::Other(format!("texture {name} has the wrong size")))?;
            let mut png = std::io::Cursor::new(Vec::new());
            img.write_to(&mut png, image::ImageFormat::Png)
                .map_err(|e| PipelineError::Other(format!("texture {name}: {e}")))?;
            write_atomic(&tex_dir.join(&name), &png.into_inner())?;
        }
    }
    Ok(write_atomic(path, stage.text.as_bytes())?)
}

/// Whether `i` is (transitively) a support of `p`: then `p` cannot also hold `i`, and the loop
/// is cut by putting `i` at the top level.
fn holds_up(objects: &[PlacedObject], by_id: &HashMap<&str, usize>, i: usize, p: usize) -> bool {
    let mut at = p;
    for _ in 0..=objects.len() {
        if at == i {
            return true;
        }
        match objects[at].parent.as_deref().and_then(|q| by_id.get(q).copied()) {
            Some(q) => at = q,
            None => return false,
        }
    }
    true
}

struct ObjectTree<'a> {
    layout: &'a Layout,
    library: &'a AssetLibrary,
    children: &'a BTreeMap<Option<usize>, Vec<usize>>,
    prototypes: &'a BTreeMap<&'a str, String>,
}

impl ObjectTree<'_> {
    fn write(&self, stage: &mut Stage, names: &mut Names, i: usize, parent: Option<usize>, depth: usize) {
        let o = &self.layout.objects[i];
        let local = parent.map_or(Mat4::IDENTITY, |p| rigid(&self.layout.objects[p]).inverse()) * rigid(o);
        let name = names.unique(&o.id);
        stage.line(depth, &format!("def Xform \"{name}\""));
        stage.line(depth, "{");
        stage.transform(depth + 1, local);
        let meta = self.library.record(&o.asset_id).map(|r| &r.meta);
        let attributes = [
            ("object_id", Some(o.id.as_str())),
            ("asset_id", Some(o.asset_id.as_str())),
            ("category", Some(o.category.as_str())),
            ("retrieval_class", meta.map(|m| m.retrieval_class.as_str())),
            ("relation", Some(o.relation.name())),
            ("parent", o.parent.as_deref()),
            ("license", meta.map(|m| m.license.as_str())),
            ("source", meta.map(|m| m.source.as_str())),
            ("subspace", o.subspace.as_deref()),
        ];
        for (key, value) in attributes {
            if let Some(v) = value {
                stage.line(depth + 1, &format!("custom string imaginarium:{key} = {}", quote(v)));
            }
        }
        stage.line(
            depth + 1,
            &format!(
                "custom float3 imaginarium:scale = ({}, {}, {})",
                num(o.scale.x),
                num(o.scale.y),
                num(o.scale.z)
            ),
        );
        if let Some(prototype) = self.prototypes.get(o.asset_id.as_str()) {
            stage.line(depth + 1, "def Xform \"Geometry\" (");
            stage.line(depth + 2, &format!("prepend references = <{prototype}>"));
            stage.line(depth + 1, ")");
            stage.line(depth + 1, "{");
            stage.line(
                depth + 2,
                &format!(
                    "float3 xformOp:scale = ({}, {}, {})",
                    num(o.scale.x),
                    num(o.scale.y),
                    num(o.scale.z)
                ),
            );
            stage.line(depth + 2, "uniform token[] xformOpOrder = [\"xformOp:scale\"]");
            stage.line(depth + 1, "}");
        }
        for &c in self.children.get(&Some(i)).into_iter().flatten() {
            self.write(stage, names, c, Some(i), depth + 1);
        }
        stage.line(depth, "}");
    }
}

/// Prim names unique within one parent: USD identifiers (`[A-Za-z_][A-Za-z0-9_]*`).
#[derive(Default)]
struct Names(HashMap<String, usize>);

impl Names {
    fn unique(&mut self, raw: &str) -> String {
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
fn quote(s: &str) -> String {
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
fn num(v: f32) -> String {
    if !v.is_finite() {
        return "0".into();
    }
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v}")
}

#[derive(Default)]
struct Stage {
    text: String,
}

impl Stage {
    fn line(&mut self, depth: usize, s: &str) {
        for _ in 0..depth {
            self.text.push_str("    ");
        }
        self.text.push_str(s);
        self.text.push('\n');
    }

    /// `xformOp:transform` (USD matrices are row-vector: glam's columns are its rows).
    fn transform(&mut self, depth: usize, m: Mat4) {
        let rows: Vec<String> = (0..4)
            .map(|c| {
                let col = m.col(c);
                format!("({}, {}, {}, {})", num(col.x), num(col.y), num(col.z), num(col.w))
            })
            .collect();
        self.line(depth, &format!("matrix4d xformOp:transform = ( {} )", rows.join(", ")));
        self.line(depth, "uniform token[] xformOpOrder = [\"xformOp:transform\"]");
    }

    /// The guide camera: USD cameras look down −Z with +Y up, like glTF's; apertures in tenths
    /// of a scene unit against a focal length in the same units keep the pinhole's field of view.
    fn camera(&mut self, depth: usize, layout: &Layout) {
        let k = layout.camera.intrinsics;
        let pose = layout.camera.pose;
        let m = Mat4::from_rotation_translation(
            pose.rotation * glam::Quat::from_rotation_x(std::f32::consts::PI),
            pose.position,
        );
        // Focal length 10 (mm in USD's convention): apertures scale with the image size.
        let focal = 10.0f32;
        self.line(depth, "def Camera \"GuideCamera\"");
        self.line(depth, "{");
        self.transform(depth + 1, m);
        self.line(depth + 1, &format!("float focalLength = {}", num(focal)));
        self.line(
            depth + 1,
            &format!("float horizontalAperture = {}", num(focal * k.width as f32 / k.fx)),
        );
        self.line(
            depth + 1,
            &format!("float verticalAperture = {}", num(focal * k.height as f32 / k.fy)),
        );
        self.line(
            depth + 1,
            &format!(
                "float horizontalApertureOffset = {}",
                num(focal * (k.cx - 0.5 * k.width as f32) / k.fx)
            ),
        );
        self.line(
            depth + 1,
            &format!(
                "float verticalApertureOffset = {}",
                num(-focal * (k.cy - 0.5 * k.height as f32) / k.fy)
            ),
        );
        self.line(depth + 1, "float2 clippingRange = (0.05, 30)");
        self.line(depth, "}");
    }

    /// An Xform at `at` holding one Mesh per primitive and the materials they bind.
    fn mesh_xform<'m>(
        &mut self,
        depth: usize,
        name: &str,
        at: &str,
        mesh: &'m Mesh,
        textures: &mut Vec<(String, &'m Texture)>,
    ) {
        self.line(depth, &format!("def Xform \"{name}\""));
        self.line(depth, "{");
        self.line(depth + 1, "def Scope \"Materials\"");
        self.line(depth + 1, "{");
        for (k, m) in mesh.materials.iter().enumerate() {
            let texture = m.texture.as_ref().map(|t| {
                let file = format!("{}_{k}.png", at.trim_start_matches('/').replace('/', "_"));
                textures.push((file.clone(), t));
                file
            });
            self.material(depth + 2, &format!("{at}/Materials/m{k}"), k, m, texture.as_deref());
        }
        self.line(depth + 1, "}");
        for (k, p) in mesh.primitives.iter().enumerate() {
            if p.indices.is_empty() {
                continue;
            }
            let list = |items: Vec<String>| items.join(", ");
            self.line(depth + 1, &format!("def Mesh \"part{k}\" ("));
            self.line(depth + 2, "prepend apiSchemas = [\"MaterialBindingAPI\"]");
            self.line(depth + 1, ")");
            self.line(depth + 1, "{");
            self.line(depth + 2, "uniform token subdivisionScheme = \"none\"");
            self.line(depth + 2, "uniform bool doubleSided = 1");
            self.line(
                depth + 2,
                &format!(
                    "int[] faceVertexCounts = [{}]",
                    list(vec!["3".to_owned(); p.indices.len() / 3])
                ),
            );
            self.line(
                depth + 2,
                &format!(
                    "int[] faceVertexIndices = [{}]",
                    list(p.indices.iter().map(u32::to_string).collect())
                ),
            );
            let vec3s = |v: &[[f32; 3]]| {
                list(
                    v.iter()
                        .map(|q| format!("({}, {}, {})", num(q[0]), num(q[1]), num(q[2])))
                        .collect(),
                )
            };
            self.line(depth + 2, &format!("point3f[] points = [{}]", vec3s(&p.positions)));
            let (lo, hi) = bounds(&p.positions);
            self.line(
                depth + 2,
                &format!(
                    "float3[] extent = [({}, {}, {}), ({}, {}, {})]",
                    num(lo[0]),
                    num(lo[1]),
                    num(lo[2]),
                    num(hi[0]),
                    num(hi[1]),
                    num(hi[2])
                ),
            );
            if p.normals.len() == p.positions.len() {
                self.line(depth + 2, &format!("normal3f[] normals = [{}] (", vec3s(&p.normals)));
                self.line(depth + 3, "interpolation = \"vertex\"");
                self.line(depth + 2, ")");
            }
            if p.uvs.len() == p.positions.len() {
                // USD's texture space has v up; the mesh's (glTF's) has v down.
                let st = list(
                    p.uvs
                        .iter()
                        .map(|t| format!("({}, {})", num(t[0]), num(1.0 - t[1])))
                        .collect(),
                );
                self.line(depth + 2, &format!("texCoord2f[] primvars:st = [{st}] ("));
                self.line(depth + 3, "interpolation = \"vertex\"");
                self.line(depth + 2, ")");
            }
            self.line(
                depth + 2,
                &format!("rel material:binding = <{at}/Materials/m{}>", p.material),
            );
            self.line(depth + 1, "}");
        }
        self.line(depth, "}");
    }

    fn material(&mut self, depth: usize, at: &str, k: usize, m: &Material, texture: Option<&str>) {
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
        match texture {
            Some(_) => self.line(
                depth + 2,
                &format!("color3f inputs:diffuseColor.connect = <{at}/Texture.outputs:rgb>"),
            ),
            None => self.line(
                depth + 2,
                &format!("color3f inputs:diffuseColor = ({}, {}, {})", num(r), num(g), num(b)),
            ),
        }
        self.line(depth + 2, &format!("float inputs:metallic = {}", num(m.metallic)));
        self.line(depth + 2, &format!("float inputs:roughness = {}", num(m.roughness)));
        self.line(depth + 2, &format!("float inputs:opacity = {}", num(a)));
        self.line(depth + 2, "token outputs:surface");
        self.line(depth + 1, "}");
        if let Some(file) = texture {
            self.line(depth + 1, "def Shader \"Texture\"");
            self.line(depth + 1, "{");
            self.line(depth + 2, "uniform token info:id = \"UsdUVTexture\"");
            self.line(depth + 2, &format!("asset inputs:file = @./{TEXTURE_DIR}/{file}@"));
            self.line(
                depth + 2,
                "float2 inputs:st.connect = <{at}/St.outputs:result>"
                    .replace("{at}", at)
                    .as_str(),
            );
            self.line(
                depth + 2,
                &format!("float4 inputs:scale = ({}, {}, {}, {})", num(r), num(g), num(b), num(a)),
            );
            self.line(depth + 2, "token inputs:wrapS = \"repeat\"");
            self.line(depth + 2, "token inputs:wrapT = \"repeat\"");
            self.line(depth + 2, "float3 outputs:rgb");
            self.line(depth + 1, "}");
            self.line(depth + 1, "def Shader \"St\"");
            self.line(depth + 1, "{");
            self.line(depth + 2, "uniform token info:id = \"UsdPrimvarReader_float2\"");
            self.line(depth + 2, "string inputs:varname = \"st\"");
            self.line(depth + 2, "float2 outputs:result");
            self.line(depth + 1, "}");
        }
        self.line(depth, "}");
    }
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
        let mut names = Names::default();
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
    fn matrices_are_written_row_vector() {
        let mut stage = Stage::default();
        stage.transform(0, Mat4::from_translation(glam::Vec3::new(1.0, 2.0, 3.0)));
        assert!(
            stage
                .text
                .contains("(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (1, 2, 3, 1)"),
            "{}",
            stage.text
        );
    }
}
