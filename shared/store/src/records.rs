//! The records of the information state and their on-disk envelope.
//!
//! Every value (except the opaque weights) is `[format: u8] ++ postcard(record)`: the first byte is
//! the record kind's format number, so a single kind can change its layout (postcard is not
//! self-describing: a new field is a new format) and a migration step knows what it reads. A value
//! whose format byte is unknown, whose postcard does not decode, or that has trailing bytes is
//! reported as damaged with its tree and key; it is never skipped silently. A kind whose layout
//! changed keeps a reader of its older formats ([`Record::decode_older`], the layouts in
//! [`legacy`](crate::legacy)): a store of the current schema may hold both, and reads the same.
//!
//! Formats: task records and adapted tasks are at format 2 (their decisions gained a typed
//! refusal reason; format 1 kept it as a `"[Reason] "` prefix of the note); every other kind is
//! at format 1.

use std::path::Path;

use gdgr_core::{EnvConfig, Goal, Maze};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::error::{Result, StoreError};
use crate::keys;

/// A domain (dynamics) id: [`gdgr_core::dynamics_hash`] of the maze and the environment settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct DomainId(pub u64);

impl std::fmt::Display for DomainId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

/// A task id: monotonic from 1, contiguous, never reused (also across reopen).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TaskId(pub u64);

impl std::fmt::Display for TaskId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// A stable 64-bit digest of weight bytes (FNV-1a), checked on every weights read.
pub fn weights_digest(bytes: &[u8]) -> u64 {
    gdgr_core::hash::fnv1a(bytes)
}

/// A record kind: its tree and current format number.
pub trait Record: Serialize + DeserializeOwned {
    const TREE: &'static str;
    const FORMAT: u8;
    const WHAT: &'static str;

    /// Reads `body` written in the older format `format` of this kind; `None` when this build
    /// reads no such format (kinds that never changed keep this default).
    fn decode_older(format: u8, body: &[u8]) -> Option<std::result::Result<Self, String>> {
        let _ = (format, body);
        None
    }
}

pub(crate) fn encode<T: Record>(v: &T) -> Vec<u8> {
    let mut out = vec![T::FORMAT];
    // Serialising plain structs of numbers, strings and vectors to a Vec cannot fail.
    out.extend(postcard::to_stdvec(v).expect("postcard serialisation of a store record"));
    out
}

pub(crate) fn decode<T: Record>(path: &Path, key: &[u8], bytes: &[u8]) -> Result<T> {
    decode_raw::<T>(key, bytes).map_err(|reason| corrupt(path, T::TREE, key, T::WHAT, reason))
}

/// Decodes without a path: the reason is the error text.
pub(crate) fn decode_raw<T: Record>(_key: &[u8], bytes: &[u8]) -> std::result::Result<T, String> {
    let Some((&format, body)) = bytes.split_first() else {
        return Err("empty value".into());
    };
    if format != T::FORMAT {
        if let Some(older) = T::decode_older(format, body) {
            return older;
        }
        return Err(format!(
            "record format {format} is unknown for {} (this build reads format {}); \
             the value may be garbage or from an unmigrated store",
            T::TREE,
            T::FORMAT
        ));
    }
    decode_body(body)
}

/// The postcard body of a record, all of it.
pub(crate) fn decode_body<V: DeserializeOwned>(body: &[u8]) -> std::result::Result<V, String> {
    let (v, rest) = postcard::take_from_bytes::<V>(body).map_err(|e| match e {
        // postcard drops the message of a type's own check (an unknown code, a bad value)
        postcard::Error::SerdeDeCustom => {
            "postcard: a field holds a value its type does not define (an unknown code?)".into()
        }
        e => format!("postcard: {e}"),
    })?;
    if !rest.is_empty() {
        return Err(format!("{} trailing bytes after the record", rest.len()));
    }
    Ok(v)
}

pub(crate) fn corrupt(
    path: &Path,
    tree: &str,
    key: &[u8],
    what: &str,
    reason: String,
) -> StoreError {
    StoreError::Corrupt {
        path: path.to_path_buf(),
        tree: tree.to_string(),
        key: keys::hex(key),
        what: format!("{what}: {}", keys::describe_key(tree, key)),
        reason,
    }
}

