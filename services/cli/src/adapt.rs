//! `gdgr adapt`: GoalsAdaptationPhase for one task's goals, printed as a decision table.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::{ArgGroup, Args};
use gdgr_adapt::{AdaptConfig, Adapter, GoalOutcome, TaskOptions};
use gdgr_core::{DecisionKind, Goal, Maze, RefusalReason};
use gdgr_service::request::{Ask, RequestError};
use gdgr_store::{Store, StoreError};

use crate::exit::{self, input};
use crate::goals::{Check, GoalArgs};

#[derive(Args, Debug)]
#[command(group(ArgGroup::new("goal_list").args(["goals", "goal_cells"]).required(true)))]
pub struct AdaptArgs {
    #[command(flatten)]
    pub task: GoalArgs,
    /// Store folder (default: $GDGR_STATE, else ./gdgr-state).
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// GC policy folder imported into a fresh store.
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// `[adapt]` settings file (default config/adapt.toml if present, else embedded defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Instance prefix of the running adapter to use when the store is owned by one (also
    /// GDGR_PREFIX).
    #[arg(long, env = "GDGR_PREFIX", default_value = gdgr_service::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Longest wait for the adapter's reply, seconds (fine-tunes take a while).
    #[arg(long, default_value_t = 600)]
    pub timeout: u64,
}

fn load_cfg(p: Option<&std::path::Path>) -> anyhow::Result<AdaptConfig> {
    let p = p.map(PathBuf::from).or_else(|| {
        let d = PathBuf::from("config/adapt.toml");
        d.exists().then_some(d)
    });
    AdaptConfig::load(p.as_deref()).map_err(input)
}

/// Exit code [`exit::REFUSED`] when any goal was refused (after the table was printed).
fn refused_exit(goals: &[GoalOutcome]) -> anyhow::Result<()> {
    let refused: Vec<String> = goals
        .iter()
        .enumerate()
        .filter_map(|(i, g)| g.refusal.map(|r| format!("#{i} {} ({r})", g.goal)))
        .collect();
    if refused.is_empty() {
        return Ok(());
    }
    Err(exit::with_code(
        exit::REFUSED,
        format!(
            "{} of {} goals refused: {}; {} (exit code {})",
            refused.len(),
            goals.len(),
            refused.join(", "),
            if refused.len() == goals.len() {
                "none adapted"
            } else {
                "the others are adapted"
            },
            exit::REFUSED
        ),
    ))
}

fn print_table(goals: &[GoalOutcome]) {
    println!(
        "{:>3}  {:>15}  {:<10}  {:>7}  {:>8}  {:>9}  {:>8}  note",
        "#", "goal", "decision", "success", "episodes", "mean_steps", "time_s"
    );
    for (i, g) in goals.iter().enumerate() {
        let kind = if g.refusal.is_some() {
            "refused".to_string()
        } else {
            g.kind.to_string()
        };
        println!(
            "{i:>3}  {:>15}  {kind:<10}  {:>7.2}  {:>8}  {:>10.1}  {:>8.3}  {}",
            g.goal.to_string(),
            g.success_rate,
            g.episodes,
            g.mean_steps,
            g.elapsed_s,
            g.note
        );
    }
}

