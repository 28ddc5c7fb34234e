//! Every gdgr message through a real second OS process (`ipc-echo`) and back.
//!
//! The echo listens on instance prefix `<p>-in` and forwards on `<p>-out`; the test sends on `-in`
//! and receives on `-out`, and for request-response it is both the client on `-in` and the
//! server on `-out`, so requests and responses each cross the process boundary twice.
//! Every wait is bounded by [`T`]; a failing test kills the echo (ChildGuard's Drop).

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use gdgr_msg::iceoryx2::prelude::LogLevel;
use gdgr_msg::{
    CHUNK_CAPACITY, Endpoints, FeedObservation, IpcError, MAX_GOALS, PolicyWeightsHeader,
    ProcessState, ServiceNames, create_node, set_iceoryx_log_level,
};
use gdgr_tests::*;

/// Upper bound on any single wait.
const T: Duration = Duration::from_secs(10);
/// How long a receiver that must get nothing is watched.
const QUIET: Duration = Duration::from_millis(300);
const TASK: u64 = 42;

fn spawn_echo(from: &str, to: &str) -> Result<ChildGuard> {
    let echo = ChildGuard::spawn(
        env!("CARGO_BIN_EXE_ipc-echo"),
        &[
            "--from",
            from,
            "--to",
            to,
            "--task",
            &TASK.to_string(),
            "--idle-timeout-ms",
            "20000",
        ],
    )?;
    echo.expect_line("ready", T).context("echo did not start")?;
    Ok(echo)
}

#[test]
fn msg_dimensions_match_core() {
    assert_eq!(gdgr_msg::OBS_DIM, gdgr_core::consts::OBS_DIM);
    assert_eq!(gdgr_msg::GOAL_DIM, gdgr_core::consts::GOAL_DIM);
    assert_eq!(gdgr_msg::ACT_DIM, gdgr_core::consts::ACT_DIM);
}

