//! The observed agent: on an [`AgentRequest`] (service `agent`), simulate the agent's episode
//! (our expert, the GC policy, or the zoo's waypoint and detour agents, which are neither)
//! and stream its trace onto `feed/<task>`, at the requested rate, with END_OF_TRACE on the last
//! observation. One trace at a time; a request that arrives while one streams waits its turn in
//! iceoryx2's request buffer.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use gdgr_core::Maze;
use gdgr_learn::Policy;
use gdgr_learn::agent::{AgentSpec, observed_trace};
use gdgr_msg::{
    AgentKind, AgentRequest, Endpoints, FeedObservation, Posterior, Receiver, RequestStatus,
    Sender, Server, TaskAck,
};
use gdgr_recognize::trace::Trace;

/// Longest the agent waits for the recognizer to subscribe to a new feed before streaming.
pub const SUBSCRIBER_WAIT: Duration = Duration::from_secs(5);
/// Most observations sent per [`AgentServer::poll`] when the rate is unlimited, so the process
/// keeps beating while it streams.
const BURST: usize = 64;

/// Longest the agent waits, after the first observation, for the recognizer's first posterior
/// before streaming the rest (see [`Streaming::posteriors`]).
pub const HANDSHAKE: Duration = Duration::from_secs(2);

struct Streaming {
    task_id: u64,
    sender: Sender<FeedObservation>,
    /// The task's posteriors, until the first one arrives: the recognizer attaches to a new
    /// publisher at its first receive, and samples sent before that are lost (a burst at
    /// `rate_hz` 0 lost whole traces), so the rest waits for its first answer.
    posteriors: Option<Receiver<Posterior>>,
    trace: Vec<FeedObservation>,
    next: usize,
    rate_hz: f32,
    started: Instant,
}

/// The episode of the agent `req` asks for, `kind` its validated kind (`policy` needed for the
/// GC-policy agent).
pub fn agent_trace(
    kind: AgentKind,
    req: &AgentRequest,
    policy: Option<&Policy>,
    maze: &Maze,
) -> anyhow::Result<Trace> {
    let (s, g, noise, seed, steps) = (req.start, req.goal, req.noise, req.seed, req.max_steps);
    Ok(match kind {
        AgentKind::Expert => {
            observed_trace(AgentSpec::Expert { noise }, None, maze, s, g, seed, steps)?
        }
        AgentKind::GcPolicy => {
            observed_trace(AgentSpec::GcPolicy, policy, maze, s, g, seed, steps)?
        }
        AgentKind::Waypoint => gdgr_zoo::agents::waypoint_trace(maze, s, g, noise, seed, steps)?,
        AgentKind::Detour => gdgr_zoo::agents::detour_trace(maze, s, g, noise, seed, steps)?,
    })
}

/// Serves `agent` requests: in the simulator's own maze, or in the map of the request's domain
/// as the store owner exported it under the state folder.
pub struct AgentServer {
    server: Server<AgentRequest, TaskAck>,
    maze: Maze,
    policy_dirs: Vec<PathBuf>,
    policy: Option<Policy>,
    streaming: Option<Streaming>,
    /// The state folder the store owner exports domains to (`None`: own maze only).
    state: Option<PathBuf>,
    /// Other domains' maps (and GC policies, once a GC-policy agent asked), by hash.
    domains: std::collections::HashMap<u64, (Maze, Option<Policy>)>,
}

