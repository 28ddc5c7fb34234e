//! Recognition in a domain other than four_rooms (the point 5): the recognizer's task
//! model is the task's own domain (the policy and map the adapter exported for it), so a feed
//! position inside a wall of *that* maze is reported and skipped, and a position that is a wall
//! only in four_rooms is scored as any other.

use std::path::{Path, PathBuf};

use gdgr_adapt::{AdaptConfig, Adapter};
use gdgr_adapter::{Domains, handle_adapt};
use gdgr_core::{Cell, EnvConfig, Maze};
use gdgr_live::{LiveTask, Models};
use gdgr_msg::{FeedObservation, GrTask, GrTaskOptions, RecognitionTask};
use gdgr_store::Store;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A point inside a wall of `wall_in` and in a free cell of `free_in`.
fn wall_here_free_there(wall_in: &Maze, free_in: &Maze) -> [f32; 2] {
    for y in 0..wall_in.height() {
        for x in 0..wall_in.width() {
            let c = Cell::new(x, y);
            let p = wall_in.cell_center(c);
            if wall_in.is_wall(c)
                && free_in
                    .world_to_cell(p)
                    .is_some_and(|f| !free_in.is_wall(f))
            {
                return p;
            }
        }
    }
    panic!("no such point");
}

#[test]
fn a_feed_in_a_wall_of_the_tasks_own_maze_is_reported_not_scored() {
    let dir = tempfile::Builder::new()
        .prefix("gdgr-domain-walls-")
        .tempdir()
        .unwrap();
    let state = dir.path();
    let store = Store::open(state).unwrap();
    // zero-shot always: the domain is served at once by the four_rooms policy
    let cfg = AdaptConfig {
        domain_eval_goals: 2,
        domain_eval_starts: 1,
        domain_serve_success: 0.0,
        domain_transfer_success: 0.0,
        eval_episodes: 2,
        eval_max_steps: 200,
        ..AdaptConfig::default()
    };
    let policy = root().join("policies/four_rooms");
    let mut domains = Domains::new(Adapter::domain_adaptation(&store, &policy, cfg).unwrap());
    let maze = Maze::from_file(&root().join("config/mazes/two_corridors.txt")).unwrap();
    let four = Maze::builtin("four_rooms").unwrap();
    let hash = gdgr_core::dynamics_hash(&maze, &EnvConfig::default());
    let goals = [
        maze.cell_center(Cell::new(7, 1)),
        maze.cell_center(Cell::new(1, 3)),
    ];
    let opts = GrTaskOptions {
        flags: GrTaskOptions::NO_FINE_TUNE,
        ..Default::default()
    };
    let gr = GrTask::new(1, hash, &goals, opts)
        .unwrap()
        .with_maze(&maze)
        .unwrap();
    handle_adapt(&store, &mut domains, state, &gr).unwrap();
    drop(domains);
    drop(store);
    let models = Models::open(state, &policy).unwrap();
    let t = RecognitionTask::new(1, hash, &goals, &[0, 0], None, 0, 0).unwrap();
    let mut live = LiveTask::new(&t, &models).unwrap();
    let free = maze.cell_center(Cell::new(1, 1));
    let obs = |step: u64, p: [f32; 2]| {
        FeedObservation::new(1, step, [p[0], p[1], 0.0, 0.0], Some([0.1, 0.0]), 0).unwrap()
    };
    let first = live.observe(&obs(0, free)).unwrap();
    // inside two_corridors' middle wall, free in four_rooms: reported and skipped (the
    // posterior unchanged)
    let in_wall = wall_here_free_there(&maze, &four);
    let after = live.observe(&obs(1, in_wall)).unwrap();
    assert_eq!(live.n_implausible(), (1, 0));
    assert_eq!(after, first);
    // free in two_corridors, a wall of four_rooms: scored
    let p = wall_here_free_there(&four, &maze);
    live.observe(&obs(2, p)).unwrap();
    assert_eq!(live.n_implausible(), (1, 0), "{p:?}");
}
