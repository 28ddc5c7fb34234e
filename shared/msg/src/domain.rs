//! A new domain's GC-RL training, handed from the store owner (the adapter) to the learner, and
//! the progress of every domain being adapted.
//!
//! * `gdgr/<prefix>/domain-train`: request-response [`DomainTrainRequest`] ->
//!   [`DomainTrainStatus`]. The adapter writes a job folder (the job's settings, the map, the
//!   warm-start policy of a transfer) and asks the learner to train it; it asks again with the
//!   same request (same `job_id`) to poll: the learner answers every request with the job's state
//!   (running with its updates, done, failed, busy with another job, or refused with a reason).
//!   The request is idempotent: a new adapter asking for a job the learner is running gets its
//!   progress, and the learner's result stays in the folder until the adapter takes it.
//! * `gdgr/<prefix>/domain-progress`: publish-subscribe [`DomainProgress`] (latest wins,
//!   history 1): the adapter's domains being adapted and how many domains the store knows.

use iceoryx2::prelude::*;

use crate::Validate;
use crate::check::Check;
use crate::demo::AgentName;
use crate::error::{Problem, ValidationError};

/// Bytes of a job folder's path in a [`DomainTrainRequest`].
pub const JOB_DIR_BYTES: usize = 256;
/// Bytes of a [`DomainTrainStatus`]'s reason text.
pub const REASON_BYTES: usize = 192;
/// Most domains one [`DomainProgress`] lists.
pub const MAX_ADAPTING: usize = 8;

/// Adapter -> learner: train the job in `dir` (a transfer warm start or a training from
/// scratch for `budget_updates` gradient updates).
///
/// Layout (288 bytes, align 8): `domain_hash` 0, `job_id` 8, `budget_updates` 16, `mode` 24,
/// `reserved` 25..28, `dir_len` 28, `dir` 32..288 (UTF-8, absolute, zeros past `dir_len`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DomainTrainRequest.v1")]
pub struct DomainTrainRequest {
    /// The new domain's dynamics hash.
    pub domain_hash: u64,
    /// The job's identity: the content hash of its settings file (a stale request names a job
    /// the folder no longer holds).
    pub job_id: u64,
    pub budget_updates: u64,
    /// [`DomainTrainRequest::TRANSFER`] or [`DomainTrainRequest::FROM_SCRATCH`].
    pub mode: u8,
    pub reserved: [u8; 3],
    pub dir_len: u32,
    pub dir: [u8; JOB_DIR_BYTES],
}

const REQUEST: Check = Check("DomainTrainRequest");

impl DomainTrainRequest {
    pub const TRANSFER: u8 = 1;
    pub const FROM_SCRATCH: u8 = 2;

    pub fn new(
        domain_hash: u64,
        job_id: u64,
        budget_updates: u64,
        transfer: bool,
        dir: &str,
    ) -> Result<Self, ValidationError> {
        REQUEST.count("dir_len", dir.len() as u64, 1, JOB_DIR_BYTES as u64)?;
        let mut r = Self {
            domain_hash,
            job_id,
            budget_updates,
            mode: if transfer {
                Self::TRANSFER
            } else {
                Self::FROM_SCRATCH
            },
            reserved: [0; 3],
            dir_len: dir.len() as u32,
            dir: [0; JOB_DIR_BYTES],
        };
        r.dir[..dir.len()].copy_from_slice(dir.as_bytes());
        r.validate()?;
        Ok(r)
    }

    /// The job folder (call on a validated request).
    pub fn dir(&self) -> &str {
        std::str::from_utf8(&self.dir[..(self.dir_len as usize).min(JOB_DIR_BYTES)]).unwrap_or("")
    }

    pub fn is_transfer(&self) -> bool {
        self.mode == Self::TRANSFER
    }
}

