//! The generation side of Imaginarium: from a guide (a procedural scene or a user's image) to a
//! layout of library assets.
//!
//! Stages, one module each, with typed outputs so any stage can be run, timed or replayed alone:
//! `guide` (an [`guide::Observation`]: image, K, depth, masks, labels — nothing else reaches the
//! pipeline) → `analysis` (points, boxes, planes, scene graph) → `reconstruct` (retrieval, rotation,
//! translation, scale) → `refine` → `output` (layout.json, scene.glb, pictures). `scene` renders
//! layouts; `shapes` is the one cache of asset meshes and what is derived from them. The map of the
//! whole repository is docs/ARCHITECTURE.md.

mod names;

pub mod analysis;
pub mod config;
pub mod dataset;
pub mod error;
pub mod evaluate;
pub mod files;
pub mod guide;
pub mod metrics;
pub mod output;
pub mod pipeline;
pub mod queue;
pub mod reconstruct;
pub mod refine;
pub mod roots;
pub mod runner;
pub mod scene;
pub mod shapes;
pub mod validity;

pub use error::{PipelineError, Result};
