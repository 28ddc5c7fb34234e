//! Properties of the online update over arbitrary (synthetic) model outputs.

use gdgr_core::Goal;
use gdgr_recognize::*;
use proptest::prelude::*;

/// A model whose outputs are arbitrary but deterministic functions of (state, goal): a hash
/// scaled to `scale` (up to 1e6 nats), with some goals impossible (`-inf`) when `holes`.
struct Synthetic {
    scale: f32,
    holes: bool,
}

fn hash(state: [f32; 4], goal: [f32; 2], salt: u32) -> f32 {
    let mut h: u32 = 0x811c_9dc5 ^ salt;
    for v in state.iter().chain(goal.iter()) {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u32;
            h = h.wrapping_mul(0x0100_0193);
        }
    }
    (h >> 8) as f32 / (1u32 << 24) as f32 // [0, 1)
}

impl GoalModel for Synthetic {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        a: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        for (o, g) in out.iter_mut().zip(goals) {
            let u = hash(obs, *g, a[0].to_bits() ^ a[1].to_bits().rotate_left(7));
            *o = if self.holes && u < 0.05 {
                f32::NEG_INFINITY
            } else {
                -self.scale * u
            };
        }
        Ok(())
    }
    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        for (o, g) in out.iter_mut().zip(goals) {
            *o = -self.scale * hash(obs, *g, 99);
        }
        Ok(())
    }
    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        for (o, g) in out.iter_mut().zip(goals) {
            *o = [hash(obs, *g, 1) * 2.0 - 1.0, hash(obs, *g, 2) * 2.0 - 1.0];
        }
        Ok(())
    }
    fn action_spread(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        for (o, g) in out.iter_mut().zip(goals) {
            *o = [0.01 + hash(obs, *g, 3), 0.01 + hash(obs, *g, 4)];
        }
        Ok(())
    }
}

fn arb_obs() -> impl Strategy<Value = Vec<Observation>> {
    prop::collection::vec(
        (
            1u64..5,
            prop::array::uniform4(-4.0f32..4.0),
            prop::option::of(prop::array::uniform2(-1.0f32..=1.0)),
        ),
        1..40,
    )
    .prop_map(|v| {
        let mut step = 0;
        v.into_iter()
            .map(|(gap, state, action)| {
                step += gap;
                Observation::new(step, state, action)
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn posterior_sums_to_one_and_permutes_with_the_goals(
        n in 1usize..9,
        obs in arb_obs(),
        scale in prop::sample::select(vec![1e-3f32, 1.0, 50.0, 1e6]),
        holes in any::<bool>(),
        robust in any::<bool>(),
        scorer in prop::sample::select(Scorer::ALL.to_vec()),
        rot in 0usize..8,
    ) {
        let goals: Vec<Goal> = (0..n).map(|i| Goal([i as f32 - 3.5, 0.5 * i as f32 - 2.0])).collect();
        let order: Vec<usize> = (0..n).map(|j| (j + rot) % n).rev().collect();
        let permuted: Vec<Goal> = order.iter().map(|&i| goals[i]).collect();
        let cfg = RecognizerConfig { robust, scorer, ..Default::default() };
        let m = Synthetic { scale, holes };
        let mut a = Recognizer::new(&goals, cfg.clone()).unwrap();
        let mut b = Recognizer::new(&permuted, cfg).unwrap();
        for o in &obs {
            let pa = a.observe(&m, *o).unwrap().clone();
            let pb = b.observe(&m, *o).unwrap().clone();
            let s: f64 = pa.posterior.iter().sum();
            prop_assert!((s - 1.0).abs() < 1e-9, "sum {}", s);
            prop_assert!(pa.posterior.iter().all(|p| p.is_finite() && *p >= 0.0));
            prop_assert!(pa.entropy.is_finite() && pa.entropy >= 0.0);
            for (j, &i) in order.iter().enumerate() {
                prop_assert!((pa.posterior[i] - pb.posterior[j]).abs() < 1e-9);
            }
            prop_assert_eq!(pa.ranking.len(), n);
            prop_assert_eq!(pa.ranking[0], pa.argmax);
        }
        prop_assert_eq!(a.history().len(), obs.len());
    }
}
