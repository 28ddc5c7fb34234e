//! The marginal scorer (`Scorer::Marginal`): calibrated behaviour on agents no model explains,
//! soft end-of-trace evidence for logger-format traces, and sampling-rate invariance.

use gdgr_core::{Goal, Maze};
use gdgr_recognize::model::MazeOnly;
use gdgr_recognize::{Observation, Recognizer, RecognizerConfig};

fn four_rooms() -> Maze {
    Maze::builtin("four_rooms").unwrap()
}

fn goals(m: &Maze, cells: &[(usize, usize)]) -> Vec<Goal> {
    cells
        .iter()
        .map(|&(x, y)| Goal(m.cell_center(gdgr_core::Cell::new(x, y))))
        .collect()
}

/// The unit action along a state's velocity (an agent steering the way it moves).
fn along_velocity(s: [f32; 4]) -> [f32; 2] {
    let n = (s[2].powi(2) + s[3].powi(2)).sqrt().max(1e-6);
    [s[2] / n, s[3] / n]
}

/// Positions along a polyline at `speed` m/s, one per 0.01 s step, with consistent velocities.
fn drive(points: &[[f32; 2]], speed: f32) -> Vec<Observation> {
    let mut out = Vec::new();
    let mut t = 0u64;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len / (speed * 0.01)).ceil() as usize;
        let v = [(b[0] - a[0]) / len * speed, (b[1] - a[1]) / len * speed];
        for i in 0..n {
            let f = i as f32 / n as f32;
            out.push(Observation::new(
                t,
                [
                    a[0] + (b[0] - a[0]) * f,
                    a[1] + (b[1] - a[1]) * f,
                    v[0],
                    v[1],
                ],
                None,
            ));
            t += 1;
        }
    }
    out
}

fn run(maze: &Maze, goals: &[Goal], obs: &[Observation], ended: bool) -> Vec<f64> {
    let model = MazeOnly(maze.clone());
    let mut r = Recognizer::for_maze(maze, goals, RecognizerConfig::for_observed_agents()).unwrap();
    for o in obs {
        r.observe(&model, *o).unwrap();
    }
    if ended {
        r.end_of_trace();
    }
    r.posterior().to_vec()
}

#[test]
fn an_agent_that_heads_for_no_goal_leaves_the_posterior_near_the_prior() {
    let m = four_rooms();
    // Circles in the top-left room, around (2.5, 2.5), for three laps.
    let c = m.cell_center(gdgr_core::Cell::new(2, 2));
    let ring: Vec<[f32; 2]> = (0..=36)
        .map(|i| {
            let a = i as f32 / 12.0 * std::f32::consts::TAU;
            [c[0] + 0.8 * a.cos(), c[1] + 0.8 * a.sin()]
        })
        .collect();
    let g = goals(&m, &[(7, 3), (3, 7), (8, 8), (8, 2)]);
    let p = run(&m, &g, &drive(&ring, 1.0), false);
    let top = p.iter().copied().fold(0.0, f64::max);
    assert!(
        top < 0.5,
        "an agent going round in circles is no evidence: {p:?}"
    );
}

#[test]
fn a_straight_approach_is_recognized_and_a_logger_trace_ends_at_its_goal() {
    let m = four_rooms();
    // From (1,1) straight right toward (3,1), goal A; (4,1) lies further on the same line.
    let start = m.cell_center(gdgr_core::Cell::new(1, 1));
    let a = m.cell_center(gdgr_core::Cell::new(3, 1));
    let g = goals(&m, &[(3, 1), (4, 1), (1, 4)]);
    // The logger's last row is 0.47 m short of A (the state inside the radius is not written).
    let stop = [a[0] - 0.47, a[1]];
    let obs = drive(&[start, stop], 1.5);
    let open = run(&m, &g, &obs, false);
    // Moving right: (1,4) below is ruled out, A and the goal beyond it stay open.
    assert!(open[2] < 0.05, "{open:?}");
    assert!(
        open[0] > 0.2 && open[1] > 0.2,
        "A and B are both ahead: {open:?}"
    );
    let ended = run(&m, &g, &obs, true);
    assert!(ended[0] > 0.9, "the trace ended at A: {ended:?}");
}

