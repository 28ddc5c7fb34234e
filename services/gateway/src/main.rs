//! `gdgr-gateway`: carries this host's iceoryx2 services across zenoh, as `config/gateway.toml`
//! says for its role. Thin: the work is in the library (`gdgr_gateway`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use gdgr_gateway::{Gateway, GatewayConfig};
use gdgr_msg::{ProcessKind, ProcessState};
use gdgr_service::{Runtime, ServiceArgs, exit, logging};

/// The gdgr gateway: one host's gdgr services across hosts, on zenoh.
///
/// Forwards the samples of the publish-subscribe services its role carries (per-task ones such
/// as `feed/*` found as they appear) and maps its request-response services onto zenoh
/// queries: `out` services go from this host to the network, `in` services from the network to
/// this host (`config/gateway.toml`, `[roles.<role>]`). Every payload crosses with its type name
/// and layout version, checked on arrival: a peer built with other layouts is refused (logged
/// and counted), never misread. It listens only on the endpoints configured (none by default)
/// and reconnects to its `connect` endpoints by itself. Prints `ready` on stdout once it
/// carries, and its counters on stop.
///
/// Sharded recognizers: a gateway with `shard = "i/n"` serves the recognition tasks of shard i
/// (the task id, mixed, modulo n) and holds a zenoh liveliness token while it runs; one with `shards = n`
/// routes each task's `recognize` to its shard, and when a shard's token goes away its tasks
/// whose outcome is not yet acknowledged are taken over by a live shard (the feed so far sent
/// again) or reported lost. Each such event is printed on stdout as `shards: ...`.
#[derive(Parser, Debug)]
#[command(name = "gdgr-gateway", version, max_term_width = 100)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// The role in the gateway file: its `[roles.<role>]` table (hub, edge, ...).
    #[arg(long, default_value = "hub")]
    role: String,
    /// The gateway file (default: config/gateway.toml; `--config` is the deployment's file).
    #[arg(long, value_name = "FILE", default_value = gdgr_gateway::DEFAULT_CONFIG_PATH)]
    gateway_config: PathBuf,
    /// Listen on these zenoh endpoints instead of the role's (repeat; `tcp/127.0.0.1:7447`).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Connect to these zenoh endpoints instead of the role's (repeat).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// The zenoh keys' prefix instead of the file's (`key_prefix`).
    #[arg(long, value_name = "KEY")]
    key_prefix: Option<String>,
    /// Serve as recognizer shard "<index>/<count>" instead of the role's `shard` (a shard role
    /// of config/gateway.toml, e.g. `--role shard --shard 1/2`).
    #[arg(long, value_name = "I/N", value_parser = gdgr_gateway::shard::ShardSpec::parse)]
    shard: Option<gdgr_gateway::shard::ShardSpec>,
    /// A zenoh JSON5 file (TLS, user/password, access control) instead of the role's.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

fn run(a: &Args) -> anyhow::Result<()> {
    let mut config = GatewayConfig::load(&a.gateway_config, &a.role).map_err(exit::input)?;
    if !a.listen.is_empty() {
        config.listen = a.listen.clone();
    }
    if !a.connect.is_empty() {
        config.connect = a.connect.clone();
    }
    if let Some(k) = &a.key_prefix {
        config.key_prefix = k.clone();
    }
    if let Some(s) = a.shard {
        config.shard = Some(s);
    }
    if let Some(z) = &a.zenoh_config {
        config.zenoh_config = Some(z.clone());
    }
    config.validate().map_err(exit::input)?;
    let mut rt = Runtime::start(ProcessKind::Gateway, &a.service)?;
    let mut gw = Gateway::start(&config, &a.service.prefix)?;
    rt.beat_now(ProcessState::Ready);
    println!("ready");
    tracing::info!(prefix = %a.service.prefix, role = %a.role, "gateway ready");
    let mut last_log = Instant::now();
    let mut last_peers = usize::MAX;
    while !rt.stop_requested() {
        std::thread::sleep(Duration::from_millis(100));
        gw.check()?;
        for line in gw.take_reports() {
            println!("shards: {line}");
        }
        let peers = gw.peers();
        if peers != last_peers {
            if peers == 0 && !config.connect.is_empty() {
                tracing::warn!(connect = ?config.connect, "no zenoh peer connected (waiting for one)");
            } else if peers == 0 {
                tracing::info!(listen = ?config.listen, "no zenoh peer connected yet (listening)");
            } else {
                tracing::info!(peers, "zenoh peers connected");
            }
            last_peers = peers;
        }
        rt.beat(if peers > 0 {
            ProcessState::Busy
        } else {
            ProcessState::Ready
        });
        if last_log.elapsed() >= Duration::from_secs(10) {
            last_log = Instant::now();
            tracing::info!(stats = %gw.stats(), peers, "gateway counters");
        }
    }
    rt.beat_now(ProcessState::Stopping);
    for line in gw.take_reports() {
        println!("shards: {line}");
    }
    let stats = gw.stop()?;
    println!("bye {stats}");
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = logging::init(&args.service.log) {
        eprintln!("gdgr-gateway: {e:#}");
        return ExitCode::from(exit::INPUT);
    }
    exit::report_as("gdgr-gateway", run(&args))
}
