//! The pipeline and the atlas pass: every camera of a request is one tile of shared targets.

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3, Vec4};
use imaginarium_shared::geometry::{CameraPose, Intrinsics};
use imaginarium_shared::mesh::{Mesh, Texture};

use super::RenderError;
use super::context::GpuContext;
use super::gpu_mesh::{GpuMesh, Vertex, upload_texture};
use super::readback::{Readback, read_mapped};

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const ID_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Uniform blocks are bound at dynamic offsets of this stride (wgpu's minimum alignment).
const UNIFORM_STRIDE: u64 = 256;

/// Settings that are the same for every view of one request.
#[derive(Debug, Clone, Copy)]
pub struct RenderSettings {
    /// Background colour, linear RGB.
    pub background: [f32; 3],
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            background: [1.0, 1.0, 1.0],
        }
    }
}

/// One camera: OpenCV intrinsics and pose, with clip distances in metres.
#[derive(Debug, Clone, Copy)]
pub struct ViewCamera {
    pub intrinsics: Intrinsics,
    pub pose: CameraPose,
    pub near: f32,
    pub far: f32,
}

impl ViewCamera {
    /// World → clip for wgpu (NDC y up, depth 0..1) from OpenCV intrinsics (pixel y down).
    fn view_proj(&self) -> (Mat4, Mat4) {
        let k = &self.intrinsics;
        let (w, h) = (k.width as f32, k.height as f32);
        let (n, f) = (self.near, self.far);
        let proj = Mat4::from_cols(
            Vec4::new(2.0 * k.fx / w, 0.0, 0.0, 0.0),
            Vec4::new(0.0, -2.0 * k.fy / h, 0.0, 0.0),
            Vec4::new(2.0 * k.cx / w - 1.0, 1.0 - 2.0 * k.cy / h, f / (f - n), 1.0),
            Vec4::new(0.0, 0.0, -f * n / (f - n), 0.0),
        );
        let view = Mat4::from_quat(self.pose.rotation.inverse()) * Mat4::from_translation(-self.pose.position);
        (proj * view, view)
    }

    /// Metres along the optical axis from a depth-buffer value; 0 for the background.
    fn linear_depth(&self, d: f32) -> f32 {
        if d >= 1.0 {
            0.0
        } else {
            self.far * self.near / (self.far - d * (self.far - self.near))
        }
    }
}

/// A mesh placed in the scene; `instance_id` (≥ 1) is written to the id map, 0 is background.
pub struct SceneInstance<'a> {
    pub mesh: &'a GpuMesh,
    pub transform: Mat4,
    pub instance_id: u32,
}

/// What one camera saw.
#[derive(Debug, Clone)]
pub struct RenderedView {
    pub width: u32,
    pub height: u32,
    /// sRGB RGBA8, row-major from the top.
    pub rgba: Vec<u8>,
    /// Linear depth along the optical axis in metres; 0 where nothing was drawn.
    pub depth: Vec<f32>,
    /// Camera-space unit normals (OpenCV axes) encoded as `n · 0.5 + 0.5` in RGBA8.
    pub normal: Vec<u8>,
    /// Instance id per pixel; 0 where nothing was drawn.
    pub instance: Vec<u32>,
}

