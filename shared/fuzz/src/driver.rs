//! The driver: N seeded cases of one target, each under `catch_unwind` with the panic hook
//! silenced; a panicking input is saved and reported.

use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::mutate::Mutator;
use crate::targets::Target;

/// Panicking inputs saved per target (every panic is counted; only the first ones are kept).
pub const MAX_SAVED: usize = 5;

/// How many cases to run, from which seed, and where panicking inputs go.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub cases: u64,
    pub seed: u64,
    /// Folder for panicking inputs, `<target>-case<N>.bin` (created when the first is saved).
    pub out: PathBuf,
    /// A case that runs longer than this is a hang: the watchdog saves its input
    /// (`<target>-case<N>-hang.bin`, rebuilt from the seed and the case number), says so on
    /// stderr and ends the process with exit code 1, as nothing can stop a looping parser.
    /// `None`: no watchdog.
    pub hang_after: Option<Duration>,
}

/// The default of [`RunConfig::hang_after`].
pub const HANG_AFTER: Duration = Duration::from_secs(10);

/// One panicking input.
#[derive(Debug, Clone)]
pub struct Finding {
    pub target: &'static str,
    /// 0-based case number: rerun with the same seed reaches it again.
    pub case: u64,
    /// The panic message.
    pub message: String,
    /// Where the input was saved.
    pub path: PathBuf,
}

/// What one target's run found.
#[derive(Debug, Clone)]
pub struct Report {
    pub target: &'static str,
    pub cases: u64,
    pub elapsed: Duration,
    /// Every panicking case.
    pub panics: u64,
    /// The first [`MAX_SAVED`] of them.
    pub findings: Vec<Finding>,
    /// The slowest case (a parser that takes seconds on a small input is a bug too).
    pub slowest: Duration,
    /// The slowest case's number and input (to look at a parser that is slow on some input).
    pub slowest_case: u64,
    pub slowest_input: Vec<u8>,
}

