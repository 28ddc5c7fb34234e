//! `gdgr train` and `gdgr policy eval`: InitInformationStatePhase from the command line.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Subcommand};
use gdgr_core::{EnvConfig, GoalMode, Maze};
use gdgr_learn::{
    EXPORT_EPISODES, InitOutcome, InitSpec, LearnerConfig, NewRun, Policy, Progress, Trainer,
    evaluate, init_information_state,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::input;

pub use gdgr_learn::SHIPPED_POLICY_DIR;
/// Gradient updates `gdgr train` reaches by default.
pub const DEFAULT_UPDATES: u64 = 300_000;
/// The learner's configuration file.
pub const LEARNER_CONFIG: &str = gdgr_learn::config::DEFAULT_CONFIG_FILE;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Maze to train on.
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Hyperparameter preset from the config file: `paper` (the paper's values) or `fast`.
    #[arg(long, default_value = "fast")]
    pub preset: String,
    /// Learner configuration (one table per preset; default config/learner.toml if present, else
    /// the same presets built into the binary). A file given here must exist.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Total gradient updates to reach (a resumed run counts its earlier updates).
    #[arg(long, default_value_t = DEFAULT_UPDATES)]
    pub updates: u64,
    /// Stop at the first evaluation with at least this success rate (0 = run all updates).
    #[arg(long, default_value_t = 0.0)]
    pub until_success: f32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run folder: checkpoints, curve.csv, curve.svg. Resumes from its newest checkpoint if any.
    #[arg(long, default_value = "runs/four_rooms")]
    pub out: PathBuf,
    /// Goal-directed training on one fixed goal "x,y" (world metres) instead of random goals.
    #[arg(long)]
    pub goal: Option<String>,
    /// Override a config field, TOML syntax (repeatable), e.g. --set gamma=0.995.
    #[arg(long = "set")]
    pub sets: Vec<String>,
    /// Export the final policy (weights + metadata) to this folder, after a 200-pair evaluation.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Train in this one process (the library's own collection loop) instead of running the
    /// learner and simulator services under gdgr-supervisor.
    #[arg(long)]
    pub inline: bool,
    /// Without --inline: rollout worker processes (`gdgr-simulator`) feeding the learner (1 to
    /// 15).
    #[arg(long, default_value_t = 1)]
    pub simulators: u32,
    /// Without --inline: env steps per second each simulator may produce at most (0: no limit).
    #[arg(long, default_value_t = 4000)]
    pub sim_steps_per_sec: u64,
}

#[derive(Subcommand, Debug)]
pub enum PolicyCommand {
    /// Evaluate a policy: deterministic actions, random free starts to random free goals.
    Eval(PolicyEvalArgs),
}

#[derive(Args, Debug)]
pub struct PolicyEvalArgs {
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Policy folder (weights + policy.json); the shipped policy by default.
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Print one JSON object (with at least `success_rate`) instead of text.
    #[arg(long)]
    pub json: bool,
}

impl TrainArgs {
    /// The learner configuration file: `--config`, else [`LEARNER_CONFIG`] (the built-in presets
    /// when that does not exist).
    pub fn config_file(&self) -> PathBuf {
        self.config
            .clone()
            .unwrap_or_else(|| PathBuf::from(LEARNER_CONFIG))
    }

    /// Refuses a `--config` that cannot be read (the OS error says why): it is never replaced by
    /// the built-in presets.
    fn check_config(&self) -> anyhow::Result<()> {
        if let Some(p) = &self.config {
            gdgr_core::toml_file::read(p).map_err(|e| input(format!("--config: {e}")))?;
        }
        Ok(())
    }
}

pub fn train(a: &TrainArgs) -> anyhow::Result<()> {
    a.check_config()?;
    if !a.inline {
        return train_with_services(a);
    }
    if !(0.0..=1.0).contains(&a.until_success) {
        return Err(input("--until-success must be in [0, 1]"));
    }
    let new_run = if gdgr_learn::init::resumable(&a.out) {
        eprintln!("resuming {} from its newest checkpoint", a.out.display());
        None
    } else {
        let (cfg, maze, env) = training_setup(a)?;
        Some(NewRun {
            cfg,
            maze,
            env,
            seed: a.seed,
            command: std::env::args().collect::<Vec<_>>().join(" "),
        })
    };
    let spec = InitSpec {
        run_dir: a.out.clone(),
        new_run,
        until_updates: a.updates,
        until_success: (a.until_success > 0.0).then_some(a.until_success),
        export: a.export.clone(),
    };
    let outcome = init_with_bar(&spec)?;
    summary(a, &outcome, "")
}

/// [`init_information_state`] with a progress bar showing updates/s and the latest evaluation.
pub fn init_with_bar(spec: &InitSpec) -> anyhow::Result<InitOutcome> {
    let bar = ProgressBar::new(spec.until_updates);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} updates {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.enable_steady_tick(Duration::from_millis(500));
    let outcome = init_information_state(spec, &mut |p: &Progress| {
        bar.set_position(p.updates);
        let eval = p
            .eval
            .map(|e| format!(", eval success {:.2}", e.success_rate))
            .unwrap_or_default();
        bar.set_message(format!(
            "{:.0} u/s, train success {:.2}{eval}",
            p.updates_per_sec, p.train_success_rate
        ));
    })
    .with_context(|| format!("training in {}", spec.run_dir.display()))?;
    bar.finish();
    Ok(outcome)
}

/// The settings of a new run from the command line (bad ones are bad input).
fn training_setup(a: &TrainArgs) -> anyhow::Result<(LearnerConfig, Maze, EnvConfig)> {
    gdgr_learn::distributed::training_setup(
        &a.config_file(),
        &a.preset,
        &a.sets,
        &a.map,
        a.goal.as_deref(),
    )
    .map_err(input)
}

/// What a finished `gdgr train` prints (`how`: the processes, after "summed over resumes"),
/// with the evaluation of the `--export`ed policy if any.
fn summary(a: &TrainArgs, outcome: &InitOutcome, how: &str) -> anyhow::Result<()> {
    let trainer = &outcome.trainer;
    println!(
        "trained {} updates in {:.1} s (summed over resumes{how}); run folder {}",
        trainer.updates(),
        trainer.wall_secs(),
        a.out.display()
    );
    if let Some(e) = trainer.latest_eval() {
        println!(
            "latest evaluation: success {:.3}, mean return {:.1}, mean steps {:.1}",
            e.success_rate, e.mean_return, e.mean_steps
        );
    }
    if let (Some(dir), Some(e)) = (&a.export, outcome.export_eval) {
        println!(
            "exported to {} ({EXPORT_EPISODES}-pair evaluation: success {:.3})",
            dir.display(),
            e.success_rate
        );
    }
    Ok(())
}

/// `gdgr train` without `--inline`: the learner and simulator processes under
/// `gdgr-supervisor` ([`crate::train_deployment`]), then the same summary and export as the
/// inline run (from the learner's final checkpoint).
fn train_with_services(a: &TrainArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&a.until_success) {
        return Err(input("--until-success must be in [0, 1]"));
    }
    if !has_checkpoint(&a.out) {
        // bad settings are bad input (exit 2), found here rather than in the learner process
        training_setup(a)?;
    }
    crate::train_deployment::train_supervised(a)?;
    let trainer =
        Trainer::resume(&a.out).with_context(|| format!("reading {}", a.out.display()))?;
    let how = format!(
        "; learner + {} simulator process(es) under gdgr-supervisor, logs in {}",
        a.simulators,
        a.out.join(crate::train_deployment::LOG_DIR).display()
    );
    let export_eval = match &a.export {
        Some(dir) => Some(gdgr_learn::init::export(&trainer, dir)?),
        None => None,
    };
    let outcome = InitOutcome {
        trainer,
        resumed: false,
        export_eval,
    };
    summary(a, &outcome, &how)
}

