//! `imaginarium.toml`: the settings a deployment chooses once — the guide source of prompt jobs
//! and the perception backend of each stage. Read from the file named by `--config` or `IMAGINARIUM_CONFIG`, else from
//! `imaginarium.toml` in the working folder if there is one; relative paths in it are taken from
//! the file's folder. Command-line flags (`--depth-model`, `--segmentation-model`) override it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::guide::http_images::HttpImagesConfig;
use crate::guide::models::PerceptionConfig;
use crate::guide::registry::GuideSourceKind;
use crate::{PipelineError, Result};

/// The file looked for in the working folder when none is named.
pub const DEFAULT_CONFIG_FILE: &str = "imaginarium.toml";
/// Largest configuration file read.
const MAX_CONFIG_BYTES: u64 = 1 << 20;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub guide: GuideSection,
    #[serde(default)]
    pub perception: PerceptionConfig,
}

/// `[guide]`: where prompt jobs' pictures come from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuideSection {
    /// The source of prompt jobs' guides (`--guide-source` overrides it; `procedural` if neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<GuideSourceKind>,
    /// The OpenAI-compatible image generator of the `http-images` source.
    #[serde(default, rename = "http-images", skip_serializing_if = "Option::is_none")]
    pub http_images: Option<HttpImagesConfig>,
}

impl GuideSection {
    /// The source of prompt jobs: the command line's, else the file's, else `procedural`.
    pub fn source_or(&self, flag: Option<GuideSourceKind>) -> GuideSourceKind {
        flag.or(self.source).unwrap_or(GuideSourceKind::Procedural)
    }
}

impl Config {
    /// Parses a configuration whose relative paths are taken from `base`.
    pub fn parse(text: &str, base: &Path) -> std::result::Result<Config, String> {
        let mut config: Config = toml::from_str(text).map_err(|e| e.to_string())?;
        let p = &mut config.perception;
        p.depth = p.depth.take().map(|d| d.resolved(base));
        p.segmentation = p.segmentation.take().map(|s| s.resolved(base));
        p.labels = p.labels.take().map(|l| l.resolved(base));
        p.text_encoder = p.text_encoder.take().map(|t| t.resolved(base));
        for profile in p.profiles.values_mut() {
            profile.depth = profile.depth.take().map(|d| d.resolved(base));
            profile.segmentation = profile.segmentation.take().map(|s| s.resolved(base));
            profile.labels = profile.labels.take().map(|l| l.resolved(base));
        }
        if let Some(images) = &mut config.guide.http_images {
            images.endpoint = images.endpoint.clone().resolved(base);
        }
        Ok(config)
    }

    /// The file at `path`.
    pub fn read(path: &Path) -> Result<Config> {
        let bad = |e: String| PipelineError::Input(format!("configuration {}: {e}", path.display()));
        let text = crate::files::read_capped_text(path, MAX_CONFIG_BYTES).map_err(bad)?;
        let base = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Config::parse(&text, base).map_err(bad)
    }

    /// The named file (which must exist), else `imaginarium.toml` in the working folder if there
    /// is one, else the defaults (no models). Also returns the file read.
    pub fn load(named: Option<&Path>) -> Result<(Config, Option<PathBuf>)> {
        let path = match named {
            Some(p) => Some(p.to_path_buf()),
            None => Some(PathBuf::from(DEFAULT_CONFIG_FILE)).filter(|p| p.is_file()),
        };
        match path {
            Some(p) => Ok((Config::read(&p)?, Some(p))),
            None => Ok((Config::default(), None)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::guide::backends::{DepthBackendConfig, SegmentationBackendConfig};

    #[test]
    fn relative_model_paths_are_the_config_files_and_absolute_ones_stay() {
        let text = r#"
            [perception.depth]
            backend = "onnx"
            model = "models/depth.onnx"
            [perception.segmentation]
            backend = "onnx"
            model = "/opt/models/seg.onnx"
            classes = "names.txt"
        "#;
        let c = Config::parse(text, Path::new("/etc/imaginarium")).unwrap();
        let Some(DepthBackendConfig::Onnx(d)) = &c.perception.depth else {
            panic!()
        };
        assert_eq!(d.model, Path::new("/etc/imaginarium/models/depth.onnx"));
        let Some(SegmentationBackendConfig::Onnx(s)) = &c.perception.segmentation else {
            panic!()
        };
        assert_eq!(s.model, Path::new("/opt/models/seg.onnx"));
        assert_eq!(s.classes.as_deref(), Some(Path::new("/etc/imaginarium/names.txt")));
        let profiled = Config::parse(
            r#"
            [perception.profiles.small.depth]
            backend = "onnx"
            model = "small.onnx"
            output_kind = "relative"
        "#,
            Path::new("/etc/imaginarium"),
        )
        .unwrap();
        let Some(DepthBackendConfig::Onnx(d)) = &profiled.perception.profiles["small"].depth else {
            panic!()
        };
        assert_eq!(d.model, Path::new("/etc/imaginarium/small.onnx"));
        assert!(
            Config::parse("[perceptoin]", Path::new("."))
                .unwrap_err()
                .contains("perceptoin")
        );
    }

    #[test]
    fn a_named_file_must_exist_and_none_named_means_the_defaults() {
        let e = Config::load(Some(Path::new("/nonexistent/imaginarium.toml"))).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/imaginarium.toml"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("imaginarium.toml");
        std::fs::write(&file, "[perception.camera]\nfov_deg = 55\n").unwrap();
        let (c, read) = Config::load(Some(&file)).unwrap();
        assert_eq!((c.perception.camera.fov_deg, read), (Some(55.0), Some(file)));
    }
}
