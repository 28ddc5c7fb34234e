//! Evaluation: the deterministic policy tanh(mean) on N episodes run side by side in one BatchEnv
//! (one batched actor forward per step). Starts and goals come from the env's own reset rule
//! (random free cells plus reset noise, start more than 0.5 m from the goal, or the fixed
//! goal/start of the `EnvConfig`) with a fixed evaluation seed, so every evaluation of every
//! policy sees the same episodes.

use gdgr_core::{EnvConfig, Maze};
use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};
use crate::policy::Policy;
use crate::sim::BatchEnv;

/// Outcome of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    /// Fraction of episodes that reached the goal within the step limit.
    pub success_rate: f32,
    /// Mean steps to the goal over the successful episodes (None if none succeeded).
    pub mean_steps_to_goal: Option<f32>,
    /// Mean undiscounted return (-1 per step outside the goal radius).
    pub mean_return: f32,
    /// Mean episode length over all episodes (failures count the full limit).
    pub mean_steps: f32,
}

/// One evaluation episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    pub start: [f32; 2],
    pub goal: [f32; 2],
    pub success: bool,
    pub steps: u32,
    pub ret: f32,
    /// Position at the end of the episode.
    pub end: [f32; 2],
}

/// Runs `episodes` evaluation episodes of `policy` in `maze` under `env` (always with
/// terminate-on-success) seeded by `seed`; one outcome per episode.
pub fn evaluate_episodes(
    policy: &Policy,
    maze: &Maze,
    env: &EnvConfig,
    episodes: usize,
    seed: u64,
) -> Result<Vec<EpisodeOutcome>> {
    let cfg = EnvConfig {
        terminate_on_success: true,
        ..env.clone()
    };
    // the policy acts with its encoder bound to this maze (a local input reads its walls)
    let policy = &policy.for_maze(maze);
    let sim_err = |e: gdgr_sim::SimError| LearnError::Sim(e.to_string());
    let mut envs = BatchEnv::new(maze, cfg.clone(), episodes, seed).map_err(sim_err)?;
    envs.set_auto_reset(false);
    envs.reset_all();
    let mut out: Vec<EpisodeOutcome> = envs
        .observations()
        .iter()
        .map(|o| EpisodeOutcome {
            start: [o.observation[0], o.observation[1]],
            goal: o.desired_goal,
            success: false,
            steps: 0,
            ret: 0.0,
            end: [o.observation[0], o.observation[1]],
        })
        .collect();
    let mut done = vec![false; episodes];
    let mut active: Vec<usize> = (0..episodes).collect();
    let mut actions = vec![[0.0f32; 2]; episodes];
    for _ in 0..cfg.max_episode_steps {
        if active.is_empty() {
            break;
        }
        let obs = envs.observations();
        let o: Vec<[f32; 4]> = active.iter().map(|&i| obs[i].observation).collect();
        let g: Vec<[f32; 2]> = active.iter().map(|&i| obs[i].desired_goal).collect();
        let acts = policy.act(&o, &g);
        for a in actions.iter_mut() {
            *a = [0.0, 0.0];
        }
        for (k, &i) in active.iter().enumerate() {
            actions[i] = acts[k];
        }
        let results = envs.step(&actions).map_err(sim_err)?;
        for &i in &active {
            let r = &results[i];
            let e = &mut out[i];
            e.steps += 1;
            e.ret += r.reward;
            e.end = [r.obs.observation[0], r.obs.observation[1]];
            if r.terminated || r.truncated {
                done[i] = true;
                e.success = r.success;
            }
        }
        active.retain(|&i| !done[i]);
    }
    Ok(out)
}

/// Summary of episode outcomes.
pub fn summarize(eps: &[EpisodeOutcome]) -> EvalReport {
    let episodes = eps.len();
    let n = episodes.max(1) as f32;
    let n_success = eps.iter().filter(|e| e.success).count();
    let steps_success: u64 = eps
        .iter()
        .filter(|e| e.success)
        .map(|e| e.steps as u64)
        .sum();
    EvalReport {
        episodes,
        success_rate: n_success as f32 / n,
        mean_steps_to_goal: (n_success > 0).then(|| steps_success as f32 / n_success as f32),
        mean_return: eps.iter().map(|e| e.ret).sum::<f32>() / n,
        mean_steps: eps.iter().map(|e| e.steps as f32).sum::<f32>() / n,
    }
}

/// Runs `episodes` evaluation episodes (see [`evaluate_episodes`]) and summarises them.
pub fn evaluate(
    policy: &Policy,
    maze: &Maze,
    env: &EnvConfig,
    episodes: usize,
    seed: u64,
) -> Result<EvalReport> {
    Ok(summarize(&evaluate_episodes(
        policy, maze, env, episodes, seed,
    )?))
}
