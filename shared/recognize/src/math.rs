//! The probability math of recognition, as pure functions (the learner reuses them).
//!
//! - [`log_ndtr`]: log of the standard normal CDF, accurate in both tails.
//! - [`clipped_gaussian_log_lik`]: an action `a = clip(m + N(0, s^2), -1, 1)`: density inside,
//!   the exact tail mass (an atom) at each bound. This is the expert's generative model.
//! - [`tanh_gaussian_log_prob`]: the SAC policy density `a = tanh(u), u ~ N(mu, s^2)`,
//!   `log p(a) = log N(atanh a; mu, s) - log(1 - a^2)`, overflow-free near +-1.
//! - [`tanh_gaussian_log_lik`]: the same with the region within `bound_tol` of each bound taken
//!   as an atom carrying its mass, for observed actions that were clipped at +-1.
//! - [`log_sum_exp`], [`softmax_log`], [`entropy`], [`kl_divergence`].
//!
//! Everything is computed in f64. The measure behind the "mixed" likelihoods is Lebesgue measure
//! on the open interval plus a unit atom at each bound; it is the same for every goal, so
//! likelihoods of one observed action are comparable across goals.

/// ln(2 pi) / 2.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;
const SQRT_2: f64 = std::f64::consts::SQRT_2;
const LN_2: f64 = std::f64::consts::LN_2;

/// Components are clamped to `+-(1 - TANH_EPS)` before `atanh` in [`tanh_gaussian_log_prob`].
pub const TANH_EPS: f64 = 1e-7;

/// Default width of the bound atom in [`tanh_gaussian_log_lik`]: an observed component with
/// `|a| >= 1 - 1e-3` counts as "at the bound" (the mass of `tanh(u) >= 0.999`, i.e. `u >= 3.8`).
pub const DEFAULT_TANH_BOUND_TOL: f64 = 1e-3;

/// Default tolerance in [`clipped_gaussian_log_lik`]: a component within this of +-1 was clipped.
pub const DEFAULT_CLIP_BOUND_TOL: f64 = 1e-6;

/// ln erfc(z) for z >= 0, from the Chebyshev fit erfc(z) = t exp(-z^2 + P(t)), t = 1/(1 + z/2)
/// (fractional error below 1.2e-7 for every z >= 0; Numerical Recipes' `erfcc`). The log form
/// never underflows, so the far tail stays exact to that relative error.
fn ln_erfc_nonneg(z: f64) -> f64 {
    debug_assert!(z >= 0.0);
    let t = 1.0 / (1.0 + 0.5 * z);
    let p = -1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    t.ln() - z * z + p
}

/// erfc(z) for any real z.
pub fn erfc(z: f64) -> f64 {
    if z >= 0.0 {
        ln_erfc_nonneg(z).exp()
    } else {
        2.0 - ln_erfc_nonneg(-z).exp()
    }
}

/// The standard normal CDF.
pub fn ndtr(x: f64) -> f64 {
    0.5 * erfc(-x / SQRT_2)
}

/// ln Phi(x), the log of the standard normal CDF; finite and accurate for every finite x
/// (Phi(-40) = 3.7e-350 underflows, its log -804.6 does not). `-inf` only for `x = -inf`.
pub fn log_ndtr(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x == f64::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    if x == f64::INFINITY {
        return 0.0;
    }
    let z = -x / SQRT_2;
    if z >= 0.0 {
        -LN_2 + ln_erfc_nonneg(z)
    } else {
        // Phi(x) = 1 - erfc(x / sqrt 2) / 2, close to 1: log1p keeps the small complement.
        (-0.5 * ln_erfc_nonneg(-z).exp()).ln_1p()
    }
}

/// ln N(x; mean, std) for std > 0.
#[inline]
pub fn normal_log_pdf(x: f64, mean: f64, std: f64) -> f64 {
    let z = (x - mean) / std;
    -0.5 * z * z - std.ln() - HALF_LN_2PI
}

