//! Asset metadata: the `asset.json` contract (these types define it; frames and units as README.md,
//! "Conventions", states them).

use std::fmt;
use std::str::FromStr;

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// One signed coordinate axis of a model file's own frame (`"y"` means `+y`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    PosX,
    NegX,
    PosY,
    NegY,
    PosZ,
    NegZ,
}

impl Axis {
    pub fn vector(self) -> Vec3 {
        match self {
            Axis::PosX => Vec3::X,
            Axis::NegX => Vec3::NEG_X,
            Axis::PosY => Vec3::Y,
            Axis::NegY => Vec3::NEG_Y,
            Axis::PosZ => Vec3::Z,
            Axis::NegZ => Vec3::NEG_Z,
        }
    }
}

impl FromStr for Axis {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s.trim().to_ascii_lowercase().as_str() {
            "x" | "+x" => Axis::PosX,
            "-x" => Axis::NegX,
            "y" | "+y" => Axis::PosY,
            "-y" => Axis::NegY,
            "z" | "+z" => Axis::PosZ,
            "-z" => Axis::NegZ,
            other => {
                return Err(Error::invalid(
                    "axis",
                    format!("'{other}' is not one of x, +x, -x, y, +y, -y, z, +z, -z"),
                ));
            }
        })
    }
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Axis::PosX => "+x",
            Axis::NegX => "-x",
            Axis::PosY => "+y",
            Axis::NegY => "-y",
            Axis::PosZ => "+z",
            Axis::NegZ => "-z",
        })
    }
}

impl schemars::JsonSchema for Axis {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Axis".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "A signed coordinate axis of the model file.",
            "type": "string",
            "enum": ["+x", "-x", "+y", "-y", "+z", "-z"],
        })
    }
}

impl Serialize for Axis {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Axis {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// The rotation that takes a model file's frame to the canonical asset frame (+Z up, front −Y).
///
/// Row-wise the matrix is `[(up × front)ᵀ; −frontᵀ; upᵀ]`: `up` lands on +Z, `front` on −Y and the
/// third axis follows from right-handedness. Fails when the two axes are parallel.
pub fn canonical_rotation(up: Axis, front: Axis) -> Result<Mat3> {
    let (u, f) = (up.vector(), front.vector());
    if u.dot(f).abs() > 0.5 {
        return Err(Error::invalid(
            "front_axis",
            format!("front axis {front} is parallel to up axis {up}"),
        ));
    }
    let r = u.cross(f);
    // glam matrices are column-major: build the transpose from columns and transpose it.
    Ok(Mat3::from_cols(r, -f, u).transpose())
}

/// How an asset may be resized to fit an observed box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum ScalingStrategy {
    /// One factor for all axes (sculptures, vases).
    Isotropic,
    /// x and y share one factor, z is free (round tables, lamps).
    Radial,
    /// x, y, z independent, matched axis to axis under the estimated pose (boxes, cabinets).
    AlignedAnisotropic,
    /// Independent, matched long-to-long by sorted extents (pictures, boards, monitors).
    SortedAnisotropic,
}

impl ScalingStrategy {
    pub const ALL: [ScalingStrategy; 4] = [
        ScalingStrategy::Isotropic,
        ScalingStrategy::Radial,
        ScalingStrategy::AlignedAnisotropic,
        ScalingStrategy::SortedAnisotropic,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            ScalingStrategy::Isotropic => "ISOTROPIC",
            ScalingStrategy::Radial => "RADIAL",
            ScalingStrategy::AlignedAnisotropic => "ALIGNED_ANISOTROPIC",
            ScalingStrategy::SortedAnisotropic => "SORTED_ANISOTROPIC",
        }
    }

    /// The strategy an asset's shape suggests where its metadata names none: thin things
    /// (longest over shortest extent above [`THIN_RATIO`]: pictures, rugs, curtains, screens) are
    /// matched long side to long side, so a pose a quarter turn off cannot squash them; things
    /// round about up (a lamp, a round table, a vase) keep one factor across; the rest scale axis
    /// by axis. A shape cannot tell a sculpture that must keep its proportions (`ISOTROPIC`) from
    /// a box that may stretch: that one only the metadata can say.
    pub fn infer(extent: [f32; 3], symmetry: Symmetry) -> ScalingStrategy {
        if thin_axis(extent).is_some() {
            ScalingStrategy::SortedAnisotropic
        } else if symmetry == Symmetry::Zinf {
            ScalingStrategy::Radial
        } else {
            ScalingStrategy::AlignedAnisotropic
        }
    }
}

