//! Calibration of recognition posteriors: how well the probabilities a recognizer gives its
//! candidate goals match how often those goals turn out to be the true one.
//!
//! One recognition case is a [`Forecast`]: the posterior over the candidate goals and the index of
//! the true goal. The scores, all pure functions:
//!
//! - [`log_loss`]: `-ln p_truth` (floored at [`LOG_LOSS_FLOOR`]), lower is better;
//! - [`brier`]: the multi-class Brier score `sum_i (p_i - 1[i == truth])^2`, in `[0, 2]`;
//! - [`reliability`]: equal-width bins over the top goal's probability, each with its mean
//!   confidence and its accuracy (the points of a reliability diagram);
//! - [`ece`]: the expected calibration error over those bins, in `[0, 1]`;
//! - [`calibration`]: all of the above averaged over a set of cases, with the uniform prior's
//!   log-loss as the line a recognizer must never cross. It checks every case first and refuses
//!   the set ([`CalibrationError`], naming the case) rather than score a malformed posterior.
//!
//! The single-case helpers ([`log_loss`], [`brier`]) assume a valid forecast (see
//! [`check_forecast`]).

use serde::Serialize;

/// Smallest probability [`log_loss`] takes the logarithm of, so a true goal given probability 0
/// costs `-ln 1e-12 ≈ 27.6` nats instead of infinity.
pub const LOG_LOSS_FLOOR: f64 = 1e-12;

/// Number of equal-width confidence bins [`calibration`] computes the ECE over.
pub const ECE_BINS: usize = 10;

/// How far from 1 the sum of a posterior may be before [`calibration`] refuses it.
pub const SUM_TOLERANCE: f64 = 1e-6;

/// One recognition case: the posterior over the candidate goals, and the index of the true goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Forecast {
    pub posterior: Vec<f64>,
    pub truth: usize,
}

/// A malformed case, named by its index in the slice given to [`calibration`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("case {case}: the posterior has no goal")]
    NoGoals { case: usize },
    #[error("case {case}: probability of goal {goal} is {value}, not a finite number")]
    NotFinite {
        case: usize,
        goal: usize,
        value: f64,
    },
    #[error("case {case}: probability of goal {goal} is {value}, negative")]
    Negative {
        case: usize,
        goal: usize,
        value: f64,
    },
    #[error("case {case}: the true goal {truth} is out of range (the posterior has {goals} goals)")]
    TruthOutOfRange {
        case: usize,
        truth: usize,
        goals: usize,
    },
    #[error("case {case}: the posterior sums to {sum}, not 1 (tolerance {SUM_TOLERANCE})")]
    BadSum { case: usize, sum: f64 },
}

/// Checks case number `case`: at least one goal, every probability finite and non-negative, the
/// truth a valid index, and the sum within [`SUM_TOLERANCE`] of 1.
pub fn check_forecast(case: usize, f: &Forecast) -> Result<(), CalibrationError> {
    let goals = f.posterior.len();
    if goals == 0 {
        return Err(CalibrationError::NoGoals { case });
    }
    for (goal, &value) in f.posterior.iter().enumerate() {
        if !value.is_finite() {
            return Err(CalibrationError::NotFinite { case, goal, value });
        }
        if value < 0.0 {
            return Err(CalibrationError::Negative { case, goal, value });
        }
    }
    if f.truth >= goals {
        return Err(CalibrationError::TruthOutOfRange {
            case,
            truth: f.truth,
            goals,
        });
    }
    let sum: f64 = f.posterior.iter().sum();
    if (sum - 1.0).abs() > SUM_TOLERANCE {
        return Err(CalibrationError::BadSum { case, sum });
    }
    Ok(())
}

/// Log-loss of one case in nats: `-ln max(p_truth, LOG_LOSS_FLOOR)`. Assumes a valid forecast.
pub fn log_loss(f: &Forecast) -> f64 {
    -f.posterior[f.truth].max(LOG_LOSS_FLOOR).ln()
}

/// Multi-class Brier score of one case: `sum_i (p_i - 1[i == truth])^2`, 0 for a certain correct
/// answer, 2 for a certain wrong one. Assumes a valid forecast.
pub fn brier(f: &Forecast) -> f64 {
    f.posterior
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let y = if i == f.truth { 1.0 } else { 0.0 };
            (p - y) * (p - y)
        })
        .sum()
}

