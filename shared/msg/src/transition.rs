//! Experience from the simulator rollout workers to the GC-RL learner.
//!
//! A [`TransitionChunk`] is a fixed array of [`CHUNK_CAPACITY`] transitions with a length, not a
//! dynamic `[Transition]` slice with a user header. Why:
//! * the sample size is a compile-time constant, so the memory of the reliable (backpressure)
//!   `transitions` service is known up front: publishers x subscribers x buffer x 18 KiB, and no
//!   sample ever re-allocates a data segment mid-run;
//! * one plain type carries header and data, so `validate()`, `PartialEq` and the iceoryx2 type
//!   check cover everything (a slice would split the header off into the user header);
//! * a worker fills a chunk in place ([`TransitionChunk::push`] on a loaned sample), a partial
//!   chunk (end of rollout) costs unused memory but no extra copy, and the learner reads only
//!   `len` entries.
//!
//! The price is that a partial chunk occupies a full sample; at 256 x 72 B that is negligible.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::error::{Problem, ValidationError};
use crate::{ACT_DIM, GOAL_DIM, OBS_DIM, Validate};

/// Transitions per [`TransitionChunk`].
pub const CHUNK_CAPACITY: usize = 256;

/// One environment step.
///
/// Layout (72 bytes, align 8): `episode_id` 0, `obs` 8, `desired_goal` 24, `action` 32,
/// `next_obs` 40, `reward` 56, `step_in_episode` 60, `terminated` 64, `truncated` 65,
/// `reserved` 66..72.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.Transition.v1")]
pub struct Transition {
    pub episode_id: u64,
    /// `[x, y, vx, vy]` before the step.
    pub obs: [f32; OBS_DIM],
    pub desired_goal: [f32; GOAL_DIM],
    pub action: [f32; ACT_DIM],
    pub next_obs: [f32; OBS_DIM],
    pub reward: f32,
    /// 0 for the first step of an episode.
    pub step_in_episode: u32,
    /// 1 if the episode ended in a terminal state (goal reached), else 0.
    pub terminated: u8,
    /// 1 if the episode was cut by the time limit, else 0.
    pub truncated: u8,
    pub reserved: [u8; 6],
}

const T_CHECK: Check = Check("Transition");

impl Transition {
    /// A validated transition.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        episode_id: u64,
        step_in_episode: u32,
        obs: [f32; OBS_DIM],
        desired_goal: [f32; GOAL_DIM],
        action: [f32; ACT_DIM],
        reward: f32,
        next_obs: [f32; OBS_DIM],
        terminated: bool,
        truncated: bool,
    ) -> Result<Self, ValidationError> {
        let t = Self {
            episode_id,
            obs,
            desired_goal,
            action,
            next_obs,
            reward,
            step_in_episode,
            terminated: terminated as u8,
            truncated: truncated as u8,
            reserved: [0; 6],
        };
        t.validate()?;
        Ok(t)
    }

    pub fn is_terminated(&self) -> bool {
        self.terminated == 1
    }

    pub fn is_truncated(&self) -> bool {
        self.truncated == 1
    }

    /// Validation with the field names prefixed for a chunk, and the index of the transition.
    fn validate_at(
        &self,
        index: Option<usize>,
        names: &[&'static str; 8],
        check: Check,
    ) -> Result<(), ValidationError> {
        let at = |field: &'static str, r: Result<(), ValidationError>| {
            r.map_err(|e| ValidationError {
                field,
                index: index.or(e.index),
                ..e
            })
        };
        at(names[0], check.all_finite(names[0], &self.obs))?;
        at(names[1], check.all_finite(names[1], &self.desired_goal))?;
        at(names[2], check.all_finite(names[2], &self.action))?;
        at(names[3], check.all_finite(names[3], &self.next_obs))?;
        at(names[4], check.finite(names[4], self.reward))?;
        at(names[5], check.flag(names[5], None, self.terminated))?;
        at(names[6], check.flag(names[6], None, self.truncated))?;
        at(names[7], check.zero_bytes(names[7], &self.reserved))
    }
}

const T_NAMES: [&str; 8] = [
    "obs",
    "desired_goal",
    "action",
    "next_obs",
    "reward",
    "terminated",
    "truncated",
    "reserved",
];

const C_NAMES: [&str; 8] = [
    "transitions.obs",
    "transitions.desired_goal",
    "transitions.action",
    "transitions.next_obs",
    "transitions.reward",
    "transitions.terminated",
    "transitions.truncated",
    "transitions.reserved",
];

impl Validate for Transition {
    fn validate(&self) -> Result<(), ValidationError> {
        self.validate_at(None, &T_NAMES, T_CHECK)
    }
}

/// Up to [`CHUNK_CAPACITY`] transitions from one rollout worker, on `gdgr/<prefix>/transitions`.
///
/// Layout (18 456 bytes, align 8): `policy_version` 0, `chunk_seq` 8, `worker_id` 16, `len` 20,
/// `transitions` 24..18 456 (72 bytes each). Entries at `len..` must be zero (all-default).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.TransitionChunk.v1")]
pub struct TransitionChunk {
    /// The [`crate::PolicyWeightsHeader::version`] of the policy that acted.
    pub policy_version: u64,
    /// Per-worker sequence number of chunks, from 0; the learner can see loss or duplicates.
    pub chunk_seq: u64,
    pub worker_id: u32,
    /// Number of valid entries in `transitions`.
    pub len: u32,
    pub transitions: [Transition; CHUNK_CAPACITY],
}

