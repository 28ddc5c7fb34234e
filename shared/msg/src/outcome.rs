//! The end of a recognition task, request-response on `gdgr/<prefix>/outcome`: the recognizer
//! sends a [`TaskOutcome`], the store owner answers with an [`OutcomeAck`] once it is durable.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::codes::AckStatus;
use crate::error::{Problem, ValidationError};
use crate::{MAX_GOALS, Validate};

/// Result of one recognition task.
///
/// Layout (56 bytes, align 8): `task_id` 0, `n_observations` 8, `adaptation_micros` 16,
/// `recognition_micros` 24, `wall_micros` 32, `n_goals` 40, `recognised_goal` 44,
/// `true_goal` 48, `confidence` 52.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.TaskOutcome.v1")]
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
    /// The recognised goal index, `< n_goals`.
    pub recognised_goal: u32,
    /// The true goal index if known (evaluation runs), -1 otherwise.
    pub true_goal: i32,
    /// Posterior probability of the recognised goal, in [0, 1].
    pub confidence: f32,
}

const OUTCOME: Check = Check("TaskOutcome");

/// Timings of a [`TaskOutcome`], in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutcomeTimings {
    pub adaptation_micros: u64,
    pub recognition_micros: u64,
    pub wall_micros: u64,
}

impl TaskOutcome {
    pub fn new(
        task_id: u64,
        n_goals: u32,
        recognised_goal: u32,
        true_goal: Option<u32>,
        confidence: f32,
        n_observations: u64,
        timings: OutcomeTimings,
    ) -> Result<Self, ValidationError> {
        let o = Self {
            task_id,
            n_observations,
            adaptation_micros: timings.adaptation_micros,
            recognition_micros: timings.recognition_micros,
            wall_micros: timings.wall_micros,
            n_goals,
            recognised_goal,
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
        self.true_goal().map(|g| g == self.recognised_goal)
    }
}

impl Validate for TaskOutcome {
    fn validate(&self) -> Result<(), ValidationError> {
        OUTCOME.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let last = self.n_goals as u64 - 1;
        OUTCOME.count("recognised_goal", self.recognised_goal as u64, 0, last)?;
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
        OUTCOME.range("confidence", None, self.confidence, 0.0, 1.0)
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
        let o = TaskOutcome::new(1, 4, 2, Some(2), 0.8, 100, t).unwrap();
        assert_eq!(o.is_correct(), Some(true));
        let o = TaskOutcome::new(1, 4, 2, None, 0.8, 100, t).unwrap();
        assert_eq!((o.true_goal, o.is_correct()), (-1, None));
        assert_eq!(
            TaskOutcome::new(1, 4, 4, None, 0.8, 100, t)
                .unwrap_err()
                .field,
            "recognised_goal"
        );
        assert_eq!(
            TaskOutcome::new(1, 4, 1, Some(4), 0.8, 100, t)
                .unwrap_err()
                .field,
            "true_goal"
        );
        assert_eq!(
            TaskOutcome::new(1, 0, 0, None, 0.8, 100, t)
                .unwrap_err()
                .field,
            "n_goals"
        );
        assert_eq!(
            TaskOutcome::new(1, 4, 0, None, f32::NAN, 100, t)
                .unwrap_err()
                .field,
            "confidence"
        );
        let mut bad = o;
        bad.true_goal = -7;
        assert_eq!(bad.validate().unwrap_err().field, "true_goal");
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
