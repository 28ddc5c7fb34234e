//! Errors of the learner: every message names the file, field or setting at fault.

/// Errors of gdgr-learn.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A bad or unreadable learner configuration.
    #[error("learner config: {0}")]
    Config(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// A checkpoint, policy or metadata file is missing, malformed or does not match.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The simulator refused a request.
    #[error("simulator: {0}")]
    Sim(String),
    /// The maze or environment settings are invalid.
    #[error("domain: {0}")]
    Core(#[from] gdgr_core::CoreError),
}

/// Result of gdgr-learn.
pub type Result<T> = std::result::Result<T, LearnError>;

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
    move |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    }
}
