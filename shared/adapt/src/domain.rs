//! DomainAdaptationPhase by measurement: [`domain_adaptation`], the one entry point.
//!
//! For the domain of a task (a maze and its dynamics, identified by
//! [`gdgr_core::dynamics_hash`]):
//!
//! 1. **known** (the store holds a GC policy for it): that policy, no rollouts (a cache hit);
//! 2. **new**: every stored domain's newest GC policy is evaluated zero-shot on it, all in one
//!    batched run per policy ([`crate::evaluate_goals`] over `domain_eval_goals` free cells
//!    from `domain_eval_starts` random starts each); the policy folders of `domain_candidates`
//!    (the transferable policy, `policies/transfer`) are imported as the policies of their own
//!    domains first ([`import_candidates`]), so they are candidates too;
//! 3. the best candidate's measured success decides: at least `domain_serve_success` -> it
//!    serves the domain as it is (**zero-shot**); at least `domain_transfer_success` -> it is
//!    fine-tuned on the domain with random goals for `domain_transfer_updates` (**transfer**);
//!    below -> a policy is trained from random weights for `domain_scratch_updates`
//!    (**from scratch**, the candidate's learner settings). A trained policy is measured again
//!    on the same goals; if it measures below the best candidate, the candidate serves
//!    (zero-shot) and the record says what the training reached;
//! 4. the serving policy becomes the domain's GC version (its metadata naming the domain, its
//!    weights and input scaling unchanged) and the decision with every measurement goes into
//!    the store ([`gdgr_store::DomainDecision`]), so the next call for the domain is a cache hit.

use std::path::{Path, PathBuf};
use std::time::Instant;

use gdgr_core::{EnvConfig, Goal, GoalMode, Maze};
use gdgr_learn::{FineTuneSpec, LearnerConfig, Policy, PolicyMeta, Progress};
use gdgr_store::{
    CandidateEval, DomainDecision, DomainDecisionKind, DomainId, DomainRecord, PolicyEval, Store,
    now_ms,
};
use serde::{Deserialize, Serialize};

use crate::error::{AdaptError, Result};
use crate::{AdaptConfig, derive_seed, evaluate_goals};

/// What [`domain_adaptation`] decided.
#[derive(Debug, Clone, PartialEq)]
pub struct DomainOutcome {
    pub domain: DomainId,
    /// The domain was known: its stored policy, nothing measured or trained.
    pub cache_hit: bool,
    /// The domain's GC version that serves it.
    pub gc_version: u32,
    /// The stored decision (`None` for a domain of a store written before decisions were
    /// recorded).
    pub decision: Option<DomainDecision>,
    /// Evaluation episodes run by this call.
    pub eval_episodes: u64,
    pub elapsed_s: f32,
}

/// A scratch folder removed on drop (policy folders unpacked from the store live there while a
/// policy is evaluated or warm-started: burnpack reads its weights lazily).
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Result<Self> {
        static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!(
            "gdgr-domain-{tag}-{}-{n}-{}",
            std::process::id(),
            now_ms()
        ));
        std::fs::create_dir_all(&p).map_err(|e| {
            AdaptError::Learn(gdgr_learn::LearnError::Io {
                path: p.display().to_string(),
                source: e,
            })
        })?;
        Ok(Self(p))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A stored GC policy unpacked into `dir` and loaded.
fn load_stored(
    store: &Store,
    domain: DomainId,
    version: u32,
    dir: &Path,
) -> Result<(Policy, PolicyMeta)> {
    let bytes = store
        .gc_weights(domain, version)?
        .ok_or_else(|| AdaptError::Store(gdgr_store::StoreError::UnknownGc { domain, version }))?;
    gdgr_learn::unpack_policy_to_dir(&bytes, dir)?;
    Policy::load(dir).map_err(|source| AdaptError::Policy {
        path: format!(
            "GC v{version} of domain {domain} (unpacked in {})",
            dir.display()
        ),
        source,
    })
}

/// The evaluation goals of a domain: `n` free cells' centres, spread by `seed` (cells repeat
/// only when the map has fewer than `n`).
pub fn domain_goals(maze: &Maze, n: u32, seed: u64) -> Vec<Goal> {
    let mut free = maze.free_cells();
    // a seeded Fisher-Yates shuffle, then the first n (cycling on small maps)
    for i in (1..free.len()).rev() {
        let j = (derive_seed(seed, i as u64) % (i as u64 + 1)) as usize;
        free.swap(i, j);
    }
    (0..n as usize)
        .map(|i| Goal(maze.cell_center(free[i % free.len()])))
        .collect()
}

