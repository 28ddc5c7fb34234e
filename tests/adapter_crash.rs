//! The store owner (`gdgr-adapter`, run as the `test-adapter` binary built from its library) is
//! killed with SIGKILL at random points while a client sends many tasks over iceoryx2 (`adapt`,
//! then `outcome`); it is restarted each time. Afterwards the store reopens, passes `check`,
//! holds every acknowledged task (as a task record with its goals and decisions) and no
//! half-written one. Also: unknown domains and unknown task ids are refused, a repeated outcome
//! is `Duplicate`, SIGTERM stops the owner cleanly (exit 0).

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    AckStatus, AdaptationReply, DecisionKind, Endpoints, GrTask, GrTaskOptions, OutcomeCounts,
    OutcomeTimings, RefusalReason, ServiceNames, TaskOutcome, create_node, set_iceoryx_log_level,
};
use gdgr_tests::*;

const T: Duration = Duration::from_secs(60);

/// The adapter, with `tmp` as its system temp dir: a SIGKILL skips the removal of its scratch
/// folders, and they are left in `tmp` (removed by the test) instead of /tmp.
fn spawn_adapter(prefix: &str, state: &str, tmp: &Path) -> Result<ChildGuard> {
    let policy = repo_root().join("policies/four_rooms");
    let program = Path::new(env!("CARGO_BIN_EXE_test-adapter"));
    ChildGuard::spawn_cmd(
        Command::new(program)
            .args([
                "--prefix",
                prefix,
                "--state",
                state,
                "--policy",
                policy.to_str().unwrap(),
                "--log",
                "warn",
            ])
            .env("TMPDIR", tmp),
        program,
    )
}

/// xorshift, seeded from the clock: kill times differ from run to run (printed for replay).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

fn domain_hash() -> u64 {
    let maze = gdgr_core::Maze::builtin("four_rooms").unwrap();
    gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default())
}

const GOALS: [[f32; 2]; 3] = [[-1.0, 1.0], [2.0, 2.0], [-2.0, -2.0]];

