//! Text formats: trajectory CSV, goal strings, ASCII mazes and the TOML files.

use std::hint::black_box;

use gdgr_adapt::AdaptConfig;
use gdgr_core::maze::BUILTIN_MAZES;
use gdgr_core::trajectory::TrajectoryReader;
use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::config::LearnerConfig;
use gdgr_lifelong::TaskSequence;
use gdgr_service::deployment::Deployment;

use super::{Target, text};
use crate::harness;
use crate::mutate::InputKind;

macro_rules! repo_file {
    ($path:literal) => {
        include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../", $path))
    };
}

fn seeds_of(texts: &[&str]) -> Result<Vec<Vec<u8>>, String> {
    Ok(texts.iter().map(|t| t.as_bytes().to_vec()).collect())
}

pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "trajectory",
            about: "trajectory CSV: gdgr_core::trajectory's reader (every row, past errors), \
                    the observation reader of `gdgr recognize`/`gdgr feed` (f32), the rollout \
                    reader of `gdgr sim replay` (f64)",
            kind: InputKind::Text,
            seeds: trajectory_seeds,
            harness: harness!(trajectory),
        },
        Target {
            name: "goals",
            about: "--goals \"x,y;x,y\" and --goal-cells \"4x4,7x3\" (gdgr_core::parse_points, \
                    parse_goals, parse_cells, parse_goal_cells) on every built-in maze",
            kind: InputKind::Text,
            seeds: || {
                seeds_of(&[
                    "1,1; -4,4",
                    "-1,1;2,2",
                    "-1.5,-2;-3,4;0.25,0.5",
                    "4x4,7x3,3x7",
                    "1x1, 9X9",
                    "-1x2,3x4",
                ])
            },
            harness: || {
                let mazes: Vec<Maze> = BUILTIN_MAZES
                    .iter()
                    .filter_map(|(n, _)| Maze::builtin(n).ok())
                    .collect();
                Box::new(move |input: &[u8]| goals(&mazes, input))
            },
        },
        Target {
            name: "maze",
            about: "ASCII maze files (gdgr_core::Maze::parse), then what the simulator asks of \
                    a maze: cells, wall boxes, distances, fingerprint, dynamics hash",
            kind: InputKind::Text,
            seeds: || {
                let mut s: Vec<&str> = BUILTIN_MAZES.iter().map(|(_, t)| *t).collect();
                s.push(repo_file!("config/mazes/two_corridors.txt"));
                s.push("#.#\n");
                seeds_of(&s)
            },
            harness: harness!(maze),
        },
        Target {
            name: "tasks",
            about: "the task sequence TOML (gdgr_lifelong::TaskSequence::parse), then the plan \
                    `gdgr run` draws from it on its map",
            kind: InputKind::Text,
            seeds: || {
                seeds_of(&[
                    repo_file!("config/tasks/four_rooms.toml"),
                    repo_file!("config/tasks/waypoint_agent.toml"),
                ])
            },
            harness: harness!(tasks),
        },
        Target {
            name: "learner-config",
            about: "the learner config TOML (LearnerConfig::from_toml_str, presets paper and \
                    fast) and its key=value overrides (LearnerConfig::with_overrides, one per \
                    line)",
            kind: InputKind::Text,
            seeds: || {
                seeds_of(&[
                    repo_file!("config/learner.toml"),
                    "gamma=0.9\ncritic_hidden=[64,64]\nlearning_rate=1e-3",
                    "her_strategy=\"final\"\nbatch_size=0",
                ])
            },
            harness: harness!(learner_config),
        },
        Target {
            name: "adapt-config",
            about: "the adapter config TOML (gdgr_adapt::AdaptConfig::from_toml)",
            kind: InputKind::Text,
            seeds: || {
                seeds_of(&[
                    repo_file!("config/adapt.toml"),
                    repo_file!("config/default.toml"),
                ])
            },
            harness: harness!(|input: &[u8]| {
                let _ = black_box(AdaptConfig::from_toml(&text(input), "fuzz"));
            }),
        },
        Target {
            name: "names",
            about: "names given on the command line or in config files: the instance prefix \
                    (gdgr_msg::names::validate_prefix, ServiceNames and every service's \
                    iceoryx2 name) and observed-agent names (is_agent_name, AgentName)",
            kind: InputKind::Text,
            seeds: || {
                seeds_of(&[
                    "run-7",
                    "gdgr-test_1.a",
                    "pd-expert",
                    "robot-w-{task}",
                    "a/b",
                ])
            },
            harness: harness!(names),
        },
        Target {
            name: "deployment",
            about: "the deployment TOML (gdgr_service::deployment::Deployment::from_toml_str), \
                    then its children and its TOML written back (which must parse again)",
            kind: InputKind::Text,
            seeds: || seeds_of(&[repo_file!("config/default.toml")]),
            harness: harness!(deployment),
        },
    ]
}

