//! Interchange JSON for the tools layouts are compared and loaded with:
//!
//! - **sceneState** (`scene_state.json`), the format SceneEval reads to compare layout methods
//!   (Holodeck, LayoutVLM, ATISS, …): architecture elements (walls with their height, the floor
//!   polygon) and objects with a `modelId`, a column-major 4×4 `transform`, and `parentId` /
//!   `parentIndex` for what holds them up. Z up, metres, as the layout.
//! - **3D-FRONT house JSON** (`house_3dfront.json`), the layout of the 3D-FRONT dataset many
//!   layout models train on: `furniture` (one entry per asset), and `scene.room[0].children` (one
//!   per object: `ref`, `pos`, `rot` as x-y-z-w, `scale`) in its +Y-up frame.
//!
//! `modelId` and `jid` name the asset as `imaginarium.<asset_id>` / `<asset_id>`: the catalog's
//! normalised GLB in its canonical frame (+Z up, origin at the bottom centre; for 3D-FRONT that
//! model turned to +Y up like the scene). Each format also carries an `imaginarium` block per
//! object (category, relation) so that reading the file back gives the layout's objects again.

use std::collections::{BTreeMap, HashMap};

use glam::{Mat4, Quat, Vec3};
use imaginarium_shared::layout::{Layout, PlacedObject, Relation};
use serde_json::{Value, json};

use crate::scene::AssetLibrary;
use crate::{PipelineError, Result};

/// The prefix of `modelId` in sceneState files (SceneEval's `<source>.<id>`).
pub const ASSET_SOURCE: &str = "imaginarium";

/// +Z up (the layout's frame) to +Y up (3D-FRONT's): x stays, z becomes y, y becomes −z.
fn z_up_to_y_up() -> Quat {
    Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2)
}

fn bad(what: &str, why: impl std::fmt::Display) -> PipelineError {
    PipelineError::Input(format!("{what}: {why}"))
}

/// The layout as a SceneEval sceneState document.
pub fn scene_state(layout: &Layout) -> Value {
    let index: HashMap<&str, usize> = layout
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| (o.id.as_str(), i))
        .collect();
    let h = layout.room.ceiling_height;
    let mut elements: Vec<Value> = layout
        .room
        .walls
        .iter()
        .enumerate()
        .map(|(k, w)| {
            json!({
                "id": format!("wall|room|{k}"), "roomId": "room", "type": "Wall", "height": h,
                "points": [w.start.with_z(0.0).to_array(), w.end.with_z(0.0).to_array()], "holes": [],
            })
        })
        .collect();
    elements.push(json!({
        "id": "room|floor", "roomId": "room", "type": "Floor",
        "points": layout.room.walls.iter().map(|w| w.start.with_z(0.0).to_array()).collect::<Vec<_>>(),
    }));
    let objects: Vec<Value> = layout
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let m = Mat4::from_scale_rotation_translation(o.scale, o.rotation, o.translation);
            let parent_index = o.parent.as_deref().and_then(|p| index.get(p));
            json!({
                "index": i,
                "id": o.id,
                "modelId": format!("{ASSET_SOURCE}.{}", o.asset_id),
                "parentId": o.parent,
                "parentIndex": parent_index,
                "transform": {
                    "rows": 4, "cols": 4, "data": m.to_cols_array(),
                    "rotation": [o.rotation.x, o.rotation.y, o.rotation.z, o.rotation.w],
                    "translation": o.translation.to_array(), "scale": o.scale.to_array(),
                },
                "imaginarium": { "category": o.category, "relation": o.relation, "subspace": o.subspace },
            })
        })
        .collect();
    json!({
        "format": "sceneState",
        "scene": {
            "version": "scene@1.0.2",
            "id": layout.provenance.job_id,
            "up": [0, 0, 1],
            "front": [0, 1, 0],
            "unit": 1.0,
            "assetSource": [ASSET_SOURCE],
            "arch": { "version": "arch@1.0.2", "up": [0, 0, 1], "front": [0, 1, 0], "elements": elements },
            "object": objects,
        },
    })
}

