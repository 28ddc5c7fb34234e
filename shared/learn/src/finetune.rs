//! Few-shot fine-tuning of GoalsAdaptationPhase: a copy of the goal-conditioned policy (actor and
//! twin critics, warm-started, with the GC policy's entropy coefficient) trained with SAC + HER on
//! one goal for a budget of gradient updates; and policy folders packed as bytes, so that the store
//! (which knows no burn) can keep a policy as opaque weights.
//!
//! The fine-tune runs the ordinary [`Trainer`] on the environment with the goal fixed
//! (`GoalMode::Fixed`, random starts): every training episode aims at the goal, HER still
//! relabels with achieved goals, and the warm start means the collection acts with the GC policy
//! from the first step after `learning_starts` (a short random warm-up that fills the buffer).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use burn::module::Module;
use gdgr_core::env::GoalMode;
use gdgr_core::{EnvConfig, Maze};
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
use crate::encoder::Encoder;
use crate::error::{LearnError, Result, io_err};
use crate::policy::{Policy, PolicyMeta, load_module, write_atomic};
use crate::train_loop::Progress;
use crate::trainer::Trainer;

/// The settings of one fine-tune (the adapter's `[adapt]` config supplies them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FineTuneSpec {
    /// Gradient updates (the budget).
    pub updates: u64,
    /// Env transitions with random actions before updating (fills the buffer).
    pub learning_starts: u64,
    /// Parallel training worlds.
    pub num_envs: usize,
    /// Replay capacity, transitions (smaller than a full training run's).
    pub buffer_size: usize,
    pub seed: u64,
}

