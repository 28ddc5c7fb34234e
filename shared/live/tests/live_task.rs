//! The recognizer's per-task logic in one process (no IPC): same answer as the offline library,
//! skipped observations counted, refusals named, goals split over several policies scored as
//! with one.

use std::path::{Path, PathBuf};

use gdgr_core::{Goal, Maze};
use gdgr_live::{LiveTask, Models, TaskRefusal};
use gdgr_msg::{FeedObservation as Wire, RecognitionTask, TaskRejection};
use gdgr_recognize::{
    RecognizerConfig, expert_trace, gr_libs_tasks, recognize_trace_in_maze,
    trace::sorted_random_subset,
};
use rand::SeedableRng;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn models(state: &Path) -> Models {
    Models::open(state, &root().join("policies/four_rooms")).unwrap()
}

/// A fresh state directory, removed when the returned guard drops (also when the test fails).
fn tmp(tag: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("gdgr-recognizer-{tag}-"))
        .tempdir()
        .unwrap()
}

fn wire(task: u64, obs: &[gdgr_recognize::Observation]) -> Vec<Wire> {
    obs.iter()
        .enumerate()
        .map(|(i, o)| {
            let flags = if i + 1 == obs.len() {
                Wire::END_OF_TRACE
            } else {
                0
            };
            Wire::new(task, o.step.unwrap(), o.state, o.action, flags).unwrap()
        })
        .collect()
}

#[test]
fn live_task_matches_the_offline_library_and_counts_skips() {
    let state_dir = tmp("match");
    let state = state_dir.path();
    let m = models(state);
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[2];
    let goals: Vec<Goal> = task.goal_points(&maze);
    let truth = 1;
    let trace = expert_trace(&maze, task.start_point(&maze), goals[truth].0, 0.1, 5, 1000).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let gappy = sorted_random_subset(&trace.observations(), 0.5, &mut rng).unwrap();
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let hash = m.domain_hash();
    for (flags, obs) in [
        (0, trace.observations()),
        (0, gappy.clone()),
        (RecognitionTask::STATES_ONLY, gappy),
    ] {
        let t = RecognitionTask::new(1, hash, &g, &vec![0; g.len()], Some(truth as u32), 7, flags)
            .unwrap();
        let mut live = LiveTask::new(&t, &m).unwrap();
        let mut feed = wire(1, &obs);
        // an out-of-map observation in the middle, and one of another task
        let mut bad = feed[feed.len() / 2];
        bad.state[0] = 40.0;
        feed.insert(feed.len() / 2, bad);
        let mut other = feed[3];
        other.task_id = 2;
        feed.insert(4, other);
        let mut last = None;
        for o in &feed {
            if let Ok(p) = live.observe(o) {
                last = Some(p);
            }
        }
        assert_eq!(live.n_rejected(), 2, "flags {flags}");
        assert_eq!(live.n_observations(), obs.len());
        let offline_obs: Vec<_> = if flags == RecognitionTask::STATES_ONLY {
            obs.iter().map(|o| o.without_action()).collect()
        } else {
            obs.clone()
        };
        let model = m.task_model(&vec![0; g.len()]).unwrap();
        // the feed's last sample is END_OF_TRACE: the offline run ends the trace too
        let off = recognize_trace_in_maze(
            &maze,
            &model,
            &goals,
            &offline_obs,
            true,
            &RecognizerConfig::for_observed_agents(),
            Some(truth),
        )
        .unwrap();
        let p = last.unwrap();
        assert_eq!(p.argmax as usize, off.argmax);
        for (a, b) in p.probabilities().iter().zip(&off.posterior) {
            assert!((*a as f64 - b).abs() < 1e-5, "{a} vs {b}");
        }
        let out = live.outcome().unwrap();
        assert_eq!(out.n_observations, obs.len() as u64);
        assert_eq!(out.n_rejected, 2);
        assert_eq!(out.adaptation_micros, 7);
        assert_eq!(out.recognized_goal as usize, off.argmax);
        if let Some(s) = off.stable_from.filter(|_| off.argmax == truth) {
            assert_eq!(out.settled_after as usize, s.observation + 1);
        }
    }
}