/// Longest over shortest extent above which an object is thin (the method's rule for fitting only
/// the two long axes).
pub const THIN_RATIO: f32 = 5.0;

/// The axis (0 x, 1 y, 2 z) along which an extent is thin — its shortest, where the longest is over
/// [`THIN_RATIO`] times it — or `None`: the one rule that both the strategy ingestion infers and
/// the fit's thin-axis factor follow. A degenerate extent is not thin by a division by zero.
pub fn thin_axis(extent: [f32; 3]) -> Option<usize> {
    let longest = extent.iter().copied().fold(0.0f32, f32::max);
    let (axis, shortest) =
        extent.iter().copied().enumerate().fold(
            (0, f32::INFINITY),
            |best, (k, v)| if v < best.1 { (k, v) } else { best },
        );
    (shortest > 0.0 && longest / shortest > THIN_RATIO).then_some(axis)
}

impl FromStr for ScalingStrategy {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let wanted = s.trim().to_ascii_uppercase().replace([' ', '-'], "_");
        Self::ALL.into_iter().find(|v| v.as_str() == wanted).ok_or_else(|| {
            Error::invalid(
                "scaling_strategy",
                format!("'{s}' is not one of ISOTROPIC, RADIAL, ALIGNED_ANISOTROPIC, SORTED_ANISOTROPIC"),
            )
        })
    }
}

/// Rotational symmetry about +Z, used by pose estimation and by the rotation metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Symmetry {
    #[default]
    None,
    /// Unchanged by a half turn.
    Z2,
    /// Unchanged by a quarter turn.
    Z4,
    /// Unchanged by any turn (a round table, a vase).
    Zinf,
}

impl Symmetry {
    /// The name asset.json uses.
    pub fn name(self) -> &'static str {
        match self {
            Symmetry::None => "none",
            Symmetry::Z2 => "z2",
            Symmetry::Z4 => "z4",
            Symmetry::Zinf => "zinf",
        }
    }

    /// The smallest non-trivial yaw (radians) that maps the asset onto itself; `None` for no
    /// symmetry, `Some(0.0)` for continuous symmetry.
    pub fn period(self) -> Option<f32> {
        match self {
            Symmetry::None => None,
            Symmetry::Z2 => Some(std::f32::consts::PI),
            Symmetry::Z4 => Some(std::f32::consts::FRAC_PI_2),
            Symmetry::Zinf => Some(0.0),
        }
    }
}

impl FromStr for Symmetry {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        serde_json::from_value(serde_json::Value::String(s.trim().to_ascii_lowercase()))
            .map_err(|_| Error::invalid("symmetry", format!("'{s}' is not one of none, z2, z4, zinf")))
    }
}

/// Where an asset may stand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Placement {
    Floor,
    Wall,
    Ceiling,
    /// On top of another object's surface.
    On,
    /// Inside a container's subspace.
    Inside,
}

impl Placement {
    /// The name asset.json uses.
    pub fn name(self) -> &'static str {
        match self {
            Placement::Floor => "floor",
            Placement::Wall => "wall",
            Placement::Ceiling => "ceiling",
            Placement::On => "on",
            Placement::Inside => "inside",
        }
    }
}

impl FromStr for Placement {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        serde_json::from_value(serde_json::Value::String(s.trim().to_ascii_lowercase())).map_err(|_| {
            Error::invalid(
                "placement",
                format!("'{s}' is not one of floor, wall, ceiling, on, inside"),
            )
        })
    }
}

/// A placeable internal space of a container, in the asset's canonical frame (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Subspace {
    pub name: String,
    pub center: [f32; 3],
    pub size: [f32; 3],
}

/// What a horizontal support surface of an asset is open to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SurfaceKind {
    /// Nothing above it: a table's top, a bed's mattress, a sofa's seat.
    Top,
    /// Under another part of the asset: a bookcase's or a cabinet's shelf.
    Shelf,
}

/// A horizontal surface of an asset that can hold things, read from its geometry at ingestion
/// (canonical frame, metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SupportSurface {
    pub kind: SurfaceKind,
    /// Height of the surface above the asset's bottom.
    pub height: f32,
    /// Centre and size of its bounding rectangle in x and y.
    pub center: [f32; 2],
    pub size: [f32; 2],
    /// Room above a shelf up to the part over it; `None` for a top.
    pub clearance: Option<f32>,
}

