//! The `gdgr` binary as a user runs it: outputs, JSON and exit codes (0 ok, 1 failure, 2 bad input).

use std::path::Path;
use std::process::{Command, Output};

const POLICY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../policies/four_rooms");

fn gdgr(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("gdgr runs")
}

/// A fresh working directory, removed when the returned guard drops (also when the test fails).
fn tmp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("gdgr-cli-{name}-"))
        .tempdir()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn sim_demo_prints_a_summary_and_writes_an_svg() {
    let dir = tmp("demo");
    let d = dir.path();
    let o = gdgr(d, &["sim", "demo"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("reached the goal") && out.contains("steps"),
        "{out}"
    );
    assert!(
        std::fs::read_to_string(d.join("out/demo.svg"))
            .unwrap()
            .contains("<svg")
    );
}

#[test]
fn bad_input_exits_2_with_the_reason() {
    let dir = tmp("bad");
    let d = dir.path();
    std::fs::write(d.join("x.csv"), "hello\n").unwrap();
    std::fs::write(d.join("tasks.toml"), "map = \"four_rooms\"\n[[task]]\nname = \"A\"\nstart = \"1x1\"\ngoals = \"4x4,0x0\"\ntrue_goal = 0\n").unwrap();
    let cases: [&[&str]; 8] = [
        &["sim", "replay", "--input", "x.csv", "--output", "y.csv"],
        &["sim", "demo", "--goal-cell", "5x1"],
        &["sim", "demo", "--map", "no_such_map"],
        &[
            "train",
            "--map",
            "empty",
            "--updates",
            "10",
            "--preset",
            "nope",
        ],
        &[
            "train",
            "--inline",
            "--map",
            "no_such_map",
            "--updates",
            "10",
        ],
        &["run", "--tasks", "x.csv"],
        &["run", "--tasks", "tasks.toml"],
        &[
            "recognize",
            "--goal-cells",
            "4x4,7x3",
            "--observations",
            "x.csv",
            "--model",
            "expert",
        ],
    ];
    for args in cases {
        let o = gdgr(d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("gdgr: error:"),
            "{args:?}: {}",
            text(&o)
        );
    }
    let o = gdgr(d, &["store", "inspect", "--state", "no-store-here"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn recognize_names_the_goal_of_an_expert_trace_with_both_models() {
    let dir = tmp("recognize");
    let d = dir.path();
    for (cell, truth) in [("7x3", 1), ("3x7", 2), ("4x4", 0)] {
        let o = gdgr(
            d,
            &[
                "sim",
                "demo",
                "--goal-cell",
                cell,
                "--noise",
                "0.1",
                "--seed",
                "3",
                "--trace",
                "t.csv",
            ],
        );
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        for model in [
            &["--model", "expert"][..],
            &["--model", "policy", "--policy", POLICY][..],
        ] {
            let mut args = vec![
                "recognize",
                "--goal-cells",
                "4x4,7x3,3x7",
                "--observations",
                "t.csv",
                "--json",
            ];
            args.extend_from_slice(model);
            let o = gdgr(d, &args);
            assert_eq!(o.status.code(), Some(0), "{}", text(&o));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            assert_eq!(v["goal_index"], truth, "{cell} {model:?}: {v}");
            let p: Vec<f64> = v["posterior"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(p.len(), 3);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-6, "{p:?}");
            assert_eq!(v["ranking"][0], truth);
        }
    }
}

#[test]
fn policy_eval_prints_json_with_the_success_rate() {
    let dir = tmp("eval");
    let d = dir.path();
    let o = gdgr(
        d,
        &[
            "policy",
            "eval",
            "--policy",
            POLICY,
            "--episodes",
            "50",
            "--json",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = v["success_rate"].as_f64().unwrap();
    assert!(s >= 0.85, "shipped policy success {s} on 50 pairs");
    assert_eq!(v["episodes"], 50);
}

const ZOO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/zoo");

fn json(o: &Output) -> serde_json::Value {
    assert_eq!(o.status.code(), Some(0), "{}", text(o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(o)))
}

#[test]
fn recognize_learns_an_observed_agent_into_the_store() {
    let dir = tmp("learn");
    let d = dir.path();
    // Real-MuJoCo traces of a style the recognizer was never tuned on (logger rows: the state
    // after the last action is not in the file).
    let set = gdgr_zoo::read_set(Path::new(ZOO), "four_rooms", "mujoco-pd").unwrap();
    let goals_arg = |t: &gdgr_zoo::ZooTrace| {
        let s: Vec<String> = t
            .meta
            .goals
            .iter()
            .map(|g| format!("{},{}", g[0], g[1]))
            .collect();
        format!("--goals={}", s.join(";"))
    };
    // `gdgr recognize` on `file` as it is, with `t`'s goals.
    let recognize_file = |t: &gdgr_zoo::ZooTrace, file: &str, extra: &[&str]| {
        let g = goals_arg(t);
        let mut args = vec![
            "recognize",
            "--map",
            "four_rooms",
            g.as_str(),
            "--observations",
            file,
            "--json",
            "--policy",
            POLICY,
        ];
        args.extend_from_slice(extra);
        gdgr(d, &args)
    };
    // ... after writing `t`'s rows into it.
    let run = |t: &gdgr_zoo::ZooTrace, file: &str, extra: &[&str]| {
        let obs = t.observations(true, true);
        gdgr_recognize::write_observations_csv(d.join(file), &obs).unwrap();
        recognize_file(t, file, extra)
    };
    let learn = ["--state", "st", "--learn", "--agent", "mujoco"];
    let t0 = &set.traces[0];
    let v = json(&run(t0, "t0.csv", &learn));
    let n = t0.meta.goals.len();
    assert_eq!(v["posterior"].as_array().unwrap().len(), n, "{v}");
    assert_eq!(v["ranking"].as_array().unwrap().len(), n, "{v}");
    assert!(v["goal_index"].as_u64().unwrap() < n as u64);
    assert_eq!(v["agent"], "mujoco");
    assert_eq!(v["observer"]["demonstrations"], 0);
    // It ended at its goal: a demonstration of the true goal, labelled by hindsight alone.
    assert_eq!(
        v["learned"]["demonstrated_goal"], t0.meta.truth as u64,
        "{v}"
    );
    assert_eq!(v["learned"]["demonstrations"], 1);
    // The next trace sees it; a trace cut short teaches nothing.
    let v = json(&run(&set.traces[1], "t1.csv", &learn));
    assert_eq!(v["observer"]["demonstrations"], 1, "{v}");
    assert_eq!(v["learned"]["demonstrations"], 2);
    let mut cut = set.traces[2].clone();
    let k = cut.states.len() / 3;
    cut.states.truncate(k);
    cut.actions.truncate(k);
    let v = json(&run(&cut, "cut.csv", &learn));
    assert!(v["learned"]["demonstrated_goal"].is_null(), "{v}");
    assert_eq!(v["learned"]["demonstrations"], 2);
    // ... but it counts towards how often the agent's traces end at a goal: 2 of 3, with the
    // default 0.5 weighted as 3 traces.
    let v = json(&run(t0, "t0.csv", &["--state", "st", "--agent", "mujoco"]));
    assert_eq!(v["observer"]["demonstrations"], 2, "{v}");
    let arrival = v["observer"]["arrival_prior"].as_f64().unwrap();
    assert!((arrival - 3.5 / 6.0).abs() < 1e-9, "{v}");
    // The learned detour prior, and what the store inspection says the agent has learned.
    assert!(v["observer"]["detour_prior"].as_f64().is_some(), "{v}");
    let o = gdgr(d, &["store", "inspect", "--state", "st"]);
    assert!(o.status.success(), "{}", text(&o));
    let learned = text(&o)
        .lines()
        .skip_while(|l| !l.contains("learned rationality"))
        .nth(1)
        .unwrap_or_default()
        .to_string();
    assert!(learned.starts_with("mujoco"), "{}", text(&o));
    // Its last two columns: the detour prior, then the calibration map (none before three
    // demonstrations).
    let mut cols = learned.split_whitespace().rev();
    assert_eq!(cols.next(), Some("-"), "no calibration yet: {learned:?}");
    assert!(
        cols.next().unwrap().parse::<f64>().is_ok(),
        "a learned detour prior: {learned:?}"
    );
    // Another agent in the same store starts from nothing.
    let v = json(&run(
        t0,
        "t0.csv",
        &["--state", "st", "--agent", "someone-else"],
    ));
    assert_eq!(v["observer"]["demonstrations"], 0);
    assert!(v["learned"].is_null());
    // Run from a folder without `policies/four_rooms` and without `--policy`, the shipped
    // policy compiled into the binary scores the actions (not heading evidence alone).
    let g = goals_arg(t0);
    let v = json(&gdgr(
        d,
        &[
            "recognize",
            "--map",
            "four_rooms",
            g.as_str(),
            "--observations",
            "t0.csv",
            "--json",
        ],
    ));
    assert_eq!(v["model"], "gc-policy", "{v}");
    // A state dir that does not exist yet is created, as an empty store.
    let v = json(&run(t0, "t0.csv", &["--state", "new/sub"]));
    assert_eq!(v["agent"], "default");
    assert!(d.join("new/sub").is_dir());
    // Bad input: exit 2 with the reason.
    for (extra, want) in [
        (&["--learn"][..], "--state"),
        (&["--state", "st", "--agent", "no spaces"][..], "agent"),
    ] {
        let o = run(t0, "t0.csv", extra);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(want), "{want:?} in {}", text(&o));
    }
    // A one-row trace, and one whose rows are mostly off the map, are refused with the count and
    // the first skipped row's reason; the store learns nothing from either.
    let rows = |body: &str, file: &str| {
        std::fs::write(d.join(file), format!("x,y,vx,vy,ax,ay\n{body}")).unwrap();
    };
    rows("-3.5,3.5,0,0,0.5,0\n", "one.csv");
    rows(
        "-3.5,3.5,0,0,0.5,0\n-3.4,3.5,0.5,0,0.5,0\n30,3.5,0.5,0,0.5,0\n31,3.5,0.5,0,0.5,0\n32,3.5,0.5,0,0.5,0\n",
        "off.csv",
    );
    let before = json(&run(t0, "t0.csv", &["--state", "st", "--agent", "mujoco"]));
    for (file, want) in [
        ("one.csv", "1 usable observation"),
        ("off.csv", "3 of 5 rows skipped"),
    ] {
        let o = recognize_file(t0, file, &learn);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", text(&o));
        assert!(text(&o).contains(want), "{want:?} in {}", text(&o));
        if file == "off.csv" {
            assert!(text(&o).contains("outside the map"), "{}", text(&o));
        }
    }
    let after = json(&run(t0, "t0.csv", &["--state", "st", "--agent", "mujoco"]));
    assert_eq!(before["observer"], after["observer"], "nothing learned");
    let dup = gdgr(
        d,
        &[
            "recognize",
            "--goals=-1,1;-1,1;2,2",
            "--observations",
            "t0.csv",
        ],
    );
    assert_eq!(dup.status.code(), Some(2), "{}", text(&dup));
    assert!(
        text(&dup).contains("goal 2 (-1.00,1.00) repeats goal 1"),
        "{}",
        text(&dup)
    );
}
