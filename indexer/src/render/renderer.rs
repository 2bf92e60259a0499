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

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    normal: wgpu::Texture,
    id: wgpu::Texture,
    depth: wgpu::Texture,
    /// Where colour, normals, ids and depth are read back into, in that order.
    readback: [Readback; 4],
}

pub struct Renderer {
    pipeline: wgpu::RenderPipeline,
    camera_layout: wgpu::BindGroupLayout,
    object_layout: wgpu::BindGroupLayout,
    material_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    white: wgpu::TextureView,
    targets: Option<Targets>,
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
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("imaginarium"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(vertex_layout)],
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
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[
                    Some(COLOR_FORMAT.into()),
                    Some(NORMAL_FORMAT.into()),
                    Some(ID_FORMAT.into()),
                ],
            }),
            multiview_mask: None,
            cache: None,
        });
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
            pipeline,
            camera_layout,
            object_layout,
            material_layout,
            sampler,
            white,
            targets: None,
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

    /// Targets of at least `width × height`: ones as large or larger are kept (a pass draws into
    /// its corner of them), so passes of a few sizes share one set.
    fn ensure_targets(&mut self, device: &wgpu::Device, width: u32, height: u32) {
        let fits = self
            .targets
            .as_ref()
            .is_some_and(|t| t.width >= width && t.height >= height);
        if !fits {
            let color = target(device, "color", width, height, COLOR_FORMAT);
            let normal = target(device, "normal", width, height, NORMAL_FORMAT);
            let id = target(device, "id", width, height, ID_FORMAT);
            let depth = target(device, "depth", width, height, DEPTH_FORMAT);
            let readback = [&color, &normal, &id, &depth].map(|t| Readback::for_texture(device, t, 4));
            self.targets = Some(Targets {
                width,
                height,
                color,
                normal,
                id,
                depth,
                readback,
            });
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
        let per_row = (self.max_side / w).max(1);
        let per_col = (self.max_side / h).max(1);
        let per_atlas = (per_row * per_col) as usize;
        let mut out = Vec::with_capacity(cameras.len());
        for chunk in cameras.chunks(per_atlas) {
            out.extend(self.render_atlas(ctx, instances, chunk, w, h)?);
        }
        Ok(out)
    }

    fn render_atlas(
        &mut self,
        ctx: &GpuContext,
        instances: &[SceneInstance<'_>],
        cameras: &[ViewCamera],
        w: u32,
        h: u32,
    ) -> Result<Vec<RenderedView>, RenderError> {
        let device = &ctx.device;
        let n = cameras.len() as u32;
        let cols = (n as f32).sqrt().ceil() as u32;
        let cols = cols.min(self.max_side / w).max(1);
        let rows = n.div_ceil(cols);
        let grid = AtlasGrid { cols, w, h };
        let (camera_group, object_group) = self.uniform_groups(device, instances, cameras);
        self.ensure_targets(device, cols * w, rows * h);
        let targets = self
            .targets
            .as_ref()
            .ok_or_else(|| RenderError::Invalid("render targets missing".into()))?;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render") });
        self.encode_pass(
            &mut encoder,
            targets,
            [&camera_group, &object_group],
            instances,
            cameras.len(),
            grid,
        );
        let [rb_color, rb_normal, rb_id, rb_depth] = &targets.readback;
        rb_color.record(&mut encoder, &targets.color, wgpu::TextureAspect::All);
        rb_normal.record(&mut encoder, &targets.normal, wgpu::TextureAspect::All);
        rb_id.record(&mut encoder, &targets.id, wgpu::TextureAspect::All);
        rb_depth.record(&mut encoder, &targets.depth, wgpu::TextureAspect::DepthOnly);
        ctx.queue.submit([encoder.finish()]);
        read_mapped(device, targets.readback.each_ref(), |mapped| {
            grid.views(cameras, mapped)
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
        cameras: usize,
        grid: AtlasGrid,
    ) {
        let AtlasGrid { cols, w, h } = grid;
        let background = self.settings.background;
        let views = [&targets.color, &targets.normal, &targets.id]
            .map(|t| t.create_view(&wgpu::TextureViewDescriptor::default()));
        let depth_view = targets.depth.create_view(&wgpu::TextureViewDescriptor::default());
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
        let attachments = [
            Some(wgpu::RenderPassColorAttachment {
                view: &views[0],
                depth_slice: None,
                resolve_target: None,
                ops: clear(bg),
            }),
            Some(wgpu::RenderPassColorAttachment {
                view: &views[1],
                depth_slice: None,
                resolve_target: None,
                ops: clear(wgpu::Color {
                    r: 0.5,
                    g: 0.5,
                    b: 0.5,
                    a: 0.0,
                }),
            }),
            Some(wgpu::RenderPassColorAttachment {
                view: &views[2],
                depth_slice: None,
                resolve_target: None,
                ops: clear(wgpu::Color::TRANSPARENT),
            }),
        ];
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
        pass.set_pipeline(&self.pipeline);
        for v in 0..cameras {
            let (tx, ty) = (v as u32 % cols, v as u32 / cols);
            pass.set_viewport((tx * w) as f32, (ty * h) as f32, w as f32, h as f32, 0.0, 1.0);
            pass.set_scissor_rect(tx * w, ty * h, w, h);
            pass.set_bind_group(0, camera_group, &[(v as u64 * UNIFORM_STRIDE) as u32]);
            for (i, inst) in instances.iter().enumerate() {
                pass.set_bind_group(1, object_group, &[(i as u64 * UNIFORM_STRIDE) as u32]);
                for p in &inst.mesh.primitives {
                    pass.set_bind_group(2, &p.material, &[]);
                    pass.set_vertex_buffer(0, p.vertices.slice(..));
                    pass.set_index_buffer(p.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..p.index_count, 0, 0..1);
                }
            }
        }
    }
}

/// How the cameras of one request tile the atlas: `cols` tiles of `w × h` per row.
#[derive(Debug, Clone, Copy)]
struct AtlasGrid {
    cols: u32,
    w: u32,
    h: u32,
}

impl AtlasGrid {
    /// Each camera's view cut out of the read-back atlas buffers (colour, normals, ids, depth),
    /// each with its row stride in bytes.
    fn views(self, cameras: &[ViewCamera], [color, normal, id, depth]: [(&[u8], usize); 4]) -> Vec<RenderedView> {
        let AtlasGrid { cols, w, h } = self;
        let tile = |(buf, stride): (&[u8], usize), v: u32| -> Vec<u8> {
            let (tx, ty) = (v % cols, v / cols);
            let mut out = Vec::with_capacity((w * h * 4) as usize);
            for y in 0..h {
                let start = (ty * h + y) as usize * stride + (tx * w * 4) as usize;
                out.extend_from_slice(&buf[start..start + (w * 4) as usize]);
            }
            out
        };
        cameras
            .iter()
            .enumerate()
            .map(|(v, cam)| {
                let v = v as u32;
                let depth_bytes = tile(depth, v);
                let id_bytes = tile(id, v);
                RenderedView {
                    width: w,
                    height: h,
                    rgba: tile(color, v),
                    normal: tile(normal, v),
                    depth: depth_bytes
                        .chunks_exact(4)
                        .map(|b| cam.linear_depth(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
                        .collect(),
                    instance: id_bytes
                        .chunks_exact(4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                }
            })
            .collect()
    }
}
