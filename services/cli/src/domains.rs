//! `gdgr domains`: what the store knows per domain (its policy, how the domain got it, that
//! policy's measured success on the domain, goals cached, tasks seen), as a table or JSON.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use gdgr_store::{DomainOverview, Store};
use serde::Serialize;

#[derive(Args, Debug)]
pub struct DomainsArgs {
    /// The information-state store (also GDGR_STATE; default ./gdgr-state). It must not be open
    /// by a running adapter (stop the deployment, or read `gdgr status`).
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
    /// One JSON object per domain, in an array, on stdout.
    #[arg(long)]
    pub json: bool,
}

/// One row of `gdgr domains` (the JSON's objects).
#[derive(Debug, Serialize)]
pub struct DomainRow {
    pub domain: String,
    pub map: String,
    pub width: usize,
    pub height: usize,
    /// The serving GC policy's version in the domain, if any.
    pub gc_version: Option<u32>,
    /// imported, zero_shot, transfer, from_scratch; null when none was recorded.
    pub decision: Option<String>,
    /// The policy it came from (zero_shot, transfer): `<domain> v<version>`.
    pub source: Option<String>,
    /// The serving policy's measured success on the domain, and its episodes.
    pub success: Option<f32>,
    pub episodes: Option<u32>,
    /// The best stored policy's zero-shot success when the domain was decided.
    pub best_zero_shot: Option<f32>,
    pub train_updates: u64,
    pub decided_in_s: Option<f32>,
    pub goals_cached: usize,
    pub goal_policies: usize,
    pub tasks: usize,
}

pub fn row(o: &DomainOverview) -> DomainRow {
    let (w, h) = o
        .record
        .maze()
        .map(|m| (m.width(), m.height()))
        .unwrap_or((0, 0));
    let d = o.decision.as_ref();
    DomainRow {
        domain: o.record.id.to_string(),
        map: o.record.name.clone(),
        width: w,
        height: h,
        gc_version: o.gc.as_ref().map(|g| g.version),
        decision: d.map(|d| d.kind.to_string()),
        source: d.and_then(|d| d.source).map(|(s, v)| format!("{s} v{v}")),
        success: d
            .map(|d| d.served.success_rate)
            .or_else(|| o.gc.as_ref().and_then(|g| g.eval).map(|e| e.success_rate)),
        episodes: d
            .map(|d| d.served.episodes)
            .or_else(|| o.gc.as_ref().and_then(|g| g.eval).map(|e| e.episodes)),
        best_zero_shot: d.and_then(|d| {
            d.candidates
                .iter()
                .map(|c| c.eval.success_rate)
                .reduce(f32::max)
        }),
        train_updates: d
            .filter(|d| d.kind != gdgr_store::DomainDecisionKind::Imported)
            .map_or(0, |d| d.train_updates),
        decided_in_s: d.map(|d| d.decided_in_s),
        goals_cached: o.goal_evals,
        goal_policies: o.goal_policies,
        tasks: o.tasks,
    }
}

pub fn domains(a: &DomainsArgs) -> anyhow::Result<()> {
    let dir = gdgr_store::state_dir(a.state.as_deref());
    anyhow::ensure!(
        dir.exists(),
        "no store at {} (give --state DIR, or run `gdgr run` first)",
        dir.display()
    );
    let store =
        Store::open(&dir).with_context(|| format!("opening the store {}", dir.display()))?;
    let rows: Vec<DomainRow> = store.domain_overview()?.iter().map(row).collect();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    let opt = |v: Option<f32>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    println!(
        "{:<16}  {:<14} {:>5}  {:>3}  {:<12} {:>7} {:>9} {:>8} {:>7} {:>6}",
        "domain",
        "map",
        "size",
        "gc",
        "decision",
        "success",
        "zero-shot",
        "updates",
        "goals",
        "tasks"
    );
    for r in &rows {
        println!(
            "{:<16}  {:<14} {:>5}  {:>3}  {:<12} {:>7} {:>9} {:>8} {:>7} {:>6}",
            r.domain,
            r.map,
            format!("{}x{}", r.width, r.height),
            r.gc_version.map_or("-".into(), |v| format!("v{v}")),
            r.decision.as_deref().unwrap_or("-"),
            opt(r.success),
            opt(r.best_zero_shot),
            r.train_updates,
            r.goals_cached,
            r.tasks
        );
    }
    println!(
        "{} domain(s) in {}; decision: how the domain got its GC policy (zero-shot: another \
         domain's policy measured good enough; transfer: fine-tuned from one; from_scratch), \
         success: that policy measured on the domain, zero-shot: the best stored policy before \
         the decision",
        rows.len(),
        dir.display()
    );
    Ok(())
}
