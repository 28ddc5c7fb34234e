//! The one training loop's schedule: evaluations and checkpoints on their update boundaries, the
//! stops (update target, `until_success`), the run folder's curve, and a source of experience
//! collected elsewhere (as the learner service feeds it) driving the same loop.
//! Run: cargo test --release -p gdgr-learn --test train_loop

use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::distributed::{EpisodeAssembler, Rollout, RolloutConfig};
use gdgr_learn::run_dir::{checkpoints, read_curve};
use gdgr_learn::{
    Evaluation, Event, Experience, Finish, InlineEnvs, LearnError, LearnerConfig, Schedule,
    Trainer, train,
};

fn cfg() -> LearnerConfig {
    LearnerConfig {
        learning_starts: 200,
        batch_size: 32,
        actor_hidden: vec![16, 16],
        critic_hidden: vec![16, 16],
        num_envs: 4,
        train_episode_steps: 50,
        eval_every: 20,
        eval_episodes: 4,
        checkpoint_every: 30,
        ..LearnerConfig::fast()
    }
}

fn tmp(prefix: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(prefix).tempdir().unwrap()
}

#[test]
fn evaluations_and_checkpoints_fall_on_their_boundaries_and_the_run_stops_at_its_target() {
    let dir = tmp("gdgr_learn_loop_");
    let run = dir.path().join("run");
    let maze = Maze::builtin("empty").unwrap();
    let mut t = Trainer::new(cfg(), maze, EnvConfig::default(), 3)
        .unwrap()
        .with_run_dir(&run)
        .unwrap();
    let mut events = Vec::new();
    let finish = train(
        &mut t,
        &mut InlineEnvs,
        &Schedule::inline(Some(70), None),
        &mut |p| events.push((p.event, p.updates)),
    )
    .unwrap();
    assert_eq!(finish, Finish::Updates);
    assert_eq!(t.updates(), 70);
    let at = |e: Event| -> Vec<u64> {
        events
            .iter()
            .filter(|(k, _)| *k == e)
            .map(|(_, u)| *u)
            .collect()
    };
    assert_eq!(at(Event::Evaluated), [20, 40, 60]);
    assert_eq!(at(Event::Checkpointed), [30, 60]);
    let curve: Vec<u64> = t.curve().iter().map(|c| c.updates).collect();
    assert_eq!(curve, [20, 40, 60]);
    // the final checkpoint at 70; the oldest (30) pruned
    let kept: Vec<String> = checkpoints(&run)
        .unwrap()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(kept, ["u0000000060", "u0000000070"]);
    // curve.csv: the header its readers expect, and the trainer's curve read back
    let text = std::fs::read_to_string(run.join("curve.csv")).unwrap();
    assert_eq!(
        text.lines().next().unwrap(),
        "updates,env_steps,wall_secs,success_rate,mean_return,mean_steps,mean_steps_to_goal"
    );
    assert_eq!(read_curve(&run.join("curve.csv")).unwrap(), t.curve());
    assert!(run.join("curve.svg").is_file());
    // a resumed run goes on from the final checkpoint with the same curve
    let r = Trainer::resume(&run).unwrap();
    assert_eq!((r.updates(), r.curve()), (70, t.curve()));
}

#[test]
fn until_success_stops_at_the_first_evaluation_reaching_it() {
    let maze = Maze::builtin("empty").unwrap();
    let mut t = Trainer::new(cfg(), maze, EnvConfig::default(), 4).unwrap();
    // every evaluation reaches a success rate of at least 0
    let schedule = Schedule::inline(Some(1_000), Some(0.0));
    let finish = train(&mut t, &mut InlineEnvs, &schedule, &mut |_| {}).unwrap();
    assert_eq!(finish, Finish::Success);
    assert_eq!(t.updates(), 20);
    assert_eq!(t.curve().len(), 1);
}

#[test]
fn a_malformed_curve_row_is_an_error_naming_file_and_line() {
    let dir = tmp("gdgr_learn_curve_");
    let path = dir.path().join("curve.csv");
    std::fs::write(
        &path,
        "updates,env_steps,wall_secs,success_rate,mean_return,mean_steps,mean_steps_to_goal\n\
         5000,89984,41.1,0.61,-453.69,454.3,105.4\n\
         10000,169984,85.4,lots,-463.43,464.0,\n",
    )
    .unwrap();
    let e = read_curve(&path).unwrap_err().to_string();
    assert!(e.contains("curve.csv") && e.contains("line 3"), "{e}");
}

/// Episodes from a rollout worker (as the learner service receives them from simulators), a
/// fixed update allowance per round, and a sync point every 7 updates.
struct Elsewhere {
    rollout: Rollout,
    assembler: EpisodeAssembler,
    synced_at: Vec<u64>,
}

