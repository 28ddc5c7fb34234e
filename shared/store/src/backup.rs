//! Copies of a store: the private copy `check` works on, backups, restore, repair, and the owner's
//! backup rotation.
//!
//! A store's own files are sled's (`conf`, `db`, `blobs/`, `snap.*`), the marker
//! [`MARKER_FILE`](crate::store::MARKER_FILE) and the ledger file
//! [`LEDGER_FILE`](crate::ledger::LEDGER_FILE); other folders in the directory (`backups/`,
//! `exports/`, `damaged-*/`, logs) are not part of it and are never copied or moved.
//!
//! * A copy while nobody owns the store holds sled's lock (an exclusive `flock` on `db`) so that
//!   no owner starts in the middle: it is exact.
//! * The owner ([`Store::backup_to`]) holds every writer off while it flushes and copies: exact too.
//! * A copy while another process owns the store ([`backup_dir`] when the lock is held) is taken
//!   live: the ledger file first, then sled's files. sled's log is append-only and its recovery
//!   keeps a prefix of it, so a copy torn by a concurrent write recovers to an earlier state or
//!   fails its check (the ledger file copied first then records more than it holds); it is checked
//!   and retried until one checks good.
//!
//! Every backup is checked ([`crate::Store::check`]) before it is reported taken.

use std::fs::File;
use std::path::{Path, PathBuf};

use fs2::FileExt;

use crate::check::CheckReport;
use crate::error::{Result, StoreError};
use crate::ledger::{self, LEDGER_FILE, LedgerFile};
use crate::records::{TaskId, now_ms};
use crate::store::{MARKER_FILE, Store};

/// The folder of the owner's automatic backups: `<state>/backups/`.
pub fn backups_dir(state: &Path) -> PathBuf {
    state.join("backups")
}

fn io_err(path: &Path, doing: &str, e: std::io::Error) -> StoreError {
    StoreError::Open {
        path: path.to_path_buf(),
        reason: format!("{doing}: {e}"),
    }
}

/// sled's lock on a store nobody owns, held while the guard lives. `Ok(None)`: there is no `db`.
pub(crate) fn lock_free_store(dir: &Path) -> Result<Option<File>> {
    let db = dir.join("db");
    let f = match File::open(&db) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(dir, &format!("opening {}", db.display()), e)),
    };
    let deadline = std::time::Instant::now() + crate::store::LOCK_GRACE;
    loop {
        match f.try_lock_exclusive() {
            Ok(()) => return Ok(Some(f)),
            Err(_) if std::time::Instant::now() < deadline => {
                std::thread::sleep(std::time::Duration::from_millis(10))
            }
            Err(_) => {
                return Err(StoreError::Locked {
                    path: dir.to_path_buf(),
                });
            }
        }
    }
}

/// Copies the store's own files from `src` into `dst` (created), the ledger file first.
pub(crate) fn copy_store_files(src: &Path, dst: &Path) -> Result<u64> {
    std::fs::create_dir_all(dst).map_err(|e| io_err(dst, "creating the folder", e))?;
    let mut files = ledger::store_files(src).map_err(|e| io_err(src, "listing the store", e))?;
    files.sort_by_key(|p| p.file_name().is_none_or(|n| n != LEDGER_FILE));
    let mut bytes = 0;
    for f in files {
        bytes += copy_tree(&f, &dst.join(f.file_name().expect("a file name")))?;
    }
    Ok(bytes)
}

fn copy_tree(src: &Path, dst: &Path) -> Result<u64> {
    let meta = std::fs::metadata(src).map_err(|e| io_err(src, "reading", e))?;
    if meta.is_dir() {
        std::fs::create_dir_all(dst).map_err(|e| io_err(dst, "creating", e))?;
        let mut n = 0;
        let mut entries: Vec<PathBuf> = std::fs::read_dir(src)
            .map_err(|e| io_err(src, "listing", e))?
            .map(|e| e.map(|e| e.path()))
            .collect::<std::io::Result<_>>()
            .map_err(|e| io_err(src, "listing", e))?;
        entries.sort();
        for e in entries {
            n += copy_tree(&e, &dst.join(e.file_name().expect("a file name")))?;
        }
        Ok(n)
    } else {
        std::fs::copy(src, dst)
            .map_err(|e| io_err(src, &format!("copying to {}", dst.display()), e))
    }
}

/// A private copy of the store at `dir` in a temporary folder (removed on drop), taken under
/// sled's lock, so the original is never opened by sled. `Locked` while a process owns it.
pub(crate) fn private_copy(dir: &Path) -> Result<tempfile::TempDir> {
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-store-check-")
        .tempdir()
        .map_err(|e| io_err(dir, "creating a temporary folder for the copy", e))?;
    let _lock = lock_free_store(dir)?;
    copy_store_files(dir, tmp.path())?;
    Ok(tmp)
}

/// A backup taken.
#[derive(Debug, Clone)]
pub struct BackupReport {
    pub dir: PathBuf,
    pub bytes: u64,
    /// The ledger of the copy (commits, tasks, counts).
    pub ledger: Option<LedgerFile>,
    /// How it was taken ("owner stopped", "by the owner", "live, attempt 2").
    pub how: String,
    pub check: CheckReport,
}

