//! The zoo: file format round trip and validation, the agents, the generator's determinism.

use std::path::{Path, PathBuf};

use gdgr_core::{Cell, Maze};
use gdgr_zoo::agents::{MAX_STEPS, detour_trace, errand_trace, expert_trace, waypoint_trace};
use gdgr_zoo::{
    DetourAgent, GenerateSpec, Style, WaypointAgent, WaypointParams, ZooError, ZooSet, generate,
    list_maps, list_styles, read_set, write_set,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A fresh directory, removed when the returned guard drops (also when the test fails).
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("gdgr-zoo-{name}-"))
        .tempdir()
        .unwrap()
}

fn small_spec(style: Style) -> GenerateSpec {
    let mut s = GenerateSpec::new("four_rooms", style);
    s.noise = vec![0.0, 0.1];
    s.gr_libs_traces = 2;
    s.random_traces = 2;
    s.seed = 7;
    s
}

fn small_set() -> ZooSet {
    generate(&small_spec(Style::Waypoint), |_| {}).unwrap()
}

fn files(dir: &Path) -> (PathBuf, PathBuf) {
    (
        dir.join("four_rooms/waypoint.csv"),
        dir.join("four_rooms/waypoint.json"),
    )
}

#[test]
fn round_trip_write_read_write() {
    let tmp = temp_dir("roundtrip");
    let dir = tmp.path();
    let set = small_set();
    assert_eq!(set.traces.len(), 8);
    write_set(dir, &set).unwrap();
    let back = read_set(dir, "four_rooms", "waypoint").unwrap();
    assert_eq!(back.manifest, set.manifest);
    assert_eq!(back.traces.len(), set.traces.len());
    for (a, b) in set.traces.iter().zip(&back.traces) {
        assert_eq!(a.meta, b.meta);
        assert_eq!(a.states.len(), b.states.len());
        assert_eq!(a.actions.len(), a.meta.steps);
        for (x, y) in a.states.iter().zip(&b.states) {
            for k in 0..4 {
                assert!((x[k] - y[k]).abs() <= 6e-6, "{x:?} vs {y:?}");
            }
        }
        for (x, y) in a.actions.iter().zip(&b.actions) {
            for k in 0..2 {
                assert!((x[k] - y[k]).abs() <= 6e-6, "{x:?} vs {y:?}");
            }
        }
        // The first row is the start, exactly (it has 5 decimals).
        assert_eq!([b.states[0][0], b.states[0][1]], b.meta.start);
    }
    // Reading what was written and writing it again gives the same bytes.
    let (csv, json) = files(dir);
    let (c1, j1) = (std::fs::read(&csv).unwrap(), std::fs::read(&json).unwrap());
    let tmp2 = temp_dir("roundtrip2");
    let dir2 = tmp2.path();
    write_set(dir2, &back).unwrap();
    let (csv2, json2) = files(dir2);
    assert_eq!(c1, std::fs::read(csv2).unwrap());
    assert_eq!(j1, std::fs::read(json2).unwrap());
    let head = String::from_utf8(c1).unwrap();
    assert!(head.starts_with("trace,t,x,y,vx,vy,ax,ay\n0,0,"));
    let row = head.lines().nth(1).unwrap();
    assert!(
        row.split(',')
            .skip(2)
            .all(|v| v.split('.').nth(1).is_some_and(|d| d.len() == 5)),
        "{row}"
    );
    assert_eq!(list_styles(dir, "four_rooms").unwrap(), vec!["waypoint"]);
    assert_eq!(list_maps(dir).unwrap(), vec!["four_rooms"]);
    // Observations: with/without actions and steps.
    let t = &back.traces[0];
    let o = t.observations(true, true);
    assert_eq!(o.len(), t.meta.steps);
    assert_eq!(o[3].step, Some(3));
    assert_eq!(o[3].action, Some(t.actions[3]));
    let o = t.observations(false, false);
    assert!(o.iter().all(|o| o.step.is_none() && o.action.is_none()));
    assert_eq!(o[5].state, t.states[5]);
}