impl Validate for DomainTrainRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        REQUEST.count("job_id", self.job_id, 1, u64::MAX)?;
        REQUEST.count("budget_updates", self.budget_updates, 1, u64::MAX)?;
        REQUEST.count("mode", self.mode as u64, 1, 2)?;
        REQUEST.zero_bytes("reserved", &self.reserved)?;
        let n = self.dir_len as usize;
        REQUEST.count("dir_len", n as u64, 1, JOB_DIR_BYTES as u64)?;
        REQUEST.zero_bytes("dir", &self.dir[n..])?;
        match std::str::from_utf8(&self.dir[..n]) {
            Ok(s) if s.starts_with('/') && !s.contains('\0') => Ok(()),
            _ => Err(REQUEST.err("dir", None, Problem::UnknownCode { value: n as u64 })),
        }
    }
}

/// Learner -> adapter: the state of the job a [`DomainTrainRequest`] named.
///
/// Layout (240 bytes, align 8): `domain_hash` 0, `job_id` 8, `updates` 16, `budget_updates` 24,
/// `elapsed_micros` 32, `success_rate` 40, `state` 44, `reserved` 45, `reason_len` 46,
/// `reason` 48..240 (UTF-8, zeros past `reason_len`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DomainTrainStatus.v1")]
pub struct DomainTrainStatus {
    pub domain_hash: u64,
    pub job_id: u64,
    /// Gradient updates done.
    pub updates: u64,
    pub budget_updates: u64,
    /// Since the learner started the job.
    pub elapsed_micros: u64,
    /// The training's latest success rate (its last training episodes), in [0, 1].
    pub success_rate: f32,
    /// `RUNNING`, `DONE` (the policy is in the job folder), `FAILED`, `BUSY` (another job
    /// runs: ask again later) or `REFUSED` (a bad or stale request).
    pub state: u8,
    pub reserved: u8,
    pub reason_len: u16,
    /// Why a job failed or was refused; for `BUSY`, the job that runs.
    pub reason: [u8; REASON_BYTES],
}

const STATUS: Check = Check("DomainTrainStatus");

impl DomainTrainStatus {
    pub const RUNNING: u8 = 1;
    pub const DONE: u8 = 2;
    pub const FAILED: u8 = 3;
    pub const BUSY: u8 = 4;
    pub const REFUSED: u8 = 5;
    pub const NAMES: [&'static str; 6] = ["?", "running", "done", "failed", "busy", "refused"];

    /// A status about `request`'s job; `reason` is cut to [`REASON_BYTES`] at a character
    /// boundary.
    pub fn new(
        request: &DomainTrainRequest,
        state: u8,
        updates: u64,
        elapsed_micros: u64,
        success_rate: f32,
        reason: &str,
    ) -> Result<Self, ValidationError> {
        let mut n = reason.len().min(REASON_BYTES);
        while !reason.is_char_boundary(n) {
            n -= 1;
        }
        let mut s = Self {
            domain_hash: request.domain_hash,
            job_id: request.job_id,
            updates,
            budget_updates: request.budget_updates,
            elapsed_micros,
            success_rate: if success_rate.is_finite() {
                success_rate.clamp(0.0, 1.0)
            } else {
                0.0
            },
            state,
            reserved: 0,
            reason_len: n as u16,
            reason: [0; REASON_BYTES],
        };
        s.reason[..n].copy_from_slice(&reason.as_bytes()[..n]);
        s.validate()?;
        Ok(s)
    }

    pub fn reason(&self) -> &str {
        std::str::from_utf8(&self.reason[..(self.reason_len as usize).min(REASON_BYTES)])
            .unwrap_or("")
    }

    pub fn state_name(&self) -> &'static str {
        Self::NAMES.get(self.state as usize).copied().unwrap_or("?")
    }
}

impl Validate for DomainTrainStatus {
    fn validate(&self) -> Result<(), ValidationError> {
        STATUS.count("state", self.state as u64, 1, Self::NAMES.len() as u64 - 1)?;
        STATUS.range("success_rate", None, self.success_rate, 0.0, 1.0)?;
        STATUS.equal("reserved", 0, self.reserved as u64)?;
        let n = self.reason_len as usize;
        STATUS.count("reason_len", n as u64, 0, REASON_BYTES as u64)?;
        STATUS.zero_bytes("reason", &self.reason[n..])?;
        if std::str::from_utf8(&self.reason[..n]).is_err() {
            return Err(STATUS.err("reason", None, Problem::UnknownCode { value: n as u64 }));
        }
        Ok(())
    }
}

