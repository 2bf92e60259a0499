//! The offscreen wgpu renderer: one asset or a whole layout, many cameras per submission.
//!
//! [`GpuContext`] owns the device (lavapipe on these machines, any GPU unchanged); [`Renderer`]
//! owns the pipeline; CPU meshes become [`GpuMesh`]es once and are drawn with per-instance
//! transforms. Every view of a request is a tile of one atlas, so a request is one render pass and
//! one read-back (a caller bounds the atlas by the views it asks for at a time: the index asks 32).
//! Outputs per view: RGB, linear depth in metres, camera-space normals, instance ids.

pub mod budget;
mod context;
mod framing;
mod gpu_mesh;
mod readback;
mod renderer;

pub use context::GpuContext;
pub use framing::Framing;
pub use gpu_mesh::GpuMesh;
pub use renderer::{RenderSettings, RenderedView, Renderer, SceneInstance, ViewCamera};

/// Rendering failures, with what was being done.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "no usable graphics adapter ({0}); on a machine without a GPU install Mesa's lavapipe: apt-get install mesa-vulkan-drivers libvulkan1"
    )]
    NoAdapter(String),
    #[error("cannot open the graphics device: {0}")]
    Device(String),
    #[error("reading rendered images back failed: {0}")]
    Readback(String),
    #[error("invalid render request: {0}")]
    Invalid(String),
}
