//! Behaviour cloning of the actor on an observed agent's demonstrations: the actor's
//! tanh-Gaussian fitted by maximum likelihood to (state, goal, action) rows of another agent.
//!
//! Loss per row: `-log pi(a | s, g)` up to the Jacobian term, which does not depend on the
//! weights: `0.5 ((atanh a - mean) / std)^2 + log std`, actions clamped to `1 - BC_ACTION_EDGE`
//! first (a saturated action's `atanh` is infinite). Minibatches drawn with replacement; Adam.
//! A development step toward item 4 of the recognition issue (a copy of the actor fine-tuned on
//! the observed agent), measured by `shared/experiments/examples/bc.rs`; not in the live path.

use burn::optim::GradientsParams;
use burn::tensor::Tensor;
use gdgr_core::consts::{ACT_DIM, GOAL_DIM, OBS_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dist::split_head;
use crate::error::{LearnError, Result};
use crate::sac::{Sac, tensor2, to_vec};

/// Actions are clamped to `[-(1 - BC_ACTION_EDGE), 1 - BC_ACTION_EDGE]` before `atanh`.
pub const BC_ACTION_EDGE: f32 = 1e-3;

/// One demonstrated step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoStep {
    pub obs: [f32; OBS_DIM],
    pub goal: [f32; GOAL_DIM],
    pub action: [f32; ACT_DIM],
}

/// Every setting of one cloning run.
#[derive(Debug, Clone, PartialEq)]
pub struct BcConfig {
    /// Gradient steps.
    pub steps: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub seed: u64,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            steps: 500,
            batch_size: 256,
            learning_rate: 3e-4,
            seed: 1,
        }
    }
}

/// Fits `sac.actor` to `demos` in place; returns the mean loss of every 50 steps.
pub fn behaviour_clone(sac: &mut Sac, demos: &[DemoStep], cfg: &BcConfig) -> Result<Vec<f32>> {
    if demos.is_empty() {
        return Err(LearnError::Config(
            "behaviour cloning needs at least one demonstrated step".into(),
        ));
    }
    if let Some((i, _)) = demos.iter().enumerate().find(|(_, d)| {
        !d.obs
            .iter()
            .chain(&d.goal)
            .chain(&d.action)
            .all(|v| v.is_finite())
    }) {
        return Err(LearnError::Config(format!(
            "behaviour cloning: demonstrated step {i} is not finite"
        )));
    }
    let d = sac.encoder.input_dim();
    let b = cfg.batch_size.max(1);
    let (ls_min, ls_max) = (sac.cfg.log_std_min, sac.cfg.log_std_max);
    let edge = 1.0 - BC_ACTION_EDGE;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (mut x, mut u) = (vec![0.0f32; b * d], vec![0.0f32; b * ACT_DIM]);
    let mut curve = Vec::new();
    let mut acc = 0.0f32;
    for step in 0..cfg.steps {
        for r in 0..b {
            let s = &demos[rng.random_range(0..demos.len())];
            sac.encoder
                .write(&s.obs, &s.goal, &mut x[r * d..(r + 1) * d]);
            for k in 0..ACT_DIM {
                u[r * ACT_DIM + k] = s.action[k].clamp(-edge, edge).atanh();
            }
        }
        let xt = tensor2(&x, [b, d], &sac.device);
        let ut = tensor2(&u, [b, ACT_DIM], &sac.device);
        let (mean, log_std) = split_head(sac.actor.forward(xt), ls_min, ls_max);
        let z: Tensor<2> = (ut - mean) * log_std.clone().neg().exp();
        let loss = (z.square().mul_scalar(0.5) + log_std).mean();
        acc += to_vec(loss.clone().inner())[0];
        let grads = GradientsParams::from_grads(loss.backward(), &sac.actor);
        sac.actor = sac
            .actor_opt
            .step(cfg.learning_rate, sac.actor.clone(), grads);
        if (step + 1) % 50 == 0 {
            curve.push(acc / 50.0);
            acc = 0.0;
        }
    }
    Ok(curve)
}
