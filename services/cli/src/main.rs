//! `gdgr`: the command line of the General Dynamic Goal Recognition system.
//!
//! Thin: every subcommand parses its arguments, calls the library crates and prints. Exit codes
//! (`gdgr_service::exit`): 0 success, 1 a failure while working, 2 bad input (arguments, files,
//! values), 3 `gdgr adapt` refused a goal, 141 stdout closed by its reader.

#![forbid(unsafe_code)]

mod adapt;
mod bench;
mod domains;
mod figure3;
mod fuzz;
mod goals;
mod live;
mod recognize;
mod run;
mod sim;
mod status;
mod store;
mod train;
mod train_deployment;
mod zoo;

use std::process::ExitCode;

pub use gdgr_service::{exit, logging};

use clap::{Parser, Subcommand};

/// General Dynamic Goal Recognition on Point Maze.
///
/// gdgr recognizes, live, which goal an observed agent is heading for while the set of candidate
/// goals changes from task to task (Elhadad & Mirsky, "General Dynamic Goal Recognition").
/// The simulator reproduces Gymnasium-Robotics PointMaze (MuJoCo) on rapier2d.
///
/// Exit codes: 0 success, 1 failure while working, 2 bad input (arguments, files, values; the
/// message names the file, line and column), 3 `gdgr adapt` refused at least one goal, 4 `gdgr
/// train` stopped before finishing (Ctrl-C, or a signal to its learner; resumable), 141
/// stdout was closed by its reader (`gdgr ... | head -1`: the output was cut short, quietly).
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
    /// The main job: lifelong GDGR over the task sequence (config/tasks/four_rooms.toml: the
    /// gr_libs tasks L1..L5, then random tasks). Starts the services (supervisor, simulator,
    /// learner, adapter, recognizer) unless a deployment already runs, then for each task:
    /// adaptation (cache hit / zero-shot / fine-tune per goal), an observed agent streaming over
    /// the live feed, the live posterior, the recognized goal against the truth, and the
    /// outcome stored. Ends with a summary table and one SVG per task. A second run reuses the
    /// store (cache hits, no training). With no policy anywhere it trains one first.
    Run(run::RunArgs),
    /// The Point Maze simulator: demo rollouts and MuJoCo replay.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Train the goal-conditioned SAC+HER policy (InitInformationStatePhase), with checkpoints and
    /// resume; a progress bar shows updates/s and the latest evaluation.
    ///
    /// By default the training runs as services: `gdgr-supervisor` (next to this binary, or in
    /// $GDGR_BIN_DIR) runs one learner (`gdgr-learner`) and --simulators rollout workers
    /// (`gdgr-simulator`) on a private instance prefix. It restarts a crashed one with backoff
    /// (the learner resumes from its newest checkpoint) and ends when the learner reaches
    /// --updates or --until-success; a process that keeps failing ends the training with an
    /// error naming it. The deployment is written to <out>/deployment.toml; the supervisor's and
    /// every process's log go to <out>/logs/ (supervisor.log, learner-0.log, simulator-<i>.log),
    /// and their warnings and errors also show above the bar. Ctrl-C stops the simulators, then
    /// the learner after a final checkpoint (run the same command to resume). --inline trains in
    /// this one process instead.
    Train(train::TrainArgs),
    /// The paper's Figure 3: the goal-conditioned learning curve against goal-directed SAC+HER
    /// from scratch for the goal at cell (9,9), two seeds, as SVG.
    Figure3(figure3::Figure3Args),
    /// Policies: evaluation.
    #[command(subcommand)]
    Policy(train::PolicyCommand),
    /// Recognize the goal of an observed agent from an observation file (offline; one online
    /// update per observation, as the live recognizer does).
    Recognize(recognize::RecognizeArgs),
    /// Publish an observation file onto the live feed `feed/<task>` (END_OF_TRACE on the last
    /// row); with --goal-cells it first starts the task on the recognizer.
    Feed(live::FeedArgs),
    /// Evaluate recognition on expert and GC-policy traces at observability 0.1..1.0 (prefix and
    /// random subset) beside each level's ceiling; CSV, markdown and SVG (runs/eval/).
    Eval(gdgr_experiments::report::EvalArgs),
    /// Show the live posterior of a task (`posterior/<task>`), redrawn per update; exits at the
    /// final posterior, or after the first with --once.
    Watch(live::WatchArgs),
    /// The domains the store knows (a domain: a maze and its dynamics, identified by their
    /// content hash): per domain its GC policy, how it got it (imported, zero-shot from another
    /// domain's policy, transfer, from scratch), that policy's measured success there, goals
    /// cached and tasks seen. `--json` for one object per domain.
    Domains(domains::DomainsArgs),
    /// The information-state store (sled): inspect, check, migrate.
    #[command(subcommand)]
    Store(store::StoreCommand),
    /// GoalsAdaptationPhase for one task's goals on the store, in process: per goal a cache hit,
    /// zero-shot (GC policy measured at or above the threshold) or fine-tune, printed as a table
    /// (goal, decision, success, episodes, time). Goals in walls or outside the map are refused;
    /// a goal listed twice is bad input. Exit code 3 when any goal was refused (the table says
    /// which and why), 0 when every goal is adapted.
    Adapt(adapt::AdaptArgs),
    /// Benchmarks (figures printed; nothing is asserted).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// The deployment's processes (kind, pid, health, state, restarts, last beat, uptime) from
    /// the supervisor, and the store's summary from its owner (or from the store itself when no
    /// supervisor runs). Exit code 1 when no supervisor is running, or when a child is
    /// down for good (naming its log).
    Status(status::StatusArgs),
    /// Fuzz every input parser and wire validator: trajectory CSV, goal strings, mazes, the task,
    /// learner, adapter and deployment TOML, zoo sets, policy folders, every wire message (as
    /// raw bytes through its receiver's validation). Each case is a seeded mutation of valid
    /// inputs (bit flips, inserts, deletes, splices, truncations, numbers replaced by -0, NaN,
    /// inf, 1e308, huge counts) or random bytes, run under catch_unwind. Prints cases/s and
    /// panics per target; an input that panics (or hangs, see --hang-secs) is saved under --out.
    /// Exit code 0: no panic; 1: a panic or a hang, naming the saved input. `--list` names the
    /// targets.
    Fuzz(fuzz::FuzzArgs),
    /// The development zoo of observed agents that are not our policy (pd-expert, waypoint,
    /// detour, other trained policies): generate sets into tests/data/zoo, list them.
    #[command(subcommand)]
    Zoo(zoo::ZooCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = logging::init(&cli.log) {
        eprintln!("gdgr: {e:#}");
        return ExitCode::from(exit::INPUT);
    }
    quiet_broken_pipe();
    // A closed stdout makes `println!` panic; that panic unwinds to here (destructors run: child
    // processes stopped, the store flushed) and ends the command quietly with BROKEN_PIPE.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| dispatch(cli))) {
        Ok(result) => exit::report(result),
        Err(payload) if is_broken_pipe(payload.as_ref()) => ExitCode::from(exit::BROKEN_PIPE),
        Err(payload) => std::panic::resume_unwind(payload),
    }
}