/// Writes the small set, applies `edit` to the CSV or the manifest text, reads it back: the error.
fn corrupt(
    name: &str,
    csv_edit: impl Fn(String) -> String,
    json_edit: impl Fn(String) -> String,
) -> ZooError {
    let tmp = temp_dir(name);
    let dir = tmp.path();
    write_set(dir, &small_set()).unwrap();
    let (csv, json) = files(dir);
    let c = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, csv_edit(c)).unwrap();
    let j = std::fs::read_to_string(&json).unwrap();
    std::fs::write(&json, json_edit(j)).unwrap();
    read_set(dir, "four_rooms", "waypoint").unwrap_err()
}

fn same(s: String) -> String {
    s
}

/// Replaces field `col` (0-based) of CSV line `line` (1-based).
fn set_field(text: String, line: usize, col: usize, value: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[line - 1].split(',').map(str::to_string).collect();
    f[col] = value.to_string();
    lines[line - 1] = f.join(",");
    lines.join("\n") + "\n"
}

fn assert_msg(e: &ZooError, file: &str, parts: &[&str]) {
    let m = e.to_string();
    assert!(m.contains(file), "{m:?} does not name {file}");
    for p in parts {
        assert!(m.contains(p), "{m:?} does not say {p:?}");
    }
}

/// The manifest's trace lines (one per trace) edited by `f` on trace `id`'s JSON object.
fn edit_trace(json: String, id: usize, f: impl Fn(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    f(&mut v["traces"][id]);
    serde_json::to_string_pretty(&v).unwrap()
}

#[test]
fn csv_errors_name_file_and_line() {
    let e = corrupt(
        "missing",
        |c| c.replacen("trace,t,x,y,vx,vy,ax,ay", "trace,t,x,y,vx,vy,ax", 1),
        same,
    );
    assert_msg(&e, "waypoint.csv", &["line 1", "missing column ay"]);
    let e = corrupt(
        "extra",
        |c| c.replacen("trace,t,x,y,vx,vy,ax,ay", "trace,t,x,y,vx,vy,ax,ay,foo", 1),
        same,
    );
    assert_msg(&e, "waypoint.csv", &["line 1", "extra column \"foo\""]);
    let e = corrupt("fields", |c| set_field(c, 4, 7, "0.1,0.2"), same);
    assert_msg(&e, "waypoint.csv", &["line 4", "9 fields, expected 8"]);
    let e = corrupt("nan", |c| set_field(c, 3, 4, "NaN"), same);
    assert_msg(
        &e,
        "waypoint.csv",
        &["line 3", "column vx", "not a finite number"],
    );
    let e = corrupt("inf", |c| set_field(c, 5, 2, "inf"), same);
    assert_msg(
        &e,
        "waypoint.csv",
        &["line 5", "column x", "not a finite number"],
    );
    let e = corrupt("word", |c| set_field(c, 6, 3, "abc"), same);
    assert_msg(&e, "waypoint.csv", &["line 6", "column y", "not a number"]);
    let e = corrupt("action", |c| set_field(c, 7, 7, "1.00200"), same);
    assert_msg(
        &e,
        "waypoint.csv",
        &["line 7", "column ay", "outside [-1, 1]"],
    );
    // Within the tolerance is fine.
    let tmp = temp_dir("tolerance");
    let dir = tmp.path();
    write_set(dir, &small_set()).unwrap();
    let (csv, _) = files(dir);
    let c = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, set_field(c, 7, 7, "-1.00090")).unwrap();
    assert!(read_set(dir, "four_rooms", "waypoint").is_ok());
    let e = corrupt("tgap", |c| set_field(c, 4, 1, "5"), same);
    assert_msg(
        &e,
        "waypoint.csv",
        &["line 4", "trace 0: t = 5 but 2 was expected"],
    );
    let e = corrupt(
        "tstart",
        |c| set_field(set_field(c, 2, 1, "1"), 3, 1, "2"),
        same,
    );
    assert_msg(&e, "waypoint.csv", &["line 2", "starts at t = 1"]);
}