impl Experience for Elsewhere {
    type Error = LearnError;

    fn collect(&mut self, trainer: &mut Trainer) -> Result<bool, LearnError> {
        let mut steps = Vec::new();
        self.rollout.next_chunk(40, &mut steps)?;
        for ep in self.assembler.add_chunk(0, &steps) {
            trainer.ingest_episode(&ep.transitions, ep.success)?;
        }
        Ok(true)
    }

    fn updates_allowed(&mut self, _trainer: &Trainer) -> u64 {
        5
    }

    fn sync_every(&self) -> u64 {
        7
    }

    fn after_updates(&mut self, trainer: &Trainer) -> Result<(), LearnError> {
        self.synced_at.push(trainer.updates());
        Ok(())
    }
}

#[test]
fn experience_collected_elsewhere_drives_the_same_loop_with_evaluations_on_a_thread() {
    let maze = Maze::builtin("empty").unwrap();
    let cfg = LearnerConfig {
        checkpoint_every: 0,
        ..cfg()
    };
    let mut t = Trainer::new(cfg.clone(), maze.clone(), EnvConfig::default(), 5).unwrap();
    let rollout = Rollout::new(
        &maze,
        t.train_env_cfg.clone(),
        t.sac.encoder.clone(),
        RolloutConfig {
            num_envs: 4,
            actor_hidden: cfg.actor_hidden.clone(),
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
            seed: 9,
            episode_base: 0,
        },
    )
    .unwrap();
    let mut source = Elsewhere {
        rollout,
        assembler: EpisodeAssembler::new(cfg.buffer_size, 1000),
        synced_at: Vec::new(),
    };
    let schedule = Schedule {
        until_updates: Some(50),
        until_success: None,
        evaluation: Evaluation::OnThread,
    };
    let finish = train(&mut t, &mut source, &schedule, &mut |_| {}).unwrap();
    assert_eq!(finish, Finish::Updates);
    assert_eq!(t.updates(), 50);
    assert!(t.env_steps >= cfg.learning_starts, "{}", t.env_steps);
    // every sync boundary was hit exactly
    for k in (7..=50).step_by(7) {
        assert!(
            source.synced_at.contains(&k),
            "no sync at {k}: {:?}",
            source.synced_at
        );
    }
    // the evaluations ran on their boundaries, and the loop waited for the last one
    let curve: Vec<u64> = t.curve().iter().map(|c| c.updates).collect();
    assert!(curve.first() == Some(&20), "{curve:?}");
    assert!(curve.iter().all(|u| [20, 40].contains(u)), "{curve:?}");
}

/// InitInformationStatePhase's one entry point: a new run trains to its target, checkpoints and
/// exports a policy that loads with its evaluation; the same call on the same folder resumes it
/// (the settings of a new run are then not used) and goes on to the next target.
#[test]
fn init_information_state_trains_exports_and_resumes() {
    use gdgr_learn::{EXPORT_EPISODES, InitSpec, NewRun, Policy, init_information_state};
    let dir = tmp("gdgr_learn_init_");
    let run = dir.path().join("run");
    let export = dir.path().join("export");
    let maze = Maze::builtin("empty").unwrap();
    let mut spec = InitSpec {
        run_dir: run.clone(),
        new_run: Some(NewRun {
            cfg: cfg(),
            maze: maze.clone(),
            env: EnvConfig::default(),
            seed: 5,
            command: "test".into(),
        }),
        until_updates: 40,
        until_success: None,
        export: Some(export.clone()),
    };
    let first = init_information_state(&spec, &mut |_| {}).unwrap();
    assert!(!first.resumed);
    assert_eq!(first.trainer.updates(), 40);
    let e = first.export_eval.expect("exported");
    assert_eq!(e.episodes, EXPORT_EPISODES);
    let (_, meta) = Policy::load(&export).unwrap();
    assert_eq!(meta.evaluation.map(|m| m.episodes), Some(EXPORT_EPISODES));
    assert_eq!(meta.updates, 40);
    assert_eq!(
        checkpoints(&run).unwrap().len(),
        2,
        "the one at checkpoint_every (30) and the final one (40)"
    );

    spec.until_updates = 60;
    spec.export = None;
    spec.new_run.as_mut().unwrap().seed = 99;
    let second = init_information_state(&spec, &mut |_| {}).unwrap();
    assert!(second.resumed);
    assert_eq!(second.trainer.updates(), 60);
    assert!(second.export_eval.is_none());
    assert_eq!(
        second.trainer.seed, 5,
        "a resumed run keeps its own settings"
    );
}