#[test]
fn the_evidence_does_not_depend_on_the_sampling_rate() {
    let m = four_rooms();
    let path = [
        m.cell_center(gdgr_core::Cell::new(1, 1)),
        m.cell_center(gdgr_core::Cell::new(4, 2)),
        m.cell_center(gdgr_core::Cell::new(5, 2)),
        m.cell_center(gdgr_core::Cell::new(7, 3)),
    ];
    let g = goals(&m, &[(7, 3), (3, 7), (8, 8), (7, 1)]);
    let obs = drive(&path, 1.5);
    let every: Vec<f64> = run(&m, &g, &obs, false);
    let fifth: Vec<Observation> = obs.iter().step_by(5).copied().collect();
    let sparse = run(&m, &g, &fifth, false);
    for (a, b) in every.iter().zip(&sparse) {
        assert!(
            (a - b).abs() < 0.1,
            "every step {every:?} vs every 5th {sparse:?}"
        );
    }
    assert!(every[0] > 0.5, "{every:?}");
}

#[test]
fn duplicate_goals_are_refused_by_index() {
    let m = four_rooms();
    let g = goals(&m, &[(7, 3), (3, 7), (7, 3)]);
    let e = Recognizer::for_maze(&m, &g, RecognizerConfig::for_observed_agents())
        .unwrap_err()
        .to_string();
    assert!(e.contains("goal 2") || e.contains("2"), "{e}");
    assert!(e.contains("same point as goal 0"), "{e}");
}

/// Steers straight at whatever point it is asked about (walls ignored: the test stays in one
/// room), full push, spread 0.1 per component times the scale.
struct Pursuit(Maze);

impl Pursuit {
    fn mean(obs: [f32; 4], g: [f32; 2]) -> [f32; 2] {
        let (dx, dy) = (g[0] - obs[0], g[1] - obs[1]);
        let len = (dx * dx + dy * dy).sqrt().max(1e-6);
        [dx / len, dy / len]
    }
}

impl gdgr_recognize::GoalModel for Pursuit {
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
        for (i, g) in goals.iter().enumerate() {
            for (k, s) in scales.iter().enumerate() {
                out[i * scales.len() + k] = gdgr_recognize::math::clipped_gaussian_log_lik2(
                    Self::mean(obs, *g),
                    0.1 * s,
                    action,
                    gdgr_recognize::math::DEFAULT_CLIP_BOUND_TOL,
                ) as f32;
            }
        }
        Ok(())
    }
    fn value(
        &self,
        _: [f32; 4],
        _: &[[f32; 2]],
        _: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        Err(gdgr_recognize::model::ModelError::Unsupported("values"))
    }
    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        for (o, g) in out.iter_mut().zip(goals) {
            *o = Self::mean(obs, *g);
        }
        Ok(())
    }
    fn maze(&self) -> Option<&Maze> {
        Some(&self.0)
    }
}

