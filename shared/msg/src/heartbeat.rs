//! Liveness: every process publishes a [`Heartbeat`] on `gdgr/<prefix>/heartbeat`.

use iceoryx2::prelude::*;

use crate::Validate;
use crate::check::Check;
use crate::codes::{ProcessKind, ProcessState};
use crate::error::ValidationError;

/// One beat of one process.
///
/// Layout (32 bytes, align 8): `seq` 0, `timestamp_micros` 8, `pid` 16, `instance` 20, `kind` 24,
/// `state` 25, `reserved` 26..32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.Heartbeat.v1")]
pub struct Heartbeat {
    /// Increases by one per beat of this process, from 0; a gap means lost beats.
    pub seq: u64,
    /// Sender's wall clock, microseconds since the Unix epoch.
    pub timestamp_micros: u64,
    /// OS process id of the sender.
    pub pid: u32,
    /// Index among processes of the same kind (rollout worker number; 0 for singletons).
    pub instance: u32,
    /// A [`ProcessKind`] code.
    pub kind: u8,
    /// A [`ProcessState`] code.
    pub state: u8,
    pub reserved: [u8; 6],
}

const CHECK: Check = Check("Heartbeat");

impl Heartbeat {
    pub fn new(
        kind: ProcessKind,
        instance: u32,
        pid: u32,
        seq: u64,
        timestamp_micros: u64,
        state: ProcessState,
    ) -> Result<Self, ValidationError> {
        let h = Self {
            seq,
            timestamp_micros,
            pid,
            instance,
            kind: kind.code(),
            state: state.code(),
            reserved: [0; 6],
        };
        h.validate()?;
        Ok(h)
    }

    pub fn kind(&self) -> Result<ProcessKind, ValidationError> {
        CHECK.code("kind", self.kind)
    }

    pub fn state(&self) -> Result<ProcessState, ValidationError> {
        CHECK.code("state", self.state)
    }
}

impl Validate for Heartbeat {
    fn validate(&self) -> Result<(), ValidationError> {
        self.kind()?;
        self.state()?;
        CHECK.count("pid", self.pid as u64, 1, u32::MAX as u64)?;
        CHECK.zero_bytes("reserved", &self.reserved)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_validation() {
        let h = Heartbeat::new(
            ProcessKind::Learner,
            0,
            1234,
            5,
            1_700_000_000_000_000,
            ProcessState::Busy,
        )
        .unwrap();
        assert_eq!(h.kind(), Ok(ProcessKind::Learner));
        assert_eq!(h.state(), Ok(ProcessState::Busy));
        assert_eq!(
            Heartbeat::new(ProcessKind::Learner, 0, 0, 5, 1, ProcessState::Busy)
                .unwrap_err()
                .field,
            "pid"
        );
        let mut bad = h;
        bad.kind = 99;
        assert_eq!(bad.validate().unwrap_err().field, "kind");
        assert_eq!(Heartbeat::default().validate().unwrap_err().field, "kind");
    }
}
