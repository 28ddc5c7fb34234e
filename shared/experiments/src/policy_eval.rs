//! `gdgr eval --synthetic` and `--domains`: the recognizer with the GC policy conditioned on each
//! goal (the settings `EvalConfig::recognizer` gives: the clamped action likelihood for the
//! synthetic suite, the deployed settings for `--domains`) on traces made in our simulator,
//! against the ceiling of each level.
//!
//! Agents: the expert controller with action noise 0, 0.1 and 0.3, and the GC policy sampling
//! stochastically. Tasks: gr_libs L1-L5 of four_rooms (every goal of every task, from the start
//! cell) and random goal sets of 3-8 goals from random starts. Each trace is observed at every
//! observability level, as its prefix and as a sorted random subset.
//!
//! The ceiling of a level is the accuracy of recognizing with the agent's true generative model
//! (the expert model with the agent's noise; the GC policy itself for GC traces) by exact Bayes
//! on the actions (no clamp; value evidence only where no action explains a step): a short
//! prefix toward goals that share a path is ambiguous for anyone.

use gdgr_core::{Cell, Goal, Maze};
use gdgr_learn::agent::policy_trace;
use gdgr_learn::{Policy, PolicyGoalModel, PolicyMeta};
use gdgr_recognize::trace::{Trace, expert_trace, prefix, sorted_random_subset};
use gdgr_recognize::{
    Calibration, Case, ExpertModel, ExpertModelConfig, Forecast, GoalModel, Metrics,
    RecognizerConfig, ValueEvidence, calibration, gr_libs_tasks, metrics, recognize_trace_in_maze,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::table::Table;

pub use crate::view::{LEVELS, Mode};
/// Start positions are jittered by up to this much (metres) around the start cell's centre.
pub const START_JITTER: f32 = 0.25;
/// Episode limit of the observed agents.
pub const MAX_STEPS: u32 = 1000;
/// The goal: within this much accuracy of the ceiling at every level.
pub const GAP_GOAL: f64 = 0.05;
/// Smallest and largest random goal sets.
pub const RANDOM_GOALS: (usize, usize) = (3, 8);

/// An observed agent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Agent {
    Expert { noise: f32 },
    GcPolicy,
}

impl Agent {
    pub fn name(&self) -> String {
        self.to_string()
    }
}

impl std::fmt::Display for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Agent::Expert { noise } => f.pad(&format!("expert {noise}")),
            Agent::GcPolicy => f.pad("gc-policy"),
        }
    }
}

/// Which recognition problems a row covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskSet {
    /// gr_libs L1-L5 of four_rooms, every goal of every task.
    GrLibs,
    /// Random goal sets of 3-8 goals from random starts.
    Random,
    /// Both pooled.
    All,
}

impl TaskSet {
    pub fn name(self) -> &'static str {
        match self {
            TaskSet::GrLibs => "gr_libs",
            TaskSet::Random => "random",
            TaskSet::All => "all",
        }
    }
}

impl std::fmt::Display for TaskSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// How the random goal sets are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum GoalSets {
    /// [`RANDOM_GOALS`] goals, any free cells, from any other free cell (the synthetic suite's
    /// four_rooms sets). In a small maze the same count is a denser set: not comparable across
    /// mazes.
    Uniform,
    /// The same distribution relative to any maze: `k` uniform in `goals` (inclusive), and every
    /// pair among the start and the goals at least `separation` of the maze's path diameter
    /// apart ([`PathDistances::diameter`], at least 1 cell). Drawn by rejection: a start, then
    /// goals in random order kept when far enough from the start and every goal kept so far;
    /// up to [`SEPARATED_TRIES`] tries per set, else an error naming the maze.
    Separated {
        goals: (usize, usize),
        separation: f64,
    },
}

/// Tries of [`GoalSets::Separated`] per goal set before the maze is taken as too small for it.
pub const SEPARATED_TRIES: usize = 1000;

/// Shortest 4-connected path lengths, in cells, between every pair of free cells of a maze.
pub struct PathDistances {
    width: usize,
    cells: usize,
    /// `dist[a * cells + b]`, cells indexed `y * width + x`; `u32::MAX`: unreachable or a wall.
    dist: Vec<u32>,
}

