//! Recognition with the true generative model (the expert) on the gr_libs four_rooms tasks, and
//! the recognizer's contract: normalised, order-invariant, robust, refusing bad input unchanged.
//!
//! `cargo test --release -p gdgr-recognize --test recognition`; the latency figure:
//! `cargo test --release -p gdgr-recognize --test recognition -- --ignored --nocapture`.

use gdgr_core::{Cell, Goal, Maze};
use gdgr_recognize::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Measured (examples/measure.rs, 8 seeds x 25 cases, default settings): 1.00 at full observation
/// with actions, 1.00 states only; floors leave margin for other seeds and simulator changes.
const FULL_ACTIONS_FLOOR: f64 = 0.9;
const FULL_STATES_FLOOR: f64 = 0.9;
/// Measured 1.00 (actions) and 1.00 (states only) for a sorted random 30% subset.
const SUBSET30_ACTIONS_FLOOR: f64 = 0.9;
const SUBSET30_STATES_FLOOR: f64 = 0.85;

struct Case {
    task: usize,
    truth: usize,
    goals: Vec<Goal>,
    trace: Trace,
}

fn four_rooms_cases(noise: f32, seed: u64) -> (Maze, Vec<Case>) {
    let maze = Maze::builtin("four_rooms").unwrap();
    let mut cases = Vec::new();
    for (ti, t) in gr_libs_tasks("four_rooms").unwrap().iter().enumerate() {
        let goals = t.goal_points(&maze);
        for (gi, g) in goals.iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 10_007 + 100 * ti as u64 + gi as u64);
            let s = t.start_point(&maze);
            let start = [
                s[0] + rng.random_range(-0.25..=0.25),
                s[1] + rng.random_range(-0.25..=0.25),
            ];
            let trace =
                expert_trace(&maze, start, g.0, noise, seed + 31 * gi as u64, 1000).unwrap();
            assert!(
                trace.success,
                "task {} goal {gi}: the expert did not reach its goal",
                t.name
            );
            cases.push(Case {
                task: ti,
                truth: gi,
                goals: goals.clone(),
                trace,
            });
        }
    }
    (maze, cases)
}

fn accuracy(
    maze: &Maze,
    cases: &[Case],
    pick: impl Fn(&Case) -> Vec<Observation>,
    cfg: &RecognizerConfig,
) -> (f64, Vec<String>) {
    let mut wrong = Vec::new();
    let mut ok = 0;
    let mut models: Vec<Option<ExpertModel>> = (0..5).map(|_| None).collect();
    for c in cases {
        let model = models[c.task].get_or_insert_with(|| {
            ExpertModel::new(maze, &c.goals, ExpertModelConfig::default()).unwrap()
        });
        let r = recognize(model, &c.goals, &pick(c), cfg, Some(c.truth)).unwrap();
        if r.correct == Some(true) {
            ok += 1;
        } else {
            wrong.push(format!(
                "L{} goal {} -> {} (p {:.3})",
                c.task + 1,
                c.truth,
                r.argmax,
                r.posterior[c.truth]
            ));
        }
    }
    (ok as f64 / cases.len() as f64, wrong)
}

