//! The small enums that travel as `u8` codes.
//!
//! Messages store them as a raw `u8`, never as a Rust enum: a peer can write any byte into shared
//! memory, and reading an out-of-range enum would be undefined behaviour. Convert with `TryFrom<u8>`
//! (which `validate()` does for you); zero is never a valid code, so an all-zero sample is caught.
//! Every one is defined with gdgr-core's [`code_enum!`](gdgr_core::code_enum); the decision
//! vocabulary ([`DecisionKind`], [`RefusalReason`]) lives in gdgr-core itself.

use gdgr_core::code_enum;

/// How the adaptation worker produced the policy for one goal: the system's one decision type,
/// carried as its [`DecisionKind::code`].
pub use gdgr_core::DecisionKind;
/// Why the adaptation worker refused a goal: the system's one refusal type, carried as its
/// [`RefusalReason::code`], or [`NO_REFUSAL_CODE`] for a decision that is not a refusal.
pub use gdgr_core::{NO_REFUSAL_CODE, RefusalReason};

code_enum! {
    /// Which kind of process sent a heartbeat.
    pub enum ProcessKind {
        Simulator = 1,
        Learner = 2,
        Adapter = 3,
        Recognizer = 4,
        Supervisor = 5,
        Store = 6,
        Cli = 7,
        /// Test harnesses and helpers such as `ipc-echo`.
        Test = 8,
        /// `gdgr-gateway`: a host's services across zenoh.
        Gateway = 9,
    }
}

code_enum! {
    /// The life-cycle state a heartbeat reports.
    pub enum ProcessState {
        Starting = 1,
        Ready = 2,
        Busy = 3,
        Draining = 4,
        Stopping = 5,
        Failed = 6,
    }
}

code_enum! {
    /// How the store owner handled a task outcome.
    pub enum AckStatus {
        Stored = 1,
        /// Already stored (the recognizer retried); nothing changed.
        Duplicate = 2,
        /// Not stored; the store owner logs why.
        Rejected = 3,
        /// Valid, but the store keeps no record of it: the outcome of a task the store owner
        /// never adapted (started at the recognizer, `gdgr feed`). Not an error.
        NotKept = 4,
    }
}

code_enum! {
    /// How a service answered a request that starts work (a recognition task, an observed agent).
    pub enum RequestStatus {
        /// Taken: the work starts now.
        Accepted = 1,
        /// The same task id is already running or done; nothing new started.
        Duplicate = 2,
        /// Not taken; the server logs why.
        Rejected = 3,
    }
}

code_enum! {
    /// Why the recognizer rejected a [`crate::RecognitionTask`] ([`crate::TaskAck::reason`]).
    pub enum TaskRejection {
        /// The task's domain hash is not the one the recognizer's policies were trained for.
        Domain = 1,
        /// A goal is not in a free cell of the map (in a wall or outside the map).
        GoalNotFree = 2,
        /// The goals were refused for another reason (the recognizer logs it).
        Goals = 3,
        /// A policy id is not exported in the store (or its export does not load).
        Policy = 4,
    }
}

code_enum! {
    /// Which agent the simulator runs for a live feed.
    pub enum AgentKind {
        /// The expert controller (BFS path + PD law) with Gaussian action noise.
        Expert = 1,
        /// The goal-conditioned policy, sampling stochastically.
        GcPolicy = 2,
        /// The zoo's waypoint agent (8-connected A*, pure pursuit, its own speed profile) with
        /// Gaussian action noise: not our controller, not our policy.
        Waypoint = 3,
        /// The zoo's detour agent (a wrong room first, hesitations) with Gaussian action noise.
        Detour = 4,
    }
}

code_enum! {
    /// What the supervisor knows of one child process.
    pub enum Health {
        /// Running and beating.
        Up = 1,
        /// Started, no heartbeat yet.
        Starting = 2,
        /// Exited or killed; waiting out the restart backoff.
        Restarting = 3,
        /// Running but silent for longer than the heartbeat timeout.
        Hung = 4,
        /// Given up on (restart limit reached) or stopped.
        Down = 5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_zero_is_invalid() {
        for &k in DecisionKind::ALL {
            assert_eq!(DecisionKind::try_from(k.code()), Ok(k));
        }
        for &k in RefusalReason::ALL {
            assert_eq!(RefusalReason::from_wire(u8::from(k)), Ok(Some(k)));
        }
        assert_eq!(RefusalReason::from_wire(NO_REFUSAL_CODE), Ok(None));
        for &k in ProcessKind::ALL {
            assert_eq!(ProcessKind::try_from(k.code()), Ok(k));
        }
        for &k in ProcessState::ALL {
            assert_eq!(ProcessState::try_from(k.code()), Ok(k));
        }
        for &k in AckStatus::ALL {
            assert_eq!(AckStatus::try_from(k.code()), Ok(k));
        }
        assert_eq!(
            RefusalReason::from_wire(0),
            Err(crate::UnknownCode {
                kind: "RefusalReason",
                code: 0
            })
        );
        assert!(DecisionKind::try_from(0).is_err());
        assert!(ProcessState::try_from(200).is_err());
    }
}
