//! Errors of gdgr-adapt: each names what failed and where.

#[derive(Debug, thiserror::Error)]
pub enum AdaptError {
    #[error("adapt config {origin}: {reason}")]
    Config { origin: String, reason: String },
    #[error("GC policy {path}: {source}")]
    Policy {
        path: String,
        #[source]
        source: gdgr_learn::LearnError,
    },
    #[error("{0}")]
    Learn(#[from] gdgr_learn::LearnError),
    #[error("{0}")]
    Store(#[from] gdgr_store::StoreError),
    #[error("simulator: {0}")]
    Sim(String),
    #[error("domain: {0}")]
    Core(#[from] gdgr_core::CoreError),
}

pub type Result<T> = std::result::Result<T, AdaptError>;