#[test]
fn expert_model_recognizes_the_gr_libs_tasks() {
    let (maze, cases) = four_rooms_cases(0.1, 1);
    assert_eq!(cases.len(), 3 + 4 + 5 + 6 + 7);
    let cfg = RecognizerConfig::default();
    let sub = |c: &Case, actions: bool| {
        let mut rng = ChaCha8Rng::seed_from_u64(7 + c.truth as u64 + 10 * c.task as u64);
        let base = if actions {
            c.trace.observations()
        } else {
            c.trace.states_only()
        };
        sorted_random_subset(&base, 0.3, &mut rng).unwrap()
    };
    type Pick<'a> = Box<dyn Fn(&Case) -> Vec<Observation> + 'a>;
    let checks: [(&str, f64, Pick); 4] = [
        (
            "full, actions",
            FULL_ACTIONS_FLOOR,
            Box::new(|c: &Case| c.trace.observations()),
        ),
        (
            "full, states only",
            FULL_STATES_FLOOR,
            Box::new(|c: &Case| c.trace.states_only()),
        ),
        (
            "30% subset, actions",
            SUBSET30_ACTIONS_FLOOR,
            Box::new(move |c: &Case| sub(c, true)),
        ),
        (
            "30% subset, states only",
            SUBSET30_STATES_FLOOR,
            Box::new(move |c: &Case| sub(c, false)),
        ),
    ];
    for (label, floor, pick) in checks {
        let (acc, wrong) = accuracy(&maze, &cases, pick, &cfg);
        println!("{label}: accuracy {acc:.3}; wrong: {wrong:?}");
        assert!(
            acc >= floor,
            "{label}: accuracy {acc:.3} < floor {floor}; wrong: {wrong:?}"
        );
    }
    // Without value evidence and inferred actions a state-only feed carries no information: the
    // posterior stays at the prior (so the floors above come from those two).
    let off = RecognizerConfig {
        value_evidence: ValueEvidence::Off,
        infer_actions: false,
        ..cfg.clone()
    };
    let c = &cases[0];
    let model = ExpertModel::new(&maze, &c.goals, ExpertModelConfig::default()).unwrap();
    let r = recognize(
        &model,
        &c.goals,
        &c.trace.states_only(),
        &off,
        Some(c.truth),
    )
    .unwrap();
    assert!(
        r.posterior.iter().all(|p| (p - 1.0 / 3.0).abs() < 1e-12),
        "{:?}",
        r.posterior
    );
}

#[test]
fn posterior_is_normalised_and_invariant_to_goal_order() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[4];
    let goals = task.goal_points(&maze);
    let trace = expert_trace(&maze, task.start_point(&maze), goals[3].0, 0.1, 5, 1000).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let obs = sorted_random_subset(&trace.observations(), 0.5, &mut rng).unwrap();
    // Reversed, then rotated: goal i of `goals` is goal perm_inv[i] of `perm`.
    let order: Vec<usize> = vec![6, 2, 4, 0, 5, 3, 1];
    let permuted: Vec<Goal> = order.iter().map(|&i| goals[i]).collect();
    for cfg in [
        RecognizerConfig::default(),
        RecognizerConfig {
            robust: false,
            ..Default::default()
        },
        RecognizerConfig {
            scorer: Scorer::Value,
            ..Default::default()
        },
        RecognizerConfig {
            prior: Some(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]),
            ..Default::default()
        },
    ] {
        let m1 = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
        let m2 = ExpertModel::new(&maze, &permuted, ExpertModelConfig::default()).unwrap();
        let cfg2 = RecognizerConfig {
            prior: cfg
                .prior
                .as_ref()
                .map(|p| order.iter().map(|&i| p[i]).collect()),
            ..cfg.clone()
        };
        let mut a = Recognizer::for_maze(&maze, &goals, cfg.clone()).unwrap();
        let mut b = Recognizer::for_maze(&maze, &permuted, cfg2).unwrap();
        for o in &obs {
            let pa = a.observe(&m1, *o).unwrap().clone();
            let pb = b.observe(&m2, *o).unwrap().clone();
            let s: f64 = pa.posterior.iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "sum {s}");
            assert!(pa.posterior.iter().all(|p| (0.0..=1.0).contains(p)));
            for (j, &i) in order.iter().enumerate() {
                assert!(
                    (pa.posterior[i] - pb.posterior[j]).abs() < 1e-9,
                    "{:?} vs {:?}",
                    pa.posterior,
                    pb.posterior
                );
            }
            assert!(pa.entropy >= 0.0 && pa.entropy <= (7f64).ln() + 1e-12);
            assert_eq!(pa.ranking[0], pa.argmax);
        }
        assert_eq!(a.history().len(), obs.len());
        assert_eq!(a.argmax(), 3, "the true goal wins");
        assert_eq!(order[b.argmax()], 3);
    }
}

