//! The ledger: what the store has committed, kept twice, so that what sled's recovery drops is
//! detected instead of silently gone.
//!
//! sled recovers from a damaged log by truncating it at the first bad message (and from a blob
//! whose CRC fails by dropping it and everything logged after it) without an error. Counters
//! written in the same transaction as the records are dropped with them, so the store keeps two
//! copies of its counts:
//!
//! * in the `meta` tree, written in the same transaction as every record: `ledger_seq` (one per
//!   committed write) and `count/<tree>` (records of each tree). A tree whose record count differs
//!   from its counter lost records (or gained ones sled should not have);
//! * in the file [`LEDGER_FILE`] beside sled's files, rewritten (temporary file, rename)
//!   after every flushed commit: the same counters, the next task id and the list of GC policies.
//!   sled can never be behind this file without having lost a committed write: the file is
//!   written only after the flush made the commit durable. (It may be ahead by one commit after a
//!   crash between the flush and the rewrite: then sled is ahead, which is no loss.)
//!
//! [`verify`] compares both with the recovered trees; every [`Store::open`](crate::Store::open)
//! runs it and refuses a store that lost records ([`StoreError::Damaged`]); `gdgr store check`
//! reports the same. A store written before the ledger existed gets its counters computed once
//! when it is first opened ([`migrate_counters`], logged).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sled::transaction::{ConflictableTransactionError, TransactionalTree};

use crate::error::{Result, StoreError};
use crate::keys;
use crate::records::{DomainId, corrupt, now_ms};
use crate::store::{GC_POLICIES, META, TASKS, TREES, meta_keys};

/// The ledger file beside sled's files.
pub const LEDGER_FILE: &str = "GDGR_LEDGER";

/// Meta key of the commit sequence number.
pub(crate) const SEQ_KEY: &[u8] = b"ledger_seq";
const COUNT_PREFIX: &str = "count/";

/// The trees whose records are counted (every tree but `meta`).
pub fn counted_trees() -> impl Iterator<Item = &'static str> {
    TREES.into_iter().filter(|t| *t != META)
}

pub(crate) fn count_key(tree: &str) -> Vec<u8> {
    format!("{COUNT_PREFIX}{tree}").into_bytes()
}

fn tree_index(tree: &str) -> usize {
    TREES
        .iter()
        .position(|t| *t == tree)
        .expect("a tree of schema v1")
}

/// Record-count changes of one transaction, applied to `meta` with a bump of the sequence number.
/// Make one inside the transaction closure (sled may run it more than once).
pub(crate) struct TxLedger {
    delta: [i64; TREES.len()],
}

type Tx<T> = std::result::Result<T, ConflictableTransactionError<StoreError>>;

impl TxLedger {
    pub(crate) fn new() -> Self {
        Self {
            delta: [0; TREES.len()],
        }
    }

    /// Counts an insert whose previous value was `old`.
    pub(crate) fn inserted(&mut self, tree: &str, old: &Option<sled::IVec>) {
        if old.is_none() {
            self.delta[tree_index(tree)] += 1;
        }
    }

    /// Counts a removal whose previous value was `old`.
    pub(crate) fn removed(&mut self, tree: &str, old: &Option<sled::IVec>) {
        if old.is_some() {
            self.delta[tree_index(tree)] -= 1;
        }
    }

    /// Writes the new counts and the next sequence number into `meta`.
    pub(crate) fn apply(&self, meta: &TransactionalTree, path: &Path) -> Tx<()> {
        for (i, &d) in self.delta.iter().enumerate() {
            if d == 0 {
                continue;
            }
            let k = count_key(TREES[i]);
            let n = tx_counter(meta, path, &k)?.unwrap_or(0);
            let n = (n as i64 + d).max(0) as u64;
            meta.insert(k, &n.to_be_bytes())?;
        }
        let seq = tx_counter(meta, path, SEQ_KEY)?.unwrap_or(0);
        meta.insert(SEQ_KEY, &(seq + 1).to_be_bytes())?;
        Ok(())
    }
}

fn tx_counter(meta: &TransactionalTree, path: &Path, k: &[u8]) -> Tx<Option<u64>> {
    match meta.get(k)? {
        None => Ok(None),
        Some(v) => <[u8; 8]>::try_from(v.as_ref())
            .map(|b| Some(u64::from_be_bytes(b)))
            .map_err(|_| {
                ConflictableTransactionError::Abort(corrupt(
                    path,
                    META,
                    k,
                    "ledger counter",
                    format!("{} bytes, expected 8", v.len()),
                ))
            }),
    }
}

