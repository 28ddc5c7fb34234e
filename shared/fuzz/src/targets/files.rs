//! Formats of several files: the zoo's `gdgr-zoo/1` sets (written into a temporary folder per
//! case and read from there as `gdgr_zoo::read_set` does) and policy folders (decoded from
//! memory by `Policy::from_bytes`, the decoding `Policy::load` runs on the files it reads).

use std::hint::black_box;
use std::path::Path;

use gdgr_core::{Cell, EnvConfig, Maze};
use gdgr_learn::host_actor::HostActor;
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_zoo::format::{FORMAT, ZooManifest, ZooSet, ZooTrace, ZooTraceMeta, read_set, write_set};

use super::Target;
use crate::harness;
use crate::mutate::InputKind;

/// Between the manifest (before) and the CSV (after) in a zoo input. An input without it is all
/// manifest and an empty CSV.
pub const ZOO_SPLIT: &[u8] = b"\n\0-- csv --\0\n";

/// The map and style of the zoo set the cases are written as.
const ZOO_MAP: &str = "four_rooms";
const ZOO_STYLE: &str = "fuzz";

/// The shipped policy's files; the first byte of a policy input picks the one it replaces.
const POLICY_FILES: [(&str, &[u8]); 3] = gdgr_learn::shipped::FILES;

pub fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "zoo",
            about: "a zoo set, gdgr-zoo/1: the JSON manifest and the CSV (gdgr_zoo::read_set), \
                    the input split at a marker into the two files",
            kind: InputKind::Text,
            seeds: zoo_seeds,
            harness: || {
                let dir = scratch_dir().expect("a temporary folder for the zoo target");
                Box::new(move |input: &[u8]| zoo(dir.path(), input))
            },
        },
        Target {
            name: "policy",
            about: "a policy folder's three files decoded from memory (gdgr_learn::Policy::\
                    from_bytes, the decoding of Policy::load), then the maze check, the \
                    recognizer's goal model and one forward pass: the shipped four_rooms policy \
                    with one of policy.json, actor.bpk, critic.bpk replaced by the input (its \
                    first byte picks which)",
            kind: InputKind::Binary,
            seeds: || {
                let names = POLICY_FILES.map(|(n, _)| n);
                if names != ["policy.json", "actor.bpk", "critic.bpk"] {
                    return Err(format!(
                        "the shipped files are {names:?}, not in the order the target decodes them"
                    ));
                }
                Ok(POLICY_FILES
                    .iter()
                    .enumerate()
                    .map(|(i, (_, bytes))| {
                        let mut v = vec![i as u8];
                        v.extend_from_slice(bytes);
                        v
                    })
                    .collect())
            },
            harness: harness!(policy),
        },
    ]
}

/// A temporary folder for the files of each case: in memory (`/dev/shm`) where there is one,
/// else in the system's temporary folder. Removed when the harness is dropped.
fn scratch_dir() -> std::io::Result<tempfile::TempDir> {
    let shm = Path::new("/dev/shm");
    if shm.is_dir()
        && let Ok(d) = tempfile::Builder::new()
            .prefix("gdgr-fuzz-")
            .tempdir_in(shm)
    {
        return Ok(d);
    }
    tempfile::Builder::new().prefix("gdgr-fuzz-").tempdir()
}

