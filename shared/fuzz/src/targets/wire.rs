//! Every wire message of gdgr-msg as raw bytes (see [`crate::wire`] for how bytes become a
//! message without unsafe code), through `Validate::validate`, the check every receiver
//! (`gdgr_msg::ports`) runs before handing a sample on, and, when it passes, the accessors the
//! receiving services read the message with (which must not panic on anything validation let
//! through). The weights sample is its header plus the rest of the input as the `[f32]` payload,
//! through `validate_payload`.

use std::hint::black_box;

use gdgr_core::{DecisionKind, RefusalReason};
use gdgr_msg::{
    AckStatus, AdaptationDecision, AdaptationReply, AgentKind, AgentRequest, ChildStatus,
    DemoRequest, DemoRow, DomainProgress, DomainProgressEntry, DomainTrainRequest,
    DomainTrainStatus, FeedObservation, GrTask, GrTaskOptions, Health, Heartbeat, OutcomeAck,
    OutcomeCounts, OutcomeTimings, PolicyWeightsHeader, Posterior, ProcessKind, ProcessState,
    RecognitionTask, RequestStatus, StoreSummary, SupervisorStatus, TaskAck, TaskOutcome,
    Transition, TransitionChunk, Validate,
};

use super::Target;
use crate::mutate::InputKind;
use crate::wire::Wire;

/// One target per message: `wire-<name>`, seeds = valid messages' bytes.
macro_rules! wire_targets {
    ($( $name:literal => $t:ty, [$($seed:expr),+ $(,)?], |$m:ident| $after:block ;)+) => {
        pub fn targets() -> Vec<Target> {
            vec![$(
                Target {
                    name: concat!("wire-", $name),
                    about: concat!(
                        "the wire message ", stringify!($t),
                        " from raw bytes: validate, then its accessors"
                    ),
                    kind: InputKind::Binary,
                    seeds: || Ok(vec![$($seed.to_bytes()),+]),
                    harness: || Box::new(|input: &[u8]| {
                        let $m = <$t>::from_bytes(input);
                        if black_box($m.validate()).is_ok() $after
                    }),
                }
            ),+]
        }
    };
}

wire_targets! {
    "feed-observation" => FeedObservation, [seed_observation(), seed_observation_end()], |m| {
        black_box((m.action(), m.is_end_of_trace(), m.is_aborted()));
    };
    "posterior" => Posterior, [seed_posterior()], |m| {
        black_box((m.probabilities(), m.is_final()));
    };
    "heartbeat" => Heartbeat, [seed_heartbeat()], |m| {
        let _ = black_box((m.kind(), m.state()));
    };
    "task-outcome" => TaskOutcome, [seed_outcome()], |m| {
        black_box((m.true_goal(), m.is_correct(), m.final_posterior()));
    };
    "outcome-ack" => OutcomeAck, [OutcomeAck::new(7, AckStatus::Stored)], |m| {
        let _ = black_box(m.status());
    };
    "recognition-task" => RecognitionTask, [seed_recognition_task()], |m| {
        black_box((m.agent(), m.goals(), m.policy_ids(), m.true_goal()));
    };
    "task-ack" => TaskAck, [TaskAck::new(7, RequestStatus::Accepted, 100)], |m| {
        let _ = black_box(m.status());
    };
    "agent-request" => AgentRequest, [seed_agent_request()], |m| {
        let _ = black_box(m.kind());
    };
    "gr-task" => GrTask, [seed_gr_task()], |m| {
        black_box(m.goals());
    };
    "adaptation-decision" => AdaptationDecision, [seed_decision(0)], |m| {
        let _ = black_box((m.kind(), m.refusal()));
    };
    "adaptation-reply" => AdaptationReply, [seed_reply()], |m| {
        for d in m.decisions() {
            let _ = black_box((d.kind(), d.refusal()));
        }
    };
    "demo-request" => DemoRequest, [*seed_demo()], |m| {
        black_box((m.goals(), m.agent(), m.observer_weight()));
        for r in m.rows() {
            black_box((r.step(), r.action()));
        }
    };
    "child-status" => ChildStatus, [seed_child()], |m| {
        let _ = black_box((m.kind(), m.state(), m.health()));
    };
    "supervisor-status" => SupervisorStatus, [seed_supervisor()], |m| {
        for c in m.children() {
            let _ = black_box((c.kind(), c.state(), c.health()));
        }
    };
    "store-summary" => StoreSummary, [seed_store_summary()], |m| {
        black_box(m);
    };
    "transition" => Transition, [seed_transition(0)], |m| {
        black_box((m.is_terminated(), m.is_truncated()));
    };
    "transition-chunk" => TransitionChunk, [seed_chunk()], |m| {
        for t in m.as_slice() {
            black_box((t.is_terminated(), t.is_truncated()));
        }
    };
    "policy-weights" => WeightsSample, [seed_weights()], |m| {
        black_box(m);
    };
    "domain-train-request" => DomainTrainRequest, [seed_domain_train_request()], |m| {
        black_box((m.dir(), m.is_transfer()));
    };
    "domain-train-status" => DomainTrainStatus, [seed_domain_train_status()], |m| {
        black_box((m.reason(), m.state_name()));
    };
    "domain-progress" => DomainProgress, [seed_domain_progress()], |m| {
        for e in m.entries() {
            black_box((e.stage_name(), e.trainer_name()));
        }
    };
}

