//! Rendering layouts: the assets of a catalog (loaded and uploaded once each) placed by a layout,
//! with the room's floor and walls, from any camera.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Mat4, Vec3};
use imaginarium_indexer::ingest::read_catalog;
use imaginarium_indexer::library::shapes::MeshBuilder;
use imaginarium_indexer::render::{GpuContext, GpuMesh, RenderedView, Renderer, SceneInstance, ViewCamera};
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::layout::{PlacedObject, Room};
use imaginarium_shared::mesh::Mesh;

use crate::shapes::ShapeCache;
use crate::{PipelineError, Result};

/// Instance ids of the room's surfaces; objects use 1 + their index in the layout.
pub const FLOOR_ID: u32 = 60_000;
pub const WALL_ID: u32 = 60_001;

/// A catalog's assets for drawing and export: the records, and meshes from the shared
/// [`ShapeCache`] (each loaded from disk at most once, whoever asks first).
pub struct AssetLibrary {
    pub dir: PathBuf,
    pub records: Vec<AssetRecord>,
    by_id: HashMap<String, usize>,
    shapes: Arc<ShapeCache>,
    /// Meshes this library has handed out, so [`AssetLibrary::cached`] can lend them by reference.
    meshes: HashMap<String, Arc<Mesh>>,
}

impl AssetLibrary {
    /// The catalog's records with a shape cache of its own.
    pub fn open(dir: &Path) -> Result<AssetLibrary> {
        let records = read_catalog(dir)?;
        let shapes = Arc::new(ShapeCache::new(dir.to_path_buf(), &records));
        Ok(AssetLibrary::with_shapes(dir, records, shapes))
    }

    /// The catalog's records over a shape cache shared with other stages.
    pub fn with_shapes(dir: &Path, records: Vec<AssetRecord>, shapes: Arc<ShapeCache>) -> AssetLibrary {
        let by_id = records
            .iter()
            .enumerate()
            .map(|(i, r)| (r.meta.id.clone(), i))
            .collect();
        AssetLibrary {
            dir: dir.to_path_buf(),
            records,
            by_id,
            shapes,
            meshes: HashMap::new(),
        }
    }

    pub fn record(&self, id: &str) -> Option<&AssetRecord> {
        self.by_id.get(id).map(|&i| &self.records[i])
    }

    /// A mesh already loaded by [`AssetLibrary::mesh`].
    pub fn cached(&self, id: &str) -> Option<&Mesh> {
        self.meshes.get(id).map(|m| &**m)
    }

    /// The asset's canonical mesh, loading it on first use.
    pub fn mesh(&mut self, id: &str) -> Result<&Mesh> {
        if !self.meshes.contains_key(id) {
            if self.record(id).is_none() {
                return Err(PipelineError::Input(format!(
                    "asset '{id}' is not in the library {}",
                    self.dir.display()
                )));
            }
            let mesh = self.shapes.load_mesh(id)?;
            self.meshes.insert(id.to_owned(), mesh);
        }
        Ok(&self.meshes[id])
    }
}

/// World transform of a placed object: translation · rotation · scale on the canonical asset.
pub fn object_transform(o: &PlacedObject) -> Mat4 {
    Mat4::from_scale_rotation_translation(o.scale, o.rotation, o.translation)
}

/// Floor and walls of a room as meshes (walls 8 cm thick, outside the room).
pub fn room_meshes(room: &Room) -> (Mesh, Mesh) {
    let mut floor = MeshBuilder::default();
    let m = floor.material("floor", [0.55, 0.45, 0.36]);
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for w in &room.walls {
        lo = lo.min(w.start.min(w.end));
        hi = hi.max(w.start.max(w.end));
    }
    floor.block(m, Vec3::new(lo.x, lo.y, -0.05), Vec3::new(hi.x, hi.y, 0.0));
    let mut walls = MeshBuilder::default();
    let wm = walls.material("wall", [0.86, 0.84, 0.8]);
    for w in &room.walls {
        let n = w.plane.normal;
        let (a, b) = (w.start - n * 0.08, w.end);
        walls.block(wm, a.min(b).with_z(0.0), a.max(b).with_z(room.ceiling_height));
    }
    (floor.finish(), walls.finish())
}

/// Renders a room and objects from cameras of one size, with instance ids.
pub fn render_layout(
    ctx: &GpuContext,
    renderer: &mut Renderer,
    library: &mut AssetLibrary,
    room: &Room,
    objects: &[PlacedObject],
    cams: &[ViewCamera],
) -> Result<Vec<RenderedView>> {
    let (floor, walls) = room_meshes(room);
    let mut uploaded: HashMap<String, GpuMesh> = HashMap::new();
    for o in objects {
        if !uploaded.contains_key(&o.asset_id) {
            let mesh = library.mesh(&o.asset_id)?;
            uploaded.insert(o.asset_id.clone(), renderer.upload(ctx, mesh));
        }
    }
    let (floor_gpu, walls_gpu) = (renderer.upload(ctx, &floor), renderer.upload(ctx, &walls));
    let mut instances = vec![
        SceneInstance {
            mesh: &floor_gpu,
            transform: Mat4::IDENTITY,
            instance_id: FLOOR_ID,
        },
        SceneInstance {
            mesh: &walls_gpu,
            transform: Mat4::IDENTITY,
            instance_id: WALL_ID,
        },
    ];
    for (i, o) in objects.iter().enumerate() {
        instances.push(SceneInstance {
            mesh: &uploaded[&o.asset_id],
            transform: object_transform(o),
            instance_id: i as u32 + 1,
        });
    }
    Ok(renderer.render(ctx, &instances, cams)?)
}
