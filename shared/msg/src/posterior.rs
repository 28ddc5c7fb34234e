//! The recognizer's belief over the candidate goals, on `gdgr/<prefix>/posterior/<task id>`.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::error::{Problem, ValidationError};
use crate::{MAX_GOALS, Validate};

/// How far the probabilities may sum from 1.
pub const POSTERIOR_SUM_TOLERANCE: f32 = 1e-3;

/// Posterior over the goals of task `task_id` after observation `step`.
///
/// Layout (160 bytes, align 8): `task_id` 0, `step` 8, `n_goals` 16, `argmax` 20, `entropy` 24,
/// `flags` 28, `probabilities` 32..160. Entries at `n_goals..` are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.Posterior.v2")]
pub struct Posterior {
    pub task_id: u64,
    /// The step index of the last observation taken into account.
    pub step: u64,
    pub n_goals: u32,
    /// Index of the most probable goal (the first one on ties).
    pub argmax: u32,
    /// Shannon entropy in nats, in [0, ln n_goals].
    pub entropy: f32,
    /// Bit set of [`Posterior::FINAL`].
    pub flags: u32,
    pub probabilities: [f32; MAX_GOALS],
}

const CHECK: Check = Check("Posterior");

impl Posterior {
    /// The task's trace ended: this is the belief the recognizer reports as its outcome.
    pub const FINAL: u32 = 1;

    /// This posterior with `flags` set (a bit set of the associated constants).
    pub fn with_flags(mut self, flags: u32) -> Result<Self, ValidationError> {
        self.flags = flags;
        self.validate()?;
        Ok(self)
    }

    pub fn is_final(&self) -> bool {
        self.flags & Self::FINAL != 0
    }

    /// A validated posterior; `argmax` and `entropy` are computed from `probabilities`.
    pub fn new(task_id: u64, step: u64, probabilities: &[f32]) -> Result<Self, ValidationError> {
        CHECK.count("n_goals", probabilities.len() as u64, 1, MAX_GOALS as u64)?;
        for (i, &p) in probabilities.iter().enumerate() {
            CHECK.range("probabilities", Some(i), p, 0.0, 1.0)?;
        }
        let mut argmax = 0;
        for (i, &p) in probabilities.iter().enumerate() {
            if p > probabilities[argmax] {
                argmax = i;
            }
        }
        let entropy = probabilities
            .iter()
            .filter(|&&p| p > 0.0)
            .map(|&p| -(p as f64) * (p as f64).ln())
            .sum::<f64>()
            .max(0.0) as f32;
        let mut post = Self {
            task_id,
            step,
            n_goals: probabilities.len() as u32,
            argmax: argmax as u32,
            entropy,
            ..Self::default()
        };
        post.probabilities[..probabilities.len()].copy_from_slice(probabilities);
        post.validate()?;
        Ok(post)
    }

    pub fn probabilities(&self) -> &[f32] {
        &self.probabilities[..(self.n_goals as usize).min(MAX_GOALS)]
    }
}

impl Validate for Posterior {
    fn validate(&self) -> Result<(), ValidationError> {
        CHECK.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let n = self.n_goals as usize;
        let probs = &self.probabilities[..n];
        for (i, &p) in probs.iter().enumerate() {
            CHECK.range("probabilities", Some(i), p, 0.0, 1.0)?;
        }
        let sum: f64 = probs.iter().map(|&p| p as f64).sum();
        if (sum - 1.0).abs() > POSTERIOR_SUM_TOLERANCE as f64 {
            return Err(CHECK.err(
                "probabilities",
                None,
                Problem::OutOfRange {
                    value: sum,
                    min: 1.0 - POSTERIOR_SUM_TOLERANCE as f64,
                    max: 1.0 + POSTERIOR_SUM_TOLERANCE as f64,
                },
            ));
        }
        CHECK.zero_tail("probabilities", &self.probabilities[n..], n)?;
        CHECK.count("argmax", self.argmax as u64, 0, n as u64 - 1)?;
        let max = probs.iter().copied().fold(0.0f32, f32::max);
        CHECK.range(
            "probabilities",
            Some(self.argmax as usize),
            probs[self.argmax as usize],
            max,
            max,
        )?;
        CHECK.range(
            "entropy",
            None,
            self.entropy,
            0.0,
            (n as f32).ln() + POSTERIOR_SUM_TOLERANCE,
        )?;
        CHECK.bits("flags", self.flags as u64, Self::FINAL as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn posterior_computes_argmax_and_entropy() {
        let p = Posterior::new(1, 10, &[0.25, 0.5, 0.25]).unwrap();
        assert_eq!(p.argmax, 1);
        let h = -(0.25f32.ln() * 0.5 + 0.5 * 0.5f32.ln());
        assert!((p.entropy - h).abs() < 1e-6);
        let u = Posterior::new(1, 10, &[0.25; 4]).unwrap();
        assert_eq!(u.argmax, 0);
        assert!((u.entropy - 4f32.ln()).abs() < 1e-6);
        let sure = Posterior::new(1, 10, &[0.0, 1.0]).unwrap();
        assert_eq!((sure.argmax, sure.entropy), (1, 0.0));
    }

    #[test]
    fn posterior_validation() {
        assert_eq!(
            Posterior::new(1, 1, &[0.5, 0.4]).unwrap_err().field,
            "probabilities"
        );
        let e = Posterior::new(1, 1, &[0.5, f32::NAN]).unwrap_err();
        assert_eq!(
            (e.field, e.index, e.problem),
            ("probabilities", Some(1), Problem::NotFinite)
        );
        assert_eq!(Posterior::new(1, 1, &[]).unwrap_err().field, "n_goals");
        let mut p = Posterior::new(1, 1, &[0.25, 0.75]).unwrap();
        p.argmax = 0;
        assert_eq!(p.validate().unwrap_err().index, Some(0));
        p.argmax = 2;
        assert_eq!(p.validate().unwrap_err().field, "argmax");
        p.argmax = 1;
        p.entropy = 5.0;
        assert_eq!(p.validate().unwrap_err().field, "entropy");
        p.entropy = 0.5;
        p.probabilities[5] = 0.1;
        assert_eq!(p.validate().unwrap_err().index, Some(5));
    }
}