/// The most damaging single action at a state: over every other goal `c` and the candidate
/// actions (the nine points of {-1, 0, 1}^2 and c's own mean action), the one that most raises
/// ln p(a | c) - ln p(a | truth).
fn adversarial_action(
    model: &ExpertModel,
    goals: &[[f32; 2]],
    state: [f32; 4],
    truth: usize,
) -> [f32; 2] {
    let n = goals.len();
    let mut means = vec![[0.0f32; 2]; n];
    model.mean_action(state, goals, &mut means).unwrap();
    let mut cands: Vec<[f32; 2]> = Vec::new();
    for x in [-1.0, 0.0, 1.0] {
        for y in [-1.0, 0.0, 1.0] {
            cands.push([x, y]);
        }
    }
    cands.extend(means.iter().copied());
    let mut ll = vec![0.0f32; n];
    let mut best = (f32::NEG_INFINITY, cands[0]);
    for a in cands {
        model
            .action_log_likelihood(state, a, goals, &mut ll)
            .unwrap();
        let swing = (0..n)
            .filter(|&c| c != truth)
            .map(|c| ll[c] - ll[truth])
            .fold(f32::NEG_INFINITY, f32::max);
        if swing > best.0 {
            best = (swing, a);
        }
    }
    best.1
}

#[test]
fn one_odd_action_does_not_flip_the_robust_answer() {
    let (maze, cases) = four_rooms_cases(0.1, 2);
    let robust = RecognizerConfig {
        value_evidence: ValueEvidence::Off,
        ..Default::default()
    };
    let plain = RecognizerConfig {
        robust: false,
        ..robust.clone()
    };
    let (mut tried, mut plain_flips) = (0, 0);
    for c in &cases {
        let model = ExpertModel::new(&maze, &c.goals, ExpertModelConfig::default()).unwrap();
        let g: Vec<[f32; 2]> = c.goals.iter().map(|g| g.0).collect();
        let full = c.trace.observations();
        for frac in [0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0] {
            let obs = prefix(&full, frac).unwrap();
            let before = recognize(&model, &c.goals, &obs, &robust, Some(c.truth)).unwrap();
            let before_plain = recognize(&model, &c.goals, &obs, &plain, Some(c.truth)).unwrap();
            // Only where both settings had the truth on top and the robust lead exceeds what one
            // action can do to it (one clamp).
            let lead = before.scores[c.truth] - before.scores[before.ranking[1]];
            let k = obs.len() / 2;
            if !(before.correct == Some(true)
                && before_plain.correct == Some(true)
                && lead > robust.clamp)
                || obs[k].action.is_none()
            {
                continue;
            }
            let mut odd = obs.clone();
            odd[k].action = Some(adversarial_action(&model, &g, odd[k].state, c.truth));
            let after = recognize(&model, &c.goals, &odd, &robust, Some(c.truth)).unwrap();
            let after_plain = recognize(&model, &c.goals, &odd, &plain, Some(c.truth)).unwrap();
            tried += 1;
            plain_flips += (after_plain.correct == Some(false)) as usize;
            assert_eq!(
                after.correct,
                Some(true),
                "L{} goal {} at {frac}: the robust answer flipped to {} after one odd action",
                c.task + 1,
                c.truth,
                after.argmax
            );
        }
    }
    println!("{tried} perturbed prefixes; the non-robust answer flipped in {plain_flips}");
    assert!(tried >= 50, "too few cases tried: {tried}");
    // The perturbation is strong enough to matter: without the clamp it flips some answers.
    assert!(
        plain_flips >= 1,
        "the odd action flipped only {plain_flips} non-robust answers: the test has no teeth"
    );
}

