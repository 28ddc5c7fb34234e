//! `gdgr bench ...`: the speed figures; each bench lives in `gdgr_experiments::bench`.

use clap::Subcommand;
use gdgr_experiments::bench::{
    adapt, domain_ready, gateway, load, recognize, sim, train, transfer,
};

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Environment steps per second: one world, and N worlds per core, random actions.
    Sim(sim::SimBench),
    /// Time to ready a task of 10 goals: all fresh zero-shot evaluations, all cache hits, and one
    /// fine-tune (budget and time).
    Adapt(adapt::AdaptBench),
    /// A new domain's first task ready (policy decided, goals adapted) when a stored policy
    /// serves it zero-shot (target <= 2 s): `empty`, a copy of four_rooms under another name (a
    /// cache hit), and any `--maze`; medians over fresh stores.
    DomainReady(domain_ready::DomainReadyBench),
    /// Per-observation recognition latency for 10 goals: in process and end to end over iceoryx2
    /// through a real gdgr-recognizer (feed published -> posterior received), p50 and p99.
    Recognize(recognize::RecognizeBench),
    /// Many concurrent tasks, each with its own feed at a fixed rate (default 100 at 1 kHz for
    /// 60 s), through live recognizer workers: feed -> posterior latency p50/p99/max, observations
    /// lost (by the feeds' sequence numbers), recognizer CPU and memory; a table, CSV and JSON.
    Load(load::LoadBench),
    /// Observation -> posterior latency p50/p99/p99.9 and feed throughput across two
    /// gdgr-gateways over zenoh on loopback, beside the same inside one host, in one run (10
    /// goals); `--hops`: the across latency per hop; `--rollouts`: training with remote
    /// simulators beside local ones (updates/s, transitions/s).
    Gateway(gateway::GatewayBench),
    /// SAC+HER updates per second at the paper's sizes, ours against stable-baselines3 in the
    /// same run (alternating), with FLOP efficiency.
    Train(train::TrainBench),
    /// The transferable (local-input) GC policy zero-shot on mazes held out of its training,
    /// beside the shipped four_rooms policy; then, on one held-out maze, the time to 90% success
    /// fine-tuning it (transfer) against training from scratch, in the same run.
    Transfer(transfer::TransferBench),
}

pub fn dispatch(cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Sim(b) => sim::run(&b),
        BenchCommand::Adapt(b) => adapt::run(&b),
        BenchCommand::DomainReady(b) => domain_ready::run(&b),
        BenchCommand::Recognize(b) => recognize::run(&b),
        BenchCommand::Load(b) => load::run(&b),
        BenchCommand::Train(b) => train::run(&b),
        BenchCommand::Transfer(b) => transfer::run(&b),
        BenchCommand::Gateway(b) => gateway::run(&b),
    }
}
