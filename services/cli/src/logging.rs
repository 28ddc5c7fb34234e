//! Structured logs through `tracing`, to stderr.

use clap::Args;
use tracing_subscriber::EnvFilter;

#[derive(Args, Debug, Clone)]
pub struct LogArgs {
    /// Log filter, e.g. `info`, `debug`, `gdgr_sim=trace` (also the GDGR_LOG environment variable).
    #[arg(long, global = true, env = "GDGR_LOG", default_value = "warn")]
    pub log: String,
    /// Log format on stderr.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Text,
    Json,
}

pub fn init(args: &LogArgs) -> anyhow::Result<()> {
    let filter = EnvFilter::try_new(&args.log)
        .map_err(|e| crate::exit::input(format!("--log {:?}: {e}", args.log)))?;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
    Ok(())
}
