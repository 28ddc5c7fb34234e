//! Properties of the calibration metrics over arbitrary valid posteriors, and ECE on sets that are
//! calibrated by construction.

use gdgr_recognize::calibration::{
    Calibration, ECE_BINS, Forecast, brier, calibration, ece, log_loss, reliability, top_goal,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A valid forecast: 1 to 8 goals, weights normalised (some may be exactly 0), any truth.
fn forecast() -> impl Strategy<Value = Forecast> {
    prop::collection::vec(prop_oneof![Just(0.0f64), 0.0f64..1.0, 1e-9f64..1e-6], 1..=8)
        .prop_flat_map(|w| {
            let k = w.len();
            (Just(w), 0..k, 0..k)
        })
        .prop_map(|(mut w, truth, heavy)| {
            w[heavy] += 1e-3; // never all zero
            let s: f64 = w.iter().sum();
            Forecast {
                posterior: w.iter().map(|x| x / s).collect(),
                truth,
            }
        })
}

fn ok(cases: &[Forecast]) -> Calibration {
    calibration(cases).expect("valid cases")
}

proptest! {
    #[test]
    fn scores_stay_in_their_ranges(cases in prop::collection::vec(forecast(), 1..60)) {
        for f in &cases {
            let l = log_loss(f);
            let b = brier(f);
            prop_assert!(l >= 0.0 && l.is_finite(), "log-loss {l}");
            prop_assert!((0.0..=2.0 + 1e-12).contains(&b), "brier {b}");
        }
        let c = ok(&cases);
        prop_assert_eq!(c.n, cases.len());
        prop_assert!(c.log_loss >= 0.0);
        prop_assert!((0.0..=2.0 + 1e-12).contains(&c.brier), "brier {}", c.brier);
        prop_assert!((0.0..=1.0 + 1e-12).contains(&c.ece), "ece {}", c.ece);
        prop_assert!(c.uniform_log_loss >= 0.0);
        for bins in [1, 3, ECE_BINS, 37] {
            let e = ece(&cases, bins);
            prop_assert!((0.0..=1.0 + 1e-12).contains(&e), "ece {e} over {bins} bins");
            let r = reliability(&cases, bins);
            prop_assert_eq!(r.len(), bins);
            prop_assert_eq!(r.iter().map(|b| b.n).sum::<usize>(), cases.len());
            for b in r.iter().filter(|b| b.n > 0) {
                prop_assert!(b.lo <= b.mean_confidence + 1e-12);
                prop_assert!(b.mean_confidence <= b.hi + 1e-12);
                prop_assert!((0.0..=1.0).contains(&b.accuracy));
            }
        }
    }

    #[test]
    fn uniform_posterior_costs_ln_n(
        k in 1usize..50,
        truth_seed in any::<usize>(),
        m in 1usize..20,
    ) {
        let f = Forecast {
            posterior: vec![1.0 / k as f64; k],
            truth: truth_seed % k,
        };
        let ln_k = (k as f64).ln();
        prop_assert!((log_loss(&f) - ln_k).abs() < 1e-12);
        // Brier of the uniform posterior: (k - 1)/k^2 + (1 - 1/k)^2 = 1 - 1/k.
        prop_assert!((brier(&f) - (1.0 - 1.0 / k as f64)).abs() < 1e-12);
        let c = ok(&vec![f; m]);
        prop_assert!((c.log_loss - ln_k).abs() < 1e-12);
        prop_assert!((c.uniform_log_loss - ln_k).abs() < 1e-12);
    }

    /// Confidence levels on a 0.05 grid above 0.5, each with a multiple of 20 cases of which
    /// exactly `confidence * count` are right: accuracy matches confidence in every bin.
    #[test]
    fn exactly_calibrated_sets_have_no_ece(
        levels in prop::collection::vec((11usize..=20, 1usize..4, 2usize..6, any::<u64>()), 1..8),
    ) {
        let mut cases = Vec::new();
        for (twentieths, reps, k, seed) in levels {
            let c = twentieths as f64 / 20.0;
            let rest = (1.0 - c) / (k - 1) as f64;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let top = rng.random_range(0..k);
            let mut posterior = vec![rest; k];
            posterior[top] = c;
            let n = 20 * reps;
            for i in 0..n {
                let truth = if i < twentieths * reps {
                    top
                } else {
                    (top + 1 + rng.random_range(0..k - 1)) % k
                };
                cases.push(Forecast {
                    posterior: posterior.clone(),
                    truth,
                });
            }
        }
        let c = ok(&cases);
        prop_assert!(c.ece < 0.02, "ece {}", c.ece);
        prop_assert!(c.ece < 1e-9, "ece {}", c.ece);
    }
}

/// Truths drawn from the posteriors themselves: calibrated in expectation, so with 20 000 cases
/// the ECE is only sampling noise.
#[test]
fn sampled_calibrated_set_has_small_ece() {
    for seed in 0..5u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cases: Vec<Forecast> = (0..20_000)
            .map(|_| {
                let k = rng.random_range(2..=6);
                let w: Vec<f64> = (0..k).map(|_| rng.random::<f64>().powi(3)).collect();
                let s: f64 = w.iter().sum();
                let posterior: Vec<f64> = w.iter().map(|x| x / s).collect();
                let mut u = rng.random::<f64>();
                let mut truth = k - 1;
                for (i, p) in posterior.iter().enumerate() {
                    if u < *p {
                        truth = i;
                        break;
                    }
                    u -= p;
                }
                Forecast { posterior, truth }
            })
            .collect();
        let c = ok(&cases);
        assert!(c.ece < 0.02, "seed {seed}: ece {}", c.ece);
        // And a recognizer that always says "certain" on the same answers is badly calibrated.
        let overconfident: Vec<Forecast> = cases
            .iter()
            .map(|f| {
                let top = top_goal(&f.posterior).unwrap();
                let mut p = vec![0.0; f.posterior.len()];
                p[top] = 1.0;
                Forecast {
                    posterior: p,
                    truth: f.truth,
                }
            })
            .collect();
        let o = ok(&overconfident);
        assert!(o.ece > 0.2, "seed {seed}: overconfident ece {}", o.ece);
        assert!(o.log_loss > c.log_loss && o.log_loss > o.uniform_log_loss);
        assert!(c.log_loss < c.uniform_log_loss);
    }
}
