//! Replay buffer with Hindsight Experience Replay (`future` strategy).
//!
//! Each parallel env fills its own staging episode; a finished episode (terminated or truncated)
//! is committed contiguously into a ring buffer of transitions. Every stored transition knows its
//! episode's absolute start index and length, so a `future` goal is the achieved goal after a
//! uniformly chosen step t' in [t, end) of the same episode (stable-baselines3's rule, which
//! includes the transition's own next position). Only committed episodes are sampled.
//!
//! A sampled transition keeps its own goal with probability 1 / (k + 1) and gets a future goal
//! otherwise; in both cases the reward is recomputed from the goal with the env's threshold
//! (`EnvConfig::reward`), and the transition is terminal exactly when that reward is a success and
//! the env terminates on success (timeouts are never terminal).

use gdgr_core::EnvConfig;
use gdgr_core::consts::{ACT_DIM, GOAL_DIM, OBS_DIM, REWARD_SUCCESS};
use rand::Rng;

use crate::encoder::Encoder;

/// One env transition as collected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvTransition {
    pub obs: [f32; OBS_DIM],
    pub action: [f32; ACT_DIM],
    pub next_obs: [f32; OBS_DIM],
    pub desired_goal: [f32; GOAL_DIM],
}

/// A training batch in preallocated host buffers, row-major, ready for upload.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub size: usize,
    /// Width of one feature row.
    pub input_dim: usize,
    /// `[B, input_dim]` features of (obs, goal).
    pub input: Vec<f32>,
    /// `[B, input_dim + 2]` features of (obs, goal) followed by the action (critic input).
    pub input_action: Vec<f32>,
    /// `[B, input_dim]` features of (next obs, goal).
    pub next_input: Vec<f32>,
    /// `[B]` rewards recomputed for the (possibly relabelled) goal; with n-step returns the
    /// discounted sum over up to n steps of the same episode.
    pub reward: Vec<f32>,
    /// `[B]` 1 - terminal (within the summed steps).
    pub not_done: Vec<f32>,
    /// `[B]` discount of the bootstrap: gamma^m (1 - terminal), m the steps summed in `reward`.
    pub discount: Vec<f32>,
    /// `[B]` whether the goal was relabelled (for tests and statistics).
    pub relabelled: Vec<bool>,
    /// `[B]` the goal used, metres (for tests).
    pub goal: Vec<[f32; GOAL_DIM]>,
    /// `[B]` absolute buffer index of the sampled transition (for tests).
    pub index: Vec<u64>,
    /// `[B]` absolute index of the transition whose achieved goal was used (== index if not relabelled).
    pub goal_index: Vec<u64>,
}

impl Batch {
    pub fn new(size: usize, input_dim: usize) -> Self {
        Self {
            size,
            input_dim,
            input: vec![0.0; size * input_dim],
            input_action: vec![0.0; size * (input_dim + ACT_DIM)],
            next_input: vec![0.0; size * input_dim],
            reward: vec![0.0; size],
            not_done: vec![0.0; size],
            discount: vec![0.0; size],
            relabelled: vec![false; size],
            goal: vec![[0.0; GOAL_DIM]; size],
            index: vec![0; size],
            goal_index: vec![0; size],
        }
    }
}

/// The HER replay buffer.
#[derive(Debug, Clone)]
pub struct HerBuffer {
    capacity: usize,
    obs: Vec<[f32; OBS_DIM]>,
    action: Vec<[f32; ACT_DIM]>,
    next_obs: Vec<[f32; OBS_DIM]>,
    goal: Vec<[f32; GOAL_DIM]>,
    /// Absolute index of the first transition of the slot's episode.
    ep_start: Vec<u64>,
    /// Length of the slot's episode.
    ep_len: Vec<u32>,
    /// Index of the maze (the encoder of [`HerBuffer::sample`]) the slot's episode ran in.
    maze: Vec<u16>,
    /// The maze of each env's episodes (all 0 unless [`HerBuffer::set_env_mazes`]).
    env_maze: Vec<u16>,
    /// Transitions committed so far (absolute index of the next one).
    written: u64,
    staging: Vec<Vec<EnvTransition>>,
}

impl HerBuffer {
    /// A buffer of `capacity` transitions fed by `n_envs` parallel envs.
    pub fn new(capacity: usize, n_envs: usize) -> Self {
        Self {
            capacity,
            obs: Vec::with_capacity(capacity.min(1 << 20)),
            action: Vec::with_capacity(capacity.min(1 << 20)),
            next_obs: Vec::with_capacity(capacity.min(1 << 20)),
            goal: Vec::with_capacity(capacity.min(1 << 20)),
            ep_start: Vec::with_capacity(capacity.min(1 << 20)),
            ep_len: Vec::with_capacity(capacity.min(1 << 20)),
            maze: Vec::with_capacity(capacity.min(1 << 20)),
            env_maze: vec![0; n_envs],
            written: 0,
            staging: vec![Vec::new(); n_envs],
        }
    }

    /// The maze index of each env (training across mazes: env `i`'s episodes are encoded with
    /// `encoders[mazes[i]]` by [`HerBuffer::sample`]).
    pub fn set_env_mazes(&mut self, mazes: Vec<u16>) {
        assert_eq!(mazes.len(), self.staging.len(), "one maze index per env");
        self.env_maze = mazes;
    }

