//! `gdgr eval --domains`: recognition accuracy per domain, each domain recognized with its own
//! GC policy on its own traces, beside four_rooms' figures (the target: within 0.05).
//!
//! The domains come from a store (`--state DIR`: every domain with a GC policy, e.g. after
//! `gdgr run --tasks config/tasks/mixed.toml`) plus the shipped four_rooms policy as the
//! reference. Every domain is evaluated the same way: [`crate::policy_eval::run`] on random goal
//! sets only (gr_libs' tasks exist for four_rooms alone), [`DomainEvalConfig::traces`] traces
//! per agent in every domain, the same agents and observation levels, and the same goal-set
//! distribution relative to the maze ([`DOMAIN_GOAL_SETS`]: 3-5 goals, the start and every goal
//! pairwise at least a quarter of the maze's path diameter apart). The older uniform sets (3-8
//! goals among any free cells) were not comparable: 8 goals among two_corridors' 16 free cells
//! are neighbours, among four_rooms' 64 they are not.
//!
//! Each shortfall is reported with a 95% interval (normal approximation of the difference of
//! two independent proportions), and split: the part the maze explains (four_rooms' ceiling -
//! the domain's ceiling: the true generative model recognizes the domain's traces that much
//! worse too) and the recognizer's share (the domain's gap to its ceiling - four_rooms' gap to
//! its ceiling).

use std::path::Path;

use anyhow::Context;
use gdgr_core::Maze;
use gdgr_learn::{Policy, PolicyMeta};
use gdgr_store::Store;
use serde::Serialize;

use crate::policy_eval::{
    self, Agent, EvalConfig, EvalRow, GAP_GOAL, GoalSets, PathDistances, TaskSet, separation_cells,
};
use crate::table::Table;
use crate::view::Mode;

/// One domain's GC policy and map.
pub struct DomainPolicy {
    pub domain: u64,
    pub maze: Maze,
    pub policy: Policy,
    pub meta: PolicyMeta,
    /// Where its files were unpacked (burnpack reads lazily: kept until the evaluation ends).
    _dir: Option<tempdir::Dir>,
}

mod tempdir {
    /// A folder removed on drop.
    pub struct Dir(pub std::path::PathBuf);
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl DomainPolicy {
    /// A policy folder (its map from its metadata).
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let (policy, meta) = Policy::load(dir)
            .with_context(|| format!("loading the policy in {}", dir.display()))?;
        let maze = Maze::parse(&meta.map, &meta.maze_ascii)?;
        let domain = gdgr_core::dynamics_hash(&maze, &meta.env);
        Ok(Self {
            domain,
            maze,
            policy,
            meta,
            _dir: None,
        })
    }
}

/// Every domain of the store at `state` with a GC policy (its newest), in the store's order.
/// The store must not be open elsewhere (stop the deployment that owns it first).
pub fn from_store(state: &Path) -> anyhow::Result<Vec<DomainPolicy>> {
    let store = Store::open(state).with_context(|| {
        format!(
            "opening the store {} (stop the adapter that owns it first)",
            state.display()
        )
    })?;
    let mut out = Vec::new();
    for d in store.domains()? {
        let Some(gc) = store.latest_gc(d.id)? else {
            continue;
        };
        let bytes = store
            .gc_weights(d.id, gc.version)?
            .with_context(|| format!("GC v{} of domain {} has no weights", gc.version, d.id))?;
        let dir = std::env::temp_dir().join(format!(
            "gdgr-eval-domain-{:016x}-{}",
            d.id.0,
            std::process::id()
        ));
        gdgr_learn::unpack_policy_to_dir(&bytes, &dir)?;
        let dir = tempdir::Dir(dir);
        let (policy, meta) = Policy::load(&dir.0)
            .with_context(|| format!("GC v{} of domain {} ({})", gc.version, d.id, d.name))?;
        let maze = Maze::parse(&d.name, &d.ascii)?;
        out.push(DomainPolicy {
            domain: d.id.0,
            maze,
            policy,
            meta,
            _dir: Some(dir),
        });
    }
    Ok(out)
}

/// The goal-set distribution of the domain evaluation (see the module docs).
pub const DOMAIN_GOAL_SETS: GoalSets = GoalSets::Separated {
    goals: (3, 5),
    separation: 0.25,
};

