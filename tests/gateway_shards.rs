//! Deployment "sharded recognizers" on one machine with three hosts made real as three iceoryx2
//! domains (their own config root, prefix and instance prefix: none sees another's shared
//! memory or services) joined only by zenoh on loopback: host H (the adapter, the clients
//! `gdgr feed`, the routing gateway `shard-router`) and two recognizer hosts S0 and S1 (a
//! recognizer and a shard gateway each, `shard-0` and `shard-1`).
//!
//! Tasks are split by task id over both shards; then S1's processes are SIGKILLed mid-run and
//! its unsettled tasks are taken over by S0 (their feed so far sent again): they finish with the
//! final posterior of an undisturbed run, and their outcomes are acknowledged by the store
//! owner. Then S0 is killed too: its task in flight and a new task are reported lost / refused,
//! naming the shard. Every task is accounted for: completed, or named in a `shards:` line.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use gdgr_tests::{ChildGuard, parse_counts, release_bin, repo_root};

#[path = "gateway_hosts.rs"]
mod hosts;
use hosts::{Host, T, bye};

fn final_line(out: &str) -> Option<String> {
    out.lines()
        .find(|l| l.starts_with("final posterior:"))
        .map(str::to_string)
}

/// `gdgr feed` of `trace` on `host`'s prefix as task `task`, at `rate` observations/s.
fn feed(host: &Host, task: u64, trace: &Path, rate: &str, timeout: &str) -> Result<(bool, String)> {
    let out = host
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
        .output()?;
    Ok(gdgr_tests::success_and_text(&out))
}

fn recognizer(host: &Host) -> Result<ChildGuard> {
    let policy = repo_root().join("policies/four_rooms");
    let state = host.dir.join("state");
    let rec = host.spawn(
        "gdgr-recognizer",
        &[
            "--log",
            "error",
            "--prefix",
            &host.prefix,
            "--state",
            state.to_str().unwrap(),
            "--policy",
            policy.to_str().unwrap(),
        ],
    )?;
    rec.expect_line("ready", T)
        .context("recognizer did not start")?;
    Ok(rec)
}

/// SIGTERM to a recognizer, then its `bye` counters.
fn recognizer_bye(rec: ChildGuard) -> Result<std::collections::BTreeMap<String, u64>> {
    gdgr_tests::send_signal(rec.id(), libc::SIGTERM)?;
    let line = rec.expect_line("bye", T)?;
    parse_counts(&line)
}

/// The router's `shards:` lines, read until one contains `want` (all kept in `seen`).
fn until_report(router: &ChildGuard, seen: &mut Vec<String>, want: &str) -> Result<()> {
    if seen.iter().any(|l| l.contains(want)) {
        return Ok(());
    }
    let deadline = Instant::now() + T;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let line = router
            .next_line(left)
            .with_context(|| format!("waiting for a router line with {want:?}; seen: {seen:#?}"))?;
        let hit = line.contains(want);
        seen.push(line);
        if hit {
            return Ok(());
        }
    }
}

