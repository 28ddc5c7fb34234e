//! The `gdgr-supervisor` binary's refusals, without starting anything (the full behaviour with
//! real children is tested in tests/supervisor.rs). Also makes `cargo test --workspace` build
//! the binary for those tests.

use std::process::Command;

fn sup() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gdgr-supervisor"))
}

#[test]
fn bad_configuration_and_missing_binaries_are_bad_input() {
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-sup-cli-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[restart]\nbackoff_multiplier = 0.5\n").unwrap();
    let out = sup().arg("--config").arg(&cfg).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("restart.backoff_multiplier"), "{err}");

    // The default children are looked for in an empty bin dir: every missing one is named.
    let out = sup()
        .args(["--bin-dir"])
        .arg(dir)
        .args([
            "--config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/default.toml"),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for b in [
        "gdgr-adapter",
        "gdgr-learner",
        "gdgr-simulator",
        "gdgr-recognizer",
    ] {
        assert!(err.contains(b), "{b} not named: {err}");
    }

    let out = sup()
        .args(["--prefix", "a/b", "--dry-run"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn dry_run_prints_the_plan() {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/default.toml");
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-sup-dry-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    for b in [
        "gdgr-adapter",
        "gdgr-learner",
        "gdgr-simulator",
        "gdgr-recognizer",
    ] {
        std::fs::write(dir.join(b), "").unwrap();
    }
    let out = sup()
        .args(["--config", cfg, "--prefix", "dry", "--bin-dir"])
        .arg(dir)
        .arg("--dry-run")
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let kinds: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(' ').next().unwrap())
        .collect();
    assert_eq!(
        kinds,
        [
            "adapter-0",
            "learner-0",
            "simulator-0",
            "simulator-1",
            "recognizer-0"
        ]
    );
    assert!(text.starts_with("prefix dry state gdgr-state log gdgr-state/logs/supervisor.log"));
}
