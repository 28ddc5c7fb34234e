use crate::model::ModelError;

/// Errors of recognition. Observation errors name the observation (0-based count of observations
/// given to the recognizer), its step index and the offending field; the recognizer is unchanged.
#[derive(Debug, thiserror::Error)]
pub enum RecognizeError {
    #[error("observation {index} (step {step}): {what} is {value}, not a finite number")]
    NotFinite {
        index: usize,
        step: u64,
        what: &'static str,
        value: f32,
    },
    #[error(
        "observation {index} (step {step}): position ({x}, {y}) is outside the map (x in [{}, {}], y in [{}, {}])",
        min[0], max[0], min[1], max[1]
    )]
    OutsideMap {
        index: usize,
        step: u64,
        x: f32,
        y: f32,
        min: [f32; 2],
        max: [f32; 2],
    },
    #[error("observation {index} (step {step}): action {what} = {value} is outside [-1, 1]")]
    ActionRange {
        index: usize,
        step: u64,
        what: &'static str,
        value: f32,
    },
    #[error(
        "observation {index}: step {step} does not come after step {previous}: step indices must increase"
    )]
    StepOrder {
        index: usize,
        step: u64,
        previous: u64,
    },
    #[error("observation {index}: {what} has {got} values, expected {expected}")]
    WrongDims {
        index: usize,
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("observation {index} (step {step}): the model failed: {source}")]
    Model {
        index: usize,
        step: u64,
        source: ModelError,
    },
    #[error("model: {0}")]
    ModelSetup(#[from] ModelError),
    #[error("candidate goal {index}: {reason}")]
    BadGoal { index: usize, reason: String },
    #[error("no candidate goals: a recognition task needs at least one")]
    NoGoals,
    #[error("{what}: {reason}")]
    Config { what: &'static str, reason: String },
    /// An observation file that is not a valid trajectory file (names the file, line, column).
    #[error(transparent)]
    Trajectory(#[from] gdgr_core::trajectory::TrajectoryError),
    #[error(transparent)]
    Sim(#[from] gdgr_sim::SimError),
    #[error(transparent)]
    Core(#[from] gdgr_core::CoreError),
}

pub type Result<T, E = RecognizeError> = std::result::Result<T, E>;