impl AgentServer {
    /// `policy_dirs`: where a GC policy for [`AgentKind::GcPolicy`] agents is looked for, first
    /// existing folder wins (loaded on the first such request).
    pub fn open(
        endpoints: &Endpoints,
        maze: Maze,
        policy_dirs: Vec<PathBuf>,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            server: endpoints
                .agent_server()
                .context("opening the agent service")?,
            maze,
            policy_dirs,
            policy: None,
            streaming: None,
            state: None,
            domains: Default::default(),
        })
    }

    /// Serves requests of other domains too, reading their maps from the store owner's exports
    /// under `state` (`gdgr_store::domain_export_dir`).
    pub fn with_state(mut self, state: Option<PathBuf>) -> Self {
        self.state = state;
        self
    }

    /// The map of domain `hash` (its export's `maze.txt`, checked to have that hash), with its
    /// GC policy when `with_policy`.
    fn domain(&mut self, hash: u64, with_policy: bool) -> anyhow::Result<(Maze, Option<Policy>)> {
        let state = self.state.as_ref().with_context(|| {
            format!("domain {hash:016x} is not this simulator's map, and it has no --state to read other domains from")
        })?;
        let dir = gdgr_store::domain_export_dir(state, gdgr_store::DomainId(hash));
        if let std::collections::hash_map::Entry::Vacant(slot) = self.domains.entry(hash) {
            let file = dir.join(gdgr_store::DOMAIN_MAZE_FILE);
            let text = std::fs::read_to_string(&file).with_context(|| {
                format!("domain {hash:016x}: reading its map {} (the store owner exports it when it adapts a task of the domain)", file.display())
            })?;
            let maze = Maze::parse(&format!("domain-{hash:016x}"), &text)
                .with_context(|| format!("domain {hash:016x}: its map {}", file.display()))?;
            let real = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
            anyhow::ensure!(
                real == hash,
                "domain {hash:016x}: the map in {} has hash {real:016x}",
                file.display()
            );
            slot.insert((maze, None));
        }
        let entry = self.domains.get_mut(&hash).expect("inserted above");
        if with_policy && entry.1.is_none() {
            let (policy, _) = Policy::load(&dir).with_context(|| {
                format!(
                    "loading domain {hash:016x}'s GC policy from {}",
                    dir.display()
                )
            })?;
            entry.1 = Some(policy);
        }
        Ok(entry.clone())
    }

    /// True while a trace is being streamed.
    pub fn busy(&self) -> bool {
        self.streaming.is_some()
    }

    /// Does a bounded amount of work without blocking longer than `wait`: streams the due
    /// observations of the current trace, or takes the next request.
    pub fn poll(&mut self, endpoints: &Endpoints, wait: Duration) -> anyhow::Result<()> {
        if self.streaming.is_some() {
            return self.stream_some(wait);
        }
        let Some(request) = self.server.wait_request(wait)? else {
            return Ok(());
        };
        let req = *request.payload();
        match self.start(endpoints, &req) {
            Ok(n_steps) => {
                self.server.respond(
                    request,
                    &TaskAck::new(req.task_id, RequestStatus::Accepted, n_steps),
                )?;
            }
            Err(e) => {
                tracing::warn!(task = req.task_id, error = %format!("{e:#}"), "agent request rejected");
                self.server.respond(
                    request,
                    &TaskAck::new(req.task_id, RequestStatus::Rejected, 0),
                )?;
            }
        }
        Ok(())
    }

    fn gc_policy(&mut self) -> anyhow::Result<&Policy> {
        if self.policy.is_none() {
            let dir = self
                .policy_dirs
                .iter()
                .find(|d| d.join("policy.json").exists())
                .with_context(|| {
                    format!(
                        "no GC policy for the agent in any of {:?}",
                        self.policy_dirs
                    )
                })?;
            let (policy, _meta) = Policy::load(dir)
                .with_context(|| format!("loading the agent's GC policy from {}", dir.display()))?;
            self.policy = Some(policy);
        }
        Ok(self.policy.as_ref().expect("loaded above"))
    }

    fn start(&mut self, endpoints: &Endpoints, req: &AgentRequest) -> anyhow::Result<u64> {
        let kind = req.kind()?;
        let own = req.domain_hash == 0
            || req.domain_hash
                == gdgr_core::dynamics_hash(&self.maze, &gdgr_core::EnvConfig::default());
        let (maze, policy) = if own {
            let policy = match kind {
                AgentKind::GcPolicy => Some(self.gc_policy()?.clone()),
                _ => None,
            };
            (self.maze.clone(), policy)
        } else {
            self.domain(req.domain_hash, kind == AgentKind::GcPolicy)?
        };
        maze.check_free("agent start", req.start, 0.0)?;
        maze.check_free("agent goal", req.goal, 0.0)?;
        let trace = agent_trace(kind, req, policy.as_ref(), &maze)?;
        let every = req.observe_every.max(1) as usize;
        let with_actions = req.with_actions == 1;
        let n = trace.states.len();
        let mut obs = Vec::with_capacity(n / every + 1);
        for (t, state) in trace.states.iter().enumerate() {
            if t % every != 0 && t + 1 != n {
                continue;
            }
            let action = trace.actions.get(t).copied().filter(|_| with_actions);
            let flags = if t + 1 == n {
                FeedObservation::END_OF_TRACE
            } else {
                0
            };
            // numbered 1, 2, ... so the recognizer counts what is lost on the way
            let seq = obs.len() as u32 + 1;
            obs.push(
                FeedObservation::new(req.task_id, t as u64, *state, action, flags)?.with_seq(seq),
            );
        }
        let sender = endpoints.feed_sender(req.task_id)?;
        let deadline = Instant::now() + SUBSCRIBER_WAIT;
        while sender.receivers() == 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
            sender.update_connections()?;
        }
        sender.update_connections()?;
        if sender.receivers() == 0 {
            anyhow::bail!(
                "nobody subscribed to feed/{} within {:?}: start the recognizer's task first",
                req.task_id,
                SUBSCRIBER_WAIT
            );
        }
        tracing::info!(
            task = req.task_id,
            steps = trace.len(),
            observations = obs.len(),
            success = trace.success,
            "agent trace streaming"
        );
        let n_steps = trace.len() as u64;
        let posteriors = Some(endpoints.posterior_receiver(req.task_id)?);
        self.streaming = Some(Streaming {
            task_id: req.task_id,
            sender,
            posteriors,
            trace: obs,
            next: 0,
            rate_hz: req.rate_hz,
            started: Instant::now(),
        });
        Ok(n_steps)
    }

    fn stream_some(&mut self, wait: Duration) -> anyhow::Result<()> {
        let s = self.streaming.as_mut().expect("checked by the caller");
        let due = if s.rate_hz > 0.0 {
            let elapsed = s.started.elapsed().as_secs_f64();
            ((elapsed * s.rate_hz as f64) as usize + 1).min(s.trace.len())
        } else {
            (s.next + BURST).min(s.trace.len())
        };
        while s.next < due {
            if let Err(e) = s.sender.send(&s.trace[s.next]) {
                tracing::warn!(task = s.task_id, error = %e, "feed send failed; abandoning the trace");
                self.streaming = None;
                return Ok(());
            }
            s.next += 1;
            if s.next == 1
                && s.trace.len() > 1
                && let Some(p) = s.posteriors.take()
            {
                match p.recv_timeout(HANDSHAKE) {
                    Ok(Some(_)) => {}
                    Ok(None) => tracing::warn!(
                        task = s.task_id,
                        "no posterior within {HANDSHAKE:?} of the first observation; streaming anyway"
                    ),
                    Err(e) => {
                        tracing::warn!(task = s.task_id, error = %e, "posterior handshake failed; streaming anyway")
                    }
                }
                s.started = Instant::now();
                break;
            }
        }
        if s.next >= s.trace.len() {
            tracing::info!(task = s.task_id, "agent trace done");
            self.streaming = None;
        } else if s.rate_hz > 0.0 {
            let next_at = Duration::from_secs_f64(s.next as f64 / s.rate_hz as f64);
            let sleep = next_at.saturating_sub(s.started.elapsed()).min(wait);
            std::thread::sleep(sleep);
        }
        Ok(())
    }
}

