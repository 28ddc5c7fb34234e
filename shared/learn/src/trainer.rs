//! The training loop: parallel envs -> HER buffer -> SAC updates, with periodic evaluation,
//! a learning curve, atomic checkpoints and resume.
//!
//! One iteration of [`Trainer::run_updates`]: step all `num_envs` worlds once (uniform random
//! actions until `learning_starts` env steps, then the stochastic policy), store the transitions,
//! commit finished episodes; every `train_freq` such steps run `gradient_steps` SAC updates on
//! HER-relabelled batches. Evaluation every `eval_every` updates; checkpoint every
//! `checkpoint_every` updates when a run folder is set.
//!
//! Run folder layout: `run.json` (config, maze, env, seed), `curve.csv`, `checkpoints/uNNNNNNNNNN/`
//! (`actor.bpk`, `critic.bpk`, `critic_target.bpk`, `actor_opt.bpk`, `critic_opt.bpk`,
//! `state.json`), each checkpoint written into a `.tmp` folder and renamed when complete.
//! The replay buffer is not saved: a resumed run refills it (`learning_starts` transitions with
//! the current policy) before updating again.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::AdamConfig;
use gdgr_core::consts::{ACT_DIM, OBS_DIM};
use gdgr_core::{EnvConfig, Maze};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
use crate::error::{LearnError, Result, io_err};
use crate::eval::{EvalReport, evaluate};
use crate::her::{Batch, EnvTransition, HerBuffer};
use crate::nets::InputScaling;
use crate::policy::{
    POLICY_FORMAT, Policy, PolicyMeta, load_module, read_json, save_module, write_atomic,
    write_json_atomic,
};
use crate::sac::{Sac, ScalarAdam, UpdateStats, tensor2, to_vec};
use crate::sim::BatchEnv;

/// Why the observer is called.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Periodic progress (every 100 updates).
    Tick,
    /// An evaluation finished (`Progress::eval` is the new one).
    Evaluated,
    /// A checkpoint was written.
    Checkpointed,
}

/// What the observer of [`Trainer::run_updates`] sees.
#[derive(Debug, Clone)]
pub struct Progress {
    pub event: Event,
    pub updates: u64,
    /// The update count this call runs to.
    pub target_updates: u64,
    pub env_steps: u64,
    pub episodes: u64,
    /// Training wall time, seconds, summed over resumes.
    pub wall_secs: f64,
    /// Updates per second during this call (collection and evaluation included).
    pub updates_per_sec: f64,
    /// Success rate of the last 100 finished training episodes.
    pub train_success_rate: f32,
    /// Losses of the latest update with statistics.
    pub stats: UpdateStats,
    /// The latest evaluation.
    pub eval: Option<EvalReport>,
}

/// One row of the learning curve (`curve.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub updates: u64,
    pub env_steps: u64,
    pub wall_secs: f64,
    pub success_rate: f32,
    pub mean_return: f32,
    pub mean_steps: f32,
    pub mean_steps_to_goal: Option<f32>,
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

