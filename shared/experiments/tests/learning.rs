//! The observer model learns an agent the recognizer was never tuned on: recognition of that
//! agent's later traces gets better along a task sequence, and stays calibrated.

use std::path::PathBuf;

use gdgr_core::{Goal, Maze};
use gdgr_experiments::zoo_eval::{LearnSpec, LearningCurvePoint, learning_curve};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::RecognizerConfig;
use gdgr_recognize::observer::{ObserverState, detour_responsibility};
use gdgr_zoo::DetourParams;
use gdgr_zoo::agents::{DetourAgent, MAX_STEPS, expert_trace};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The four_rooms learning curve of `style` with the shipped GC policy: 30 traces learned, 30
/// recognized at 30/50/70% before and after (seed 1).
fn curve_of(style: &str) -> Vec<LearningCurvePoint> {
    let (policy, meta) = Policy::load(root().join("policies/four_rooms")).unwrap();
    let maze = Maze::builtin("four_rooms").unwrap();
    let gc = PolicyGoalModel::new(policy, &meta, maze);
    learning_curve(&LearnSpec {
        dir: root().join("tests/data/zoo"),
        map: "four_rooms".into(),
        style: style.into(),
        n_learn: 30,
        n_test: 30,
        checkpoints: vec![0, 30],
        levels: vec![0.3, 0.5, 0.7],
        config: RecognizerConfig::for_observed_agents(),
        policy: Some(&gc),
        seed: 1,
    })
    .unwrap()
}

#[test]
fn learning_a_held_out_agent_raises_prefix_accuracy_on_its_later_traces() {
    // mujoco-pd: real-MuJoCo traces of a waypoint PD controller, held out of all tuning.
    let curve = curve_of("mujoco-pd");
    let at = |k: usize| -> Vec<_> { curve.iter().filter(|p| p.learned_traces == k).collect() };
    let (before, after) = (at(0), at(30));
    assert_eq!(before.len(), 3);
    assert!(
        before
            .iter()
            .all(|p| p.demonstrations == 0 && p.observer_weight.is_none())
    );
    // every learned trace ended at its goal: 30 demonstrations, and the model is used
    assert!(
        after
            .iter()
            .all(|p| p.demonstrations == 30 && p.observer_weight.is_some())
    );
    let mean =
        |v: &[&LearningCurvePoint]| v.iter().map(|p| p.accuracy).sum::<f64>() / v.len() as f64;
    // Measured (seed 1): 0.378 before, 0.500 after, per level 0.20 -> 0.37, 0.30 -> 0.40,
    // 0.50 -> 0.67.
    assert!(
        mean(&after) >= mean(&before) + 0.07,
        "learning must help: before {before:?}, after {after:?}"
    );
    for (b, a) in before.iter().zip(&after) {
        assert!(
            a.accuracy + 1e-9 >= b.accuracy,
            "no level gets worse: {b:?} -> {a:?}"
        );
        // and it stays calibrated: below the uniform prior's log-loss (ln n, about 1.6 here)
        assert!(a.log_loss < 1.55, "{a:?}");
    }
}

/// A learned part stays in use only while it predicts the agent's goals better than without it:
/// on the detour agent (held out of all tuning), the fitted observer model explains its actions
/// well but counts its detours as evidence for the goals it drives toward; its gate closes, and
/// learning that agent no longer makes its recognition worse (without the gate, measured: prefix
/// 30% log-loss 2.21 fresh -> 2.33 after 30 traces).
#[test]
fn learning_a_detouring_agent_does_not_make_its_recognition_worse() {
    let curve = curve_of("detour");
    let at = |k: usize| -> Vec<_> { curve.iter().filter(|p| p.learned_traces == k).collect() };
    let (before, after) = (at(0), at(30));
    assert!(before.iter().all(|p| p.observer_open && p.heading_open));
    // Measured (seed 1): the observer gate closed, the heading prior's stayed open; learned
    // detour prior 0.54; log-loss 2.211 / 1.803 / 1.376 -> 2.121 / 1.787 / 1.358 without the
    // calibration map, 1.663 / 1.383 / 1.171 with it (mean temperature 0.92, floor 0.14).
    assert!(after.iter().all(|p| !p.observer_open), "{after:?}");
    for (b, a) in before.iter().zip(&after) {
        assert!(
            a.log_loss <= b.log_loss + 0.02,
            "learning must not make it worse: {b:?} -> {a:?}"
        );
    }
    assert!(after[0].detour_prior.is_some_and(|p| p > 0.4), "{after:?}");
}