pub fn seed_domain_train_request() -> DomainTrainRequest {
    DomainTrainRequest::new(0x2abd, 7, 20_000, true, "/tmp/gdgr-state/domain-jobs/2abd")
        .expect("a valid domain training request")
}

pub fn seed_domain_train_status() -> DomainTrainStatus {
    DomainTrainStatus::new(
        &seed_domain_train_request(),
        DomainTrainStatus::RUNNING,
        4000,
        12_000_000,
        0.4,
        "training",
    )
    .expect("a valid domain training status")
}

pub fn seed_domain_progress() -> DomainProgress {
    let e = DomainProgressEntry {
        domain_hash: 0x2abd,
        updates: 4000,
        budget_updates: 20_000,
        elapsed_micros: 12_000_000,
        success_rate: 0.4,
        stage: DomainProgressEntry::TRANSFER,
        trainer: DomainProgressEntry::TRAINER_LEARNER,
        map_name: gdgr_msg::AgentName::new("two_corridors").expect("a valid name"),
        ..Default::default()
    };
    DomainProgress::new(1_000_000, 3, &[e]).expect("a valid progress")
}

/// A weights sample as one input: the header, then the payload's f32 (little-endian).
pub struct WeightsSample {
    pub header: PolicyWeightsHeader,
    pub weights: Vec<f32>,
}

impl Wire for WeightsSample {
    fn decode(b: &mut crate::wire::Bytes<'_>) -> Self {
        let header = PolicyWeightsHeader::decode(b);
        let weights = b
            .rest()
            .chunks(4)
            .map(|c| {
                let mut w = [0u8; 4];
                w[..c.len()].copy_from_slice(c);
                f32::from_le_bytes(w)
            })
            .collect();
        Self { header, weights }
    }
    fn encode(&self, out: &mut Vec<u8>) {
        self.header.encode(out);
        for w in &self.weights {
            w.encode(out);
        }
    }
}

impl Validate for WeightsSample {
    fn validate(&self) -> Result<(), gdgr_msg::ValidationError> {
        self.header.validate_payload(&self.weights)
    }
}

const STATE: [f32; 4] = [-3.5, 3.25, 0.5, -0.75];
const GOALS: [[f32; 2]; 3] = [[-1.0, 1.0], [2.0, 2.0], [-2.0, -2.0]];

pub fn seed_observation() -> FeedObservation {
    FeedObservation::new(7, 3, STATE, Some([0.5, -1.0]), 0).expect("a valid observation")
}

pub fn seed_observation_end() -> FeedObservation {
    let mut o = FeedObservation::new(7, 4, STATE, None, 0).expect("a valid observation");
    o.flags = 1;
    o
}

pub fn seed_posterior() -> Posterior {
    Posterior::new(7, 12, &[0.25, 0.5, 0.25]).expect("a valid posterior")
}

pub fn seed_heartbeat() -> Heartbeat {
    Heartbeat::new(
        ProcessKind::Recognizer,
        0,
        4242,
        9,
        1_000_000,
        ProcessState::Ready,
    )
    .expect("a valid heartbeat")
}

pub fn seed_outcome() -> TaskOutcome {
    TaskOutcome::new(
        7,
        &[0.1, 0.8, 0.1],
        Some(1),
        OutcomeCounts {
            n_observations: 120,
            settled_after: 30,
            n_rejected: 2,
        },
        OutcomeTimings {
            adaptation_micros: 1000,
            recognition_micros: 2000,
            wall_micros: 5000,
        },
    )
    .expect("a valid outcome")
}

pub fn seed_recognition_task() -> RecognitionTask {
    RecognitionTask::new(7, 0xdead_beef, &GOALS, &[11, 12, 13], Some(1), 1500, 0)
        .and_then(|t| t.with_agent("pd-expert"))
        .expect("a valid recognition task")
}

pub fn seed_agent_request() -> AgentRequest {
    AgentRequest::new(
        7,
        AgentKind::Expert,
        [-3.5, 3.5],
        [2.0, 2.0],
        0.1,
        42,
        1000,
        500.0,
    )
    .expect("a valid agent request")
}

pub fn seed_gr_task() -> GrTask {
    let options = GrTaskOptions {
        success_threshold: 0.8,
        eval_episodes: 20,
        fine_tune_steps: 5000,
        flags: 0,
    };
    GrTask::new(7, 0xdead_beef, &GOALS, options).expect("a valid adaptation task")
}

pub fn seed_decision(goal_index: u32) -> AdaptationDecision {
    AdaptationDecision::new(
        goal_index,
        DecisionKind::ZeroShot,
        None,
        0.9,
        20,
        80.0,
        1234,
    )
    .expect("a valid decision")
}