fn derive_seed(seed: u64, salt: u64) -> u64 {
    // splitmix64 of seed ^ salt
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const RECENT: usize = 100;
const KEEP_CHECKPOINTS: usize = 2;

/// Goal-conditioned SAC + HER trainer.
pub struct Trainer {
    pub cfg: LearnerConfig,
    pub maze: Maze,
    /// Environment of evaluation and the exported policy.
    pub env_cfg: EnvConfig,
    /// Environment of training (the env's settings with `train_episode_steps`).
    pub train_env_cfg: EnvConfig,
    pub seed: u64,
    pub sac: Sac,
    buffer: HerBuffer,
    batch: Batch,
    envs: BatchEnv,
    rng: ChaCha8Rng,
    pub env_steps: u64,
    vec_steps: u64,
    pub episodes: u64,
    wall_secs: f64,
    recent: VecDeque<bool>,
    curve: Vec<CurvePoint>,
    latest_eval: Option<EvalReport>,
    last_stats: UpdateStats,
    run_dir: Option<PathBuf>,
    refill_until: u64,
    command: Option<String>,
    /// Inline collection ran in this process (its staging slot 0 may hold a running episode).
    collected_inline: bool,
}

impl Trainer {
    /// A fresh trainer. `env_cfg` is the task (random or fixed goal); training episodes are cut at
    /// `cfg.train_episode_steps`.
    pub fn new(cfg: LearnerConfig, maze: Maze, env_cfg: EnvConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        env_cfg.validate(&maze)?;
        crate::tune_allocator();
        let scaling = InputScaling::for_maze(&maze, cfg.relative_goal_input);
        let mut init_rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 1));
        let sac = Sac::new(&cfg, scaling, &mut init_rng);
        let train_env_cfg = EnvConfig {
            max_episode_steps: cfg.train_episode_steps,
            ..env_cfg.clone()
        };
        let mut envs = BatchEnv::new(
            &maze,
            train_env_cfg.clone(),
            cfg.num_envs,
            derive_seed(seed, 2),
        )
        .map_err(|e| LearnError::Sim(e.to_string()))?;
        envs.set_auto_reset(true);
        envs.reset_all();
        Ok(Self {
            buffer: HerBuffer::new(cfg.buffer_size, cfg.num_envs),
            batch: Batch::new(cfg.batch_size, scaling.input_dim()),
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, 3)),
            cfg,
            maze,
            env_cfg,
            train_env_cfg,
            seed,
            sac,
            envs,
            env_steps: 0,
            vec_steps: 0,
            episodes: 0,
            wall_secs: 0.0,
            recent: VecDeque::new(),
            curve: Vec::new(),
            latest_eval: None,
            last_stats: UpdateStats::default(),
            run_dir: None,
            refill_until: 0,
            command: None,
            collected_inline: false,
        })
    }

    /// Checkpoints (every `checkpoint_every` updates) and the curve go to `dir`; writes `run.json`.
    pub fn with_run_dir(mut self, dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(dir.join("checkpoints")).map_err(io_err(&dir))?;
        let spec = RunSpec {
            map: self.maze.name().to_string(),
            maze_ascii: self.maze.to_ascii(),
            env: self.env_cfg.clone(),
            config: self.cfg.clone(),
            seed: self.seed,
            command: self.command.clone(),
        };
        write_json_atomic(&dir.join("run.json"), &spec)?;
        self.run_dir = Some(dir);
        Ok(self)
    }

    /// Records the command line in run and policy metadata.
    pub fn with_command(mut self, command: impl Into<String>) -> Self {
        self.command = Some(command.into());
        self
    }

    /// The command line recorded with [`Trainer::with_command`], if any.
    pub fn command(&self) -> Option<&str> {
        self.command.as_deref()
    }

    pub fn updates(&self) -> u64 {
        self.sac.updates
    }
    pub fn wall_secs(&self) -> f64 {
        self.wall_secs
    }
    pub fn curve(&self) -> &[CurvePoint] {
        &self.curve
    }
    pub fn latest_eval(&self) -> Option<EvalReport> {
        self.latest_eval
    }
    pub fn run_dir(&self) -> Option<&Path> {
        self.run_dir.as_deref()
    }
    pub fn buffer_len(&self) -> usize {
        self.buffer.len()
    }

    /// Success rate of the last 100 finished training episodes.
    pub fn train_success_rate(&self) -> f32 {
        if self.recent.is_empty() {
            0.0
        } else {
            self.recent.iter().filter(|s| **s).count() as f32 / self.recent.len() as f32
        }
    }

    /// An inference copy of the current actor and critics.
    pub fn policy(&self) -> Policy {
        Policy {
            actor: self.sac.actor.valid(),
            critic: self.sac.critic.valid(),
            scaling: self.sac.scaling,
            log_std_min: self.cfg.log_std_min,
            log_std_max: self.cfg.log_std_max,
            device: self.sac.plain.clone(),
        }
    }

    /// Evaluates the deterministic policy on `episodes` random pairs with `seed`.
    pub fn evaluate_with(&self, episodes: usize, seed: u64) -> Result<EvalReport> {
        evaluate(&self.policy(), &self.maze, &self.env_cfg, episodes, seed)
    }

    /// Evaluates with the config's `eval_episodes` and `eval_seed`.
    pub fn evaluate(&self) -> Result<EvalReport> {
        self.evaluate_with(self.cfg.eval_episodes, self.cfg.eval_seed)
    }

    /// One vectorised env step of all worlds; stores transitions, commits finished episodes.
    fn collect_step(&mut self) -> Result<()> {
        self.collected_inline = true;
        let n = self.cfg.num_envs;
        let obs: Vec<_> = self.envs.observations().to_vec();
        let mut actions = vec![[0.0f32; ACT_DIM]; n];
        if self.env_steps < self.cfg.learning_starts {
            for a in actions.iter_mut() {
                *a = [
                    self.rng.random_range(-1.0..=1.0),
                    self.rng.random_range(-1.0..=1.0),
                ];
            }
        } else {
            let d = self.sac.scaling.input_dim();
            let mut x = vec![0.0; n * d];
            for (i, o) in obs.iter().enumerate() {
                self.sac
                    .scaling
                    .write(&o.observation, &o.desired_goal, &mut x[i * d..(i + 1) * d]);
            }
            let out = to_vec(
                self.sac
                    .actor
                    .valid()
                    .forward(tensor2(&x, [n, d], &self.sac.plain)),
            );
            for (i, a) in actions.iter_mut().enumerate() {
                for j in 0..ACT_DIM {
                    let mean = out[i * 4 + j];
                    let log_std =
                        out[i * 4 + 2 + j].clamp(self.cfg.log_std_min, self.cfg.log_std_max);
                    let e: f32 = self.rng.sample(StandardNormal);
                    a[j] = (mean + log_std.exp() * e).tanh();
                }
            }
        }
        let results = self
            .envs
            .step(&actions)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        for i in 0..n {
            let r = &results[i];
            let mut next_obs = [0.0; OBS_DIM];
            next_obs.copy_from_slice(&r.obs.observation);
            self.buffer.push(
                i,
                EnvTransition {
                    obs: obs[i].observation,
                    action: actions[i],
                    next_obs,
                    desired_goal: obs[i].desired_goal,
                },
            );
            if r.terminated || r.truncated {
                self.buffer.end_episode(i);
                self.episodes += 1;
                self.recent.push_back(r.success);
                if self.recent.len() > RECENT {
                    self.recent.pop_front();
                }
            }
        }
        self.env_steps += n as u64;
        self.vec_steps += 1;
        Ok(())
    }

    fn ready_to_update(&self) -> bool {
        self.env_steps >= self.cfg.learning_starts
            && self.buffer.written() >= (self.cfg.batch_size as u64).max(self.refill_until)
    }

    /// One SAC update on a fresh HER batch.
    fn update_once(&mut self, with_stats: bool) {
        let p = self.cfg.relabel_probability();
        self.buffer.sample(
            &mut self.rng,
            p,
            self.cfg.n_step,
            self.cfg.gamma,
            &self.train_env_cfg,
            &self.sac.scaling,
            &mut self.batch,
        );
        let stats = self.sac.update(&self.batch, &mut self.rng, with_stats);
        if with_stats {
            self.last_stats = stats;
        } else {
            self.last_stats.alpha = stats.alpha;
            self.last_stats.entropy = stats.entropy;
        }
    }

    fn progress(&self, event: Event, target: u64, t0: Instant, u0: u64, wall0: f64) -> Progress {
        let dt = t0.elapsed().as_secs_f64();
        Progress {
            event,
            updates: self.sac.updates,
            target_updates: target,
            env_steps: self.env_steps,
            episodes: self.episodes,
            wall_secs: wall0 + dt,
            updates_per_sec: if dt > 0.0 {
                (self.sac.updates - u0) as f64 / dt
            } else {
                0.0
            },
            train_success_rate: self.train_success_rate(),
            stats: self.last_stats,
            eval: self.latest_eval,
        }
    }

    /// Runs `n` more gradient updates (collecting as needed), calling `observer` with progress.
    pub fn run_updates(&mut self, n: u64, observer: &mut dyn FnMut(&Progress)) -> Result<()> {
        let target = self.sac.updates + n;
        let t0 = Instant::now();
        let wall0 = self.wall_secs;
        let u0 = self.sac.updates;
        while self.sac.updates < target {
            self.collect_step()?;
            if !self.ready_to_update() || !self.vec_steps.is_multiple_of(self.cfg.train_freq as u64)
            {
                continue;
            }
            for _ in 0..self.cfg.gradient_steps {
                self.update_and_report(true, target, t0, u0, wall0, observer)?;
                if self.sac.updates >= target {
                    break;
                }
            }
        }
        self.wall_secs = wall0 + t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// One update, then the periodic tick, and with `scheduled` the evaluation and checkpoint
    /// that fall on this update.
    fn update_and_report(
        &mut self,
        scheduled: bool,
        target: u64,
        t0: Instant,
        u0: u64,
        wall0: f64,
        observer: &mut dyn FnMut(&Progress),
    ) -> Result<()> {
        let u = self.sac.updates + 1;
        self.update_once(u.is_multiple_of(100));
        if u.is_multiple_of(100) {
            observer(&self.progress(Event::Tick, target, t0, u0, wall0));
        }
        if !scheduled {
            return Ok(());
        }
        if self.cfg.eval_every > 0 && u.is_multiple_of(self.cfg.eval_every) {
            self.wall_secs = wall0 + t0.elapsed().as_secs_f64();
            self.record_eval()?;
            observer(&self.progress(Event::Evaluated, target, t0, u0, wall0));
        }
        if self.cfg.checkpoint_every > 0
            && u.is_multiple_of(self.cfg.checkpoint_every)
            && self.run_dir.is_some()
        {
            self.wall_secs = wall0 + t0.elapsed().as_secs_f64();
            self.checkpoint()?;
            observer(&self.progress(Event::Checkpointed, target, t0, u0, wall0));
        }
        Ok(())
    }

    // --- training on experience collected by other processes (the learner service) ---

    /// Stores one complete episode collected elsewhere (a rollout worker) in the HER buffer,
    /// counted like an inline episode (env steps, episodes, training success). Refused in a
    /// process that also collected inline (their running episodes would mix), and for an empty
    /// episode or one longer than the buffer.
    pub fn ingest_episode(&mut self, episode: &[EnvTransition], success: bool) -> Result<()> {
        if self.collected_inline {
            return Err(LearnError::Config(
                "ingest_episode: this trainer also collects inline (run_updates); use one or the other"
                    .into(),
            ));
        }
        if episode.is_empty() || episode.len() > self.cfg.buffer_size {
            return Err(LearnError::Config(format!(
                "ingest_episode: an episode of {} steps (must be 1..={}, buffer_size)",
                episode.len(),
                self.cfg.buffer_size
            )));
        }
        for t in episode {
            self.buffer.push(0, *t);
        }
        self.buffer.end_episode(0);
        self.env_steps += episode.len() as u64;
        self.episodes += 1;
        self.recent.push_back(success);
        if self.recent.len() > RECENT {
            self.recent.pop_front();
        }
        Ok(())
    }

    /// Whether the buffer holds enough experience for gradient updates (`learning_starts`
    /// transitions, at least a batch, and after a resume the refill).
    pub fn ready(&self) -> bool {
        self.ready_to_update()
    }

    /// Runs up to `n` gradient updates on the experience already stored, collecting nothing;
    /// returns how many ran (0 if not [`Trainer::ready`]). Calls `observer` every 100 updates;
    /// evaluation and checkpoints are the caller's (see [`Trainer::record_eval_report`]).
    pub fn train_updates(&mut self, n: u64, observer: &mut dyn FnMut(&Progress)) -> Result<u64> {
        if !self.ready_to_update() {
            return Ok(0);
        }
        let target = self.sac.updates + n;
        let t0 = Instant::now();
        let wall0 = self.wall_secs;
        let u0 = self.sac.updates;
        while self.sac.updates < target {
            self.update_and_report(false, target, t0, u0, wall0, observer)?;
        }
        self.wall_secs = wall0 + t0.elapsed().as_secs_f64();
        Ok(self.sac.updates - u0)
    }

    /// Adds wall time spent outside [`Trainer::train_updates`] (waiting for experience).
    pub fn add_wall_secs(&mut self, secs: f64) {
        if secs.is_finite() && secs > 0.0 {
            self.wall_secs += secs;
        }
    }

    /// Records an evaluation made elsewhere (e.g. on a thread, of the policy at `updates` and
    /// `env_steps`): the latest evaluation, a curve point and `curve.csv`.
    pub fn record_eval_report(
        &mut self,
        updates: u64,
        env_steps: u64,
        r: EvalReport,
    ) -> Result<()> {
        self.latest_eval = Some(r);
        self.curve.push(CurvePoint {
            updates,
            env_steps,
            wall_secs: self.wall_secs,
            success_rate: r.success_rate,
            mean_return: r.mean_return,
            mean_steps: r.mean_steps,
            mean_steps_to_goal: r.mean_steps_to_goal,
        });
        if let Some(dir) = &self.run_dir {
            write_curve(&dir.join("curve.csv"), &self.curve)?;
        }
        Ok(())
    }

    /// The last `progress` snapshot, for callers that train with [`Trainer::train_updates`].
    pub fn snapshot(&self, updates_per_sec: f64) -> Progress {
        Progress {
            event: Event::Tick,
            updates: self.sac.updates,
            target_updates: self.sac.updates,
            env_steps: self.env_steps,
            episodes: self.episodes,
            wall_secs: self.wall_secs,
            updates_per_sec,
            train_success_rate: self.train_success_rate(),
            stats: self.last_stats,
            eval: self.latest_eval,
        }
    }

    /// Evaluates now, appends to the curve (and `curve.csv` in the run folder).
    pub fn record_eval(&mut self) -> Result<EvalReport> {
        let r = self.evaluate()?;
        self.record_eval_report(self.sac.updates, self.env_steps, r)?;
        Ok(r)
    }

    /// Writes a checkpoint into the run folder's `checkpoints/` and prunes old ones.
    pub fn checkpoint(&self) -> Result<PathBuf> {
        let dir = self
            .run_dir
            .as_ref()
            .ok_or_else(|| LearnError::Checkpoint("no run folder set".into()))?;
        let ckpts = dir.join("checkpoints");
        let path = self.save(ckpts.join(format!("u{:010}", self.sac.updates)))?;
        let mut all = list_checkpoints(&ckpts)?;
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
            threads: backend_threads(),
        };
        write_json_atomic(&tmp.join("state.json"), &state)?;
        let spec = RunSpec {
            map: self.maze.name().to_string(),
            maze_ascii: self.maze.to_ascii(),
            env: self.env_cfg.clone(),
            config: self.cfg.clone(),
            seed: self.seed,
            command: self.command.clone(),
        };
        write_json_atomic(&tmp.join("run.json"), &spec)?;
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
        t.envs = BatchEnv::new(
            &t.maze,
            t.train_env_cfg.clone(),
            t.cfg.num_envs,
            derive_seed(t.seed, 1000 + state.updates),
        )
        .map_err(|e| LearnError::Sim(e.to_string()))?;
        t.envs.set_auto_reset(true);
        t.envs.reset_all();
        t.refill_until = t.cfg.learning_starts.max(t.cfg.batch_size as u64);
        Ok(t)
    }

    /// Continues a run folder from its newest complete checkpoint.
    pub fn resume(run_dir: impl AsRef<Path>) -> Result<Self> {
        let run_dir = run_dir.as_ref();
        let ckpts = list_checkpoints(&run_dir.join("checkpoints"))?;
        let newest = ckpts.last().ok_or_else(|| {
            LearnError::Checkpoint(format!(
                "no checkpoint in {}/checkpoints",
                run_dir.display()
            ))
        })?;
        let mut t = Self::load(newest)?;
        t.run_dir = Some(run_dir.to_path_buf());
        write_curve(&run_dir.join("curve.csv"), &t.curve)?;
        Ok(t)
    }

    /// Metadata of the current policy (for export).
    pub fn policy_meta(&self, evaluation: Option<EvalReport>) -> PolicyMeta {
        PolicyMeta {
            format: POLICY_FORMAT,
            map: self.maze.name().to_string(),
            maze_ascii: self.maze.to_ascii(),
            dynamics_hash: format!(
                "{:016x}",
                gdgr_core::dynamics_hash(&self.maze, &self.env_cfg)
            ),
            env: self.env_cfg.clone(),
            config: self.cfg.clone(),
            scaling: self.sac.scaling,
            seed: self.seed,
            threads: backend_threads(),
            git_commit: git_commit(),
            command: self.command.clone(),
            updates: self.sac.updates,
            env_steps: self.env_steps,
            wall_secs: self.wall_secs,
            alpha: self.sac.alpha(),
            evaluation,
            saved_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        }
    }

    /// Exports the inference policy (actor, critics, metadata) into `dir`.
    pub fn export_policy(
        &self,
        dir: impl AsRef<Path>,
        evaluation: Option<EvalReport>,
    ) -> Result<()> {
        self.policy().save(dir, &self.policy_meta(evaluation))
    }
}