/// A Point Maze domain: the map, the environment settings and their dynamics hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DomainRecord {
    pub id: DomainId,
    /// Maze name (informative; the hash ignores it).
    pub name: String,
    /// The grid, [`Maze::to_ascii`].
    pub ascii: String,
    /// [`EnvConfig`] as JSON text (kept as text so the record survives new EnvConfig fields).
    pub env_json: String,
    pub created_at_ms: u64,
}

impl Record for DomainRecord {
    const TREE: &'static str = crate::store::DOMAINS;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "domain";
}

impl DomainRecord {
    pub fn new(maze: &Maze, env: &EnvConfig) -> Self {
        Self {
            id: DomainId(gdgr_core::dynamics_hash(maze, env)),
            name: maze.name().to_string(),
            ascii: maze.to_ascii(),
            env_json: serde_json::to_string(env).expect("EnvConfig serialises to JSON"),
            created_at_ms: now_ms(),
        }
    }

    pub fn maze(&self) -> gdgr_core::Result<Maze> {
        Maze::parse(&self.name, &self.ascii)
    }

    pub fn env(&self) -> serde_json::Result<EnvConfig> {
        serde_json::from_str(&self.env_json)
    }

    /// The dynamics hash this build computes for the record (differs from `id` when the physics
    /// constants changed since the record was written).
    pub fn recompute_id(&self) -> std::result::Result<DomainId, String> {
        let maze = self.maze().map_err(|e| e.to_string())?;
        let env = self.env().map_err(|e| format!("env settings: {e}"))?;
        Ok(DomainId(gdgr_core::dynamics_hash(&maze, &env)))
    }
}

/// Measured performance of a policy on a goal (or on random goals, for a GC policy).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyEval {
    /// Fraction of episodes that reached the goal, 0..=1.
    pub success_rate: f32,
    /// Mean episode length, steps.
    pub mean_steps: f32,
    pub episodes: u32,
}

impl PolicyEval {
    pub(crate) fn validate(&self, what: &'static str) -> Result<()> {
        if !(self.success_rate.is_finite() && (0.0..=1.0).contains(&self.success_rate)) {
            return Err(StoreError::Invalid {
                what,
                reason: format!("success rate {} not in [0, 1]", self.success_rate),
            });
        }
        if !self.mean_steps.is_finite() || self.mean_steps < 0.0 {
            return Err(StoreError::Invalid {
                what,
                reason: format!("mean steps {} not a finite >= 0", self.mean_steps),
            });
        }
        Ok(())
    }
}

/// Metadata of one goal-conditioned policy version (its weights live in `gc_weights`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GcPolicyMeta {
    pub domain: DomainId,
    /// Monotonic per domain, from 1.
    pub version: u32,
    pub created_at_ms: u64,
    /// Training metadata, JSON text (updates, seconds, hyperparameters, source...).
    pub training_json: String,
    pub eval: Option<PolicyEval>,
    pub weights_len: u64,
    pub weights_digest: u64,
}

impl Record for GcPolicyMeta {
    const TREE: &'static str = crate::store::GC_POLICIES;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "GC policy";
}

impl GcPolicyMeta {
    pub fn training(&self) -> serde_json::Result<serde_json::Value> {
        serde_json::from_str(&self.training_json)
    }
}

/// A cached evaluation of one GC policy version on one goal: what makes a repeated goal free.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalEval {
    pub domain: DomainId,
    pub gc_version: u32,
    /// The exact goal measured (the key holds it rounded to millimetres).
    pub goal: Goal,
    pub eval: PolicyEval,
    /// Wall time the evaluation took, seconds.
    pub eval_seconds: f32,
    pub created_at_ms: u64,
    /// The task whose transaction wrote it (set by the store), `None` for a direct put.
    pub source_task: Option<TaskId>,
}

impl Record for GoalEval {
    const TREE: &'static str = crate::store::GOAL_EVALS;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "goal evaluation";
}

impl GoalEval {
    pub fn new(
        domain: DomainId,
        gc_version: u32,
        goal: Goal,
        eval: PolicyEval,
        eval_seconds: f32,
    ) -> Self {
        Self {
            domain,
            gc_version,
            goal,
            eval,
            eval_seconds,
            created_at_ms: now_ms(),
            source_task: None,
        }
    }
}

