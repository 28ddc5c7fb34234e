//! `Store::inspect`: a summary for people (`gdgr store inspect` prints its Display).

use std::fmt;
use std::path::PathBuf;

use crate::check::{TreeCount, count_trees};
use crate::error::Result;
use crate::records::*;
use crate::store::*;

/// One domain and its GC policies.
#[derive(Debug, Clone, PartialEq)]
pub struct DomainSummary {
    pub id: DomainId,
    pub name: String,
    pub width: usize,
    pub height: usize,
    pub success_threshold: Option<f32>,
    pub gc_policies: Vec<GcPolicyMeta>,
    pub goal_evals: usize,
    pub goal_policies: usize,
}

/// The summary of a store.
#[derive(Debug, Clone, PartialEq)]
pub struct InspectReport {
    pub path: PathBuf,
    pub schema_version: u32,
    pub trees: Vec<TreeCount>,
    pub domains: Vec<DomainSummary>,
    pub experiences: ExperienceStats,
    pub next_task_id: TaskId,
    /// Newest first.
    pub last_tasks: Vec<(TaskId, TaskRecord)>,
    /// Observed agents the store has learned (UpdateInformationStatePhase), by name.
    pub observers: Vec<ObserverSummary>,
    /// Records the summary could not decode (run `check` for the full list).
    pub warnings: Vec<String>,
}

/// One observed agent in [`InspectReport::observers`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverSummary {
    pub agent: String,
    /// Demonstrations ever learned.
    pub demos: u64,
    /// Observations in them.
    pub steps: u64,
    /// Running mean of each action model's posterior weight on this agent's traces.
    pub model_weights: Vec<(String, f64)>,
    pub updated_ms: u64,
}

impl Store {
    /// A summary with the 10 newest tasks.
    pub fn inspect(&self) -> Result<InspectReport> {
        self.inspect_with(10)
    }

    /// A summary with the `last_tasks` newest tasks. Damaged records become warnings, not errors.
    pub fn inspect_with(&self, last_tasks: usize) -> Result<InspectReport> {
        let (trees, _) = count_trees(&self.db, &self.path)?;
        let mut warnings = Vec::new();
        let mut domains = Vec::new();
        for kv in self.t.domains.iter() {
            let (k, v) = kv.map_err(crate::StoreError::sled(&self.path, "scanning domains"))?;
            let d: DomainRecord = match decode(&self.path, &k, &v) {
                Ok(d) => d,
                Err(e) => {
                    warnings.push(e.to_string());
                    continue;
                }
            };
            let (width, height) = d.maze().map(|m| (m.width(), m.height())).unwrap_or((0, 0));
            let gc_policies = match self.gc_policies(d.id) {
                Ok(g) => g,
                Err(e) => {
                    warnings.push(e.to_string());
                    Vec::new()
                }
            };
            let dk = crate::keys::domain_key(d.id);
            domains.push(DomainSummary {
                id: d.id,
                success_threshold: d.env().ok().map(|e| e.success_threshold),
                name: d.name,
                width,
                height,
                gc_policies,
                goal_evals: self.t.goal_evals.scan_prefix(dk).count(),
                goal_policies: self.t.goal_policies.scan_prefix(dk).count(),
            });
        }
        let mut tasks = Vec::new();
        for kv in self.t.tasks.iter().rev().take(last_tasks) {
            let (k, v) = kv.map_err(crate::StoreError::sled(&self.path, "scanning tasks"))?;
            match (
                crate::keys::parse_u64(&k),
                decode::<TaskRecord>(&self.path, &k, &v),
            ) {
                (Some(id), Ok(t)) => tasks.push((TaskId(id), t)),
                (_, Err(e)) => warnings.push(e.to_string()),
                (None, _) => {
                    warnings.push(format!("tasks[{}]: malformed key", crate::keys::hex(&k)))
                }
            }
        }
        let mut observers = Vec::new();
        for kv in self.t.observers.iter() {
            let (k, v) = kv.map_err(crate::StoreError::sled(&self.path, "scanning observers"))?;
            match decode::<crate::ObserverRecord>(&self.path, &k, &v) {
                Ok(r) => observers.push(ObserverSummary {
                    agent: r.agent,
                    demos: r.demos,
                    steps: r.steps,
                    model_weights: r.model_weights,
                    updated_ms: r.updated_ms,
                }),
                Err(e) => warnings.push(e.to_string()),
            }
        }
        Ok(InspectReport {
            observers,
            path: self.path.clone(),
            schema_version: SCHEMA_VERSION,
            trees,
            domains,
            experiences: self.experience_stats()?,
            next_task_id: self.next_task_id()?,
            last_tasks: tasks,
            warnings,
        })
    }
}

