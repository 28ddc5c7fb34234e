//! Training across processes, the library half: flat actor weights, experience from other
//! processes, and the rollout worker.
//!
//! * [`FlatWeights`]: the actor as one `Vec<f32>` with a layout id, so the learner can publish it
//!   (on the `weights` service) and a simulator can rebuild an identical actor from it. Order:
//!   for each hidden layer then the head, the weight `[in, out]` row-major, then the bias `[out]`.
//!   The layout id hashes that order's shapes and the input encoder (kind and parameters); [`actor_from_flat`] refuses a
//!   different id or length with an error naming both.
//! * [`RolloutStep`]: one environment step as it crosses a process boundary (the service crates
//!   convert it to and from `gdgr_msg::Transition`; this crate knows no IPC).
//! * [`EpisodeAssembler`]: the learner's staging of episodes that arrive interleaved from many
//!   workers and worlds, keyed by (worker id, episode id), so HER's `future` relabelling stays
//!   inside one episode. Complete episodes go to [`crate::Trainer::ingest_episode`]; the learner
//!   service trains on them with [`crate::train_loop::train`].
//! * [`Rollout`]: a rollout worker: a [`BatchEnv`] and a copy of the actor; uniform random actions
//!   until it has weights (SAC's `learning_starts`), then stochastic actions of the policy.

use std::collections::HashMap;

use burn::module::Param;
use burn::tensor::{Device, TensorData};
use gdgr_core::consts::{ACT_DIM, GOAL_DIM, OBS_DIM, REWARD_SUCCESS};
use gdgr_core::{EnvConfig, Maze};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::dist::explore;
use crate::encoder::Encoder;
use crate::error::{LearnError, Result};
use crate::her::EnvTransition;
use crate::nets::{Actor, Dense};
use crate::policy::Policy;
use crate::sac::to_vec;
use crate::sim::BatchEnv;

/// The actor's parameters in one flat vector, with the id of their layout.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatWeights {
    pub layout_id: u32,
    pub values: Vec<f32>,
}

fn layout_descriptor(encoder: &Encoder, hidden: &[usize]) -> String {
    format!(
        "gdgr.actor.v1 in={} hidden={hidden:?} out={} {}",
        encoder.input_dim(),
        2 * ACT_DIM,
        encoder.layout_descriptor()
    )
}

/// The layout id of an actor with these hidden widths and this input encoder.
pub fn actor_layout_id(encoder: &Encoder, hidden: &[usize]) -> u32 {
    gdgr_core::hash::fnv1a_32(layout_descriptor(encoder, hidden).as_bytes())
}

/// Number of parameters of an actor with these hidden widths and this input encoder.
pub fn actor_param_count(encoder: &Encoder, hidden: &[usize]) -> usize {
    let mut d = encoder.input_dim();
    let mut n = 0;
    for &h in hidden.iter().chain(std::iter::once(&(2 * ACT_DIM))) {
        n += d * h + h;
        d = h;
    }
    n
}

/// Hidden widths of an actor, read from its weights.
pub fn actor_hidden(actor: &Actor) -> Vec<usize> {
    actor.hidden.iter().map(|l| l.weight.dims()[1]).collect()
}

/// The actor's parameters, flattened in the documented order.
pub fn actor_to_flat(actor: &Actor, encoder: &Encoder) -> FlatWeights {
    let mut values = Vec::new();
    for layer in actor.hidden.iter().chain(std::iter::once(&actor.head)) {
        values.extend(to_vec(layer.weight.val()));
        values.extend(to_vec(layer.bias.val()));
    }
    FlatWeights {
        layout_id: actor_layout_id(encoder, &actor_hidden(actor)),
        values,
    }
}

