//! `gdgr feed` and `gdgr watch`: the live path from the command line. `feed` publishes an
//! observation file onto `feed/<task>` (optionally starting the task on the recognizer first);
//! `watch` shows `posterior/<task>` as it changes.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use gdgr_core::EnvConfig;
use gdgr_msg::iceoryx2::prelude::{LogLevel, Node};
use gdgr_msg::{
    Endpoints, FeedObservation as Wire, Ipc, Posterior, RecognitionTask, RequestStatus,
    ServiceNames, create_node, set_iceoryx_log_level,
};
use gdgr_recognize::read_observations_csv;
use gdgr_service::DEFAULT_PREFIX;
use gdgr_service::request::{Ask, RequestError, request};
use gdgr_service::watch::Watch;

use crate::exit::input;
use crate::goals::{Check, GoalArgs};

/// How long `feed` waits for the recognizer to take the first observation before streaming on.
const HANDSHAKE: Duration = Duration::from_secs(2);
/// Poll step while waiting for a subscriber to appear.
const POLL: Duration = Duration::from_millis(20);

#[derive(Args, Debug, Clone)]
pub struct LiveArgs {
    /// Instance prefix of the deployment (also GDGR_PREFIX).
    #[arg(long, env = "GDGR_PREFIX", default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// Task id: the feed is `feed/<task>`, the posterior `posterior/<task>`.
    #[arg(long)]
    pub task: u64,
    /// Give up after this many seconds without a peer (no recognizer, no posterior).
    #[arg(long, default_value_t = 10.0)]
    pub timeout: f64,
}

#[derive(Args, Debug)]
pub struct FeedArgs {
    #[command(flatten)]
    pub live: LiveArgs,
    /// CSV in the `gdgr recognize` format: `t` (optional step; gaps allowed), `x,y,vx,vy`,
    /// `ax,ay` (optional). The last row is sent with the END_OF_TRACE flag.
    #[arg(long)]
    pub observations: PathBuf,
    /// Observations per second (default: as fast as the recognizer takes them).
    #[arg(long)]
    pub rate: Option<f64>,
    // with --goals or --goal-cells: start the task on the recognizer first
    #[command(flatten)]
    pub task: GoalArgs,
    /// Send observations without their actions (and ask the recognizer for a states-only task).
    #[arg(long)]
    pub states_only: bool,
    /// The observed agent (with --goals or --goal-cells): the recognizer scores with the
    /// observer model the store owner learned of it, and when the trace ends the store owner
    /// learns it (a demonstration of the goal it ended within reach of), as for `gdgr run` tasks.
    #[arg(long, default_value = gdgr_core::consts::DEFAULT_AGENT)]
    pub agent: String,
}

#[derive(Args, Debug)]
pub struct WatchArgs {
    #[command(flatten)]
    pub live: LiveArgs,
    /// Print the first posterior received and exit.
    #[arg(long)]
    pub once: bool,
    /// One JSON object per posterior instead of the table.
    #[arg(long)]
    pub json: bool,
}

fn timeout_of(a: &LiveArgs) -> anyhow::Result<Duration> {
    if a.timeout.is_finite() && a.timeout > 0.0 {
        Ok(Duration::from_secs_f64(a.timeout))
    } else {
        Err(input(format!(
            "--timeout must be a positive number of seconds, got {}",
            a.timeout
        )))
    }
}

fn node(tool: &str, prefix: &str) -> anyhow::Result<(Node<Ipc>, ServiceNames)> {
    set_iceoryx_log_level(LogLevel::Error);
    let names = ServiceNames::new(prefix).map_err(|e| input(format!("--prefix: {e}")))?;
    let node = create_node(&format!("gdgr-{tool}-{}", std::process::id()))?;
    Ok((node, names))
}

fn stopped(node: &Node<Ipc>) -> bool {
    node.wait(Duration::ZERO).is_err()
}

/// The wire observations of a file, steps filled in as the recognizer would (next step when empty).
pub fn wire_observations(
    task: u64,
    obs: &[gdgr_recognize::Observation],
    states_only: bool,
) -> anyhow::Result<Vec<Wire>> {
    let mut prev: Option<u64> = None;
    obs.iter()
        .enumerate()
        .map(|(i, o)| {
            let step = o.step.unwrap_or_else(|| prev.map_or(0, |p| p + 1));
            prev = Some(step);
            let flags = if i + 1 == obs.len() {
                Wire::END_OF_TRACE
            } else {
                0
            };
            let action = if states_only { None } else { o.action };
            Wire::new(task, step, o.state, action, flags)
                .map_err(|e| input(format!("observation {i} (step {step}): {e}")))
        })
        .collect()
}

