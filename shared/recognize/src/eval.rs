//! Whole-trace recognition and its metrics (used by `gdgr eval`).

use std::time::Instant;

use gdgr_core::{Goal, Maze};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::model::GoalModel;
use crate::recognizer::{HistoryEntry, Observation, Recognizer, RecognizerConfig, Scorer};

/// When the true goal took the lead for good.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StableFrom {
    /// Index of the first observation from which the truth is the argmax until the end.
    pub observation: usize,
    /// Its step index.
    pub step: u64,
    /// `(observation + 1) / n_observations`: the fraction of the observations needed.
    pub fraction: f64,
}

impl StableFrom {
    /// The fraction of a whole trace of `trace_len` steps (+1 for its final state) observed up to
    /// that step: `(step + 1) / (trace_len + 1)`. Equals `fraction` when every step was observed.
    pub fn fraction_of_trace(&self, trace_len: usize) -> f64 {
        (self.step + 1) as f64 / (trace_len + 1) as f64
    }
}

/// The outcome of recognizing one observation sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecognitionResult {
    pub scorer: Scorer,
    pub posterior: Vec<f64>,
    /// Per-goal score, higher is better (see [`crate::Belief::scores`]).
    pub scores: Vec<f64>,
    pub ranking: Vec<usize>,
    pub argmax: usize,
    pub entropy: f64,
    pub history: Vec<HistoryEntry>,
    pub n_observations: usize,
    /// The true goal, when given (evaluation only; recognition never uses it).
    pub truth: Option<usize>,
    /// With a truth: whether the argmax is it, its 1-based rank and when it took the lead for good.
    pub correct: Option<bool>,
    pub truth_rank: Option<usize>,
    pub stable_from: Option<StableFrom>,
    /// Mean wall time per observation, microseconds.
    pub micros_per_observation: f64,
}

/// Feeds `observations` one by one to a fresh [`Recognizer`] and summarises. `truth` (the index of
/// the true goal) only fills the evaluation fields.
pub fn recognize(
    model: &dyn GoalModel,
    goals: &[Goal],
    observations: &[Observation],
    config: &RecognizerConfig,
    truth: Option<usize>,
) -> Result<RecognitionResult> {
    let config = RecognizerConfig {
        keep_history: true,
        ..config.clone()
    };
    run(
        Recognizer::new(goals, config)?,
        model,
        goals,
        observations,
        false,
        truth,
    )
}

/// [`recognize`] with the goals checked against `maze` and every observed position required to
/// lie inside it ([`Recognizer::for_maze`]).
pub fn recognize_in_maze(
    maze: &Maze,
    model: &dyn GoalModel,
    goals: &[Goal],
    observations: &[Observation],
    config: &RecognizerConfig,
    truth: Option<usize>,
) -> Result<RecognitionResult> {
    recognize_trace_in_maze(maze, model, goals, observations, false, config, truth)
}

/// [`recognize_in_maze`], and with `ended` the observations end where the agent's episode ended
/// ([`Recognizer::end_of_trace`] after the last one).
pub fn recognize_trace_in_maze(
    maze: &Maze,
    model: &dyn GoalModel,
    goals: &[Goal],
    observations: &[Observation],
    ended: bool,
    config: &RecognizerConfig,
    truth: Option<usize>,
) -> Result<RecognitionResult> {
    let config = RecognizerConfig {
        keep_history: true,
        ..config.clone()
    };
    run(
        Recognizer::for_maze(maze, goals, config)?,
        model,
        goals,
        observations,
        ended,
        truth,
    )
}

fn run(
    mut r: Recognizer,
    model: &dyn GoalModel,
    goals: &[Goal],
    observations: &[Observation],
    ended: bool,
    truth: Option<usize>,
) -> Result<RecognitionResult> {
    if let Some(t) = truth
        && t >= goals.len()
    {
        return Err(crate::RecognizeError::Config {
            what: "truth",
            reason: format!(
                "goal index {t} is out of range: the task has {} goals",
                goals.len()
            ),
        });
    }
    let t0 = Instant::now();
    for o in observations {
        r.observe(model, *o)?;
    }
    if ended {
        r.end_of_trace();
    }
    let elapsed = t0.elapsed().as_secs_f64() * 1e6;
    let b = r.belief().clone();
    let history = r.history().to_vec();
    let n = observations.len();
    let settling = gdgr_core::Settling::of(history.iter().map(|h| h.argmax));
    let stable_from = truth.and_then(|t| {
        let k = settling.settled_after(t)?;
        Some(StableFrom {
            observation: k - 1,
            step: history[k - 1].step,
            fraction: settling.fraction(t)?,
        })
    });
    Ok(RecognitionResult {
        scorer: r.config().scorer,
        correct: truth.map(|t| b.argmax == t),
        truth_rank: truth.map(|t| {
            b.ranking
                .iter()
                .position(|&g| g == t)
                .map_or(goals.len(), |p| p + 1)
        }),
        posterior: b.posterior,
        scores: b.scores,
        ranking: b.ranking,
        argmax: b.argmax,
        entropy: b.entropy,
        history,
        n_observations: n,
        truth,
        stable_from,
        micros_per_observation: if n == 0 { 0.0 } else { elapsed / n as f64 },
    })
}