/// Rebuilds an actor (hidden widths `hidden`, input `encoder`) from flat weights on `device`.
///
/// Refuses, with an error naming both values, a layout id or a length that does not match, and
/// non-finite values.
pub fn actor_from_flat(
    encoder: &Encoder,
    hidden: &[usize],
    layout_id: u32,
    values: &[f32],
    device: &Device,
) -> Result<Actor> {
    let want = actor_layout_id(encoder, hidden);
    if layout_id != want {
        return Err(LearnError::Checkpoint(format!(
            "policy weights: layout id {layout_id:#010x} does not match this actor's {want:#010x} ({}); learner and simulator must use the same map and actor config",
            layout_descriptor(encoder, hidden)
        )));
    }
    let n = actor_param_count(encoder, hidden);
    if values.len() != n {
        return Err(LearnError::Checkpoint(format!(
            "policy weights: {} values, but layout {want:#010x} has {n} parameters",
            values.len()
        )));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(LearnError::Checkpoint(format!(
            "policy weights: value {i} is not finite ({})",
            values[i]
        )));
    }
    let mut at = 0;
    let mut take = |d_in: usize, d_out: usize| {
        let w = values[at..at + d_in * d_out].to_vec();
        at += d_in * d_out;
        let b = values[at..at + d_out].to_vec();
        at += d_out;
        Dense {
            weight: Param::from_data(TensorData::new(w, [d_in, d_out]), device),
            bias: Param::from_data(TensorData::new(b, [d_out]), device),
        }
    };
    let mut layers = Vec::with_capacity(hidden.len());
    let mut d = encoder.input_dim();
    for &h in hidden {
        layers.push(take(d, h));
        d = h;
    }
    let head = take(d, 2 * ACT_DIM);
    Ok(Actor {
        hidden: layers,
        head,
    })
}

impl Policy {
    /// The actor as flat weights (what the learner publishes).
    pub fn actor_weights(&self) -> FlatWeights {
        actor_to_flat(&self.actor, &self.encoder)
    }

    /// Replaces the actor by one rebuilt from flat weights of the same layout (the critic is kept).
    pub fn set_actor_weights(&mut self, layout_id: u32, values: &[f32]) -> Result<()> {
        let hidden = actor_hidden(&self.actor);
        self.actor = actor_from_flat(&self.encoder, &hidden, layout_id, values, &self.device)?;
        Ok(())
    }
}

/// One environment step as it crosses a process boundary.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RolloutStep {
    /// Unique per worker; a worker numbers its episodes from a base of its choice.
    pub episode_id: u64,
    /// 0 for the first step of an episode.
    pub step_in_episode: u32,
    pub obs: [f32; OBS_DIM],
    pub desired_goal: [f32; GOAL_DIM],
    pub action: [f32; ACT_DIM],
    pub next_obs: [f32; OBS_DIM],
    pub reward: f32,
    /// The goal was reached and the settings end episodes on success.
    pub terminated: bool,
    /// The step limit was reached.
    pub truncated: bool,
}

impl RolloutStep {
    fn transition(&self) -> EnvTransition {
        EnvTransition {
            obs: self.obs,
            action: self.action,
            next_obs: self.next_obs,
            desired_goal: self.desired_goal,
        }
    }

    /// The last step of its episode.
    pub fn ends_episode(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A complete episode from one worker.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub worker_id: u32,
    pub episode_id: u64,
    pub transitions: Vec<EnvTransition>,
    /// The ball was within the success radius at the last step.
    pub success: bool,
}

/// What the assembler has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssemblerStats {
    /// Complete episodes handed out.
    pub episodes: u64,
    /// Transitions of those episodes.
    pub transitions: u64,
    /// Transitions dropped: out-of-order steps (a lost chunk), episodes longer than the limit,
    /// or partial episodes of workers that went silent.
    pub dropped: u64,
    /// Episodes currently being assembled.
    pub staged: usize,
}

struct Staged {
    steps: Vec<EnvTransition>,
    last_touch: u64,
}

/// Assembles episodes from interleaved steps of many workers and worlds.
///
/// A step is appended to the staged episode (worker id, episode id) if its `step_in_episode`
/// is the next one; otherwise that episode is dropped (a chunk was lost or a worker restarted)
/// and a step 0 starts it afresh. Episodes not touched for `stale_after` calls of
/// [`EpisodeAssembler::add_chunk`] are dropped (their worker died), as are episodes longer than
/// `max_len`.
pub struct EpisodeAssembler {
    staged: HashMap<(u32, u64), Staged>,
    max_len: usize,
    stale_after: u64,
    calls: u64,
    stats: AssemblerStats,
}

impl EpisodeAssembler {
    /// `max_len`: the longest episode accepted (the replay buffer's capacity at most).
    pub fn new(max_len: usize, stale_after: u64) -> Self {
        Self {
            staged: HashMap::new(),
            max_len: max_len.max(1),
            stale_after: stale_after.max(1),
            calls: 0,
            stats: AssemblerStats::default(),
        }
    }

