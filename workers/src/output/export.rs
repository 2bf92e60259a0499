//! Scene export formats: each writes one file of a scene's folder from its layout, for other tools
//! to load. [`SceneFormat`] is the registry; adding a format is a file implementing
//! [`SceneExporter`], a variant and its arm in [`SceneFormat::exporter`].

use std::path::Path;

use imaginarium_shared::layout::Layout;
use serde::{Deserialize, Serialize};

use super::{write_layout, write_scene_glb};
use crate::Result;
use crate::scene::AssetLibrary;

/// Writes a layout in one format.
pub trait SceneExporter {
    /// The file it writes in a scene's folder.
    fn file_name(&self) -> &'static str;
    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary) -> Result<()>;
}

/// An export format by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum SceneFormat {
    /// `layout.json`: the layout itself, the project's own contract.
    LayoutJson,
    /// `scene.glb`: room surfaces and every placed asset in one glTF 2.0 binary, +Y up.
    Glb,
}

crate::names::named_enum!(SceneFormat, "a scene format", [LayoutJson => "layout-json", Glb => "glb"]);

impl SceneFormat {
    pub fn exporter(self) -> Box<dyn SceneExporter> {
        match self {
            SceneFormat::LayoutJson => Box::new(LayoutJson),
            SceneFormat::Glb => Box::new(Glb),
        }
    }
}

/// Writes the layout in every format of `formats` into `dir`.
pub fn export_scene(dir: &Path, layout: &Layout, library: &mut AssetLibrary, formats: &[SceneFormat]) -> Result<()> {
    for format in formats {
        let exporter = format.exporter();
        exporter.export(&dir.join(exporter.file_name()), layout, library)?;
    }
    Ok(())
}

struct LayoutJson;

impl SceneExporter for LayoutJson {
    fn file_name(&self) -> &'static str {
        "layout.json"
    }

    fn export(&self, path: &Path, layout: &Layout, _library: &mut AssetLibrary) -> Result<()> {
        write_layout(path, layout)
    }
}

struct Glb;

impl SceneExporter for Glb {
    fn file_name(&self) -> &'static str {
        "scene.glb"
    }

    fn export(&self, path: &Path, layout: &Layout, library: &mut AssetLibrary) -> Result<()> {
        write_scene_glb(path, layout, library)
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
        assert!("usdz".parse::<SceneFormat>().unwrap_err().contains("layout-json, glb"));
    }
}