/// Sends `req` until a response arrives within `per_try` (the server may be restarting), at
/// most `total`.
fn call<Req: gdgr_msg::Message, Resp: gdgr_msg::Message>(
    c: &gdgr_msg::Client<Req, Resp>,
    req: &Req,
    per_try: Duration,
    total: Duration,
) -> Result<Option<Resp>> {
    let deadline = Instant::now() + total;
    while Instant::now() < deadline {
        match c.send(req) {
            Ok(p) => {
                if let Ok(Some(r)) = c.wait_response(&p, per_try) {
                    return Ok(Some(r));
                }
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(None)
}

fn outcome(task_id: u64) -> TaskOutcome {
    TaskOutcome::new(
        task_id,
        &[0.7, 0.2, 0.1],
        Some(0),
        OutcomeCounts {
            n_observations: 100,
            settled_after: 30,
            n_rejected: 0,
        },
        OutcomeTimings {
            adaptation_micros: 10,
            recognition_micros: 2000,
            wall_micros: 5000,
        },
    )
    .unwrap()
}

#[test]
fn killing_the_store_owner_never_loses_an_acknowledged_task() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    let prefix = unique_prefix("adapt-crash");
    // The adapter creates its state dir inside a fresh one, which the guard removes when the
    // test ends, passed or failed (it is declared before every adapter process, so drops after).
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-adapter-crash-{prefix}-"))
        .tempdir()?;
    let state = tmp.path().join("state");
    let state_s = state.to_str().unwrap().to_string();
    let node = create_node("adapter-crash-test")?;
    let names = ServiceNames::new(&prefix)?;
    let ep = Endpoints::new(&node, &names);
    let adapt = ep.adapt_client()?;
    let out = ep.outcome_client()?;
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_nanos() as u64
        | 1;
    eprintln!("kill-time seed {seed}");
    let mut rng = Rng(seed);
    let hash = domain_hash();

    let mut acked: Vec<u64> = Vec::new();
    let mut next_task = 1u64;
    let kills = 6;
    for round in 0..=kills {
        let child = spawn_adapter(&prefix, &state_s, tmp.path())?;
        let pid = child.id();
        let acked_before = acked.len();
        // the first reply proves the owner is up
        let killer_after = Duration::from_millis(150 + rng.next() % 900);
        let mut started: Option<Instant> = None;
        loop {
            if round < kills
                && let Some(s) = started
                && s.elapsed() >= killer_after
            {
                send_signal(pid, libc::SIGKILL)?;
                break;
            }
            let id = next_task;
            let task = GrTask::new(id, hash, &GOALS, GrTaskOptions::default())?;
            let wait = if started.is_none() {
                T
            } else {
                Duration::from_secs(5)
            };
            let Some(reply): Option<AdaptationReply> =
                call(&adapt, &task, Duration::from_millis(300), wait)?
            else {
                if started.is_none() {
                    bail!("the adapter did not answer within {T:?}");
                }
                break; // killed mid-request
            };
            started.get_or_insert_with(Instant::now);
            ensure!(
                reply.task_id == id && reply.decisions().len() == 3,
                "{reply:?}"
            );
            for d in reply.decisions() {
                ensure!(d.kind()? != DecisionKind::Refused, "{d:?}");
            }
            match call(
                &out,
                &outcome(id),
                Duration::from_millis(300),
                Duration::from_secs(2),
            )? {
                Some(ack) => {
                    let s = ack.status()?;
                    ensure!(
                        matches!(s, AckStatus::Stored | AckStatus::Duplicate),
                        "task {id}: {s:?}"
                    );
                    acked.push(id);
                    next_task += 1;
                }
                None => break, // killed between adapt and ack: the same id is retried
            }
            if round == kills && acked.len() >= acked_before + 20 {
                break;
            }
        }
        if round < kills {
            child.wait_exit(Duration::from_secs(10))?;
        } else {
            // the last incarnation: refusals, duplicates, then a clean stop
            let bad = GrTask::new(next_task, hash ^ 1, &GOALS, GrTaskOptions::default())?;
            let r = call(&adapt, &bad, Duration::from_secs(2), T)?.context("no reply")?;
            for d in r.decisions() {
                ensure!(d.refusal()? == Some(RefusalReason::UnknownDomain), "{d:?}");
            }
            let walls = GrTask::new(
                next_task + 1,
                hash,
                &[[0.0, 5.0], [9.0, 9.0], [-1.0, 1.0]],
                GrTaskOptions::default(),
            )?;
            let r = call(&adapt, &walls, Duration::from_secs(2), T)?.context("no reply")?;
            let d = r.decisions();
            ensure!(d[0].refusal()? == Some(RefusalReason::InWall), "{:?}", d[0]);
            ensure!(
                d[1].refusal()? == Some(RefusalReason::OutOfBounds),
                "{:?}",
                d[1]
            );
            ensure!(d[2].kind()? == DecisionKind::CacheHit, "{:?}", d[2]);
            let last = *acked.last().context("nothing acknowledged")?;
            let a = call(&out, &outcome(last), Duration::from_secs(2), T)?.context("no ack")?;
            ensure!(a.status()? == AckStatus::Duplicate, "{a:?}");
            // a task it never adapted (started at the recognizer): acknowledged, not kept
            let a = call(&out, &outcome(999_999), Duration::from_secs(2), T)?.context("no ack")?;
            ensure!(a.status()? == AckStatus::NotKept, "{a:?}");
            send_signal(pid, libc::SIGTERM)?;
            let status = child.wait_exit(Duration::from_secs(30))?;
            ensure!(
                status.success(),
                "adapter exited with {status} after SIGTERM"
            );
        }
        eprintln!("round {round}: {} acknowledged so far", acked.len());
    }

    let report = gdgr_store::Store::check(&state)?;
    ensure!(report.is_ok(), "{report}");
    let store = gdgr_store::Store::open(&state)?;
    let tasks = store.tasks(0..u64::MAX)?;
    for &id in &acked {
        let a = store
            .adapted(id)?
            .with_context(|| format!("acknowledged task {id} lost"))?;
        let gdgr_store::AdaptedState::Done { task } = a.state else {
            bail!("acknowledged task {id} is not done: {:?}", a.state);
        };
        let rec = store.task(task)?.context("its task record is missing")?;
        ensure!(rec.goals.len() == 3 && rec.decisions.len() == 3, "{rec:?}");
        ensure!(
            rec.recognized == Some(0) && rec.posterior.len() == 1,
            "{rec:?}"
        );
    }
    // no half-written task: every task record belongs to exactly one done adapted task
    let mut done = 0;
    for wire in 1..next_task + 2 {
        if let Some(a) = store.adapted(wire)?
            && matches!(a.state, gdgr_store::AdaptedState::Done { .. })
        {
            done += 1;
        }
    }
    ensure!(
        done == tasks.len(),
        "{done} done adapted tasks, {} task records",
        tasks.len()
    );
    ensure!(
        tasks.len() >= acked.len(),
        "{} records < {} acks",
        tasks.len(),
        acked.len()
    );
    eprintln!(
        "{} tasks acknowledged over {kills} SIGKILLs, {} stored",
        acked.len(),
        tasks.len()
    );
    let gc_export = gdgr_store::export_dir(&state, 0);
    ensure!(
        gc_export.join("policy.json").exists() && gc_export.join("actor.bpk").exists(),
        "the GC policy was not exported at {}",
        gc_export.display()
    );
    drop(store);
    Ok(())
}
