//! Drives one task through the running services: GoalsAdaptationPhase on `adapt`, the
//! recognizer on `recognize`, the observed agent on `agent`, then follows `posterior/<task>`
//! (and `feed/<task>` for the trajectory) until the final posterior.
//!
//! Every stage is retried: a service that crashes mid-request drops it (the client sees
//! `NoResponse`), the supervisor restarts it, and the next attempt starts the task afresh under
//! a new task id, so an acknowledged outcome is never overwritten by a half-done one.

use std::time::{Duration, Instant};

use anyhow::Context;
use gdgr_core::Settling;
use gdgr_msg::{
    AdaptationReply, AgentKind, AgentRequest, Client, GrTask, GrTaskOptions, Message, ProcessState,
    RecognitionTask, RequestStatus, TaskAck,
};
use gdgr_service::Runtime;
use gdgr_service::request::Ask;
use serde::Serialize;

use crate::config::{AgentConfig, AgentKindName, Timeouts};
use crate::plan::PlannedTask;

/// Task ids of one attempt of one task: `base + index * ATTEMPT_STRIDE + attempt`.
pub const ATTEMPT_STRIDE: u64 = 16;

/// What the adaptation worker decided for one goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DecisionRow {
    pub kind: gdgr_core::DecisionKind,
    /// Why the goal was refused (`None` unless `kind` is `Refused`); JSON spells its name.
    pub refusal: Option<gdgr_core::RefusalReason>,
    pub success_rate: f32,
    pub episodes: u32,
    pub mean_steps: f32,
    pub millis: f64,
    pub policy_id: u64,
}

/// DomainAdaptationPhase's decision for the task's domain, as the adapter replied.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DomainRow {
    /// imported, zero_shot, transfer, from_scratch, or none.
    pub decision: String,
    /// The domain was known (its stored policy: nothing measured or trained now).
    pub cache_hit: bool,
    /// The serving policy's measured success on the domain.
    pub success_rate: f32,
    /// The best stored policy's zero-shot success when the domain was decided.
    pub best_zero_shot: f32,
    pub train_updates: u64,
    pub eval_episodes: u32,
    pub millis: f64,
    /// Where the domain's policy was trained: `learner`, `adapter` or `-` (nothing trained
    /// while this task waited).
    pub trainer: String,
    /// Seconds this task waited for its domain's training (pending replies), 0 if none.
    pub wait_secs: f64,
}

impl DomainRow {
    pub fn of(r: &gdgr_msg::DomainReport) -> Self {
        Self {
            decision: r.decision_name().to_string(),
            cache_hit: r.cache_hit == 1,
            success_rate: r.success_rate,
            best_zero_shot: r.best_zero_shot,
            train_updates: r.train_updates,
            eval_episodes: r.eval_episodes,
            millis: r.elapsed_micros as f64 / 1e3,
            trainer: r.trainer_name().to_string(),
            wait_secs: 0.0,
        }
    }
}

/// One task's result.
#[derive(Debug, Clone, Serialize)]
pub struct TaskResult {
    pub task: PlannedTask,
    /// The domain's decision (`None` until the adapter replied).
    pub domain: Option<DomainRow>,
    /// The id of the attempt that finished (or of the last attempt).
    pub task_id: u64,
    pub attempts: u32,
    pub decisions: Vec<DecisionRow>,
    /// Adaptation request to reply, seconds ("time to ready").
    pub ready_secs: f64,
    pub recognized: Option<usize>,
    pub confidence: Option<f32>,
    pub correct: bool,
    /// Fraction of the received posteriors needed for the true goal to stay on top for good,
    /// counting the one that put it there ([`settled_fraction`]; 1.0 if it never settled there).
    pub settled_fraction: Option<f64>,
    /// Whether the true goal was on top after each [`PREFIX_LEVELS`] fraction of the trace (by
    /// step: the last posterior at or before that step); empty if the task failed.
    pub prefix_correct: Vec<bool>,
    /// Posteriors received: (step, probabilities).
    pub history: Vec<(u64, Vec<f32>)>,
    /// The observed positions, from the live feed.
    pub trajectory: Vec<[f32; 2]>,
    pub wall_secs: f64,
    pub error: Option<String>,
}

