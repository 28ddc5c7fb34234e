//! Schema migrations: a registry of steps vN -> vN+1, each run as one sled transaction that also
//! bumps the schema version, then flushed. A step that meets a record it cannot read aborts and
//! leaves the store at vN: a migration never drops data.
//!
//! History:
//! - v0 (pre-release, kept as the migration test case): values had no format byte; goal
//!   evaluations lacked `eval_seconds` and `source_task`; the meta tree held only `kind` and
//!   `schema_version`; the trees were `meta`, `domains`, `gc_policies`, `gc_weights`, `goal_evals`.
//! - v1: every value starts with its record format byte; counters in `meta`; goal policies,
//!   tasks and experiences.

use std::fmt;
use std::path::{Path, PathBuf};

use sled::Transactional;
use sled::transaction::ConflictableTransactionError;

use crate::error::{Result, StoreError};
use crate::records::*;
use crate::store::*;

/// One migration step.
pub struct MigrationStep {
    pub from: u32,
    pub to: u32,
    pub description: &'static str,
    /// Runs the step (one transaction, including the version bump); returns records rewritten.
    run: fn(&sled::Db, &Path) -> Result<u64>,
}

/// Every step, in order: `MIGRATIONS[i].from == i`, the last one ends at [`SCHEMA_VERSION`].
pub static MIGRATIONS: &[MigrationStep] = &[MigrationStep {
    from: 0,
    to: 1,
    description: "add record format bytes; goal evaluations gain eval_seconds (0 = unknown) and source_task; \
                  task, experience and GC version counters in meta",
    run: v0_to_v1,
}];

/// One step that ran.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepReport {
    pub from: u32,
    pub to: u32,
    pub description: String,
    pub records_rewritten: u64,
}

/// The result of [`Store::migrate`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MigrateReport {
    pub path: PathBuf,
    pub from: u32,
    pub to: u32,
    pub steps: Vec<StepReport>,
}

impl fmt::Display for MigrateReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.steps.is_empty() {
            return write!(
                f,
                "store {} is at schema v{}: nothing to migrate",
                self.path.display(),
                self.to
            );
        }
        writeln!(
            f,
            "store {}: migrated schema v{} -> v{}",
            self.path.display(),
            self.from,
            self.to
        )?;
        for s in &self.steps {
            writeln!(
                f,
                "  v{} -> v{}: {} records rewritten ({})",
                s.from, s.to, s.records_rewritten, s.description
            )?;
        }
        Ok(())
    }
}

impl Store {
    /// Upgrades the store at `dir` to [`SCHEMA_VERSION`], step by step; refuses stores of a newer
    /// version. Each step is atomic; a failure leaves the store at the last completed version.
    pub fn migrate(dir: impl AsRef<Path>) -> Result<MigrateReport> {
        let path = dir.as_ref().to_path_buf();
        if !path.join("db").exists() && !path.join("conf").exists() {
            return Err(StoreError::Missing {
                path,
                reason: "no sled database (conf/db files) there".into(),
            });
        }
        let db = open_sled(&path, 64 << 20)?;
        let from = match read_layout(&db, &path)? {
            Layout::Empty => {
                return Err(StoreError::Missing {
                    path,
                    reason: "the database is empty: nothing to migrate".into(),
                });
            }
            Layout::Version(v) => v,
        };
        if from > SCHEMA_VERSION {
            return Err(StoreError::SchemaMismatch {
                found: from,
                expected: SCHEMA_VERSION,
                path,
            });
        }
        let mut report = MigrateReport {
            path: path.clone(),
            from,
            to: from,
            steps: Vec::new(),
        };
        while report.to < SCHEMA_VERSION {
            let v = report.to;
            let step =
                MIGRATIONS
                    .iter()
                    .find(|s| s.from == v)
                    .ok_or_else(|| StoreError::Migrate {
                        path: path.clone(),
                        from: v,
                        to: v + 1,
                        reason: "no migration step registered".into(),
                    })?;
            tracing::info!(path = %path.display(), from = step.from, to = step.to, "migrating the store");
            let n = (step.run)(&db, &path).map_err(|e| StoreError::Migrate {
                path: path.clone(),
                from: step.from,
                to: step.to,
                reason: e.to_string(),
            })?;
            db.flush().map_err(StoreError::sled(&path, "flushing"))?;
            report.steps.push(StepReport {
                from: step.from,
                to: step.to,
                description: step.description.to_string(),
                records_rewritten: n,
            });
            report.to = step.to;
        }
        Ok(report)
    }
}

/// The v0 format, kept to migrate from (and to build the migration test's fixture).
pub mod v0 {
    use std::path::Path;

    use gdgr_core::Goal;
    use serde::{Deserialize, Serialize};

    use crate::error::{Result, StoreError};
    use crate::keys;
    use crate::records::{DomainId, DomainRecord, GcPolicyMeta, PolicyEval};
    use crate::store::{DOMAINS, GC_POLICIES, GC_WEIGHTS, GOAL_EVALS, META};

    pub const SCHEMA_VERSION: u32 = 0;

