//! Recognition of the zoo's observed agents: accuracy, the true-model ceiling and calibration.
//!
//! Every trace of a zoo set (`gdgr-zoo/1`: logger rows, the state after the last action not
//! written) is observed at each level of [`LEVELS`] as its prefix and as a sorted random subset,
//! in each [`Format`] (state and action with the step column, states only, no step column).
//! The view that holds the trace's last row ended the episode ([`Recognizer::end_of_trace`]);
//! shorter prefixes are traces cut short.
//!
//! Per (map, style, mode, format, level): accuracy; mean log-loss of the true goal, Brier score
//! and expected calibration error of the top goal (10 bins, [`gdgr_recognize::calibration`]);
//! the uniform prior's log-loss (ln n, the line never to cross); and, where the style's
//! generative model is known ([`ceiling_kind`]), the same figures of exact Bayes with it: the
//! ceiling. Styles in [`HELD_OUT`] are not used for tuning (the exceptions are disclosed in
//! `shared/recognize/MEASUREMENTS.md`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use gdgr_core::{Goal, Maze};
use gdgr_recognize::calibration::{
    Calibration, Forecast, ReliabilityBin, calibration, reliability,
};
use gdgr_recognize::dynamics::predict_position;
use gdgr_recognize::math::{argmax, clipped_gaussian_log_lik2, softmax_log};
use gdgr_recognize::observer::{DEMO_REACH, ObserverState};
use gdgr_recognize::trace::kept;
use gdgr_recognize::{
    ExpertModel, ExpertModelConfig, GoalModel, Observation, Recognizer, RecognizerConfig,
};
use gdgr_zoo::{ZooSet, ZooTrace};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::table::Table;
pub use crate::view::{LEVELS, Level, Mode};

/// Styles held out of all tuning: no setting of the recognizer was chosen on them.
pub const HELD_OUT: [&str; 3] = ["mujoco-pd", "detour", "sac-seed7"];
/// The goal: within this much accuracy of the ceiling.
pub const GAP_GOAL: f64 = 0.05;
/// The goal: expected calibration error at most this.
pub const ECE_GOAL: f64 = 0.05;
/// Gains of the `mujoco-pd` recorder (`shared/zoo/scripts/record_mujoco.py` defaults).
pub const MUJOCO_PD: (f32, f32, f32) = (2.0, 0.5, 0.35);
/// The success radius of the environment, metres.
const SUCCESS_RADIUS: f32 = gdgr_core::consts::DEFAULT_SUCCESS_THRESHOLD;
/// Log-likelihood given to a goal the true model rules out (it would have ended the episode).
const RULED_OUT: f64 = -30.0;

pub fn is_held_out(style: &str) -> bool {
    HELD_OUT.contains(&style)
}

/// How the rows are given to the recognizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// State and action rows with the step column (the gr_libs / Gymnasium logger format).
    StateAction,
    /// States only, with the step column.
    StatesOnly,
    /// State and action rows without a step column (prefixes only: a subset without its steps
    /// would claim its rows are consecutive).
    NoSteps,
}

impl Format {
    pub const ALL: [Format; 3] = [Format::StateAction, Format::StatesOnly, Format::NoSteps];

    pub fn name(self) -> &'static str {
        match self {
            Format::StateAction => "state+action",
            Format::StatesOnly => "states only",
            Format::NoSteps => "no step column",
        }
    }

    fn observations(self, t: &ZooTrace) -> Vec<Observation> {
        match self {
            Format::StateAction => t.observations(true, true),
            Format::StatesOnly => t.observations(false, true),
            Format::NoSteps => t.observations(true, false),
        }
    }
}

/// The true generative model of a style, where it is known.
pub enum CeilingKind<'a> {
    /// Our PD expert with the trace's noise.
    Expert,
    /// The real-MuJoCo waypoint PD recorder, replayed along the observed states.
    MujocoPd,
    /// A stochastic GC policy (the agent's own).
    Policy(&'a dyn GoalModel),
}

