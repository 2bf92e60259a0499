//! Writing models and scenes other tools can open.

pub mod glb;
pub mod usd;

pub use glb::{
    ExternalGlb, GlbNode, GlbScene, MeshSource, NodeId, PerspectiveCamera, SceneNode, mesh_to_glb, write_glb,
};
