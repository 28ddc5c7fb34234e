//! `gdgr status`: the supervisor's children, the store's summary and the domains being adapted.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Args;
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    ChildStatus, DomainProgress, Endpoints, ServiceNames, StoreSummary, SupervisorStatus,
    create_node, set_iceoryx_log_level,
};
use gdgr_service::rundir::DeploymentInfo;
use gdgr_store::{Store, StoreError};
use serde::Serialize;

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// Instance prefix of the deployment (also GDGR_PREFIX).
    #[arg(long, env = "GDGR_PREFIX", default_value = gdgr_service::DEFAULT_PREFIX)]
    pub prefix: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the supervisor's status and the store owner's summary (both are
    /// published every second or so).
    #[arg(long, default_value_t = 2.0, value_name = "SECS")]
    pub wait: f64,
    /// Store to open for its summary when no store owner publishes one (default: $GDGR_STATE,
    /// else ./gdgr-state).
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
}

#[derive(Serialize)]
struct ChildView {
    kind: String,
    instance: u32,
    pid: u32,
    health: String,
    state: Option<String>,
    restarts: u32,
    last_exit_code: i32,
    /// None if it never beat.
    last_beat_age_ms: Option<u64>,
    uptime_ms: u64,
    /// Its log file, when the supervisor said where its logs are and the file exists.
    log: Option<String>,
}

#[derive(Serialize)]
struct SupervisorView {
    pid: u32,
    uptime_ms: u64,
    /// How old the status sample is.
    status_age_ms: u64,
    children: Vec<ChildView>,
}

#[derive(Serialize)]
struct StoreView {
    /// "owner": published by the store owner; "opened": this command opened the store.
    source: &'static str,
    path: Option<String>,
    schema_version: u32,
    domains: u64,
    gc_policies: u64,
    latest_gc_version: u64,
    goal_evals: u64,
    goal_policies: u64,
    tasks: u64,
    experiences: u64,
    /// sled's size on disk ("owner") or the bytes of the values ("opened").
    size_bytes: u64,
}

/// A domain the store owner is adapting (from `domain-progress`).
#[derive(Serialize)]
struct AdaptingView {
    domain: String,
    map: String,
    /// `evaluating`, `transfer` or `from scratch`.
    stage: String,
    /// Where it trains: `learner`, `adapter` or `-` (evaluating).
    trainer: String,
    updates: u64,
    budget_updates: u64,
    /// The last measured success (the best zero-shot candidate's, then the training's).
    success_rate: f32,
    elapsed_ms: u64,
}

#[derive(Serialize)]
struct DomainsView {
    /// Domains the store holds a GC policy for (served by the store owner).
    known: u32,
    adapting: Vec<AdaptingView>,
}

#[derive(Serialize)]
struct StatusView {
    prefix: String,
    supervisor: Option<SupervisorView>,
    store: Option<StoreView>,
    /// The store owner's domains (none when it publishes no progress).
    domains: Option<DomainsView>,
    /// Why there is no store summary, when there is none.
    store_note: Option<String>,
}

fn name<T: std::fmt::Debug>(v: T) -> String {
    format!("{v:?}").to_lowercase()
}

fn child_view(c: &ChildStatus, info: Option<&DeploymentInfo>) -> ChildView {
    ChildView {
        log: info
            .zip(c.kind().ok())
            .map(|(i, k)| i.child_log(k, c.instance))
            .filter(|p| p.is_file())
            .map(|p| p.display().to_string()),
        kind: c.kind().map_or_else(|_| format!("kind {}", c.kind), name),
        instance: c.instance,
        pid: c.pid,
        health: c
            .health()
            .map_or_else(|_| format!("health {}", c.health), name),
        state: c.state().ok().flatten().map(name),
        restarts: c.restarts,
        last_exit_code: c.last_exit_code,
        last_beat_age_ms: (c.last_beat_age_millis != u64::MAX).then_some(c.last_beat_age_millis),
        uptime_ms: c.uptime_millis,
    }
}

fn owner_view(s: &StoreSummary) -> StoreView {
    StoreView {
        source: "owner",
        path: None,
        schema_version: s.schema_version,
        domains: s.domains,
        gc_policies: s.gc_policies,
        latest_gc_version: s.latest_gc_version,
        goal_evals: s.goal_evals,
        goal_policies: s.goal_policies,
        tasks: s.tasks,
        experiences: s.experiences,
        size_bytes: s.size_bytes,
    }
}

