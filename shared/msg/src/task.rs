//! Starting the live parts of a task.
//!
//! * `gdgr/<prefix>/recognize`: a [`RecognitionTask`] asks the recognizer to follow
//!   `feed/<task>` with the task's goals and policies; it answers a [`RecognitionAck`] at once
//!   and publishes on `posterior/<task>` as observations arrive.
//! * `gdgr/<prefix>/agent`: an [`AgentRequest`] asks the simulator to run an observed agent
//!   and stream its trace onto `feed/<task>`; the [`AgentAck`] comes back when the trace starts.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::codes::{AgentKind, RequestStatus, TaskRejection};
use crate::demo::AgentName;
use crate::error::{Problem, ValidationError};
use crate::{GOAL_DIM, MAX_GOALS, Validate};
use gdgr_core::consts::MIN_TASK_GOALS;

/// A recognition task for the recognizer.
///
/// Layout (624 bytes, align 8): `task_id` 0, `domain_hash` 8, `adaptation_micros` 16,
/// `policy_ids` 24..280, `goals` 280..536, `n_goals` 536, `true_goal` 540, `flags` 544,
/// `reserved` 548..560, `agent` 560..624. Entries at `n_goals..` are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.RecognitionTask.v2")]
pub struct RecognitionTask {
    pub task_id: u64,
    /// The environment's dynamics hash; the recognizer refuses a domain its policy was not
    /// trained for.
    pub domain_hash: u64,
    /// Time the adaptation took (request to reply), carried into the task's outcome.
    pub adaptation_micros: u64,
    /// Per goal: 0 for the GC policy conditioned on the goal, otherwise the id of the goal's
    /// fine-tuned policy ([`crate::AdaptationDecision::policy_id`]).
    pub policy_ids: [u64; MAX_GOALS],
    /// Candidate goals in world coordinates `[x, y]`.
    pub goals: [[f32; GOAL_DIM]; MAX_GOALS],
    pub n_goals: u32,
    /// The true goal's index when known (evaluation runs), -1 otherwise.
    pub true_goal: i32,
    /// Bit set of [`RecognitionTask::STATES_ONLY`].
    pub flags: u32,
    pub reserved: [u32; 3],
    /// The observed agent (all zeros: `default`): the recognizer scores with its observer
    /// model and hands its trace to the store owner under this name.
    pub agent: AgentName,
}

const TASK: Check = Check("RecognitionTask");

impl RecognitionTask {
    /// Ignore observed actions: score by the critic's value progress between states.
    pub const STATES_ONLY: u32 = 1;

    pub fn new(
        task_id: u64,
        domain_hash: u64,
        goals: &[[f32; GOAL_DIM]],
        policy_ids: &[u64],
        true_goal: Option<u32>,
        adaptation_micros: u64,
        flags: u32,
    ) -> Result<Self, ValidationError> {
        TASK.count(
            "n_goals",
            goals.len() as u64,
            MIN_TASK_GOALS as u64,
            MAX_GOALS as u64,
        )?;
        TASK.count(
            "policy_ids",
            policy_ids.len() as u64,
            goals.len() as u64,
            goals.len() as u64,
        )?;
        let mut t = Self {
            task_id,
            domain_hash,
            adaptation_micros,
            n_goals: goals.len() as u32,
            true_goal: true_goal.map_or(-1, |g| g.min(i32::MAX as u32) as i32),
            flags,
            ..Self::default()
        };
        t.goals[..goals.len()].copy_from_slice(goals);
        t.policy_ids[..goals.len()].copy_from_slice(policy_ids);
        t.validate()?;
        Ok(t)
    }

    /// The same task about the observed agent `agent`.
    pub fn with_agent(mut self, agent: &str) -> Result<Self, ValidationError> {
        self.agent = AgentName::new(agent)?;
        Ok(self)
    }

    /// The observed agent's name (validated by [`Validate::validate`]).
    pub fn agent(&self) -> &str {
        self.agent
            .as_str()
            .unwrap_or(gdgr_core::consts::DEFAULT_AGENT)
    }

    pub fn goals(&self) -> &[[f32; GOAL_DIM]] {
        &self.goals[..(self.n_goals as usize).min(MAX_GOALS)]
    }

    pub fn policy_ids(&self) -> &[u64] {
        &self.policy_ids[..(self.n_goals as usize).min(MAX_GOALS)]
    }

    pub fn true_goal(&self) -> Option<u32> {
        (self.true_goal >= 0).then_some(self.true_goal as u32)
    }
}

