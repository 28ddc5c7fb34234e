//! `gdgr-test-child`: a stand-in service for the supervisor tests.
//!
//! Takes the common service arguments (as every gdgr service does), beats through
//! `gdgr_service::Runtime` as the kind it is told, and misbehaves on request: exits with code 3
//! after `--crash-after` seconds, stops beating (but keeps running) after `--hang-after` seconds,
//! or ignores SIGTERM. With `--once FILE`, it misbehaves only if FILE does not exist yet (and
//! creates it), so its restarted incarnation behaves. With `--mark-dir DIR` it appends its pid to
//! `DIR/<kind>-<instance>.started` on start and to `.term` when SIGTERM arrives, so a test can
//! check who got what.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use gdgr_msg::{ProcessKind, ProcessState};
use gdgr_service::{HEARTBEAT_PERIOD, Runtime, ServiceArgs, exit, logging};

#[derive(Parser, Debug)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// The kind to report in heartbeats: simulator, learner, adapter, recognizer.
    #[arg(long, default_value = "simulator")]
    kind: String,
    /// Exit with code 3 after this many seconds.
    #[arg(long)]
    crash_after: Option<f64>,
    /// Stop beating after this many seconds (keeps running, still honours SIGTERM).
    #[arg(long)]
    hang_after: Option<f64>,
    /// Ignore SIGTERM (only SIGKILL ends it).
    #[arg(long)]
    ignore_sigterm: bool,
    /// Misbehave only if this file does not exist yet; creates it.
    #[arg(long)]
    once: Option<PathBuf>,
    /// Append the pid to <DIR>/<kind>-<instance>.started and .term.
    #[arg(long)]
    mark_dir: Option<PathBuf>,
    /// Exit with code 2 at once (bad input) when this file exists.
    #[arg(long)]
    bad_input_if: Option<PathBuf>,
}

fn kind(name: &str) -> Option<ProcessKind> {
    Some(match name {
        "simulator" => ProcessKind::Simulator,
        "learner" => ProcessKind::Learner,
        "adapter" => ProcessKind::Adapter,
        "recognizer" => ProcessKind::Recognizer,
        _ => return None,
    })
}

fn mark(dir: &Option<PathBuf>, kind: &str, instance: u32, what: &str) {
    if let Some(dir) = dir {
        let path = dir.join(format!("{kind}-{instance}.{what}"));
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
        {
            let _ = writeln!(f, "{}", std::process::id());
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    exit::report_as("gdgr-test-child", run(args))
}

fn run(args: Args) -> anyhow::Result<()> {
    logging::init(&args.service.log)?;
    let k = kind(&args.kind).ok_or_else(|| exit::input(format!("--kind {:?}", args.kind)))?;
    if args.bad_input_if.as_deref().is_some_and(Path::exists) {
        return Err(exit::input("bad input requested (--bad-input-if)"));
    }
    let misbehave = match &args.once {
        Some(f) if f.exists() => false,
        Some(f) => {
            std::fs::write(f, b"x")?;
            true
        }
        None => true,
    };
    let instance = args.service.instance;
    let mut rt = Runtime::start_with(k, &args.service.prefix, instance)?;
    let _ = rt.stop_requested(); // installs the SIGTERM handler now
    mark(&args.mark_dir, &args.kind, instance, "started");
    tracing::info!(kind = %args.kind, instance, pid = std::process::id(), misbehave, "test child up");
    rt.beat_now(ProcessState::Ready);
    let start = Instant::now();
    let after = |s: Option<f64>| s.filter(|_| misbehave).map(Duration::from_secs_f64);
    let crash = after(args.crash_after);
    let hang = after(args.hang_after);
    // The stop flag is sticky: mark (and log) the first SIGTERM only.
    let mut termed = false;
    loop {
        std::thread::sleep(HEARTBEAT_PERIOD / 5);
        if !termed && rt.stop_requested() {
            termed = true;
            mark(&args.mark_dir, &args.kind, instance, "term");
            tracing::info!("SIGTERM received");
            if !args.ignore_sigterm {
                rt.beat_now(ProcessState::Stopping);
                return Ok(());
            }
        }
        if crash.is_some_and(|c| start.elapsed() >= c) {
            tracing::warn!("crashing as asked");
            std::process::exit(3);
        }
        if hang.is_none_or(|h| start.elapsed() < h) {
            rt.beat(ProcessState::Ready);
        }
    }
}
