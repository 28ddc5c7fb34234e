//! The one place for order statistics of measurements (latencies, timings): every benchmark
//! and report quotes the same median and percentiles.

/// The `q`-quantile (0..=1) of `sorted` (ascending) by nearest rank: the element at
/// `round((n - 1) q)`. The median of an even count is the upper of the two middle values.
/// NaN for no values.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted[i]
}

/// Sorts `values` in place (NaN last) and returns them, for [`quantile_sorted`].
pub fn sort(values: &mut [f64]) -> &[f64] {
    values.sort_by(f64::total_cmp);
    values
}

/// The median of `values` (any order; NaN for none).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    quantile_sorted(sort(&mut v), 0.5)
}

/// What a latency or timing report quotes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub n: usize,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
}

impl Summary {
    /// Of `values` in any order (all NaN for none).
    pub fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        let s = sort(&mut v);
        Self {
            n: s.len(),
            p50: quantile_sorted(s, 0.5),
            p90: quantile_sorted(s, 0.9),
            p99: quantile_sorted(s, 0.99),
            max: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(median(&[5.0, 1.0, 3.0]), 3.0);
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Summary::of(&v);
        assert_eq!(
            (s.n, s.p50, s.p90, s.p99, s.max),
            (100, 51.0, 90.0, 99.0, 100.0)
        );
        assert_eq!(quantile_sorted(&v, 0.0), 1.0);
        assert_eq!(quantile_sorted(&v, 1.0), 100.0);
    }
}
