//! When the supervisor restarts a failed child (the deployment's `[restart]` table): exponential
//! backoff and a restart limit within a window.
//!
//! Every failure (an unexpected exit, a failed spawn, a kill for silence) is remembered for
//! `window`. With `n` remembered failures before this one, the restart waits
//! `min(max, initial * multiplier^n)`; once `limit` failures lie within the window the child is
//! given up on. Forgetting old failures is also what resets the delay after a quiet spell.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq)]
pub struct RestartPolicy {
    pub initial: Duration,
    pub max: Duration,
    pub multiplier: f64,
    pub limit: u32,
    pub window: Duration,
}

/// What to do after a failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Restart after this delay.
    Restart(Duration),
    /// `limit` failures within the window: stop restarting.
    GiveUp { failures: u32 },
}

/// The failures of one child within the window.
#[derive(Debug, Clone, Default)]
pub struct FailureHistory {
    times: VecDeque<Instant>,
}

impl FailureHistory {
    /// Failures remembered at `now`.
    pub fn recent(&mut self, window: Duration, now: Instant) -> u32 {
        while self
            .times
            .front()
            .is_some_and(|t| now.saturating_duration_since(*t) > window)
        {
            self.times.pop_front();
        }
        self.times.len() as u32
    }
}

impl RestartPolicy {
    /// `(field, why)` of the first bad value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.multiplier.is_finite() && self.multiplier >= 1.0) {
            return Err((
                "backoff_multiplier",
                format!("{} must be a number of at least 1", self.multiplier),
            ));
        }
        if self.max < self.initial {
            return Err((
                "backoff_max_ms",
                "must be at least backoff_initial_ms".into(),
            ));
        }
        if self.limit == 0 {
            return Err(("limit", "must be at least 1".into()));
        }
        if self.window.is_zero() {
            return Err(("window_secs", "must be at least 1".into()));
        }
        Ok(())
    }

    /// The delay after `n` earlier failures within the window.
    pub fn delay(&self, n: u32) -> Duration {
        let f = self.multiplier.powi(n.min(1000) as i32);
        let secs = self.initial.as_secs_f64() * f;
        if !secs.is_finite() || secs >= self.max.as_secs_f64() {
            self.max
        } else {
            Duration::from_secs_f64(secs)
        }
    }

    /// Records a failure at `now` and decides.
    pub fn on_failure(&self, history: &mut FailureHistory, now: Instant) -> Decision {
        let n = history.recent(self.window, now);
        history.times.push_back(now);
        if n + 1 >= self.limit {
            Decision::GiveUp { failures: n + 1 }
        } else {
            Decision::Restart(self.delay(n))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> RestartPolicy {
        RestartPolicy {
            initial: Duration::from_millis(100),
            max: Duration::from_millis(1000),
            multiplier: 3.0,
            limit: 6,
            window: Duration::from_secs(10),
        }
    }

    #[test]
    fn backoff_grows_to_the_cap_then_gives_up() {
        let p = policy();
        let mut h = FailureHistory::default();
        let t0 = Instant::now();
        let got: Vec<Decision> = (0..6)
            .map(|i| p.on_failure(&mut h, t0 + Duration::from_millis(i)))
            .collect();
        let ms = |m| Decision::Restart(Duration::from_millis(m));
        assert_eq!(got[..5], [ms(100), ms(300), ms(900), ms(1000), ms(1000)]);
        assert_eq!(got[5], Decision::GiveUp { failures: 6 });
    }

    #[test]
    fn old_failures_are_forgotten_and_the_delay_resets() {
        let p = policy();
        let mut h = FailureHistory::default();
        let t0 = Instant::now();
        for i in 0..4 {
            p.on_failure(&mut h, t0 + Duration::from_secs(i));
        }
        // 4 failures at t0..t0+3 s; at t0+12.5 s the first three are older than the 10 s window.
        assert_eq!(
            p.on_failure(&mut h, t0 + Duration::from_millis(12_500)),
            Decision::Restart(Duration::from_millis(300))
        );
        assert_eq!(
            p.on_failure(&mut h, t0 + Duration::from_secs(30)),
            Decision::Restart(Duration::from_millis(100))
        );
    }

    #[test]
    fn a_limit_of_one_never_restarts_and_huge_exponents_stay_capped() {
        let mut p = policy();
        assert_eq!(p.delay(u32::MAX), p.max);
        p.multiplier = 1.0;
        assert_eq!(p.delay(50), p.initial);
        p.limit = 1;
        let mut h = FailureHistory::default();
        assert_eq!(
            p.on_failure(&mut h, Instant::now()),
            Decision::GiveUp { failures: 1 }
        );
        p.multiplier = f64::NAN;
        assert_eq!(p.validate().unwrap_err().0, "backoff_multiplier");
    }
}