impl SupportSurface {
    /// A shelf as the placeable space above it (`None` for a top: it has no ceiling).
    pub fn as_subspace(&self, name: String) -> Option<Subspace> {
        let room = self.clearance?;
        Some(Subspace {
            name,
            center: [self.center[0], self.center[1], self.height + 0.5 * room],
            size: [self.size[0], self.size[1], room],
        })
    }
}

/// Metadata of one asset, as written in `asset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AssetMeta {
    pub id: String,
    /// Model file, relative to the `asset.json` (or to the library root for CSV catalogs).
    pub model: String,
    pub category: String,
    /// The class retrieval searches within. Where it is empty or absent, ingestion takes the class
    /// other assets of the category name, else the category itself.
    #[serde(default)]
    pub retrieval_class: String,
    #[serde(default)]
    pub caption: String,
    /// Real bounding-box size (x width, y depth, z height) the model is rescaled to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_m: Option<[f32; 3]>,
    #[serde(default = "default_up")]
    pub up_axis: Axis,
    #[serde(default = "default_front")]
    pub front_axis: Axis,
    /// How the asset may be resized; absent where the metadata is silent, and ingestion then
    /// infers it from the shape (the catalog's `inferred_scaling`, [`ScalingStrategy::infer`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scaling_strategy: Option<ScalingStrategy>,
    /// What the metadata says about symmetry; absent where it is silent, and ingestion then infers
    /// it from the shape and its colours (the catalog's `inferred_symmetry`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetry: Option<Symmetry>,
    /// Where the asset may go; left out or empty, ingestion reads it from the geometry (the
    /// catalog's `inferred_placement`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub placement: Vec<Placement>,
    #[serde(default)]
    pub align_to_wall: bool,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub subspaces: Vec<Subspace>,
    #[serde(default)]
    pub license: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub source: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub author: String,
    /// The caption in other languages or wordings (the authors' catalog writes a Chinese one).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub alternate_captions: Vec<String>,
    /// Other names of the category and retrieval class (other languages, synonyms), for matching
    /// a detector's or a prompt's labels to this asset.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub aliases: Vec<String>,
}

fn default_up() -> Axis {
    Axis::PosY
}
fn default_front() -> Axis {
    Axis::PosZ
}

impl AssetMeta {
    /// Checks what serde cannot: id alphabet, sizes, axes and subspaces (and that ingestion gave a
    /// silent asset its retrieval class before).
    pub fn validate(&self) -> Result<()> {
        validate_id(&self.id)?;
        if self.model.trim().is_empty() {
            return Err(Error::invalid("model", "empty model path"));
        }
        if self.category.trim().is_empty() {
            return Err(Error::invalid("category", "empty category"));
        }
        if self.retrieval_class.trim().is_empty() {
            return Err(Error::invalid("retrieval_class", "empty retrieval class"));
        }
        if let Some(size) = self.size_m
            && size.iter().any(|v| !v.is_finite() || *v <= 0.0)
        {
            return Err(Error::invalid(
                "size_m",
                format!("{size:?} must be three finite positive sizes in metres"),
            ));
        }
        canonical_rotation(self.up_axis, self.front_axis)?;
        for s in &self.subspaces {
            if s.center.iter().chain(&s.size).any(|v| !v.is_finite()) || s.size.iter().any(|v| *v <= 0.0) {
                return Err(Error::invalid(
                    "subspaces",
                    format!("subspace '{}' needs a finite centre and positive size", s.name),
                ));
            }
        }
        Ok(())
    }
}

/// A catalog row: the metadata plus what ingestion measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AssetRecord {
    pub meta: AssetMeta,
    /// The normalised model (canonical frame, metres), relative to the catalog directory.
    pub mesh_path: String,
    /// The original model file, as found in the library.
    pub source_model: String,
    pub triangle_count: u64,
    pub vertex_count: u64,
    /// Bounding-box size after normalisation (x width, y depth, z height), metres.
    pub extent_m: [f32; 3],
    /// blake3 of the model file(s) and the metadata: what decides whether to re-index.
    pub content_hash: String,
    /// The symmetry ingestion read from the shape and its colours, where the metadata is silent.
    pub inferred_symmetry: Option<Symmetry>,
    /// The tops and shelves ingestion read from the geometry, largest first.
    pub inferred_surfaces: Vec<SupportSurface>,
    /// The scaling strategy ingestion read from the shape, where the metadata is silent.
    pub inferred_scaling: Option<ScalingStrategy>,
    /// The placements ingestion read from the geometry, where the metadata is silent (empty where
    /// it speaks, and in catalogs written before ingestion read them).
    pub inferred_placement: Vec<Placement>,
}