pub fn seed_reply() -> AdaptationReply {
    let refused = AdaptationDecision::new(
        2,
        DecisionKind::Refused,
        Some(RefusalReason::InWall),
        0.0,
        0,
        0.0,
        10,
    )
    .expect("a valid refusal");
    AdaptationReply::new(7, &[seed_decision(0), seed_decision(1), refused]).expect("a valid reply")
}

pub fn seed_demo() -> Box<DemoRequest> {
    let rows: Vec<DemoRow> = (0..5)
        .map(|k| DemoRow::new(Some(k), STATE, (k % 2 == 0).then_some([0.5, 0.5])))
        .collect();
    DemoRequest::new(7, "pd-expert", &GOALS, &rows, 0.5, Some(0.25)).expect("a valid demo")
}

pub fn seed_child() -> ChildStatus {
    ChildStatus {
        uptime_millis: 5000,
        last_beat_age_millis: 100,
        pid: 4242,
        instance: 0,
        restarts: 1,
        last_exit_code: -1,
        kind: ProcessKind::Adapter.code(),
        state: ProcessState::Ready.code(),
        health: Health::Up.code(),
        reserved: [0; 5],
    }
}

pub fn seed_supervisor() -> SupervisorStatus {
    let mut other = seed_child();
    other.kind = ProcessKind::Simulator.code();
    other.state = 0;
    SupervisorStatus::new(1_000_000, 10, 4200, &[seed_child(), other])
        .expect("a valid supervisor status")
}

pub fn seed_store_summary() -> StoreSummary {
    StoreSummary {
        timestamp_micros: 1_000_000,
        domains: 1,
        gc_policies: 1,
        goal_evals: 12,
        goal_policies: 3,
        tasks: 5,
        experiences: 5,
        latest_gc_version: 1,
        size_bytes: 1 << 20,
        schema_version: 2,
        reserved: 0,
    }
}

pub fn seed_transition(k: u32) -> Transition {
    Transition::new(
        3,
        k,
        STATE,
        [2.0, 2.0],
        [0.5, -0.5],
        -1.0,
        STATE,
        false,
        k == 3,
    )
    .expect("a valid transition")
}

pub fn seed_chunk() -> TransitionChunk {
    let t: Vec<Transition> = (0..4).map(seed_transition).collect();
    TransitionChunk::new(1, 2, 3, &t).expect("a valid chunk")
}

pub fn seed_weights() -> WeightsSample {
    let weights: Vec<f32> = (0..16).map(|i| i as f32 * 0.125 - 1.0).collect();
    let header = PolicyWeightsHeader::for_weights(3, 99, &weights).expect("valid weights");
    WeightsSample { header, weights }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_seed_is_valid() {
        // A seed the validator refuses would only fuzz its first check.
        for t in targets() {
            let seeds = (t.seeds)().unwrap();
            for s in seeds {
                let ok = match t.name {
                    "wire-feed-observation" => FeedObservation::from_bytes(&s).validate(),
                    "wire-posterior" => Posterior::from_bytes(&s).validate(),
                    "wire-heartbeat" => Heartbeat::from_bytes(&s).validate(),
                    "wire-task-outcome" => TaskOutcome::from_bytes(&s).validate(),
                    "wire-outcome-ack" => OutcomeAck::from_bytes(&s).validate(),
                    "wire-recognition-task" => RecognitionTask::from_bytes(&s).validate(),
                    "wire-task-ack" => TaskAck::from_bytes(&s).validate(),
                    "wire-agent-request" => AgentRequest::from_bytes(&s).validate(),
                    "wire-gr-task" => GrTask::from_bytes(&s).validate(),
                    "wire-adaptation-decision" => AdaptationDecision::from_bytes(&s).validate(),
                    "wire-adaptation-reply" => AdaptationReply::from_bytes(&s).validate(),
                    "wire-demo-request" => DemoRequest::from_bytes(&s).validate(),
                    "wire-child-status" => ChildStatus::from_bytes(&s).validate(),
                    "wire-supervisor-status" => SupervisorStatus::from_bytes(&s).validate(),
                    "wire-store-summary" => StoreSummary::from_bytes(&s).validate(),
                    "wire-transition" => Transition::from_bytes(&s).validate(),
                    "wire-transition-chunk" => TransitionChunk::from_bytes(&s).validate(),
                    "wire-policy-weights" => WeightsSample::from_bytes(&s).validate(),
                    "wire-domain-train-request" => DomainTrainRequest::from_bytes(&s).validate(),
                    "wire-domain-train-status" => DomainTrainStatus::from_bytes(&s).validate(),
                    "wire-domain-progress" => DomainProgress::from_bytes(&s).validate(),
                    other => panic!("no seed check for {other}"),
                };
                ok.unwrap_or_else(|e| panic!("{}: seed refused: {e}", t.name));
            }
        }
    }
}
