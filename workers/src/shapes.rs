//! The one cache of asset shapes over a catalog, shared by reconstruction (surface samples for
//! the depth fit), refinement and physics (meshes, voxel grids, convex parts), validity and the
//! renderer's library.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use glam::Vec3;
use imaginarium_indexer::ingest::load_canonical_mesh;
use imaginarium_shared::asset::AssetRecord;
use imaginarium_shared::geometry::surface::SurfaceSamples;
use imaginarium_shared::geometry::voxels::VoxelGrid;
use imaginarium_shared::mesh::Mesh;

use crate::{PipelineError, Result};

/// Convex parts of an asset's mesh: one point set per hull, canonical frame.
pub(crate) type Hulls = Arc<Vec<Vec<Vec3>>>;

/// What is derived from one asset's mesh, built once per asset: the map only hands out each
/// asset's cell, and the first thread to find a cell empty builds it while any other that asks for
/// the same asset waits on that cell (objects of a scene are placed in parallel, and repeated
/// objects share their assets).
pub(crate) type Derived<T> = Mutex<HashMap<String, Arc<OnceLock<Option<T>>>>>;

/// The asset's entry of `derived`, built by `build` if no thread has built it yet; `None` where it
/// cannot be built (or the cache is poisoned).
pub(crate) fn derived<T: Clone>(derived: &Derived<T>, id: &str, build: impl FnOnce() -> Option<T>) -> Option<T> {
    let cell = derived.lock().ok()?.entry(id.to_owned()).or_default().clone();
    cell.get_or_init(build).clone()
}

/// Canonical meshes and what is derived from them — surface samples (the depth fit), fine voxel
/// grids (validity), convex decompositions (physics) — computed once per asset and shared by every
/// stage and job that needs the real shapes, not the index's proxies. Thread-safe.
pub struct ShapeCache {
    catalog: PathBuf,
    records: HashMap<String, AssetRecord>,
    /// A mesh that failed to load keeps its error, so the next job hears why without a retry.
    meshes: Mutex<HashMap<String, Result<Arc<Mesh>, String>>>,
    pub(crate) hulls: Derived<Hulls>,
    fine: Derived<Arc<VoxelGrid>>,
    surfaces: Derived<Arc<SurfaceSamples>>,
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
        derived(&self.fine, id, || {
            self.mesh(id)
                .and_then(|m| VoxelGrid::from_mesh(&m, FINE_VOXELS).ok())
                .map(Arc::new)
        })
    }

    /// Even samples of the asset's surface (canonical frame) with their closest-point grid.
    pub fn surface(&self, id: &str) -> Option<Arc<SurfaceSamples>> {
        derived(&self.surfaces, id, || {
            self.mesh(id)
                .and_then(|m| {
                    let count =
                        ((m.surface_area() / 0.015f32.powi(2)) as usize).clamp(SURFACE_SAMPLES.0, SURFACE_SAMPLES.1);
                    SurfaceSamples::from_mesh(&m, count).ok()
                })
                .map(Arc::new)
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Barrier;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn threads_asking_for_one_asset_together_build_it_once() {
        let cache: Derived<Arc<usize>> = Mutex::new(HashMap::new());
        let builds = AtomicUsize::new(0);
        let start = Barrier::new(4);
        let got: Vec<Option<Arc<usize>>> = std::thread::scope(|s| {
            let askers: Vec<_> = (0..4)
                .map(|_| {
                    s.spawn(|| {
                        start.wait();
                        derived(&cache, "chair_01", || {
                            builds.fetch_add(1, Ordering::SeqCst);
                            // Long enough that the other threads ask while it builds.
                            std::thread::sleep(std::time::Duration::from_millis(50));
                            Some(Arc::new(7))
                        })
                    })
                })
                .collect();
            askers.into_iter().map(|a| a.join().unwrap()).collect()
        });
        assert_eq!(builds.load(Ordering::SeqCst), 1);
        let first = got[0].clone().expect("built");
        assert!(got.iter().all(|g| g.as_ref().is_some_and(|g| Arc::ptr_eq(g, &first))));
        // What cannot be built stays unbuilt, and is not tried again.
        assert_eq!(derived(&cache, "missing", || None::<Arc<usize>>), None);
        assert_eq!(derived(&cache, "missing", || Some(Arc::new(1))), None);
    }
}
