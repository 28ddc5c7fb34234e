//! gdgr-recognizer: the RecognitionInferencePhase as a live service.
//!
//! [`service`] is the loop over `recognize`, `feed/<task>`, `posterior/<task>` and `outcome`;
//! each active task is a [`gdgr_live::LiveTask`] (the per-task logic, testable without IPC, lives
//! in `shared/live`).
//!
//! **Architecture invariant:** the recognition itself is `gdgr-recognize` and the per-task logic
//! `gdgr-live`; this crate only routes wire messages to them and their answers back.

#![forbid(unsafe_code)]

pub mod service;
pub mod waiting;

pub use service::{ServeConfig, Service, Stats};