/// One domain being adapted, in a [`DomainProgress`].
///
/// Layout (104 bytes, align 8): `domain_hash` 0, `updates` 8, `budget_updates` 16,
/// `elapsed_micros` 24, `success_rate` 32, `stage` 36, `trainer` 37, `reserved` 38..40,
/// `map_name` 40..104.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DomainProgressEntry.v1")]
pub struct DomainProgressEntry {
    pub domain_hash: u64,
    /// Gradient updates done (training stages).
    pub updates: u64,
    /// The training's budget (0 while evaluating).
    pub budget_updates: u64,
    /// Since the domain's adaptation started.
    pub elapsed_micros: u64,
    /// The last measured success: the best zero-shot candidate's, then the training's.
    pub success_rate: f32,
    /// `EVALUATING`, `TRANSFER` or `FROM_SCRATCH`.
    pub stage: u8,
    /// Where the training runs: `TRAINER_NONE` (evaluating), `TRAINER_LEARNER` or
    /// `TRAINER_ADAPTER` (in the adapter process: the learner was not there).
    pub trainer: u8,
    pub reserved: [u8; 2],
    /// The domain's map name (informative).
    pub map_name: AgentName,
}

impl DomainProgressEntry {
    pub const EVALUATING: u8 = 1;
    pub const TRANSFER: u8 = 2;
    pub const FROM_SCRATCH: u8 = 3;
    pub const STAGES: [&'static str; 4] = ["?", "evaluating", "transfer", "from scratch"];
    pub const TRAINER_NONE: u8 = 0;
    pub const TRAINER_LEARNER: u8 = 1;
    pub const TRAINER_ADAPTER: u8 = 2;
    pub const TRAINERS: [&'static str; 3] = ["-", "learner", "adapter"];

    pub fn stage_name(&self) -> &'static str {
        Self::STAGES
            .get(self.stage as usize)
            .copied()
            .unwrap_or("?")
    }

    pub fn trainer_name(&self) -> &'static str {
        Self::TRAINERS
            .get(self.trainer as usize)
            .copied()
            .unwrap_or("?")
    }

    fn validate_at(&self, c: Check, i: usize) -> Result<(), ValidationError> {
        let at = |e: ValidationError| ValidationError {
            index: Some(i),
            ..e
        };
        c.count("entries.stage", self.stage as u64, 1, 3)
            .map_err(at)?;
        c.count("entries.trainer", self.trainer as u64, 0, 2)
            .map_err(at)?;
        c.range("entries.success_rate", Some(i), self.success_rate, 0.0, 1.0)?;
        c.zero_bytes("entries.reserved", &self.reserved)
            .map_err(at)?;
        self.map_name.check(c, "entries.map_name").map_err(at)
    }
}

/// The store owner's domains being adapted and the number of domains its store knows (latest
/// wins; republished on every change and every few seconds).
///
/// Layout (848 bytes, align 8): `timestamp_micros` 0, `known_domains` 8, `n_entries` 12,
/// `entries` 16..848 (104 bytes each, zeros past `n_entries`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DomainProgress.v1")]
pub struct DomainProgress {
    pub timestamp_micros: u64,
    /// Domains the store holds a GC policy for.
    pub known_domains: u32,
    pub n_entries: u32,
    pub entries: [DomainProgressEntry; MAX_ADAPTING],
}

const PROGRESS: Check = Check("DomainProgress");

impl DomainProgress {
    /// A validated message; more than [`MAX_ADAPTING`] entries are cut (the first kept).
    pub fn new(
        timestamp_micros: u64,
        known_domains: u32,
        entries: &[DomainProgressEntry],
    ) -> Result<Self, ValidationError> {
        let n = entries.len().min(MAX_ADAPTING);
        let mut p = Self {
            timestamp_micros,
            known_domains,
            n_entries: n as u32,
            ..Self::default()
        };
        p.entries[..n].copy_from_slice(&entries[..n]);
        p.validate()?;
        Ok(p)
    }