#[test]
fn csv_and_manifest_must_agree() {
    let set = small_set();
    let n0 = set.traces[0].meta.steps;
    // A trace id in the CSV that the manifest lacks: rename trace 0's rows to id 99.
    let e = corrupt(
        "absent-manifest",
        |c| {
            let mut out = String::new();
            for (i, l) in c.lines().enumerate() {
                if (1..=n0).contains(&i) {
                    out += &l.replacen("0,", "99,", 1);
                } else {
                    out += l;
                }
                out += "\n";
            }
            out
        },
        same,
    );
    assert_msg(
        &e,
        "waypoint.csv",
        &["line 2", "trace 99 is not in the manifest"],
    );
    // A trace of the manifest without rows: drop trace 0's rows.
    let e = corrupt(
        "absent-csv",
        |c| {
            let mut out = String::new();
            for (i, l) in c.lines().enumerate() {
                if !(1..=n0).contains(&i) {
                    out += l;
                    out += "\n";
                }
            }
            out
        },
        same,
    );
    assert_msg(
        &e,
        "waypoint.json",
        &["trace 0", "has no rows in waypoint.csv"],
    );
    // Steps mismatch: one row of trace 0 dropped at its end.
    let e = corrupt(
        "steps",
        |c| {
            let mut out = String::new();
            for (i, l) in c.lines().enumerate() {
                if i != n0 {
                    out += l;
                    out += "\n";
                }
            }
            out
        },
        same,
    );
    assert_msg(
        &e,
        "waypoint.csv",
        &[
            &format!("line {n0}"),
            &format!("trace 0 has {} rows", n0 - 1),
            &format!("says steps {n0}"),
        ],
    );
    // Rows of a trace split by another trace.
    let e = corrupt(
        "contiguous",
        |c| {
            let lines: Vec<&str> = c.lines().collect();
            let mut v: Vec<&str> = lines[..n0].to_vec();
            v.push(lines[n0 + 1]);
            v.push(lines[n0]);
            v.extend(&lines[n0 + 2..]);
            v.join("\n") + "\n"
        },
        same,
    );
    assert_msg(
        &e,
        "waypoint.csv",
        &[&format!("line {}", n0 + 2), "contiguous"],
    );
}

#[test]
fn manifest_errors_are_named() {
    let e = corrupt("truth", same, |j| {
        edit_trace(j, 1, |t| t["truth"] = serde_json::json!(7))
    });
    assert_msg(&e, "waypoint.json", &["trace 1", "truth 7 is out of range"]);
    let e = corrupt("few-goals", same, |j| {
        edit_trace(j, 2, |t| {
            t["goals"] = serde_json::json!([[0.0, 0.0]]);
            t["goal_cells"] = serde_json::json!([[5, 5]]);
            t["truth"] = serde_json::json!(0);
        })
    });
    assert_msg(
        &e,
        "waypoint.json",
        &["trace 2", "1 goal: a recognition task needs at least 2"],
    );
    let e = corrupt("dup-goals", same, |j| {
        edit_trace(j, 0, |t| {
            let g = t["goals"][1].clone();
            let c = t["goal_cells"][1].clone();
            t["goals"][2] = g;
            t["goal_cells"][2] = c;
        })
    });
    assert_msg(
        &e,
        "waypoint.json",
        &["trace 0", "duplicate goals: goals 1 and 2"],
    );
    let e = corrupt("format", same, |j| {
        j.replacen("gdgr-zoo/1", "gdgr-zoo/2", 1)
    });
    assert_msg(&e, "waypoint.json", &["format is \"gdgr-zoo/2\""]);
    let e = corrupt("unknown", same, |j| {
        edit_trace(j, 3, |t| t["colour"] = serde_json::json!("red"))
    });
    assert_msg(&e, "waypoint.json", &["unknown field `colour`", "line"]);
    let e = corrupt("notjson", same, |j| j.replacen('{', "[", 1));
    assert_msg(&e, "waypoint.json", &["invalid manifest"]);
    let e = corrupt("style", same, |j| {
        j.replacen("\"style\": \"waypoint\"", "\"style\": \"detour\"", 1)
    });
    assert_msg(&e, "waypoint.json", &["style is \"detour\""]);
    // An extra top-level field is tolerated and kept.
    let tmp = temp_dir("extra-top");
    let dir = tmp.path();
    write_set(dir, &small_set()).unwrap();
    let (_, json) = files(dir);
    let j = std::fs::read_to_string(&json).unwrap();
    std::fs::write(
        &json,
        j.replacen("{\n", "{\n \"recorded_by\": \"someone\",\n", 1),
    )
    .unwrap();
    let set = read_set(dir, "four_rooms", "waypoint").unwrap();
    assert_eq!(set.manifest.extra["recorded_by"], "someone");
    assert_eq!(
        set.manifest.simulator.as_deref(),
        Some("gdgr-sim (rapier2d)")
    );
    // A missing file is an I/O error naming it.
    let e = read_set(dir, "four_rooms", "detour").unwrap_err();
    assert_msg(&e, "detour.json", &[]);
    // An invalid set is refused on write, and nothing is written.
    let mut bad = small_set();
    bad.traces[0].actions[0][0] = 2.0;
    let tmp2 = temp_dir("refuse");
    let dir = tmp2.path();
    let e = write_set(dir, &bad).unwrap_err();
    assert_msg(&e, "waypoint.json", &["refusing", "trace 0, t = 0, ax"]);
    assert!(!dir.join("four_rooms/waypoint.csv").exists());
}

