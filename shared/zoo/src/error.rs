//! Errors of the zoo. File errors name the file and, for the CSV, the line (1 = the header).

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ZooError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: invalid manifest: {source}", path.display())]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{}: line {line}: {reason}", path.display())]
    Csv {
        path: PathBuf,
        line: u64,
        reason: String,
    },
    #[error("{}: {reason}", path.display())]
    Manifest { path: PathBuf, reason: String },
    /// A CSV that is not a valid trajectory file (names the file, line, column).
    #[error(transparent)]
    Trajectory(#[from] gdgr_core::trajectory::TrajectoryError),
    /// A bad argument or setting (generator spec, agent parameters).
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    /// The simulator or a policy failed while running an agent.
    #[error("{0}")]
    Agent(String),
}

pub type Result<T, E = ZooError> = std::result::Result<T, E>;
