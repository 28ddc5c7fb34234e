//! The end of a recognition task, request-response on `gdgr/<prefix>/outcome`: the recognizer
//! sends a [`TaskOutcome`], the store owner answers with an [`OutcomeAck`] once it is durable.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::codes::AckStatus;
use crate::error::{Problem, ValidationError};
use crate::{MAX_GOALS, Validate};

/// Result of one recognition task.
///
/// Layout (200 bytes, align 8): `task_id` 0, `n_observations` 8, `adaptation_micros` 16,
/// `recognition_micros` 24, `wall_micros` 32, `n_goals` 40, `recognized_goal` 44,
/// `true_goal` 48, `confidence` 52, `settled_after` 56, `n_rejected` 64, `final_posterior`
/// 72..200.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.TaskOutcome.v2")]
pub struct TaskOutcome {
    pub task_id: u64,
    /// Observations the recognizer consumed.
    pub n_observations: u64,
    /// Time waiting for the adaptation worker (request to reply).
    pub adaptation_micros: u64,
    /// Time spent computing posteriors.
    pub recognition_micros: u64,
    /// Wall time from the task's arrival to this outcome.
    pub wall_micros: u64,
    pub n_goals: u32,
    /// The recognized goal index, `< n_goals`.
    pub recognized_goal: u32,
    /// The true goal index if known (evaluation runs), -1 otherwise.
    pub true_goal: i32,
    /// Posterior probability of the recognized goal, in [0, 1].
    pub confidence: f32,
    /// Observations consumed before the argmax settled on `recognized_goal` for good (the
    /// posterior's summary over time: `settled_after / n_observations` is the fraction of the
    /// trace needed). `<= n_observations`.
    pub settled_after: u64,
    /// Observations the recognizer skipped as malformed, non-finite or outside the map.
    pub n_rejected: u64,
    /// The final posterior; entries at `n_goals..` are zero.
    pub final_posterior: [f32; MAX_GOALS],
}

const OUTCOME: Check = Check("TaskOutcome");

/// Timings of a [`TaskOutcome`], in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutcomeTimings {
    pub adaptation_micros: u64,
    pub recognition_micros: u64,
    pub wall_micros: u64,
}

/// What the recognizer counted over one trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutcomeCounts {
    pub n_observations: u64,
    pub settled_after: u64,
    pub n_rejected: u64,
}

impl TaskOutcome {
    /// A validated outcome; the recognized goal is the argmax of `final_posterior` (first on
    /// ties) and the confidence its probability.
    pub fn new(
        task_id: u64,
        final_posterior: &[f32],
        true_goal: Option<u32>,
        counts: OutcomeCounts,
        timings: OutcomeTimings,
    ) -> Result<Self, ValidationError> {
        OUTCOME.count("n_goals", final_posterior.len() as u64, 1, MAX_GOALS as u64)?;
        let mut recognized_goal = 0;
        for (i, &p) in final_posterior.iter().enumerate() {
            OUTCOME.range("final_posterior", Some(i), p, 0.0, 1.0)?;
            if p > final_posterior[recognized_goal] {
                recognized_goal = i;
            }
        }
        let mut posterior = [0.0; MAX_GOALS];
        posterior[..final_posterior.len()].copy_from_slice(final_posterior);
        let n_goals = final_posterior.len() as u32;
        let confidence = final_posterior[recognized_goal];
        let recognized_goal = recognized_goal as u32;
        let n_observations = counts.n_observations;
        let o = Self {
            settled_after: counts.settled_after,
            n_rejected: counts.n_rejected,
            final_posterior: posterior,
            task_id,
            n_observations,
            adaptation_micros: timings.adaptation_micros,
            recognition_micros: timings.recognition_micros,
            wall_micros: timings.wall_micros,
            n_goals,
            recognized_goal,
            true_goal: true_goal.map_or(-1, |g| g.min(i32::MAX as u32) as i32),
            confidence,
        };
        o.validate()?;
        Ok(o)
    }

    pub fn true_goal(&self) -> Option<u32> {
        (self.true_goal >= 0).then_some(self.true_goal as u32)
    }

    pub fn is_correct(&self) -> Option<bool> {
        self.true_goal().map(|g| g == self.recognized_goal)
    }

