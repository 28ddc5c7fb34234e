//! Goal adaptation, request-response on `gdgr/<prefix>/adapt`: a [`GrTask`] request, one
//! [`AdaptationReply`] (holding an [`AdaptationDecision`] per goal) as the response.
//!
//! One reply per task rather than a stream of per-goal responses: the recognizer needs every goal's
//! policy before it can start, and a single response is one validation and one wait.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::codes::{DecisionKind, RefusalReason};
use crate::error::ValidationError;
use crate::{GOAL_DIM, MAX_GOALS, Validate};

/// Options of a [`GrTask`]; all zero means "the worker's defaults".
///
/// Layout (16 bytes, align 4): `success_threshold` 0, `eval_episodes` 4, `fine_tune_steps` 8,
/// `flags` 12.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.GrTaskOptions.v1")]
pub struct GrTaskOptions {
    /// Success-rate threshold in (0, 1] a policy must reach; 0 = worker default.
    pub success_threshold: f32,
    /// Evaluation episodes per goal; 0 = worker default.
    pub eval_episodes: u32,
    /// Fine-tuning budget in environment steps per goal; 0 = worker default.
    pub fine_tune_steps: u32,
    /// Bit set of [`GrTaskOptions::NO_FINE_TUNE`] and [`GrTaskOptions::NO_CACHE`].
    pub flags: u32,
}

impl GrTaskOptions {
    /// Cache hits and zero-shot only; refuse goals that would need fine-tuning.
    pub const NO_FINE_TUNE: u32 = 1;
    /// Ignore cached policies and measure again.
    pub const NO_CACHE: u32 = 2;
    const KNOWN_FLAGS: u32 = Self::NO_FINE_TUNE | Self::NO_CACHE;
    /// Upper bound on `eval_episodes` a peer may ask for.
    pub const MAX_EVAL_EPISODES: u32 = 100_000;
}

/// A goal-recognition task for the adaptation worker.
///
/// Layout (296 bytes, align 8): `task_id` 0, `domain_hash` 8, `goals` 16..272, `n_goals` 272,
/// `options` 276..292, `reserved` 292..296. Goals at `n_goals..` must be zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.GrTask.v1")]
pub struct GrTask {
    pub task_id: u64,
    /// The environment's dynamics hash (`gdgr_core::dynamics_hash`): the worker refuses others.
    pub domain_hash: u64,
    /// Candidate goals in world coordinates `[x, y]`.
    pub goals: [[f32; GOAL_DIM]; MAX_GOALS],
    /// Number of valid entries in `goals`, 1..=MAX_GOALS.
    pub n_goals: u32,
    pub options: GrTaskOptions,
    pub reserved: u32,
}

const TASK: Check = Check("GrTask");

impl GrTask {
    pub fn new(
        task_id: u64,
        domain_hash: u64,
        goals: &[[f32; GOAL_DIM]],
        options: GrTaskOptions,
    ) -> Result<Self, ValidationError> {
        TASK.count("n_goals", goals.len() as u64, 1, MAX_GOALS as u64)?;
        let mut task = Self {
            task_id,
            domain_hash,
            n_goals: goals.len() as u32,
            options,
            ..Self::default()
        };
        task.goals[..goals.len()].copy_from_slice(goals);
        task.validate()?;
        Ok(task)
    }

    /// The valid goals (call on a validated task; clamped to the capacity).
    pub fn goals(&self) -> &[[f32; GOAL_DIM]] {
        &self.goals[..(self.n_goals as usize).min(MAX_GOALS)]
    }
}

