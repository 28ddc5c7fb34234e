//! `gdgr bench ...`: the speed figures, each printed as medians over repeated runs beside its
//! peer or target in the same run. Nothing is asserted (the machines are noisy): each `run`
//! prints what it measured.
//!
//! - [`sim`]: environment steps per second against MuJoCo PointMaze;
//! - [`adapt`]: time to ready a task (fresh evaluations, cache hits, one fine-tune);
//! - [`domain_ready`]: a new domain's first task ready when a stored policy serves it zero-shot;
//! - [`recognize`]: per-observation recognition latency, in process and end to end over iceoryx2
//!   through a real `gdgr-recognizer` process, and its CPU use while idle;
//! - [`load`]: many concurrent tasks, each with its own feed at a fixed rate, through
//!   recognizer workers: latency, loss, CPU and memory ([`process`] holds what both live
//!   benches share);
//! - [`train`]: SAC+HER updates per second against stable-baselines3, with FLOP efficiency;
//! - [`transfer`]: the transferable GC policy zero-shot on held-out mazes, and the time to 90%
//!   success fine-tuning it against training from scratch on one of them.
//!
//! Each bench's options are a `clap::Args` struct here, flattened into `gdgr bench`'s
//! subcommands by the CLI, so an option and its documented default live in one place.

pub mod adapt;
pub mod domain_ready;
pub mod gateway;
pub mod gateway_rollouts;
pub mod load;
pub mod process;
pub mod recognize;
pub mod sim;
pub mod train;
pub mod transfer;
