//! One supervisor per instance prefix and per store: exclusive `flock`s on lock files.
//!
//! The prefix lock lives in `<temp dir>/gdgr/supervisor-<prefix>.lock` (every deployment on the
//! machine shares iceoryx2's namespace, so the prefix is machine-wide), the store lock in
//! `<state_dir>/supervisor.lock`. Each file holds the owner's pid for the error message. The OS
//! releases a lock when its holder exits, however it exits, so a crashed supervisor never blocks
//! the next one.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// A held lock; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct Lock {
    _file: File,
    pub path: PathBuf,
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

/// The prefix lock's path.
pub fn prefix_lock_path(prefix: &str) -> PathBuf {
    std::env::temp_dir()
        .join("gdgr")
        .join(format!("supervisor-{prefix}.lock"))
}

/// Takes the lock at `path` (creating the file and its directory) or says who holds it.
pub fn acquire(path: &Path, what: &str) -> Result<Lock, LockError> {
    let io = |source| LockError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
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
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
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
    file.set_len(0).map_err(io)?;
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    file.flush().map_err(io)?;
    Ok(Lock {
        _file: file,
        path: path.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid() {
        let dir = std::env::temp_dir().join(format!("gdgr-lock-test-{}", std::process::id()));
        let path = dir.join("sub/x.lock");
        let first = acquire(&path, "prefix \"x\"").unwrap();
        // flock locks belong to the open file description: a second open in this process conflicts
        // just like another process would.
        match acquire(&path, "prefix \"x\"") {
            Err(LockError::Held { holder, .. }) => {
                assert_eq!(holder, std::process::id().to_string())
            }
            other => panic!("expected Held, got {other:?}"),
        }
        drop(first);
        let again = acquire(&path, "prefix \"x\"").unwrap();
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
