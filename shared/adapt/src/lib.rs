//! gdgr-adapt: DomainAdaptationPhase and GoalsAdaptationPhase (Elhadad & Mirsky, Algorithm 2) on
//! the information-state store, in process, without IPC (the `gdgr-adapter` service and
//! `gdgr adapt` are thin shells over it).
//!
//! * [`Adapter::domain_adaptation`] (DomainAdaptationPhase): the domain of the GC policy folder is
//!   put in the store and the policy imported as a GC version unless the store already holds
//!   those weights.
//! * [`Adapter::goals_adaptation`] (GoalsAdaptationPhase), for each goal of a task:
//!   1. a goal outside the map or inside a wall is refused ([`RefusalReason`]); the others proceed;
//!   2. a cached goal policy (same domain, same GC version, goal within `cache_tolerance_m`) or a
//!      cached evaluation at or above the threshold is a **cache hit**: no rollouts;
//!   3. otherwise the GC policy is evaluated on every such goal of the task from K sampled free
//!      starts, all in one batched run ([`evaluate_goals`]); success >= threshold is
//!      **zero-shot**;
//!   4. below it, a copy of the GC policy is **fine-tuned** on the goal with SAC + HER
//!      ([`gdgr_learn::fine_tune`]) for the budget, re-evaluated, and stored with its measured
//!      success.
//!
//!   Every decision carries its evidence (success rate, episodes, mean steps, time, policy id);
//!   evaluations and goal policies go into the store as soon as they are measured, so the next
//!   task hits the cache even before this task's outcome is written.

#![forbid(unsafe_code)]

pub mod config;
pub mod domain;
pub mod error;
pub mod observers;

use std::path::Path;
use std::time::Instant;

use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_learn::{FineTuneSpec, Policy, PolicyMeta, Progress};
use gdgr_sim::BatchEnv;
use gdgr_store::{
    DecisionKind, DomainId, DomainRecord, Experience, ExperienceSource, GoalDecision, GoalEval,
    GoalPolicy, GoalPolicyMeta, PolicyEval, RefusalReason, Store, goal_policy_id, now_ms,
};

pub use config::AdaptConfig;
pub use domain::{
    DomainJob, DomainOutcome, DomainPlan, DomainStart, JobResult, Trained, domain_adaptation,
    evaluate_domain, load_job_result, measure_domain, run_domain_job, store_domain,
};
pub use error::{AdaptError, Result};

/// Per-task overrides (all `None`: the config's values).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TaskOptions {
    pub success_threshold: Option<f32>,
    pub eval_episodes: Option<u32>,
    pub fine_tune_updates: Option<u64>,
    pub no_fine_tune: bool,
    pub no_cache: bool,
}

/// The decision on one goal, with its evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalOutcome {
    pub goal: Goal,
    pub kind: DecisionKind,
    /// Why the goal was refused: set exactly when `kind` is [`DecisionKind::Refused`]. This
    /// crate refuses with `OutOfBounds`, `InWall`, `FineTuneForbidden` and `Internal` (a store
    /// or learner failure on this goal; see the note and the log).
    pub refusal: Option<RefusalReason>,
    /// Measured success rate of the policy serving the goal (0 when refused unmeasured).
    pub success_rate: f32,
    pub episodes: u32,
    pub mean_steps: f32,
    pub elapsed_s: f32,
    /// 0 = the GC policy; otherwise the stored goal policy's id ([`goal_policy_id`]).
    pub policy_id: u64,
    /// The GC policy's success before fine-tuning (fine-tuned goals).
    pub success_before: Option<f32>,
    /// Fine-tune budget spent, gradient updates (fine-tuned goals).
    pub fine_tune_updates: u64,
    pub note: String,
}

impl GoalOutcome {
    /// The store's record of this decision.
    pub fn decision(&self) -> GoalDecision {
        GoalDecision {
            goal: self.goal,
            kind: self.kind,
            refusal: self.refusal,
            success_rate: self.success_rate,
            episodes: self.episodes,
            mean_steps: self.mean_steps,
            elapsed_s: self.elapsed_s,
            note: self.note.clone(),
        }
    }
}

