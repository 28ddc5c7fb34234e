//! `gdgr`: the command line of the General Dynamic Goal Recognition system.
//!
//! Thin: every subcommand parses its arguments, calls the library crates and prints. Exit codes:
//! 0 success, 1 a failure while working, 2 bad input (arguments, files, values).

mod bench;
mod figure3;
mod recognize;
mod sim;
mod store;
mod train;

use std::process::ExitCode;

pub use gdgr_service::{exit, logging};

use clap::{Parser, Subcommand};

/// General Dynamic Goal Recognition on Point Maze.
///
/// gdgr recognises, live, which goal an observed agent is heading for while the set of candidate
/// goals changes from task to task (Elhadad & Mirsky, "General Dynamic Goal Recognition").
/// The simulator reproduces Gymnasium-Robotics PointMaze (MuJoCo) on rapier2d.
///
/// Exit codes: 0 success, 1 failure while working, 2 bad input.
#[derive(Parser, Debug)]
#[command(name = "gdgr", version, propagate_version = true, max_term_width = 100)]
struct Cli {
    #[command(flatten)]
    log: logging::LogArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The main job on the embedded defaults: for now, the simulator demo on four_rooms (an expert
    /// agent from cell (1,1) to cell (9,9)), printing a rollout summary and writing an SVG.
    Run(sim::DemoArgs),
    /// The Point Maze simulator: demo rollouts and MuJoCo replay.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Train the goal-conditioned SAC+HER policy (InitInformationStatePhase), with checkpoints and
    /// resume; a progress bar shows updates/s and the latest evaluation.
    Train(train::TrainArgs),
    /// The paper's Figure 3: the goal-conditioned learning curve against goal-directed SAC+HER
    /// from scratch for the goal at cell (9,9), two seeds, as SVG.
    Figure3(figure3::Figure3Args),
    /// Policies: evaluation.
    #[command(subcommand)]
    Policy(train::PolicyCommand),
    /// Recognise the goal of an observed agent from an observation file (offline; one online
    /// update per observation, as the live recognizer does).
    Recognize(recognize::RecognizeArgs),
    /// The information-state store (sled): inspect, check, migrate.
    #[command(subcommand)]
    Store(store::StoreCommand),
    /// Benchmarks (figures printed; nothing is asserted).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = logging::init(&cli.log) {
        eprintln!("gdgr: {e:#}");
        return ExitCode::from(exit::INPUT);
    }
    let result = match cli.command {
        Command::Run(args) => sim::demo(&args),
        Command::Sim(cmd) => sim::dispatch(cmd),
        Command::Train(args) => train::train(&args),
        Command::Policy(cmd) => train::policy(cmd),
        Command::Figure3(args) => figure3::figure3(&args),
        Command::Recognize(args) => recognize::recognize(&args),
        Command::Store(cmd) => store::dispatch(cmd),
        Command::Bench(cmd) => bench::dispatch(cmd),
    };
    exit::report(result)
}