impl Report {
    pub fn cases_per_sec(&self) -> f64 {
        self.cases as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FuzzError {
    #[error("cannot save the panicking input of {target} case {case} to {path}: {source}")]
    Save {
        target: &'static str,
        case: u64,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("target {target}: its seeds cannot be built: {reason}")]
    Seeds {
        target: &'static str,
        reason: String,
    },
}

/// One run at a time in a process: the panic hook is global.
static HOOK: Mutex<()> = Mutex::new(());

/// Restores the previous panic hook on drop (also if the driver itself unwinds).
type Hook = Box<dyn Fn(&panic::PanicHookInfo<'_>) + Sync + Send + 'static>;

struct SilentHook {
    previous: Option<Hook>,
}

impl SilentHook {
    fn install() -> Self {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(|_| {}));
        Self {
            previous: Some(previous),
        }
    }
}

impl Drop for SilentHook {
    fn drop(&mut self) {
        if let Some(p) = self.previous.take() {
            panic::set_hook(p);
        }
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(a panic without a message)".to_string()
    }
}

/// The file a panicking input of `target` at `case` is saved to.
pub fn finding_path(out: &Path, target: &str, case: u64) -> PathBuf {
    out.join(format!("{}-case{case}.bin", target.replace('/', "-")))
}

/// Runs `cfg.cases` cases of `target`; `progress(done)` is called every few thousand cases and
/// at the end. Errors only when a panicking input cannot be saved or the seeds do not build.
pub fn run_target(
    target: &Target,
    cfg: &RunConfig,
    progress: &mut dyn FnMut(u64),
) -> Result<Report, FuzzError> {
    let seeds = (target.seeds)().map_err(|reason| FuzzError::Seeds {
        target: target.name,
        reason,
    })?;
    // Each target its own stream of cases from one seed.
    let stream = cfg.seed ^ gdgr_core::hash::fnv1a(target.name.as_bytes());
    let mut mutator = Mutator::new(stream, target.kind, seeds.clone());
    // The case running now; u64::MAX: none (between cases, or done).
    let current = Arc::new(AtomicU64::new(u64::MAX));
    let _watchdog = cfg.hang_after.map(|limit| {
        Watchdog::start(
            limit,
            current.clone(),
            (target.name, target.kind, stream, seeds, cfg.out.clone()),
        )
    });
    let mut harness = (target.harness)();
    let _one_at_a_time = HOOK.lock().unwrap_or_else(|e| e.into_inner());
    let hook = SilentHook::install();
    let mut report = Report {
        target: target.name,
        cases: 0,
        elapsed: Duration::ZERO,
        panics: 0,
        findings: Vec::new(),
        slowest: Duration::ZERO,
        slowest_case: 0,
        slowest_input: Vec::new(),
    };
    let mut input = Vec::new();
    let start = Instant::now();
    for case in 0..cfg.cases {
        mutator.next_case(&mut input);
        current.store(case, Ordering::Relaxed);
        let t0 = Instant::now();
        let result = panic::catch_unwind(AssertUnwindSafe(|| harness(&input)));
        let took = t0.elapsed();
        current.store(u64::MAX, Ordering::Relaxed);
        if took > report.slowest {
            report.slowest = took;
            report.slowest_case = case;
            report.slowest_input.clone_from(&input);
        }
        if let Err(payload) = result {
            report.panics += 1;
            if report.findings.len() < MAX_SAVED {
                let path = finding_path(&cfg.out, target.name, case);
                let save =
                    std::fs::create_dir_all(&cfg.out).and_then(|()| std::fs::write(&path, &input));
                if let Err(source) = save {
                    drop(hook);
                    return Err(FuzzError::Save {
                        target: target.name,
                        case,
                        path,
                        source,
                    });
                }
                report.findings.push(Finding {
                    target: target.name,
                    case,
                    message: panic_message(payload.as_ref()),
                    path,
                });
            }
        }
        report.cases = case + 1;
        if report.cases.is_multiple_of(4096) {
            progress(report.cases);
        }
    }
    report.elapsed = start.elapsed();
    drop(hook);
    progress(report.cases);
    Ok(report)
}

/// A watchdog tick this much late means the process was paused (SIGSTOP) rather than busy.
const PAUSED: Duration = Duration::from_secs(1);

/// Watches the case counter; stopped on drop.
struct Watchdog {
    stop: Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

type Rebuild = (
    &'static str,
    crate::mutate::InputKind,
    u64,
    Vec<Vec<u8>>,
    PathBuf,
);

impl Watchdog {
    fn start(limit: Duration, current: Arc<AtomicU64>, rebuild: Rebuild) -> Self {
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::spawn(move || {
            let tick = Duration::from_millis(50).min(limit);
            let mut seen = (u64::MAX, Instant::now());
            while !stopped.load(Ordering::Relaxed) {
                let slept = Instant::now();
                std::thread::sleep(tick);
                let case = current.load(Ordering::Relaxed);
                if slept.elapsed() > tick + PAUSED {
                    // The whole process was stopped (SIGSTOP, a suspended machine): that time
                    // is no case's; the case running now starts its clock again.
                    seen = (case, Instant::now());
                } else if case != seen.0 {
                    seen = (case, Instant::now());
                } else if case != u64::MAX && seen.1.elapsed() > limit {
                    hang(case, seen.1.elapsed(), rebuild);
                }
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Saves the input of the hanging case (the mutator replayed to it) and ends the process.
fn hang(case: u64, took: Duration, rebuild: Rebuild) -> ! {
    let (target, kind, stream, seeds, out) = rebuild;
    let mut m = Mutator::new(stream, kind, seeds);
    let mut input = Vec::new();
    for _ in 0..=case {
        m.next_case(&mut input);
    }
    let path = out.join(format!("{}-case{case}-hang.bin", target.replace('/', "-")));
    let saved = std::fs::create_dir_all(&out).and_then(|()| std::fs::write(&path, &input));
    match saved {
        Ok(()) => eprintln!(
            "gdgr-fuzz: {target}: case {case} still runs after {:.1} s: a hang; its input ({} bytes) is saved in {}",
            took.as_secs_f64(),
            input.len(),
            path.display()
        ),
        Err(e) => eprintln!(
            "gdgr-fuzz: {target}: case {case} still runs after {:.1} s: a hang; saving its input to {} failed: {e}",
            took.as_secs_f64(),
            path.display()
        ),
    }
    std::process::exit(1)
}

/// Runs one saved input through `target` and gives the panic message, if it panics (the hook
/// silenced as in a run): to check a finding, or a fix.
pub fn replay(target: &Target, input: &[u8]) -> Option<String> {
    let mut harness = (target.harness)();
    let _one_at_a_time = HOOK.lock().unwrap_or_else(|e| e.into_inner());
    let _hook = SilentHook::install();
    panic::catch_unwind(AssertUnwindSafe(|| harness(input)))
        .err()
        .map(|p| panic_message(p.as_ref()))
}
