//! The live path through a real `gdgr-recognizer` process gives the offline answer.
//!
//! One recognizer per test (its own instance prefix and store folder). Traces come from the
//! expert in our simulator; the offline answer is `gdgr_recognize::recognize_trace_in_maze` with
//! the shipped GC policy, the trace ended (as the feed's END_OF_TRACE says; what `gdgr recognize`
//! runs; one case also runs the `gdgr` binary). The
//! store owner is played by the test, and is absent at first: outcomes must wait for it.
//!
//! The binaries are those of `cargo build --release` (or `cargo test --release --workspace`),
//! found next to this test's executable.

use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_core::{Goal, Maze};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    AckStatus, Endpoints, FeedObservation as Wire, OutcomeAck, Posterior, RecognitionTask,
    RequestStatus, ServiceNames, TaskOutcome, create_node, set_iceoryx_log_level,
};
use gdgr_recognize::{
    Observation, RecognitionResult, RecognizerConfig, expert_trace, gr_libs_tasks,
    recognize_trace_in_maze, trace::sorted_random_subset, write_observations_csv,
};
use gdgr_tests::{ChildGuard, release_bin, repo_root, unique_prefix};
use rand::SeedableRng;

/// Upper bound on any single wait.
const T: Duration = Duration::from_secs(20);
/// The recognizer's idle timeout in these tests, seconds.
const IDLE_SECS: u64 = 2;

fn offline(
    maze: &Maze,
    goals: &[Goal],
    obs: &[Observation],
    truth: usize,
) -> Result<RecognitionResult> {
    let dir = repo_root().join("policies/four_rooms");
    let (policy, meta) = Policy::load(&dir)?;
    let model = PolicyGoalModel::new(policy, &meta, maze.clone());
    Ok(recognize_trace_in_maze(
        maze,
        &model,
        goals,
        obs,
        true,
        &RecognizerConfig::for_observed_agents(),
        Some(truth),
    )?)
}

fn to_wire(task: u64, obs: &[Observation], end: bool) -> Vec<Wire> {
    obs.iter()
        .enumerate()
        .map(|(i, o)| {
            let flags = if end && i + 1 == obs.len() {
                Wire::END_OF_TRACE
            } else {
                0
            };
            Wire::new(task, o.step.unwrap(), o.state, o.action, flags).unwrap()
        })
        .collect()
}

struct Harness {
    _rec: ChildGuard,
    node: gdgr_msg::iceoryx2::prelude::Node<gdgr_msg::Ipc>,
    names: ServiceNames,
    /// The recognizer's state dir, removed on drop; the last field, so it drops after the
    /// recognizer process is killed.
    _state: tempfile::TempDir,
}

impl Harness {
    fn start(tag: &str, extra: &[&str]) -> Result<Self> {
        set_iceoryx_log_level(LogLevel::Error);
        let prefix = unique_prefix(tag);
        let state_dir = tempfile::Builder::new()
            .prefix(&format!("gdgr-state-{prefix}-"))
            .tempdir()?;
        let state = state_dir.path();
        let policy = repo_root().join("policies/four_rooms");
        let idle = IDLE_SECS.to_string();
        let mut args = vec![
            "--log",
            "error",
            "--prefix",
            &prefix,
            "--state",
            state.to_str().unwrap(),
            "--policy",
            policy.to_str().unwrap(),
            "--idle-timeout",
            &idle,
        ];
        args.extend_from_slice(extra);
        let rec = ChildGuard::spawn(release_bin("gdgr-recognizer")?, &args)?;
        rec.expect_line("ready", T)
            .context("recognizer did not start")?;
        let node = create_node(&format!("recognizer-live-test-{}", std::process::id()))?;
        let names = ServiceNames::new(&prefix)?;
        Ok(Self {
            _rec: rec,
            node,
            names,
            _state: state_dir,
        })
    }

