//! `gdgr run`: the main job. Lifelong GDGR over the task sequence, through the services.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use gdgr_core::{DecisionKind, Maze};
use gdgr_lifelong::config::AgentKindName;
use gdgr_lifelong::system::{self, SupervisorHandle};
use gdgr_lifelong::{
    DEFAULT_TASKS_FILE, Services, TaskContext, TaskSequence, plan, report, run_task,
};
use gdgr_msg::{ProcessKind, ProcessState};
use gdgr_service::Runtime;
use gdgr_service::process;

use crate::exit::input;
use crate::train::SHIPPED_POLICY_DIR;

/// The supervisor's deployment file, if present (else its embedded defaults).
const DEPLOY_CONFIG: &str = "config/default.toml";
/// The first GC policy `gdgr run` trains when none exists anywhere: preset, seed, the success
/// that ends it early, its update budget and run folder (exported to the shipped policy folder).
const FIRST_POLICY_PRESET: &str = "fast";
const FIRST_POLICY_SEED: u64 = 2;
const FIRST_POLICY_SUCCESS: f32 = 0.9;
const FIRST_POLICY_MAX_UPDATES: u64 = crate::train::DEFAULT_UPDATES;
const FIRST_POLICY_RUN: &str = "runs/four_rooms";
/// The services the job needs up before the first task.
const NEEDED: [ProcessKind; 3] = [
    ProcessKind::Adapter,
    ProcessKind::Recognizer,
    ProcessKind::Simulator,
];

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Task sequence (default: config/tasks/four_rooms.toml if present, else the same file
    /// embedded in the binary).
    #[arg(long, value_name = "FILE")]
    pub tasks: Option<PathBuf>,
    /// Deployment configuration for the supervisor this job starts (default:
    /// config/default.toml if present, else the supervisor's embedded defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Instance prefix. If a supervisor already runs on it (deploy/gdgr-up), the job uses that
    /// deployment; otherwise it starts its own supervisor on it and stops it at the end.
    /// Default: the running deployment's prefix `main` if one is up, else a fresh `run-<pid>`.
    #[arg(long, env = "GDGR_PREFIX")]
    pub prefix: Option<String>,
    /// The information-state store (also GDGR_STATE; default ./gdgr-state). Reused across runs.
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
    /// Where the summary (summary.md, summary.json) and one SVG per task go.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Run only the first N tasks of the sequence.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    /// Override the observed agent's kind: our expert, our GC policy, or the zoo's waypoint or
    /// detour agent (neither ours).
    #[arg(long, value_enum)]
    pub agent: Option<AgentChoice>,
    /// Override the observed agent's name (whose model the store learns and scores with);
    /// "{task}" in it becomes the task's number, a new agent every task: the no-learning
    /// control of a learning curve.
    #[arg(long, value_name = "NAME")]
    pub agent_name: Option<String>,
    /// Print the summary as JSON on stdout (the human report goes to stderr).
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum AgentChoice {
    Expert,
    GcPolicy,
    Waypoint,
    Detour,
}

fn load_sequence(a: &RunArgs) -> anyhow::Result<TaskSequence> {
    match &a.tasks {
        Some(p) => TaskSequence::load(p).map_err(input),
        None if std::path::Path::new(DEFAULT_TASKS_FILE).is_file() => {
            TaskSequence::load(std::path::Path::new(DEFAULT_TASKS_FILE)).map_err(input)
        }
        None => Ok(TaskSequence::embedded()),
    }
}

/// The service binaries the supervisor starts.
const SERVICE_BINARIES: [&str; 5] = [
    "gdgr-supervisor",
    "gdgr-simulator",
    "gdgr-learner",
    "gdgr-adapter",
    "gdgr-recognizer",
];

/// The service binaries must be beside `gdgr` (or in `$GDGR_BIN_DIR`); `gdgr` never builds
/// them. Names every missing one and how to build them.
fn ensure_service_binaries() -> anyhow::Result<()> {
    let missing: Vec<String> = SERVICE_BINARIES
        .iter()
        .filter_map(|b| process::sibling_binary(b).err())
        .map(|e| e.to_string())
        .collect();
    anyhow::ensure!(missing.is_empty(), "{}", missing.join("; "));
    Ok(())
}

/// Does the store (not opened by anyone else) hold a GC policy?
fn store_has_gc_policy(state: &std::path::Path) -> anyhow::Result<bool> {
    if !state.exists() {
        return Ok(false);
    }
    let store = gdgr_store::Store::open(state)
        .with_context(|| format!("opening the store {}", state.display()))?;
    for d in store.domains()? {
        if store.latest_gc(d.id)?.is_some() {
            return Ok(true);
        }
    }
    Ok(false)
}

/// With no policy anywhere, trains one first (inline, with a progress bar) so the job is
/// complete from nothing.
fn ensure_policy(state: &std::path::Path, map: &str) -> anyhow::Result<()> {
    if std::path::Path::new(SHIPPED_POLICY_DIR)
        .join("policy.json")
        .is_file()
        || store_has_gc_policy(state)?
    {
        return Ok(());
    }
    eprintln!(
        "no GC policy in {} nor in the store {}: training one first (InitInformationStatePhase)",
        SHIPPED_POLICY_DIR,
        state.display()
    );
    let (cfg, maze, env) = gdgr_learn::distributed::training_setup(
        std::path::Path::new(crate::train::LEARNER_CONFIG),
        FIRST_POLICY_PRESET,
        &[],
        map,
        None,
    )
    .map_err(crate::exit::input)?;
    let spec = gdgr_learn::InitSpec {
        run_dir: FIRST_POLICY_RUN.into(),
        new_run: Some(gdgr_learn::NewRun {
            cfg,
            maze,
            env,
            seed: FIRST_POLICY_SEED,
            command: "gdgr run (no GC policy anywhere: InitInformationStatePhase)".into(),
        }),
        until_updates: FIRST_POLICY_MAX_UPDATES,
        until_success: Some(FIRST_POLICY_SUCCESS),
        export: Some(SHIPPED_POLICY_DIR.into()),
    };
    let outcome = crate::train::init_with_bar(&spec)?;
    if let Some(e) = outcome.export_eval {
        eprintln!(
            "exported the GC policy to {SHIPPED_POLICY_DIR} (success {:.3} on {} pairs)",
            e.success_rate,
            gdgr_learn::EXPORT_EPISODES
        );
    }
    Ok(())
}

pub fn run(a: &RunArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut seq = load_sequence(a)?;
    if let Some(k) = a.agent {
        seq.agent.kind = match k {
            AgentChoice::Expert => AgentKindName::Expert,
            AgentChoice::GcPolicy => AgentKindName::GcPolicy,
            AgentChoice::Waypoint => AgentKindName::Waypoint,
            AgentChoice::Detour => AgentKindName::Detour,
        };
    }
    if let Some(n) = &a.agent_name {
        seq.agent.name = n.clone();
        seq.check()
            .map_err(|e| input(format!("--agent-name: {e:#}")))?;
    }
    let maze = Maze::load_relative(&seq.map, seq.base_dir())
        .map_err(|e| input(anyhow::Error::new(e).context("the sequence's map")))?;
    let planned = plan(&seq, &maze).map_err(input)?;
    for r in &planned.refused {
        eprintln!("refused {}: {}", r.name, r.reason);
    }
    let mut tasks = planned.tasks;
    if let Some(n) = a.limit {
        tasks.truncate(n);
    }
    let state = gdgr_store::state_dir(a.state.as_deref());

    // Attach to a running deployment, or start one.
    let probe_prefix = a.prefix.clone().unwrap_or_else(|| "main".into());
    let probe = Runtime::start_with(ProcessKind::Cli, &probe_prefix, 0)?;
    let running = system::latest_status(&probe, system::STATUS_PROBE)?;
    drop(probe);
    let (prefix, mut supervisor): (String, Option<SupervisorHandle>) = match running {
        Some(s) => {
            eprintln!(
                "using the running deployment on prefix {probe_prefix} (supervisor pid {})",
                s.pid
            );
            (probe_prefix, None)
        }
        None => {
            ensure_service_binaries()?;
            ensure_policy(&state, &seq.map)?;
            let prefix = a
                .prefix
                .clone()
                .unwrap_or_else(|| format!("run-{}", std::process::id()));
            let config = a.config.clone().or_else(|| {
                std::path::Path::new(DEPLOY_CONFIG)
                    .is_file()
                    .then(|| DEPLOY_CONFIG.into())
            });
            gdgr_service::rundir::private_dir(&state)
                .with_context(|| format!("creating the state folder {}", state.display()))?;
            let handle = system::spawn_supervisor(config.as_deref(), &prefix, &state)?;
            eprintln!(
                "starting the services on prefix {prefix} (supervisor pid {})",
                handle.pid()
            );
            (prefix, Some(handle))
        }
    };
    let mut rt = Runtime::start_with(ProcessKind::Cli, &prefix, 0)?;
    // From here on, a supervisor that exits, a service it gave up on, or a deployment that
    // died ends the job within seconds with the cause (gdgr_service::watch).
    rt.watch(&NEEDED, supervisor.as_ref().map(SupervisorHandle::own))?;
    let up = Instant::now();
    system::wait_ready(&mut rt, &NEEDED, Duration::from_secs(180))?;
    let logs = rt
        .watcher()
        .and_then(|w| w.info())
        .map(|i| i.log_dir.clone())
        .filter(|d| d.is_dir());
    eprintln!(
        "services up in {:.1} s{}",
        up.elapsed().as_secs_f64(),
        logs.map(|d| format!(" (logs in {})", d.display()))
            .unwrap_or_default()
    );
    let services = Services::open(&rt)?;

    let base = gdgr_service::now_micros() / 1_000_000 * 10_000;
    // A bar while a task waits for its new domain's training (pending replies).
    let wait_bar: std::cell::RefCell<Option<indicatif::ProgressBar>> = None.into();
    let on_wait = |d: &gdgr_msg::DomainReport| {
        let mut b = wait_bar.borrow_mut();
        let bar = b.get_or_insert_with(|| {
            let bar = indicatif::ProgressBar::new(d.budget_updates.max(1));
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "   {prefix} [{bar:30}] {pos}/{len} updates {msg} ({elapsed})",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            bar.set_prefix(format!(
                "domain training ({}, {})",
                d.decision_name(),
                d.trainer_name()
            ));
            bar
        });
        bar.set_length(d.budget_updates.max(1));
        bar.set_position(d.train_updates);
        bar.set_message(format!("success {:.2}", d.success_rate));
    };
    let cx = TaskContext {
        agent: &seq.agent,
        timeouts: &seq.timeouts,
        seed: seq.seed,
        task_id_base: base,
        on_domain_wait: Some(&on_wait),
    };
    let mut results = Vec::new();
    for t in &tasks {
        eprintln!(
            "\n== task {}/{} {} (map {}): {} goals [{}], start ({:.1},{:.1}), true goal g{} {}",
            t.index + 1,
            tasks.len(),
            t.name,
            t.map,
            t.goals.len(),
            t.goal_cells.join(" "),
            t.start[0],
            t.start[1],
            t.true_goal,
            t.goal_cells[t.true_goal]
        );
        let r = run_task(&mut rt, &services, t, &cx, &mut |ev| {
            // a line of the task's events ends the bar of its domain's training
            if let Some(b) = wait_bar.borrow_mut().take() {
                b.finish_and_clear();
            }
            eprintln!("   {ev}")
        });
        if let Some(b) = wait_bar.borrow_mut().take() {
            b.finish_and_clear();
        }
        if let Some(down) = rt.deployment_down() {
            return Err(anyhow::Error::new(down.clone()).context(format!(
                "task {} ({}/{}) cannot finish: the deployment is down",
                t.name,
                t.index + 1,
                tasks.len()
            )));
        }
        if !r.decisions.is_empty() {
            eprintln!("   goal  cell   decision    success  episodes  time (ms)");
            for (i, d) in r.decisions.iter().enumerate() {
                eprintln!(
                    "   g{i:<4} {:<6} {:<11} {:>7.2}  {:>8}  {:>9.1}{}",
                    t.goal_cells[i],
                    d.kind,
                    d.success_rate,
                    d.episodes,
                    d.millis,
                    d.refusal.map(|r| format!("  ({r})")).unwrap_or_default()
                );
            }
        }
        match (&r.error, r.recognized) {
            (Some(e), _) => eprintln!("   FAILED after {} attempts: {e}", r.attempts),
            (None, Some(g)) => eprintln!(
                "   recognized g{g} {} (p = {:.2}) after {} posteriors: {}; true goal on top for good after {:.0}% of the trace",
                t.goal_cells[g],
                r.confidence.unwrap_or(0.0),
                r.history.len(),
                if r.correct { "correct" } else { "WRONG" },
                100.0 * r.settled_fraction.unwrap_or(1.0)
            ),
            (None, None) => eprintln!("   no answer"),
        }
        results.push(r);
        rt.beat(ProcessState::Ready);
        if rt.stop_requested() {
            eprintln!("interrupted: stopping after task {}", t.index + 1);
            break;
        }
    }
    report::write_all(&a.out, &results)?;
    let md = report::markdown(&results);
    let decisions: Vec<DecisionKind> = results
        .iter()
        .flat_map(|r| r.decisions.iter().map(|d| d.kind))
        .collect();
    let count = |k: DecisionKind| decisions.iter().filter(|d| **d == k).count();
    let ready: f64 = results.iter().map(|r| r.ready_secs).sum();
    eprintln!("\n{md}");
    eprintln!(
        "decisions: {} cache hits, {} zero-shot, {} fine-tuned, {} refused; total time to ready {:.2} s; wall {:.1} s",
        count(DecisionKind::CacheHit),
        count(DecisionKind::ZeroShot),
        count(DecisionKind::FineTuned),
        count(DecisionKind::Refused),
        ready,
        started.elapsed().as_secs_f64()
    );
    let domain_hits = results
        .iter()
        .filter_map(|r| r.domain.as_ref())
        .filter(|d| d.cache_hit)
        .count();
    let with_domain = results.iter().filter(|r| r.domain.is_some()).count();
    eprintln!(
        "domains: {} task(s) found their domain known (cache hit), {} decided it now",
        domain_hits,
        with_domain - domain_hits
    );
    if !planned.refused.is_empty() {
        eprintln!(
            "{} task(s) refused for their map: {}",
            planned.refused.len(),
            planned
                .refused
                .iter()
                .map(|r| format!("{} ({})", r.name, r.map))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if !decisions.is_empty()
        && count(DecisionKind::CacheHit) == decisions.len()
        && domain_hits == with_domain
    {
        eprintln!(
            "this run reused the information state in {}: every domain and every goal was a cache hit (no training, no evaluation rollouts)",
            state.display()
        );
    }
    eprintln!("summary and figures in {}", a.out.display());
    if a.json {
        println!("{}", serde_json::to_string(&results)?);
    }
    drop(services);
    if let Some(mut s) = supervisor.take() {
        match s.stop(Duration::from_secs(30))? {
            Some(st) if st.success() => eprintln!("services stopped cleanly"),
            Some(st) => eprintln!("services stopped: supervisor {st}"),
            None => eprintln!("the supervisor had to be killed"),
        }
    }
    let failed = results.iter().filter(|r| r.error.is_some()).count();
    anyhow::ensure!(failed == 0, "{failed} of {} tasks failed", results.len());
    Ok(())
}