    /// Transitions available for sampling.
    pub fn len(&self) -> usize {
        (self.written as usize).min(self.capacity)
    }

    pub fn is_empty(&self) -> bool {
        self.written == 0
    }

    /// Transitions ever committed.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Appends a transition to env `env`'s running episode.
    pub fn push(&mut self, env: usize, t: EnvTransition) {
        self.staging[env].push(t);
    }

    /// Ends env `env`'s episode: commits it to the ring buffer. Returns its length.
    pub fn end_episode(&mut self, env: usize) -> usize {
        let ep = std::mem::take(&mut self.staging[env]);
        let len = ep.len();
        let maze = self.env_maze[env];
        assert!(
            len <= self.capacity,
            "an episode of {len} steps does not fit a buffer of {}",
            self.capacity
        );
        let start = self.written;
        for t in &ep {
            let slot = (self.written % self.capacity as u64) as usize;
            if slot == self.obs.len() {
                self.obs.push(t.obs);
                self.action.push(t.action);
                self.next_obs.push(t.next_obs);
                self.goal.push(t.desired_goal);
                self.ep_start.push(start);
                self.ep_len.push(len as u32);
                self.maze.push(maze);
            } else {
                self.obs[slot] = t.obs;
                self.action[slot] = t.action;
                self.next_obs[slot] = t.next_obs;
                self.goal[slot] = t.desired_goal;
                self.ep_start[slot] = start;
                self.ep_len[slot] = len as u32;
                self.maze[slot] = maze;
            }
            self.written += 1;
        }
        let mut ep = ep;
        ep.clear();
        self.staging[env] = ep; // keep the allocation
        len
    }

    /// Drops every running (uncommitted) episode, e.g. after the envs are reset externally.
    pub fn clear_staging(&mut self) {
        for s in &mut self.staging {
            s.clear();
        }
    }

    /// The stored transition at absolute index `abs` (must be in the buffer).
    pub fn get(&self, abs: u64) -> EnvTransition {
        let s = (abs % self.capacity as u64) as usize;
        EnvTransition {
            obs: self.obs[s],
            action: self.action[s],
            next_obs: self.next_obs[s],
            desired_goal: self.goal[s],
        }
    }

    /// Fills `out` with `out.size` transitions sampled uniformly, relabelled with probability
    /// `relabel_p` with a `future` achieved goal, rewards recomputed with `env`, features written
    /// by the encoder of the maze each transition ran in (`encoders[maze index]`, see
    /// [`HerBuffer::set_env_mazes`]; one encoder for one maze).
    ///
    /// With `n_step > 1` the reward is the discounted sum over up to `n_step` steps of the same
    /// episode (stopping at a terminal step or the episode's end) and the bootstrap state is the
    /// last of them; `discount` is gamma^m (0 if terminal). `n_step = 1` is plain one-step TD.
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        rng: &mut impl Rng,
        relabel_p: f64,
        n_step: u32,
        gamma: f32,
        env: &EnvConfig,
        encoders: &[Encoder],
        out: &mut Batch,
    ) {
        assert!(!self.is_empty(), "sampling from an empty replay buffer");
        let cap = self.capacity as u64;
        let len = self.len() as u64;
        let first = self.written - len;
        let d = encoders[0].input_dim();
        let da = d + ACT_DIM;
        for i in 0..out.size {
            let abs = first + rng.random_range(0..len);
            let slot = (abs % cap) as usize;
            let start = self.ep_start[slot];
            let end = start + self.ep_len[slot] as u64; // absolute, exclusive
            let (goal, goal_abs, relabelled) = if rng.random_bool(relabel_p) {
                let future = rng.random_range(abs..end);
                let n = self.next_obs[(future % cap) as usize];
                ([n[0], n[1]], future, true)
            } else {
                (self.goal[slot], abs, false)
            };
            // n-step return towards `goal`
            let mut ret = 0.0f32;
            let mut disc = 1.0f32;
            let mut terminal = false;
            let mut last = slot;
            let mut k = abs;
            while k < end && k < abs + n_step.max(1) as u64 {
                let s = (k % cap) as usize;
                let nx = &self.next_obs[s];
                let (dx, dy) = (nx[0] - goal[0], nx[1] - goal[1]);
                let r = env.reward((dx * dx + dy * dy).sqrt());
                ret += disc * r;
                disc *= gamma;
                last = s;
                k += 1;
                if env.terminate_on_success && r == REWARD_SUCCESS {
                    terminal = true;
                    break;
                }
            }
            let obs = &self.obs[slot];
            let next = &self.next_obs[last];
            let encoder = &encoders[self.maze[slot] as usize];
            let input = &mut out.input[i * d..(i + 1) * d];
            encoder.write(obs, &goal, input);
            let row = &mut out.input_action[i * da..(i + 1) * da];
            row[..d].copy_from_slice(input);
            row[d..].copy_from_slice(&self.action[slot]);
            encoder.write(next, &goal, &mut out.next_input[i * d..(i + 1) * d]);
            out.reward[i] = ret;
            out.not_done[i] = if terminal { 0.0 } else { 1.0 };
            out.discount[i] = if terminal { 0.0 } else { disc };
            out.relabelled[i] = relabelled;
            out.goal[i] = goal;
            out.index[i] = abs;
            out.goal_index[i] = goal_abs;
        }
    }
}