#[test]
fn echo_round_trips_every_message_and_skips_garbage() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    let prefix = unique_prefix("rt");
    let (p_in, p_out) = (format!("{prefix}-in"), format!("{prefix}-out"));
    let node = create_node("ipc-roundtrip-test")?;
    let (n_in, n_out) = (ServiceNames::new(&p_in)?, ServiceNames::new(&p_out)?);
    let (ep_in, ep_out) = (Endpoints::new(&node, &n_in), Endpoints::new(&node, &n_out));

    // Receivers on -out exist before the echo starts, so its publishers connect to them.
    let feed_rx = ep_out.feed_receiver(TASK)?;
    let posterior_rx = ep_out.posterior_receiver(TASK)?;
    let transitions_rx = ep_out.transitions_receiver()?;
    let weights_rx = ep_out.weights_receiver()?;
    let heartbeat_rx = ep_out.heartbeat_receiver()?;
    let adapt_srv = ep_out.adapt_server()?;
    let outcome_srv = ep_out.outcome_server()?;

    let feed_tx = ep_in.feed_sender(TASK)?;
    let posterior_tx = ep_in.posterior_sender(TASK)?;
    let transitions_tx = ep_in.transitions_sender()?;
    let weights_tx = ep_in.weights_sender()?;
    let heartbeat_tx = ep_in.heartbeat_sender()?;
    let adapt_cli = ep_in.adapt_client()?;
    let outcome_cli = ep_in.outcome_client()?;

    let echo = spawn_echo(&p_in, &p_out)?;
    // Connect to the echo's publishers now rather than at the first receive: the echo exits right
    // after its last send, and a subscriber that first connects after that finds nothing.
    feed_rx.update_connections()?;
    posterior_rx.update_connections()?;
    transitions_rx.update_connections()?;
    weights_rx.update_connections()?;
    heartbeat_rx.update_connections()?;

    // --- FeedObservation: with and without action, end of trace; a NaN is skipped, the echo goes on.
    let obs = [
        observation(TASK, 0),
        FeedObservation::new(TASK, 5, [1.0, 2.0, 0.0, 0.0], None, 0)?,
        FeedObservation::new(
            TASK,
            9,
            [1.5, 2.5, 0.1, 0.1],
            Some([1.0, -1.0]),
            FeedObservation::END_OF_TRACE,
        )?,
    ];
    ensure!(
        feed_tx.send(&obs[0])? == 1,
        "echo feed subscriber not connected"
    );
    let got = feed_rx
        .recv_timeout(T)?
        .context("observation 0 not echoed")?;
    assert_eq!(*got.payload(), obs[0]);
    drop(got);

    let mut bad = observation(TASK, 1);
    bad.state[2] = f32::NAN;
    feed_tx.send_unchecked(&bad)?;
    let line = echo.expect_line("rejected feed", T)?;
    assert!(
        line.starts_with("rejected feed 1 FeedObservation.state[2]: not finite"),
        "{line}"
    );
    let mut bad = observation(TASK, 2);
    bad.has_action = 3;
    assert!(feed_tx.send(&bad).is_err(), "Sender::send validates");
    feed_tx.send_unchecked(&bad)?;
    assert!(
        echo.expect_line("rejected feed 2", T)?
            .contains("has_action")
    );

    for o in &obs[1..] {
        feed_tx.send(o)?;
    }
    for o in &obs[1..] {
        let got = feed_rx
            .recv_timeout(T)?
            .context("observation not echoed after garbage")?;
        assert_eq!(got.payload(), o);
    }
    assert!(
        feed_rx.try_recv()?.is_none(),
        "the bad observations must not be forwarded"
    );

    // --- TransitionChunk: full, partial, loaned in place; a count above capacity is skipped.
    let full = chunk(7, 3, 0, CHUNK_CAPACITY);
    let partial = chunk(7, 3, 1, 37);
    transitions_tx.send(&full)?;
    transitions_tx.send(&partial)?;
    let got = transitions_rx.recv_timeout(T)?.context("full chunk")?;
    assert_eq!(*got.payload(), full);
    assert_eq!(got.payload().as_slice().len(), CHUNK_CAPACITY);
    drop(got); // a received sample borrows shared memory: at most `max_borrowed` at once
    let got = transitions_rx.recv_timeout(T)?.context("partial chunk")?;
    assert_eq!(*got.payload(), partial);
    assert_eq!(got.payload().as_slice(), partial.as_slice());
    drop(got);

    let mut bad = chunk(7, 3, 2, 3);
    bad.len = 9999;
    transitions_tx.send_unchecked(&bad)?;
    assert!(
        echo.expect_line("rejected transitions 1", T)?
            .contains("TransitionChunk.len")
    );

    let mut loaned = transitions_tx.loan()?;
    let expected = chunk(8, 4, 3, 100);
    for t in expected.as_slice() {
        loaned.payload_mut().push(*t)?;
    }
    let p = loaned.payload_mut();
    (p.worker_id, p.policy_version, p.chunk_seq) = (8, 4, 3);
    transitions_tx.send_loaned(loaned)?;
    let got = transitions_rx.recv_timeout(T)?.context("loaned chunk")?;
    assert_eq!(*got.payload(), expected);
    drop(got);
    assert!(transitions_rx.try_recv()?.is_none());

    // --- PolicyWeights: 200k floats, then a larger policy (the slice must grow), a corrupt
    // checksum (skipped), then a smaller one.
    let mut versions = Vec::new();
    for (version, n, corrupt) in [
        (1u64, 200_000usize, false),
        (2, 300_001, false),
        (3, 5_000, true),
        (4, 1_000, false),
    ] {
        let w = weights(n, version as u32);
        let mut header = PolicyWeightsHeader::for_weights(version, 0xab, &w)?;
        if corrupt {
            header.checksum ^= 1;
            assert!(
                weights_tx.send(&header, &w).is_err(),
                "WeightsSender::send validates"
            );
            weights_tx.send_unchecked(&header, &w)?;
            assert!(
                echo.expect_line("rejected weights 1", T)?
                    .contains("PolicyWeights.checksum")
            );
            continue;
        }
        ensure!(
            weights_tx.send(&header, &w)? == 1,
            "echo weights subscriber not connected"
        );
        let got = weights_rx
            .recv_timeout(T)?
            .with_context(|| format!("weights v{version} not echoed"))?;
        assert_eq!(*got.user_header(), header);
        assert_eq!(got.payload().len(), n);
        assert!(got.payload() == &w[..], "weights v{version} differ");
        versions.push(got.user_header().version);
    }
    assert_eq!(versions, [1, 2, 4]);
    let published = weights_tx.publish(5, 0xab, &weights(10, 5))?;
    let got = weights_rx.recv_timeout(T)?.context("weights v5")?;
    assert_eq!(*got.user_header(), published);
    drop(got);

    // --- Posterior (full goal set and a small one) and Heartbeat.
    for p in [posterior(TASK, 3, MAX_GOALS), posterior(TASK, 4, 3)] {
        posterior_tx.send(&p)?;
        let got = posterior_rx.recv_timeout(T)?.context("posterior")?;
        assert_eq!(*got.payload(), p);
    }
    let beat = heartbeat(1, ProcessState::Busy);
    heartbeat_tx.send(&beat)?;
    assert_eq!(
        *heartbeat_rx
            .recv_timeout(T)?
            .context("heartbeat")?
            .payload(),
        beat
    );

    // --- GrTask -> AdaptationReply through the echo (client -> echo server, echo client -> us).
    for n_goals in [1, 5, MAX_GOALS] {
        let task = gr_task(100 + n_goals as u64, n_goals);
        let reply = adaptation_reply(&task);
        let pending = adapt_cli.send(&task)?;
        let request = adapt_srv.wait_request(T)?.context("GrTask not forwarded")?;
        assert_eq!(*request.payload(), task);
        adapt_srv.respond(request, &reply)?;
        let got = adapt_cli
            .wait_response(&pending, T)?
            .context("AdaptationReply not forwarded")?;
        assert_eq!(got, reply);
        assert_eq!(got.decisions()[0], reply.decisions[0]);
    }
    // A task with more goals than MAX_GOALS: the echo refuses it, the client is told.
    let mut bad = gr_task(200, 2);
    bad.n_goals = MAX_GOALS as u32 + 1;
    let pending = adapt_cli.send_unchecked(&bad)?;
    match adapt_cli.wait_response(&pending, T) {
        Err(IpcError::NoResponse { .. }) => {}
        other => panic!("expected NoResponse for an invalid GrTask, got {other:?}"),
    }
    assert!(
        echo.expect_line("rejected adapt 1", T)?
            .contains("GrTask.n_goals")
    );
    // A malformed reply from the far server: the echo's client skips it and refuses upstream.
    let task = gr_task(201, 2);
    let pending = adapt_cli.send(&task)?;
    let request = adapt_srv
        .wait_request(T)?
        .context("GrTask 201 not forwarded")?;
    let mut bad_reply = adaptation_reply(&task);
    bad_reply.decisions[1].success_rate = 2.0;
    adapt_srv.respond_unchecked(request, &bad_reply)?;
    assert!(matches!(
        adapt_cli.wait_response(&pending, T),
        Err(IpcError::NoResponse { .. })
    ));
    assert!(
        echo.expect_line("rejected adapt-reply 1", T)?
            .contains("success_rate")
    );
    assert!(
        adapt_srv.try_receive()?.is_none(),
        "the invalid GrTask must not be forwarded"
    );

    // --- TaskOutcome -> OutcomeAck, several in flight at once.
    let outcomes: Vec<_> = (0..4).map(|i| task_outcome(300 + i)).collect();
    let pendings = outcomes
        .iter()
        .map(|o| outcome_cli.send(o))
        .collect::<Result<Vec<_>, _>>()?;
    for _ in &outcomes {
        let request = outcome_srv
            .wait_request(T)?
            .context("TaskOutcome not forwarded")?;
        let o = *request.payload();
        assert!(outcomes.contains(&o));
        outcome_srv.respond(request, &outcome_ack(&o))?;
    }
    for (o, pending) in outcomes.iter().zip(&pendings) {
        let ack = outcome_cli
            .wait_response(pending, T)?
            .context("OutcomeAck not forwarded")?;
        assert_eq!(ack, outcome_ack(o));
    }

    // --- Stop: the echo forwards the stop heartbeat, reports its counts and exits 0.
    let stop = stop_heartbeat(2);
    heartbeat_tx.send(&stop)?;
    assert_eq!(
        *heartbeat_rx
            .recv_timeout(T)?
            .context("stop heartbeat")?
            .payload(),
        stop
    );
    let counts = parse_counts(&echo.expect_line("bye", T)?)?;
    let status = echo.wait_exit(T)?;
    assert!(status.success(), "echo exit status {status}");
    let expect = |k: &str| counts.get(k).copied().unwrap_or(u64::MAX);
    assert_eq!(
        (
            expect("feed"),
            expect("transitions"),
            expect("weights"),
            expect("adapt"),
            expect("adapt-reply")
        ),
        (2, 1, 1, 1, 1),
        "{counts:?}"
    );
    assert_eq!(
        (
            expect("posterior"),
            expect("heartbeat"),
            expect("outcome"),
            expect("outcome-reply")
        ),
        (0, 0, 0, 0)
    );
    // 3 obs + 3 chunks + 4 weights + 2 posteriors + 2 heartbeats + 3 adapt + 4 outcomes
    assert_eq!(expect("forwarded"), 21, "{counts:?}");

    // Nothing else arrived on our side, and our own receivers skipped nothing.
    assert!(feed_rx.try_recv()?.is_none() && posterior_rx.try_recv()?.is_none());
    assert!(transitions_rx.try_recv()?.is_none() && weights_rx.try_recv()?.is_none());
    assert!(heartbeat_rx.try_recv()?.is_none());
    assert_eq!(
        feed_rx.rejections().count
            + transitions_rx.rejections().count
            + weights_rx.rejections().count,
        0
    );
    Ok(())
}

