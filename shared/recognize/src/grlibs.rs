//! The peer library's (gr_libs 1.0.3) scores and benchmark tasks, for comparison.
//!
//! Scores (offline over a whole trace, lowest wins):
//! - [`l1_distance`] per step, averaged: gr_libs' `mean_wasserstein_distance` (Draco, GCDraco,
//!   GCAura). The 1-D Wasserstein distance between two point masses is just |a - m|; the policy's
//!   spread is ignored.
//! - [`z_distance`] per step, averaged: gr_libs' `mean_p_value`, |a - m| / std per component.
//!   gr_libs divides by `2^|log_std|` (neither the std nor its inverse); we use the std.
//! - [`mean_kl_one_hot`]: Graql's score for discrete policies, KL(observed one-hot || policy).
//!
//! Unlike gr_libs, each candidate goal is scored with the policy conditioned on *that* goal (its
//! goal-conditioned recognizers write the observed agent's own goal into every query).

use gdgr_core::{Cell, Goal, Maze};
use serde::{Deserialize, Serialize};

use crate::error::{RecognizeError, Result};
use crate::math::kl_divergence;
use crate::model::GoalModel;
use crate::recognizer::{Observation, Scorer};

/// Mean over the two components of |a - m|.
pub fn l1_distance(a: [f32; 2], m: [f32; 2]) -> f64 {
    0.5 * ((a[0] - m[0]).abs() as f64 + (a[1] - m[1]).abs() as f64)
}

/// Mean over the two components of |a - m| / s.
pub fn z_distance(a: [f32; 2], m: [f32; 2], s: [f32; 2]) -> f64 {
    0.5 * ((a[0] - m[0]).abs() as f64 / s[0] as f64 + (a[1] - m[1]).abs() as f64 / s[1] as f64)
}

/// gr_libs' `traj_to_policy` for one observed discrete action: `1 - 1e-6 (n - 1) - epsilon` on
/// the observed action, `1e-6 + epsilon / n` on every other.
pub fn one_hot_policy(action: usize, n_actions: usize, epsilon: f64) -> Vec<f64> {
    let mut p = vec![1e-6 + epsilon / n_actions as f64; n_actions];
    p[action] = 1.0 - 1e-6 * (n_actions as f64 - 1.0) - epsilon;
    p
}

/// Graql's score, generic over probability vectors: the mean over observed steps of
/// KL(one-hot of the observed action || the goal's action distribution in that state), nats
/// (gr_libs uses bits: divide by ln 2; the ranking is the same). `policy[t]` is the goal's
/// distribution at step `t`. Lowest wins.
pub fn mean_kl_one_hot(observed: &[usize], policy: &[Vec<f64>]) -> Result<f64> {
    if observed.len() != policy.len() {
        return Err(RecognizeError::Config {
            what: "mean_kl_one_hot",
            reason: format!(
                "{} observed actions but {} policy rows",
                observed.len(),
                policy.len()
            ),
        });
    }
    if observed.is_empty() {
        return Ok(0.0);
    }
    let mut s = 0.0;
    for (t, (&a, q)) in observed.iter().zip(policy).enumerate() {
        if a >= q.len() {
            return Err(RecognizeError::Config {
                what: "mean_kl_one_hot",
                reason: format!("step {t}: action {a} is not one of the {} actions", q.len()),
            });
        }
        s += kl_divergence(&one_hot_policy(a, q.len(), 0.0), q);
    }
    Ok(s / observed.len() as f64)
}

/// Softmax of Q-values (Graql's tabular policy).
pub fn softmax_q(q: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; q.len()];
    crate::math::softmax_log(q, &mut p);
    p
}

/// The mean per-step distance of each goal over the observations that carry an action (lowest
/// wins), for `Scorer::GrLibsL1` or `Scorer::GrLibsZ`.
pub fn offline_distances(
    model: &dyn GoalModel,
    goals: &[Goal],
    obs: &[Observation],
    scorer: Scorer,
) -> Result<Vec<f64>> {
    if !scorer.is_distance() {
        return Err(RecognizeError::Config {
            what: "scorer",
            reason: format!("{scorer} is not a gr_libs distance"),
        });
    }
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let n = g.len();
    let mut sum = vec![0.0; n];
    let mut count = 0usize;
    let mut mean = vec![[0.0f32; 2]; n];
    let mut spread = vec![[1.0f32; 2]; n];
    for o in obs {
        let Some(a) = o.action else { continue };
        model.mean_action(o.state, &g, &mut mean)?;
        if scorer == Scorer::GrLibsZ {
            model.action_spread(o.state, &g, &mut spread)?;
        }
        for i in 0..n {
            sum[i] += if scorer == Scorer::GrLibsZ {
                z_distance(a, mean[i], spread[i])
            } else {
                l1_distance(a, mean[i])
            };
        }
        count += 1;
    }
    Ok(sum
        .into_iter()
        .map(|s| if count == 0 { 0.0 } else { s / count as f64 })
        .collect())
}

