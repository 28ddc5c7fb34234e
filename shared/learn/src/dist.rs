//! The tanh-squashed Gaussian policy distribution.
//!
//! u ~ N(mean, std^2) per action dimension, a = tanh(u). With u = mean + std * eps:
//!
//! log pi(a) = sum_j [ -eps_j^2 / 2 - log std_j - ln(2 pi) / 2 - log(1 - tanh(u_j)^2) ]
//!
//! and the tanh correction is evaluated in the overflow-free form
//! log(1 - tanh(u)^2) = 2 (ln 2 - |u| - ln(1 + exp(-2 |u|))),
//! exact for every finite u (no `1 - a^2 + 1e-6` fudge).
//!
//! Two halves: on tensors for the SAC update ([`split_head`], [`sample_tensor`]), and on the
//! host for acting and scoring ([`ActorOut`]: one row of actor output, its sampled or
//! deterministic action and its log-densities; [`uniform_action`] for SAC's warm-up).

use burn::tensor::Tensor;
use gdgr_core::consts::ACT_DIM;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::encoder::Encoder;
use crate::nets::Actor;
use crate::sac::{tensor2, to_vec};
use crate::sim::Obs;

/// ln(2 pi) / 2.
pub const HALF_LN_2PI: f32 = 0.918_938_5;
const LN_2: f32 = std::f32::consts::LN_2;
/// Observed actions are clipped to (-1 + this, 1 - this) before atanh in [`log_prob_of_action`].
pub const ACTION_EPS: f32 = 1e-6;

/// log(1 - tanh(u)^2), stable for all finite u.
#[inline]
pub fn log_one_minus_tanh_sq(u: f32) -> f32 {
    let a = u.abs();
    2.0 * (LN_2 - a - (-2.0 * a).exp().ln_1p())
}

/// Log-density of the squashed action a = tanh(mean + std * eps), from the noise `eps`.
pub fn log_prob_from_noise(
    mean: [f32; ACT_DIM],
    log_std: [f32; ACT_DIM],
    eps: [f32; ACT_DIM],
) -> f32 {
    let mut lp = 0.0;
    for j in 0..ACT_DIM {
        let u = mean[j] + log_std[j].exp() * eps[j];
        lp += -0.5 * eps[j] * eps[j] - log_std[j] - HALF_LN_2PI - log_one_minus_tanh_sq(u);
    }
    lp
}

/// Log-density of a given action `a` in (-1, 1)^2 under the tanh-Gaussian (mean, log_std).
/// Components at or beyond +-1 are clipped to +-(1 - ACTION_EPS) first (atanh is infinite there).
pub fn log_prob_of_action(mean: [f32; ACT_DIM], log_std: [f32; ACT_DIM], a: [f32; ACT_DIM]) -> f32 {
    let mut lp = 0.0;
    for j in 0..ACT_DIM {
        let aj = a[j].clamp(-1.0 + ACTION_EPS, 1.0 - ACTION_EPS) as f64;
        let u = (0.5 * ((1.0 + aj) / (1.0 - aj)).ln()) as f32; // atanh in f64: exact near +-1
        let std = log_std[j].exp();
        let z = (u - mean[j]) / std;
        lp += -0.5 * z * z - log_std[j] - HALF_LN_2PI - log_one_minus_tanh_sq(u);
    }
    lp
}

/// The deterministic action tanh(mean).
pub fn deterministic_action(mean: [f32; ACT_DIM]) -> [f32; ACT_DIM] {
    mean.map(f32::tanh)
}

/// A uniform random action in [-1, 1]^2: what SAC acts with before `learning_starts`.
pub fn uniform_action(rng: &mut impl Rng) -> [f32; ACT_DIM] {
    std::array::from_fn(|_| rng.random_range(-1.0..=1.0))
}

/// The actions SAC explores with, one per world of `obs`: with an `actor`, a tanh-Gaussian sample
/// of its output for the world's (observation, desired goal) ([`ActorOut::sample`], one forward
/// pass for all worlds); without one (before `learning_starts`, or a rollout worker that has no
/// weights yet), uniform random actions ([`uniform_action`]). `log_std_range` is the config's
/// `[log_std_min, log_std_max]`.
pub(crate) fn explore(
    actor: Option<&Actor>,
    encoder: &Encoder,
    log_std_range: [f32; 2],
    obs: &[Obs],
    rng: &mut impl Rng,
    actions: &mut [[f32; ACT_DIM]],
) {
    let Some(actor) = actor else {
        actions.iter_mut().for_each(|a| *a = uniform_action(rng));
        return;
    };
    let (n, d) = (obs.len(), encoder.input_dim());
    let mut x = vec![0.0; n * d];
    for (o, row) in obs.iter().zip(x.chunks_exact_mut(d)) {
        encoder.write(&o.observation, &o.desired_goal, row);
    }
    let device = actor.head.weight.device();
    let out = to_vec(actor.forward(tensor2(&x, [n, d], &device)));
    let [lo, hi] = log_std_range;
    for (a, head) in actions.iter_mut().zip(ActorOut::rows(&out, lo, hi)) {
        *a = head.sample(rng);
    }
}