/// The result of adapting one task.
#[derive(Debug, Clone)]
pub struct TaskAdaptation {
    pub goals: Vec<GoalOutcome>,
    /// The goal evaluations measured for this task (already in the store's cache).
    pub new_evals: Vec<GoalEval>,
    /// Summaries of the episodes run (no states).
    pub experiences: Vec<Experience>,
    pub elapsed_s: f32,
}

/// Counters of the work done (the tests check that a cache hit runs no rollouts).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdaptStats {
    /// Evaluation episodes run.
    pub eval_rollouts: u64,
    /// Fine-tunes run.
    pub fine_tunes: u64,
    /// Goals answered from the cache.
    pub cache_hits: u64,
}

/// One goal's evaluation: summary plus per-episode outcomes.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalRun {
    pub eval: PolicyEval,
    /// (start, steps, success) per episode.
    pub episodes: Vec<([f32; 2], u32, bool)>,
}

/// Why `goal` cannot be a goal of `maze`, if it cannot.
pub fn check_goal(maze: &Maze, goal: Goal) -> Option<(RefusalReason, String)> {
    let p = goal.0;
    match maze.world_to_cell(p) {
        None => Some((
            RefusalReason::OutOfBounds,
            format!(
                "goal {goal} is outside the {}x{} map {} (x and y within +-{:.1} m)",
                maze.width(),
                maze.height(),
                maze.name(),
                maze.bounds().1[0]
            ),
        )),
        Some(c) if maze.is_wall(c) => Some((
            RefusalReason::InWall,
            format!(
                "goal {goal} is inside a wall (cell {c}) of map {}",
                maze.name()
            ),
        )),
        Some(_) => None,
    }
}

/// Evaluates `policy` on each goal from `k` sampled free starts, all goals in one batched run
/// (one actor forward per step over the worlds still running, deterministic actions, a world
/// stops at success or after `max_steps`). Starts are drawn per `env`'s start rule (random free
/// cell plus noise, more than 0.5 m from the goal), world `i` from stream `i` of `seed`.
pub fn evaluate_goals(
    policy: &Policy,
    maze: &Maze,
    env: &EnvConfig,
    goals: &[Goal],
    k: u32,
    max_steps: u32,
    seed: u64,
) -> Result<Vec<GoalRun>> {
    if goals.is_empty() {
        return Ok(Vec::new());
    }
    let k = k.max(1) as usize;
    let n = goals.len() * k;
    let cfg = EnvConfig {
        terminate_on_success: true,
        max_episode_steps: max_steps.max(1),
        ..env.clone()
    };
    let sim = |e: gdgr_sim::SimError| AdaptError::Sim(e.to_string());
    let mut envs = BatchEnv::new(maze, cfg, n, seed).map_err(sim)?;
    envs.set_auto_reset(false);
    for (i, g) in goals.iter().enumerate() {
        for j in 0..k {
            envs.reset_world(i * k + j, None, Some(g.0)).map_err(sim)?;
        }
    }
    let starts: Vec<[f32; 2]> = envs
        .observations()
        .iter()
        .map(|o| [o.observation[0], o.observation[1]])
        .collect();
    let mut steps = vec![0u32; n];
    let mut success = vec![false; n];
    let mut active: Vec<usize> = (0..n).collect();
    let mut actions = vec![[0.0f32; 2]; n];
    let (mut o, mut g) = (Vec::with_capacity(n), Vec::with_capacity(n));
    while !active.is_empty() {
        let obs = envs.observations();
        o.clear();
        g.clear();
        for &i in &active {
            o.push(obs[i].observation);
            g.push(obs[i].desired_goal);
        }
        let acts = policy.act(&o, &g);
        actions.iter_mut().for_each(|a| *a = [0.0, 0.0]);
        for (a, &i) in acts.iter().zip(&active) {
            actions[i] = *a;
        }
        let results = envs.step(&actions).map_err(sim)?;
        active.retain(|&i| {
            let r = &results[i];
            steps[i] += 1;
            if r.terminated || r.truncated {
                success[i] = r.success;
                false
            } else {
                true
            }
        });
    }
    Ok((0..goals.len())
        .map(|gi| {
            let eps: Vec<_> = (gi * k..(gi + 1) * k)
                .map(|i| (starts[i], steps[i], success[i]))
                .collect();
            let ok = eps.iter().filter(|e| e.2).count();
            GoalRun {
                eval: PolicyEval {
                    success_rate: ok as f32 / k as f32,
                    mean_steps: eps.iter().map(|e| e.1 as f32).sum::<f32>() / k as f32,
                    episodes: k as u32,
                },
                episodes: eps,
            }
        })
        .collect())
}