#[test]
fn actions_that_first_follow_the_way_to_somewhere_else_do_not_condemn_the_true_goal() {
    let m = four_rooms();
    // In the top-left room: from (1,1) the agent first steers for (3,3) (an intermediate point),
    // then turns down-left for its goal A at (1,4). On the first leg every action is exactly what
    // the model would do for B at (4,4), which lies straight on beyond (3,3).
    let p = |x, y| m.cell_center(gdgr_core::Cell::new(x, y));
    let (start, via, a) = (p(1, 1), p(3, 3), p(1, 4));
    let g = goals(&m, &[(1, 4), (4, 4), (4, 1)]);
    let turn = [
        via[0] + (a[0] - via[0]) * 0.4,
        via[1] + (a[1] - via[1]) * 0.4,
    ];
    let mut obs = drive(&[start, via, turn], 1.5);
    for o in obs.iter_mut() {
        let n = (o.state[2].powi(2) + o.state[3].powi(2)).sqrt();
        o.action = Some([o.state[2] / n, o.state[3] / n]);
    }
    let model = Pursuit(m.clone());
    let posterior = |on: bool| {
        let mut cfg = RecognizerConfig::for_observed_agents();
        cfg.marginal.action_subgoals = on;
        let mut r = Recognizer::for_maze(&m, &g, cfg).unwrap();
        for o in &obs {
            r.recognition_inference(&[&model], *o).unwrap();
        }
        r.posterior().to_vec()
    };
    let (with, without) = (posterior(true), posterior(false));
    eprintln!("with {with:?} without {without:?}");
    // Without the hypothesis the first leg's actions count as evidence for B alone.
    assert!(without[0] < 0.5, "{without:?}");
    assert!(
        with[0] > 0.5,
        "after the turn A leads: {with:?} (without: {without:?})"
    );
    assert!(with[0] > without[0] + 0.2, "{with:?} vs {without:?}");
}

/// [`Pursuit`] built for a fixed goal list (as the observer model of a task would be, or any
/// user model): a point it does not know is refused with `UnknownGoal` (or, with `nan`, answered
/// with NaN); `scaled` false refuses widened spreads. Counts the calls that asked about more points
/// than its goals.
struct FixedGoals {
    inner: Pursuit,
    goals: Vec<[f32; 2]>,
    scaled: bool,
    nan: bool,
    asked_beyond: std::cell::Cell<usize>,
    /// The points of every query.
    queries: std::cell::RefCell<Vec<Vec<[f32; 2]>>>,
}

impl FixedGoals {
    fn new(maze: &Maze, goals: Vec<[f32; 2]>, scaled: bool, nan: bool) -> Self {
        Self {
            inner: Pursuit(maze.clone()),
            goals,
            scaled,
            nan,
            asked_beyond: Default::default(),
            queries: Default::default(),
        }
    }
    fn check(&self, goals: &[[f32; 2]]) -> Result<(), gdgr_recognize::model::ModelError> {
        self.queries.borrow_mut().push(goals.to_vec());
        if goals.len() > self.goals.len() {
            self.asked_beyond.set(self.asked_beyond.get() + 1);
        }
        match goals.iter().position(|g| !self.goals.contains(g)) {
            Some(i) if !self.nan => {
                Err(gdgr_recognize::model::ModelError::UnknownGoal { goal: goals[i] })
            }
            _ => Ok(()),
        }
    }
    fn poison(&self, goals: &[[f32; 2]], out: &mut [f32], per: usize) {
        for (i, g) in goals.iter().enumerate() {
            if !self.goals.contains(g) {
                out[i * per..(i + 1) * per].fill(f32::NAN);
            }
        }
    }
}

impl gdgr_recognize::GoalModel for FixedGoals {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.check(goals)?;
        self.inner.action_log_likelihood(obs, action, goals, out)?;
        self.poison(goals, out, 1);
        Ok(())
    }
    fn action_log_likelihood_scaled(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        scales: &[f32],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        if !self.scaled {
            return Err(gdgr_recognize::model::ModelError::Unsupported("scales"));
        }
        self.check(goals)?;
        self.inner
            .action_log_likelihood_scaled(obs, action, goals, scales, out)?;
        self.poison(goals, out, scales.len());
        Ok(())
    }
    fn value(
        &self,
        o: [f32; 4],
        g: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.inner.value(o, g, out)
    }
    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), gdgr_recognize::model::ModelError> {
        self.check(goals)?;
        self.inner.mean_action(obs, goals, out)
    }
    fn maze(&self) -> Option<&Maze> {
        self.inner.maze()
    }
}

