//! gdgr-recognize: the RecognitionInferencePhase of GDGR. An online posterior over candidate
//! goals, one update per observation, from actions, from states only, and across gaps.
//!
//! Reading order: [`model`] (the [`GoalModel`] trait a learned policy implements), [`math`]
//! (clipped and tanh-squashed Gaussian likelihoods), [`recognizer`] (the online update),
//! [`dynamics`] (actions recovered from consecutive states),
//! [`expert_model`] (the true generative model of expert traces), [`geodesic`] (shortest paths
//! for its value), [`grlibs`] (the peer's scores and benchmark tasks), [`trace`] and [`eval`]
//! (traces, observability sampling, whole-trace recognition and metrics), [`csvio`] (files).
//!
//! This crate does not depend on the learner: the learned policy plugs in through [`GoalModel`].

#![forbid(unsafe_code)]

pub mod calibration;
pub mod csvio;
pub mod dynamics;
pub mod error;
pub mod eval;
pub mod expert_model;
pub mod geodesic;
pub mod grlibs;
pub mod marginal;
pub mod math;
pub mod model;
pub mod observer;
pub mod recognizer;
pub mod trace;

pub use calibration::{
    Calibration, CalibrationError, ECE_BINS, Forecast, LOG_LOSS_FLOOR, ReliabilityBin, brier,
    calibration, ece, ece_floor, log_loss, reliability,
};
pub use csvio::{read_observations_csv, write_observations_csv};
pub use error::{RecognizeError, Result};
pub use eval::{
    Case, Metrics, RecognitionResult, StableFrom, metrics, recognize, recognize_in_maze,
    recognize_trace_in_maze,
};
pub use expert_model::{ExpertModel, ExpertModelConfig};
pub use grlibs::{GR_LIBS_OBSERVABILITY, GrLibsTask, gr_libs_tasks};
pub use math::{tanh_gaussian_log_lik, tanh_gaussian_log_prob};
pub use model::{GoalModel, ModelError, discounted_value_to_steps};
pub use recognizer::{
    Belief, HistoryEntry, Observation, Recognizer, RecognizerConfig, Scorer, ValueEvidence,
};
pub use trace::{Trace, expert_trace, expert_trace_with, prefix, run_trace, sorted_random_subset};