fn fmt_time(ms: u64) -> String {
    // UTC, without a date library: days since the epoch to a civil date.
    let secs = ms / 1000;
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn fmt_eval(e: &Option<PolicyEval>) -> String {
    match e {
        Some(e) => format!(
            "{:>6.1}% {:>7.1} {:>6}",
            100.0 * e.success_rate,
            e.mean_steps,
            e.episodes
        ),
        None => format!("{:>7} {:>7} {:>6}", "-", "-", "-"),
    }
}

fn human_bytes(b: u64) -> String {
    if b >= 1 << 20 {
        format!("{:.1} MiB", b as f64 / f64::from(1u32 << 20))
    } else if b >= 1 << 10 {
        format!("{:.1} KiB", b as f64 / 1024.0)
    } else {
        format!("{b} B")
    }
}

impl fmt::Display for InspectReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "store {} (schema v{})",
            self.path.display(),
            self.schema_version
        )?;
        writeln!(f)?;
        writeln!(f, "{:<22} {:>10} {:>12}", "tree", "records", "size")?;
        for t in &self.trees {
            writeln!(
                f,
                "{:<22} {:>10} {:>12}",
                t.tree,
                t.records,
                human_bytes(t.bytes)
            )?;
        }
        writeln!(f)?;
        if self.domains.is_empty() {
            writeln!(f, "no domains")?;
        }
        for d in &self.domains {
            writeln!(
                f,
                "domain {} {} ({}x{}, success radius {}), {} cached goal evals, {} goal policies",
                d.id,
                d.name,
                d.width,
                d.height,
                d.success_threshold.map_or("?".into(), |t| format!("{t} m")),
                d.goal_evals,
                d.goal_policies
            )?;
            if d.gc_policies.is_empty() {
                writeln!(f, "  no GC policy")?;
                continue;
            }
            writeln!(
                f,
                "  {:>4} {:<20} {:>7} {:>7} {:>6} {:>10}",
                "GC", "created", "success", "steps", "eps", "weights"
            )?;
            for g in &d.gc_policies {
                writeln!(
                    f,
                    "  {:>4} {:<20} {} {:>10}",
                    format!("v{}", g.version),
                    fmt_time(g.created_at_ms),
                    fmt_eval(&g.eval),
                    human_bytes(g.weights_len)
                )?;
            }
        }
        writeln!(f)?;
        let x = &self.experiences;
        writeln!(
            f,
            "experiences: {} kept (#{}..#{}), {}",
            x.count,
            x.head,
            x.next,
            human_bytes(x.bytes)
        )?;
        writeln!(f, "tasks: next id {}", self.next_task_id)?;
        if !self.last_tasks.is_empty() {
            writeln!(
                f,
                "{:>6} {:<20} {:>4} {:>5} {:<22} {:>6} {:>6} {:>8} {:>8}  refused",
                "task",
                "created",
                "GC",
                "goals",
                "cache/zero/tuned/ref",
                "g*",
                "true",
                "ready s",
                "infer s"
            )?;
            for (id, t) in &self.last_tasks {
                let count = |k: DecisionKind| t.decisions.iter().filter(|d| d.kind == k).count();
                let opt = |o: Option<u32>| o.map_or("-".into(), |i| i.to_string());
                let refused: Vec<String> = t
                    .decisions
                    .iter()
                    .enumerate()
                    .filter_map(|(i, d)| d.refusal.map(|r| format!("g{i} {r}")))
                    .collect();
                writeln!(
                    f,
                    "{:>6} {:<20} {:>4} {:>5} {:<22} {:>6} {:>6} {:>8.3} {:>8.3}  {}",
                    id.0,
                    fmt_time(t.created_at_ms),
                    t.gc_version.map_or("-".into(), |v| format!("v{v}")),
                    t.goals.len(),
                    format!(
                        "{}/{}/{}/{}",
                        count(DecisionKind::CacheHit),
                        count(DecisionKind::ZeroShot),
                        count(DecisionKind::FineTuned),
                        count(DecisionKind::Refused)
                    ),
                    opt(t.recognized),
                    opt(t.true_goal),
                    t.timings.ready_s,
                    t.timings.inference_s,
                    if refused.is_empty() {
                        "-".to_string()
                    } else {
                        refused.join(", ")
                    }
                )?;
            }
        }
        if self.observers.is_empty() {
            writeln!(f, "observed agents: none learned")?;
        } else {
            writeln!(
                f,
                "{:<24} {:>6} {:>8} {:<20} model weights",
                "observed agent", "demos", "steps", "updated"
            )?;
            for o in &self.observers {
                let w: Vec<String> = o
                    .model_weights
                    .iter()
                    .map(|(m, w)| format!("{m} {w:.2}"))
                    .collect();
                writeln!(
                    f,
                    "{:<24} {:>6} {:>8} {:<20} {}",
                    o.agent,
                    o.demos,
                    o.steps,
                    fmt_time(o.updated_ms),
                    w.join(", ")
                )?;
            }
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn civil_time() {
        assert_eq!(super::fmt_time(0), "1970-01-01 00:00:00Z");
        assert_eq!(super::fmt_time(1_700_000_000_000), "2023-11-14 22:13:20Z");
    }
}
