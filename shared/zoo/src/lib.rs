//! gdgr-zoo: the development zoo of observed agents that are NOT our policy, and its file format.
//!
//! The recognizer is tuned on our own agents; users observe other agents. This crate makes a
//! reproducible zoo of agent styles and stores it as files (`tests/data/zoo/<map>/<style>.{csv,json}`):
//!
//! - [`format`]: the `gdgr-zoo/1` format (a CSV of logger rows, a JSON manifest), strict
//!   validation on read (every error names the file, the CSV line and what is wrong);
//! - [`agents`]: the agents: [`agents::WaypointAgent`] (8-connected A* with random tie-breaks,
//!   pure pursuit, velocity P control), [`agents::DetourAgent`] (detours through another cell,
//!   hesitations, PD on 4-connected cell centres), [`agents::PolicyAgent`] (another trained GC
//!   policy sampling stochastically), and our PD expert;
//! - [`generate`]: the seeded, deterministic generator of one set (map x style x noise levels).
//!
//! **Invariant:** the zoo only produces and reads observations. It must never depend on the
//! recognizer's scoring internals (it uses `gdgr_recognize` only for `Observation`, `Trace`,
//! `run_trace`, `expert_trace` and the gr_libs task list) nor on any service, IPC or the store;
//! and it never tunes an agent on recognition results. Same spec, same bytes.

#![forbid(unsafe_code)]

pub mod agents;
pub mod error;
pub mod format;
pub mod generate;

pub use agents::{
    DetourAgent, DetourParams, ERRAND_PROBABILITY, PolicyAgent, WaypointAgent, WaypointParams,
};
pub use error::{Result, ZooError};
pub use format::{
    FORMAT, ZooManifest, ZooSet, ZooTrace, ZooTraceMeta, list_maps, list_styles, read_set,
    write_set,
};
pub use generate::{GenerateSpec, Style, generate};