/// Opens the store read-for-summary; `Err` is the note to show.
fn open_view(dir: PathBuf) -> std::result::Result<StoreView, String> {
    if !dir.exists() {
        return Err(format!("no store at {}", dir.display()));
    }
    let store = match Store::open(&dir) {
        Ok(s) => s,
        Err(StoreError::Locked { .. }) => {
            return Err(format!(
                "the store at {} is held by another process that publishes no summary",
                dir.display()
            ));
        }
        Err(e) => return Err(format!("cannot open the store at {}: {e}", dir.display())),
    };
    let r = store.inspect_with(0).map_err(|e| e.to_string())?;
    let records = |t: &str| {
        r.trees
            .iter()
            .find(|c| c.tree == t)
            .map_or(0, |c| c.records)
    };
    Ok(StoreView {
        source: "opened",
        path: Some(r.path.display().to_string()),
        schema_version: r.schema_version,
        domains: records("domains"),
        gc_policies: records("gc_policies"),
        latest_gc_version: r
            .domains
            .iter()
            .flat_map(|d| d.gc_policies.iter().map(|g| u64::from(g.version)))
            .max()
            .unwrap_or(0),
        goal_evals: records("goal_evals"),
        goal_policies: records("goal_policies"),
        tasks: records("tasks"),
        experiences: r.experiences.count,
        size_bytes: r.trees.iter().map(|t| t.bytes).sum(),
    })
}

fn age_ms(micros: u64) -> u64 {
    gdgr_service::now_micros().saturating_sub(micros) / 1000
}

fn secs(ms: u64) -> String {
    format!("{:.1}s", ms as f64 / 1000.0)
}

pub fn status(args: &StatusArgs) -> Result<()> {
    if !(args.wait.is_finite() && (0.0..=3600.0).contains(&args.wait)) {
        bail!(crate::exit::input(format!(
            "--wait {}: must be between 0 and 3600 seconds",
            args.wait
        )));
    }
    let names = ServiceNames::new(&args.prefix)
        .map_err(|e| crate::exit::input(format!("--prefix {:?}: {e}", args.prefix)))?;
    set_iceoryx_log_level(LogLevel::Error);
    let node = create_node(&format!("gdgr-status-{}", std::process::id()))?;
    let ep = Endpoints::new(&node, &names);
    let status_rx = ep.status_receiver()?;
    let summary_rx = ep.store_summary_receiver()?;
    let progress_rx = ep.domain_progress_receiver()?;
    let wait = Duration::from_secs_f64(args.wait);
    let deadline = Instant::now() + wait;
    // A sample older than this is a dead supervisor's last word.
    let stale_ms = (wait.as_millis() as u64).max(1000) + 2000;
    let (mut sup, mut summary): (Option<SupervisorStatus>, Option<StoreSummary>) = (None, None);
    let mut progress: Option<DomainProgress> = None;
    while Instant::now() < deadline && (sup.is_none() || summary.is_none() || progress.is_none()) {
        if progress.is_none()
            && let Some(p) = progress_rx.latest()?
        {
            let p = *p.payload();
            if age_ms(p.timestamp_micros) <= stale_ms.max(30_000) {
                progress = Some(p);
            }
        }
        if sup.is_none() {
            let left = deadline.saturating_duration_since(Instant::now());
            if let Some(s) = status_rx.recv_timeout(left.min(Duration::from_millis(50)))? {
                let s = *s.payload();
                if age_ms(s.timestamp_micros) <= stale_ms {
                    sup = Some(s);
                }
            }
        }
        if summary.is_none()
            && let Some(s) = summary_rx.latest()?
        {
            let s = *s.payload();
            if age_ms(s.timestamp_micros) <= stale_ms.max(30_000) {
                summary = Some(s);
            }
        }
        if sup.is_some() && (summary.is_none() || progress.is_none()) {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let info = DeploymentInfo::read(&args.prefix);
    let supervisor = sup.map(|s| {
        let info = info.as_ref().filter(|i| i.pid == s.pid);
        SupervisorView {
            pid: s.pid,
            uptime_ms: age_ms(s.started_micros),
            status_age_ms: age_ms(s.timestamp_micros),
            children: s.children().iter().map(|c| child_view(c, info)).collect(),
        }
    });
    let (store, store_note) = match (&summary, &supervisor) {
        (Some(s), _) => (Some(owner_view(s)), None),
        (None, Some(_)) => (
            None,
            Some(format!(
                "no store summary from the store owner (adapter) within {:.1}s",
                args.wait
            )),
        ),
        (None, None) => match open_view(gdgr_store::state_dir(args.state.as_deref())) {
            Ok(v) => (Some(v), None),
            Err(note) => (None, Some(note)),
        },
    };
    let domains = progress.map(|p| DomainsView {
        known: p.known_domains,
        adapting: p
            .entries()
            .iter()
            .map(|e| AdaptingView {
                domain: format!("{:016x}", e.domain_hash),
                map: e.map_name.as_str().unwrap_or("?").to_string(),
                stage: e.stage_name().to_string(),
                trainer: e.trainer_name().to_string(),
                updates: e.updates,
                budget_updates: e.budget_updates,
                success_rate: e.success_rate,
                elapsed_ms: e.elapsed_micros / 1000,
            })
            .collect(),
    });
    let view = StatusView {
        prefix: args.prefix.clone(),
        supervisor,
        store,
        domains,
        store_note,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&view)?);
    } else {
        print_table(&view);
    }
    if let Some(s) = &view.supervisor {
        let down: Vec<String> = s
            .children
            .iter()
            .filter(|c| c.health == "down")
            .map(|c| {
                let log = c.log.as_deref().map(std::path::Path::new);
                let said = log
                    .map(|l| gdgr_service::watch::log_error_lines(l, 1))
                    .unwrap_or_default();
                format!(
                    "{}-{} (last exit code {}{}{})",
                    c.kind,
                    c.instance,
                    c.last_exit_code,
                    c.log
                        .as_deref()
                        .map(|l| format!("; its log: {l}"))
                        .unwrap_or_default(),
                    said.first()
                        .map(|l| format!("; last error: {}", l.trim()))
                        .unwrap_or_default()
                )
            })
            .collect();
        if !down.is_empty() {
            bail!(
                "{} of {} children on prefix {:?} are down for good: {}",
                down.len(),
                s.children.len(),
                args.prefix,
                down.join("; ")
            );
        }
    }
    if view.supervisor.is_none() {
        bail!(
            "no supervisor is running on prefix {:?} (no status within {:.1}s; start one with deploy/gdgr-up)",
            args.prefix,
            args.wait
        );
    }
    Ok(())
}

