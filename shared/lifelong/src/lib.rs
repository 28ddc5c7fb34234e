//! The main job (`gdgr run`): lifelong GDGR over a sequence of tasks, through the running
//! services.
//!
//! For each task T_t of the sequence (`config/tasks/four_rooms.toml`): GoalsAdaptationPhase on
//! the adapter (cache hit, zero-shot or fine-tune per goal), then the observed agent runs in the
//! simulator process and streams its trace over the live feed, the recognizer updates its
//! posterior on every observation (RecognitionInferencePhase) and, at the end of the trace,
//! hands the outcome to the store owner (UpdateInformationStatePhase). This crate only drives
//! and reports: it holds no model and never opens the store.
//!
//! **Architecture invariant:** a client of the services. No simulation, learning, recognition
//! or storage logic lives here; everything goes through gdgr-msg's services.

#![forbid(unsafe_code)]

pub mod client;
pub mod config;
pub mod plan;
pub mod report;
pub mod system;

pub use client::{
    DecisionRow, DomainRow, PREFIX_LEVELS, Services, TaskContext, TaskResult, prefix_correct,
    run_task, settled_fraction,
};
pub use config::{DEFAULT_TASKS_FILE, DEFAULT_TASKS_TOML, TaskSequence};
pub use plan::{Plan, PlannedTask, RefusedTask, domain_of, plan};