/// What the ledger file holds (JSON).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LedgerFile {
    /// Layout of this file.
    pub format: u32,
    /// Commits so far (`ledger_seq` in meta).
    pub seq: u64,
    /// The id the next task gets: tasks `1..next_task_id` were written.
    pub next_task_id: u64,
    /// Records per tree.
    pub counts: BTreeMap<String, u64>,
    /// Every GC policy: (domain as hex, version).
    pub gc_policies: Vec<(String, u32)>,
    pub written_ms: u64,
}

/// The ledger as the recovered database holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DbLedger {
    /// `None`: the store has no counters yet (written before the ledger existed).
    pub seq: Option<u64>,
    pub counts: BTreeMap<String, u64>,
    pub next_task_id: u64,
}

fn meta_u64(meta: &sled::Tree, path: &Path, k: &[u8]) -> Result<Option<u64>> {
    match meta
        .get(k)
        .map_err(StoreError::sled(path, "reading the ledger in meta"))?
    {
        None => Ok(None),
        Some(v) => <[u8; 8]>::try_from(v.as_ref())
            .map(|b| Some(u64::from_be_bytes(b)))
            .map_err(|_| {
                corrupt(
                    path,
                    META,
                    k,
                    "ledger counter",
                    format!("{} bytes, expected 8", v.len()),
                )
            }),
    }
}

/// The counters in meta. Consistent only with no write in flight: the owner holds its writers
/// off (`Store::quiesce`) around it; a database nobody else opened has none.
pub(crate) fn read_db_ledger(db: &sled::Db, path: &Path) -> Result<DbLedger> {
    let meta = db
        .open_tree(META)
        .map_err(StoreError::sled(path, "opening the meta tree"))?;
    let seq = meta_u64(&meta, path, SEQ_KEY)?;
    let mut counts = BTreeMap::new();
    for t in counted_trees() {
        if let Some(n) = meta_u64(&meta, path, &count_key(t))? {
            counts.insert(t.to_string(), n);
        }
    }
    let next_task_id = meta_u64(&meta, path, meta_keys::NEXT_TASK_ID)?.unwrap_or(1);
    Ok(DbLedger {
        seq,
        counts,
        next_task_id,
    })
}

/// What the trees hold, counted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Actual {
    pub counts: BTreeMap<String, u64>,
    pub task_ids: Vec<u64>,
    pub gc_policies: Vec<(String, u32)>,
}

/// Counts every tree (reading every value, weights included: sled checks the CRC of each blob
/// as it reads it). A read error (sled's corruption error) is [`StoreError::Damaged`].
pub(crate) fn count_actual(db: &sled::Db, path: &Path) -> Result<Actual> {
    let mut a = Actual::default();
    for t in counted_trees() {
        let tree = db
            .open_tree(t)
            .map_err(StoreError::sled(path, "opening a tree"))?;
        let mut n = 0u64;
        for kv in tree.iter() {
            let (k, _v) = kv.map_err(|e| StoreError::Damaged {
                path: path.to_path_buf(),
                lost: vec![format!(
                    "sled cannot read the {t} tree after its record #{n}: {e}"
                )],
            })?;
            n += 1;
            if t == TASKS
                && let Some(id) = keys::parse_u64(&k)
            {
                a.task_ids.push(id);
            }
            if t == GC_POLICIES
                && let Some((d, v)) = keys::parse_gc_key(&k)
            {
                a.gc_policies.push((d.to_string(), v));
            }
        }
        a.counts.insert(t.to_string(), n);
    }
    Ok(a)
}

/// Reads the ledger file; `Ok(None)` when there is none.
pub fn read_ledger_file(dir: &Path) -> Result<Option<LedgerFile>> {
    let p = dir.join(LEDGER_FILE);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ledger_unreadable(dir, &p, &e.to_string())),
    };
    if text.is_empty() {
        // a rename whose data a power cut lost: as good as no file
        return Ok(None);
    }
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| ledger_unreadable(dir, &p, &format!("not a ledger: {e}")))
}

fn ledger_unreadable(dir: &Path, p: &Path, why: &str) -> StoreError {
    StoreError::Damaged {
        path: dir.to_path_buf(),
        lost: vec![format!(
            "the ledger file {} cannot be read ({why}), so nothing proves the records are all \
             there; if `gdgr store check` lists what you expect, delete that file (the next open \
             rebuilds it)",
            p.display()
        )],
    }
}