/// Whether a panic is `println!`'s on a stdout whose reader went away (EPIPE).
fn is_broken_pipe(payload: &(dyn std::any::Any + Send)) -> bool {
    let msg = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("");
    is_broken_pipe_message(msg)
}

fn is_broken_pipe_message(msg: &str) -> bool {
    msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe")
}

/// Keeps the panic message (and backtrace) of a broken stdout off stderr; any other panic is
/// reported as before.
fn quiet_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !info.payload_as_str().is_some_and(is_broken_pipe_message) {
            default(info);
        }
    }));
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(args) => run::run(&args),
        Command::Sim(cmd) => sim::dispatch(cmd),
        Command::Train(args) => train::train(&args),
        Command::Policy(cmd) => train::policy(cmd),
        Command::Figure3(args) => figure3::figure3(&args),
        Command::Recognize(args) => recognize::recognize(&args),
        Command::Feed(args) => live::feed(&args),
        Command::Eval(args) => gdgr_experiments::report::run(&args),
        Command::Watch(args) => live::watch(&args),
        Command::Store(cmd) => store::dispatch(cmd),
        Command::Domains(args) => domains::domains(&args),
        Command::Adapt(args) => adapt::adapt(&args),
        Command::Bench(cmd) => bench::dispatch(cmd),
        Command::Status(args) => status::status(&args),
        Command::Zoo(cmd) => zoo::zoo_main(cmd),
        Command::Fuzz(args) => fuzz::fuzz(&args),
    }
}