#[test]
fn gaps_are_handled_and_value_evidence_telescopes() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[2];
    let goals = task.goal_points(&maze);
    let model = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let trace = expert_trace(&maze, task.start_point(&maze), goals[1].0, 0.1, 9, 1000).unwrap();
    let states = trace.states_only();
    // Plain value differences telescope: with no clamp, any subset that keeps the first and last
    // state gives the same posterior as those two states alone, whatever the gaps.
    let cfg = RecognizerConfig {
        scorer: Scorer::Value,
        robust: false,
        ..Default::default()
    };
    let ends = vec![states[0], *states.last().unwrap()];
    let two = recognize(&model, &goals, &ends, &cfg, Some(1)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut some = sorted_random_subset(&states[1..states.len() - 1], 0.2, &mut rng).unwrap();
    some.insert(0, states[0]);
    some.push(*states.last().unwrap());
    let many = recognize(&model, &goals, &some, &cfg, Some(1)).unwrap();
    for (a, b) in two.posterior.iter().zip(&many.posterior) {
        assert!(
            (a - b).abs() < 1e-4,
            "{:?} vs {:?}",
            two.posterior,
            many.posterior
        );
    }
    assert_eq!(many.argmax, 1);
    // Every 10th step, with actions: the recognizer accepts the jumps and uses the gaps.
    let every10: Vec<Observation> = trace.observations().into_iter().step_by(10).collect();
    let r = recognize(
        &model,
        &goals,
        &every10,
        &RecognizerConfig::default(),
        Some(1),
    )
    .unwrap();
    assert_eq!(r.argmax, 1);
    assert_eq!(r.history.len(), every10.len());
    assert_eq!(r.history[1].step, 10);
    // Observations without step indices count as consecutive.
    let unnumbered: Vec<Observation> = trace
        .observations()
        .into_iter()
        .map(|o| Observation { step: None, ..o })
        .collect();
    let r2 = recognize(
        &model,
        &goals,
        &unnumbered,
        &RecognizerConfig::default(),
        Some(1),
    )
    .unwrap();
    let r1 = recognize(
        &model,
        &goals,
        &trace.observations(),
        &RecognizerConfig::default(),
        Some(1),
    )
    .unwrap();
    assert_eq!(r1.posterior, r2.posterior);
    assert_eq!(r2.history.last().unwrap().step, trace.len() as u64);
}