/// Log-likelihood of one observed action component under `a = clip(mean + N(0, std^2), lo, hi)`.
///
/// Inside `(lo + tol, hi - tol)` it is the normal log-density; at or beyond `hi - tol` it is the
/// log tail mass `ln P(mean + n >= hi) = ln Phi((mean - hi) / std)`, and symmetrically at `lo`.
/// Density and atoms integrate to exactly 1 over `[lo, hi]` (up to the `tol` sliver).
pub fn clipped_gaussian_log_lik(mean: f64, std: f64, a: f64, lo: f64, hi: f64, tol: f64) -> f64 {
    if a >= hi - tol {
        log_ndtr((mean - hi) / std)
    } else if a <= lo + tol {
        log_ndtr((lo - mean) / std)
    } else {
        normal_log_pdf(a, mean, std)
    }
}

/// [`clipped_gaussian_log_lik`] summed over the two action components, bounds +-1.
pub fn clipped_gaussian_log_lik2(mean: [f32; 2], std: f32, a: [f32; 2], tol: f64) -> f64 {
    let s = std as f64;
    (0..2)
        .map(|j| clipped_gaussian_log_lik(mean[j] as f64, s, a[j] as f64, -1.0, 1.0, tol))
        .sum()
}

/// atanh(a) = (ln(1 + a) - ln(1 - a)) / 2, exact near +-1.
#[inline]
pub fn atanh(a: f64) -> f64 {
    0.5 * (a.ln_1p() - (-a).ln_1p())
}

/// log(1 - tanh(u)^2) = 2 (ln 2 - |u| - ln(1 + exp(-2|u|))), stable for every finite u.
#[inline]
pub fn log_one_minus_tanh_sq(u: f64) -> f64 {
    let a = u.abs();
    2.0 * (LN_2 - a - (-2.0 * a).exp().ln_1p())
}

/// Log-density of one component of the tanh-squashed Gaussian at action `a`:
/// `ln N(atanh a; mu, exp(log_std)) - ln(1 - a^2)`. `a` is clamped to `+-(1 - TANH_EPS)` (the
/// density has no finite value at +-1; see [`tanh_gaussian_log_lik`] for clipped actions).
pub fn tanh_gaussian_log_prob_1d(mu: f64, log_std: f64, a: f64) -> f64 {
    let a = a.clamp(-1.0 + TANH_EPS, 1.0 - TANH_EPS);
    let u = atanh(a);
    let z = (u - mu) / log_std.exp();
    // ln(1 - a^2) = ln(1 - a) + ln(1 + a): no cancellation near +-1.
    -0.5 * z * z - log_std - HALF_LN_2PI - ((-a).ln_1p() + a.ln_1p())
}

/// Log-density of a 2-D action under the diagonal tanh-squashed Gaussian (sum of the components).
pub fn tanh_gaussian_log_prob(mu: [f32; 2], log_std: [f32; 2], a: [f32; 2]) -> f64 {
    (0..2)
        .map(|j| tanh_gaussian_log_prob_1d(mu[j] as f64, log_std[j] as f64, a[j] as f64))
        .sum()
}

/// One component of the tanh-squashed Gaussian with the bound regions as atoms: for
/// `|a| >= 1 - bound_tol` the log mass `ln P(tanh(u) >= 1 - bound_tol)` (resp. `<= -1 + ...`),
/// else the density. Use this for observed actions: an agent that clips its action at +-1 puts
/// finite probability on the bound, which the density (infinite atanh) cannot express.
/// `bound_tol` in (0, 1); [`DEFAULT_TANH_BOUND_TOL`] is a sensible default.
pub fn tanh_gaussian_log_lik_1d(mu: f64, log_std: f64, a: f64, bound_tol: f64) -> f64 {
    let edge = 1.0 - bound_tol;
    if a >= edge {
        log_ndtr((mu - atanh(edge)) / log_std.exp())
    } else if a <= -edge {
        log_ndtr((-atanh(edge) - mu) / log_std.exp())
    } else {
        tanh_gaussian_log_prob_1d(mu, log_std, a)
    }
}