#[test]
fn refusals_name_the_problem() {
    let state_dir = tmp("refuse");
    let state = state_dir.path();
    let m = models(state);
    let g = [[-3.0f32, 3.0], [2.0, -2.0]];
    let t = RecognitionTask::new(1, m.domain_hash() ^ 1, &g, &[0, 0], None, 0, 0).unwrap();
    assert!(matches!(
        LiveTask::new(&t, &m),
        Err(TaskRefusal::Domain { .. })
    ));
    let e = LiveTask::new(&t, &m).err().unwrap();
    assert_eq!(e.rejection(), TaskRejection::Domain);
    let t = RecognitionTask::new(
        1,
        m.domain_hash(),
        &[[0.0, 0.0], [2.0, -2.0]],
        &[0, 0],
        None,
        0,
        0,
    )
    .unwrap();
    // (0, 0) is the centre cell of four_rooms: a wall
    let e = LiveTask::new(&t, &m).err().unwrap();
    assert!(matches!(e, TaskRefusal::Goals { .. }), "{e}");
    assert_eq!(e.rejection(), TaskRejection::GoalNotFree);
    let t = RecognitionTask::new(1, m.domain_hash(), &g, &[0, 99], None, 0, 0).unwrap();
    let e = LiveTask::new(&t, &m).err().unwrap();
    assert!(e.to_string().contains("policy 99"), "{e}");
    assert_eq!(e.rejection(), TaskRejection::Policy);
}

/// An END_OF_TRACE sample repeating the last step (an end marker, docs/WIRE.md) ends the trace
/// as if the last observation had carried the flag, and is not counted again.
#[test]
fn an_end_marker_ends_the_trace_like_a_flagged_last_observation() {
    let state_dir = tmp("marker");
    let m = models(state_dir.path());
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[2];
    let goals: Vec<Goal> = task.goal_points(&maze);
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let trace = expert_trace(&maze, task.start_point(&maze), g[1], 0.1, 5, 1000).unwrap();
    let t = RecognitionTask::new(1, m.domain_hash(), &g, &vec![0; g.len()], None, 0, 0).unwrap();
    let flagged = wire(1, &trace.observations());
    let mut a = LiveTask::new(&t, &m).unwrap();
    let mut want = None;
    for o in &flagged {
        want = Some(a.observe(o).unwrap());
    }
    let mut b = LiveTask::new(&t, &m).unwrap();
    let mut unflagged = flagged.clone();
    let last = unflagged.last_mut().unwrap();
    last.flags = 0;
    let mut marker = *last;
    for o in &unflagged {
        b.observe(o).unwrap();
    }
    marker.flags = Wire::END_OF_TRACE;
    marker.state = [0.0; 4]; // the marker's state is not used
    let got = b.observe(&marker).unwrap();
    assert_eq!(got, want.unwrap());
    assert_eq!(b.n_observations(), flagged.len());
    assert_eq!(b.n_rejected(), 0);
}