/// A policy's success on a domain: [`domain_goals`] from `starts` random starts each, in one
/// batched run; the summary over every episode.
pub fn evaluate_domain(
    policy: &Policy,
    maze: &Maze,
    env: &EnvConfig,
    cfg: &AdaptConfig,
    seed: u64,
) -> Result<PolicyEval> {
    let goals = domain_goals(maze, cfg.domain_eval_goals, seed);
    // a local-input policy reads this maze's walls and paths, whichever maze it was stored for
    let policy = &policy.for_maze(maze);
    let runs = evaluate_goals(
        policy,
        maze,
        env,
        &goals,
        cfg.domain_eval_starts,
        cfg.eval_max_steps,
        derive_seed(seed, 0x5eed),
    )?;
    let n: u32 = runs.iter().map(|r| r.eval.episodes).sum();
    let ok: f32 = runs
        .iter()
        .map(|r| r.eval.success_rate * r.eval.episodes as f32)
        .sum();
    let steps: f32 = runs
        .iter()
        .map(|r| r.eval.mean_steps * r.eval.episodes as f32)
        .sum();
    Ok(PolicyEval {
        success_rate: (ok / n.max(1) as f32).clamp(0.0, 1.0),
        mean_steps: steps / n.max(1) as f32,
        episodes: n,
    })
}

/// Imports every folder of `domain_candidates` into the store as the GC policy of its own domain,
/// unless the store holds it already ([`crate::import_policy`], the one import). A shipped
/// folder ([`gdgr_learn::TRANSFER_POLICY_DIR`], the default, or the four-rooms one) missing from
/// the working directory is imported from the copy compiled into the binary
/// ([`gdgr_learn::shipped::compiled_files`]: the same bytes, so the same store version); any
/// other folder without a `policy.json` is an error naming it.
pub fn import_candidates(store: &Store, cfg: &AdaptConfig) -> Result<()> {
    for dir in &cfg.domain_candidates {
        let path = Path::new(dir);
        if !path.join("policy.json").is_file() {
            if let Some(files) = gdgr_learn::shipped::compiled_files(path) {
                let source = format!("<compiled>/{dir}");
                let perr = |e| AdaptError::Policy {
                    path: source.clone(),
                    source: e,
                };
                let (_, meta, _) = gdgr_learn::load_policy(path).map_err(perr)?;
                let weights = gdgr_learn::pack_policy_files(&source, files).map_err(perr)?;
                crate::import_policy(store, &source, &meta, &weights)?;
                tracing::info!(folder = %dir, "the candidate folder is not in the working directory: its copy compiled into the binary is used");
                continue;
            }
            return Err(AdaptError::Config {
                origin: "domain_candidates".into(),
                reason: format!("{dir}: no policy.json there (a policy folder is expected)"),
            });
        }
        crate::Adapter::domain_adaptation(store, path, cfg.clone())?;
    }
    Ok(())
}