/// Metadata of a goal policy fine-tuned from a GC policy version (weights in `goal_policy_weights`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalPolicyMeta {
    pub domain: DomainId,
    pub parent_gc_version: u32,
    pub goal: Goal,
    /// Fine-tuning budget spent, gradient updates.
    pub budget_updates: u64,
    pub success_before: f32,
    pub success_after: f32,
    /// Episodes behind `success_after`.
    pub eval_episodes: u32,
    pub mean_steps_after: f32,
    pub train_seconds: f32,
    pub created_at_ms: u64,
    /// Filled by the store from the weights.
    pub weights_len: u64,
    /// Filled by the store from the weights.
    pub weights_digest: u64,
    /// Filled by the store in `update_information_state`.
    pub source_task: Option<TaskId>,
}

impl Record for GoalPolicyMeta {
    const TREE: &'static str = crate::store::GOAL_POLICIES;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "goal policy";
}

/// A fine-tuned goal policy with its weights, as written.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalPolicy {
    pub meta: GoalPolicyMeta,
    pub weights: Vec<u8>,
}

/// Why an episode was gathered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ExperienceSource {
    Adaptation,
    FineTuning,
    Evaluation,
    Other,
}

/// One episode gathered during adaptation or fine-tuning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experience {
    pub domain: DomainId,
    pub goal: Goal,
    pub start: [f32; 2],
    pub steps: u32,
    pub success: bool,
    pub source: ExperienceSource,
    /// Optional states, flattened (e.g. `OBS_DIM` floats a step); may be empty.
    pub states: Vec<f32>,
    /// Filled by the store in `update_information_state`.
    pub source_task: Option<TaskId>,
}

impl Record for Experience {
    const TREE: &'static str = crate::store::EXPERIENCES;
    const FORMAT: u8 = 1;
    const WHAT: &'static str = "experience";
}

/// How a goal of a task was made ready: the system's one decision type (its variant order is
/// part of this record's format).
pub use gdgr_core::DecisionKind;
/// Why a goal was refused: the system's one refusal type (stored as its code).
pub use gdgr_core::RefusalReason;

/// The decision on one goal of a task, with its evidence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalDecision {
    pub goal: Goal,
    pub kind: DecisionKind,
    /// Why the goal was refused: set exactly when `kind` is [`DecisionKind::Refused`].
    pub refusal: Option<RefusalReason>,
    pub success_rate: f32,
    pub episodes: u32,
    pub mean_steps: f32,
    /// Seconds spent on this goal's adaptation.
    pub elapsed_s: f32,
    /// Free text (e.g. the evidence, or what made the goal refused).
    pub note: String,
}

impl GoalDecision {
    /// Why `kind` and `refusal` disagree, if they do.
    pub fn mismatch(&self) -> Option<String> {
        match (self.kind, self.refusal) {
            (DecisionKind::Refused, None) => {
                Some("a refused decision without a refusal reason".into())
            }
            (DecisionKind::Refused, Some(_)) | (_, None) => None,
            (k, Some(r)) => Some(format!("a {k} decision with refusal reason {r}")),
        }
    }
}

/// The posterior over the task's goals after `step` observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosteriorSample {
    pub step: u32,
    pub probs: Vec<f32>,
}

/// Most posterior samples a task record keeps; use [`summarise_posterior`] to thin a longer run.
pub const MAX_POSTERIOR_SAMPLES: usize = 512;

/// Keeps at most `max` samples, evenly spaced, always the first and the last.
pub fn summarise_posterior(samples: &[PosteriorSample], max: usize) -> Vec<PosteriorSample> {
    if samples.len() <= max || max == 0 {
        return if max == 0 {
            Vec::new()
        } else {
            samples.to_vec()
        };
    }
    if max == 1 {
        return vec![samples[samples.len() - 1].clone()];
    }
    let n = samples.len() - 1;
    (0..max)
        .map(|i| samples[i * n / (max - 1)].clone())
        .collect()
}