/// Writes the ledger file atomically (temporary file, rename). Not fsynced: the file only has
/// to never say more than sled holds, which the flush before it guarantees; after a power cut it
/// may be the previous one (weaker detection for that moment, never a false alarm). An fsync here
/// measured 14 ms per write on this machine's disk.
pub(crate) fn write_ledger_file(dir: &Path, l: &LedgerFile) -> Result<()> {
    use std::io::Write;
    let p = dir.join(LEDGER_FILE);
    let tmp = dir.join(format!("{LEDGER_FILE}.tmp"));
    let io = |e: std::io::Error| StoreError::Open {
        path: dir.to_path_buf(),
        reason: format!("writing {}: {e}", p.display()),
    };
    let text = serde_json::to_string_pretty(l).expect("the ledger serialises to JSON");
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(text.as_bytes()).map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, &p).map_err(io)?;
    Ok(())
}

/// The ledger file for the database as it is now (then flush, then write it: the flush makes
/// what it says durable).
pub(crate) fn snapshot(db: &sled::Db, path: &Path) -> Result<LedgerFile> {
    let l = read_db_ledger(db, path)?;
    let gcs = db
        .open_tree(GC_POLICIES)
        .map_err(StoreError::sled(path, "opening a tree"))?;
    let mut gc_policies = Vec::new();
    for k in gcs.iter().keys() {
        let k = k.map_err(StoreError::sled(path, "listing GC policies"))?;
        if let Some((d, v)) = keys::parse_gc_key(&k) {
            gc_policies.push((d.to_string(), v));
        }
    }
    Ok(LedgerFile {
        format: 1,
        seq: l.seq.unwrap_or(0),
        next_task_id: l.next_task_id,
        counts: l.counts,
        gc_policies,
        written_ms: now_ms(),
    })
}

/// Computes the counters of a store written before the ledger existed, in one transaction; returns
/// the records counted.
pub(crate) fn migrate_counters(db: &sled::Db, path: &Path) -> Result<u64> {
    let actual = count_actual(db, path)?;
    let meta = db
        .open_tree(META)
        .map_err(StoreError::sled(path, "opening the meta tree"))?;
    meta.transaction(|m| {
        if m.get(SEQ_KEY)?.is_some() {
            return Ok(());
        }
        for (t, n) in &actual.counts {
            m.insert(count_key(t), &n.to_be_bytes())?;
        }
        m.insert(SEQ_KEY, &0u64.to_be_bytes())?;
        Ok::<_, ConflictableTransactionError<StoreError>>(())
    })
    .map_err(|e| StoreError::from_tx(path, "writing the ledger counters", e))?;
    db.flush()
        .map_err(StoreError::sled(path, "flushing the ledger counters"))?;
    Ok(actual.counts.values().sum())
}

/// The result of [`verify`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LedgerCheck {
    /// What was lost, one line each (tree, how many, which). Empty: nothing.
    pub lost: Vec<String>,
    /// Not loss (e.g. no ledger file yet; sled one commit ahead of it after a crash).
    pub notes: Vec<String>,
    /// The database's counters are missing (an older store): [`migrate_counters`] computes them.
    pub needs_counters: bool,
    /// The ledger file is missing or behind the database: the owner rewrites it.
    pub file_stale: bool,
}

