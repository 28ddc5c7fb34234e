//! zenoh's own user/password authentication and access control on a hub gateway
//! (`deploy/README.md`, "Security"): a peer without the configured credentials, or with
//! credentials the access control does not allow to put, cannot publish into a feed; the
//! allowed edge can (so the test can fail).

use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use gdgr_gateway::envelope;
use gdgr_gateway::zenoh::{self, Wait};
use gdgr_msg::carry::{Carried, to_bytes};
use gdgr_msg::{Endpoints, ServiceNames, create_node};
use gdgr_tests::{ChildGuard, parse_counts, release_bin, repo_root, unique_prefix};

const T: Duration = Duration::from_secs(30);

fn peer(addr: &str, user: Option<(&str, &str)>) -> Result<Option<zenoh::Session>> {
    let mut zc = zenoh::Config::default();
    let set = |zc: &mut zenoh::Config, k: &str, v: &str| {
        zc.insert_json5(k, v)
            .map_err(|e| anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut zc, "mode", "\"peer\"")?;
    set(&mut zc, "connect/endpoints", &format!("[\"{addr}\"]"))?;
    set(&mut zc, "listen/endpoints", "[]")?;
    set(&mut zc, "scouting/multicast/enabled", "false")?;
    // fail fast instead of retrying forever: a refused peer has no session
    set(&mut zc, "connect/exit_on_failure", "true")?;
    set(&mut zc, "connect/timeout_ms", "3000")?;
    if let Some((u, p)) = user {
        set(&mut zc, "transport/auth/usrpwd/user", &format!("{u:?}"))?;
        set(&mut zc, "transport/auth/usrpwd/password", &format!("{p:?}"))?;
    }
    Ok(zenoh::open(zc).wait().ok())
}

#[test]
fn a_peer_without_the_credentials_cannot_publish_into_a_feed() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let prefix = unique_prefix("gwsec");
    let key = format!("gdgr-test/{prefix}");
    let port = 20_000 + (std::process::id() + 13) % 20_000;
    let addr = format!("tcp/127.0.0.1:{port}");
    let creds = dir.path().join("credentials.txt");
    std::fs::write(&creds, "edge:edge-secret\nwatcher:watcher-secret\n")?;
    let zconf = dir.path().join("hub.json5");
    std::fs::write(
        &zconf,
        format!(
            r#"{{
  transport: {{ auth: {{ usrpwd: {{ user: "hub", password: "hub-secret", dictionary_file: {creds:?} }} }} }},
  access_control: {{
    enabled: true,
    default_permission: "deny",
    rules: [
      {{ id: "edge-feeds", messages: ["put", "declare_subscriber", "query", "reply", "declare_queryable"],
         flows: ["ingress", "egress"], permission: "allow", key_exprs: ["{key}/**"] }},
    ],
    subjects: [ {{ id: "edges", usernames: ["edge"] }} ],
    policies: [ {{ rules: ["edge-feeds"], subjects: ["edges"] }} ],
  }},
}}"#
        ),
    )?;
    let config = repo_root().join("config/gateway.toml");
    let hub = ChildGuard::spawn_in(
        dir.path(),
        release_bin("gdgr-gateway")?,
        &[
            "--log",
            "warn",
            "--prefix",
            &prefix,
            "--role",
            "hub",
            "--gateway-config",
            config.to_str().unwrap(),
            "--listen",
            &addr,
            "--key-prefix",
            &key,
            "--zenoh-config",
            zconf.to_str().unwrap(),
        ],
    )?;
    hub.expect_line("ready", T).context("hub gateway")?;

    // this test process plays the recognizer: it subscribes to the hub's feed
    gdgr_msg::set_iceoryx_log_level(gdgr_msg::iceoryx2::prelude::LogLevel::Error);
    let node = create_node(&format!("gwsec-{}", std::process::id()))?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let feed = ep.feed_receiver(9)?;

    let mut env = Vec::new();
    let put = |s: &zenoh::Session, step: u64, env: &mut Vec<u8>| -> Result<()> {
        let o = gdgr_tests::observation(9, step);
        envelope::seal(Carried::Feed.type_name(), to_bytes(&o), env);
        s.put(format!("{key}/feed/9"), env.clone())
            .wait()
            .map_err(|e| anyhow!("put: {e}"))
    };
    let received = |step: u64| -> Result<bool> {
        let deadline = std::time::Instant::now() + Duration::from_secs(2);
        while std::time::Instant::now() < deadline {
            if let Some(s) = feed.recv_timeout(Duration::from_millis(100))? {
                return Ok(s.payload().step == step);
            }
        }
        Ok(false)
    };

    // no credentials: the hub refuses the link, so there is no session or it reaches nobody
    if let Some(s) = peer(&addr, None)? {
        put(&s, 1, &mut env)?;
        let _ = s.close().wait();
    }
    assert!(
        !received(1)?,
        "a peer without credentials published into the feed"
    );
    // a wrong password
    if let Some(s) = peer(&addr, Some(("edge", "guess")))? {
        put(&s, 2, &mut env)?;
        let _ = s.close().wait();
    }
    assert!(
        !received(2)?,
        "a peer with a wrong password published into the feed"
    );
    // authenticated, but the access control lets only `edge` put
    if let Some(s) = peer(&addr, Some(("watcher", "watcher-secret")))? {
        std::thread::sleep(Duration::from_millis(300));
        put(&s, 3, &mut env)?;
        std::thread::sleep(Duration::from_millis(300));
        let _ = s.close().wait();
    }
    assert!(
        !received(3)?,
        "a peer the access control denies published into the feed"
    );
    // the configured edge can
    let s = peer(&addr, Some(("edge", "edge-secret")))?.context("the edge's session")?;
    std::thread::sleep(Duration::from_millis(300));
    let mut ok = false;
    for step in 4..20 {
        put(&s, step, &mut env)?;
        if received(step)? {
            ok = true;
            break;
        }
    }
    let _ = s.close().wait();
    assert!(
        ok,
        "the authenticated, allowed edge could not publish into the feed"
    );

    gdgr_tests::send_signal(hub.id(), libc::SIGTERM)?;
    let counts = parse_counts(&hub.expect_line("bye", T)?)?;
    assert!(counts["samples_in"] >= 1, "{counts:?}");
    Ok(())
}
