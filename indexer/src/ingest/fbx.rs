//! FBX models (binary FBX 7.x: what Autodesk tools, Blender and assimp write, and the format the
//! paper's asset library ships in) through `fbxcel-dom`. Every mesh node's polygons are
//! triangulated, placed by the node's transform chain, and converted from the file's axis system
//! and unit to the frame the other loaders produce (+Y up, front +Z, metres — glTF's), so an
//! asset's `up_axis`/`front_axis` metadata means the same for every format.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use fbxcel_dom::any::AnyDocument;
use fbxcel_dom::fbxcel::low::v7400::AttributeValue;
use fbxcel_dom::fbxcel::tree::v7400::NodeHandle;
use fbxcel_dom::v7400::Document;
use fbxcel_dom::v7400::object::TypedObjectHandle;
use fbxcel_dom::v7400::object::material::MaterialHandle;
use fbxcel_dom::v7400::object::model::{ModelHandle, TypedModelHandle};
use fbxcel_dom::v7400::object::property::ObjectProperties;
use glam::{DMat3, DMat4, DVec3, Mat3, Vec3};
use imaginarium_shared::mesh::{Material, Mesh, Primitive, Texture};

use super::confine::AssetFolder;
use super::load::{LoadLimits, LoadedModel, ModelLoader, decode_texture, read_bounded};
use crate::{IndexerError, Result};

pub struct FbxLoader;

/// The magic a binary FBX file starts with.
const BINARY_MAGIC: &[u8] = b"Kaydara FBX Binary  \0";

/// Deepest node hierarchy followed (parents of a mesh node).
const MAX_NODE_DEPTH: usize = 64;

impl ModelLoader for FbxLoader {
    fn name(&self) -> &'static str {
        "fbx"
    }

    fn extensions(&self) -> &'static [&'static str] {
        &["fbx"]
    }

    fn load(&self, path: &Path, folder: &AssetFolder, limits: &LoadLimits) -> Result<LoadedModel> {
        let bad = |why: String| IndexerError::model(path, why);
        let bytes = read_bounded(path, limits)?;
        let declared = declared_array_bytes(&bytes).map_err(bad)?;
        // Arrays are stored compressed; their declared sizes are what decoding would allocate.
        if declared > limits.max_file_bytes {
            return Err(bad(format!(
                "its arrays decode to {declared} bytes, more than the limit of {} bytes",
                limits.max_file_bytes
            )));
        }
        let doc = match AnyDocument::from_seekable_reader(Cursor::new(&bytes)) {
            Ok(AnyDocument::V7400(_, doc)) => doc,
            Ok(_) => return Err(bad("FBX version not supported (7.x is read)".into())),
            Err(e) => return Err(bad(format!("not a readable FBX file: {e}"))),
        };
        drop(bytes);
        let frame = file_frame(&doc).map_err(bad)?;
        let mut files = vec![path.to_path_buf()];
        let mut mesh = Mesh::default();
        let mut materials: HashMap<i64, usize> = HashMap::new();
        let mut fallback: Option<usize> = None;
        let mut triangles = 0usize;
        for object in doc.objects() {
            let TypedObjectHandle::Model(TypedModelHandle::Mesh(model)) = object.get_typed() else {
                continue;
            };
            let Ok(geometry) = model.geometry() else { continue };
            let to_frame = frame * world_transform(&model).map_err(bad)? * geometric_transform(&model);
            let slots: Vec<usize> = model
                .materials()
                .map(|m| {
                    let id = m.object_id().raw();
                    if let Some(&i) = materials.get(&id) {
                        return Ok(i);
                    }
                    let made = material(&m, path, folder, limits, &mut files)?;
                    mesh.materials.push(made);
                    materials.insert(id, mesh.materials.len() - 1);
                    Ok(mesh.materials.len() - 1)
                })
                .collect::<Result<_>>()?;
            let prims = polygons(
                geometry.node(),
                to_frame,
                limits.max_triangles.saturating_sub(triangles),
            )
            .map_err(|e| bad(format!("mesh '{}': {e}", model.name().unwrap_or("?"))))?;
            for (slot, mut p) in prims {
                p.material = match slots.get(slot) {
                    Some(&i) => i,
                    // A slot the node has no material for: one grey material, made once.
                    None => *fallback.get_or_insert_with(|| {
                        mesh.materials.push(Material::colored("default", [0.8, 0.8, 0.8]));
                        mesh.materials.len() - 1
                    }),
                };
                if mesh.materials[p.material].texture.is_none() {
                    p.uvs.clear();
                }
                triangles += p.triangle_count();
                mesh.primitives.push(p);
            }
        }
        if mesh.primitives.is_empty() {
            return Err(bad("the file holds no mesh with polygons".into()));
        }
        Ok(LoadedModel { mesh, files })
    }
}

