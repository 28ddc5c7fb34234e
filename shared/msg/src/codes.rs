//! The small enums that travel as `u8` codes.
//!
//! Messages store them as a raw `u8`, never as a Rust enum: a peer can write any byte into shared
//! memory, and reading an out-of-range enum would be undefined behaviour. Convert with `TryFrom<u8>`
//! (which `validate()` does for you); zero is never a valid code, so an all-zero sample is caught.

use crate::error::UnknownCode;

macro_rules! code_enum {
    ($(#[$meta:meta])* pub enum $name:ident { $($(#[$vmeta:meta])* $variant:ident = $value:literal,)+ }) => {
        $(#[$meta])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $value,)+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant,)+];

            /// The code byte stored in a message.
            pub const fn code(self) -> u8 {
                self as u8
            }
        }

        impl TryFrom<u8> for $name {
            type Error = UnknownCode;

            fn try_from(code: u8) -> Result<Self, UnknownCode> {
                match code {
                    $($value => Ok($name::$variant),)+
                    _ => Err(UnknownCode { kind: stringify!($name), code }),
                }
            }
        }

        impl From<$name> for u8 {
            fn from(value: $name) -> u8 {
                value as u8
            }
        }
    };
}

/// How the adaptation worker produced the policy for one goal: the system's one decision type,
/// carried as its [`DecisionKind::code`].
pub use gdgr_core::DecisionKind;

code_enum! {
    /// Why the adaptation worker refused a goal. `None` for every decision that is not a refusal.
    pub enum RefusalReason {
        None = 1,
        /// The goal lies outside the maze.
        OutOfBounds = 2,
        /// The goal lies inside a wall.
        InWall = 3,
        /// The goal cannot be reached from any start.
        Unreachable = 4,
        /// Fine-tuning ran out of its budget below the success threshold.
        BudgetExhausted = 5,
        /// The task asked for no fine-tuning and zero-shot was not good enough.
        FineTuneForbidden = 6,
        /// The worker does not know this domain (domain hash mismatch).
        UnknownDomain = 7,
        /// The worker is shutting down.
        ShuttingDown = 8,
        /// Anything else; see the worker's log.
        Internal = 9,
    }
}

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
        for k in DecisionKind::ALL {
            assert_eq!(DecisionKind::try_from(k.code()), Ok(k));
        }
        for &k in RefusalReason::ALL {
            assert_eq!(RefusalReason::try_from(u8::from(k)), Ok(k));
        }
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
            RefusalReason::try_from(0),
            Err(UnknownCode {
                kind: "RefusalReason",
                code: 0
            })
        );
        assert!(DecisionKind::try_from(0).is_err());
        assert!(ProcessState::try_from(200).is_err());
    }
}
