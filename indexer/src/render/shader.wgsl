// One pass writes everything the indexer and the evaluation read back: lit colour, camera-space
// normals (OpenCV axes, facing the camera) and the instance id. Depth comes from the depth buffer.
// A pass of a single instance (every view of an index build) has no id target: its id map is
// where the depth buffer was written, so `fs_single` leaves the id out.

struct Camera {
    view_proj: mat4x4<f32>,
    view: mat4x4<f32>,
    light: vec4<f32>,
};

struct Object {
    model: mat4x4<f32>,
    normal: mat4x4<f32>,
    id: vec4<u32>,
};

struct Material {
    color: vec4<f32>,
};

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var<uniform> object: Object;
@group(2) @binding(0) var<uniform> material: Material;
@group(2) @binding(1) var albedo_tex: texture_2d<f32>;
@group(2) @binding(2) var albedo_sampler: sampler;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal_cam: vec3<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) position_cam: vec3<f32>,
};

@vertex
fn vs_main(in: VsIn) -> VsOut {
    let world = object.model * vec4<f32>(in.position, 1.0);
    let normal_world = (object.normal * vec4<f32>(in.normal, 0.0)).xyz;
    var out: VsOut;
    out.clip = camera.view_proj * world;
    out.normal_cam = (camera.view * vec4<f32>(normal_world, 0.0)).xyz;
    out.position_cam = (camera.view * world).xyz;
    out.uv = in.uv;
    return out;
}

struct FsOut {
    @location(0) color: vec4<f32>,
    @location(1) normal: vec4<f32>,
    @location(2) id: u32,
};

// `albedo` is the material's colour, times its texture where it has one: an untextured material
// skips the sampling (the `_plain` entry points), which is most of a fragment's work on a CPU.
fn shade(in: VsOut, albedo: vec4<f32>) -> FsSingleOut {
    var n = normalize(in.normal_cam);
    // Meshes are drawn two-sided: turn the normal toward the camera (at the origin).
    if (dot(n, in.position_cam) > 0.0) {
        n = -n;
    }
    let diffuse = max(dot(n, normalize(camera.light.xyz)), 0.0);
    let light = 0.35 + 0.65 * diffuse;
    var out: FsSingleOut;
    out.color = vec4<f32>(albedo.rgb * light, 1.0);
    out.normal = vec4<f32>(n * 0.5 + vec3<f32>(0.5), 1.0);
    return out;
}

struct FsSingleOut {
    @location(0) color: vec4<f32>,
    @location(1) normal: vec4<f32>,
};

fn with_id(s: FsSingleOut) -> FsOut {
    var out: FsOut;
    out.color = s.color;
    out.normal = s.normal;
    out.id = object.id.x;
    return out;
}

fn textured(in: VsOut) -> vec4<f32> {
    return material.color * textureSample(albedo_tex, albedo_sampler, in.uv);
}

@fragment
fn fs_main(in: VsOut) -> FsOut {
    return with_id(shade(in, textured(in)));
}

@fragment
fn fs_main_plain(in: VsOut) -> FsOut {
    return with_id(shade(in, material.color));
}

@fragment
fn fs_single(in: VsOut) -> FsSingleOut {
    return shade(in, textured(in));
}

@fragment
fn fs_single_plain(in: VsOut) -> FsSingleOut {
    return shade(in, material.color);
}
