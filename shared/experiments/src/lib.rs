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
//! - [`view`]: the typed keys of their rows (mode, level); [`table`]: the one table writer
//!   (markdown and CSV) of their reports.
//!
//! - [`report`]: `gdgr eval`, the two evaluations above written out as CSV, markdown and SVG.
//!
//! - [`bench`]: every `gdgr bench` (simulator, adaptation, recognition latency, training speed),
//!   each beside its peer or target in the same run.
//!
//! **Invariant:** experiments call library crates, never link a service crate, and write no
//! store outside a temporary directory; the one bench that needs a live process
//! (`bench::recognize`) starts the `gdgr-recognizer` binary found beside `gdgr` and plays the
//! store owner for it. The CLI only parses arguments and calls in here. Every figure they print
//! is computed in the run.

#![forbid(unsafe_code)]

pub mod bench;
pub mod domain_eval;
pub mod figure3;
pub mod policy_eval;
pub mod report;
pub mod table;
pub mod view;
pub mod zoo_eval;