#[test]
fn bad_observations_are_refused_by_name_and_change_nothing() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let goals = parse_goal_cells_list(&maze, "4x4,7x3,3x7");
    let model = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let trace = expert_trace(
        &maze,
        maze.cell_center(Cell::new(1, 1)),
        goals[0].0,
        0.1,
        3,
        1000,
    )
    .unwrap();
    let obs = trace.observations();
    let mut r = Recognizer::for_maze(&maze, &goals, RecognizerConfig::default()).unwrap();
    let mut reference = r.clone();
    for o in &obs[..5] {
        r.observe(&model, *o).unwrap();
        reference.observe(&model, *o).unwrap();
    }
    let good = obs[5];
    let with_state = |i: usize, v: f32| {
        let mut o = good;
        o.state[i] = v;
        o
    };
    let bad: Vec<(Observation, &str)> = vec![
        (
            with_state(2, f32::NAN),
            "observation 5 (step 5): vx is NaN, not a finite number",
        ),
        (
            with_state(0, f32::INFINITY),
            "observation 5 (step 5): x is inf",
        ),
        (
            with_state(1, 7.0),
            "is outside the map (x in [-5.5, 5.5], y in [-5.5, 5.5])",
        ),
        (
            Observation {
                action: Some([0.2, f32::NEG_INFINITY]),
                ..good
            },
            "ay is -inf",
        ),
        (
            Observation {
                action: Some([1.5, 0.0]),
                ..good
            },
            "action ax = 1.5 is outside [-1, 1]",
        ),
        (
            Observation {
                step: Some(4),
                ..good
            },
            "observation 5: step 4 does not come after step 4",
        ),
        (
            Observation {
                step: Some(3),
                ..good
            },
            "step 3 does not come after step 4",
        ),
    ];
    for (o, needle) in &bad {
        let before = (
            r.posterior().to_vec(),
            r.history().len(),
            r.n_observations(),
            r.last_step(),
        );
        let e = r.observe(&model, *o).unwrap_err().to_string();
        assert!(e.contains(needle), "{o:?}: {e}");
        assert_eq!(
            before,
            (
                r.posterior().to_vec(),
                r.history().len(),
                r.n_observations(),
                r.last_step()
            )
        );
    }
    assert!(
        r.observe(&model, with_state(1, 7.0))
            .unwrap_err()
            .to_string()
            .contains("outside the map")
    );
    // Wrong dimensions, from untyped input.
    let e = Observation::from_slices(5, Some(5), &[0.0, 1.0, 2.0], None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("observation 5: state has 3 values, expected 4"),
        "{e}"
    );
    let e = Observation::from_slices(5, Some(5), &[0.0; 4], Some(&[0.0; 3]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("action has 3 values, expected 2"), "{e}");
    // A failing model: refused, nothing changes.
    struct Broken;
    impl GoalModel for Broken {
        fn action_log_likelihood(
            &self,
            _: [f32; 4],
            _: [f32; 2],
            _: &[[f32; 2]],
            out: &mut [f32],
        ) -> Result<(), ModelError> {
            out.iter_mut().for_each(|v| *v = f32::NAN);
            Ok(())
        }
        fn value(&self, _: [f32; 4], _: &[[f32; 2]], _: &mut [f32]) -> Result<(), ModelError> {
            Err(ModelError::Other("forward pass failed".into()))
        }
        fn mean_action(
            &self,
            _: [f32; 4],
            _: &[[f32; 2]],
            _: &mut [[f32; 2]],
        ) -> Result<(), ModelError> {
            Ok(())
        }
    }
    let e = r.observe(&Broken, good).unwrap_err().to_string();
    assert!(
        e.contains(
            "observation 5 (step 5): the model failed: action log-likelihood for goal 0 is NaN"
        ),
        "{e}"
    );
    let e = r
        .observe(&Broken, good.without_action())
        .unwrap_err()
        .to_string();
    assert!(e.contains("forward pass failed"), "{e}");
    // After all the refusals the recognizer continues exactly like one that never saw them.
    for o in &obs[5..] {
        let a = r.observe(&model, *o).unwrap().clone();
        let b = reference.observe(&model, *o).unwrap().clone();
        assert_eq!(a, b);
    }
    assert_eq!(r.history(), reference.history());
    // Construction errors.
    assert!(
        Recognizer::new(&[], RecognizerConfig::default())
            .unwrap_err()
            .to_string()
            .contains("no candidate goals")
    );
    let e = Recognizer::for_maze(&maze, &[Goal([0.0, 0.0])], RecognizerConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("candidate goal 0") && e.contains("wall"), "{e}");
    let e = Recognizer::new(
        &goals,
        RecognizerConfig {
            prior: Some(vec![1.0, 0.0, 1.0]),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("prior") && e.contains("weight 1"), "{e}");
    assert!(
        "gr_libs_l2"
            .parse::<Scorer>()
            .unwrap_err()
            .to_string()
            .contains("unknown scorer")
    );
    assert_eq!("gr_libs_l1".parse::<Scorer>().unwrap(), Scorer::GrLibsL1);
}

fn parse_goal_cells_list(maze: &Maze, s: &str) -> Vec<Goal> {
    gdgr_core::parse_goal_cells(s, maze).unwrap()
}

#[test]
fn gr_libs_scores_match_their_offline_definition_and_rank_by_distance() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[1];
    let goals = task.goal_points(&maze);
    let model = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let trace = expert_trace(&maze, task.start_point(&maze), goals[2].0, 0.1, 1, 1000).unwrap();
    let obs = trace.observations();
    for scorer in [Scorer::GrLibsL1, Scorer::GrLibsZ] {
        let off = grlibs::offline_distances(&model, &goals, &obs, scorer).unwrap();
        let cfg = RecognizerConfig {
            scorer,
            ..Default::default()
        };
        let on = recognize(&model, &goals, &obs, &cfg, Some(2)).unwrap();
        for (a, b) in off.iter().zip(&on.scores) {
            assert!((a + b).abs() < 1e-9, "{off:?} vs {:?}", on.scores);
        }
        assert_eq!(on.argmax, 2);
        // Its "posterior" is the indicator of the best distance.
        assert_eq!(on.posterior[2], 1.0);
        assert_eq!(on.entropy, 0.0);
    }
}

