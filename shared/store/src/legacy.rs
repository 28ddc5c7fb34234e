//! Older record formats this build still reads (see [`Record::decode_older`]): their layouts,
//! frozen, and the conversion to the current records. Nothing writes them any more; a record
//! read in an old format is written in the current one the next time it is written.
//!
//! Format 1 of [`TaskRecord`] and [`AdaptedTask`]: a decision had no refusal field; the adapter
//! put the reason at the start of the note, `"[InWall] goal (...) is inside a wall..."`, spelled
//! as the reason's Rust variant name (the old `format!("[{:?}] ")`). The reader takes the reason
//! from that prefix and strips it from the note; a refused decision without a known prefix is
//! [`RefusalReason::Internal`], which is what the adapter replied for it before.
//!
//! [`Record::decode_older`]: crate::records::Record::decode_older

use gdgr_core::Goal;
use serde::{Deserialize, Serialize};

use crate::adapted::{AdaptedState, AdaptedTask};
use crate::records::{
    DecisionKind, DomainId, Experience, GoalDecision, GoalEval, PosteriorSample, RefusalReason,
    TaskProducts, TaskRecord, TaskTimings,
};

/// The note prefixes of format 1, as the adapter spelled them.
pub const FORMAT1_REASON_TAGS: [(&str, RefusalReason); 8] = [
    ("[OutOfBounds]", RefusalReason::OutOfBounds),
    ("[InWall]", RefusalReason::InWall),
    ("[Unreachable]", RefusalReason::Unreachable),
    ("[BudgetExhausted]", RefusalReason::BudgetExhausted),
    ("[FineTuneForbidden]", RefusalReason::FineTuneForbidden),
    ("[UnknownDomain]", RefusalReason::UnknownDomain),
    ("[ShuttingDown]", RefusalReason::ShuttingDown),
    ("[Internal]", RefusalReason::Internal),
];

/// A decision of format 1: the reason only in the note.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalDecisionV1 {
    pub goal: Goal,
    pub kind: DecisionKind,
    pub success_rate: f32,
    pub episodes: u32,
    pub mean_steps: f32,
    pub elapsed_s: f32,
    pub note: String,
}

impl From<GoalDecisionV1> for GoalDecision {
    fn from(d: GoalDecisionV1) -> Self {
        let (refusal, note) = if d.kind == DecisionKind::Refused {
            match FORMAT1_REASON_TAGS
                .iter()
                .find(|(tag, _)| d.note.starts_with(tag))
            {
                Some((tag, r)) => {
                    let rest = &d.note[tag.len()..];
                    (Some(*r), rest.strip_prefix(' ').unwrap_or(rest).to_string())
                }
                None => (Some(RefusalReason::Internal), d.note),
            }
        } else {
            (None, d.note)
        };
        GoalDecision {
            goal: d.goal,
            kind: d.kind,
            refusal,
            success_rate: d.success_rate,
            episodes: d.episodes,
            mean_steps: d.mean_steps,
            elapsed_s: d.elapsed_s,
            note,
        }
    }
}

/// A task record of format 1 (its decisions are [`GoalDecisionV1`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRecordV1 {
    pub domain: DomainId,
    pub gc_version: Option<u32>,
    pub goals: Vec<Goal>,
    pub decisions: Vec<GoalDecisionV1>,
    pub recognized: Option<u32>,
    pub true_goal: Option<u32>,
    pub observed_steps: u32,
    pub posterior: Vec<PosteriorSample>,
    pub timings: TaskTimings,
    pub created_at_ms: u64,
    pub label: String,
    pub products: TaskProducts,
}

impl From<TaskRecordV1> for TaskRecord {
    fn from(t: TaskRecordV1) -> Self {
        TaskRecord {
            domain: t.domain,
            gc_version: t.gc_version,
            goals: t.goals,
            decisions: t.decisions.into_iter().map(GoalDecision::from).collect(),
            recognized: t.recognized,
            true_goal: t.true_goal,
            observed_steps: t.observed_steps,
            posterior: t.posterior,
            timings: t.timings,
            created_at_ms: t.created_at_ms,
            label: t.label,
            products: t.products,
        }
    }
}

/// An adapted task of format 1 (its task is a [`TaskRecordV1`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptedTaskV1 {
    pub wire_id: u64,
    pub task: TaskRecordV1,
    pub goal_evals: Vec<GoalEval>,
    pub policy_ids: Vec<u64>,
    pub experiences: Vec<Experience>,
    pub state: AdaptedState,
    pub adapted_at_ms: u64,
}

impl From<AdaptedTaskV1> for AdaptedTask {
    fn from(a: AdaptedTaskV1) -> Self {
        AdaptedTask {
            wire_id: a.wire_id,
            task: a.task.into(),
            goal_evals: a.goal_evals,
            policy_ids: a.policy_ids,
            experiences: a.experiences,
            state: a.state,
            adapted_at_ms: a.adapted_at_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v1(kind: DecisionKind, note: &str) -> GoalDecisionV1 {
        GoalDecisionV1 {
            goal: Goal([1.0, 2.0]),
            kind,
            success_rate: 0.0,
            episodes: 0,
            mean_steps: 0.0,
            elapsed_s: 0.5,
            note: note.into(),
        }
    }

    #[test]
    fn the_reason_comes_from_the_note_prefix() {
        for (tag, r) in FORMAT1_REASON_TAGS {
            let d = GoalDecision::from(v1(DecisionKind::Refused, &format!("{tag} why")));
            assert_eq!((d.refusal, d.note.as_str()), (Some(r), "why"));
        }
        // no (known) prefix: the adapter replied Internal for it
        let d = GoalDecision::from(v1(DecisionKind::Refused, "[Nope] fine-tuning failed"));
        assert_eq!(d.refusal, Some(RefusalReason::Internal));
        assert_eq!(d.note, "[Nope] fine-tuning failed");
        // a decision that is not a refusal keeps its note as it is
        let d = GoalDecision::from(v1(DecisionKind::ZeroShot, "[InWall] looks like a tag"));
        assert_eq!(d.refusal, None);
        assert_eq!(d.note, "[InWall] looks like a tag");
    }
}