impl RenderedView {
    pub fn normal_at(&self, i: usize) -> Vec3 {
        let n = &self.normal[4 * i..4 * i + 3];
        Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32) / 127.5 - Vec3::ONE
    }

    pub fn rgb_image(&self) -> image::RgbImage {
        let rgb: Vec<u8> = self.rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        image::RgbImage::from_raw(self.width, self.height, rgb)
            .unwrap_or_else(|| image::RgbImage::new(self.width, self.height))
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct CameraUniform {
    view_proj: [[f32; 4]; 4],
    view: [[f32; 4]; 4],
    light: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ObjectUniform {
    model: [[f32; 4]; 4],
    normal: [[f32; 4]; 4],
    id: [u32; 4],
}

/// One set of render targets with the buffers they are read back into.
struct Targets {
    width: u32,
    height: u32,
    color: Target,
    normal: Target,
    depth: Target,
    /// Only passes of several instances draw ids; made the first time one does.
    id: Option<Target>,
}

/// A render target and the mappable buffer it is copied into.
struct Target {
    texture: wgpu::Texture,
    readback: Readback,
}

impl Target {
    fn new(device: &wgpu::Device, label: &str, width: u32, height: u32, format: wgpu::TextureFormat) -> Target {
        let texture = target(device, label, width, height, format);
        let readback = Readback::for_texture(device, &texture, 4);
        Target { texture, readback }
    }
}

/// Render targets are used in turn: while one pass is read back, the next is drawn in the other.
const TARGET_SETS: usize = 2;

/// A pass submitted and not yet read back.
struct Submitted<'c> {
    slot: usize,
    cameras: &'c [ViewCamera],
    grid: AtlasGrid,
    ids: IdSource,
    index: wgpu::SubmissionIndex,
}

/// Where a pass's instance ids come from.
#[derive(Debug, Clone, Copy)]
enum IdSource {
    /// The id target (several instances).
    Target,
    /// One instance: its id wherever the depth buffer was written, 0 elsewhere.
    Single(u32),
}

/// One pipeline per kind of draw: with the id target or without (a pass of one instance), and
/// sampling the material's texture or not (an untextured material). Same vertex stage, same output.
struct Pipelines {
    ids_textured: wgpu::RenderPipeline,
    ids_plain: wgpu::RenderPipeline,
    single_textured: wgpu::RenderPipeline,
    single_plain: wgpu::RenderPipeline,
}

impl Pipelines {
    fn get(&self, ids: IdSource, textured: bool) -> &wgpu::RenderPipeline {
        match (ids, textured) {
            (IdSource::Target, true) => &self.ids_textured,
            (IdSource::Target, false) => &self.ids_plain,
            (IdSource::Single(_), true) => &self.single_textured,
            (IdSource::Single(_), false) => &self.single_plain,
        }
    }
}

pub struct Renderer {
    pipelines: Pipelines,
    camera_layout: wgpu::BindGroupLayout,
    object_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    white: wgpu::TextureView,
    targets: [Option<Targets>; TARGET_SETS],
    max_side: u32,
    pub settings: RenderSettings,
}

fn uniform_layout(device: &wgpu::Device, label: &str, size: u64) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(size),
            },
            count: None,
        }],
    })
}

fn target(device: &wgpu::Device, label: &str, width: u32, height: u32, format: wgpu::TextureFormat) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    })
}

fn mat(m: Mat4) -> [[f32; 4]; 4] {
    m.to_cols_array_2d()
}