fn cell(maze: &Maze, x: usize, y: usize) -> [f32; 2] {
    maze.cell_center(Cell::new(x, y))
}

#[test]
fn every_agent_reaches_its_goal_in_four_rooms() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let start = cell(&maze, 1, 1);
    for goal in [cell(&maze, 9, 9), cell(&maze, 4, 4)] {
        for seed in 0..4 {
            let t = waypoint_trace(&maze, start, goal, 0.0, seed, MAX_STEPS).unwrap();
            assert!(
                t.success,
                "waypoint to {goal:?} seed {seed}: {} steps",
                t.len()
            );
            let t = detour_trace(&maze, start, goal, 0.0, seed, MAX_STEPS).unwrap();
            assert!(
                t.success,
                "detour to {goal:?} seed {seed}: {} steps",
                t.len()
            );
        }
        let t = expert_trace(&maze, start, goal, 0.0, 0, MAX_STEPS).unwrap();
        assert!(t.success, "pd-expert to {goal:?}");
    }
}

#[test]
fn detour_agent_detours_and_hesitates() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let (start, goal) = (cell(&maze, 1, 1), cell(&maze, 4, 4));
    let mut vias = 0;
    for seed in 0..20 {
        let mut a = DetourAgent::with_noise(&maze, goal, 0.0, seed).unwrap();
        let t = gdgr_recognize::trace::run_trace(&maze, start, goal, seed, MAX_STEPS, |s| a.act(s))
            .unwrap();
        assert!(t.success);
        vias += usize::from(a.via().is_some());
    }
    assert!((6..=18).contains(&vias), "{vias} detours in 20 episodes");
}

