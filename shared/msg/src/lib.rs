//! Every message that crosses a gdgr process boundary, the service names and their QoS.
//!
//! gdgr is an actor system: each OS process owns its state and talks to the others only over
//! iceoryx2 zero-copy shared memory. This crate is the whole contract between them:
//!
//! * the messages: `#[repr(C)]` plain data deriving [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend),
//!   with flags and enums stored as raw `u8` codes (a peer can write any byte; a Rust `bool` or
//!   enum with a bad value would be undefined behaviour), explicit reserved bytes instead of
//!   implicit padding, and a versioned iceoryx2 type name (`gdgr.<Type>.v1`): bump it when a layout
//!   changes, and old and new processes refuse to connect instead of misreading each other;
//! * validation: constructors validate and return a [`ValidationError`] naming the field; every
//!   message also has [`Validate::validate`] for what a peer sent, which the receivers in
//!   [`ports`] call on every sample, skipping and counting bad ones;
//! * [`names`]: every service is `gdgr/<instance prefix>/<service>`;
//! * [`qos`]: the settings of every service, in one table;
//! * [`ports`]: thin helpers that open each service with its settings, plus an event service per
//!   data service so receivers block (with a timeout) instead of spinning.
//!
//! | message | service | size (bytes) |
//! |---|---|---|
//! | [`FeedObservation`] | `feed/<task>` | 48 |
//! | [`Transition`] / [`TransitionChunk`] | `transitions` | 72 / 18 456 |
//! | [`PolicyWeightsHeader`] + `[f32]` | `weights` | 32 + 4 n |
//! | [`GrTask`] -> [`AdaptationReply`] ([`AdaptationDecision`]) | `adapt` | 488 -> 1 336 (40) |
//! | [`Posterior`] | `posterior/<task>` | 160 |
//! | [`Heartbeat`] | `heartbeat` | 32 |
//! | [`TaskOutcome`] -> [`OutcomeAck`] | `outcome` | 200 -> 16 |
//! | [`RecognitionTask`] -> [`TaskAck`] | `recognize` | 624 -> 24 |
//! | [`DemoRequest`] ([`DemoRow`]) -> [`OutcomeAck`] | `demo` | 41 320 (40) -> 16 |
//! | [`AgentRequest`] -> [`TaskAck`] | `agent` | 64 -> 24 |
//! | [`SupervisorStatus`] ([`ChildStatus`]) | `status` | 664 (40) |
//! | [`StoreSummary`] | `store-summary` | 80 |
//! | [`DomainTrainRequest`] -> [`DomainTrainStatus`] | `domain-train` | 288 -> 240 |
//! | [`DomainProgress`] ([`DomainProgressEntry`]) | `domain-progress` | 848 (104) |

pub mod carry;
mod check;
pub mod codes;
pub mod error;
pub mod names;
pub mod ports;
pub mod qos;

mod adapt;
mod demo;
mod domain;
mod heartbeat;
mod observation;
mod outcome;
mod posterior;
mod status;
mod task;
mod transition;
mod weights;

pub use adapt::{
    AdaptationDecision, AdaptationReply, DomainReport, GrTask, GrTaskOptions, MAZE_BYTES,
};
pub use codes::{
    AckStatus, AgentKind, DecisionKind, Health, NO_REFUSAL_CODE, ProcessKind, ProcessState,
    RefusalReason, RequestStatus, TaskRejection,
};
pub use demo::{AgentName, DemoRequest, DemoRow, MAX_DEMO_ROWS};
pub use domain::{
    DomainProgress, DomainProgressEntry, DomainTrainRequest, DomainTrainStatus, JOB_DIR_BYTES,
    MAX_ADAPTING, REASON_BYTES,
};
pub use error::{IpcError, NameError, Problem, UnknownCode, ValidationError};
pub use heartbeat::Heartbeat;
pub use names::{ServiceKind, ServiceNames};
pub use observation::FeedObservation;
pub use outcome::{OutcomeAck, OutcomeCounts, OutcomeTimings, TaskOutcome};
pub use ports::{
    Client, Endpoints, Ipc, Message, Pending, Received, Receiver, Rejections, Request, Sender,
    Server, WeightsReceiver, WeightsSample, WeightsSender, create_node, set_iceoryx_log_level,
};
pub use posterior::{POSTERIOR_SUM_TOLERANCE, Posterior};
pub use status::{ChildStatus, MAX_CHILDREN, StoreSummary, SupervisorStatus};
pub use task::{AgentRequest, RecognitionTask, TaskAck};
pub use transition::{CHUNK_CAPACITY, Transition, TransitionChunk};
pub use weights::{MAX_POLICY_PARAMS, PolicyWeights, PolicyWeightsHeader, fnv1a_f32};

