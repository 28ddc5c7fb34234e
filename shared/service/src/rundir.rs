//! Private files: what gdgr creates is readable by its user only, and its per-deployment
//! bookkeeping (the supervisor's prefix lock, the pid and console files of `deploy/gdgr-up`)
//! lives in a per-user runtime folder, never in the shared system temp dir.
//!
//! * [`private_umask`]: umask 077 for the whole process (every file it creates 0600, every
//!   folder 0700); called by [`crate::logging::init`] and [`crate::Runtime::start_with`], so by
//!   every gdgr binary before it writes anything.
//! * [`private_dir`]: creates a folder 0700, or tightens an existing one of ours to 0700 (the
//!   state dir of an older version was 0755).
//! * [`runtime_dir`]: `$GDGR_RUN_DIR`, else `$XDG_RUNTIME_DIR/gdgr`, else
//!   `<temp dir>/gdgr-<uid>`; created 0700 and refused when another user owns it.
//! * [`DeploymentInfo`]: what the supervisor of a prefix writes into its prefix lock
//!   (`<runtime dir>/supervisor-<prefix>.lock`): its pid, state dir and log folder, so that a
//!   command attached to the deployment can name the logs of a child that failed.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The environment variable that overrides the runtime folder (also read by deploy/gdgr-up).
pub const RUN_DIR_ENV: &str = "GDGR_RUN_DIR";
/// The mode of every folder gdgr keeps private.
pub const DIR_MODE: u32 = 0o700;
/// The umask of every gdgr process: files 0600, folders 0700.
pub const UMASK: u32 = 0o077;

/// Sets the process umask to [`UMASK`] (idempotent, cheap).
pub fn private_umask() {
    // SAFETY: umask(2) only changes this process's file-mode creation mask; it cannot fail.
    unsafe {
        libc::umask(UMASK as libc::mode_t);
    }
}

/// This process's real user id.
pub fn uid() -> u32 {
    // SAFETY: getuid(2) has no side effects and cannot fail.
    unsafe { libc::getuid() }
}

/// Creates `dir` (and its parents) with mode 0700, or sets an existing `dir` owned by this user
/// to 0700. A `dir` of another user is left alone (the caller's open then says why it fails).
pub fn private_dir(dir: &Path) -> std::io::Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if !m.is_dir() => Err(std::io::Error::other(format!(
            "{} exists and is not a folder",
            dir.display()
        ))),
        Ok(m) => {
            if m.uid() == uid() && m.permissions().mode() & 0o777 != DIR_MODE {
                std::fs::set_permissions(dir, std::fs::Permissions::from_mode(DIR_MODE))?;
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::DirBuilder::new()
            .recursive(true)
            .mode(DIR_MODE)
            .create(dir),
        Err(e) => Err(e),
    }
}

/// The per-user runtime folder (see the module docs), created 0700.
pub fn runtime_dir() -> std::io::Result<PathBuf> {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let dir = env(RUN_DIR_ENV)
        .or_else(|| env("XDG_RUNTIME_DIR").map(|d| d.join("gdgr")))
        .unwrap_or_else(|| std::env::temp_dir().join(format!("gdgr-{}", uid())));
    private_dir(&dir)?;
    let m = std::fs::metadata(&dir)?;
    if m.uid() != uid() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!(
                "the runtime folder {} belongs to user {}, not to us ({}): set {RUN_DIR_ENV} to a \
                 folder of ours",
                dir.display(),
                m.uid(),
                uid()
            ),
        ));
    }
    Ok(dir)
}

/// The supervisor's prefix lock: `<runtime dir>/supervisor-<prefix>.lock`.
pub fn prefix_lock_path(prefix: &str) -> std::io::Result<PathBuf> {
    Ok(runtime_dir()?.join(format!("supervisor-{prefix}.lock")))
}

/// What a running supervisor says about itself in its prefix lock (absolute paths).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeploymentInfo {
    pub pid: u32,
    pub state_dir: PathBuf,
    pub log_dir: PathBuf,
    /// The supervisor's own log file.
    pub log_file: PathBuf,
}

impl DeploymentInfo {
    /// The lock file's text: the pid on the first line (what a refused second supervisor
    /// quotes), then `key=path` lines.
    pub fn to_text(&self) -> String {
        format!(
            "{}\nstate_dir={}\nlog_dir={}\nlog_file={}\n",
            self.pid,
            self.state_dir.display(),
            self.log_dir.display(),
            self.log_file.display()
        )
    }

    /// Parses [`DeploymentInfo::to_text`]; `None` for anything else (an older lock file).
    pub fn parse(text: &str) -> Option<Self> {
        let mut lines = text.lines();
        let pid = lines.next()?.trim().parse().ok()?;
        let (mut state_dir, mut log_dir, mut log_file) = (None, None, None);
        for l in lines {
            match l.split_once('=') {
                Some(("state_dir", v)) => state_dir = Some(PathBuf::from(v)),
                Some(("log_dir", v)) => log_dir = Some(PathBuf::from(v)),
                Some(("log_file", v)) => log_file = Some(PathBuf::from(v)),
                _ => {}
            }
        }
        Some(Self {
            pid,
            state_dir: state_dir?,
            log_dir: log_dir?,
            log_file: log_file?,
        })
    }

    /// What the supervisor of `prefix` wrote, if one runs (or ran and was killed) for this user.
    pub fn read(prefix: &str) -> Option<Self> {
        let path = prefix_lock_path(prefix).ok()?;
        Self::parse(&std::fs::read_to_string(path).ok()?)
    }

    /// The log file of one child (`<log_dir>/<kind>-<instance>.log`, as the supervisor names it).
    pub fn child_log(&self, kind: gdgr_msg::ProcessKind, instance: u32) -> PathBuf {
        self.log_dir.join(format!(
            "{}-{instance}.log",
            crate::deployment::kind_name(kind)
        ))
    }
}

/// `p` made absolute against the working directory (for paths handed to other processes).
pub fn absolute(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn private_dir_creates_0700_and_tightens_an_open_one() {
        let t = tempfile_dir("private");
        let d = t.join("a/b");
        private_dir(&d).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&d), 0o700);
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
        private_dir(&d).unwrap();
        assert_eq!(mode(&d), 0o700);
        let f = t.join("file");
        std::fs::write(&f, "x").unwrap();
        assert!(
            private_dir(&f)
                .unwrap_err()
                .to_string()
                .contains("not a folder")
        );
        std::fs::remove_dir_all(&t).unwrap();
    }

    #[test]
    fn deployment_info_round_trips_and_an_old_lock_is_none() {
        let i = DeploymentInfo {
            pid: 42,
            state_dir: "/s".into(),
            log_dir: "/s/logs".into(),
            log_file: "/s/logs/supervisor.log".into(),
        };
        assert_eq!(DeploymentInfo::parse(&i.to_text()), Some(i.clone()));
        assert_eq!(DeploymentInfo::parse("42\n"), None);
        assert_eq!(
            i.child_log(gdgr_msg::ProcessKind::Adapter, 0),
            PathBuf::from("/s/logs/adapter-0.log")
        );
    }

    fn tempfile_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gdgr-rundir-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }
}
