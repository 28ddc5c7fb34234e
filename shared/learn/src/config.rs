//! Every hyperparameter of the learner in one struct, with the presets `paper` and `fast`.
//!
//! `config/learner.toml` holds one table per preset (`[paper]`, `[fast]`), each listing every
//! field with a comment; [`LearnerConfig::load`] reads one table and refuses unknown or missing
//! fields (a preset that leaves a field out is an error naming the preset and the field, never
//! silently the paper value). [`LearnerConfig::paper`] and [`LearnerConfig::fast`] are the same
//! values in code.

use std::path::Path;

use serde::{Deserialize, Serialize};

use gdgr_core::toml_file::{self, BadValue, TomlError, ensure};

use crate::encoder::{InputKind, LocalSpec};
use crate::error::{LearnError, Result};

/// A file's error as the learner's configuration error (its text names file, line and column).
/// The learner configuration file the commands and services read when none is given, relative
/// to the working directory (the built-in presets when it does not exist).
pub const DEFAULT_CONFIG_FILE: &str = "config/learner.toml";

fn config_error(e: TomlError) -> LearnError {
    LearnError::Config(e.to_string())
}

/// Largest `local_patch_radius` (a 9 x 9 patch).
pub const MAX_LOCAL_PATCH_RADIUS: usize = 4;
/// Largest `local_waypoints`.
pub const MAX_LOCAL_WAYPOINTS: usize = 8;

/// Hindsight goal-selection strategy. Only `future` (the paper's) is implemented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HerStrategy {
    /// Relabel with an achieved goal from later in the same episode (uniform over t..end).
    Future,
}

/// All hyperparameters of goal-conditioned SAC + HER. See `config/learner.toml` for each field.
///
/// Unknown and missing fields are refused, with one exception for the configurations saved in
/// run and policy folders: those written before multi-process training have no
/// `weights_every` and `max_update_ratio`, which then take their `paper` values. Presets
/// ([`LearnerConfig::from_toml_str`]) must list every field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
    /// Replay buffer capacity, transitions.
    pub buffer_size: usize,
    /// Env transitions (over all parallel envs) collected with uniform random actions before the
    /// first gradient update.
    pub learning_starts: u64,
    /// Adam learning rate of actor, critics and entropy coefficient.
    pub learning_rate: f64,
    /// Transitions per gradient update.
    pub batch_size: usize,
    /// Polyak coefficient of the target critics: target <- tau * online + (1 - tau) * target.
    pub tau: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Vectorised env steps between two training rounds.
    pub train_freq: u32,
    /// Gradient updates per training round.
    pub gradient_steps: u32,
    /// Hidden layer widths of the actor MLP.
    pub actor_hidden: Vec<usize>,
    /// Hidden layer widths of each of the two critic MLPs.
    pub critic_hidden: Vec<usize>,
    /// Number of HER-sampled goals per real transition: a sampled transition is relabelled with
    /// probability k / (k + 1).
    pub her_k: u32,
    /// HER goal-selection strategy.
    pub her_strategy: HerStrategy,
    /// Steps of the TD return (1: one-step SAC; n: rewards of up to n steps of the same episode
    /// recomputed for the goal, then bootstrap with gamma^n).
    pub n_step: u32,
    /// Parallel training environments (one BatchEnv world each).
    pub num_envs: usize,
    /// Step limit of a training episode (evaluation always uses the env's limit).
    pub train_episode_steps: u32,
    /// Target entropy of the automatic entropy tuning (SAC's heuristic is -|A| = -2).
    pub target_entropy: f32,
    /// Initial entropy coefficient alpha.
    pub init_alpha: f32,
    /// Lower clamp of the actor's log standard deviation.
    pub log_std_min: f32,
    /// Upper clamp of the actor's log standard deviation.
    pub log_std_max: f32,
    /// Clip the TD target to [-1 / (1 - gamma), 0], the value range of -1/0 rewards.
    pub clip_target: bool,
    /// Add the goal offset (goal - position) as two extra network inputs.
    pub relative_goal_input: bool,
    /// Updates between two evaluations in `Trainer::run_updates` (0: never).
    pub eval_every: u64,
    /// Episodes (random start, random goal) per evaluation.
    pub eval_episodes: usize,
    /// Seed of the evaluation start/goal pairs (fixed, independent of the training seed).
    pub eval_seed: u64,
    /// Updates between two checkpoints when a run folder is set (0: never).
    pub checkpoint_every: u64,
    /// Multi-process training: updates between two publications of the actor's weights to the
    /// simulators (K); the simulators act with weights at most this many updates old.
    #[serde(default = "saved_before_multi_process::weights_every")]
    pub weights_every: u64,
    /// Multi-process training: at most this many updates per `num_envs` transitions received
    /// (past `learning_starts`); 1 is the inline ratio of one update per vector step. Bounds
    /// overfitting when the simulators are slow or gone: the learner then waits for experience.
    #[serde(default = "saved_before_multi_process::max_update_ratio")]
    pub max_update_ratio: f64,
    /// The policy input ([`crate::encoder`]): `global` (positions scaled by the map's half size:
    /// one maze) or `local` (velocity, goal offset, wall patch and shortest-path waypoints: any
    /// maze). Configurations saved before it existed are `global`.
    #[serde(default)]
    pub input: InputKind,
    /// `input = "local"`: radius of the wall patch around the ball, cells ((2r+1)^2 inputs).
    #[serde(default = "saved_before_local_input::local_patch_radius")]
    pub local_patch_radius: usize,
    /// `input = "local"`: cells of the shortest path ahead given as inputs (0: none).
    #[serde(default = "saved_before_local_input::local_waypoints")]
    pub local_waypoints: usize,
}

