//! The store: opening, schema check, writers and readers.

use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, RwLock, RwLockReadGuard};

use gdgr_core::Goal;
use sled::Transactional;
use sled::transaction::{ConflictableTransactionError, TransactionalTree};

use crate::error::{Result, StoreError, is_lock_error};
use crate::keys::{self, GOAL_QUANTUM_M};
use crate::ledger::{self, TxLedger};
use crate::records::*;

/// The schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 1;

pub const META: &str = "meta";
pub const DOMAINS: &str = "domains";
pub const GC_POLICIES: &str = "gc_policies";
pub const GC_WEIGHTS: &str = "gc_weights";
pub const GOAL_EVALS: &str = "goal_evals";
pub const GOAL_POLICIES: &str = "goal_policies";
pub const GOAL_POLICY_WEIGHTS: &str = "goal_policy_weights";
pub const TASKS: &str = "tasks";
pub const EXPERIENCES: &str = "experiences";
/// Tasks the adapter has adapted, keyed by the wire task id (see [`crate::adapted`]). Added to
/// schema v1 without a version bump: a store written before it simply has the tree empty.
pub const ADAPTED_TASKS: &str = "adapted_tasks";
/// Observed agents' fitted models (see [`crate::observers`]); added to schema v1 like
/// [`ADAPTED_TASKS`].
pub const OBSERVERS: &str = "observers";
/// Observed agents' demonstrations (see [`crate::observers`]).
pub const DEMOS: &str = "demos";

/// DomainAdaptationPhase's decision per domain (see [`crate::domains`]); added to schema v1 like
/// [`ADAPTED_TASKS`].
pub const DOMAIN_DECISIONS: &str = "domain_decisions";

/// Every tree of schema v1, in a fixed order.
pub const TREES: [&str; 13] = [
    META,
    DOMAINS,
    GC_POLICIES,
    GC_WEIGHTS,
    GOAL_EVALS,
    GOAL_POLICIES,
    GOAL_POLICY_WEIGHTS,
    TASKS,
    EXPERIENCES,
    ADAPTED_TASKS,
    OBSERVERS,
    DEMOS,
    DOMAIN_DECISIONS,
];

pub(crate) mod meta_keys {
    pub const KIND: &[u8] = b"kind";
    pub const KIND_VALUE: &[u8] = b"gdgr-store";
    pub const SCHEMA_VERSION: &[u8] = b"schema_version";
    pub const CREATED_AT: &[u8] = b"created_at_ms";
    pub const NEXT_TASK_ID: &[u8] = b"next_task_id";
    pub const EXP_HEAD: &[u8] = b"exp_head";
    pub const EXP_NEXT: &[u8] = b"exp_next";
    pub const EXP_BYTES: &[u8] = b"exp_bytes";
    /// `gc_next/` ++ domain u64 BE -> next GC version u32 BE.
    pub const GC_NEXT_PREFIX: &[u8] = b"gc_next/";

    pub fn gc_next(d: crate::records::DomainId) -> Vec<u8> {
        let mut k = GC_NEXT_PREFIX.to_vec();
        k.extend_from_slice(&d.0.to_be_bytes());
        k
    }
}

/// Bounds of the experiences tree; the oldest episodes are dropped first, in the inserting
/// transaction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExperienceLimits {
    pub max_count: u64,
    /// Encoded bytes of the experience values.
    pub max_bytes: u64,
}

impl Default for ExperienceLimits {
    fn default() -> Self {
        Self {
            max_count: 100_000,
            max_bytes: 256 << 20,
        }
    }
}

/// Options of [`Store::open_with`].
#[derive(Debug, Clone, Default)]
pub struct StoreOptions {
    pub experience_limits: ExperienceLimits,
    /// sled page cache, bytes (`None`: 64 MiB).
    pub cache_capacity: Option<u64>,
}

/// Counters of the experiences tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExperienceStats {
    /// Sequence number of the oldest kept experience.
    pub head: u64,
    /// Sequence number the next experience gets.
    pub next: u64,
    pub count: u64,
    pub bytes: u64,
}

pub(crate) struct Trees {
    pub meta: sled::Tree,
    pub domains: sled::Tree,
    pub gc_policies: sled::Tree,
    pub gc_weights: sled::Tree,
    pub goal_evals: sled::Tree,
    pub goal_policies: sled::Tree,
    pub goal_policy_weights: sled::Tree,
    pub tasks: sled::Tree,
    pub experiences: sled::Tree,
    pub adapted: sled::Tree,
    pub observers: sled::Tree,
    pub demos: sled::Tree,
    pub domain_decisions: sled::Tree,
}

impl Trees {
    pub(crate) fn open(db: &sled::Db, path: &Path) -> Result<Self> {
        let t = |name: &'static str| {
            db.open_tree(name)
                .map_err(StoreError::sled(path, "opening a tree"))
        };
        Ok(Self {
            meta: t(META)?,
            domains: t(DOMAINS)?,
            gc_policies: t(GC_POLICIES)?,
            gc_weights: t(GC_WEIGHTS)?,
            goal_evals: t(GOAL_EVALS)?,
            goal_policies: t(GOAL_POLICIES)?,
            goal_policy_weights: t(GOAL_POLICY_WEIGHTS)?,
            tasks: t(TASKS)?,
            experiences: t(EXPERIENCES)?,
            adapted: t(ADAPTED_TASKS)?,
            observers: t(OBSERVERS)?,
            demos: t(DEMOS)?,
            domain_decisions: t(DOMAIN_DECISIONS)?,
        })
    }
}