    pub fn entries(&self) -> &[DomainProgressEntry] {
        &self.entries[..(self.n_entries as usize).min(MAX_ADAPTING)]
    }
}

impl Validate for DomainProgress {
    fn validate(&self) -> Result<(), ValidationError> {
        let n = self.n_entries as usize;
        PROGRESS.count("n_entries", n as u64, 0, MAX_ADAPTING as u64)?;
        for (i, e) in self.entries[..n].iter().enumerate() {
            e.validate_at(PROGRESS, i)?;
        }
        PROGRESS.zero_tail("entries", &self.entries[n..], n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_train_request_names_an_absolute_job_folder() {
        let r = DomainTrainRequest::new(7, 9, 100, true, "/tmp/job").unwrap();
        assert_eq!((r.dir(), r.is_transfer()), ("/tmp/job", true));
        let e = |r: Result<DomainTrainRequest, ValidationError>| r.unwrap_err().field;
        assert_eq!(
            e(DomainTrainRequest::new(7, 9, 100, true, "rel/job")),
            "dir"
        );
        assert_eq!(e(DomainTrainRequest::new(7, 0, 100, true, "/j")), "job_id");
        assert_eq!(
            e(DomainTrainRequest::new(7, 9, 0, true, "/j")),
            "budget_updates"
        );
        assert_eq!(
            e(DomainTrainRequest::new(7, 9, 1, true, &"/x".repeat(200))),
            "dir_len"
        );
        let mut bad = r;
        bad.mode = 3;
        assert_eq!(bad.validate().unwrap_err().field, "mode");
        let mut bad = r;
        bad.dir[200] = b'x';
        assert_eq!(bad.validate().unwrap_err().field, "dir");
        let mut bad = r;
        bad.dir[1] = 0xff;
        assert_eq!(bad.validate().unwrap_err().field, "dir");
    }

    #[test]
    fn a_status_carries_its_reason_cut_at_a_character() {
        let r = DomainTrainRequest::new(7, 9, 100, false, "/j").unwrap();
        let long = "é".repeat(150);
        let s = DomainTrainStatus::new(&r, DomainTrainStatus::FAILED, 3, 5, 0.5, &long).unwrap();
        assert_eq!(s.reason().len(), REASON_BYTES);
        assert_eq!((s.state_name(), s.budget_updates), ("failed", 100));
        let mut bad = s;
        bad.state = 0;
        assert_eq!(bad.validate().unwrap_err().field, "state");
        let mut bad = s;
        bad.success_rate = f32::NAN;
        assert_eq!(bad.validate().unwrap_err().field, "success_rate");
        let mut bad = s;
        bad.reason_len = 10;
        assert_eq!(bad.validate().unwrap_err().field, "reason");
    }

    #[test]
    fn progress_entries_are_checked() {
        let e = DomainProgressEntry {
            domain_hash: 1,
            stage: DomainProgressEntry::TRANSFER,
            trainer: DomainProgressEntry::TRAINER_LEARNER,
            success_rate: 0.4,
            map_name: AgentName::new("two_corridors").unwrap(),
            ..Default::default()
        };
        let p = DomainProgress::new(1, 3, &[e, e]).unwrap();
        assert_eq!(p.entries().len(), 2);
        assert_eq!(
            (p.entries()[0].stage_name(), p.entries()[0].trainer_name()),
            ("transfer", "learner")
        );
        let bad = DomainProgressEntry { stage: 0, ..e };
        let err = DomainProgress::new(1, 3, &[e, bad]).unwrap_err();
        assert_eq!((err.field, err.index), ("entries.stage", Some(1)));
        let mut bad = p;
        bad.n_entries = 1;
        assert_eq!(bad.validate().unwrap_err().field, "entries");
    }
}
