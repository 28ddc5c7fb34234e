//! The kill targets of the gateway deployments: a gateway killed (under its supervisor, which
//! restarts it) or an edge host's processes killed lose no acknowledged task outcome, and an
//! edge reconnects by itself when the hub returns. Two hosts made real as in
//! `gateway_remote_agent.rs` (network namespaces when possible, else two iceoryx2 domains on
//! loopback). A recognizer shard killed: `gateway_shards.rs`.

use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use gdgr_tests::{ChildGuard, child_pids, parse_counts, release_bin, release_dir, repo_root};

#[path = "gateway_hosts.rs"]
mod hosts;
use hosts::{Host, T, bye, two_hosts};

fn final_line(out: &str) -> Option<String> {
    out.lines()
        .find(|l| l.starts_with("final posterior:"))
        .map(str::to_string)
}

/// A whole trace's answer: the true goal (7x3, the second of the goal cells) at its last step.
/// (The exact probabilities change from task to task: the store owner learns the observed agent
/// from each finished trace.)
fn recognized_whole(line: &str) -> bool {
    line.starts_with("final posterior: goal 1 ") && line.ends_with("step 171")
}

fn trace(root: &std::path::Path) -> Result<std::path::PathBuf> {
    let trace = root.join("trace.csv");
    gdgr_tests::demo_trace(&trace)?;
    Ok(trace)
}

/// `gdgr feed` on `host`'s prefix at `rate` observations/s, as a child (to kill it).
fn feed_child(
    host: &Host,
    task: u64,
    trace: &std::path::Path,
    rate: &str,
    timeout: &str,
) -> Result<std::process::Child> {
    Ok(host
        .command(&release_bin("gdgr")?)
        .args([
            "feed",
            "--prefix",
            &host.prefix,
            "--task",
            &task.to_string(),
        ])
        .args(["--goal-cells", "4x4,7x3,3x7", "--timeout", timeout])
        .args(["--rate", rate, "--observations"])
        .arg(trace)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?)
}

fn output(c: std::process::Child) -> Result<(bool, String)> {
    let out = c.wait_with_output()?;
    Ok(gdgr_tests::success_and_text(&out))
}