/// The information state IS = <GC policies, cache> of gdgr, in one sled database.
///
/// One process owns a store (see the crate docs). `Store` is `Send + Sync`: share it in that
/// process with an `Arc`.
pub struct Store {
    pub(crate) db: sled::Db,
    pub(crate) path: PathBuf,
    pub(crate) t: Trees,
    opts: StoreOptions,
    /// Serialises the writers that read before they allocate (GC versions, imports).
    alloc: Mutex<()>,
    /// Held shared by every writer from its transaction to its commit, exclusively by a backup:
    /// a backup copies a store with no write in flight.
    gate: RwLock<()>,
    /// Serialises the ledger file's rewrites (flush, read the counters, write the file).
    ledger_lock: Mutex<()>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

type Tx<T> = std::result::Result<T, ConflictableTransactionError<StoreError>>;

/// A file beside sled's, written once the new store's metadata is durable. A store with the marker
/// in which sled finds nothing is damaged, not new.
pub const MARKER_FILE: &str = "GDGR_STORE";

fn write_marker(path: &Path) -> Result<()> {
    use std::io::Write;
    let io = |e: std::io::Error| StoreError::Open {
        path: path.to_path_buf(),
        reason: format!("writing {MARKER_FILE}: {e}"),
    };
    let mut f = std::fs::File::create(path.join(MARKER_FILE)).map_err(io)?;
    f.write_all(
        b"gdgr-store: a gdgr information state (sled database); see `gdgr store inspect`\n",
    )
    .map_err(io)?;
    f.sync_all().map_err(io)?;
    Ok(())
}

pub(crate) fn empty_but_initialised(path: &Path) -> String {
    let what = match ledger::read_ledger_file(path) {
        Ok(Some(l)) => format!(
            " (the ledger file records {} commits, {} task(s), {} GC policy version(s))",
            l.seq,
            l.next_task_id.saturating_sub(1),
            l.gc_policies.len()
        ),
        _ => String::new(),
    };
    format!(
        "sled recovered no data although the store was initialised ({MARKER_FILE} exists){what}: \
         its database files are damaged, missing or were replaced"
    )
}

/// How long [`open_sled`] waits for a held lock before reporting [`StoreError::Locked`].
pub const LOCK_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Opens the sled database at `dir`, naming a held lock and turning sled's refusals (and panics
/// during its recovery) into errors.
///
/// A lock is retried for [`LOCK_GRACE`]: sled releases its lock when its last handle goes, and
/// its background flusher may hold one for a moment after this process dropped the database.
pub(crate) fn open_sled(dir: &Path, cache_capacity: u64) -> Result<sled::Db> {
    let cfg = sled::Config::new().path(dir).cache_capacity(cache_capacity);
    let deadline = std::time::Instant::now() + LOCK_GRACE;
    let opened = loop {
        let opened = catch_unwind(AssertUnwindSafe(|| cfg.open()));
        match &opened {
            Ok(Err(e)) if is_lock_error(e) && std::time::Instant::now() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            _ => break opened,
        }
    };
    match opened {
        Ok(Ok(db)) => Ok(db),
        Ok(Err(e)) if is_lock_error(&e) => Err(StoreError::Locked {
            path: dir.to_path_buf(),
        }),
        Ok(Err(e)) => Err(StoreError::Open {
            path: dir.to_path_buf(),
            reason: match e {
                sled::Error::Corruption { .. } => format!(
                    "sled found its files corrupt while recovering them (sled says \"{e}\")"
                ),
                e => format!("sled: {e}"),
            },
        }),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(StoreError::Open {
                path: dir.to_path_buf(),
                reason: format!("sled panicked while recovering: {msg}"),
            })
        }
    }
}

/// The sled database under a store folder, raw (no schema check), with [`open_sled`]'s lock
/// grace: for tools and tests that must reach past [`Store`] (damage a record, write a fixture).
pub fn open_raw(dir: &Path) -> Result<sled::Db> {
    open_sled(dir, 64 << 20)
}

/// What the meta tree says about the store, read without writing.
pub(crate) enum Layout {
    /// No gdgr metadata and no data at all.
    Empty,
    /// A gdgr store at this schema version.
    Version(u32),
}

pub(crate) fn read_layout(db: &sled::Db, path: &Path) -> Result<Layout> {
    let names: Vec<Vec<u8>> = db
        .tree_names()
        .into_iter()
        .map(|n| n.to_vec())
        .filter(|n| n.as_slice() != b"__sled__default")
        .collect();
    // A database without a single record is empty, whatever trees it names: e.g. a crash while a
    // new store was being created (its trees exist, its first transaction was not yet durable).
    let mut any_data = db.iter().keys().next().is_some();
    for n in &names {
        if any_data {
            break;
        }
        any_data = db
            .open_tree(n)
            .map_err(StoreError::sled(path, "opening a tree"))?
            .iter()
            .keys()
            .next()
            .is_some();
    }
    if !any_data {
        return Ok(Layout::Empty);
    }
    if !names.iter().any(|n| n.as_slice() == META.as_bytes()) {
        return Err(StoreError::NotAStore {
            path: path.to_path_buf(),
            reason: format!(
                "it has no `meta` tree but holds data in {} tree(s) {:?}",
                names.len(),
                names
                    .iter()
                    .map(|n| String::from_utf8_lossy(n).into_owned())
                    .collect::<Vec<_>>()
            ),
        });
    }
    let meta = db
        .open_tree(META)
        .map_err(StoreError::sled(path, "opening the meta tree"))?;
    let get = |k: &[u8]| meta.get(k).map_err(StoreError::sled(path, "reading meta"));
    match get(meta_keys::KIND)? {
        Some(v) if v.as_ref() == meta_keys::KIND_VALUE => {}
        Some(v) => {
            return Err(StoreError::NotAStore {
                path: path.to_path_buf(),
                reason: format!(
                    "meta kind is {:?}, not \"gdgr-store\"",
                    String::from_utf8_lossy(&v)
                ),
            });
        }
        None => {
            return Err(StoreError::NotAStore {
                path: path.to_path_buf(),
                reason: "its meta tree has no `kind` = \"gdgr-store\"".into(),
            });
        }
    }
    match get(meta_keys::SCHEMA_VERSION)? {
        Some(v) => match <[u8; 4]>::try_from(v.as_ref()) {
            Ok(b) => Ok(Layout::Version(u32::from_be_bytes(b))),
            Err(_) => Err(corrupt(
                path,
                META,
                meta_keys::SCHEMA_VERSION,
                "schema version",
                format!("{} bytes, expected 4", v.len()),
            )),
        },
        None => Err(corrupt(
            path,
            META,
            meta_keys::SCHEMA_VERSION,
            "schema version",
            "missing".into(),
        )),
    }
}

fn tx_u64(tx: &TransactionalTree, path: &Path, key: &[u8]) -> Tx<Option<u64>> {
    match tx.get(key)? {
        None => Ok(None),
        Some(v) => match <[u8; 8]>::try_from(v.as_ref()) {
            Ok(b) => Ok(Some(u64::from_be_bytes(b))),
            Err(_) => Err(ConflictableTransactionError::Abort(corrupt(
                path,
                META,
                key,
                "counter",
                format!("{} bytes, expected 8", v.len()),
            ))),
        },
    }
}

