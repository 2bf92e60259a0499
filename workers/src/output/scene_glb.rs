//! `scene.glb` as an interchange file: the room, the guide camera and every placed asset in a node
//! tree that follows the support tree (a vase is a child of its table), with the layout's metadata
//! as glTF `extras` on every node and on the scene, and the assets' own PBR materials.
//!
//! Each object is two nodes: a rigid one (translation and rotation relative to its support's rigid
//! node) carrying the metadata, and under it the mesh with the object's scale. glTF asks node
//! transforms to be free of shear, which a child of a non-uniformly scaled parent would not be.

use std::collections::{BTreeMap, HashMap};
use std::path::{Component, Path, PathBuf};

use glam::{Mat4, Quat};
use imaginarium_indexer::export::{ExternalGlb, GlbScene, MeshSource, NodeId, PerspectiveCamera, SceneNode};
use imaginarium_shared::layout::{CameraRecord, Layout, PlacedObject};
use imaginarium_shared::mesh::Mesh;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::support_tree::SupportTree;
use crate::scene::{AssetLibrary, room_meshes};
use crate::{PipelineError, Result};

/// How `scene.glb` holds the asset meshes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum MeshStorage {
    /// A copy of every asset used, in the file: it opens anywhere on its own.
    #[default]
    Embedded,
    /// References (relative URIs) to the catalog's normalised GLBs: small files that need the
    /// catalog beside them at the same relative place.
    External,
}

crate::names::named_enum!(MeshStorage, "a mesh storage", [Embedded => "embedded", External => "external"]);

/// What a scene file records beyond its layout.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SceneContext {
    pub meshes: MeshStorage,
    /// The prompt the guide was made from, where there was one.
    pub prompt: Option<String>,
}

/// Near and far planes of the exported guide camera, as the renderer uses them.
const CAMERA_NEAR_M: f32 = 0.05;
const CAMERA_FAR_M: f32 = 30.0;

/// The layout as a GLB file to be written at `path` (external mesh URIs are relative to its folder).
pub fn scene_glb(path: &Path, layout: &Layout, library: &mut AssetLibrary, context: &SceneContext) -> Result<Vec<u8>> {
    let external = match context.meshes {
        MeshStorage::Embedded => {
            for o in &layout.objects {
                library.mesh(&o.asset_id)?;
            }
            HashMap::new()
        }
        MeshStorage::External => external_meshes(path, layout, library)?,
    };
    let (floor, walls) = room_meshes(&layout.room);
    let mut scene = GlbScene::new();
    scene.set_extras(scene_extras(layout, context));
    let room = scene.add(
        None,
        SceneNode::new("room").with_extras(json!({ "ceiling_height_m": layout.room.ceiling_height })),
    );
    scene.add(
        Some(room),
        SceneNode::new("floor").with_mesh(MeshSource::Embedded(&floor)),
    );
    scene.add(
        Some(room),
        SceneNode::new("walls").with_mesh(MeshSource::Embedded(&walls)),
    );
    scene.add(None, camera_node(&layout.camera));

    let walls_of = layout.scene_graph.wall_of();
    let library = &*library;
    let tree = SupportTree::of(&layout.objects);
    let mut placed: Vec<Option<NodeId>> = vec![None; layout.objects.len()];
    for &i in &tree.order {
        let o = &layout.objects[i];
        let parent = tree.parent[i];
        let parent_frame = parent.map_or(Mat4::IDENTITY, |p| rigid(&layout.objects[p]));
        let node = SceneNode::new(o.id.clone())
            .with_transform(parent_frame.inverse() * rigid(o))
            .with_extras(object_extras(o, library, walls_of.get(&o.id).copied()));
        let id = scene.add(parent.and_then(|p| placed[p]), node);
        let mesh = match external.get(o.asset_id.as_str()) {
            Some(glb) => MeshSource::External(glb),
            None => MeshSource::Embedded(loaded(library, &o.asset_id)?),
        };
        let mut mesh_node = SceneNode::new(format!("{} ({})", o.id, o.asset_id)).with_mesh(mesh);
        mesh_node.scale = o.scale;
        scene.add(Some(id), mesh_node);
        placed[i] = Some(id);
    }
    Ok(scene.to_glb()?)
}

fn loaded<'a>(library: &'a AssetLibrary, asset: &str) -> Result<&'a Mesh> {
    library
        .cached(asset)
        .ok_or_else(|| PipelineError::Other(format!("asset {asset} not loaded")))
}

/// The object's frame without its scale: where its children stand.
pub(crate) fn rigid(o: &PlacedObject) -> Mat4 {
    Mat4::from_rotation_translation(o.rotation, o.translation)
}

fn object_extras(o: &PlacedObject, library: &AssetLibrary, wall: Option<usize>) -> Value {
    let meta = library.record(&o.asset_id).map(|r| &r.meta);
    let mut extras = json!({
        "object_id": o.id,
        "asset_id": o.asset_id,
        "category": o.category,
        "retrieval_class": meta.map(|m| m.retrieval_class.as_str()),
        "relation": o.relation,
        "parent": o.parent,
        "scale": o.scale.to_array(),
        "license": meta.map(|m| m.license.as_str()),
        "source": meta.map(|m| m.source.as_str()),
        "author": meta.map(|m| m.author.as_str()),
    });
    if let Some(w) = wall {
        extras["wall"] = json!(w);
    }
    if let Some(s) = &o.subspace {
        extras["subspace"] = json!(s);
    }
    extras
}

