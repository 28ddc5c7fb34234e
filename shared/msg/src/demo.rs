//! The observed agent's trace, handed to the store owner for UpdateInformationStatePhase:
//! request-response on `gdgr/<prefix>/demo`. At the end of a task the recognizer sends a
//! [`DemoRequest`] (the task, the agent's name, the observations it consumed and how well each
//! action model explained them) before its [`crate::TaskOutcome`]; the store owner answers with
//! an [`crate::OutcomeAck`] once whatever it learned is durable, and the recognizer retries until
//! it is acknowledged. A trace that did not end within reach of a candidate goal teaches
//! nothing; the owner still acknowledges it.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::error::{Problem, ValidationError};
use crate::{ACT_DIM, GOAL_DIM, MAX_GOALS, OBS_DIM, Validate};
use gdgr_core::consts::{DEFAULT_AGENT, MAX_AGENT_NAME};

/// Most observations one demonstration carries; a longer trace sends its last
/// `MAX_DEMO_ROWS` (flag [`DemoRequest::TRUNCATED`]). Covers the 1 000-step episode limit.
pub const MAX_DEMO_ROWS: usize = 1024;

/// An observed agent's name on the wire: ASCII, zero-padded; all zeros means
/// [`DEFAULT_AGENT`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AgentName.v1")]
pub struct AgentName(pub [u8; MAX_AGENT_NAME]);

impl Default for AgentName {
    fn default() -> Self {
        Self([0; MAX_AGENT_NAME])
    }
}

impl AgentName {
    /// `name` made fit for a wire name: characters other than ASCII letters, digits, '-', '_'
    /// and '.' become '_', cut to [`MAX_AGENT_NAME`] characters (a map's name on the wire).
    pub fn sanitize(name: &str) -> String {
        name.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .take(MAX_AGENT_NAME)
            .collect()
    }

    /// `name` checked with [`gdgr_core::consts::is_agent_name`].
    pub fn new(name: &str) -> Result<Self, ValidationError> {
        if !gdgr_core::consts::is_agent_name(name) {
            return Err(ValidationError {
                message: "AgentName",
                field: "name",
                index: None,
                problem: Problem::UnknownCode {
                    value: name.len() as u64,
                },
            });
        }
        let mut b = [0; MAX_AGENT_NAME];
        b[..name.len()].copy_from_slice(name.as_bytes());
        Ok(Self(b))
    }

    /// The name ([`DEFAULT_AGENT`] for all zeros); `None` if the bytes are not a valid name.
    pub fn as_str(&self) -> Option<&str> {
        let n = self
            .0
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(MAX_AGENT_NAME);
        if n == 0 {
            return self.0.iter().all(|&b| b == 0).then_some(DEFAULT_AGENT);
        }
        let s = std::str::from_utf8(&self.0[..n]).ok()?;
        (gdgr_core::consts::is_agent_name(s) && self.0[n..].iter().all(|&b| b == 0)).then_some(s)
    }

    pub(crate) fn check(&self, c: Check, field: &'static str) -> Result<(), ValidationError> {
        match self.as_str() {
            Some(_) => Ok(()),
            None => Err(c.err(
                field,
                None,
                Problem::UnknownCode {
                    value: self.0.iter().take_while(|&&b| b != 0).count() as u64,
                },
            )),
        }
    }
}

/// One observation of a demonstration.
///
/// Layout (40 bytes, align 8): `step` 0, `state` 8..24, `action` 24..32, `flags` 32,
/// `reserved` 36..40.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DemoRow.v1")]
pub struct DemoRow {
    /// The environment step, when known ([`DemoRow::HAS_STEP`]).
    pub step: u64,
    /// `[x, y, vx, vy]`.
    pub state: [f32; OBS_DIM],
    /// The action taken in `state`, when observed ([`DemoRow::HAS_ACTION`]); zero otherwise.
    pub action: [f32; ACT_DIM],
    pub flags: u32,
    pub reserved: u32,
}

impl DemoRow {
    pub const HAS_STEP: u32 = 1;
    pub const HAS_ACTION: u32 = 2;

    pub fn new(step: Option<u64>, state: [f32; OBS_DIM], action: Option<[f32; ACT_DIM]>) -> Self {
        Self {
            step: step.unwrap_or(0),
            state,
            action: action.unwrap_or_default(),
            flags: if step.is_some() { Self::HAS_STEP } else { 0 }
                | if action.is_some() {
                    Self::HAS_ACTION
                } else {
                    0
                },
            reserved: 0,
        }
    }

    pub fn step(&self) -> Option<u64> {
        (self.flags & Self::HAS_STEP != 0).then_some(self.step)
    }

