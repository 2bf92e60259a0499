//! The indexer's error type: every variant names the file or asset it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum IndexerError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot read model: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("{what}: {source}")]
    Invalid {
        what: String,
        #[source]
        source: imaginarium_shared::Error,
    },
    #[error("{path}: bad metadata: {reason}")]
    Metadata { path: PathBuf, reason: String },
    #[error("{path}: parquet: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: parquet::errors::ParquetError,
    },
    #[error("{path}: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: imaginarium_shared::Error,
    },
    #[error("{path}: image: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("{0}")]
    Other(String),
}

impl IndexerError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IndexerError::Io {
            path: path.into(),
            source,
        }
    }
    pub fn model(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        IndexerError::Model {
            path: path.into(),
            reason: reason.into(),
        }
    }
    pub fn metadata(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        IndexerError::Metadata {
            path: path.into(),
            reason: reason.into(),
        }
    }
}

pub type Result<T, E = IndexerError> = std::result::Result<T, E>;