/// The ports the job talks through.
pub struct Services {
    adapt: Client<GrTask, AdaptationReply>,
    recognize: Client<RecognitionTask, TaskAck>,
    agent: Client<AgentRequest, TaskAck>,
}

impl Services {
    pub fn open(rt: &Runtime) -> anyhow::Result<Self> {
        let ep = rt.endpoints();
        Ok(Self {
            adapt: ep.adapt_client().context("opening the adapt service")?,
            recognize: ep
                .recognize_client()
                .context("opening the recognize service")?,
            agent: ep.agent_client().context("opening the agent service")?,
        })
    }
}

/// Sends `req` until a valid response arrives or `timeout` passes, beating meanwhile and
/// sending again when a restarting server dropped it.
fn request<Req: Message, Resp: Message>(
    rt: &mut Runtime,
    client: &Client<Req, Resp>,
    req: &Req,
    what: &str,
    timeout: Duration,
) -> anyhow::Result<Resp> {
    let ask = Ask {
        what,
        timeout,
        resend: true,
    };
    Ok(rt.request(client, req, &ask)?)
}

fn decision_rows(reply: &AdaptationReply) -> anyhow::Result<Vec<DecisionRow>> {
    reply
        .decisions()
        .iter()
        .map(|d| {
            Ok(DecisionRow {
                kind: d.kind()?,
                refusal: d.refusal()?,
                success_rate: d.success_rate,
                episodes: d.episodes,
                mean_steps: d.mean_steps,
                millis: d.elapsed_micros as f64 / 1e3,
                policy_id: d.policy_id,
            })
        })
        .collect()
}

/// The observed fractions of each trace at which `gdgr run` checks the posterior (the learning
/// target's levels: recognition of a recurring agent should improve there along a sequence).
pub const PREFIX_LEVELS: [f64; 3] = [0.3, 0.5, 0.7];

fn argmax(p: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in p.iter().enumerate() {
        if v > p[best] {
            best = i;
        }
    }
    best
}

/// For each of [`PREFIX_LEVELS`]: whether the argmax of the last posterior at or before that
/// fraction of the trace's final step is `truth` (false before any posterior).
pub fn prefix_correct(history: &[(u64, Vec<f32>)], truth: usize) -> Vec<bool> {
    let Some(last) = history.last().map(|(s, _)| *s) else {
        return Vec::new();
    };
    PREFIX_LEVELS
        .iter()
        .map(|f| {
            let cut = (f * last as f64).floor() as u64;
            history
                .iter()
                .take_while(|(s, _)| *s <= cut)
                .last()
                .is_some_and(|(_, p)| argmax(p) == truth)
        })
        .collect()
}

/// Fraction of the received posteriors needed for the argmax to settle on `truth` for good
/// ([`gdgr_core::Settling`], the one definition); 1.0 if it never settled there.
pub fn settled_fraction(history: &[(u64, Vec<f32>)], truth: usize) -> Option<f64> {
    if history.is_empty() {
        return None;
    }
    let settling = Settling::of(history.iter().map(|(_, p)| argmax(p)));
    Some(settling.fraction(truth).unwrap_or(1.0))
}

/// Everything one task needs besides the task itself.
pub struct TaskContext<'a> {
    pub agent: &'a AgentConfig,
    pub timeouts: &'a Timeouts,
    pub seed: u64,
    pub task_id_base: u64,
    /// Sees every pending reply while a task waits for its domain's training (`gdgr run`'s
    /// progress bar); `None`: only the events.
    pub on_domain_wait: Option<&'a dyn Fn(&gdgr_msg::DomainReport)>,
}

/// How often a task whose domain trains asks the adapter again.
pub const DOMAIN_WAIT_POLL: Duration = Duration::from_millis(500);