impl Validate for GrTask {
    fn validate(&self) -> Result<(), ValidationError> {
        TASK.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let n = self.n_goals as usize;
        for (i, g) in self.goals[..n].iter().enumerate() {
            if !g.iter().all(|v| v.is_finite()) {
                return Err(TASK.err("goals", Some(i), crate::error::Problem::NotFinite));
            }
        }
        // the one rule for a task's goals (gdgr_core::check_task_goals): each once
        if let Some((first, second)) = gdgr_core::first_duplicate(&self.goals[..n]) {
            return Err(TASK.err(
                "goals",
                Some(second),
                crate::error::Problem::Duplicate { first },
            ));
        }
        TASK.zero_tail("goals", &self.goals[n..], n)?;
        let o = &self.options;
        if o.success_threshold != 0.0 {
            TASK.range(
                "options.success_threshold",
                None,
                o.success_threshold,
                f32::MIN_POSITIVE,
                1.0,
            )?;
        }
        TASK.count(
            "options.eval_episodes",
            o.eval_episodes as u64,
            0,
            GrTaskOptions::MAX_EVAL_EPISODES as u64,
        )?;
        TASK.bits(
            "options.flags",
            o.flags as u64,
            GrTaskOptions::KNOWN_FLAGS as u64,
        )?;
        TASK.equal("reserved", 0, self.reserved as u64)
    }
}

/// What the worker decided for one goal.
///
/// Layout (40 bytes, align 8): `elapsed_micros` 0, `goal_index` 8, `episodes` 12,
/// `success_rate` 16, `mean_steps` 20, `kind` 24, `refusal` 25, `reserved` 26..32,
/// `policy_id` 32.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AdaptationDecision.v2")]
pub struct AdaptationDecision {
    /// Wall time the worker spent on this goal.
    pub elapsed_micros: u64,
    /// Index into [`GrTask::goals`].
    pub goal_index: u32,
    /// Evaluation episodes behind `success_rate` and `mean_steps` (0 if none were run).
    pub episodes: u32,
    /// Measured success rate in [0, 1] (0 if no episodes).
    pub success_rate: f32,
    /// Mean episode length in steps over the evaluation episodes (0 if none).
    pub mean_steps: f32,
    /// A [`DecisionKind`] code.
    pub kind: u8,
    /// A [`RefusalReason`] code when `kind` is `Refused`, else
    /// [`NO_REFUSAL_CODE`](crate::NO_REFUSAL_CODE).
    pub refusal: u8,
    pub reserved: [u8; 6],
    /// Which policy serves this goal: 0 is the GC policy itself (cache hit or zero-shot), any
    /// other value names a fine-tuned goal policy held by the store owner.
    pub policy_id: u64,
}

const DECISION: Check = Check("AdaptationDecision");

impl AdaptationDecision {
    pub fn new(
        goal_index: u32,
        kind: DecisionKind,
        refusal: Option<RefusalReason>,
        success_rate: f32,
        episodes: u32,
        mean_steps: f32,
        elapsed_micros: u64,
    ) -> Result<Self, ValidationError> {
        let d = Self {
            elapsed_micros,
            goal_index,
            episodes,
            success_rate,
            mean_steps,
            kind: kind.code(),
            refusal: RefusalReason::to_wire(refusal),
            reserved: [0; 6],
            policy_id: 0,
        };
        d.validate()?;
        Ok(d)
    }

    /// This decision served by the fine-tuned goal policy `policy_id` (0 = the GC policy).
    pub fn with_policy_id(mut self, policy_id: u64) -> Self {
        self.policy_id = policy_id;
        self
    }

    /// The decision kind (call on a validated decision).
    pub fn kind(&self) -> Result<DecisionKind, ValidationError> {
        DECISION.code("kind", self.kind)
    }

    /// Why the goal was refused, `None` for a decision that is not a refusal (call on a
    /// validated decision).
    pub fn refusal(&self) -> Result<Option<RefusalReason>, ValidationError> {
        DECISION.refusal(self.refusal)
    }

    fn validate_as(&self, check: Check, index: Option<usize>) -> Result<(), ValidationError> {
        let with_index = |e: ValidationError| ValidationError {
            index: index.or(e.index),
            ..e
        };
        let kind: DecisionKind = check.code("kind", self.kind).map_err(with_index)?;
        let refusal = check.refusal(self.refusal).map_err(with_index)?;
        if (kind == DecisionKind::Refused) != refusal.is_some() {
            return Err(with_index(check.err(
                "refusal",
                None,
                crate::error::Problem::UnknownCode {
                    value: self.refusal as u64,
                },
            )));
        }
        check
            .count(
                "goal_index",
                self.goal_index as u64,
                0,
                MAX_GOALS as u64 - 1,
            )
            .map_err(with_index)?;
        check.range("success_rate", index, self.success_rate, 0.0, 1.0)?;
        check.range("mean_steps", index, self.mean_steps, 0.0, f32::MAX)?;
        check
            .zero_bytes("reserved", &self.reserved)
            .map_err(with_index)
    }
}