/// Walks the binary node records without decoding them and sums what the arrays in them declare
/// (element count × element size): a few compressed bytes can claim gigabytes, and this is
/// checked before anything is decoded. Malformed records are refused here too.
pub fn declared_array_bytes(bytes: &[u8]) -> std::result::Result<u64, String> {
    if !bytes.starts_with(BINARY_MAGIC) {
        return Err(
            if bytes.starts_with(b"; FBX") || bytes.starts_with(b"FBXHeaderExtension") {
                "ASCII FBX is not read; export it as binary FBX".into()
            } else {
                "not an FBX file (no binary FBX header)".into()
            },
        );
    }
    let version = read_u32(bytes, 23).ok_or("file ends inside its header")?;
    let wide = version >= 7500;
    let mut total = 0u64;
    // (start, end) of the sibling lists still to walk; the top level runs to the footer.
    let mut stack = vec![(27usize, bytes.len())];
    let mut records = 0usize;
    while let Some((mut at, end)) = stack.pop() {
        while at < end {
            records += 1;
            if records > bytes.len() / 13 + 1 {
                return Err("node records loop".into());
            }
            let (end_offset, props, props_len, header) = if wide {
                (
                    read_u64(bytes, at),
                    read_u64(bytes, at + 8),
                    read_u64(bytes, at + 16),
                    25,
                )
            } else {
                let r = |o| read_u32(bytes, o).map(u64::from);
                (r(at), r(at + 4), r(at + 8), 13)
            };
            let (Some(end_offset), Some(props), Some(props_len)) = (end_offset, props, props_len) else {
                return Err(format!("file ends inside a node record at byte {at}"));
            };
            if end_offset == 0 {
                // The null record that closes a list (or the top level before the footer).
                break;
            }
            let name_len = *bytes.get(at + header - 1).ok_or("file ends inside a node name")? as usize;
            let props_start = at + header + name_len;
            let props_end = usize::try_from(props_len).ok().and_then(|l| props_start.checked_add(l));
            let end_offset = usize::try_from(end_offset).ok();
            let (Some(props_end), Some(node_end)) = (props_end, end_offset) else {
                return Err(format!("node record at byte {at} has impossible sizes"));
            };
            if node_end <= at || node_end > end || props_end > node_end {
                return Err(format!("node record at byte {at} runs outside its parent"));
            }
            let mut p = props_start;
            for _ in 0..props.min(props_len) {
                let (size, decoded) = property_size(bytes, p).ok_or(format!("bad property at byte {p}"))?;
                total = total.saturating_add(decoded);
                p = p
                    .checked_add(size)
                    .filter(|&q| q <= props_end)
                    .ok_or(format!("property at byte {p} runs past its node"))?;
            }
            if props_end < node_end {
                stack.push((props_end, node_end));
            }
            at = node_end;
        }
    }
    Ok(total)
}

