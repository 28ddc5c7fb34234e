//! Wire messages from bytes, safely: every message of gdgr-msg is `#[repr(C)]` plain old data
//! whose fields are integers and floats (codes and flags are `u8`/`u32` fields, never `bool` or
//! an enum), so every bit pattern is a value. [`Wire::decode`] fills a message field by field,
//! in declaration order, from little-endian bytes (missing bytes read as zero: a zeroed value with
//! the bytes copied in) — the same bytes the type's memory holds, since the layouts have no
//! padding (the test `encoded_size_is_the_layout` checks `encode(x).len() == size_of::<T>()` for
//! every type, and the struct literals fail to compile if a field is added). No unsafe code.

use gdgr_msg::{
    AdaptationDecision, AdaptationReply, AgentName, AgentRequest, ChildStatus, DemoRequest,
    DemoRow, DomainProgress, DomainProgressEntry, DomainReport, DomainTrainRequest,
    DomainTrainStatus, FeedObservation, GrTask, GrTaskOptions, Heartbeat, OutcomeAck,
    PolicyWeightsHeader, Posterior, RecognitionTask, StoreSummary, SupervisorStatus, TaskAck,
    TaskOutcome, Transition, TransitionChunk,
};

/// Reads little-endian bytes; past the end, zeros.
pub struct Bytes<'a> {
    rest: &'a [u8],
}

impl<'a> Bytes<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { rest: bytes }
    }

    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.rest.len());
        out[..n].copy_from_slice(&self.rest[..n]);
        self.rest = &self.rest[n..];
        out
    }

    /// What is left after a message (a weights sample's payload).
    pub fn rest(&self) -> &'a [u8] {
        self.rest
    }
}

/// A wire type built from, and written to, its bytes.
pub trait Wire: Sized {
    fn decode(b: &mut Bytes<'_>) -> Self;
    fn encode(&self, out: &mut Vec<u8>);

    fn from_bytes(bytes: &[u8]) -> Self {
        Self::decode(&mut Bytes::new(bytes))
    }

    fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }
}