/// One evaluated case: true and predicted goal labels (any labels: indices within a task, or global
/// goal ids across tasks) and the 1-based rank of the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Case {
    pub truth: usize,
    pub predicted: usize,
    pub truth_rank: usize,
}

impl Case {
    pub fn from_result(r: &RecognitionResult) -> Option<Case> {
        Some(Case {
            truth: r.truth?,
            predicted: r.argmax,
            truth_rank: r.truth_rank?,
        })
    }
}

/// Accuracy, macro precision / recall / F1 over the labels that occur, and the mean rank of the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub n: usize,
    pub accuracy: f64,
    pub macro_precision: f64,
    pub macro_recall: f64,
    /// Mean over labels of the per-label F1 (scikit-learn's "macro").
    pub macro_f1: f64,
    pub mean_rank: f64,
}

/// Metrics over cases. A label never predicted has precision 0; one never true has recall 0
/// (scikit-learn's `zero_division=0`). Labels are those that occur as truth or prediction.
pub fn metrics(cases: &[Case]) -> Metrics {
    let n = cases.len();
    if n == 0 {
        return Metrics {
            n,
            accuracy: 0.0,
            macro_precision: 0.0,
            macro_recall: 0.0,
            macro_f1: 0.0,
            mean_rank: 0.0,
        };
    }
    let mut labels: Vec<usize> = cases.iter().flat_map(|c| [c.truth, c.predicted]).collect();
    labels.sort_unstable();
    labels.dedup();
    let (mut p_sum, mut r_sum, mut f_sum) = (0.0, 0.0, 0.0);
    for &l in &labels {
        let tp = cases
            .iter()
            .filter(|c| c.truth == l && c.predicted == l)
            .count() as f64;
        let pred = cases.iter().filter(|c| c.predicted == l).count() as f64;
        let real = cases.iter().filter(|c| c.truth == l).count() as f64;
        let p = if pred > 0.0 { tp / pred } else { 0.0 };
        let r = if real > 0.0 { tp / real } else { 0.0 };
        p_sum += p;
        r_sum += r;
        f_sum += if p + r > 0.0 {
            2.0 * p * r / (p + r)
        } else {
            0.0
        };
    }
    let k = labels.len() as f64;
    Metrics {
        n,
        accuracy: cases.iter().filter(|c| c.truth == c.predicted).count() as f64 / n as f64,
        macro_precision: p_sum / k,
        macro_recall: r_sum / k,
        macro_f1: f_sum / k,
        mean_rank: cases.iter().map(|c| c.truth_rank as f64).sum::<f64>() / n as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_by_hand() {
        // Labels 0,1,2. truth/pred: (0,0) (0,1) (1,1) (2,1).
        let c = |t, p, r| Case {
            truth: t,
            predicted: p,
            truth_rank: r,
        };
        let m = metrics(&[c(0, 0, 1), c(0, 1, 2), c(1, 1, 1), c(2, 1, 3)]);
        assert_eq!(m.accuracy, 0.5);
        // precision: 0 -> 1/1, 1 -> 1/3, 2 -> 0 ; recall: 0 -> 1/2, 1 -> 1/1, 2 -> 0/1
        assert!((m.macro_precision - (1.0 + 1.0 / 3.0) / 3.0).abs() < 1e-12);
        assert!((m.macro_recall - 0.5).abs() < 1e-12);
        let f0 = 2.0 * 1.0 * 0.5 / 1.5;
        let f1 = 2.0 * (1.0 / 3.0) * 1.0 / (4.0 / 3.0);
        assert!((m.macro_f1 - (f0 + f1) / 3.0).abs() < 1e-12);
        assert_eq!(m.mean_rank, 7.0 / 4.0);
        assert_eq!(metrics(&[]).n, 0);
    }
}