/// DomainAdaptationPhase for the domain of `maze` under `env` (see the module docs), in this
/// process: [`measure_domain`], the training (if the measurement asks for one) by
/// [`DomainPlan::train_in_process`], then [`store_domain`]. `progress` sees a training run's
/// progress (transfer or from scratch). The adapter service runs the same three steps with the
/// training in the learner process ([`DomainPlan::write_job`], [`run_domain_job`]).
pub fn domain_adaptation(
    store: &Store,
    maze: &Maze,
    env: &EnvConfig,
    cfg: &AdaptConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<DomainOutcome> {
    let plan = match measure_domain(store, maze, env, cfg)? {
        DomainStart::Known(o) => return Ok(o),
        DomainStart::New(plan) => plan,
    };
    let trained = match plan.job() {
        Some(_) => Some(plan.train_in_process(progress)?),
        None => None,
    };
    store_domain(store, plan, trained)
}

/// What [`measure_domain`] found: a domain the store knows, or a new one measured and decided.
pub enum DomainStart {
    Known(DomainOutcome),
    New(Box<DomainPlan>),
}

/// A new domain measured: every stored policy's zero-shot evaluation and the decision they
/// lead to. A plan that needs training ([`DomainPlan::job`]) is trained (here or elsewhere) and
/// handed to [`store_domain`] with the result; a zero-shot plan goes to it as it is.
pub struct DomainPlan {
    t0: Instant,
    record: DomainRecord,
    maze: Maze,
    env: EnvConfig,
    seed: u64,
    cfg: AdaptConfig,
    pub candidates: Vec<CandidateEval>,
    best: usize,
    best_dir: Scratch,
    best_policy: Policy,
    best_meta: PolicyMeta,
    /// What the measurement decided: zero-shot, transfer or from scratch.
    pub kind: DomainDecisionKind,
    /// Evaluation episodes run so far.
    pub eval_episodes: u64,
}

/// A domain's training, as the job file `job.json` of a job folder holds it (with `from/`, the
/// warm-start policy of a transfer; the trainer writes `out/`, the policy, and `result.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainJob {
    pub format: u32,
    /// The domain's dynamics hash, 16 hex digits.
    pub domain: String,
    pub map: String,
    /// The map's ASCII grid.
    pub maze: String,
    pub env: EnvConfig,
    /// A warm start from `from/` (transfer); else random weights (from scratch).
    pub transfer: bool,
    /// The learner settings (the best candidate's).
    pub learner: LearnerConfig,
    pub updates: u64,
    pub learning_starts: u64,
    pub num_envs: usize,
    pub buffer_size: usize,
    pub seed: u64,
}

/// The job file's name in a job folder.
pub const JOB_FILE: &str = "job.json";
/// A finished job's result file.
pub const JOB_RESULT: &str = "result.json";
/// A finished job's policy folder.
pub const JOB_OUT: &str = "out";
/// A transfer job's warm-start policy folder.
pub const JOB_FROM: &str = "from";

/// What a finished job reports beside its policy (`result.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// The job's identity ([`job_id`] of its job file).
    pub job_id: u64,
    pub updates: u64,
    pub wall_secs: f64,
    pub train_success_rate: f32,
}

/// A trained policy for a plan: its measurement happens in [`store_domain`].
pub struct Trained {
    pub policy: Policy,
    pub meta: PolicyMeta,
    pub updates: u64,
    pub wall_secs: f64,
}