impl AssetRecord {
    /// A record of metadata and a size alone, with nothing measured or inferred: what a catalog
    /// built by hand (a test, a tool) starts from.
    pub fn unmeasured(meta: AssetMeta, extent_m: [f32; 3]) -> AssetRecord {
        AssetRecord {
            meta,
            mesh_path: String::new(),
            source_model: String::new(),
            triangle_count: 0,
            vertex_count: 0,
            extent_m,
            content_hash: String::new(),
            inferred_symmetry: None,
            inferred_surfaces: Vec::new(),
            inferred_scaling: None,
            inferred_placement: Vec::new(),
        }
    }

    /// The asset's symmetry about up: the metadata's where it speaks, else the inferred one.
    pub fn symmetry(&self) -> Symmetry {
        self.meta.symmetry.or(self.inferred_symmetry).unwrap_or_default()
    }

    /// Where the asset may go: the metadata's where it speaks, else the placements read from the
    /// geometry, else the floor.
    pub fn placement(&self) -> &[Placement] {
        if !self.meta.placement.is_empty() {
            &self.meta.placement
        } else if !self.inferred_placement.is_empty() {
            &self.inferred_placement
        } else {
            &[Placement::Floor]
        }
    }

    /// How the asset may be resized: the metadata's where it speaks, else the inferred one, else
    /// axis by axis.
    pub fn scaling_strategy(&self) -> ScalingStrategy {
        self.meta
            .scaling_strategy
            .or(self.inferred_scaling)
            .unwrap_or(ScalingStrategy::AlignedAnisotropic)
    }

    /// The asset's placeable internal spaces: the metadata's where it names any, else the shelves
    /// read from the geometry (`shelf_0` the largest).
    pub fn subspaces(&self) -> std::borrow::Cow<'_, [Subspace]> {
        if !self.meta.subspaces.is_empty() {
            return std::borrow::Cow::Borrowed(&self.meta.subspaces);
        }
        let shelves = self.inferred_surfaces.iter().filter(|s| s.kind == SurfaceKind::Shelf);
        std::borrow::Cow::Owned(
            shelves
                .enumerate()
                .filter_map(|(k, s)| s.as_subspace(format!("shelf_{k}")))
                .collect(),
        )
    }
}