/// The stored size of the property at `at` and, for arrays, the bytes it decodes to.
fn property_size(bytes: &[u8], at: usize) -> Option<(usize, u64)> {
    let code = *bytes.get(at)?;
    let fixed = |n: usize| Some((1 + n, 0));
    match code {
        b'C' | b'B' => fixed(1),
        b'Y' => fixed(2),
        b'I' | b'F' => fixed(4),
        b'D' | b'L' => fixed(8),
        b'S' | b'R' => Some((5 + read_u32(bytes, at + 1)? as usize, 0)),
        b'b' | b'i' | b'f' | b'd' | b'l' => {
            let count = u64::from(read_u32(bytes, at + 1)?);
            let stored = read_u32(bytes, at + 9)? as usize;
            let width = match code {
                b'b' => 1,
                b'i' | b'f' => 4,
                _ => 8,
            };
            Some((13 + stored, count * width))
        }
        _ => None,
    }
}

fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at.checked_add(4)?)?.try_into().ok()?))
}

fn read_u64(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

/// A property's values as numbers (the attributes after its name, type, label and flags).
fn numbers(props: &ObjectProperties<'_>, name: &str) -> Option<Vec<f64>> {
    let values = props.get_property(name)?.value_part();
    values.iter().map(number).collect()
}

fn number(a: &AttributeValue) -> Option<f64> {
    match a {
        AttributeValue::F64(v) => Some(*v),
        AttributeValue::F32(v) => Some(f64::from(*v)),
        AttributeValue::I32(v) => Some(f64::from(*v)),
        AttributeValue::I64(v) => Some(*v as f64),
        AttributeValue::I16(v) => Some(f64::from(*v)),
        AttributeValue::Bool(v) => Some(f64::from(u8::from(*v))),
        _ => None,
    }
}

fn vec3(props: &ObjectProperties<'_>, name: &str, default: DVec3) -> DVec3 {
    match numbers(props, name).as_deref() {
        Some([x, y, z, ..]) if x.is_finite() && y.is_finite() && z.is_finite() => DVec3::new(*x, *y, *z),
        _ => default,
    }
}

/// The transform from the file's coordinates to +Y up, front +Z, metres. FBX names its up, front
/// and third ("coord") axes with signs in `GlobalSettings`, and its unit as centimetres per unit.
/// The front axis is the direction the model faces (Blender's −Y front is written as front −Y).
fn file_frame(doc: &Document) -> std::result::Result<DMat4, String> {
    let settings = doc.global_settings();
    let get = |name: &str, default: f64| -> f64 {
        settings
            .as_ref()
            .and_then(|s| s.raw_properties().get_property(name))
            .and_then(|p| p.value_part().first().and_then(number))
            .filter(|v| v.is_finite())
            .unwrap_or(default)
    };
    let axis = |index: &str, sign: &str, default: f64| -> std::result::Result<DVec3, String> {
        let i = get(index, default);
        let s = if get(sign, 1.0) < 0.0 { -1.0 } else { 1.0 };
        match i as i64 {
            0 => Ok(DVec3::X * s),
            1 => Ok(DVec3::Y * s),
            2 => Ok(DVec3::Z * s),
            _ => Err(format!("GlobalSettings {index} is {i}, not 0, 1 or 2")),
        }
    };
    let up = axis("UpAxis", "UpAxisSign", 1.0)?;
    let front = axis("FrontAxis", "FrontAxisSign", 2.0)?;
    let coord = axis("CoordAxis", "CoordAxisSign", 0.0)?;
    if up.dot(front) != 0.0 || up.dot(coord) != 0.0 || front.dot(coord) != 0.0 {
        return Err(format!(
            "GlobalSettings name one axis twice (up {up}, front {front}, coord {coord})"
        ));
    }
    // Rows: the file's coord, up and front axes become X, Y and Z. A left-handed file gets a
    // mirrored X, which `polygons` answers by reversing the winding.
    let to_frame = DMat3::from_cols(coord, up, front).transpose();
    let centimetres = get("UnitScaleFactor", 1.0);
    if centimetres.is_nan() || centimetres <= 0.0 {
        return Err(format!(
            "GlobalSettings UnitScaleFactor is {centimetres}, not a positive size"
        ));
    }
    Ok(DMat4::from_mat3(to_frame) * DMat4::from_scale(DVec3::splat(centimetres / 100.0)))
}

/// A rotation from Euler angles in degrees, applied in the order FBX's `RotationOrder` names
/// (0 XYZ — X first —, 1 XZY, 2 YZX, 3 YXZ, 4 ZXY, 5 ZYX; 6, spheric, is read as XYZ).
fn euler(degrees: DVec3, order: i64) -> DMat4 {
    let r = degrees * std::f64::consts::PI / 180.0;
    let (x, y, z) = (
        DMat4::from_rotation_x(r.x),
        DMat4::from_rotation_y(r.y),
        DMat4::from_rotation_z(r.z),
    );
    match order {
        1 => y * z * x,
        2 => x * z * y,
        3 => z * x * y,
        4 => y * x * z,
        5 => x * y * z,
        _ => z * y * x,
    }
}

/// A node's transform relative to its parent, by the FBX SDK's formula
/// `T · Roff · Rp · Rpre · R · Rpost⁻¹ · Rp⁻¹ · Soff · Sp · S · Sp⁻¹`.
fn local_transform(model: &ModelHandle<'_>) -> DMat4 {
    let props = model.properties_by_native_typename("FbxNode");
    let v = |name: &str| vec3(&props, name, DVec3::ZERO);
    let order = numbers(&props, "RotationOrder")
        .and_then(|o| o.first().copied())
        .unwrap_or(0.0) as i64;
    let t = DMat4::from_translation(v("Lcl Translation"));
    let r = euler(v("Lcl Rotation"), order);
    let s = DMat4::from_scale(vec3(&props, "Lcl Scaling", DVec3::ONE));
    let pre = euler(v("PreRotation"), 0);
    let post = euler(v("PostRotation"), 0);
    let (r_off, r_piv) = (
        DMat4::from_translation(v("RotationOffset")),
        DMat4::from_translation(v("RotationPivot")),
    );
    let (s_off, s_piv) = (
        DMat4::from_translation(v("ScalingOffset")),
        DMat4::from_translation(v("ScalingPivot")),
    );
    t * r_off * r_piv * pre * r * post.inverse() * r_piv.inverse() * s_off * s_piv * s * s_piv.inverse()
}

/// The node's transform in the file's world: its own after all of its parents'.
fn world_transform(model: &ModelHandle<'_>) -> std::result::Result<DMat4, String> {
    let mut world = local_transform(model);
    let mut parent = model.parent_model();
    let mut depth = 0;
    while let Some(p) = parent {
        depth += 1;
        if depth > MAX_NODE_DEPTH {
            return Err(format!("node hierarchy deeper than {MAX_NODE_DEPTH} (or a loop)"));
        }
        let handle: &ModelHandle<'_> = &p;
        world = local_transform(handle) * world;
        parent = handle.parent_model();
    }
    Ok(world)
}

/// The offset of a node's geometry from the node (`Geometric*`), which its children do not inherit.
fn geometric_transform(model: &ModelHandle<'_>) -> DMat4 {
    let props = model.properties_by_native_typename("FbxNode");
    DMat4::from_translation(vec3(&props, "GeometricTranslation", DVec3::ZERO))
        * euler(vec3(&props, "GeometricRotation", DVec3::ZERO), 0)
        * DMat4::from_scale(vec3(&props, "GeometricScaling", DVec3::ONE))
}

/// Which element of a layer (normals, UVs, material slots) a polygon vertex uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mapping {
    PolygonVertex,
    ControlPoint,
    Polygon,
    AllSame,
}

