//! The learner's state and its primitive steps: SAC's networks and optimizers, the HER replay
//! buffer, the counters, and the `num_envs` worlds of inline collection.
//!
//! The steps [`crate::train_loop`] composes: [`Trainer::collect_step`] (one vector step of the
//! trainer's own worlds, stored), [`Trainer::ingest_episode`] (an episode collected by another
//! process, stored), [`Trainer::update`] (one SAC update on a HER-relabelled batch),
//! [`Trainer::evaluate`] and [`Trainer::record_eval`]. When they happen is the loop's business;
//! what the run folder holds (run.json, checkpoints, the curve) is [`crate::run_dir`]'s.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use burn::module::Module;
use gdgr_core::consts::{ACT_DIM, OBS_DIM};
use gdgr_core::{EnvConfig, Maze};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::LearnerConfig;
use crate::dist::explore;
use crate::encoder::Encoder;
use crate::error::{LearnError, Result};
use crate::eval::{EvalReport, evaluate};
use crate::her::{Batch, EnvTransition, HerBuffer};
use crate::policy::{POLICY_FORMAT, Policy, PolicyMeta};
use crate::run_dir::{CurvePoint, git_commit, write_curve};
use crate::sac::{Sac, UpdateStats};
use crate::sim::BatchEnv;
use crate::train_loop::{Progress, Schedule, train};