impl PathDistances {
    /// Breadth-first from every free cell.
    pub fn new(maze: &Maze) -> Self {
        let (w, h) = (maze.width(), maze.height());
        let n = w * h;
        let mut dist = vec![u32::MAX; n * n];
        let mut queue = std::collections::VecDeque::new();
        for src in maze.free_cells() {
            let row = &mut dist[(src.y * w + src.x) * n..][..n];
            row[src.y * w + src.x] = 0;
            queue.push_back(src);
            while let Some(c) = queue.pop_front() {
                let d = row[c.y * w + c.x];
                let steps = [(0isize, 1isize), (0, -1), (1, 0), (-1, 0)];
                for (dx, dy) in steps {
                    let (x, y) = (c.x as isize + dx, c.y as isize + dy);
                    if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                        continue;
                    }
                    let next = Cell {
                        x: x as usize,
                        y: y as usize,
                    };
                    if maze.is_wall(next) || row[next.y * w + next.x] != u32::MAX {
                        continue;
                    }
                    row[next.y * w + next.x] = d + 1;
                    queue.push_back(next);
                }
            }
        }
        Self {
            width: w,
            cells: n,
            dist,
        }
    }

    /// Path length from `a` to `b` in cells (`u32::MAX`: not connected).
    pub fn get(&self, a: Cell, b: Cell) -> u32 {
        self.dist[(a.y * self.width + a.x) * self.cells + b.y * self.width + b.x]
    }

    /// The longest shortest path between two connected free cells.
    pub fn diameter(&self) -> u32 {
        self.dist
            .iter()
            .copied()
            .filter(|d| *d != u32::MAX)
            .max()
            .unwrap_or(0)
    }
}

/// The minimum separation of [`GoalSets::Separated`] in `maze`, in cells.
pub fn separation_cells(paths: &PathDistances, separation: f64) -> u32 {
    ((separation * paths.diameter() as f64).ceil() as u32).max(1)
}

/// One goal set of [`GoalSets::Separated`] of `k` goals: (start cell, goal cells); an error naming
/// the maze when it has none in [`SEPARATED_TRIES`] tries.
pub fn separated_set(
    maze: &Maze,
    paths: &PathDistances,
    k: usize,
    separation: f64,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<(Cell, Vec<Cell>)> {
    let sep = separation_cells(paths, separation);
    let mut free = maze.free_cells();
    for _ in 0..SEPARATED_TRIES {
        free.shuffle(rng);
        let start = free[0];
        let mut kept: Vec<Cell> = Vec::with_capacity(k);
        for &c in &free[1..] {
            let far = |o: &Cell| paths.get(*o, c) != u32::MAX && paths.get(*o, c) >= sep;
            if far(&start) && kept.iter().all(far) {
                kept.push(c);
                if kept.len() == k {
                    return Ok((start, kept));
                }
            }
        }
    }
    anyhow::bail!(
        "maze {}: no set of {k} goals {sep} or more cells apart (and from the start) in {SEPARATED_TRIES} tries: \
         the maze is too small for this goal-set distribution (path diameter {} cells, separation {separation})",
        maze.name(),
        paths.diameter()
    )
}

/// The size of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalConfig {
    pub agents: Vec<Agent>,
    /// Traces per (gr_libs task, goal) and agent.
    pub seeds_per_pair: usize,
    /// Random goal sets per agent.
    pub random_sets: usize,
    /// Include the gr_libs tasks (four_rooms only: another map has random sets only).
    pub gr_libs: bool,
    /// How the random sets are drawn.
    pub goal_sets: GoalSets,
    pub seed: u64,
    /// The recognizer settings evaluated (the deployed defaults unless ablating).
    pub recognizer: RecognizerConfig,
}

impl EvalConfig {
    pub fn agents() -> Vec<Agent> {
        vec![
            Agent::Expert { noise: 0.0 },
            Agent::Expert { noise: 0.1 },
            Agent::Expert { noise: 0.3 },
            Agent::GcPolicy,
        ]
    }

    /// The default size: 4 traces per gr_libs (task, goal) and 100 random sets, per agent.
    pub fn full(seed: u64) -> Self {
        Self {
            agents: Self::agents(),
            seeds_per_pair: 4,
            random_sets: 100,
            gr_libs: true,
            goal_sets: GoalSets::Uniform,
            seed,
            recognizer: RecognizerConfig::for_learned_policy(),
        }
    }