pub fn feed(a: &FeedArgs) -> anyhow::Result<()> {
    let timeout = timeout_of(&a.live)?;
    if let Some(r) = a.rate
        && !(r.is_finite() && r > 0.0)
    {
        return Err(input(format!(
            "--rate must be a positive number of Hz, got {r}"
        )));
    }
    let obs = read_observations_csv(&a.observations).map_err(input)?;
    if obs.is_empty() {
        return Err(input(format!(
            "{}: no observations",
            a.observations.display()
        )));
    }
    let wire = wire_observations(a.live.task, &obs, a.states_only)?;
    let (node, names) = node("feed", &a.live.prefix)?;
    let ep = Endpoints::new(&node, &names);
    let task = a.live.task;
    // A supervised recognizer that goes down ends the feed at once, with the cause.
    let mut watch = Watch::new(&node, &names, &[gdgr_msg::ProcessKind::Recognizer])?;

    if a.task.given() {
        let maze = a.task.maze()?;
        let goals = a.task.resolve(&maze, Check::Recognition)?;
        let g: Vec<[f32; 2]> = goals.iter().map(|g| g.0).collect();
        let hash = gdgr_core::dynamics_hash(&maze, &EnvConfig::default());
        let flags = if a.states_only {
            RecognitionTask::STATES_ONLY
        } else {
            0
        };
        let t = RecognitionTask::new(task, hash, &g, &vec![0; g.len()], None, 0, flags)
            .map_err(input)?
            .with_agent(&a.agent)
            .map_err(|e| input(format!("--agent {:?}: {e}", a.agent)))?;
        let client = ep.recognize_client()?;
        let ask = Ask {
            what: "the recognizer",
            timeout,
            resend: false,
        };
        let mut down = None;
        let asked = request(&client, &t, &ask, &mut || {
            !stopped(&node) && watch.check().map_err(|d| down = Some(d)).is_ok()
        });
        if let Some(d) = down {
            return Err(d.into());
        }
        let ack = match asked {
            Ok(ack) => ack,
            Err(RequestError::Timeout { .. } | RequestError::Dropped { .. }) => {
                anyhow::bail!(
                    "no recognizer answered on gdgr/{}/recognize within {timeout:?}: is gdgr-recognizer running with --prefix {}?",
                    a.live.prefix,
                    a.live.prefix
                )
            }
            Err(e) => return Err(e.into()),
        };
        match ack.status()? {
            RequestStatus::Accepted => eprintln!("task {task}: accepted by the recognizer"),
            RequestStatus::Duplicate => {
                return Err(input(format!(
                    "task {task}: the recognizer already runs or ran this task id; choose another --task"
                )));
            }
            RequestStatus::Rejected => {
                let why = match ack.reason()? {
                    Some(gdgr_msg::TaskRejection::Domain) => {
                        "its policies were trained for another domain (--map)"
                    }
                    Some(gdgr_msg::TaskRejection::GoalNotFree) => {
                        "a goal is not in a free cell of the map"
                    }
                    Some(gdgr_msg::TaskRejection::Policy) => "a policy id is not exported",
                    Some(gdgr_msg::TaskRejection::Goals) | None => "its log says why",
                };
                return Err(input(format!(
                    "task {task}: the recognizer rejected it: {why}"
                )));
            }
        }
    }

    let sender = ep.feed_sender(task)?;
    let posteriors = ep.posterior_receiver(task)?;
    let t0 = Instant::now();
    while sender.receivers() == 0 {
        if t0.elapsed() > timeout {
            anyhow::bail!(
                "nobody subscribes to gdgr/{}/feed/{task} after {timeout:?}: start the task on the recognizer (--goal-cells ...) or check --prefix",
                a.live.prefix
            );
        }
        if stopped(&node) {
            anyhow::bail!("interrupted");
        }
        watch.check()?;
        std::thread::sleep(POLL);
    }
    sender.update_connections()?;
    let bar = indicatif::ProgressBar::new(wire.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} feed/{msg} [{bar:30}] {pos}/{len} obs {per_sec}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_message(task.to_string());
    let start = Instant::now();
    let mut final_post: Option<Posterior> = None;
    for (i, o) in wire.iter().enumerate() {
        if let Some(r) = a.rate {
            let due = start + Duration::from_secs_f64(i as f64 / r);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
        if stopped(&node) {
            bar.abandon();
            anyhow::bail!(
                "interrupted after {i} observations (the recognizer ends the task after its idle timeout)"
            );
        }
        if let Err(d) = watch.check() {
            bar.abandon();
            return Err(anyhow::Error::new(d).context(format!("after {i} observations")));
        }
        sender
            // numbered 1, 2, ... so the recognizer counts what is lost on the way
            .send(&o.with_seq(i as u32 + 1))
            .with_context(|| format!("sending observation {i} on feed/{task}"))?;
        bar.inc(1);
        if i == 0 && wire.len() > 1 {
            // The recognizer attaches to this publisher at its first receive; until then only a
            // buffer's worth would queue. Wait for its first answer (or a moment) before a burst.
            let _ = posteriors.recv_timeout(HANDSHAKE)?;
        }
    }
    bar.finish_and_clear();
    let wall = start.elapsed();
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        watch.check()?;
        match posteriors.recv_timeout(Duration::from_millis(100))? {
            Some(p) if p.payload().is_final() => {
                final_post = Some(*p.payload());
                break;
            }
            _ => {}
        }
    }
    println!(
        "fed {} observations to feed/{task} in {:.3} s ({} not delivered to every receiver)",
        wire.len(),
        wall.as_secs_f64(),
        sender.shortfalls()
    );
    match final_post {
        Some(p) => println!(
            "final posterior: goal {} (p {:.4}), entropy {:.3}, step {}",
            p.argmax,
            p.probabilities()[p.argmax as usize],
            p.entropy,
            p.step
        ),
        None => println!(
            "no final posterior seen within {timeout:?} (watch it with gdgr watch --task {task})"
        ),
    }
    Ok(())
}