impl Validate for RecognitionTask {
    /// Besides the layout: the one rule for a recognition task's goals
    /// ([`gdgr_core::check_task_goals`]): at least [`MIN_TASK_GOALS`], each once.
    fn validate(&self) -> Result<(), ValidationError> {
        TASK.count(
            "n_goals",
            self.n_goals as u64,
            MIN_TASK_GOALS as u64,
            MAX_GOALS as u64,
        )?;
        let n = self.n_goals as usize;
        for (i, g) in self.goals[..n].iter().enumerate() {
            if !g.iter().all(|v| v.is_finite()) {
                return Err(TASK.err("goals", Some(i), Problem::NotFinite));
            }
        }
        if let Some((first, second)) = gdgr_core::first_duplicate(&self.goals[..n]) {
            return Err(TASK.err("goals", Some(second), Problem::Duplicate { first }));
        }
        TASK.zero_tail("goals", &self.goals[n..], n)?;
        TASK.zero_tail("policy_ids", &self.policy_ids[n..], n)?;
        if self.true_goal < -1 || self.true_goal as i64 >= n as i64 {
            return Err(TASK.err(
                "true_goal",
                None,
                Problem::OutOfRange {
                    value: self.true_goal as f64,
                    min: -1.0,
                    max: n as f64 - 1.0,
                },
            ));
        }
        TASK.bits("flags", self.flags as u64, Self::STATES_ONLY as u64)?;
        TASK.zero_tail("reserved", &self.reserved, 0)?;
        self.agent.check(TASK, "agent")
    }
}

/// The answer to a [`RecognitionTask`] or an [`AgentRequest`].
///
/// Layout (24 bytes, align 8): `task_id` 0, `n_steps` 8, `status` 16, `reason` 17,
/// `reserved` 18..24 (v2; v1 had `reserved` 17..24).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.TaskAck.v2")]
pub struct TaskAck {
    pub task_id: u64,
    /// For an agent: the steps the trace will have (the episode is simulated before streaming);
    /// 0 otherwise.
    pub n_steps: u64,
    /// A [`RequestStatus`] code.
    pub status: u8,
    /// With [`RequestStatus::Rejected`]: a [`TaskRejection`] code, or 0 when the server gives
    /// no reason; 0 otherwise.
    pub reason: u8,
    pub reserved: [u8; 6],
}

const ACK: Check = Check("TaskAck");

impl TaskAck {
    pub fn new(task_id: u64, status: RequestStatus, n_steps: u64) -> Self {
        Self {
            task_id,
            n_steps,
            status: status.code(),
            reason: 0,
            reserved: [0; 6],
        }
    }

    /// A rejection saying why.
    pub fn rejected(task_id: u64, reason: TaskRejection) -> Self {
        Self {
            reason: reason.code(),
            ..Self::new(task_id, RequestStatus::Rejected, 0)
        }
    }

    pub fn status(&self) -> Result<RequestStatus, ValidationError> {
        ACK.code("status", self.status)
    }

    /// Why the task was rejected, if the server said.
    pub fn reason(&self) -> Result<Option<TaskRejection>, ValidationError> {
        if self.reason == 0 {
            return Ok(None);
        }
        ACK.code("reason", self.reason).map(Some)
    }
}

impl Validate for TaskAck {
    fn validate(&self) -> Result<(), ValidationError> {
        let status = self.status()?;
        if self.reason()?.is_some() && status != RequestStatus::Rejected {
            return Err(ACK.err(
                "reason",
                None,
                Problem::UnknownCode {
                    value: self.reason as u64,
                },
            ));
        }
        ACK.zero_bytes("reserved", &self.reserved)
    }
}

/// Asks the simulator to run an observed agent and stream its trace on `feed/<task_id>`.
///
/// Layout (64 bytes, align 8): `task_id` 0, `seed` 8, `start` 16, `goal` 24, `noise` 32,
/// `rate_hz` 36, `max_steps` 40, `observe_every` 44, `kind` 48, `with_actions` 49,
/// `reserved` 50..56, `domain_hash` 56.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AgentRequest.v2")]
pub struct AgentRequest {
    pub task_id: u64,
    pub seed: u64,
    /// Start position `[x, y]` in world metres (at rest).
    pub start: [f32; GOAL_DIM],
    /// The agent's true goal `[x, y]`.
    pub goal: [f32; GOAL_DIM],
    /// Gaussian action noise (standard deviation, action units) for the expert; 0 = none.
    pub noise: f32,
    /// Observations per second on the feed; 0 = as fast as the recognizer takes them.
    pub rate_hz: f32,
    /// Episode step limit, 1..=100 000.
    pub max_steps: u32,
    /// Publish every n-th step (1 = full observability).
    pub observe_every: u32,
    /// An [`AgentKind`] code.
    pub kind: u8,
    /// 1: observations carry the agent's actions; 0: states only.
    pub with_actions: u8,
    pub reserved: [u8; 6],
    /// The task's domain (`gdgr_core::dynamics_hash`): the simulator runs the agent in that
    /// domain's map (exported by the store owner); 0 = the simulator's own map.
    pub domain_hash: u64,
}

const AGENT: Check = Check("AgentRequest");

impl AgentRequest {
    pub const MAX_STEPS: u32 = 100_000;

    #[allow(clippy::too_many_arguments)]
    pub fn new(
        task_id: u64,
        kind: AgentKind,
        start: [f32; GOAL_DIM],
        goal: [f32; GOAL_DIM],
        noise: f32,
        seed: u64,
        max_steps: u32,
        rate_hz: f32,
    ) -> Result<Self, ValidationError> {
        let r = Self {
            task_id,
            seed,
            start,
            goal,
            noise,
            rate_hz,
            max_steps,
            observe_every: 1,
            kind: kind.code(),
            with_actions: 1,
            reserved: [0; 6],
            domain_hash: 0,
        };
        r.validate()?;
        Ok(r)
    }