impl Renderer {
    pub fn new(ctx: &GpuContext) -> Renderer {
        let device = &ctx.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("imaginarium shader"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let camera_layout = uniform_layout(device, "camera", std::mem::size_of::<CameraUniform>() as u64);
        let object_layout = uniform_layout(device, "object", std::mem::size_of::<ObjectUniform>() as u64);
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("imaginarium"),
            bind_group_layouts: &[Some(&camera_layout), Some(&object_layout), Some(&material_layout)],
            immediate_size: 0,
        });
        let vertex_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
        };
        let pipeline_with = |entry_point: &str, targets: &[Option<wgpu::ColorTargetState>]| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("imaginarium"),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout.clone())],
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(entry_point),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let with_ids = [
            Some(COLOR_FORMAT.into()),
            Some(NORMAL_FORMAT.into()),
            Some(ID_FORMAT.into()),
        ];
        let single = [Some(COLOR_FORMAT.into()), Some(NORMAL_FORMAT.into())];
        let pipelines = Pipelines {
            ids_textured: pipeline_with("fs_main", &with_ids),
            ids_plain: pipeline_with("fs_main_plain", &with_ids),
            single_textured: pipeline_with("fs_single", &single),
            single_plain: pipeline_with("fs_single_plain", &single),
        };
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        // Materials without a texture sample this, so one shader serves both.
        let white = upload_texture(
            device,
            &ctx.queue,
            &Texture {
                width: 1,
                height: 1,
                rgba: vec![255; 4],
            },
        );
        Renderer {
            pipelines,
            camera_layout,
            object_layout,
            material_layout,
            sampler,
            white,
            targets: [None, None],
            max_side: ctx.limits.max_texture_dimension_2d.min(8192),
            settings: RenderSettings::default(),
        }
    }

    /// Uploads a CPU mesh once; draw it any number of times.
    pub fn upload(&self, ctx: &GpuContext, mesh: &Mesh) -> GpuMesh {
        GpuMesh::upload(
            &ctx.device,
            &ctx.queue,
            &self.material_layout,
            &self.sampler,
            &self.white,
            mesh,
        )
    }

    /// Targets of at least `width × height` in `slot`: ones as large or larger are kept (a pass
    /// draws into their corner), so passes of a few sizes share one set; the id target only when
    /// `ids` asks for it.
    fn ensure_targets(&mut self, device: &wgpu::Device, slot: usize, width: u32, height: u32, ids: IdSource) {
        let fits = self.targets[slot]
            .as_ref()
            .is_some_and(|t| t.width >= width && t.height >= height);
        if !fits {
            self.targets[slot] = Some(Targets {
                width,
                height,
                color: Target::new(device, "color", width, height, COLOR_FORMAT),
                normal: Target::new(device, "normal", width, height, NORMAL_FORMAT),
                depth: Target::new(device, "depth", width, height, DEPTH_FORMAT),
                id: None,
            });
        }
        if let Some(targets) = self.targets[slot].as_mut()
            && matches!(ids, IdSource::Target)
            && targets.id.is_none()
        {
            targets.id = Some(Target::new(device, "id", targets.width, targets.height, ID_FORMAT));
        }
    }

    /// Renders the instances from every camera. All cameras must share one image size.
    pub fn render(
        &mut self,
        ctx: &GpuContext,
        instances: &[SceneInstance<'_>],
        cameras: &[ViewCamera],
    ) -> Result<Vec<RenderedView>, RenderError> {
        let Some(first) = cameras.first() else {
            return Ok(Vec::new());
        };
        let (w, h) = (first.intrinsics.width, first.intrinsics.height);
        self.check_size(cameras)?;
        let per_row = (self.max_side / w).max(1);
        let per_col = (self.max_side / h).max(1);
        let per_atlas = (per_row * per_col) as usize;
        let mut out = Vec::with_capacity(cameras.len());
        self.render_passes(ctx, instances, cameras.chunks(per_atlas), |_, views| {
            out.extend(views);
            true
        })?;
        Ok(out)
    }

    /// Renders the instances from each pass's cameras, one atlas per pass, and hands each pass's
    /// views to `deliver` (with the pass's number) in order as soon as they are read back; the
    /// next pass is drawn while the previous one is read back and cut into views, in the other
    /// set of targets. `deliver` returning false stops after that pass. A pass must fit one
    /// atlas ([`Renderer::render`] splits larger requests).
    pub fn render_passes<'c>(
        &mut self,
        ctx: &GpuContext,
        instances: &[SceneInstance<'_>],
        passes: impl IntoIterator<Item = &'c [ViewCamera]>,
        mut deliver: impl FnMut(usize, Vec<RenderedView>) -> bool,
    ) -> Result<(), RenderError> {
        let mut in_flight: Option<(usize, Submitted<'c>)> = None;
        for (k, cameras) in passes.into_iter().enumerate() {
            if cameras.is_empty() {
                continue;
            }
            self.check_size(cameras)?;
            let slot = in_flight.as_ref().map_or(0, |(_, s)| (s.slot + 1) % TARGET_SETS);
            let submitted = self.submit_atlas(ctx, instances, cameras, slot)?;
            if let Some((number, previous)) = in_flight.replace((k, submitted))
                && !deliver(number, self.read_atlas(ctx, previous)?)
            {
                return Ok(());
            }
        }
        if let Some((number, last)) = in_flight {
            deliver(number, self.read_atlas(ctx, last)?);
        }
        Ok(())
    }

    /// All cameras of a pass share one image size, within the device's limits and one atlas.
    fn check_size(&self, cameras: &[ViewCamera]) -> Result<(), RenderError> {
        let Some(first) = cameras.first() else {
            return Ok(());
        };
        let (w, h) = (first.intrinsics.width, first.intrinsics.height);
        if cameras
            .iter()
            .any(|c| c.intrinsics.width != w || c.intrinsics.height != h)
        {
            return Err(RenderError::Invalid(
                "all cameras of one request must share an image size".into(),
            ));
        }
        if w == 0 || h == 0 || w > self.max_side || h > self.max_side {
            return Err(RenderError::Invalid(format!(
                "image size {w}×{h} is outside 1..={}",
                self.max_side
            )));
        }
        Ok(())
    }

    /// Draws one pass into the targets of `slot` and queues their copies to the read-back buffers.
    fn submit_atlas<'c>(
        &mut self,
        ctx: &GpuContext,
        instances: &[SceneInstance<'_>],
        cameras: &'c [ViewCamera],
        slot: usize,
    ) -> Result<Submitted<'c>, RenderError> {
        let device = &ctx.device;
        let (w, h) = (cameras[0].intrinsics.width, cameras[0].intrinsics.height);
        let n = cameras.len() as u32;
        let cols = (n as f32).sqrt().ceil() as u32;
        let cols = cols.min(self.max_side / w).max(1);
        let rows = n.div_ceil(cols);
        if rows * h > self.max_side {
            return Err(RenderError::Invalid(format!(
                "{n} views of {w}×{h} do not fit one atlas of at most {0}×{0}",
                self.max_side
            )));
        }
        let grid = AtlasGrid { cols, w, h };
        let ids = match instances {
            [only] => IdSource::Single(only.instance_id),
            _ => IdSource::Target,
        };
        let (camera_group, object_group) = self.uniform_groups(device, instances, cameras);
        self.ensure_targets(device, slot, cols * w, rows * h, ids);
        let targets = self.targets[slot]
            .as_ref()
            .ok_or_else(|| RenderError::Invalid("render targets missing".into()))?;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render") });
        self.encode_pass(
            &mut encoder,
            targets,
            [&camera_group, &object_group],
            instances,
            PassShape {
                views: cameras.len(),
                grid,
                ids,
            },
        );
        for (t, aspect) in targets.read_in_order(ids) {
            t.readback.record(&mut encoder, &t.texture, aspect);
        }
        let index = ctx.queue.submit([encoder.finish()]);
        Ok(Submitted {
            slot,
            cameras,
            grid,
            ids,
            index,
        })
    }

    /// Waits for a submitted pass and cuts its views out of the read-back atlas.
    fn read_atlas(&self, ctx: &GpuContext, pass: Submitted<'_>) -> Result<Vec<RenderedView>, RenderError> {
        let targets = self.targets[pass.slot]
            .as_ref()
            .ok_or_else(|| RenderError::Invalid("render targets missing".into()))?;
        let buffers: Vec<&Readback> = targets.read_in_order(pass.ids).map(|(t, _)| &t.readback).collect();
        read_mapped(&ctx.device, &buffers, pass.index, |mapped| {
            pass.grid.views(pass.cameras, mapped, pass.ids)
        })
    }

    /// The per-camera and per-object uniforms, each in one buffer at [`UNIFORM_STRIDE`] offsets,
    /// bound as groups 0 and 1.
    fn uniform_groups(
        &self,
        device: &wgpu::Device,
        instances: &[SceneInstance<'_>],
        cameras: &[ViewCamera],
    ) -> (wgpu::BindGroup, wgpu::BindGroup) {
        let light = Vec3::new(-0.3, -0.6, -0.75).normalize();
        let camera_data: Vec<u8> = cameras
            .iter()
            .flat_map(|c| {
                let (vp, view) = c.view_proj();
                let u = CameraUniform {
                    view_proj: mat(vp),
                    view: mat(view),
                    light: light.extend(0.0).to_array(),
                };
                let mut bytes = bytemuck::bytes_of(&u).to_vec();
                bytes.resize(UNIFORM_STRIDE as usize, 0);
                bytes
            })
            .collect();
        let object_data: Vec<u8> = instances
            .iter()
            .flat_map(|i| {
                let u = ObjectUniform {
                    model: mat(i.transform),
                    normal: mat(i.transform.inverse().transpose()),
                    id: [i.instance_id, 0, 0, 0],
                };
                let mut bytes = bytemuck::bytes_of(&u).to_vec();
                bytes.resize(UNIFORM_STRIDE as usize, 0);
                bytes
            })
            .collect();
        use wgpu::util::DeviceExt;
        let camera_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("cameras"),
            contents: &camera_data,
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let object_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("objects"),
            contents: if object_data.is_empty() {
                &[0u8; UNIFORM_STRIDE as usize]
            } else {
                &object_data
            },
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let bind = |layout: &wgpu::BindGroupLayout, buffer: &wgpu::Buffer, size: usize| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer,
                        offset: 0,
                        size: wgpu::BufferSize::new(size as u64),
                    }),
                }],
            })
        };
        let camera_group = bind(
            &self.camera_layout,
            &camera_buffer,
            std::mem::size_of::<CameraUniform>(),
        );
        let object_group = bind(
            &self.object_layout,
            &object_buffer,
            std::mem::size_of::<ObjectUniform>(),
        );
        (camera_group, object_group)
    }

    /// One render pass drawing every instance into every camera's tile of the atlas targets.
    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &Targets,
        [camera_group, object_group]: [&wgpu::BindGroup; 2],
        instances: &[SceneInstance<'_>],
        shape: PassShape,
    ) {
        let PassShape {
            views: cameras,
            grid,
            ids,
        } = shape;
        let AtlasGrid { cols, w, h } = grid;
        let background = self.settings.background;
        let view_of = |t: &Target| t.texture.create_view(&wgpu::TextureViewDescriptor::default());
        let (color_view, normal_view, depth_view) = (
            view_of(&targets.color),
            view_of(&targets.normal),
            view_of(&targets.depth),
        );
        let id_view = targets.id_target(ids).map(view_of);
        let clear = |c: wgpu::Color| wgpu::Operations {
            load: wgpu::LoadOp::Clear(c),
            store: wgpu::StoreOp::Store,
        };
        let bg = wgpu::Color {
            r: background[0] as f64,
            g: background[1] as f64,
            b: background[2] as f64,
            a: 1.0,
        };
        let mut attachments = vec![
            Some(wgpu::RenderPassColorAttachment {
                view: &color_view,
                depth_slice: None,
                resolve_target: None,
                ops: clear(bg),
            }),
            Some(wgpu::RenderPassColorAttachment {
                view: &normal_view,
                depth_slice: None,
                resolve_target: None,
                ops: clear(wgpu::Color {
                    r: 0.5,
                    g: 0.5,
                    b: 0.5,
                    a: 0.0,
                }),
            }),
        ];
        if let Some(view) = &id_view {
            attachments.push(Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: clear(wgpu::Color::TRANSPARENT),
            }));
        }
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("atlas"),
            color_attachments: &attachments,
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let mut bound: Option<bool> = None;
        for v in 0..cameras {
            let (tx, ty) = (v as u32 % cols, v as u32 / cols);
            pass.set_viewport((tx * w) as f32, (ty * h) as f32, w as f32, h as f32, 0.0, 1.0);
            pass.set_scissor_rect(tx * w, ty * h, w, h);
            pass.set_bind_group(0, camera_group, &[(v as u64 * UNIFORM_STRIDE) as u32]);
            for (i, inst) in instances.iter().enumerate() {
                pass.set_bind_group(1, object_group, &[(i as u64 * UNIFORM_STRIDE) as u32]);
                for p in &inst.mesh.primitives {
                    if bound != Some(p.textured) {
                        pass.set_pipeline(self.pipelines.get(ids, p.textured));
                        bound = Some(p.textured);
                    }
                    pass.set_bind_group(2, &p.material, &[]);
                    pass.set_vertex_buffer(0, p.vertices.slice(..));
                    pass.set_index_buffer(p.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..p.index_count, 0, 0..1);
                }
            }
        }
    }
}

