//! The policy input: the local encoder's features on hand-made mazes, the global input unchanged
//! for the shipped policy, a local policy through save/load and packing with its encoder, and
//! a short learning run with the local input.

use std::path::PathBuf;

use gdgr_core::{Cell, EnvConfig, Maze};
use gdgr_learn::encoder::{Encoder, InputKind, LocalEncoder, LocalSpec, PATH_LENGTH_SCALE};
use gdgr_learn::{InputScaling, LearnerConfig, Policy, PolicyGoalModel, Trainer, evaluate};
use gdgr_recognize::model::GoalModel;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A corridor around a wall: from (1,3) to (3,3) the way is up, along the top and down again.
const AROUND: &str = "\
#######
#.....#
#.###.#
#.#...#
#######
";

fn centre(m: &Maze, x: usize, y: usize) -> [f32; 2] {
    m.cell_center(Cell::new(x, y))
}

#[test]
fn waypoints_follow_the_shortest_path_without_cutting_corners() {
    let m = Maze::parse("around", AROUND).unwrap();
    let e = LocalEncoder::new(
        LocalSpec {
            patch_radius: 1,
            waypoints: 2,
        },
        &m,
    );
    let (ball, goal) = (centre(&m, 1, 3), centre(&m, 3, 3));
    let (wps, len) = e.waypoints(ball, goal, 3);
    // up, not right into the wall, and not diagonally past the wall's corner
    assert_eq!(
        wps,
        vec![centre(&m, 1, 2), centre(&m, 1, 1), centre(&m, 2, 1)]
    );
    // (1,3) -> (1,1): 2, along the top to (5,1): 4, down to (5,3): 2, left to (3,3): 2
    assert_eq!(len, Some(10.0));
    // from the other end the path runs the other way round
    let (wps, _) = e.waypoints(goal, ball, 1);
    assert_eq!(wps, vec![centre(&m, 4, 3)]);

    // the features: velocity / 5, goal offset / 4 (clipped), in-cell offset, waypoint
    // offsets in cells, path length, then the 3 x 3 patch row by row from the top
    let obs = [ball[0] + 0.2, ball[1] - 0.1, 2.5, -1.0];
    let mut f = vec![0.0; e.spec().input_dim()];
    e.write(&obs, &goal, &mut f);
    let near = |a: f32, b: f32| (a - b).abs() < 1e-5;
    let want = [
        0.5,
        -0.2,
        (goal[0] - obs[0]) / 4.0,
        (goal[1] - obs[1]) / 4.0,
        0.2,
        -0.1,
        -0.2,
        1.1,
        -0.2,
        2.1,
        (11.0f32).ln() / (1.0 + PATH_LENGTH_SCALE).ln(),
    ];
    for (i, w) in want.iter().enumerate() {
        assert!(near(f[i], *w), "feature {i}: {} != {w} ({f:?})", f[i]);
    }
    assert_eq!(&f[11..], &[1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
}

#[test]
fn a_diagonal_step_is_taken_in_the_open_and_the_goal_cell_points_at_the_goal() {
    let m = Maze::parse("open", "####\n#..#\n#..#\n####\n").unwrap();
    let e = LocalEncoder::new(
        LocalSpec {
            patch_radius: 2,
            waypoints: 2,
        },
        &m,
    );
    let goal = [centre(&m, 2, 2)[0] + 0.1, centre(&m, 2, 2)[1] + 0.2];
    let (wps, len) = e.waypoints(centre(&m, 1, 1), goal, 2);
    // one diagonal step into the goal's cell: the waypoint is the goal itself
    assert_eq!(wps, vec![goal, goal]);
    assert_eq!(len, Some(1.4));
    // in the goal's cell the path is empty
    assert_eq!(e.waypoints(goal, goal, 1).1, Some(0.0));
    // a ball pressed into a wall cell stands for the nearest free cell; outside the map the
    // patch reads walls
    let mut f = vec![0.0; e.spec().input_dim()];
    e.write(&[-1.9, 1.9, 0.0, 0.0], &goal, &mut f);
    assert!(f.iter().all(|v| v.is_finite()));
    let patch = &f[f.len() - 25..];
    assert_eq!(
        patch.iter().filter(|&&w| w == 1.0).count(),
        25 - 4,
        "{patch:?}"
    );
}

#[test]
fn an_unreachable_goal_reads_as_unreachable() {
    let m = Maze::parse("split", "#####\n#.#.#\n#####\n").unwrap();
    let e = LocalEncoder::new(
        LocalSpec {
            patch_radius: 0,
            waypoints: 1,
        },
        &m,
    );
    let (a, b) = (centre(&m, 1, 1), centre(&m, 3, 1));
    assert_eq!(e.waypoints(a, b, 1), (vec![b], None));
    let mut f = vec![0.0; e.spec().input_dim()];
    e.write(&[a[0], a[1], 0.0, 0.0], &b, &mut f);
    assert_eq!(f[8], 1.5, "{f:?}");
}

#[test]
fn the_shipped_global_policy_loads_and_acts_as_before() {
    let (p, meta) = Policy::load(root().join("policies/four_rooms")).unwrap();
    assert_eq!(meta.config.input, InputKind::Global);
    let Encoder::Global(s) = &p.encoder else {
        panic!("the shipped policy has a global input")
    };
    assert_eq!(*s, meta.scaling);
    assert_eq!(
        *s,
        InputScaling::for_maze(&Maze::builtin("four_rooms").unwrap(), true)
    );
    // its actions are the actor's on the scaled features, bit for bit, in any maze
    let medium = Maze::builtin("medium").unwrap();
    let (o, g) = ([1.2, -0.7, 0.4, -0.3], [-2.5, 2.0]);
    let mut x = vec![0.0; s.input_dim()];
    s.write(&o, &g, &mut x);
    let host = gdgr_learn::host_actor::HostActor::new(&p.actor);
    let direct = gdgr_learn::ActorOut::rows(&host.forward(&x, 1), p.log_std_min, p.log_std_max)
        .next()
        .unwrap();
    let via = p.forward_host(&host, &[o], &[g])[0];
    assert_eq!(via, direct);
    assert_eq!(
        p.for_maze(&medium).forward(&[o], &[g]),
        p.forward(&[o], &[g])
    );
    // and the layout id its weights were published with
    let w = p.actor_weights();
    assert_eq!(
        w.layout_id,
        gdgr_learn::actor_layout_id(&p.encoder, &[128, 128])
    );
}

fn local_cfg() -> LearnerConfig {
    LearnerConfig {
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        learning_starts: 256,
        batch_size: 64,
        num_envs: 4,
        ..LearnerConfig::transfer()
    }
}

#[test]
fn a_local_policy_round_trips_with_its_encoder_and_acts_in_the_maze_it_is_given() {
    let spec = gdgr_core::MazeGenSpec::default();
    let trained = gdgr_core::maze::generate(&spec, 5).unwrap();
    let other = Maze::builtin("medium").unwrap();
    let mut t = Trainer::new(local_cfg(), trained.clone(), EnvConfig::default(), 3).unwrap();
    t.run_updates(50, &mut |_| {}).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("local");
    t.export_policy(&dir, None).unwrap();
    let (p, meta) = Policy::load(&dir).unwrap();
    assert_eq!(meta.config.input, InputKind::Local);
    let Encoder::Local(l) = &p.encoder else {
        panic!("a local policy loads with a local encoder")
    };
    // loaded for the maze its metadata names
    assert_eq!(l.maze().to_ascii(), trained.to_ascii());
    let (o, g) = (
        [
            trained.cell_center(trained.free_cells()[0])[0],
            trained.cell_center(trained.free_cells()[0])[1],
            0.1,
            0.0,
        ],
        trained.cell_center(*trained.free_cells().last().unwrap()),
    );
    assert_eq!(p.forward(&[o], &[g]), t.policy().forward(&[o], &[g]));
    // through the store's packing: the same policy, the same encoder
    let bytes = gdgr_learn::pack_policy_dir(&dir).unwrap();
    let dir2 = tmp.path().join("unpacked");
    gdgr_learn::unpack_policy_to_dir(&bytes, &dir2).unwrap();
    let (p2, _) = Policy::load(&dir2).unwrap();
    assert_eq!(p2.forward(&[o], &[g]), p.forward(&[o], &[g]));
    // declared for another domain (zero-shot), it loads with that domain's maze
    let meta3 = gdgr_learn::for_domain(&meta, &other, &EnvConfig::default(), "test");
    let dir3 = tmp.path().join("other");
    p.save(&dir3, &meta3).unwrap();
    let (p3, _) = Policy::load(&dir3).unwrap();
    let Encoder::Local(l3) = &p3.encoder else {
        panic!()
    };
    assert_eq!(l3.maze().to_ascii(), other.to_ascii());
    let (o2, g2) = ([-2.5, 2.5, 0.0, 0.0], [2.5, -2.5]);
    assert_eq!(
        p3.forward(&[o2], &[g2]),
        p.for_maze(&other).forward(&[o2], &[g2])
    );
    assert_ne!(
        p3.forward(&[o2], &[g2]),
        p.forward(&[o2], &[g2]),
        "the maze matters"
    );
    // the recognizer's model reads the maze it is built for
    let model = PolicyGoalModel::new(p.clone(), &meta, other.clone());
    let mut a = [[0.0f32; 2]; 1];
    model.mean_action(o2, &[g2], &mut a).unwrap();
    let want = p.for_maze(&other).act(&[o2], &[g2])[0];
    assert!(
        (a[0][0] - want[0]).abs() < 1e-4 && (a[0][1] - want[1]).abs() < 1e-4,
        "{a:?} {want:?}"
    );
    // the layout id names the local feature set, the same in every maze
    assert_eq!(p3.actor_weights().layout_id, p.actor_weights().layout_id);
}

#[test]
fn training_across_mazes_needs_the_local_input_and_resumes_with_its_mazes() {
    let spec = gdgr_core::MazeGenSpec::default();
    let mazes: Vec<Maze> = (1..=3)
        .map(|s| gdgr_core::maze::generate(&spec, s).unwrap())
        .collect();
    let global = LearnerConfig {
        input: InputKind::Global,
        ..local_cfg()
    };
    let e = Trainer::new(global, mazes[0].clone(), EnvConfig::default(), 1)
        .unwrap()
        .with_training_mazes(mazes[1..].to_vec())
        .err()
        .unwrap();
    assert!(e.to_string().contains("local"), "{e}");
    let too_many = Trainer::new(local_cfg(), mazes[0].clone(), EnvConfig::default(), 1)
        .unwrap()
        .with_training_mazes(vec![mazes[1].clone(); 4])
        .err()
        .unwrap();
    assert!(too_many.to_string().contains("num_envs"), "{too_many}");
    let tmp = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(local_cfg(), mazes[0].clone(), EnvConfig::default(), 1)
        .unwrap()
        .with_training_mazes(mazes[1..].to_vec())
        .unwrap()
        .with_run_dir(tmp.path())
        .unwrap();
    t.run_updates(20, &mut |_| {}).unwrap();
    t.checkpoint().unwrap();
    let r = Trainer::resume(tmp.path()).unwrap();
    let names: Vec<&str> = r.training_mazes().iter().map(|m| m.name()).collect();
    assert_eq!(names, ["gen-2", "gen-3"]);
    assert_eq!(r.updates(), 20);
}

/// The local input learns: on a generated maze, success on 100 fixed pairs rises from a
/// random policy's to most of them within a few thousand updates.
#[test]
fn success_rises_with_the_local_input_on_a_generated_maze() {
    let spec = gdgr_core::MazeGenSpec::default();
    let maze = gdgr_core::maze::generate(&spec, 42).unwrap();
    let cfg = LearnerConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        learning_starts: 2000,
        batch_size: 128,
        num_envs: 8,
        train_episode_steps: 200,
        eval_every: 0,
        ..LearnerConfig::transfer()
    };
    let env = EnvConfig::default();
    let mut t = Trainer::new(cfg, maze.clone(), env.clone(), 7).unwrap();
    let before = evaluate(&t.policy(), &maze, &env, 100, 99)
        .unwrap()
        .success_rate;
    t.run_updates(3000, &mut |_| {}).unwrap();
    let after = evaluate(&t.policy(), &maze, &env, 100, 99)
        .unwrap()
        .success_rate;
    eprintln!("local input on gen-42: success {before:.2} -> {after:.2} after 3000 updates");
    assert!(after >= 0.7 && after >= before + 0.3, "{before} -> {after}");
}