fn abort<T>(e: StoreError) -> Tx<T> {
    Err(ConflictableTransactionError::Abort(e))
}

/// Appends experiences and trims the oldest beyond the limits, inside a transaction.
fn tx_append_experiences(
    meta: &TransactionalTree,
    exp: &TransactionalTree,
    path: &Path,
    limits: ExperienceLimits,
    items: &[Experience],
    source_task: Option<TaskId>,
    l: &mut TxLedger,
) -> Tx<(u64, u32)> {
    let mut head = tx_u64(meta, path, meta_keys::EXP_HEAD)?.unwrap_or(0);
    let mut next = tx_u64(meta, path, meta_keys::EXP_NEXT)?.unwrap_or(0);
    let mut bytes = tx_u64(meta, path, meta_keys::EXP_BYTES)?.unwrap_or(0);
    let first = next;
    for e in items {
        let mut e = e.clone();
        if source_task.is_some() {
            e.source_task = source_task;
        }
        let v = encode(&e);
        bytes += v.len() as u64;
        l.inserted(EXPERIENCES, &exp.insert(&keys::u64_key(next), v)?);
        next += 1;
    }
    while head < next && (next - head > limits.max_count || bytes > limits.max_bytes) {
        let old = exp.remove(&keys::u64_key(head))?;
        l.removed(EXPERIENCES, &old);
        if let Some(old) = old {
            bytes = bytes.saturating_sub(old.len() as u64);
        }
        head += 1;
    }
    meta.insert(meta_keys::EXP_HEAD, &head.to_be_bytes())?;
    meta.insert(meta_keys::EXP_NEXT, &next.to_be_bytes())?;
    meta.insert(meta_keys::EXP_BYTES, &bytes.to_be_bytes())?;
    Ok((first, items.len() as u32))
}

fn check_tolerance(tolerance_m: f32) -> Result<()> {
    if !(tolerance_m.is_finite() && tolerance_m >= 0.0) {
        return Err(StoreError::Invalid {
            what: "tolerance",
            reason: format!("{tolerance_m} m is not a finite >= 0"),
        });
    }
    Ok(())
}

fn distance(a: Goal, b: Goal) -> f64 {
    let dx = f64::from(a.0[0]) - f64::from(b.0[0]);
    let dy = f64::from(a.0[1]) - f64::from(b.0[1]);
    (dx * dx + dy * dy).sqrt()
}

impl Store {
    /// Creates or opens the store in `dir` with default options.
    pub fn open(dir: impl AsRef<Path>) -> Result<Store> {
        Self::open_with(dir, StoreOptions::default())
    }

    /// Creates or opens the store in `dir`. Checks the schema version and the ledger (see
    /// [`crate::ledger`]: every tree holds as many records as were committed, and sled did not
    /// drop the last writes), refusing a store that lost records with
    /// [`StoreError::Damaged`]; never rewrites or deletes anything it cannot read. (sled's own
    /// recovery, which runs before any check can, may have rewritten the damaged tail.)
    pub fn open_with(dir: impl AsRef<Path>, opts: StoreOptions) -> Result<Store> {
        let path = dir.as_ref().to_path_buf();
        if opts.experience_limits.max_count == 0 || opts.experience_limits.max_bytes == 0 {
            return Err(StoreError::Invalid {
                what: "experience limits",
                reason: "both limits must be at least 1".into(),
            });
        }
        if path.exists() && !path.is_dir() {
            return Err(StoreError::Open {
                path: path.clone(),
                reason: "it is not a directory".into(),
            });
        }
        let initialised =
            path.join(MARKER_FILE).exists() || path.join(ledger::LEDGER_FILE).exists();
        // before sled's recovery, which deletes what it cannot use
        let blob_notes = ledger::blob_crc_failures(&path);
        let db =
            open_sled(&path, opts.cache_capacity.unwrap_or(64 << 20)).map_err(|e| match e {
                StoreError::Open { path, reason } if !blob_notes.is_empty() => StoreError::Open {
                    path,
                    reason: format!("{reason}; {}", blob_notes.join("; ")),
                },
                e => e,
            })?;
        let layout = match read_layout(&db, &path) {
            // meta unreadable in a store that was initialised: damage, not a foreign database
            Err(StoreError::NotAStore { reason, .. }) if initialised => {
                return Err(StoreError::Damaged {
                    path,
                    lost: vec![format!(
                        "sled recovered a meta tree without the store's metadata ({reason})"
                    )],
                });
            }
            other => other?,
        };
        match layout {
            Layout::Empty => {
                if initialised {
                    // The store was initialised (the marker is written after the first flush) but
                    // sled recovered nothing: its files are damaged. Do not write over them.
                    return Err(StoreError::Damaged {
                        path: path.clone(),
                        lost: vec![empty_but_initialised(&path)],
                    });
                }
                let t = Trees::open(&db, &path)?;
                let mut init = vec![
                    (meta_keys::KIND.to_vec(), meta_keys::KIND_VALUE.to_vec()),
                    (
                        meta_keys::CREATED_AT.to_vec(),
                        now_ms().to_be_bytes().to_vec(),
                    ),
                    (
                        meta_keys::NEXT_TASK_ID.to_vec(),
                        1u64.to_be_bytes().to_vec(),
                    ),
                    (meta_keys::EXP_HEAD.to_vec(), 0u64.to_be_bytes().to_vec()),
                    (meta_keys::EXP_NEXT.to_vec(), 0u64.to_be_bytes().to_vec()),
                    (meta_keys::EXP_BYTES.to_vec(), 0u64.to_be_bytes().to_vec()),
                    (ledger::SEQ_KEY.to_vec(), 0u64.to_be_bytes().to_vec()),
                ];
                for tree in ledger::counted_trees() {
                    init.push((ledger::count_key(tree), 0u64.to_be_bytes().to_vec()));
                }
                // last, so a store with a schema version is always complete
                init.push((
                    meta_keys::SCHEMA_VERSION.to_vec(),
                    SCHEMA_VERSION.to_be_bytes().to_vec(),
                ));
                t.meta
                    .transaction(|m| {
                        for (k, v) in &init {
                            m.insert(k.as_slice(), v.as_slice())?;
                        }
                        Ok::<_, ConflictableTransactionError<StoreError>>(())
                    })
                    .map_err(|e| StoreError::from_tx(&path, "initialising the store", e))?;
                db.flush().map_err(StoreError::sled(&path, "flushing"))?;
                write_marker(&path)?;
                tracing::info!(path = %path.display(), schema = SCHEMA_VERSION, "created a new gdgr store");
                let s = Store::new(db, path, t, opts);
                s.commit()?;
                Ok(s)
            }
            Layout::Version(v) if v == SCHEMA_VERSION => {
                let t = Trees::open(&db, &path)?;
                let lc = ledger::verify(&db, &path, &path).map_err(|e| match e {
                    StoreError::Damaged { path, mut lost } => {
                        lost.extend(blob_notes.iter().cloned());
                        StoreError::Damaged { path, lost }
                    }
                    e => e,
                })?;
                if !lc.lost.is_empty() {
                    let mut lost = lc.lost;
                    lost.extend(blob_notes);
                    return Err(StoreError::Damaged { path, lost });
                }
                if lc.needs_counters {
                    let n = ledger::migrate_counters(&db, &path)?;
                    tracing::warn!(
                        path = %path.display(),
                        records = n,
                        "the store had no ledger counters (written by an older gdgr): counted its \
                         records once; from now on every open checks that none was lost"
                    );
                }
                if !path.join(MARKER_FILE).exists() {
                    // e.g. a crash between the first flush and the marker, or a migrated store
                    write_marker(&path)?;
                }
                let s = Store::new(db, path, t, opts);
                if lc.file_stale {
                    s.commit()?;
                }
                Ok(s)
            }
            Layout::Version(found) => Err(StoreError::SchemaMismatch {
                found,
                expected: SCHEMA_VERSION,
                path,
            }),
        }
    }

