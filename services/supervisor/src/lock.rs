//! One supervisor per instance prefix and per store: exclusive `flock`s on lock files.
//!
//! The prefix lock lives in the per-user runtime folder
//! (`gdgr_service::rundir::prefix_lock_path`: `<runtime dir>/supervisor-<prefix>.lock`; every
//! deployment on the machine shares iceoryx2's namespace, so the prefix is machine-wide), the
//! store lock in `<state_dir>/supervisor.lock`. Each file holds the owner's pid for the error
//! message (the prefix lock also its state and log folders, `DeploymentInfo`). The OS releases a
//! lock when its holder exits, however it exits, so a crashed supervisor never blocks the next
//! one; a supervisor that ends by itself removes its lock files, and [`sweep_stale`] removes
//! those a killed one left.
//!
//! Removing a lock file is safe against a racing taker: whoever locks a file checks, after
//! taking the lock, that the path still names the file it locked, and starts over if not.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// A held lock; released and its file removed when dropped (or released when the process ends).
#[derive(Debug)]
pub struct Lock {
    file: File,
    pub path: PathBuf,
}

impl Drop for Lock {
    fn drop(&mut self) {
        if names_file(&self.path, &self.file) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{what} is already supervised by pid {holder} (lock {}); stop it first (deploy/gdgr-down)", path.display())]
    Held {
        what: String,
        holder: String,
        path: PathBuf,
    },
    #[error("lock file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Whether `path` still names the open `file` (not removed or replaced since it was opened).
fn names_file(path: &Path, file: &File) -> bool {
    match (std::fs::metadata(path), file.metadata()) {
        (Ok(p), Ok(f)) => p.dev() == f.dev() && p.ino() == f.ino(),
        _ => false,
    }
}

/// Takes the lock at `path` (creating the file and its directory) and writes `content` into it
/// (its first line the holder's pid), or says who holds it.
pub fn acquire(path: &Path, what: &str, content: &str) -> Result<Lock, LockError> {
    let io = |source| LockError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let mut tries = 0;
    let mut file = loop {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                let holder = text.lines().next().unwrap_or("").trim();
                return Err(LockError::Held {
                    what: what.to_string(),
                    holder: if holder.is_empty() {
                        "unknown".into()
                    } else {
                        holder.to_string()
                    },
                    path: path.to_path_buf(),
                });
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        // A holder that just ended removed the file after we opened it: lock the new one.
        if names_file(path, &file) {
            break file;
        }
        tries += 1;
        if tries > 10 {
            return Err(io(std::io::Error::other(
                "the lock file keeps being replaced",
            )));
        }
    };
    file.set_len(0).map_err(io)?;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    file.write_all(content.as_bytes()).map_err(io)?;
    file.flush().map_err(io)?;
    Ok(Lock {
        file,
        path: path.to_path_buf(),
    })
}

/// Removes the `supervisor-*.lock` files in `dir` that nobody holds (left by a killed
/// supervisor); returns how many.
pub fn sweep_stale(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with("supervisor-") && name.ends_with(".lock")) {
            continue;
        }
        let path = e.path();
        let Ok(file) = OpenOptions::new().read(true).write(true).open(&path) else {
            continue;
        };
        if file.try_lock().is_ok()
            && names_file(&path, &file)
            && std::fs::remove_file(&path).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid() {
        let dir = std::env::temp_dir().join(format!("gdgr-lock-test-{}", std::process::id()));
        let path = dir.join("sub/x.lock");
        let first = acquire(
            &path,
            "prefix \"x\"",
            &format!("{}\nmore\n", std::process::id()),
        )
        .unwrap();
        // flock locks belong to the open file description: a second open in this process conflicts
        // just like another process would.
        match acquire(&path, "prefix \"x\"", "1\n") {
            Err(LockError::Held { holder, .. }) => {
                assert_eq!(holder, std::process::id().to_string())
            }
            other => panic!("expected Held, got {other:?}"),
        }
        drop(first);
        assert!(!path.exists(), "a released lock's file is removed");
        let again = acquire(&path, "prefix \"x\"", "1\n").unwrap();
        // What a killed holder leaves: a file nobody locks; swept, while a held one stays.
        let stale = dir.join("sub/supervisor-old.lock");
        std::fs::write(&stale, "999\n").unwrap();
        let held = acquire(&dir.join("sub/supervisor-new.lock"), "p", "1\n").unwrap();
        assert_eq!(sweep_stale(&dir.join("sub")), 1);
        assert!(!stale.exists() && held.path.exists());
        drop(held);
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
