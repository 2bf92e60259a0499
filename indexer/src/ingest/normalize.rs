//! Bringing a model into the canonical asset frame: +Z up, front −Y, metres, origin at the bottom
//! centre of its bounding box, rescaled to the metadata's real size when one is given, or from the
//! unit its size reads in when none is ([`super::units`]).

use glam::{Mat4, Vec3};
use imaginarium_shared::asset::{AssetMeta, canonical_rotation};
use imaginarium_shared::mesh::Mesh;

use super::units::{SizeReading, read_size};
use crate::{IndexerError, Result};

/// The world-from-file transform that was applied, and the resulting bounding-box size.
pub struct Normalized {
    pub mesh: Mesh,
    pub transform: Mat4,
    pub extent: Vec3,
    /// How the model's own size was read where the metadata gives none (`None`: it gives one).
    pub size_reading: Option<SizeReading>,
}

pub fn normalize(mut mesh: Mesh, meta: &AssetMeta) -> Result<Normalized> {
    let invalid = |source| IndexerError::Invalid {
        what: format!("asset {}", meta.id),
        source,
    };
    let rotation = Mat4::from_mat3(canonical_rotation(meta.up_axis, meta.front_axis).map_err(invalid)?);
    mesh.transform(rotation);
    let bounds = mesh
        .bounds()
        .ok_or_else(|| IndexerError::Other(format!("asset {}: mesh is empty", meta.id)))?;
    let to_origin = Mat4::from_translation(-bounds.bottom_center());
    let size = bounds.size();
    let size_reading = meta.size_m.is_none().then(|| read_size(size.max_element()));
    let scale = match (meta.size_m, size_reading) {
        // A flat axis (a picture plane) cannot be stretched to a thickness: keep it as it is.
        (Some(target), _) => Vec3::from(target).max(Vec3::splat(1e-6)) / size.max(Vec3::splat(1e-6)),
        (None, Some(SizeReading::Unit(unit))) => Vec3::splat(unit.factor()),
        (None, _) => Vec3::ONE,
    };
    let scale = Vec3::select(size.cmplt(Vec3::splat(1e-6)), Vec3::ONE, scale);
    let rest = Mat4::from_scale(scale) * to_origin;
    mesh.transform(rest);
    Ok(Normalized {
        mesh,
        transform: rest * rotation,
        extent: size * scale,
        size_reading,
    })
}