/// [`tanh_gaussian_log_lik_1d`] summed over the two components.
pub fn tanh_gaussian_log_lik(mu: [f32; 2], log_std: [f32; 2], a: [f32; 2], bound_tol: f64) -> f64 {
    (0..2)
        .map(|j| tanh_gaussian_log_lik_1d(mu[j] as f64, log_std[j] as f64, a[j] as f64, bound_tol))
        .sum()
}

/// [`tanh_gaussian_log_lik`] of one observed action under many (mean, spread) pairs: the parts
/// that depend on the action alone (`atanh`, the Jacobian, which bound it is at) are computed
/// once, leaving one `exp` per component and pair (none per spread scale). The recognizer scores
/// every candidate goal at several temperatures per action.
#[derive(Debug, Clone, Copy)]
pub struct TanhActionLik {
    comps: [TanhComp; 2],
}

#[derive(Debug, Clone, Copy)]
enum TanhComp {
    /// At the upper bound: `ln P(u >= edge_u)`.
    Upper(f64),
    /// At the lower bound: `ln P(u <= -edge_u)`.
    Lower(f64),
    /// Inside: `u = atanh(a)`, `jac = ln(1 - a^2)`.
    Inside { u: f64, jac: f64 },
}

impl TanhActionLik {
    pub fn new(a: [f32; 2], bound_tol: f64) -> Self {
        let edge = 1.0 - bound_tol;
        let comp = |a: f64| {
            if a >= edge {
                TanhComp::Upper(atanh(edge))
            } else if a <= -edge {
                TanhComp::Lower(atanh(edge))
            } else {
                let a = a.clamp(-1.0 + TANH_EPS, 1.0 - TANH_EPS);
                TanhComp::Inside {
                    u: atanh(a),
                    jac: (-a).ln_1p() + a.ln_1p(),
                }
            }
        };
        Self {
            comps: [comp(a[0] as f64), comp(a[1] as f64)],
        }
    }

    /// `out[k]` = [`tanh_gaussian_log_lik`]`(mu, log_std + ln s_k, a)` for each spread scale
    /// `s_k` of `scales`.
    pub fn log_lik_scaled(
        &self,
        mu: [f32; 2],
        log_std: [f32; 2],
        scales: &Scales,
        out: &mut [f32],
    ) {
        let inv_std = [(-(log_std[0] as f64)).exp(), (-(log_std[1] as f64)).exp()];
        for (k, o) in out.iter_mut().enumerate().take(scales.ln.len()) {
            let mut lp = 0.0;
            for (j, c) in self.comps.iter().enumerate() {
                let (m, ls) = (mu[j] as f64, log_std[j] as f64);
                let inv = inv_std[j] * scales.inv[k];
                lp += match *c {
                    TanhComp::Upper(e) => log_ndtr((m - e) * inv),
                    TanhComp::Lower(e) => log_ndtr((-e - m) * inv),
                    TanhComp::Inside { u, jac } => {
                        let z = (u - m) * inv;
                        -0.5 * z * z - (ls + scales.ln[k]) - HALF_LN_2PI - jac
                    }
                };
            }
            *o = lp as f32;
        }
    }
}

/// Spread scales with their logarithms and inverses, for [`TanhActionLik::log_lik_scaled`].
#[derive(Debug, Clone)]
pub struct Scales {
    ln: Vec<f64>,
    inv: Vec<f64>,
}

impl Scales {
    pub fn new(scales: &[f32]) -> Self {
        Self {
            ln: scales.iter().map(|s| (*s as f64).ln()).collect(),
            inv: scales.iter().map(|s| 1.0 / *s as f64).collect(),
        }
    }
}