fn scene_extras(layout: &Layout, context: &SceneContext) -> Value {
    let p = &layout.provenance;
    let mut extras = json!({
        "generator": "imaginarium",
        "layout_version": layout.version,
        "job_id": p.job_id,
        "seed": p.seed,
        "guide_hash": p.guide_hash,
        "versions": p.versions,
        "backends": p.backends,
        "units": "metres",
        "up": "+Z in the frame under the z_up_to_y_up node (the layout's frame); +Y in glTF's",
        "objects": layout.objects.len(),
        "support_tree": layout.objects.iter().map(|o| (o.id.as_str(), o.parent.as_deref())).collect::<BTreeMap<_, _>>(),
    });
    if let Some(prompt) = &context.prompt {
        extras["prompt"] = json!(prompt);
    }
    extras
}

/// The guide camera as a glTF camera: field of view and aspect from the intrinsics, the pose turned
/// from OpenCV axes (+Z forward, +Y down) to glTF's (−Z forward, +Y up). A principal point off the
/// image centre has no glTF equivalent; the intrinsics themselves are in `extras`.
fn camera_node(camera: &CameraRecord) -> SceneNode<'static> {
    let k = camera.intrinsics;
    let (w, h) = (k.width as f32, k.height as f32);
    let mut node = SceneNode::new("guide_camera").with_extras(json!({
        "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height,
    }));
    node.translation = camera.pose.position;
    node.rotation = camera.pose.rotation * Quat::from_rotation_x(std::f32::consts::PI);
    node.camera = Some(PerspectiveCamera {
        yfov: 2.0 * (h / (2.0 * k.fy)).atan(),
        aspect_ratio: (w * k.fy) / (h * k.fx),
        znear: CAMERA_NEAR_M,
        zfar: CAMERA_FAR_M,
    });
    node
}

/// The catalog's normalised GLB of every asset used, read once each, by asset id.
fn external_meshes(path: &Path, layout: &Layout, library: &AssetLibrary) -> Result<HashMap<String, ExternalGlb>> {
    let io = |p: &Path, e: std::io::Error| PipelineError::Io(format!("{}: {e}", p.display()));
    let folder = path.parent().unwrap_or(Path::new("."));
    let folder = folder.canonicalize().map_err(|e| io(folder, e))?;
    let mut out = HashMap::new();
    for o in &layout.objects {
        if out.contains_key(&o.asset_id) {
            continue;
        }
        let record = library.record(&o.asset_id).ok_or_else(|| {
            PipelineError::Input(format!(
                "asset '{}' is not in the library {}",
                o.asset_id,
                library.dir.display()
            ))
        })?;
        let file = library.dir.join(&record.mesh_path);
        let file = file.canonicalize().map_err(|e| io(&file, e))?;
        let bytes = std::fs::read(&file).map_err(|e| io(&file, e))?;
        let uri = uri_of(&relative_path(&folder, &file));
        out.insert(o.asset_id.clone(), ExternalGlb::parse(uri, &bytes)?);
    }
    Ok(out)
}

/// `to` relative to the folder `from` (both absolute and free of `..`).
pub(crate) fn relative_path(from: &Path, to: &Path) -> PathBuf {
    let (from, to): (Vec<Component>, Vec<Component>) = (from.components().collect(), to.components().collect());
    let common = from.iter().zip(&to).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for _ in common..from.len() {
        out.push("..");
    }
    for c in &to[common..] {
        out.push(c);
    }
    out
}

/// A relative path as a URI reference: `/` separators, reserved and non-ASCII bytes percent-encoded.
fn uri_of(path: &Path) -> String {
    let mut out = String::new();
    for (k, part) in path.iter().enumerate() {
        if k > 0 {
            out.push('/');
        }
        for &b in part.as_encoded_bytes() {
            if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
                out.push(b as char);
            } else {
                out.push_str(&format!("%{b:02X}"));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use imaginarium_shared::geometry::{CameraPose, Intrinsics};

    use super::*;

    #[test]
    fn camera_follows_the_intrinsics_and_looks_where_the_guide_camera_looks() {
        let camera = CameraRecord {
            intrinsics: Intrinsics {
                fx: 400.0,
                fy: 400.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
            },
            pose: CameraPose::look_at(Vec3::new(0.0, -3.0, 1.5), Vec3::new(0.0, 0.0, 1.5)),
        };
        let node = camera_node(&camera);
        let c = node.camera.unwrap();
        // tan(yfov / 2) = 240 / 400.
        assert!((c.yfov - 2.0 * 0.6f32.atan()).abs() < 1e-6);
        assert!((c.aspect_ratio - 640.0 / 480.0).abs() < 1e-6);
        // glTF cameras look down their −Z with +Y up: here along +Y of the world, +Z up.
        assert!((node.rotation * Vec3::NEG_Z).abs_diff_eq(Vec3::Y, 1e-5));
        assert!((node.rotation * Vec3::Y).abs_diff_eq(Vec3::Z, 1e-5));
    }

    #[test]
    fn relative_uris_climb_out_of_the_scene_folder_and_escape_odd_bytes() {
        let rel = relative_path(
            Path::new("/data/set/scenes/job 1"),
            Path::new("/data/catalog/assets/bed_01.glb"),
        );
        assert_eq!(rel, PathBuf::from("../../../catalog/assets/bed_01.glb"));
        assert_eq!(uri_of(Path::new("../my catalog/é.glb")), "../my%20catalog/%C3%A9.glb");
    }
}