    pub fn action(&self) -> Option<[f32; ACT_DIM]> {
        (self.flags & Self::HAS_ACTION != 0).then_some(self.action)
    }
}

/// A recognized trace of an observed agent, for the store owner.
///
/// Layout (41 320 bytes, align 8): `task_id` 0, `n_rows` 8, `flags` 12, `agent` 16..80,
/// `policy_weight` 80, `observer_weight` 84, `n_goals` 88, `reserved` 92..104, `goals`
/// 104..360, `rows` 360..41 320. Goals at `n_goals..` must be zero.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DemoRequest.v2")]
pub struct DemoRequest {
    /// The wire task id the trace was recognized under: a task the owner adapted, or one
    /// started at the recognizer directly (`gdgr feed --goal-cells`), which the owner learns
    /// with [`DemoRequest::goals`].
    pub task_id: u64,
    pub n_rows: u32,
    /// Bit set of [`DemoRequest::TRUNCATED`].
    pub flags: u32,
    /// Whose trace it is.
    pub agent: AgentName,
    /// The recognizer's posterior weight of the task's policy model on this trace, in [0, 1].
    pub policy_weight: f32,
    /// Its posterior weight of the agent's observer model, in [0, 1]; -1 when it had none.
    pub observer_weight: f32,
    /// Number of valid entries in `goals`, 1..=MAX_GOALS.
    pub n_goals: u32,
    pub reserved: [u32; 3],
    /// The candidate goals the trace was recognized against, `[x, y]`.
    pub goals: [[f32; GOAL_DIM]; MAX_GOALS],
    /// The observations, oldest first; entries at `n_rows..` are zero.
    pub rows: [DemoRow; MAX_DEMO_ROWS],
}

impl Default for DemoRequest {
    fn default() -> Self {
        Self {
            task_id: 0,
            n_rows: 0,
            flags: 0,
            agent: AgentName::default(),
            policy_weight: 0.0,
            observer_weight: -1.0,
            n_goals: 0,
            reserved: [0; 3],
            goals: [[0.0; GOAL_DIM]; MAX_GOALS],
            rows: [DemoRow::default(); MAX_DEMO_ROWS],
        }
    }
}

const DEMO: Check = Check("DemoRequest");

impl DemoRequest {
    /// The trace had more than [`MAX_DEMO_ROWS`] observations: `rows` hold its last ones.
    pub const TRUNCATED: u32 = 1;

    /// A validated request; keeps the last [`MAX_DEMO_ROWS`] of `rows`.
    pub fn new(
        task_id: u64,
        agent: &str,
        goals: &[[f32; GOAL_DIM]],
        rows: &[DemoRow],
        policy_weight: f32,
        observer_weight: Option<f32>,
    ) -> Result<Box<Self>, ValidationError> {
        DEMO.count("n_rows", rows.len() as u64, 1, u64::MAX)?;
        DEMO.count("n_goals", goals.len() as u64, 1, MAX_GOALS as u64)?;
        let mut d = Box::new(Self {
            task_id,
            agent: AgentName::new(agent)?,
            policy_weight,
            observer_weight: observer_weight.unwrap_or(-1.0),
            ..Self::default()
        });
        let keep = &rows[rows.len().saturating_sub(MAX_DEMO_ROWS)..];
        if keep.len() < rows.len() {
            d.flags |= Self::TRUNCATED;
        }
        d.n_goals = goals.len() as u32;
        d.goals[..goals.len()].copy_from_slice(goals);
        d.n_rows = keep.len() as u32;
        d.rows[..keep.len()].copy_from_slice(keep);
        d.validate()?;
        Ok(d)
    }

    /// The valid goals (call on a validated request; clamped to the capacity).
    pub fn goals(&self) -> &[[f32; GOAL_DIM]] {
        &self.goals[..(self.n_goals as usize).min(MAX_GOALS)]
    }

    pub fn rows(&self) -> &[DemoRow] {
        &self.rows[..(self.n_rows as usize).min(MAX_DEMO_ROWS)]
    }

    /// The agent's name (checked by [`Validate::validate`]).
    pub fn agent(&self) -> &str {
        self.agent.as_str().unwrap_or(DEFAULT_AGENT)
    }

    pub fn observer_weight(&self) -> Option<f32> {
        (self.observer_weight >= 0.0).then_some(self.observer_weight)
    }
}

