//! The run folder: what a training run keeps on disk, and the one place that reads and writes it.
//!
//! Layout:
//! * `run.json`: the configuration, maze, environment, seed and command line of the run
//!   ([`read_run`]);
//! * `curve.csv` (one [`CurvePoint`] per evaluation; [`write_curve`], [`read_curve`]) and
//!   `curve.svg` (the success rate over updates), rewritten at every evaluation;
//! * `checkpoints/uNNNNNNNNNN/`: `actor.bpk`, `critic.bpk`, `critic_target.bpk`,
//!   `actor_opt.bpk`, `critic_opt.bpk`, `state.json`, `run.json`. Each is written into a `.tmp`
//!   folder and renamed when complete ([`Trainer::save`]); the newest [`KEEP_CHECKPOINTS`] are
//!   kept ([`Trainer::checkpoint`]); [`Trainer::resume`] continues from the newest.
//!
//! The replay buffer is not saved: a resumed run refills it (`learning_starts` transitions with
//! the current policy) before updating again.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::AdamConfig;
use gdgr_core::{EnvConfig, Maze};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
use crate::error::{LearnError, Result, io_err};
use crate::eval::EvalReport;
use crate::policy::{load_module, read_json, save_module, write_atomic, write_json_atomic};
use crate::sac::ScalarAdam;
use crate::trainer::{Trainer, derive_seed};

/// Complete checkpoints kept in `checkpoints/` (older ones are removed).
pub const KEEP_CHECKPOINTS: usize = 2;

/// One row of the learning curve (`curve.csv`): an evaluation of the deterministic policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub updates: u64,
    pub env_steps: u64,
    pub wall_secs: f64,
    pub success_rate: f32,
    pub mean_return: f32,
    pub mean_steps: f32,
    /// Empty in the file when no episode succeeded.
    pub mean_steps_to_goal: Option<f32>,
}

impl CurvePoint {
    /// The point as the curve keeps it (in memory and in `curve.csv`): seconds to 0.1, the
    /// success rate to 4 decimals, returns to 0.01 and steps to 0.1 (what an evaluation of a few
    /// dozen episodes can tell apart; `f32`'s full digits were noise in the file).
    pub fn rounded(&self) -> Self {
        let round = |v: f64, digits: i32| {
            let scale = 10f64.powi(digits);
            (v * scale).round() / scale
        };
        Self {
            wall_secs: round(self.wall_secs, 1),
            success_rate: round(f64::from(self.success_rate), 4) as f32,
            mean_return: round(f64::from(self.mean_return), 2) as f32,
            mean_steps: round(f64::from(self.mean_steps), 1) as f32,
            mean_steps_to_goal: self
                .mean_steps_to_goal
                .map(|v| round(f64::from(v), 1) as f32),
            ..*self
        }
    }
}

/// What `run.json` holds: enough to rebuild the trainer.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunSpec {
    map: String,
    maze_ascii: String,
    env: EnvConfig,
    config: LearnerConfig,
    seed: u64,
    command: Option<String>,
    /// Training mazes past the run's own, as (name, ASCII grid) (absent: one maze).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    training_mazes: Vec<(String, String)>,
}

impl RunSpec {
    fn of(t: &Trainer) -> Self {
        Self {
            map: t.maze.name().to_string(),
            maze_ascii: t.maze.to_ascii(),
            env: t.env_cfg.clone(),
            config: t.cfg.clone(),
            seed: t.seed,
            command: t.command.clone(),
            training_mazes: t
                .training_mazes()
                .into_iter()
                .map(|m| (m.name().to_string(), m.to_ascii()))
                .collect(),
        }
    }
}

/// A ChaCha8 stream position.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RngState {
    seed: Vec<u8>,
    stream: u64,
    word_pos: String,
}

impl RngState {
    fn of(r: &ChaCha8Rng) -> Self {
        Self {
            seed: r.get_seed().to_vec(),
            stream: r.get_stream(),
            word_pos: r.get_word_pos().to_string(),
        }
    }
    fn restore(&self) -> Result<ChaCha8Rng> {
        let seed: [u8; 32] = self
            .seed
            .clone()
            .try_into()
            .map_err(|_| LearnError::Checkpoint("rng seed must be 32 bytes".into()))?;
        let mut r = ChaCha8Rng::from_seed(seed);
        r.set_stream(self.stream);
        r.set_word_pos(
            self.word_pos
                .parse()
                .map_err(|_| LearnError::Checkpoint("bad rng word_pos".into()))?,
        );
        Ok(r)
    }
}

