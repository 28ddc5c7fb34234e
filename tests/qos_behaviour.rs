//! The QoS table in practice (one process, real iceoryx2 IPC services under a unique prefix):
//! reliable services push back with a bounded timeout instead of losing data, latest-wins
//! services overwrite and never block, history reaches late subscribers, every wait is bounded,
//! and a peer with a different message layout cannot open a service.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use gdgr_msg::iceoryx2::prelude::*;
use gdgr_msg::qos::{self, RELIABLE_TIMEOUT};
use gdgr_msg::{
    Endpoints, Ipc, IpcError, ServiceKind, ServiceNames, create_node, set_iceoryx_log_level,
};
use gdgr_tests::*;

const T: Duration = Duration::from_secs(10);

fn setup(tag: &str) -> Result<(Node<Ipc>, ServiceNames)> {
    set_iceoryx_log_level(LogLevel::Error);
    let node = create_node(&format!("qos-{tag}"))?;
    Ok((node, ServiceNames::new(&unique_prefix(tag))?))
}

#[test]
fn reliable_transitions_push_back_then_fail_after_the_timeout() -> Result<()> {
    let (node, names) = setup("reliable")?;
    let ep = Endpoints::new(&node, &names);
    let rx = ep.transitions_receiver()?; // the learner, up first
    let tx = ep.transitions_sender()?; // a rollout worker joining later
    rx.update_connections()?; // attach to the new worker now (a receive would do it too)
    let buffer = qos::TRANSITIONS.subscriber_buffer as u64;
    for seq in 0..buffer {
        assert_eq!(tx.send(&chunk(1, 1, seq, 4))?, 1);
    }
    // The buffer is full and nobody reads: the send retries for RELIABLE_TIMEOUT, then fails.
    let t0 = Instant::now();
    let err = tx
        .send(&chunk(1, 1, buffer, 4))
        .expect_err("a full reliable buffer must not overwrite");
    let waited = t0.elapsed();
    assert!(matches!(err, IpcError::Iceoryx { op: "send", .. }), "{err}");
    assert!(
        waited >= RELIABLE_TIMEOUT - Duration::from_millis(50),
        "gave up after {waited:?}"
    );
    assert!(
        waited < RELIABLE_TIMEOUT + Duration::from_secs(3),
        "blocked {waited:?}"
    );
    // Nothing was lost or overwritten: every chunk, in order.
    for seq in 0..buffer {
        let got = rx
            .try_recv()?
            .with_context(|| format!("chunk {seq} lost"))?;
        assert_eq!(got.payload().chunk_seq, seq);
    }
    assert!(rx.try_recv()?.is_none());
    // With room again, sending works at once.
    assert_eq!(tx.send(&chunk(1, 1, buffer + 1, 4))?, 1);
    assert_eq!(tx.shortfalls(), 0);
    Ok(())
}

/// The caveat of iceoryx2 backpressure, pinned down: a receiver that has not attached to a new
/// publisher yet (no receive since the publisher appeared) gets at most `subscriber_buffer`
/// samples; the rest are dropped without blocking. The sender reports it as a shortfall.
#[test]
fn unattached_receiver_is_reported_as_a_shortfall() -> Result<()> {
    let (node, names) = setup("unattached")?;
    let ep = Endpoints::new(&node, &names);
    let rx = ep.feed_receiver(1)?;
    let tx = ep.feed_sender(1)?;
    assert_eq!(tx.receivers(), 1);
    let buffer = qos::FEED.subscriber_buffer as u64;
    for step in 0..buffer {
        assert_eq!(
            tx.send(&observation(1, step))?,
            1,
            "queued for the receiver while it is not attached"
        );
    }
    let t0 = Instant::now();
    assert_eq!(
        tx.send(&observation(1, buffer))?,
        0,
        "dropped: the receiver never attached"
    );
    assert!(
        t0.elapsed() < Duration::from_secs(1),
        "no backpressure on an unattached receiver"
    );
    assert_eq!(tx.shortfalls(), 1);
    // The first receive attaches; from then on the service is reliable again.
    assert_eq!(rx.try_recv()?.context("queued sample")?.payload().step, 0);
    let mut n = 1;
    while rx.try_recv()?.is_some() {
        n += 1;
    }
    assert_eq!(n, buffer);
    assert_eq!(tx.send(&observation(1, buffer + 1))?, 1);
    assert_eq!(tx.shortfalls(), 1);
    Ok(())
}