fn render(p: &Posterior) -> String {
    let mut s = format!(
        "task {}  step {}  argmax {}  entropy {:.3} nats{}\n",
        p.task_id,
        p.step,
        p.argmax,
        p.entropy,
        if p.is_final() { "  FINAL" } else { "" }
    );
    for (i, &q) in p.probabilities().iter().enumerate() {
        let n = (q * 40.0).round() as usize;
        s.push_str(&format!(
            "{}{i:>3}  {q:>7.4}  {}\n",
            if i as u32 == p.argmax { '*' } else { ' ' },
            "#".repeat(n.min(40))
        ));
    }
    s
}

fn json(p: &Posterior) -> String {
    serde_json::json!({
        "task": p.task_id,
        "step": p.step,
        "argmax": p.argmax,
        "entropy": p.entropy,
        "final": p.is_final(),
        "posterior": p.probabilities(),
    })
    .to_string()
}

pub fn watch(a: &WatchArgs) -> anyhow::Result<()> {
    let timeout = timeout_of(&a.live)?;
    let (node, names) = node("watch", &a.live.prefix)?;
    let rx = Endpoints::new(&node, &names).posterior_receiver(a.live.task)?;
    let mut watch = Watch::new(&node, &names, &[gdgr_msg::ProcessKind::Recognizer])?;
    let tty = std::io::stdout().is_terminal() && !a.json;
    let mut last = Instant::now();
    let mut seen = 0u64;
    let mut out = std::io::stdout().lock();
    loop {
        if stopped(&node) {
            return Ok(());
        }
        watch.check()?;
        let Some(sample) = rx.recv_timeout(Duration::from_millis(100))? else {
            if last.elapsed() > timeout {
                anyhow::bail!(
                    "no posterior on gdgr/{}/posterior/{} for {timeout:?}{}: is the task running on the recognizer (check --prefix and --task)?",
                    a.live.prefix,
                    a.live.task,
                    if seen == 0 { "" } else { " since the last one" }
                );
            }
            continue;
        };
        let p = *sample.payload();
        drop(sample);
        last = Instant::now();
        seen += 1;
        if a.json {
            writeln!(out, "{}", json(&p))?;
        } else if tty {
            // redraw in place: home + clear screen
            write!(out, "\x1b[H\x1b[2J{}", render(&p))?;
        } else {
            write!(out, "{}", render(&p))?;
        }
        out.flush()?;
        if a.once || p.is_final() {
            return Ok(());
        }
    }
}