    fn ep(&self) -> Endpoints<'_> {
        Endpoints::new(&self.node, &self.names)
    }

    fn submit(&self, task: &RecognitionTask) -> Result<RequestStatus> {
        let client = self.ep().recognize_client()?;
        let pending = client.send(task)?;
        let ack = client
            .wait_response(&pending, T)?
            .context("no TaskAck from the recognizer")?;
        ensure!(ack.task_id == task.task_id);
        Ok(ack.status()?)
    }

    /// Sends `wire` on the task's feed (sending invalid ones unchecked) and returns the FINAL
    /// posterior.
    fn run(&self, task: u64, wire: &[Wire], wait_final: bool) -> Result<Option<Posterior>> {
        let rx = self.ep().posterior_receiver(task)?;
        let tx = self.ep().feed_sender(task)?;
        let t0 = Instant::now();
        while tx.receivers() == 0 {
            ensure!(
                t0.elapsed() < T,
                "recognizer never subscribed to feed/{task}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        for (i, o) in wire.iter().enumerate() {
            tx.send_unchecked(o)?;
            if i == 0 {
                // let the recognizer attach to this publisher before the burst
                let _ = rx.recv_timeout(Duration::from_secs(2))?;
            }
        }
        if !wait_final {
            return Ok(None);
        }
        let deadline = Instant::now() + T + Duration::from_secs(IDLE_SECS);
        while Instant::now() < deadline {
            if let Some(p) = rx.recv_timeout(Duration::from_millis(100))?
                && p.payload().is_final()
            {
                return Ok(Some(*p.payload()));
            }
        }
        bail!("no FINAL posterior for task {task}")
    }
}

fn assert_same(live: &Posterior, off: &RecognitionResult, what: &str) -> Result<()> {
    ensure!(
        live.argmax as usize == off.argmax,
        "{what}: live argmax {} vs offline {}",
        live.argmax,
        off.argmax
    );
    ensure!(live.probabilities().len() == off.posterior.len());
    for (i, (a, b)) in live.probabilities().iter().zip(&off.posterior).enumerate() {
        ensure!(
            (*a as f64 - b).abs() < 1e-5,
            "{what}: goal {i}: live {a} vs offline {b}"
        );
    }
    Ok(())
}