impl Validate for AdaptationDecision {
    fn validate(&self) -> Result<(), ValidationError> {
        self.validate_as(DECISION, None)
    }
}

/// The adaptation worker's answer to a [`GrTask`]: one decision per goal, in goal order.
///
/// Layout (1296 bytes, align 8): `task_id` 0, `n_goals` 8, `reserved` 12, `decisions`
/// 16..1296 (40 bytes each). `decisions[i].goal_index == i`; entries at `n_goals..` are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AdaptationReply.v2")]
pub struct AdaptationReply {
    pub task_id: u64,
    pub n_goals: u32,
    pub reserved: u32,
    pub decisions: [AdaptationDecision; MAX_GOALS],
}

const REPLY: Check = Check("AdaptationReply");

impl AdaptationReply {
    /// A validated reply; `decisions[i]` must be about goal `i`.
    pub fn new(task_id: u64, decisions: &[AdaptationDecision]) -> Result<Self, ValidationError> {
        REPLY.count("n_goals", decisions.len() as u64, 1, MAX_GOALS as u64)?;
        let mut r = Self {
            task_id,
            n_goals: decisions.len() as u32,
            ..Self::default()
        };
        r.decisions[..decisions.len()].copy_from_slice(decisions);
        r.validate()?;
        Ok(r)
    }

    pub fn decisions(&self) -> &[AdaptationDecision] {
        &self.decisions[..(self.n_goals as usize).min(MAX_GOALS)]
    }
}

