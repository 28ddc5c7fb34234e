//! Behaviour of the simulator: dynamics, clipping, bad input, resets, determinism, batching.

use gdgr_core::consts::{
    ACTION_GEAR, BALL_MASS, BALL_RADIUS, DT, JOINT_DAMPING, MIN_START_GOAL_DISTANCE, RESET_NOISE,
    VELOCITY_LIMIT,
};
use gdgr_core::{EnvConfig, GoalMode, Maze, StartMode};
use gdgr_sim::{BatchEnv, Obs, Physics, PointMazeEnv, SimError};
use proptest::prelude::*;

fn four_rooms() -> Maze {
    Maze::builtin("four_rooms").unwrap()
}

/// MuJoCo's discrete free flight (Euler, implicit damping, clipping) in f64.
fn free_flight_reference(x: &mut [f64; 2], v: &mut [f64; 2], a: [f32; 2]) {
    let (m, b, h) = (
        f64::from(BALL_MASS),
        f64::from(JOINT_DAMPING),
        f64::from(DT),
    );
    let vl = f64::from(VELOCITY_LIMIT);
    for k in 0..2 {
        let f = f64::from(ACTION_GEAR) * f64::from(a[k]).clamp(-1.0, 1.0);
        v[k] = (v[k].clamp(-vl, vl) + h * f / m) / (1.0 + h * b / m);
        x[k] += h * v[k];
    }
}

#[test]
fn free_flight_matches_the_closed_form() {
    // The parity data's first step: from rest with ax = 0.747106891, vx = 0.177933851
    // (MuJoCo's mass of a 0.1 m sphere at density 1000; BALL_MASS is its f32 rounding). MuJoCo
    // received the action as f32 (Gymnasium's float32 action space), as this simulator does.
    let m = 4.0 / 3.0 * std::f64::consts::PI * 0.1f64.powi(3) * 1000.0;
    assert!((f64::from(BALL_MASS) - m).abs() < 1e-6);
    let a = f64::from(0.747_106_891_f64 as f32);
    let v1 = (0.01 * 100.0 * a / m) / (1.0 + 0.01 / m);
    assert!((v1 - 0.177933851).abs() < 1e-9, "{v1}");

    let maze = Maze::builtin("empty").unwrap();
    let mut p = Physics::new(&maze);
    p.set_state([0.0, 0.0], [0.0, 0.0]).unwrap();
    let (mut x, mut v) = ([0.0f64; 2], [0.0f64; 2]);
    let mut worst = [0.0f64; 2];
    for k in 0..300 {
        let t = k as f32;
        let a = [0.9 * (t / 20.0).sin(), 0.7 * (t / 13.0).cos()];
        free_flight_reference(&mut x, &mut v, a);
        let s = p.step(a).unwrap();
        assert!(
            maze.distance_to_walls([x[0] as f32, x[1] as f32]) > 0.2,
            "the reference touched a wall"
        );
        worst[0] = worst[0].max((f64::from(s[0]) - x[0]).hypot(f64::from(s[1]) - x[1]));
        worst[1] = worst[1].max((f64::from(s[2]) - v[0]).hypot(f64::from(s[3]) - v[1]));
    }
    println!(
        "free flight: max position error {:.2e} m, velocity {:.2e} m/s over 300 steps",
        worst[0], worst[1]
    );
    // f32 rounding only (positions of a few metres: ulp ~ 2e-7).
    assert!(
        worst[0] < 5e-6,
        "position error {:e} m after 300 free steps",
        worst[0]
    );
    assert!(worst[1] < 5e-6, "velocity error {:e} m/s", worst[1]);
}

#[test]
fn velocity_is_clipped_before_the_step() {
    let mut p = Physics::new(&four_rooms());
    p.set_state([-2.0, 2.0], [12.0, -30.0]).unwrap();
    let s = p.step([0.0, 0.0]).unwrap();
    let (mut x, mut v) = ([-2.0f64, 2.0], [12.0f64, -30.0]);
    free_flight_reference(&mut x, &mut v, [0.0, 0.0]);
    assert!(
        (f64::from(s[2]) - v[0]).abs() < 1e-6 && (f64::from(s[3]) - v[1]).abs() < 1e-6,
        "{s:?} vs {v:?}"
    );
    assert!(s[2] < VELOCITY_LIMIT && s[3] > -VELOCITY_LIMIT);
    assert!((f64::from(s[0]) - x[0]).abs() < 1e-6 && (f64::from(s[1]) - x[1]).abs() < 1e-6);
    // After a push the velocity may exceed the limit (MuJoCo clips before, not after, a step).
    p.set_state([-2.0, 2.0], [5.0, 0.0]).unwrap();
    assert!(p.step([1.0, 0.0]).unwrap()[2] > VELOCITY_LIMIT);
}