#[test]
fn csv_files_round_trip_and_feed_the_recognizer() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let goals = parse_goal_cells_list(&maze, "4x4,7x3,3x7");
    let model = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let trace = expert_trace(
        &maze,
        maze.cell_center(Cell::new(1, 1)),
        goals[2].0,
        0.1,
        2,
        1000,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let obs = sorted_random_subset(&trace.observations(), 0.5, &mut rng).unwrap();
    let tmp = tempfile::Builder::new()
        .prefix("gdgr-recognize-csv-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let path = dir.join("obs.csv");
    write_observations_csv(&path, &obs).unwrap();
    let back = read_observations_csv(&path).unwrap();
    assert_eq!(back, obs);
    let r = recognize(&model, &goals, &back, &RecognizerConfig::default(), Some(2)).unwrap();
    assert_eq!(r.argmax, 2);
    std::fs::write(&path, "t,x,y,vx,vy\n0,1,2,3,4\n1,1,2,x3,4\n").unwrap();
    let e = read_observations_csv(&path).unwrap_err().to_string();
    assert!(
        e.contains("line 3, column vx (4): \"x3\" is not a number"),
        "{e}"
    );
    let e = read_observations_csv(dir.join("missing.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.csv"), "{e}");
}

/// A learned-policy stand-in: the tanh-Gaussian helpers with the expert's mean as tanh(mu).
#[test]
fn a_tanh_gaussian_model_plugs_in_through_the_trait() {
    struct TanhModel<'a> {
        inner: &'a ExpertModel,
    }
    impl GoalModel for TanhModel<'_> {
        fn action_log_likelihood(
            &self,
            obs: [f32; 4],
            a: [f32; 2],
            goals: &[[f32; 2]],
            out: &mut [f32],
        ) -> Result<(), ModelError> {
            let mut m = vec![[0.0f32; 2]; goals.len()];
            self.inner.mean_action(obs, goals, &mut m)?;
            for (o, m) in out.iter_mut().zip(&m) {
                let mu = m.map(|v| (v.clamp(-0.999, 0.999) as f64).atanh() as f32);
                *o =
                    tanh_gaussian_log_lik(mu, [-1.0, -1.0], a, math::DEFAULT_TANH_BOUND_TOL) as f32;
            }
            Ok(())
        }
        fn value(
            &self,
            obs: [f32; 4],
            goals: &[[f32; 2]],
            out: &mut [f32],
        ) -> Result<(), ModelError> {
            self.inner.value(obs, goals, out)
        }
        fn mean_action(
            &self,
            obs: [f32; 4],
            goals: &[[f32; 2]],
            out: &mut [[f32; 2]],
        ) -> Result<(), ModelError> {
            self.inner.mean_action(obs, goals, out)
        }
    }
    let maze = Maze::builtin("four_rooms").unwrap();
    let task = &gr_libs_tasks("four_rooms").unwrap()[0];
    let goals = task.goal_points(&maze);
    let inner = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let model = TanhModel { inner: &inner };
    for (gi, g) in goals.iter().enumerate() {
        let trace = expert_trace(&maze, task.start_point(&maze), g.0, 0.1, 4, 1000).unwrap();
        let cfg = RecognizerConfig {
            value_evidence: ValueEvidence::Off,
            ..Default::default()
        };
        let r = recognize(&model, &goals, &trace.observations(), &cfg, Some(gi)).unwrap();
        assert_eq!(r.argmax, gi, "{:?}", r.posterior);
        assert!(r.scores.iter().all(|s| s.is_finite()));
    }
}

