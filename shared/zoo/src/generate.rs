//! The generator of one zoo set: a map, a style, noise levels; seeded and deterministic (same
//! spec, same files).
//!
//! Per noise level: `gr_libs_traces` traces on the gr_libs tasks L1..L5 (start cell (1,1), the
//! tasks cycled across noise levels, the true goal drawn at random), then `random_traces` random
//! tasks (3..=8 distinct free goal cells, a start cell not among them). The start is the start
//! cell's centre plus U(-0.25, 0.25) per axis, the true goal its cell's centre plus U(-0.25, 0.25)
//! per axis (as the real env draws them), the other candidates their cell centres; start and
//! goal are rounded to 5 decimals so the files hold the exact points. The tasks depend on the
//! seed and the map only, so every style sees the same tasks. Traces that fail are kept
//! (`success: false`).
use std::path::PathBuf;

use gdgr_core::consts::RESET_NOISE;
use gdgr_core::hash::fnv1a;
use gdgr_core::{Cell, Maze};
use gdgr_recognize::gr_libs_tasks;
use gdgr_recognize::trace::Trace;
use gdgr_sim::expert::ExpertParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use crate::agents::{
    DetourParams, ERRAND_PROBABILITY, MAX_STEPS, PolicyAgent, WaypointParams, detour_trace,
    errand_trace, expert_trace, waypoint_trace,
};
use crate::error::{Result, ZooError};
use crate::format::{FORMAT, ZooManifest, ZooSet, ZooTrace, ZooTraceMeta, check_name};

/// The simulator every generated set is recorded in.
pub const SIMULATOR: &str = "gdgr-sim (rapier2d)";

/// The noise levels of a set by default.
pub const DEFAULT_NOISE: [f32; 3] = [0.0, 0.1, 0.3];

/// An agent style.
#[derive(Debug, Clone, PartialEq)]
pub enum Style {
    /// Our PD expert (`gdgr_sim::expert`), "pd-expert".
    PdExpert,
    /// [`crate::agents::WaypointAgent`], "waypoint".
    Waypoint,
    /// [`crate::agents::DetourAgent`], "detour".
    Detour,
    /// [`crate::agents::WaypointAgent`] that runs an errand first in some episodes, "errand".
    Errand,
    /// A trained GC policy loaded from `dir`, stored as style `name` (e.g. "sac-seed7").
    Policy { dir: PathBuf, name: String },
}

