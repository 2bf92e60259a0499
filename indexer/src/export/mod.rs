//! Writing models and scenes other tools can open.

pub mod glb;

pub use glb::{GlbNode, mesh_to_glb, write_glb};