/// One layer element: its values (`width` numbers each) and how polygon vertices find theirs.
struct Layer<'a> {
    mapping: Mapping,
    values: Vec<f64>,
    index: Option<&'a [i32]>,
    width: usize,
}

fn child_string<'a>(node: NodeHandle<'a>, name: &str) -> Option<&'a str> {
    node.first_child_by_name(name)?.attributes().first()?.get_string()
}

impl<'a> Layer<'a> {
    /// The first `element` child of a geometry (`LayerElementNormal`, `LayerElementUV`, ...).
    /// `index` names its index array; `None` for a material layer, whose data are the slot
    /// numbers themselves although FBX writes it as `IndexToDirect`.
    fn read(
        geometry: NodeHandle<'a>,
        element: &str,
        data: &str,
        index: Option<&str>,
        width: usize,
    ) -> Option<Layer<'a>> {
        let node = geometry.first_child_by_name(element)?;
        let mapping = match child_string(node, "MappingInformationType")? {
            "ByPolygonVertex" => Mapping::PolygonVertex,
            "ByControlPoint" | "ByVertex" | "ByVertice" => Mapping::ControlPoint,
            "ByPolygon" => Mapping::Polygon,
            "AllSame" => Mapping::AllSame,
            _ => return None,
        };
        let direct = index.is_none() || matches!(child_string(node, "ReferenceInformationType"), Some("Direct") | None);
        let values = match node.first_child_by_name(data)?.attributes().first()? {
            AttributeValue::ArrF64(v) => v.clone(),
            AttributeValue::ArrF32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            AttributeValue::ArrI32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            _ => return None,
        };
        let index = match index {
            Some(name) if !direct => Some(node.first_child_by_name(name)?.attributes().first()?.get_arr_i32()?),
            _ => None,
        };
        Some(Layer {
            mapping,
            values,
            index,
            width,
        })
    }

    fn get(&self, polygon_vertex: usize, control_point: usize, polygon: usize) -> Option<&[f64]> {
        let key = match self.mapping {
            Mapping::PolygonVertex => polygon_vertex,
            Mapping::ControlPoint => control_point,
            Mapping::Polygon => polygon,
            Mapping::AllSame => 0,
        };
        let i = match self.index {
            Some(index) => usize::try_from(*index.get(key)?).ok()?,
            None => key,
        };
        self.values.get(i * self.width..(i + 1) * self.width)
    }
}