/// A model that does not know the intermediate targets is asked about them once, then about
/// the goals only (its detour hypothesis scored with the generic density), with and without
/// widened spreads; a model that answers NaN for a target is refused with an error naming it.
#[test]
fn a_model_built_for_its_goals_only_is_asked_about_the_targets_once() {
    let m = four_rooms();
    let p = |x, y| m.cell_center(gdgr_core::Cell::new(x, y));
    let g = goals(&m, &[(1, 4), (4, 4), (4, 1)]);
    let mut obs = drive(&[p(1, 1), p(1, 4)], 1.5);
    for o in obs.iter_mut() {
        o.action = Some(along_velocity(o.state));
    }
    let points: Vec<[f32; 2]> = g.iter().map(|g| g.0).collect();
    for scaled in [true, false] {
        let model = FixedGoals::new(&m, points.clone(), scaled, false);
        let mut r = Recognizer::for_maze(&m, &g, RecognizerConfig::for_observed_agents()).unwrap();
        for o in &obs {
            r.recognition_inference(&[&model], *o).unwrap();
        }
        let post = r.posterior();
        assert!(
            post.iter().all(|v| v.is_finite()) && post[0] > 0.9,
            "scaled {scaled}: {post:?}"
        );
        // Asked about the targets once, then never again (the scaled call that refuses scales
        // is refused before it looks at the points).
        assert_eq!(model.asked_beyond.get(), 1, "scaled {scaled}");
    }
    let model = FixedGoals::new(&m, points, true, true);
    let mut r = Recognizer::for_maze(&m, &g, RecognizerConfig::for_observed_agents()).unwrap();
    let e = obs
        .iter()
        .find_map(|o| r.recognition_inference(&[&model], *o).err())
        .expect("a NaN likelihood is refused")
        .to_string();
    assert!(e.contains("intermediate target"), "{e}");
}

#[test]
fn an_action_due_on_a_chords_observation_is_scored_on_the_next_one() {
    use gdgr_recognize::marginal::{MarginalConfig, MarginalState};
    let m = four_rooms();
    let p = |x, y| m.cell_center(gdgr_core::Cell::new(x, y));
    let points: Vec<[f32; 2]> = goals(&m, &[(1, 4), (4, 4), (4, 1)])
        .iter()
        .map(|g| g.0)
        .collect();
    let model = Pursuit(m.clone());
    // Per observation: (chord scored, action scored).
    let run = |stagger: bool, speed: f32| -> Vec<(bool, bool)> {
        let cfg = MarginalConfig {
            stagger_actions: stagger,
            ..MarginalConfig::default()
        };
        let mut st = MarginalState::new(cfg, Some(&m), &points);
        drive(&[p(1, 1), p(1, 4), p(4, 4)], speed)
            .iter()
            .map(|o| {
                let a = along_velocity(o.state);
                let chord = st.observe_position([o.state[0], o.state[1]]);
                let act = st
                    .observe_action(&[&model], &points, o.state, a, 1e-3)
                    .unwrap();
                (chord, act)
            })
            .collect()
    };
    let both = |v: &[(bool, bool)]| v.iter().filter(|(c, a)| *c && *a).count();
    let actions = |v: &[(bool, bool)]| v.iter().filter(|(_, a)| *a).count();
    // A slow agent (1.5 cm per observation): with equal spacings the two streams fire together.
    let (plain, staggered) = (run(false, 1.5), run(true, 1.5));
    assert!(both(&plain) > 10, "the streams coincide unstaggered");
    assert_eq!(both(&staggered), 0, "no observation pays for both");
    assert!(
        actions(&staggered).abs_diff(actions(&plain)) <= 1,
        "as many actions scored: {} vs {}",
        actions(&staggered),
        actions(&plain)
    );
    for (i, w) in staggered.windows(2).enumerate() {
        if w[0].0 && !w[0].1 && plain[i].1 {
            assert!(
                w[1].1,
                "the action put off at observation {i} is scored on the next"
            );
        }
    }
    // A fast one (30 cm per observation: a chord on every observation): an action is put off
    // once, never twice in a row.
    let fast = run(true, 30.0);
    assert!(
        fast.iter().skip(1).all(|(c, _)| *c),
        "a chord every observation"
    );
    assert!(
        fast.windows(2).all(|w| w[0].1 || w[1].1),
        "never two observations in a row without an action: {fast:?}"
    );
}

