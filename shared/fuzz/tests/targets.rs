//! CI's short fuzz run: every target for a few thousand cases, 0 panics; the harness proven to
//! catch and save a panic.

use std::time::Duration;

use gdgr_fuzz::driver::{HANG_AFTER, replay};
use gdgr_fuzz::mutate::InputKind;
use gdgr_fuzz::{RunConfig, Target, run_target, targets};

/// Cases per target in CI (the policy target loads burn modules per case: fewer).
fn ci_cases(t: &Target) -> u64 {
    let base = std::env::var("GDGR_FUZZ_CI_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    match t.name {
        "policy" => (base / 100).max(50),
        "zoo" => (base / 4).max(100),
        _ => base,
    }
}

#[test]
fn every_target_survives_a_short_run() {
    let out = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for t in targets() {
        let cfg = RunConfig {
            cases: ci_cases(&t),
            seed: 20261217,
            out: out.path().to_path_buf(),
            hang_after: Some(HANG_AFTER),
        };
        let r = run_target(&t, &cfg, &mut |_| {}).unwrap();
        eprintln!(
            "{:<28} {:>8} cases {:>10.0} cases/s  panics {}  slowest {:?}",
            t.name,
            r.cases,
            r.cases_per_sec(),
            r.panics,
            r.slowest
        );
        assert_eq!(r.cases, cfg.cases);
        for f in &r.findings {
            failures.push(format!(
                "{} case {}: {} (input {})",
                f.target,
                f.case,
                f.message,
                f.path.display()
            ));
        }
    }
    assert!(failures.is_empty(), "panics:\n{}", failures.join("\n"));
}

fn boom(input: &[u8]) {
    if input.len() > 3 && input[1] == b'o' {
        panic!("boom on {} bytes", input.len());
    }
}

#[test]
fn a_panicking_target_is_caught_and_its_input_saved() {
    let t = Target {
        name: "test-boom",
        about: "panics on inputs whose second byte is 'o'",
        kind: InputKind::Text,
        seeds: || Ok(vec![b"boom".to_vec(), b"calm".to_vec()]),
        harness: gdgr_fuzz::harness!(boom),
    };
    let out = tempfile::tempdir().unwrap();
    let cfg = RunConfig {
        cases: 2000,
        seed: 1,
        out: out.path().to_path_buf(),
        hang_after: Some(Duration::from_secs(5)),
    };
    let r = run_target(&t, &cfg, &mut |_| {}).unwrap();
    assert_eq!(r.cases, 2000, "the run goes on after a panic");
    assert!(r.panics > 0, "no panic caught");
    assert_eq!(r.findings.len(), gdgr_fuzz::driver::MAX_SAVED);
    for f in &r.findings {
        assert_eq!(f.target, "test-boom");
        assert!(f.message.starts_with("boom on"), "{}", f.message);
        assert!(f.path.starts_with(out.path()));
        let saved = std::fs::read(&f.path).unwrap();
        assert_eq!(saved[1], b'o');
        assert_eq!(replay(&t, &saved).as_deref(), Some(f.message.as_str()));
    }
    // The same seed finds the same cases.
    let again = run_target(&t, &cfg, &mut |_| {}).unwrap();
    let cases = |r: &gdgr_fuzz::Report| r.findings.iter().map(|f| f.case).collect::<Vec<_>>();
    assert_eq!(cases(&r), cases(&again));
    assert_eq!(r.panics, again.panics);
    // A calm input does not panic, and the hook is restored after the runs.
    assert_eq!(replay(&t, b"calm"), None);
}

#[test]
fn target_names_are_unique_and_found() {
    let all = targets();
    let mut names: Vec<&str> = all.iter().map(|t| t.name).collect();
    let n = names.len();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), n, "duplicate target names");
    for name in names {
        assert!(gdgr_fuzz::find(name).is_some());
        let t = gdgr_fuzz::find(name).unwrap();
        assert!((t.seeds)().is_ok_and(|s| !s.is_empty()), "{name}: no seeds");
    }
    assert!(gdgr_fuzz::find("no-such-target").is_none());
}

/// Inputs that made a target panic, saved by `gdgr fuzz` (`tests/findings/<target>-case<N>.bin`,
/// seed 1): each must now run through its target without a panic.
#[test]
fn saved_findings_no_longer_panic() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/findings");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let target = name.split("-case").next().unwrap();
        let t = gdgr_fuzz::find(target).unwrap_or_else(|| panic!("{name}: no target {target}"));
        let input = std::fs::read(&path).unwrap();
        assert_eq!(replay(&t, &input), None, "{name} still panics");
        n += 1;
    }
    // policy-case640957/855473: policy.json's log_std_min 20/220 above log_std_max 2 panicked in
    // f32::clamp at the first action (10M cases of `gdgr fuzz --target policy`, 17 panics)
    assert!(n >= 2, "{n} findings in {}", dir.display());
}
