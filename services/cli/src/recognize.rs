//! `gdgr recognize`: RecognitionInferencePhase offline over an observation file, one update per
//! observation, exactly as the live recognizer runs it; with `--state` it uses the observer model
//! the store holds for `--agent`, and with `--learn` the trace then goes into the store as a
//! demonstration (UpdateInformationStatePhase for observed agents).

use std::path::PathBuf;

use clap::{ArgGroup, Args, ValueEnum};
use gdgr_core::trajectory::Implausible;
use gdgr_core::{EnvConfig, Goal, GoalMode, Maze, toml_file};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::model::MazeOnly;
use gdgr_recognize::observer::ObserverState;
use gdgr_recognize::{
    ExpertModel, ExpertModelConfig, GoalModel, Recognizer, RecognizerConfig, Scorer,
    read_observations_csv,
};

use crate::exit::input;
use crate::goals::{Check, GoalArgs};
use crate::train::SHIPPED_POLICY_DIR;

#[derive(Args, Debug)]
#[command(group(ArgGroup::new("goal_list").args(["goals", "goal_cells"]).required(true)))]
pub struct RecognizeArgs {
    // the maze the observations were recorded in, and the candidate goals
    #[command(flatten)]
    pub task: GoalArgs,
    /// CSV with a header: `t` (optional step index; gaps allowed), `x,y,vx,vy` (state), `ax,ay`
    /// (action, optional), world metres in the Gymnasium-Robotics PointMaze frame. The last row
    /// ends the episode (as `gdgr feed` marks it): a goal within reach of it is where the agent
    /// arrived. Rows outside the map, inside a wall, faster than the ball can move or refused by
    /// the model are skipped with a warning and counted; a file with fewer than 2 usable rows, or
    /// with more than `max_skipped_fraction` (config, default 0.5) of its rows skipped, is
    /// refused (exit 2).
    #[arg(long)]
    pub observations: PathBuf,
    /// Which goal-conditioned model scores the candidates' actions (`auto`: the GC policy when it
    /// was trained on `--map`, else none: heading and end-of-trace evidence only).
    #[arg(long, value_enum, default_value_t = ModelKind::Auto)]
    pub model: ModelKind,
    /// How evidence is combined: `marginal` (default) is calibrated for agents that are not our
    /// policy (geodesic heading with the agent's rationality integrated out, action evidence
    /// averaged over models and temperatures with a "none of them" hypothesis, soft end of
    /// trace); `loglik` is the action log-likelihood of the model as if the agent were it.
    #[arg(long, value_enum, default_value_t = ScorerArg::Marginal)]
    pub scorer: ScorerArg,
    /// Information-state store (created empty if DIR does not exist): recognition also uses what
    /// it learned of `--agent`: its fitted model and rationality (each only while it has predicted
    /// that agent's goals better than without it) and how often it detours.
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
    /// After recognizing, learn from the trace: if it ended within 0.6 m of a candidate goal it
    /// is a demonstration of that goal (no label needed); it is stored for `--agent`, the agent's
    /// learned parts are first weighed on it, and its model is updated before the command exits.
    /// Needs `--state`.
    #[arg(long, requires = "state")]
    pub learn: bool,
    /// The observed agent whose demonstrations and model are used (1-64 letters, digits, '-',
    /// '_', '.'): one store serves several observed agents.
    #[arg(long, default_value = gdgr_adapt::observers::DEFAULT_AGENT)]
    pub agent: String,
    /// Policy folder for `--model policy` and `auto` (the shipped policy by default; run from a
    /// folder without it, the copy compiled into this binary).
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// Action noise the expert model assumes, for `--model expert` (a standard deviation in
    /// action units, >= 0).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    pub expert_noise: f32,
    /// `[recognize]` settings file (default config/recognize.toml if present, else the same
    /// defaults built in): `max_skipped_fraction`.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print one JSON object: goal_index (0-based, in the order given), posterior, ranking, ...
    #[arg(long)]
    pub json: bool,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScorerArg {
    Marginal,
    Loglik,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// The GC policy when it was trained on the map, else none.
    Auto,
    /// No action model: where the agent went (geodesic heading) and where it stopped.
    None,
    /// The goal-conditioned SAC policy conditioned on each candidate goal.
    Policy,
    /// The expert controller (path planner + PD) with Gaussian noise: the true model of expert traces.
    Expert,
}

/// The policy in `dir`, or the shipped one compiled into this binary when `dir` is the default
/// folder and the working directory does not hold it (said in the log).
fn load_policy(dir: &std::path::Path) -> gdgr_learn::Result<(Policy, gdgr_learn::PolicyMeta)> {
    let (policy, meta, source) = gdgr_learn::load_policy(dir)?;
    if source == gdgr_learn::PolicySource::Compiled {
        tracing::info!(
            policy = %dir.display(),
            "no such folder here: using the shipped policy compiled into this binary"
        );
    }
    Ok((policy, meta))
}

/// Builds the chosen model for `goals` in `maze`.
pub fn build_model(
    kind: ModelKind,
    maze: &Maze,
    goals: &[Goal],
    policy_dir: &std::path::Path,
    noise: f32,
) -> anyhow::Result<Box<dyn GoalModel>> {
    Ok(match kind {
        ModelKind::None => Box::new(MazeOnly(maze.clone())),
        ModelKind::Auto => match load_policy(policy_dir) {
            Ok((policy, meta)) => {
                let env = EnvConfig {
                    goal: GoalMode::Random,
                    ..meta.env.clone()
                };
                if meta.check_matches(maze, &env).is_ok() {
                    Box::new(PolicyGoalModel::new(policy, &meta, maze.clone()))
                } else {
                    tracing::info!(map = maze.name(), policy = %policy_dir.display(), "the policy was trained on another map: heading evidence only");
                    Box::new(MazeOnly(maze.clone()))
                }
            }
            Err(e) => {
                tracing::warn!(policy = %policy_dir.display(), error = %e, "no policy: heading evidence only");
                Box::new(MazeOnly(maze.clone()))
            }
        },
        ModelKind::Policy => {
            let (policy, meta) = load_policy(policy_dir).map_err(|e| {
                input(format!(
                    "loading the policy in {}: {e}",
                    policy_dir.display()
                ))
            })?;
            let env = EnvConfig {
                goal: GoalMode::Random,
                ..meta.env.clone()
            };
            meta.check_matches(maze, &env).map_err(input)?;
            Box::new(PolicyGoalModel::new(policy, &meta, maze.clone()))
        }
        ModelKind::Expert => {
            let cfg = ExpertModelConfig {
                noise_std: noise,
                ..ExpertModelConfig::default()
            };
            Box::new(ExpertModel::new(maze, goals, cfg).map_err(input)?)
        }
    })
}

/// Fewest usable rows a trace file must hold: one row shows where the agent is, not where it is
/// heading, and the answer would be the prior dressed as a recognition.
pub const MIN_USABLE_ROWS: usize = 2;

/// The documented settings file, embedded: its values are the defaults.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../../../config/recognize.toml");
/// Where `gdgr recognize` looks for its settings when `--config` is not given.
pub const CONFIG_FILE: &str = "config/recognize.toml";

/// The `[recognize]` settings (`config/recognize.toml`, every field documented there).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecognizeSettings {
    /// Most of a file's rows that may be skipped before the answer is refused, in [0, 1].
    pub max_skipped_fraction: f64,
}

