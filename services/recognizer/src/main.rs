//! `gdgr-recognizer`: follows the observation feed of every task it is given on `recognize`,
//! publishes the posterior after every observation and hands each task's outcome to the store
//! owner. Thin: the work is in the library (`gdgr_recognizer`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use gdgr_live::Models;
use gdgr_msg::ProcessKind;
use gdgr_recognizer::{ServeConfig, Service};
use gdgr_service::{Runtime, ServiceArgs, exit, logging};

/// The gdgr recognizer: RecognitionInferencePhase online, many tasks at once.
///
/// Serves `gdgr/<prefix>/recognize` (a RecognitionTask is Accepted, Duplicate for a task id it
/// runs or ran, or Rejected for another domain, goals outside the free cells or an unknown
/// policy id). For each accepted task it follows `feed/<task>`, updates once per observation
/// (gaps allowed; states only when the task says so or actions are missing), publishes
/// `posterior/<task>` after every update and, at the end of the trace, the final posterior with
/// the FINAL flag and a TaskOutcome to the store owner on `outcome`, retried until acknowledged.
/// Malformed, non-finite or out-of-map observations are counted and skipped. Prints `ready` on
/// stdout once it serves.
///
/// Policies: id 0 is the GC policy, from `<state>/exports/0` if the store owner exported one,
/// else `--policy`; any other id is a fine-tuned goal policy in `<state>/exports/<id>`.
#[derive(Parser, Debug)]
#[command(name = "gdgr-recognizer", version, max_term_width = 100)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// GC policy folder used when the store has not exported one.
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR)]
    policy: PathBuf,
    /// A task whose feed stays silent this long (seconds) ends with the observations it has.
    #[arg(long, default_value_t = 30.0)]
    idle_timeout: f64,
    /// Adaptive waiting: after an observation, poll the feeds this many microseconds (a spin
    /// hint for the first 50, then yielding the core between polls) before sleeping on their
    /// events again, each observation restarting the window, as long as observations arrive
    /// faster than this on average (the mean gap of the last few) and at most 8 tasks run. A
    /// feed faster than the window keeps a core busy while its task runs and pays no wake-up per
    /// observation (tens of microseconds on a VM; `gdgr bench recognize` measures it); slower
    /// feeds, silent feeds, many tasks and no task at all are slept on (no CPU). 0: always
    /// sleep.
    #[arg(long, default_value_t = DEFAULT_SPIN_MICROS, value_name = "MICROS")]
    spin_micros: u64,
    /// Recognizer workers of the deployment; this one (`--instance`) serves the tasks whose id
    /// modulo N is its instance, and leaves the others to the other workers. The supervisor
    /// passes it when `children.recognizer.count` is more than 1.
    #[arg(long, default_value_t = 1, value_name = "N")]
    workers: u32,
}

/// The default of `--spin-micros` (see `config/default.toml`, `[children.recognizer]`).
const DEFAULT_SPIN_MICROS: u64 = 2000;

fn run(a: &Args) -> anyhow::Result<()> {
    if !(a.idle_timeout.is_finite() && a.idle_timeout > 0.0) {
        return Err(exit::input(format!(
            "--idle-timeout must be a positive number of seconds, got {}",
            a.idle_timeout
        )));
    }
    let max = gdgr_msg::qos::MAX_RECOGNIZER_WORKERS as u32;
    if a.workers == 0 || a.workers > max {
        return Err(exit::input(format!(
            "--workers must be 1..={max}, got {}",
            a.workers
        )));
    }
    if a.service.instance >= a.workers {
        return Err(exit::input(format!(
            "--instance {} is not a worker of --workers {} (instances are 0..{})",
            a.service.instance, a.workers, a.workers
        )));
    }
    let state = gdgr_store::state_dir(a.service.state.as_deref());
    let models = Models::open(&state, &a.policy).map_err(exit::input)?;
    let mut rt = Runtime::start(ProcessKind::Recognizer, &a.service)?;
    let mut service = Service::new(
        models,
        ServeConfig {
            idle_timeout: Duration::from_secs_f64(a.idle_timeout),
            spin: Duration::from_micros(a.spin_micros),
            workers: a.workers,
            worker: a.service.instance,
        },
    );
    service.run(&mut rt, || {
        println!("ready");
        tracing::info!(prefix = %a.service.prefix, worker = a.service.instance, workers = a.workers, spin_micros = a.spin_micros, "recognizer ready");
    })?;
    let s = &service.stats;
    println!(
        "bye accepted={} duplicates={} rejected_tasks={} observations={} skipped={} lost={} other_workers={} finished={} abandoned={} outcomes_acked={} outcomes_queued={}",
        s.accepted,
        s.duplicates,
        s.rejected_tasks,
        s.observations,
        s.skipped_observations,
        s.lost_observations,
        s.other_workers,
        s.finished,
        s.abandoned,
        s.outcomes_acked,
        service.queued_outcomes()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = logging::init(&args.service.log) {
        eprintln!("gdgr-recognizer: {e:#}");
        return ExitCode::from(exit::INPUT);
    }
    exit::report_as("gdgr-recognizer", run(&args))
}
