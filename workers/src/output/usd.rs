//! `scene.usda`: the layout as a USD stage for Isaac Sim, Omniverse and other USD tools — Z up,
//! metres, one Xform per object nested along the support tree with the layout's metadata as
//! `imaginarium:*` custom attributes. Each object's geometry references its asset:
//! - embedded: a prototype per asset used, in the abstract `/Prototypes` class, so repeated assets
//!   are stored once per stage, textures written beside the stage in `textures/`;
//! - external: the catalog's own USD layer of the asset (`usd/<id>.usda`, written at ingest) by
//!   relative path, so a dataset stores each asset once.
//!
//! Materials are `UsdPreviewSurface` with base colour, metallic-roughness and normal maps where
//! the asset has them (see `indexer/src/export/usd.rs`).

use std::collections::BTreeMap;
use std::path::Path;

use glam::Mat4;
use imaginarium_indexer::export::texture_png;
use imaginarium_indexer::export::usd::{PrimNames, TEXTURE_DIR, TextureFile, UsdText, num, quote};
use imaginarium_indexer::ingest::usd_layer_path;
use imaginarium_indexer::store::write_atomic;
use imaginarium_shared::layout::Layout;

use super::scene_glb::{MeshStorage, SceneContext, relative_path, rigid};
use super::support_tree::SupportTree;
use crate::scene::{AssetLibrary, room_meshes};
use crate::{PipelineError, Result};

/// Writes the stage at `path` (and, with embedded meshes, its textures in `textures/` beside it).
pub fn write_usda(path: &Path, layout: &Layout, library: &mut AssetLibrary, context: &SceneContext) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let geometry = match context.meshes {
        MeshStorage::Embedded => {
            for o in &layout.objects {
                library.mesh(&o.asset_id)?;
            }
            Geometry::Prototypes(BTreeMap::new())
        }
        MeshStorage::External => Geometry::Layers(catalog_layers(dir, layout, library)?),
    };
    let library = &*library;
    let p = &layout.provenance;
    let seed = p.seed.to_string();
    let generator = format!("imaginarium {}", env!("CARGO_PKG_VERSION"));
    let mut stage = UsdText::header(
        "Scene",
        &[
            ("generator", generator.as_str()),
            ("job_id", p.job_id.as_str()),
            ("seed", seed.as_str()),
            ("guide_hash", p.guide_hash.as_str()),
        ],
    );
    let mut textures: Vec<TextureFile> = Vec::new();
    let geometry = match geometry {
        Geometry::Prototypes(mut prototypes) => {
            // One per asset, in a class so only the objects that reference them are drawn.
            stage.line(0, "class \"Prototypes\"");
            stage.line(0, "{");
            let mut names = PrimNames::default();
            for o in &layout.objects {
                if prototypes.contains_key(o.asset_id.as_str()) {
                    continue;
                }
                let name = names.unique(&o.asset_id);
                let mesh = library
                    .cached(&o.asset_id)
                    .ok_or_else(|| PipelineError::Other(format!("asset {} not loaded", o.asset_id)))?;
                let at = format!("/Prototypes/{name}");
                stage.mesh_xform(1, (&name, &at), &format!("Prototypes_{name}"), mesh, &mut textures);
                prototypes.insert(o.asset_id.clone(), format!("<{at}>"));
            }
            stage.line(0, "}");
            stage.line(0, "");
            prototypes
        }
        Geometry::Layers(layers) => layers,
    };

    stage.line(0, "def Xform \"Scene\" (");
    stage.line(1, "kind = \"assembly\"");
    stage.line(0, ")");
    stage.line(0, "{");
    let (floor, walls) = room_meshes(&layout.room);
    stage.line(1, "def Xform \"Room\"");
    stage.line(1, "{");
    stage.line(
        2,
        &format!(
            "custom float imaginarium:ceiling_height_m = {}",
            num(layout.room.ceiling_height)
        ),
    );
    stage.mesh_xform(2, ("Floor", "/Scene/Room/Floor"), "Room_Floor", &floor, &mut textures);
    stage.mesh_xform(2, ("Walls", "/Scene/Room/Walls"), "Room_Walls", &walls, &mut textures);
    stage.line(1, "}");
    camera(&mut stage, 1, layout);

    let objects = ObjectTree {
        layout,
        library,
        tree: SupportTree::of(&layout.objects),
        geometry: &geometry,
    };
    let mut object_names = PrimNames::default();
    for i in objects.tree.children(None) {
        objects.write(&mut stage, &mut object_names, i, 1);
    }
    stage.line(0, "}");

    if !textures.is_empty() {
        let tex_dir = dir.join(TEXTURE_DIR);
        std::fs::create_dir_all(&tex_dir).map_err(|e| PipelineError::Io(format!("{}: {e}", tex_dir.display())))?;
        for t in textures {
            write_atomic(&tex_dir.join(&t.file), &texture_png(t.texture)?)?;
        }
    }
    Ok(write_atomic(path, stage.text.as_bytes())?)
}