/// `state.json` of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrainerState {
    updates: u64,
    env_steps: u64,
    vec_steps: u64,
    episodes: u64,
    wall_secs: f64,
    log_alpha: f64,
    alpha_opt: ScalarAdam,
    rng: RngState,
    recent_success: Vec<bool>,
    curve: Vec<CurvePoint>,
    latest_eval: Option<EvalReport>,
    threads: usize,
}

/// The configuration, maze, environment and seed a run folder was started with (its `run.json`),
/// e.g. for rollout workers that must act with the learner's settings.
pub fn read_run(run_dir: impl AsRef<Path>) -> Result<(LearnerConfig, Maze, EnvConfig, u64)> {
    let spec: RunSpec = read_json(&run_dir.as_ref().join("run.json"))?;
    let maze = Maze::parse(&spec.map, &spec.maze_ascii)?;
    Ok((spec.config, maze, spec.env, spec.seed))
}

/// Complete checkpoint folders of the run folder `run_dir` (`checkpoints/uNNNNNNNNNN` holding a
/// `state.json`, no `.tmp`), oldest first; none if there is no `checkpoints/`.
pub fn checkpoints(run_dir: &Path) -> Result<Vec<PathBuf>> {
    let dir = run_dir.join("checkpoints");
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(io_err(&dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with('u') && !n.ends_with(".tmp"))
                && p.join("state.json").exists()
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Whether the run folder `run_dir` holds a checkpoint to resume from.
pub fn has_checkpoint(run_dir: &Path) -> bool {
    checkpoints(run_dir).is_ok_and(|c| !c.is_empty())
}

/// The git commit of the working directory: `GDGR_GIT_COMMIT`, else `git rev-parse HEAD`.
pub fn git_commit() -> Option<String> {
    if let Ok(c) = std::env::var("GDGR_GIT_COMMIT") {
        return Some(c);
    }
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Writes the run folder's `curve.csv` (atomically; header `updates,env_steps,wall_secs,
/// success_rate,mean_return,mean_steps,mean_steps_to_goal`) and `curve.svg`.
pub fn write_curve(run_dir: &Path, curve: &[CurvePoint]) -> Result<()> {
    let path = run_dir.join("curve.csv");
    let csv_err = |e: csv::Error| LearnError::Checkpoint(format!("{}: {e}", path.display()));
    let mut w = csv::Writer::from_writer(Vec::new());
    if curve.is_empty() {
        // serde writes the header with the first row; an empty curve still gets one.
        w.write_record([
            "updates",
            "env_steps",
            "wall_secs",
            "success_rate",
            "mean_return",
            "mean_steps",
            "mean_steps_to_goal",
        ])
        .map_err(csv_err)?;
    }
    for p in curve {
        w.serialize(p).map_err(csv_err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", path.display())))?;
    write_atomic(&path, &bytes)?;
    let svg = run_dir.join("curve.svg");
    gdgr_plot::learning_curve_svg(&svg, curve.iter().map(|c| (c.updates, c.success_rate)))
        .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", svg.display())))
}

/// Reads a `curve.csv` written by [`write_curve`]; a malformed row is an error naming the file
/// and its line.
pub fn read_curve(path: &Path) -> Result<Vec<CurvePoint>> {
    let mut r = csv::Reader::from_path(path)
        .map_err(|e| LearnError::Checkpoint(format!("reading {}: {e}", path.display())))?;
    r.deserialize::<CurvePoint>()
        .enumerate()
        .map(|(i, row)| {
            row.map_err(|e| {
                LearnError::Checkpoint(format!("{}: line {}: {e}", path.display(), i + 2))
            })
        })
        .collect()
}

impl Trainer {
    /// Checkpoints (every `checkpoint_every` updates) and the curve go to `dir`; writes `run.json`.
    pub fn with_run_dir(mut self, dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(dir.join("checkpoints")).map_err(io_err(&dir))?;
        write_json_atomic(&dir.join("run.json"), &RunSpec::of(&self))?;
        self.run_dir = Some(dir);
        Ok(self)
    }

    /// Writes a checkpoint into the run folder's `checkpoints/` and prunes old ones.
    pub fn checkpoint(&self) -> Result<PathBuf> {
        let dir = self
            .run_dir
            .as_ref()
            .ok_or_else(|| LearnError::Checkpoint("no run folder set".into()))?;
        let path = self.save(
            dir.join("checkpoints")
                .join(format!("u{:010}", self.sac.updates)),
        )?;
        let mut all = checkpoints(dir)?;
        while all.len() > KEEP_CHECKPOINTS {
            let old = all.remove(0);
            std::fs::remove_dir_all(&old).map_err(io_err(&old))?;
        }
        Ok(path)
    }

    /// Saves the full learner state into folder `dir` (written as `dir.tmp`, then renamed).
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<PathBuf> {
        let dir = dir.as_ref().to_path_buf();
        let mut tmp = dir.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
        save_module(self.sac.actor.clone(), &tmp.join("actor.bpk"))?;
        save_module(self.sac.critic.clone(), &tmp.join("critic.bpk"))?;
        save_module(
            self.sac.critic_target.clone(),
            &tmp.join("critic_target.bpk"),
        )?;
        let ab = self
            .sac
            .actor_opt
            .into_bytes()
            .map_err(|e| LearnError::Checkpoint(format!("actor optimizer: {e}")))?;
        write_atomic(&tmp.join("actor_opt.bpk"), &ab)?;
        let cb = self
            .sac
            .critic_opt
            .into_bytes()
            .map_err(|e| LearnError::Checkpoint(format!("critic optimizer: {e}")))?;
        write_atomic(&tmp.join("critic_opt.bpk"), &cb)?;
        let state = TrainerState {
            updates: self.sac.updates,
            env_steps: self.env_steps,
            vec_steps: self.vec_steps,
            episodes: self.episodes,
            wall_secs: self.wall_secs,
            log_alpha: self.sac.log_alpha,
            alpha_opt: self.sac.alpha_opt,
            rng: RngState::of(&self.rng),
            recent_success: self.recent.iter().copied().collect(),
            curve: self.curve.clone(),
            latest_eval: self.latest_eval,
            threads: crate::backend_threads(),
        };
        write_json_atomic(&tmp.join("state.json"), &state)?;
        write_json_atomic(&tmp.join("run.json"), &RunSpec::of(self))?;
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        std::fs::rename(&tmp, &dir).map_err(io_err(&dir))?;
        Ok(dir)
    }

    /// Loads a state folder written by [`Trainer::save`].
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        let spec: RunSpec = read_json(&dir.join("run.json"))?;
        let state: TrainerState = read_json(&dir.join("state.json"))?;
        let maze = Maze::parse(&spec.map, &spec.maze_ascii)?;
        let mut t = Trainer::new(spec.config.clone(), maze, spec.env.clone(), spec.seed)?;
        t.command = spec.command;
        let sac = &mut t.sac;
        sac.actor = load_module(sac.actor.clone(), &dir.join("actor.bpk"))?;
        sac.critic = load_module(sac.critic.clone(), &dir.join("critic.bpk"))?;
        sac.critic_target =
            load_module(sac.critic_target.clone(), &dir.join("critic_target.bpk"))?.valid();
        let adam = AdamConfig::new().with_epsilon(1e-8);
        let read = |name: &str| -> Result<Vec<u8>> {
            let p = dir.join(name);
            std::fs::read(&p).map_err(io_err(&p))
        };
        sac.actor_opt = adam
            .init()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(read("actor_opt.bpk")?))
            .map_err(|e| LearnError::Checkpoint(format!("actor optimizer: {e}")))?;
        sac.critic_opt = adam
            .init()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(read("critic_opt.bpk")?))
            .map_err(|e| LearnError::Checkpoint(format!("critic optimizer: {e}")))?;
        sac.log_alpha = state.log_alpha;
        sac.alpha_opt = state.alpha_opt;
        sac.updates = state.updates;
        t.env_steps = state.env_steps;
        t.vec_steps = state.vec_steps;
        t.episodes = state.episodes;
        t.wall_secs = state.wall_secs;
        t.rng = state.rng.restore()?;
        t.recent = state.recent_success.into_iter().collect();
        t.curve = state.curve;
        t.latest_eval = state.latest_eval;
        // Fresh worlds (seeded by the update count) and an empty buffer to refill.
        let extra = spec
            .training_mazes
            .iter()
            .map(|(name, ascii)| Maze::parse(name, ascii))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        t.set_training_mazes(extra, derive_seed(t.seed, 1000 + state.updates))?;
        t.refill_until = t.cfg.learning_starts.max(t.cfg.batch_size as u64);
        Ok(t)
    }

    /// Continues a run folder from its newest complete checkpoint.
    pub fn resume(run_dir: impl AsRef<Path>) -> Result<Self> {
        let run_dir = run_dir.as_ref();
        let ckpts = checkpoints(run_dir)?;
        let newest = ckpts.last().ok_or_else(|| {
            LearnError::Checkpoint(format!(
                "no checkpoint in {}/checkpoints",
                run_dir.display()
            ))
        })?;
        let mut t = Self::load(newest)?;
        t.run_dir = Some(run_dir.to_path_buf());
        write_curve(run_dir, &t.curve)?;
        Ok(t)
    }
}
