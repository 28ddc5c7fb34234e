//! The vocabulary of GoalsAdaptationPhase's decisions, one definition for the whole system: the
//! adapter decides with it, the store keeps it, the wire carries its codes, reports print its
//! names.
//!
//! * [`DecisionKind`]: how a goal was made ready. The store keeps it with serde's derive (the
//!   variant's position, so the order below is part of the store's format).
//! * [`RefusalReason`]: why a goal was refused, beside a [`DecisionKind::Refused`] (a decision
//!   that is not a refusal has none: `Option<RefusalReason>`). The store and the wire keep its
//!   [`code`](RefusalReason::code) (2..=9; the wire spells "no refusal" as code
//!   [`NO_REFUSAL_CODE`]); JSON and TOML its [`name`](RefusalReason::name).

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::codes::UnknownCode;

crate::code_enum! {
    /// How a goal of a task was made ready (Algorithm 2, GoalsAdaptationPhase).
    #[derive(Serialize, Deserialize)]
    pub enum DecisionKind {
        /// A cached evaluation (or cached goal policy) made the goal free.
        CacheHit = 1 => "cache_hit",
        /// The GC policy was evaluated and used without modification.
        ZeroShot = 2 => "zero_shot",
        /// A goal policy was fine-tuned from the GC policy.
        FineTuned = 3 => "fine_tuned",
        /// The goal was refused: see its [`RefusalReason`].
        Refused = 4 => "refused",
    }
}

/// The code a message carries for "not refused" (no [`RefusalReason`] has it).
pub const NO_REFUSAL_CODE: u8 = 1;

crate::code_enum! {
    /// Why a goal was refused (the reason of a [`DecisionKind::Refused`] decision).
    pub enum RefusalReason {
        /// The goal lies outside the maze.
        OutOfBounds = 2 => "out_of_bounds",
        /// The goal lies inside a wall.
        InWall = 3 => "in_wall",
        /// The goal cannot be reached from any start.
        Unreachable = 4 => "unreachable",
        /// Fine-tuning ran out of its budget below the success threshold.
        BudgetExhausted = 5 => "budget_exhausted",
        /// The task asked for no fine-tuning and zero-shot was not good enough.
        FineTuneForbidden = 6 => "fine_tune_forbidden",
        /// The worker does not know this domain (domain hash mismatch).
        UnknownDomain = 7 => "unknown_domain",
        /// The worker is shutting down.
        ShuttingDown = 8 => "shutting_down",
        /// Anything else; see the decision's note and the worker's log.
        Internal = 9 => "internal",
    }
}

impl RefusalReason {
    /// The reason of a wire code: `Ok(None)` for [`NO_REFUSAL_CODE`].
    pub fn from_wire(code: u8) -> Result<Option<Self>, UnknownCode> {
        if code == NO_REFUSAL_CODE {
            Ok(None)
        } else {
            Self::try_from(code).map(Some)
        }
    }

    /// The wire code of an optional reason ([`NO_REFUSAL_CODE`] for `None`).
    pub fn to_wire(reason: Option<Self>) -> u8 {
        reason.map_or(NO_REFUSAL_CODE, Self::code)
    }
}

/// Binary formats (the store's postcard) keep the code, text formats (JSON, TOML) the name.
impl Serialize for RefusalReason {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            s.serialize_str(self.name())
        } else {
            s.serialize_u8(self.code())
        }
    }
}

impl<'de> Deserialize<'de> for RefusalReason {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        if d.is_human_readable() {
            let name = String::deserialize(d)?;
            Self::from_name(&name).ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|r| r.name()).collect();
                D::Error::custom(format!(
                    "unknown refusal reason {name:?} (one of {})",
                    names.join(", ")
                ))
            })
        } else {
            Self::try_from(u8::deserialize(d)?).map_err(D::Error::custom)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_zero_is_no_kind() {
        for &k in DecisionKind::ALL {
            assert_eq!(DecisionKind::try_from(k.code()), Ok(k));
            assert_eq!(DecisionKind::from_name(k.name()), Some(k));
        }
        assert_eq!(
            DecisionKind::try_from(0),
            Err(UnknownCode {
                kind: "DecisionKind",
                code: 0
            })
        );
        assert!(DecisionKind::try_from(5).is_err());
        assert_eq!(DecisionKind::FineTuned.to_string(), "fine_tuned");
    }

    #[test]
    fn refusal_codes_are_the_wire_codes() {
        // The wire's codes since format v1 of AdaptationDecision: they must never change.
        let wire = [
            (RefusalReason::OutOfBounds, 2),
            (RefusalReason::InWall, 3),
            (RefusalReason::Unreachable, 4),
            (RefusalReason::BudgetExhausted, 5),
            (RefusalReason::FineTuneForbidden, 6),
            (RefusalReason::UnknownDomain, 7),
            (RefusalReason::ShuttingDown, 8),
            (RefusalReason::Internal, 9),
        ];
        assert_eq!(RefusalReason::ALL.len(), wire.len());
        for (r, code) in wire {
            assert_eq!(r.code(), code);
            assert_eq!(RefusalReason::try_from(code), Ok(r));
            assert_eq!(RefusalReason::from_wire(code), Ok(Some(r)));
            assert_eq!(RefusalReason::to_wire(Some(r)), code);
        }
        assert_eq!(RefusalReason::from_wire(NO_REFUSAL_CODE), Ok(None));
        assert_eq!(RefusalReason::to_wire(None), NO_REFUSAL_CODE);
        for bad in [0, 10, 255] {
            assert_eq!(
                RefusalReason::from_wire(bad),
                Err(UnknownCode {
                    kind: "RefusalReason",
                    code: bad
                })
            );
        }
        // "none" is not a reason: only the wire has a code for it
        assert!(RefusalReason::try_from(NO_REFUSAL_CODE).is_err());
        assert_eq!(RefusalReason::InWall.to_string(), "in_wall");
        assert_eq!(format!("{:>8}", RefusalReason::Internal), "internal");
    }

    #[test]
    fn refusal_serialises_as_its_name_in_text() {
        #[derive(Debug, PartialEq, Serialize, Deserialize)]
        struct Row {
            refusal: Option<RefusalReason>,
        }
        let row = Row {
            refusal: Some(RefusalReason::FineTuneForbidden),
        };
        let text = toml::to_string(&row).unwrap();
        assert_eq!(text.trim(), "refusal = \"fine_tune_forbidden\"");
        assert_eq!(toml::from_str::<Row>(&text).unwrap(), row);
        let e = toml::from_str::<Row>("refusal = \"InWall\"").unwrap_err();
        assert!(
            e.to_string().contains("unknown refusal reason \"InWall\""),
            "{e}"
        );
    }
}