/// A small valid set: two traces of four_rooms, 3 and 4 steps.
fn small_zoo_set() -> Result<ZooSet, String> {
    let maze = Maze::builtin(ZOO_MAP).map_err(|e| e.to_string())?;
    let cells = [(4, 4), (7, 3), (3, 7)];
    let goals: Vec<[f32; 2]> = cells
        .iter()
        .map(|&(x, y)| maze.cell_center(Cell::new(x, y)))
        .collect();
    let start = maze.cell_center(Cell::new(1, 1));
    let trace = |id: u64, steps: usize| {
        let states: Vec<[f32; 4]> = (0..steps)
            .map(|k| [start[0] + 0.01 * k as f32, start[1], 0.1 * k as f32, 0.0])
            .collect();
        ZooTrace {
            meta: ZooTraceMeta {
                id,
                noise: 0.1,
                task: "L1".into(),
                goals: goals.clone(),
                goal_cells: cells.iter().map(|&(x, y)| [x, y]).collect(),
                truth: 1,
                start,
                success: false,
                steps,
                seed: 7 + id,
            },
            states,
            actions: vec![[0.5, -0.25]; steps],
        }
    };
    Ok(ZooSet {
        manifest: ZooManifest {
            format: FORMAT.into(),
            map: ZOO_MAP.into(),
            style: ZOO_STYLE.into(),
            description: "fuzz seed".into(),
            generator: "gdgr-fuzz".into(),
            simulator: Some("gdgr-sim".into()),
            extra: Default::default(),
        },
        traces: vec![trace(0, 3), trace(1, 4)],
    })
}

fn zoo_seeds() -> Result<Vec<Vec<u8>>, String> {
    let set = small_zoo_set()?;
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    write_set(dir.path(), &set).map_err(|e| e.to_string())?;
    let (csv, json) = gdgr_zoo::format::set_paths(dir.path(), ZOO_MAP, ZOO_STYLE);
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()));
    let mut seed = read(&json)?;
    seed.extend_from_slice(ZOO_SPLIT);
    seed.extend_from_slice(&read(&csv)?);
    let back = read_set(dir.path(), ZOO_MAP, ZOO_STYLE).map_err(|e| e.to_string())?;
    if back != set {
        return Err("the zoo seed does not read back as written".into());
    }
    Ok(vec![seed])
}

fn zoo(dir: &Path, input: &[u8]) {
    let (json, csv) = match input.windows(ZOO_SPLIT.len()).position(|w| w == ZOO_SPLIT) {
        Some(i) => (&input[..i], &input[i + ZOO_SPLIT.len()..]),
        None => (input, &[][..]),
    };
    let (csv_path, json_path) = gdgr_zoo::format::set_paths(dir, ZOO_MAP, ZOO_STYLE);
    if let Some(folder) = csv_path.parent() {
        std::fs::create_dir_all(folder).expect("the zoo target's folder");
    }
    std::fs::write(&json_path, json).expect("writing the zoo target's manifest");
    std::fs::write(&csv_path, csv).expect("writing the zoo target's CSV");
    if let Ok(set) = black_box(read_set(dir, ZOO_MAP, ZOO_STYLE)) {
        black_box(set.by_noise());
        for t in &set.traces {
            black_box(t.meta.true_goal());
            black_box(t.meta.cells());
            black_box(t.observations(true, true));
        }
    }
}

/// The folder the policy target's files are named after in errors (they are never written).
const POLICY_DIR: &str = "fuzz-policy";

fn policy(input: &[u8]) {
    let (which, bytes) = match input.split_first() {
        Some((w, rest)) => (*w as usize % POLICY_FILES.len(), rest),
        None => (0, &[][..]),
    };
    let [json, actor, critic] =
        std::array::from_fn(|i| if i == which { bytes } else { POLICY_FILES[i].1 });
    // Policy::load reads the three files and decodes them with Policy::from_bytes: the same
    // decoding, without writing 220 kB per case.
    let decoded = Policy::from_bytes(Path::new(POLICY_DIR), json, actor.to_vec(), critic.to_vec());
    let Ok((policy, meta)) = decoded else {
        return;
    };
    black_box(policy.act(&[[0.5, -0.5, 0.1, 0.0]], &[[1.0, 1.0]]));
    let host = HostActor::new(&policy.actor);
    let x = vec![0.25; host.input_dim()];
    black_box(host.forward(&x, 1));
    if let Ok(maze) = Maze::parse(&meta.map, &meta.maze_ascii) {
        let _ = black_box(meta.check_matches(&maze, &EnvConfig::default()));
        let _ = black_box(meta.check_matches(&maze, &meta.env));
        black_box(PolicyGoalModel::new(policy, &meta, maze));
    }
}
