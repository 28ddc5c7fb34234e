//! The observer model learns an agent the recognizer was never tuned on: recognition of that
//! agent's later traces gets better along a task sequence, and stays calibrated.

use std::path::PathBuf;

use gdgr_experiments::zoo_eval::{LearnSpec, learning_curve};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::RecognizerConfig;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn learning_a_held_out_agent_raises_prefix_accuracy_on_its_later_traces() {
    let (policy, meta) = Policy::load(root().join("policies/four_rooms")).unwrap();
    let maze = gdgr_core::Maze::builtin("four_rooms").unwrap();
    let gc = PolicyGoalModel::new(policy, &meta, maze);
    // mujoco-pd: real-MuJoCo traces of a waypoint PD controller, held out of all tuning.
    let curve = learning_curve(&LearnSpec {
        dir: root().join("tests/data/zoo"),
        map: "four_rooms".into(),
        style: "mujoco-pd".into(),
        n_learn: 30,
        n_test: 30,
        checkpoints: vec![0, 30],
        levels: vec![0.3, 0.5, 0.7],
        config: RecognizerConfig::for_observed_agents(),
        policy: Some(&gc),
        seed: 1,
    })
    .unwrap();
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
    let mean = |v: &[&gdgr_experiments::zoo_eval::CurvePoint]| {
        v.iter().map(|p| p.accuracy).sum::<f64>() / v.len() as f64
    };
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