/// The ceiling model of `style`, if its generative model is known here.
pub fn ceiling_kind<'a>(
    style: &str,
    agent_policy: Option<&'a dyn GoalModel>,
) -> Option<CeilingKind<'a>> {
    match style {
        "pd-expert" => Some(CeilingKind::Expert),
        "mujoco-pd" => Some(CeilingKind::MujocoPd),
        s if s.starts_with("sac-") => agent_policy.map(CeilingKind::Policy),
        _ => None,
    }
}

/// What is evaluated.
pub struct EvalSpec<'a> {
    pub dir: PathBuf,
    /// (map, style) sets to read.
    pub sets: Vec<(String, String)>,
    /// The recognizer evaluated ("ours").
    pub config: RecognizerConfig,
    /// The GC policy, per map it was trained for (`None` elsewhere: heading evidence only).
    pub policy: Option<(&'a str, &'a dyn GoalModel)>,
    /// The policy that generated a `sac-*` style (its ceiling).
    pub agent_policy: Option<&'a dyn GoalModel>,
    pub formats: Vec<Format>,
    /// Use at most this many traces of each set (all when `None`).
    pub max_traces: Option<usize>,
    pub seed: u64,
}

/// One row of results.
#[derive(Debug, Clone, Serialize)]
pub struct ZooRow {
    pub map: String,
    pub style: String,
    pub held_out: bool,
    pub mode: Mode,
    pub format: Format,
    pub level: Level,
    pub n: usize,
    pub accuracy: f64,
    pub calibration: Calibration,
    pub ceiling_accuracy: Option<f64>,
    pub ceiling_calibration: Option<Calibration>,
    pub reliability: Vec<ReliabilityBin>,
    /// Mean probability of the top goal (against `accuracy`: above it is overconfident).
    pub mean_confidence: f64,
    /// Cases whose trace ended within 0.6 m of its goal (full observation only).
    pub ended_near_goal: usize,
}

impl ZooRow {
    /// Whether the row pools every level of its mode.
    pub fn is_pooled(&self) -> bool {
        self.level.is_pooled()
    }

    pub fn gap(&self) -> Option<f64> {
        self.ceiling_accuracy.map(|c| c - self.accuracy)
    }
}

#[derive(Default)]
struct Acc {
    ours: Vec<Forecast>,
    ceiling: Vec<Forecast>,
    near: usize,
}

fn correct(f: &Forecast) -> bool {
    argmax(&f.posterior) == f.truth
}

/// Runs the recognizer over `obs`; the posterior after each observation, the last one after
/// [`Recognizer::end_of_trace`] when `ended`.
pub fn posteriors(
    maze: &Maze,
    models: &[&dyn GoalModel],
    goals: &[Goal],
    obs: &[Observation],
    ended: bool,
    config: &RecognizerConfig,
) -> anyhow::Result<Vec<Vec<f64>>> {
    let cfg = RecognizerConfig {
        keep_history: true,
        ..config.clone()
    };
    let mut r = Recognizer::for_maze(maze, goals, cfg)?;
    for o in obs {
        r.recognition_inference(models, *o)?;
    }
    if ended {
        r.end_of_trace();
    }
    Ok(r.history().iter().map(|h| h.posterior.clone()).collect())
}