impl Style {
    /// The built-in style of this name (`pd-expert`, `waypoint`, `detour`, `errand`).
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "pd-expert" => Some(Self::PdExpert),
            "waypoint" => Some(Self::Waypoint),
            "detour" => Some(Self::Detour),
            "errand" => Some(Self::Errand),
            _ => None,
        }
    }

    /// The style's name, the file stem.
    pub fn name(&self) -> &str {
        match self {
            Self::PdExpert => "pd-expert",
            Self::Waypoint => "waypoint",
            Self::Detour => "detour",
            Self::Errand => "errand",
            Self::Policy { name, .. } => name,
        }
    }

    /// Whether action noise is added (every style but a policy, which samples its own).
    pub fn takes_noise(&self) -> bool {
        !matches!(self, Self::Policy { .. })
    }

    /// The manifest's description.
    pub fn description(&self) -> String {
        match self {
            Self::PdExpert => {
                let e = ExpertParams::default();
                format!(
                    "gdgr's PD expert (gdgr-sim expert.rs, the model's own expert): 4-connected BFS cell distances, line-of-sight shortcut to the farthest visible path point, desired velocity min(kp d, cruise) with kp {} and cruise {} m/s, a = clip(kd (v_des - v)) with kd {}; i.i.d. Gaussian action noise, clipped to [-1, 1].",
                    e.kp, e.cruise_speed, e.kd
                )
            }
            Self::Waypoint => {
                let w = WaypointParams::default();
                format!(
                    "Planner-driven agent: A* over 8-connected cells (a diagonal only between two free side cells), equal-cost routes broken at random per episode; pure pursuit of a point {} m ahead on the cell-centre polyline; cruise speed U({}, {}) m/s per episode, falling linearly within {} m of the goal (to {} of cruise); velocity P control a = clip({} (v_des - v)); i.i.d. Gaussian action noise, clipped to [-1, 1].",
                    w.lookahead,
                    w.cruise_min,
                    w.cruise_max,
                    w.slow_radius,
                    w.min_speed_fraction,
                    w.gain
                )
            }
            Self::Errand => {
                let w = WaypointParams::default();
                format!(
                    "The planner-driven waypoint agent (A* over 8-connected cells, pure pursuit {} m ahead, cruise U({}, {}) m/s, velocity P control {}) running an errand first with probability {} per episode: it drives to a random free cell centre at least {} m (straight line) from the start and from the goal, with a route through it of at most {} cells, to within {} m of it, then to its goal; i.i.d. Gaussian action noise, clipped to [-1, 1].",
                    w.lookahead,
                    w.cruise_min,
                    w.cruise_max,
                    w.gain,
                    ERRAND_PROBABILITY,
                    w.errand_min_distance,
                    w.errand_max_cells,
                    w.errand_radius
                )
            }
            Self::Detour => {
                let d = DetourParams::default();
                format!(
                    "Suboptimal agent: with probability {} per episode it first drives to a random free cell whose path from the start plus to the goal is at least {} cells longer than the direct one (and at most {} cells in all); hesitates (probability {} per step) for U{{{}..{}}} steps with a = clip(-{} v); PD toward the next cell centre of a 4-connected BFS path without shortcuts, a = clip({} (wp - p) - {} v), next waypoint within {} m; i.i.d. Gaussian action noise, clipped to [-1, 1].",
                    d.detour_probability,
                    d.min_extra_cells,
                    d.max_route_cells,
                    d.hesitate_probability,
                    d.hesitate_min,
                    d.hesitate_max,
                    d.stop_gain,
                    d.kp,
                    d.kd,
                    d.advance_radius
                )
            }
            Self::Policy { dir, name } => format!(
                "Goal-conditioned SAC+HER policy {name} (loaded from {}), conditioned on the true goal and sampling a = tanh(mean + std * N(0, 1)) at every step: its own stochasticity, no added noise (noise recorded as 0).",
                dir.display()
            ),
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerateSpec {
    /// Maze name: built in, or NAME for config/mazes/NAME.txt.
    pub map: String,
    pub style: Style,
    /// Action-noise standard deviations, one block of traces each. A policy takes `[0.0]` only.
    pub noise: Vec<f32>,
    /// Traces on the gr_libs tasks per noise level (random tasks where the map has none).
    pub gr_libs_traces: usize,
    /// Traces on random tasks per noise level.
    pub random_traces: usize,
    pub seed: u64,
    /// Episode limit.
    pub max_steps: u32,
    /// The manifest's `generator`; `None`: [`GenerateSpec::command_line`].
    pub generator: Option<String>,
}

impl GenerateSpec {
    /// The defaults for `map` and `style`: noise 0, 0.1, 0.3 (a policy: 0), the map's task
    /// counts, seed 1, 1000 steps.
    pub fn new(map: &str, style: Style) -> Self {
        let (gr_libs_traces, random_traces) = Self::default_counts(map);
        let noise = if style.takes_noise() {
            DEFAULT_NOISE.to_vec()
        } else {
            vec![0.0]
        };
        Self {
            map: map.to_string(),
            style,
            noise,
            gr_libs_traces,
            random_traces,
            seed: 1,
            max_steps: MAX_STEPS,
            generator: None,
        }
    }

    /// (gr_libs, random) traces per noise level: four_rooms 5 + 15, obstacles 4 + 6, else 0 + 10.
    pub fn default_counts(map: &str) -> (usize, usize) {
        match map {
            "four_rooms" => (5, 15),
            "obstacles" => (4, 6),
            _ => (0, 10),
        }
    }

    /// Traces in the set.
    pub fn n_traces(&self) -> usize {
        self.noise.len() * (self.gr_libs_traces + self.random_traces)
    }

    /// The `gdgr zoo generate` command line that reproduces this spec (output folder aside).
    pub fn command_line(&self) -> String {
        let mut s = format!("gdgr zoo generate --map {}", self.map);
        match &self.style {
            Style::Policy { dir, name } => {
                s += &format!(" --style policy --policy {} --name {name}", dir.display());
            }
            style => s += &format!(" --style {}", style.name()),
        }
        if self.style.takes_noise() {
            let n: Vec<String> = self.noise.iter().map(|v| v.to_string()).collect();
            s += &format!(" --noise {}", n.join(","));
        }
        if (self.gr_libs_traces, self.random_traces) != Self::default_counts(&self.map) {
            s += &format!(
                " --gr-libs-traces {} --random-traces {}",
                self.gr_libs_traces, self.random_traces
            );
        }
        if self.max_steps != MAX_STEPS {
            s += &format!(" --max-steps {}", self.max_steps);
        }
        s += &format!(" --seed {}", self.seed);
        s
    }

    fn validate(&self) -> Result<()> {
        check_name("map", &self.map)?;
        check_name("style", self.style.name())?;
        let bad = |what, reason: String| Err(ZooError::Invalid { what, reason });
        if self.noise.is_empty() {
            return bad("noise", "give at least one noise level".into());
        }
        if let Some(v) = self.noise.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return bad(
                "noise",
                format!("every level must be a finite number >= 0, got {v}"),
            );
        }
        for (i, a) in self.noise.iter().enumerate() {
            if self.noise[..i].contains(a) {
                return bad("noise", format!("level {a} is given twice"));
            }
        }
        if !self.style.takes_noise() && self.noise != [0.0] {
            return bad(
                "noise",
                format!(
                    "style {} is a policy sampling its own actions: one level, 0 (got {:?})",
                    self.style.name(),
                    self.noise
                ),
            );
        }
        if matches!(self.style, Style::Policy { .. }) && Style::builtin(self.style.name()).is_some()
        {
            return bad(
                "style",
                format!(
                    "a policy cannot be stored as the built-in style {}",
                    self.style.name()
                ),
            );
        }
        if self.gr_libs_traces + self.random_traces == 0 {
            return bad("traces", "no traces asked for".into());
        }
        if self.max_steps == 0 {
            return bad("max_steps", "must be at least 1".into());
        }
        Ok(())
    }
}

/// One planned trace.
struct Planned {
    task: String,
    start: [f32; 2],
    goal_cells: Vec<Cell>,
    goals: Vec<[f32; 2]>,
    truth: usize,
    seed: u64,
}

fn round5(v: f32) -> f32 {
    ((v as f64 * 1e5).round() / 1e5) as f32
}

fn jitter(maze: &Maze, c: Cell, rng: &mut ChaCha8Rng) -> [f32; 2] {
    let p = maze.cell_center(c);
    [
        round5(p[0] + rng.random_range(-RESET_NOISE..RESET_NOISE)),
        round5(p[1] + rng.random_range(-RESET_NOISE..RESET_NOISE)),
    ]
}

/// The tasks of every noise level: a function of the map and the seed only.
fn plan(spec: &GenerateSpec, maze: &Maze) -> Result<Vec<Vec<Planned>>> {
    let free = maze.free_cells();
    if free.len() < 3 {
        return Err(ZooError::Invalid {
            what: "map",
            reason: format!(
                "{} has {} free cells; a task needs 2 goals and a start",
                spec.map,
                free.len()
            ),
        });
    }
    let tasks = gr_libs_tasks(&spec.map).unwrap_or_default();
    let (n_gr, n_rand) = if tasks.is_empty() {
        (0, spec.gr_libs_traces + spec.random_traces)
    } else {
        (spec.gr_libs_traces, spec.random_traces)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ fnv1a(spec.map.as_bytes()));
    let mut counter = 0usize;
    let mut out = Vec::new();
    for _ in &spec.noise {
        let mut level: Vec<(String, Cell, Vec<Cell>, usize)> = Vec::new();
        for _ in 0..n_gr {
            let t = &tasks[counter % tasks.len()];
            counter += 1;
            let truth = rng.random_range(0..t.goals.len());
            level.push((t.name.clone(), t.start, t.goals.clone(), truth));
        }
        for _ in 0..n_rand {
            let k = rng.random_range(3..=8usize).min(free.len() - 1);
            let idx = rand::seq::index::sample(&mut rng, free.len(), k + 1).into_vec();
            let cells: Vec<Cell> = idx.iter().map(|&i| free[i]).collect();
            let truth = rng.random_range(0..k);
            level.push(("random".into(), cells[k], cells[..k].to_vec(), truth));
        }
        let planned = level
            .into_iter()
            .map(|(task, start_cell, goal_cells, truth)| {
                let start = jitter(maze, start_cell, &mut rng);
                let goals = goal_cells
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        if i == truth {
                            jitter(maze, *c, &mut rng)
                        } else {
                            maze.cell_center(*c)
                        }
                    })
                    .collect();
                let seed = u64::from(rng.random::<u32>() >> 1);
                Planned {
                    task,
                    start,
                    goal_cells,
                    goals,
                    truth,
                    seed,
                }
            })
            .collect();
        out.push(planned);
    }
    Ok(out)
}

