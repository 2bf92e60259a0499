//! The offline side of Imaginarium: from an asset library to a searchable index.
//!
//! Data flows `ingest` (read models and metadata, normalise to the canonical frame, write the
//! catalog) → `render` (wgpu, many views per submission) → `features` → `store` (Parquet) and the
//! HNSW index. `library` generates the built-in asset library; `export` writes GLB files.

pub mod ann;
pub mod error;
pub mod export;
pub mod features;
pub mod index;
pub mod ingest;
pub mod library;
pub mod quality;
pub mod render;
pub mod sheet;
pub mod store;

pub use error::{IndexerError, Result};