/// The recognizer's answer: the index of the largest probability, the first one on ties.
/// `None` for an empty posterior.
pub fn top_goal(posterior: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, &p) in posterior.iter().enumerate() {
        if best.is_none_or(|b| p > posterior[b]) {
            best = Some(i);
        }
    }
    best
}

/// One bin of a reliability diagram: the cases whose top probability is in `[lo, hi)` (the last
/// bin is `[lo, 1]`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReliabilityBin {
    pub lo: f64,
    pub hi: f64,
    /// Number of cases in the bin.
    pub n: usize,
    /// Mean top probability of those cases (NaN when the bin is empty).
    pub mean_confidence: f64,
    /// Fraction of those cases whose top goal ([`top_goal`]) is the truth (NaN when empty).
    pub accuracy: f64,
}

/// Which of `bins` equal-width bins over `[0, 1]` the confidence `c` falls in (1.0 in the last).
fn bin_of(c: f64, bins: usize) -> usize {
    ((c * bins as f64).floor().max(0.0) as usize).min(bins - 1)
}

/// The reliability diagram of `cases`: `bins` equal-width bins over the top goal's probability
/// in `[0, 1]`, every bin returned (empty ones with `n == 0` and NaN means), lowest first.
/// Assumes valid forecasts.
///
/// # Panics
/// If `bins == 0`.
pub fn reliability(cases: &[Forecast], bins: usize) -> Vec<ReliabilityBin> {
    assert!(bins > 0, "a reliability diagram needs at least one bin");
    let mut n = vec![0usize; bins];
    let mut confidence = vec![0.0f64; bins];
    let mut correct = vec![0usize; bins];
    for f in cases {
        let Some(top) = top_goal(&f.posterior) else {
            continue;
        };
        let c = f.posterior[top];
        let b = bin_of(c, bins);
        n[b] += 1;
        confidence[b] += c;
        correct[b] += usize::from(top == f.truth);
    }
    (0..bins)
        .map(|b| {
            let (mean_confidence, accuracy) = if n[b] == 0 {
                (f64::NAN, f64::NAN)
            } else {
                (confidence[b] / n[b] as f64, correct[b] as f64 / n[b] as f64)
            };
            ReliabilityBin {
                lo: b as f64 / bins as f64,
                hi: (b + 1) as f64 / bins as f64,
                n: n[b],
                mean_confidence,
                accuracy,
            }
        })
        .collect()
}

/// Expected calibration error over `bins` equal-width confidence bins:
/// `sum_b (n_b / N) |accuracy_b - mean_confidence_b|`, in `[0, 1]`; NaN for no case.
/// Assumes valid forecasts.
///
/// # Panics
/// If `bins == 0`.
pub fn ece(cases: &[Forecast], bins: usize) -> f64 {
    let bins = reliability(cases, bins);
    let total: usize = bins.iter().map(|b| b.n).sum();
    if total == 0 {
        return f64::NAN;
    }
    bins.iter()
        .filter(|b| b.n > 0)
        .map(|b| b.n as f64 / total as f64 * (b.accuracy - b.mean_confidence).abs())
        .sum()
}

/// Draws of [`ece_floor`] in [`calibration`].
pub const ECE_FLOOR_DRAWS: usize = 400;