fn trajectory_seeds() -> Result<Vec<Vec<u8>>, String> {
    let mujoco: String = repo_file!("tests/data/sim/mujoco_rollouts.csv")
        .lines()
        .take(12)
        .map(|l| format!("{l}\n"))
        .collect();
    seeds_of(&[
        &mujoco,
        "t,x,y,vx,vy,ax,ay\n0,1.5,-2,0,0,0.5,-1\n1,1.51,-2.01,0.1,-0.1,,\n,1.52,-2.02,0.2,-0.2,1,1\n",
        "x,y,vx,vy\n0.5,0.5,0,0\n 0.6 , 0.4 ,1e-3,-1e-3\n",
        "trace,t,x,y,vx,vy,ax,ay\n0,0,-3.8,3.9,0,0,0.1,0.2\n0,1,-3.79,3.89,0.01,0.02,0.1,0.2\n1,0,1,1,0,0,0,0\n",
        "vy,vx,y,x,extra,t\n0,0,1,1,\"a,b\",3\n0,0,1,1,z,4\n",
    ])
}

fn trajectory(input: &[u8]) {
    if let Ok(r) = TrajectoryReader::new(input, "fuzz.csv")
        && let Ok(rows) = r.rows::<f64>()
    {
        for row in rows {
            let _ = black_box(row);
        }
    }
    let _ = black_box(gdgr_recognize::csvio::read_observations(input, "fuzz.csv"));
    let _ = black_box(gdgr_sim::replay::read_csv_from(input, "fuzz.csv"));
}

fn goals(mazes: &[Maze], input: &[u8]) {
    let s = text(input);
    let _ = black_box(gdgr_core::parse_points(&s));
    for m in mazes {
        let _ = black_box(gdgr_core::parse_goals(&s, m));
        let _ = black_box(gdgr_core::parse_cells(&s, m));
        let _ = black_box(gdgr_core::parse_goal_cells(&s, m));
    }
}

fn maze(input: &[u8]) {
    let Ok(m) = Maze::parse("fuzz", &text(input)) else {
        return;
    };
    black_box(m.to_ascii());
    let free = m.free_cells();
    for &c in free.iter().take(64) {
        let p = m.cell_center(c);
        black_box(m.world_to_cell(p));
        black_box(m.distance_to_walls(p));
        let _ = black_box(m.check_free("goal", p, 0.1));
    }
    let (lo, hi) = m.bounds();
    for p in [lo, hi, [0.0, 0.0], [f32::NAN, 1.0], [1e30, -1e30]] {
        black_box(m.world_to_cell(p));
        black_box(m.distance_to_walls(p));
        let _ = black_box(m.check_free("goal", p, 0.0));
    }
    black_box(m.cell_center_of(-1, i64::MAX));
    black_box(m.wall_boxes());
    black_box(m.fingerprint());
    black_box(gdgr_core::dynamics_hash(&m, &EnvConfig::default()));
}

fn tasks(input: &[u8]) {
    let Ok(seq) = TaskSequence::parse(&text(input), "fuzz.toml") else {
        return;
    };
    // `gdgr run` plans on the sequence's map; a map that is not built in would be read from
    // disk, so the fuzz plans those on four_rooms.
    let maze = Maze::builtin(&seq.map).or_else(|_| Maze::builtin("four_rooms"));
    if let Ok(m) = maze {
        let _ = black_box(gdgr_lifelong::plan(&seq, &m));
    }
    for i in [0, seq.tasks.len(), usize::MAX] {
        black_box(seq.agent.name_for_task(i));
    }
}

fn learner_config(input: &[u8]) {
    let s = text(input);
    for preset in ["paper", "fast"] {
        let _ = black_box(LearnerConfig::from_toml_str(&s, preset));
    }
    let overrides: Vec<&str> = s.lines().take(64).collect();
    let _ = black_box(LearnerConfig::paper().with_overrides(&overrides));
}

fn deployment(input: &[u8]) {
    let Ok(d) = Deployment::from_toml_str(&text(input)) else {
        return;
    };
    black_box(d.child_specs());
    black_box(d.log_file_path());
    black_box(d.is_job());
    if let Ok(written) = d.to_toml()
        && let Err(e) = Deployment::from_toml_str(&written)
    {
        panic!("a valid deployment written back does not parse: {e}\n{written}");
    }
}

fn names(input: &[u8]) {
    use gdgr_msg::{ServiceKind, ServiceNames};
    let s = text(input);
    let _ = black_box(gdgr_msg::names::validate_prefix(&s));
    if let Ok(n) = ServiceNames::new(&s) {
        for kind in [
            ServiceKind::Feed { task_id: u64::MAX },
            ServiceKind::Posterior { task_id: 0 },
            ServiceKind::Weights,
            ServiceKind::Transitions,
            ServiceKind::Adapt,
            ServiceKind::Outcome,
            ServiceKind::Demo,
            ServiceKind::Heartbeat,
            ServiceKind::Recognize,
            ServiceKind::Agent,
            ServiceKind::Status,
            ServiceKind::StoreSummary,
        ] {
            black_box(n.name(kind));
            let _ = black_box(n.service_name(kind));
        }
    }
    black_box(gdgr_core::consts::is_agent_name(&s));
    if let Ok(a) = gdgr_msg::AgentName::new(&s) {
        black_box(a.as_str());
    }
}