/// The defaults of the local-input fields, for configurations saved before they existed.
mod saved_before_local_input {
    pub fn local_patch_radius() -> usize {
        super::LearnerConfig::paper().local_patch_radius
    }
    pub fn local_waypoints() -> usize {
        super::LearnerConfig::paper().local_waypoints
    }
}

/// The `paper` values of the fields that configurations saved before multi-process training
/// lack (see [`LearnerConfig`]).
mod saved_before_multi_process {
    pub fn weights_every() -> u64 {
        super::LearnerConfig::paper().weights_every
    }
    pub fn max_update_ratio() -> f64 {
        super::LearnerConfig::paper().max_update_ratio
    }
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl LearnerConfig {
    /// The paper's hyperparameters (appendix), the rest stable-baselines3's SAC defaults.
    pub fn paper() -> Self {
        Self {
            buffer_size: 1_000_000,
            learning_starts: 1_500,
            learning_rate: 3e-4,
            batch_size: 256,
            tau: 0.005,
            gamma: 0.99,
            train_freq: 1,
            gradient_steps: 1,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            her_k: 4,
            her_strategy: HerStrategy::Future,
            n_step: 1,
            num_envs: 1,
            train_episode_steps: 1000,
            target_entropy: -2.0,
            init_alpha: 1.0,
            log_std_min: -20.0,
            log_std_max: 2.0,
            clip_target: false,
            relative_goal_input: false,
            eval_every: 20_000,
            eval_episodes: 200,
            eval_seed: 20_240_917,
            checkpoint_every: 20_000,
            weights_every: 200,
            max_update_ratio: 2.0,
            input: InputKind::Global,
            local_patch_radius: 2,
            local_waypoints: 2,
        }
    }

    /// The measured-fastest settings to 90% success on four_rooms (see `config/learner.toml`).
    pub fn fast() -> Self {
        Self {
            buffer_size: 1_000_000,
            learning_starts: 10_000,
            learning_rate: 1e-3,
            batch_size: 256,
            tau: 0.01,
            gamma: 0.995,
            train_freq: 1,
            gradient_steps: 1,
            actor_hidden: vec![128, 128],
            critic_hidden: vec![128, 128],
            her_k: 4,
            her_strategy: HerStrategy::Future,
            n_step: 10,
            num_envs: 16,
            train_episode_steps: 300,
            target_entropy: -2.0,
            init_alpha: 0.1,
            log_std_min: -20.0,
            log_std_max: 2.0,
            clip_target: true,
            relative_goal_input: true,
            eval_every: 5_000,
            eval_episodes: 200,
            eval_seed: 20_240_917,
            checkpoint_every: 10_000,
            weights_every: 200,
            max_update_ratio: 2.0,
            input: InputKind::Global,
            local_patch_radius: 2,
            local_waypoints: 2,
        }
    }

    /// The transferable policy's settings (`policies/transfer`): `fast` with the local input,
    /// and 24 worlds to spread over the training mazes.
    pub fn transfer() -> Self {
        Self {
            input: InputKind::Local,
            num_envs: 24,
            ..Self::fast()
        }
    }

    /// A preset by name: `paper`, `fast` or `transfer`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "fast" => Ok(Self::fast()),
            "transfer" => Ok(Self::transfer()),
            other => Err(LearnError::Config(format!(
                "unknown preset {other:?}; known: paper, fast, transfer"
            ))),
        }
    }

    /// Reads the table `preset` of a TOML file such as `config/learner.toml`. A missing or
    /// unreadable file is an error naming it and the OS error; every error in it names the file,
    /// line and column.
    pub fn load(path: impl AsRef<Path>, preset: &str) -> Result<Self> {
        let path = path.as_ref();
        let text = toml_file::read(path).map_err(config_error)?;
        Self::parse(&text, &path.display().to_string(), preset)
    }

    /// Parses the table `preset` of a TOML document; it must give every field.
    pub fn from_toml_str(text: &str, preset: &str) -> Result<Self> {
        Self::parse(text, "(learner config)", preset)
    }

    /// [`LearnerConfig::from_toml_str`] with `origin` (the file) named in errors.
    pub fn parse(text: &str, origin: &str, preset: &str) -> Result<Self> {
        let doc: toml::Table = toml_file::parse(text, origin).map_err(config_error)?;
        let table = doc.get(preset).ok_or_else(|| {
            let known: Vec<&String> = doc.keys().collect();
            LearnError::Config(format!("{origin}: no table [{preset}]; tables: {known:?}"))
        })?;
        let given = table.as_table().ok_or_else(|| {
            config_error(toml_file::invalid(
                text,
                origin,
                &[preset],
                format!("[{preset}] must be a table of fields"),
            ))
        })?;
        // an unknown key or a wrong type is named at its place (with a "did you mean" for a key);
        // missing fields are named all at once, below
        let typed = toml_file::parse_table::<LearnerConfig>(text, origin, preset);
        let every_field =
            toml::Table::try_from(Self::paper()).map_err(|e| LearnError::Config(e.to_string()))?;
        let missing: Vec<&str> = every_field
            .keys()
            .filter(|k| !given.contains_key(*k))
            .map(String::as_str)
            .collect();
        let cfg = match typed {
            Err(e) if missing.is_empty() || !e.reason().starts_with("missing field") => {
                return Err(config_error(e));
            }
            Ok(Some(cfg)) if missing.is_empty() => cfg,
            _ => {
                return Err(config_error(toml_file::invalid(
                    text,
                    origin,
                    &[preset],
                    format!(
                        "[{preset}]: missing field{} {} (a preset must give every field)",
                        if missing.len() == 1 { "" } else { "s" },
                        missing.join(", ")
                    ),
                )));
            }
        };
        cfg.check()
            .map_err(|e| config_error(e.in_text(text, origin, &[preset])))?;
        Ok(cfg)
    }

    /// A copy with fields overridden by `key=value` strings (values in TOML syntax, e.g.
    /// `critic_hidden=[128,128]`, `learning_rate=1e-3`); unknown keys are refused.
    pub fn with_overrides<S: AsRef<str>>(&self, overrides: &[S]) -> Result<Self> {
        let mut table =
            toml::Table::try_from(self).map_err(|e| LearnError::Config(e.to_string()))?;
        for o in overrides {
            let o = o.as_ref();
            let (k, v) = o
                .split_once('=')
                .ok_or_else(|| LearnError::Config(format!("override {o:?} is not key=value")))?;
            let k = k.trim();
            if !table.contains_key(k) {
                return Err(LearnError::Config(format!(
                    "override {o:?}: no field {k:?}"
                )));
            }
            let parsed: toml::Table =
                toml_file::parse(&format!("v = {}", v.trim()), &format!("override {o:?}"))
                    .map_err(config_error)?;
            table.insert(k.to_string(), parsed["v"].clone());
        }
        let cfg: LearnerConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| LearnError::Config(format!("overrides: {e}")))?;
        cfg.check()
            .map_err(|e| LearnError::Config(format!("--set: {e}")))?;
        Ok(cfg)
    }

    /// Checks ranges; names the offending field, its value and the allowed range.
    pub fn validate(&self) -> Result<()> {
        self.check().map_err(|e| LearnError::Config(e.to_string()))
    }

    /// [`LearnerConfig::validate`] as the [`BadValue`] (to place it in a file).
    pub fn check(&self) -> std::result::Result<(), BadValue> {
        let positive_count = |key: &str, v: u64| ensure(v >= 1, key, v, "at least 1");
        positive_count("batch_size", self.batch_size as u64)?;
        ensure(
            self.buffer_size >= self.batch_size,
            "buffer_size",
            self.buffer_size,
            &format!("at least batch_size ({})", self.batch_size),
        )?;
        ensure(
            self.learning_rate > 0.0 && self.learning_rate.is_finite(),
            "learning_rate",
            self.learning_rate,
            "a finite number > 0",
        )?;
        ensure(
            self.tau > 0.0 && self.tau <= 1.0,
            "tau",
            self.tau,
            "in (0, 1]",
        )?;
        ensure(
            self.gamma > 0.0 && self.gamma < 1.0,
            "gamma",
            self.gamma,
            "in (0, 1)",
        )?;
        positive_count("train_freq", self.train_freq as u64)?;
        positive_count("gradient_steps", self.gradient_steps as u64)?;
        for (key, widths) in [
            ("actor_hidden", &self.actor_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            ensure(
                !widths.is_empty() && !widths.contains(&0),
                key,
                format!("{widths:?}"),
                "at least one hidden layer, every width at least 1",
            )?;
        }
        positive_count("n_step", self.n_step as u64)?;
        positive_count("num_envs", self.num_envs as u64)?;
        positive_count("train_episode_steps", self.train_episode_steps as u64)?;
        ensure(
            self.target_entropy.is_finite(),
            "target_entropy",
            self.target_entropy,
            "finite",
        )?;
        ensure(
            self.init_alpha > 0.0 && self.init_alpha.is_finite(),
            "init_alpha",
            self.init_alpha,
            "a finite number > 0",
        )?;
        ensure(
            self.max_update_ratio.is_finite() && self.max_update_ratio > 0.0,
            "max_update_ratio",
            self.max_update_ratio,
            "a finite number > 0",
        )?;
        positive_count("weights_every", self.weights_every)?;
        positive_count("eval_episodes", self.eval_episodes as u64)?;
        ensure(
            self.log_std_min.is_finite(),
            "log_std_min",
            self.log_std_min,
            "finite",
        )?;
        ensure(
            self.log_std_max.is_finite(),
            "log_std_max",
            self.log_std_max,
            "finite",
        )?;
        ensure(
            self.local_patch_radius <= MAX_LOCAL_PATCH_RADIUS,
            "local_patch_radius",
            self.local_patch_radius,
            &format!("at most {MAX_LOCAL_PATCH_RADIUS}"),
        )?;
        ensure(
            self.local_waypoints <= MAX_LOCAL_WAYPOINTS,
            "local_waypoints",
            self.local_waypoints,
            &format!("at most {MAX_LOCAL_WAYPOINTS}"),
        )?;
        ensure(
            self.log_std_min < self.log_std_max,
            "log_std_min",
            self.log_std_min,
            &format!("below log_std_max ({})", self.log_std_max),
        )?;
        Ok(())
    }

    /// The parameters of the local input (used when `input = "local"`).
    pub fn local_spec(&self) -> LocalSpec {
        LocalSpec {
            patch_radius: self.local_patch_radius,
            waypoints: self.local_waypoints,
        }
    }

    /// Probability that a sampled transition gets a hindsight goal: k / (k + 1).
    pub fn relabel_probability(&self) -> f64 {
        self.her_k as f64 / (self.her_k as f64 + 1.0)
    }
}

/// Overrides (`--set` syntax) that shrink the `fast` preset to what the multi-process learning
/// tests (`tests/distributed_training.rs`, `services/cli/tests/train.rs`) train with in seconds:
/// 64x64 nets, 8 worlds, 200-step episodes.
pub const LEARNING_TEST_OVERRIDES: [&str; 7] = [
    "actor_hidden=[64,64]",
    "critic_hidden=[64,64]",
    "learning_starts=2000",
    "batch_size=128",
    "num_envs=8",
    "train_episode_steps=200",
    "eval_episodes=100",
];
