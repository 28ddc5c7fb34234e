//! Per-sample hop timestamps, for `gdgr bench gateway --hops`: where the time of one sample
//! goes inside a gateway.
//!
//! Off unless the environment variable [`HOPS_ENV`] names a file stem: then each of the
//! gateway's threads keeps, for every pub-sub sample it carries, `(stage, fingerprint, time)`
//! rows in memory (at most [`MAX_ROWS`]) and writes them on exit to `<stem>.<thread>` as text
//! lines `stage fingerprint unix_ns`. The fingerprint is `gdgr_msg::carry::fingerprint` of the
//! message's bytes (the same on both gateways and in the bench, so rows join across processes);
//! the time is the wall clock in nanoseconds (one clock for every process of the machine).
//! Costs one clock read and one hash of the message per stage when on, one branch when off.

use std::io::Write;
use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

/// Names the file stem hop rows are written to (unset: no rows kept).
pub const HOPS_ENV: &str = "GDGR_GATEWAY_HOPS";
/// At most this many rows per thread (24 bytes each), then no more are kept.
pub const MAX_ROWS: usize = 2_000_000;

/// Where a gateway thread stamps a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Egress: taken from the local iceoryx2 subscriber.
    Taken,
    /// Egress: `put` on zenoh returned.
    Put,
    /// Ingress: zenoh's callback got it.
    Arrived,
    /// Ingress: the ingress thread took it from the inbox.
    Dequeued,
    /// Ingress: sent on the local iceoryx2 service.
    Published,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Taken,
        Stage::Put,
        Stage::Arrived,
        Stage::Dequeued,
        Stage::Published,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Taken => "taken",
            Stage::Put => "put",
            Stage::Arrived => "arrived",
            Stage::Dequeued => "dequeued",
            Stage::Published => "published",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.name() == s)
    }
}

/// The wall clock in nanoseconds since the Unix epoch.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Whether [`HOPS_ENV`] asks for hop rows.
pub(crate) fn enabled() -> bool {
    std::env::var_os(HOPS_ENV).is_some_and(|s| !s.is_empty())
}

/// One thread's hop rows (empty and inert when [`HOPS_ENV`] is unset).
pub(crate) struct HopLog {
    out: Option<PathBuf>,
    rows: Vec<(Stage, u64, u64)>,
}

impl HopLog {
    /// The log of thread `thread` (`out`, `in`), on if [`HOPS_ENV`] is set.
    pub(crate) fn from_env(thread: &str) -> Self {
        Self::to(
            std::env::var_os(HOPS_ENV)
                .filter(|s| !s.is_empty())
                .map(|stem| {
                    let mut p = PathBuf::from(stem).into_os_string();
                    p.push(format!(".{thread}"));
                    PathBuf::from(p)
                }),
        )
    }

    /// A log written to `out` on drop (None: off).
    pub(crate) fn to(out: Option<PathBuf>) -> Self {
        Self {
            rows: if out.is_some() {
                Vec::with_capacity(1 << 16)
            } else {
                Vec::new()
            },
            out,
        }
    }

    #[inline]
    pub(crate) fn on(&self) -> bool {
        self.out.is_some()
    }

    /// Stamps `bytes` (a message) at `stage` now.
    #[inline]
    pub(crate) fn mark(&mut self, stage: Stage, bytes: &[u8]) {
        if self.on() {
            self.mark_at(stage, bytes, now_ns());
        }
    }

    /// Stamps `bytes` at `stage` at time `t_ns`.
    pub(crate) fn mark_at(&mut self, stage: Stage, bytes: &[u8], t_ns: u64) {
        if self.on() && self.rows.len() < MAX_ROWS {
            self.rows
                .push((stage, gdgr_msg::carry::fingerprint(bytes), t_ns));
        }
    }
}

impl Drop for HopLog {
    fn drop(&mut self) {
        let Some(path) = &self.out else { return };
        let write = || -> std::io::Result<()> {
            let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
            for (s, id, t) in &self.rows {
                writeln!(w, "{} {id} {t}", s.name())?;
            }
            w.flush()
        };
        if let Err(e) = write() {
            tracing::warn!(path = %path.display(), error = %e, "cannot write the hop rows");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_written_on_drop_and_name_the_message() {
        let path =
            std::env::temp_dir().join(format!("gdgr-gateway-hops-test-{}.out", std::process::id()));
        let mut log = HopLog::to(Some(path.clone()));
        assert!(log.on());
        log.mark_at(Stage::Taken, b"one", 5);
        log.mark(Stage::Put, b"two");
        drop(log);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(' ').collect()).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            rows[0],
            [
                "taken",
                &gdgr_msg::carry::fingerprint(b"one").to_string(),
                "5"
            ]
        );
        assert_eq!(rows[1][0], "put");
        assert_eq!(rows[1][1], gdgr_msg::carry::fingerprint(b"two").to_string());
        assert!(rows[1][2].parse::<u64>().unwrap() > 1_700_000_000_000_000_000);
        assert_ne!(
            gdgr_msg::carry::fingerprint(b"one"),
            gdgr_msg::carry::fingerprint(b"two")
        );
        for s in Stage::ALL {
            assert_eq!(Stage::from_name(s.name()), Some(s));
        }
    }

    #[test]
    fn an_off_log_keeps_and_writes_nothing() {
        let mut log = HopLog::to(None);
        assert!(!log.on());
        log.mark(Stage::Taken, b"x");
        assert!(log.rows.is_empty());
    }
}
