//! `gdgr figure3`: the paper's Figure 3 (the experiment is `gdgr_experiments::figure3`).

use std::path::{Path, PathBuf};

use clap::Args;
use gdgr_experiments::figure3::{self, Figure3Spec};
use gdgr_learn::LearnerConfig;

use crate::exit::input;
use crate::train::LEARNER_CONFIG;

#[derive(Args, Debug)]
pub struct Figure3Args {
    /// Run folder of the goal-conditioned training whose curve.csv is drawn (the shipped policy's).
    #[arg(long, default_value = "runs/four_rooms_fast")]
    pub gc_run: PathBuf,
    /// Gradient updates per goal-directed seed (the budget that fits this machine; the paper ran
    /// 2M). Runs resume from their checkpoints, so a larger budget continues earlier ones.
    #[arg(long, default_value_t = 40_000)]
    pub updates: u64,
    /// Seeds of the goal-directed runs, trained side by side (one thread each).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub seeds: Vec<u64>,
    /// Hyperparameter preset for the goal-directed runs (the same as the GC run's by default).
    #[arg(long, default_value = "fast")]
    pub preset: String,
    /// Output folder: goal-directed run folders, figure3.svg and figure3.csv.
    #[arg(long, default_value = "runs/figure3")]
    pub out: PathBuf,
}

pub fn figure3(a: &Figure3Args) -> anyhow::Result<()> {
    if a.seeds.is_empty() || a.updates == 0 {
        return Err(input(
            "--seeds needs at least one seed and --updates at least 1",
        ));
    }
    let gc_curve = gdgr_learn::run_dir::read_curve(&a.gc_run.join("curve.csv")).map_err(input)?;
    let cfg = if Path::new(LEARNER_CONFIG).is_file() {
        LearnerConfig::load(LEARNER_CONFIG, &a.preset).map_err(input)?
    } else {
        LearnerConfig::preset(&a.preset).map_err(input)?
    };
    let report = figure3::run(&Figure3Spec {
        gc_curve,
        cfg,
        updates: a.updates,
        seeds: a.seeds.clone(),
        out: a.out.clone(),
    })?;
    println!("{}", report.summary());
    Ok(())
}
