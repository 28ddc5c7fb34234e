//! `gdgr eval --domains`: recognition accuracy per domain, each domain recognized with its own
//! GC policy on its own traces, beside four_rooms' figures (the target: within 0.05).
//!
//! The domains come from a store (`--state DIR`: every domain with a GC policy, e.g. after
//! `gdgr run --tasks config/tasks/mixed.toml`) plus the shipped four_rooms policy as the
//! reference. Every domain is evaluated the same way: [`crate::policy_eval::run`] on random goal
//! sets only (gr_libs' tasks exist for four_rooms alone), the same number of traces per agent
//! for every domain (the gr_libs pairs' count is added to the random sets), the same agents and
//! observation levels.

use std::path::Path;

use anyhow::Context;
use gdgr_core::Maze;
use gdgr_learn::{Policy, PolicyMeta};
use gdgr_store::Store;
use serde::Serialize;

use crate::policy_eval::{self, Agent, EvalConfig, EvalRow, GAP_GOAL, TaskSet};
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

/// One row: a domain, an agent, an observation mode and level.
#[derive(Debug, Clone, Serialize)]
pub struct DomainEvalRow {
    pub domain: String,
    pub map: String,
    pub row: EvalRow,
    /// four_rooms' accuracy on the same agent, mode and level (NaN without a four_rooms row).
    pub four_rooms_accuracy: f64,
}

impl DomainEvalRow {
    /// This domain's accuracy minus four_rooms'.
    pub fn delta(&self) -> f64 {
        self.row.ours.accuracy - self.four_rooms_accuracy
    }
}

/// The evaluation of `cfg`'s size for every domain (see the module docs); `progress(map, n)`
/// after each trace. `reference` is the domain hash of four_rooms.
pub fn run(
    cfg: &EvalConfig,
    domains: &[DomainPolicy],
    reference: u64,
    mut progress: impl FnMut(&str, usize),
) -> anyhow::Result<Vec<DomainEvalRow>> {
    let per_domain = EvalConfig {
        random_sets: cfg.traces_per_agent(),
        gr_libs: false,
        ..cfg.clone()
    };
    let mut all: Vec<(u64, String, Vec<EvalRow>)> = Vec::new();
    for d in domains {
        let rows = policy_eval::run(&per_domain, &d.policy, &d.meta, &d.maze, |n| {
            progress(d.maze.name(), n)
        })
        .with_context(|| format!("evaluating domain {:016x} ({})", d.domain, d.maze.name()))?;
        all.push((d.domain, d.maze.name().to_string(), rows));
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
        .map(|(_, _, rows)| rows.iter().filter(|r| r.tasks == TaskSet::All).collect())
        .unwrap_or_default();
    let mut out = Vec::new();
    for (h, map, rows) in &all {
        for r in rows.iter().filter(|r| r.tasks == TaskSet::All) {
            let four = reference_rows
                .iter()
                .find(|f| key(f) == key(r))
                .map_or(f64::NAN, |f| f.ours.accuracy);
            out.push(DomainEvalRow {
                domain: format!("{h:016x}"),
                map: map.clone(),
                row: r.clone(),
                four_rooms_accuracy: four,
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
        "agent",
        "mode",
        "observability",
        "n",
        "accuracy",
        "ceiling_accuracy",
        "four_rooms_accuracy",
        "delta",
    ]);
    for r in rows {
        t.push(vec![
            r.domain.clone(),
            r.map.clone(),
            r.row.agent.to_string(),
            r.row.mode.to_string(),
            r.row.observability.to_string(),
            r.row.ours.n.to_string(),
            format!("{:.4}", r.row.ours.accuracy),
            format!("{:.4}", r.row.ceiling.accuracy),
            format!("{:.4}", r.four_rooms_accuracy),
            format!("{:.4}", r.delta()),
        ]);
    }
    t.csv()
}

/// Per domain and agent, the prefix mode's accuracy at each level beside four_rooms' (and the
/// worst shortfall over every level and mode), as markdown.
pub fn markdown(rows: &[DomainEvalRow]) -> String {
    let mut levels: Vec<f64> = rows.iter().map(|r| r.row.observability).collect();
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    let mut head = vec!["map".to_string(), "agent".to_string()];
    head.extend(levels.iter().map(|l| format!("prefix {l}")));
    head.push("worst shortfall vs four_rooms (any level, mode)".into());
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
        let mut cells = vec![map.clone(), agent.to_string()];
        for l in &levels {
            cells.push(
                mine.iter()
                    .find(|r| r.row.mode == Mode::Prefix && r.row.observability == *l)
                    .map_or("-".into(), |r| {
                        format!("{:.3} ({:.3})", r.row.ours.accuracy, r.four_rooms_accuracy)
                    }),
            );
        }
        let worst = mine
            .iter()
            .map(|r| -r.delta())
            .filter(|d| d.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        cells.push(if !worst.is_finite() {
            "-".into()
        } else if worst > GAP_GOAL {
            format!("**{worst:.3}**")
        } else {
            format!("{worst:.3}")
        });
        t.push(cells);
    }
    let mut s = t.markdown();
    s.push_str(&format!(
        "\nCells: the domain's accuracy (four_rooms' at the same agent, mode and level). The \
         last column is four_rooms' accuracy minus the domain's, the largest over every level \
         and mode (bold above the target {GAP_GOAL}; negative: the domain scores higher).\n"
    ));
    s
}