/// The true model's cumulative posterior after each observation of `obs` (a view of `trace`).
fn ceiling_posteriors(
    kind: &CeilingKind<'_>,
    maze: &Maze,
    trace: &ZooTrace,
    obs: &[Observation],
    ended: bool,
) -> anyhow::Result<Vec<Vec<f64>>> {
    let goals = trace.meta.goal_points();
    let n = goals.len();
    let pts: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
    let sigma = trace.meta.noise.max(0.02);
    let expert = match kind {
        CeilingKind::Expert => Some(ExpertModel::new(
            maze,
            &goals,
            ExpertModelConfig {
                noise_std: trace.meta.noise,
                ..ExpertModelConfig::default()
            },
        )?),
        _ => None,
    };
    // MuJoCo PD: per goal, its waypoints and the index reached.
    let mut replay: Vec<(Vec<[f32; 2]>, usize)> = Vec::new();
    if matches!(kind, CeilingKind::MujocoPd) {
        let start = obs
            .first()
            .map(|o| [o.state[0], o.state[1]])
            .unwrap_or(trace.meta.start);
        for g in &pts {
            replay.push((mujoco_waypoints(maze, start, *g)?, 0));
        }
    }
    let (kp, kd, adv) = MUJOCO_PD;
    let mut cum = vec![-(n as f64).ln(); n];
    let mut out = Vec::with_capacity(obs.len());
    let mut buf = vec![0.0f32; n];
    let mut prev_step: Option<u64> = None;
    let mut prev_pos: Option<[f32; 2]> = None;
    for (i, o) in obs.iter().enumerate() {
        let step = o.step.unwrap_or(prev_step.map_or(0, |p| p + 1));
        let gap = prev_step.is_some_and(|p| step > p + 1);
        prev_step = Some(step);
        let from = prev_pos.replace([o.state[0], o.state[1]]);
        let Some(a) = o.action else {
            out.push(soft(&cum));
            continue;
        };
        match kind {
            CeilingKind::Expert => {
                expert
                    .as_ref()
                    .expect("built above")
                    .action_log_likelihood(o.state, a, &pts, &mut buf)?;
                cum.iter_mut().zip(&buf).for_each(|(c, l)| *c += *l as f64);
            }
            CeilingKind::Policy(m) => {
                m.action_log_likelihood(o.state, a, &pts, &mut buf)?;
                cum.iter_mut().zip(&buf).for_each(|(c, l)| *c += *l as f64);
            }
            CeilingKind::MujocoPd => {
                let pos = [o.state[0], o.state[1]];
                for (g, (wps, wi)) in replay.iter_mut().enumerate() {
                    while *wi + 1 < wps.len() && dist(wps[*wi], pos) < adv {
                        *wi += 1;
                    }
                    // Across a gap the advance happened unobserved: the ball passed within the
                    // radius of the waypoint somewhere on its way from the last observed position.
                    if gap && let Some(f) = from {
                        while *wi + 1 < wps.len() && segment_distance(f, pos, wps[*wi]) < adv {
                            *wi += 1;
                        }
                    }
                    let wp = wps[*wi];
                    let mean = [
                        kp * (wp[0] - pos[0]) - kd * o.state[2],
                        kp * (wp[1] - pos[1]) - kd * o.state[3],
                    ];
                    cum[g] += clipped_gaussian_log_lik2(mean, sigma, a, 1e-6);
                }
            }
        }
        // The episode ends on success: a goal the next state would have reached is ruled out,
        // unless this is the last row of an ended trace, which must reach the true goal.
        let next = predict_position(o.state, a);
        let last = ended && i + 1 == obs.len();
        for (g, p) in pts.iter().enumerate() {
            let d = dist(next, *p);
            if last {
                if d > SUCCESS_RADIUS + 0.03 {
                    cum[g] += RULED_OUT;
                }
            } else if d <= SUCCESS_RADIUS - 0.01 {
                cum[g] += RULED_OUT;
            }
        }
        out.push(soft(&cum));
    }
    Ok(out)
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist([a[0] + t * dx, a[1] + t * dy], p)
}

