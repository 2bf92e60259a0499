//! The pipeline's error type: each variant says which input or stage was wrong.

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("bad guide input: {0}")]
    Input(String),
    /// The catalog, the index or a Parquet table: the message names the file and what was wrong.
    #[error(transparent)]
    Indexer(imaginarium_indexer::IndexerError),
    /// A perception model could not be loaded or run, or answered tensors of the wrong shape: the
    /// worker's configuration, not the job, is at fault.
    #[error("perception backend: {0}")]
    Backend(String),
    #[error("render: {0}")]
    Render(#[from] imaginarium_indexer::render::RenderError),
    /// A file could not be read or written (a full disk, a read-only dataset; the message names
    /// the path): worth a retry.
    #[error("file system: {0}")]
    Io(String),
    #[error("{0}")]
    Other(String),
}

pub type Result<T, E = PipelineError> = std::result::Result<T, E>;

/// File-system errors are about where they happened (a full dataset disk is not the asset
/// library's fault); everything else the indexer reports keeps its own words.
impl From<imaginarium_indexer::IndexerError> for PipelineError {
    fn from(e: imaginarium_indexer::IndexerError) -> Self {
        match e {
            imaginarium_indexer::IndexerError::Io { .. } => PipelineError::Io(e.to_string()),
            other => PipelineError::Indexer(other),
        }
    }
}