/// The sampling floor of [`ece`] on these cases: its mean over `draws` simulated sets in which
/// each case's top goal is right with exactly the probability the forecast gives it (a perfectly
/// calibrated forecaster with the same confidences), from a fixed `seed`. With few cases even
/// perfect calibration shows an ECE well above 0 (about 0.1 for 60 cases spread over the
/// bins): an ECE near this floor is as calibrated as that many cases can show. NaN for no case.
/// Assumes valid forecasts.
///
/// # Panics
/// If `bins == 0`.
pub fn ece_floor(cases: &[Forecast], bins: usize, draws: usize, seed: u64) -> f64 {
    use rand::{Rng, SeedableRng};
    assert!(bins > 0, "the ECE needs at least one bin");
    let tops: Vec<(usize, f64)> = cases
        .iter()
        .filter_map(|f| top_goal(&f.posterior).map(|t| f.posterior[t]))
        .map(|c| (bin_of(c, bins), c))
        .collect();
    if tops.is_empty() || draws == 0 {
        return f64::NAN;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut gap = vec![0.0f64; bins];
    let mut total = 0.0;
    for _ in 0..draws {
        gap.iter_mut().for_each(|g| *g = 0.0);
        for &(b, c) in &tops {
            let right = rng.random::<f64>() < c;
            gap[b] += f64::from(u8::from(right)) - c;
        }
        total += gap.iter().map(|g| g.abs()).sum::<f64>() / tops.len() as f64;
    }
    total / draws as f64
}

/// Calibration of a set of recognition cases. Means over the cases; NaN when `n == 0`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// Number of cases.
    pub n: usize,
    /// Mean [`log_loss`] (nats).
    pub log_loss: f64,
    /// Mean [`brier`] score.
    pub brier: f64,
    /// [`ece`] over [`ECE_BINS`] bins.
    pub ece: f64,
    /// [`ece_floor`] of the same cases ([`ECE_FLOOR_DRAWS`] draws, seed 0): what a perfectly
    /// calibrated forecaster with these confidences would show.
    pub ece_floor: f64,
    /// Mean of `ln(number of goals)`: the log-loss of the uniform posterior on the same cases.
    pub uniform_log_loss: f64,
}

/// Checks every case ([`check_forecast`]) and scores the set. An empty set gives `n == 0` and
/// NaN for the rest; the first malformed case is an error naming it.
pub fn calibration(cases: &[Forecast]) -> Result<Calibration, CalibrationError> {
    for (i, f) in cases.iter().enumerate() {
        check_forecast(i, f)?;
    }
    let n = cases.len();
    let mean = |g: &dyn Fn(&Forecast) -> f64| {
        if n == 0 {
            f64::NAN
        } else {
            cases.iter().map(g).sum::<f64>() / n as f64
        }
    };
    Ok(Calibration {
        n,
        log_loss: mean(&log_loss),
        brier: mean(&brier),
        ece: ece(cases, ECE_BINS),
        ece_floor: ece_floor(cases, ECE_BINS, ECE_FLOOR_DRAWS, 0),
        uniform_log_loss: mean(&|f| (f.posterior.len() as f64).ln()),
    })
}

/// The temperatures a learned calibration map ([`Tempering`]) mixes: below 1 flattens the
/// posterior (an agent on which the recognizer was confidently wrong), above 1 sharpens it.
pub const TEMPERATURES: [f64; 7] = [0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0];

/// Prior over [`TEMPERATURES`] before an agent's demonstrations weigh in: log-normal around 1
/// with this standard deviation of `ln T` (T = 0.5 or 2 start 0.38 times as likely as 1).
pub const TEMPERATURE_PRIOR_SD: f64 = 0.5;

/// The floors a learned calibration map mixes: the probability that the recognizer is wrong
/// about this agent in a way its posterior does not show, the goal then uniform. A floor bounds
/// the log-loss of a confidently wrong posterior at `ln(n / floor)`.
pub const FLOORS: [f64; 5] = [0.0, 0.02, 0.05, 0.1, 0.2];

/// Prior over [`FLOORS`]: half on none, the rest spread evenly.
pub const FLOOR_PRIOR: [f64; 5] = [0.5, 0.125, 0.125, 0.125, 0.125];

/// Number of (temperature, floor) hypotheses of a calibration map: [`TEMPERATURES`] x
/// [`FLOORS`], temperature-major.
pub const CALIBRATION_MAPS: usize = TEMPERATURES.len() * FLOORS.len();

/// A calibration map for one observed agent: the reported posterior is the mixture over
/// (temperature `T`, floor `e`) hypotheses of `(1 - e) softmax(T * s) + e / n`, with `s` the
/// posterior's logarithm and `n` the number of goals. Every such posterior ranks the goals as
/// `s` does, so the mixture does too: it changes the probabilities, never the ranking. The
/// weights are the posterior over the hypotheses given how each would have predicted the agent's
/// demonstrated goals ([`Tempering::learned`]).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Tempering {
    pub temperatures: Vec<f64>,
    pub floors: Vec<f64>,
    /// One per (temperature, floor), temperature-major, >= 0, summing to 1.
    pub weights: Vec<f64>,
}