/// ln sum exp(x_i); `-inf` for an empty slice or all `-inf`.
pub fn log_sum_exp(x: &[f64]) -> f64 {
    let m = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    if m == f64::INFINITY {
        return m;
    }
    m + x.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

/// Softmax of log-weights into `out` (sums to 1). All `-inf` gives the uniform distribution.
pub fn softmax_log(logw: &[f64], out: &mut [f64]) {
    let z = log_sum_exp(logw);
    if !z.is_finite() {
        let u = 1.0 / logw.len().max(1) as f64;
        out.iter_mut().for_each(|o| *o = u);
        return;
    }
    let mut s = 0.0;
    for (o, l) in out.iter_mut().zip(logw) {
        *o = (l - z).exp();
        s += *o;
    }
    // Renormalise away the last rounding so the sum is 1 to machine precision.
    out.iter_mut().for_each(|o| *o /= s);
}

/// Shannon entropy in nats of a probability vector (zeros contribute 0).
pub fn entropy(p: &[f64]) -> f64 {
    p.iter()
        .filter(|&&v| v > 0.0)
        .map(|&v| -v * v.ln())
        .sum::<f64>()
        .max(0.0)
}

/// KL(p || q) in nats for probability vectors of equal length: `sum p_i ln(p_i / q_i)`, terms with
/// `p_i = 0` are 0, a `q_i = 0` under `p_i > 0` gives `+inf`. Panics on unequal lengths.
pub fn kl_divergence(p: &[f64], q: &[f64]) -> f64 {
    assert_eq!(
        p.len(),
        q.len(),
        "kl_divergence: p and q must have the same length"
    );
    p.iter()
        .zip(q)
        .map(|(&pi, &qi)| {
            if pi <= 0.0 {
                0.0
            } else if qi <= 0.0 {
                f64::INFINITY
            } else {
                pi * (pi / qi).ln()
            }
        })
        .sum()
}

/// Indices of `v` from the largest to the smallest value; ties keep index order (stable).
pub fn ranking_desc(v: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[b].total_cmp(&v[a]));
    idx
}

/// Index of the largest value (the first on ties); 0 for an empty slice.
pub fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// ln I0(k), the log of the modified Bessel function of the first kind, order 0, for k >= 0: the
/// power series below 50 (relative error below 1e-14), the asymptotic expansion above (below 1e-10).
pub fn ln_bessel_i0(k: f64) -> f64 {
    let k = k.abs();
    if k < 50.0 {
        // I0(k) = sum_j ((k/2)^2)^j / (j!)^2
        let q = 0.25 * k * k;
        let (mut term, mut sum) = (1.0f64, 1.0f64);
        for j in 1..400 {
            term *= q / (j as f64 * j as f64);
            sum += term;
            if term < 1e-17 * sum {
                break;
            }
        }
        sum.ln()
    } else {
        let inv = 1.0 / (8.0 * k);
        k - 0.5 * (2.0 * std::f64::consts::PI * k).ln()
            + (1.0 + inv * (1.0 + inv * (9.0 / 2.0 + inv * (225.0 / 6.0)))).ln()
    }
}

/// ln of the von Mises density at an angle whose cosine to the mean direction is `cos_angle`,
/// with concentration `kappa >= 0`: `kappa cos - ln(2 pi I0(kappa))`. `kappa = 0` is the uniform
/// density on the circle, `-ln(2 pi)`.
pub fn von_mises_log_pdf(cos_angle: f64, kappa: f64) -> f64 {
    kappa * cos_angle - (2.0 * std::f64::consts::PI).ln() - ln_bessel_i0(kappa)
}

/// ln((1 - eps) exp(a) + eps exp(b)): a two-component mixture of log-densities.
pub fn log_mix(a: f64, b: f64, eps: f64) -> f64 {
    LogMix::new(eps).mix(a, b)
}