/// Asset ids are the library's own and must be `[a-z0-9_-]+` so they are safe as file names.
pub fn validate_id(id: &str) -> Result<()> {
    if id.is_empty() || id.len() > 128 {
        return Err(Error::invalid("id", format!("'{id}' must be 1 to 128 characters")));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_' || *c == '-'))
    {
        return Err(Error::invalid(
            "id",
            format!("'{id}' has '{c}'; ids use only a-z, 0-9, '_' and '-'"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gltf_frame_maps_y_up_and_z_front_to_canonical() {
        let r = canonical_rotation(Axis::PosY, Axis::PosZ).unwrap();
        assert!((r * Vec3::Y - Vec3::Z).length() < 1e-6);
        assert!((r * Vec3::Z - Vec3::NEG_Y).length() < 1e-6);
        assert!((r * Vec3::X - Vec3::X).length() < 1e-6);
        assert!((r.determinant() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn every_perpendicular_axis_pair_is_a_proper_rotation() {
        let axes = [Axis::PosX, Axis::NegX, Axis::PosY, Axis::NegY, Axis::PosZ, Axis::NegZ];
        for up in axes {
            for front in axes {
                match canonical_rotation(up, front) {
                    Ok(r) => {
                        assert!((r.determinant() - 1.0).abs() < 1e-6);
                        assert!((r * up.vector() - Vec3::Z).length() < 1e-6);
                        assert!((r * front.vector() + Vec3::Y).length() < 1e-6);
                    }
                    Err(_) => assert!(up.vector().dot(front.vector()).abs() > 0.5),
                }
            }
        }
    }

    #[test]
    fn parses_design_example() {
        let json = r#"{ "id": "dining_chair_03", "model": "model.glb", "category": "dining_chair",
          "retrieval_class": "seating", "caption": "A wooden dining chair with a slatted back",
          "size_m": [0.45, 0.52, 0.90], "up_axis": "y", "front_axis": "+z",
          "scaling_strategy": "ALIGNED_ANISOTROPIC", "symmetry": "none",
          "placement": ["floor"], "align_to_wall": false,
          "subspaces": [ { "name": "shelf_0", "center": [0, 0, 0.4], "size": [0.8, 0.3, 0.3] } ],
          "license": "CC0-1.0", "source": "...", "author": "..." }"#;
        let meta: AssetMeta = serde_json::from_str(json).unwrap();
        meta.validate().unwrap();
        assert_eq!(meta.up_axis, Axis::PosY);
        assert_eq!(meta.scaling_strategy, Some(ScalingStrategy::AlignedAnisotropic));
        assert_eq!(meta.subspaces[0].size, [0.8, 0.3, 0.3]);
    }

    #[test]
    fn a_strategy_is_inferred_from_the_shape_where_the_metadata_is_silent() {
        use ScalingStrategy::*;
        // A picture 0.6 × 0.03 × 0.4 m (ratio 20) and a rug 2 × 1.4 × 0.01 m: long side to long side.
        assert_eq!(
            ScalingStrategy::infer([0.6, 0.03, 0.4], Symmetry::None),
            SortedAnisotropic
        );
        assert_eq!(
            ScalingStrategy::infer([2.0, 1.4, 0.01], Symmetry::Z2),
            SortedAnisotropic
        );
        // Ratio exactly 5 is not yet thin; a round lamp keeps one factor across; a chair axis by axis.
        assert_eq!(
            ScalingStrategy::infer([1.0, 0.5, 0.2], Symmetry::None),
            AlignedAnisotropic
        );
        assert_eq!(ScalingStrategy::infer([0.3, 0.3, 0.5], Symmetry::Zinf), Radial);
        assert_eq!(
            ScalingStrategy::infer([0.45, 0.5, 0.9], Symmetry::None),
            AlignedAnisotropic
        );
        assert_eq!(thin_axis([1.2, 0.02, 0.8]), Some(1));
        assert_eq!(thin_axis([2.0, 1.5, 0.3]), Some(2));
        assert_eq!(thin_axis([1.0, 0.5, 0.2]), None, "exactly 5 is not over it");
        // A degenerate extent is not "thin" by division by zero.
        assert_eq!(thin_axis([1.0, 0.0, 1.0]), None);
        assert_eq!(
            ScalingStrategy::infer([0.0, 0.0, 0.0], Symmetry::None),
            AlignedAnisotropic
        );
        // Metadata without a strategy parses; the record then takes the inferred one.
        let meta: AssetMeta =
            serde_json::from_str(r#"{ "id": "a", "model": "m.glb", "category": "c", "retrieval_class": "r" }"#)
                .unwrap();
        assert_eq!(meta.scaling_strategy, None);
    }

    #[test]
    fn a_silent_placement_is_empty_and_the_record_falls_back_to_what_was_read() {
        let silent: AssetMeta =
            serde_json::from_str(r#"{ "id": "a", "model": "m.glb", "category": "vase", "retrieval_class": "decor" }"#)
                .unwrap();
        assert!(silent.placement.is_empty());
        silent.validate().unwrap();
        // Not written back: the sidecar stays silent.
        assert!(!serde_json::to_string(&silent).unwrap().contains("placement"));
        let mut record = AssetRecord::unmeasured(silent, [0.2, 0.2, 0.3]);
        assert_eq!(record.placement(), [Placement::Floor]);
        record.inferred_placement = vec![Placement::On, Placement::Inside];
        assert_eq!(record.placement(), [Placement::On, Placement::Inside]);
        // The metadata wins.
        record.meta.placement = vec![Placement::Floor];
        assert_eq!(record.placement(), [Placement::Floor]);
        for p in [
            Placement::Floor,
            Placement::Wall,
            Placement::Ceiling,
            Placement::On,
            Placement::Inside,
        ] {
            assert_eq!(p.name().parse::<Placement>().unwrap(), p);
        }
    }

    #[test]
    fn rejects_unknown_enum_values_and_bad_ids() {
        let bad = r#"{ "id": "a", "model": "m.glb", "category": "c", "retrieval_class": "r",
            "scaling_strategy": "STRETCHY" }"#;
        let err = serde_json::from_str::<AssetMeta>(bad).unwrap_err().to_string();
        assert!(err.contains("STRETCHY"), "{err}");
        assert!(validate_id("Chair 1").is_err());
        assert!(validate_id("chair_1-b").is_ok());
        assert!("wobbly".parse::<Symmetry>().is_err());
        assert_eq!(
            "Sorted-Anisotropic".parse::<ScalingStrategy>().unwrap(),
            ScalingStrategy::SortedAnisotropic
        );
    }
}