fn print_table(v: &StatusView) {
    match &v.supervisor {
        Some(s) => {
            println!(
                "supervisor pid {} on prefix {}, up {}, status {} old",
                s.pid,
                v.prefix,
                secs(s.uptime_ms),
                secs(s.status_age_ms)
            );
            println!(
                "{:<12} {:>4} {:>8} {:<10} {:<9} {:>8} {:>9} {:>10} {:>9}",
                "kind",
                "inst",
                "pid",
                "health",
                "state",
                "restarts",
                "last exit",
                "last beat",
                "uptime"
            );
            for c in &s.children {
                println!(
                    "{:<12} {:>4} {:>8} {:<10} {:<9} {:>8} {:>9} {:>10} {:>9}",
                    c.kind,
                    c.instance,
                    if c.pid == 0 {
                        "-".into()
                    } else {
                        c.pid.to_string()
                    },
                    c.health,
                    c.state.as_deref().unwrap_or("-"),
                    c.restarts,
                    match c.last_exit_code {
                        -1 => "-".to_string(),
                        -2 => "signal".to_string(),
                        code => code.to_string(),
                    },
                    c.last_beat_age_ms.map_or("never".into(), secs),
                    secs(c.uptime_ms)
                );
            }
        }
        None => println!("no supervisor running on prefix {}", v.prefix),
    }
    match &v.store {
        Some(s) => {
            let from = match (&s.path, s.source) {
                (Some(p), _) => format!("opened {p}"),
                (None, _) => "from the store owner".to_string(),
            };
            println!(
                "store ({from}): schema v{}, {} domains, {} GC policies (latest v{}), {} goal evaluations, {} goal policies, {} tasks, {} experiences, {} bytes",
                s.schema_version,
                s.domains,
                s.gc_policies,
                s.latest_gc_version,
                s.goal_evals,
                s.goal_policies,
                s.tasks,
                s.experiences,
                s.size_bytes
            );
        }
        None => println!("store: {}", v.store_note.as_deref().unwrap_or("no summary")),
    }
    if let Some(d) = &v.domains {
        println!(
            "domains: {} known to the store owner, {} being adapted",
            d.known,
            d.adapting.len()
        );
        if !d.adapting.is_empty() {
            println!(
                "{:<16} {:<20} {:<12} {:<8} {:>17} {:>8} {:>9}",
                "domain", "map", "stage", "trainer", "updates", "success", "elapsed"
            );
        }
        for a in &d.adapting {
            println!(
                "{:<16} {:<20} {:<12} {:<8} {:>17} {:>8.2} {:>9}",
                a.domain,
                a.map,
                a.stage,
                a.trainer,
                if a.budget_updates == 0 {
                    "-".to_string()
                } else {
                    format!("{}/{}", a.updates, a.budget_updates)
                },
                a.success_rate,
                secs(a.elapsed_ms)
            );
        }
    }
}
