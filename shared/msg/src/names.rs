//! Service naming: every iceoryx2 service of gdgr is `gdgr/<instance prefix>/<service>`.
//!
//! The instance prefix separates deployments on one machine (and parallel tests): two
//! [`ServiceNames`] with different prefixes never produce the same name, so they never share a
//! service. Build names only through [`ServiceNames::name`].

use core::fmt;

use iceoryx2::prelude::ServiceName;

use crate::error::NameError;

/// The first path element of every service name.
pub const ROOT: &str = "gdgr";

/// Longest accepted instance prefix, in bytes.
pub const MAX_PREFIX_LEN: usize = 64;

/// The services of gdgr (one data service each, plus an event service of the same name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// Observations of one task: publish-subscribe [`crate::FeedObservation`].
    Feed { task_id: u64 },
    /// Posteriors of one task: publish-subscribe [`crate::Posterior`].
    Posterior { task_id: u64 },
    /// Learner to simulators: publish-subscribe `[f32]` with [`crate::PolicyWeightsHeader`].
    Weights,
    /// Simulators to learner: publish-subscribe [`crate::TransitionChunk`].
    Transitions,
    /// Request-response [`crate::GrTask`] -> [`crate::AdaptationReply`].
    Adapt,
    /// Request-response [`crate::TaskOutcome`] -> [`crate::OutcomeAck`].
    Outcome,
    /// Request-response [`crate::DemoRequest`] -> [`crate::OutcomeAck`].
    Demo,
    /// Every process to the supervisor: publish-subscribe [`crate::Heartbeat`].
    Heartbeat,
    /// Request-response [`crate::RecognitionTask`] -> [`crate::TaskAck`] (to the recognizer).
    Recognize,
    /// Request-response [`crate::AgentRequest`] -> [`crate::TaskAck`] (to the simulator).
    Agent,
    /// The supervisor's view of its children: publish-subscribe [`crate::SupervisorStatus`].
    Status,
    /// The store owner's counts: publish-subscribe [`crate::StoreSummary`].
    StoreSummary,
    /// Adapter to learner: request-response [`crate::DomainTrainRequest`] ->
    /// [`crate::DomainTrainStatus`].
    DomainTrain,
    /// The store owner's domains being adapted: publish-subscribe [`crate::DomainProgress`].
    DomainProgress,
}

impl ServiceKind {
    /// The part after `gdgr/<prefix>/`.
    pub fn path(&self) -> String {
        match self {
            ServiceKind::Feed { task_id } => format!("feed/{task_id}"),
            ServiceKind::Posterior { task_id } => format!("posterior/{task_id}"),
            ServiceKind::Weights => "weights".into(),
            ServiceKind::Transitions => "transitions".into(),
            ServiceKind::Adapt => "adapt".into(),
            ServiceKind::Outcome => "outcome".into(),
            ServiceKind::Demo => "demo".into(),
            ServiceKind::Heartbeat => "heartbeat".into(),
            ServiceKind::Recognize => "recognize".into(),
            ServiceKind::Agent => "agent".into(),
            ServiceKind::Status => "status".into(),
            ServiceKind::StoreSummary => "store-summary".into(),
            ServiceKind::DomainTrain => "domain-train".into(),
            ServiceKind::DomainProgress => "domain-progress".into(),
        }
    }
}

/// The validated instance prefix and the one place that builds service names.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// `prefix`: 1..=[`MAX_PREFIX_LEN`] characters of `A-Z a-z 0-9 _ -`.
    pub fn new(prefix: &str) -> Result<Self, NameError> {
        validate_prefix(prefix)?;
        Ok(Self {
            prefix: prefix.to_owned(),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `gdgr/<prefix>/<service path>`.
    pub fn name(&self, kind: ServiceKind) -> String {
        format!("{ROOT}/{}/{}", self.prefix, kind.path())
    }

    /// The same name as an iceoryx2 [`ServiceName`].
    pub fn service_name(&self, kind: ServiceKind) -> Result<ServiceName, NameError> {
        let name = self.name(kind);
        ServiceName::new(&name).map_err(|e| NameError::Iceoryx {
            name: name.clone(),
            detail: format!("{e:?}"),
        })
    }
}

impl fmt::Display for ServiceNames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{ROOT}/{}", self.prefix)
    }
}