/// Whether `run_dir` holds a checkpoint to resume from.
pub fn has_checkpoint(run_dir: &Path) -> bool {
    gdgr_learn::run_dir::has_checkpoint(run_dir)
}

pub fn policy(cmd: PolicyCommand) -> anyhow::Result<()> {
    match cmd {
        PolicyCommand::Eval(a) => eval(&a),
    }
}

fn eval(a: &PolicyEvalArgs) -> anyhow::Result<()> {
    if a.episodes == 0 {
        return Err(input("--episodes must be at least 1"));
    }
    let maze = Maze::load(&a.map).map_err(input)?;
    let (policy, meta) = Policy::load(&a.policy)
        .map_err(|e| input(format!("loading the policy in {}: {e}", a.policy.display())))?;
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..meta.env.clone()
    };
    meta.check_matches(&maze, &env).map_err(input)?;
    let t = std::time::Instant::now();
    let r = evaluate(&policy, &maze, &env, a.episodes, a.seed)?;
    let secs = t.elapsed().as_secs_f64();
    if a.json {
        let v = serde_json::json!({
            "map": maze.name(),
            "policy": a.policy.display().to_string(),
            "episodes": r.episodes,
            "seed": a.seed,
            "success_rate": r.success_rate,
            "mean_steps": r.mean_steps,
            "mean_steps_to_goal": r.mean_steps_to_goal,
            "mean_return": r.mean_return,
            "wall_secs": secs,
        });
        println!("{v}");
    } else {
        println!(
            "policy {} on {} ({} episodes, seed {})",
            a.policy.display(),
            maze.name(),
            r.episodes,
            a.seed
        );
        println!("  success rate        {:.3}", r.success_rate);
        println!("  mean steps          {:.1}", r.mean_steps);
        match r.mean_steps_to_goal {
            Some(s) => println!("  mean steps to goal  {s:.1}"),
            None => println!("  mean steps to goal  - (no success)"),
        }
        println!("  mean return         {:.1}", r.mean_return);
        println!("  wall time           {secs:.2} s");
    }
    Ok(())
}