/// `ln(e^a + e^b)`, with one `exp` and one `ln_1p`.
pub fn ln_add_exp(a: f64, b: f64) -> f64 {
    let m = a.max(b);
    if m.is_infinite() {
        return m;
    }
    let e = (-(a - b).abs()).exp();
    // ln(1 + e) = e - e^2 / 2 + O(e^3): exact to 1e-13 below 1e-4, and far cheaper.
    m + if e < 1e-4 {
        e * (1.0 - 0.5 * e)
    } else {
        e.ln_1p()
    }
}

/// [`log_mix`] with its weight's logarithms computed once, for hot loops.
#[derive(Debug, Clone, Copy)]
pub struct LogMix {
    eps: f64,
    ln_keep: f64,
    ln_eps: f64,
}

impl LogMix {
    pub fn new(eps: f64) -> Self {
        Self {
            eps,
            ln_keep: (1.0 - eps).ln(),
            ln_eps: eps.ln(),
        }
    }

    /// `ln((1 - eps) e^a + eps e^b)`.
    #[inline]
    pub fn mix(&self, a: f64, b: f64) -> f64 {
        if self.eps <= 0.0 {
            return a;
        }
        if self.eps >= 1.0 {
            return b;
        }
        ln_add_exp(self.ln_keep + a, self.ln_eps + b)
    }
}

/// `ln((1 - eps) VM(r; kappa) + eps / (2 pi))`: the robust von Mises log-density of a heading
/// whose angle to the modelled direction has cosine `r` in [-1, 1] (clamped), tabulated.
///
/// The heading stream evaluates this for every (route, concentration, goal or target) at every
/// chord, about 400 times; directly it costs an `exp` and a `ln_1p` each, most of a chord's time.
/// The table holds the value and slope at `max(256, 16 kappa)` uniform intervals and interpolates
/// by cubic Hermite: the error is at most `h^4 / 384 max|f|` with `|f| <= kappa^4 / 4`,
/// so `(kappa h)^4 / 1536 <= 1.6e-7` nats (tested against [`RobustVonMises::exact`]).
#[derive(Debug, Clone)]
pub struct RobustVonMises {
    kappa: f64,
    mix: LogMix,
    /// Intervals per unit of `r`.
    scale: f64,
    /// `(f(r_i), h f'(r_i))` at `r_i = -1 + i h`.
    nodes: Vec<(f64, f64)>,
}

impl RobustVonMises {
    pub fn new(kappa: f64, eps: f64) -> Self {
        let intervals = (16.0 * kappa).ceil().max(256.0) as usize;
        let h = 2.0 / intervals as f64;
        let mut t = Self {
            kappa,
            mix: LogMix::new(eps),
            scale: 1.0 / h,
            nodes: Vec::with_capacity(intervals + 1),
        };
        for i in 0..=intervals {
            let r = (-1.0 + i as f64 * h).min(1.0);
            let (f, d) = t.exact_with_slope(r);
            t.nodes.push((f, h * d));
        }
        t
    }

    /// The direct formula.
    pub fn exact(&self, r: f64) -> f64 {
        self.exact_with_slope(r.clamp(-1.0, 1.0)).0
    }

    /// f(r) and f'(r) = kappa (1 - eps) VM / ((1 - eps) VM + eps / (2 pi)).
    fn exact_with_slope(&self, r: f64) -> (f64, f64) {
        let vm = von_mises_log_pdf(r, self.kappa);
        let f = self.mix.mix(vm, -(2.0 * std::f64::consts::PI).ln());
        let share = if self.mix.eps <= 0.0 {
            1.0
        } else if self.mix.eps >= 1.0 {
            0.0
        } else {
            (self.mix.ln_keep + vm - f).exp().min(1.0)
        };
        (f, self.kappa * share)
    }