    pub fn kind(&self) -> Result<AgentKind, ValidationError> {
        AGENT.code("kind", self.kind)
    }
}

impl Validate for AgentRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        self.kind()?;
        AGENT.all_finite("start", &self.start)?;
        AGENT.all_finite("goal", &self.goal)?;
        AGENT.range("noise", None, self.noise, 0.0, 10.0)?;
        AGENT.range("rate_hz", None, self.rate_hz, 0.0, 1.0e6)?;
        AGENT.count(
            "max_steps",
            self.max_steps as u64,
            1,
            Self::MAX_STEPS as u64,
        )?;
        AGENT.count(
            "observe_every",
            self.observe_every as u64,
            1,
            Self::MAX_STEPS as u64,
        )?;
        AGENT.flag("with_actions", None, self.with_actions)?;
        AGENT.zero_bytes("reserved", &self.reserved)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognition_task_validation() {
        let goals = [[1.0, 2.0], [-1.0, 0.5]];
        let t = RecognitionTask::new(7, 9, &goals, &[0, 3], Some(1), 10, 0).unwrap();
        assert_eq!(
            (t.goals(), t.policy_ids(), t.true_goal()),
            (&goals[..], &[0, 3][..], Some(1))
        );
        let field = |r: Result<RecognitionTask, ValidationError>| r.unwrap_err().field;
        assert_eq!(
            field(RecognitionTask::new(7, 9, &goals, &[0], None, 0, 0)),
            "policy_ids"
        );
        assert_eq!(
            field(RecognitionTask::new(7, 9, &goals, &[0, 0], Some(2), 0, 0)),
            "true_goal"
        );
        assert_eq!(
            field(RecognitionTask::new(7, 9, &goals, &[0, 0], None, 0, 4)),
            "flags"
        );
        assert_eq!(
            field(RecognitionTask::new(
                7,
                9,
                &[[f32::NAN, 0.0], [1.0, 1.0]],
                &[0, 0],
                None,
                0,
                0
            )),
            "goals"
        );
        let mut bad = t;
        bad.goals[5] = [1.0, 1.0];
        assert_eq!(bad.validate().unwrap_err().field, "goals");
    }

    /// A live task's start refuses a goal listed twice (naming both entries) and a single goal.
    #[test]
    fn recognition_task_goals_are_two_or_more_and_distinct() {
        let dup = [[1.0, 2.0], [-1.0, 0.5], [1.0, 2.0]];
        let e = RecognitionTask::new(7, 9, &dup, &[0, 0, 0], None, 0, 0).unwrap_err();
        assert_eq!(
            (e.field, e.index, e.problem.clone()),
            ("goals", Some(2), Problem::Duplicate { first: 0 })
        );
        assert_eq!(e.to_string(), "RecognitionTask.goals[2]: repeats entry 0");
        let e = RecognitionTask::new(7, 9, &dup[..1], &[0], None, 0, 0).unwrap_err();
        assert_eq!(e.field, "n_goals");
        let t = RecognitionTask::new(7, 9, &dup[..2], &[0, 0], None, 0, 0).unwrap();
        let mut bad = t;
        bad.n_goals = 3;
        bad.goals[2] = bad.goals[1];
        bad.policy_ids[2] = 0;
        assert_eq!(bad.validate().unwrap_err().field, "goals");
    }

    #[test]
    fn agent_request_validation() {
        let r = AgentRequest::new(
            1,
            AgentKind::Expert,
            [0.0, 0.0],
            [1.0, 1.0],
            0.1,
            3,
            1000,
            0.0,
        )
        .unwrap();
        assert_eq!(r.kind(), Ok(AgentKind::Expert));
        let mut bad = r;
        bad.kind = 9;
        assert_eq!(bad.validate().unwrap_err().field, "kind");
        let mut bad = r;
        bad.noise = f32::NAN;
        assert_eq!(bad.validate().unwrap_err().field, "noise");
        let mut bad = r;
        bad.max_steps = 0;
        assert_eq!(bad.validate().unwrap_err().field, "max_steps");
        let mut bad = r;
        bad.observe_every = 0;
        assert_eq!(bad.validate().unwrap_err().field, "observe_every");
        let ack = TaskAck::new(1, RequestStatus::Accepted, 12);
        ack.validate().unwrap();
        let mut bad = ack;
        bad.status = 0;
        assert_eq!(bad.validate().unwrap_err().field, "status");
        let no = TaskAck::rejected(1, TaskRejection::GoalNotFree);
        no.validate().unwrap();
        assert_eq!(no.reason(), Ok(Some(TaskRejection::GoalNotFree)));
        assert_eq!(no.status(), Ok(RequestStatus::Rejected));
        let mut bad = ack;
        bad.reason = TaskRejection::Domain.code();
        assert_eq!(bad.validate().unwrap_err().field, "reason");
        let mut bad = no;
        bad.reason = 9;
        assert_eq!(bad.validate().unwrap_err().field, "reason");
    }
}
