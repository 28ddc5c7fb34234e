//! InitInformationStatePhase (Algorithm 1, line 1) in one process: the one entry point that
//! trains a domain's goal-conditioned policy (new, or resumed from its run folder's newest
//! checkpoint) with the one training loop and exports it after a [`EXPORT_EPISODES`]-pair
//! evaluation. `gdgr train --inline` and `gdgr run` (a store and a machine with no policy at
//! all) call it; across processes the learner service drives the same loop.

use std::path::{Path, PathBuf};

use gdgr_core::{EnvConfig, Maze};

use crate::error::Result;
use crate::eval::EvalReport;
use crate::run_dir::has_checkpoint;
use crate::train_loop::{InlineEnvs, Progress, Schedule, train};
use crate::{LearnerConfig, Trainer};

/// Evaluation episodes (random free start-goal pairs) of an exported policy.
pub const EXPORT_EPISODES: usize = 200;

/// How a run starts when its folder holds no checkpoint (settings already validated).
#[derive(Debug, Clone)]
pub struct NewRun {
    pub cfg: LearnerConfig,
    pub maze: Maze,
    pub env: EnvConfig,
    pub seed: u64,
    /// The command line recorded in run.json.
    pub command: String,
}

/// One InitInformationStatePhase.
#[derive(Debug, Clone)]
pub struct InitSpec {
    /// Run folder: checkpoints, curve.csv, curve.svg; resumed when it holds a checkpoint.
    pub run_dir: PathBuf,
    /// The settings of a new run; `None` when the run folder must be resumed.
    pub new_run: Option<NewRun>,
    /// Total gradient updates to reach (a resumed run counts its earlier ones).
    pub until_updates: u64,
    /// Stop at the first evaluation reaching this success rate.
    pub until_success: Option<f32>,
    /// Export the final policy here (weights + policy.json).
    pub export: Option<PathBuf>,
}

/// What the phase produced.
pub struct InitOutcome {
    pub trainer: Trainer,
    /// Whether the run folder's newest checkpoint was resumed.
    pub resumed: bool,
    /// The export's evaluation, when exported.
    pub export_eval: Option<EvalReport>,
}

/// Whether `run_dir` can be resumed (it holds a checkpoint).
pub fn resumable(run_dir: &Path) -> bool {
    has_checkpoint(run_dir)
}

/// InitInformationStatePhase: resumes `spec.run_dir` if it holds a checkpoint, else starts
/// `spec.new_run`; trains with the one loop ([`train`]) on the trainer's own worlds, `observer`
/// seeing every progress report; checkpoints; exports if asked.
pub fn init_information_state(
    spec: &InitSpec,
    observer: &mut dyn FnMut(&Progress),
) -> Result<InitOutcome> {
    let resumed = resumable(&spec.run_dir);
    let mut trainer = match (&spec.new_run, resumed) {
        (_, true) | (None, false) => Trainer::resume(&spec.run_dir)?,
        (Some(n), false) => Trainer::new(n.cfg.clone(), n.maze.clone(), n.env.clone(), n.seed)?
            .with_command(n.command.clone())
            .with_run_dir(&spec.run_dir)?,
    };
    let schedule = Schedule::inline(Some(spec.until_updates), spec.until_success);
    train(&mut trainer, &mut InlineEnvs, &schedule, observer)?;
    let export_eval = match &spec.export {
        Some(dir) => Some(export(&trainer, dir)?),
        None => None,
    };
    Ok(InitOutcome {
        trainer,
        resumed,
        export_eval,
    })
}

/// Exports `trainer`'s policy to `dir` after a [`EXPORT_EPISODES`]-pair evaluation (recorded in
/// its policy.json), returning that evaluation.
pub fn export(trainer: &Trainer, dir: &Path) -> Result<EvalReport> {
    let e = trainer.evaluate_with(EXPORT_EPISODES, trainer.cfg.eval_seed)?;
    trainer.export_policy(dir, Some(e))?;
    Ok(e)
}