#[test]
fn latest_wins_services_overwrite_and_never_block() -> Result<()> {
    let (node, names) = setup("latest")?;
    let ep = Endpoints::new(&node, &names);
    let weights_rx = ep.weights_receiver()?;
    let weights_tx = ep.weights_sender()?;
    let posterior_rx = ep.posterior_receiver(1)?;
    let posterior_tx = ep.posterior_sender(1)?;
    let t0 = Instant::now();
    for v in 1..=20u64 {
        weights_tx.publish(v, 1, &weights(1000 + v as usize, v as u32))?;
        posterior_tx.send(&posterior(1, v, 4))?;
    }
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "latest-wins sends must not block"
    );
    let newest = weights_rx.latest()?.context("no weights")?;
    assert_eq!(newest.user_header().version, 20);
    assert_eq!(newest.payload(), &weights(1020, 20)[..]);
    drop(newest);
    assert!(weights_rx.try_recv()?.is_none());
    assert_eq!(
        posterior_rx
            .latest()?
            .context("no posterior")?
            .payload()
            .step,
        20
    );
    // an answer already there is taken while polling
    posterior_tx.send(&posterior(1, 21, 4))?;
    let p = posterior_rx.recv_answer(qos::ANSWER_SPIN, T)?;
    assert_eq!(p.context("no answer")?.payload().step, 21);
    Ok(())
}

#[test]
fn late_weights_subscriber_gets_the_current_policy() -> Result<()> {
    let (node, names) = setup("history")?;
    let ep = Endpoints::new(&node, &names);
    let tx = ep.weights_sender()?;
    let header = tx.publish(7, 2, &weights(200_000, 7))?;
    let rx = ep.weights_receiver()?; // a simulator that starts after the learner published
    tx.update_connections()?; // delivers the history now instead of at the next publish
    let got = rx.recv_timeout(T)?.context("history not delivered")?;
    assert_eq!(*got.user_header(), header);
    Ok(())
}

#[test]
fn every_wait_is_bounded() -> Result<()> {
    let (node, names) = setup("timeouts")?;
    let ep = Endpoints::new(&node, &names);
    let rx = ep.feed_receiver(1)?;
    let t0 = Instant::now();
    assert!(rx.recv_timeout(Duration::from_millis(200))?.is_none());
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(200) && waited < Duration::from_secs(2),
        "{waited:?}"
    );

    // an answer's wait: polls, then sleeps, and ends at its timeout whichever is longer
    let t0 = Instant::now();
    assert!(
        rx.recv_answer(qos::ANSWER_SPIN, Duration::from_millis(100))?
            .is_none()
    );
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(100) && waited < Duration::from_secs(2),
        "{waited:?}"
    );
    let t0 = Instant::now();
    assert!(
        rx.recv_answer(Duration::from_secs(60), Duration::from_millis(100))?
            .is_none()
    );
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "the spin outlived the timeout"
    );

    let server = ep.outcome_server()?;
    assert!(server.wait_request(Duration::from_millis(50))?.is_none());
    drop(server);
    // No server at all: the client learns at once instead of waiting for the timeout.
    let client = ep.adapt_client()?;
    let pending = client.send(&gr_task(1, 2))?;
    let t0 = Instant::now();
    assert!(matches!(
        client.wait_response(&pending, T),
        Err(IpcError::NoResponse { .. })
    ));
    assert!(t0.elapsed() < Duration::from_secs(1));
    Ok(())
}

#[test]
fn a_peer_with_another_layout_cannot_open_a_service() -> Result<()> {
    let (node, names) = setup("types")?;
    let ep = Endpoints::new(&node, &names);
    let _rx = ep.feed_receiver(1)?;
    let name = names.service_name(ServiceKind::Feed { task_id: 1 })?;
    // Same name, different payload type: iceoryx2 compares type name, size and alignment.
    let wrong = node
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .open();
    assert!(wrong.is_err(), "opening the feed as u64 must fail");
    // Same type, but asking for more than the table allows (what a stale binary might do).
    let greedy = node
        .service_builder(&name)
        .publish_subscribe::<gdgr_msg::FeedObservation>()
        .subscriber_max_buffer_size(qos::FEED.subscriber_buffer * 2)
        .open();
    assert!(
        greedy.is_err(),
        "an open asking for a bigger buffer than the creator set must fail"
    );
    Ok(())
}
