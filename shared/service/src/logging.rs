//! Structured logs through `tracing`: to stderr, and also to a file when `--log-file` is given.

use std::fs::OpenOptions;
use std::path::PathBuf;
use std::sync::Mutex;

use clap::Args;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::writer::MakeWriterExt;

#[derive(Args, Debug, Clone)]
pub struct LogArgs {
    /// Log filter, e.g. `info`, `debug`, `gdgr_sim=trace` (also the GDGR_LOG environment variable).
    #[arg(long, global = true, env = "GDGR_LOG", default_value = "warn")]
    pub log: String,
    /// Log format on stderr (and in the log file).
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Also append every log line to this file (also the GDGR_LOG_FILE environment variable).
    #[arg(long, global = true, env = "GDGR_LOG_FILE", value_name = "FILE")]
    pub log_file: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Text,
    Json,
}

static LOG_FILE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether [`init`] installed a log file (a service's `--log-file`).
pub fn has_log_file() -> bool {
    LOG_FILE.load(std::sync::atomic::Ordering::Relaxed)
}

/// Installs the global subscriber. Errors are bad input (exit code 2). Sets the private umask
/// first ([`crate::rundir::private_umask`]): the log file and whatever the process writes after
/// are its user's only.
pub fn init(args: &LogArgs) -> anyhow::Result<()> {
    crate::rundir::private_umask();
    let filter = EnvFilter::try_new(&args.log)
        .map_err(|e| crate::exit::input(format!("--log {:?}: {e}", args.log)))?;
    let builder = tracing_subscriber::fmt().with_env_filter(filter);
    match &args.log_file {
        None => {
            let builder = builder.with_writer(std::io::stderr);
            match args.log_format {
                LogFormat::Text => builder.init(),
                LogFormat::Json => builder.json().init(),
            }
        }
        Some(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| {
                    crate::exit::input(format!("--log-file {}: {e}", path.display()))
                })?;
            }
            let file = OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|e| crate::exit::input(format!("--log-file {}: {e}", path.display())))?;
            LOG_FILE.store(true, std::sync::atomic::Ordering::Relaxed);
            let writer = std::io::stderr.and(Mutex::new(file));
            let builder = builder.with_writer(writer).with_ansi(false);
            match args.log_format {
                LogFormat::Text => builder.init(),
                LogFormat::Json => builder.json().init(),
            }
        }
    }
    Ok(())
}