/// Asks the adapter for `gr` until its reply is not pending (its domain trained), reporting
/// each pending reply; gives up when the training makes no progress (no new update) for
/// `timeout` or the job is stopped. The reply and the seconds spent waiting on pending replies.
fn adapt_until_ready(
    rt: &mut Runtime,
    services: &Services,
    gr: &GrTask,
    cx: &TaskContext<'_>,
    on_event: &mut dyn FnMut(&str),
) -> anyhow::Result<(AdaptationReply, f64)> {
    let timeout = Duration::from_secs_f64(cx.timeouts.adapt_secs);
    let mut reply = request(rt, &services.adapt, gr, "adaptation", timeout)?;
    if !reply.domain.is_pending() {
        return Ok((reply, 0.0));
    }
    let t0 = Instant::now();
    let d = reply.domain;
    on_event(&format!(
        "domain {:016x}: {} in the {} process ({} updates), best stored policy zero-shot {:.2}; the task waits for it",
        gr.domain_hash,
        d.decision_name(),
        d.trainer_name(),
        d.budget_updates,
        d.best_zero_shot
    ));
    let (mut last_updates, mut last_change) = (d.train_updates, Instant::now());
    while reply.domain.is_pending() {
        if let Some(f) = cx.on_domain_wait {
            f(&reply.domain);
        }
        if reply.domain.train_updates != last_updates {
            (last_updates, last_change) = (reply.domain.train_updates, Instant::now());
        }
        anyhow::ensure!(
            last_change.elapsed() < timeout,
            "the training of domain {:016x} made no progress in {:.0} s ({} of {} updates; timeouts.adapt_secs)",
            gr.domain_hash,
            timeout.as_secs_f64(),
            reply.domain.train_updates,
            reply.domain.budget_updates
        );
        let until = Instant::now() + DOMAIN_WAIT_POLL;
        while Instant::now() < until {
            rt.keep_going(ProcessState::Busy)
                .map_err(|h| anyhow::anyhow!("waiting for the domain's training: {h}"))?;
            std::thread::sleep(Duration::from_millis(50));
        }
        reply = request(rt, &services.adapt, gr, "adaptation", timeout)?;
    }
    Ok((reply, t0.elapsed().as_secs_f64()))
}

/// Runs one task, retrying up to `timeouts.attempts` times; not retried once the deployment the
/// runtime watches is down ([`Runtime::deployment_down`] then says why).
pub fn run_task(
    rt: &mut Runtime,
    services: &Services,
    task: &PlannedTask,
    cx: &TaskContext<'_>,
    on_event: &mut dyn FnMut(&str),
) -> TaskResult {
    let started = Instant::now();
    let mut result = TaskResult {
        task: task.clone(),
        task_id: 0,
        attempts: 0,
        domain: None,
        decisions: Vec::new(),
        ready_secs: 0.0,
        recognized: None,
        confidence: None,
        correct: false,
        settled_fraction: None,
        prefix_correct: Vec::new(),
        history: Vec::new(),
        trajectory: Vec::new(),
        wall_secs: 0.0,
        error: None,
    };
    for attempt in 0..cx.timeouts.attempts {
        let task_id = cx.task_id_base + task.index as u64 * ATTEMPT_STRIDE + attempt as u64;
        result.task_id = task_id;
        result.attempts = attempt + 1;
        match attempt_task(rt, services, task, cx, task_id, &mut result, on_event) {
            Ok(()) => {
                result.error = None;
                break;
            }
            Err(e) if rt.deployment_down().is_some() => {
                // The caller reports the deployment's failure; no retry can help.
                result.error = Some(format!("{e:#}"));
                break;
            }
            Err(e) => {
                let msg = format!("{e:#}");
                tracing::warn!(task = %task.name, task_id, attempt, error = %msg, "task attempt failed");
                on_event(&format!("attempt {} failed: {msg}", attempt + 1));
                result.error = Some(msg);
                if rt.stop_requested() {
                    break;
                }
            }
        }
    }
    result.wall_secs = started.elapsed().as_secs_f64();
    result
}

