//! A deployment with two recognizer workers (`children.recognizer.count = 2`) serves tasks on
//! both: the supervisor starts two real `gdgr-recognizer` processes (it passes each
//! `--workers 2` and its `--instance`), a client that knows nothing of the workers starts two
//! tasks whose ids map to different workers, feeds them, and both are recognized (final
//! posterior, one acknowledgement each, the outcome for the store owner, played here); each
//! worker's log shows it took its own task and only that one.
//!
//! Needs the release binaries `gdgr-supervisor` and `gdgr-recognizer` (`cargo build --release`).

use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_core::Maze;
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::qos::recognizer_worker;
use gdgr_msg::{
    AckStatus, Endpoints, FeedObservation as Wire, IpcError, OutcomeAck, RecognitionTask,
    RequestStatus, ServiceNames, create_node, set_iceoryx_log_level,
};
use gdgr_recognize::{expert_trace, gr_libs_tasks};
use gdgr_tests::{ChildGuard, release_bin, release_dir, repo_root, unique_prefix};

/// Upper bound on any single wait.
const T: Duration = Duration::from_secs(30);

#[test]
fn two_workers_each_recognize_their_tasks() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    release_bin("gdgr-recognizer")?;
    let sup_bin = release_bin("gdgr-supervisor")?;
    let prefix = unique_prefix("workers");
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-workers-{prefix}-"))
        .tempdir()?;
    let dir = tmp.path();
    let policy = repo_root().join("policies/four_rooms");
    let config = format!(
        "prefix = \"{prefix}\"\nstate_dir = \"{}\"\nbin_dir = \"{}\"\nlog_level = \"info\"\n\
         [children.simulator]\nenabled = false\n[children.learner]\nenabled = false\n\
         [children.adapter]\nenabled = false\n\
         [children.recognizer]\ncount = 2\nargs = [\"--policy\", {:?}]\n",
        dir.join("state").display(),
        release_dir().display(),
        policy.display().to_string()
    );
    std::fs::write(dir.join("config.toml"), config)?;
    // TMPDIR: the supervisor's prefix lock goes into the test's folder
    let _sup = ChildGuard::spawn_cmd(
        Command::new(&sup_bin)
            .args(["--config", dir.join("config.toml").to_str().unwrap()])
            .env("TMPDIR", dir),
        &sup_bin,
    )?;

    let node = create_node(&format!("workers-test-{}", std::process::id()))?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let client = ep.recognize_client()?;
    let outcomes = ep.outcome_server()?;
    let demos = ep.demo_server()?;

    let maze = Maze::load("four_rooms")?;
    let gr = &gr_libs_tasks("four_rooms")?[0];
    let goals: Vec<[f32; 2]> = gr.goal_points(&maze).iter().map(|g| g.0).collect();
    let truth = 1;
    // two task ids on different workers
    let first = |w: u32| {
        (40u64..)
            .find(|&t| recognizer_worker(t, 2) == w)
            .expect("some id")
    };
    let tasks = [first(0), first(1)];
    assert_eq!(
        tasks.map(|t| recognizer_worker(t, 2)),
        [0, 1],
        "the ids must map to different workers"
    );
    let domain = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
    for &id in &tasks {
        let task = RecognitionTask::new(id, domain, &goals, &vec![0; goals.len()], None, 0, 0)?;
        // both workers start in parallel: retry until the task's worker serves
        let deadline = Instant::now() + T;
        loop {
            let pending = client.send(&task)?;
            match client.wait_response(&pending, Duration::from_secs(2)) {
                Ok(Some(ack)) => {
                    ensure!(ack.task_id == id, "ack for {} instead of {id}", ack.task_id);
                    ensure!(
                        ack.status()? == RequestStatus::Accepted,
                        "task {id}: {:?}",
                        ack.status()?
                    );
                    // the other worker answers nothing: no second response ever comes
                    std::thread::sleep(Duration::from_millis(300));
                    match client.try_response(&pending) {
                        Ok(None) | Err(IpcError::NoResponse { .. }) => {}
                        Ok(Some(second)) => bail!("task {id} answered twice: {second:?}"),
                        Err(e) => return Err(e.into()),
                    }
                    break;
                }
                Ok(None) | Err(IpcError::NoResponse { .. }) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(100));
                }
                Ok(None) => bail!("no worker accepted task {id} within {T:?}"),
                Err(e) => return Err(e.into()),
            }
        }
    }

    // feed both: an expert trace toward the true goal, numbered, ended
    let trace = expert_trace(&maze, gr.start_point(&maze), goals[truth], 0.1, 7, 1000)?;
    ensure!(trace.success, "expert trace failed");
    for &id in &tasks {
        let tx = ep.feed_sender(id)?;
        let rx = ep.posterior_receiver(id)?;
        let deadline = Instant::now() + T;
        while tx.receivers() == 0 {
            ensure!(
                Instant::now() < deadline,
                "no worker follows the feed of {id}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let obs = trace.observations();
        for (k, o) in obs.iter().enumerate() {
            let flags = if k + 1 == obs.len() {
                Wire::END_OF_TRACE
            } else {
                0
            };
            tx.send(&Wire::new(id, k as u64, o.state, o.action, flags)?.with_seq(k as u32 + 1))?;
        }
        let deadline = Instant::now() + T;
        let last = loop {
            let p = rx
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))?
                .with_context(|| format!("no final posterior for task {id}"))?;
            if p.payload().is_final() {
                break *p.payload();
            }
        };
        ensure!(last.task_id == id);
        ensure!(
            last.argmax as usize == truth,
            "task {id} recognized goal {} (posterior {:?})",
            last.argmax,
            &last.probabilities[..goals.len()]
        );
    }

    // the store owner gets one outcome per task, each from its worker
    let mut seen = Vec::new();
    let deadline = Instant::now() + T;
    while seen.len() < tasks.len() && Instant::now() < deadline {
        if let Some(req) = outcomes.wait_request(Duration::from_millis(100))? {
            let o = *req.payload();
            outcomes.respond(req, &OutcomeAck::new(o.task_id, AckStatus::Stored))?;
            ensure!(o.n_observations as usize == trace.observations().len());
            seen.push(o.task_id);
        }
        while let Some(req) = demos.try_receive()? {
            let id = req.payload().task_id;
            demos.respond(req, &OutcomeAck::new(id, AckStatus::Stored))?;
        }
    }
    seen.sort();
    assert_eq!(seen, tasks.to_vec(), "outcomes of both tasks");

    // each worker's log: its own task accepted, the other's never
    for (worker, &mine) in tasks.iter().enumerate() {
        let other = tasks[1 - worker];
        let log = std::fs::read_to_string(dir.join(format!("state/logs/recognizer-{worker}.log")))?;
        let accepted = |t: u64| {
            log.lines()
                .any(|l| l.contains("task accepted") && l.contains(&format!("task={t}")))
        };
        ensure!(
            accepted(mine),
            "worker {worker} did not take task {mine}:\n{log}"
        );
        ensure!(
            !accepted(other),
            "worker {worker} took task {other}:\n{log}"
        );
    }
    Ok(())
}