impl Tempering {
    /// The posterior over [`TEMPERATURES`] x [`FLOORS`]: the priors
    /// ([`TEMPERATURE_PRIOR_SD`], [`FLOOR_PRIOR`]) times, per demonstration, the likelihood
    /// `exp(-mean log-loss)` of its goal at its checkpoints (`summed_loss[k]`: those mean
    /// log-losses summed over the demonstrations, hypothesis `k`, as [`tempered_log_loss`]
    /// orders them). `None` for a vector of another length or a non-finite entry.
    pub fn learned(summed_loss: &[f64]) -> Option<Self> {
        if summed_loss.len() != CALIBRATION_MAPS || summed_loss.iter().any(|l| !l.is_finite()) {
            return None;
        }
        let logw: Vec<f64> = summed_loss
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let (t, f) = (TEMPERATURES[k / FLOORS.len()], k % FLOORS.len());
                -(t.ln() / TEMPERATURE_PRIOR_SD).powi(2) / 2.0 + FLOOR_PRIOR[f].ln() - l
            })
            .collect();
        let mut weights = vec![0.0; logw.len()];
        crate::math::softmax_log(&logw, &mut weights);
        Some(Self {
            temperatures: TEMPERATURES.to_vec(),
            floors: FLOORS.to_vec(),
            weights,
        })
    }

    /// Checks the map: at least one temperature and one floor, one weight per pair,
    /// temperatures finite and > 0, floors in [0, 1], weights finite, >= 0 and summing to 1
    /// within [`SUM_TOLERANCE`].
    pub fn validate(&self) -> Result<(), String> {
        let (nt, nf) = (self.temperatures.len(), self.floors.len());
        if nt == 0 || nf == 0 || self.weights.len() != nt * nf {
            return Err(format!(
                "{nt} temperatures, {nf} floors and {} weights: need one weight per pair, at least one pair",
                self.weights.len()
            ));
        }
        if let Some(t) = self
            .temperatures
            .iter()
            .find(|t| !(t.is_finite() && **t > 0.0))
        {
            return Err(format!("temperature {t}: each must be finite and > 0"));
        }
        if let Some(f) = self.floors.iter().find(|f| !(0.0..=1.0).contains(*f)) {
            return Err(format!("floor {f}: each must lie in [0, 1]"));
        }
        if let Some(w) = self.weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(format!("weight {w}: each must be finite and >= 0"));
        }
        let sum: f64 = self.weights.iter().sum();
        if (sum - 1.0).abs() > SUM_TOLERANCE {
            return Err(format!("the weights sum to {sum}, not 1"));
        }
        Ok(())
    }

    /// The weighted mean temperature (a summary for people: 1 = as recognized).
    pub fn mean_temperature(&self) -> f64 {
        self.weights
            .iter()
            .enumerate()
            .map(|(k, w)| w * self.temperatures[k / self.floors.len()])
            .sum()
    }

    /// The weighted mean floor (a summary for people: 0 = none).
    pub fn mean_floor(&self) -> f64 {
        self.weights
            .iter()
            .enumerate()
            .map(|(k, w)| w * self.floors[k % self.floors.len()])
            .sum()
    }

    /// Writes the calibrated posterior of the log-posterior `scores` into `out` (same length).
    /// Temperatures whose summed weight is below [`SKIPPED_WEIGHT`] are left out (their weight
    /// goes to the others): one softmax per temperature in use is the cost.
    pub fn apply(&self, scores: &[f64], out: &mut [f64]) {
        let n = scores.len();
        out.iter_mut().for_each(|o| *o = 0.0);
        let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !best.is_finite() {
            // No goal has a finite score: nothing to calibrate (as `softmax_log`: uniform).
            out.iter_mut().for_each(|o| *o = 1.0 / n as f64);
            return;
        }
        let mut e = vec![0.0; n];
        let mut uniform = 0.0;
        for (t, row) in self
            .temperatures
            .iter()
            .zip(self.weights.chunks(self.floors.len()))
        {
            if row.iter().sum::<f64>() < SKIPPED_WEIGHT {
                continue;
            }
            let on: f64 = row
                .iter()
                .zip(&self.floors)
                .map(|(w, f)| w * (1.0 - f))
                .sum();
            uniform += row
                .iter()
                .zip(&self.floors)
                .map(|(w, f)| w * f)
                .sum::<f64>();
            let mut z = 0.0;
            for (x, s) in e.iter_mut().zip(scores) {
                *x = (t * (s - best)).exp();
                z += *x;
            }
            let k = on / z;
            out.iter_mut().zip(&e).for_each(|(o, x)| *o += k * x);
        }
        out.iter_mut().for_each(|o| *o += uniform / n as f64);
        let sum: f64 = out.iter().sum();
        out.iter_mut().for_each(|o| *o /= sum);
    }
}

