//! When the recognizer polls instead of sleeping: adaptive waiting.
//!
//! After a wake-up that took observations the loop may poll the feeds for a window
//! ([`crate::ServeConfig::spin`]) before it sleeps on their events again. Polling pays only when
//! the next observation comes within the window: [`Arrivals`] keeps a running mean of the time
//! between passes that took observations (over every feed: the loop serves them all), and the
//! loop polls only while that mean is shorter than the window. A feed at 1 kHz with a 2 ms window
//! is polled (no wake-up per observation, one busy core while it runs); a feed at 100 Hz is
//! slept on (a wake-up per observation, no CPU between them); with no task, nothing is polled.

use std::time::{Duration, Instant};

/// Weight of the newest gap in the running mean (1/8: about the last 8 gaps count).
const WEIGHT: f64 = 1.0 / 8.0;
/// A gap counts at most this many windows: a pause (between tasks, a feed stalling) must not
/// keep the loop from polling for long once observations come quickly again.
const CLAMP_WINDOWS: u32 = 4;

/// The running mean of the time between passes that took observations.
#[derive(Debug, Clone)]
pub struct Arrivals {
    window: Duration,
    last: Option<Instant>,
    mean_secs: f64,
}

impl Arrivals {
    pub fn new(window: Duration) -> Self {
        Self {
            window,
            last: None,
            mean_secs: 0.0,
        }
    }

    /// A pass at `now` took observations.
    pub fn took(&mut self, now: Instant) {
        if let Some(last) = self.last {
            let gap = now
                .saturating_duration_since(last)
                .min(self.window * CLAMP_WINDOWS)
                .as_secs_f64();
            self.mean_secs += (gap - self.mean_secs) * WEIGHT;
        }
        self.last = Some(now);
    }

    /// Whether polling for the window is likely to catch the next observation: the mean gap is
    /// shorter than the window (never with a zero window).
    pub fn worth_polling(&self) -> bool {
        !self.window.is_zero() && self.mean_secs < self.window.as_secs_f64()
    }

    /// The running mean gap.
    pub fn mean_gap(&self) -> Duration {
        Duration::from_secs_f64(self.mean_secs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(a: &mut Arrivals, t0: Instant, gap: Duration, n: u32, from: u32) -> Instant {
        let mut t = t0;
        for k in 0..n {
            t = t0 + gap * (from + k);
            a.took(t);
        }
        t
    }

    #[test]
    fn fast_feeds_are_polled_slow_ones_slept_on() {
        let w = Duration::from_millis(2);
        let t0 = Instant::now();
        let mut fast = Arrivals::new(w);
        assert!(fast.worth_polling(), "no history: poll");
        feed(&mut fast, t0, Duration::from_millis(1), 50, 0);
        assert!(
            fast.worth_polling(),
            "1 kHz, 2 ms window: {:?}",
            fast.mean_gap()
        );
        let mut slow = Arrivals::new(w);
        feed(&mut slow, t0, Duration::from_millis(10), 50, 0);
        assert!(!slow.worth_polling(), "100 Hz: {:?}", slow.mean_gap());
        assert!(!Arrivals::new(Duration::ZERO).worth_polling());
    }

    #[test]
    fn a_pause_is_forgotten_after_a_few_quick_observations() {
        let w = Duration::from_millis(2);
        let t0 = Instant::now();
        let mut a = Arrivals::new(w);
        let t = feed(&mut a, t0, Duration::from_micros(50), 20, 0);
        assert!(a.worth_polling());
        // a pause of 30 s counts as 4 windows only: a few pauses in a row stop the polling
        let mut t = t;
        let mut pauses = 0;
        while a.worth_polling() {
            pauses += 1;
            t += Duration::from_secs(30);
            a.took(t);
        }
        assert!(pauses <= 4, "{pauses} pauses to stop polling");
        assert!(a.mean_gap() <= w * CLAMP_WINDOWS);
        // and a few quick observations start it again
        let mut n = 0;
        while !a.worth_polling() {
            n += 1;
            a.took(t + Duration::from_micros(50) * n);
        }
        assert!(n <= 12, "{n} observations to poll again");
    }
}