#[test]
fn live_posteriors_equal_offline_and_outcomes_wait_for_the_store() -> Result<()> {
    let h = Harness::start("live", &[])?;
    let maze = Maze::load("four_rooms")?;
    let domain = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
    let tasks = gr_libs_tasks("four_rooms")?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut expected: Vec<(u64, u64, u64)> = Vec::new(); // (task, n_observations, n_rejected)

    for (k, (task_ix, truth, mode)) in [
        (2usize, 1usize, "full"),
        (3, 3, "gaps"),
        (4, 2, "states-only"),
        (1, 0, "bad"),
    ]
    .into_iter()
    .enumerate()
    {
        let id = 100 + k as u64;
        let gr = &tasks[task_ix];
        let goals = gr.goal_points(&maze);
        let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let trace = expert_trace(
            &maze,
            gr.start_point(&maze),
            g[truth],
            0.1,
            40 + k as u64,
            1000,
        )?;
        ensure!(trace.success, "expert trace {mode} failed");
        let (obs, flags) = match mode {
            "gaps" => (
                sorted_random_subset(&trace.observations(), 0.4, &mut rng)?,
                0,
            ),
            "states-only" => (
                sorted_random_subset(&trace.observations(), 0.6, &mut rng)?,
                RecognitionTask::STATES_ONLY,
            ),
            _ => (trace.observations(), 0),
        };
        let t = RecognitionTask::new(
            id,
            domain,
            &g,
            &vec![0; g.len()],
            Some(truth as u32),
            5,
            flags,
        )?;
        ensure!(
            h.submit(&t)? == RequestStatus::Accepted,
            "{mode}: not accepted"
        );
        let mut wire = to_wire(id, &obs, true);
        let mut n_bad = 0;
        if mode == "bad" {
            let mid = wire.len() / 2;
            let mut nan = wire[mid];
            nan.state[1] = f32::NAN;
            let mut outside = wire[mid + 5];
            outside.state[0] = 25.0;
            wire.insert(mid + 5, outside);
            wire.insert(mid, nan);
            n_bad = 2;
        }
        let live = h.run(id, &wire, true)?.unwrap();
        let off_obs: Vec<Observation> = if flags == RecognitionTask::STATES_ONLY {
            obs.iter().map(|o| o.without_action()).collect()
        } else {
            obs.clone()
        };
        let off = offline(&maze, &goals, &off_obs, truth)?;
        assert_same(&live, &off, mode)?;
        ensure!(
            off.correct == Some(true),
            "{mode}: offline answer is wrong (test trace too hard)"
        );
        expected.push((id, obs.len() as u64, n_bad));

        if mode == "gaps" {
            // the gdgr binary, offline, on the same file
            let csv = h._state.path().join("gaps.csv");
            write_observations_csv(&csv, &obs)?;
            let cells: Vec<String> = gr
                .goals
                .iter()
                .map(|c| format!("{}x{}", c.x, c.y))
                .collect();
            let out = Command::new(release_bin("gdgr")?)
                .current_dir(repo_root())
                .args([
                    "recognize",
                    "--json",
                    "--goal-cells",
                    &cells.join(","),
                    "--observations",
                ])
                .arg(&csv)
                .output()?;
            ensure!(
                out.status.success(),
                "gdgr recognize: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
            ensure!(v["goal_index"].as_u64() == Some(live.argmax as u64));
            for (i, p) in v["posterior"]
                .as_array()
                .context("posterior")?
                .iter()
                .enumerate()
            {
                let p = p.as_f64().context("number")?;
                ensure!(
                    (p - live.probabilities()[i] as f64).abs() < 1e-5,
                    "gdgr recognize goal {i}: {p}"
                );
            }
        }
    }

    // duplicate and refused tasks
    let g = [[-3.0f32, 3.0], [2.0, -2.0]];
    let dup = RecognitionTask::new(100, domain, &g, &[0, 0], None, 0, 0)?;
    ensure!(h.submit(&dup)? == RequestStatus::Duplicate);
    let other = RecognitionTask::new(200, domain ^ 7, &g, &[0, 0], None, 0, 0)?;
    ensure!(h.submit(&other)? == RequestStatus::Rejected);
    let unknown = RecognitionTask::new(201, domain, &g, &[0, 12345], None, 0, 0)?;
    ensure!(h.submit(&unknown)? == RequestStatus::Rejected);

    // a feed that vanishes mid-trace: the task ends after the idle timeout with what it had
    let gr = &tasks[0];
    let goals = gr.goal_points(&maze);
    let gg: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let trace = expert_trace(&maze, gr.start_point(&maze), gg[0], 0.1, 77, 1000)?;
    let t = RecognitionTask::new(300, domain, &gg, &vec![0; gg.len()], Some(0), 0, 0)?;
    ensure!(h.submit(&t)? == RequestStatus::Accepted);
    let part = &trace.observations()[..20];
    h.run(300, &to_wire(300, part, false), false)?;
    let rx = h.ep().posterior_receiver(300)?;
    let t0 = Instant::now();
    let mut final_seen = false;
    while t0.elapsed() < T && !final_seen {
        if let Some(p) = rx.recv_timeout(Duration::from_millis(100))? {
            final_seen = p.payload().is_final();
        }
    }
    ensure!(
        final_seen,
        "abandoned task never published a FINAL posterior"
    );
    ensure!(
        t0.elapsed() >= Duration::from_secs(IDLE_SECS) - Duration::from_millis(600),
        "abandoned task ended before its idle timeout"
    );
    expected.push((300, 20, 0));

    // a trace its producer gives up (ABORTED): the task ends at once, reports its outcome, and
    // hands no trace to the store owner (docs/WIRE.md: nothing is learned from it)
    let t = RecognitionTask::new(301, domain, &gg, &vec![0; gg.len()], Some(0), 0, 0)?;
    ensure!(h.submit(&t)? == RequestStatus::Accepted);
    let mut given_up = to_wire(301, &trace.observations()[..15], true);
    let last = given_up.len() - 1;
    given_up[last].flags |= Wire::ABORTED;
    ensure!(
        h.run(301, &given_up, true)?.is_some(),
        "an aborted task published no final posterior"
    );
    expected.push((301, 15, 0));
    let aborted = [301u64];

    // the store owner arrives late: every outcome is still delivered, once, with the right counts
    std::thread::sleep(Duration::from_millis(500));
    let server = h.ep().outcome_server()?;
    let demos = h.ep().demo_server()?;
    let mut got: Vec<TaskOutcome> = Vec::new();
    let mut traces: Vec<(u64, usize, String)> = Vec::new();
    let t0 = Instant::now();
    let traces_due = expected.len() - aborted.len();
    let mut all_since: Option<Instant> = None;
    // after the last trace due, half a second more: one for an aborted task would come with them
    while all_since.is_none_or(|t| t.elapsed() < Duration::from_millis(500)) && t0.elapsed() < T {
        if all_since.is_none() && got.len() >= expected.len() && traces.len() >= traces_due {
            all_since = Some(Instant::now());
        }
        if let Some(req) = server.wait_request(Duration::from_millis(100))? {
            let o = *req.payload();
            server.respond(req, &OutcomeAck::new(o.task_id, AckStatus::Stored))?;
            if !got.iter().any(|g| g.task_id == o.task_id) {
                got.push(o);
            }
        }
        while let Some(req) = demos.try_receive()? {
            let (id, rows, agent) = (
                req.payload().task_id,
                req.payload().rows().len(),
                req.payload().agent().to_string(),
            );
            demos.respond(req, &OutcomeAck::new(id, AckStatus::Stored))?;
            if !traces.iter().any(|t| t.0 == id) {
                traces.push((id, rows, agent));
            }
        }
    }
    for id in &aborted {
        ensure!(
            !traces.iter().any(|t| t.0 == *id),
            "task {id} was aborted by its feed, yet its trace was handed to the store owner"
        );
    }
    // every other task's trace reached the store owner too, one row per accepted observation
    for (id, n, _) in expected.iter().filter(|e| !aborted.contains(&e.0)) {
        let t = traces
            .iter()
            .find(|t| t.0 == *id)
            .with_context(|| format!("no trace for task {id}"))?;
        ensure!(
            t.1 as u64 == *n && t.2 == "default",
            "task {id}: trace of {} rows for agent {:?}, expected {n} for \"default\"",
            t.1,
            t.2
        );
    }
    for (id, n, bad) in &expected {
        let o = got
            .iter()
            .find(|o| o.task_id == *id)
            .with_context(|| format!("no outcome for task {id}"))?;
        ensure!(
            o.n_observations == *n,
            "task {id}: {} observations, expected {n}",
            o.n_observations
        );
        ensure!(
            o.n_rejected == *bad,
            "task {id}: {} rejected, expected {bad}",
            o.n_rejected
        );
        ensure!(o.settled_after <= o.n_observations);
        if *id < 300 {
            ensure!(o.is_correct() == Some(true), "task {id}: wrong outcome");
            ensure!(o.adaptation_micros == 5);
        }
    }
    Ok(())
}

/// The other tests run the default adaptive waiting (polling while a feed is fast); this one
/// only ever sleeps on the events.
#[test]
fn a_sleeping_recognizer_gives_the_same_answer() -> Result<()> {
    let h = Harness::start("sleep", &["--spin-micros", "0"])?;
    let maze = Maze::load("four_rooms")?;
    let domain = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
    let gr = &gr_libs_tasks("four_rooms")?[0];
    let goals = gr.goal_points(&maze);
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    for truth in 0..g.len() {
        let trace = expert_trace(&maze, gr.start_point(&maze), g[truth], 0.1, 7, 1000)?;
        ensure!(trace.success, "expert trace to goal {truth} failed");
        let id = 300 + truth as u64;
        let t = RecognitionTask::new(id, domain, &g, &vec![0; g.len()], None, 0, 0)?;
        ensure!(
            h.submit(&t)? == RequestStatus::Accepted,
            "task {id} not accepted"
        );
        let obs = trace.observations();
        let live = h.run(id, &to_wire(id, &obs, true), true)?.unwrap();
        let off = offline(&maze, &goals, &obs, truth)?;
        assert_same(
            &live,
            &off,
            &format!("sleeping (--spin-micros 0), goal {truth}"),
        )?;
        ensure!(
            off.correct == Some(true),
            "goal {truth}: offline answer is wrong"
        );
    }
    Ok(())
}

/// More tasks than the recognizer polls for (`SPIN_MAX_TASKS`): it sleeps on the feeds' events
/// and serves only the woken feeds; observations sent to all of them in turn, each task's final
/// posterior is still the offline one.
#[test]
fn many_concurrent_tasks_are_served_from_their_events() -> Result<()> {
    const TASKS: u64 = 12;
    let h = Harness::start("many", &[])?;
    let maze = Maze::load("four_rooms")?;
    let domain = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
    let gr = &gr_libs_tasks("four_rooms")?[0];
    let goals = gr.goal_points(&maze);
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let ep = h.ep();
    let mut feeds = Vec::new();
    for k in 0..TASKS {
        let id = 500 + k;
        let truth = k as usize % g.len();
        let trace = expert_trace(&maze, gr.start_point(&maze), g[truth], 0.1, 11 + k, 1000)?;
        ensure!(trace.success, "expert trace to goal {truth} failed");
        let t = RecognitionTask::new(id, domain, &g, &vec![0; g.len()], None, 0, 0)?;
        ensure!(
            h.submit(&t)? == RequestStatus::Accepted,
            "task {id} not accepted"
        );
        let obs = trace.observations();
        let tx = ep.feed_sender(id)?;
        let rx = ep.posterior_receiver(id)?;
        let t0 = Instant::now();
        while tx.receivers() == 0 {
            ensure!(t0.elapsed() < T, "recognizer never subscribed to feed/{id}");
            std::thread::sleep(Duration::from_millis(10));
        }
        feeds.push((id, truth, to_wire(id, &obs, true), obs, tx, rx));
    }
    // round robin, a step of every task at a time; the first of each answered before the rest
    let longest = feeds.iter().map(|f| f.2.len()).max().unwrap_or(0);
    for step in 0..longest {
        for (_, _, wire, _, tx, rx) in &feeds {
            if let Some(o) = wire.get(step) {
                tx.send(o)?;
                if step == 0 {
                    let _ = rx.recv_timeout(Duration::from_secs(2))?;
                }
            }
        }
    }
    for (id, truth, _, obs, _, rx) in &feeds {
        let deadline = Instant::now() + T;
        let live = loop {
            ensure!(
                Instant::now() < deadline,
                "no FINAL posterior for task {id}"
            );
            if let Some(p) = rx.recv_timeout(Duration::from_millis(100))?
                && p.payload().is_final()
            {
                break *p.payload();
            }
        };
        let off = offline(&maze, &goals, obs, *truth)?;
        assert_same(&live, &off, &format!("task {id} of {TASKS} at once"))?;
    }
    Ok(())
}

/// A recognizer that is stopped (SIGSTOP: a debugger, `kill -STOP`, a paused container) and
/// continued keeps serving: its waits return "interrupted" on SIGCONT, which is no request to
/// stop. Stopped twice, idle and in the middle of a task; the task's answer is the offline one.
#[test]
fn a_stopped_and_continued_recognizer_keeps_serving() -> Result<()> {
    let mut h = Harness::start("stopcont", &[])?;
    fn pause(rec: &mut ChildGuard, what: &str) -> Result<()> {
        gdgr_tests::send_signal(rec.id(), libc::SIGSTOP)?;
        std::thread::sleep(Duration::from_millis(300));
        gdgr_tests::send_signal(rec.id(), libc::SIGCONT)?;
        std::thread::sleep(Duration::from_millis(500));
        if let Some(status) = rec.exited()? {
            bail!("the recognizer exited ({status}) after SIGSTOP/SIGCONT {what}");
        }
        Ok(())
    }
    pause(&mut h._rec, "while idle")?;
    let maze = Maze::load("four_rooms")?;
    let domain = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
    let gr = &gr_libs_tasks("four_rooms")?[0];
    let goals = gr.goal_points(&maze);
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let truth = 1;
    let trace = expert_trace(&maze, gr.start_point(&maze), g[truth], 0.1, 5, 1000)?;
    ensure!(trace.success, "expert trace to goal {truth} failed");
    let id = 700;
    let t = RecognitionTask::new(id, domain, &g, &vec![0; g.len()], None, 0, 0)?;
    ensure!(
        h.submit(&t)? == RequestStatus::Accepted,
        "task {id} not accepted after SIGSTOP/SIGCONT"
    );
    let obs = trace.observations();
    let wire = to_wire(id, &obs, true);
    let half = wire.len() / 2;
    h.run(id, &wire[..half], false)?;
    pause(&mut h._rec, "in the middle of a task")?;
    let live = h.run(id, &wire[half..], true)?.unwrap();
    let off = offline(&maze, &goals, &obs, truth)?;
    assert_same(&live, &off, "stopped and continued mid-task")?;
    Ok(())
}
