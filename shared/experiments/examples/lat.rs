//! Development profile of the deployed recognizer's per-observation cost, by part: `cargo run
//! --release -p gdgr-experiments --example lat` times `Recognizer::recognition_inference` (10 goals, the
//! shipped GC policy, 30 pd-expert traces) with each evidence stream switched off in turn.
//! `LAT_ONLY=<variant>` times that variant alone (for a profiler, or alternated between
//! processes), `LAT_REPS=k` runs the 30 traces k times. Each trace is a new task, so its first
//! observation (about 100 us: caches cold after the task's set-up) is among the slowest 1%. The
//! benchmark of record is `gdgr bench recognize` (one long task).

use gdgr_core::stats::Summary;
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::{GoalModel, Recognizer, RecognizerConfig};
use std::path::PathBuf;
fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let (policy, meta) = Policy::load(root.join("policies/four_rooms"))?;
    let gc = PolicyGoalModel::new(policy, &meta, maze.clone());
    let set = gdgr_zoo::read_set(&root.join("tests/data/zoo"), "four_rooms", "pd-expert")?;
    let goals: Vec<gdgr_core::Goal> = [
        [-4., 4.],
        [4., 4.],
        [-4., -4.],
        [4., -4.],
        [0., 3.],
        [3., 0.],
        [-3., 0.],
        [0., -3.],
        [2., 2.],
        [-2., -2.],
    ]
    .iter()
    .map(|g| gdgr_core::Goal([g[0], g[1]]))
    .collect();
    let models: Vec<&dyn GoalModel> = vec![&gc];
    let burn_gc = BurnActor(&gc);
    let burn_models: Vec<&dyn GoalModel> = vec![&burn_gc];
    type Variant<'a> = (&'a str, Box<dyn Fn(&mut RecognizerConfig)>);
    let variants: Vec<Variant> = vec![
        ("default", Box::new(|_c| {})),
        // Before the staggered streams (2026-12-17): an action due on a chord's observation is
        // scored on it.
        (
            "unstaggered",
            Box::new(|c| c.marginal.stagger_actions = false),
        ),
        // A learned agent's calibration map (here its prior alone: every one of the 35
        // (temperature, floor) hypotheses weighted): what every reported posterior then costs.
        (
            "calibrated",
            Box::new(|c| {
                c.tempering = gdgr_recognize::calibration::Tempering::learned(
                    &[0.0; gdgr_recognize::calibration::CALIBRATION_MAPS],
                )
            }),
        ),
        ("no subgoal", Box::new(|c| c.marginal.subgoal_prior = 0.0)),
        (
            "no action subgoal",
            Box::new(|c| c.marginal.action_subgoals = false),
        ),
        ("no actions", Box::new(|c| c.marginal.actions = false)),
        (
            "any route only",
            Box::new(|c| c.marginal.routes = vec![gdgr_recognize::marginal::Route::AnyAngle]),
        ),
        (
            "1 scale",
            Box::new(|c| c.marginal.action_scales = vec![1.0]),
        ),
        // The recognizer as it was before the host actor and the action stream's detour
        // hypothesis (2026-12-16, fourth session): burn's forward pass, actions scored for the
        // goals only.
        (
            "burn, no action subgoal",
            Box::new(|c| c.marginal.action_subgoals = false),
        ),
    ];
    // `LAT_ONLY=<name>` times one variant and nothing else (for a profiler).
    let only = std::env::var("LAT_ONLY").ok();
    if only.is_none() {
        let g2: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let mut out = vec![0.0f32; 40];
        let mut ts = Vec::new();
        for i in 0..3000 {
            let s = std::time::Instant::now();
            gc.action_log_likelihood_scaled(
                [0.1 * (i % 7) as f32, 1.0, 0.5, -0.5],
                [0.3, -0.2],
                &g2,
                &[1.0, 2.0, 4.0, 8.0],
                &mut out,
            )?;
            ts.push(s.elapsed().as_secs_f64() * 1e6);
        }
        let s = Summary::of(&ts);
        println!(
            "policy forward + 4 scales, 10 goals: p50 {:.1} p99 {:.1}",
            s.p50, s.p99
        );
        // Interleaved, so that the VM's drift hits every row count alike.
        let counts = [10usize, 18, 26];
        let gs: Vec<Vec<[f32; 2]>> = counts
            .iter()
            .map(|&r| g2.iter().cycle().take(r).copied().collect())
            .collect();
        let mut ts = vec![Vec::new(); counts.len()];
        for i in 0..3000 {
            let obs = [0.1 * (i % 7) as f32, 1.0, 0.5, -0.5];
            for (k, g) in gs.iter().enumerate() {
                let mut out = vec![0.0f32; g.len() * 4];
                let s = std::time::Instant::now();
                gc.action_log_likelihood_scaled(
                    obs,
                    [0.3, -0.2],
                    g,
                    &[1.0, 2.0, 4.0, 8.0],
                    &mut out,
                )?;
                ts[k].push(s.elapsed().as_secs_f64() * 1e6);
            }
        }
        for (k, t) in ts.iter().enumerate() {
            let s = Summary::of(t);
            println!(
                "policy forward + 4 scales, {} goals: p50 {:.1} p99 {:.1}",
                counts[k], s.p50, s.p99
            );
        }
    }
    // Each stream of the marginal scorer alone, on the same observations: a chord
    // (`observe_position` when it scores) and an action (`observe_action`).
    if only.is_none() {
        use gdgr_recognize::marginal::{MarginalConfig, MarginalState};
        let g2: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        for (name, sub, asub) in [
            ("no targets", 0.0, false),
            ("heading targets", 0.2, false),
            ("both targets", 0.2, true),
        ] {
            let cfg = MarginalConfig {
                subgoal_prior: sub,
                action_subgoals: asub,
                ..MarginalConfig::default()
            };
            let (mut tc, mut ta) = (Vec::new(), Vec::new());
            for t in set.traces.iter().take(30) {
                let mut st = MarginalState::new(cfg.clone(), Some(&maze), &g2);
                for o in t.observations(true, true) {
                    let s = std::time::Instant::now();
                    let chord = st.observe_position([o.state[0], o.state[1]]);
                    let e = s.elapsed().as_secs_f64() * 1e6;
                    if chord {
                        tc.push(e);
                    }
                    if let Some(a) = o.action {
                        let s = std::time::Instant::now();
                        if st.observe_action(&models, &g2, o.state, a, 1e-3)? {
                            ta.push(s.elapsed().as_secs_f64() * 1e6);
                        }
                    }
                }
            }
            let (c, a) = (Summary::of(&tc), Summary::of(&ta));
            println!(
                "{name:16} chord n {} p50 {:.1} p99 {:.1} | action n {} p50 {:.1} p99 {:.1}",
                c.n, c.p50, c.p99, a.n, a.p50, a.p99
            );
        }
    }
    for (name, f) in variants {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let mut cfg = RecognizerConfig::for_observed_agents();
        f(&mut cfg);
        let models = if name.starts_with("burn") {
            &burn_models
        } else {
            &models
        };
        let mut ts = Vec::new();
        let reps: usize = std::env::var("LAT_REPS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        for t in set.traces.iter().take(30).cycle().take(30 * reps) {
            let mut r = Recognizer::for_maze(&maze, &goals, cfg.clone())?;
            for o in t.observations(true, true) {
                let s = std::time::Instant::now();
                r.recognition_inference(models, o)?;
                ts.push(s.elapsed().as_secs_f64() * 1e6);
            }
        }
        let s = Summary::of(&ts);
        println!(
            "{name:16} n {} p50 {:.1} p90 {:.1} p99 {:.1} max {:.1}",
            s.n, s.p50, s.p90, s.p99, s.max
        );
    }
    Ok(())
}

/// The GC policy through burn's forward pass (what `PolicyGoalModel` did before its host actor).
struct BurnActor<'a>(&'a PolicyGoalModel);

impl GoalModel for BurnActor<'_> {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.action_log_likelihood_scaled(obs, action, goals, &[1.0], out)
    }
    fn action_log_likelihood_scaled(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        scales: &[f32],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        let lik = gdgr_recognize::math::TanhActionLik::new(
            action,
            gdgr_learn::goal_model::BOUND_TOLERANCE,
        );
        let sc = gdgr_recognize::math::Scales::new(scales);
        for (a, o) in self
            .0
            .policy()
            .forward(&[obs], goals)
            .into_iter()
            .zip(out.chunks_mut(scales.len()))
        {
            lik.log_lik_scaled(a.mean, a.log_std, &sc, o);
        }
        Ok(())
    }
    fn value(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.0.value(obs, goals, out)
    }
    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.0.mean_action(obs, goals, out)
    }
    fn name(&self) -> &str {
        self.0.name()
    }
    fn maze(&self) -> Option<&gdgr_core::Maze> {
        self.0.maze()
    }
}
