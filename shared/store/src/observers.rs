//! Observed agents: the demonstrations the store has seen of each, and the model fitted to them.
//!
//! UpdateInformationStatePhase learns the observed agent: a trace that ended within reach of
//! one of its candidate goals is a demonstration of that goal (hindsight, no label needed). Per
//! agent name (`default` unless the user names it):
//!
//! * `demos`: `agent \0 ++ seq u64 BE` -> [`Demonstration`], the most recent
//!   [`MAX_DEMOS_PER_AGENT`] kept (the oldest dropped in the inserting transaction);
//! * `observers`: `agent` -> [`ObserverRecord`]: counts, the fitted model's sufficient statistics
//!   (constant size, whatever the number of demonstrations; their layout belongs to
//!   `gdgr_recognize::observer`, named by `stats_format`) and how well each action model has
//!   explained this agent so far.
//!
//! [`Store::add_demonstration`] writes both in one transaction and flushes before it returns: a
//! crash loses no acknowledged demonstration and never leaves a record without its demonstration.
//! Both trees were added to schema v1 without a version bump: a store written before them has
//! them empty.

use serde::{Deserialize, Serialize};

use crate::error::{Result, StoreError};
use crate::ledger::TxLedger;
use crate::records::{Record, decode, encode};
use crate::store::{DEMOS, OBSERVERS, Store};

/// Demonstrations kept per observed agent (the oldest are dropped first).
pub const MAX_DEMOS_PER_AGENT: u64 = 500;
pub use gdgr_core::consts::MAX_AGENT_NAME;

/// One demonstration: the observations of a trace and the goal it ended at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    pub agent: String,
    /// Its position among the agent's demonstrations (0, 1, ...).
    pub seq: u64,
    /// The candidate goals of the task, world metres.
    pub goals: Vec<[f32; 2]>,
    /// The goal it ended within reach of (index into `goals`).
    pub goal: usize,
    /// Distance from the predicted final position to that goal, metres.
    pub end_distance: f32,
    /// Observed steps (`None`: the step after the previous one).
    pub steps: Vec<Option<u64>>,
    pub states: Vec<[f32; 4]>,
    /// The action at each observation, where observed.
    pub actions: Vec<Option<[f32; 2]>>,
    pub recorded_ms: u64,
}

impl Record for Demonstration {
    const TREE: &'static str = crate::store::DEMOS;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "demonstration";
}

/// What the store knows of one observed agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObserverRecord {
    pub agent: String,
    /// Demonstrations ever added (the kept ones are the last [`MAX_DEMOS_PER_AGENT`]).
    pub demos: u64,
    /// Observations in them.
    pub steps: u64,
    /// Layout version of `stats` (owned by `gdgr_recognize::observer`).
    pub stats_format: u32,
    /// The fitted model's sufficient statistics over every demonstration.
    pub stats: Vec<f64>,
    /// Per action model name: a running mean of its posterior weight on this agent's traces.
    pub model_weights: Vec<(String, f64)>,
    pub updated_ms: u64,
    /// The keys of the last [`RECENT_TASKS`] live traces learned from: the wire task id of an
    /// adapted task, or a content hash with the top bit set for a task started at the
    /// recognizer (`gdgr feed`, whose ids users reuse). A trace handed over again after a crash
    /// between the write and its acknowledgement is recognized and not learned twice.
    pub recent_tasks: Vec<u64>,
}

/// Wire task ids kept in [`ObserverRecord::recent_tasks`].
pub const RECENT_TASKS: usize = 64;

impl ObserverRecord {
    /// Whether the trace of wire task `task` was already learned.
    pub fn learned(&self, task: u64) -> bool {
        self.recent_tasks.contains(&task)
    }
}

impl Record for ObserverRecord {
    const TREE: &'static str = crate::store::OBSERVERS;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "observer";
}

/// Checks an agent name: 1 to [`MAX_AGENT_NAME`] bytes of letters, digits, `-`, `_`, `.`.
pub fn check_agent_name(name: &str) -> Result<()> {
    if gdgr_core::consts::is_agent_name(name) {
        Ok(())
    } else {
        Err(StoreError::Invalid {
            what: "agent name",
            reason: format!("{name:?}: use 1 to {MAX_AGENT_NAME} letters, digits, '-', '_' or '.'"),
        })
    }
}

fn demo_prefix(agent: &str) -> Vec<u8> {
    let mut k = agent.as_bytes().to_vec();
    k.push(0);
    k
}