fn soft(logw: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; logw.len()];
    softmax_log(logw, &mut p);
    p
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The `mujoco-pd` recorder's waypoints from `start` to `goal`: the cell centres of its
/// breadth-first path (neighbour order +x, -x, +y, -y; the start cell dropped), then the goal.
pub fn mujoco_waypoints(
    maze: &Maze,
    start: [f32; 2],
    goal: [f32; 2],
) -> anyhow::Result<Vec<[f32; 2]>> {
    let s = maze.world_to_cell(start).context("start outside the map")?;
    let g = maze.world_to_cell(goal).context("goal outside the map")?;
    let w = maze.width();
    let idx = |c: gdgr_core::Cell| c.y * w + c.x;
    let mut prev: Vec<Option<gdgr_core::Cell>> = vec![None; w * maze.height()];
    let mut seen = vec![false; w * maze.height()];
    let mut q = std::collections::VecDeque::from([s]);
    seen[idx(s)] = true;
    while let Some(c) = q.pop_front() {
        if c == g {
            break;
        }
        let (x, y) = (c.x as i64, c.y as i64);
        for (nx, ny) in [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)] {
            if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= maze.height() {
                continue;
            }
            let n = gdgr_core::Cell::new(nx as usize, ny as usize);
            if !seen[idx(n)] && !maze.is_wall(n) {
                seen[idx(n)] = true;
                prev[idx(n)] = Some(c);
                q.push_back(n);
            }
        }
    }
    anyhow::ensure!(seen[idx(g)], "no path from {s:?} to {g:?}");
    let mut path = vec![g];
    let mut c = g;
    while let Some(p) = prev[idx(c)] {
        path.push(p);
        c = p;
    }
    path.reverse();
    let mut wps: Vec<[f32; 2]> = path[1..].iter().map(|c| maze.cell_center(*c)).collect();
    wps.push(goal);
    Ok(wps)
}

fn subset_indices(n: usize, level: f64, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let k = kept(n, level);
    let mut idx = rand::seq::index::sample(rng, n, k).into_vec();
    idx.sort_unstable();
    idx
}