/// One gr_libs benchmark task: candidate goal cells and the start cell, gr_envs (x, y) cells.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GrLibsTask {
    pub map: String,
    /// "L1" .. "L5".
    pub name: String,
    pub start: Cell,
    pub goals: Vec<Cell>,
}

impl GrLibsTask {
    /// The goals as world points (cell centres).
    pub fn goal_points(&self, maze: &Maze) -> Vec<Goal> {
        self.goals
            .iter()
            .map(|c| Goal(maze.cell_center(*c)))
            .collect()
    }
    pub fn start_point(&self, maze: &Maze) -> [f32; 2] {
        maze.cell_center(self.start)
    }
}

/// gr_libs' observability levels: the fraction of a trace observed.
pub const GR_LIBS_OBSERVABILITY: [f64; 5] = [0.3, 0.5, 0.7, 0.9, 1.0];

/// gr_libs' start cell on Point Maze.
pub const GR_LIBS_START: Cell = Cell::new(1, 1);

/// The gr_libs tasks L1..L5 of a map (`four_rooms` or `obstacles`), cells as (x, y).
/// Four rooms: L1 (4,4) (7,3) (3,7); L2 adds (8,2); L3 adds (2,8); L4 adds (3,4); L5 adds (4,3).
/// Obstacles: L1 (5,5) (7,4) (4,7); L2 (5,5) (3,6) (7,4); L3 L2 + (4,7); L4 (3,6) (6,3) (7,4)
/// (4,7) (8,8); L5 (5,5) (3,6) (6,3) (7,4) (4,7) (8,8). Start (1,1) on both.
pub fn gr_libs_tasks(map: &str) -> Result<Vec<GrLibsTask>> {
    let c = |x, y| Cell::new(x, y);
    let levels: Vec<Vec<Cell>> = match map {
        "four_rooms" => {
            let mut goals = vec![c(4, 4), c(7, 3), c(3, 7)];
            let mut out = vec![goals.clone()];
            for extra in [c(8, 2), c(2, 8), c(3, 4), c(4, 3)] {
                goals.push(extra);
                out.push(goals.clone());
            }
            out
        }
        "obstacles" => vec![
            vec![c(5, 5), c(7, 4), c(4, 7)],
            vec![c(5, 5), c(3, 6), c(7, 4)],
            vec![c(5, 5), c(3, 6), c(7, 4), c(4, 7)],
            vec![c(3, 6), c(6, 3), c(7, 4), c(4, 7), c(8, 8)],
            vec![c(5, 5), c(3, 6), c(6, 3), c(7, 4), c(4, 7), c(8, 8)],
        ],
        other => {
            return Err(RecognizeError::Config {
                what: "gr_libs tasks",
                reason: format!(
                    "gr_libs defines tasks for four_rooms and obstacles, not {other:?}"
                ),
            });
        }
    };
    Ok(levels
        .into_iter()
        .enumerate()
        .map(|(i, goals)| GrLibsTask {
            map: map.to_string(),
            name: format!("L{}", i + 1),
            start: GR_LIBS_START,
            goals,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_are_free_cells_and_nested_as_documented() {
        for map in ["four_rooms", "obstacles"] {
            let m = Maze::builtin(map).unwrap();
            let tasks = gr_libs_tasks(map).unwrap();
            assert_eq!(tasks.len(), 5);
            for t in &tasks {
                assert!(!m.is_wall(t.start));
                for g in &t.goals {
                    assert!(!m.is_wall(*g), "{map} {} goal {g} is a wall", t.name);
                }
            }
        }
        let fr = gr_libs_tasks("four_rooms").unwrap();
        assert_eq!(
            fr.iter().map(|t| t.goals.len()).collect::<Vec<_>>(),
            vec![3, 4, 5, 6, 7]
        );
        assert_eq!(fr[4].goals[6], Cell::new(4, 3));
        assert!(gr_libs_tasks("empty").is_err());
    }

    #[test]
    fn kl_scores_prefer_the_policy_that_matches() {
        let observed = [0usize, 0, 1];
        let good = vec![vec![0.8, 0.2], vec![0.8, 0.2], vec![0.3, 0.7]];
        let bad = vec![vec![0.2, 0.8], vec![0.2, 0.8], vec![0.7, 0.3]];
        assert!(
            mean_kl_one_hot(&observed, &good).unwrap() < mean_kl_one_hot(&observed, &bad).unwrap()
        );
        assert!(mean_kl_one_hot(&[2], &[vec![0.5, 0.5]]).is_err());
        let p = one_hot_policy(1, 4, 0.0);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(l1_distance([1.0, 0.0], [0.0, 0.0]), 0.5);
        assert_eq!(z_distance([1.0, 0.0], [0.0, 0.0], [0.5, 1.0]), 1.0);
    }
}
