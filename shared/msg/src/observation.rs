//! The live observation feed: one [`FeedObservation`] per observed step of a trace.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::error::ValidationError;
use crate::{ACT_DIM, OBS_DIM, Validate};

/// One observed step of the trace of task `task_id`, on `gdgr/<prefix>/feed/<task id>`.
///
/// Layout (48 bytes, align 8): `task_id` 0, `step` 8, `state` 16, `action` 32, `has_action` 40,
/// `flags` 41, `reserved` 42..44, `seq` 44..48 (v2; v1 had `reserved` 42..48).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.FeedObservation.v2")]
pub struct FeedObservation {
    pub task_id: u64,
    /// Step index in the trace; increasing, gaps allowed (partial observability).
    pub step: u64,
    /// `[x, y, vx, vy]`.
    pub state: [f32; OBS_DIM],
    /// `[ax, ay]`; zero when `has_action == 0`.
    pub action: [f32; ACT_DIM],
    /// 1 if `action` was observed, 0 otherwise.
    pub has_action: u8,
    /// Bit set of [`FeedObservation::END_OF_TRACE`] and [`FeedObservation::ABORTED`].
    pub flags: u8,
    pub reserved: [u8; 2],
    /// The producer's sequence number of this sample on the feed: 1, 2, 3, ... with no gaps
    /// (unlike `step`, which skips unobserved steps), so a receiver counts samples lost in
    /// transit as the gaps ([`FeedObservation::lost_before`]). 0: the producer does not number
    /// its samples (nothing can be counted).
    pub seq: u32,
}

const CHECK: Check = Check("FeedObservation");

impl FeedObservation {
    /// This is the last observation of the trace.
    pub const END_OF_TRACE: u8 = 1;
    /// The producer gave up on this trace (implies end of trace); the recognizer may discard it.
    pub const ABORTED: u8 = 2;
    const KNOWN_FLAGS: u8 = Self::END_OF_TRACE | Self::ABORTED;

    /// A validated observation; `flags` is a bit set of the associated constants.
    pub fn new(
        task_id: u64,
        step: u64,
        state: [f32; OBS_DIM],
        action: Option<[f32; ACT_DIM]>,
        flags: u8,
    ) -> Result<Self, ValidationError> {
        let value = Self {
            task_id,
            step,
            state,
            action: action.unwrap_or_default(),
            has_action: action.is_some() as u8,
            flags,
            reserved: [0; 2],
            seq: 0,
        };
        value.validate()?;
        Ok(value)
    }

    pub fn action(&self) -> Option<[f32; ACT_DIM]> {
        (self.has_action == 1).then_some(self.action)
    }

    pub fn is_end_of_trace(&self) -> bool {
        self.flags & (Self::END_OF_TRACE | Self::ABORTED) != 0
    }

    pub fn is_aborted(&self) -> bool {
        self.flags & Self::ABORTED != 0
    }

    /// This observation numbered `seq` (see [`FeedObservation::seq`]).
    pub fn with_seq(mut self, seq: u32) -> Self {
        self.seq = seq;
        self
    }

    /// Samples lost between the previous sample received (sequence number `last`, 0 for none)
    /// and this one: the gap in the numbering. 0 when either is unnumbered, or when the
    /// numbering went backwards (a new producer, which starts again at 1).
    pub fn lost_before(&self, last: u32) -> u64 {
        if self.seq == 0 || self.seq <= last {
            return 0;
        }
        u64::from(self.seq - last - 1)
    }
}

impl Validate for FeedObservation {
    fn validate(&self) -> Result<(), ValidationError> {
        CHECK.all_finite("state", &self.state)?;
        CHECK.flag("has_action", None, self.has_action)?;
        CHECK.all_finite("action", &self.action)?;
        if self.has_action == 0 {
            CHECK.zero_tail("action", &self.action, 0)?;
        }
        CHECK.bits("flags", self.flags as u64, Self::KNOWN_FLAGS as u64)?;
        CHECK.zero_bytes("reserved", &self.reserved)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Problem;

    #[test]
    fn valid_observation() {
        let o = FeedObservation::new(7, 3, [1.0, 2.0, 0.1, -0.1], Some([0.5, -0.5]), 0).unwrap();
        assert_eq!(o.action(), Some([0.5, -0.5]));
        assert!(!o.is_end_of_trace());
        let last = FeedObservation::new(
            7,
            9,
            [1.0, 2.0, 0.0, 0.0],
            None,
            FeedObservation::END_OF_TRACE,
        )
        .unwrap();
        assert!(last.is_end_of_trace());
        assert_eq!(last.action(), None);
    }

    #[test]
    fn invalid_observation_names_the_field() {
        let e = FeedObservation::new(7, 3, [1.0, f32::NAN, 0.0, 0.0], None, 0).unwrap_err();
        assert_eq!(
            (e.message, e.field, e.index),
            ("FeedObservation", "state", Some(1))
        );
        assert_eq!(e.problem, Problem::NotFinite);
        assert_eq!(e.to_string(), "FeedObservation.state[1]: not finite");

        let e = FeedObservation::new(7, 3, [0.0; 4], Some([f32::INFINITY, 0.0]), 0).unwrap_err();
        assert_eq!(e.field, "action");
        let e = FeedObservation::new(7, 3, [0.0; 4], None, 0x80).unwrap_err();
        assert_eq!(e.field, "flags");

        let mut o = FeedObservation::new(7, 3, [0.0; 4], None, 0).unwrap();
        o.has_action = 2;
        assert_eq!(o.validate().unwrap_err().field, "has_action");
        o.has_action = 0;
        o.action = [1.0, 0.0];
        assert_eq!(o.validate().unwrap_err().field, "action");
        o.action = [0.0; 2];
        o.reserved[1] = 1;
        assert_eq!(o.validate().unwrap_err().field, "reserved");
        o.reserved[1] = 0;
        // any sequence number is valid: it is counted, not checked
        o.seq = u32::MAX;
        assert!(o.validate().is_ok());
    }

    #[test]
    fn sequence_gaps_count_lost_samples() {
        let o = |seq| {
            FeedObservation::new(7, 100, [0.0; 4], None, 0)
                .unwrap()
                .with_seq(seq)
        };
        assert_eq!(o(1).lost_before(0), 0);
        assert_eq!(o(2).lost_before(1), 0);
        assert_eq!(o(5).lost_before(2), 2);
        assert_eq!(o(1).lost_before(0), 0);
        // unnumbered producer, or a new producer starting again
        assert_eq!(o(0).lost_before(9), 0);
        assert_eq!(o(1).lost_before(9), 0);
        assert_eq!(o(3).lost_before(0), 2);
    }
}
