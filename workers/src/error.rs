//! The pipeline's error type: each variant says which input or stage was wrong.

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("bad guide input: {0}")]
    Input(String),
    #[error("asset library: {0}")]
    Library(#[from] imaginarium_indexer::IndexerError),
    #[error("render: {0}")]
    Render(#[from] imaginarium_indexer::render::RenderError),
    #[error("{0}")]
    Other(String),
}

pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
