//! `gdgr fuzz`: a short run exits 0 with its figures; a bad target is bad input (exit 2).

use std::process::Command;

fn gdgr(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(args)
        .output()
        .expect("gdgr runs")
}

#[test]
fn a_short_run_reports_cases_and_no_panic() {
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap();
    let o = gdgr(&["fuzz", "--target", "goals", "--cases", "3000", "--out", dir]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("goals") && stdout.contains("3000"),
        "{stdout}"
    );
    assert!(stdout.contains("3000 cases, seed 1: 0 panics"), "{stdout}");
    // Nothing saved when nothing panicked.
    assert_eq!(std::fs::read_dir(out.path()).unwrap().count(), 0);

    let input = out.path().join("calm.bin");
    std::fs::write(&input, "1,1;2,2").unwrap();
    let o = gdgr(&[
        "fuzz",
        "--target",
        "goals",
        "--replay",
        input.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("no panic"));
}

#[test]
fn an_unknown_target_is_bad_input_naming_the_known_ones() {
    let o = gdgr(&["fuzz", "--target", "nope", "--cases", "1"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("nope") && e.contains("wire-feed-observation"),
        "{e}"
    );
    let o = gdgr(&["fuzz", "--list"]);
    assert!(o.status.success());
    let list = String::from_utf8_lossy(&o.stdout);
    for t in [
        "trajectory",
        "goals",
        "maze",
        "tasks",
        "policy",
        "zoo",
        "wire-demo-request",
    ] {
        assert!(
            list.lines().any(|l| l.starts_with(t)),
            "{t} not listed:\n{list}"
        );
    }
}