fn demo_key(agent: &str, seq: u64) -> Vec<u8> {
    let mut k = demo_prefix(agent);
    k.extend_from_slice(&seq.to_be_bytes());
    k
}

impl Demonstration {
    /// Checks lengths, indices and numbers.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| {
            Err(StoreError::Invalid {
                what: "demonstration",
                reason,
            })
        };
        check_agent_name(&self.agent)?;
        if self.states.is_empty() {
            return bad("it has no observations".into());
        }
        if self.steps.len() != self.states.len() || self.actions.len() != self.states.len() {
            return bad(format!(
                "{} states, {} steps, {} actions (one each per observation)",
                self.states.len(),
                self.steps.len(),
                self.actions.len()
            ));
        }
        if self.goal >= self.goals.len() {
            return bad(format!(
                "goal {} is out of range: {} goals",
                self.goal,
                self.goals.len()
            ));
        }
        let finite = self.goals.iter().flatten().all(|v| v.is_finite())
            && self.states.iter().flatten().all(|v| v.is_finite())
            && self
                .actions
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite())
            && self.end_distance.is_finite();
        if !finite {
            return bad("it holds a non-finite number".into());
        }
        Ok(())
    }
}

/// A record whose statistics or model weights hold a non-finite number is refused.
fn check_record_numbers(record: &ObserverRecord) -> Result<()> {
    if record.stats.iter().any(|v| !v.is_finite())
        || record.model_weights.iter().any(|(_, w)| !w.is_finite())
    {
        return Err(StoreError::Invalid {
            what: "observer",
            reason: format!("agent {:?}: a non-finite statistic", record.agent),
        });
    }
    Ok(())
}

impl Store {
    /// Adds a demonstration of `record.agent` and replaces its observer record with `record`
    /// (which must count it), dropping the agent's oldest demonstration beyond
    /// [`MAX_DEMOS_PER_AGENT`], in one transaction; flushed. Returns the demonstration's seq.
    pub fn add_demonstration(&self, demo: &Demonstration, record: &ObserverRecord) -> Result<u64> {
        demo.validate()?;
        if demo.agent != record.agent {
            return Err(StoreError::Invalid {
                what: "observer",
                reason: format!(
                    "the record is agent {:?}, the demonstration agent {:?}",
                    record.agent, demo.agent
                ),
            });
        }
        check_record_numbers(record)?;
        let prev = self.observer(&record.agent)?;
        let seq = prev.as_ref().map_or(0, |p| p.demos);
        if record.demos != seq + 1 {
            return Err(StoreError::Invalid {
                what: "observer",
                reason: format!(
                    "agent {:?}: the new record counts {} demonstrations, the store {} + 1",
                    record.agent, record.demos, seq
                ),
            });
        }
        let demo = Demonstration {
            seq,
            ..demo.clone()
        };
        let dk = demo_key(&demo.agent, seq);
        let dv = encode(&demo);
        let drop =
            (seq >= MAX_DEMOS_PER_AGENT).then(|| demo_key(&demo.agent, seq - MAX_DEMOS_PER_AGENT));
        self.replace_observer(
            prev.as_ref(),
            record,
            "adding a demonstration",
            |demos, l| {
                l.inserted(DEMOS, &demos.insert(dk.as_slice(), dv.as_slice())?);
                if let Some(k) = &drop {
                    l.removed(DEMOS, &demos.remove(k.as_slice())?);
                }
                Ok(())
            },
        )?;
        Ok(seq)
    }

    /// Replaces the observer record of `record.agent` (or adds it) without a demonstration: what
    /// a trace that was not one still teaches (how often the agent's traces end at a goal).
    /// `record` must count the demonstrations the store has; one transaction, flushed.
    pub fn update_observer(&self, record: &ObserverRecord) -> Result<()> {
        // `observer` checks the agent's name first.
        let prev = self.observer(&record.agent)?;
        check_record_numbers(record)?;
        let have = prev.as_ref().map_or(0, |p| p.demos);
        if record.demos != have {
            return Err(StoreError::Invalid {
                what: "observer",
                reason: format!(
                    "agent {:?}: the record counts {} demonstrations, the store {have}",
                    record.agent, record.demos
                ),
            });
        }
        self.replace_observer(prev.as_ref(), record, "updating an observer", |_, _| Ok(()))
    }

