//! One live recognition task: its recognizer, its model and what it counted. No IPC here: the
//! service loop hands it wire observations and sends what it returns.

use std::time::{Duration, Instant};

use gdgr_core::trajectory::{Implausible, implausible_state};
use gdgr_core::{Goal, Maze, Settling};
use gdgr_msg::{
    DemoRequest, DemoRow, FeedObservation as WireObservation, MAX_DEMO_ROWS, OutcomeCounts,
    OutcomeTimings, Posterior, RecognitionTask, TaskOutcome, TaskRejection, ValidationError,
};
use gdgr_recognize::model::GoalModel;
use gdgr_recognize::observer::{OBSERVER_MODEL, ObserverModel};
use gdgr_recognize::{Observation, RecognizeError, Recognizer, RecognizerConfig};

use crate::models::{Models, ModelsError, TaskModel};

/// Why a task was refused.
#[derive(Debug, thiserror::Error)]
pub enum TaskRefusal {
    #[error(
        "task {task}: domain {got:016x} has no policy here (the primary domain is {want:016x}; another domain's policy is exported by the store owner when it adapts a task of it)"
    )]
    Domain { task: u64, got: u64, want: u64 },
    #[error("task {task}: {source}")]
    Goals {
        task: u64,
        #[source]
        source: RecognizeError,
    },
    #[error("task {task}: {source}")]
    Policy {
        task: u64,
        #[source]
        source: ModelsError,
    },
}

impl TaskRefusal {
    /// The reason code the recognizer answers with (`TaskAck::reason`).
    pub fn rejection(&self) -> TaskRejection {
        match self {
            TaskRefusal::Domain { .. } => TaskRejection::Domain,
            TaskRefusal::Goals {
                source: RecognizeError::BadGoal { .. },
                ..
            } => TaskRejection::GoalNotFree,
            TaskRefusal::Goals { .. } => TaskRejection::Goals,
            TaskRefusal::Policy { .. } => TaskRejection::Policy,
        }
    }
}

