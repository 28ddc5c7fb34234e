//! A new domain's training in the learner process, over `domain-train` (multi-process):
//!
//! * the learner's training service: a bad and a stale request are refused with the reason, a
//!   valid job trains (running with its updates, then done), its result is the policy the
//!   adapter stores through `gdgr_adapt::store_domain`, and the learner keeps answering;
//! * the adapter hands a new domain's training to the learner and keeps serving a known
//!   domain's tasks meanwhile; the waiting task is answered "pending" with the training's
//!   progress (also on `domain-progress`), then served once the policy is stored; an adapter
//!   killed mid-training is restarted and picks the learner's job up where it is;
//! * without a learner, the adapter trains the domain in its own process
//!   (`domain_learner_absent = "adapter"`) or refuses its tasks (`"refuse"`).

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_adapt::{AdaptConfig, Adapter, DomainStart};
use gdgr_core::{Cell, EnvConfig, Maze};
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    AdaptationReply, DecisionKind, DomainProgress, DomainReport, DomainTrainRequest,
    DomainTrainStatus, Endpoints, GrTask, GrTaskOptions, RefusalReason, ServiceNames, create_node,
    set_iceoryx_log_level,
};
use gdgr_store::Store;
use gdgr_tests::*;

const T: Duration = Duration::from_secs(60);

fn two_corridors() -> Maze {
    Maze::from_file(&repo_root().join("config/mazes/two_corridors.txt")).unwrap()
}

/// Settings that always train a new domain (nothing serves at 1.0 on 30 episodes: four_rooms'
/// policy measured 0.84 on two_corridors) on a small budget.
fn settings(updates: u64) -> AdaptConfig {
    AdaptConfig {
        eval_episodes: 4,
        eval_max_steps: 300,
        domain_eval_goals: 10,
        domain_eval_starts: 3,
        domain_serve_success: 1.0,
        domain_transfer_success: 0.0,
        domain_transfer_updates: updates,
        domain_scratch_updates: updates,
        domain_learning_starts: 128,
        domain_num_envs: 2,
        domain_buffer_size: 5000,
        // the stored policies only: the transferable candidate (compiled into every binary)
        // serves two_corridors at 1.0, and these tests need a domain that trains
        domain_candidates: Vec::new(),
        ..AdaptConfig::default()
    }
}

fn config_file(dir: &Path, updates: u64, extra: &str) -> Result<String> {
    let c = settings(updates);
    let text = format!(
        "[adapt]\neval_episodes = {}\neval_max_steps = {}\nfine_tune_updates = 50\n\
         fine_tune_learning_starts = 128\nfine_tune_num_envs = 2\nfine_tune_buffer_size = 5000\n\
         domain_eval_goals = {}\n\
         domain_eval_starts = {}\ndomain_serve_success = 1.0\ndomain_transfer_success = 0.0\n\
         domain_transfer_updates = {updates}\ndomain_scratch_updates = {updates}\n\
         domain_learning_starts = {}\ndomain_num_envs = {}\ndomain_buffer_size = {}\n\
         domain_candidates = []\n{extra}\n",
        c.eval_episodes,
        c.eval_max_steps,
        c.domain_eval_goals,
        c.domain_eval_starts,
        c.domain_learning_starts,
        c.domain_num_envs,
        c.domain_buffer_size
    );
    let p = dir.join("adapt.toml");
    std::fs::write(&p, text)?;
    Ok(p.display().to_string())
}

fn spawn_learner(prefix: &str, state: &str) -> Result<ChildGuard> {
    let program = Path::new(env!("CARGO_BIN_EXE_test-learner"));
    let c = ChildGuard::spawn_cmd(
        Command::new(program).args(["--prefix", prefix, "--state", state, "--log", "warn"]),
        program,
    )?;
    c.expect_line("standby", T)?;
    Ok(c)
}

fn spawn_adapter(prefix: &str, state: &str, config: &str) -> Result<ChildGuard> {
    let policy = repo_root().join("policies/four_rooms");
    let program = Path::new(env!("CARGO_BIN_EXE_test-adapter"));
    ChildGuard::spawn_cmd(
        Command::new(program).args([
            "--prefix",
            prefix,
            "--state",
            state,
            "--policy",
            policy.to_str().unwrap(),
            "--config",
            config,
            "--log",
            "warn",
        ]),
        program,
    )
}