#[test]
fn goals_over_several_policies_score_as_one() {
    // Policy 7 is a copy of the GC policy: a task split over ids 0 and 7 must match the task on 0.
    let state_dir = tmp("mixed");
    let state = state_dir.path();
    let dir = gdgr_store::export_dir(state, 7);
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["actor.bpk", "critic.bpk", "policy.json"] {
        std::fs::copy(root().join("policies/four_rooms").join(f), dir.join(f)).unwrap();
    }
    let m = models(state);
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[4];
    let goals = task.goal_points(&maze);
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let trace = expert_trace(&maze, task.start_point(&maze), g[2], 0.1, 3, 1000).unwrap();
    let ids_mixed: Vec<u64> = (0..g.len())
        .map(|i| if i % 2 == 1 { 7 } else { 0 })
        .collect();
    let mut posts = Vec::new();
    // All on 7: the points the scorer asks about after the goals (its intermediate targets) go
    // to the GC policy in a pass of their own.
    for ids in [vec![0; g.len()], ids_mixed, vec![7; g.len()]] {
        let t = RecognitionTask::new(3, m.domain_hash(), &g, &ids, None, 0, 0).unwrap();
        let mut live = LiveTask::new(&t, &m).unwrap();
        let both = ids.contains(&7) && ids.contains(&0);
        assert_eq!(live.model().passes(), if both { 2 } else { 1 });
        let mut p = None;
        for o in wire(3, &trace.observations()) {
            p = Some(live.observe(&o).unwrap());
        }
        posts.push(p.unwrap());
    }
    for other in &posts[1..] {
        assert_eq!(posts[0].argmax, other.argmax);
        for (a, b) in posts[0].probabilities().iter().zip(other.probabilities()) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}

#[test]
fn implausible_observations_are_skipped_and_counted_as_gdgr_recognize_does() {
    // Observations no ball can be at (inside a wall, a speed of 1e30) are skipped with the
    // check of gdgr recognize's reader (gdgr_core::trajectory::implausible_state), counted per
    // reason and as rejected in the outcome; the posterior is unchanged by them, and the answer
    // is the one without them.
    let state_dir = tmp("implausible");
    let m = models(state_dir.path());
    let maze = Maze::load("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[2];
    let goals: Vec<Goal> = task.goal_points(&maze);
    let trace = expert_trace(&maze, task.start_point(&maze), goals[0].0, 0.1, 5, 1000).unwrap();
    let obs = trace.observations();
    let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let t = RecognitionTask::new(5, m.domain_hash(), &g, &vec![0; g.len()], None, 0, 0).unwrap();
    let plain = {
        let mut live = LiveTask::new(&t, &m).unwrap();
        let mut last = None;
        for o in wire(5, &obs) {
            last = Some(live.observe(&o).unwrap());
        }
        assert_eq!(live.n_implausible(), (0, 0));
        last.unwrap()
    };
    let mut feed = wire(5, &obs);
    let mid = feed.len() / 2;
    // (0, 4) is inside the wall between the two upper rooms of four_rooms
    let mut in_wall = feed[mid];
    in_wall.state[0] = 0.0;
    in_wall.state[1] = 4.0;
    let mut fast = feed[mid];
    fast.state[2] = 1e30;
    let mut nan_speed = feed[mid];
    nan_speed.state[3] = f32::NAN;
    assert!(gdgr_core::trajectory::implausible_state(&maze, in_wall.state).is_some());
    for (i, o) in [in_wall, fast, nan_speed, in_wall].into_iter().enumerate() {
        feed.insert(mid + i, o);
    }
    let mut live = LiveTask::new(&t, &m).unwrap();
    let mut last = None;
    for (i, o) in feed.iter().enumerate() {
        let p = live.observe(o).unwrap();
        if (mid..mid + 4).contains(&i) {
            assert_eq!(Some(p), last, "observation {i}: the posterior is unchanged");
        }
        last = Some(p);
    }
    assert_eq!(live.n_implausible(), (2, 2));
    assert_eq!(live.n_rejected(), 4);
    assert_eq!(live.n_observations(), obs.len());
    let p = last.unwrap();
    assert_eq!(p.probabilities(), plain.probabilities());
    let out = live.outcome().unwrap();
    assert_eq!(out.n_rejected, 4);
    assert_eq!(out.n_observations, obs.len() as u64);
}

/// A task of another domain is scored with that domain's exported GC policy and map: its
/// goals are checked against its own maze, and an observation in a wall of *its* maze is
/// skipped as implausible while a position that is a wall only in the primary map is not.
#[test]
fn a_task_of_another_domain_uses_its_exported_policy_and_its_own_maze() {
    let state_dir = tmp("other-domain");
    let state = state_dir.path();
    let m = models(state);
    let empty = Maze::builtin("empty").unwrap();
    let env = gdgr_core::EnvConfig::default();
    let hash = gdgr_core::dynamics_hash(&empty, &env);
    let g = vec![[0.0, 4.0], [-4.0, -4.0]]; // (0, 4) is a wall of four_rooms, free here
    let t = RecognitionTask::new(8, hash, &g, &[0, 0], None, 0, 0).unwrap();
    // not exported yet: refused as an unknown domain
    let e = LiveTask::new(&t, &m)
        .err()
        .expect("an unknown domain is refused");
    assert_eq!(e.rejection(), TaskRejection::Domain, "{e}");
    // the store owner's export: the four_rooms policy declared for the empty map
    let dir = gdgr_store::domain_export_dir(state, gdgr_store::DomainId(hash));
    let (p, meta) = gdgr_learn::Policy::load(root().join("policies/four_rooms")).unwrap();
    let meta = gdgr_learn::for_domain(&meta, &empty, &env, "test: zero-shot");
    let bytes = gdgr_learn::pack_policy(&p, &meta).unwrap();
    gdgr_learn::unpack_policy_to_dir(&bytes, &dir).unwrap();
    let mut live = LiveTask::new(&t, &m).unwrap();
    let ok = Wire::new(8, 0, [0.0, 3.0, 0.0, 0.0], Some([0.1, 0.1]), 0).unwrap();
    live.observe(&ok).unwrap();
    let wall = Wire::new(8, 1, [0.0, 5.2, 0.0, 0.0], Some([0.1, 0.1]), 0).unwrap(); // the outer wall
    live.observe(&wall).unwrap();
    let primary_wall = Wire::new(8, 2, [0.0, 4.0, 0.0, 0.0], Some([0.1, 0.1]), 0).unwrap();
    live.observe(&primary_wall).unwrap();
    assert_eq!(
        live.n_implausible(),
        (1, 0),
        "only the wall of the task's own maze"
    );
    assert_eq!(live.n_rejected(), 1);
}