/// Why an observation was skipped.
#[derive(Debug, thiserror::Error)]
pub enum Skip {
    #[error("observation for task {got} arrived on the feed of task {want}")]
    WrongTask { want: u64, got: u64 },
    #[error(transparent)]
    Recognize(#[from] RecognizeError),
    #[error("the posterior could not be encoded: {0}")]
    Encode(#[from] ValidationError),
}

/// A task being recognized.
pub struct LiveTask {
    task_id: u64,
    true_goal: Option<u32>,
    states_only: bool,
    adaptation_micros: u64,
    rec: Recognizer,
    model: TaskModel,
    /// The observed agent and, once the store owner has fitted one, its model.
    agent: String,
    observer: Option<ObserverModel>,
    /// Demonstrations of the agent the observer model was fitted on.
    observer_demos: u64,
    /// The accepted observations (the last [`MAX_DEMO_ROWS`]), handed to the store owner.
    trace: std::collections::VecDeque<DemoRow>,
    trace_total: u64,
    n_rejected: u64,
    /// The task's maze, for [`implausible_state`] (the check of `gdgr recognize`'s reader).
    maze: Maze,
    /// Observations skipped as no ball could be there (inside a wall, absurd speed); also
    /// counted in `n_rejected`. The first one is warned about, once per task.
    n_in_wall: u64,
    n_too_fast: u64,
    /// The argmax after each observation taken: when it settled.
    settling: Settling,
    arrived: Instant,
    last_activity: Instant,
    recognition: Duration,
}

impl LiveTask {
    /// Checks the task's domain (one the models know: the primary or an exported one), its
    /// goals against the domain's maze and loads its policies.
    pub fn new(task: &RecognitionTask, models: &Models) -> Result<Self, TaskRefusal> {
        let id = task.task_id;
        let maze = match models.domain(task.domain_hash) {
            Ok((maze, _)) => maze,
            Err(ModelsError::Missing { .. }) => {
                return Err(TaskRefusal::Domain {
                    task: id,
                    got: task.domain_hash,
                    want: models.domain_hash(),
                });
            }
            Err(source) => return Err(TaskRefusal::Policy { task: id, source }),
        };
        let goals: Vec<Goal> = task.goals().iter().map(|g| Goal(*g)).collect();
        let mut config = RecognizerConfig {
            keep_history: false,
            ..RecognizerConfig::for_observed_agents()
        };
        let model = models
            .task_model_in(task.domain_hash, task.policy_ids())
            .map_err(|source| TaskRefusal::Policy { task: id, source })?;
        // RecognitionInferencePhase with what the information state learned of this agent: its
        // fitted model beside the policy, weighted by how well it explained the agent so far.
        // The export is a derived cache: a bad one is logged and the task runs without it.
        let agent = task.agent().to_string();
        let state = models.observer(&agent).unwrap_or_else(|e| {
            tracing::warn!(task = id, error = %e, "observer model not used");
            Default::default()
        });
        let mut observer = None;
        let (_, weights) = state.models(&maze, &goals, &model, &mut observer);
        state.configure(&mut config, weights);
        let rec = Recognizer::for_maze(&maze, &goals, config)
            .map_err(|source| TaskRefusal::Goals { task: id, source })?;
        let now = Instant::now();
        Ok(Self {
            task_id: id,
            true_goal: task.true_goal(),
            states_only: task.flags & RecognitionTask::STATES_ONLY != 0,
            adaptation_micros: task.adaptation_micros,
            rec,
            model,
            agent,
            observer,
            observer_demos: state.demos,
            trace: Default::default(),
            trace_total: 0,
            n_rejected: 0,
            maze,
            n_in_wall: 0,
            n_too_fast: 0,
            settling: Settling::default(),
            arrived: now,
            last_activity: now,
            recognition: Duration::ZERO,
        })
    }

    pub fn task_id(&self) -> u64 {
        self.task_id
    }

    pub fn n_goals(&self) -> usize {
        self.rec.goals().len()
    }

    pub fn n_observations(&self) -> usize {
        self.rec.n_observations()
    }

    pub fn n_rejected(&self) -> u64 {
        self.n_rejected
    }

    /// Observations skipped as implausible (`gdgr_core::trajectory::implausible_state`): inside
    /// a wall of the task's maze, and with a speed beyond
    /// [`MAX_PLAUSIBLE_VELOCITY`](gdgr_core::consts::MAX_PLAUSIBLE_VELOCITY). Both are also in
    /// [`LiveTask::n_rejected`] (the outcome's `n_rejected`).
    pub fn n_implausible(&self) -> (u64, u64) {
        (self.n_in_wall, self.n_too_fast)
    }

    pub fn model(&self) -> &TaskModel {
        &self.model
    }

    /// The observed agent's name.
    pub fn agent(&self) -> &str {
        &self.agent
    }

    /// Demonstrations behind the agent's observer model, if the task uses one.
    pub fn observer_demos(&self) -> Option<u64> {
        self.observer.as_ref().map(|_| self.observer_demos)
    }

    /// Time since the last observation (or the task's arrival).
    pub fn idle(&self) -> Duration {
        self.last_activity.elapsed()
    }

    /// Counts observations refused before they reached the task (e.g. by wire validation).
    pub fn count_rejected(&mut self, n: u64) {
        self.n_rejected += n;
        self.last_activity = Instant::now();
    }

    /// One update; returns the posterior to publish. A skipped observation is counted and
    /// changes nothing else. An implausible one (inside a wall, absurd speed: the rows `gdgr
    /// recognize` skips) is skipped too, counted (in [`LiveTask::n_implausible`] and
    /// `n_rejected`) and warned about once per task; the posterior returned is then the
    /// unchanged one.
    pub fn observe(&mut self, o: &WireObservation) -> Result<Posterior, Skip> {
        self.last_activity = Instant::now();
        let r = self.observe_inner(o);
        if r.is_err() {
            self.n_rejected += 1;
        }
        r
    }

    fn observe_inner(&mut self, o: &WireObservation) -> Result<Posterior, Skip> {
        if o.task_id != self.task_id {
            return Err(Skip::WrongTask {
                want: self.task_id,
                got: o.task_id,
            });
        }
        if o.is_end_of_trace() && self.rec.last_step() == Some(o.step) {
            // An end marker (docs/WIRE.md): the trace ends after the observation already taken
            // at this step, which is not counted again.
            if !o.is_aborted() {
                self.rec.end_of_trace();
            }
            return Ok(self.posterior(0)?);
        }
        if let Some(why) = implausible_state(&self.maze, o.state) {
            self.implausible(o, why);
            if o.is_end_of_trace() && !o.is_aborted() {
                // the trace ended at the last plausible observation
                self.rec.end_of_trace();
            }
            return Ok(self.posterior(0)?);
        }
        let action = if self.states_only { None } else { o.action() };
        let obs = Observation::new(o.step, o.state, action);
        let t = Instant::now();
        match &self.observer {
            Some(m) => self
                .rec
                .recognition_inference(&[&self.model as &dyn GoalModel, m], obs)?,
            None => self.rec.observe(&self.model, obs)?,
        };
        if self.trace.len() == MAX_DEMO_ROWS {
            self.trace.pop_front();
        }
        self.trace
            .push_back(DemoRow::new(obs.step, obs.state, obs.action));
        self.trace_total += 1;
        if o.is_end_of_trace() && !o.is_aborted() {
            self.rec.end_of_trace();
        }
        self.recognition += t.elapsed();
        self.settling.push(self.rec.argmax());
        Ok(self.posterior(0)?)
    }

    /// Counts an implausible observation (and as rejected); the first of the task is warned about.
    fn implausible(&mut self, o: &WireObservation, why: Implausible) {
        if self.n_in_wall + self.n_too_fast == 0 {
            tracing::warn!(
                task = self.task_id,
                step = o.step,
                state = ?o.state,
                reason = %why,
                "observation skipped: no ball can be there (the task's later ones are counted, \
                 not logged: see implausible_in_wall and implausible_too_fast in its `task finished` \
                 line)"
            );
        }
        match why {
            Implausible::InWall { .. } => self.n_in_wall += 1,
            Implausible::TooFast { .. } => self.n_too_fast += 1,
        }
        self.n_rejected += 1;
    }

    /// The current posterior as a wire message with `flags`.
    pub fn posterior(&self, flags: u32) -> Result<Posterior, ValidationError> {
        let p: Vec<f32> = self.rec.posterior().iter().map(|&v| v as f32).collect();
        let step = self.rec.last_step().unwrap_or(0);
        Posterior::new(self.task_id, step, &p)?.with_flags(flags)
    }

    /// The outcome to hand to the store owner.
    pub fn outcome(&self) -> Result<TaskOutcome, ValidationError> {
        let p: Vec<f32> = self.rec.posterior().iter().map(|&v| v as f32).collect();
        TaskOutcome::new(
            self.task_id,
            &p,
            self.true_goal,
            OutcomeCounts {
                n_observations: self.rec.n_observations() as u64,
                settled_after: self.settling.settled_after(self.rec.argmax()).unwrap_or(0) as u64,
                n_rejected: self.n_rejected,
            },
            OutcomeTimings {
                adaptation_micros: self.adaptation_micros,
                recognition_micros: self.recognition.as_micros() as u64,
                wall_micros: self.arrived.elapsed().as_micros() as u64,
            },
        )
    }

    /// The trace for the store owner (UpdateInformationStatePhase learns the agent from it),
    /// with how much each action model explained it; `None` when no observation was accepted.
    pub fn demonstration(&self) -> Option<Result<Box<DemoRequest>, ValidationError>> {
        if self.trace.is_empty() {
            return None;
        }
        let rows: Vec<DemoRow> = self.trace.iter().copied().collect();
        let (mut policy, mut observer) = (1.0f32, None);
        if let Some(mp) = self.rec.model_posterior() {
            policy = 0.0;
            for (name, w) in mp {
                if name == OBSERVER_MODEL {
                    observer = Some(w.clamp(0.0, 1.0) as f32);
                } else {
                    policy += w as f32;
                }
            }
        }
        let mut d = DemoRequest::new(
            self.task_id,
            &self.agent,
            self.rec.goals(),
            &rows,
            policy.clamp(0.0, 1.0),
            observer,
        );
        if let Ok(d) = &mut d
            && self.trace_total > rows.len() as u64
        {
            d.flags |= DemoRequest::TRUNCATED;
        }
        Some(d)
    }

    /// The recognizer's own view (argmax in f64, ranking, entropy).
    pub fn recognizer(&self) -> &Recognizer {
        &self.rec
    }
}