/// The configuration, maze, environment and seed a run folder was started with (its `run.json`),
/// e.g. for rollout workers that must act with the learner's settings.
pub fn read_run(run_dir: impl AsRef<Path>) -> Result<(LearnerConfig, Maze, EnvConfig, u64)> {
    let spec: RunSpec = read_json(&run_dir.as_ref().join("run.json"))?;
    let maze = Maze::parse(&spec.map, &spec.maze_ascii)?;
    Ok((spec.config, maze, spec.env, spec.seed))
}

/// Complete checkpoint folders (`uNNNNNNNNNN`, no `.tmp`), oldest first.
pub fn list_checkpoints(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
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

/// Writes the learning curve as CSV (atomically).
pub fn write_curve(path: &Path, curve: &[CurvePoint]) -> Result<()> {
    let mut s = String::from(
        "updates,env_steps,wall_secs,success_rate,mean_return,mean_steps,mean_steps_to_goal\n",
    );
    for p in curve {
        s.push_str(&format!(
            "{},{},{:.1},{:.4},{:.2},{:.1},{}\n",
            p.updates,
            p.env_steps,
            p.wall_secs,
            p.success_rate,
            p.mean_return,
            p.mean_steps,
            p.mean_steps_to_goal
                .map(|v| format!("{v:.1}"))
                .unwrap_or_default()
        ));
    }
    write_atomic(path, s.as_bytes())
}
