//! The tanh-squashed Gaussian policy distribution.
//!
//! u ~ N(mean, std^2) per action dimension, a = tanh(u). With u = mean + std * eps:
//!
//! log pi(a) = sum_j [ -eps_j^2 / 2 - log std_j - ln(2 pi) / 2 - log(1 - tanh(u_j)^2) ]
//!
//! and the tanh correction is evaluated in the overflow-free form
//! log(1 - tanh(u)^2) = 2 (ln 2 - |u| - ln(1 + exp(-2 |u|))),
//! exact for every finite u (no `1 - a^2 + 1e-6` fudge).

use burn::tensor::Tensor;
use gdgr_core::consts::ACT_DIM;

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
    [mean[0].tanh(), mean[1].tanh()]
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