/// Re-exported so users name the same iceoryx2 the messages were built against.
pub use iceoryx2;

/// Widths of state, goal and action: defined once, in the domain crate.
pub use gdgr_core::consts::{ACT_DIM, GOAL_DIM, OBS_DIM};
/// Most candidate goals of one recognition task (the domain's rule, defined once).
pub const MAX_GOALS: usize = gdgr_core::consts::MAX_TASK_GOALS;

/// Checks a message a peer sent (or one about to be sent).
pub trait Validate {
    fn validate(&self) -> Result<(), ValidationError>;
}

#[cfg(test)]
mod layout_tests {
    use super::*;
    use core::mem::{align_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(
            (size_of::<FeedObservation>(), align_of::<FeedObservation>()),
            (48, 8)
        );
        assert_eq!(std::mem::offset_of!(FeedObservation, flags), 41);
        assert_eq!(std::mem::offset_of!(FeedObservation, seq), 44);
        assert_eq!((size_of::<Transition>(), align_of::<Transition>()), (72, 8));
        assert_eq!(size_of::<TransitionChunk>(), 24 + 72 * CHUNK_CAPACITY);
        assert_eq!(size_of::<TransitionChunk>(), 18_456);
        assert_eq!(size_of::<PolicyWeightsHeader>(), 32);
        assert_eq!(
            (size_of::<GrTaskOptions>(), align_of::<GrTaskOptions>()),
            (16, 4)
        );
        assert_eq!(size_of::<GrTask>(), 488);
        assert_eq!(size_of::<AdaptationDecision>(), 40);
        assert_eq!(size_of::<AdaptationReply>(), 1336);
        assert_eq!(size_of::<Posterior>(), 160);
        assert_eq!(size_of::<Heartbeat>(), 32);
        assert_eq!(size_of::<TaskOutcome>(), 200);
        assert_eq!(size_of::<RecognitionTask>(), 624);
        assert_eq!((size_of::<DemoRow>(), align_of::<DemoRow>()), (40, 8));
        assert_eq!(size_of::<DemoRequest>(), 360 + 40 * MAX_DEMO_ROWS);
        assert_eq!(std::mem::offset_of!(DemoRequest, goals), 104);
        assert_eq!(std::mem::offset_of!(DemoRequest, rows), 360);
        assert_eq!(size_of::<DemoRequest>(), 41_320);
        assert_eq!(size_of::<TaskAck>(), 24);
        assert_eq!(size_of::<AgentRequest>(), 64);
        assert_eq!(size_of::<ChildStatus>(), 40);
        assert_eq!(size_of::<SupervisorStatus>(), 664);
        assert_eq!(size_of::<StoreSummary>(), 80);
        assert_eq!(size_of::<OutcomeAck>(), 16);
        assert_eq!(size_of::<DomainReport>(), 40);
        assert_eq!(std::mem::offset_of!(DomainReport, pending), 38);
        assert_eq!(size_of::<DomainTrainRequest>(), 288);
        assert_eq!(std::mem::offset_of!(DomainTrainRequest, dir), 32);
        assert_eq!(size_of::<DomainTrainStatus>(), 240);
        assert_eq!(std::mem::offset_of!(DomainTrainStatus, reason), 48);
        assert_eq!(size_of::<DomainProgressEntry>(), 104);
        assert_eq!(size_of::<DomainProgress>(), 848);
    }

    #[test]
    fn type_names_are_versioned() {
        use iceoryx2::prelude::ZeroCopySend;
        // The names iceoryx2 compares when a process opens a service.
        assert_eq!(
            unsafe { FeedObservation::type_name() },
            "gdgr.FeedObservation.v2"
        );
        assert_eq!(
            unsafe { TransitionChunk::type_name() },
            "gdgr.TransitionChunk.v1"
        );
        assert_eq!(
            unsafe { AdaptationReply::type_name() },
            "gdgr.AdaptationReply.v4"
        );
        assert_eq!(unsafe { GrTask::type_name() }, "gdgr.GrTask.v2");
        assert_eq!(
            unsafe { DomainTrainRequest::type_name() },
            "gdgr.DomainTrainRequest.v1"
        );
        assert_eq!(
            unsafe { DomainProgress::type_name() },
            "gdgr.DomainProgress.v1"
        );
        assert_eq!(unsafe { AgentRequest::type_name() }, "gdgr.AgentRequest.v2");
    }
}