impl Default for RecognizeSettings {
    fn default() -> Self {
        Self {
            max_skipped_fraction: 0.5,
        }
    }
}

impl RecognizeSettings {
    /// The `[recognize]` table of a TOML text (absent: the defaults); errors name `origin`, the
    /// line and column, the key, the value and the allowed range.
    pub fn from_toml(text: &str, origin: &str) -> anyhow::Result<Self> {
        let s: Self = toml_file::parse_table(text, origin, "recognize")
            .map_err(input)?
            .unwrap_or_default();
        toml_file::ensure(
            (0.0..=1.0).contains(&s.max_skipped_fraction),
            "max_skipped_fraction",
            s.max_skipped_fraction,
            "in [0, 1]",
        )
        .map_err(|e| input(e.in_text(text, origin, &["recognize"])))?;
        Ok(s)
    }

    /// `--config FILE` (which must be readable), else [`CONFIG_FILE`] if present, else the
    /// embedded defaults.
    pub fn load(flag: Option<&std::path::Path>) -> anyhow::Result<Self> {
        let path = flag.map(std::path::Path::to_path_buf).or_else(|| {
            let d = PathBuf::from(CONFIG_FILE);
            d.exists().then_some(d)
        });
        match path {
            None => Self::from_toml(DEFAULT_CONFIG_TOML, "embedded config/recognize.toml"),
            Some(p) => {
                let text = toml_file::read(&p).map_err(|e| input(format!("--config: {e}")))?;
                Self::from_toml(&text, &p.display().to_string())
            }
        }
    }
}

/// The rows of a file that were not scored, by reason.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Skipped {
    /// The position inside a wall cell.
    pub in_wall: usize,
    /// A velocity component beyond `gdgr_core::consts::MAX_PLAUSIBLE_VELOCITY`.
    pub too_fast: usize,
    /// Refused by the recognizer (outside the map, not finite, an action out of range) or the
    /// model.
    pub refused: usize,
}