/// Generates the set `spec` names; `progress(k)` after each of the [`GenerateSpec::n_traces`]
/// traces. Failed traces are kept (`success: false`).
pub fn generate(spec: &GenerateSpec, mut progress: impl FnMut(usize)) -> Result<ZooSet> {
    spec.validate()?;
    let maze = Maze::load(&spec.map).map_err(|e| ZooError::Invalid {
        what: "map",
        reason: e.to_string(),
    })?;
    let policy = match &spec.style {
        Style::Policy { dir, name } => {
            let p = PolicyAgent::load(dir, name)?;
            p.check_maze(&maze)?;
            Some(p)
        }
        _ => None,
    };
    let run = |start, goal, noise, seed| -> Result<Trace> {
        match (&spec.style, &policy) {
            (Style::PdExpert, _) => expert_trace(&maze, start, goal, noise, seed, spec.max_steps),
            (Style::Waypoint, _) => waypoint_trace(&maze, start, goal, noise, seed, spec.max_steps),
            (Style::Detour, _) => detour_trace(&maze, start, goal, noise, seed, spec.max_steps),
            (Style::Errand, _) => errand_trace(&maze, start, goal, noise, seed, spec.max_steps),
            (Style::Policy { .. }, Some(p)) => p.trace(&maze, start, goal, seed, spec.max_steps),
            (Style::Policy { .. }, None) => Err(ZooError::Agent("no policy loaded".into())),
        }
    };
    let levels = plan(spec, &maze)?;
    let mut traces = Vec::with_capacity(spec.n_traces());
    for (noise, level) in spec.noise.iter().zip(levels) {
        for p in level {
            let goal = p.goals[p.truth];
            let trace = run(p.start, goal, *noise, p.seed)?;
            let meta = ZooTraceMeta {
                id: traces.len() as u64,
                noise: *noise,
                task: p.task,
                goals: p.goals,
                goal_cells: p.goal_cells.iter().map(|c| [c.x, c.y]).collect(),
                truth: p.truth,
                start: p.start,
                success: false,
                steps: 0,
                seed: p.seed,
            };
            traces.push(ZooTrace::from_trace(meta, &trace));
            progress(traces.len());
        }
    }
    let mut extra = serde_json::Map::new();
    extra.insert("max_steps".into(), Value::from(spec.max_steps));
    Ok(ZooSet {
        manifest: ZooManifest {
            format: FORMAT.to_string(),
            map: spec.map.clone(),
            style: spec.style.name().to_string(),
            description: spec.style.description(),
            generator: spec
                .generator
                .clone()
                .unwrap_or_else(|| spec.command_line()),
            simulator: Some(SIMULATOR.to_string()),
            extra,
        },
        traces,
    })
}