    /// For tests and CI: 1 trace per gr_libs (task, goal), 8 random sets, per agent.
    pub fn quick(seed: u64) -> Self {
        Self {
            agents: Self::agents(),
            seeds_per_pair: 1,
            random_sets: 8,
            gr_libs: true,
            goal_sets: GoalSets::Uniform,
            seed,
            recognizer: RecognizerConfig::for_learned_policy(),
        }
    }

    /// Traces the evaluation generates.
    pub fn n_traces(&self) -> usize {
        self.agents.len() * self.traces_per_agent()
    }

    /// Traces per agent.
    pub fn traces_per_agent(&self) -> usize {
        if !self.gr_libs {
            return self.random_sets;
        }
        let pairs: usize = gr_libs_tasks("four_rooms")
            .map(|t| t.iter().map(|t| t.goals.len()).sum())
            .unwrap_or(0);
        pairs * self.seeds_per_pair + self.random_sets
    }
}

/// One recognition problem: a trace toward `goals[truth]`.
struct Problem {
    tasks: TaskSet,
    goals: Vec<Goal>,
    cells: Vec<Cell>,
    truth: usize,
    trace: Trace,
}

/// One row of the results: an agent, a task set, an observation mode and level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalRow {
    pub agent: Agent,
    pub tasks: TaskSet,
    pub mode: Mode,
    pub observability: f64,
    pub ours: Metrics,
    pub ceiling: Metrics,
    /// Calibration of our posteriors (log-loss, ECE; the uniform posterior's log-loss beside).
    pub ours_calibration: Calibration,
    /// Mean number of observations the view held.
    pub mean_observed: f64,
    /// Mean fraction of the trace observed before the truth took the lead for good, over the
    /// cases that ended on the truth (NaN when none did).
    pub ours_fraction_needed: f64,
    pub ceiling_fraction_needed: f64,
}

impl EvalRow {
    pub fn gap(&self) -> f64 {
        self.ceiling.accuracy - self.ours.accuracy
    }
}

/// The recognizer settings of the ceiling: exact Bayes on actions with the true model.
pub fn ceiling_config() -> RecognizerConfig {
    RecognizerConfig {
        robust: false,
        value_evidence: ValueEvidence::Unexplained,
        keep_history: true,
        ..RecognizerConfig::default()
    }
}

#[derive(Default)]
struct Acc {
    ours: Vec<Case>,
    ceiling: Vec<Case>,
    ours_frac: Vec<f64>,
    ceiling_frac: Vec<f64>,
    ours_forecasts: Vec<Forecast>,
    observed: Vec<f64>,
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn cell_label(maze: &Maze, c: Cell) -> usize {
    c.y * maze.width() + c.x
}

fn jittered(maze: &Maze, cell: Cell, rng: &mut ChaCha8Rng) -> [f32; 2] {
    let c = maze.cell_center(cell);
    [
        c[0] + rng.random_range(-START_JITTER..=START_JITTER),
        c[1] + rng.random_range(-START_JITTER..=START_JITTER),
    ]
}

fn trace_of(
    agent: Agent,
    policy: &Policy,
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
    seed: u64,
) -> anyhow::Result<Trace> {
    Ok(match agent {
        Agent::Expert { noise } => expert_trace(maze, start, goal, noise, seed, MAX_STEPS)?,
        Agent::GcPolicy => policy_trace(policy, maze, start, goal, seed, MAX_STEPS)?,
    })
}

fn problems(
    cfg: &EvalConfig,
    agent: Agent,
    agent_ix: usize,
    policy: &Policy,
    maze: &Maze,
) -> anyhow::Result<Vec<Problem>> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (0x5eed_0000 + agent_ix as u64));
    let mut out = Vec::new();
    let gr_libs = if cfg.gr_libs {
        gr_libs_tasks("four_rooms")?
    } else {
        Vec::new()
    };
    for task in gr_libs {
        for truth in 0..task.goals.len() {
            for _ in 0..cfg.seeds_per_pair {
                let start = jittered(maze, task.start, &mut rng);
                let goals = task.goal_points(maze);
                let seed = rng.random();
                let trace = trace_of(agent, policy, maze, start, goals[truth].0, seed)?;
                out.push(Problem {
                    tasks: TaskSet::GrLibs,
                    goals,
                    cells: task.goals.clone(),
                    truth,
                    trace,
                });
            }
        }
    }
    let free = maze.free_cells();
    let paths = match cfg.goal_sets {
        GoalSets::Separated { .. } => Some(PathDistances::new(maze)),
        GoalSets::Uniform => None,
    };
    for _ in 0..cfg.random_sets {
        let (start_cell, cells) = match (cfg.goal_sets, &paths) {
            (GoalSets::Separated { goals, separation }, Some(paths)) => {
                let k = rng.random_range(goals.0..=goals.1);
                separated_set(maze, paths, k, separation, &mut rng)?
            }
            _ => {
                let k = rng.random_range(RANDOM_GOALS.0..=RANDOM_GOALS.1);
                let mut cells = free.clone();
                cells.shuffle(&mut rng);
                (cells[0], cells[1..=k].to_vec())
            }
        };
        let k = cells.len();
        let goals: Vec<Goal> = cells.iter().map(|c| Goal(maze.cell_center(*c))).collect();
        let truth = rng.random_range(0..k);
        let start = jittered(maze, start_cell, &mut rng);
        let seed = rng.random();
        let trace = trace_of(agent, policy, maze, start, goals[truth].0, seed)?;
        out.push(Problem {
            tasks: TaskSet::Random,
            goals,
            cells,
            truth,
            trace,
        });
    }
    Ok(out)
}

