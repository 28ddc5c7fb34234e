/// Errors of the simulator. Every variant names the world or the input that was wrong and its value.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("world {world}: action ({}, {}) is not finite", action[0], action[1])]
    NonFiniteAction { world: usize, action: [f32; 2] },
    #[error("{what} ({}, {}) is not finite", value[0], value[1])]
    NonFiniteState { what: &'static str, value: [f32; 2] },
    #[error("{what}: expected {expected} items, got {got}")]
    WrongLength {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("world index {index} is out of range: the batch has {len} worlds")]
    WorldIndex { index: usize, len: usize },
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    #[error(transparent)]
    Core(#[from] gdgr_core::CoreError),
    /// A rollout file that is not a valid trajectory file (names the file, line, column).
    #[error(transparent)]
    Trajectory(#[from] gdgr_core::trajectory::TrajectoryError),
    #[error("replay data {path}: seq {seq}, t {t}: {reason}")]
    Replay {
        path: String,
        seq: u32,
        t: u32,
        reason: String,
    },
}

pub type Result<T, E = SimError> = std::result::Result<T, E>;