const C_CHECK: Check = Check("TransitionChunk");

impl Default for TransitionChunk {
    fn default() -> Self {
        Self {
            policy_version: 0,
            chunk_seq: 0,
            worker_id: 0,
            len: 0,
            transitions: [Transition::default(); CHUNK_CAPACITY],
        }
    }
}

impl TransitionChunk {
    /// An empty chunk.
    pub fn empty(worker_id: u32, policy_version: u64, chunk_seq: u64) -> Self {
        Self {
            policy_version,
            chunk_seq,
            worker_id,
            ..Self::default()
        }
    }

    /// A validated chunk holding a copy of `transitions` (at most [`CHUNK_CAPACITY`]).
    pub fn new(
        worker_id: u32,
        policy_version: u64,
        chunk_seq: u64,
        transitions: &[Transition],
    ) -> Result<Self, ValidationError> {
        C_CHECK.count("len", transitions.len() as u64, 0, CHUNK_CAPACITY as u64)?;
        let mut chunk = Self::empty(worker_id, policy_version, chunk_seq);
        chunk.transitions[..transitions.len()].copy_from_slice(transitions);
        chunk.len = transitions.len() as u32;
        chunk.validate()?;
        Ok(chunk)
    }

    /// Appends one transition (validated); fails when the chunk is full.
    pub fn push(&mut self, t: Transition) -> Result<(), ValidationError> {
        let len = self.len as usize;
        if len >= CHUNK_CAPACITY {
            return Err(C_CHECK.err(
                "len",
                None,
                Problem::BadCount {
                    value: len as u64 + 1,
                    min: 0,
                    capacity: CHUNK_CAPACITY as u64,
                },
            ));
        }
        t.validate_at(Some(len), &C_NAMES, C_CHECK)?;
        self.transitions[len] = t;
        self.len += 1;
        Ok(())
    }

    pub fn is_full(&self) -> bool {
        self.len as usize >= CHUNK_CAPACITY
    }

    /// The valid transitions. Call on a validated chunk: `len` is clamped to the capacity here.
    pub fn as_slice(&self) -> &[Transition] {
        &self.transitions[..(self.len as usize).min(CHUNK_CAPACITY)]
    }
}

impl Validate for TransitionChunk {
    fn validate(&self) -> Result<(), ValidationError> {
        C_CHECK.count("len", self.len as u64, 0, CHUNK_CAPACITY as u64)?;
        let len = self.len as usize;
        for (i, t) in self.transitions[..len].iter().enumerate() {
            t.validate_at(Some(i), &C_NAMES, C_CHECK)?;
        }
        C_CHECK.zero_tail("transitions", &self.transitions[len..], len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(i: u32) -> Transition {
        Transition::new(
            5,
            i,
            [i as f32, 1.0, 0.0, 0.0],
            [3.0, 4.0],
            [0.1, -0.2],
            -1.0,
            [i as f32 + 0.01, 1.0, 0.0, 0.0],
            false,
            i == 9,
        )
        .unwrap()
    }

    #[test]
    fn chunk_push_and_capacity() {
        let mut c = TransitionChunk::empty(1, 2, 3);
        for i in 0..CHUNK_CAPACITY as u32 {
            c.push(t(i)).unwrap();
        }
        assert!(c.is_full());
        let e = c.push(t(0)).unwrap_err();
        assert_eq!((e.message, e.field), ("TransitionChunk", "len"));
        c.validate().unwrap();
        assert_eq!(c.as_slice().len(), CHUNK_CAPACITY);

        let partial = TransitionChunk::new(1, 2, 4, &[t(0), t(1), t(2)]).unwrap();
        assert_eq!(partial.as_slice(), &[t(0), t(1), t(2)]);
        assert!(TransitionChunk::new(1, 2, 4, &vec![t(0); CHUNK_CAPACITY + 1]).is_err());
    }

    #[test]
    fn chunk_validation_names_field_and_index() {
        let mut c = TransitionChunk::new(1, 2, 3, &[t(0), t(1), t(2)]).unwrap();
        c.transitions[2].reward = f32::NAN;
        let e = c.validate().unwrap_err();
        assert_eq!((e.field, e.index), ("transitions.reward", Some(2)));
        assert_eq!(
            e.to_string(),
            "TransitionChunk.transitions.reward[2]: not finite"
        );

        c.transitions[2].reward = -1.0;
        c.transitions[1].next_obs[3] = f32::INFINITY;
        assert_eq!(c.validate().unwrap_err().index, Some(1));
        c.transitions[1].next_obs[3] = 0.0;
        c.transitions[0].terminated = 7;
        assert_eq!(c.validate().unwrap_err().field, "transitions.terminated");
        c.transitions[0].terminated = 0;
        c.validate().unwrap();

        c.len = CHUNK_CAPACITY as u32 + 1;
        assert_eq!(c.validate().unwrap_err().field, "len");
        c.len = 2; // entry 2 is non-zero past len
        assert_eq!(c.validate().unwrap_err().index, Some(2));
    }

    #[test]
    fn transition_constructor_validates() {
        let e = Transition::new(
            0,
            0,
            [0.0; 4],
            [f32::NAN, 0.0],
            [0.0; 2],
            0.0,
            [0.0; 4],
            false,
            false,
        )
        .unwrap_err();
        assert_eq!(
            (e.message, e.field, e.index),
            ("Transition", "desired_goal", Some(0))
        );
    }
}