/// A temperature of a [`Tempering`] whose hypotheses weigh less than this in total is not
/// computed (a change of at most this much in any probability).
pub const SKIPPED_WEIGHT: f64 = 1e-4;

/// The log-loss of goal `truth` under each hypothesis of a calibration map
/// (`(1 - e) softmax(T * scores) + e / n` for every temperature of [`TEMPERATURES`] and floor of
/// [`FLOORS`], temperature-major; `scores`: a log-posterior, any shift), floored as
/// [`log_loss`] is. What a demonstration adds to an agent's [`Tempering::learned`], per
/// checkpoint.
pub fn tempered_log_loss(scores: &[f64], truth: usize) -> [f64; CALIBRATION_MAPS] {
    let mut out = [0.0; CALIBRATION_MAPS];
    let n = scores.len() as f64;
    let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !best.is_finite() {
        // No goal has a finite score: the posterior is uniform under every hypothesis.
        out.iter_mut().for_each(|o| *o = n.ln());
        return out;
    }
    for (row, t) in out.chunks_mut(FLOORS.len()).zip(TEMPERATURES) {
        let z: f64 = scores.iter().map(|s| (t * (s - best)).exp()).sum();
        let p = (t * (scores[truth] - best)).exp() / z;
        for (o, f) in row.iter_mut().zip(FLOORS) {
            *o = -((1.0 - f) * p + f / n).max(LOG_LOSS_FLOOR).ln();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fc(posterior: &[f64], truth: usize) -> Forecast {
        Forecast {
            posterior: posterior.to_vec(),
            truth,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    /// Six cases worked by hand (see `reliability_by_hand` and `calibration_by_hand`).
    fn six() -> Vec<Forecast> {
        vec![
            fc(&[0.9, 0.1], 0),      // top 0.9, right
            fc(&[0.2, 0.8], 0),      // top 0.8, wrong
            fc(&[0.65, 0.35], 0),    // top 0.65, right
            fc(&[0.5, 0.5], 1),      // tie: top is goal 0 at 0.5, wrong
            fc(&[0.0, 1.0], 1),      // top 1.0, right (in the last bin)
            fc(&[0.3, 0.3, 0.4], 0), // top 0.4, wrong
        ]
    }

    #[test]
    fn log_loss_by_hand() {
        // -ln 0.3 = 1.2039728043259361
        assert!(close(
            log_loss(&fc(&[0.5, 0.3, 0.2], 1)),
            1.2039728043259361
        ));
        assert_eq!(log_loss(&fc(&[1.0, 0.0], 0)), 0.0);
        // Floored: -ln 1e-12 = 27.631021115928547
        assert!(close(log_loss(&fc(&[1.0, 0.0], 1)), 27.631021115928547));
        assert!(close(-LOG_LOSS_FLOOR.ln(), 27.631021115928547));
    }

    #[test]
    fn brier_by_hand() {
        // (0.5)^2 + (0.3 - 1)^2 + (0.2)^2 = 0.25 + 0.49 + 0.04
        assert!(close(brier(&fc(&[0.5, 0.3, 0.2], 1)), 0.78));
        assert_eq!(brier(&fc(&[1.0, 0.0], 0)), 0.0);
        assert_eq!(brier(&fc(&[1.0, 0.0], 1)), 2.0);
        // 4 goals uniform, truth 2: 3 * 1/16 + (3/4)^2 = 0.1875 + 0.5625
        assert!(close(brier(&fc(&[0.25; 4], 2)), 0.75));
    }

    #[test]
    fn top_goal_takes_the_first_on_ties() {
        assert_eq!(top_goal(&[0.5, 0.5]), Some(0));
        assert_eq!(top_goal(&[0.2, 0.4, 0.4]), Some(1));
        assert_eq!(top_goal(&[]), None);
    }

    #[test]
    fn reliability_by_hand() {
        // Bins [0, .25) [.25, .5) [.5, .75) [.75, 1]:
        //   bin 0: none
        //   bin 1: 0.4 (wrong)                  -> n 1, conf 0.4,   acc 0
        //   bin 2: 0.65 (right), 0.5 (wrong)    -> n 2, conf 0.575, acc 0.5
        //   bin 3: 0.9 (right), 0.8 (wrong), 1.0 (right) -> n 3, conf 0.9, acc 2/3
        let r = reliability(&six(), 4);
        assert_eq!(r.len(), 4);
        assert_eq!((r[0].lo, r[0].hi, r[0].n), (0.0, 0.25, 0));
        assert!(r[0].mean_confidence.is_nan() && r[0].accuracy.is_nan());
        assert_eq!(r[1].n, 1);
        assert!(close(r[1].mean_confidence, 0.4) && close(r[1].accuracy, 0.0));
        assert_eq!(r[2].n, 2);
        assert!(close(r[2].mean_confidence, 0.575) && close(r[2].accuracy, 0.5));
        assert_eq!((r[3].lo, r[3].hi, r[3].n), (0.75, 1.0, 3));
        assert!(close(r[3].mean_confidence, 0.9) && close(r[3].accuracy, 2.0 / 3.0));
    }

    #[test]
    fn ece_by_hand() {
        // (1/6)|0 - 0.4| + (2/6)|0.5 - 0.575| + (3/6)|2/3 - 0.9| = (0.4 + 0.15 + 0.7) / 6 = 5/24
        assert!(close(ece(&six(), 4), 5.0 / 24.0));
        // One bin: conf mean (0.9+0.8+0.65+0.5+1+0.4)/6 = 4.25/6, acc 3/6: |0.5 - 0.708333|
        assert!(close(ece(&six(), 1), 4.25 / 6.0 - 0.5));
        assert!(ece(&[], ECE_BINS).is_nan());
    }

    #[test]
    fn ece_floor_is_the_ece_of_a_calibrated_forecaster_and_shrinks_with_more_cases() {
        // Sure forecasts (top probability 1 and right): no sampling noise at all.
        let sure: Vec<Forecast> = (0..50).map(|_| fc(&[1.0, 0.0], 0)).collect();
        assert_eq!(ece_floor(&sure, ECE_BINS, 100, 1), 0.0);
        // Confidence 0.7 throughout: one bin, |Binomial(n, 0.7) / n - 0.7|, whose mean is
        // about sqrt(2 / pi) * sqrt(0.21 / n): 0.047 for n = 60, 0.0094 for n = 1500.
        let at = |n: usize| -> Vec<Forecast> { (0..n).map(|_| fc(&[0.7, 0.3], 0)).collect() };
        let (f60, f1500) = (
            ece_floor(&at(60), ECE_BINS, 2000, 2),
            ece_floor(&at(1500), ECE_BINS, 2000, 2),
        );
        assert!((f60 - 0.047).abs() < 0.006, "{f60}");
        assert!((f1500 - 0.0094).abs() < 0.0015, "{f1500}");
        // Seeded: the same answer twice.
        assert_eq!(
            ece_floor(&at(60), ECE_BINS, 50, 3),
            ece_floor(&at(60), ECE_BINS, 50, 3)
        );
        assert!(ece_floor(&[], ECE_BINS, 10, 0).is_nan());
    }

    #[test]
    fn calibration_by_hand() {
        let c = calibration(&six()).unwrap();
        assert_eq!(c.n, 6);
        // -(ln .9 + ln .2 + ln .65 + ln .5 + ln 1 + ln .3) / 6 = 4.042701329... / 6
        let ll = -(0.9f64.ln() + 0.2f64.ln() + 0.65f64.ln() + 0.5f64.ln() + 0.3f64.ln()) / 6.0;
        assert!(close(ll, 0.673783554845), "{ll}");
        assert!(close(c.log_loss, ll));
        // (0.02 + 1.28 + 0.245 + 0.5 + 0 + 0.74) / 6 = 2.785 / 6
        assert!(close(c.brier, 2.785 / 6.0));
        // Bins of width 0.1: 0.4 | 0.5 | 0.65 | 0.8 | 0.9, 1.0 (wrong, wrong, right, wrong,
        // right+right): (|0-.4| + |0-.5| + |1-.65| + |0-.8| + 2|1-.95|) / 6 = 2.15 / 6
        assert!(close(c.ece, 2.15 / 6.0));
        // (5 ln 2 + ln 3) / 6 = 0.760724699...
        assert!(close(
            c.uniform_log_loss,
            (5.0 * 2f64.ln() + 3f64.ln()) / 6.0
        ));
        assert!(close(c.uniform_log_loss, 0.760724698578));
    }

    #[test]
    fn empty_set_is_nan() {
        let c = calibration(&[]).unwrap();
        assert_eq!(c.n, 0);
        assert!(c.log_loss.is_nan() && c.brier.is_nan() && c.ece.is_nan());
        assert!(c.uniform_log_loss.is_nan());
    }

    #[test]
    fn malformed_cases_are_refused_by_index() {
        let ok = fc(&[0.5, 0.5], 0);
        let bad = |f: Forecast| calibration(&[ok.clone(), ok.clone(), f]).unwrap_err();
        assert!(matches!(
            bad(fc(&[f64::NAN, 1.0], 0)),
            CalibrationError::NotFinite { case: 2, goal: 0, value } if value.is_nan()
        ));
        assert!(matches!(
            bad(fc(&[0.0, f64::INFINITY], 0)),
            CalibrationError::NotFinite {
                case: 2,
                goal: 1,
                ..
            }
        ));
        assert!(matches!(
            bad(fc(&[1.2, -0.2], 0)),
            CalibrationError::Negative {
                case: 2,
                goal: 1,
                ..
            }
        ));
        assert_eq!(
            bad(fc(&[0.5, 0.5], 2)),
            CalibrationError::TruthOutOfRange {
                case: 2,
                truth: 2,
                goals: 2
            }
        );
        assert!(matches!(
            bad(fc(&[0.5, 0.4], 0)),
            CalibrationError::BadSum { case: 2, sum } if close(sum, 0.9)
        ));
        assert_eq!(bad(fc(&[], 0)), CalibrationError::NoGoals { case: 2 });
        let msg = bad(fc(&[0.5, 0.5], 7)).to_string();
        assert!(
            msg.contains("case 2") && msg.contains("out of range"),
            "{msg}"
        );
        // Within the tolerance is accepted.
        assert!(calibration(&[fc(&[0.5, 0.5 + 1e-9], 0)]).is_ok());
    }

    /// A summed-loss vector that puts (nearly) all weight on hypothesis `k`.
    fn only(k: usize) -> Vec<f64> {
        (0..CALIBRATION_MAPS)
            .map(|i| if i == k { 0.0 } else { 60.0 })
            .collect()
    }

    fn add_loss(summed: &mut [f64], scores: &[f64], truth: usize) {
        tempered_log_loss(scores, truth)
            .iter()
            .zip(summed.iter_mut())
            .for_each(|(l, s)| *s += l);
    }

    #[test]
    fn tempering_changes_probabilities_never_the_ranking() {
        let scores = [-0.3, -2.0, -5.0, 0.0];
        let mixed = vec![1.0 / CALIBRATION_MAPS as f64; CALIBRATION_MAPS];
        for weights in [
            Tempering::learned(&only(4 * FLOORS.len())).unwrap().weights,
            Tempering::learned(&only(2)).unwrap().weights,
            mixed,
        ] {
            let t = Tempering {
                temperatures: TEMPERATURES.to_vec(),
                floors: FLOORS.to_vec(),
                weights,
            };
            t.validate().unwrap();
            let mut out = [0.0; 4];
            t.apply(&scores, &mut out);
            assert!(close(out.iter().sum::<f64>(), 1.0));
            assert_eq!(
                crate::math::ranking_desc(&out),
                crate::math::ranking_desc(&scores)
            );
        }
        // Temperature 1 without a floor is the plain posterior; 0.25 is flatter; a floor of
        // 0.2 puts at least 0.05 on each of 4 goals.
        let mut p = [0.0; 4];
        Tempering::learned(&only(4 * FLOORS.len()))
            .unwrap()
            .apply(&scores, &mut p);
        let mut direct = [0.0; 4];
        crate::math::softmax_log(&scores, &mut direct);
        assert!(p.iter().zip(&direct).all(|(a, b)| (a - b).abs() < 1e-9));
        let mut f = [0.0; 4];
        Tempering::learned(&only(0)).unwrap().apply(&scores, &mut f);
        assert!(f[3] < p[3] && f[2] > p[2]);
        let mut g = [0.0; 4];
        Tempering::learned(&only(4 * FLOORS.len() + 4))
            .unwrap()
            .apply(&scores, &mut g);
        assert!(g.iter().all(|x| *x >= 0.05 - 1e-9), "{g:?}");
        // The log-losses are those of the posteriors applied.
        let l = tempered_log_loss(&scores, 2);
        assert!((l[4 * FLOORS.len()] + direct[2].ln()).abs() < 1e-9);
        assert!((l[4 * FLOORS.len() + 4] + g[2].ln()).abs() < 1e-6);
    }

    #[test]
    fn the_learned_map_follows_the_demonstrations() {
        // Before any demonstration the priors alone: centred on temperature 1.
        let prior = Tempering::learned(&[0.0; CALIBRATION_MAPS]).unwrap();
        assert!((prior.mean_temperature() - 1.0).abs() < 0.1);
        // Demonstrations whose goal the recognizer put at 1e-4 while confident elsewhere: the
        // learned map flattens the posterior and floors it.
        let mut summed = [0.0; CALIBRATION_MAPS];
        for _ in 0..10 {
            add_loss(&mut summed, &[0.0, 5.0, -5.0], 2);
        }
        let t = Tempering::learned(&summed).unwrap();
        let mut p = [0.0; 3];
        t.apply(&[0.0, 5.0, -5.0], &mut p);
        assert!(
            p[2] > 0.05 && (t.mean_temperature() < 0.7 || t.mean_floor() > 0.1),
            "{p:?} {t:?}"
        );
        // Confidently right ones sharpen it and drop the floor.
        let mut summed = [0.0; CALIBRATION_MAPS];
        for _ in 0..10 {
            add_loss(&mut summed, &[0.0, 1.0, -1.0], 1);
        }
        let t = Tempering::learned(&summed).unwrap();
        assert!(
            t.mean_temperature() > 1.4 && t.mean_floor() < prior.mean_floor(),
            "{t:?}"
        );
        assert!(Tempering::learned(&[0.0; 6]).is_none());
        assert!(Tempering::learned(&[f64::NAN; CALIBRATION_MAPS]).is_none());
    }

    #[test]
    fn a_malformed_tempering_is_refused() {
        let bad = |temperatures: Vec<f64>, floors: Vec<f64>, weights: Vec<f64>| {
            Tempering {
                temperatures,
                floors,
                weights,
            }
            .validate()
            .is_err()
        };
        assert!(bad(vec![], vec![0.0], vec![]));
        assert!(bad(vec![1.0], vec![], vec![]));
        assert!(bad(vec![1.0], vec![0.0], vec![0.5, 0.5]));
        assert!(bad(vec![0.0], vec![0.0], vec![1.0]));
        assert!(bad(vec![f64::NAN], vec![0.0], vec![1.0]));
        assert!(bad(vec![1.0], vec![1.5], vec![1.0]));
        assert!(bad(vec![1.0, 2.0], vec![0.0], vec![0.7, 0.7]));
        assert!(bad(vec![1.0, 2.0], vec![0.0], vec![-0.5, 1.5]));
        assert!(!bad(
            vec![1.0, 2.0],
            vec![0.0, 0.1],
            vec![0.25, 0.25, 0.25, 0.25]
        ));
    }
}
