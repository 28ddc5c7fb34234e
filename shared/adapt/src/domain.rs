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
/// unless the store holds it already ([`crate::Adapter::domain_adaptation`], the one import).
/// The default folder ([`gdgr_learn::TRANSFER_POLICY_DIR`]) missing from the working directory
/// is skipped with a warning; any other folder without a `policy.json` is an error naming it.
pub fn import_candidates(store: &Store, cfg: &AdaptConfig) -> Result<()> {
    for dir in &cfg.domain_candidates {
        let path = Path::new(dir);
        if !path.join("policy.json").is_file() {
            if dir == gdgr_learn::TRANSFER_POLICY_DIR {
                tracing::warn!(folder = %dir, "the transferable policy is not in the working directory: new domains are decided without it");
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

/// DomainAdaptationPhase for the domain of `maze` under `env` (see the module docs).
/// `progress` sees a training run's progress (transfer or from scratch).
pub fn domain_adaptation(
    store: &Store,
    maze: &Maze,
    env: &EnvConfig,
    cfg: &AdaptConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<DomainOutcome> {
    let t0 = Instant::now();
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..env.clone()
    };
    let record = DomainRecord::new(maze, &env);
    let id = record.id;
    if let Some(gc) = store.latest_gc(id)? {
        return Ok(DomainOutcome {
            domain: id,
            cache_hit: true,
            gc_version: gc.version,
            decision: store.domain_decision(id)?,
            eval_episodes: 0,
            elapsed_s: t0.elapsed().as_secs_f32(),
        });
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
    let best_eval = candidates[bi].eval;
    let source = (candidates[bi].domain, candidates[bi].gc_version);
    // 3. decide by the measured success
    let mut kind = if best_eval.success_rate >= cfg.domain_serve_success {
        DomainDecisionKind::ZeroShot
    } else if best_eval.success_rate >= cfg.domain_transfer_success {
        DomainDecisionKind::Transfer
    } else {
        DomainDecisionKind::FromScratch
    };
    let (mut served_policy, mut served_meta, mut served) = (best_policy, best_meta, best_eval);
    let (mut train_updates, mut train_seconds) = (0, 0.0);
    let mut from = Some(source);
    if kind != DomainDecisionKind::ZeroShot {
        let transfer = kind == DomainDecisionKind::Transfer;
        let spec = FineTuneSpec {
            updates: if transfer {
                cfg.domain_transfer_updates
            } else {
                cfg.domain_scratch_updates
            },
            learning_starts: cfg.domain_learning_starts,
            num_envs: cfg.domain_num_envs,
            buffer_size: cfg.domain_buffer_size,
            seed: derive_seed(seed, 0x7a11),
        };
        tracing::info!(domain = %id, map = maze.name(), decision = %kind, best = best_eval.success_rate, updates = spec.updates, "training a GC policy for a new domain");
        let learner: LearnerConfig = served_meta.config.clone();
        let (policy, meta, report) = gdgr_learn::train_for_domain(
            transfer.then_some((best_dir.0.as_path(), &served_meta)),
            &learner,
            maze,
            &env,
            &spec,
            progress,
        )?;
        let eval = evaluate_domain(&policy, maze, &env, cfg, seed)?;
        eval_episodes += u64::from(eval.episodes);
        train_updates = report.updates;
        train_seconds = report.wall_secs as f32;
        tracing::info!(domain = %id, decision = %kind, before = best_eval.success_rate, after = eval.success_rate, seconds = report.wall_secs, "trained a GC policy for a new domain");
        if eval.success_rate >= best_eval.success_rate {
            (served_policy, served_meta, served) = (policy, meta, eval);
            if !transfer {
                from = None;
            }
        } else {
            tracing::warn!(domain = %id, trained = eval.success_rate, best = best_eval.success_rate, "the trained policy measures below the best stored one: that one serves the domain");
            kind = DomainDecisionKind::ZeroShot;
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
