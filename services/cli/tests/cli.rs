//! The `gdgr` binary as a user runs it: outputs, JSON and exit codes (0 ok, 1 failure, 2 bad input).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const POLICY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../policies/four_rooms");

fn gdgr(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gdgr"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("gdgr runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gdgr-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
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
    let d = tmp("demo");
    let o = gdgr(&d, &["sim", "demo"]);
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
    let d = tmp("bad");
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
        let o = gdgr(&d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("gdgr: error:"),
            "{args:?}: {}",
            text(&o)
        );
    }
    let o = gdgr(&d, &["store", "inspect", "--state", "no-store-here"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}

#[test]
fn recognize_names_the_goal_of_an_expert_trace_with_both_models() {
    let d = tmp("recognize");
    for (cell, truth) in [("7x3", 1), ("3x7", 2), ("4x4", 0)] {
        let o = gdgr(
            &d,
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
            let o = gdgr(&d, &args);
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
    let d = tmp("eval");
    let o = gdgr(
        &d,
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
