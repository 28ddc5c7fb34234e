//! What `gdgr status` shows.
//!
//! * `gdgr/<prefix>/status`: the supervisor's view of its children, [`SupervisorStatus`],
//!   published on every change and every second (latest wins, history 1).
//! * `gdgr/<prefix>/store-summary`: the store owner's counts, [`StoreSummary`], published
//!   after every write and every few seconds (latest wins, history 1).

use iceoryx2::prelude::*;

use crate::Validate;
use crate::check::Check;
use crate::codes::{Health, ProcessKind, ProcessState};
use crate::error::ValidationError;

/// Most children one supervisor reports.
pub const MAX_CHILDREN: usize = 16;

/// One child process as the supervisor sees it.
///
/// Layout (40 bytes, align 8): `uptime_millis` 0, `last_beat_age_millis` 8, `pid` 16,
/// `instance` 20, `restarts` 24, `last_exit_code` 28, `kind` 32, `state` 33, `health` 34,
/// `reserved` 35..40.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.ChildStatus.v1")]
pub struct ChildStatus {
    /// Since the current incarnation started (0 when not running).
    pub uptime_millis: u64,
    /// Since its last heartbeat; `u64::MAX` if it never beat.
    pub last_beat_age_millis: u64,
    /// OS process id of the current incarnation (0 when not running).
    pub pid: u32,
    pub instance: u32,
    /// Restarts so far (crashes, hangs).
    pub restarts: u32,
    /// Exit code of the previous incarnation; -1 none yet, -2 killed by a signal.
    pub last_exit_code: i32,
    /// A [`ProcessKind`] code.
    pub kind: u8,
    /// The [`ProcessState`] code of its last heartbeat (0 before the first).
    pub state: u8,
    /// A [`Health`] code.
    pub health: u8,
    pub reserved: [u8; 5],
}

const CHILD: Check = Check("ChildStatus");

impl ChildStatus {
    pub fn kind(&self) -> Result<ProcessKind, ValidationError> {
        CHILD.code("kind", self.kind)
    }

    /// `None` before the first heartbeat.
    pub fn state(&self) -> Result<Option<ProcessState>, ValidationError> {
        if self.state == 0 {
            Ok(None)
        } else {
            CHILD.code("state", self.state).map(Some)
        }
    }

    pub fn health(&self) -> Result<Health, ValidationError> {
        CHILD.code("health", self.health)
    }
}

impl Validate for ChildStatus {
    fn validate(&self) -> Result<(), ValidationError> {
        self.kind()?;
        self.state()?;
        self.health()?;
        CHILD.zero_bytes("reserved", &self.reserved)
    }
}

/// The supervisor's children.
///
/// Layout (664 bytes, align 8): `timestamp_micros` 0, `started_micros` 8, `pid` 16,
/// `n_children` 20, `children` 24..664.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.SupervisorStatus.v1")]
pub struct SupervisorStatus {
    pub timestamp_micros: u64,
    /// When the supervisor started, microseconds since the Unix epoch.
    pub started_micros: u64,
    /// The supervisor's own pid.
    pub pid: u32,
    pub n_children: u32,
    pub children: [ChildStatus; MAX_CHILDREN],
}

const STATUS: Check = Check("SupervisorStatus");

impl SupervisorStatus {
    pub fn new(
        timestamp_micros: u64,
        started_micros: u64,
        pid: u32,
        children: &[ChildStatus],
    ) -> Result<Self, ValidationError> {
        STATUS.count("n_children", children.len() as u64, 0, MAX_CHILDREN as u64)?;
        let mut s = Self {
            timestamp_micros,
            started_micros,
            pid,
            n_children: children.len() as u32,
            ..Self::default()
        };
        s.children[..children.len()].copy_from_slice(children);
        s.validate()?;
        Ok(s)
    }

    pub fn children(&self) -> &[ChildStatus] {
        &self.children[..(self.n_children as usize).min(MAX_CHILDREN)]
    }
}

impl Validate for SupervisorStatus {
    fn validate(&self) -> Result<(), ValidationError> {
        STATUS.count("n_children", self.n_children as u64, 0, MAX_CHILDREN as u64)?;
        let n = self.n_children as usize;
        for (i, c) in self.children[..n].iter().enumerate() {
            c.validate().map_err(|e| ValidationError {
                index: Some(i),
                ..e
            })?;
        }
        STATUS.zero_tail("children", &self.children[n..], n)
    }
}

/// What the information-state store holds.
///
/// Layout (80 bytes, align 8): `timestamp_micros` 0, `domains` 8, `gc_policies` 16,
/// `goal_evals` 24, `goal_policies` 32, `tasks` 40, `experiences` 48, `latest_gc_version` 56,
/// `size_bytes` 64, `schema_version` 72, `reserved` 76.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.StoreSummary.v1")]
pub struct StoreSummary {
    pub timestamp_micros: u64,
    pub domains: u64,
    pub gc_policies: u64,
    pub goal_evals: u64,
    pub goal_policies: u64,
    pub tasks: u64,
    pub experiences: u64,
    /// 0 if the store holds no GC policy.
    pub latest_gc_version: u64,
    /// sled's on-disk size.
    pub size_bytes: u64,
    pub schema_version: u32,
    pub reserved: u32,
}

impl Validate for StoreSummary {
    fn validate(&self) -> Result<(), ValidationError> {
        Check("StoreSummary").equal("reserved", 0, self.reserved as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_validation() {
        let child = ChildStatus {
            pid: 42,
            kind: ProcessKind::Adapter.code(),
            health: Health::Up.code(),
            last_exit_code: -1,
            ..ChildStatus::default()
        };
        let s = SupervisorStatus::new(1, 1, 7, &[child, child]).unwrap();
        assert_eq!(s.children().len(), 2);
        assert_eq!(child.state(), Ok(None));
        let mut bad = s;
        bad.children[1].health = 0;
        let e = bad.validate().unwrap_err();
        assert_eq!((e.field, e.index), ("health", Some(1)));
        let mut bad = s;
        bad.children[3] = child;
        assert_eq!(bad.validate().unwrap_err().field, "children");
        assert!(SupervisorStatus::new(1, 1, 7, &[child; MAX_CHILDREN + 1]).is_err());
    }
}