/// A geometry's polygons as triangle lists, one per material slot, in the target frame. Polygon
/// vertices are the vertices (a polygon's corners never share one), so per-corner normals and
/// UVs need no splitting; each polygon is fanned from its first corner.
fn polygons(
    geometry: NodeHandle<'_>,
    to_frame: DMat4,
    triangle_budget: usize,
) -> std::result::Result<Vec<(usize, Primitive)>, String> {
    let points = match geometry
        .first_child_by_name("Vertices")
        .and_then(|n| n.attributes().first())
    {
        Some(AttributeValue::ArrF64(v)) => v.clone(),
        Some(AttributeValue::ArrF32(v)) => v.iter().map(|&x| f64::from(x)).collect(),
        _ => return Err("no Vertices array".into()),
    };
    let corners = geometry
        .first_child_by_name("PolygonVertexIndex")
        .and_then(|n| n.attributes().first())
        .and_then(AttributeValue::get_arr_i32)
        .ok_or("no PolygonVertexIndex array")?;
    let control_points = points.len() / 3;
    let triangles: usize = polygon_ranges(corners).map(|r| r.len().saturating_sub(2)).sum();
    if triangles > triangle_budget {
        return Err(format!(
            "{triangles} triangles is more than the {triangle_budget} the triangle limit leaves"
        ));
    }
    let normals = Layer::read(geometry, "LayerElementNormal", "Normals", Some("NormalsIndex"), 3);
    let uvs = Layer::read(geometry, "LayerElementUV", "UV", Some("UVIndex"), 2);
    let slots = Layer::read(geometry, "LayerElementMaterial", "Materials", None, 1);
    let to_frame_f = to_frame.as_mat4();
    let normal_m = Mat3::from_mat4(to_frame_f).inverse().transpose();
    let mirrored = to_frame.determinant() < 0.0;
    let mut ear = earcut::Earcut::new();
    let mut local: Vec<u32> = Vec::new();
    let mut out: Vec<(usize, Primitive)> = Vec::new();
    for (polygon, range) in polygon_ranges(corners).enumerate() {
        if range.len() < 3 {
            continue;
        }
        let slot = slots
            .as_ref()
            .and_then(|s| s.get(range.start, 0, polygon))
            .and_then(|v| v.first())
            .map_or(0, |&v| v.max(0.0) as usize);
        let at = match out.iter().position(|(s, _)| *s == slot) {
            Some(i) => i,
            None => {
                out.push((slot, Primitive::default()));
                out.len() - 1
            }
        };
        let p = &mut out[at].1;
        let first = p.positions.len() as u32;
        for pv in range.clone() {
            let raw = corners[pv];
            let cp = if raw < 0 { !raw } else { raw } as usize;
            let xyz = points
                .get(cp * 3..cp * 3 + 3)
                .ok_or_else(|| format!("polygon vertex {pv} names control point {cp} of {control_points}"))?;
            p.positions.push(
                to_frame_f
                    .transform_point3(Vec3::new(xyz[0] as f32, xyz[1] as f32, xyz[2] as f32))
                    .to_array(),
            );
            if let Some(n) = normals.as_ref().and_then(|l| l.get(pv, cp, polygon)) {
                let n = normal_m * Vec3::new(n[0] as f32, n[1] as f32, n[2] as f32);
                p.normals.push(n.normalize_or_zero().to_array());
            }
            if let Some(uv) = uvs.as_ref().and_then(|l| l.get(pv, cp, polygon)) {
                // FBX's v runs bottom-up, glTF's (and ours) top-down.
                p.uvs.push([uv[0] as f32, 1.0 - uv[1] as f32]);
            }
        }
        let corners: Vec<Vec3> = p.positions[first as usize..].iter().map(|&v| Vec3::from(v)).collect();
        triangulate(&corners, &mut ear, &mut local);
        for t in local.chunks_exact(3) {
            // The frame's mirror (a left-handed file) turned every polygon over; turn it back.
            let (b, c) = if mirrored { (t[2], t[1]) } else { (t[1], t[2]) };
            p.indices.extend([first + t[0], first + b, first + c]);
        }
    }
    for (_, p) in &mut out {
        if p.uvs.len() != p.positions.len() {
            p.uvs.clear();
        }
        if p.normals.len() != p.positions.len() {
            p.normals.clear();
            p.compute_normals();
        }
    }
    Ok(out)
}