#[test]
fn errand_agent_drives_to_its_errand_first_then_to_its_goal() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let (start, goal) = (cell(&maze, 1, 1), cell(&maze, 4, 4));
    let always = WaypointParams {
        errand_probability: 1.0,
        ..Default::default()
    };
    for seed in 0..8 {
        let mut a = WaypointAgent::new(&maze, goal, always, seed).unwrap();
        let mut errand = None;
        let mut passed = false;
        let t = gdgr_recognize::trace::run_trace(&maze, start, goal, seed, MAX_STEPS, |s| {
            let act = a.act(s);
            errand = errand.or(a.errand());
            if let Some(e) = errand {
                passed |= ((s[0] - e[0]).powi(2) + (s[1] - e[1]).powi(2)).sqrt() < 0.45;
            }
            act
        })
        .unwrap();
        let e = errand.expect("an errand with probability 1");
        let far = |p: [f32; 2]| ((p[0] - e[0]).powi(2) + (p[1] - e[1]).powi(2)).sqrt() >= 2.0;
        assert!(
            far(start) && far(goal),
            "seed {seed}: errand {e:?} too near"
        );
        assert!(passed, "seed {seed}: never came near its errand {e:?}");
        assert!(
            t.success,
            "seed {seed}: did not reach the goal after the errand"
        );
        assert!(a.errand().is_none(), "seed {seed}: the errand is done");
    }
    // Probability 0 is the waypoint agent, step for step.
    let w = waypoint_trace(&maze, start, goal, 0.1, 3, MAX_STEPS).unwrap();
    let mut a = WaypointAgent::new(
        &maze,
        goal,
        WaypointParams {
            noise: 0.1,
            ..Default::default()
        },
        3,
    )
    .unwrap();
    let same =
        gdgr_recognize::trace::run_trace(&maze, start, goal, 3, MAX_STEPS, |s| a.act(s)).unwrap();
    assert_eq!(w.observations(), same.observations());
    // Some errand traces differ from the waypoint agent's, and all still arrive.
    let differ = (0..10)
        .filter(|&seed| {
            let e = errand_trace(&maze, start, goal, 0.0, seed, MAX_STEPS).unwrap();
            assert!(e.success, "errand seed {seed}");
            e.observations()
                != waypoint_trace(&maze, start, goal, 0.0, seed, MAX_STEPS)
                    .unwrap()
                    .observations()
        })
        .count();
    assert!((2..=9).contains(&differ), "{differ} of 10 errand episodes");
}

/// Random free start and goal cells: the success rate of waypoint and detour at noise 0 and 0.1.
#[test]
fn waypoint_and_detour_reach_random_goals() {
    for map in ["four_rooms", "obstacles"] {
        let maze = Maze::builtin(map).unwrap();
        let free = maze.free_cells();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for noise in [0.0, 0.1] {
            let (mut ok_w, mut ok_d, n) = (0, 0, 25);
            for k in 0..n {
                let s = free[rng.random_range(0..free.len())];
                let mut g = free[rng.random_range(0..free.len())];
                while g == s {
                    g = free[rng.random_range(0..free.len())];
                }
                let jit = |rng: &mut ChaCha8Rng, c: Cell| {
                    let p = maze.cell_center(c);
                    [
                        p[0] + rng.random_range(-0.25..0.25),
                        p[1] + rng.random_range(-0.25..0.25),
                    ]
                };
                let (sp, gp) = (jit(&mut rng, s), jit(&mut rng, g));
                let seed = k as u64;
                ok_w += usize::from(
                    waypoint_trace(&maze, sp, gp, noise, seed, MAX_STEPS)
                        .unwrap()
                        .success,
                );
                ok_d += usize::from(
                    detour_trace(&maze, sp, gp, noise, seed, MAX_STEPS)
                        .unwrap()
                        .success,
                );
            }
            assert_eq!(ok_w, n, "{map} noise {noise}: waypoint {ok_w}/{n}");
            assert!(ok_d + 1 >= n, "{map} noise {noise}: detour {ok_d}/{n}");
        }
    }
}

#[test]
fn generator_is_deterministic() {
    for style in [Style::Waypoint, Style::Detour, Style::PdExpert] {
        let name = style.name().to_string();
        let spec = small_spec(style);
        let (t1, t2) = (
            temp_dir(&format!("det1-{name}")),
            temp_dir(&format!("det2-{name}")),
        );
        let (d1, d2) = (t1.path(), t2.path());
        write_set(d1, &generate(&spec, |_| {}).unwrap()).unwrap();
        let mut calls = 0;
        write_set(d2, &generate(&spec, |_| calls += 1).unwrap()).unwrap();
        assert_eq!(calls, spec.n_traces());
        for ext in ["csv", "json"] {
            let f = format!("four_rooms/{name}.{ext}");
            assert_eq!(
                std::fs::read(d1.join(&f)).unwrap(),
                std::fs::read(d2.join(&f)).unwrap(),
                "{f} differs between two runs"
            );
        }
    }
}

