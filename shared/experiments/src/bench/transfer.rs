//! `gdgr bench transfer`: the transferable (local-input) GC policy on mazes it was not trained
//! in, in one run:
//!
//! 1. **zero-shot**: success on each held-out maze (and on training mazes for reference) on
//!    `--pairs` random start/goal pairs of the fixed evaluation seed, beside the shipped
//!    four_rooms policy (global input) on the same pairs;
//! 2. **the race to `--target`** on one held-out maze (`--race`): fine-tuning the transferable
//!    policy (transfer) against training from random weights (from scratch, `--scratch-preset`),
//!    one after the other in this process, both evaluated every `--eval-every` updates on the same
//!    pairs. Their wall time counts training only (collection and updates), not the
//!    evaluations. A run that does not reach the target in its budget reports where it got
//!    to: its time is a lower bound.
//!
//! Nothing is asserted; the figures are printed as a markdown table.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use gdgr_core::{EnvConfig, Maze, MazeGenSpec};
use gdgr_learn::mazes::{TRANSFER_HELD_OUT_MAZES, maze_list};
use gdgr_learn::{LearnerConfig, Policy, PolicyMeta, Trainer, evaluate};
use gdgr_service::exit::input;

#[derive(Args, Debug)]
pub struct TransferBench {
    /// The transferable policy folder (trained with input = "local").
    #[arg(long, default_value = "policies/transfer")]
    pub policy: PathBuf,
    /// The policy measured beside it on the same pairs (the shipped global four_rooms policy).
    #[arg(long, default_value = gdgr_learn::SHIPPED_POLICY_DIR)]
    pub baseline: PathBuf,
    /// Held-out mazes, comma-separated: built-in names, map files, gen:N or gen:A-B (generated
    /// with the default generator settings).
    #[arg(long, default_value = TRANSFER_HELD_OUT_MAZES)]
    pub held_out: String,
    /// Mazes the policy was trained on, measured for reference (same syntax; "" for none).
    #[arg(long, default_value = "four_rooms,gen:1")]
    pub trained: String,
    /// Evaluation episodes per maze (random free start and goal, deterministic policy).
    #[arg(long, default_value_t = 200)]
    pub pairs: usize,
    /// Seed of the evaluation pairs (the learner's eval_seed).
    #[arg(long, default_value_t = 20_240_917)]
    pub eval_seed: u64,
    /// The held-out maze of the race to the target (transfer against from scratch).
    #[arg(long, default_value = "medium")]
    pub race: String,
    /// Skip the race (zero-shot table only).
    #[arg(long)]
    pub no_race: bool,
    /// Success rate both racing runs train to.
    #[arg(long, default_value_t = 0.9)]
    pub target: f32,
    /// Updates between two evaluations of a racing run.
    #[arg(long, default_value_t = 2000)]
    pub eval_every: u64,
    /// Update budget of the transfer run.
    #[arg(long, default_value_t = 40_000)]
    pub transfer_budget: u64,
    /// Update budget of the from-scratch run.
    #[arg(long, default_value_t = 120_000)]
    pub scratch_budget: u64,
    /// Learner preset of the from-scratch run (a table of --config, or built in).
    #[arg(long, default_value = "fast")]
    pub scratch_preset: String,
    /// Override a field of the from-scratch preset, KEY=VALUE in TOML syntax (repeatable), e.g.
    /// `local_waypoints=0` to measure the local input without its planner feature.
    #[arg(long = "scratch-set", value_name = "KEY=VALUE")]
    pub scratch_set: Vec<String>,
    /// Learner configuration file the preset is read from (built-in presets when absent).
    #[arg(long, default_value = gdgr_learn::config::DEFAULT_CONFIG_FILE)]
    pub config: PathBuf,
    /// Parallel worlds of the transfer run (the from-scratch run keeps its preset's).
    #[arg(long, default_value_t = 16)]
    pub transfer_envs: usize,
    /// Random-action transitions before the transfer run's first update.
    #[arg(long, default_value_t = 2000)]
    pub transfer_learning_starts: u64,
    /// Override a field of the transfer run's settings (the transferable policy's own learner
    /// settings), KEY=VALUE in TOML syntax (repeatable), e.g. `learning_rate=0.0003`.
    #[arg(long = "transfer-set", value_name = "KEY=VALUE")]
    pub transfer_set: Vec<String>,
    /// Skip the from-scratch run of the race (the transfer run only).
    #[arg(long)]
    pub no_scratch: bool,
    /// Seed of both racing runs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// One racing run's evaluations: (updates, training seconds, success).
struct Race {
    name: &'static str,
    points: Vec<(u64, f64, f32)>,
    reached: Option<(u64, f64)>,
    budget: u64,
}

fn load(dir: &PathBuf, what: &str) -> anyhow::Result<(Policy, PolicyMeta)> {
    Policy::load(dir).map_err(|e| {
        input(format!(
            "{what} {}: {e:#} (train it with the command in shared/learn/examples/train.rs, \
             or give another folder)",
            dir.display()
        ))
    })
}

fn race(
    name: &'static str,
    mut t: Trainer,
    b: &TransferBench,
    budget: u64,
    maze: &Maze,
    env: &EnvConfig,
) -> anyhow::Result<Race> {
    let bar = indicatif::ProgressBar::new(budget).with_style(
        indicatif::ProgressStyle::with_template(
            "{prefix:>13} [{bar:30}] {pos}/{len} updates {msg}",
        )?
        .progress_chars("=> "),
    );
    bar.set_prefix(name);
    let mut train_secs = 0.0;
    let mut out = Race {
        name,
        points: Vec::new(),
        reached: None,
        budget,
    };
    loop {
        let u = t.updates();
        let e = evaluate(&t.policy(), maze, env, b.pairs, b.eval_seed)?;
        out.points.push((u, train_secs, e.success_rate));
        bar.set_position(u);
        bar.set_message(format!(
            "success {:.3} after {train_secs:.0} s",
            e.success_rate
        ));
        if e.success_rate >= b.target {
            out.reached = Some((u, train_secs));
            break;
        }
        if u >= budget {
            break;
        }
        let n = b.eval_every.max(1).min(budget - u);
        let t0 = Instant::now();
        t.run_updates(n, &mut |_| {})?;
        train_secs += t0.elapsed().as_secs_f64();
    }
    bar.finish_and_clear();
    for (u, s, r) in &out.points {
        eprintln!("{name}: {u} updates, {s:.1} s training: success {r:.3}");
    }
    Ok(out)
}

pub fn run(b: &TransferBench) -> anyhow::Result<()> {
    if b.pairs == 0 {
        return Err(input("--pairs must be at least 1"));
    }
    let spec = MazeGenSpec::default();
    let (policy, meta) = load(&b.policy, "transferable policy")?;
    let (baseline, base_meta) = load(&b.baseline, "baseline policy")?;
    let held = maze_list(&b.held_out, &spec).map_err(|e| input(format!("--held-out: {e}")))?;
    let trained = if b.trained.trim().is_empty() {
        Vec::new()
    } else {
        maze_list(&b.trained, &spec).map_err(|e| input(format!("--trained: {e}")))?
    };
    let env = EnvConfig::default();
    println!(
        "transferable policy {} (input {}, {} updates, trained on {}); baseline {} (input {}, map {})",
        b.policy.display(),
        meta.config.input.name(),
        meta.updates,
        meta.command.as_deref().unwrap_or("?"),
        b.baseline.display(),
        base_meta.config.input.name(),
        base_meta.map
    );
    println!(
        "\nzero-shot success, {} random start/goal pairs per maze (eval seed {}, deterministic policy, 1000-step limit)\n",
        b.pairs, b.eval_seed
    );
    println!("| maze | size | held out | transferable | mean steps | shipped four_rooms |");
    println!("|---|---|---|---|---|---|");
    for (m, held_out) in held
        .iter()
        .map(|m| (m, true))
        .chain(trained.iter().map(|m| (m, false)))
    {
        let t0 = Instant::now();
        let e = evaluate(&policy, m, &env, b.pairs, b.eval_seed)?;
        let secs = t0.elapsed().as_secs_f64();
        let base = evaluate(&baseline, m, &env, b.pairs, b.eval_seed)?;
        println!(
            "| {} | {}x{} | {} | {:.3} | {:.0} | {:.3} |",
            m.name(),
            m.width(),
            m.height(),
            if held_out { "yes" } else { "no (trained)" },
            e.success_rate,
            e.mean_steps,
            base.success_rate
        );
        tracing::debug!(maze = m.name(), secs, "evaluated");
    }
    if b.no_race {
        return Ok(());
    }
    let maze = maze_list(&b.race, &spec)
        .map_err(|e| input(format!("--race: {e}")))?
        .remove(0);
    let learner = |cfg: &LearnerConfig| LearnerConfig {
        eval_every: 0,
        checkpoint_every: 0,
        ..cfg.clone()
    };
    let transfer_cfg = LearnerConfig {
        num_envs: b.transfer_envs,
        learning_starts: b.transfer_learning_starts,
        buffer_size: 300_000,
        ..learner(&meta.config)
    }
    .with_overrides(&b.transfer_set)
    .map_err(|e| input(format!("--transfer-set: {e}")))?;
    let scratch_cfg = learner(
        &if b.config.exists() {
            LearnerConfig::load(&b.config, &b.scratch_preset)?
        } else {
            LearnerConfig::preset(&b.scratch_preset)?
        }
        .with_overrides(&b.scratch_set)
        .map_err(|e| input(format!("--scratch-set: {e}")))?,
    );
    let wall0 = Instant::now();
    let tr = race(
        "transfer",
        Trainer::warm_start(
            transfer_cfg,
            maze.clone(),
            env.clone(),
            b.seed,
            &b.policy,
            meta.alpha,
        )?,
        b,
        b.transfer_budget,
        &maze,
        &env,
    )?;
    let sc = if b.no_scratch {
        None
    } else {
        Some(race(
            "from scratch",
            Trainer::new(scratch_cfg.clone(), maze.clone(), env.clone(), b.seed)?,
            b,
            b.scratch_budget,
            &maze,
            &env,
        )?)
    };
    println!(
        "\nrace to {:.2} success on held-out {} ({} pairs every {} updates, same pairs for both; \
         training seconds exclude evaluations; whole race {:.0} s)\n",
        b.target,
        maze.name(),
        b.pairs,
        b.eval_every,
        wall0.elapsed().as_secs_f64()
    );
    println!("| run | settings | updates to target | training s to target | best success |");
    println!("|---|---|---|---|---|");
    let mut rows = vec![(
        &tr,
        format!(
            "warm start from {}, input {}, {} worlds{}",
            b.policy.display(),
            meta.config.input.name(),
            b.transfer_envs,
            if b.transfer_set.is_empty() {
                String::new()
            } else {
                format!(", with {}", b.transfer_set.join(" "))
            }
        ),
    )];
    if let Some(sc) = &sc {
        rows.push((
            sc,
            format!(
                "preset {}{}, input {}, {} worlds",
                b.scratch_preset,
                if b.scratch_set.is_empty() {
                    String::new()
                } else {
                    format!(" with {}", b.scratch_set.join(" "))
                },
                scratch_cfg.input.name(),
                scratch_cfg.num_envs
            ),
        ));
    }
    for (r, settings) in rows {
        let best = r.points.iter().map(|p| p.2).fold(0.0f32, f32::max);
        let (u, s) = match r.reached {
            Some((u, s)) => (u.to_string(), format!("{s:.1}")),
            None => {
                let last = r.points.last().copied().unwrap_or((0, 0.0, 0.0));
                (
                    format!("not reached in {} (>= {})", r.budget, last.0),
                    format!(">= {:.1}", last.1),
                )
            }
        };
        println!("| {} | {settings} | {u} | {s} | {best:.3} |", r.name);
    }
    let secs = |r: &Race| {
        r.reached
            .map(|x| x.1)
            .unwrap_or_else(|| r.points.last().map_or(0.0, |p| p.1))
    };
    let Some(sc) = sc else { return Ok(()) };
    let (ts, ss) = (secs(&tr), secs(&sc));
    if ss > 0.0 {
        println!(
            "\ntransfer / from scratch training time: {:.3}{} (target <= 0.25)",
            ts / ss,
            match (tr.reached.is_some(), sc.reached.is_some()) {
                (true, true) => "",
                (true, false) => " (at most: from scratch did not reach the target)",
                (false, _) => " (transfer did not reach the target)",
            }
        );
    }
    Ok(())
}
