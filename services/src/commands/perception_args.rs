//! The backend flags every command that makes or reads guides shares: the configuration file and
//! per-stage model overrides (`docs/backends.md`).

use std::path::PathBuf;

use imaginarium_workers::config::Config;
use imaginarium_workers::guide::backends::onnx_depth::OnnxDepthConfig;
use imaginarium_workers::guide::backends::onnx_segmenter::OnnxSegmenterConfig;
use imaginarium_workers::guide::backends::{DepthBackendConfig, SegmentationBackendConfig};
use imaginarium_workers::guide::models::PerceptionConfig;

#[derive(clap::Args, Debug, Clone, Default)]
pub struct PerceptionArgs {
    /// Configuration file choosing the perception backends (default: ./imaginarium.toml if there
    /// is one).
    #[arg(long, env = "IMAGINARIUM_CONFIG")]
    pub config: Option<PathBuf>,
    /// An ONNX depth model (Depth Anything V2 layout), in place of [perception.depth]'s model; its
    /// other settings stay, or take their defaults.
    #[arg(long, env = "IMAGINARIUM_DEPTH_MODEL")]
    pub depth_model: Option<PathBuf>,
    /// An ONNX instance-segmentation model (YOLO-seg layout), in place of
    /// [perception.segmentation]'s model.
    #[arg(long, env = "IMAGINARIUM_SEGMENTATION_MODEL")]
    pub segmentation_model: Option<PathBuf>,
}

impl PerceptionArgs {
    /// The configuration with the flags applied.
    pub fn load(&self) -> anyhow::Result<Config> {
        let (mut config, file) = Config::load(self.config.as_deref())?;
        if let Some(file) = file {
            tracing::info!(config = %file.display(), "configuration read");
        }
        config.perception = self.apply(config.perception);
        Ok(config)
    }

    /// The configured perception with the flags applied.
    pub fn perception(&self) -> anyhow::Result<PerceptionConfig> {
        Ok(self.load()?.perception)
    }

    fn apply(&self, mut p: PerceptionConfig) -> PerceptionConfig {
        if let Some(model) = &self.depth_model {
            p.depth = Some(match p.depth {
                Some(d) => d.with_model(model),
                None => DepthBackendConfig::Onnx(OnnxDepthConfig::new(model)),
            });
        }
        if let Some(model) = &self.segmentation_model {
            p.segmentation = Some(match p.segmentation {
                Some(s) => s.with_model(model),
                None => SegmentationBackendConfig::Onnx(OnnxSegmenterConfig::new(model)),
            });
        }
        p
    }
}