#[test]
fn a_goal_at_an_intermediate_target_is_asked_about_once() {
    let m = four_rooms();
    let p = |x, y| m.cell_center(gdgr_core::Cell::new(x, y));
    let targets = gdgr_recognize::marginal::intermediate_targets(&m);
    // Two goals on targets' cell centres (odd cells), one not.
    let g = goals(&m, &[(1, 4), (3, 3), (7, 7)]);
    let on_targets = g.iter().filter(|g| targets.contains(&g.0)).count();
    assert_eq!(on_targets, 2, "the test's goals: two on targets");
    let mut obs = drive(&[p(1, 1), p(1, 4)], 1.5);
    for o in obs.iter_mut() {
        o.action = Some(along_velocity(o.state));
    }
    // A model that answers for every point and records what it was asked.
    let model = FixedGoals::new(
        &m,
        g.iter()
            .map(|g| g.0)
            .chain(targets.iter().copied())
            .collect(),
        true,
        false,
    );
    let mut r = Recognizer::for_maze(&m, &g, RecognizerConfig::for_observed_agents()).unwrap();
    for o in &obs {
        r.recognition_inference(&[&model], *o).unwrap();
    }
    assert!(r.posterior()[0] > 0.9, "{:?}", r.posterior());
    let queries = model.queries.borrow();
    assert!(!queries.is_empty());
    for q in queries.iter() {
        assert_eq!(q.len(), g.len() + targets.len() - on_targets, "{q:?}");
        for (i, a) in q.iter().enumerate() {
            assert!(!q[..i].contains(a), "{a:?} asked twice in {q:?}");
        }
        // The goals first, in their order; every target is among the points.
        assert!(g.iter().zip(q.iter()).all(|(g, a)| g.0 == *a));
        assert!(targets.iter().all(|t| q.contains(t)));
    }
}

/// An action scored against another number of goals than the task's is refused at once, at any
/// point of the stream (also where it would have been deferred or spaced out), and leaves the
/// state as it was: the stream goes on exactly as one that never saw it.
#[test]
fn an_action_against_another_number_of_goals_is_refused_and_changes_nothing() {
    use gdgr_recognize::marginal::{MarginalConfig, MarginalState};
    let m = four_rooms();
    let p = |x, y| m.cell_center(gdgr_core::Cell::new(x, y));
    let pts: Vec<[f32; 2]> = goals(&m, &[(1, 4), (3, 3), (7, 7)])
        .iter()
        .map(|g| g.0)
        .collect();
    let model = Pursuit(m.clone());
    let mut a = MarginalState::new(MarginalConfig::default(), Some(&m), &pts);
    let mut b = a.clone();
    let mut refused = 0;
    for o in drive(&[p(1, 1), p(1, 4)], 1.5) {
        let act = along_velocity(o.state);
        let pos = [o.state[0], o.state[1]];
        assert_eq!(a.observe_position(pos), b.observe_position(pos));
        assert!(
            a.observe_action(&[&model], &pts[..2], o.state, act, 1e-3)
                .is_err()
        );
        refused += 1;
        assert_eq!(
            a.observe_action(&[&model], &pts, o.state, act, 1e-3)
                .unwrap(),
            b.observe_action(&[&model], &pts, o.state, act, 1e-3)
                .unwrap()
        );
    }
    assert!(refused > 10 && a.scored_actions() > 0);
    assert_eq!(a.scored_actions(), b.scored_actions());
    assert_eq!(a.log_evidence(), b.log_evidence());
}
