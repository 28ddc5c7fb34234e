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

/// The levels a log filter may name.
pub const LEVELS: [&str; 6] = ["off", "error", "warn", "info", "debug", "trace"];

/// Checks a log filter (`--log`, GDGR_LOG, a deployment's `log_level`): comma-separated
/// directives, each a level (`info`) or `target=level` (`gdgr_sim=debug`); span directives
/// (`target[span]=level`) are left to tracing's own parser. tracing would take a bare word such
/// as `verbose` for a target name and log nothing of it; here it is refused, naming the word.
pub fn check_filter(filter: &str) -> Result<(), String> {
    let is_level = |s: &str| LEVELS.iter().any(|l| l.eq_ignore_ascii_case(s.trim()));
    let help = || {
        format!(
            "use a level ({}) or target=level, e.g. \"info,gdgr_sim=debug\"",
            LEVELS.join(", ")
        )
    };
    if filter.trim().is_empty() {
        return Err(format!("empty log filter: {}", help()));
    }
    for d in filter.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        if d.contains('[') {
            continue;
        }
        match d.split_once('=') {
            None if is_level(d) => {}
            None => return Err(format!("{d:?} is not a log level: {}", help())),
            Some((target, level)) => {
                let target_ok = !target.trim().is_empty()
                    && target
                        .trim()
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | ':' | '-' | '.'));
                if !target_ok {
                    return Err(format!(
                        "{d:?}: {target:?} is not a target name: {}",
                        help()
                    ));
                }
                if !is_level(level) {
                    return Err(format!("{d:?}: {level:?} is not a log level: {}", help()));
                }
            }
        }
    }
    EnvFilter::try_new(filter)
        .map(drop)
        .map_err(|e| format!("{filter:?}: {e}"))
}

/// Installs the global subscriber. Errors are bad input (exit code 2). Sets the private umask
/// first ([`crate::rundir::private_umask`]): the log file and whatever the process writes after
/// are its user's only.
pub fn init(args: &LogArgs) -> anyhow::Result<()> {
    crate::rundir::private_umask();
    check_filter(&args.log).map_err(|e| crate::exit::input(format!("--log: {e}")))?;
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

#[cfg(test)]
mod tests {
    use super::check_filter;

    #[test]
    fn log_filters_are_levels_or_target_levels() {
        for ok in [
            "info",
            "WARN",
            "info,gdgr_store=debug",
            "gdgr_sim::contact=trace",
            "off",
            "info,",
            "warn,my_crate[span]=debug",
        ] {
            check_filter(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        for (bad, needle) in [
            ("verbose!!", "\"verbose!!\" is not a log level"),
            ("verbose", "is not a log level"),
            ("info,gdgr_sim=loud", "\"loud\" is not a log level"),
            ("a b=info", "is not a target name"),
            ("", "empty"),
        ] {
            let e = check_filter(bad).unwrap_err();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }
}