/// Sends `req` until a response arrives within `per_try`, for at most `total`.
fn call<Req: gdgr_msg::Message, Resp: gdgr_msg::Message>(
    c: &gdgr_msg::Client<Req, Resp>,
    req: &Req,
    per_try: Duration,
    total: Duration,
) -> Result<Resp> {
    let deadline = Instant::now() + total;
    while Instant::now() < deadline {
        if let Ok(p) = c.send(req)
            && let Ok(Some(r)) = c.wait_response(&p, per_try)
        {
            return Ok(r);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    bail!("no response within {total:?}")
}

fn new_domain_task(id: u64) -> Result<GrTask> {
    let maze = two_corridors();
    let hash = gdgr_core::dynamics_hash(&maze, &EnvConfig::default());
    let goals = [
        maze.cell_center(Cell::new(7, 1)),
        maze.cell_center(Cell::new(1, 3)),
    ];
    Ok(GrTask::new(id, hash, &goals, GrTaskOptions::default())?.with_maze(&maze)?)
}

fn known_domain_task(id: u64) -> Result<GrTask> {
    let maze = Maze::builtin("four_rooms")?;
    let hash = gdgr_core::dynamics_hash(&maze, &EnvConfig::default());
    let opts = GrTaskOptions {
        flags: GrTaskOptions::NO_FINE_TUNE,
        ..Default::default()
    };
    Ok(GrTask::new(id, hash, &[[-1.0, 1.0], [2.0, 2.0]], opts)?)
}

/// Asks for `task` until the reply is not pending; every pending reply is checked and kept.
fn until_ready(
    c: &gdgr_msg::Client<GrTask, AdaptationReply>,
    task: &GrTask,
    total: Duration,
    pendings: &mut Vec<DomainReport>,
) -> Result<AdaptationReply> {
    let deadline = Instant::now() + total;
    loop {
        let r = call(c, task, Duration::from_secs(30), T)?;
        if !r.domain.is_pending() {
            return Ok(r);
        }
        ensure!(
            r.domain.train_updates <= r.domain.budget_updates,
            "{:?}",
            r.domain
        );
        pendings.push(r.domain);
        ensure!(
            Instant::now() < deadline,
            "still pending after {total:?}: {:?}",
            r.domain
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}

#[test]
fn the_learner_trains_a_domain_job_and_refuses_bad_or_stale_requests() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    let prefix = unique_prefix("domain-learner");
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-domain-learner-")
        .tempdir()?;
    let state = tmp.path().join("state");
    let store = Store::open(&state)?;
    let cfg = settings(60);
    let _primary = Adapter::domain_adaptation(
        &store,
        &repo_root().join("policies/four_rooms"),
        cfg.clone(),
    )?;
    let maze = two_corridors();
    let DomainStart::New(plan) =
        gdgr_adapt::measure_domain(&store, &maze, &EnvConfig::default(), &cfg)?
    else {
        bail!("two_corridors is not new in a fresh store");
    };
    ensure!(plan.job().is_some(), "the settings ask for training");
    let job_dir = tmp.path().join("job");
    let job_id = plan.write_job(&job_dir)?;
    ensure!(
        plan.write_job(&job_dir)? == job_id,
        "the same plan writes the same job"
    );
    let learner = spawn_learner(&prefix, state.to_str().unwrap())?;
    let node = create_node("domain-learner-test")?;
    let names = ServiceNames::new(&prefix)?;
    let client = Endpoints::new(&node, &names).domain_train_client()?;
    let job = plan.job().unwrap();
    let dir = job_dir.to_str().unwrap();
    let hash = plan.id().0;
    let ask = |r: &DomainTrainRequest| call(&client, r, Duration::from_secs(5), T);
    // a folder that is not there, a stale job id, another domain: refused, with the reason
    let r = ask(&DomainTrainRequest::new(
        hash,
        job_id,
        job.updates,
        job.transfer,
        "/nonexistent/gdgr-job",
    )?)?;
    ensure!(
        r.state == DomainTrainStatus::REFUSED && r.reason().contains("does not exist"),
        "{} {}",
        r.state_name(),
        r.reason()
    );
    let r = ask(&DomainTrainRequest::new(
        hash,
        job_id ^ 2,
        job.updates,
        job.transfer,
        dir,
    )?)?;
    ensure!(
        r.state == DomainTrainStatus::REFUSED && r.reason().contains("stale request"),
        "{} {}",
        r.state_name(),
        r.reason()
    );
    let r = ask(&DomainTrainRequest::new(
        hash ^ 1,
        job_id,
        job.updates,
        job.transfer,
        dir,
    )?)?;
    ensure!(
        r.state == DomainTrainStatus::REFUSED && r.reason().contains("domain"),
        "{}",
        r.reason()
    );
    // a request that fails validation is dropped unanswered (the learner counts it)
    let mut bad = DomainTrainRequest::new(hash, job_id, job.updates, job.transfer, dir)?;
    bad.mode = 9;
    let p = client.send_unchecked(&bad)?;
    ensure!(client.wait_response(&p, Duration::from_secs(5)).is_err());
    // the job: running, then done
    let good = DomainTrainRequest::new(hash, job_id, job.updates, job.transfer, dir)?;
    let deadline = Instant::now() + Duration::from_secs(300);
    let mut states = Vec::new();
    let done = loop {
        let s = ask(&good)?;
        states.push(s.state);
        match s.state {
            DomainTrainStatus::RUNNING => ensure!(s.updates <= job.updates, "{s:?}"),
            DomainTrainStatus::DONE => break s,
            _ => bail!("{} {}", s.state_name(), s.reason()),
        }
        ensure!(Instant::now() < deadline, "not done in 300 s");
        std::thread::sleep(Duration::from_millis(200));
    };
    ensure!(states[0] == DomainTrainStatus::RUNNING, "{states:?}");
    ensure!(
        done.updates == job.updates && done.budget_updates == job.updates,
        "{done:?}"
    );
    // asked again: done again (remembered), and the learner is still there
    ensure!(ask(&good)?.state == DomainTrainStatus::DONE);
    let trained = gdgr_adapt::load_job_result(&job_dir, job_id)?;
    ensure!(trained.updates == job.updates);
    let o = gdgr_adapt::store_domain(&store, plan, Some(trained))?;
    let d = o.decision.context("a decision is stored")?;
    ensure!(d.train_updates == job.updates, "{d:?}");
    ensure!(store.latest_gc(o.domain)?.is_some());
    let pid = learner.id();
    send_signal(pid, libc::SIGTERM)?;
    let st = learner.wait_exit(Duration::from_secs(20))?;
    ensure!(st.success(), "learner exit {st:?}");
    Ok(())
}

#[test]
fn the_adapter_serves_known_domains_while_a_new_one_trains_in_the_learner() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    let prefix = unique_prefix("domain-train");
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-domain-train-")
        .tempdir()?;
    let state = tmp.path().join("state");
    let state_s = state.to_str().unwrap().to_string();
    let budget = 1500;
    let config = config_file(tmp.path(), budget, "")?;
    let _learner = spawn_learner(&prefix, &state_s)?;
    let adapter = spawn_adapter(&prefix, &state_s, &config)?;
    let node = create_node("domain-train-test")?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let adapt = ep.adapt_client()?;
    let progress = ep.domain_progress_receiver()?;
    // the adapter is up once it serves a known task
    let r = call(&adapt, &known_domain_task(1)?, Duration::from_secs(30), T)?;
    ensure!(
        !r.domain.is_pending() && r.domain.cache_hit == 1,
        "{:?}",
        r.domain
    );
    // a new domain: measured, handed to the learner, the task answered pending
    let new = new_domain_task(2)?;
    let first = call(&adapt, &new, Duration::from_secs(30), T)?;
    ensure!(first.domain.is_pending(), "{:?}", first.domain);
    ensure!(
        first.domain.trainer == DomainReport::TRAINER_LEARNER
            && first.domain.budget_updates == budget
            && first.domain.decision == DomainReport::TRANSFER,
        "{:?}",
        first.domain
    );
    for d in first.decisions() {
        ensure!(
            d.refusal()? == Some(RefusalReason::Internal),
            "placeholders: {d:?}"
        );
    }
    // meanwhile: a known domain's task is served, and the new one still trains
    let t0 = Instant::now();
    let known = call(&adapt, &known_domain_task(3)?, Duration::from_secs(30), T)?;
    let served_in = t0.elapsed();
    ensure!(!known.domain.is_pending(), "{:?}", known.domain);
    for d in known.decisions() {
        ensure!(d.kind()? != DecisionKind::Refused, "{d:?}");
    }
    let still = call(&adapt, &new, Duration::from_secs(30), T)?;
    ensure!(
        still.domain.is_pending(),
        "the known task took {served_in:?}: the training ({budget} updates) was over before it"
    );
    // the progress on domain-progress: the domain, its stage, its trainer, its budget
    let deadline = Instant::now() + Duration::from_secs(10);
    let seen: DomainProgress = loop {
        progress.update_connections()?;
        if let Some(p) = progress.latest()?
            && p.payload()
                .entries()
                .iter()
                .any(|e| e.domain_hash == new.domain_hash)
        {
            break *p.payload();
        }
        ensure!(
            Instant::now() < deadline,
            "no domain-progress entry for the new domain"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let e = seen
        .entries()
        .iter()
        .find(|e| e.domain_hash == new.domain_hash)
        .unwrap();
    ensure!(
        e.stage_name() == "transfer"
            && e.trainer_name() == "learner"
            && e.budget_updates == budget
            && e.map_name.as_str() == Some("two_corridors")
            && seen.known_domains >= 1,
        "{e:?}"
    );
    // the adapter killed mid-training: the next one asks the learner again, which goes on
    let mut pendings = vec![first.domain, still.domain];
    let before = loop {
        let r = call(&adapt, &new, Duration::from_secs(30), T)?;
        ensure!(
            r.domain.is_pending(),
            "done before the kill: raise the budget"
        );
        if r.domain.train_updates > 0 {
            break r.domain.train_updates;
        }
        std::thread::sleep(Duration::from_millis(300));
    };
    send_signal(adapter.id(), libc::SIGKILL)?;
    adapter.wait_exit(Duration::from_secs(10))?;
    let _adapter = spawn_adapter(&prefix, &state_s, &config)?;
    let resumed = loop {
        let r = call(&adapt, &new, Duration::from_secs(30), T)?;
        if !r.domain.is_pending() || r.domain.train_updates > 0 {
            break r;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    ensure!(
        !resumed.domain.is_pending() || resumed.domain.train_updates >= before,
        "resumed at {} updates, had {before}: the training started again",
        resumed.domain.train_updates
    );
    // served once the policy is stored: decided now, trained in the learner
    let r = if resumed.domain.is_pending() {
        until_ready(&adapt, &new, Duration::from_secs(600), &mut pendings)?
    } else {
        resumed
    };
    ensure!(
        r.domain.cache_hit == 0
            && r.domain.trainer == DomainReport::TRAINER_LEARNER
            && r.domain.train_updates == budget,
        "{:?}",
        r.domain
    );
    for d in r.decisions() {
        ensure!(d.kind()? != DecisionKind::Refused, "{d:?}");
    }
    // the next task of the domain: known
    let r = call(&adapt, &new_domain_task(4)?, Duration::from_secs(30), T)?;
    ensure!(
        r.domain.cache_hit == 1 && !r.domain.is_pending(),
        "{:?}",
        r.domain
    );
    ensure!(
        !state.join("domain-jobs").read_dir()?.any(|_| true),
        "the job folder is removed once stored"
    );
    Ok(())
}

#[test]
fn without_a_learner_the_adapter_trains_here_or_refuses_as_configured() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    for (mode, trains) in [("adapter", true), ("refuse", false)] {
        let prefix = unique_prefix(&format!("domain-nolearner-{mode}"));
        let tmp = tempfile::Builder::new()
            .prefix("gdgr-domain-nolearner-")
            .tempdir()?;
        let state = tmp.path().join("state");
        let config = config_file(
            tmp.path(),
            100,
            &format!("domain_learner_absent = \"{mode}\"\ndomain_learner_wait_s = 0.5"),
        )?;
        let _adapter = spawn_adapter(&prefix, state.to_str().unwrap(), &config)?;
        let node = create_node("domain-nolearner-test")?;
        let names = ServiceNames::new(&prefix)?;
        let adapt = Endpoints::new(&node, &names).adapt_client()?;
        let new = new_domain_task(1)?;
        let first = call(&adapt, &new, Duration::from_secs(30), T)?;
        ensure!(first.domain.is_pending(), "{:?}", first.domain);
        let deadline = Instant::now() + Duration::from_secs(300);
        let last = loop {
            let r = call(&adapt, &new, Duration::from_secs(30), T)?;
            if !r.domain.is_pending() {
                break r;
            }
            ensure!(Instant::now() < deadline, "{mode}: still pending");
            std::thread::sleep(Duration::from_millis(200));
        };
        if trains {
            ensure!(
                last.domain.trainer == DomainReport::TRAINER_ADAPTER
                    && last.domain.train_updates == 100,
                "{:?}",
                last.domain
            );
            for d in last.decisions() {
                ensure!(d.kind()? != DecisionKind::Refused, "{d:?}");
            }
        } else {
            for d in last.decisions() {
                ensure!(d.refusal()? == Some(RefusalReason::Internal), "{d:?}");
            }
            // and a known domain is still served
            let k = call(&adapt, &known_domain_task(2)?, Duration::from_secs(30), T)?;
            for d in k.decisions() {
                ensure!(d.kind()? != DecisionKind::Refused, "{d:?}");
            }
        }
    }
    Ok(())
}