    /// A v0 goal evaluation: no `eval_seconds`, no `source_task`, no format byte.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub struct GoalEvalV0 {
        pub domain: DomainId,
        pub gc_version: u32,
        pub goal: Goal,
        pub eval: PolicyEval,
        pub created_at_ms: u64,
    }

    /// Writes a v0 store at `dir` (a test fixture): one domain, GC policies with weights, evals.
    #[doc(hidden)]
    pub fn write_fixture(
        dir: &Path,
        domain: &DomainRecord,
        gcs: &[(GcPolicyMeta, Vec<u8>)],
        evals: &[GoalEvalV0],
    ) -> Result<()> {
        let sled_err = |source| StoreError::Sled {
            path: dir.to_path_buf(),
            op: "writing a v0 fixture",
            source,
        };
        let db = crate::store::open_raw(dir)?;
        let tree = |n: &str| db.open_tree(n).map_err(sled_err);
        let meta = tree(META)?;
        meta.insert(b"kind", b"gdgr-store".as_slice())
            .map_err(sled_err)?;
        meta.insert(b"schema_version", &SCHEMA_VERSION.to_be_bytes())
            .map_err(sled_err)?;
        tree(DOMAINS)?
            .insert(keys::domain_key(domain.id), body(domain))
            .map_err(sled_err)?;
        for (m, w) in gcs {
            let k = keys::gc_key(m.domain, m.version);
            tree(GC_POLICIES)?.insert(k, body(m)).map_err(sled_err)?;
            tree(GC_WEIGHTS)?
                .insert(k, w.as_slice())
                .map_err(sled_err)?;
        }
        for e in evals {
            let k = keys::goal_key(e.domain, e.gc_version, keys::quantise(e.goal)?);
            tree(GOAL_EVALS)?.insert(k, body(e)).map_err(sled_err)?;
        }
        db.flush().map_err(sled_err)?;
        Ok(())
    }

    fn body<T: Serialize>(v: &T) -> Vec<u8> {
        postcard::to_stdvec(v).expect("postcard serialisation")
    }
}

fn v0_to_v1(db: &sled::Db, path: &Path) -> Result<u64> {
    let tree = |n: &str| {
        db.open_tree(n)
            .map_err(StoreError::sled(path, "opening a tree"))
    };
    let (meta, domains, gcm, evals) = (
        tree(META)?,
        tree(DOMAINS)?,
        tree(GC_POLICIES)?,
        tree(GOAL_EVALS)?,
    );
    let read_all = |t: &sled::Tree| -> Result<Vec<(sled::IVec, sled::IVec)>> {
        t.iter()
            .collect::<std::result::Result<_, _>>()
            .map_err(StoreError::sled(path, "scanning"))
    };
    let bad = |tree: &str, k: &[u8], what: &str, e: postcard::Error| {
        corrupt(
            path,
            tree,
            k,
            what,
            format!("not a v0 record: postcard: {e}"),
        )
    };
    // Decode everything first: any unreadable record stops the step before a write.
    let mut new_domains = Vec::new();
    for (k, v) in read_all(&domains)? {
        let d: DomainRecord =
            postcard::from_bytes(&v).map_err(|e| bad(DOMAINS, &k, "domain", e))?;
        new_domains.push((k, encode(&d)));
    }
    let mut new_gcs = Vec::new();
    let mut gc_next: std::collections::BTreeMap<DomainId, u32> = Default::default();
    for (k, v) in read_all(&gcm)? {
        let m: GcPolicyMeta =
            postcard::from_bytes(&v).map_err(|e| bad(GC_POLICIES, &k, "GC policy", e))?;
        let n = gc_next.entry(m.domain).or_insert(1);
        *n = (*n).max(m.version + 1);
        new_gcs.push((k, encode(&m)));
    }
    let mut new_evals = Vec::new();
    for (k, v) in read_all(&evals)? {
        let e: v0::GoalEvalV0 =
            postcard::from_bytes(&v).map_err(|e| bad(GOAL_EVALS, &k, "goal evaluation", e))?;
        let e1 = GoalEval {
            domain: e.domain,
            gc_version: e.gc_version,
            goal: e.goal,
            eval: e.eval,
            eval_seconds: 0.0,
            created_at_ms: e.created_at_ms,
            source_task: None,
        };
        new_evals.push((k, encode(&e1)));
    }
    let n = (new_domains.len() + new_gcs.len() + new_evals.len()) as u64;
    (&meta, &domains, &gcm, &evals)
        .transaction(|(meta, domains, gcm, evals)| {
            for (k, v) in &new_domains {
                domains.insert(k, v.as_slice())?;
            }
            for (k, v) in &new_gcs {
                gcm.insert(k, v.as_slice())?;
            }
            for (k, v) in &new_evals {
                evals.insert(k, v.as_slice())?;
            }
            for (d, next) in &gc_next {
                meta.insert(meta_keys::gc_next(*d), &next.to_be_bytes())?;
            }
            for k in [
                meta_keys::EXP_HEAD,
                meta_keys::EXP_NEXT,
                meta_keys::EXP_BYTES,
            ] {
                meta.insert(k, &0u64.to_be_bytes())?;
            }
            meta.insert(meta_keys::NEXT_TASK_ID, &1u64.to_be_bytes())?;
            meta.insert(meta_keys::CREATED_AT, &now_ms().to_be_bytes())?;
            meta.insert(meta_keys::SCHEMA_VERSION, &1u32.to_be_bytes())?;
            Ok::<_, ConflictableTransactionError<StoreError>>(())
        })
        .map_err(|e| StoreError::from_tx(path, "migrating v0 -> v1", e))?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_is_contiguous_to_current() {
        for (i, s) in MIGRATIONS.iter().enumerate() {
            assert_eq!(s.from, i as u32);
            assert_eq!(s.to, s.from + 1);
        }
        assert_eq!(MIGRATIONS.last().unwrap().to, SCHEMA_VERSION);
    }
}
