//! Deployment "remote rollouts": the learner on host A, its simulator workers on host B (two
//! iceoryx2 domains, and network namespaces when `ip netns add` works), joined only by two
//! `gdgr-gateway`s: transitions B -> A, weights A -> B (`config/gateway.toml`, roles
//! `rollout-hub` and `rollout-edge`). Training must reach the floor of the local
//! multi-process test (`distributed_training.rs`) with the same settings, and lose nothing.
//! The run folder is shared by the hosts' processes (one filesystem); on two machines the
//! simulators need a copy of the learner's `run.json`.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use gdgr_tests::{ChildGuard, parse_counts, repo_root};

#[path = "gateway_hosts.rs"]
mod hosts;
use hosts::{T, bye, two_hosts};

const LEARNER: &str = env!("CARGO_BIN_EXE_test-learner");
const SIMULATOR: &str = env!("CARGO_BIN_EXE_test-simulator");
/// As in distributed_training.rs (the inline learning test's floor).
const FLOOR: f32 = 0.7;

#[test]
fn remote_rollouts_train_through_the_gateways() -> Result<()> {
    let root = tempfile::tempdir()?;
    let (netns, a, b, addr) = two_hosts(root.path(), 31)?;
    let key = format!("gdgr-test/{}", a.prefix);
    let run = root.path().join("run");
    let mut sets: Vec<String> = gdgr_learn::config::LEARNING_TEST_OVERRIDES
        .iter()
        .map(|s| s.to_string())
        .collect();
    sets.extend(["eval_every=1000".into(), "checkpoint_every=1000".into()]);

    let hub = a.gateway("rollout-hub", ("--listen", &addr), &key)?;
    let edge = b.gateway("rollout-edge", ("--connect", &addr), &key)?;
    let mut args: Vec<String> = vec![
        "--prefix".into(),
        a.prefix.clone(),
        "--run".into(),
        run.display().to_string(),
        "--map".into(),
        "empty".into(),
        "--preset".into(),
        "fast".into(),
        "--learner-config".into(),
        repo_root()
            .join("config/learner.toml")
            .display()
            .to_string(),
        "--seed".into(),
        "1".into(),
        "--updates".into(),
        "3000".into(),
    ];
    for s in &sets {
        args.extend(["--set".into(), s.clone()]);
    }
    let t0 = Instant::now();
    let learner = ChildGuard::spawn_cmd(a.command(LEARNER.as_ref()).args(&args), LEARNER.as_ref())?;
    learner
        .expect_line("ready", Duration::from_secs(60))
        .context("learner did not start")?;
    let mut sims = Vec::new();
    for i in 0..2u32 {
        let sim = ChildGuard::spawn_cmd(
            b.command(SIMULATOR.as_ref()).args([
                "--prefix",
                &b.prefix,
                "--run",
                &run.display().to_string(),
                "--instance",
                &i.to_string(),
                "--max-steps-per-sec",
                "6000",
            ]),
            SIMULATOR.as_ref(),
        )?;
        sim.expect_line("ready", Duration::from_secs(60))
            .context("simulator did not start")?;
        sims.push(sim);
    }
    let done = learner
        .expect_line("done", Duration::from_secs(400))
        .context("learner did not finish 3000 updates")?;
    let status = learner.wait_exit(T)?;
    ensure!(status.success(), "learner exited with {status}");
    let counts = parse_counts(&done)?;
    let text = std::fs::read_to_string(run.join("curve.csv"))?;
    let after: f32 = text
        .lines()
        .last()
        .and_then(|l| l.split(',').nth(3))
        .context("curve.csv has no evaluation")?
        .parse()?;
    drop(sims);
    let (e, h) = (bye(&edge)?, bye(&hub)?);
    eprintln!(
        "{done}; success after {after:.3}; {:.1} s; edge {e:?}; hub {h:?}",
        t0.elapsed().as_secs_f64()
    );
    ensure!(counts["updates"] == 3000, "{done}");
    ensure!(counts["dropped"] == 0, "transitions dropped: {done}");
    ensure!(after >= FLOOR, "success {after:.3} below the floor {FLOOR}");
    ensure!(
        e["samples_out"] > 0 && h["samples_in"] == e["samples_out"],
        "every chunk crossed: edge {e:?}, hub {h:?}"
    );
    ensure!(
        h["samples_out"] > 0 && e["samples_in"] > 0,
        "weights crossed: edge {e:?}, hub {h:?}"
    );
    ensure!(e["refused"] + h["refused"] == 0, "edge {e:?}, hub {h:?}");
    drop(netns);
    Ok(())
}