/// Where each asset's geometry comes from, by asset id: the USD reference to put on the object.
enum Geometry {
    /// `</Prototypes/...>` inside the stage.
    Prototypes(BTreeMap<String, String>),
    /// `@relative/path/asset.usda@` in the catalog.
    Layers(BTreeMap<String, String>),
}

/// The catalog's USD layer of every asset used, as references relative to the stage's folder.
fn catalog_layers(dir: &Path, layout: &Layout, library: &AssetLibrary) -> Result<BTreeMap<String, String>> {
    let io = |p: &Path, e: std::io::Error| PipelineError::Io(format!("{}: {e}", p.display()));
    let folder = dir.canonicalize().map_err(|e| io(dir, e))?;
    let mut out = BTreeMap::new();
    for o in &layout.objects {
        if out.contains_key(&o.asset_id) {
            continue;
        }
        let layer = library.dir.join(usd_layer_path(&o.asset_id));
        let layer = layer.canonicalize().map_err(|e| {
            PipelineError::Input(format!(
                "{}: {e} (the catalog has no USD layer of asset '{}'; catalogs ingested before USD layers need `imaginarium ingest` again)",
                layer.display(),
                o.asset_id
            ))
        })?;
        let relative = relative_path(&folder, &layer);
        let relative = relative.to_str().filter(|s| !s.contains('@')).ok_or_else(|| {
            PipelineError::Input(format!(
                "{}: a USD asset path cannot hold this path (not UTF-8, or an '@')",
                layer.display()
            ))
        })?;
        out.insert(o.asset_id.clone(), format!("@{relative}@"));
    }
    Ok(out)
}

struct ObjectTree<'a> {
    layout: &'a Layout,
    library: &'a AssetLibrary,
    tree: SupportTree,
    geometry: &'a BTreeMap<String, String>,
}

impl ObjectTree<'_> {
    fn write(&self, stage: &mut UsdText, names: &mut PrimNames, i: usize, depth: usize) {
        let o = &self.layout.objects[i];
        let parent = self.tree.parent[i];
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
        let scale = format!("({}, {}, {})", num(o.scale.x), num(o.scale.y), num(o.scale.z));
        stage.line(depth + 1, &format!("custom float3 imaginarium:scale = {scale}"));
        if let Some(reference) = self.geometry.get(&o.asset_id) {
            stage.line(depth + 1, "def Xform \"Geometry\" (");
            stage.line(depth + 2, &format!("prepend references = {reference}"));
            stage.line(depth + 1, ")");
            stage.line(depth + 1, "{");
            stage.line(depth + 2, &format!("float3 xformOp:scale = {scale}"));
            stage.line(depth + 2, "uniform token[] xformOpOrder = [\"xformOp:scale\"]");
            stage.line(depth + 1, "}");
        }
        for c in self.tree.children(Some(i)) {
            self.write(stage, names, c, depth + 1);
        }
        stage.line(depth, "}");
    }
}

/// The guide camera: USD cameras look down −Z with +Y up, like glTF's; apertures in tenths
/// of a scene unit against a focal length in the same units keep the pinhole's field of view.
fn camera(stage: &mut UsdText, depth: usize, layout: &Layout) {
    let k = layout.camera.intrinsics;
    let pose = layout.camera.pose;
    let m = Mat4::from_rotation_translation(
        pose.rotation * glam::Quat::from_rotation_x(std::f32::consts::PI),
        pose.position,
    );
    // Focal length 10 (mm in USD's convention): apertures scale with the image size.
    let focal = 10.0f32;
    stage.line(depth, "def Camera \"GuideCamera\"");
    stage.line(depth, "{");
    stage.transform(depth + 1, m);
    let lines = [
        ("focalLength", focal),
        ("horizontalAperture", focal * k.width as f32 / k.fx),
        ("verticalAperture", focal * k.height as f32 / k.fy),
        ("horizontalApertureOffset", focal * (k.cx - 0.5 * k.width as f32) / k.fx),
        ("verticalApertureOffset", -focal * (k.cy - 0.5 * k.height as f32) / k.fy),
    ];
    for (name, value) in lines {
        stage.line(depth + 1, &format!("float {name} = {}", num(value)));
    }
    stage.line(depth + 1, "float2 clippingRange = (0.05, 30)");
    stage.line(depth, "}");
}
