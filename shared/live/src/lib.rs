//! gdgr-live: one live recognition task in process, the RecognitionInferencePhase without IPC.
//!
//! Reading order: [`models`] (policy id -> goal policy, combined per task into one
//! `GoalModel`), [`task`] (one task's recognizer fed wire observations: posteriors, counts and
//! the outcome). The recognizer service (`services/recognizer`) routes iceoryx2 messages to a
//! [`LiveTask`] per task; `gdgr bench recognize` times the same calls in process.
//!
//! **Architecture invariant:** no ports, no threads, no clocks other than the task's own timing:
//! the recognition itself is `gdgr-recognize`, the wire types are `gdgr-msg`'s, and this crate
//! only turns one into the other.

#![forbid(unsafe_code)]

pub mod models;
pub mod task;

pub use models::{GC_POLICY_ID, Models, ModelsError, TaskModel};
pub use task::{LiveTask, Skip, TaskRefusal};