/// What one pass draws: how many views, how they tile the atlas, and where its ids come from.
#[derive(Debug, Clone, Copy)]
struct PassShape {
    views: usize,
    grid: AtlasGrid,
    ids: IdSource,
}

/// How the cameras of one request tile the atlas: `cols` tiles of `w × h` per row.
#[derive(Debug, Clone, Copy)]
struct AtlasGrid {
    cols: u32,
    w: u32,
    h: u32,
}

impl Targets {
    /// The id target, where the pass draws ids.
    fn id_target(&self, ids: IdSource) -> Option<&Target> {
        match ids {
            IdSource::Target => self.id.as_ref(),
            IdSource::Single(_) => None,
        }
    }

    /// The targets a pass reads back, in the order [`AtlasGrid::views`] takes them: colour,
    /// normals, depth, then ids where the pass drew them.
    fn read_in_order(&self, ids: IdSource) -> impl Iterator<Item = (&Target, wgpu::TextureAspect)> {
        let id = self.id_target(ids);
        [
            (&self.color, wgpu::TextureAspect::All),
            (&self.normal, wgpu::TextureAspect::All),
            (&self.depth, wgpu::TextureAspect::DepthOnly),
        ]
        .into_iter()
        .chain(id.map(|t| (t, wgpu::TextureAspect::All)))
    }
}

