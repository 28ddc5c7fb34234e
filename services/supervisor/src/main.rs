//! `gdgr-supervisor`: runs one gdgr deployment (see the crate docs and `config/default.toml`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use gdgr_service::deployment::{DEFAULT_CONFIG_PATH, Deployment, kind_name};
use gdgr_service::exit;
use gdgr_service::logging::{self, LogArgs, LogFormat};
use gdgr_supervisor::{lock, supervise};

/// The gdgr supervisor: starts the simulators, the learner, the adapter (the store owner) and the
/// recognizer as child processes of one deployment, watches their heartbeats, restarts a crashed
/// or hung child with exponential backoff, and on SIGINT/SIGTERM stops them in order
/// (recognizer, simulators, learner, adapter last so the store is flushed after the others
/// stopped), SIGKILLs stragglers after the drain timeout, and exits 0.
///
/// Each child gets --prefix, --instance, --state, --log-file <log_dir>/<kind>-<instance>.log and
/// --log, plus its `args` from the configuration. The supervisor logs every start, exit and
/// restart (with pid and exit status) to stderr and to <state_dir>/<log_dir>/<log_file>, and
/// publishes its view of the children on gdgr/<prefix>/status every second and on every change
/// (`gdgr status` shows it). One supervisor per prefix and per state directory: a second one is
/// refused (exit code 1). Lock files: <state_dir>/supervisor.lock and
/// supervisor-<prefix>.lock in the per-user runtime folder ($GDGR_RUN_DIR, else
/// $XDG_RUNTIME_DIR/gdgr, else <temp dir>/gdgr-<uid>), removed when the supervisor ends by itself.
///
/// A job deployment (a child with `finish = true`, as `gdgr train` writes one) also ends when
/// that child exits with code 0 (exit 0), or when any child is down for good (restart limit, or
/// exit code 2): the others are stopped in order and the supervisor exits 1 (2 if that child
/// exited with bad input), naming the child. When a signal from outside stops the finishing
/// child before it finished its work (it exits with code 4), the job ends unfinished: the others
/// are stopped and the supervisor exits 4.
///
/// Usually started by deploy/gdgr-up. Exit codes: 0 stopped cleanly (or the job finished), 1
/// failure (or already running), 2 bad input (configuration, arguments, missing binaries), 4 the
/// job's finishing child was stopped from outside before it finished.
#[derive(Parser, Debug)]
#[command(name = "gdgr-supervisor", version, max_term_width = 100)]
struct Args {
    /// Deployment configuration (default: config/default.toml if present, else the embedded
    /// defaults, which equal that file).
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
    /// Instance prefix, overriding the configuration's `prefix` (also GDGR_PREFIX).
    #[arg(long, env = "GDGR_PREFIX")]
    prefix: Option<String>,
    /// Store directory, overriding the configuration's `state_dir` (also GDGR_STATE).
    #[arg(long, env = "GDGR_STATE", value_name = "DIR")]
    state: Option<PathBuf>,
    /// Where the child binaries are, overriding the configuration's `bin_dir` (also
    /// GDGR_BIN_DIR; default: next to this binary).
    #[arg(long, env = "GDGR_BIN_DIR", value_name = "DIR")]
    bin_dir: Option<PathBuf>,
    /// Write this process's pid here once running (removed on exit).
    #[arg(long, value_name = "FILE")]
    pid_file: Option<PathBuf>,
    /// The supervisor's log filter, overriding the configuration's `log_level` (also GDGR_LOG).
    #[arg(long, env = "GDGR_LOG")]
    log: Option<String>,
    /// Log format on stderr and in the log file.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Check the configuration and the binaries, print the children it would run, and exit.
    #[arg(long)]
    dry_run: bool,
}

fn main() -> ExitCode {
    exit::report_as("gdgr-supervisor", run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => Deployment::load(path).map_err(exit::input)?,
        None if std::path::Path::new(DEFAULT_CONFIG_PATH).is_file() => {
            Deployment::load(DEFAULT_CONFIG_PATH.as_ref()).map_err(exit::input)?
        }
        None => Deployment::default(),
    };
    if let Some(p) = args.prefix.filter(|p| !p.is_empty()) {
        config.prefix = p;
    }
    if let Some(s) = args.state.filter(|s| !s.as_os_str().is_empty()) {
        config.state_dir = s;
    }
    if let Some(b) = args.bin_dir.filter(|b| !b.as_os_str().is_empty()) {
        config.bin_dir = Some(b);
    }
    config
        .validate()
        .map_err(|e| exit::input(format!("{e} (after the command-line overrides)")))?;
    let bin_dir = match &config.bin_dir {
        Some(d) => d.clone(),
        None => gdgr_service::process::bin_dir()?,
    };
    let plans = supervise::plan(&config, &bin_dir)?;
    if args.dry_run {
        println!(
            "prefix {} state {} log {}",
            config.prefix,
            config.state_dir.display(),
            config.log_file_path().display()
        );
        for p in &plans {
            println!(
                "{}-{} {} {}",
                kind_name(p.kind),
                p.instance,
                p.binary.display(),
                p.args.join(" ")
            );
        }
        return Ok(());
    }
    // The locks first: a second supervisor on a prefix or state dir says so and writes nothing
    // into the first one's log.
    gdgr_service::rundir::private_umask();
    gdgr_service::rundir::private_dir(&config.state_dir)
        .with_context(|| format!("creating the state dir {}", config.state_dir.display()))?;
    let prefix_lock_path = gdgr_service::rundir::prefix_lock_path(&config.prefix)
        .context("the per-user runtime folder (for the prefix lock)")?;
    let info = gdgr_service::rundir::DeploymentInfo {
        pid: std::process::id(),
        state_dir: gdgr_service::rundir::absolute(&config.state_dir),
        log_dir: gdgr_service::rundir::absolute(&config.log_dir_path()),
        log_file: gdgr_service::rundir::absolute(&config.log_file_path()),
    };
    if let Some(dir) = prefix_lock_path.parent() {
        lock::sweep_stale(dir);
    }
    let _prefix_lock = lock::acquire(
        &prefix_lock_path,
        &format!("prefix {:?}", config.prefix),
        &info.to_text(),
    )?;
    let _store_lock = lock::acquire(
        &config.state_dir.join("supervisor.lock"),
        &format!("state dir {}", config.state_dir.display()),
        &format!("{}\n", std::process::id()),
    )?;
    logging::init(&LogArgs {
        log: args.log.unwrap_or_else(|| config.log_level.clone()),
        log_format: args.log_format,
        log_file: Some(config.log_file_path()),
    })?;
    let pid_file = match args.pid_file {
        Some(f) => {
            if let Some(d) = f.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            std::fs::write(&f, format!("{}\n", std::process::id()))
                .with_context(|| format!("writing the pid file {}", f.display()))?;
            Some(f)
        }
        None => None,
    };
    let result = supervise::run(config, plans);
    if let Some(f) = pid_file
        && std::fs::read_to_string(&f).is_ok_and(|s| s.trim() == std::process::id().to_string())
    {
        let _ = std::fs::remove_file(&f);
    }
    result
}