impl Validate for DemoRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        DEMO.count("n_rows", self.n_rows as u64, 1, MAX_DEMO_ROWS as u64)?;
        DEMO.bits("flags", self.flags as u64, Self::TRUNCATED as u64)?;
        self.agent.check(DEMO, "agent")?;
        DEMO.range("policy_weight", None, self.policy_weight, 0.0, 1.0)?;
        if self.observer_weight != -1.0 {
            DEMO.range("observer_weight", None, self.observer_weight, 0.0, 1.0)?;
        }
        DEMO.zero_tail("reserved", &self.reserved, 0)?;
        DEMO.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let ng = self.n_goals as usize;
        for (i, g) in self.goals[..ng].iter().enumerate() {
            if !g.iter().all(|v| v.is_finite()) {
                return Err(DEMO.err("goals", Some(i), Problem::NotFinite));
            }
        }
        DEMO.zero_tail("goals", &self.goals[ng..], ng)?;
        let n = self.n_rows as usize;
        for (i, r) in self.rows[..n].iter().enumerate() {
            if !r.state.iter().chain(&r.action).all(|v| v.is_finite()) {
                return Err(DEMO.err("rows.state", Some(i), Problem::NotFinite));
            }
            if r.flags & !(DemoRow::HAS_STEP | DemoRow::HAS_ACTION) != 0 || r.reserved != 0 {
                return Err(DEMO.err(
                    "rows.flags",
                    Some(i),
                    Problem::UnknownCode {
                        value: r.flags as u64,
                    },
                ));
            }
        }
        DEMO.zero_tail("rows", &self.rows[n..], n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_names_round_trip_and_bad_ones_are_refused() {
        assert_eq!(AgentName::default().as_str(), Some(DEFAULT_AGENT));
        assert_eq!(AgentName::new("robot-7").unwrap().as_str(), Some("robot-7"));
        assert!(AgentName::new("").is_err());
        assert!(AgentName::new("a b").is_err());
        assert!(AgentName::new(&"x".repeat(MAX_AGENT_NAME + 1)).is_err());
        let mut bad = AgentName::new("ab").unwrap();
        bad.0[5] = b'c'; // bytes after the terminator
        assert_eq!(bad.as_str(), None);
        bad.0[5] = 0;
        bad.0[0] = 0xff;
        assert_eq!(bad.as_str(), None);
    }

    const G2: [[f32; 2]; 2] = [[1.0, 2.0], [-3.0, 4.0]];

    #[test]
    fn demo_requests_validate_and_keep_the_tail() {
        let row =
            |i: usize| DemoRow::new(Some(i as u64), [i as f32, 1.0, 0.0, 0.0], Some([0.1, 0.2]));
        let rows: Vec<DemoRow> = (0..MAX_DEMO_ROWS + 10).map(row).collect();
        let d = DemoRequest::new(3, "walker", &G2, &rows, 0.5, None).unwrap();
        assert_eq!(d.rows().len(), MAX_DEMO_ROWS);
        assert_eq!(d.rows()[0].step(), Some(10));
        assert_ne!(d.flags & DemoRequest::TRUNCATED, 0);
        assert_eq!(d.agent(), "walker");
        assert_eq!(d.observer_weight(), None);

        assert!(DemoRequest::new(3, "walker", &G2, &[], 0.5, None).is_err());
        assert!(DemoRequest::new(3, "walker", &G2, &rows[..2], 1.5, None).is_err());
        let mut nan = rows[..2].to_vec();
        nan[1].state[0] = f32::NAN;
        let e = DemoRequest::new(3, "walker", &G2, &nan, 0.5, None).unwrap_err();
        assert_eq!((e.field, e.index), ("rows.state", Some(1)));

        let mut d = DemoRequest::new(3, "walker", &G2, &rows[..2], 0.5, Some(0.25)).unwrap();
        assert_eq!(d.observer_weight(), Some(0.25));
        d.rows[5].state[0] = 1.0; // past n_rows
        assert!(d.validate().is_err());
        d.rows[5] = DemoRow::default();
        d.agent.0[0] = b' ';
        assert_eq!(d.validate().unwrap_err().field, "agent");
        d.agent = AgentName::new("walker").unwrap();

        // the goals it was recognized against travel with it
        assert_eq!(d.goals(), &G2);
        assert!(DemoRequest::new(3, "walker", &[], &rows[..2], 0.5, None).is_err());
        assert!(
            DemoRequest::new(
                3,
                "walker",
                &[[0.0; 2]; MAX_GOALS + 1],
                &rows[..2],
                0.5,
                None
            )
            .is_err()
        );
        let e =
            DemoRequest::new(3, "walker", &[[1.0, f32::NAN]], &rows[..2], 0.5, None).unwrap_err();
        assert_eq!((e.field, e.index), ("goals", Some(0)));
        d.goals[2] = [1.0, 1.0]; // past n_goals
        assert_eq!(d.validate().unwrap_err().field, "goals");
        d.goals[2] = [0.0, 0.0];
        d.validate().unwrap();
    }
}
