//! `ipc-echo --from <prefix> --to <prefix> --task <id> [--idle-timeout-ms <ms>]`
//!
//! Test helper run as a separate OS process. It receives every gdgr message on the `--from`
//! instance and forwards it, unchanged, on the `--to` instance:
//! * publish-subscribe (feed, posterior, transitions, weights, heartbeat): received samples are
//!   validated by the `gdgr_msg` receivers and re-published;
//! * request-response (adapt, outcome): it serves `--from` and forwards each request as a client
//!   of `--to`; the response it gets there is returned to the original client (a proxy).
//!
//! Stdout protocol (one line each): `ready` once every port exists; `rejected <service> <count>
//! <error>` whenever a receiver skips an invalid message; `bye forwarded=<n> <service>=<rejected>...`
//! before exiting. A heartbeat from a `Supervisor` in state `Stopping` is forwarded and then ends
//! the process (exit 0). No event for `--idle-timeout-ms` (default 30 s) ends it with exit 2, so a
//! dead test never leaves it behind.

use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use gdgr_msg::iceoryx2::prelude::*;
use gdgr_msg::iceoryx2::waitset::WaitSetRunResult;
use gdgr_msg::{
    AdaptationReply, Client, Endpoints, GrTask, Ipc, IpcError, Message, OutcomeAck, Pending,
    Request, Server, ServiceNames, TaskOutcome, create_node, set_iceoryx_log_level,
};

struct Args {
    from: String,
    to: String,
    task: u64,
    idle_timeout: Duration,
}

