//! The one cache of asset shapes over a catalog, shared by reconstruction (surface samples for
//! the depth fit), refinement and physics (meshes, voxel grids, convex parts), validity and the
//! renderer's library.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use glam::Vec3;
use imaginarium_indexer::ingest::load_canonical_mesh;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::surface::SurfaceSamples;
use imaginarium_shared::geometry::voxels::VoxelGrid;
use imaginarium_shared::mesh::Mesh;

use crate::{PipelineError, Result};

/// Convex parts of an asset's mesh: one point set per hull, canonical frame.
pub(crate) type Hulls = Arc<Vec<Vec<Vec3>>>;

/// Canonical meshes and what is derived from them — surface samples (the depth fit), fine voxel
/// grids (validity), convex decompositions (physics) — computed once per asset and shared by every
/// stage and job that needs the real shapes, not the index's proxies. Thread-safe.
pub struct ShapeCache {
    catalog: PathBuf,
    records: HashMap<String, AssetRecord>,
    /// A mesh that failed to load keeps its error, so the next job hears why without a retry.
    meshes: Mutex<HashMap<String, Result<Arc<Mesh>, String>>>,
    pub(crate) hulls: Mutex<HashMap<String, Option<Hulls>>>,
    fine: Mutex<HashMap<String, Option<Arc<VoxelGrid>>>>,
    surfaces: Mutex<HashMap<String, Option<Arc<SurfaceSamples>>>>,
}

/// Surface samples per asset for the depth fit: one per (1.5 cm)², within these bounds.
pub const SURFACE_SAMPLES: (usize, usize) = (3000, 20_000);

/// Voxels along the longest side of the grids the validity measures use (finer than the index's).
pub const FINE_VOXELS: u32 = 40;

impl ShapeCache {
    pub fn new(catalog: PathBuf, records: &[AssetRecord]) -> ShapeCache {
        ShapeCache {
            catalog,
            records: records.iter().map(|r| (r.meta.id.clone(), r.clone())).collect(),
            meshes: Mutex::new(HashMap::new()),
            hulls: Mutex::new(HashMap::new()),
            fine: Mutex::new(HashMap::new()),
            surfaces: Mutex::new(HashMap::new()),
        }
    }

    /// A fine voxel grid of the asset's mesh.
    pub fn fine_grid(&self, id: &str) -> Option<Arc<VoxelGrid>> {
        if let Some(g) = self.fine.lock().ok()?.get(id) {
            return g.clone();
        }
        let grid = self
            .mesh(id)
            .and_then(|m| VoxelGrid::from_mesh(&m, FINE_VOXELS).ok())
            .map(Arc::new);
        self.fine.lock().ok()?.insert(id.to_owned(), grid.clone());
        grid
    }

    /// Even samples of the asset's surface (canonical frame) with their closest-point grid.
    pub fn surface(&self, id: &str) -> Option<Arc<SurfaceSamples>> {
        if let Some(s) = self.surfaces.lock().ok()?.get(id) {
            return s.clone();
        }
        let samples = self
            .mesh(id)
            .and_then(|m| {
                let count =
                    ((m.surface_area() / 0.015f32.powi(2)) as usize).clamp(SURFACE_SAMPLES.0, SURFACE_SAMPLES.1);
                SurfaceSamples::from_mesh(&m, count).ok()
            })
            .map(Arc::new);
        self.surfaces.lock().ok()?.insert(id.to_owned(), samples.clone());
        samples
    }

    /// The asset's canonical mesh, `None` where it is not in the catalog or does not load.
    pub fn mesh(&self, id: &str) -> Option<Arc<Mesh>> {
        self.load_mesh(id).ok()
    }

    /// The asset's canonical mesh, or what stops it loading.
    pub fn load_mesh(&self, id: &str) -> Result<Arc<Mesh>> {
        let mut meshes = self
            .meshes
            .lock()
            .map_err(|_| PipelineError::Other("shape cache poisoned".into()))?;
        meshes
            .entry(id.to_owned())
            .or_insert_with(|| {
                let rec = self
                    .records
                    .get(id)
                    .ok_or_else(|| format!("asset '{id}' is not in the library {}", self.catalog.display()))?;
                load_canonical_mesh(&self.catalog, rec)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(PipelineError::Input)
    }

    /// The catalog record of an asset.
    pub fn record(&self, id: &str) -> Option<&AssetRecord> {
        self.records.get(id)
    }

    /// The catalog folder the meshes come from.
    pub fn catalog(&self) -> &Path {
        &self.catalog
    }
}