/// Runs the evaluation; `progress(n)` is called after each trace with the traces done.
pub fn run(
    cfg: &EvalConfig,
    policy: &Policy,
    meta: &PolicyMeta,
    maze: &Maze,
    mut progress: impl FnMut(usize),
) -> anyhow::Result<Vec<EvalRow>> {
    let ours_model = PolicyGoalModel::new(policy.clone(), meta, maze.clone());
    let ours_cfg = RecognizerConfig {
        keep_history: true,
        ..cfg.recognizer.clone()
    };
    ours_cfg.validate(1)?;
    let ceil_cfg = ceiling_config();
    // (agent, tasks, mode, level) -> cases
    let mut acc: std::collections::BTreeMap<(usize, TaskSet, Mode, usize), Acc> =
        Default::default();
    let mut done = 0;
    for (ai, &agent) in cfg.agents.iter().enumerate() {
        let probs = problems(cfg, agent, ai, policy, maze)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (0xab5e_0000 + ai as u64));
        for p in &probs {
            let expert;
            let ceiling_model: &dyn GoalModel = match agent {
                Agent::Expert { noise } => {
                    expert = ExpertModel::new(
                        maze,
                        &p.goals,
                        ExpertModelConfig {
                            noise_std: noise,
                            ..ExpertModelConfig::default()
                        },
                    )?;
                    &expert
                }
                Agent::GcPolicy => &ours_model,
            };
            let all = p.trace.observations();
            let labels: Vec<usize> = p.cells.iter().map(|c| cell_label(maze, *c)).collect();
            for (li, &level) in LEVELS.iter().enumerate() {
                for mode in Mode::ALL {
                    let obs = match mode {
                        Mode::Prefix => prefix(&all, level)?,
                        Mode::Subset => sorted_random_subset(&all, level, &mut rng)?,
                    };
                    // The view saw the episode end when it holds the trace's last state.
                    let ended = obs.last().map(|o| o.step) == all.last().map(|o| o.step);
                    let a = acc.entry((ai, p.tasks, mode, li)).or_default();
                    a.observed.push(obs.len() as f64);
                    for (which, model, rc) in [
                        (0, &ours_model as &dyn GoalModel, &ours_cfg),
                        (1, ceiling_model, &ceil_cfg),
                    ] {
                        let r = recognize_trace_in_maze(
                            maze,
                            model,
                            &p.goals,
                            &obs,
                            ended,
                            rc,
                            Some(p.truth),
                        )?;
                        let case = Case {
                            truth: labels[p.truth],
                            predicted: labels[r.argmax],
                            truth_rank: r.truth_rank.unwrap_or(p.goals.len()),
                        };
                        let frac = r
                            .stable_from
                            .filter(|_| r.argmax == p.truth)
                            .map(|s| s.fraction_of_trace(p.trace.len()));
                        if which == 0 {
                            a.ours_forecasts.push(Forecast {
                                posterior: r.posterior.clone(),
                                truth: p.truth,
                            });
                            a.ours.push(case);
                            a.ours_frac.extend(frac);
                        } else {
                            a.ceiling.push(case);
                            a.ceiling_frac.extend(frac);
                        }
                    }
                }
            }
            done += 1;
            progress(done);
        }
    }
    let mut rows = Vec::new();
    let row = |agent: Agent, tasks: TaskSet, mode: Mode, li: usize, a: &Acc| {
        Ok::<_, anyhow::Error>(EvalRow {
            agent,
            tasks,
            mode,
            observability: LEVELS[li],
            ours: metrics(&a.ours),
            ceiling: metrics(&a.ceiling),
            ours_calibration: calibration(&a.ours_forecasts)?,
            mean_observed: mean(&a.observed),
            ours_fraction_needed: mean(&a.ours_frac),
            ceiling_fraction_needed: mean(&a.ceiling_frac),
        })
    };
    for (ai, &agent) in cfg.agents.iter().enumerate() {
        for mode in Mode::ALL {
            for li in 0..LEVELS.len() {
                let mut pooled = Acc::default();
                for tasks in [TaskSet::GrLibs, TaskSet::Random] {
                    if let Some(a) = acc.get(&(ai, tasks, mode, li)) {
                        rows.push(row(agent, tasks, mode, li, a)?);
                        pooled.ours.extend(&a.ours);
                        pooled
                            .ours_forecasts
                            .extend(a.ours_forecasts.iter().cloned());
                        pooled.observed.extend(&a.observed);
                        pooled.ceiling.extend(&a.ceiling);
                        pooled.ours_frac.extend(&a.ours_frac);
                        pooled.ceiling_frac.extend(&a.ceiling_frac);
                    }
                }
                rows.push(row(agent, TaskSet::All, mode, li, &pooled)?);
            }
        }
    }
    Ok(rows)
}