fn parse_args() -> Result<Args> {
    let mut from = None;
    let mut to = None;
    let mut task = None;
    let mut idle_ms = 30_000u64;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--from" => from = Some(value()?),
            "--to" => to = Some(value()?),
            "--task" => task = Some(value()?.parse().context("--task")?),
            "--idle-timeout-ms" => idle_ms = value()?.parse().context("--idle-timeout-ms")?,
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok(Args {
        from: from.context("--from is required")?,
        to: to.context("--to is required")?,
        task: task.context("--task is required")?,
        idle_timeout: Duration::from_millis(idle_ms),
    })
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// A request served on `--from` whose forwarded copy is pending on `--to`.
struct InFlight<Req: Message, Resp: Message> {
    request: Request<Req, Resp>,
    pending: Pending<Req, Resp>,
}

/// Forwards new requests from `server` through `client`; completes the ones answered there.
fn proxy<Req: Message, Resp: Message>(
    server: &Server<Req, Resp>,
    client: &Client<Req, Resp>,
    in_flight: &mut Vec<InFlight<Req, Resp>>,
) -> Result<u64> {
    let mut forwarded = 0;
    while let Some(request) = server.try_receive()? {
        let pending = client.send(request.payload())?;
        in_flight.push(InFlight { request, pending });
    }
    let mut i = 0;
    while i < in_flight.len() {
        match client.try_response(&in_flight[i].pending) {
            Ok(None) => i += 1,
            Ok(Some(response)) => {
                let f = in_flight.swap_remove(i);
                server.respond(f.request, &response)?;
                forwarded += 1;
            }
            Err(IpcError::NoResponse { .. }) => {
                let f = in_flight.swap_remove(i);
                server.refuse(f.request)?;
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(forwarded)
}

fn run(args: Args) -> Result<bool> {
    let node = create_node("ipc-echo")?;
    let from_names = ServiceNames::new(&args.from)?;
    let to_names = ServiceNames::new(&args.to)?;
    let from = Endpoints::new(&node, &from_names);
    let to = Endpoints::new(&node, &to_names);

    let feed_in = from.feed_receiver(args.task)?;
    let feed_out = to.feed_sender(args.task)?;
    let posterior_in = from.posterior_receiver(args.task)?;
    let posterior_out = to.posterior_sender(args.task)?;
    let transitions_in = from.transitions_receiver()?;
    let transitions_out = to.transitions_sender()?;
    let weights_in = from.weights_receiver()?;
    let weights_out = to.weights_sender()?;
    let heartbeat_in = from.heartbeat_receiver()?;
    let heartbeat_out = to.heartbeat_sender()?;
    let adapt_server = from.adapt_server()?;
    let adapt_client = to.adapt_client()?;
    let outcome_server = from.outcome_server()?;
    let outcome_client = to.outcome_client()?;

    let waitset = WaitSetBuilder::new().create::<Ipc>()?;
    let _guards = [
        waitset.attach_notification(feed_in.listener())?,
        waitset.attach_notification(posterior_in.listener())?,
        waitset.attach_notification(transitions_in.listener())?,
        waitset.attach_notification(weights_in.listener())?,
        waitset.attach_notification(heartbeat_in.listener())?,
        waitset.attach_notification(adapt_server.listener())?,
        waitset.attach_notification(adapt_client.listener())?,
        waitset.attach_notification(outcome_server.listener())?,
        waitset.attach_notification(outcome_client.listener())?,
    ];

    let mut adapt_in_flight: Vec<InFlight<GrTask, AdaptationReply>> = Vec::new();
    let mut outcome_in_flight: Vec<InFlight<TaskOutcome, OutcomeAck>> = Vec::new();
    let mut forwarded = 0u64;
    let mut reported = [0u64; 9];
    say("ready");

    loop {
        let mut woke = false;
        let result = waitset.wait_and_process_once_with_timeout(
            |_| {
                woke = true;
                CallbackProgression::Continue
            },
            args.idle_timeout,
        )?;
        if matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            return Ok(true);
        }
        if !woke {
            eprintln!("ipc-echo: no event for {:?}, giving up", args.idle_timeout);
            return Ok(false);
        }
        // Consume the wake-ups first, then the data: a sample that arrives after this point
        // leaves its notification pending, so the next wait returns at once.
        feed_in.drain_events()?;
        posterior_in.drain_events()?;
        transitions_in.drain_events()?;
        weights_in.drain_events()?;
        heartbeat_in.drain_events()?;
        adapt_server.drain_events()?;
        adapt_client.drain_events()?;
        outcome_server.drain_events()?;
        outcome_client.drain_events()?;

        while let Some(s) = feed_in.try_recv()? {
            feed_out.send(s.payload())?;
            forwarded += 1;
        }
        while let Some(s) = posterior_in.try_recv()? {
            posterior_out.send(s.payload())?;
            forwarded += 1;
        }
        while let Some(s) = transitions_in.try_recv()? {
            // forward in place: loan a sample on the way out and copy the chunk into it
            let mut out = transitions_out.loan()?;
            *out.payload_mut() = *s.payload();
            transitions_out.send_loaned(out)?;
            forwarded += 1;
        }
        while let Some(s) = weights_in.try_recv()? {
            weights_out.send(s.user_header(), s.payload())?;
            forwarded += 1;
        }
        let mut stop = false;
        while let Some(s) = heartbeat_in.try_recv()? {
            heartbeat_out.send(s.payload())?;
            forwarded += 1;
            let h = s.payload();
            stop |= h.kind == gdgr_msg::ProcessKind::Supervisor.code()
                && h.state == gdgr_msg::ProcessState::Stopping.code();
        }
        forwarded += proxy(&adapt_server, &adapt_client, &mut adapt_in_flight)?;
        forwarded += proxy(&outcome_server, &outcome_client, &mut outcome_in_flight)?;

        let counts = [
            ("feed", feed_in.rejections()),
            ("posterior", posterior_in.rejections()),
            ("transitions", transitions_in.rejections()),
            ("weights", weights_in.rejections()),
            ("heartbeat", heartbeat_in.rejections()),
            ("adapt", adapt_server.rejections()),
            ("adapt-reply", adapt_client.rejections()),
            ("outcome", outcome_server.rejections()),
            ("outcome-reply", outcome_client.rejections()),
        ];
        for (i, (service, r)) in counts.iter().enumerate() {
            if r.count != reported[i] {
                reported[i] = r.count;
                let why = r.last.as_ref().map(|e| e.to_string()).unwrap_or_default();
                say(&format!("rejected {service} {} {why}", r.count));
            }
        }
        if stop {
            let mut line = format!("bye forwarded={forwarded}");
            for (service, r) in &counts {
                line.push_str(&format!(" {service}={}", r.count));
            }
            say(&line);
            return Ok(true);
        }
    }
}

fn main() -> ExitCode {
    set_iceoryx_log_level(LogLevel::Error);
    let result = parse_args().and_then(run);
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(2),
        Err(e) => {
            eprintln!("ipc-echo: {e:#}");
            ExitCode::FAILURE
        }
    }
}