#[test]
fn instance_prefixes_are_isolated() -> Result<()> {
    set_iceoryx_log_level(LogLevel::Error);
    let node = create_node("ipc-isolation-test")?;
    let a = unique_prefix("a");
    let b = unique_prefix("b");
    let (a_in, a_out, b_in, b_out) = (
        format!("{a}-in"),
        format!("{a}-out"),
        format!("{b}-in"),
        format!("{b}-out"),
    );
    let names = [&a_in, &a_out, &b_in, &b_out].map(|p| ServiceNames::new(p).unwrap());
    let [na_in, na_out, nb_in, nb_out] = &names;
    let (ea_in, ea_out) = (Endpoints::new(&node, na_in), Endpoints::new(&node, na_out));
    let (eb_in, eb_out) = (Endpoints::new(&node, nb_in), Endpoints::new(&node, nb_out));

    let a_feed_rx = ea_out.feed_receiver(TASK)?;
    let b_feed_rx = eb_out.feed_receiver(TASK)?;
    let a_weights_rx = ea_out.weights_receiver()?;
    let b_weights_rx = eb_out.weights_receiver()?;
    let a_heartbeat_rx = ea_out.heartbeat_receiver()?;
    let b_heartbeat_rx = eb_out.heartbeat_receiver()?;
    let a_adapt_srv = ea_out.adapt_server()?;
    let b_adapt_srv = eb_out.adapt_server()?;
    // A spy on B's input services: the test never sends there, so it must stay silent.
    let b_in_feed_spy = eb_in.feed_receiver(TASK)?;
    let b_in_weights_spy = eb_in.weights_receiver()?;

    let a_feed_tx = ea_in.feed_sender(TASK)?;
    let a_weights_tx = ea_in.weights_sender()?;
    let a_heartbeat_tx = ea_in.heartbeat_sender()?;
    let a_adapt_cli = ea_in.adapt_client()?;
    let b_feed_tx = eb_in.feed_sender(TASK)?;
    let b_heartbeat_tx = eb_in.heartbeat_sender()?;

    let echo_a = spawn_echo(&a_in, &a_out)?;
    let echo_b = spawn_echo(&b_in, &b_out)?;
    for rx in [&a_feed_rx, &b_feed_rx] {
        rx.update_connections()?;
    }
    for rx in [&a_heartbeat_rx, &b_heartbeat_rx] {
        rx.update_connections()?;
    }
    a_weights_rx.update_connections()?;
    b_weights_rx.update_connections()?;

    // Same task id, same service kinds: only the prefix differs.
    let oa = observation(TASK, 11);
    a_feed_tx.send(&oa)?;
    assert_eq!(*a_feed_rx.recv_timeout(T)?.context("A feed")?.payload(), oa);
    let w = weights(200_000, 9);
    let header = a_weights_tx.publish(1, 1, &w)?;
    assert_eq!(
        *a_weights_rx
            .recv_timeout(T)?
            .context("A weights")?
            .user_header(),
        header
    );
    let task = gr_task(TASK, 3);
    let pending = a_adapt_cli.send(&task)?;
    let request = a_adapt_srv.wait_request(T)?.context("A adapt")?;
    a_adapt_srv.respond(request, &adaptation_reply(&task))?;
    assert_eq!(
        a_adapt_cli.wait_response(&pending, T)?.context("A reply")?,
        adaptation_reply(&task)
    );

    assert!(
        b_feed_rx.recv_timeout(QUIET)?.is_none(),
        "B saw A's observation"
    );
    assert!(
        b_weights_rx.recv_timeout(QUIET)?.is_none(),
        "B saw A's weights"
    );
    assert!(b_adapt_srv.wait_request(QUIET)?.is_none(), "B saw A's task");
    assert!(b_in_feed_spy.try_recv()?.is_none() && b_in_weights_spy.try_recv()?.is_none());

    let ob = observation(TASK, 12);
    b_feed_tx.send(&ob)?;
    assert_eq!(*b_feed_rx.recv_timeout(T)?.context("B feed")?.payload(), ob);
    assert!(
        a_feed_rx.recv_timeout(QUIET)?.is_none(),
        "A saw B's observation"
    );
    let got = b_in_feed_spy
        .try_recv()?
        .context("the spy on B-in sees B's own traffic")?;
    assert_eq!(*got.payload(), ob);
    drop(got);

    // Stop both; each forwarded exactly its own traffic.
    a_heartbeat_tx.send(&stop_heartbeat(1))?;
    b_heartbeat_tx.send(&stop_heartbeat(1))?;
    assert!(is_stop(
        a_heartbeat_rx.recv_timeout(T)?.context("A stop")?.payload()
    ));
    assert!(is_stop(
        b_heartbeat_rx.recv_timeout(T)?.context("B stop")?.payload()
    ));
    let a_counts = parse_counts(&echo_a.expect_line("bye", T)?)?;
    let b_counts = parse_counts(&echo_b.expect_line("bye", T)?)?;
    assert!(echo_a.wait_exit(T)?.success());
    assert!(echo_b.wait_exit(T)?.success());
    assert_eq!(
        a_counts["forwarded"], 4,
        "A: observation, weights, task, stop: {a_counts:?}"
    );
    assert_eq!(
        b_counts["forwarded"], 2,
        "B: observation, stop: {b_counts:?}"
    );
    assert!(a_heartbeat_rx.try_recv()?.is_none() && b_heartbeat_rx.try_recv()?.is_none());
    Ok(())
}