/// Ranges of the ids in `ids` (sorted), "3, 5..7".
pub fn ranges(ids: &[u64]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            ids[i].to_string()
        } else {
            format!("{}..{}", ids[i], ids[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

/// Compares what the trees hold with the counters in `meta` and with the ledger file `file`.
pub fn compare(db: &DbLedger, file: Option<&LedgerFile>, actual: &Actual) -> LedgerCheck {
    let mut c = LedgerCheck::default();
    let Some(seq) = db.seq else {
        c.needs_counters = true;
        c.file_stale = true;
        if let Some(f) = file {
            // the counters were lost, the file says there was a ledger: meta went back in time
            c.lost.push(format!(
                "the meta tree lost its ledger counters (the ledger file records {} commits)",
                f.seq
            ));
            lost_against(&mut c, f, actual);
        }
        return c;
    };
    for (t, &n) in &actual.counts {
        let want = db.counts.get(t).copied().unwrap_or(0);
        if n != want {
            c.lost.push(if n < want {
                format!(
                    "{t}: the ledger in meta counts {want} records, sled recovered {n} ({} lost)",
                    want - n
                )
            } else {
                format!(
                    "{t}: the ledger in meta counts {want} records, sled recovered {n} ({} unaccounted for)",
                    n - want
                )
            });
        }
    }
    match file {
        None => {
            c.file_stale = true;
            c.notes.push(format!(
                "no {LEDGER_FILE} file yet: the counters in meta were checked, not a lost tail"
            ));
        }
        Some(f) if f.seq > seq => {
            c.lost.push(format!(
                "sled recovered {seq} of {} committed writes: the last {} were lost",
                f.seq,
                f.seq - seq
            ));
            lost_against(&mut c, f, actual);
        }
        Some(f) if f.seq < seq => {
            c.file_stale = true;
            c.notes.push(format!(
                "the database is {} commit(s) ahead of {LEDGER_FILE} (a stop between a flush and \
                 the ledger's rewrite): no loss",
                seq - f.seq
            ));
        }
        Some(f) => {
            if f.counts != db.counts || f.next_task_id != db.next_task_id {
                c.lost.push(format!(
                    "commit {seq}: {LEDGER_FILE} and the meta tree disagree on the counts"
                ));
                lost_against(&mut c, f, actual);
            }
        }
    }
    c
}

/// Names what the ledger file has that the trees lack.
fn lost_against(c: &mut LedgerCheck, f: &LedgerFile, actual: &Actual) {
    let have: std::collections::BTreeSet<u64> = actual.task_ids.iter().copied().collect();
    let missing: Vec<u64> = (1..f.next_task_id).filter(|i| !have.contains(i)).collect();
    if !missing.is_empty() {
        c.lost.push(format!(
            "tasks {} are lost ({} task record(s))",
            ranges(&missing),
            missing.len()
        ));
    }
    for (d, v) in &f.gc_policies {
        if !actual.gc_policies.contains(&(d.clone(), *v)) {
            c.lost.push(format!(
                "GC policy v{v} of domain {d} (and its weights) is lost"
            ));
        }
    }
    for (t, &want) in &f.counts {
        let n = actual.counts.get(t).copied().unwrap_or(0);
        if n < want && t != TASKS && t != GC_POLICIES {
            c.lost
                .push(format!("{t}: {} of {want} records are lost", want - n));
        }
    }
}

/// The whole comparison on an open database: counters, ledger file, trees.
pub(crate) fn verify(db: &sled::Db, path: &Path, dir_of_file: &Path) -> Result<LedgerCheck> {
    let l = read_db_ledger(db, path)?;
    let actual = count_actual(db, path)?;
    let f = read_ledger_file(dir_of_file)?;
    Ok(compare(&l, f.as_ref(), &actual))
}

/// What a backup lacks compared with another ledger (e.g. the damaged store's).
pub fn lacks(newer: &LedgerFile, backup: &LedgerFile) -> Vec<String> {
    let mut out = Vec::new();
    if newer.next_task_id > backup.next_task_id {
        let ids: Vec<u64> = (backup.next_task_id..newer.next_task_id).collect();
        out.push(format!("tasks {} are lost", ranges(&ids)));
    }
    for g in &newer.gc_policies {
        if !backup.gc_policies.contains(g) {
            out.push(format!("GC policy v{} of domain {} is lost", g.1, g.0));
        }
    }
    for (t, &n) in &newer.counts {
        let b = backup.counts.get(t).copied().unwrap_or(0);
        if n > b && t != TASKS && t != GC_POLICIES {
            out.push(format!("{t}: {} record(s) fewer ({b} of {n})", n - b));
        }
    }
    if out.is_empty() && newer.seq > backup.seq {
        out.push(format!(
            "{} later write(s) (replaced values, e.g. evaluations or task states) are lost",
            newer.seq - backup.seq
        ));
    }
    out
}

/// A domain id from the hex the ledger file uses.
pub fn parse_domain(hex: &str) -> Option<DomainId> {
    u64::from_str_radix(hex, 16).ok().map(DomainId)
}

/// Paths of a store's own files, the ones a copy of the store needs.
pub(crate) fn store_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        let keep = matches!(
            name.as_str(),
            "conf" | "db" | "blobs" | crate::store::MARKER_FILE | LEDGER_FILE
        ) || name.starts_with("snap.");
        if keep {
            out.push(e.path());
        }
    }
    out.sort();
    Ok(out)
}

/// sled's blob files under `dir/blobs` whose CRC does not match (sled's layout: CRC-32 of the
/// rest, little-endian, then a kind byte and the data). sled drops such a blob, and every write
/// logged after it, without an error (it logs "blob N failed crc check"): this says where.
pub fn blob_crc_failures(dir: &Path) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir(dir.join("blobs")) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut paths: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        let name = p
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        match std::fs::read(&p) {
            Ok(b) if b.len() < 5 => out.push(format!(
                "sled's blob file blobs/{name} is truncated ({} bytes): sled drops it and every \
                 write logged after it",
                b.len()
            )),
            Ok(b) => {
                let want = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                if crc32fast::hash(&b[4..]) != want {
                    out.push(format!(
                        "sled's blob file blobs/{name} ({} bytes) fails its CRC: sled drops it \
                         and every write logged after it",
                        b.len()
                    ));
                }
            }
            Err(e) => out.push(format!("sled's blob file blobs/{name} cannot be read: {e}")),
        }
    }
    out
}
