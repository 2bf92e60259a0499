//! Scene export formats: each writes one file of a scene's folder from its layout, for other tools
//! to load. [`SceneFormat`] is the registry; adding a format is a file implementing
//! [`SceneExporter`], a variant and its arm in [`SceneFormat::exporter`].

use std::path::Path;

use imaginarium_shared::layout::Layout;
use serde::{Deserialize, Serialize};

use super::interchange;
use super::scene_glb::{SceneContext, scene_glb};
use super::write_layout;
use crate::Result;
use crate::scene::AssetLibrary;

/// Writes a layout in one format.
pub trait SceneExporter {
    /// The file it writes in a scene's folder.
    fn file_name(&self) -> &'static str;
    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary, context: &SceneContext) -> Result<()>;
}

/// An export format by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum SceneFormat {
    /// `layout.json`: the layout itself, the project's own contract.
    LayoutJson,
    /// `scene.glb`: room, guide camera and every placed asset in one glTF 2.0 binary, +Y up, the
    /// nodes nested along the support tree with the layout's metadata in `extras`.
    Glb,
    /// `scene.usda`: a USD stage (Z up, metres), one Xform per object with the metadata as
    /// custom attributes, referencing its asset's prototype (embedded) or the catalog's USD
    /// layer of it (external).
    Usda,
    /// `scene_state.json`: SceneEval's sceneState (walls, floor, objects with 4×4 transforms).
    SceneState,
    /// `house_3dfront.json`: a 3D-FRONT house (furniture list, one room's children), +Y up.
    #[cfg_attr(feature = "cli", value(name = "3d-front"))]
    #[serde(rename = "3d-front")]
    Front3d,
}

crate::names::named_enum!(SceneFormat, "a scene format", [
    LayoutJson => "layout-json", Glb => "glb", Usda => "usda", SceneState => "scene-state", Front3d => "3d-front",
]);

impl SceneFormat {
    /// What a scene folder holds unless asked otherwise.
    pub const DEFAULT: &'static [SceneFormat] = &[SceneFormat::LayoutJson, SceneFormat::Glb];

    /// `formats` with `layout-json` first, each once.
    pub fn with_layout(formats: &[SceneFormat]) -> Vec<SceneFormat> {
        let mut out = vec![SceneFormat::LayoutJson];
        for &f in formats {
            if !out.contains(&f) {
                out.push(f);
            }
        }
        out
    }

    pub fn exporter(self) -> Box<dyn SceneExporter> {
        match self {
            SceneFormat::LayoutJson => Box::new(LayoutJson),
            SceneFormat::Glb => Box::new(Glb),
            SceneFormat::Usda => Box::new(Usda),
            SceneFormat::SceneState => Box::new(Json {
                file: "scene_state.json",
                document: |layout, _| interchange::scene_state(layout),
            }),
            SceneFormat::Front3d => Box::new(Json {
                file: "house_3dfront.json",
                document: interchange::front_house,
            }),
        }
    }
}

/// Writes the layout in every format of `formats` into `dir`.
pub fn export_scene(
    dir: &Path,
    layout: &Layout,
    library: &mut AssetLibrary,
    formats: &[SceneFormat],
    context: &SceneContext,
) -> Result<()> {
    for format in formats {
        let exporter = format.exporter();
        exporter.export(&dir.join(exporter.file_name()), layout, library, context)?;
    }
    Ok(())
}

struct LayoutJson;

impl SceneExporter for LayoutJson {
    fn file_name(&self) -> &'static str {
        "layout.json"
    }

    fn export(&self, path: &Path, layout: &Layout, _library: &mut AssetLibrary, _context: &SceneContext) -> Result<()> {
        write_layout(path, layout)
    }
}

struct Glb;

impl SceneExporter for Glb {
    fn file_name(&self) -> &'static str {
        "scene.glb"
    }

    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary, context: &SceneContext) -> Result<()> {
        let glb = scene_glb(path, layout, library, context)?;
        Ok(imaginarium_indexer::store::write_atomic(path, &glb)?)
    }
}

struct Usda;

impl SceneExporter for Usda {
    fn file_name(&self) -> &'static str {
        "scene.usda"
    }

    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary, context: &SceneContext) -> Result<()> {
        super::usd::write_usda(path, layout, library, context)
    }
}

/// A JSON document made from the layout.
struct Json {
    file: &'static str,
    document: fn(&Layout, &AssetLibrary) -> serde_json::Value,
}

impl SceneExporter for Json {
    fn file_name(&self) -> &'static str {
        self.file
    }

    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary, _context: &SceneContext) -> Result<()> {
        let doc = (self.document)(layout, library);
        let bytes =
            serde_json::to_vec_pretty(&doc).map_err(|e| crate::PipelineError::Other(format!("{}: {e}", self.file)))?;
        Ok(imaginarium_indexer::store::write_atomic(path, &bytes)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_round_trip_by_name_and_write_distinct_files() {
        for &f in SceneFormat::ALL {
            assert_eq!(f.name().parse::<SceneFormat>().unwrap(), f);
            assert_eq!(serde_json::to_value(f).unwrap(), f.name());
        }
        let files: std::collections::BTreeSet<_> = SceneFormat::ALL.iter().map(|f| f.exporter().file_name()).collect();
        assert_eq!(files.len(), SceneFormat::ALL.len());
        assert!(
            "usdz"
                .parse::<SceneFormat>()
                .unwrap_err()
                .contains("layout-json, glb, usda, scene-state, 3d-front")
        );
    }
}