fn job_error(dir: &Path, reason: impl Into<String>) -> AdaptError {
    AdaptError::Config {
        origin: format!("domain job {}", dir.display()),
        reason: reason.into(),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> AdaptError + '_ {
    move |e| {
        AdaptError::Learn(gdgr_learn::LearnError::Io {
            path: path.display().to_string(),
            source: e,
        })
    }
}

/// A job file's identity: the hash of its bytes (never 0).
pub fn job_id(bytes: &[u8]) -> u64 {
    gdgr_core::hash::fnv1a(bytes) | 1
}

impl DomainJob {
    /// Reads and checks the job file of `dir`: its map must be its domain (the hash of the map
    /// and dynamics). The job and its id.
    pub fn read(dir: &Path) -> Result<(Self, u64)> {
        let p = dir.join(JOB_FILE);
        let bytes = std::fs::read(&p).map_err(io(&p))?;
        let job: DomainJob = serde_json::from_slice(&bytes)
            .map_err(|e| job_error(dir, format!("{JOB_FILE}: {e}")))?;
        if job.format != 1 {
            return Err(job_error(
                dir,
                format!("{JOB_FILE}: format {} (this build reads 1)", job.format),
            ));
        }
        let maze = job.maze()?;
        let real = format!("{:016x}", gdgr_core::dynamics_hash(&maze, &job.env));
        if real != job.domain {
            return Err(job_error(
                dir,
                format!(
                    "{JOB_FILE}: its map hashes to {real}, not the job's domain {}",
                    job.domain
                ),
            ));
        }
        Ok((job, job_id(&bytes)))
    }

    pub fn maze(&self) -> Result<Maze> {
        Ok(Maze::parse(&self.map, &self.maze)?)
    }

    pub fn domain_hash(&self) -> u64 {
        u64::from_str_radix(&self.domain, 16).unwrap_or(0)
    }

    fn spec(&self) -> FineTuneSpec {
        FineTuneSpec {
            updates: self.updates,
            learning_starts: self.learning_starts,
            num_envs: self.num_envs,
            buffer_size: self.buffer_size,
            seed: self.seed,
        }
    }
}

/// Runs the job of `dir` (checked by [`DomainJob::read`]; a result already there for the same
/// job is returned as it is): trains, writes the policy to `out/` and `result.json`. What the
/// learner service runs on a request, and the adapter in its own process when the learner is
/// not there.
pub fn run_domain_job(dir: &Path, progress: &mut dyn FnMut(&Progress)) -> Result<JobResult> {
    let (job, id) = DomainJob::read(dir)?;
    if let Ok(r) = read_job_result(dir, id) {
        return Ok(r);
    }
    let maze = job.maze()?;
    let from_dir = dir.join(JOB_FROM);
    let from = if job.transfer {
        let (_, meta) = Policy::load(&from_dir).map_err(|source| AdaptError::Policy {
            path: from_dir.display().to_string(),
            source,
        })?;
        Some(meta)
    } else {
        None
    };
    let (policy, meta, report) = gdgr_learn::train_for_domain(
        from.as_ref().map(|m| (from_dir.as_path(), m)),
        &job.learner,
        &maze,
        &job.env,
        &job.spec(),
        progress,
    )?;
    let out = dir.join(JOB_OUT);
    let tmp = dir.join("out.tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    policy.save(&tmp, &meta)?;
    let _ = std::fs::remove_dir_all(&out);
    std::fs::rename(&tmp, &out).map_err(io(&out))?;
    let r = JobResult {
        job_id: id,
        updates: report.updates,
        wall_secs: report.wall_secs,
        train_success_rate: report.train_success_rate,
    };
    let rp = dir.join(JOB_RESULT);
    let text = serde_json::to_vec_pretty(&r).map_err(|e| job_error(dir, e.to_string()))?;
    std::fs::write(&rp, text).map_err(io(&rp))?;
    Ok(r)
}

/// The result of job `id` in `dir`, if it finished (a result of another job is an error).
pub fn read_job_result(dir: &Path, id: u64) -> Result<JobResult> {
    let rp = dir.join(JOB_RESULT);
    let bytes = std::fs::read(&rp).map_err(io(&rp))?;
    let r: JobResult =
        serde_json::from_slice(&bytes).map_err(|e| job_error(dir, format!("{JOB_RESULT}: {e}")))?;
    if r.job_id != id {
        return Err(job_error(
            dir,
            format!("{JOB_RESULT} is of job {:016x}, not {id:016x}", r.job_id),
        ));
    }
    Ok(r)
}

/// The trained policy of finished job `id` in `dir`.
pub fn load_job_result(dir: &Path, id: u64) -> Result<Trained> {
    let r = read_job_result(dir, id)?;
    let out = dir.join(JOB_OUT);
    let (policy, meta) = Policy::load(&out).map_err(|source| AdaptError::Policy {
        path: out.display().to_string(),
        source,
    })?;
    Ok(Trained {
        policy,
        meta,
        updates: r.updates,
        wall_secs: r.wall_secs,
    })
}

impl DomainPlan {
    pub fn id(&self) -> DomainId {
        self.record.id
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    /// The best candidate's measured zero-shot success.
    pub fn best_success(&self) -> f32 {
        self.candidates[self.best].eval.success_rate
    }

    /// Since the measurement started.
    pub fn elapsed_s(&self) -> f32 {
        self.t0.elapsed().as_secs_f32()
    }

    /// The training this plan asks for (`None`: zero-shot serves).
    pub fn job(&self) -> Option<DomainJob> {
        let transfer = match self.kind {
            DomainDecisionKind::Transfer => true,
            DomainDecisionKind::FromScratch => false,
            _ => return None,
        };
        let cfg = &self.cfg;
        Some(DomainJob {
            format: 1,
            domain: format!("{:016x}", self.record.id.0),
            map: self.maze.name().to_string(),
            maze: self.maze.to_ascii(),
            env: self.env.clone(),
            transfer,
            learner: self.best_meta.config.clone(),
            updates: if transfer {
                cfg.domain_transfer_updates
            } else {
                cfg.domain_scratch_updates
            },
            learning_starts: cfg.domain_learning_starts,
            num_envs: cfg.domain_num_envs,
            buffer_size: cfg.domain_buffer_size,
            seed: derive_seed(self.seed, 0x7a11),
        })
    }

    /// Writes this plan's job into `dir` (created; the warm-start policy under `from/` for a
    /// transfer). The same plan writes the same job (same id): a folder that already holds it
    /// is left as it is, so that a trainer running it keeps its files. The job's id.
    pub fn write_job(&self, dir: &Path) -> Result<u64> {
        let Some(job) = self.job() else {
            return Err(job_error(dir, "a zero-shot decision trains nothing"));
        };
        let bytes = serde_json::to_vec_pretty(&job).map_err(|e| job_error(dir, e.to_string()))?;
        let id = job_id(&bytes);
        if matches!(DomainJob::read(dir), Ok((_, old)) if old == id) {
            return Ok(id);
        }
        let _ = std::fs::remove_dir_all(dir);
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        if job.transfer {
            let bytes = gdgr_learn::pack_policy_dir(&self.best_dir.0)?;
            gdgr_learn::unpack_policy_to_dir(&bytes, &dir.join(JOB_FROM))?;
        }
        let p = dir.join(JOB_FILE);
        std::fs::write(&p, &bytes).map_err(io(&p))?;
        Ok(id)
    }

    /// Trains this plan's job in this process (the library's path, and the adapter's when the
    /// learner is not there).
    pub fn train_in_process(&self, progress: &mut dyn FnMut(&Progress)) -> Result<Trained> {
        let Some(job) = self.job() else {
            return Err(AdaptError::Config {
                origin: format!("domain {}", self.id()),
                reason: "a zero-shot decision trains nothing".into(),
            });
        };
        tracing::info!(domain = %self.id(), map = self.maze.name(), decision = %self.kind, best = self.best_success(), updates = job.updates, "training a GC policy for a new domain");
        let (policy, meta, report) = gdgr_learn::train_for_domain(
            job.transfer
                .then_some((self.best_dir.0.as_path(), &self.best_meta)),
            &job.learner,
            &self.maze,
            &self.env,
            &job.spec(),
            progress,
        )?;
        Ok(Trained {
            policy,
            meta,
            updates: report.updates,
            wall_secs: report.wall_secs,
        })
    }
}

/// Steps 1-3 of DomainAdaptationPhase: a known domain is [`DomainStart::Known`]; a new one is
/// measured (every stored domain's newest policy, zero-shot) and decided.
pub fn measure_domain(
    store: &Store,
    maze: &Maze,
    env: &EnvConfig,
    cfg: &AdaptConfig,
) -> Result<DomainStart> {
    let t0 = Instant::now();
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..env.clone()
    };
    let record = DomainRecord::new(maze, &env);
    let id = record.id;
    if let Some(gc) = store.latest_gc(id)? {
        return Ok(DomainStart::Known(DomainOutcome {
            domain: id,
            cache_hit: true,
            gc_version: gc.version,
            decision: store.domain_decision(id)?,
            eval_episodes: 0,
            elapsed_s: t0.elapsed().as_secs_f32(),
        }));
    }
    // 2. every other domain's newest policy, measured zero-shot here (the configured candidate
    // folders imported first)
    import_candidates(store, cfg)?;
    let seed = derive_seed(cfg.seed, id.0);
    let mut candidates = Vec::new();
    let mut best: Option<(usize, Scratch, Policy, PolicyMeta)> = None;
    let mut eval_episodes = 0;
    for other in store.domains()? {
        let Some(gc) = store.latest_gc(other.id)? else {
            continue;
        };
        let dir = Scratch::new("candidate")?;
        let (policy, meta) = load_stored(store, other.id, gc.version, &dir.0)?;
        let eval = evaluate_domain(&policy, maze, &env, cfg, seed)?;
        eval_episodes += u64::from(eval.episodes);
        tracing::info!(domain = %id, map = maze.name(), candidate = %other.id, candidate_map = %other.name, version = gc.version, success = eval.success_rate, "zero-shot evaluation of a stored policy on a new domain");
        candidates.push(CandidateEval {
            domain: other.id,
            gc_version: gc.version,
            eval,
        });
        let i = candidates.len() - 1;
        if best
            .as_ref()
            .is_none_or(|b| eval.success_rate > candidates[b.0].eval.success_rate)
        {
            best = Some((i, dir, policy, meta));
        }
    }
    let Some((bi, best_dir, best_policy, best_meta)) = best else {
        return Err(AdaptError::Config {
            origin: format!("domain {id} (map {})", maze.name()),
            reason: "the store holds no GC policy to serve, transfer or take settings from: \
                     import one first (the adapter imports --policy on start)"
                .into(),
        });
    };
    let best_success = candidates[bi].eval.success_rate;
    // 3. decide by the measured success
    let kind = if best_success >= cfg.domain_serve_success {
        DomainDecisionKind::ZeroShot
    } else if best_success >= cfg.domain_transfer_success {
        DomainDecisionKind::Transfer
    } else {
        DomainDecisionKind::FromScratch
    };
    Ok(DomainStart::New(Box::new(DomainPlan {
        t0,
        record,
        maze: maze.clone(),
        env,
        seed,
        cfg: cfg.clone(),
        candidates,
        best: bi,
        best_dir,
        best_policy,
        best_meta,
        kind,
        eval_episodes,
    })))
}

/// Step 4 of DomainAdaptationPhase: a plan and its training's result (`None` for a zero-shot
/// plan) into the store. A trained policy is measured on the plan's goals first; if it measures
/// below the best candidate, the candidate serves (zero-shot) and the record says what the
/// training reached. The serving policy becomes the domain's GC version, the decision with
/// every measurement is recorded.
pub fn store_domain(
    store: &Store,
    plan: Box<DomainPlan>,
    trained: Option<Trained>,
) -> Result<DomainOutcome> {
    let DomainPlan {
        t0,
        record,
        maze,
        env,
        seed,
        cfg,
        candidates,
        best,
        best_dir: _best_dir,
        best_policy,
        best_meta,
        mut kind,
        mut eval_episodes,
    } = *plan;
    let maze = &maze;
    let id = record.id;
    let best_eval = candidates[best].eval;
    let source = (candidates[best].domain, candidates[best].gc_version);
    let (mut served_policy, mut served_meta, mut served) = (best_policy, best_meta, best_eval);
    let (mut train_updates, mut train_seconds) = (0, 0.0);
    let mut from = Some(source);
    match (kind, trained) {
        (DomainDecisionKind::ZeroShot, _) => {}
        (_, None) => {
            return Err(AdaptError::Config {
                origin: format!("domain {id} (map {})", maze.name()),
                reason: format!("the {kind} decision needs a trained policy and got none"),
            });
        }
        (_, Some(t)) => {
            let transfer = kind == DomainDecisionKind::Transfer;
            let eval = evaluate_domain(&t.policy, maze, &env, &cfg, seed)?;
            eval_episodes += u64::from(eval.episodes);
            train_updates = t.updates;
            train_seconds = t.wall_secs as f32;
            tracing::info!(domain = %id, decision = %kind, before = best_eval.success_rate, after = eval.success_rate, seconds = t.wall_secs, "trained a GC policy for a new domain");
            if eval.success_rate >= best_eval.success_rate {
                (served_policy, served_meta, served) = (t.policy, t.meta, eval);
                if !transfer {
                    from = None;
                }
            } else {
                tracing::warn!(domain = %id, trained = eval.success_rate, best = best_eval.success_rate, "the trained policy measures below the best stored one: that one serves the domain");
                kind = DomainDecisionKind::ZeroShot;
            }
        }
    }
    if kind == DomainDecisionKind::ZeroShot {
        served_meta = gdgr_learn::for_domain(
            &served_meta,
            maze,
            &env,
            &format!(
                "served zero-shot on map {} from GC v{} of domain {}",
                maze.name(),
                source.1,
                source.0
            ),
        );
    }
    // 4. the domain's GC version and the decision, in the store
    let weights = gdgr_learn::pack_policy(&served_policy, &served_meta)?;
    store.put_domain(&record)?;
    let training = serde_json::json!({
        "domain_decision": kind.name(),
        "source": from.map(|(d, v)| format!("{d} v{v}")),
        "updates": served_meta.updates,
        "train_updates": train_updates,
        "train_seconds": train_seconds,
        "command": served_meta.command,
    });
    let version = store.put_gc_policy(id, &weights, &training, Some(served))?;
    let decision = DomainDecision {
        domain: id,
        kind,
        gc_version: version,
        source: from,
        candidates,
        served,
        train_updates,
        train_seconds,
        decided_in_s: t0.elapsed().as_secs_f32(),
        decided_at_ms: now_ms(),
    };
    store.put_domain_decision(&decision)?;
    tracing::info!(domain = %id, map = maze.name(), decision = %kind, version, success = served.success_rate, seconds = decision.decided_in_s, "domain adapted");
    Ok(DomainOutcome {
        domain: id,
        cache_hit: false,
        gc_version: version,
        decision: Some(decision),
        eval_episodes,
        elapsed_s: t0.elapsed().as_secs_f32(),
    })
}
