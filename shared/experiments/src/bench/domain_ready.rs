//! `gdgr bench domain-ready`: a new domain's first task ready (DomainAdaptationPhase decided,
//! then GoalsAdaptationPhase on the task's goals) when a stored policy serves it zero-shot:
//! the target is <= 2 s. Each repetition starts from a fresh store holding only the
//! imported policy, as a first task in that domain meets it. Mazes: `empty` (new: the stored
//! policy is measured on it), a copy of four_rooms under another file name (the same domain by
//! content hash: a cache hit), and any `--maze` given. Medians; nothing is asserted.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use gdgr_adapt::{AdaptConfig, Adapter, DomainStart, TaskOptions};
use gdgr_core::stats::median;
use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_service::exit::input;
use gdgr_store::Store;

/// The target for a zero-shot domain's first task, seconds.
pub const TARGET_SECS: f64 = 2.0;

#[derive(Args, Debug)]
pub struct DomainReadyBench {
    /// Repetitions (each in a fresh store); medians are reported.
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// The GC policy imported into each fresh store.
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// More mazes (built-in names or ASCII files) to time beside `empty` and the four_rooms
    /// copy.
    #[arg(long = "maze", value_name = "MAP")]
    pub mazes: Vec<String>,
    /// Goals of the first task (free cells spread over the map).
    #[arg(long, default_value_t = 5)]
    pub goals: usize,
    /// The `[adapt]` settings (default: config/adapt.toml if present, else the embedded ones).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

struct Row {
    map: String,
    decision: String,
    success: f32,
    episodes: u64,
    decide: Vec<f64>,
    ready: Vec<f64>,
}

pub fn run(b: &DomainReadyBench) -> anyhow::Result<()> {
    let reps = b.reps.max(1);
    let cfg_path = b.config.clone().or_else(|| {
        let d = PathBuf::from("config/adapt.toml");
        d.exists().then_some(d)
    });
    let cfg = AdaptConfig::load(cfg_path.as_deref()).map_err(input)?;
    let tmp = std::env::temp_dir().join(format!("gdgr-bench-domain-ready-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    // the same cells as four_rooms under another name: the same domain
    let copy = tmp.join("my_flat.txt");
    std::fs::write(&copy, Maze::builtin("four_rooms")?.to_ascii())?;
    let mut mazes = vec![
        Maze::builtin("empty")?,
        Maze::from_file(&copy).map_err(input)?,
    ];
    for m in &b.mazes {
        mazes.push(Maze::load(m).map_err(input)?);
    }
    let mut rows: Vec<Row> = mazes
        .iter()
        .map(|m| Row {
            map: m.name().to_string(),
            decision: String::new(),
            success: 0.0,
            episodes: 0,
            decide: Vec::new(),
            ready: Vec::new(),
        })
        .collect();
    for r in 0..reps {
        for (maze, row) in mazes.iter().zip(rows.iter_mut()) {
            let d = tmp.join(format!("store-{r}-{}", row.map));
            let store = Store::open(&d)?;
            let primary = Adapter::domain_adaptation(&store, &b.policy, cfg.clone())?;
            let env = EnvConfig::default();
            let t = Instant::now();
            let outcome = match gdgr_adapt::measure_domain(&store, maze, &env, &cfg)? {
                DomainStart::Known(o) => o,
                DomainStart::New(plan) if plan.job().is_none() => {
                    gdgr_adapt::store_domain(&store, plan, None)?
                }
                DomainStart::New(plan) => {
                    // needs training: only the measurement is timed (the task waits for the
                    // training, reported by `gdgr run`)
                    let decided = t.elapsed().as_secs_f64();
                    row.decision = format!("{} (needs training: not ready)", plan.kind);
                    row.success = plan.best_success();
                    row.episodes = plan.eval_episodes;
                    row.decide.push(decided);
                    eprintln!(
                        "rep {r} {}: {} measured in {decided:.3} s (best zero-shot {:.2})",
                        row.map, plan.kind, row.success
                    );
                    drop(store);
                    let _ = std::fs::remove_dir_all(&d);
                    continue;
                }
            };
            let decided = t.elapsed().as_secs_f64();
            let mut a = if outcome.domain == primary.domain {
                primary
            } else {
                Adapter::for_domain(&store, &d, outcome.domain, cfg.clone())?
            };
            let cells = a.maze.free_cells();
            let goals: Vec<Goal> =
                (0..b.goals.max(1))
                    .map(|i| {
                        Goal(a.maze.cell_center(
                            cells[(i * cells.len() / b.goals.max(1) + r) % cells.len()],
                        ))
                    })
                    .collect();
            a.goals_adaptation(&store, &goals, TaskOptions::default(), &mut |_, _| {})?;
            let ready = t.elapsed().as_secs_f64();
            row.decision = match &outcome.decision {
                Some(dd) if outcome.cache_hit => format!("known ({})", dd.kind),
                Some(dd) => dd.kind.to_string(),
                None => "known".into(),
            };
            row.success = outcome
                .decision
                .as_ref()
                .map_or(0.0, |d| d.served.success_rate);
            row.episodes = outcome.eval_episodes;
            row.decide.push(decided);
            row.ready.push(ready);
            eprintln!(
                "rep {r} {}: {} (success {:.2}, {} evaluation episodes) decided in {:.3} s, first task of {} goals ready in {:.3} s",
                row.map,
                row.decision,
                row.success,
                row.episodes,
                decided,
                goals.len(),
                ready
            );
            drop(store);
            let _ = std::fs::remove_dir_all(&d);
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    println!(
        "| map | decision | success (served, or best zero-shot) | evaluation episodes | decided (s, median) | first task ready (s, median) | <= {TARGET_SECS} s |\n|---|---|---|---|---|---|---|"
    );
    for row in &rows {
        let (ready, ok) = if row.ready.is_empty() {
            ("-".to_string(), "-")
        } else {
            let r = median(&row.ready);
            (
                format!("{r:.3}"),
                if r <= TARGET_SECS { "yes" } else { "no" },
            )
        };
        println!(
            "| {} | {} | {:.2} | {} | {:.3} | {ready} | {ok} |",
            row.map,
            row.decision,
            row.success,
            row.episodes,
            median(&row.decide),
        );
    }
    println!(
        "{reps} repetitions, each in a fresh store holding only {}; {} goals x {} starts per zero-shot evaluation",
        b.policy.display(),
        cfg.domain_eval_goals,
        cfg.domain_eval_starts
    );
    Ok(())
}
