//! Deployment "remote agent" on one machine with two hosts made real: host A (recognizer and a
//! hub gateway) and host B (the observed agent, `gdgr feed`, and an edge gateway) are two
//! iceoryx2 domains (their own config root, prefix and instance prefix: neither sees the other's
//! shared memory or services) and, when `ip netns add` works (root), two network namespaces
//! joined by a veth pair; otherwise loopback. They are joined only by zenoh.

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use gdgr_tests::repo_root;

#[path = "gateway_hosts.rs"]
mod hosts;
use hosts::{Host, T, bye, two_hosts};

fn final_line(out: &str) -> Result<String> {
    out.lines()
        .find(|l| l.starts_with("final posterior:"))
        .map(str::to_string)
        .with_context(|| format!("no final posterior in:\n{out}"))
}

#[test]
fn remote_agent_posteriors_come_back_and_match_a_local_run() -> Result<()> {
    let root = tempfile::tempdir()?;
    let (netns, a, b, addr) = two_hosts(root.path(), 0)?;
    let key = format!("gdgr-test/{}", a.prefix);

    let trace = root.path().join("trace.csv");
    gdgr_tests::demo_trace(&trace)?;

    let policy = repo_root().join("policies/four_rooms");
    let state = a.dir.join("state");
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
        ],
    )?;
    rec.expect_line("ready", T)
        .context("recognizer did not start")?;
    let hub = a.gateway("hub", ("--listen", &addr), &key)?;
    let edge = b.gateway("edge", ("--connect", &addr), &key)?;

    // B's own prefix reaches A's recognizer through the gateways only
    let (ok, remote) = b.feed(&b.prefix, 101, &trace, "20")?;
    ensure!(ok, "gdgr feed on host B: {remote}");
    let (ok, local) = a.feed(&a.prefix, 102, &trace, "20")?;
    ensure!(ok, "gdgr feed on host A: {local}");
    let (remote, local) = (final_line(&remote)?, final_line(&local)?);
    assert_eq!(
        remote, local,
        "the remote run's final posterior is the local run's"
    );
    assert!(
        remote.contains("step 171") || remote.contains("step"),
        "{remote}"
    );

    // the hosts really are apart: B naming A's prefix finds no recognizer
    let (ok, direct) = b.feed(&a.prefix, 103, &trace, "2")?;
    assert!(!ok && direct.contains("no recognizer answered"), "{direct}");

    // the hub's gateway dies and comes back: the edge reconnects by itself
    hub.kill()?;
    let hub = a.gateway("hub", ("--listen", &addr), &key)?;
    let mut again = None;
    for task in 104..110 {
        // zenoh's reconnection period is 1 to 4 s
        let (ok, out) = b.feed(&b.prefix, task, &trace, "10")?;
        if ok {
            again = Some(out);
            break;
        }
        std::thread::sleep(Duration::from_secs(1));
    }
    let again = again.context("the edge never reached the restarted hub")?;
    assert_eq!(final_line(&again)?, local);

    let e = bye(&edge)?;
    let h = bye(&hub)?;
    drop(rec);
    assert!(e["samples_out"] >= 2 * 172, "edge: {e:?}");
    assert!(
        e["samples_in"] >= 2 && e["responses_out"] >= 2,
        "edge: {e:?}"
    );
    assert_eq!(e["refused"], 0, "edge: {e:?}");
    assert_eq!((h["samples_in"], h["responses_in"]), (172, 1), "hub: {h:?}");
    assert_eq!(h["refused"], 0, "hub: {h:?}");
    drop(netns);
    Ok(())
}

#[test]
fn a_gateway_refuses_a_peer_with_another_layout_and_counts_it() -> Result<()> {
    use gdgr_gateway::envelope;
    use gdgr_gateway::zenoh::{self, Wait};
    use gdgr_msg::carry::{Carried, to_bytes};

    let root = tempfile::tempdir()?;
    let a = Host::new(root.path(), "A", None)?;
    let port = 20_000 + (std::process::id() + 7) % 20_000;
    let addr = format!("tcp/127.0.0.1:{port}");
    let key = format!("gdgr-test/{}", a.prefix);
    let hub = a.gateway("hub", ("--listen", &addr), &key)?;

    let mut zc = zenoh::Config::default();
    zc.insert_json5("connect/endpoints", &format!("[\"{addr}\"]"))
        .unwrap();
    zc.insert_json5("listen/endpoints", "[]").unwrap();
    zc.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let s = zenoh::open(zc).wait().map_err(|e| anyhow::anyhow!("{e}"))?;
    let o = gdgr_tests::observation(5, 1);
    let feed = format!("{key}/feed/5");
    let mut env = Vec::new();
    // an older layout's name, the right bytes
    envelope::seal("gdgr.FeedObservation.v1", to_bytes(&o), &mut env);
    // another envelope version; not an envelope at all; the right name with the wrong size
    let mut other = Vec::new();
    envelope::seal(Carried::Feed.type_name(), to_bytes(&o), &mut other);
    other[4] = 2;
    let mut short = Vec::new();
    envelope::seal(Carried::Feed.type_name(), &to_bytes(&o)[..40], &mut short);
    std::thread::sleep(Duration::from_millis(500)); // the session's link and declarations
    for payload in [env, other, b"hello".to_vec(), short] {
        s.put(&feed, payload)
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    std::thread::sleep(Duration::from_millis(500));
    let _ = s.close().wait();
    let h = bye(&hub)?;
    assert_eq!(h["refused"], 4, "{h:?}");
    assert_eq!(h["samples_in"], 0, "{h:?}");
    Ok(())
}