impl Validate for AdaptationReply {
    fn validate(&self) -> Result<(), ValidationError> {
        REPLY.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        REPLY.equal("reserved", 0, self.reserved as u64)?;
        let n = self.n_goals as usize;
        for (i, d) in self.decisions[..n].iter().enumerate() {
            let d_check = Check("AdaptationReply.decisions");
            d.validate_as(d_check, Some(i))?;
            if d.goal_index as usize != i {
                return Err(ValidationError {
                    index: Some(i),
                    ..d_check
                        .equal("goal_index", i as u64, d.goal_index as u64)
                        .unwrap_err()
                });
            }
        }
        REPLY.zero_tail("decisions", &self.decisions[n..], n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decision(i: u32) -> AdaptationDecision {
        AdaptationDecision::new(i, DecisionKind::ZeroShot, None, 0.9, 20, 150.5, 1234).unwrap()
    }

    #[test]
    fn task_validation() {
        let t = GrTask::new(1, 42, &[[1.0, 2.0], [3.0, 4.0]], GrTaskOptions::default()).unwrap();
        assert_eq!(t.goals(), &[[1.0, 2.0], [3.0, 4.0]]);
        let e = GrTask::new(1, 42, &[], GrTaskOptions::default()).unwrap_err();
        assert_eq!((e.message, e.field), ("GrTask", "n_goals"));
        let e =
            GrTask::new(1, 42, &[[0.0; 2]; MAX_GOALS + 1], GrTaskOptions::default()).unwrap_err();
        assert_eq!(e.field, "n_goals");
        let e = GrTask::new(1, 42, &[[0.0, f32::NAN]], GrTaskOptions::default()).unwrap_err();
        assert_eq!((e.field, e.index), ("goals", Some(0)));
        let opts = GrTaskOptions {
            success_threshold: 1.5,
            ..Default::default()
        };
        assert_eq!(
            GrTask::new(1, 42, &[[0.0; 2]], opts).unwrap_err().field,
            "options.success_threshold"
        );
        let opts = GrTaskOptions {
            flags: 8,
            ..Default::default()
        };
        assert_eq!(
            GrTask::new(1, 42, &[[0.0; 2]], opts).unwrap_err().field,
            "options.flags"
        );
        let mut t = t;
        t.n_goals = 1; // goal 1 is non-zero past the count
        assert_eq!(t.validate().unwrap_err().index, Some(1));
        t.n_goals = 33;
        assert_eq!(t.validate().unwrap_err().field, "n_goals");
    }

    /// The one rule of a task's goals (gdgr_core::first_duplicate: within SAME_GOAL_DISTANCE)
    /// on the wire: a goal listed twice is refused naming both entries; one goal is a task.
    #[test]
    fn adaptation_task_goals_are_distinct() {
        let dup = [[1.0, 2.0], [-1.0, 0.5], [1.0, 2.0]];
        let e = GrTask::new(7, 9, &dup, GrTaskOptions::default()).unwrap_err();
        assert_eq!(
            (e.field, e.index, e.problem.clone()),
            (
                "goals",
                Some(2),
                crate::error::Problem::Duplicate { first: 0 }
            )
        );
        assert_eq!(e.to_string(), "GrTask.goals[2]: repeats entry 0");
        // nearer than SAME_GOAL_DISTANCE is the same goal, as everywhere else
        let near = [
            [1.0, 2.0],
            [1.0 + gdgr_core::consts::SAME_GOAL_DISTANCE / 2.0, 2.0],
        ];
        let e = GrTask::new(7, 9, &near, GrTaskOptions::default()).unwrap_err();
        assert_eq!(
            (e.index, e.problem),
            (Some(1), crate::error::Problem::Duplicate { first: 0 })
        );
        GrTask::new(7, 9, &dup[..1], GrTaskOptions::default()).unwrap();
        // raw bytes as the receiver sees them: validate() refuses the copy too
        let mut t = GrTask::new(7, 9, &dup[..2], GrTaskOptions::default()).unwrap();
        t.n_goals = 3;
        t.goals[2] = t.goals[1];
        assert_eq!(
            t.validate().unwrap_err().problem,
            crate::error::Problem::Duplicate { first: 1 }
        );
    }

    #[test]
    fn decision_validation() {
        decision(0).validate().unwrap();
        let r = AdaptationDecision::new(
            3,
            DecisionKind::Refused,
            Some(RefusalReason::InWall),
            0.0,
            0,
            0.0,
            5,
        )
        .unwrap();
        assert_eq!(r.kind(), Ok(DecisionKind::Refused));
        assert_eq!(r.refusal(), Ok(Some(RefusalReason::InWall)));
        assert_eq!(decision(0).refusal(), Ok(None));
        let e =
            AdaptationDecision::new(3, DecisionKind::Refused, None, 0.0, 0, 0.0, 5).unwrap_err();
        assert_eq!(e.field, "refusal");
        let e = AdaptationDecision::new(
            3,
            DecisionKind::FineTuned,
            Some(RefusalReason::Internal),
            0.5,
            1,
            1.0,
            5,
        )
        .unwrap_err();
        assert_eq!(e.field, "refusal");
        let e =
            AdaptationDecision::new(3, DecisionKind::CacheHit, None, 1.01, 1, 1.0, 5).unwrap_err();
        assert_eq!(e.field, "success_rate");
        let mut d = decision(0);
        d.kind = 0;
        assert_eq!(d.validate().unwrap_err().field, "kind");
    }

    #[test]
    fn reply_validation() {
        let r = AdaptationReply::new(9, &[decision(0), decision(1)]).unwrap();
        assert_eq!(r.decisions().len(), 2);
        let e = AdaptationReply::new(9, &[decision(0), decision(0)]).unwrap_err();
        assert_eq!(
            (e.message, e.field, e.index),
            ("AdaptationReply.decisions", "goal_index", Some(1))
        );
        let mut bad = r;
        bad.decisions[1].mean_steps = f32::NAN;
        let e = bad.validate().unwrap_err();
        assert_eq!((e.field, e.index), ("mean_steps", Some(1)));
        let mut bad = r;
        bad.n_goals = 40;
        assert_eq!(bad.validate().unwrap_err().field, "n_goals");
    }
}
