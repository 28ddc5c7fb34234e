//! The vocabulary of GoalsAdaptationPhase's decisions, one type for the whole system: the
//! adapter decides with it, the store keeps it (postcard: the variant's position, so the order
//! below is part of the store's format), the wire carries its [`DecisionKind::code`], reports
//! print its [`DecisionKind::name`].

use serde::{Deserialize, Serialize};

/// How a goal of a task was made ready (Algorithm 2, GoalsAdaptationPhase).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DecisionKind {
    /// A cached evaluation (or cached goal policy) made the goal free.
    CacheHit,
    /// The GC policy was evaluated and used without modification.
    ZeroShot,
    /// A goal policy was fine-tuned from the GC policy.
    FineTuned,
    /// The goal was refused (unreachable, budget exhausted, ...): see the refusal reason.
    Refused,
}

/// A code byte that names no [`DecisionKind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("DecisionKind: unknown code {0}")]
pub struct UnknownDecisionCode(pub u8);

impl DecisionKind {
    /// Every kind, in code order.
    pub const ALL: [DecisionKind; 4] = [
        DecisionKind::CacheHit,
        DecisionKind::ZeroShot,
        DecisionKind::FineTuned,
        DecisionKind::Refused,
    ];

    /// The byte a message carries (never 0: an all-zero sample is caught).
    pub const fn code(self) -> u8 {
        match self {
            DecisionKind::CacheHit => 1,
            DecisionKind::ZeroShot => 2,
            DecisionKind::FineTuned => 3,
            DecisionKind::Refused => 4,
        }
    }

    /// The name in files, JSON and tables.
    pub const fn name(self) -> &'static str {
        match self {
            DecisionKind::CacheHit => "cache_hit",
            DecisionKind::ZeroShot => "zero_shot",
            DecisionKind::FineTuned => "fine_tuned",
            DecisionKind::Refused => "refused",
        }
    }
}

impl TryFrom<u8> for DecisionKind {
    type Error = UnknownDecisionCode;

    fn try_from(code: u8) -> Result<Self, UnknownDecisionCode> {
        DecisionKind::ALL
            .into_iter()
            .find(|k| k.code() == code)
            .ok_or(UnknownDecisionCode(code))
    }
}

impl From<DecisionKind> for u8 {
    fn from(k: DecisionKind) -> u8 {
        k.code()
    }
}

impl std::fmt::Display for DecisionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_zero_is_no_kind() {
        for k in DecisionKind::ALL {
            assert_eq!(DecisionKind::try_from(k.code()), Ok(k));
        }
        assert_eq!(DecisionKind::try_from(0), Err(UnknownDecisionCode(0)));
        assert_eq!(DecisionKind::try_from(5), Err(UnknownDecisionCode(5)));
        assert_eq!(DecisionKind::FineTuned.to_string(), "fine_tuned");
    }
}
