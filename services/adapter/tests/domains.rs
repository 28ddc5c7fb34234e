//! Tasks of several domains through `handle_adapt` (in one process, no IPC): a task of a new
//! domain carrying its map is adapted to it (DomainAdaptationPhase: measured, trained on a tiny
//! budget, stored, exported with its map), the next task of that domain and a fresh adapter on
//! the same store find it known, and a task of a domain nobody can know is refused.

use std::path::{Path, PathBuf};

use gdgr_adapt::{AdaptConfig, Adapter};
use gdgr_adapter::{Domains, handle_adapt};
use gdgr_core::{Cell, DecisionKind, EnvConfig, Maze, RefusalReason};
use gdgr_msg::{DomainReport, GrTask, GrTaskOptions};
use gdgr_store::{DomainId, Store};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tiny() -> AdaptConfig {
    AdaptConfig {
        eval_episodes: 4,
        eval_max_steps: 300,
        fine_tune_updates: 50,
        fine_tune_learning_starts: 128,
        fine_tune_num_envs: 2,
        fine_tune_buffer_size: 5000,
        domain_eval_goals: 4,
        domain_eval_starts: 3,
        domain_transfer_updates: 100,
        domain_scratch_updates: 100,
        domain_learning_starts: 128,
        domain_num_envs: 2,
        domain_buffer_size: 5000,
        ..AdaptConfig::default()
    }
}

#[test]
fn a_new_domain_is_adapted_from_its_map_once_and_known_after() {
    let dir = tempfile::Builder::new()
        .prefix("gdgr-adapter-domains-")
        .tempdir()
        .unwrap();
    let state = dir.path();
    let store = Store::open(state).unwrap();
    let primary =
        Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), tiny()).unwrap();
    let mut domains = Domains::new(primary);
    let maze = Maze::from_file(&root().join("config/mazes/two_corridors.txt")).unwrap();
    let hash = gdgr_core::dynamics_hash(&maze, &EnvConfig::default());
    let goals = [
        maze.cell_center(Cell::new(7, 1)),
        maze.cell_center(Cell::new(1, 3)),
    ];
    let task = |id| {
        GrTask::new(id, hash, &goals, GrTaskOptions::default())
            .unwrap()
            .with_maze(&maze)
            .unwrap()
    };
    // without its map, a domain the store does not know is refused, every goal
    let bare = GrTask::new(1, hash, &goals, GrTaskOptions::default()).unwrap();
    let r = handle_adapt(&store, &mut domains, state, &bare).unwrap();
    assert!(
        r.decisions()
            .iter()
            .all(|d| d.refusal() == Ok(Some(RefusalReason::UnknownDomain)))
    );
    assert_eq!(r.domain.decision, DomainReport::NONE);
    // a map that is not the task's domain is refused too
    let mut other = task(2);
    other.domain_hash ^= 1;
    let r = handle_adapt(&store, &mut domains, state, &other).unwrap();
    assert!(
        r.decisions()
            .iter()
            .all(|d| d.refusal() == Ok(Some(RefusalReason::UnknownDomain)))
    );
    // with it: decided now, goals adapted in the new domain
    let r = handle_adapt(&store, &mut domains, state, &task(3)).unwrap();
    assert_eq!(r.domain.cache_hit, 0, "{:?}", r.domain);
    assert!(
        [
            DomainReport::ZERO_SHOT,
            DomainReport::TRANSFER,
            DomainReport::FROM_SCRATCH
        ]
        .contains(&r.domain.decision),
        "{:?}",
        r.domain
    );
    assert!(r.domain.eval_episodes >= 12 && r.domain.elapsed_micros > 0);
    for d in r.decisions() {
        assert_ne!(d.kind(), Ok(DecisionKind::Refused), "{d:?}");
    }
    let a = store.adapted(3).unwrap().unwrap();
    assert_eq!(a.task.domain, DomainId(hash));
    let export = gdgr_store::domain_export_dir(state, DomainId(hash));
    assert_eq!(
        std::fs::read_to_string(export.join(gdgr_store::DOMAIN_MAZE_FILE)).unwrap(),
        maze.to_ascii()
    );
    assert!(export.join("policy.json").is_file());
    // the next task of the domain: known, no measurement
    let r2 = handle_adapt(&store, &mut domains, state, &task(4)).unwrap();
    assert_eq!(
        (r2.domain.cache_hit, r2.domain.decision),
        (1, r.domain.decision)
    );
    assert_eq!(r2.domain.eval_episodes, 0);
    for d in r2.decisions() {
        assert_eq!(d.kind(), Ok(DecisionKind::CacheHit), "{d:?}");
    }
    // a fresh adapter on the same store (a restart): known from the store
    let mut again = Domains::new(
        Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), tiny()).unwrap(),
    );
    let r3 = handle_adapt(&store, &mut again, state, &task(5)).unwrap();
    assert_eq!(
        (r3.domain.cache_hit, r3.domain.decision),
        (1, r.domain.decision)
    );
    // the primary domain: known, imported
    let four = GrTask::new(
        6,
        again.primary.0,
        &[[-4.0, 4.0], [4.0, -4.0]],
        GrTaskOptions::default(),
    )
    .unwrap();
    let r4 = handle_adapt(&store, &mut again, state, &four).unwrap();
    assert_eq!(
        (r4.domain.cache_hit, r4.domain.decision),
        (1, DomainReport::IMPORTED)
    );
}
