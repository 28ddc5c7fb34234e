//! Errors of the store. Every variant names the store directory, and where a record is involved,
//! the tree and the key (hex plus a readable decoding of the key).

use std::path::{Path, PathBuf};

use crate::records::DomainId;

/// Errors of [`crate::Store`]. None of them is ever raised after a partial write: a failed
/// `update_information_state` or put leaves the store as it was.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Another process (or another `Store` in this process) holds the database's lock file.
    #[error(
        "the store at {} is in use by another process (sled could not acquire the lock on {}/db). \
         One process owns the store: reach it through the supervisor's store service, or stop \
         the other gdgr process, or pass another directory with --state DIR / GDGR_STATE",
        path.display(), path.display()
    )]
    Locked { path: PathBuf },

    /// The store was written with another schema version than this build reads.
    #[error("{}", schema_message(*found, *expected, path))]
    SchemaMismatch {
        found: u32,
        expected: u32,
        path: PathBuf,
    },

    /// sled refused to open the directory (or panicked while recovering it).
    #[error(
        "cannot open the store at {}: {reason}. The store may be damaged; nothing was changed. \
         Run `gdgr store check --state {}` for details, `gdgr store repair --state {}` to restore \
         the newest good backup, or move the directory aside to start afresh",
        path.display(), path.display(), path.display()
    )]
    Open { path: PathBuf, reason: String },

    /// sled's recovery dropped committed data (found by the ledger, see [`crate::ledger`]), or
    /// sled cannot read what it holds.
    #[error("{}", damaged_message(path, lost))]
    Damaged { path: PathBuf, lost: Vec<String> },

    /// The directory holds a sled database that is not (or no longer readably) a gdgr store.
    #[error(
        "the directory {} holds a database that is not a gdgr store: {reason}. Nothing was changed; \
         pass another directory with --state DIR / GDGR_STATE",
        path.display()
    )]
    NotAStore { path: PathBuf, reason: String },

    /// `check` / `migrate` were pointed at a directory without a store.
    #[error("there is no gdgr store at {}: {reason}", path.display())]
    Missing { path: PathBuf, reason: String },

    /// `repair` found no backup that checks good.
    #[error("cannot repair the store at {}: {reason}", path.display())]
    NoGoodBackup { path: PathBuf, reason: String },

    /// A stored record cannot be decoded (or does not match its key / its weights digest).
    #[error(
        "store {}: record {tree}[{key}] ({what}) is damaged: {reason}. Nothing was changed; run \
         `gdgr store check --state {}` to list every damaged record",
        path.display(), path.display()
    )]
    Corrupt {
        path: PathBuf,
        tree: String,
        key: String,
        what: String,
        reason: String,
    },

    /// A record refers to a domain that was never stored with `put_domain`.
    #[error("domain {domain} is not in the store: put_domain it first")]
    UnknownDomain { domain: DomainId },

    /// A record refers to a GC policy version that does not exist.
    #[error("domain {domain} has no GC policy version {version} in the store")]
    UnknownGc { domain: DomainId, version: u32 },

    /// An outcome names a wire task id the adapter never adapted.
    #[error(
        "task {wire_id} was never adapted by this store's owner (no adapted task with that id)"
    )]
    UnknownTask { wire_id: u64 },

    /// An outcome for a task whose outcome is already stored.
    #[error("the outcome of task {wire_id} is already stored (as task record {task})")]
    DuplicateTask {
        wire_id: u64,
        task: crate::records::TaskId,
    },

    /// The caller passed something the store refuses to write.
    #[error("invalid {what}: {reason}")]
    Invalid { what: &'static str, reason: String },

    /// A migration step failed; the store is left at schema version `from`.
    #[error("migrating the store at {} from schema v{from} to v{to} failed: {reason}. The store was left at v{from}", path.display())]
    Migrate {
        path: PathBuf,
        from: u32,
        to: u32,
        reason: String,
    },

    /// sled reported an I/O or internal error during an operation.
    #[error("{}", sled_message(path, op, source))]
    Sled {
        path: PathBuf,
        op: &'static str,
        #[source]
        source: sled::Error,
    },
}

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

fn schema_message(found: u32, expected: u32, path: &Path) -> String {
    if found < expected {
        format!(
            "the store at {} has schema version {found}, this gdgr reads version {expected}: \
             run `gdgr store migrate --state {}` to upgrade it (nothing was changed)",
            path.display(),
            path.display()
        )
    } else {
        format!(
            "the store at {} has schema version {found}, newer than version {expected} that this \
             gdgr reads; it was written by a newer gdgr. Use that gdgr, or pass another directory \
             with --state DIR (`gdgr store migrate` cannot downgrade; nothing was changed)",
            path.display()
        )
    }
}

fn damaged_message(path: &Path, lost: &[String]) -> String {
    let p = path.display();
    let mut m = format!("the store at {p} is damaged: ");
    match lost {
        [one] => {
            m.push_str(one);
            m.push_str(". ");
        }
        _ => {
            m.push_str("what sled recovered lacks what was committed:");
            for l in lost {
                m.push_str("\n  - ");
                m.push_str(l);
            }
            m.push('\n');
        }
    }
    m.push_str(&format!(
        "gdgr refuses to use it (a write now would bury the loss). Recover with `gdgr store \
         repair --state {p}` (restores the newest backup of {p}/backups that checks good and \
         lists what it lacks), or `gdgr store restore BACKUP_DIR --state {p}`; \
         `gdgr store check --state {p}` lists every record"
    ));
    m
}

fn sled_message(path: &Path, op: &str, source: &sled::Error) -> String {
    let p = path.display();
    match source {
        sled::Error::Corruption { .. } => format!(
            "the store at {p} is damaged: sled found corrupt data while {op} ({source}). \
             Run `gdgr store check --state {p}` to see what is lost, then `gdgr store repair \
             --state {p}` to restore the newest good backup"
        ),
        sled::Error::Io(e) => format!("store {p}: {op}: I/O error: {e}"),
        _ => format!("store {p}: {op}: sled: {source}"),
    }
}

/// True when sled's error is its "could not acquire lock" I/O error.
pub(crate) fn is_lock_error(e: &sled::Error) -> bool {
    match e {
        sled::Error::Io(io) => io.to_string().contains("could not acquire lock"),
        _ => false,
    }
}

impl StoreError {
    /// Whether reopening cannot help: the store is damaged, unreadable, not a gdgr store, or of
    /// another schema (a person must repair, restore, migrate or move it), unlike a store that
    /// another process holds for now.
    pub fn needs_repair(&self) -> bool {
        matches!(
            self,
            StoreError::Damaged { .. }
                | StoreError::Open { .. }
                | StoreError::Corrupt { .. }
                | StoreError::NotAStore { .. }
                | StoreError::SchemaMismatch { .. }
                | StoreError::Sled {
                    source: sled::Error::Corruption { .. },
                    ..
                }
        )
    }

    pub(crate) fn sled<'a>(
        path: &'a Path,
        op: &'static str,
    ) -> impl FnOnce(sled::Error) -> StoreError + 'a {
        move |source| StoreError::Sled {
            path: path.to_path_buf(),
            op,
            source,
        }
    }

    /// Maps a sled transaction error: aborts carry our own error, storage errors are sled's.
    pub(crate) fn from_tx(
        path: &Path,
        op: &'static str,
        e: sled::transaction::TransactionError<StoreError>,
    ) -> Self {
        match e {
            sled::transaction::TransactionError::Abort(e) => e,
            sled::transaction::TransactionError::Storage(source) => StoreError::Sled {
                path: path.to_path_buf(),
                op,
                source,
            },
        }
    }
}