#[test]
fn generated_tasks_follow_the_mix() {
    let set = small_set();
    let maze = Maze::builtin("four_rooms").unwrap();
    let tasks: Vec<&str> = set.traces.iter().map(|t| t.meta.task.as_str()).collect();
    assert_eq!(
        tasks,
        [
            "L1", "L2", "random", "random", "L3", "L4", "random", "random"
        ]
    );
    for t in &set.traces {
        let m = &t.meta;
        assert!((2..=8).contains(&m.goals.len()));
        for (i, (g, c)) in m.goals.iter().zip(&m.goal_cells).enumerate() {
            let centre = maze.cell_center(Cell::new(c[0], c[1]));
            if i == m.truth {
                assert!((g[0] - centre[0]).abs() <= 0.25 && (g[1] - centre[1]).abs() <= 0.25);
            } else {
                assert_eq!(*g, centre);
            }
        }
        if m.task != "random" {
            let c = maze.world_to_cell(m.start).unwrap();
            assert_eq!(c, Cell::new(1, 1));
        }
    }
    // Styles share the tasks.
    let other = generate(&small_spec(Style::Detour), |_| {}).unwrap();
    for (a, b) in set.traces.iter().zip(&other.traces) {
        assert_eq!(
            (&a.meta.goals, a.meta.truth, a.meta.start),
            (&b.meta.goals, b.meta.truth, b.meta.start)
        );
    }
}

fn shipped_policy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/four_rooms")
}

#[test]
fn policy_style_generates_one_noise_level() {
    let dir = shipped_policy();
    let mut spec = GenerateSpec::new(
        "four_rooms",
        Style::Policy {
            dir: dir.clone(),
            name: "sac-shipped".into(),
        },
    );
    assert_eq!(spec.noise, vec![0.0]);
    spec.gr_libs_traces = 2;
    spec.random_traces = 1;
    let set = generate(&spec, |_| {}).unwrap();
    assert_eq!(set.traces.len(), 3);
    assert_eq!(set.manifest.style, "sac-shipped");
    let tmp = temp_dir("policy");
    let out = tmp.path();
    write_set(out, &set).unwrap();
    let back = read_set(out, "four_rooms", "sac-shipped").unwrap();
    assert_eq!(back.traces.len(), 3);
    spec.noise = vec![0.0, 0.1];
    let e = generate(&spec, |_| {}).unwrap_err();
    assert!(e.to_string().contains("one level"), "{e}");
    let mut spec = GenerateSpec::new(
        "obstacles",
        Style::Policy {
            dir,
            name: "sac-shipped".into(),
        },
    );
    spec.random_traces = 1;
    let e = generate(&spec, |_| {}).unwrap_err();
    assert!(e.to_string().contains("policy"), "{e}");
}

/// Every set committed under tests/data/zoo (ours and the MuJoCo recordings) reads and validates.
#[test]
fn committed_sets_are_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/zoo");
    if !dir.is_dir() {
        return;
    }
    for map in list_maps(&dir).unwrap() {
        for style in list_styles(&dir, &map).unwrap() {
            let set = read_set(&dir, &map, &style).unwrap_or_else(|e| panic!("{e}"));
            assert!(!set.traces.is_empty(), "{map}/{style}");
            for t in &set.traces {
                assert_eq!(t.states.len(), t.meta.steps);
            }
            // Written again, the CSV is the committed file byte for byte (ours and the Python
            // recorder's alike: one format).
            let tmp = temp_dir("rewrite");
            write_set(tmp.path(), &set).unwrap();
            let (committed, _) = gdgr_zoo::format::set_paths(&dir, &map, &style);
            let (rewritten, _) = gdgr_zoo::format::set_paths(tmp.path(), &map, &style);
            assert!(
                std::fs::read(&committed).unwrap() == std::fs::read(&rewritten).unwrap(),
                "{map}/{style}: the rewritten CSV differs from {}",
                committed.display()
            );
        }
    }
}