pub(crate) fn derive_seed(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The goal-adaptation worker's state: the domain, the GC policy in use, the settings.
pub struct Adapter {
    pub cfg: AdaptConfig,
    pub maze: Maze,
    /// The GC policy's environment settings (random goals); evaluations use them.
    pub env: EnvConfig,
    pub domain: DomainId,
    pub gc_version: u32,
    pub gc: Policy,
    pub gc_meta: PolicyMeta,
    /// The packed GC policy (what the store holds as its weights).
    pub gc_weights: Vec<u8>,
    /// The GC policy folder (fine-tunes warm-start from it; it must stay in place).
    pub gc_dir: std::path::PathBuf,
    /// Whether policy id 0 of the exports (`gdgr_store::export_dir(state, 0)`, the recognizer's
    /// default GC policy) is this adapter's: the adapter of the imported `--policy` domain.
    /// Every adapter also exports its domain's folder ([`Adapter::export_domain`]).
    pub primary: bool,
    pub stats: AdaptStats,
    /// Tasks adapted by this adapter (varies the evaluation seed).
    tasks: u64,
}

impl std::fmt::Debug for Adapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adapter")
            .field("maze", &self.maze.name())
            .field("domain", &self.domain)
            .field("gc_version", &self.gc_version)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Puts the domain of the policy `meta` describes into the store and imports `weights` (its
/// packed folder) as a GC version unless the store holds those weights already, with the
/// domain's `Imported` decision when it has none; `source` names the policy in the store's
/// training record and in errors. Returns its maze, domain and GC version.
pub fn import_policy(
    store: &Store,
    source: &str,
    meta: &PolicyMeta,
    weights: &[u8],
) -> Result<(Maze, DomainId, u32)> {
    let maze = Maze::parse(&meta.map, &meta.maze_ascii)?;
    meta.check_matches(&maze, &meta.env)
        .map_err(|e| AdaptError::Policy {
            path: source.to_string(),
            source: e,
        })?;
    let domain = DomainRecord::new(&maze, &meta.env);
    if store.domain(domain.id)?.is_none() {
        store.put_domain(&domain)?;
    }
    let eval = meta.evaluation.map(|e| PolicyEval {
        success_rate: e.success_rate,
        mean_steps: e.mean_steps,
        episodes: e.episodes as u32,
    });
    let training = serde_json::json!({
        "source": source,
        "updates": meta.updates,
        "env_steps": meta.env_steps,
        "wall_secs": meta.wall_secs,
        "seed": meta.seed,
        "git_commit": meta.git_commit,
        "command": meta.command,
    });
    let (gc_version, imported) =
        store.import_gc_policy_if_absent(domain.id, weights, &training, eval)?;
    if imported {
        tracing::info!(domain = %domain.id, version = gc_version, policy = %source, "imported the GC policy into the store");
    }
    if store.domain_decision(domain.id)?.is_none() {
        // DomainAdaptationPhase's record for the domain the imported policy was trained
        // for (also for a store written before decisions were recorded).
        store.put_domain_decision(&gdgr_store::DomainDecision {
            domain: domain.id,
            kind: gdgr_store::DomainDecisionKind::Imported,
            gc_version,
            source: None,
            candidates: Vec::new(),
            served: eval.unwrap_or(PolicyEval {
                success_rate: 0.0,
                mean_steps: 0.0,
                episodes: 0,
            }),
            train_updates: meta.updates,
            train_seconds: meta.wall_secs as f32,
            decided_in_s: 0.0,
            decided_at_ms: now_ms(),
        })?;
    }
    Ok((maze, domain.id, gc_version))
}

impl Adapter {
    /// DomainAdaptationPhase: loads the GC policy folder `policy_dir`, puts its domain in the
    /// store and imports it as a GC version unless the store holds those weights already.
    pub fn domain_adaptation(store: &Store, policy_dir: &Path, cfg: AdaptConfig) -> Result<Self> {
        cfg.validate("adapter settings")?;
        let perr = |source| AdaptError::Policy {
            path: policy_dir.display().to_string(),
            source,
        };
        let (gc, meta) = Policy::load(policy_dir).map_err(perr)?;
        let weights = gdgr_learn::pack_policy_dir(policy_dir).map_err(perr)?;
        let (maze, domain, gc_version) =
            import_policy(store, &policy_dir.display().to_string(), &meta, &weights)?;
        Ok(Self {
            cfg,
            env: meta.env.clone(),
            maze,
            domain,
            gc_version,
            gc,
            gc_meta: meta,
            gc_weights: weights,
            gc_dir: policy_dir.to_path_buf(),
            primary: true,
            stats: AdaptStats::default(),
            tasks: 0,
        })
    }

    /// The adapter of a domain the store holds a GC policy for (after [`domain_adaptation`]):
    /// its newest version, exported with the domain's map to
    /// [`gdgr_store::domain_export_dir`] under `state` (fine-tunes warm-start from there).
    pub fn for_domain(
        store: &Store,
        state: &Path,
        domain: DomainId,
        cfg: AdaptConfig,
    ) -> Result<Self> {
        cfg.validate("adapter settings")?;
        let gc = store.latest_gc(domain)?.ok_or_else(|| {
            AdaptError::Store(gdgr_store::StoreError::Invalid {
                what: "domain",
                reason: format!("domain {domain} has no GC policy in the store"),
            })
        })?;
        let weights = store
            .gc_weights(domain, gc.version)?
            .ok_or(AdaptError::Store(gdgr_store::StoreError::UnknownGc {
                domain,
                version: gc.version,
            }))?;
        let dir = write_domain_export(state, domain, &weights)?;
        let perr = |source| AdaptError::Policy {
            path: dir.display().to_string(),
            source,
        };
        let (policy, meta) = Policy::load(&dir).map_err(perr)?;
        let maze = Maze::parse(&meta.map, &meta.maze_ascii)?;
        meta.check_matches(&maze, &meta.env).map_err(perr)?;
        Ok(Self {
            cfg,
            env: meta.env.clone(),
            maze,
            domain,
            gc_version: gc.version,
            gc: policy,
            gc_meta: meta,
            gc_weights: weights,
            gc_dir: dir,
            primary: false,
            stats: AdaptStats::default(),
            tasks: 0,
        })
    }

    /// Exports this domain's GC policy and map to [`gdgr_store::domain_export_dir`] (the
    /// recognizer and the simulator read a task's domain there) unless already there.
    pub fn export_domain(&self, state: &Path) -> Result<std::path::PathBuf> {
        write_domain_export(state, self.domain, &self.gc_weights)
    }

    /// GoalsAdaptationPhase for one task's goals (see the crate docs). Refused goals do not stop
    /// the others; a store or learner failure on one goal refuses that goal as `Internal`.
    /// `observer(goal_index, progress)` sees each fine-tune's progress.
    pub fn goals_adaptation(
        &mut self,
        store: &Store,
        goals: &[Goal],
        opts: TaskOptions,
        observer: &mut dyn FnMut(usize, &Progress),
    ) -> Result<TaskAdaptation> {
        let t_task = Instant::now();
        self.tasks += 1;
        let threshold = opts.success_threshold.unwrap_or(self.cfg.success_threshold);
        let k = opts.eval_episodes.unwrap_or(self.cfg.eval_episodes).max(1);
        let tol = self.cfg.cache_tolerance_m;
        let mut out: Vec<Option<GoalOutcome>> = vec![None; goals.len()];
        let blank = |goal: Goal| GoalOutcome {
            goal,
            kind: DecisionKind::Refused,
            refusal: None,
            success_rate: 0.0,
            episodes: 0,
            mean_steps: 0.0,
            elapsed_s: 0.0,
            policy_id: 0,
            success_before: None,
            fine_tune_updates: 0,
            note: String::new(),
        };
        // 1. refusals, 2. cache
        let mut to_eval = Vec::new();
        let mut to_tune: Vec<(usize, PolicyEval)> = Vec::new();
        for (i, &goal) in goals.iter().enumerate() {
            let t0 = Instant::now();
            if let Some((r, why)) = check_goal(&self.maze, goal) {
                tracing::warn!(goal = %goal, reason = %why, "refusing a goal");
                out[i] = Some(GoalOutcome {
                    refusal: Some(r),
                    note: why,
                    ..blank(goal)
                });
                continue;
            }
            if opts.no_cache {
                to_eval.push(i);
                continue;
            }
            if let Some(p) = store.find_goal_policy(self.domain, self.gc_version, goal, tol)? {
                self.stats.cache_hits += 1;
                let m = &p.record;
                out[i] = Some(GoalOutcome {
                    kind: DecisionKind::CacheHit,
                    success_rate: m.success_after,
                    episodes: m.eval_episodes,
                    mean_steps: m.mean_steps_after,
                    elapsed_s: t0.elapsed().as_secs_f32(),
                    policy_id: goal_policy_id(m),
                    success_before: Some(m.success_before),
                    note: format!(
                        "cached goal policy fine-tuned for {} at {:.3} m (success {:.2} -> {:.2})",
                        m.goal, p.distance_m, m.success_before, m.success_after
                    ),
                    ..blank(goal)
                });
                continue;
            }
            match store.find_goal_eval(self.domain, self.gc_version, goal, tol)? {
                Some(e) if e.record.eval.success_rate >= threshold => {
                    self.stats.cache_hits += 1;
                    let ev = e.record.eval;
                    out[i] = Some(GoalOutcome {
                        kind: DecisionKind::CacheHit,
                        success_rate: ev.success_rate,
                        episodes: ev.episodes,
                        mean_steps: ev.mean_steps,
                        elapsed_s: t0.elapsed().as_secs_f32(),
                        note: format!(
                            "cached evaluation of GC v{} for {} at {:.3} m",
                            self.gc_version, e.record.goal, e.distance_m
                        ),
                        ..blank(goal)
                    });
                }
                // measured before and too low: straight to fine-tuning, no re-evaluation
                Some(e) => to_tune.push((i, e.record.eval)),
                None => to_eval.push(i),
            }
        }
        // 3. one batched evaluation of every goal still unknown
        let mut new_evals = Vec::new();
        let mut experiences = Vec::new();
        if !to_eval.is_empty() {
            let t0 = Instant::now();
            let gs: Vec<Goal> = to_eval.iter().map(|&i| goals[i]).collect();
            let seed = derive_seed(self.cfg.seed, self.tasks);
            let runs = evaluate_goals(
                &self.gc,
                &self.maze,
                &self.env,
                &gs,
                k,
                self.cfg.eval_max_steps,
                seed,
            )?;
            self.stats.eval_rollouts += (gs.len() * k as usize) as u64;
            let dt = t0.elapsed().as_secs_f32();
            let share = dt / gs.len() as f32;
            for (&i, run) in to_eval.iter().zip(&runs) {
                let goal = goals[i];
                let ge = GoalEval::new(self.domain, self.gc_version, goal, run.eval, share);
                store.put_goal_eval(&ge)?;
                new_evals.push(ge);
                experiences.extend(run.episodes.iter().map(|&(s, n, ok)| Experience {
                    domain: self.domain,
                    goal,
                    start: s,
                    steps: n,
                    success: ok,
                    source: ExperienceSource::Evaluation,
                    states: Vec::new(),
                    source_task: None,
                }));
                if run.eval.success_rate >= threshold {
                    out[i] = Some(GoalOutcome {
                        kind: DecisionKind::ZeroShot,
                        success_rate: run.eval.success_rate,
                        episodes: run.eval.episodes,
                        mean_steps: run.eval.mean_steps,
                        elapsed_s: share,
                        note: format!("GC v{} evaluated from {k} starts", self.gc_version),
                        ..blank(goal)
                    });
                } else {
                    to_tune.push((i, run.eval));
                }
            }
        }
        // 4. fine-tune what is below the threshold
        to_tune.sort_by_key(|t| t.0);
        for (i, before) in to_tune {
            let goal = goals[i];
            let t0 = Instant::now();
            if opts.no_fine_tune {
                out[i] = Some(GoalOutcome {
                    refusal: Some(RefusalReason::FineTuneForbidden),
                    success_rate: before.success_rate,
                    episodes: before.episodes,
                    mean_steps: before.mean_steps,
                    success_before: Some(before.success_rate),
                    note: format!(
                        "GC success {:.2} < threshold {threshold:.2} and the task forbids fine-tuning",
                        before.success_rate
                    ),
                    ..blank(goal)
                });
                continue;
            }
            let updates = opts
                .fine_tune_updates
                .unwrap_or(self.cfg.fine_tune_updates)
                .max(1);
            match self.fine_tune_goal(store, i, goal, before, updates, k, observer) {
                Ok(o) => {
                    experiences.extend(o.1);
                    out[i] = Some(GoalOutcome {
                        elapsed_s: t0.elapsed().as_secs_f32(),
                        ..o.0
                    });
                }
                Err(e) => {
                    tracing::error!(goal = %goal, error = %e, "fine-tuning failed");
                    out[i] = Some(GoalOutcome {
                        refusal: Some(RefusalReason::Internal),
                        success_before: Some(before.success_rate),
                        elapsed_s: t0.elapsed().as_secs_f32(),
                        note: format!("fine-tuning failed: {e}"),
                        ..blank(goal)
                    });
                }
            }
        }
        Ok(TaskAdaptation {
            goals: out
                .into_iter()
                .map(|o| o.expect("every goal was decided"))
                .collect(),
            new_evals,
            experiences,
            elapsed_s: t_task.elapsed().as_secs_f32(),
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn fine_tune_goal(
        &mut self,
        store: &Store,
        index: usize,
        goal: Goal,
        before: PolicyEval,
        updates: u64,
        k: u32,
        observer: &mut dyn FnMut(usize, &Progress),
    ) -> Result<(GoalOutcome, Vec<Experience>)> {
        let spec = FineTuneSpec {
            updates,
            learning_starts: self.cfg.fine_tune_learning_starts,
            num_envs: self.cfg.fine_tune_num_envs,
            buffer_size: self.cfg.fine_tune_buffer_size,
            seed: derive_seed(self.cfg.seed, 0x1000 + self.tasks * 64 + index as u64),
        };
        tracing::info!(goal = %goal, before = before.success_rate, updates, "fine-tuning the GC policy on a goal");
        let (tuned, meta, report) = gdgr_learn::fine_tune(
            &self.gc_dir,
            &self.gc_meta,
            &self.maze,
            goal.0,
            &spec,
            &mut |p| observer(index, p),
        )?;
        self.stats.fine_tunes += 1;
        let seed = derive_seed(self.cfg.seed, 0x2000 + self.tasks * 64 + index as u64);
        let run = evaluate_goals(
            &tuned,
            &self.maze,
            &self.env,
            &[goal],
            k,
            self.cfg.eval_max_steps,
            seed,
        )?
        .remove(0);
        self.stats.eval_rollouts += u64::from(k);
        let weights = gdgr_learn::pack_policy(&tuned, &meta)?;
        let gp = GoalPolicy {
            meta: GoalPolicyMeta {
                domain: self.domain,
                parent_gc_version: self.gc_version,
                goal,
                budget_updates: report.updates,
                success_before: before.success_rate,
                success_after: run.eval.success_rate,
                eval_episodes: run.eval.episodes,
                mean_steps_after: run.eval.mean_steps,
                train_seconds: report.wall_secs as f32,
                created_at_ms: now_ms(),
                weights_len: 0,
                weights_digest: 0,
                source_task: None,
            },
            weights,
        };
        store.put_goal_policy(&gp)?;
        let id = goal_policy_id(&GoalPolicyMeta {
            weights_digest: gdgr_store::weights_digest(&gp.weights),
            ..gp.meta.clone()
        });
        let exps = run
            .episodes
            .iter()
            .map(|&(s, n, ok)| Experience {
                domain: self.domain,
                goal,
                start: s,
                steps: n,
                success: ok,
                source: ExperienceSource::FineTuning,
                states: Vec::new(),
                source_task: None,
            })
            .collect();
        Ok((
            GoalOutcome {
                goal,
                kind: DecisionKind::FineTuned,
                refusal: None,
                success_rate: run.eval.success_rate,
                episodes: run.eval.episodes,
                mean_steps: run.eval.mean_steps,
                elapsed_s: 0.0,
                policy_id: id,
                success_before: Some(before.success_rate),
                fine_tune_updates: report.updates,
                note: format!(
                    "fine-tuned {} updates ({} env steps, {:.1} s): success {:.2} -> {:.2}",
                    report.updates,
                    report.env_steps,
                    report.wall_secs,
                    before.success_rate,
                    run.eval.success_rate
                ),
            },
            exps,
        ))
    }

    /// Writes the policy folder of `policy_id` (0 = this adapter's GC policy: only the primary
    /// adapter writes it; the others' is their domain folder) at
    /// [`gdgr_store::export_dir`] under `state` unless it is there with the same content.
    pub fn export(
        &self,
        store: &Store,
        state: &Path,
        policy_id: u64,
    ) -> Result<std::path::PathBuf> {
        if policy_id == 0 && !self.primary {
            return self.export_domain(state);
        }
        let dir = gdgr_store::export_dir(state, policy_id);
        let (bytes, digest) = if policy_id == 0 {
            (
                self.gc_weights.clone(),
                gdgr_store::weights_digest(&self.gc_weights),
            )
        } else {
            let meta = store.goal_policy_by_id(policy_id)?.ok_or_else(|| {
                AdaptError::Store(gdgr_store::StoreError::Invalid {
                    what: "policy id",
                    reason: format!("no goal policy with id {policy_id} in the store"),
                })
            })?;
            let w = store.goal_policy_weights(&meta)?.ok_or_else(|| {
                AdaptError::Store(gdgr_store::StoreError::Invalid {
                    what: "policy id",
                    reason: format!("goal policy {policy_id} has no weights"),
                })
            })?;
            let d = meta.weights_digest;
            (w, d)
        };
        write_policy_export(&dir, &bytes, digest)?;
        Ok(dir)
    }
}

fn io_error(path: &Path, e: std::io::Error) -> AdaptError {
    AdaptError::Learn(gdgr_learn::LearnError::Io {
        path: path.display().to_string(),
        source: e,
    })
}

/// Unpacks a packed policy into `dir` unless its `DIGEST` stamp says it is there already.
fn write_policy_export(dir: &Path, bytes: &[u8], digest: u64) -> Result<()> {
    let stamp = dir.join("DIGEST");
    let want = format!("{digest:016x}\n");
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(want.as_str())
        && dir.join("policy.json").exists()
    {
        return Ok(());
    }
    gdgr_learn::unpack_policy_to_dir(bytes, dir)?;
    std::fs::write(&stamp, want).map_err(|e| io_error(&stamp, e))
}

/// The domain folder: the GC policy serving `domain` and its map (`maze.txt`, from the policy's
/// metadata, which names the domain).
fn write_domain_export(
    state: &Path,
    domain: DomainId,
    weights: &[u8],
) -> Result<std::path::PathBuf> {
    let dir = gdgr_store::domain_export_dir(state, domain);
    write_policy_export(&dir, weights, gdgr_store::weights_digest(weights))?;
    let meta: PolicyMeta = {
        let p = dir.join("policy.json");
        let text = std::fs::read_to_string(&p).map_err(|e| io_error(&p, e))?;
        serde_json::from_str(&text).map_err(|e| AdaptError::Config {
            origin: p.display().to_string(),
            reason: e.to_string(),
        })?
    };
    let maze_file = dir.join(gdgr_store::DOMAIN_MAZE_FILE);
    if std::fs::read_to_string(&maze_file).ok().as_deref() != Some(meta.maze_ascii.as_str()) {
        std::fs::write(&maze_file, &meta.maze_ascii).map_err(|e| io_error(&maze_file, e))?;
    }
    Ok(dir)
}