impl Skipped {
    pub fn total(&self) -> usize {
        self.in_wall + self.too_fast + self.refused
    }
}

impl std::fmt::Display for Skipped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} skipped: {} inside a wall, {} too fast, {} refused by the recognizer",
            self.total(),
            self.in_wall,
            self.too_fast,
            self.refused
        )
    }
}

/// Refuses a trace with fewer than [`MIN_USABLE_ROWS`] usable rows, or with more than
/// `max_skipped_fraction` of its rows skipped (out of the map, inside a wall, too fast, refused
/// by the model): an answer from what is left would describe another trace. Names the first
/// skipped row's reason. Nothing is learned from a refused trace (the check runs before
/// `--learn`).
fn check_usable(
    file: &std::path::Path,
    used: usize,
    skipped: Skipped,
    first_skip: Option<String>,
    settings: &RecognizeSettings,
) -> anyhow::Result<()> {
    let why = first_skip
        .map(|e| format!("; first skipped: {e}"))
        .unwrap_or_default();
    if used < MIN_USABLE_ROWS {
        return Err(input(format!(
            "{}: {used} usable observation{} ({skipped}{why}); recognition needs at least \
             {MIN_USABLE_ROWS} rows",
            file.display(),
            if used == 1 { "" } else { "s" },
        )));
    }
    let rows = skipped.total() + used;
    let fraction = skipped.total() as f64 / rows as f64;
    if fraction > settings.max_skipped_fraction {
        return Err(input(format!(
            "{}: {} of {rows} rows skipped ({skipped}{why}), more than max_skipped_fraction = {} \
             of the file; fix the file or the --map it was recorded on",
            file.display(),
            skipped.total(),
            settings.max_skipped_fraction,
        )));
    }
    Ok(())
}