    /// f(r) by interpolation; `r` is clamped to [-1, 1].
    #[inline]
    pub fn eval(&self, r: f64) -> f64 {
        let x = (r.clamp(-1.0, 1.0) + 1.0) * self.scale;
        let i = (x as usize).min(self.nodes.len() - 2);
        let t = x - i as f64;
        let ((p0, m0), (p1, m1)) = (self.nodes[i], self.nodes[i + 1]);
        let (t2, t3) = (t * t, t * t * t);
        (2.0 * t3 - 3.0 * t2 + 1.0) * p0
            + (t3 - 2.0 * t2 + t) * m0
            + (3.0 * t2 - 2.0 * t3) * p1
            + (t3 - t2) * m1
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn robust_von_mises_table_matches_the_direct_formula() {
        for &eps in &[0.0, 0.05, 0.3, 1.0] {
            for &kappa in &[0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 100.0] {
                let t = RobustVonMises::new(kappa, eps);
                let mut worst = 0.0f64;
                for i in 0..=20_000 {
                    let r = -1.0 + i as f64 * 1e-4;
                    worst = worst.max((t.eval(r) - t.exact(r)).abs());
                }
                assert!(worst <= 2e-7, "kappa {kappa} eps {eps}: error {worst}");
                // Outside [-1, 1]: clamped, as the exact one.
                assert_eq!(t.eval(1.5), t.eval(1.0));
                assert!((t.eval(-3.0) - t.exact(-1.0)).abs() <= 2e-7);
            }
        }
    }

    #[test]
    fn scaled_action_likelihood_matches_the_direct_one() {
        let scales = [1.0f32, 2.0, 4.0, 8.0];
        let sc = Scales::new(&scales);
        for a in [[0.3f32, -0.7], [1.0, 0.2], [-0.9995, 0.9999], [0.0, -1.0]] {
            let lik = TanhActionLik::new(a, DEFAULT_TANH_BOUND_TOL);
            for (mu, ls) in [
                ([0.5f32, -1.0], [-1.0f32, -2.5]),
                ([-2.0, 3.0], [0.3, -0.1]),
            ] {
                let mut out = [0.0f32; 4];
                lik.log_lik_scaled(mu, ls, &sc, &mut out);
                for (k, s) in scales.iter().enumerate() {
                    let l = s.ln();
                    let want = tanh_gaussian_log_lik(
                        mu,
                        [ls[0] + l, ls[1] + l],
                        a,
                        DEFAULT_TANH_BOUND_TOL,
                    ) as f32;
                    assert!(
                        (out[k] - want).abs() <= 1e-4 * want.abs().max(1.0),
                        "a {a:?} mu {mu:?} scale {s}: {} vs {want}",
                        out[k]
                    );
                }
            }
        }
    }

    #[test]
    fn fast_log_mix_matches_the_direct_formula() {
        let direct = |a: f64, b: f64, eps: f64| ((1.0 - eps) * a.exp() + eps * b.exp()).ln();
        for &(a, b) in &[
            (0.0, 0.0),
            (-3.0, 2.0),
            (5.0, -40.0),
            (-700.0, -699.5),
            (1e-9, -1e-9),
        ] {
            for &eps in &[1e-6, 0.05, 0.5, 0.95] {
                let want = direct(a, b, eps);
                let got = log_mix(a, b, eps);
                assert!(
                    (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "{a} {b} {eps}: {got} vs {want}"
                );
            }
            let want = (a.exp() + b.exp()).ln();
            assert!((ln_add_exp(a, b) - want).abs() <= 1e-12 * want.abs().max(1.0));
        }
        assert_eq!(ln_add_exp(f64::NEG_INFINITY, -2.0), -2.0);
        assert_eq!(
            ln_add_exp(f64::NEG_INFINITY, f64::NEG_INFINITY),
            f64::NEG_INFINITY
        );
        assert_eq!(log_mix(1.0, 2.0, 0.0), 1.0);
        assert_eq!(log_mix(1.0, 2.0, 1.0), 2.0);
    }
    use super::*;

    /// Composite Simpson on [a, b] with n (even) intervals.
    fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
        let h = (b - a) / n as f64;
        let mut s = f(a) + f(b);
        for i in 1..n {
            let x = a + i as f64 * h;
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(x);
        }
        s * h / 3.0
    }

    #[test]
    fn log_ndtr_matches_known_values_in_both_tails() {
        // Reference values (scipy.special.log_ndtr / mpmath).
        let cases = [
            (0.0, -std::f64::consts::LN_2),
            (1.0, -0.172_753_779_023_449_9),
            (-1.0, -1.841_021_645_009_264_4),
            (-5.0, -15.064_998_393_988_725),
            (-20.0, -203.917_155_371_097),
            (-40.0, -804.608_442_013_754),
            (5.0, -2.866_516_130_081_049e-7),
        ];
        for (x, want) in cases {
            let got = log_ndtr(x);
            let rel = ((got - want) / want).abs();
            assert!(
                rel < 2e-7,
                "log_ndtr({x}) = {got}, want {want} (rel {rel:e})"
            );
        }
        assert!(log_ndtr(-1e3).is_finite());
        assert_eq!(log_ndtr(f64::INFINITY), 0.0);
    }

    #[test]
    fn clipped_gaussian_is_a_probability_measure_on_the_closed_interval() {
        for (mean, std) in [(0.0, 0.1), (0.95, 0.1), (1.0, 0.3), (-0.7, 0.5), (0.3, 2.0)] {
            let inner = simpson(
                |a| clipped_gaussian_log_lik(mean, std, a, -1.0, 1.0, 0.0).exp(),
                -1.0 + 1e-12,
                1.0 - 1e-12,
                20_000,
            );
            let atoms = clipped_gaussian_log_lik(mean, std, 1.0, -1.0, 1.0, 0.0).exp()
                + clipped_gaussian_log_lik(mean, std, -1.0, -1.0, 1.0, 0.0).exp();
            let total = inner + atoms;
            assert!(
                (total - 1.0).abs() < 1e-6,
                "mean {mean} std {std}: total mass {total}"
            );
        }
        // The atom at the upper bound is the tail mass beyond it: half when the mean sits on it.
        let half = clipped_gaussian_log_lik(1.0, 0.1, 1.0, -1.0, 1.0, 1e-6).exp();
        assert!((half - 0.5).abs() < 1e-7, "{half}");
    }

    #[test]
    fn tanh_gaussian_matches_the_change_of_variables_by_integration() {
        // P(a1 < tanh(u) < a2) = Phi((atanh a2 - mu)/s) - Phi((atanh a1 - mu)/s).
        for (mu, log_std) in [
            (0.0, 0.0),
            (1.5, -1.0),
            (-0.8, -0.3),
            (3.0, -2.0),
            (0.2, 1.0),
        ] {
            let s: f64 = f64::exp(log_std);
            for (a1, a2) in [(-0.9, -0.2), (-0.3, 0.4), (0.5, 0.99), (0.99, 0.9999)] {
                let num = simpson(
                    |a| tanh_gaussian_log_prob_1d(mu, log_std, a).exp(),
                    a1,
                    a2,
                    40_000,
                );
                let exact = ndtr((atanh(a2) - mu) / s) - ndtr((atanh(a1) - mu) / s);
                assert!(
                    (num - exact).abs() < 1e-6 + 1e-5 * exact,
                    "mu {mu} ls {log_std} [{a1},{a2}]: {num} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn tanh_gaussian_with_bound_atoms_has_total_mass_one() {
        let tol = DEFAULT_TANH_BOUND_TOL;
        for (mu, log_std) in [(0.0, 0.0), (4.0, -0.5), (-3.0, 0.5), (1.0, -2.0)] {
            let e = 1.0 - tol;
            let inner = simpson(
                |a| tanh_gaussian_log_lik_1d(mu, log_std, a, tol).exp(),
                -e + 1e-12,
                e - 1e-12,
                200_000,
            );
            let atoms = tanh_gaussian_log_lik_1d(mu, log_std, 1.0, tol).exp()
                + tanh_gaussian_log_lik_1d(mu, log_std, -1.0, tol).exp();
            assert!(
                (inner + atoms - 1.0).abs() < 1e-5,
                "mu {mu}: {inner} + {atoms}"
            );
        }
    }

    #[test]
    fn tanh_gaussian_is_finite_and_stable_at_the_bounds() {
        let at_one = tanh_gaussian_log_prob_1d(9.0, -1.0, 1.0);
        assert!(at_one.is_finite());
        // Agrees with the naive formula where that is accurate.
        let (mu, ls, a) = (0.3f64, -0.5f64, 0.6f64);
        let naive = normal_log_pdf(a.atanh(), mu, ls.exp()) - (1.0 - a * a).ln();
        assert!((tanh_gaussian_log_prob_1d(mu, ls, a) - naive).abs() < 1e-12);
        assert!((log_one_minus_tanh_sq(0.7) - (1.0 - 0.7f64.tanh().powi(2)).ln()).abs() < 1e-12);
        assert!(log_one_minus_tanh_sq(400.0).is_finite());
    }

    #[test]
    fn softmax_entropy_and_kl() {
        let mut p = [0.0; 3];
        softmax_log(&[1000.0, 1000.0, -1e300], &mut p);
        assert!((p[0] - 0.5).abs() < 1e-15 && (p[1] - 0.5).abs() < 1e-15 && p[2] == 0.0);
        assert!((entropy(&p) - LN_2).abs() < 1e-15);
        softmax_log(&[f64::NEG_INFINITY; 3], &mut p);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert_eq!(kl_divergence(&[0.5, 0.5], &[0.5, 0.5]), 0.0);
        assert!((kl_divergence(&[1.0, 0.0], &[0.5, 0.5]) - LN_2).abs() < 1e-15);
        assert_eq!(kl_divergence(&[0.5, 0.5], &[1.0, 0.0]), f64::INFINITY);
        assert_eq!(ranking_desc(&[0.1, 0.5, 0.5, 0.2]), vec![1, 2, 3, 0]);
    }

    #[test]
    fn bessel_and_von_mises() {
        // I0(0) = 1, I0(1) = 1.2660658777520082, I0(10) = 2815.716628466254, I0(20) = 4.355828255955353e7
        assert!(ln_bessel_i0(0.0).abs() < 1e-15);
        assert!((ln_bessel_i0(1.0) - 1.266_065_877_752_008_2f64.ln()).abs() < 1e-12);
        assert!((ln_bessel_i0(10.0) - 2_815.716_628_466_254f64.ln()).abs() < 1e-10);
        assert!((ln_bessel_i0(20.0) - 4.355_828_255_955_353e7f64.ln()).abs() < 1e-8);
        // The density integrates to 1 over the circle for several concentrations.
        for kappa in [0.0, 0.5, 2.0, 8.0, 32.0] {
            let n = 20_000;
            let s: f64 = (0..n)
                .map(|i| {
                    let th = 2.0 * std::f64::consts::PI * (i as f64 + 0.5) / n as f64;
                    von_mises_log_pdf(th.cos(), kappa).exp()
                })
                .sum::<f64>()
                * 2.0
                * std::f64::consts::PI
                / n as f64;
            assert!((s - 1.0).abs() < 1e-6, "kappa {kappa}: {s}");
        }
        assert!((log_mix(-1.0, -3.0, 0.0) + 1.0).abs() < 1e-15);
        let m = log_mix(-1.0, -3.0, 0.25);
        assert!((m - (0.75 * (-1.0f64).exp() + 0.25 * (-3.0f64).exp()).ln()).abs() < 1e-12);
    }
}