/// Reads the sets of `spec` and evaluates them; `progress(done, total)` after each trace.
pub fn run(
    spec: &EvalSpec<'_>,
    mut progress: impl FnMut(usize, usize),
) -> anyhow::Result<Vec<ZooRow>> {
    let mut sets: Vec<(Maze, ZooSet)> = Vec::new();
    for (map, style) in &spec.sets {
        let set = gdgr_zoo::read_set(&spec.dir, map, style).with_context(|| {
            format!(
                "reading the zoo set {map}/{style} in {}",
                spec.dir.display()
            )
        })?;
        let maze =
            Maze::load(map).with_context(|| format!("the map {map:?} of zoo set {style}"))?;
        sets.push((maze, set));
    }
    let total: usize = sets
        .iter()
        .map(|(_, s)| {
            spec.max_traces
                .map_or(s.traces.len(), |m| m.min(s.traces.len()))
        })
        .sum();
    let mut done = 0;
    let mut acc: BTreeMap<(String, String, Mode, Format, Level), Acc> = BTreeMap::new();
    for (maze, set) in &sets {
        let map = set.manifest.map.clone();
        let style = set.manifest.style.clone();
        let maze_only = gdgr_recognize::model::MazeOnly(maze.clone());
        let models: Vec<&dyn GoalModel> = match spec.policy {
            Some((pmap, m)) if pmap == map => vec![m],
            _ => vec![&maze_only],
        };
        let ceiling = ceiling_kind(&style, spec.agent_policy);
        let mut rng =
            ChaCha8Rng::seed_from_u64(spec.seed ^ gdgr_core::hash::fnv1a(style.as_bytes()));
        let take = spec.max_traces.unwrap_or(usize::MAX);
        for trace in set.traces.iter().take(take) {
            let goals = trace.meta.goal_points();
            let truth = trace.meta.truth;
            let n = trace.len();
            if n == 0 {
                continue;
            }
            let near = trace
                .observations(true, true)
                .last()
                .map(|o| {
                    dist(
                        predict_position(o.state, o.actions_or_zero()),
                        goals[truth].0,
                    ) <= DEMO_REACH
                })
                .unwrap_or(false);
            // Ceiling on the full state-action information, prefix and subsets.
            let sa = Format::StateAction.observations(trace);
            let ceil_prefix = match &ceiling {
                Some(k) => Some(ceiling_posteriors(k, maze, trace, &sa, true)?),
                None => None,
            };
            let ceil_prefix_open = match &ceiling {
                Some(k) => Some(ceiling_posteriors(k, maze, trace, &sa, false)?),
                None => None,
            };
            // Subset draws, shared by every format of this trace.
            let subsets: Vec<Vec<usize>> = LEVELS
                .iter()
                .map(|&l| subset_indices(n, l, &mut rng))
                .collect();
            for &format in &spec.formats {
                let all = format.observations(trace);
                // Prefixes: one pass (open-ended), and the ended full trace.
                let open = posteriors(maze, &models, &goals, &all, false, &spec.config)?;
                let full = posteriors(maze, &models, &goals, &all, true, &spec.config)?;
                for (li, &level) in LEVELS.iter().enumerate() {
                    let k = kept(n, level);
                    let ended = k == n;
                    let p = if ended {
                        full[k - 1].clone()
                    } else {
                        open[k - 1].clone()
                    };
                    let a = acc
                        .entry((
                            map.clone(),
                            style.clone(),
                            Mode::Prefix,
                            format,
                            Level::At(li),
                        ))
                        .or_default();
                    a.ours.push(Forecast {
                        posterior: p,
                        truth,
                    });
                    let cp = if ended {
                        &ceil_prefix
                    } else {
                        &ceil_prefix_open
                    };
                    if let Some(c) = cp {
                        a.ceiling.push(Forecast {
                            posterior: c[k - 1].clone(),
                            truth,
                        });
                    }
                    if ended && near {
                        a.near += 1;
                    }
                }
                if format == Format::NoSteps {
                    continue;
                }
                for (li, idx) in subsets.iter().enumerate() {
                    let ended = idx.last() == Some(&(n - 1));
                    let view: Vec<Observation> = idx.iter().map(|&i| all[i]).collect();
                    let p = posteriors(maze, &models, &goals, &view, ended, &spec.config)?;
                    let a = acc
                        .entry((
                            map.clone(),
                            style.clone(),
                            Mode::Subset,
                            format,
                            Level::At(li),
                        ))
                        .or_default();
                    a.ours.push(Forecast {
                        posterior: p
                            .last()
                            .cloned()
                            .unwrap_or_else(|| vec![1.0 / goals.len() as f64; goals.len()]),
                        truth,
                    });
                    if let Some(k) = &ceiling {
                        let sview: Vec<Observation> = idx.iter().map(|&i| sa[i]).collect();
                        let c = ceiling_posteriors(k, maze, trace, &sview, ended)?;
                        a.ceiling.push(Forecast {
                            posterior: c.last().cloned().unwrap_or_default(),
                            truth,
                        });
                    }
                    if ended && near {
                        a.near += 1;
                    }
                }
            }
            done += 1;
            progress(done, total);
        }
    }
    // Every level of a mode pooled (ECE over 10 bins needs a few hundred cases to be resolved:
    // with 60 a perfectly calibrated forecaster still shows about 0.1).
    let mut pooled: BTreeMap<(String, String, Mode, Format, Level), Acc> = BTreeMap::new();
    for ((map, style, mode, format, _), a) in &acc {
        let p = pooled
            .entry((map.clone(), style.clone(), *mode, *format, Level::Pooled))
            .or_default();
        p.ours.extend(a.ours.iter().cloned());
        p.ceiling.extend(a.ceiling.iter().cloned());
        p.near += a.near;
    }
    acc.extend(pooled);
    let mut rows = Vec::new();
    for ((map, style, mode, format, level), a) in acc {
        let cal = calibration(&a.ours).map_err(|e| anyhow::anyhow!("{map}/{style}: {e}"))?;
        let ceiling_cal = if a.ceiling.is_empty() {
            None
        } else {
            Some(
                calibration(&a.ceiling)
                    .map_err(|e| anyhow::anyhow!("{map}/{style} ceiling: {e}"))?,
            )
        };
        rows.push(ZooRow {
            held_out: is_held_out(&style),
            accuracy: frac(&a.ours),
            ceiling_accuracy: (!a.ceiling.is_empty()).then(|| frac(&a.ceiling)),
            n: a.ours.len(),
            reliability: reliability(&a.ours, gdgr_recognize::calibration::ECE_BINS),
            mean_confidence: a
                .ours
                .iter()
                .map(|f| f.posterior.iter().copied().fold(0.0, f64::max))
                .sum::<f64>()
                / a.ours.len().max(1) as f64,
            calibration: cal,
            ceiling_calibration: ceiling_cal,
            ended_near_goal: a.near,
            map,
            style,
            mode,
            format,
            level,
        });
    }
    Ok(rows)
}

