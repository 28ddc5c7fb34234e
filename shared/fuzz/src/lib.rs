//! Fuzzing of every input parser and wire validator of gdgr, on stable Rust.
//!
//! A [`Target`] feeds one input (`&[u8]`) to a real parser or validator and returns normally
//! whatever the input is: an error is the expected answer to bad input, a panic is a bug. The
//! [`driver`] runs N cases per target: seeded and reproducible, structure-aware (each case is a
//! [`mutate`]d copy of a seed corpus of valid inputs, or random bytes), every case under
//! `catch_unwind` with the panic hook silenced; a panicking input is saved to a file and reported
//! with its target and case number. `gdgr fuzz` is the command line over it; this crate's tests
//! run a short count of every target in CI.
//!
//! Targets (see [`targets`]): trajectory CSV (the one reader, the observation reader of `gdgr
//! recognize`, the rollout reader of `gdgr sim replay`), goal strings (`--goals`,
//! `--goal-cells`), ASCII maze files, the task sequence TOML, the learner config TOML (and its
//! `key=value` overrides), the adapter config TOML, the deployment TOML, the zoo's `gdgr-zoo/1`
//! sets (CSV and JSON manifest), policy folders (`policy.json`, `actor.bpk`, `critic.bpk`), and
//! every wire message of gdgr-msg as raw bytes through the validation its receiver runs.
//!
//! The store's records: `store-records`, through `gdgr_store::fuzz_decode` (gdgr-store's own
//! tests also mutate valid records).

#![forbid(unsafe_code)]

pub mod driver;
pub mod mutate;
pub mod targets;
pub mod wire;

pub use driver::{Finding, FuzzError, Report, RunConfig, run_target};
pub use targets::{Target, find, targets};