/// Actor output for one (observation, goal) on the host: the Gaussian over pre-tanh actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActorOut {
    pub mean: [f32; ACT_DIM],
    /// Clamped to the config's [log_std_min, log_std_max].
    pub log_std: [f32; ACT_DIM],
}

impl ActorOut {
    /// One row of the actor's output, `[mean (ACT_DIM), raw log_std (ACT_DIM)]`, with the log
    /// std clamped to [`log_std_min`, `log_std_max`] (as [`split_head`] does on tensors).
    pub fn from_row(row: &[f32], log_std_min: f32, log_std_max: f32) -> Self {
        assert_eq!(
            row.len(),
            2 * ACT_DIM,
            "an actor output row is [mean, log_std]"
        );
        Self {
            mean: std::array::from_fn(|j| row[j]),
            log_std: std::array::from_fn(|j| row[ACT_DIM + j].clamp(log_std_min, log_std_max)),
        }
    }

    /// Every row of a row-major actor output `[rows, 2 * ACT_DIM]`.
    pub fn rows(out: &[f32], log_std_min: f32, log_std_max: f32) -> impl Iterator<Item = Self> {
        out.chunks_exact(2 * ACT_DIM)
            .map(move |r| Self::from_row(r, log_std_min, log_std_max))
    }

    /// A stochastic action tanh(mean + std * eps), eps ~ N(0, I) drawn from `rng` (one normal
    /// per action dimension, in order): how SAC explores while training.
    pub fn sample(&self, rng: &mut impl Rng) -> [f32; ACT_DIM] {
        std::array::from_fn(|j| {
            let eps: f32 = rng.sample(StandardNormal);
            (self.mean[j] + self.log_std[j].exp() * eps).tanh()
        })
    }

    /// The deterministic action tanh(mean): how the trained policy acts.
    pub fn deterministic(&self) -> [f32; ACT_DIM] {
        deterministic_action(self.mean)
    }

    /// log pi(`a`) (see [`log_prob_of_action`]).
    pub fn log_prob(&self, a: [f32; ACT_DIM]) -> f32 {
        log_prob_of_action(self.mean, self.log_std, a)
    }
}

/// Splits the actor output `[B, 4]` into (mean `[B, 2]`, clamped log_std `[B, 2]`).
pub fn split_head(out: Tensor<2>, log_std_min: f32, log_std_max: f32) -> (Tensor<2>, Tensor<2>) {
    let mean = out.clone().narrow(1, 0, ACT_DIM);
    let log_std = out
        .narrow(1, ACT_DIM, ACT_DIM)
        .clamp(log_std_min, log_std_max);
    (mean, log_std)
}

/// Reparameterised sample on tensors: returns (a `[B, 2]`, log pi(a) `[B, 1]`).
///
/// `eps` is standard normal noise `[B, 2]`; `noise_const` `[B, 1]` holds, per row, the
/// parameter-free part of the log-density, `sum_j (-eps_j^2 / 2) - ACT_DIM * ln(2 pi) / 2`
/// (computed on the host with the noise, see [`noise_constant`]).
pub fn sample_tensor(
    mean: Tensor<2>,
    log_std: Tensor<2>,
    eps: Tensor<2>,
    noise_const: Tensor<2>,
) -> (Tensor<2>, Tensor<2>) {
    let u = mean + log_std.clone().exp() * eps;
    let a = u.clone().tanh();
    // -log(1 - tanh(u)^2) = 2|u| + 2 ln(1 + exp(-2|u|)) - 2 ln 2; the -2 ln 2 per dim is in
    // `noise_const`.
    let abs_u = u.abs();
    let neg_corr = (abs_u.clone() + abs_u.mul_scalar(-2.0).exp().log1p()).mul_scalar(2.0);
    let log_prob = (neg_corr - log_std).sum_dim(1) + noise_const;
    (a, log_prob)
}

/// The parameter-free part of the sampled log-density for one row of noise (see
/// [`sample_tensor`]): `sum_j (-eps_j^2 / 2 - ln(2 pi) / 2 - 2 ln 2)`.
#[inline]
pub fn noise_constant(eps: &[f32]) -> f32 {
    eps.iter()
        .map(|e| -0.5 * e * e - HALF_LN_2PI - 2.0 * LN_2)
        .sum()
}