    pub fn stats(&self) -> AssemblerStats {
        AssemblerStats {
            staged: self.staged.len(),
            ..self.stats
        }
    }

    /// Adds one chunk of a worker's steps; returns the episodes it completed.
    pub fn add_chunk(&mut self, worker_id: u32, steps: &[RolloutStep]) -> Vec<Episode> {
        self.calls += 1;
        let mut done = Vec::new();
        for e in steps {
            let key = (worker_id, e.episode_id);
            let expected = self.staged.get(&key).map_or(0, |s| s.steps.len() as u32);
            if e.step_in_episode != expected {
                if let Some(s) = self.staged.remove(&key) {
                    self.stats.dropped += s.steps.len() as u64;
                }
                if e.step_in_episode != 0 {
                    self.stats.dropped += 1;
                    continue;
                }
            }
            let calls = self.calls;
            let s = self.staged.entry(key).or_insert_with(|| Staged {
                steps: Vec::new(),
                last_touch: calls,
            });
            s.steps.push(e.transition());
            s.last_touch = calls;
            if s.steps.len() > self.max_len {
                let s = self.staged.remove(&key).expect("just inserted");
                self.stats.dropped += s.steps.len() as u64;
                continue;
            }
            if e.ends_episode() {
                let s = self.staged.remove(&key).expect("just inserted");
                self.stats.episodes += 1;
                self.stats.transitions += s.steps.len() as u64;
                done.push(Episode {
                    worker_id,
                    episode_id: e.episode_id,
                    transitions: s.steps,
                    success: e.reward == REWARD_SUCCESS,
                });
            }
        }
        if self.calls.is_multiple_of(64) {
            let (now, stale) = (self.calls, self.stale_after);
            let mut dropped = 0;
            self.staged.retain(|_, s| {
                let keep = now - s.last_touch <= stale;
                if !keep {
                    dropped += s.steps.len() as u64;
                }
                keep
            });
            self.stats.dropped += dropped;
        }
        done
    }
}

/// Settings of a rollout worker.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutConfig {
    /// Worlds stepped together.
    pub num_envs: usize,
    /// Hidden widths of the actor (must match the learner's `actor_hidden`).
    pub actor_hidden: Vec<usize>,
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// Seed of the worlds and the action noise.
    pub seed: u64,
    /// First episode id (ids then count up); pick one that differs between restarts.
    pub episode_base: u64,
}

/// A rollout worker: batched worlds and the latest actor; yields steps in fixed-size chunks.
pub struct Rollout {
    cfg: RolloutConfig,
    envs: BatchEnv,
    encoder: Encoder,
    actor: Option<Actor>,
    device: Device,
    version: u64,
    rng: ChaCha8Rng,
    episode: Vec<u64>,
    step: Vec<u32>,
    next_episode: u64,
    pending: Vec<RolloutStep>,
    actions: Vec<[f32; ACT_DIM]>,
    env_steps: u64,
    episodes: u64,
    successes: u64,
}

