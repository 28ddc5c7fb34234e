//! gdgr-recognizer: the RecognitionInferencePhase as a live service.
//!
//! Reading order: [`models`] (policy id -> goal policy, combined per task into one
//! `GoalModel`), [`task`] (one task's recognizer, counts and outcome; no IPC), [`service`]
//! (the loop over `recognize`, `feed/<task>`, `posterior/<task>` and `outcome`).
//!
//! **Architecture invariant:** the recognition itself is `gdgr-recognize`; this crate only
//! routes wire messages to it and its answers back.

#![forbid(unsafe_code)]

pub mod models;
pub mod service;
pub mod task;

pub use models::{GC_POLICY_ID, Models, ModelsError, TaskModel};
pub use service::{ServeConfig, Service, Stats};
pub use task::{LiveTask, Skip, TaskRefusal};