/// The calibration map learned per agent (UpdateInformationStatePhase; the posterior tempered
/// and floored by how the agent's earlier demonstrations would have been predicted): on two
/// held-out agents on which the fresh recognizer is overconfident, the log-loss of the true goal
/// on later traces falls at every level (the map never changes the ranking: see the unit tests of
/// `gdgr_recognize::calibration`).
#[test]
fn a_learned_calibration_map_lowers_the_log_loss_of_overconfident_agents() {
    // Measured (seed 1), log-loss at 30 / 50 / 70% before -> after 30 traces: detour 2.211 /
    // 1.803 / 1.376 -> 1.663 / 1.383 / 1.171 (2.121 / 1.787 / 1.358 learned without the map);
    // sac-seed7 1.343 / 0.644 / 0.403 -> 0.931 / 0.569 / 0.307 (1.231 / 0.588 / 0.393).
    for (style, drop) in [("detour", 0.15), ("sac-seed7", 0.05)] {
        let curve = curve_of(style);
        let at = |k: usize| -> Vec<_> { curve.iter().filter(|p| p.learned_traces == k).collect() };
        let (before, after) = (at(0), at(30));
        assert!(before.iter().all(|p| p.temperature.is_none()));
        assert!(after.iter().all(|p| p.temperature.is_some()), "{after:?}");
        for (b, a) in before.iter().zip(&after) {
            assert!(
                a.log_loss <= b.log_loss - drop,
                "{style}: the log-loss must fall by {drop}: {b:?} -> {a:?}"
            );
        }
    }
}

/// UpdateInformationStatePhase learns how often an observed agent detours: demonstrations of an
/// agent that always detours raise its detour prior above the default, those of our PD expert
/// (which never does) lower it.
#[test]
fn the_observer_learns_how_often_an_agent_detours() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let default = gdgr_recognize::marginal::MarginalConfig::default().subgoal_prior;
    let free = maze.free_cells();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut detours, mut direct) = (ObserverState::default(), ObserverState::default());
    let (mut r_detour, mut r_direct) = (Vec::new(), Vec::new());
    let always = DetourParams {
        detour_probability: 1.0,
        hesitate_probability: 0.0,
        ..Default::default()
    };
    for seed in 0..12u64 {
        let s = maze.cell_center(free[rng.random_range(0..free.len())]);
        let (g, other) = (
            free[rng.random_range(0..free.len())],
            free[rng.random_range(0..free.len())],
        );
        let (g, other) = (maze.cell_center(g), maze.cell_center(other));
        if g == s || other == g || other == s {
            continue;
        }
        let goals = [Goal(g), Goal(other)];
        let mut a = DetourAgent::new(&maze, g, always, seed).unwrap();
        let t =
            gdgr_recognize::trace::run_trace(&maze, s, g, seed, MAX_STEPS, |o| a.act(o)).unwrap();
        if a.via().is_some() && t.success {
            let obs = t.observations();
            r_detour.push(detour_responsibility(&maze, g, &obs).unwrap());
            detours.learn(&maze, &goals, &obs, None);
        }
        let t = expert_trace(&maze, s, g, 0.0, seed, MAX_STEPS).unwrap();
        if t.success {
            let obs = t.observations();
            r_direct.push(detour_responsibility(&maze, g, &obs).unwrap());
            direct.learn(&maze, &goals, &obs, None);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(r_detour.len() >= 6 && r_direct.len() >= 6);
    assert!(
        mean(&r_detour) > 0.6 && mean(&r_direct) < 0.15,
        "detour responsibility: detouring agent {r_detour:?}, direct agent {r_direct:?}"
    );
    let (learned_detour, learned_direct) = (
        detours.subgoal_prior(default).unwrap(),
        direct.subgoal_prior(default).unwrap(),
    );
    assert!(
        learned_detour > 0.5 && learned_direct < default,
        "learned detour priors {learned_detour} and {learned_direct} (default {default})"
    );
    // The learned prior is what the recognizer is configured with.
    let mut cfg = gdgr_recognize::RecognizerConfig::for_observed_agents();
    detours.configure(&mut cfg, None);
    assert_eq!(cfg.marginal.subgoal_prior, learned_detour);
    // ... and it survives the store's numbers.
    let back = ObserverState::from_stats(
        gdgr_recognize::observer::STATS_FORMAT,
        &detours.to_stats(),
        detours.demos,
        vec![],
    )
    .unwrap();
    assert_eq!(back.subgoal_prior(default), Some(learned_detour));
}