impl Rollout {
    /// `env` is the training env (its `max_episode_steps` cuts episodes); `encoder` must be the
    /// learner's for this maze ([`Encoder::for_config`] of the learner's configuration; a local
    /// encoder is rebound to `maze`).
    pub fn new(
        maze: &Maze,
        env: EnvConfig,
        encoder: impl Into<Encoder>,
        cfg: RolloutConfig,
    ) -> Result<Self> {
        let encoder = encoder.into().for_maze(maze);
        env.validate(maze)?;
        if cfg.actor_hidden.is_empty() || cfg.actor_hidden.contains(&0) {
            return Err(LearnError::Config(format!(
                "rollout actor_hidden {:?}: needs positive widths",
                cfg.actor_hidden
            )));
        }
        let mut envs = BatchEnv::new(maze, env, cfg.num_envs, cfg.seed)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        envs.set_auto_reset(true);
        envs.reset_all();
        let n = cfg.num_envs;
        Ok(Self {
            envs,
            encoder,
            actor: None,
            device: Device::flex(),
            version: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_f00d),
            episode: (0..n as u64).map(|i| cfg.episode_base + i).collect(),
            step: vec![0; n],
            next_episode: cfg.episode_base + n as u64,
            pending: Vec::new(),
            actions: vec![[0.0; ACT_DIM]; n],
            env_steps: 0,
            episodes: 0,
            successes: 0,
            cfg,
        })
    }

    /// The layout id this worker accepts.
    pub fn layout_id(&self) -> u32 {
        actor_layout_id(&self.encoder, &self.cfg.actor_hidden)
    }

    /// The version of the acting policy (0: none yet, uniform random actions).
    pub fn policy_version(&self) -> u64 {
        self.version
    }

    pub fn has_policy(&self) -> bool {
        self.actor.is_some()
    }

    /// Env steps taken so far (over all worlds).
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Finished episodes and how many of them ended within the success radius.
    pub fn episodes(&self) -> (u64, u64) {
        (self.episodes, self.successes)
    }

    /// Acts with these weights from now on. On error the previous actor (or random) is kept.
    pub fn set_weights(&mut self, version: u64, layout_id: u32, values: &[f32]) -> Result<()> {
        let actor = actor_from_flat(
            &self.encoder,
            &self.cfg.actor_hidden,
            layout_id,
            values,
            &self.device,
        )?;
        self.actor = Some(actor);
        self.version = version;
        Ok(())
    }

    /// One step of every world; appends one [`RolloutStep`] per world to the pending steps.
    pub fn step(&mut self) -> Result<()> {
        let n = self.cfg.num_envs;
        let obs: Vec<_> = self.envs.observations().to_vec();
        explore(
            self.actor.as_ref(),
            &self.encoder,
            [self.cfg.log_std_min, self.cfg.log_std_max],
            &obs,
            &mut self.rng,
            &mut self.actions,
        );
        let results = self
            .envs
            .step(&self.actions)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        for i in 0..n {
            let r = &results[i];
            self.pending.push(RolloutStep {
                episode_id: self.episode[i],
                step_in_episode: self.step[i],
                obs: obs[i].observation,
                desired_goal: obs[i].desired_goal,
                action: self.actions[i],
                next_obs: r.obs.observation,
                reward: r.reward,
                terminated: r.terminated,
                truncated: r.truncated,
            });
            if r.terminated || r.truncated {
                self.episodes += 1;
                self.successes += r.success as u64;
                self.episode[i] = self.next_episode;
                self.next_episode += 1;
                self.step[i] = 0;
            } else {
                self.step[i] += 1;
            }
        }
        self.env_steps += n as u64;
        Ok(())
    }

    /// Steps until `len` steps are pending, then moves exactly `len` of them into `out`
    /// (cleared first); the rest stay pending for the next chunk.
    pub fn next_chunk(&mut self, len: usize, out: &mut Vec<RolloutStep>) -> Result<()> {
        while self.pending.len() < len {
            self.step()?;
        }
        out.clear();
        out.extend(self.pending.drain(..len));
        Ok(())
    }
}

/// The settings of a new training run on the command line, shared by the learner and simulator
/// services (each flattens it into its own arguments; a run folder's settings take precedence).
#[derive(clap::Args, Debug, Clone)]
pub struct TrainingArgs {
    /// Maze to train on (a new run).
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Hyperparameter preset (a new run): a table of --learner-config.
    #[arg(long, default_value = "fast")]
    pub preset: String,
    /// Learner configuration file (a new run). A file given here must be readable (else exit
    /// code 2); without it, config/learner.toml if that exists, else the built-in presets.
    #[arg(long, value_name = "FILE")]
    pub learner_config: Option<std::path::PathBuf>,
    /// Override a config field, TOML syntax (repeatable; a new run).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Goal-directed training on one fixed goal "x,y" (world metres; a new run).
    #[arg(long)]
    pub goal: Option<String>,
}

impl TrainingArgs {
    /// The learner configuration file: `--learner-config`, else
    /// [`crate::config::DEFAULT_CONFIG_FILE`] (the built-in presets when that does not exist).
    pub fn config_file(&self) -> &std::path::Path {
        self.learner_config
            .as_deref()
            .unwrap_or(std::path::Path::new(crate::config::DEFAULT_CONFIG_FILE))
    }