impl std::fmt::Display for BackupReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "backup {} ({} bytes, {}): ",
            self.dir.display(),
            self.bytes,
            self.how
        )?;
        match &self.ledger {
            Some(l) => write!(
                f,
                "{} commits, {} task(s), {} record(s); checked OK",
                l.seq,
                l.next_task_id.saturating_sub(1),
                l.counts.values().sum::<u64>()
            ),
            None => write!(f, "checked OK"),
        }
    }
}

fn refuse_existing(dst: &Path) -> Result<()> {
    if dst.exists()
        && std::fs::read_dir(dst)
            .map_err(|e| io_err(dst, "listing", e))?
            .next()
            .is_some()
    {
        return Err(StoreError::Invalid {
            what: "backup folder",
            reason: format!(
                "{} exists and is not empty: give a new folder",
                dst.display()
            ),
        });
    }
    Ok(())
}

fn checked(dst: &Path, bytes: u64, how: String) -> Result<BackupReport> {
    let check = Store::check(dst)?;
    if !check.is_ok() {
        return Err(StoreError::Damaged {
            path: dst.to_path_buf(),
            lost: vec![format!("the backup does not check good:\n{check}")],
        });
    }
    Ok(BackupReport {
        dir: dst.to_path_buf(),
        bytes,
        ledger: ledger::read_ledger_file(dst)?,
        how,
        check,
    })
}

/// How many times a live copy is retried before giving up.
pub const LIVE_COPY_ATTEMPTS: u32 = 5;

/// Backs the store at `state` up into `dst` (a new or empty folder) without opening it: under
/// sled's lock when nobody owns the store, else live (see the module docs), then checks the copy.
pub fn backup_dir(state: &Path, dst: &Path) -> Result<BackupReport> {
    if !state.join("db").exists() {
        return Err(StoreError::Missing {
            path: state.to_path_buf(),
            reason: "no sled database (db file) there".into(),
        });
    }
    refuse_existing(dst)?;
    match lock_free_store(state) {
        Ok(lock) => {
            let bytes = copy_store_files(state, dst)?;
            drop(lock);
            checked(dst, bytes, "owner stopped: exact copy".into())
        }
        Err(StoreError::Locked { .. }) => {
            let mut last = None;
            for attempt in 1..=LIVE_COPY_ATTEMPTS {
                if dst.exists() {
                    std::fs::remove_dir_all(dst).map_err(|e| io_err(dst, "clearing", e))?;
                }
                let r = copy_store_files(state, dst).and_then(|bytes| {
                    checked(
                        dst,
                        bytes,
                        format!("live copy while the owner runs, attempt {attempt}"),
                    )
                });
                match r {
                    Ok(r) => return Ok(r),
                    Err(e) => {
                        tracing::info!(attempt, error = %e, "live copy did not check good; retrying");
                        last = Some(e);
                        std::thread::sleep(std::time::Duration::from_millis(
                            50 * u64::from(attempt),
                        ));
                    }
                }
            }
            Err(last.expect("at least one attempt"))
        }
        Err(e) => Err(e),
    }
}

impl Store {
    /// Backs this store up into `dst` (a new or empty folder): holds every writer off, flushes,
    /// copies the files, lets the writers go, then checks the copy. For the owner process.
    pub fn backup_to(&self, dst: &Path) -> Result<BackupReport> {
        refuse_existing(dst)?;
        let bytes = {
            // the lock order of Store::commit: the ledger, then the gate
            let _l = self.ledger_guard();
            let _q = self.quiesce();
            let snap = ledger::snapshot(&self.db, &self.path)?;
            self.write_ledger(&snap)?;
            copy_store_files(&self.path, dst)?
        };
        checked(dst, bytes, "by the owner".into())
    }

    /// The owner's backup rotation: after task `task`, every `every_tasks` tasks (0: never),
    /// backs the store up into `<state>/backups/task-<id>/` and keeps the newest `keep` backups.
    /// Returns the new backup, if one was taken.
    pub fn rotate_backups(
        &self,
        task: TaskId,
        every_tasks: u64,
        keep: usize,
    ) -> Result<Option<BackupReport>> {
        if every_tasks == 0 || !task.0.is_multiple_of(every_tasks) {
            return Ok(None);
        }
        let root = backups_dir(&self.path);
        let name = format!("task-{:010}", task.0);
        let partial = root.join(format!(".partial-{name}-{}", now_ms()));
        let report = match self.backup_to(&partial) {
            Ok(r) => r,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&partial);
                return Err(e);
            }
        };
        let fin = root.join(&name);
        if fin.exists() {
            std::fs::remove_dir_all(&fin).map_err(|e| io_err(&fin, "replacing", e))?;
        }
        std::fs::rename(&partial, &fin).map_err(|e| io_err(&partial, "renaming", e))?;
        let mut all = list_backups(&self.path)?;
        while all.len() > keep.max(1) {
            let old = all.remove(all.len() - 1);
            std::fs::remove_dir_all(&old).map_err(|e| io_err(&old, "removing an old backup", e))?;
        }
        Ok(Some(BackupReport { dir: fin, ..report }))
    }
}

