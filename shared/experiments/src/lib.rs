//! gdgr-experiments: experiments over the library crates, kept out of the binaries.
//!
//! - [`zoo_eval`]: recognition of the zoo's observed agents (`tests/data/zoo`, styles we tuned
//!   on and styles held out of all tuning): accuracy beside each style's true-model ceiling,
//!   log-loss, Brier score and expected calibration error per observability level and mode,
//!   reliability diagrams; and the learning curve of the observer model along a task sequence.
//!
//! - [`figure3`]: the paper's Figure 3, the goal-conditioned learning curve against goal-directed
//!   SAC+HER trained from scratch for one goal (`gdgr figure3`).
//!
//! - [`policy_eval`]: the recognizer as deployed with the GC policy on traces made in our
//!   simulator (the expert at three noise levels and the GC policy itself; gr_libs and random
//!   tasks) beside each agent's true-model ceiling: `gdgr eval --synthetic`.
//!
//! **Invariant:** experiments only read files and call library crates; no IPC, no services, no
//! store writes outside a temporary directory. Every figure they print is computed in the run.

#![forbid(unsafe_code)]

pub mod figure3;
pub mod policy_eval;
pub mod zoo_eval;