/// The objects of a sceneState document (what [`scene_state`] wrote, or another tool's file:
/// objects without an `imaginarium` block get the category `unknown` and a relation from
/// whether they have a parent).
pub fn objects_from_scene_state(doc: &Value) -> Result<Vec<PlacedObject>> {
    if doc.get("format").and_then(Value::as_str) != Some("sceneState") {
        return Err(bad("sceneState", "'format' is not \"sceneState\""));
    }
    let objects = doc
        .pointer("/scene/object")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("sceneState", "no scene.object list"))?;
    objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let what = format!("sceneState object {i}");
            let model = o
                .get("modelId")
                .and_then(Value::as_str)
                .ok_or_else(|| bad(&what, "no modelId"))?;
            let asset_id = model.split_once('.').map_or(model, |(_, id)| id).to_owned();
            let data = o
                .pointer("/transform/data")
                .and_then(Value::as_array)
                .filter(|d| d.len() == 16)
                .ok_or_else(|| bad(&what, "transform.data is not 16 numbers"))?;
            let mut m = [0f32; 16];
            for (k, v) in data.iter().enumerate() {
                m[k] = v
                    .as_f64()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(&what, "transform.data has a non-number"))? as f32;
            }
            let (scale, rotation, translation) = Mat4::from_cols_array(&m).to_scale_rotation_translation();
            let id = o
                .get("id")
                .and_then(Value::as_str)
                .map_or_else(|| format!("obj_{i}"), str::to_owned);
            let parent = o.get("parentId").and_then(Value::as_str).map(str::to_owned);
            let extra = o.get("imaginarium");
            Ok(PlacedObject {
                id,
                asset_id,
                category: extra
                    .and_then(|e| e.get("category"))
                    .and_then(Value::as_str)
                    .unwrap_or("unknown")
                    .to_owned(),
                rotation,
                translation,
                scale,
                relation: relation_of(extra, parent.is_some(), &what)?,
                subspace: extra
                    .and_then(|e| e.get("subspace"))
                    .and_then(Value::as_str)
                    .map(str::to_owned),
                parent,
            })
        })
        .collect()
}

fn relation_of(extra: Option<&Value>, has_parent: bool, what: &str) -> Result<Relation> {
    match extra.and_then(|e| e.get("relation")) {
        Some(r) => serde_json::from_value(r.clone()).map_err(|e| bad(what, format!("relation: {e}"))),
        None if has_parent => Ok(Relation::On),
        None => Ok(Relation::Floor),
    }
}

/// The layout as a 3D-FRONT house document (one room holding every object).
pub fn front_house(layout: &Layout, library: &AssetLibrary) -> Value {
    let c = z_up_to_y_up();
    let mut furniture: BTreeMap<&str, Value> = BTreeMap::new();
    for o in &layout.objects {
        furniture.entry(o.asset_id.as_str()).or_insert_with(|| {
            let record = library.record(&o.asset_id);
            let extent = record.map_or([0.0; 3], |r| r.extent_m);
            json!({
                "uid": o.asset_id, "jid": o.asset_id,
                "title": record.map(|r| r.meta.caption.as_str()).unwrap_or_default(),
                "category": o.category,
                // Size in the +Y-up model frame: width, height, depth.
                "size": [extent[0], extent[2], extent[1]],
                "sourceCategoryId": record.map(|r| r.meta.retrieval_class.as_str()).unwrap_or_default(),
                "license": record.map(|r| r.meta.license.as_str()).unwrap_or_default(),
            })
        });
    }
    let children: Vec<Value> = layout
        .objects
        .iter()
        .map(|o| {
            let rot = c * o.rotation * c.inverse();
            json!({
                "ref": o.asset_id,
                "instanceid": o.id,
                "pos": (c * o.translation).to_array(),
                "rot": [rot.x, rot.y, rot.z, rot.w],
                "scale": [o.scale.x, o.scale.z, o.scale.y],
                "imaginarium": { "category": o.category, "relation": o.relation, "parent": o.parent, "subspace": o.subspace },
            })
        })
        .collect();
    let floor: Vec<[f32; 3]> = layout
        .room
        .walls
        .iter()
        .map(|w| (c * w.start.with_z(0.0)).to_array())
        .collect();
    json!({
        "uid": layout.provenance.job_id,
        "jobid": layout.provenance.job_id,
        "version": "imaginarium-3dfront@1",
        "furniture": furniture.into_values().collect::<Vec<_>>(),
        "mesh": [],
        "scene": {
            "room": [{
                "type": "Room",
                "instanceid": "room",
                "size": layout.room.ceiling_height,
                "pos": [0.0, 0.0, 0.0], "rot": [0.0, 0.0, 0.0, 1.0], "scale": [1.0, 1.0, 1.0],
                "floor": floor,
                "children": children,
            }],
        },
    })
}