    fn new(db: sled::Db, path: PathBuf, t: Trees, opts: StoreOptions) -> Store {
        Store {
            db,
            path,
            t,
            opts,
            alloc: Mutex::new(()),
            gate: RwLock::new(()),
            ledger_lock: Mutex::new(()),
        }
    }

    /// Held by a writer from its transaction to its commit.
    pub(crate) fn write_gate(&self) -> RwLockReadGuard<'_, ()> {
        self.gate.read().unwrap_or_else(|p| p.into_inner())
    }

    /// Held by a backup: no write is in flight while it is held.
    pub(crate) fn quiesce(&self) -> std::sync::RwLockWriteGuard<'_, ()> {
        self.gate.write().unwrap_or_else(|p| p.into_inner())
    }

    /// Makes every write so far durable (fsync), then rewrites the ledger file (see
    /// [`crate::ledger`]). Every writer of this API calls it before it returns.
    ///
    /// Lock order: `ledger_lock`, then the gate; a writer releases its share of the gate first
    /// ([`Store::commit_after`]).
    pub(crate) fn commit(&self) -> Result<()> {
        let _l = self.ledger_lock.lock().unwrap_or_else(|p| p.into_inner());
        // read with no write in flight (the counters agree), then flush: the file never says
        // more than what is durable
        let snap = {
            let _q = self.quiesce();
            ledger::snapshot(&self.db, &self.path)?
        };
        self.write_ledger(&snap)
    }

    /// [`Store::commit`] for a writer holding its share of the gate, which it gives up first.
    pub(crate) fn commit_after(&self, share: RwLockReadGuard<'_, ()>) -> Result<()> {
        drop(share);
        self.commit()
    }

    /// Flushes, then writes `snap` (read before the flush) as the ledger file.
    pub(crate) fn write_ledger(&self, snap: &ledger::LedgerFile) -> Result<()> {
        self.db
            .flush()
            .map_err(StoreError::sled(&self.path, "flushing"))?;
        ledger::write_ledger_file(&self.path, snap)
    }

    /// The ledger lock, for a backup (which then holds the gate itself).
    pub(crate) fn ledger_guard(&self) -> std::sync::MutexGuard<'_, ()> {
        self.ledger_lock.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The ledger as committed now (what a backup of the store holds).
    pub fn ledger(&self) -> Result<ledger::LedgerFile> {
        let _l = self.ledger_lock.lock().unwrap_or_else(|p| p.into_inner());
        let _q = self.quiesce();
        ledger::snapshot(&self.db, &self.path)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn options(&self) -> &StoreOptions {
        &self.opts
    }

    /// Makes every write so far durable (fsync) and rewrites the ledger file. Every writer of
    /// this API already calls it.
    pub fn flush(&self) -> Result<()> {
        self.commit()
    }

    fn get(&self, tree: &sled::Tree, op: &'static str, key: &[u8]) -> Result<Option<sled::IVec>> {
        tree.get(key).map_err(StoreError::sled(&self.path, op))
    }

    fn dec<T: Record>(&self, key: &[u8], v: &[u8]) -> Result<T> {
        decode::<T>(&self.path, key, v)
    }

    fn scan<T: Record>(&self, tree: &sled::Tree, prefix: &[u8]) -> Result<Vec<T>> {
        tree.scan_prefix(prefix)
            .map(|kv| {
                let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning"))?;
                self.dec::<T>(&k, &v)
            })
            .collect()
    }

    fn require_domain(&self, d: DomainId) -> Result<()> {
        if self
            .get(&self.t.domains, "reading a domain", &keys::domain_key(d))?
            .is_none()
        {
            return Err(StoreError::UnknownDomain { domain: d });
        }
        Ok(())
    }

    fn require_gc(&self, d: DomainId, v: u32) -> Result<()> {
        if self
            .get(
                &self.t.gc_policies,
                "reading a GC policy",
                &keys::gc_key(d, v),
            )?
            .is_none()
        {
            return Err(StoreError::UnknownGc {
                domain: d,
                version: v,
            });
        }
        Ok(())
    }

    // ----- domains -----

    /// Stores (or replaces) a domain, keyed by its dynamics hash, which must match what this build
    /// computes from the maze and settings.
    pub fn put_domain(&self, d: &DomainRecord) -> Result<DomainId> {
        match d.recompute_id() {
            Ok(id) if id == d.id => {}
            Ok(id) => {
                return Err(StoreError::Invalid {
                    what: "domain",
                    reason: format!(
                        "its id {} is not the dynamics hash {id} of its maze and settings",
                        d.id
                    ),
                });
            }
            Err(e) => {
                return Err(StoreError::Invalid {
                    what: "domain",
                    reason: e,
                });
            }
        }
        let _g = self.write_gate();
        let (k, v) = (keys::domain_key(d.id), encode(d));
        let path = &self.path;
        (&self.t.meta, &self.t.domains)
            .transaction(|(meta, domains)| {
                let mut l = TxLedger::new();
                l.inserted(DOMAINS, &domains.insert(&k, v.as_slice())?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(path, "writing a domain", e))?;
        self.commit_after(_g)?;
        Ok(d.id)
    }

    pub fn domain(&self, id: DomainId) -> Result<Option<DomainRecord>> {
        let k = keys::domain_key(id);
        self.get(&self.t.domains, "reading a domain", &k)?
            .map(|v| self.dec(&k, &v))
            .transpose()
    }

    pub fn domains(&self) -> Result<Vec<DomainRecord>> {
        self.scan(&self.t.domains, &[])
    }

    // ----- GC policies -----

    /// Stores a new GC policy version for `domain` (next version number) with its weights; returns
    /// the version.
    pub fn put_gc_policy(
        &self,
        domain: DomainId,
        weights: &[u8],
        training: &serde_json::Value,
        eval: Option<PolicyEval>,
    ) -> Result<u32> {
        let _g = self.alloc.lock().unwrap_or_else(|p| p.into_inner());
        let share = self.write_gate();
        self.put_gc_locked(share, domain, weights, training, eval)
    }

    fn put_gc_locked(
        &self,
        share: RwLockReadGuard<'_, ()>,
        domain: DomainId,
        weights: &[u8],
        training: &serde_json::Value,
        eval: Option<PolicyEval>,
    ) -> Result<u32> {
        if let Some(e) = &eval {
            e.validate("GC policy evaluation")?;
        }
        self.require_domain(domain)?;
        let scanned_next = self.latest_gc(domain)?.map_or(1, |m| m.version + 1);
        let digest = weights_digest(weights);
        let training_json = training.to_string();
        let created_at_ms = now_ms();
        let path = &self.path;
        let version = (&self.t.meta, &self.t.gc_policies, &self.t.gc_weights)
            .transaction(|(meta, gcm, gcw)| {
                let ck = meta_keys::gc_next(domain);
                let counter = match meta.get(&ck)? {
                    None => 1,
                    Some(v) => match <[u8; 4]>::try_from(v.as_ref()) {
                        Ok(b) => u32::from_be_bytes(b),
                        Err(_) => {
                            return abort(corrupt(
                                path,
                                META,
                                &ck,
                                "GC version counter",
                                "expected 4 bytes".into(),
                            ));
                        }
                    },
                };
                let version = counter.max(scanned_next);
                let m = GcPolicyMeta {
                    domain,
                    version,
                    created_at_ms,
                    training_json: training_json.clone(),
                    eval,
                    weights_len: weights.len() as u64,
                    weights_digest: digest,
                };
                let k = keys::gc_key(domain, version);
                let mut l = TxLedger::new();
                l.inserted(GC_POLICIES, &gcm.insert(&k, encode(&m))?);
                l.inserted(GC_WEIGHTS, &gcw.insert(&k, weights)?);
                meta.insert(ck, &(version + 1).to_be_bytes())?;
                l.apply(meta, path)?;
                Ok(version)
            })
            .map_err(|e| StoreError::from_tx(path, "writing a GC policy", e))?;
        self.commit_after(share)?;
        Ok(version)
    }

    /// Imports the shipped GC policy unless the domain already has a version with exactly these
    /// weights. Returns the version holding them and whether it was imported now.
    pub fn import_gc_policy_if_absent(
        &self,
        domain: DomainId,
        weights: &[u8],
        training: &serde_json::Value,
        eval: Option<PolicyEval>,
    ) -> Result<(u32, bool)> {
        let _g = self.alloc.lock().unwrap_or_else(|p| p.into_inner());
        let digest = weights_digest(weights);
        for m in self.gc_policies(domain)? {
            if m.weights_digest == digest
                && m.weights_len == weights.len() as u64
                && self.gc_weights(domain, m.version)?.as_deref() == Some(weights)
            {
                return Ok((m.version, false));
            }
        }
        let share = self.write_gate();
        Ok((
            self.put_gc_locked(share, domain, weights, training, eval)?,
            true,
        ))
    }

    /// Records (or replaces) the evaluation of a GC policy version.
    pub fn set_gc_eval(&self, domain: DomainId, version: u32, eval: PolicyEval) -> Result<()> {
        eval.validate("GC policy evaluation")?;
        let k = keys::gc_key(domain, version);
        let path = &self.path;
        let _g = self.write_gate();
        (&self.t.meta, &self.t.gc_policies)
            .transaction(|(meta, t)| {
                let Some(v) = t.get(k)? else {
                    return abort(StoreError::UnknownGc { domain, version });
                };
                let mut m: GcPolicyMeta =
                    decode(path, &k, &v).map_err(ConflictableTransactionError::Abort)?;
                m.eval = Some(eval);
                let mut l = TxLedger::new();
                l.inserted(GC_POLICIES, &t.insert(&k, encode(&m))?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(path, "updating a GC evaluation", e))?;
        self.commit_after(_g)
    }

    pub fn gc_policy(&self, domain: DomainId, version: u32) -> Result<Option<GcPolicyMeta>> {
        let k = keys::gc_key(domain, version);
        self.get(&self.t.gc_policies, "reading a GC policy", &k)?
            .map(|v| self.dec(&k, &v))
            .transpose()
    }

    /// The domain's GC versions, oldest first (metadata only: weights are not read).
    pub fn gc_policies(&self, domain: DomainId) -> Result<Vec<GcPolicyMeta>> {
        self.scan(&self.t.gc_policies, &keys::domain_key(domain))
    }

    /// The domain's newest GC version.
    pub fn latest_gc(&self, domain: DomainId) -> Result<Option<GcPolicyMeta>> {
        match self
            .t
            .gc_policies
            .scan_prefix(keys::domain_key(domain))
            .next_back()
        {
            None => Ok(None),
            Some(kv) => {
                let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning GC policies"))?;
                Ok(Some(self.dec(&k, &v)?))
            }
        }
    }

    /// The weights of a GC version, checked against the digest in its metadata.
    pub fn gc_weights(&self, domain: DomainId, version: u32) -> Result<Option<Vec<u8>>> {
        let Some(m) = self.gc_policy(domain, version)? else {
            return Ok(None);
        };
        let k = keys::gc_key(domain, version);
        self.checked_weights(
            &self.t.gc_weights,
            GC_WEIGHTS,
            &k,
            m.weights_len,
            m.weights_digest,
        )
    }

    fn checked_weights(
        &self,
        tree: &sled::Tree,
        name: &str,
        k: &[u8],
        len: u64,
        digest: u64,
    ) -> Result<Option<Vec<u8>>> {
        let Some(w) = self.get(tree, "reading weights", k)? else {
            return Err(corrupt(
                &self.path,
                name,
                k,
                "weights",
                "missing although the metadata exists".into(),
            ));
        };
        if w.len() as u64 != len || weights_digest(&w) != digest {
            return Err(corrupt(
                &self.path,
                name,
                k,
                "weights",
                format!(
                    "{} bytes with digest {:016x}, the metadata says {len} bytes, {digest:016x}",
                    w.len(),
                    weights_digest(&w)
                ),
            ));
        }
        Ok(Some(w.to_vec()))
    }

    // ----- goal evaluations (the cache) -----

    /// Stores (or replaces) the cached evaluation of a GC version on a goal (key: goal in mm).
    pub fn put_goal_eval(&self, e: &GoalEval) -> Result<()> {
        e.eval.validate("goal evaluation")?;
        let q = keys::quantise(e.goal)?;
        self.require_domain(e.domain)?;
        self.require_gc(e.domain, e.gc_version)?;
        let (k, v) = (keys::goal_key(e.domain, e.gc_version, q), encode(e));
        let path = &self.path;
        let _g = self.write_gate();
        (&self.t.meta, &self.t.goal_evals)
            .transaction(|(meta, evals)| {
                let mut l = TxLedger::new();
                l.inserted(GOAL_EVALS, &evals.insert(&k, v.as_slice())?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(path, "writing a goal evaluation", e))?;
        self.commit_after(_g)
    }

    /// Nearest goal-keyed record of `tree` under (domain, version) within `tolerance_m` of `goal`.
    fn find_near<T: Record>(
        &self,
        tree: &sled::Tree,
        domain: DomainId,
        version: u32,
        goal: Goal,
        tolerance_m: f32,
        goal_of: impl Fn(&T) -> Goal,
    ) -> Result<Option<Found<T>>> {
        check_tolerance(tolerance_m)?;
        let q = keys::quantise(goal)?;
        // +1 mm covers the rounding of both goals.
        let t = ((f64::from(tolerance_m) / GOAL_QUANTUM_M).ceil() as i64 + 1)
            .min(i64::from(i32::MAX)) as i32;
        let lo = keys::goal_key(domain, version, [q[0].saturating_sub(t), i32::MIN]);
        let hi = keys::goal_key(domain, version, [q[0].saturating_add(t), i32::MAX]);
        let mut best: Option<Found<T>> = None;
        for kv in tree.range(lo..=hi) {
            let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning goals"))?;
            let Some((_, _, kq)) = keys::parse_goal_key(&k) else {
                return Err(corrupt(
                    &self.path,
                    T::TREE,
                    &k,
                    T::WHAT,
                    "malformed key".into(),
                ));
            };
            if (i64::from(kq[1]) - i64::from(q[1])).abs() > i64::from(t) {
                continue;
            }
            let rec: T = self.dec(&k, &v)?;
            let d = distance(goal_of(&rec), goal);
            if d <= f64::from(tolerance_m)
                && best.as_ref().is_none_or(|b| d < f64::from(b.distance_m))
            {
                best = Some(Found {
                    record: rec,
                    distance_m: d as f32,
                });
            }
        }
        Ok(best)
    }

    /// The cached evaluation of GC `gc_version` on the stored goal nearest `goal`, if one lies
    /// within `tolerance_m` metres. Another GC version never matches.
    pub fn find_goal_eval(
        &self,
        domain: DomainId,
        gc_version: u32,
        goal: Goal,
        tolerance_m: f32,
    ) -> Result<Option<Found<GoalEval>>> {
        self.find_near(
            &self.t.goal_evals,
            domain,
            gc_version,
            goal,
            tolerance_m,
            |e: &GoalEval| e.goal,
        )
    }

    /// Every cached evaluation of a GC version.
    pub fn goal_evals(&self, domain: DomainId, gc_version: u32) -> Result<Vec<GoalEval>> {
        self.scan(&self.t.goal_evals, &keys::goal_prefix(domain, gc_version))
    }

    // ----- goal policies -----

    fn goal_policy_meta(p: &GoalPolicy, source_task: Option<TaskId>) -> GoalPolicyMeta {
        let mut m = p.meta.clone();
        m.weights_len = p.weights.len() as u64;
        m.weights_digest = weights_digest(&p.weights);
        if source_task.is_some() {
            m.source_task = source_task;
        }
        m
    }

    fn validate_goal_policy(p: &GoalPolicy) -> Result<[i32; 2]> {
        for (n, x) in [
            ("success_before", p.meta.success_before),
            ("success_after", p.meta.success_after),
        ] {
            if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                return Err(StoreError::Invalid {
                    what: "goal policy",
                    reason: format!("{n} {x} not in [0, 1]"),
                });
            }
        }
        keys::quantise(p.meta.goal)
    }

    /// Stores (or replaces) a fine-tuned goal policy and its weights, atomically.
    pub fn put_goal_policy(&self, p: &GoalPolicy) -> Result<()> {
        let q = Self::validate_goal_policy(p)?;
        self.require_domain(p.meta.domain)?;
        self.require_gc(p.meta.domain, p.meta.parent_gc_version)?;
        let k = keys::goal_key(p.meta.domain, p.meta.parent_gc_version, q);
        let m = encode(&Self::goal_policy_meta(p, None));
        let path = &self.path;
        let _g = self.write_gate();
        (
            &self.t.meta,
            &self.t.goal_policies,
            &self.t.goal_policy_weights,
        )
            .transaction(|(meta, gm, gw)| {
                let mut l = TxLedger::new();
                l.inserted(GOAL_POLICIES, &gm.insert(&k, m.as_slice())?);
                l.inserted(GOAL_POLICY_WEIGHTS, &gw.insert(&k, p.weights.as_slice())?);
                l.apply(meta, path)
            })
            .map_err(|e| StoreError::from_tx(path, "writing a goal policy", e))?;
        self.commit_after(_g)
    }

    /// The goal policy fine-tuned from GC `parent_gc_version` nearest `goal` within `tolerance_m`
    /// (metadata only; load the weights with [`Store::goal_policy_weights`]).
    pub fn find_goal_policy(
        &self,
        domain: DomainId,
        parent_gc_version: u32,
        goal: Goal,
        tolerance_m: f32,
    ) -> Result<Option<Found<GoalPolicyMeta>>> {
        self.find_near(
            &self.t.goal_policies,
            domain,
            parent_gc_version,
            goal,
            tolerance_m,
            |m: &GoalPolicyMeta| m.goal,
        )
    }

    pub fn goal_policies(
        &self,
        domain: DomainId,
        parent_gc_version: u32,
    ) -> Result<Vec<GoalPolicyMeta>> {
        self.scan(
            &self.t.goal_policies,
            &keys::goal_prefix(domain, parent_gc_version),
        )
    }

    /// The weights of a stored goal policy, checked against its digest.
    pub fn goal_policy_weights(&self, meta: &GoalPolicyMeta) -> Result<Option<Vec<u8>>> {
        let k = keys::goal_key(
            meta.domain,
            meta.parent_gc_version,
            keys::quantise(meta.goal)?,
        );
        let Some(v) = self.get(&self.t.goal_policies, "reading a goal policy", &k)? else {
            return Ok(None);
        };
        let stored: GoalPolicyMeta = self.dec(&k, &v)?;
        self.checked_weights(
            &self.t.goal_policy_weights,
            GOAL_POLICY_WEIGHTS,
            &k,
            stored.weights_len,
            stored.weights_digest,
        )
    }

    // ----- tasks: UpdateInformationStatePhase -----

    /// UpdateInformationStatePhase (Algorithm 1, line 11), the store's one entry point for it:
    /// writes one task's outcome and everything it produced (goal evaluations, goal policies
    /// with weights, experiences) in one sled transaction over all trees, then flushes. When this
    /// returns `Ok`, the task and all its records are durable; when it fails (or the process dies
    /// before it returns), none of them is in the store. The store fills `outcome.products` and
    /// each record's `source_task`.
    ///
    /// `adapted`: the wire id of the adapted task (GoalsAdaptationPhase through the adapter)
    /// this outcome completes; it must be pending and is marked done in the same transaction
    /// ([`StoreError::DuplicateTask`] if its outcome is already stored,
    /// [`StoreError::UnknownTask`] if it was never adapted; nothing is written then). `None` for
    /// a task that was not adapted through the store owner.
    pub fn update_information_state(
        &self,
        adapted: Option<u64>,
        outcome: TaskRecord,
        new_goal_evals: &[GoalEval],
        new_goal_policies: &[GoalPolicy],
        experiences: &[Experience],
    ) -> Result<TaskId> {
        let wire = adapted;
        outcome.validate()?;
        let domain = outcome.domain;
        let mismatch = |what: &'static str, d: DomainId| StoreError::Invalid {
            what,
            reason: format!("its domain {d} is not the task's domain {domain}"),
        };
        let mut gc_refs: Vec<u32> = outcome.gc_version.into_iter().collect();
        let mut eval_keys = Vec::with_capacity(new_goal_evals.len());
        for e in new_goal_evals {
            if e.domain != domain {
                return Err(mismatch("goal evaluation", e.domain));
            }
            e.eval.validate("goal evaluation")?;
            let q = keys::quantise(e.goal)?;
            eval_keys.push((
                keys::goal_key(domain, e.gc_version, q),
                GoalRef {
                    gc_version: e.gc_version,
                    goal_mm: q,
                },
            ));
            gc_refs.push(e.gc_version);
        }
        let mut policy_items = Vec::with_capacity(new_goal_policies.len());
        for p in new_goal_policies {
            if p.meta.domain != domain {
                return Err(mismatch("goal policy", p.meta.domain));
            }
            let q = Self::validate_goal_policy(p)?;
            let r = GoalRef {
                gc_version: p.meta.parent_gc_version,
                goal_mm: q,
            };
            policy_items.push((
                keys::goal_key(domain, r.gc_version, q),
                r,
                Self::goal_policy_meta(p, None),
            ));
            gc_refs.push(p.meta.parent_gc_version);
        }
        for x in experiences {
            if x.domain != domain {
                return Err(mismatch("experience", x.domain));
            }
        }
        gc_refs.sort_unstable();
        gc_refs.dedup();
        let limits = self.opts.experience_limits;
        let path = &self.path;
        let t = &self.t;
        let _g = self.write_gate();
        let id = (
            &t.meta,
            &t.domains,
            &t.gc_policies,
            &t.goal_evals,
            &t.goal_policies,
            &t.goal_policy_weights,
            &t.tasks,
            &t.experiences,
            &t.adapted,
        )
            .transaction(
                |(meta, domains, gcm, evals, gpm, gpw, tasks, exps, adapted)| {
                    if domains.get(keys::domain_key(domain))?.is_none() {
                        return abort(StoreError::UnknownDomain { domain });
                    }
                    let mut adapted_rec = None;
                    if let Some(w) = wire {
                        let k = keys::u64_key(w);
                        let Some(v) = adapted.get(k)? else {
                            return abort(StoreError::UnknownTask { wire_id: w });
                        };
                        let rec: crate::adapted::AdaptedTask =
                            decode(path, &k, &v).map_err(ConflictableTransactionError::Abort)?;
                        if let crate::adapted::AdaptedState::Done { task } = rec.state {
                            return abort(StoreError::DuplicateTask { wire_id: w, task });
                        }
                        adapted_rec = Some((k, rec));
                    }
                    for &v in &gc_refs {
                        if gcm.get(keys::gc_key(domain, v))?.is_none() {
                            return abort(StoreError::UnknownGc { domain, version: v });
                        }
                    }
                    let id = TaskId(tx_u64(meta, path, meta_keys::NEXT_TASK_ID)?.unwrap_or(1));
                    meta.insert(meta_keys::NEXT_TASK_ID, &(id.0 + 1).to_be_bytes())?;
                    let mut l = TxLedger::new();
                    let mut products = TaskProducts::default();
                    for (e, (k, r)) in new_goal_evals.iter().zip(&eval_keys) {
                        let mut e = e.clone();
                        e.source_task = Some(id);
                        l.inserted(GOAL_EVALS, &evals.insert(k, encode(&e))?);
                        products.goal_evals.push(*r);
                    }
                    for (p, (k, r, m)) in new_goal_policies.iter().zip(&policy_items) {
                        let mut m = m.clone();
                        m.source_task = Some(id);
                        l.inserted(GOAL_POLICIES, &gpm.insert(k, encode(&m))?);
                        l.inserted(GOAL_POLICY_WEIGHTS, &gpw.insert(k, p.weights.as_slice())?);
                        products.goal_policies.push(*r);
                    }
                    let (first, n) = tx_append_experiences(
                        meta,
                        exps,
                        path,
                        limits,
                        experiences,
                        Some(id),
                        &mut l,
                    )?;
                    products.first_experience = first;
                    products.experiences = n;
                    let mut task = outcome.clone();
                    task.products = products;
                    l.inserted(TASKS, &tasks.insert(&keys::task_key(id), encode(&task))?);
                    if let Some((k, mut rec)) = adapted_rec.clone() {
                        rec.state = crate::adapted::AdaptedState::Done { task: id };
                        l.inserted(ADAPTED_TASKS, &adapted.insert(&k, encode(&rec))?);
                    }
                    l.apply(meta, path)?;
                    Ok(id)
                },
            )
            .map_err(|e| {
                StoreError::from_tx(path, "writing a task (update_information_state)", e)
            })?;
        self.commit_after(_g)?;
        Ok(id)
    }

    pub fn task(&self, id: TaskId) -> Result<Option<TaskRecord>> {
        let k = keys::task_key(id);
        self.get(&self.t.tasks, "reading a task", &k)?
            .map(|v| self.dec(&k, &v))
            .transpose()
    }

    /// The newest `n` tasks, newest first.
    pub fn last_tasks(&self, n: usize) -> Result<Vec<(TaskId, TaskRecord)>> {
        self.t
            .tasks
            .iter()
            .rev()
            .take(n)
            .map(|kv| {
                let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning tasks"))?;
                let id = keys::parse_u64(&k).ok_or_else(|| {
                    corrupt(&self.path, TASKS, &k, "task", "malformed key".into())
                })?;
                Ok((TaskId(id), self.dec(&k, &v)?))
            })
            .collect()
    }

    /// Tasks with ids in `range`, oldest first.
    pub fn tasks(&self, range: Range<u64>) -> Result<Vec<(TaskId, TaskRecord)>> {
        self.t
            .tasks
            .range(keys::u64_key(range.start)..keys::u64_key(range.end))
            .map(|kv| {
                let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning tasks"))?;
                let id = keys::parse_u64(&k).ok_or_else(|| {
                    corrupt(&self.path, TASKS, &k, "task", "malformed key".into())
                })?;
                Ok((TaskId(id), self.dec(&k, &v)?))
            })
            .collect()
    }

    fn meta_u64(&self, key: &[u8]) -> Result<Option<u64>> {
        match self.get(&self.t.meta, "reading meta", key)? {
            None => Ok(None),
            Some(v) => <[u8; 8]>::try_from(v.as_ref())
                .map(|b| Some(u64::from_be_bytes(b)))
                .map_err(|_| {
                    corrupt(
                        &self.path,
                        META,
                        key,
                        "counter",
                        format!("{} bytes, expected 8", v.len()),
                    )
                }),
        }
    }

    /// The id the next task will get.
    pub fn next_task_id(&self) -> Result<TaskId> {
        Ok(TaskId(self.meta_u64(meta_keys::NEXT_TASK_ID)?.unwrap_or(1)))
    }

    // ----- experiences -----

    /// Appends experiences outside a task (trimming the oldest beyond the limits in the same
    /// transaction); returns their sequence numbers.
    pub fn append_experiences(&self, items: &[Experience]) -> Result<Range<u64>> {
        let limits = self.opts.experience_limits;
        let path = &self.path;
        let _g = self.write_gate();
        let (first, n) = (&self.t.meta, &self.t.experiences)
            .transaction(|(meta, exps)| {
                let mut l = TxLedger::new();
                let r = tx_append_experiences(meta, exps, path, limits, items, None, &mut l)?;
                l.apply(meta, path)?;
                Ok(r)
            })
            .map_err(|e| StoreError::from_tx(path, "appending experiences", e))?;
        self.commit_after(_g)?;
        Ok(first..first + u64::from(n))
    }

    /// Up to `limit` experiences from sequence number `from` on, oldest first.
    pub fn experiences(&self, from: u64, limit: usize) -> Result<Vec<(u64, Experience)>> {
        self.t
            .experiences
            .range(keys::u64_key(from)..)
            .take(limit)
            .map(|kv| {
                let (k, v) = kv.map_err(StoreError::sled(&self.path, "scanning experiences"))?;
                let s = keys::parse_u64(&k).ok_or_else(|| {
                    corrupt(
                        &self.path,
                        EXPERIENCES,
                        &k,
                        "experience",
                        "malformed key".into(),
                    )
                })?;
                Ok((s, self.dec(&k, &v)?))
            })
            .collect()
    }

    pub fn experience_stats(&self) -> Result<ExperienceStats> {
        let head = self.meta_u64(meta_keys::EXP_HEAD)?.unwrap_or(0);
        let next = self.meta_u64(meta_keys::EXP_NEXT)?.unwrap_or(0);
        let bytes = self.meta_u64(meta_keys::EXP_BYTES)?.unwrap_or(0);
        Ok(ExperienceStats {
            head,
            next,
            count: next - head.min(next),
            bytes,
        })
    }

    /// The store's schema version (always [`SCHEMA_VERSION`] for an open store).
    pub fn schema_version(&self) -> u32 {
        SCHEMA_VERSION
    }
}