    /// Refuses a `--learner-config` that cannot be read (the error names it and the OS error):
    /// a file given is never replaced by the built-in presets.
    pub fn check_config_file(&self) -> Result<()> {
        if let Some(p) = &self.learner_config {
            gdgr_core::toml_file::read(p)
                .map_err(|e| LearnError::Config(format!("--learner-config: {e}")))?;
        }
        Ok(())
    }

    /// [`training_setup`] of these values (after [`TrainingArgs::check_config_file`]).
    pub fn setup(&self) -> Result<(crate::LearnerConfig, Maze, EnvConfig)> {
        self.check_config_file()?;
        training_setup(
            self.config_file(),
            &self.preset,
            &self.sets,
            &self.map,
            self.goal.as_deref(),
        )
    }
}

/// The settings of a run from command-line values, as `gdgr train` reads them: the table
/// `preset` of `config_file` if that file exists (else the built-in preset), then the `key=value`
/// overrides; the maze by name or path; random goals, or the one goal `"x,y"` (world metres).
pub fn training_setup(
    config_file: &std::path::Path,
    preset: &str,
    overrides: &[String],
    map: &str,
    goal: Option<&str>,
) -> Result<(crate::LearnerConfig, Maze, EnvConfig)> {
    let cfg = if config_file.is_file() {
        crate::LearnerConfig::load(config_file, preset)?
    } else {
        crate::LearnerConfig::preset(preset)?
    };
    let cfg = cfg.with_overrides(overrides)?;
    let maze = Maze::load(map)?;
    let mut env = EnvConfig::default();
    if let Some(g) = goal {
        let goals = gdgr_core::parse_goals(g, &maze)?;
        let [one] = goals.as_slice() else {
            return Err(LearnError::Config(format!(
                "goal {g:?}: give exactly one goal \"x,y\""
            )));
        };
        env.goal = gdgr_core::GoalMode::Fixed(one.0);
    }
    Ok((cfg, maze, env))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LearnerConfig;
    use crate::nets::InputScaling;

    fn exp(ep: u64, step: u32, end: bool) -> RolloutStep {
        RolloutStep {
            episode_id: ep,
            step_in_episode: step,
            obs: [step as f32, 0.0, 0.0, 0.0],
            next_obs: [step as f32 + 1.0, 0.0, 0.0, 0.0],
            reward: if end { 0.0 } else { -1.0 },
            terminated: end,
            ..Default::default()
        }
    }

    #[test]
    fn flat_weights_round_trip_and_refuse_mismatch() {
        let maze = Maze::builtin("empty").unwrap();
        let cfg = LearnerConfig {
            actor_hidden: vec![16, 8],
            critic_hidden: vec![16, 8],
            ..LearnerConfig::fast()
        };
        let scaling = Encoder::from(InputScaling::for_maze(&maze, cfg.relative_goal_input));
        let p = Policy::init(&cfg, scaling.clone(), 3);
        let w = p.actor_weights();
        assert_eq!(w.values.len(), actor_param_count(&scaling, &[16, 8]));
        let mut q = Policy::init(&cfg, scaling.clone(), 4);
        let (o, g) = ([1.0, -2.0, 0.3, 0.1], [2.0, 2.0]);
        assert_ne!(q.forward(&[o], &[g]), p.forward(&[o], &[g]));
        q.set_actor_weights(w.layout_id, &w.values).unwrap();
        assert_eq!(q.forward(&[o], &[g]), p.forward(&[o], &[g]));

        let e = q.set_actor_weights(w.layout_id ^ 1, &w.values).unwrap_err();
        assert!(e.to_string().contains("layout id"), "{e}");
        let e = q
            .set_actor_weights(w.layout_id, &w.values[1..])
            .unwrap_err();
        assert!(e.to_string().contains("parameters"), "{e}");
        let mut bad = w.values.clone();
        bad[5] = f32::NAN;
        assert!(q.set_actor_weights(w.layout_id, &bad).is_err());
        // another maze scaling or width is another layout
        let other = Encoder::from(InputScaling::for_maze(
            &Maze::builtin("medium").unwrap(),
            true,
        ));
        assert_ne!(
            actor_layout_id(&scaling, &[16, 8]),
            actor_layout_id(&scaling, &[16, 16])
        );
        assert_ne!(
            actor_layout_id(&scaling, &[16, 8]),
            actor_layout_id(&other, &[16, 8])
        );
        // the global descriptor is the one ids were computed from before the local input
        // existed: the shipped policy's id is unchanged
        assert_eq!(
            layout_descriptor(&scaling, &[16, 8]),
            format!(
                "gdgr.actor.v1 in=8 hidden=[16, 8] out=4 pos_scale={:08x} vel_scale={:08x} relative_goal=true",
                5.5f32.to_bits(),
                5.0f32.to_bits()
            )
        );
        // a local actor's id names the feature set, not the maze
        let local_cfg = LearnerConfig {
            input: crate::encoder::InputKind::Local,
            ..cfg.clone()
        };
        let l1 = Encoder::for_config(&local_cfg, &maze);
        let l2 = Encoder::for_config(&local_cfg, &Maze::builtin("medium").unwrap());
        assert_eq!(
            actor_layout_id(&l1, &[16, 8]),
            actor_layout_id(&l2, &[16, 8])
        );
        assert_ne!(
            actor_layout_id(&l1, &[16, 8]),
            actor_layout_id(&scaling, &[16, 8])
        );
    }

    #[test]
    fn assembler_keeps_episodes_apart_and_drops_gaps() {
        let mut a = EpisodeAssembler::new(100, 1000);
        // two workers, interleaved episodes with the same ids
        let c1 = [exp(1, 0, false), exp(2, 0, false), exp(1, 1, false)];
        assert!(a.add_chunk(7, &c1).is_empty());
        assert!(a.add_chunk(8, &[exp(1, 0, false)]).is_empty());
        let done = a.add_chunk(7, &[exp(1, 2, true), exp(2, 1, false)]);
        assert_eq!(done.len(), 1);
        assert_eq!((done[0].worker_id, done[0].episode_id), (7, 1));
        assert_eq!(done[0].transitions.len(), 3);
        assert!(done[0].success);
        assert_eq!(done[0].transitions[2].obs[0], 2.0);
        // a gap (step 3 after step 1) drops the episode and the step
        assert!(a.add_chunk(7, &[exp(2, 3, true)]).is_empty());
        let s = a.stats();
        assert_eq!((s.episodes, s.dropped, s.staged), (1, 3, 1));
        // worker 8's episode 1 is intact
        let done = a.add_chunk(8, &[exp(1, 1, true)]);
        assert_eq!(done[0].transitions.len(), 2);
    }

    #[test]
    fn rollout_random_then_policy_chunks() {
        let maze = Maze::builtin("empty").unwrap();
        let cfg = LearnerConfig {
            actor_hidden: vec![16, 16],
            critic_hidden: vec![16, 16],
            ..LearnerConfig::fast()
        };
        let scaling = InputScaling::for_maze(&maze, cfg.relative_goal_input);
        let env = EnvConfig {
            max_episode_steps: 20,
            ..EnvConfig::default()
        };
        let rc = RolloutConfig {
            num_envs: 3,
            actor_hidden: cfg.actor_hidden.clone(),
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
            seed: 5,
            episode_base: 1000,
        };
        let mut r = Rollout::new(&maze, env, scaling, rc).unwrap();
        let mut out = Vec::new();
        r.next_chunk(50, &mut out).unwrap();
        assert_eq!(out.len(), 50);
        assert_eq!(r.policy_version(), 0);
        let mut asm = EpisodeAssembler::new(1000, 100);
        let mut eps = asm.add_chunk(0, &out);
        let p = Policy::init(&cfg, scaling, 1);
        let w = p.actor_weights();
        assert!(r.set_weights(9, w.layout_id ^ 3, &w.values).is_err());
        assert!(!r.has_policy());
        r.set_weights(9, w.layout_id, &w.values).unwrap();
        assert_eq!(r.policy_version(), 9);
        for _ in 0..4 {
            r.next_chunk(50, &mut out).unwrap();
            eps.extend(asm.add_chunk(0, &out));
        }
        // 250 steps over 3 worlds of 20-step episodes: at least 9 complete episodes
        assert!(eps.len() >= 9, "{} episodes", eps.len());
        for e in &eps {
            assert!(e.transitions.len() <= 20);
            for w in e.transitions.windows(2) {
                assert_eq!(w[0].next_obs, w[1].obs, "steps of one episode chain");
            }
        }
        assert_eq!(asm.stats().dropped, 0);
    }
}
