//! Bad input as a user gives it, through the `gdgr` binary: every file error names the file,
//! line, column and reason; values out of range, unknown keys, duplicate goals and unreadable
//! paths are refused (exit 2) with their cause; values starting with '-' are values; a closed
//! stdout ends a command quietly (exit 141); implausible observation rows are counted and too
//! many of them refuse the answer; `gdgr adapt` exits 3 when a goal is refused.

use std::path::Path;
use std::process::{Command, Output};

const POLICY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../policies/four_rooms");

fn gdgr(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(args)
        .current_dir(dir)
        .env_remove("GDGR_LOG")
        .output()
        .expect("gdgr runs")
}

fn tmp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("gdgr-input-{name}-"))
        .tempdir()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args` in `dir`, expects exit `code` and returns stderr.
fn fails(dir: &Path, args: &[&str], code: i32) -> String {
    let o = gdgr(dir, args);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(code),
        "{args:?}: {}{err}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    err
}

/// A trace in the top-left room of four_rooms, from cell 1x1 towards cell 4x4 (world (-1, 1)):
/// `good` plausible rows, then the extra rows given.
fn trace(dir: &Path, name: &str, good: usize, extra: &[&str]) -> String {
    let mut csv = String::from("x,y,vx,vy\n");
    for i in 0..good {
        let s = i as f32 / good as f32;
        csv += &format!("{},{},1.0,-1.0\n", -4.0 + 2.5 * s, 4.0 - 2.5 * s);
    }
    for row in extra {
        csv += row;
        csv += "\n";
    }
    std::fs::write(dir.join(name), csv).unwrap();
    name.to_string()
}

fn recognize(file: &str, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "recognize",
        "--model",
        "none",
        "--goal-cells",
        "4x4,7x3",
        "--observations",
        file,
    ]
    .map(String::from)
    .to_vec();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_config_path_that_does_not_exist_is_an_error_with_the_os_error() {
    let dir = tmp("noconfig");
    let d = dir.path();
    let err = fails(
        d,
        &[
            "train",
            "--inline",
            "--updates",
            "1",
            "--config",
            "/nonexistent.toml",
        ],
        2,
    );
    assert!(
        err.contains("/nonexistent.toml") && err.contains("No such file or directory"),
        "{err}"
    );
    assert!(!d.join("runs").exists(), "nothing trained");
    let t = trace(d, "t.csv", 20, &[]);
    let err = fails(
        d,
        &strs(&recognize(&t, &["--config", "/nonexistent.toml"])),
        2,
    );
    assert!(
        err.contains("/nonexistent.toml") && err.contains("os error 2"),
        "{err}"
    );
    let err = fails(d, &["run", "--tasks", "missing.toml"], 2);
    assert!(
        err.contains("missing.toml") && err.contains("os error 2"),
        "{err}"
    );
}

#[test]
fn learner_config_errors_name_file_line_column_and_range() {
    let dir = tmp("learner");
    let d = dir.path();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/learner.toml");
    let text = std::fs::read_to_string(repo).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("gamma = 0.995"))
        .unwrap()
        + 1;
    std::fs::write(
        d.join("l.toml"),
        text.replace("gamma = 0.995", "gamma = 2.0"),
    )
    .unwrap();
    let args = [
        "train",
        "--inline",
        "--updates",
        "1",
        "--preset",
        "fast",
        "--config",
        "l.toml",
    ];
    let err = fails(d, &args, 2);
    assert!(
        err.contains(&format!(
            "l.toml: line {line}, column 1: gamma = 2: must be in (0, 1)"
        )),
        "{err}"
    );
    std::fs::write(
        d.join("l.toml"),
        text.replace("gamma = 0.995", "gama = 0.995"),
    )
    .unwrap();
    let err = fails(d, &args, 2);
    assert!(
        err.contains(&format!(
            "l.toml: line {line}, column 1: unknown key `gama`: did you mean `gamma`?"
        )),
        "{err}"
    );
    let err = fails(
        d,
        &["train", "--inline", "--updates", "1", "--set", "tau=0"],
        2,
    );
    assert!(err.contains("tau = 0: must be in (0, 1]"), "{err}");
    let err = fails(
        d,
        &[
            "train",
            "--inline",
            "--updates",
            "1",
            "--set",
            "learning_rate=nan",
        ],
        2,
    );
    assert!(err.contains("learning_rate = NaN"), "{err}");
}

#[test]
fn a_bad_tasks_file_says_where_and_why() {
    let dir = tmp("tasks");
    let d = dir.path();
    let head =
        "map = \"four_rooms\"\n[random]\ncount = 0\n[[task]]\nname = \"F\"\nstart = \"1x1\"\n";
    std::fs::write(
        d.join("syntax.toml"),
        format!("{head}goals = \"4x4,7x3\ntrue_goal = 0\n"),
    )
    .unwrap();
    let err = fails(d, &["run", "--tasks", "syntax.toml"], 2);
    assert!(err.contains("syntax.toml: line 7, column "), "{err}");
    std::fs::write(
        d.join("dup.toml"),
        format!("{head}goals = \"4x4,7x3,4x4\"\ntrue_goal = 0\n"),
    )
    .unwrap();
    let err = fails(d, &["run", "--tasks", "dup.toml"], 2);
    assert!(
        err.contains(
            "dup.toml: line 7, column 1: task 1 (\"F\"): goals: goal 3 (-1.00,1.00) repeats goal 1"
        ),
        "{err}"
    );
    std::fs::write(
        d.join("one.toml"),
        format!("{head}goals = \"4x4\"\ntrue_goal = 0\n"),
    )
    .unwrap();
    let err = fails(d, &["run", "--tasks", "one.toml"], 2);
    assert!(
        err.contains("one.toml: line 7, column 1:") && err.contains("needs 2 to 32"),
        "{err}"
    );
    std::fs::write(
        d.join("noise.toml"),
        format!("{head}goals = \"4x4,7x3\"\ntrue_goal = 0\n[agent]\nnoise = -1\n"),
    )
    .unwrap();
    let err = fails(d, &["run", "--tasks", "noise.toml"], 2);
    assert!(
        err.contains("noise.toml: line 10, column 1: agent.noise = -1: must be in [0, 10]"),
        "{err}"
    );
}

#[test]
fn unknown_log_levels_are_refused() {
    let dir = tmp("log");
    let err = fails(dir.path(), &["--log", "verbose!!", "zoo", "list"], 2);
    assert!(err.contains("\"verbose!!\" is not a log level"), "{err}");
}

#[test]
fn values_starting_with_a_hyphen_are_values_then_validated() {
    let dir = tmp("hyphen");
    let d = dir.path();
    let t = trace(d, "t.csv", 20, &[]);
    // a negative coordinate is a value (it parses and is then checked against the map)
    let o = gdgr(
        d,
        &[
            "recognize",
            "--model",
            "none",
            "--goals",
            "-1,1;2,2",
            "--observations",
            &t,
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = fails(
        d,
        &[
            "recognize",
            "--model",
            "none",
            "--goal-cells",
            "-1x1,4x4",
            "--observations",
            &t,
        ],
        2,
    );
    assert!(
        err.contains("--goal-cells") && err.contains("outside"),
        "{err}"
    );
    let err = fails(
        d,
        &[
            "recognize",
            "--model",
            "expert",
            "--expert-noise",
            "-1",
            "--goal-cells",
            "4x4,7x3",
            "--observations",
            &t,
        ],
        2,
    );
    assert!(err.contains("--expert-noise -1: must be"), "{err}");
    let err = fails(d, &["sim", "demo", "--goal-cell", "-1x1"], 2);
    assert!(err.contains("outside"), "{err}");
    let err = fails(d, &["sim", "demo", "--noise", "-1"], 2);
    assert!(err.contains("--noise -1: must be"), "{err}");
}

#[test]
fn duplicate_goals_and_single_goals_are_refused_by_name() {
    let dir = tmp("dup");
    let d = dir.path();
    let t = trace(d, "t.csv", 20, &[]);
    let args = [
        "recognize",
        "--model",
        "none",
        "--goal-cells",
        "4x4,7x3,4x4",
        "--observations",
        &t,
    ];
    let err = fails(d, &args, 2);
    assert!(
        err.contains("--goal-cells \"4x4,7x3,4x4\": goal 3 (-1.00,1.00) repeats goal 1"),
        "{err}"
    );
    let err = fails(
        d,
        &[
            "recognize",
            "--model",
            "none",
            "--goals",
            "1,1;1,1",
            "--observations",
            &t,
        ],
        2,
    );
    assert!(err.contains("goal 2 (1.00,1.00) repeats goal 1"), "{err}");
    let err = fails(
        d,
        &[
            "recognize",
            "--model",
            "none",
            "--goal-cells",
            "4x4",
            "--observations",
            &t,
        ],
        2,
    );
    assert!(err.contains("needs 2 to 32"), "{err}");
    let err = fails(
        d,
        &[
            "feed",
            "--task",
            "1",
            "--goal-cells",
            "4x4,4x4",
            "--observations",
            &t,
            "--prefix",
            "input-dup-test",
        ],
        2,
    );
    assert!(err.contains("repeats goal 1"), "{err}");
    let err = fails(
        d,
        &[
            "adapt",
            "--goal-cells",
            "4x4,4x4",
            "--state",
            "st",
            "--policy",
            POLICY,
        ],
        2,
    );
    assert!(err.contains("repeats goal 1"), "{err}");
}

#[test]
fn a_closed_stdout_ends_the_command_quietly_with_141() {
    let dir = tmp("pipe");
    let d = dir.path();
    let t = trace(d, "t.csv", 20, &[]);
    // stdout is a pipe whose reader is closed before gdgr starts (deterministic; `| true` raced
    // gdgr's first write against the reader's exit and failed once in CI with exit 0)
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(recognize(&t, &[]))
        .stdout(writer)
        .current_dir(d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(141), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
}

#[test]
fn implausible_rows_are_counted_and_too_many_refuse_the_answer() {
    let dir = tmp("rows");
    let d = dir.path();
    // two rows inside the wall at (0, 4), one at 1e30 m/s
    let t = trace(
        d,
        "some.csv",
        20,
        &["0.0,4.0,0.0,0.0", "0.0,4.1,0.0,0.0", "-1.5,1.5,1e30,0.0"],
    );
    let o = gdgr(d, &strs(&recognize(&t, &["--json"])));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["skipped"], 3, "{v}");
    assert_eq!(v["skipped_by_reason"]["in_wall"], 2, "{v}");
    assert_eq!(v["skipped_by_reason"]["too_fast"], 1, "{v}");
    assert_eq!(v["observations"], 20, "{v}");
    let err = stderr(&o);
    assert!(
        err.contains("observation skipped") && err.contains("inside the wall cell"),
        "{err}"
    );
    let o = gdgr(d, &strs(&recognize(&t, &[])));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("20 observations (3 skipped: 2 inside a wall, 1 too fast"),
        "{out}"
    );
    // 3 usable rows, 8 in walls: refused, naming the threshold
    let walls = ["0.0,4.0,0.0,0.0"; 8];
    let t = trace(d, "most.csv", 3, &walls);
    let err = fails(d, &strs(&recognize(&t, &[])), 2);
    assert!(
        err.contains("8 of 11 rows skipped") && err.contains("max_skipped_fraction = 0.5"),
        "{err}"
    );
    // the threshold is a setting: 1 answers whatever is left
    std::fs::write(d.join("r.toml"), "[recognize]\nmax_skipped_fraction = 1\n").unwrap();
    let o = gdgr(d, &strs(&recognize(&t, &["--config", "r.toml"])));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    std::fs::write(d.join("r.toml"), "[recognize]\nmax_skipped_fraction = 2\n").unwrap();
    let err = fails(d, &strs(&recognize(&t, &["--config", "r.toml"])), 2);
    assert!(
        err.contains("r.toml: line 2, column 1: max_skipped_fraction = 2: must be in [0, 1]"),
        "{err}"
    );
    std::fs::write(d.join("r.toml"), "[recognize]\nmax_skiped_fraction = 1\n").unwrap();
    let err = fails(d, &strs(&recognize(&t, &["--config", "r.toml"])), 2);
    assert!(
        err.contains("did you mean `max_skipped_fraction`?"),
        "{err}"
    );
}

#[test]
fn adapt_exits_3_when_a_goal_is_refused() {
    let dir = tmp("adapt");
    let d = dir.path();
    // 5x1 is a wall: refused without an evaluation
    let o = gdgr(
        d,
        &[
            "adapt",
            "--goal-cells",
            "5x1",
            "--state",
            "st",
            "--policy",
            POLICY,
            "--json",
        ],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["goals"][0]["decision"], "refused", "{v}");
    assert!(err.contains("1 of 1 goals refused"), "{err}");
    let help = String::from_utf8_lossy(&gdgr(d, &["adapt", "--help"]).stdout).into_owned();
    assert!(help.contains("Exit code 3"), "{help}");
}