/// Traces per agent and domain of the full evaluation: a difference of two accuracies near 0.5
/// then has a 95% half-width of about 0.049 (`1.96 * sqrt(2 * 0.25 / 800)`), so a shortfall of
/// 0.05 is resolved.
pub const FULL_TRACES: usize = 800;
/// Traces per agent and domain of `--quick` (tests, CI).
pub const QUICK_TRACES: usize = 8;

/// The size and settings of a domain evaluation.
#[derive(Debug, Clone)]
pub struct DomainEvalConfig {
    /// Traces per agent and domain (each seen at every level and mode).
    pub traces: usize,
    pub seed: u64,
    pub recognizer: gdgr_recognize::RecognizerConfig,
}

/// Which recognizer settings a domain evaluation scores with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum DomainRecognizer {
    /// The settings the live recognizer uses for every task
    /// (`RecognizerConfig::for_observed_agents`: the marginal scorer with the passed-goal
    /// penalty), without an observer model (a new agent): what a user of a new domain gets.
    #[default]
    Deployed,
    /// The GC policy's action likelihood with the robust clamp
    /// (`RecognizerConfig::for_learned_policy`), the older measurement.
    LearnedPolicy,
}

impl DomainRecognizer {
    pub fn config(self) -> gdgr_recognize::RecognizerConfig {
        match self {
            Self::Deployed => gdgr_recognize::RecognizerConfig::for_observed_agents(),
            Self::LearnedPolicy => gdgr_recognize::RecognizerConfig::for_learned_policy(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Deployed => "deployed",
            Self::LearnedPolicy => "learned-policy",
        }
    }
}

impl DomainEvalConfig {
    /// The full size with the deployed recognizer's settings.
    pub fn full(seed: u64) -> Self {
        Self {
            traces: FULL_TRACES,
            seed,
            recognizer: DomainRecognizer::Deployed.config(),
        }
    }

    pub fn quick(seed: u64) -> Self {
        Self {
            traces: QUICK_TRACES,
            ..Self::full(seed)
        }
    }

    /// The per-domain evaluation it runs.
    pub fn eval_config(&self) -> EvalConfig {
        EvalConfig {
            agents: EvalConfig::agents(),
            seeds_per_pair: 0,
            random_sets: self.traces,
            gr_libs: false,
            goal_sets: DOMAIN_GOAL_SETS,
            seed: self.seed,
            recognizer: self.recognizer.clone(),
        }
    }
}

/// One row: a domain, an agent, an observation mode and level.
#[derive(Debug, Clone, Serialize)]
pub struct DomainEvalRow {
    pub domain: String,
    pub map: String,
    /// The maze's path diameter and the goal separation it gives, cells.
    pub diameter: u32,
    pub separation: u32,
    pub row: EvalRow,
    /// four_rooms' row at the same agent, mode and level (None without a four_rooms row).
    pub four_rooms: Option<EvalRow>,
}

/// Half-width of the 95% interval of `p1 - p2`, two independent proportions of `n1`, `n2` cases.
pub fn diff_half_width(p1: f64, n1: usize, p2: f64, n2: usize) -> f64 {
    let v = |p: f64, n: usize| p * (1.0 - p) / n.max(1) as f64;
    1.96 * (v(p1, n1) + v(p2, n2)).sqrt()
}

impl DomainEvalRow {
    /// four_rooms' accuracy (NaN without it).
    pub fn four_rooms_accuracy(&self) -> f64 {
        self.four_rooms
            .as_ref()
            .map_or(f64::NAN, |f| f.ours.accuracy)
    }

    /// four_rooms' accuracy minus this domain's, with its 95% half-width.
    pub fn shortfall(&self) -> (f64, f64) {
        let Some(f) = &self.four_rooms else {
            return (f64::NAN, f64::NAN);
        };
        (
            f.ours.accuracy - self.row.ours.accuracy,
            diff_half_width(
                f.ours.accuracy,
                f.ours.n,
                self.row.ours.accuracy,
                self.row.ours.n,
            ),
        )
    }

    /// The part of the shortfall the maze explains: four_rooms' ceiling minus this domain's.
    pub fn maze_share(&self) -> f64 {
        self.four_rooms
            .as_ref()
            .map_or(f64::NAN, |f| f.ceiling.accuracy - self.row.ceiling.accuracy)
    }

