//! The guide sources and perception backends a runner can be configured with, by name. Adding one
//! is a file implementing [`GuideSource`] or [`Perception`], a variant below and its arm in `open`.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::http_images::{HttpImageGuide, HttpImagesConfig};
use super::image::{ExactFiles, ImageGuide};
use super::models::ModelPerception;
use super::procedural::ProceduralGuide;
use super::{GuideSource, Perception};
use crate::{PipelineError, Result};

/// A guide source by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum GuideSourceKind {
    /// Scenes composed from a prompt out of the library and rendered; the true layout comes along.
    Procedural,
    /// A user's image, seen through a perception backend.
    Image,
    /// A picture drawn for the prompt by an OpenAI-compatible image generator
    /// (`[guide.http-images]`), seen through the `models` perception.
    HttpImages,
}

/// A perception backend by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum PerceptionKind {
    /// Depth, masks and labels from the user's files.
    ExactFiles,
    /// Each stage from the user's file where given, else from the model configured for it
    /// (`[perception]` in `imaginarium.toml`); with no model configured, the same as `exact-files`.
    Models,
}

/// What opening a source may need.
#[derive(Clone)]
pub struct SourceConfig<'a> {
    /// The library procedural scenes are composed from.
    pub catalog: &'a Path,
    /// How the `image` source sees a picture.
    pub perception: PerceptionKind,
    /// The `models` perception, loaded once and shared by every source that sees through it.
    pub models: Arc<ModelPerception>,
    /// The image generator of the `http-images` source.
    pub http_images: Option<&'a HttpImagesConfig>,
}

impl From<imaginarium_shared::job::PromptGuide> for GuideSourceKind {
    fn from(g: imaginarium_shared::job::PromptGuide) -> Self {
        match g {
            imaginarium_shared::job::PromptGuide::Procedural => GuideSourceKind::Procedural,
            imaginarium_shared::job::PromptGuide::HttpImages => GuideSourceKind::HttpImages,
        }
    }
}

crate::names::named_enum!(GuideSourceKind, "a guide source", [Procedural => "procedural", Image => "image", HttpImages => "http-images"]);
crate::names::named_enum!(PerceptionKind, "a perception backend", [ExactFiles => "exact-files", Models => "models"]);

impl GuideSourceKind {
    pub fn open(self, config: &SourceConfig<'_>) -> Result<Box<dyn GuideSource>> {
        Ok(match self {
            GuideSourceKind::Procedural => Box::new(std::sync::Mutex::new(ProceduralGuide::new(config.catalog)?)),
            GuideSourceKind::Image => Box::new(ImageGuide {
                perception: config.perception.open(config)?,
            }),
            GuideSourceKind::HttpImages => {
                let endpoint = config.http_images.ok_or_else(|| {
                    PipelineError::Input(
                        "the http-images guide source needs [guide.http-images] with base_url and model in imaginarium.toml (docs/backends.md)".into(),
                    )
                })?;
                Box::new(HttpImageGuide::open(endpoint, config.models.clone())?)
            }
        })
    }
}

impl PerceptionKind {
    pub fn open(self, config: &SourceConfig<'_>) -> Result<Box<dyn Perception>> {
        Ok(match self {
            PerceptionKind::ExactFiles => Box::new(ExactFiles),
            PerceptionKind::Models => Box::new(config.models.clone()),
        })
    }
}

/// Opens the named source, with the known names in the error.
pub fn open_source(name: &str, config: &SourceConfig<'_>) -> Result<Box<dyn GuideSource>> {
    name.parse::<GuideSourceKind>()
        .map_err(PipelineError::Input)?
        .open(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_by_name_and_unknown_names_list_the_known() {
        for k in GuideSourceKind::ALL {
            assert_eq!(k.name().parse::<GuideSourceKind>().unwrap(), *k);
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
        for k in PerceptionKind::ALL {
            assert_eq!(k.name().parse::<PerceptionKind>().unwrap(), *k);
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
        let e = "dreams".parse::<GuideSourceKind>().unwrap_err();
        assert!(e.contains("procedural, image, http-images"), "{e}");
    }

    #[test]
    fn the_image_source_sees_through_its_perception_and_needs_an_image() {
        let config = SourceConfig {
            catalog: Path::new("/nonexistent"),
            perception: PerceptionKind::ExactFiles,
            models: Arc::new(ModelPerception::files_only()),
            http_images: None,
        };
        let source = GuideSourceKind::Image.open(&config).unwrap();
        assert_eq!(source.name(), "image");
        let e = source.guide(&Default::default()).err().unwrap().to_string();
        assert!(e.contains("needs a guide image"), "{e}");
        let request = super::super::GuideRequest {
            image: Some(super::super::image::ImageGuideFiles {
                image: "/nonexistent/guide.png".into(),
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = source.guide(&request).err().unwrap().to_string();
        assert!(e.contains("/nonexistent/guide.png"), "{e}");
        let e = open_source("dreams", &config).err().unwrap().to_string();
        assert!(e.contains("known: procedural, image"), "{e}");
        let e = GuideSourceKind::HttpImages.open(&config).err().unwrap().to_string();
        assert!(e.contains("[guide.http-images]"), "{e}");
    }
}