/// The objects of a 3D-FRONT house document, back in the +Z-up frame.
pub fn objects_from_front_house(doc: &Value) -> Result<Vec<PlacedObject>> {
    let c = z_up_to_y_up();
    let rooms = doc
        .pointer("/scene/room")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("3D-FRONT house", "no scene.room list"))?;
    let categories: HashMap<&str, &str> = doc
        .get("furniture")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|f| Some((f.get("uid")?.as_str()?, f.get("category")?.as_str()?)))
        .collect();
    let mut out = Vec::new();
    for room in rooms {
        for (i, child) in room
            .get("children")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .enumerate()
        {
            let what = format!("3D-FRONT child {i}");
            let floats = |key: &str, n: usize| -> Result<Vec<f32>> {
                let v = child
                    .get(key)
                    .and_then(Value::as_array)
                    .filter(|a| a.len() == n)
                    .ok_or_else(|| bad(&what, format!("'{key}' is not {n} numbers")))?;
                v.iter()
                    .map(|x| x.as_f64().filter(|x| x.is_finite()).map(|x| x as f32))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| bad(&what, format!("'{key}' has a non-number")))
            };
            let asset_id = child
                .get("ref")
                .and_then(Value::as_str)
                .ok_or_else(|| bad(&what, "no ref"))?
                .to_owned();
            let (pos, rot, scale) = (floats("pos", 3)?, floats("rot", 4)?, floats("scale", 3)?);
            let rot = Quat::from_xyzw(rot[0], rot[1], rot[2], rot[3]).normalize();
            let extra = child.get("imaginarium");
            let parent = extra
                .and_then(|e| e.get("parent"))
                .and_then(Value::as_str)
                .map(str::to_owned);
            out.push(PlacedObject {
                id: child
                    .get("instanceid")
                    .and_then(Value::as_str)
                    .map_or_else(|| format!("obj_{i}"), str::to_owned),
                category: extra
                    .and_then(|e| e.get("category"))
                    .and_then(Value::as_str)
                    .or_else(|| categories.get(asset_id.as_str()).copied())
                    .unwrap_or("unknown")
                    .to_owned(),
                asset_id,
                rotation: c.inverse() * rot * c,
                translation: c.inverse() * Vec3::new(pos[0], pos[1], pos[2]),
                scale: Vec3::new(scale[0], scale[2], scale[1]),
                relation: relation_of(extra, parent.is_some(), &what)?,
                subspace: extra
                    .and_then(|e| e.get("subspace"))
                    .and_then(Value::as_str)
                    .map(str::to_owned),
                parent,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_change_is_gltfs() {
        // +Z up becomes +Y up, +Y (into the room) becomes −Z.
        assert!((z_up_to_y_up() * Vec3::Z).abs_diff_eq(Vec3::Y, 1e-6));
        assert!((z_up_to_y_up() * Vec3::Y).abs_diff_eq(Vec3::NEG_Z, 1e-6));
    }

    #[test]
    fn foreign_files_are_refused_by_what_is_wrong() {
        let e = objects_from_scene_state(&json!({ "format": "x" }))
            .unwrap_err()
            .to_string();
        assert!(e.contains("format"), "{e}");
        let doc = json!({ "format": "sceneState", "scene": { "object": [{ "modelId": "a.b", "transform": { "data": [1, 2] } }] } });
        let e = objects_from_scene_state(&doc).unwrap_err().to_string();
        assert!(e.contains("16 numbers"), "{e}");
        let doc = json!({ "scene": { "room": [{ "children": [{ "ref": "x", "pos": [0, 0], "rot": [0, 0, 0, 1], "scale": [1, 1, 1] }] }] } });
        let e = objects_from_front_house(&doc).unwrap_err().to_string();
        assert!(e.contains("'pos' is not 3 numbers"), "{e}");
    }

    #[test]
    fn a_plain_scene_state_object_reads_with_defaults() {
        // SceneEval's own template object: a 90° turn about z, at (2.98, 2.7, 0.3).
        let doc = json!({ "format": "sceneState", "scene": { "object": [{
            "index": 0, "modelId": "objaverse.ca19",
            "transform": { "data": [0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 2.98, 2.7, 0.3, 1.0] },
        }] } });
        let o = &objects_from_scene_state(&doc).unwrap()[0];
        assert_eq!(o.asset_id, "ca19");
        assert_eq!(o.relation, Relation::Floor);
        assert!(o.translation.abs_diff_eq(Vec3::new(2.98, 2.7, 0.3), 1e-6));
        assert!((o.rotation * Vec3::X).abs_diff_eq(Vec3::NEG_Y, 1e-6));
    }
}