/// Triangles (corner indices, in the polygon's own winding) covering one planar polygon: a
/// triangle as it is, larger polygons by ear clipping (`earcut`), which also handles concave ones
/// a fan would leave; a fan where the polygon is too degenerate to project.
fn triangulate(corners: &[Vec3], ear: &mut earcut::Earcut<f32>, out: &mut Vec<u32>) {
    out.clear();
    let n = corners.len() as u32;
    if n >= 4 {
        let points: Vec<[f32; 3]> = corners.iter().map(|c| c.to_array()).collect();
        let mut flat = Vec::with_capacity(points.len());
        if earcut::utils3d::project3d_to_2d(&points, points.len(), &mut flat) {
            ear.earcut(flat.iter().copied(), &[] as &[u32], out);
        }
    }
    if out.is_empty() {
        out.extend((1..n.saturating_sub(1)).flat_map(|k| [0, k, k + 1]));
        return;
    }
    // Ear clipping may emit either winding; the polygon's (Newell) normal says which is front.
    let normal: Vec3 = (0..corners.len())
        .map(|i| corners[i].cross(corners[(i + 1) % corners.len()]))
        .sum();
    for t in out.chunks_exact_mut(3) {
        let [a, b, c] = [t[0], t[1], t[2]].map(|i| corners[i as usize]);
        if (b - a).cross(c - a).dot(normal) < 0.0 {
            t.swap(1, 2);
        }
    }
}