/// The rows as CSV.
pub fn csv(rows: &[EvalRow]) -> String {
    let mut t = Table::new([
        "agent",
        "tasks",
        "mode",
        "observability",
        "n",
        "accuracy",
        "precision",
        "recall",
        "f1",
        "mean_rank",
        "fraction_needed",
        "ceiling_accuracy",
        "ceiling_precision",
        "ceiling_recall",
        "ceiling_f1",
        "ceiling_mean_rank",
        "ceiling_fraction_needed",
        "gap",
    ]);
    for r in rows {
        let (o, c) = (&r.ours, &r.ceiling);
        t.push(vec![
            r.agent.to_string(),
            r.tasks.to_string(),
            r.mode.to_string(),
            r.observability.to_string(),
            o.n.to_string(),
            format!("{:.4}", o.accuracy),
            format!("{:.4}", o.macro_precision),
            format!("{:.4}", o.macro_recall),
            format!("{:.4}", o.macro_f1),
            format!("{:.3}", o.mean_rank),
            format!("{:.3}", r.ours_fraction_needed),
            format!("{:.4}", c.accuracy),
            format!("{:.4}", c.macro_precision),
            format!("{:.4}", c.macro_recall),
            format!("{:.4}", c.macro_f1),
            format!("{:.3}", c.mean_rank),
            format!("{:.3}", r.ceiling_fraction_needed),
            format!("{:.4}", r.gap()),
        ]);
    }
    t.csv()
}

/// The pooled rows (both task sets) as a markdown table.
pub fn markdown(rows: &[EvalRow]) -> String {
    let mut t = Table::new([
        "agent",
        "mode",
        "obs",
        "n",
        "accuracy",
        "ceiling",
        "gap",
        "precision",
        "recall",
        "F1",
        "mean rank",
        "fraction needed (ceiling)",
    ]);
    for r in rows.iter().filter(|r| r.tasks == TaskSet::All) {
        let o = &r.ours;
        t.push(vec![
            r.agent.to_string(),
            r.mode.to_string(),
            r.observability.to_string(),
            o.n.to_string(),
            format!("{:.3}", o.accuracy),
            format!("{:.3}", r.ceiling.accuracy),
            if r.gap() > GAP_GOAL {
                format!("**{:.3}**", r.gap())
            } else {
                format!("{:.3}", r.gap())
            },
            format!("{:.3}", o.macro_precision),
            format!("{:.3}", o.macro_recall),
            format!("{:.3}", o.macro_f1),
            format!("{:.2}", o.mean_rank),
            format!(
                "{:.2} ({:.2})",
                r.ours_fraction_needed, r.ceiling_fraction_needed
            ),
        ]);
    }
    let mut s = t.markdown();
    s.push_str("\n`gap` = ceiling accuracy - ours; in bold where it exceeds the goal (0.05).\n");
    s
}
