//! The information state of gdgr, IS = <GC policy, cache> (the paper's Algorithms 1 and 2), kept
//! from task to task and from run to run in one sled database.
//!
//! # What is stored
//! One sled tree per record kind; keys are big-endian so that ranges and prefixes select what a
//! reader needs (see [`keys`] for the byte layouts); values are `[format byte] ++ postcard`
//! (see [`records`]), except weights, which are opaque bytes checked against a digest kept in
//! their metadata.
//!
//! | tree | key | value |
//! | --- | --- | --- |
//! | `meta` | names | `kind`, `schema_version` (u32), counters: `next_task_id`, `exp_head`, `exp_next`, `exp_bytes` (u64), `gc_next/<domain>` (u32); the ledger: `ledger_seq`, `count/<tree>` (u64, see [`ledger`]) |
//! | `domains` | domain | [`DomainRecord`]: maze name + ASCII grid, `EnvConfig` as JSON, dynamics hash |
//! | `gc_policies` | domain, version | [`GcPolicyMeta`]: training JSON, evaluation, weights length + digest |
//! | `gc_weights` | domain, version | the weights (never read when listing metadata) |
//! | `goal_evals` | domain, GC version, goal mm | [`GoalEval`]: the cache that makes repeated goals free |
//! | `goal_policies` | domain, parent GC version, goal mm | [`GoalPolicyMeta`]: budget, success before/after |
//! | `goal_policy_weights` | same | the fine-tuned weights |
//! | `tasks` | task id | [`TaskRecord`]: goals, decisions with evidence, g*, posterior summary, timings |
//! | `experiences` | sequence number | [`Experience`]: bounded, oldest dropped first |
//! | `adapted_tasks` | wire task id | [`AdaptedTask`]: goals and decisions of an adapted task, pending its outcome, then the id of its task record (see [`adapted`]) |
//! | `domain_decisions` | domain | [`DomainDecision`]: how the domain got its GC policy (imported, zero-shot, transfer, from scratch), every candidate's measured zero-shot success, the served policy's success, the training spent (see [`domains`]) |
//!
//! # Durability and atomicity
//! Every writer flushes before it returns, so an acknowledged write survives a crash (sled
//! otherwise flushes every 500 ms). [`Store::update_information_state`] (UpdateInformationStatePhase)
//! writes a task and everything it produced in one multi-tree sled transaction: after a crash the
//! store holds either all of it or none of it. The crash test kills a writer process with SIGKILL
//! at random points and checks exactly that.
//!
//! # Ownership across processes
//! sled allows one process per database: it takes an exclusive `flock` on `<dir>/db`, and a second
//! open (from another process, or a second `Store` in the same process) fails, which
//! [`Store::open`] reports as [`StoreError::Locked`]. The design is therefore **one owner
//! process**: the adapter (`services/adapter`, binary `gdgr-adapter`) opens the `Store` once at start-up (the CLI's
//! `--state DIR` / `GDGR_STATE`, default `./gdgr-state`), holds it for its lifetime (share it
//! between threads with `Arc<Store>`; it is `Send + Sync`), and is the only writer. Every other
//! process (recognizer, trainer, CLI commands while a run is active) reaches the information
//! state through messages to the owner (request-response over iceoryx2, built in gdgr-msg): `adapt`
//! (a `GrTask`: the owner decides every goal from the cache, evaluates, fine-tunes, stores the
//! evaluations and goal policies and the task as pending, then replies) and `outcome` (a
//! `TaskOutcome`: the owner runs [`Store::update_information_state`] and acknowledges only after it returned,
//! i.e. after the flush). The recognizer reads the policies it needs from the folders the owner
//! exports at [`export_dir`] (`<state>/exports/<policy_id>/`, `0` = the GC policy in use), a
//! derived cache the owner rebuilds from the store when missing; it never opens the store. Offline
//! commands (`gdgr store inspect | check | migrate`) open the directory themselves and get
//! `Locked` while an owner runs; the owner can run [`Store::verify`] on request instead.
//!
//! # Damage and versions
//! [`Store::open`] refuses another schema version ([`StoreError::SchemaMismatch`], telling the
//! user to run `gdgr store migrate --state DIR`), refuses a database that is not a gdgr store, and
//! never rewrites or deletes what it cannot read. sled recovers from a damaged log by silently
//! dropping its tail; the [`ledger`] (record counts written in every write's transaction, and a
//! copy of them in the file `GDGR_LEDGER` rewritten after every flush) finds that: every open
//! counts the records of every tree and compares, and refuses a store that lost records with
//! [`StoreError::Damaged`], which names the tree, how many records, which tasks and GC policies
//! are lost and how to recover. A damaged record is reported when it is read
//! ([`StoreError::Corrupt`] names the tree and the key) and never skipped silently; the other
//! records stay readable. [`Store::check`] works on a private copy of the directory (never
//! writing to it), decodes everything and lists every damaged record, broken reference and lost
//! record, and names sled's blob files whose CRC fails.
//!
//! # Backups
//! [`backup_dir`] (`gdgr store backup DIR`) copies a store and checks the copy, also while another
//! process owns it (a live copy, checked and retried); the owner backs itself up every
//! `backup_every_tasks` tasks into `<state>/backups/task-<id>/` ([`Store::rotate_backups`]);
//! [`restore`] and [`repair`] (`gdgr store restore DIR`, `gdgr store repair`) put a checked backup
//! in place, moving the replaced files to `<state>/damaged-<ms>/`, and say what the backup lacks.
//! See [`backup`]. [`Store::migrate`]
//! upgrades older schema versions through the step registry in [`migrate`]; a record kind whose
//! layout changed within a schema version is read in its older formats too ([`legacy`]).
//!
//! This crate knows neither the learner nor the simulator: policies are opaque bytes plus metadata.