macro_rules! wire_number {
    ($($t:ty),*) => {$(
        impl Wire for $t {
            fn decode(b: &mut Bytes<'_>) -> Self {
                <$t>::from_le_bytes(b.take())
            }
            fn encode(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}

wire_number!(u8, u16, u32, u64, i32, f32);

impl<T: Wire, const N: usize> Wire for [T; N] {
    fn decode(b: &mut Bytes<'_>) -> Self {
        std::array::from_fn(|_| T::decode(b))
    }
    fn encode(&self, out: &mut Vec<u8>) {
        for x in self {
            x.encode(out);
        }
    }
}

/// A struct's fields in declaration order (struct literals evaluate in the order written).
macro_rules! wire_struct {
    ($t:ident { $($f:ident),* $(,)? }) => {
        impl Wire for $t {
            fn decode(b: &mut Bytes<'_>) -> Self {
                $t { $($f: Wire::decode(b)),* }
            }
            fn encode(&self, out: &mut Vec<u8>) {
                $(self.$f.encode(out);)*
            }
        }
    };
}

impl Wire for AgentName {
    fn decode(b: &mut Bytes<'_>) -> Self {
        AgentName(Wire::decode(b))
    }
    fn encode(&self, out: &mut Vec<u8>) {
        self.0.encode(out);
    }
}

wire_struct!(GrTaskOptions {
    success_threshold,
    eval_episodes,
    fine_tune_steps,
    flags
});
wire_struct!(GrTask {
    task_id,
    domain_hash,
    goals,
    n_goals,
    options,
    maze_width,
    maze_height,
    reserved,
    maze_walls,
    maze_name
});
wire_struct!(DomainReport {
    elapsed_micros,
    train_updates,
    budget_updates,
    success_rate,
    best_zero_shot,
    eval_episodes,
    decision,
    cache_hit,
    pending,
    trainer
});
wire_struct!(AdaptationDecision {
    elapsed_micros,
    goal_index,
    episodes,
    success_rate,
    mean_steps,
    kind,
    refusal,
    reserved,
    policy_id
});
wire_struct!(AdaptationReply {
    task_id,
    n_goals,
    reserved,
    decisions,
    domain
});
wire_struct!(DemoRow {
    step,
    state,
    action,
    flags,
    reserved
});
wire_struct!(DemoRequest {
    task_id,
    n_rows,
    flags,
    agent,
    policy_weight,
    observer_weight,
    n_goals,
    reserved,
    goals,
    rows
});
wire_struct!(Heartbeat {
    seq,
    timestamp_micros,
    pid,
    instance,
    kind,
    state,
    reserved
});
wire_struct!(FeedObservation {
    task_id,
    step,
    state,
    action,
    has_action,
    flags,
    reserved,
    seq
});
wire_struct!(TaskOutcome {
    task_id,
    n_observations,
    adaptation_micros,
    recognition_micros,
    wall_micros,
    n_goals,
    recognized_goal,
    true_goal,
    confidence,
    settled_after,
    n_rejected,
    final_posterior
});
wire_struct!(OutcomeAck {
    task_id,
    status,
    reserved
});
wire_struct!(Posterior {
    task_id,
    step,
    n_goals,
    argmax,
    entropy,
    flags,
    probabilities
});
wire_struct!(ChildStatus {
    uptime_millis,
    last_beat_age_millis,
    pid,
    instance,
    restarts,
    last_exit_code,
    kind,
    state,
    health,
    reserved
});
wire_struct!(SupervisorStatus {
    timestamp_micros,
    started_micros,
    pid,
    n_children,
    children
});
wire_struct!(DomainTrainRequest {
    domain_hash,
    job_id,
    budget_updates,
    mode,
    reserved,
    dir_len,
    dir
});
wire_struct!(DomainTrainStatus {
    domain_hash,
    job_id,
    updates,
    budget_updates,
    elapsed_micros,
    success_rate,
    state,
    reserved,
    reason_len,
    reason
});
wire_struct!(DomainProgressEntry {
    domain_hash,
    updates,
    budget_updates,
    elapsed_micros,
    success_rate,
    stage,
    trainer,
    reserved,
    map_name
});
wire_struct!(DomainProgress {
    timestamp_micros,
    known_domains,
    n_entries,
    entries
});
wire_struct!(StoreSummary {
    timestamp_micros,
    domains,
    gc_policies,
    goal_evals,
    goal_policies,
    tasks,
    experiences,
    latest_gc_version,
    size_bytes,
    schema_version,
    reserved
});
wire_struct!(RecognitionTask {
    task_id,
    domain_hash,
    adaptation_micros,
    policy_ids,
    goals,
    n_goals,
    true_goal,
    flags,
    reserved,
    agent
});
wire_struct!(TaskAck {
    task_id,
    n_steps,
    status,
    reason,
    reserved
});
wire_struct!(AgentRequest {
    task_id,
    seed,
    start,
    goal,
    noise,
    rate_hz,
    max_steps,
    observe_every,
    kind,
    with_actions,
    reserved,
    domain_hash
});
wire_struct!(Transition {
    episode_id,
    obs,
    desired_goal,
    action,
    next_obs,
    reward,
    step_in_episode,
    terminated,
    truncated,
    reserved
});
wire_struct!(TransitionChunk {
    policy_version,
    chunk_seq,
    worker_id,
    len,
    transitions
});
wire_struct!(PolicyWeightsHeader {
    version,
    n_params,
    checksum,
    layout_id,
    reserved
});

#[cfg(test)]
mod tests {
    use super::*;
    use gdgr_msg::Validate;

    fn layout<T: Wire + Default + Copy>(name: &str) {
        let n = T::default().to_bytes().len();
        assert_eq!(n, size_of::<T>(), "{name}: encoded size != size_of");
    }

    #[test]
    fn encoded_size_is_the_layout() {
        layout::<GrTaskOptions>("GrTaskOptions");
        layout::<AdaptationDecision>("AdaptationDecision");
        layout::<DemoRow>("DemoRow");
        layout::<Heartbeat>("Heartbeat");
        layout::<FeedObservation>("FeedObservation");
        layout::<TaskOutcome>("TaskOutcome");
        layout::<OutcomeAck>("OutcomeAck");
        layout::<Posterior>("Posterior");
        layout::<ChildStatus>("ChildStatus");
        layout::<StoreSummary>("StoreSummary");
        layout::<TaskAck>("TaskAck");
        layout::<AgentRequest>("AgentRequest");
        layout::<Transition>("Transition");
        layout::<PolicyWeightsHeader>("PolicyWeightsHeader");
        // no Default (a request always names its job folder): their seeds
        let r = crate::targets::wire::seed_domain_train_request();
        assert_eq!(r.to_bytes().len(), size_of::<DomainTrainRequest>());
        let st = crate::targets::wire::seed_domain_train_status();
        assert_eq!(st.to_bytes().len(), size_of::<DomainTrainStatus>());
        layout::<DomainProgressEntry>("DomainProgressEntry");
        layout::<DomainProgress>("DomainProgress");
        // The large ones have no Default + Copy bound in common: check the sizes directly.
        for (name, n, want) in [
            (
                "GrTask",
                crate::targets::wire::seed_gr_task().to_bytes().len(),
                size_of::<GrTask>(),
            ),
            (
                "AdaptationReply",
                crate::targets::wire::seed_reply().to_bytes().len(),
                size_of::<AdaptationReply>(),
            ),
            (
                "DemoRequest",
                crate::targets::wire::seed_demo().to_bytes().len(),
                size_of::<DemoRequest>(),
            ),
            (
                "SupervisorStatus",
                crate::targets::wire::seed_supervisor().to_bytes().len(),
                size_of::<SupervisorStatus>(),
            ),
            (
                "RecognitionTask",
                crate::targets::wire::seed_recognition_task()
                    .to_bytes()
                    .len(),
                size_of::<RecognitionTask>(),
            ),
            (
                "TransitionChunk",
                crate::targets::wire::seed_chunk().to_bytes().len(),
                size_of::<TransitionChunk>(),
            ),
        ] {
            assert_eq!(n, want, "{name}: encoded size != size_of");
        }
    }

    #[test]
    fn decode_inverts_encode_and_keeps_validity() {
        let t = crate::targets::wire::seed_recognition_task();
        t.validate().unwrap();
        let back = RecognitionTask::from_bytes(&t.to_bytes());
        assert_eq!(back.to_bytes(), t.to_bytes());
        back.validate().unwrap();
        // Short input: the rest is zero.
        let o = FeedObservation::from_bytes(&[1]);
        assert_eq!(o.task_id, 1);
        assert_eq!(o.step, 0);
    }
}