/// What a fine-tune did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FineTuneReport {
    pub updates: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Success rate of the last (up to 100) training episodes.
    pub train_success_rate: f32,
    pub wall_secs: f64,
}

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh, unique scratch folder under the system temp dir (removed by [`ScratchDir`]'s drop).
struct ScratchDir(PathBuf);

impl ScratchDir {
    fn new(what: &str) -> Result<Self> {
        let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let p =
            std::env::temp_dir().join(format!("gdgr-{what}-{}-{n}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        Ok(Self(p))
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Trainer {
    /// A trainer whose actor, critics and critic target start from the policy folder `policy_dir`
    /// ([`Policy::save`] format; same network sizes and input scaling required) and whose entropy
    /// coefficient starts at `alpha` (the GC policy's, [`PolicyMeta::alpha`]): fine-tuning
    /// continues the GC policy instead of starting over. The optimizers start fresh. burnpack
    /// reads weights lazily, so the folder must stay in place while the trainer lives.
    pub fn warm_start(
        cfg: LearnerConfig,
        maze: Maze,
        env_cfg: EnvConfig,
        seed: u64,
        policy_dir: &Path,
        alpha: f32,
    ) -> Result<Self> {
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(LearnError::Config(format!(
                "warm start: entropy coefficient {alpha} must be a positive number"
            )));
        }
        let meta: PolicyMeta = crate::policy::read_json(&policy_dir.join("policy.json"))?;
        let mut t = Trainer::new(cfg, maze, env_cfg, seed)?;
        if meta.config.input != t.cfg.input {
            return Err(LearnError::Checkpoint(format!(
                "warm start from {}: its input is {} but the trainer's is {}",
                policy_dir.display(),
                meta.config.input.name(),
                t.cfg.input.name()
            )));
        }
        if let (Encoder::Global(mine), Encoder::Global(theirs)) = (&t.sac.encoder, meta.encoder()?)
        {
            if mine.input_dim() != theirs.input_dim()
                || mine.velocity_scale != theirs.velocity_scale
            {
                return Err(LearnError::Checkpoint(format!(
                    "warm start from {}: its input scaling {theirs:?} does not fit the trainer's {mine:?} (another relative_goal_input)",
                    policy_dir.display(),
                )));
            }
            // A global policy of another maze (transfer) keeps the input scaling it was trained
            // with: its network reads positions as it learned to.
            t.sac.encoder = Encoder::Global(theirs);
            t.encoders = vec![t.sac.encoder.clone()];
        }
        // A local policy reads the trainer's maze with its own feature set (the same config).
        if t.sac.encoder.layout_descriptor() != meta.encoder()?.layout_descriptor() {
            return Err(LearnError::Checkpoint(format!(
                "warm start from {}: its input ({}) differs from the trainer's ({})",
                policy_dir.display(),
                meta.encoder()?.layout_descriptor(),
                t.sac.encoder.layout_descriptor()
            )));
        }
        // Loading into the trainer's modules puts the weights on its autodiff device (the same
        // path as resuming a checkpoint).
        t.sac.actor = load_module(t.sac.actor.clone(), &policy_dir.join("actor.bpk"))?;
        t.sac.critic = load_module(t.sac.critic.clone(), &policy_dir.join("critic.bpk"))?;
        t.sac.critic_target = t.sac.critic.valid();
        t.sac.log_alpha = f64::from(alpha).ln();
        Ok(t)
    }
}

/// The environment of a fine-tune on `goal`: the GC policy's settings with the goal fixed.
pub fn goal_env(env: &EnvConfig, goal: [f32; 2]) -> EnvConfig {
    EnvConfig {
        goal: GoalMode::Fixed(goal),
        ..env.clone()
    }
}

/// Fine-tunes a copy of the GC policy in folder `gc_dir` (with its metadata `meta`) on `goal` in `maze` for
/// `spec.updates` gradient updates; returns the tuned policy, its metadata (for
/// [`Policy::save`]) and what the run did. `observer` sees the trainer's progress every 100
/// updates.
pub fn fine_tune(
    gc_dir: &Path,
    meta: &PolicyMeta,
    maze: &Maze,
    goal: [f32; 2],
    spec: &FineTuneSpec,
    observer: &mut dyn FnMut(&Progress),
) -> Result<(Policy, PolicyMeta, FineTuneReport)> {
    meta.check_matches(maze, &meta.env)?;
    maze.check_free("fine-tune goal", goal, 0.0)?;
    if spec.updates == 0 || spec.num_envs == 0 {
        return Err(LearnError::Config(format!(
            "fine-tune: updates ({}) and num_envs ({}) must be at least 1",
            spec.updates, spec.num_envs
        )));
    }
    let cfg = LearnerConfig {
        learning_starts: spec.learning_starts,
        num_envs: spec.num_envs,
        buffer_size: spec.buffer_size.max(meta.config.batch_size),
        eval_every: 0,
        checkpoint_every: 0,
        ..meta.config.clone()
    };
    let env = goal_env(&meta.env, goal);
    let mut t = Trainer::warm_start(cfg, maze.clone(), env, spec.seed, gc_dir, meta.alpha)?;
    t = t.with_command(format!(
        "fine-tune on goal ({:.3}, {:.3}) for {} updates from GC policy of {} updates",
        goal[0], goal[1], spec.updates, meta.updates
    ));
    let report = run_for_report(&mut t, spec.updates, observer)?;
    let mut out_meta = t.policy_meta(None);
    // The tuned policy serves the goal under the GC policy's (random-goal) evaluation settings.
    out_meta.env = meta.env.clone();
    out_meta.updates = meta.updates + report.updates;
    Ok((t.policy(), out_meta, report))
}

/// Transfer for DomainAdaptationPhase: continues the GC policy in folder `gc_dir` (with its
/// metadata `meta`, possibly trained on another maze) on `maze` with random goals (the
/// goal-conditioned task of `env`) for `spec.updates` gradient updates, keeping the policy's
/// input scaling; with `gc_dir` `None` the same run starts from random weights (training from
/// scratch, `cfg` the learner settings). Returns the policy for `maze` (its metadata names
/// `maze` and `env`), and what the run did.
pub fn train_for_domain(
    from: Option<(&Path, &PolicyMeta)>,
    cfg: &LearnerConfig,
    maze: &Maze,
    env: &EnvConfig,
    spec: &FineTuneSpec,
    observer: &mut dyn FnMut(&Progress),
) -> Result<(Policy, PolicyMeta, FineTuneReport)> {
    if spec.updates == 0 || spec.num_envs == 0 {
        return Err(LearnError::Config(format!(
            "domain training: updates ({}) and num_envs ({}) must be at least 1",
            spec.updates, spec.num_envs
        )));
    }
    let base = from.map_or(cfg, |(_, m)| &m.config);
    let cfg = LearnerConfig {
        learning_starts: spec.learning_starts,
        num_envs: spec.num_envs,
        buffer_size: spec.buffer_size.max(base.batch_size),
        eval_every: 0,
        checkpoint_every: 0,
        ..base.clone()
    };
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..env.clone()
    };
    let mut t = match from {
        Some((dir, meta)) => {
            Trainer::warm_start(cfg, maze.clone(), env.clone(), spec.seed, dir, meta.alpha)?
                .with_command(format!(
                    "transfer to map {} for {} updates from the GC policy of map {} ({} updates)",
                    maze.name(),
                    spec.updates,
                    meta.map,
                    meta.updates
                ))
        }
        None => Trainer::new(cfg, maze.clone(), env.clone(), spec.seed)?.with_command(format!(
            "from scratch on map {} for {} updates",
            maze.name(),
            spec.updates
        )),
    };
    let report = run_for_report(&mut t, spec.updates, observer)?;
    let mut out_meta = t.policy_meta(None);
    if let Some((_, m)) = from {
        out_meta.updates = m.updates + report.updates;
    }
    Ok((t.policy(), out_meta, report))
}

/// The same policy declared for another domain (zero-shot transfer): its metadata names `maze`
/// and `env` (map, grid, dynamics hash), its weights and input scaling are unchanged.
pub fn for_domain(meta: &PolicyMeta, maze: &Maze, env: &EnvConfig, note: &str) -> PolicyMeta {
    PolicyMeta {
        map: maze.name().to_string(),
        maze_ascii: maze.to_ascii(),
        dynamics_hash: format!("{:016x}", gdgr_core::dynamics_hash(maze, env)),
        env: EnvConfig {
            goal: GoalMode::Random,
            ..env.clone()
        },
        command: Some(match &meta.command {
            Some(c) => format!("{note}; was: {c}"),
            None => note.to_string(),
        }),
        ..meta.clone()
    }
}

/// The files of a policy folder ([`Policy::save`]).
const POLICY_FILES: [&str; 3] = ["actor.bpk", "critic.bpk", "policy.json"];
const PACK_MAGIC: &[u8; 8] = b"GDGRPOL1";

#[derive(Serialize, Deserialize)]
struct Pack {
    files: Vec<(String, Vec<u8>)>,
}

/// Packs the policy folder `dir` (as written by [`Policy::save`]) into one byte string.
pub fn pack_policy_dir(dir: &Path) -> Result<Vec<u8>> {
    let mut files = Vec::new();
    for name in POLICY_FILES {
        let p = dir.join(name);
        files.push((name, std::fs::read(&p).map_err(io_err(&p))?));
    }
    pack_policy_files(&dir.display().to_string(), &files)
}

/// Packs a policy folder's files given as (file name, bytes) (the same bytes as
/// [`pack_policy_dir`] of a folder holding them); `what` names them in an error. Every file of a
/// policy folder must be there, and no other.
pub fn pack_policy_files<B: AsRef<[u8]>>(what: &str, given: &[(&str, B)]) -> Result<Vec<u8>> {
    let mut files = Vec::new();
    for name in POLICY_FILES {
        let bytes = given
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| LearnError::Checkpoint(format!("packing {what}: no {name}")))?;
        files.push((name.to_string(), bytes.1.as_ref().to_vec()));
    }
    if let Some((n, _)) = given.iter().find(|(n, _)| !POLICY_FILES.contains(n)) {
        return Err(LearnError::Checkpoint(format!(
            "packing {what}: {n} is not a policy file (expected {POLICY_FILES:?})"
        )));
    }
    let mut out = PACK_MAGIC.to_vec();
    out.extend(
        postcard::to_stdvec(&Pack { files })
            .map_err(|e| LearnError::Checkpoint(format!("packing {what}: {e}")))?,
    );
    Ok(out)
}

/// Packs a policy and its metadata into one byte string (the store's opaque weights).
pub fn pack_policy(policy: &Policy, meta: &PolicyMeta) -> Result<Vec<u8>> {
    let scratch = ScratchDir::new("pack")?;
    policy.save(&scratch.0, meta)?;
    pack_policy_dir(&scratch.0)
}

fn unpack(bytes: &[u8]) -> Result<Pack> {
    let body = bytes.strip_prefix(PACK_MAGIC.as_slice()).ok_or_else(|| {
        LearnError::Checkpoint(format!(
            "a packed policy starts with {:?}; these {} bytes do not",
            String::from_utf8_lossy(PACK_MAGIC),
            bytes.len()
        ))
    })?;
    let pack: Pack = postcard::from_bytes(body)
        .map_err(|e| LearnError::Checkpoint(format!("packed policy: {e}")))?;
    for name in POLICY_FILES {
        if !pack.files.iter().any(|(n, _)| n == name) {
            return Err(LearnError::Checkpoint(format!(
                "packed policy has no {name}"
            )));
        }
    }
    if let Some((n, _)) = pack
        .files
        .iter()
        .find(|(n, _)| !POLICY_FILES.contains(&n.as_str()))
    {
        return Err(LearnError::Checkpoint(format!(
            "packed policy holds an unexpected file {n:?}"
        )));
    }
    Ok(pack)
}

/// Writes a packed policy as a policy folder `dir` ([`Policy::load`] reads it), each file
/// atomically; `policy.json` last, so a folder with it is complete.
pub fn unpack_policy_to_dir(bytes: &[u8], dir: &Path) -> Result<()> {
    let pack = unpack(bytes)?;
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    for name in POLICY_FILES {
        let (_, data) = pack
            .files
            .iter()
            .find(|(n, _)| n == name)
            .expect("unpack checked every file is present");
        write_atomic(&dir.join(name), data)?;
    }
    Ok(())
}

/// Runs `updates` more updates of `t` and reports what they did (fine-tunes and domain training
/// alike).
fn run_for_report(
    t: &mut Trainer,
    updates: u64,
    observer: &mut dyn FnMut(&Progress),
) -> Result<FineTuneReport> {
    let t0 = std::time::Instant::now();
    t.run_updates(updates, observer)?;
    Ok(FineTuneReport {
        updates: t.updates(),
        env_steps: t.env_steps,
        episodes: t.episodes,
        train_success_rate: t.train_success_rate(),
        wall_secs: t0.elapsed().as_secs_f64(),
    })
}
