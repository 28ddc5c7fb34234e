//! gdgr-learn: goal-conditioned SAC + Hindsight Experience Replay on burn (flex CPU backend).
//!
//! This is gdgr's `InitInformationStatePhase`: one goal-conditioned policy per maze, trained once.
//! Its entry point in one process is [`init_information_state`] ([`init`]); across processes the
//! learner service drives the same [`train_loop`].
//!
//! Reading order: [`config`] (every hyperparameter), [`nets`] (actor, twin critics, input
//! scaling), [`dist`] (tanh-Gaussian, on tensors and on the host), [`her`] (replay + hindsight
//! relabelling), [`sac`] (one update), [`trainer`] (the learner's state and its steps),
//! [`train_loop`] (the one training loop: collect, store, sample with HER, update, evaluate,
//! checkpoint), [`run_dir`] (the run folder on disk), [`eval`], [`policy`] (inference API for the
//! recognizer), [`distributed`] (training across processes), [`bench`].

pub mod agent;
pub mod bc;
pub mod bench;
pub mod config;
pub mod dist;
pub mod distributed;
pub mod encoder;
pub mod error;
pub mod eval;
pub mod finetune;
pub mod goal_model;
pub mod her;
pub mod host_actor;
pub mod init;
pub mod mazes;
pub mod nets;
pub mod policy;
pub mod run_dir;
pub mod sac;
pub mod shipped;
pub mod train_loop;
pub mod trainer;

/// The simulator the trainer and evaluation run on.
pub(crate) use gdgr_sim as sim;

pub use bench::{BenchReport, bench_config, bench_detailed, bench_updates};
pub use config::{HerStrategy, LearnerConfig};
pub use distributed::{
    Episode, EpisodeAssembler, FlatWeights, Rollout, RolloutConfig, RolloutStep, actor_layout_id,
};
pub use encoder::{Encoder, InputKind, LocalEncoder, LocalSpec};
pub use error::{LearnError, Result};
pub use eval::{EpisodeOutcome, EvalReport, evaluate, evaluate_episodes, summarize};
pub use finetune::{
    FineTuneReport, FineTuneSpec, fine_tune, for_domain, pack_policy, pack_policy_dir,
    pack_policy_files, train_for_domain, unpack_policy_to_dir,
};
pub use goal_model::{GC_POLICY_MODEL, PolicyGoalModel};
pub use init::{EXPORT_EPISODES, InitOutcome, InitSpec, NewRun, init_information_state};
pub use nets::InputScaling;
pub use policy::{ActorOut, Policy, PolicyMeta};
pub use run_dir::CurvePoint;
pub use shipped::{PolicySource, SHIPPED_POLICY_DIR, TRANSFER_POLICY_DIR, load_policy};
pub use train_loop::{
    Evaluation, Event, Experience, Finish, InlineEnvs, Progress, Schedule, train,
};
pub use trainer::Trainer;

/// Worker threads the flex backend uses (rayon's pool: `RAYON_NUM_THREADS` or all cores).
pub fn backend_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
}

/// Keeps freed tensor buffers in the heap instead of returning them to the OS.
///
/// burn's flex backend allocates a fresh buffer for every tensor op; with glibc's defaults each
/// buffer over 128 KiB is a new `mmap` (page faults, zeroing) and is unmapped when dropped.
/// Raising the mmap and trim thresholds makes them reuse heap memory: measured 10-40% more
/// updates/s at the paper's sizes. Process-wide; called by [`Trainer::new`] and the benchmark;
/// a no-op off glibc.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes glibc allocator tunables; any values are valid.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
                libc::mallopt(libc::M_TOP_PAD, 64 << 20);
            }
        });
    }
}