    pub fn final_posterior(&self) -> &[f32] {
        &self.final_posterior[..(self.n_goals as usize).min(MAX_GOALS)]
    }
}

impl Validate for TaskOutcome {
    fn validate(&self) -> Result<(), ValidationError> {
        OUTCOME.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let last = self.n_goals as u64 - 1;
        OUTCOME.count("recognized_goal", self.recognized_goal as u64, 0, last)?;
        if self.true_goal < -1 || self.true_goal as i64 > last as i64 {
            return Err(OUTCOME.err(
                "true_goal",
                None,
                Problem::OutOfRange {
                    value: self.true_goal as f64,
                    min: -1.0,
                    max: last as f64,
                },
            ));
        }
        OUTCOME.range("confidence", None, self.confidence, 0.0, 1.0)?;
        OUTCOME.count("settled_after", self.settled_after, 0, self.n_observations)?;
        let n = self.n_goals as usize;
        for (i, &p) in self.final_posterior[..n].iter().enumerate() {
            OUTCOME.range("final_posterior", Some(i), p, 0.0, 1.0)?;
        }
        OUTCOME.zero_tail("final_posterior", &self.final_posterior[n..], n)
    }
}

/// The store owner's answer to a [`TaskOutcome`].
///
/// Layout (16 bytes, align 8): `task_id` 0, `status` 8, `reserved` 9..16.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.OutcomeAck.v1")]
pub struct OutcomeAck {
    pub task_id: u64,
    /// An [`AckStatus`] code.
    pub status: u8,
    pub reserved: [u8; 7],
}

const ACK: Check = Check("OutcomeAck");

impl OutcomeAck {
    pub fn new(task_id: u64, status: AckStatus) -> Self {
        Self {
            task_id,
            status: status.code(),
            reserved: [0; 7],
        }
    }

    pub fn status(&self) -> Result<AckStatus, ValidationError> {
        ACK.code("status", self.status)
    }
}

impl Validate for OutcomeAck {
    fn validate(&self) -> Result<(), ValidationError> {
        self.status()?;
        ACK.zero_bytes("reserved", &self.reserved)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_validation() {
        let t = OutcomeTimings {
            adaptation_micros: 1,
            recognition_micros: 2,
            wall_micros: 3,
        };
        let c = OutcomeCounts {
            n_observations: 100,
            settled_after: 40,
            n_rejected: 1,
        };
        let post = [0.1, 0.05, 0.8, 0.05];
        let o = TaskOutcome::new(1, &post, Some(2), c, t).unwrap();
        assert_eq!((o.recognized_goal, o.confidence), (2, 0.8));
        assert_eq!(o.is_correct(), Some(true));
        assert_eq!(o.final_posterior(), &post);
        let o = TaskOutcome::new(1, &post, None, c, t).unwrap();
        assert_eq!((o.true_goal, o.is_correct()), (-1, None));
        let field = |r: Result<TaskOutcome, ValidationError>| r.unwrap_err().field;
        assert_eq!(
            field(TaskOutcome::new(1, &post, Some(4), c, t)),
            "true_goal"
        );
        assert_eq!(field(TaskOutcome::new(1, &[], None, c, t)), "n_goals");
        assert_eq!(
            field(TaskOutcome::new(1, &[0.5, f32::NAN], None, c, t)),
            "final_posterior"
        );
        let late = OutcomeCounts {
            settled_after: 101,
            ..c
        };
        assert_eq!(
            field(TaskOutcome::new(1, &post, None, late, t)),
            "settled_after"
        );
        let mut bad = o;
        bad.true_goal = -7;
        assert_eq!(bad.validate().unwrap_err().field, "true_goal");
        let mut bad = o;
        bad.recognized_goal = 4;
        assert_eq!(bad.validate().unwrap_err().field, "recognized_goal");
        let mut bad = o;
        bad.final_posterior[5] = 0.5;
        assert_eq!(bad.validate().unwrap_err().field, "final_posterior");
    }

    #[test]
    fn ack_validation() {
        let a = OutcomeAck::new(3, AckStatus::Stored);
        a.validate().unwrap();
        assert_eq!(a.status(), Ok(AckStatus::Stored));
        assert_eq!(
            OutcomeAck::default().validate().unwrap_err().field,
            "status"
        );
    }
}
