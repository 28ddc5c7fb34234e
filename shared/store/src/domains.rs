//! What the store knows per domain: DomainAdaptationPhase's decision for it and what it has
//! seen there.
//!
//! * `domain_decisions`: domain hash u64 BE -> [`DomainDecision`]: how the domain got the GC
//!   policy that serves it (the shipped policy imported, another domain's policy served
//!   zero-shot, fine-tuned from one (transfer), or trained from scratch), with every measurement
//!   behind the choice (each stored policy's zero-shot success on the domain, the served
//!   policy's success, the training budget spent).
//!
//! The tree was added to schema v1 without a version bump, like `adapted_tasks`: a store written
//! before it opens with the tree empty; its one domain (four_rooms, keyed by its dynamics hash
//! as every record always was) and its GC policy are what they were, and
//! [`Store::domain_overview`] shows the domain without a recorded decision (the adapter records
//! `Imported` for it on its next start).

use serde::{Deserialize, Serialize};
use sled::Transactional;

use crate::error::{Result, StoreError};
use crate::ledger::TxLedger;
use crate::records::{
    DomainId, DomainRecord, GcPolicyMeta, PolicyEval, Record, TaskRecord, decode, encode,
};
use crate::store::{DOMAIN_DECISIONS, Store};

/// How a domain got the GC policy that serves it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DomainDecisionKind {
    /// A policy folder trained for this domain was imported (the shipped four_rooms policy).
    Imported,
    /// Another domain's policy, measured good enough here, serves the domain as it is.
    ZeroShot,
    /// Another domain's policy was fine-tuned on this domain (transfer).
    Transfer,
    /// A new policy was trained for this domain from random weights.
    FromScratch,
}

impl DomainDecisionKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Imported => "imported",
            Self::ZeroShot => "zero_shot",
            Self::Transfer => "transfer",
            Self::FromScratch => "from_scratch",
        }
    }
}

impl std::fmt::Display for DomainDecisionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One stored policy measured zero-shot on a new domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CandidateEval {
    /// The domain the policy was trained for, and its GC version there.
    pub domain: DomainId,
    pub gc_version: u32,
    pub eval: PolicyEval,
}

/// DomainAdaptationPhase's decision for one domain, with its measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DomainDecision {
    pub domain: DomainId,
    pub kind: DomainDecisionKind,
    /// The domain's GC version that serves it (in `gc_policies` under this domain).
    pub gc_version: u32,
    /// The policy it came from (zero-shot and transfer): domain and GC version.
    pub source: Option<(DomainId, u32)>,
    /// Every stored policy's zero-shot success on this domain, as measured for the decision.
    pub candidates: Vec<CandidateEval>,
    /// The served policy's measured success on this domain (random goals and starts).
    pub served: PolicyEval,
    /// Gradient updates spent training for this domain (0: none).
    pub train_updates: u64,
    pub train_seconds: f32,
    /// Wall time of the whole decision (evaluations and training), seconds.
    pub decided_in_s: f32,
    pub decided_at_ms: u64,
}

impl Record for DomainDecision {
    const TREE: &'static str = DOMAIN_DECISIONS;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "domain decision";
}

impl DomainDecision {
    pub(crate) fn validate(&self) -> Result<()> {
        self.served.validate("domain decision: served policy")?;
        for c in &self.candidates {
            c.eval.validate("domain decision: candidate")?;
        }
        let time_ok = |t: f32| t.is_finite() && t >= 0.0;
        if !(time_ok(self.train_seconds) && time_ok(self.decided_in_s)) {
            return Err(StoreError::Invalid {
                what: "domain decision",
                reason: format!(
                    "times {} s and {} s must be finite and >= 0",
                    self.train_seconds, self.decided_in_s
                ),
            });
        }
        Ok(())
    }
}

/// One domain as `gdgr domains` lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct DomainOverview {
    pub record: DomainRecord,
    /// The domain's newest GC version (the one that serves it), if any.
    pub gc: Option<GcPolicyMeta>,
    pub decision: Option<DomainDecision>,
    /// Cached goal evaluations (GoalsAdaptationPhase) in this domain, every GC version.
    pub goal_evals: usize,
    pub goal_policies: usize,
    /// Task records (outcomes stored) in this domain.
    pub tasks: usize,
}

impl Store {
    /// Records (or replaces) the decision of a domain; the domain and its GC version must be
    /// stored. Flushed.
    pub fn put_domain_decision(&self, d: &DomainDecision) -> Result<()> {
        d.validate()?;
        if self.domain(d.domain)?.is_none() {
            return Err(StoreError::Invalid {
                what: "domain decision",
                reason: format!("domain {} is not stored", d.domain),
            });
        }
        if self.gc_policy(d.domain, d.gc_version)?.is_none() {
            return Err(StoreError::UnknownGc {
                domain: d.domain,
                version: d.gc_version,
            });
        }
        let (k, v) = (crate::keys::domain_key(d.domain), encode(d));
        let path = &self.path;
        let g = self.write_gate();
        (&self.t.meta, &self.t.domain_decisions)
            .transaction(|(meta, t)| {
                let mut l = TxLedger::new();
                l.inserted(DOMAIN_DECISIONS, &t.insert(&k, v.as_slice())?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(path, "writing a domain decision", e))?;
        self.commit_after(g)
    }

    /// The recorded decision of a domain.
    pub fn domain_decision(&self, id: DomainId) -> Result<Option<DomainDecision>> {
        let k = crate::keys::domain_key(id);
        match self
            .t
            .domain_decisions
            .get(k)
            .map_err(StoreError::sled(&self.path, "reading a domain decision"))?
        {
            None => Ok(None),
            Some(v) => Ok(Some(decode(&self.path, &k, &v)?)),
        }
    }

    /// Every stored domain with its policy, decision and counts (tasks by their records'
    /// domain), in key order.
    pub fn domain_overview(&self) -> Result<Vec<DomainOverview>> {
        let mut tasks = std::collections::HashMap::<DomainId, usize>::new();
        for kv in self.t.tasks.iter() {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning tasks"))?;
            let t: TaskRecord = decode(&self.path, &k, &v)?;
            *tasks.entry(t.domain).or_default() += 1;
        }
        self.domains()?
            .into_iter()
            .map(|record| {
                let dk = crate::keys::domain_key(record.id);
                Ok(DomainOverview {
                    gc: self.latest_gc(record.id)?,
                    decision: self.domain_decision(record.id)?,
                    goal_evals: self.t.goal_evals.scan_prefix(dk).count(),
                    goal_policies: self.t.goal_policies.scan_prefix(dk).count(),
                    tasks: tasks.get(&record.id).copied().unwrap_or(0),
                    record,
                })
            })
            .collect()
    }
}

/// Where the store owner exports the GC policy serving `domain` (a policy folder) and its map
/// (`maze.txt`) for the recognizer and the simulator: `<state>/exports/domains/<hash>/`.
pub fn domain_export_dir(state: &std::path::Path, domain: DomainId) -> std::path::PathBuf {
    state
        .join("exports")
        .join("domains")
        .join(domain.to_string())
}

/// The map file inside [`domain_export_dir`].
pub const DOMAIN_MAZE_FILE: &str = "maze.txt";