pub fn recognize(a: &RecognizeArgs) -> anyhow::Result<()> {
    let maze = a.task.maze()?;
    let goals = a.task.resolve(&maze, Check::Recognition)?;
    if !(a.expert_noise.is_finite() && a.expert_noise >= 0.0) {
        return Err(input(format!(
            "--expert-noise {}: must be a finite standard deviation >= 0",
            a.expert_noise
        )));
    }
    let settings = RecognizeSettings::load(a.config.as_deref())?;
    let obs = read_observations_csv(&a.observations).map_err(input)?;
    let model = build_model(a.model, &maze, &goals, &a.policy, a.expert_noise)?;
    let mut config = match (a.scorer, a.model) {
        (ScorerArg::Marginal, _) => RecognizerConfig::for_observed_agents(),
        (ScorerArg::Loglik, ModelKind::Expert) => RecognizerConfig::default(),
        (ScorerArg::Loglik, _) => RecognizerConfig::for_learned_policy(),
    };
    // The store, when given: the observer model of the agent.
    let store = match &a.state {
        Some(dir) => {
            gdgr_store::check_agent_name(&a.agent).map_err(|e| input(format!("--agent: {e}")))?;
            Some(gdgr_store::Store::open(dir).map_err(|e| {
                anyhow::anyhow!("opening the information state {}: {e}", dir.display())
            })?)
        }
        None => None,
    };
    let observer_state = match &store {
        Some(s) => gdgr_adapt::observers::load_observer(s, &a.agent)
            .map_err(|e| anyhow::anyhow!("reading observed agent {:?}: {e}", a.agent))?,
        None => ObserverState::default(),
    };
    let mut observer = None;
    let (models, weights) = if config.scorer == Scorer::Marginal {
        observer_state.models(&maze, &goals, model.as_ref(), &mut observer)
    } else {
        (vec![model.as_ref()], None)
    };
    let base = config.clone();
    observer_state.configure(&mut config, weights.clone());
    let mut rec = Recognizer::for_maze(&maze, &goals, config).map_err(input)?;
    let t = std::time::Instant::now();
    let mut skipped = Skipped::default();
    let mut first_skip = None;
    let mut last_taken = false;
    let mut taken = Vec::with_capacity(obs.len());
    for (row, o) in obs.iter().copied().enumerate() {
        if let Some(why) = gdgr_core::trajectory::implausible_state(&maze, o.state) {
            tracing::warn!(row = row + 1, reason = %why, "observation skipped");
            match why {
                Implausible::InWall { .. } => skipped.in_wall += 1,
                Implausible::TooFast { .. } => skipped.too_fast += 1,
            }
            first_skip.get_or_insert(format!("row {}: {why}", row + 1));
            last_taken = false;
            continue;
        }
        last_taken = match rec.recognition_inference(&models, o) {
            Ok(_) => {
                taken.push(o);
                true
            }
            Err(e) => {
                tracing::warn!(row = row + 1, error = %e, "observation skipped");
                skipped.refused += 1;
                first_skip.get_or_insert(format!("row {}: {e}", row + 1));
                false
            }
        };
    }
    // The file's last row ends the episode, as `gdgr feed` marks it END_OF_TRACE.
    if last_taken {
        rec.end_of_trace();
    }
    let micros = t.elapsed().as_secs_f64() * 1e6 / obs.len().max(1) as f64;
    check_usable(
        &a.observations,
        rec.n_observations(),
        skipped,
        first_skip,
        &settings,
    )?;
    let model_posterior = rec.model_posterior();
    let learned = match (&store, a.learn) {
        (Some(s), true) => Some(
            gdgr_adapt::observers::learn_trace(
                s,
                &a.agent,
                &maze,
                &goals,
                &taken,
                model_posterior.as_deref(),
                None,
                (base.scorer == Scorer::Marginal).then_some((model.as_ref(), &base)),
            )
            .map_err(|e| anyhow::anyhow!("learning from the trace of agent {:?}: {e}", a.agent))?,
        ),
        _ => None,
    };
    let observer_weight = weights
        .as_ref()
        .filter(|w| w.len() > 1)
        .map(|w| w[1] / w.iter().sum::<f64>());
    if a.json {
        let v = serde_json::json!({
            "goal_index": rec.argmax(),
            "goal": goals[rec.argmax()].0,
            "posterior": rec.posterior(),
            "ranking": rec.ranking(),
            "entropy": rec.entropy(),
            "observations": rec.n_observations(),
            "skipped": skipped.total(),
            "skipped_by_reason": skipped,
            "model": model.name(),
            "scorer": rec.config().scorer.name(),
            "agent": a.agent,
            "observer": {
                "demonstrations": observer_state.demos,
                "fitted": observer_state.stats.fit().is_some(),
                "used": observer.is_some(),
                "prior_weight": observer_weight,
                "heading_prior_used": observer_state.heading_open()
                    && observer_state.heading_prior(&base.marginal).is_some(),
                "detour_prior": observer_state.subgoal_prior(base.marginal.subgoal_prior),
                "arrival_prior": observer_state.arrival_prior(base.marginal.end_arrival_prior),
                "calibration": observer_state.tempering().map(|t| serde_json::json!({
                    "temperature": t.mean_temperature(),
                    "floor": t.mean_floor(),
                })),
            },
            "model_posterior": model_posterior,
            "learned": learned,
            "micros_per_observation": micros,
        });
        println!("{v}");
    } else {
        println!(
            "{} observations ({skipped}), model {}, scorer {}, {micros:.0} us per observation",
            rec.n_observations(),
            model.name(),
            rec.config().scorer.name()
        );
        if store.is_some() {
            println!(
                "observed agent {:?}: {} demonstrations, {}",
                a.agent,
                observer_state.demos,
                match (observer_weight, observer_state.stats.fit().is_some()) {
                    (Some(w), _) => format!("its fitted model used with prior weight {w:.2}"),
                    (None, true) => "its fitted model not used (it has predicted this agent's goals worse than without it)".into(),
                    (None, false) => "no fitted model yet".into(),
                }
            );
            if let Some(t) = observer_state.tempering() {
                println!(
                    "posterior calibrated for this agent: mean temperature {:.2}, floor {:.3}",
                    t.mean_temperature(),
                    t.mean_floor()
                );
            }
        }
        println!(
            "{:>4}  {:>16}  {:>9}  {:>4}",
            "goal", "position", "posterior", "rank"
        );
        for (rank, &i) in rec.ranking().iter().enumerate() {
            println!(
                "{i:>4}  {:>16}  {:>9.4}  {:>4}",
                goals[i].to_string(),
                rec.posterior()[i],
                rank + 1
            );
        }
        println!("recognized goal: {} {}", rec.argmax(), goals[rec.argmax()]);
        if let Some(l) = &learned {
            match l.demonstrated_goal {
                Some(g) => println!(
                    "learned: a demonstration of goal {g} {} (ended {:.2} m from it); agent {:?} now has {} demonstrations ({:.1} ms)",
                    goals[g],
                    l.end_distance.unwrap_or(f32::NAN),
                    l.agent,
                    l.demonstrations,
                    l.seconds * 1e3
                ),
                None => println!(
                    "learned nothing: the trace did not end within {} m of a candidate goal (cut short)",
                    gdgr_recognize::observer::DEMO_REACH
                ),
            }
        }
    }
    Ok(())
}