/// Checks an instance prefix (see [`ServiceNames::new`]).
pub fn validate_prefix(prefix: &str) -> Result<(), NameError> {
    if prefix.is_empty() {
        return Err(NameError::Empty);
    }
    if prefix.len() > MAX_PREFIX_LEN {
        return Err(NameError::TooLong {
            len: prefix.len(),
            max: MAX_PREFIX_LEN,
        });
    }
    if let Some(found) = prefix
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(NameError::BadCharacter {
            prefix: prefix.to_owned(),
            found,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [ServiceKind; 7] = [
        ServiceKind::Feed { task_id: 17 },
        ServiceKind::Posterior { task_id: 17 },
        ServiceKind::Weights,
        ServiceKind::Transitions,
        ServiceKind::Adapt,
        ServiceKind::Outcome,
        ServiceKind::Heartbeat,
    ];

    #[test]
    fn names_have_the_documented_shape() {
        let n = ServiceNames::new("lab-1_A").unwrap();
        assert_eq!(
            n.name(ServiceKind::Feed { task_id: 17 }),
            "gdgr/lab-1_A/feed/17"
        );
        assert_eq!(
            n.name(ServiceKind::Posterior { task_id: 0 }),
            "gdgr/lab-1_A/posterior/0"
        );
        assert_eq!(n.name(ServiceKind::Weights), "gdgr/lab-1_A/weights");
        assert_eq!(n.name(ServiceKind::Transitions), "gdgr/lab-1_A/transitions");
        assert_eq!(n.name(ServiceKind::Adapt), "gdgr/lab-1_A/adapt");
        assert_eq!(n.name(ServiceKind::Outcome), "gdgr/lab-1_A/outcome");
        assert_eq!(n.name(ServiceKind::Heartbeat), "gdgr/lab-1_A/heartbeat");
        assert_eq!(n.to_string(), "gdgr/lab-1_A");
        let max = ServiceNames::new(&"x".repeat(MAX_PREFIX_LEN)).unwrap();
        for k in ALL {
            assert_eq!(max.service_name(k).unwrap().as_str(), max.name(k));
        }
        let big = ServiceKind::Feed { task_id: u64::MAX };
        assert!(max.service_name(big).is_ok());
    }

    #[test]
    fn prefixes_are_validated() {
        assert_eq!(ServiceNames::new(""), Err(NameError::Empty));
        assert_eq!(
            ServiceNames::new(&"a".repeat(MAX_PREFIX_LEN + 1)),
            Err(NameError::TooLong {
                len: MAX_PREFIX_LEN + 1,
                max: MAX_PREFIX_LEN
            })
        );
        for bad in ["a/b", "a b", "ä", "a.b", "../x", "a\0"] {
            assert!(
                matches!(ServiceNames::new(bad), Err(NameError::BadCharacter { .. })),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn different_prefixes_never_share_a_name() {
        // A prefix cannot contain '/', so "a" + "/feed/1" can never equal another prefix's name.
        let prefixes = ["a", "a-b", "ab", "a_b", "b", "a-", "A"];
        let mut seen = std::collections::HashSet::new();
        for p in prefixes {
            let n = ServiceNames::new(p).unwrap();
            for k in ALL {
                assert!(seen.insert(n.name(k)), "duplicate {}", n.name(k));
            }
        }
        // And different tasks of one prefix do not collide either.
        let n = ServiceNames::new("x").unwrap();
        assert_ne!(
            n.name(ServiceKind::Feed { task_id: 1 }),
            n.name(ServiceKind::Feed { task_id: 11 })
        );
    }
}