#![forbid(unsafe_code)]

pub mod adapted;
pub mod backup;
pub mod check;
pub mod domains;
pub mod error;
pub mod fuzz;
pub mod inspect;
pub mod keys;
pub mod ledger;
pub mod legacy;
pub mod migrate;
pub mod observers;
pub mod records;
pub mod store;

pub use adapted::{AdaptedState, AdaptedTask, export_dir, goal_policy_id};
pub use backup::{
    BackupReport, RestoreReport, backup_dir, backups_dir, list_backups, repair, restore,
};
pub use check::{BadRecord, CheckReport, FormatCount, TreeCount};
pub use domains::{
    CandidateEval, DOMAIN_MAZE_FILE, DomainDecision, DomainDecisionKind, DomainOverview,
    domain_export_dir,
};
pub use error::{Result, StoreError};
pub use fuzz::{fuzz_decode, fuzz_targets};
pub use inspect::{DomainSummary, InspectReport, ObserverSummary};
pub use ledger::{LEDGER_FILE, LedgerFile};
pub use migrate::{MIGRATIONS, MigrateReport, MigrationStep, StepReport};
pub use observers::{
    Demonstration, MAX_AGENT_NAME, MAX_DEMOS_PER_AGENT, ObserverRecord, RECENT_TASKS,
    check_agent_name, observer_export_path,
};
pub use records::{
    DecisionKind, DomainId, DomainRecord, Experience, ExperienceSource, Found, GcPolicyMeta,
    GoalDecision, GoalEval, GoalPolicy, GoalPolicyMeta, GoalRef, MAX_POSTERIOR_SAMPLES, PolicyEval,
    PosteriorSample, RefusalReason, TaskId, TaskProducts, TaskRecord, TaskTimings, now_ms,
    summarise_posterior, weights_digest,
};
pub use store::{
    ExperienceLimits, ExperienceStats, SCHEMA_VERSION, Store, StoreOptions, TREES, open_raw,
};

/// The CLI's default store directory (overridden by `--state DIR` and `GDGR_STATE`).
pub const DEFAULT_STATE_DIR: &str = "./gdgr-state";
/// The environment variable naming the store directory.
pub const STATE_ENV: &str = "GDGR_STATE";

/// The store directory: `--state DIR` if given, else `$GDGR_STATE` if set and not empty, else
/// [`DEFAULT_STATE_DIR`].
pub fn state_dir(flag: Option<&std::path::Path>) -> std::path::PathBuf {
    if let Some(p) = flag {
        return p.to_path_buf();
    }
    match std::env::var_os(STATE_ENV) {
        Some(v) if !v.is_empty() => v.into(),
        _ => DEFAULT_STATE_DIR.into(),
    }
}