#[test]
fn actions_are_clipped() {
    let maze = four_rooms();
    let (mut a, mut b) = (Physics::new(&maze), Physics::new(&maze));
    a.set_state([-2.0, 2.0], [0.5, 0.0]).unwrap();
    b.set_state([-2.0, 2.0], [0.5, 0.0]).unwrap();
    for _ in 0..20 {
        assert_eq!(a.step([3.0, -7.0]).unwrap(), b.step([1.0, -1.0]).unwrap());
    }
    assert_eq!(
        a.step([f32::MAX, f32::MIN]).unwrap(),
        b.step([1.0, -1.0]).unwrap()
    );
}

#[test]
fn non_finite_actions_are_refused_and_change_nothing() {
    let maze = four_rooms();
    let mut p = Physics::new(&maze);
    p.set_state([-3.0, 3.0], [1.0, -1.0]).unwrap();
    let before = p.state();
    for bad in [
        [f32::NAN, 0.0],
        [0.0, f32::INFINITY],
        [f32::NEG_INFINITY, f32::NAN],
    ] {
        let e = p.step(bad).unwrap_err();
        assert!(
            matches!(e, SimError::NonFiniteAction { world: 0, .. }),
            "{e}"
        );
        assert!(
            e.to_string().contains("world 0") && e.to_string().contains("not finite"),
            "{e}"
        );
        assert_eq!(p.state(), before);
    }
    let mut env = PointMazeEnv::new(&maze, EnvConfig::default(), 1).unwrap();
    let obs = env.obs();
    assert!(env.step([f32::NAN, 1.0]).is_err());
    assert_eq!((env.obs(), env.steps()), (obs, 0));

    let mut batch = BatchEnv::new(&maze, EnvConfig::default(), 3, 1).unwrap();
    let obs: Vec<Obs> = batch.observations().to_vec();
    let e = batch
        .step(&[[0.0, 0.0], [0.0, 0.0], [0.0, f32::NAN]])
        .unwrap_err();
    assert!(e.to_string().contains("world 2"), "{e}");
    let e = batch.step(&[[0.0, 0.0]]).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::WrongLength {
                expected: 3,
                got: 1,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(batch.observations(), &obs[..]);
    assert_eq!(batch.steps(0).unwrap(), 0);
}

#[test]
fn bad_points_are_refused_by_name() {
    let maze = four_rooms();
    let mut p = Physics::new(&maze);
    for (pos, needle) in [
        ([0.0, 4.0], "inside a wall"),
        ([9.0, 0.0], "outside"),
        ([f32::NAN, 0.0], "not finite"),
    ] {
        let e = p.set_state(pos, [0.0, 0.0]).unwrap_err().to_string();
        assert!(e.contains("position") && e.contains(needle), "{e}");
    }
    assert!(
        p.set_state([-4.0, 4.0], [f32::INFINITY, 0.0])
            .unwrap_err()
            .to_string()
            .contains("velocity")
    );
    // Overlapping a wall is a valid (mid-contact) state; the centre inside one is not.
    p.set_state([-4.45, 4.0], [0.0, 0.0]).unwrap();
    assert!((p.penetration() - 0.05).abs() < 1e-6, "{}", p.penetration());
    assert!(p.set_state([-4.55, 4.0], [0.0, 0.0]).is_err());

    let mut env = PointMazeEnv::new(&maze, EnvConfig::default(), 1).unwrap();
    let e = env
        .reset_to([-4.0, 4.0], [0.0, 4.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("goal") && e.contains("inside a wall"), "{e}");
    let e = env
        .reset_to([-4.45, 4.0], [2.0, 2.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("start"), "{e}");
    assert!(
        env.set_goal([12.0, 0.0])
            .unwrap_err()
            .to_string()
            .contains("outside")
    );
    let mut batch = BatchEnv::new(&maze, EnvConfig::default(), 2, 1).unwrap();
    assert!(matches!(
        batch.reset_world(2, None, None),
        Err(SimError::WorldIndex { index: 2, len: 2 })
    ));
    assert!(BatchEnv::new(&maze, EnvConfig::default(), 0, 1).is_err());
    let bad = EnvConfig {
        success_threshold: -1.0,
        ..Default::default()
    };
    assert!(
        PointMazeEnv::new(&maze, bad, 1)
            .unwrap_err()
            .to_string()
            .contains("success_threshold")
    );
    // No start can ever be 0.5 m from a fixed goal on the fixed start without noise.
    let stuck = EnvConfig {
        start: StartMode::Fixed([-4.0, 4.0]),
        goal: GoalMode::Fixed([-4.0, 4.0]),
        reset_noise: 0.0,
        ..Default::default()
    };
    assert!(
        PointMazeEnv::new(&maze, stuck, 1)
            .unwrap_err()
            .to_string()
            .contains("start")
    );
}

#[test]
fn resets_follow_the_rules() {
    let maze = four_rooms();
    let centres: Vec<[f32; 2]> = maze
        .free_cells()
        .iter()
        .map(|c| maze.cell_center(*c))
        .collect();
    let near_centre = |p: [f32; 2]| {
        centres
            .iter()
            .any(|c| (p[0] - c[0]).abs() <= RESET_NOISE && (p[1] - c[1]).abs() <= RESET_NOISE)
    };
    let mut env = PointMazeEnv::new(&maze, EnvConfig::default(), 42).unwrap();
    let (mut max_noise, mut goals) = (0.0f32, std::collections::HashSet::new());
    for _ in 0..2000 {
        let o = env.reset();
        let (s, g) = (o.achieved_goal, o.desired_goal);
        assert_eq!(env.steps(), 0);
        assert_eq!([o.observation[2], o.observation[3]], [0.0, 0.0]);
        assert!(
            (s[0] - g[0]).hypot(s[1] - g[1]) > MIN_START_GOAL_DISTANCE,
            "start {s:?} goal {g:?}"
        );
        assert!(near_centre(s) && near_centre(g), "start {s:?} goal {g:?}");
        assert!(
            maze.check_free("start", s, BALL_RADIUS).is_ok()
                && maze.check_free("goal", g, 0.0).is_ok()
        );
        let c = maze.cell_center(maze.world_to_cell(g).unwrap());
        max_noise = max_noise.max((g[0] - c[0]).abs()).max((g[1] - c[1]).abs());
        goals.insert(maze.world_to_cell(g).unwrap());
    }
    assert!(
        max_noise > 0.2 && max_noise <= RESET_NOISE,
        "goal noise reached {max_noise}"
    );
    assert_eq!(
        goals.len(),
        centres.len(),
        "every free cell is a goal sometime"
    );

    // Fixed start and goal: the goal is exact, the start is the fixed cell plus noise.
    let cfg = EnvConfig {
        start: StartMode::Fixed([-4.0, 4.0]),
        goal: GoalMode::Fixed([4.0, -4.0]),
        ..Default::default()
    };
    let mut env = PointMazeEnv::new(&maze, cfg, 1).unwrap();
    for _ in 0..100 {
        let o = env.reset();
        assert_eq!(o.desired_goal, [4.0, -4.0]);
        assert!(
            (o.achieved_goal[0] + 4.0).abs() <= RESET_NOISE
                && (o.achieved_goal[1] - 4.0).abs() <= RESET_NOISE
        );
    }
    // A fixed start near a random goal: goals are redrawn, the rule holds.
    let cfg = EnvConfig {
        start: StartMode::Fixed([-4.0, 4.0]),
        ..Default::default()
    };
    let mut env = PointMazeEnv::new(&maze, cfg, 5).unwrap();
    for _ in 0..500 {
        let o = env.reset();
        let (s, g) = (o.achieved_goal, o.desired_goal);
        assert!((s[0] - g[0]).hypot(s[1] - g[1]) > MIN_START_GOAL_DISTANCE);
    }
    // Exact reset: no noise.
    let o = env.reset_to([-3.0, 3.0], [2.0, -2.0]).unwrap();
    assert_eq!(
        (o.achieved_goal, o.desired_goal),
        ([-3.0, 3.0], [2.0, -2.0])
    );
}

#[test]
fn same_seed_same_outcome() {
    let maze = four_rooms();
    let run = |seed: u64| {
        let mut env = PointMazeEnv::new(
            &maze,
            EnvConfig {
                max_episode_steps: 30,
                ..Default::default()
            },
            seed,
        )
        .unwrap();
        let mut trace = Vec::new();
        for k in 0..300u32 {
            let a = [
                ((k * 7) % 11) as f32 / 5.0 - 1.0,
                ((k * 3) % 7) as f32 / 3.0 - 1.0,
            ];
            let r = env.step(a).unwrap();
            trace.push(r);
            if r.terminated || r.truncated {
                trace.push(gdgr_sim::StepResult {
                    obs: env.reset(),
                    ..Default::default()
                });
            }
        }
        trace
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn batch_equals_separate_envs_and_does_not_depend_on_n() {
    let maze = four_rooms();
    let cfg = EnvConfig {
        max_episode_steps: 40,
        success_threshold: 1.0,
        ..Default::default()
    };
    let seed = 2024;
    let n = 5;
    let mut batch = BatchEnv::new(&maze, cfg.clone(), n, seed).unwrap();
    let mut small = BatchEnv::new(&maze, cfg.clone(), 2, seed).unwrap();
    let mut envs: Vec<PointMazeEnv> = (0..n)
        .map(|i| PointMazeEnv::with_stream(&maze, cfg.clone(), seed, i as u64).unwrap())
        .collect();
    assert_eq!(
        envs[0].obs(),
        PointMazeEnv::new(&maze, cfg.clone(), seed).unwrap().obs()
    );
    for (i, e) in envs.iter().enumerate() {
        assert_eq!(batch.observations()[i], e.obs());
    }
    let (mut ends, mut successes) = (0, 0);
    for k in 0..400usize {
        let actions: Vec<[f32; 2]> = (0..n)
            .map(|i| {
                let t = (k + 17 * i) as f32;
                [(t / 9.0).sin(), (t / 5.0).cos()]
            })
            .collect();
        let results = batch.step(&actions).unwrap().to_vec();
        let small_results = small.step(&actions[..2]).unwrap().to_vec();
        for i in 0..n {
            let r = envs[i].step(actions[i]).unwrap();
            assert_eq!(results[i], r, "world {i} step {k}");
            if r.terminated || r.truncated {
                envs[i].reset();
                ends += 1;
            }
            successes += usize::from(r.success);
            assert_eq!(
                batch.observations()[i],
                envs[i].obs(),
                "world {i} after step {k}"
            );
        }
        assert_eq!(&small_results[..], &results[..2]);
    }
    assert!(
        ends > 20 && successes > 0,
        "the run should end episodes both ways ({ends} ends, {successes} successes)"
    );
}

#[test]
fn terminate_or_continue_on_success() {
    let maze = four_rooms();
    for terminate in [true, false] {
        let cfg = EnvConfig {
            terminate_on_success: terminate,
            ..Default::default()
        };
        let mut env = PointMazeEnv::new(&maze, cfg.clone(), 3).unwrap();
        env.reset_to([-4.0, 4.0], [-3.8, 4.0]).unwrap();
        let r = env.step([0.0, 0.0]).unwrap();
        assert!(r.success && r.reward == 0.0);
        assert_eq!(r.terminated, terminate);
        assert!(!r.truncated);
        // Far from the goal: -1 and no success.
        env.reset_to([-4.0, 4.0], [4.0, -4.0]).unwrap();
        let r = env.step([0.0, 0.0]).unwrap();
        assert!(!r.success && !r.terminated && r.reward == -1.0);

        // In a batch, auto-reset starts a new episode only when the episode ends.
        let mut batch = BatchEnv::new(&maze, cfg, 1, 3).unwrap();
        batch
            .reset_world(0, Some([-4.0, 4.0]), Some([-3.8, 4.0]))
            .unwrap();
        let r = batch.step(&[[0.0, 0.0]]).unwrap()[0];
        assert_eq!(r.obs.desired_goal, [-3.8, 4.0]);
        assert_eq!(batch.steps(0).unwrap(), if terminate { 0 } else { 1 });
        assert_eq!(batch.observations()[0] == r.obs, !terminate);
    }
}

#[test]
fn truncates_at_the_step_limit() {
    let maze = four_rooms();
    let cfg = EnvConfig {
        max_episode_steps: 5,
        ..Default::default()
    };
    let mut env = PointMazeEnv::new(&maze, cfg.clone(), 8).unwrap();
    env.reset_to([-4.0, 4.0], [4.0, -4.0]).unwrap();
    for k in 1..=7 {
        let r = env.step([0.1, 0.0]).unwrap();
        assert_eq!(env.steps(), k);
        assert_eq!(r.truncated, k >= 5, "step {k}");
    }
    let mut batch = BatchEnv::new(&maze, cfg, 2, 8).unwrap();
    for k in 1..=5 {
        let r = batch.step(&[[0.0, 0.0]; 2]).unwrap();
        assert_eq!(r[0].truncated, k == 5);
    }
    assert_eq!(batch.steps(0).unwrap(), 0, "auto-reset after truncation");
    batch.set_auto_reset(false);
    for _ in 0..5 {
        batch.step(&[[0.0, 0.0]; 2]).unwrap();
    }
    assert_eq!(batch.steps(1).unwrap(), 5);
    assert!(batch.results()[1].truncated);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Whatever the actions, the ball stays in the maze's free space, overlapping walls no deeper
    /// than one step of travel: each velocity component is clipped to 5 m/s, so the ball moves
    /// at most 5 * sqrt(2) * 0.01 = 0.071 m a step (diagonally). Against a wall face only the
    /// normal component counts (at most 0.05 m, less the 0.004 m margin: MuJoCo's own worst
    /// case is 0.048 m); a diagonal hit on a wall block's corner can go deeper (found by this
    /// test on 2026-12-16: 0.057 m, `sim.proptest-regressions`).
    #[test]
    fn ball_stays_out_of_walls(seed in 0u64..1000, actions in prop::collection::vec((-1.5f32..1.5, -1.5f32..1.5), 50..400)) {
        let maze = four_rooms();
        let env = PointMazeEnv::new(&maze, EnvConfig::default(), seed).unwrap();
        let mut p = Physics::new(&maze);
        let s = env.obs().achieved_goal;
        p.set_state(s, [0.0, 0.0]).unwrap();
        for (k, (ax, ay)) in actions.iter().enumerate() {
            // Hold actions for a few steps to build up speed.
            let a = [ax.signum() * ax.abs().max(0.5), ay.signum() * ay.abs().max(0.5)];
            for _ in 0..(1 + k % 5) {
                let s = p.step(a).unwrap();
                prop_assert!(s.iter().all(|v| v.is_finite()));
                let one_step = VELOCITY_LIMIT * std::f32::consts::SQRT_2 * DT;
                prop_assert!(p.penetration() < one_step, "penetration {} >= {one_step}", p.penetration());
                prop_assert!(maze.check_free("ball", [s[0], s[1]], 0.0).is_ok(), "ball at {:?}", s);
            }
        }
    }
}

#[test]
fn reset_world_uses_given_points_and_draws_the_rest() {
    let maze = four_rooms();
    let mut batch = BatchEnv::new(&maze, EnvConfig::default(), 2, 4).unwrap();
    for _ in 0..200 {
        // Goal given: the start is drawn, more than 0.5 m away.
        let o = batch.reset_world(1, None, Some([-4.0, 4.0])).unwrap();
        assert_eq!(o.desired_goal, [-4.0, 4.0]);
        let s = o.achieved_goal;
        assert!((s[0] + 4.0).hypot(s[1] - 4.0) > MIN_START_GOAL_DISTANCE);
        // Start given: exact; the drawn goal keeps its distance too.
        let o = batch.reset_world(0, Some([2.0, -2.0]), None).unwrap();
        assert_eq!(o.achieved_goal, [2.0, -2.0]);
        let g = o.desired_goal;
        assert!((g[0] - 2.0).hypot(g[1] + 2.0) > MIN_START_GOAL_DISTANCE);
        assert_eq!(batch.observations()[0], o);
    }
    batch.set_goal(0, [4.0, 4.0]).unwrap();
    assert_eq!(batch.observations()[0].desired_goal, [4.0, 4.0]);
    assert!(batch.set_goal(0, [0.0, 4.0]).is_err());
    // A fixed start that sits on the given goal cannot be drawn far enough: an error, no change.
    let cfg = EnvConfig {
        start: StartMode::Fixed([-4.0, 4.0]),
        reset_noise: 0.0,
        ..Default::default()
    };
    let mut batch = BatchEnv::new(&maze, cfg, 1, 4).unwrap();
    let before = batch.observations()[0];
    let e = batch
        .reset_world(0, None, Some([-4.0, 4.1]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("start"), "{e}");
    assert_eq!(batch.observations()[0], before);
}

#[test]
fn envs_can_move_between_threads() {
    fn send<T: Send>() {}
    send::<Physics>();
    send::<PointMazeEnv>();
    send::<BatchEnv>();
    send::<SimError>();
}