fn attempt_task(
    rt: &mut Runtime,
    services: &Services,
    task: &PlannedTask,
    cx: &TaskContext<'_>,
    task_id: u64,
    result: &mut TaskResult,
    on_event: &mut dyn FnMut(&str),
) -> anyhow::Result<()> {
    result.history.clear();
    result.trajectory.clear();
    result.recognized = None;
    // GoalsAdaptationPhase.
    // The task carries its map: an adapter that does not know the domain adapts to it
    // (DomainAdaptationPhase).
    let gr = GrTask::new(
        task_id,
        task.domain_hash,
        &task.goals,
        GrTaskOptions::default(),
    )?
    .with_maze(&task.maze)?;
    let t0 = Instant::now();
    let (reply, wait_secs) = adapt_until_ready(rt, services, &gr, cx, on_event)?;
    result.ready_secs = t0.elapsed().as_secs_f64();
    anyhow::ensure!(
        reply.task_id == task_id && reply.decisions().len() == task.goals.len(),
        "the adaptation reply is for task {} with {} goals, expected task {task_id} with {}",
        reply.task_id,
        reply.decisions().len(),
        task.goals.len()
    );
    result.decisions = decision_rows(&reply)?;
    let domain = DomainRow {
        wait_secs,
        ..DomainRow::of(&reply.domain)
    };
    on_event(&format!(
        "domain {:016x} ({}): {}{}, success {:.2}{}; ready in {:.3} s",
        task.domain_hash,
        task.map,
        if domain.cache_hit { "known, " } else { "new, " },
        domain.decision,
        domain.success_rate,
        if domain.cache_hit {
            String::new()
        } else {
            format!(
                " (best stored policy zero-shot {:.2}, {} updates trained{}, {:.1} s{})",
                domain.best_zero_shot,
                domain.train_updates,
                if domain.trainer == "-" {
                    String::new()
                } else {
                    format!(" in the {} process", domain.trainer)
                },
                domain.millis / 1e3,
                if domain.wait_secs > 0.0 {
                    format!(
                        "; the task waited {:.1} s for the training",
                        domain.wait_secs
                    )
                } else {
                    String::new()
                }
            )
        },
        result.ready_secs
    ));
    result.domain = Some(domain);

    // The live path: subscribe first, then start the recognizer, then the agent.
    let ep = rt.endpoints();
    let posterior = ep.posterior_receiver(task_id)?;
    let feed = ep.feed_receiver(task_id)?;
    let policy_ids: Vec<u64> = reply.decisions().iter().map(|d| d.policy_id).collect();
    let flags = if cx.agent.with_actions {
        0
    } else {
        RecognitionTask::STATES_ONLY
    };
    let rtask = RecognitionTask::new(
        task_id,
        task.domain_hash,
        &task.goals,
        &policy_ids,
        Some(task.true_goal as u32),
        (result.ready_secs * 1e6) as u64,
        flags,
    )?
    .with_agent(&cx.agent.name_for_task(task.index))?;
    let timeout = Duration::from_secs(30);
    let ack = request(
        rt,
        &services.recognize,
        &rtask,
        "the recognition task",
        timeout,
    )?;
    anyhow::ensure!(
        ack.status()? == RequestStatus::Accepted,
        "the recognizer answered {:?} to task {task_id}",
        ack.status()?
    );
    let kind = match cx.agent.kind {
        AgentKindName::Expert => AgentKind::Expert,
        AgentKindName::GcPolicy => AgentKind::GcPolicy,
        AgentKindName::Waypoint => AgentKind::Waypoint,
        AgentKindName::Detour => AgentKind::Detour,
    };
    let mut areq = AgentRequest::new(
        task_id,
        kind,
        task.start,
        task.goals[task.true_goal],
        cx.agent.noise,
        cx.seed ^ task_id,
        cx.agent.max_steps,
        cx.agent.rate_hz,
    )?;
    areq.observe_every = cx.agent.observe_every;
    areq.domain_hash = task.domain_hash;
    areq.with_actions = cx.agent.with_actions as u8;
    let ack = request(rt, &services.agent, &areq, "the observed agent", timeout)?;
    anyhow::ensure!(
        ack.status()? == RequestStatus::Accepted,
        "the simulator answered {:?} to the agent of task {task_id}",
        ack.status()?
    );
    on_event(&format!("agent streaming {} steps", ack.n_steps));
    // The last observation is the state after the last step, at step index n_steps.
    let last_step = ack.n_steps;

    // RecognitionInferencePhase, watched live.
    let deadline = Instant::now() + Duration::from_secs_f64(cx.timeouts.trace_secs);
    loop {
        rt.keep_going(ProcessState::Busy)?;
        while let Some(o) = feed.try_recv()? {
            let s = o.payload().state;
            result.trajectory.push([s[0], s[1]]);
        }
        // Every queued posterior, not one per pass: the service keeps only the newest 8 and
        // the prefix accuracies read the history by step.
        let mut next = match posterior.recv_timeout(Duration::from_millis(50)) {
            // iceoryx2's wait fails on the stop signal itself: a stop, not a failed task
            Err(_) if rt.stop_requested() => anyhow::bail!("interrupted"),
            r => r?,
        };
        while let Some(p) = next {
            let p = *p.payload();
            result.history.push((p.step, p.probabilities().to_vec()));
            if p.is_final() {
                anyhow::ensure!(
                    p.step >= last_step,
                    "the trace of task {task_id} was cut short: the final posterior is at step {} of {last_step} (a service restarted mid-trace)",
                    p.step
                );
                while let Some(o) = feed.try_recv()? {
                    let s = o.payload().state;
                    result.trajectory.push([s[0], s[1]]);
                }
                let probs = p.probabilities();
                result.recognized = Some(p.argmax as usize);
                result.confidence = probs.get(p.argmax as usize).copied();
                result.correct = p.argmax as usize == task.true_goal;
                result.settled_fraction = settled_fraction(&result.history, task.true_goal);
                result.prefix_correct = prefix_correct(&result.history, task.true_goal);
                return Ok(());
            }
            next = posterior.try_recv()?;
        }
        anyhow::ensure!(
            Instant::now() < deadline,
            "no final posterior for task {task_id} within {:.0} s ({} posteriors seen)",
            cx.timeouts.trace_secs,
            result.history.len()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gdgr_core::{DecisionKind, RefusalReason};
    use gdgr_msg::AdaptationDecision;

    #[test]
    fn decision_rows_carry_the_typed_reason_and_json_spells_its_name() {
        let ds = [
            AdaptationDecision::new(0, DecisionKind::ZeroShot, None, 0.9, 20, 80.0, 1500).unwrap(),
            AdaptationDecision::new(
                1,
                DecisionKind::Refused,
                Some(RefusalReason::InWall),
                0.0,
                0,
                0.0,
                10,
            )
            .unwrap(),
        ];
        let rows = decision_rows(&AdaptationReply::new(3, &ds).unwrap()).unwrap();
        assert_eq!(rows[0].refusal, None);
        assert_eq!(rows[1].refusal, Some(RefusalReason::InWall));
        assert_eq!(rows[0].millis, 1.5);
        let json = serde_json::to_value(&rows[1]).unwrap();
        assert_eq!(json["refusal"], "in_wall");
        assert_eq!(
            serde_json::to_value(&rows[0]).unwrap()["refusal"],
            serde_json::Value::Null
        );
    }

    #[test]
    fn settled_fraction_finds_the_last_wrong_posterior() {
        let h = |v: &[usize]| -> Vec<(u64, Vec<f32>)> {
            v.iter()
                .enumerate()
                .map(|(t, &a)| {
                    let mut p = vec![0.25f32; 3];
                    p[a] = 0.5;
                    (t as u64, p)
                })
                .collect()
        };
        assert_eq!(settled_fraction(&h(&[0, 1, 1, 1]), 1), Some(0.5));
        assert_eq!(settled_fraction(&h(&[1, 1]), 1), Some(0.5));
        assert_eq!(settled_fraction(&h(&[1, 0]), 1), Some(1.0));
        assert_eq!(settled_fraction(&[], 1), None);
    }

    #[test]
    fn prefix_correctness_reads_the_last_posterior_before_each_level() {
        // steps 0, 10, ..., 100 (one posterior lost: step 40); argmax 0 up to step 30, then 1
        let h: Vec<(u64, Vec<f32>)> = (0..=10u64)
            .filter(|t| *t != 4)
            .map(|t| {
                (
                    t * 10,
                    if t <= 3 {
                        vec![0.6, 0.4]
                    } else {
                        vec![0.3, 0.7]
                    },
                )
            })
            .collect();
        // 30% -> step 30 (goal 0), 50% -> step 50 (goal 1), 70% -> step 70 (goal 1)
        assert_eq!(prefix_correct(&h, 1), vec![false, true, true]);
        assert_eq!(prefix_correct(&h, 0), vec![true, false, false]);
        assert!(prefix_correct(&[], 0).is_empty());
        // the first posterior after the cut does not count
        let late = vec![(40u64, vec![0.1, 0.9]), (100, vec![0.1, 0.9])];
        assert_eq!(prefix_correct(&late, 1), vec![false, true, true]);
    }
}
