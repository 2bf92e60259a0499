//! Getting a device, kept apart from using it so tests and tools can share one.

use super::RenderError;

pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

impl GpuContext {
    /// Opens the first adapter of the backends in `WGPU_BACKEND` (default: Vulkan, then GL),
    /// logging which adapter and backend it got. GL is only asked when Vulkan has no adapter: its
    /// EGL start-up probes for a Wayland display and prints alarming lines on headless machines.
    pub fn new() -> Result<GpuContext, RenderError> {
        let request = |backends: wgpu::Backends| {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                ..Default::default()
            }))
        };
        let adapter = match wgpu::Backends::from_env() {
            Some(chosen) => request(chosen),
            None => request(wgpu::Backends::VULKAN).or_else(|_| request(wgpu::Backends::GL)),
        }
        .map_err(|e| RenderError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        // The renderer reads depth back by copying the depth texture; GL drivers (llvmpipe through
        // GL, when Vulkan is missing) cannot, and wgpu would panic at the first frame.
        let needed = wgpu::DownlevelFlags::DEPTH_TEXTURE_AND_BUFFER_COPIES;
        if !adapter.get_downlevel_capabilities().flags.contains(needed) {
            return Err(RenderError::NoAdapter(format!(
                "{} ({:?}) cannot copy depth textures to buffers",
                info.name, info.backend
            )));
        }
        tracing::debug!(adapter = %info.name, backend = ?info.backend, driver = %info.driver, "graphics adapter");
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("imaginarium"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
        })
    }

    /// A line for logs and provenance: adapter name and backend.
    pub fn describe(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }
}