/// The automatic backups under `<state>/backups/`, newest first.
pub fn list_backups(state: &Path) -> Result<Vec<PathBuf>> {
    let root = backups_dir(state);
    let rd = match std::fs::read_dir(&root) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(&root, "listing backups", e)),
    };
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("task-"))
        })
        .collect();
    out.sort();
    out.reverse();
    Ok(out)
}

/// What a restore did.
#[derive(Debug, Clone)]
pub struct RestoreReport {
    pub state: PathBuf,
    pub from: PathBuf,
    /// Where the replaced files went (`<state>/damaged-<ms>/`), if there were any.
    pub moved_aside: Option<PathBuf>,
    /// What the restored store lacks compared with the replaced one's ledger file.
    pub lacks: Vec<String>,
    pub ledger: Option<LedgerFile>,
}

impl std::fmt::Display for RestoreReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "restored {} from {}",
            self.state.display(),
            self.from.display()
        )?;
        if let Some(l) = &self.ledger {
            writeln!(
                f,
                "the store now holds {} task(s), {} record(s) ({} commits)",
                l.next_task_id.saturating_sub(1),
                l.counts.values().sum::<u64>(),
                l.seq
            )?;
        }
        if let Some(m) = &self.moved_aside {
            writeln!(f, "the replaced files were moved to {}", m.display())?;
        }
        if self.lacks.is_empty() {
            write!(f, "compared with the replaced store: nothing is lost")
        } else {
            writeln!(f, "compared with the replaced store:")?;
            for l in &self.lacks {
                writeln!(f, "  {l}")?;
            }
            write!(
                f,
                "(the adapter re-learns what is lost as tasks come; re-run lost tasks to have \
                 their records)"
            )
        }
    }
}

/// Replaces the store at `state` with the backup `from` (checked first). The store must not be
/// owned (stop the deployment first). The replaced files are moved to `<state>/damaged-<ms>/`,
/// never deleted.
pub fn restore(from: &Path, state: &Path) -> Result<RestoreReport> {
    let check = Store::check(from)?;
    if !check.is_ok() {
        return Err(StoreError::Damaged {
            path: from.to_path_buf(),
            lost: vec![format!("the backup does not check good:\n{check}")],
        });
    }
    std::fs::create_dir_all(state).map_err(|e| io_err(state, "creating", e))?;
    let lock = lock_free_store(state)?;
    let old_ledger = ledger::read_ledger_file(state).ok().flatten();
    let files = ledger::store_files(state).map_err(|e| io_err(state, "listing the store", e))?;
    let moved_aside = if files.is_empty() {
        None
    } else {
        let aside = state.join(format!("damaged-{}", now_ms()));
        std::fs::create_dir_all(&aside).map_err(|e| io_err(&aside, "creating", e))?;
        for f in &files {
            let to = aside.join(f.file_name().expect("a file name"));
            std::fs::rename(f, &to).map_err(|e| io_err(f, "moving aside", e))?;
        }
        Some(aside)
    };
    drop(lock);
    copy_store_files(from, state)?;
    // sled opens it (recovering the copy); the open checks the ledger
    let s = Store::open(state)?;
    let new_ledger = s.ledger()?;
    drop(s);
    let lacks = old_ledger
        .as_ref()
        .map(|o| ledger::lacks(o, &new_ledger))
        .unwrap_or_default();
    Ok(RestoreReport {
        state: state.to_path_buf(),
        from: from.to_path_buf(),
        moved_aside,
        lacks,
        ledger: Some(new_ledger),
    })
}

/// `gdgr store repair`: restores the newest backup under `<state>/backups/` that checks good,
/// reporting the ones skipped and what the restored store lacks.
pub fn repair(state: &Path) -> Result<(RestoreReport, Vec<String>)> {
    let backups = list_backups(state)?;
    let mut skipped = Vec::new();
    for b in &backups {
        match Store::check(b) {
            Ok(r) if r.is_ok() => {
                let rep = restore(b, state)?;
                return Ok((rep, skipped));
            }
            Ok(r) => skipped.push(format!("{}: does not check good:\n{r}", b.display())),
            Err(e) => skipped.push(format!("{}: {e}", b.display())),
        }
    }
    Err(StoreError::NoGoodBackup {
        path: state.to_path_buf(),
        reason: if backups.is_empty() {
            format!(
                "no backup under {} to repair from (the adapter writes them every \
                 `backup_every_tasks` tasks; `gdgr store backup DIR` takes one by hand). Move \
                 the damaged store aside to start afresh, or keep it for `gdgr store inspect`",
                backups_dir(state).display()
            )
        } else {
            format!(
                "none of the {} backups checks good:\n{}",
                backups.len(),
                skipped.join("\n")
            )
        },
    })
}

/// `true` when `p` is one of the store's own files (used by tests).
#[doc(hidden)]
pub fn is_store_file(name: &str) -> bool {
    matches!(name, "conf" | "db" | "blobs" | MARKER_FILE | LEDGER_FILE) || name.starts_with("snap.")
}