pub fn adapt(args: &AdaptArgs) -> anyhow::Result<()> {
    let maze = args.task.maze()?;
    let goals = args.task.resolve(&maze, Check::Syntax)?;
    let cfg = load_cfg(args.config.as_deref())?;
    let dir = gdgr_store::state_dir(args.state.as_deref());
    let store = match Store::open(&dir) {
        Ok(s) => s,
        Err(StoreError::Locked { path }) => {
            eprintln!(
                "gdgr: the store at {} is owned by a running process; sending the task to the \
                 adapter's `adapt` service (prefix {:?}) instead",
                path.display(),
                args.prefix
            );
            return via_service(args, &maze, &goals, &path);
        }
        Err(e) => return Err(e.into()),
    };
    let mut a = Adapter::domain_adaptation(&store, &args.policy, cfg)?;
    if a.maze.to_ascii() != maze.to_ascii() {
        return Err(input(format!(
            "the GC policy {} was trained on map {}, not {}",
            args.policy.display(),
            a.maze.name(),
            maze.name()
        )));
    }
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "fine-tune goal {msg} {bar:30} {pos}/{len} updates",
        )
        .expect("valid template"),
    );
    let t0 = Instant::now();
    let res = a.goals_adaptation(&store, &goals, TaskOptions::default(), &mut |i, p| {
        bar.set_length(p.target_updates);
        bar.set_position(p.updates);
        bar.set_message(i.to_string());
    })?;
    bar.finish_and_clear();
    if args.json {
        let rows: Vec<_> = res
            .goals
            .iter()
            .map(|g| {
                serde_json::json!({
                    "goal": g.goal.0,
                    "decision": if g.refusal.is_some() { "refused".to_string() } else { g.kind.to_string() },
                    "refusal": g.refusal.map(|r| r.name()),
                    "success_rate": g.success_rate,
                    "episodes": g.episodes,
                    "mean_steps": g.mean_steps,
                    "seconds": g.elapsed_s,
                    "policy_id": g.policy_id,
                    "success_before": g.success_before,
                    "fine_tune_updates": g.fine_tune_updates,
                    "note": g.note,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({"goals": rows, "seconds": t0.elapsed().as_secs_f64()})
            )?
        );
    } else {
        print_table(&res.goals);
        println!(
            "ready in {:.3} s (GC v{}, store {})",
            t0.elapsed().as_secs_f64(),
            a.gc_version,
            dir.display()
        );
    }
    refused_exit(&res.goals)
}

/// Sends the task to the running adapter (the store's owner) and prints its reply.
fn via_service(
    args: &AdaptArgs,
    maze: &Maze,
    goals: &[Goal],
    path: &std::path::Path,
) -> anyhow::Result<()> {
    use gdgr_msg::{GrTask, GrTaskOptions, MAX_GOALS, ProcessKind};
    if goals.len() > MAX_GOALS {
        return Err(input(format!(
            "{} goals: the adapt service takes at most {MAX_GOALS} per task",
            goals.len()
        )));
    }
    let hash = gdgr_core::dynamics_hash(maze, &gdgr_core::EnvConfig::default());
    // Wire task ids are global to the store: take one no earlier task can have used.
    let id = gdgr_service::now_micros();
    let gs: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let task = GrTask::new(id, hash, &gs, GrTaskOptions::default()).map_err(input)?;
    let mut rt = gdgr_service::Runtime::start_with(ProcessKind::Cli, &args.prefix, 0)?;
    // A supervised adapter that goes down ends the wait at once, with the cause.
    rt.watch(&[ProcessKind::Adapter], None)?;
    let client = rt.endpoints().adapt_client()?;
    let t0 = Instant::now();
    let ask = Ask {
        what: "the adapter",
        timeout: Duration::from_secs(args.timeout),
        resend: false,
    };
    let reply = match rt.request(&client, &task, &ask) {
        Ok(r) => r,
        Err(RequestError::Timeout { .. }) => anyhow::bail!(
            "no reply from the adapter (prefix {:?}) within {} s",
            args.prefix,
            args.timeout
        ),
        Err(RequestError::Interrupted { .. }) => anyhow::bail!("interrupted"),
        Err(e @ RequestError::Down { .. }) => return Err(e.into()),
        Err(e) => anyhow::bail!(
            "the store at {} is locked, but no adapter answers on prefix {:?} ({e}): stop \
             the process holding the store or pass the right --prefix",
            path.display(),
            args.prefix
        ),
    };
    if reply.domain.is_pending() {
        let d = reply.domain;
        anyhow::bail!(
            "domain {hash:016x} is being trained for its first task ({}, in the {} process, {} of {} updates, success {:.2}): ask again once `gdgr status --prefix {}` no longer lists it",
            d.decision_name(),
            d.trainer_name(),
            d.train_updates,
            d.budget_updates,
            d.success_rate,
            args.prefix
        );
    }
    let rows: Vec<GoalOutcome> = reply
        .decisions()
        .iter()
        .zip(goals)
        .map(|(d, &goal)| {
            // An unreadable kind is shown as a refusal (the reply was validated on receipt).
            let kind = d.kind().unwrap_or(DecisionKind::Refused);
            let refusal = (kind == DecisionKind::Refused).then(|| {
                d.refusal()
                    .ok()
                    .flatten()
                    .unwrap_or(RefusalReason::Internal)
            });
            GoalOutcome {
                goal,
                kind,
                refusal,
                success_rate: d.success_rate,
                episodes: d.episodes,
                mean_steps: d.mean_steps,
                elapsed_s: d.elapsed_micros as f32 / 1e6,
                policy_id: d.policy_id,
                success_before: None,
                fine_tune_updates: 0,
                note: match refusal {
                    Some(r) => format!("refused: {r}"),
                    None => format!("policy {}", d.policy_id),
                },
            }
        })
        .collect();
    if args.json {
        let v: Vec<_> = rows
            .iter()
            .map(|g| {
                serde_json::json!({"goal": g.goal.0, "decision": g.kind.to_string(),
                    "success_rate": g.success_rate, "episodes": g.episodes,
                    "mean_steps": g.mean_steps, "seconds": g.elapsed_s,
                    "policy_id": g.policy_id, "note": g.note})
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"goals": v, "task_id": id}))?
        );
    } else {
        print_table(&rows);
        println!(
            "ready in {:.3} s (through the adapter, task {id})",
            t0.elapsed().as_secs_f64()
        );
    }
    refused_exit(&rows)
}