#[test]
fn a_killed_shards_tasks_are_taken_over_or_reported_and_none_is_lost() -> Result<()> {
    let root = tempfile::tempdir()?;
    let h = Host::new(root.path(), "H", None)?;
    let s0 = Host::new(root.path(), "S0", None)?;
    let s1 = Host::new(root.path(), "S1", None)?;
    let port = 20_000 + (std::process::id() + 11) % 20_000;
    let addr = format!("tcp/127.0.0.1:{port}");
    let key = format!("gdgr-test/{}", h.prefix);

    let trace = root.path().join("trace.csv");
    gdgr_tests::demo_trace(&trace)?;

    // H: the store owner and the routing gateway
    let policy = repo_root().join("policies/four_rooms");
    let h_state = h.dir.join("state");
    let _adapter = h.spawn(
        "gdgr-adapter",
        &[
            "--log",
            "error",
            "--prefix",
            &h.prefix,
            "--state",
            h_state.to_str().unwrap(),
            "--policy",
            policy.to_str().unwrap(),
        ],
    )?;
    let router = h.gateway("shard-router", ("--listen", &addr), &key)?;
    let rec0 = recognizer(&s0)?;
    let mut rec1 = recognizer(&s1)?;
    let gw0 = s0.gateway("shard-0", ("--connect", &addr), &key)?;
    let gw1 = s1.gateway("shard-1", ("--connect", &addr), &key)?;
    let mut seen = Vec::new();
    until_report(&router, &mut seen, "shard 0/2 alive")?;
    until_report(&router, &mut seen, "shard 1/2 alive")?;

    // the answer of an undisturbed run, on S0 alone
    let (ok, local) = feed(&s0, 99, &trace, "100000", "20")?;
    ensure!(ok, "local feed on S0: {local}");
    let reference = final_line(&local).context("no final posterior locally")?;

    // task ids by the shard that owns them (the router's rule)
    let routing = gdgr_gateway::shard::Routing::new(2, 1);
    let of = |shard: u32, from: u64| -> Vec<u64> {
        (from..)
            .filter(|&t| routing.owner(t) == shard)
            .take(2)
            .collect()
    };

    // 1. tasks split by id over both shards
    let (hr, tr) = (&h, trace.as_path());
    let phase1 = [of(0, 200), of(1, 200)].concat();
    let outs: Vec<(bool, String)> = std::thread::scope(|sc| {
        let hs: Vec<_> = phase1
            .iter()
            .map(|&t| sc.spawn(move || feed(hr, t, tr, "100000", "20")))
            .collect();
        hs.into_iter()
            .map(|j| j.join().unwrap())
            .collect::<Result<_>>()
    })?;
    for (t, (ok, out)) in phase1.iter().zip(&outs) {
        ensure!(*ok, "task {t} through the router: {out}");
        assert_eq!(
            final_line(out).as_deref(),
            Some(reference.as_str()),
            "task {t}"
        );
    }
    // S1 served its two (and their outcomes were acknowledged through both gateways)
    // outcomes are acknowledged within milliseconds of the final posterior
    std::thread::sleep(Duration::from_secs(2));
    let b1 = recognizer_bye(rec1)?;
    assert_eq!(
        (
            b1["accepted"],
            b1["finished"],
            b1["outcomes_acked"],
            b1["outcomes_queued"]
        ),
        (2, 2, 2, 0),
        "shard 1 served two of {phase1:?}: {b1:?}"
    );
    rec1 = recognizer(&s1)?;

    // 2. S1's processes SIGKILLed mid-run: its tasks are taken over by S0
    let phase2 = [of(0, 300), of(1, 300)].concat();
    let outs: Vec<(bool, String)> = std::thread::scope(|sc| -> Result<Vec<(bool, String)>> {
        let hs: Vec<_> = phase2
            .iter()
            .map(|&t| sc.spawn(move || feed(hr, t, tr, "40", "20")))
            .collect();
        std::thread::sleep(Duration::from_millis(1500)); // about 60 of 172 observations
        rec1.kill()?;
        gw1.kill()?;
        hs.into_iter().map(|j| j.join().unwrap()).collect()
    })?;
    for (t, (ok, out)) in phase2.iter().zip(&outs) {
        ensure!(*ok, "task {t} with shard 1 killed mid-run: {out}");
        assert_eq!(
            final_line(out).as_deref(),
            Some(reference.as_str()),
            "task {t}: the whole trace was scored"
        );
    }
    until_report(&router, &mut seen, "shard 1/2 lost")?;
    for t in &phase2[2..] {
        until_report(
            &router,
            &mut seen,
            &format!("task {t} taken over by shard 0 from lost shard 1"),
        )?;
    }
    // S0 scored its own, the taken-over and the local task, every outcome acknowledged
    std::thread::sleep(Duration::from_secs(2));
    let b0 = recognizer_bye(rec0)?;
    assert_eq!(
        (
            b0["accepted"],
            b0["finished"],
            b0["outcomes_acked"],
            b0["outcomes_queued"]
        ),
        (7, 7, 7, 0),
        "shard 0: task 99, two of {phase1:?}, all of {phase2:?}: {b0:?}"
    );
    let rec0 = recognizer(&s0)?;

    // 3. the last shard killed mid-task: its task is reported lost, a new one refused
    let (lost, refused_task) = (of(0, 400)[0], 401);
    let (_, lost_out) = std::thread::scope(|sc| -> Result<(bool, String)> {
        let j = sc.spawn(|| feed(&h, lost, &trace, "40", "4"));
        std::thread::sleep(Duration::from_millis(1500));
        rec0.kill()?;
        gw0.kill()?;
        j.join().unwrap()
    })?;
    assert!(
        final_line(&lost_out).is_none() && lost_out.contains("no final posterior"),
        "{lost_out}"
    );
    until_report(&router, &mut seen, "shard 0/2 lost")?;
    until_report(
        &router,
        &mut seen,
        &format!("task {lost} lost with shard 0: no recognizer shard is alive"),
    )?;
    let (ok, refused) = feed(&h, refused_task, &trace, "100000", "3")?;
    assert!(
        !ok && refused.contains("no recognizer answered"),
        "{refused}"
    );
    until_report(
        &router,
        &mut seen,
        &format!(
            "task {refused_task} refused: no recognizer shard is alive (shard {} owns it)",
            routing.owner(refused_task)
        ),
    )?;

    // every task: completed (above) or named lost; the outcomes of all 8 completed routed tasks
    // were acknowledged by the store owner through the router
    let r = bye(&router)?;
    assert_eq!(
        (r["settled"], r["taken_over"], r["lost"]),
        (8, 2, 2),
        "router: {r:?}; reports: {seen:#?}"
    );
    assert_eq!(r["refused"], 0, "{r:?}");
    Ok(())
}