    /// The recognizer's share: this domain's gap to its ceiling minus four_rooms', with a 95%
    /// half-width (conservative: the four accuracies taken as independent, while ours and the
    /// ceiling are measured on the same traces and correlate).
    pub fn recognizer_share(&self) -> (f64, f64) {
        let Some(f) = &self.four_rooms else {
            return (f64::NAN, f64::NAN);
        };
        let r = &self.row;
        let v = |p: f64, n: usize| p * (1.0 - p) / n.max(1) as f64;
        let var = v(r.ours.accuracy, r.ours.n)
            + v(r.ceiling.accuracy, r.ceiling.n)
            + v(f.ours.accuracy, f.ours.n)
            + v(f.ceiling.accuracy, f.ceiling.n);
        (r.gap() - f.gap(), 1.96 * var.sqrt())
    }
}

/// The evaluation `cfg` of every domain (see the module docs); `progress(map, n)` after each
/// trace. `reference` is the domain hash of four_rooms.
pub fn run(
    cfg: &DomainEvalConfig,
    domains: &[DomainPolicy],
    reference: u64,
    mut progress: impl FnMut(&str, usize),
) -> anyhow::Result<Vec<DomainEvalRow>> {
    let per_domain = cfg.eval_config();
    let separation = match DOMAIN_GOAL_SETS {
        GoalSets::Separated { separation, .. } => separation,
        GoalSets::Uniform => 0.0,
    };
    let mut all: Vec<(u64, String, u32, u32, Vec<EvalRow>)> = Vec::new();
    for d in domains {
        let paths = PathDistances::new(&d.maze);
        let rows = policy_eval::run(&per_domain, &d.policy, &d.meta, &d.maze, |n| {
            progress(d.maze.name(), n)
        })
        .with_context(|| format!("evaluating domain {:016x} ({})", d.domain, d.maze.name()))?;
        all.push((
            d.domain,
            d.maze.name().to_string(),
            paths.diameter(),
            separation_cells(&paths, separation),
            rows,
        ));
    }
    let key = |r: &EvalRow| {
        (
            r.agent.to_string(),
            r.mode,
            (r.observability * 100.0).round() as i64,
        )
    };
    let reference_rows: Vec<&EvalRow> = all
        .iter()
        .find(|(h, ..)| *h == reference)
        .map(|(.., rows)| rows.iter().filter(|r| r.tasks == TaskSet::All).collect())
        .unwrap_or_default();
    let mut out = Vec::new();
    for (h, map, diameter, separation, rows) in &all {
        for r in rows.iter().filter(|r| r.tasks == TaskSet::All) {
            let four = reference_rows
                .iter()
                .find(|f| key(f) == key(r))
                .map(|f| (*f).clone());
            out.push(DomainEvalRow {
                domain: format!("{h:016x}"),
                map: map.clone(),
                diameter: *diameter,
                separation: *separation,
                row: r.clone(),
                four_rooms: four,
            });
        }
    }
    Ok(out)
}

/// The rows as CSV.
pub fn csv(rows: &[DomainEvalRow]) -> String {
    let mut t = Table::new([
        "domain",
        "map",
        "diameter_cells",
        "separation_cells",
        "agent",
        "mode",
        "observability",
        "n",
        "mean_observed",
        "accuracy",
        "ceiling_accuracy",
        "log_loss",
        "uniform_log_loss",
        "ece",
        "four_rooms_accuracy",
        "four_rooms_ceiling_accuracy",
        "shortfall",
        "shortfall_ci95",
        "maze_share",
        "recognizer_share",
        "recognizer_share_ci95",
    ]);
    for r in rows {
        let (s, sh) = r.shortfall();
        let (rs, rsh) = r.recognizer_share();
        let c = &r.row.ours_calibration;
        t.push(vec![
            r.domain.clone(),
            r.map.clone(),
            r.diameter.to_string(),
            r.separation.to_string(),
            r.row.agent.to_string(),
            r.row.mode.to_string(),
            r.row.observability.to_string(),
            r.row.ours.n.to_string(),
            format!("{:.1}", r.row.mean_observed),
            format!("{:.4}", r.row.ours.accuracy),
            format!("{:.4}", r.row.ceiling.accuracy),
            format!("{:.4}", c.log_loss),
            format!("{:.4}", c.uniform_log_loss),
            format!("{:.4}", c.ece),
            format!("{:.4}", r.four_rooms_accuracy()),
            format!(
                "{:.4}",
                r.four_rooms
                    .as_ref()
                    .map_or(f64::NAN, |f| f.ceiling.accuracy)
            ),
            format!("{s:.4}"),
            format!("{sh:.4}"),
            format!("{:.4}", r.maze_share()),
            format!("{rs:.4}"),
            format!("{rsh:.4}"),
        ]);
    }
    t.csv()
}

fn pm(v: (f64, f64)) -> String {
    if v.0.is_finite() {
        format!("{:.3} ± {:.3}", v.0, v.1)
    } else {
        "-".into()
    }
}

/// Per domain and agent, the prefix mode's accuracy at each level beside four_rooms', the worst
/// shortfall over every level and mode with its interval and its split, and the calibration, as
/// markdown.
pub fn markdown(rows: &[DomainEvalRow]) -> String {
    let mut levels: Vec<f64> = rows.iter().map(|r| r.row.observability).collect();
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    let mut head = vec![
        "map (diameter, separation)".to_string(),
        "agent".to_string(),
    ];
    head.extend(levels.iter().map(|l| format!("prefix {l}")));
    head.extend([
        "worst shortfall ± 95% (where)".to_string(),
        "maze's share".to_string(),
        "recognizer's share ± 95%".to_string(),
        "log-loss (uniform), ECE, prefix 0.1-0.7".to_string(),
    ]);
    let mut t = Table::new(head);
    let mut keys: Vec<(String, String, Agent)> = Vec::new();
    for r in rows {
        let k = (r.domain.clone(), r.map.clone(), r.row.agent);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (domain, map, agent) in &keys {
        let mine: Vec<&DomainEvalRow> = rows
            .iter()
            .filter(|r| &r.domain == domain && &r.row.agent == agent)
            .collect();
        let mut cells = vec![
            format!("{map} ({}, {})", mine[0].diameter, mine[0].separation),
            agent.to_string(),
        ];
        for l in &levels {
            cells.push(
                mine.iter()
                    .find(|r| r.row.mode == Mode::Prefix && r.row.observability == *l)
                    .map_or("-".into(), |r| {
                        format!(
                            "{:.3} ({:.3})",
                            r.row.ours.accuracy,
                            r.four_rooms_accuracy()
                        )
                    }),
            );
        }
        let worst = mine
            .iter()
            .filter(|r| r.shortfall().0.is_finite())
            .max_by(|a, b| a.shortfall().0.total_cmp(&b.shortfall().0));
        match worst {
            Some(w) => {
                let (s, h) = w.shortfall();
                let text = format!("{} ({} {})", pm((s, h)), w.row.mode, w.row.observability);
                // Bold: the target is missed beyond doubt (the interval lies above it).
                cells.push(if s - h > GAP_GOAL {
                    format!("**{text}**")
                } else {
                    text
                });
                cells.push(format!("{:.3}", w.maze_share()));
                cells.push(pm(w.recognizer_share()));
            }
            None => cells.extend(["-".to_string(), "-".to_string(), "-".to_string()]),
        }
        let partial: Vec<&&DomainEvalRow> = mine
            .iter()
            .filter(|r| r.row.mode == Mode::Prefix && r.row.observability < 1.0)
            .collect();
        let avg = |f: &dyn Fn(&DomainEvalRow) -> f64| {
            partial.iter().map(|r| f(r)).sum::<f64>() / partial.len().max(1) as f64
        };
        cells.push(format!(
            "{:.2} ({:.2}), {:.3}",
            avg(&|r| r.row.ours_calibration.log_loss),
            avg(&|r| r.row.ours_calibration.uniform_log_loss),
            avg(&|r| r.row.ours_calibration.ece)
        ));
        t.push(cells);
    }
    let mut s = t.markdown();
    s.push_str(&format!(
        "\nCells: the domain's accuracy (four_rooms' at the same agent, mode and level). Worst \
         shortfall: four_rooms' accuracy minus the domain's, the largest over every level and \
         mode, with the 95% half-width of the difference (bold: above the target {GAP_GOAL} \
         beyond the interval; negative: the domain scores higher). Maze's share: four_rooms' \
         ceiling minus the domain's at that cell (the true model loses that much too). \
         Recognizer's share: the domain's gap to its ceiling minus four_rooms' (conservative \
         interval). Diameter and separation in cells of a 4-connected path.\n"
    ));
    s
}