fn frac(f: &[Forecast]) -> f64 {
    if f.is_empty() {
        return f64::NAN;
    }
    f.iter().filter(|x| correct(x)).count() as f64 / f.len() as f64
}

trait ActionOrZero {
    fn actions_or_zero(&self) -> [f32; 2];
}

impl ActionOrZero for Observation {
    fn actions_or_zero(&self) -> [f32; 2] {
        self.action.unwrap_or([0.0, 0.0])
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "n/a".into(),
    }
}

/// The rows of one format as a markdown table (held-out styles marked).
pub fn markdown(rows: &[ZooRow], format: Format) -> String {
    let mut t = Table::new([
        "map",
        "style",
        "mode",
        "obs",
        "n",
        "accuracy",
        "ceiling",
        "confidence",
        "log-loss",
        "uniform",
        "ceiling log-loss",
        "Brier",
        "ECE",
        "ECE floor",
        "ceiling ECE",
    ]);
    let bold = |cond: bool, t: String| if cond { format!("**{t}**") } else { t };
    for r in rows.iter().filter(|r| r.format == format) {
        let c = &r.calibration;
        t.push(vec![
            r.map.clone(),
            format!("{}{}", r.style, if r.held_out { " (held out)" } else { "" }),
            r.mode.to_string(),
            r.level.to_string(),
            r.n.to_string(),
            bold(
                r.gap().is_some_and(|g| g > GAP_GOAL),
                format!("{:.3}", r.accuracy),
            ),
            opt(r.ceiling_accuracy, 3),
            format!("{:.3}", r.mean_confidence),
            bold(
                c.log_loss > c.uniform_log_loss,
                format!("{:.2}", c.log_loss),
            ),
            format!("{:.2}", c.uniform_log_loss),
            opt(r.ceiling_calibration.as_ref().map(|c| c.log_loss), 2),
            format!("{:.3}", c.brier),
            bold(c.ece > ECE_GOAL, format!("{:.3}", c.ece)),
            format!("{:.3}", c.ece_floor),
            opt(r.ceiling_calibration.as_ref().map(|c| c.ece), 3),
        ]);
    }
    format!(
        "Format: {}. `uniform` = ln n, the log-loss of the uniform prior; bold: log-loss above it, ECE above {ECE_GOAL}, or accuracy more than {GAP_GOAL} under the ceiling. `ECE floor`: the ECE a perfectly calibrated forecaster with the same confidences shows on this many cases (sampling noise; `calibration::ece_floor`).\n\n{}",
        format.name(),
        t.markdown()
    )
}

/// The rows as CSV (one line per row).
pub fn csv(rows: &[ZooRow]) -> String {
    let mut t = Table::new([
        "map",
        "style",
        "held_out",
        "mode",
        "format",
        "observability",
        "n",
        "accuracy",
        "log_loss",
        "uniform_log_loss",
        "brier",
        "ece",
        "ceiling_accuracy",
        "ceiling_log_loss",
        "ceiling_ece",
        "ended_near_goal",
        "ece_floor",
    ]);
    for r in rows {
        let c = &r.calibration;
        t.push(vec![
            r.map.clone(),
            r.style.clone(),
            r.held_out.to_string(),
            r.mode.to_string(),
            r.format.name().to_string(),
            r.level.to_string(),
            r.n.to_string(),
            format!("{:.4}", r.accuracy),
            format!("{:.4}", c.log_loss),
            format!("{:.4}", c.uniform_log_loss),
            format!("{:.4}", c.brier),
            format!("{:.4}", c.ece),
            opt(r.ceiling_accuracy, 4),
            opt(r.ceiling_calibration.as_ref().map(|c| c.log_loss), 4),
            opt(r.ceiling_calibration.as_ref().map(|c| c.ece), 4),
            r.ended_near_goal.to_string(),
            format!("{:.4}", c.ece_floor),
        ]);
    }
    t.csv()
}