/// Per-observation latency of `observe` with the expert model and 10 goals (no timed assertion).
#[test]
#[ignore = "a measurement: run with --ignored --nocapture"]
fn latency_of_recognition_inference_ten_goals() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let goals =
        gdgr_core::parse_goal_cells("4x4,7x3,3x7,8x2,2x8,3x4,4x3,9x9,6x6,1x9", &maze).unwrap();
    let model = ExpertModel::new(&maze, &goals, ExpertModelConfig::default()).unwrap();
    let mut obs = Vec::new();
    for (i, g) in goals.iter().enumerate() {
        let t = expert_trace(
            &maze,
            maze.cell_center(Cell::new(1, 1)),
            g.0,
            0.1,
            i as u64,
            1000,
        )
        .unwrap();
        obs.push(t.observations());
    }
    for (label, cfg, states_only) in [
        (
            "default (actions + value)",
            RecognizerConfig::default(),
            false,
        ),
        (
            "actions only",
            RecognizerConfig {
                value_evidence: ValueEvidence::Off,
                ..Default::default()
            },
            false,
        ),
        ("states only", RecognizerConfig::default(), true),
    ] {
        let mut times = Vec::new();
        for trace in &obs {
            let mut r = Recognizer::for_maze(&maze, &goals, cfg.clone()).unwrap();
            for o in trace {
                let o = if states_only { o.without_action() } else { *o };
                let t0 = std::time::Instant::now();
                r.observe(&model, o).unwrap();
                times.push(t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        let s = gdgr_core::stats::Summary::of(&times);
        println!(
            "observe(), expert model, 10 goals, {label}: n {} median {:.1} us, p99 {:.1} us, max {:.1} us",
            s.n, s.p50, s.p99, s.max
        );
    }
}

/// A model that cannot tell goals apart: only the arrival and passed-goal terms move the belief.
struct Indifferent;
impl GoalModel for Indifferent {
    fn action_log_likelihood(
        &self,
        _: [f32; 4],
        _: [f32; 2],
        _: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        out.fill(-1.0);
        Ok(())
    }
    fn value(&self, _: [f32; 4], _: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        out.fill(-10.0);
        Ok(())
    }
    fn mean_action(
        &self,
        _: [f32; 4],
        _: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        out.fill([0.0, 0.0]);
        Ok(())
    }
}

#[test]
fn a_goal_reached_at_the_end_leads_and_a_goal_passed_falls_behind() {
    let goals = [Goal([0.0, 0.0]), Goal([2.0, 0.0]), Goal([0.0, 2.0])];
    // Along the x axis: through goal 0's radius, on to goal 1, and the trace ends on entering
    // its radius (x = 1.6), as an episode ends on success.
    let path: Vec<Observation> = (0..=14)
        .map(|i| {
            let x = -0.5 + 0.15 * i as f32;
            Observation::new(i, [x, 0.0, 0.5, 0.0], Some([0.3, 0.0]))
        })
        .collect();
    let cfg = RecognizerConfig::default();
    let mut r = Recognizer::new(&goals, cfg.clone()).unwrap();
    r.observe_all(&Indifferent, &path).unwrap();
    let p = r.posterior().to_vec();
    // Before the end: goal 0 was passed (penalised once), goals 1 and 2 tie.
    assert!((p[1] - p[2]).abs() < 1e-9, "{p:?}");
    let expect = (-cfg.passed_goal_penalty).exp();
    assert!((p[0] / p[1] - expect).abs() < 1e-6, "{p:?}");
    // The trace ends within reach of goal 1: it leads the best other by the arrival margin.
    let b = r.end_of_trace().clone();
    assert_eq!(b.argmax, 1);
    let ratio = b.posterior[1] / b.posterior[2];
    assert!(
        (ratio.ln() - cfg.arrival_margin).abs() < 1e-6,
        "{:?}",
        b.posterior
    );
    assert_eq!(r.history().last().unwrap().argmax, 1);
    // Both terms off: the model's indifference shows.
    let off = RecognizerConfig {
        passed_goal_penalty: 0.0,
        arrival_margin: 0.0,
        ..cfg
    };
    let mut r = Recognizer::new(&goals, off).unwrap();
    r.observe_all(&Indifferent, &path).unwrap();
    let b = r.end_of_trace();
    assert!(
        b.posterior.iter().all(|v| (v - 1.0 / 3.0).abs() < 1e-9),
        "{:?}",
        b.posterior
    );
    // A bad setting is refused by name.
    let bad = RecognizerConfig {
        arrival_margin: f64::NAN,
        ..RecognizerConfig::default()
    };
    let e = Recognizer::new(&goals, bad).unwrap_err().to_string();
    assert!(e.contains("arrival_margin"), "{e}");
}

/// A calibration map (an observed agent's, learned by the store) changes the reported
/// probabilities and never the ranking; a malformed one is refused naming the setting.
#[test]
fn a_calibration_map_keeps_the_ranking_and_a_bad_one_is_refused() {
    use gdgr_recognize::calibration::{CALIBRATION_MAPS, Tempering};
    let (maze, cases) = four_rooms_cases(0.1, 3);
    let c = &cases[0];
    let obs = prefix(&c.trace.observations(), 0.3).unwrap();
    let model = ExpertModel::new(&maze, &c.goals, ExpertModelConfig::default()).unwrap();
    // All weight on temperature 0.5 with the floor 0.1.
    let flat = Tempering::learned(
        &(0..CALIBRATION_MAPS)
            .map(|k| if k == 2 * 5 + 3 { 0.0 } else { 60.0 })
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let plain = RecognizerConfig::default();
    let calibrated = RecognizerConfig {
        tempering: Some(flat),
        ..plain.clone()
    };
    let mut a = Recognizer::for_maze(&maze, &c.goals, plain).unwrap();
    let mut b = Recognizer::for_maze(&maze, &c.goals, calibrated.clone()).unwrap();
    a.observe_all(&model, &obs).unwrap();
    b.observe_all(&model, &obs).unwrap();
    assert_eq!(a.ranking(), b.ranking());
    let top = a.argmax();
    assert!(a.posterior()[top] > 0.5, "{:?}", a.posterior());
    assert!(
        b.posterior()[top] < a.posterior()[top],
        "{:?}",
        b.posterior()
    );
    let n = c.goals.len() as f64;
    assert!(b.posterior().iter().all(|p| *p >= 0.1 / n - 1e-9));
    assert!((b.posterior().iter().sum::<f64>() - 1.0).abs() < 1e-9);
    // The final posterior, with the end evidence, is left as computed.
    a.end_of_trace();
    b.end_of_trace();
    assert!(
        a.posterior()
            .iter()
            .zip(b.posterior())
            .all(|(x, y)| (x - y).abs() < 1e-12),
        "{:?} {:?}",
        a.posterior(),
        b.posterior()
    );
    let mut bad = calibrated;
    bad.tempering.as_mut().unwrap().weights[0] = f64::NAN;
    let e = Recognizer::for_maze(&maze, &c.goals, bad).unwrap_err();
    assert!(e.to_string().contains("tempering"), "{e}");
}
