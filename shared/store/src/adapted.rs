//! Adapted tasks: what the store owner (the adapter, `services/adapter`) decided for a task's
//! goals, kept from the `adapt` request until the task's outcome arrives on `outcome`.
//!
//! A [`GrTask`](https://docs.rs/gdgr-msg) carries a task id chosen by its sender (the *wire id*);
//! the store numbers the task records it writes itself ([`TaskId`]). The `adapted_tasks` tree maps
//! one to the other and makes the outcome idempotent:
//!
//! * after adaptation, [`Store::put_adapted`] writes the task's domain, goals and per-goal
//!   decisions with their evidence as [`AdaptedState::Pending`], flushed before the reply goes out,
//!   so a restarted owner still knows the task;
//! * [`Store::update_information_state`] with `Some(wire id)` is UpdateInformationStatePhase for
//!   such a task: the task record, its goal evaluations, goal policies and experiences, and the
//!   switch of the adapted task to [`AdaptedState::Done`], in one transaction, flushed;
//! * a second outcome for the same wire id is [`StoreError::DuplicateTask`] (nothing written), an
//!   outcome for an id never adapted is [`StoreError::UnknownTask`].

use serde::{Deserialize, Serialize};

use crate::error::{Result, StoreError};
use crate::keys;
use crate::records::*;
use crate::store::Store;

/// Where an adapted task stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum AdaptedState {
    /// Adapted; waiting for its outcome.
    Pending,
    /// Its outcome is stored as this task record.
    Done { task: TaskId },
}

/// One task the owner adapted, keyed by its wire id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptedTask {
    pub wire_id: u64,
    /// The task as adapted: domain, GC version, goals, one decision per goal with its evidence,
    /// `timings.ready_s`. The outcome fills in the rest.
    pub task: TaskRecord,
    /// The goal evaluations the adaptation measured (also stored in the cache right away).
    pub goal_evals: Vec<GoalEval>,
    /// The policy id serving each goal (0 = the GC policy), in goal order.
    pub policy_ids: Vec<u64>,
    /// Episodes gathered while adapting (summaries, no states).
    pub experiences: Vec<Experience>,
    pub state: AdaptedState,
    pub adapted_at_ms: u64,
}

impl Record for AdaptedTask {
    const TREE: &'static str = crate::store::ADAPTED_TASKS;
    const FORMAT: u8 = 2;
    const WHAT: &'static str = "adapted task";

    fn decode_older(format: u8, body: &[u8]) -> Option<std::result::Result<Self, String>> {
        (format == 1).then(|| decode_body::<crate::legacy::AdaptedTaskV1>(body).map(Self::from))
    }
}

/// The policy id of a fine-tuned goal policy: its weights digest (content-addressed, so a
/// re-fine-tuned goal gets a new id), never 0 (0 names the GC policy).
pub fn goal_policy_id(meta: &GoalPolicyMeta) -> u64 {
    meta.weights_digest.max(1)
}

/// The folder where the store owner exports policy `policy_id` in the `Policy::save` format
/// (`actor.bpk`, `critic.bpk`, `policy.json`) for the recognizer: `<state>/exports/<policy_id>/`;
/// `0` is the GC policy currently in use. A derived cache: the owner rebuilds a missing or stale
/// folder from the store, and deleting `exports/` loses nothing.
pub fn export_dir(state: &std::path::Path, policy_id: u64) -> std::path::PathBuf {
    state.join("exports").join(policy_id.to_string())
}

impl Store {
    /// Records an adapted task (pending its outcome), replacing a pending one of the same wire
    /// id; flushed. Refuses to overwrite a task whose outcome is stored.
    pub fn put_adapted(&self, a: &AdaptedTask) -> Result<()> {
        if a.task.decisions.len() != a.task.goals.len() || a.policy_ids.len() != a.task.goals.len()
        {
            return Err(StoreError::Invalid {
                what: "adapted task",
                reason: format!(
                    "{} goals, {} decisions, {} policy ids (one each per goal)",
                    a.task.goals.len(),
                    a.task.decisions.len(),
                    a.policy_ids.len()
                ),
            });
        }
        a.task.validate()?;
        if a.state != AdaptedState::Pending {
            return Err(StoreError::Invalid {
                what: "adapted task",
                reason: "only a pending task can be put; update_information_state marks it done"
                    .into(),
            });
        }
        let k = keys::u64_key(a.wire_id);
        let v = encode(a);
        let path = self.path.clone();
        let _g = self.write_gate();
        use sled::Transactional;
        (&self.t.meta, &self.t.adapted)
            .transaction(|(meta, t)| {
                if let Some(old) = t.get(k)? {
                    let old: AdaptedTask = decode(&path, &k, &old)
                        .map_err(sled::transaction::ConflictableTransactionError::Abort)?;
                    if let AdaptedState::Done { task } = old.state {
                        return Err(sled::transaction::ConflictableTransactionError::Abort(
                            StoreError::DuplicateTask {
                                wire_id: a.wire_id,
                                task,
                            },
                        ));
                    }
                }
                let mut l = crate::ledger::TxLedger::new();
                l.inserted(crate::store::ADAPTED_TASKS, &t.insert(&k, v.as_slice())?);
                l.apply(meta, &path)
            })
            .map_err(|e| StoreError::from_tx(&self.path, "writing an adapted task", e))?;
        self.commit_after(_g)
    }

    /// The adapted task of a wire id.
    pub fn adapted(&self, wire_id: u64) -> Result<Option<AdaptedTask>> {
        let k = keys::u64_key(wire_id);
        self.t
            .adapted
            .get(k)
            .map_err(StoreError::sled(&self.path, "reading an adapted task"))?
            .map(|v| decode(&self.path, &k, &v))
            .transpose()
    }

    /// Every adapted task still waiting for its outcome, by wire id.
    pub fn pending_adapted(&self) -> Result<Vec<AdaptedTask>> {
        let mut out = Vec::new();
        for kv in self.t.adapted.iter() {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning adapted tasks"))?;
            let a: AdaptedTask = decode(&self.path, &k, &v)?;
            if a.state == AdaptedState::Pending {
                out.push(a);
            }
        }
        Ok(out)
    }

    /// sled's size on disk, bytes.
    pub fn size_on_disk(&self) -> Result<u64> {
        self.db
            .size_on_disk()
            .map_err(StoreError::sled(&self.path, "measuring the size on disk"))
    }

    /// Adapted tasks (pending and done).
    pub fn adapted_count(&self) -> u64 {
        self.t.adapted.len() as u64
    }

    /// The stored goal policy with this policy id ([`goal_policy_id`]), searching every domain
    /// and parent version.
    pub fn goal_policy_by_id(&self, policy_id: u64) -> Result<Option<GoalPolicyMeta>> {
        if policy_id == 0 {
            return Ok(None);
        }
        for kv in self.t.goal_policies.iter() {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning goal policies"))?;
            let m: GoalPolicyMeta = decode(&self.path, &k, &v)?;
            if goal_policy_id(&m) == policy_id {
                return Ok(Some(m));
            }
        }
        Ok(None)
    }
}