/// One reliability diagram per (map, style): ours at each level of each mode (state+action).
pub fn reliability_svgs(rows: &[ZooRow], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let mut keys: Vec<(String, String)> = rows
        .iter()
        .map(|r| (r.map.clone(), r.style.clone()))
        .collect();
    keys.dedup();
    keys.sort();
    keys.dedup();
    for (map, style) in keys {
        let sel: Vec<&ZooRow> = rows
            .iter()
            .filter(|r| {
                r.map == map
                    && r.style == style
                    && r.format == Format::StateAction
                    && !r.is_pooled()
            })
            .collect();
        let labels: Vec<String> = sel
            .iter()
            .map(|r| {
                format!(
                    "{} {} (ECE {:.3})",
                    r.mode.name(),
                    r.level,
                    r.calibration.ece
                )
            })
            .collect();
        let series: Vec<gdgr_plot::ReliabilitySeries<'_>> = sel
            .iter()
            .zip(&labels)
            .map(|(r, l)| gdgr_plot::ReliabilitySeries {
                label: l,
                points: r
                    .reliability
                    .iter()
                    .filter(|b| b.n > 0)
                    .map(|b| (b.mean_confidence, b.accuracy, b.n))
                    .collect(),
            })
            .collect();
        let path = out.join(format!("reliability_{map}_{style}.svg"));
        let title = format!(
            "{map} / {style}{}: reliability of the top goal",
            if is_held_out(&style) {
                " (held out)"
            } else {
                ""
            }
        );
        gdgr_plot::reliability_svg(&path, &title, &series)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        files.push(path);
    }
    Ok(files)
}

/// The learning experiment: does the observer model of one agent help on its later traces?
pub struct LearnSpec<'a> {
    pub dir: PathBuf,
    pub map: String,
    pub style: String,
    /// Traces learned from, in order (the task sequence), and traces tested on.
    pub n_learn: usize,
    pub n_test: usize,
    /// After how many learned traces the test set is recognized.
    pub checkpoints: Vec<usize>,
    /// Prefix levels measured on the test set.
    pub levels: Vec<f64>,
    pub config: RecognizerConfig,
    pub policy: Option<&'a dyn GoalModel>,
    pub seed: u64,
}

/// Accuracy and log-loss on the test set after `demos` learned traces.
#[derive(Debug, Clone, Serialize)]
pub struct LearningCurvePoint {
    pub learned_traces: usize,
    pub demonstrations: u64,
    pub level: f64,
    pub n: usize,
    pub accuracy: f64,
    pub log_loss: f64,
    /// Expected calibration error of the top goal's probability ([`calibration`]).
    pub ece: f64,
    /// The mean temperature and the mean floor of the agent's learned calibration map (`None`
    /// before it is used).
    pub temperature: Option<f64>,
    pub floor: Option<f64>,
    /// The prior weight the observer model had (`None` before it existed).
    pub observer_weight: Option<f64>,
    /// The agent's learned detour prior (`None` before any demonstration was weighed).
    pub detour_prior: Option<f64>,
    /// Whether the gates let the observer model and the learned heading prior in.
    pub observer_open: bool,
    pub heading_open: bool,
}

/// A final posterior and the model posterior (model name, probability) when actions were scored.
pub type PosteriorAndModels = (Vec<f64>, Option<Vec<(String, f64)>>);