/// Wall times of a task, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TaskTimings {
    /// From receiving the task to being ready to recognize (domain + goal adaptation).
    pub ready_s: f32,
    /// Recognition inference over the observations.
    pub inference_s: f32,
}

/// A reference from a task to a goal-keyed record it wrote (domain = the task's domain).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GoalRef {
    pub gc_version: u32,
    /// The goal's key, millimetres.
    pub goal_mm: [i32; 2],
}

/// What a task's transaction wrote besides the task itself. Filled by the store.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TaskProducts {
    pub goal_evals: Vec<GoalRef>,
    pub goal_policies: Vec<GoalRef>,
    /// Sequence number of the first experience written (when `experiences > 0`).
    pub first_experience: u64,
    pub experiences: u32,
}

/// One goal recognition task and its outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRecord {
    pub domain: DomainId,
    /// The GC policy version the task used.
    pub gc_version: Option<u32>,
    /// The dynamic goals DG_i.
    pub goals: Vec<Goal>,
    /// One decision per goal, in goal order.
    pub decisions: Vec<GoalDecision>,
    /// g*, index into `goals`.
    pub recognized: Option<u32>,
    /// The true goal index, if known (evaluation runs).
    pub true_goal: Option<u32>,
    /// Observations the inference saw.
    pub observed_steps: u32,
    /// The posterior over time, at most [`MAX_POSTERIOR_SAMPLES`] samples.
    pub posterior: Vec<PosteriorSample>,
    pub timings: TaskTimings,
    pub created_at_ms: u64,
    /// Free text: the task's name or origin.
    pub label: String,
    /// Filled by the store: what the task's transaction wrote.
    pub products: TaskProducts,
}

impl Record for TaskRecord {
    const TREE: &'static str = crate::store::TASKS;
    const FORMAT: u8 = 2;
    const WHAT: &'static str = "task";

    fn decode_older(format: u8, body: &[u8]) -> Option<std::result::Result<Self, String>> {
        (format == 1).then(|| decode_body::<crate::legacy::TaskRecordV1>(body).map(Self::from))
    }
}

impl TaskRecord {
    /// A task with goals and nothing decided yet.
    pub fn new(domain: DomainId, gc_version: Option<u32>, goals: Vec<Goal>) -> Self {
        Self {
            domain,
            gc_version,
            goals,
            decisions: Vec::new(),
            recognized: None,
            true_goal: None,
            observed_steps: 0,
            posterior: Vec::new(),
            timings: TaskTimings::default(),
            created_at_ms: now_ms(),
            label: String::new(),
            products: TaskProducts::default(),
        }
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let bad = |reason: String| {
            Err(StoreError::Invalid {
                what: "task record",
                reason,
            })
        };
        let n = self.goals.len();
        if n == 0 {
            return bad("a task needs at least one goal".into());
        }
        for g in &self.goals {
            keys::quantise(*g)?;
        }
        if !self.decisions.is_empty() && self.decisions.len() != n {
            return bad(format!(
                "{} decisions for {n} goals (one per goal, in goal order)",
                self.decisions.len()
            ));
        }
        for (name, idx) in [
            ("recognized", self.recognized),
            ("true_goal", self.true_goal),
        ] {
            if let Some(i) = idx
                && i as usize >= n
            {
                return bad(format!("{name} index {i} but the task has {n} goals"));
            }
        }
        if self.posterior.len() > MAX_POSTERIOR_SAMPLES {
            return bad(format!(
                "{} posterior samples, at most {MAX_POSTERIOR_SAMPLES}: thin them with summarise_posterior",
                self.posterior.len()
            ));
        }
        if let Some((i, why)) = self
            .decisions
            .iter()
            .enumerate()
            .find_map(|(i, d)| d.mismatch().map(|w| (i, w)))
        {
            return bad(format!("decision {i}: {why}"));
        }
        if let Some(s) = self.posterior.iter().find(|s| s.probs.len() != n) {
            return bad(format!(
                "posterior sample at step {} has {} probabilities for {n} goals",
                s.step,
                s.probs.len()
            ));
        }
        Ok(())
    }
}

/// A stored record found near a queried goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Found<T> {
    pub record: T,
    /// Distance from the queried goal to the stored goal, metres.
    pub distance_m: f32,
}