pub(crate) fn derive_seed(seed: u64, salt: u64) -> u64 {
    // splitmix64 of seed ^ salt
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Finished training episodes the training success rate is taken over.
pub(crate) const RECENT: usize = 100;

/// The training worlds of one maze: `envs.len()` worlds, the HER buffer's envs
/// `first_env..first_env + envs.len()`.
pub(crate) struct Worlds {
    pub(crate) maze: Maze,
    pub(crate) envs: BatchEnv,
    pub(crate) first_env: usize,
}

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
    pub(crate) buffer: HerBuffer,
    batch: Batch,
    /// The training worlds, one group per training maze: group 0 is `maze`'s, more with
    /// [`Trainer::with_training_mazes`] (domain randomisation).
    pub(crate) worlds: Vec<Worlds>,
    /// The encoder of each training maze (the HER batches' features), `encoders[0]` the
    /// trainer's own (`sac.encoder`).
    pub(crate) encoders: Vec<Encoder>,
    pub(crate) rng: ChaCha8Rng,
    pub env_steps: u64,
    pub(crate) vec_steps: u64,
    pub episodes: u64,
    pub(crate) wall_secs: f64,
    pub(crate) recent: VecDeque<bool>,
    pub(crate) curve: Vec<CurvePoint>,
    pub(crate) latest_eval: Option<EvalReport>,
    pub(crate) last_stats: UpdateStats,
    pub(crate) run_dir: Option<PathBuf>,
    /// After a resume: transitions to store before updating again (the buffer is not saved).
    pub(crate) refill_until: u64,
    pub(crate) command: Option<String>,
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
        let encoder = Encoder::for_config(&cfg, &maze);
        let input_dim = encoder.input_dim();
        let mut init_rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 1));
        let sac = Sac::new(&cfg, encoder.clone(), &mut init_rng);
        let train_env_cfg = EnvConfig {
            max_episode_steps: cfg.train_episode_steps,
            ..env_cfg.clone()
        };
        let envs = Self::fresh_worlds(&maze, &train_env_cfg, cfg.num_envs, derive_seed(seed, 2))?;
        Ok(Self {
            buffer: HerBuffer::new(cfg.buffer_size, cfg.num_envs),
            batch: Batch::new(cfg.batch_size, input_dim),
            worlds: vec![Worlds {
                maze: maze.clone(),
                envs,
                first_env: 0,
            }],
            encoders: vec![encoder],
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, 3)),
            cfg,
            maze,
            env_cfg,
            train_env_cfg,
            seed,
            sac,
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

    /// `num_envs` auto-resetting training worlds, reset.
    pub(crate) fn fresh_worlds(
        maze: &Maze,
        train_env: &EnvConfig,
        num_envs: usize,
        seed: u64,
    ) -> Result<BatchEnv> {
        let mut envs = BatchEnv::new(maze, train_env.clone(), num_envs, seed)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        envs.set_auto_reset(true);
        envs.reset_all();
        Ok(envs)
    }

    /// Trains across mazes (domain randomisation): the `num_envs` worlds are spread over the
    /// trainer's own maze and `extra` (as evenly as they divide, the first mazes getting one more),
    /// each maze's episodes encoded with its own encoder; evaluation and the exported policy's
    /// metadata stay the trainer's own maze. Refused for a global input (its positions mean
    /// nothing in another maze), with fewer worlds than mazes, or more than 65536 mazes.
    pub fn with_training_mazes(mut self, extra: Vec<Maze>) -> Result<Self> {
        self.set_training_mazes(extra, derive_seed(self.seed, 2))?;
        Ok(self)
    }

    /// The training mazes past the trainer's own (empty: one maze).
    pub fn training_mazes(&self) -> Vec<&Maze> {
        self.worlds[1..].iter().map(|w| &w.maze).collect()
    }

    pub(crate) fn set_training_mazes(&mut self, extra: Vec<Maze>, seed: u64) -> Result<()> {
        let mut mazes = vec![self.maze.clone()];
        mazes.extend(extra);
        let m = mazes.len();
        if m > 1 && self.sac.encoder.kind() == crate::encoder::InputKind::Global {
            return Err(LearnError::Config(
                "training across mazes needs input = \"local\": a global policy's positions mean \
                 something in one maze only"
                    .into(),
            ));
        }
        if m > self.cfg.num_envs || m > usize::from(u16::MAX) + 1 {
            return Err(LearnError::Config(format!(
                "training across {m} mazes needs at least as many worlds: num_envs is {}",
                self.cfg.num_envs
            )));
        }
        let n = self.cfg.num_envs;
        let mut worlds = Vec::with_capacity(m);
        let mut encoders = Vec::with_capacity(m);
        let mut env_mazes = Vec::with_capacity(n);
        let mut first_env = 0;
        for (k, maze) in mazes.into_iter().enumerate() {
            let count = n / m + usize::from(k < n % m);
            self.train_env_cfg
                .validate(&maze)
                .map_err(|e| LearnError::Config(format!("training maze {}: {e}", maze.name())))?;
            let envs = Self::fresh_worlds(
                &maze,
                &self.train_env_cfg,
                count,
                if k == 0 {
                    seed
                } else {
                    derive_seed(seed, k as u64)
                },
            )?;
            encoders.push(self.sac.encoder.for_maze(&maze));
            env_mazes.extend(std::iter::repeat_n(k as u16, count));
            worlds.push(Worlds {
                maze,
                envs,
                first_env,
            });
            first_env += count;
        }
        self.buffer.clear_staging();
        self.buffer.set_env_mazes(env_mazes);
        self.worlds = worlds;
        self.encoders = encoders;
        Ok(())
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
    /// Training wall time, seconds, summed over resumes.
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
    /// Losses of the latest update with statistics (every 100th).
    pub fn last_stats(&self) -> UpdateStats {
        self.last_stats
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
            encoder: self.sac.encoder.clone(),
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

    /// Runs `n` more gradient updates collecting inline ([`crate::train_loop::train`] with the
    /// trainer's own worlds), calling `observer` with progress.
    pub fn run_updates(&mut self, n: u64, observer: &mut dyn FnMut(&Progress)) -> Result<()> {
        let schedule = Schedule::inline(Some(self.updates() + n), None);
        train(
            self,
            &mut crate::train_loop::InlineEnvs,
            &schedule,
            observer,
        )?;
        Ok(())
    }

    // --- experience: collected inline, or elsewhere and ingested ---

    /// One vectorised env step of all worlds (uniform random actions until `learning_starts`
    /// env steps, then the stochastic policy); stores the transitions, commits finished episodes.
    pub(crate) fn collect_step(&mut self) -> Result<()> {
        self.collected_inline = true;
        let actor = (self.env_steps >= self.cfg.learning_starts).then(|| self.sac.actor.valid());
        for (w, encoder) in self.worlds.iter_mut().zip(&self.encoders) {
            let n = w.envs.len();
            let obs: Vec<_> = w.envs.observations().to_vec();
            let mut actions = vec![[0.0f32; ACT_DIM]; n];
            explore(
                actor.as_ref(),
                encoder,
                [self.cfg.log_std_min, self.cfg.log_std_max],
                &obs,
                &mut self.rng,
                &mut actions,
            );
            let results = w
                .envs
                .step(&actions)
                .map_err(|e| LearnError::Sim(e.to_string()))?;
            for i in 0..n {
                let r = &results[i];
                let mut next_obs = [0.0; OBS_DIM];
                next_obs.copy_from_slice(&r.obs.observation);
                let env = w.first_env + i;
                self.buffer.push(
                    env,
                    EnvTransition {
                        obs: obs[i].observation,
                        action: actions[i],
                        next_obs,
                        desired_goal: obs[i].desired_goal,
                    },
                );
                if r.terminated || r.truncated {
                    self.buffer.end_episode(env);
                    self.episodes += 1;
                    self.recent.push_back(r.success);
                    if self.recent.len() > RECENT {
                        self.recent.pop_front();
                    }
                }
            }
        }
        self.env_steps += self.cfg.num_envs as u64;
        self.vec_steps += 1;
        Ok(())
    }

    /// Vector steps of inline collection so far.
    pub fn vec_steps(&self) -> u64 {
        self.vec_steps
    }

    /// Stores one complete episode collected elsewhere (a rollout worker) in the HER buffer,
    /// counted like an inline episode (env steps, episodes, training success). Refused in a
    /// process that also collected inline (their running episodes would mix), and for an empty
    /// episode or one longer than the buffer.
    pub fn ingest_episode(&mut self, episode: &[EnvTransition], success: bool) -> Result<()> {
        if self.collected_inline {
            return Err(LearnError::Config(
                "ingest_episode: this trainer also collects inline (its own worlds); use one or the other"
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
        self.env_steps >= self.cfg.learning_starts
            && self.buffer.written() >= (self.cfg.batch_size as u64).max(self.refill_until)
    }

    // --- learning ---

    /// One SAC update on a fresh HER-relabelled batch from the replay buffer; losses are kept
    /// (for [`Trainer::last_stats`]) when `with_stats`.
    pub fn update(&mut self, with_stats: bool) {
        let p = self.cfg.relabel_probability();
        self.buffer.sample(
            &mut self.rng,
            p,
            self.cfg.n_step,
            self.cfg.gamma,
            &self.train_env_cfg,
            &self.encoders,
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

    /// Records an evaluation of the policy at `updates` and `env_steps` (made now, or on a
    /// thread): the latest evaluation, a curve point, and the run folder's curve files.
    pub fn record_eval(&mut self, updates: u64, env_steps: u64, r: EvalReport) -> Result<()> {
        self.latest_eval = Some(r);
        self.curve.push(
            CurvePoint {
                updates,
                env_steps,
                wall_secs: self.wall_secs,
                success_rate: r.success_rate,
                mean_return: r.mean_return,
                mean_steps: r.mean_steps,
                mean_steps_to_goal: r.mean_steps_to_goal,
            }
            .rounded(),
        );
        if let Some(dir) = &self.run_dir {
            write_curve(dir, &self.curve)?;
        }
        Ok(())
    }

    // --- the trained policy ---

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
            scaling: match &self.sac.encoder {
                Encoder::Global(s) => *s,
                // unused by a local policy; kept so that every policy.json has the field
                Encoder::Local(_) => {
                    crate::nets::InputScaling::for_maze(&self.maze, self.cfg.relative_goal_input)
                }
            },
            seed: self.seed,
            threads: crate::backend_threads(),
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