    /// Writes `record` over `prev` (checked unchanged inside the transaction) together with
    /// `demos_write` on the demonstrations tree; flushed.
    fn replace_observer(
        &self,
        prev: Option<&ObserverRecord>,
        record: &ObserverRecord,
        doing: &'static str,
        demos_write: impl Fn(
            &sled::transaction::TransactionalTree,
            &mut TxLedger,
        ) -> std::result::Result<
            (),
            sled::transaction::ConflictableTransactionError<StoreError>,
        >,
    ) -> Result<()> {
        let ok = record.agent.as_bytes().to_vec();
        let ov = encode(record);
        let expected_prev = prev.map(encode);
        use sled::Transactional;
        let path = &self.path;
        let _g = self.write_gate();
        (&self.t.meta, &self.t.demos, &self.t.observers)
            .transaction(|(meta, demos, observers)| {
                // Another writer in between (never, with one owner) would make the count wrong.
                let now = observers.get(&ok)?;
                if now.as_deref() != expected_prev.as_deref() {
                    return Err(sled::transaction::ConflictableTransactionError::Abort(
                        StoreError::Invalid {
                            what: "observer",
                            reason: format!("changed while {doing}"),
                        },
                    ));
                }
                let mut l = TxLedger::new();
                demos_write(demos, &mut l)?;
                l.inserted(OBSERVERS, &observers.insert(ok.as_slice(), ov.as_slice())?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(&self.path, doing, e))?;
        self.commit_after(_g)
    }

    /// The observer record of `agent`, if any trace of it was learned from.
    pub fn observer(&self, agent: &str) -> Result<Option<ObserverRecord>> {
        check_agent_name(agent)?;
        self.t
            .observers
            .get(agent.as_bytes())
            .map_err(StoreError::sled(&self.path, "reading an observer"))?
            .map(|v| decode(&self.path, agent.as_bytes(), &v))
            .transpose()
    }

    /// Every observer record.
    pub fn observers(&self) -> Result<Vec<ObserverRecord>> {
        let mut out = Vec::new();
        for kv in self.t.observers.iter() {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning observers"))?;
            out.push(decode(&self.path, &k, &v)?);
        }
        Ok(out)
    }

    /// The kept demonstrations of `agent`, oldest first.
    pub fn demonstrations(&self, agent: &str) -> Result<Vec<Demonstration>> {
        check_agent_name(agent)?;
        let mut out = Vec::new();
        for kv in self.t.demos.scan_prefix(demo_prefix(agent)) {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning demonstrations"))?;
            out.push(decode(&self.path, &k, &v)?);
        }
        Ok(out)
    }

    /// Demonstrations kept, all agents.
    pub fn demonstration_count(&self) -> u64 {
        self.t.demos.len() as u64
    }
}

/// Where the store owner exports the observer record of `agent` for the recognizer:
/// `<state>/exports/observers/<agent>.observer` (a derived cache like the policy exports: the
/// owner rewrites it after every update and at start-up, and deleting it loses nothing).
pub fn observer_export_path(state: &std::path::Path, agent: &str) -> std::path::PathBuf {
    state
        .join("exports")
        .join("observers")
        .join(format!("{agent}.observer"))
}

impl ObserverRecord {
    /// Writes the export of this record (to a temporary file, then renamed: a reader never
    /// sees half a file). Returns its path.
    pub fn export(&self, state: &std::path::Path) -> Result<std::path::PathBuf> {
        check_agent_name(&self.agent)?;
        let path = observer_export_path(state, &self.agent);
        let io = |e: std::io::Error| StoreError::Invalid {
            what: "observer export",
            reason: format!("{}: {e}", path.display()),
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = path.with_extension("observer.tmp");
        std::fs::write(&tmp, encode(self)).map_err(io)?;
        std::fs::rename(&tmp, &path).map_err(io)?;
        Ok(path)
    }

    /// The exported record of `agent` under `state`, if the owner exported one.
    pub fn read_export(state: &std::path::Path, agent: &str) -> Result<Option<Self>> {
        check_agent_name(agent)?;
        let path = observer_export_path(state, agent);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => {
                return Err(StoreError::Invalid {
                    what: "observer export",
                    reason: format!("{}: {e}", path.display()),
                });
            }
        };
        let r: Self = crate::records::decode_raw(agent.as_bytes(), &bytes).map_err(|reason| {
            StoreError::Invalid {
                what: "observer export",
                reason: format!("{}: {reason}", path.display()),
            }
        })?;
        if r.agent != agent {
            return Err(StoreError::Invalid {
                what: "observer export",
                reason: format!("{}: it holds agent {:?}", path.display(), r.agent),
            });
        }
        Ok(Some(r))
    }
}
