//! The crate's one error type.

/// Errors raised by validation and conversion of shared data.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A field holds a value outside what the contract allows.
    #[error("invalid {field}: {reason}")]
    Invalid { field: String, reason: String },
    /// Arrow rejected a batch (wrong column type or length).
    #[error("arrow: {0}")]
    Arrow(#[from] arrow::error::ArrowError),
    /// A JSON column or document could not be (de)serialised.
    #[error("json in {what}: {source}")]
    Json {
        what: String,
        #[source]
        source: serde_json::Error,
    },
}

impl Error {
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