/// Longest the agent thread blocks on its request service per round.
const AGENT_POLL: Duration = Duration::from_millis(20);

/// Runs the agent service on its own thread and node (so streaming is never held up by the
/// rollout loop) until SIGINT/SIGTERM. Errors are logged and the service reopened after a pause:
/// the observed agent must outlive a bad request or a vanished recognizer.
pub fn spawn(
    prefix: String,
    maze: Maze,
    policy_dirs: Vec<PathBuf>,
    state: Option<PathBuf>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("agent".into())
        .spawn(move || {
            loop {
                match serve(&prefix, &maze, &policy_dirs, state.clone()) {
                    Ok(()) => return,
                    Err(e) => {
                        tracing::error!(error = %format!("{e:#}"), "agent service failed; reopening it in 1 s");
                        std::thread::sleep(Duration::from_secs(1));
                    }
                }
            }
        })
}

fn serve(
    prefix: &str,
    maze: &Maze,
    policy_dirs: &[PathBuf],
    state: Option<PathBuf>,
) -> anyhow::Result<()> {
    let names = gdgr_msg::ServiceNames::new(prefix)?;
    let node = gdgr_msg::create_node(&format!("gdgr-agent-{}", std::process::id()))?;
    let endpoints = Endpoints::new(&node, &names);
    let mut server =
        AgentServer::open(&endpoints, maze.clone(), policy_dirs.to_vec())?.with_state(state);
    tracing::info!("agent service ready");
    while node.wait(Duration::ZERO).is_ok() {
        server.poll(&endpoints, AGENT_POLL)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind of observed agent the live system can run reaches its goal from its start.
    #[test]
    fn every_agent_kind_reaches_its_goal() {
        let maze = Maze::builtin("four_rooms").unwrap();
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (policy, _) = Policy::load(root.join("policies/four_rooms")).unwrap();
        let (start, goal) = ([-4.0f32, 4.0], [3.0f32, -3.0]);
        for kind in [
            AgentKind::Expert,
            AgentKind::GcPolicy,
            AgentKind::Waypoint,
            AgentKind::Detour,
        ] {
            let req = AgentRequest::new(1, kind, start, goal, 0.1, 5, 1000, 0.0).unwrap();
            let t = agent_trace(kind, &req, Some(&policy), &maze).unwrap();
            assert!(
                t.success,
                "{kind:?} did not reach its goal in {} steps",
                t.len()
            );
            let first = t.states[0];
            assert!(
                (first[0] - start[0]).hypot(first[1] - start[1]) < 0.3,
                "{kind:?} {first:?}"
            );
        }
        // the GC-policy agent without a policy is a clear error, not a panic
        let req =
            AgentRequest::new(1, AgentKind::GcPolicy, start, goal, 0.1, 5, 1000, 0.0).unwrap();
        assert!(agent_trace(AgentKind::GcPolicy, &req, None, &maze).is_err());
    }
}
