//! When the recognizer made up its mind: the one definition of "settled" in the system.
//!
//! The argmax *settled* on a goal after `k` observations when the `k`-th observation put that
//! goal on top and it stayed there until the last observation seen so far. `k / n` is the
//! fraction of the observations needed. The recognizer service reports it for the recognized
//! goal (gdgr-msg's `TaskOutcome::settled_after`, computed in gdgr-live), evaluations for the
//! true goal (gdgr-recognize's `StableFrom`), and the lifelong job's report as the fraction of
//! the trace needed to settle on the truth.

/// A running record of the argmax after each observation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Settling {
    n: usize,
    since: usize,
    argmax: Option<usize>,
}

impl Settling {
    /// The record of a whole sequence of argmaxes, one per observation.
    pub fn of(argmaxes: impl IntoIterator<Item = usize>) -> Self {
        let mut s = Self::default();
        for a in argmaxes {
            s.push(a);
        }
        s
    }

    /// The argmax after one more observation.
    pub fn push(&mut self, argmax: usize) {
        self.n += 1;
        if self.argmax != Some(argmax) {
            self.argmax = Some(argmax);
            self.since = self.n;
        }
    }

    /// Observations seen.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The argmax now.
    pub fn argmax(&self) -> Option<usize> {
        self.argmax
    }

    /// Observations consumed when the argmax settled on `goal` (1-based: counting the one that
    /// put it on top); `None` unless `goal` is the argmax now.
    pub fn settled_after(&self, goal: usize) -> Option<usize> {
        (self.argmax == Some(goal)).then_some(self.since)
    }

    /// `settled_after(goal) / len()`: the fraction of the observations needed; `None` unless
    /// `goal` is the argmax now.
    pub fn fraction(&self, goal: usize) -> Option<f64> {
        self.settled_after(goal).map(|k| k as f64 / self.n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settles_at_the_observation_that_put_the_goal_on_top_for_good() {
        let s = Settling::of([0, 1, 0, 1, 1]);
        assert_eq!(s.settled_after(1), Some(4));
        assert_eq!(s.fraction(1), Some(0.8));
        assert_eq!(s.settled_after(0), None, "0 is not on top at the end");
        let right_from_the_start = Settling::of([2, 2]);
        assert_eq!(right_from_the_start.settled_after(2), Some(1));
        assert_eq!(right_from_the_start.fraction(2), Some(0.5));
        let empty = Settling::default();
        assert!(empty.is_empty());
        assert_eq!(empty.settled_after(0), None);
        assert_eq!(empty.fraction(0), None);
    }

    #[test]
    fn pushing_one_by_one_equals_the_whole_sequence() {
        let seq = [3, 3, 1, 1, 3, 2, 2, 2];
        let mut s = Settling::default();
        for (i, &a) in seq.iter().enumerate() {
            s.push(a);
            assert_eq!(s, Settling::of(seq[..=i].iter().copied()));
        }
        assert_eq!(s.settled_after(2), Some(6));
    }
}