/// The corner ranges of each polygon: FBX ends a polygon with a negative (bit-inverted) index; a
/// last polygon without one is closed at the end of the list.
fn polygon_ranges(corners: &[i32]) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
    let mut start = 0;
    let mut i = 0;
    std::iter::from_fn(move || {
        while i < corners.len() {
            i += 1;
            if corners[i - 1] < 0 {
                let r = start..i;
                start = i;
                return Some(r);
            }
        }
        (start < corners.len()).then(|| {
            let r = start..corners.len();
            start = corners.len();
            r
        })
    })
}

/// A material's diffuse colour, opacity and diffuse texture (embedded in the file, or a file next
/// to it: the absolute paths FBX files carry from their author's machine are not followed, only
/// their file name is looked for in the asset's folder).
fn material(
    m: &MaterialHandle<'_>,
    path: &Path,
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> Result<Material> {
    let props = m.properties_by_native_typename("FbxSurfaceMaterial");
    let color = numbers(&props, "DiffuseColor")
        .or_else(|| numbers(&props, "Diffuse"))
        .filter(|c| c.len() >= 3 && c.iter().all(|v| v.is_finite()))
        .map_or([0.8, 0.8, 0.8], |c| [c[0] as f32, c[1] as f32, c[2] as f32]);
    let alpha = numbers(&props, "Opacity")
        .and_then(|o| o.first().copied())
        .filter(|a| (0.0..=1.0).contains(a))
        .unwrap_or(1.0) as f32;
    let texture = match m.diffuse_texture() {
        None => None,
        Some(t) => texture(t.node(), t.video_clip().map(|c| c.node()), path, folder, limits, files)?,
    };
    Ok(Material {
        base_color: [color[0], color[1], color[2], alpha],
        texture,
        ..Material::colored(m.name().unwrap_or("material"), color)
    })
}

fn texture(
    texture: NodeHandle<'_>,
    clip: Option<NodeHandle<'_>>,
    path: &Path,
    folder: &AssetFolder,
    limits: &LoadLimits,
    files: &mut Vec<PathBuf>,
) -> Result<Option<Texture>> {
    let embedded = clip
        .and_then(|c| c.first_child_by_name("Content"))
        .and_then(|n| n.attributes().first())
        .and_then(AttributeValue::get_binary)
        .filter(|b| !b.is_empty());
    let bytes = match embedded {
        Some(b) => Some(b.to_vec()),
        None => {
            let dir = path.parent().unwrap_or(Path::new("."));
            let names: Vec<String> = [clip, Some(texture)]
                .into_iter()
                .flatten()
                .flat_map(|n| ["RelativeFilename", "FileName", "Filename"].map(|k| child_string(n, k)))
                .flatten()
                .filter(|s| !s.is_empty())
                .map(|s| s.replace('\\', "/"))
                .collect();
            // Each name as written, then its bare file name; missing and refused alike pass on.
            let found = names.iter().find_map(|name| {
                let bare = name.rsplit('/').next().unwrap_or(name);
                [name.as_str(), bare]
                    .into_iter()
                    .find_map(|candidate| folder.resolve("texture", dir, candidate).ok())
            });
            match found {
                Some(file) => {
                    let b = read_bounded(&file, limits)?;
                    files.push(file);
                    Some(b)
                }
                None => {
                    tracing::warn!(model = %path.display(), names = ?names, "texture not found in the asset's folder; using its colour");
                    None
                }
            }
        }
    };
    Ok(bytes.and_then(|b| {
        decode_texture(&b, limits)
            .map_err(|e| tracing::warn!(model = %path.display(), error = %e, "texture unreadable; using its colour"))
            .ok()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concave_polygons_are_covered_exactly_once() {
        // A "C" of area 7 (3 x 3 less a 2 x 1 notch), listed from a corner a fan leaves it from.
        let corners: Vec<Vec3> = [(3, 1), (1, 1), (1, 2), (3, 2), (3, 3), (0, 3), (0, 0), (3, 0)]
            .iter()
            .map(|&(x, y)| Vec3::new(x as f32, y as f32, 0.0))
            .collect();
        let mut ear = earcut::Earcut::new();
        let mut tris = Vec::new();
        triangulate(&corners, &mut ear, &mut tris);
        assert_eq!(tris.len(), 3 * 6);
        let normal = Vec3::Z; // the corners run counter-clockwise seen from +Z
        let mut area = 0.0;
        for t in tris.chunks_exact(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| corners[i as usize]);
            let n = (b - a).cross(c - a);
            assert!(n.dot(normal) > 0.0, "every triangle keeps the polygon's winding");
            area += 0.5 * n.length();
        }
        assert!((area - 7.0).abs() < 1e-4, "covered once: area {area}");
        // A fan from the first corner covers 9 (part of the notch twice over).
        let fan: f32 = (1..7)
            .map(|k| 0.5 * (corners[k] - corners[0]).cross(corners[k + 1] - corners[0]).length())
            .sum();
        assert!(fan > 7.5, "{fan}");
    }

    #[test]
    fn polygons_end_at_negative_indices() {
        let corners = [0, 1, !2, 3, 4, 5, !6, 7, 8];
        let ranges: Vec<_> = polygon_ranges(&corners).collect();
        assert_eq!(ranges, vec![0..3, 3..7, 7..9]);
        assert_eq!(polygon_ranges(&[]).count(), 0);
    }

    #[test]
    fn euler_orders_apply_the_first_axis_first() {
        // XYZ: +90° about X takes +Y to +Z, then +90° about Y takes +Z to +X.
        let m = euler(DVec3::new(90.0, 90.0, 0.0), 0);
        assert!((m.transform_vector3(DVec3::Y) - DVec3::X).length() < 1e-9);
        // YXZ: +90° about Y first leaves +Y; then +90° about X takes it to +Z.
        let m = euler(DVec3::new(90.0, 90.0, 0.0), 3);
        assert!((m.transform_vector3(DVec3::Y) - DVec3::Z).length() < 1e-9);
    }

    #[test]
    fn bad_headers_and_records_are_refused() {
        assert!(
            declared_array_bytes(b"; FBX 7.5.0 project file")
                .unwrap_err()
                .contains("ASCII")
        );
        assert!(declared_array_bytes(b"glTF").unwrap_err().contains("not an FBX"));
        let mut file = BINARY_MAGIC.to_vec();
        file.extend([0x1a, 0]);
        file.extend(7400u32.to_le_bytes());
        // A record claiming to end before it starts.
        file.extend(5u32.to_le_bytes());
        file.extend([0; 9]);
        assert!(declared_array_bytes(&file).unwrap_err().contains("outside"));
    }

    #[test]
    fn declared_array_sizes_are_summed_before_decoding() {
        // One node "V" with one f64 array claiming 1e9 elements, stored in 4 bytes.
        let mut file = BINARY_MAGIC.to_vec();
        file.extend([0x1a, 0]);
        file.extend(7400u32.to_le_bytes());
        let prop: Vec<u8> = [
            vec![b'd'],
            1_000_000_000u32.to_le_bytes().to_vec(),
            1u32.to_le_bytes().to_vec(),
            4u32.to_le_bytes().to_vec(),
            vec![0; 4],
        ]
        .concat();
        let start = file.len();
        let end = start + 13 + 1 + prop.len();
        file.extend((end as u32).to_le_bytes());
        file.extend(1u32.to_le_bytes());
        file.extend((prop.len() as u32).to_le_bytes());
        file.push(1);
        file.push(b'V');
        file.extend(&prop);
        file.extend([0; 13]);
        assert_eq!(declared_array_bytes(&file).unwrap(), 8_000_000_000);
    }
}