/// Recognizes one trace fully (ended) with the agent's current models; returns the final
/// posterior and the model posterior.
pub fn recognize_with_observer(
    maze: &Maze,
    goals: &[Goal],
    obs: &[Observation],
    state: &ObserverState,
    primary: &dyn GoalModel,
    config: &RecognizerConfig,
    ended: bool,
) -> anyhow::Result<PosteriorAndModels> {
    let mut observer = None;
    let (models, weights) = state.models(maze, goals, primary, &mut observer);
    let mut cfg = config.clone();
    state.configure(&mut cfg, weights);
    cfg.keep_history = false;
    let mut r = Recognizer::for_maze(maze, goals, cfg)?;
    for o in obs {
        r.recognition_inference(&models, *o)?;
    }
    if ended {
        r.end_of_trace();
    }
    Ok((r.posterior().to_vec(), r.model_posterior()))
}

/// Runs the learning experiment.
pub fn learning_curve(spec: &LearnSpec<'_>) -> anyhow::Result<Vec<LearningCurvePoint>> {
    let set = gdgr_zoo::read_set(&spec.dir, &spec.map, &spec.style)?;
    let maze = Maze::load(&spec.map)?;
    let mut traces: Vec<&ZooTrace> = set.traces.iter().collect();
    traces.shuffle(&mut ChaCha8Rng::seed_from_u64(spec.seed));
    anyhow::ensure!(
        traces.len() >= spec.n_learn + spec.n_test,
        "{}/{} has {} traces, the experiment needs {} + {}",
        spec.map,
        spec.style,
        traces.len(),
        spec.n_learn,
        spec.n_test
    );
    let (learn, rest) = traces.split_at(spec.n_learn);
    let test = &rest[..spec.n_test];
    let maze_only = gdgr_recognize::model::MazeOnly(maze.clone());
    let primary: &dyn GoalModel = spec.policy.unwrap_or(&maze_only);
    let mut state = ObserverState::default();
    let mut out = Vec::new();
    for i in 0..=learn.len() {
        if spec.checkpoints.contains(&i) {
            for &level in &spec.levels {
                let mut f = Vec::new();
                let mut w = None;
                for t in test {
                    let goals = t.meta.goal_points();
                    let all = t.observations(true, true);
                    let k = kept(all.len(), level);
                    let ended = k == all.len();
                    let mut observer = None;
                    let (models, weights) = state.models(&maze, &goals, primary, &mut observer);
                    w = weights
                        .as_ref()
                        .and_then(|v| (v.len() > 1).then(|| v[1] / v.iter().sum::<f64>()));
                    let mut cfg = spec.config.clone();
                    state.configure(&mut cfg, weights);
                    let p = posteriors(&maze, &models, &goals, &all[..k], ended, &cfg)?;
                    f.push(Forecast {
                        posterior: p.last().cloned().unwrap_or_default(),
                        truth: t.meta.truth,
                    });
                }
                let cal = calibration(&f).map_err(|e| anyhow::anyhow!("{e}"))?;
                out.push(LearningCurvePoint {
                    learned_traces: i,
                    demonstrations: state.demos,
                    level,
                    n: f.len(),
                    accuracy: frac(&f),
                    log_loss: cal.log_loss,
                    ece: cal.ece,
                    temperature: state.tempering().map(|t| t.mean_temperature()),
                    floor: state.tempering().map(|t| t.mean_floor()),
                    observer_weight: w,
                    detour_prior: state.subgoal_prior(spec.config.marginal.subgoal_prior),
                    observer_open: state.observer_open(),
                    heading_open: state.heading_open(),
                });
            }
        }
        if let Some(t) = learn.get(i) {
            let goals = t.meta.goal_points();
            let obs = t.observations(true, true);
            let (_, mp) =
                recognize_with_observer(&maze, &goals, &obs, &state, primary, &spec.config, true)?;
            if let Some(g) = state.gate_gains(&maze, &goals, &obs, primary, &spec.config)? {
                state.record_gains(&g);
            }
            state.learn(&maze, &goals, &obs, mp.as_deref());
        }
    }
    Ok(out)
}