fn wait_for(what: &str, mut f: impl FnMut() -> Option<u32>) -> Result<u32> {
    let deadline = Instant::now() + T;
    loop {
        if let Some(v) = f() {
            return Ok(v);
        }
        ensure!(Instant::now() < deadline, "{what} within {T:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_hub_gateway_killed_mid_run_is_restarted_by_its_supervisor_and_the_edge_reconnects()
-> Result<()> {
    let root = tempfile::tempdir()?;
    let (netns, a, b, addr) = two_hosts(root.path(), 21)?;
    let key = format!("gdgr-test/{}", a.prefix);
    let trace = trace(root.path())?;
    let policy = repo_root().join("policies/four_rooms");
    let gw_config = repo_root().join("config/gateway.toml");
    let q = |v: &[&str]| {
        v.iter()
            .map(|s| format!("{s:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    // the hub: store owner, recognizer and gateway under a supervisor (deploy/hub.toml's kinds)
    let deployment = format!(
        "prefix = \"{}\"\nstate_dir = \"{}\"\nbin_dir = \"{}\"\n[restart]\nbackoff_initial_ms = 300\n\
         [children.simulator]\nenabled = false\n[children.learner]\nenabled = false\n\
         [children.adapter]\nargs = [{}]\n[children.recognizer]\nargs = [{}]\n\
         [children.gateway]\nenabled = true\nargs = [{}]\n",
        a.prefix,
        a.dir.join("state").display(),
        release_dir().display(),
        q(&["--policy", policy.to_str().unwrap()]),
        q(&["--policy", policy.to_str().unwrap()]),
        q(&[
            "--role",
            "hub",
            "--gateway-config",
            gw_config.to_str().unwrap(),
            "--listen",
            &addr,
            "--key-prefix",
            &key
        ]),
    );
    let file = a.dir.join("hub.toml");
    std::fs::write(&file, deployment)?;
    let sup_bin = release_bin("gdgr-supervisor")?;
    let sup = ChildGuard::spawn_cmd(
        a.command(&sup_bin)
            .args(["--config", file.to_str().unwrap()])
            .env("TMPDIR", &a.dir),
        &sup_bin,
    )?;
    // with network namespaces `ip netns exec` is the supervisor's parent: follow its child
    let sup_pid = match &netns {
        Some(_) => wait_for("the supervisor under ip netns exec", || {
            child_pids(sup.id(), "gdgr-supervisor").first().copied()
        })?,
        None => sup.id(),
    };
    let gw_pid = wait_for("the hub's gateway started by the supervisor", || {
        child_pids(sup_pid, "gdgr-gateway").first().copied()
    })?;
    let edge = b.gateway("edge", ("--connect", &addr), &key)?;

    // the hub serves (its recognizer may still be starting: retry)
    let mut reference = None;
    for task in 400..430 {
        let (ok, out) = b.feed(&b.prefix, task, &trace, "3")?;
        if ok && let Some(l) = final_line(&out) {
            reference = Some(l);
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let reference = reference.context("the edge never reached the hub's recognizer")?;
    assert!(recognized_whole(&reference), "{reference}");

    // SIGKILL the hub's gateway mid-task
    let running = feed_child(&b, 501, &trace, "40", "30")?;
    std::thread::sleep(Duration::from_millis(1500));
    gdgr_tests::send_signal(gw_pid, libc::SIGKILL)?;
    let new_pid = wait_for("the supervisor restarting the gateway", || {
        child_pids(sup_pid, "gdgr-gateway")
            .into_iter()
            .find(|&p| p != gw_pid)
    })?;
    assert_ne!(new_pid, gw_pid);
    // the task's feed resumed through the new gateway, and its posteriors came back to B
    let (ok, out) = output(running)?;
    ensure!(ok, "task 501 across the gateway's restart: {out}");
    let last =
        final_line(&out).with_context(|| format!("no final posterior for task 501: {out}"))?;
    assert!(
        last.contains("step 171"),
        "the trace's end reached the recognizer: {last}"
    );
    // and a task after it is the undisturbed run's
    let mut again = None;
    for task in 502..510 {
        let (ok, out) = b.feed(&b.prefix, task, &trace, "10")?;
        if ok && let Some(l) = final_line(&out) {
            again = Some(l);
            break;
        }
        std::thread::sleep(Duration::from_secs(1));
    }
    let again = again.context("no task completed after the restart")?;
    assert!(recognized_whole(&again), "{again} (first: {reference})");
    let e = bye(&edge)?;
    assert_eq!(e["refused"], 0, "edge: {e:?}");
    gdgr_tests::send_signal(sup.id(), libc::SIGTERM)?;
    let status = sup.wait_exit(Duration::from_secs(40))?;
    assert!(
        status.success(),
        "the supervisor stopped cleanly: {status:?}"
    );
    drop(netns);
    Ok(())
}

#[test]
fn an_edge_killed_mid_task_leaves_the_hub_serving_and_its_task_ended_not_hung() -> Result<()> {
    let root = tempfile::tempdir()?;
    let (netns, a, b, addr) = two_hosts(root.path(), 23)?;
    let key = format!("gdgr-test/{}", a.prefix);
    let trace = trace(root.path())?;
    let policy = repo_root().join("policies/four_rooms");
    let state = a.dir.join("state");
    let _adapter = a.spawn(
        "gdgr-adapter",
        &[
            "--log",
            "error",
            "--prefix",
            &a.prefix,
            "--state",
            state.to_str().unwrap(),
            "--policy",
            policy.to_str().unwrap(),
        ],
    )?;
    let rec = a.spawn(
        "gdgr-recognizer",
        &[
            "--log",
            "error",
            "--prefix",
            &a.prefix,
            "--state",
            state.to_str().unwrap(),
            "--policy",
            policy.to_str().unwrap(),
            "--idle-timeout",
            "2",
        ],
    )?;
    rec.expect_line("ready", T)
        .context("recognizer did not start")?;
    let hub = a.gateway("hub", ("--listen", &addr), &key)?;
    let edge = b.gateway("edge", ("--connect", &addr), &key)?;
    let (ok, out) = b.feed(&b.prefix, 700, &trace, "20")?;
    ensure!(ok, "first task from the edge: {out}");
    let reference = final_line(&out).context("no final posterior")?;

    // the edge's observed agent and gateway SIGKILLed mid-task, while the hub serves a local one
    let mut agent = feed_child(&b, 701, &trace, "40", "30")?;
    let local = feed_child(&a, 702, &trace, "40", "30")?;
    std::thread::sleep(Duration::from_millis(1500));
    agent.kill()?;
    let _ = agent.wait();
    edge.kill()?;
    let (ok, out) = output(local)?;
    ensure!(ok, "the hub's own task while the edge died: {out}");
    let last = final_line(&out).context("no final posterior for the hub's own task")?;
    assert!(recognized_whole(&last), "{last} (first: {reference})");
    // the dead edge's task ends at the recognizer's idle timeout with what it had; every outcome
    // (the edge's cut-short one too) is acknowledged by the store owner
    std::thread::sleep(Duration::from_secs(4));
    gdgr_tests::send_signal(rec.id(), libc::SIGTERM)?;
    let r = parse_counts(&rec.expect_line("bye", T)?)?;
    assert_eq!(
        (
            r["accepted"],
            r["abandoned"],
            r["outcomes_acked"],
            r["outcomes_queued"]
        ),
        (3, 1, 3, 0),
        "recognizer: {r:?}"
    );
    let h = bye(&hub)?;
    assert_eq!(h["refused"], 0, "hub: {h:?}");
    drop(netns);
    Ok(())
}