impl AtlasGrid {
    /// Each camera's view cut out of the read-back atlas buffers (colour, normals, depth and,
    /// from the id target, ids), each with its row stride in bytes. A single instance's ids are
    /// where the depth buffer was written.
    fn views<'m>(self, cameras: &[ViewCamera], mapped: &[(&'m [u8], usize)], ids: IdSource) -> Vec<RenderedView> {
        let AtlasGrid { cols, w, h } = self;
        // A view's rows in one read-back buffer, as bytes and as 4-byte words.
        let rows = |(buf, stride): (&'m [u8], usize), v: u32| {
            let (tx, ty) = (v % cols, v / cols);
            (0..h).map(move |y| {
                let start = (ty * h + y) as usize * stride + (tx * w * 4) as usize;
                &buf[start..start + (w * 4) as usize]
            })
        };
        let bytes = |m: (&'m [u8], usize), v: u32| -> Vec<u8> {
            let mut out = Vec::with_capacity((w * h * 4) as usize);
            for row in rows(m, v) {
                out.extend_from_slice(row);
            }
            out
        };
        let words = |m: (&'m [u8], usize), v: u32| {
            rows(m, v).flat_map(|row| row.chunks_exact(4).map(|b| [b[0], b[1], b[2], b[3]]))
        };
        let (color, normal, depth) = (mapped[0], mapped[1], mapped[2]);
        cameras
            .iter()
            .enumerate()
            .map(|(v, cam)| {
                let v = v as u32;
                let raw_depth: Vec<f32> = words(depth, v).map(f32::from_le_bytes).collect();
                let instance = match (ids, mapped.get(3)) {
                    (IdSource::Target, Some(&id)) => words(id, v).map(u32::from_le_bytes).collect(),
                    (IdSource::Single(only), _) => raw_depth.iter().map(|&d| if d < 1.0 { only } else { 0 }).collect(),
                    (IdSource::Target, None) => vec![0; raw_depth.len()],
                };
                RenderedView {
                    width: w,
                    height: h,
                    rgba: bytes(color, v),
                    normal: bytes(normal, v),
                    depth: raw_depth.into_iter().map(|d| cam.linear_depth(d)).collect(),
                    instance,
                }
            })
            .collect()
    }
}
