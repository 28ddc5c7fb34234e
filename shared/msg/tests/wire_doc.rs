//! docs/WIRE.md cannot drift: every payload table (field names in order, types, offsets, sizes),
//! every type name, size and alignment, the QoS and event tables, the event ids, the codes and
//! the domain hashes written there are checked against the Rust definitions.

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of, size_of_val};

use gdgr_msg::iceoryx2::prelude::ZeroCopySend;
use gdgr_msg::qos::{self, EventQos, PubSubQos, RequestResponseQos};
use gdgr_msg::{
    FeedObservation, OutcomeAck, Posterior, RecognitionTask, RequestStatus, TaskAck, TaskOutcome,
    TaskRejection,
};

const WIRE_MD: &str = include_str!("../../../docs/WIRE.md");

/// One row of a payload table: field, type, offset, size.
type Row = (String, String, usize, usize);

/// The real layout of one message type: its type name, size, alignment and every field (the
/// destructuring pattern makes this fail to compile when a field is added or renamed).
struct Layout {
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Row>,
}

fn short_type(full: &str) -> String {
    // "gdgr_msg::demo::AgentName" -> "AgentName"; arrays and primitives are unchanged
    if full.starts_with('[') {
        full.to_string()
    } else {
        full.rsplit("::").next().unwrap_or(full).to_string()
    }
}

macro_rules! layout {
    ($t:ident { $($f:ident),+ $(,)? }) => {{
        let v = $t::default();
        #[allow(unused_variables)]
        let $t { $($f),+ } = v;
        Layout {
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((
                stringify!($f).to_string(),
                short_type(std::any::type_name_of_val(&v.$f)),
                offset_of!($t, $f),
                size_of_val(&v.$f),
            )),+],
        }
    }};
}

fn layouts() -> BTreeMap<&'static str, Layout> {
    let all = [
        (
            "RecognitionTask",
            layout!(RecognitionTask {
                task_id,
                domain_hash,
                adaptation_micros,
                policy_ids,
                goals,
                n_goals,
                true_goal,
                flags,
                reserved,
                agent,
            }),
        ),
        (
            "TaskAck",
            layout!(TaskAck {
                task_id,
                n_steps,
                status,
                reason,
                reserved,
            }),
        ),
        (
            "FeedObservation",
            layout!(FeedObservation {
                task_id,
                step,
                state,
                action,
                has_action,
                flags,
                reserved,
                seq,
            }),
        ),
        (
            "Posterior",
            layout!(Posterior {
                task_id,
                step,
                n_goals,
                argmax,
                entropy,
                flags,
                probabilities,
            }),
        ),
        (
            "TaskOutcome",
            layout!(TaskOutcome {
                task_id,
                n_observations,
                adaptation_micros,
                recognition_micros,
                wall_micros,
                n_goals,
                recognized_goal,
                true_goal,
                confidence,
                settled_after,
                n_rejected,
                final_posterior,
            }),
        ),
        (
            "OutcomeAck",
            layout!(OutcomeAck {
                task_id,
                status,
                reserved,
            }),
        ),
    ];
    all.into_iter().collect()
}

/// The cells of a markdown table row, backquotes stripped; None for a non-row or the rule.
fn cells(line: &str) -> Option<Vec<String>> {
    let l = line.trim();
    if !l.starts_with('|') || l.starts_with("|---") {
        return None;
    }
    Some(
        l.trim_matches('|')
            .split('|')
            .map(|c| c.trim().trim_matches('`').to_string())
            .collect(),
    )
}

/// The table (header row and body rows) right after the first line starting with `anchor`
/// (a heading), within its section.
fn table_after<'a>(doc: &'a str, anchor: &str) -> (Vec<&'a str>, Vec<Vec<String>>) {
    let lines: Vec<&str> = doc.lines().collect();
    let start = lines
        .iter()
        .position(|l| l.starts_with(anchor))
        .unwrap_or_else(|| panic!("docs/WIRE.md has no line starting with {anchor:?}"));
    let mut prose = Vec::new();
    let mut i = start + 1;
    while i < lines.len() && !lines[i].trim_start().starts_with('|') {
        assert!(
            !lines[i].starts_with('#'),
            "docs/WIRE.md: no table under {anchor:?}"
        );
        prose.push(lines[i]);
        i += 1;
    }
    let mut rows = Vec::new();
    let mut header = true;
    while i < lines.len() && lines[i].trim_start().starts_with('|') {
        if let Some(c) = cells(lines[i]) {
            if header {
                header = false;
            } else {
                rows.push(c);
            }
        }
        i += 1;
    }
    (prose, rows)
}

fn num(s: &str, what: &str) -> usize {
    s.parse()
        .unwrap_or_else(|_| panic!("docs/WIRE.md: {what}: {s:?} is not a number"))
}

/// What is wrong with the payload sections of `doc`: every `### Name` section must have the
/// sentence "Type name `X`, size N, alignment A." and a field table equal to the Rust type's.
fn payload_problems(doc: &str) -> Vec<String> {
    let mut problems = Vec::new();
    let mut documented = Vec::new();
    for (name, l) in &layouts() {
        let (prose, rows) = table_after(doc, &format!("### {name}"));
        let text = prose.join(" ");
        let want = format!(
            "Type name `{}`, size {}, alignment {}.",
            l.type_name, l.size, l.align
        );
        if !text.contains(&want) {
            problems.push(format!(
                "section {name}: expected the sentence {want:?}, found {text:?}"
            ));
        }
        let rows: Vec<Row> = rows
            .iter()
            .map(|c| {
                assert!(c.len() >= 4, "docs/WIRE.md, {name}: short row {c:?}");
                (
                    c[0].clone(),
                    c[1].clone(),
                    num(&c[2], &format!("{name}.{} offset", c[0])),
                    num(&c[3], &format!("{name}.{} size", c[0])),
                )
            })
            .collect();
        for (i, (d, r)) in rows.iter().zip(&l.fields).enumerate() {
            if d != r {
                problems.push(format!(
                    "{name} row {i}: documented (field, type, offset, size) {d:?}, the Rust type has {r:?}"
                ));
            }
        }
        if rows.len() != l.fields.len() {
            problems.push(format!(
                "{name}: {} rows documented, the type has {} fields",
                rows.len(),
                l.fields.len()
            ));
        }
        documented.push(l.type_name);
    }
    // every type name the services table uses is one of the documented payloads
    let (_, services) = table_after(doc, "## Service names");
    for row in services {
        for name in [&row[2], &row[3]] {
            if name.starts_with("gdgr.") && !documented.contains(&name.as_str()) {
                problems.push(format!(
                    "service {} uses {name}, which has no payload section",
                    row[0]
                ));
            }
        }
    }
    problems
}

#[test]
fn payload_tables_match_the_rust_types() {
    let problems = payload_problems(WIRE_MD);
    assert!(
        problems.is_empty(),
        "docs/WIRE.md:\n{}",
        problems.join("\n")
    );
    for (name, l) in layouts() {
        // no implicit padding: the fields cover the type exactly
        let covered: usize = l.fields.iter().map(|f| f.3).sum();
        assert_eq!(covered, l.size, "{name} has implicit padding");
    }
}

/// The check fails on a wrong row, a missing row, a wrong type name or size.
#[test]
fn a_wrong_document_is_caught() {
    for (good, bad) in [
        ("| `seq` | `u32` | 44 | 4 |", "| `seq` | `u32` | 40 | 4 |"),
        (
            "| `reason` | `u8` | 17 | 1 |",
            "| `reason` | `u16` | 17 | 1 |",
        ),
        ("| `flags` | `u32` | 544 | 4 | `STATES_ONLY` |\n", ""),
        (
            "`gdgr.Posterior.v2`, size 160",
            "`gdgr.Posterior.v1`, size 160",
        ),
        (
            "`gdgr.TaskAck.v2`, size 24, alignment 8",
            "`gdgr.TaskAck.v2`, size 24, alignment 4",
        ),
    ] {
        assert!(WIRE_MD.contains(good), "docs/WIRE.md has no {good:?}");
        let wrong = WIRE_MD.replacen(good, bad, 1);
        assert!(
            !payload_problems(&wrong).is_empty(),
            "replacing {good:?} by {bad:?} went unnoticed"
        );
    }
}

fn pubsub_row(q: &PubSubQos) -> Vec<String> {
    let safe = if q.delivery.safe_overflow() {
        "yes"
    } else {
        "no"
    };
    vec![
        q.max_publishers.to_string(),
        q.max_subscribers.to_string(),
        q.max_nodes.to_string(),
        q.subscriber_buffer.to_string(),
        q.history.to_string(),
        q.max_borrowed.to_string(),
        safe.to_string(),
    ]
}

fn request_response_row(q: &RequestResponseQos) -> Vec<String> {
    let safe = if q.delivery.safe_overflow() {
        "yes"
    } else {
        "no"
    };
    vec![
        q.max_servers.to_string(),
        q.max_clients.to_string(),
        q.max_nodes.to_string(),
        q.max_active_requests_per_client.to_string(),
        q.response_buffer.to_string(),
        "-".to_string(),
        safe.to_string(),
    ]
}

fn event_row(q: &EventQos) -> Vec<String> {
    vec![
        q.max_notifiers.to_string(),
        q.max_listeners.to_string(),
        q.max_nodes.to_string(),
    ]
}

#[test]
fn qos_tables_match_gdgr_msg_qos() {
    let data: BTreeMap<&str, Vec<String>> = [
        ("recognize", request_response_row(&qos::RECOGNIZE)),
        ("feed/<task>", pubsub_row(&qos::FEED)),
        ("posterior/<task>", pubsub_row(&qos::POSTERIOR)),
        ("outcome", request_response_row(&qos::OUTCOME)),
    ]
    .into_iter()
    .collect();
    let (_, rows) = table_after(WIRE_MD, "## QoS a client must open with");
    let doc: BTreeMap<&str, Vec<String>> = rows
        .iter()
        .map(|r| (r[0].as_str(), r[1..].to_vec()))
        .collect();
    assert_eq!(
        doc, data,
        "docs/WIRE.md QoS table (left) vs gdgr_msg::qos (right)"
    );

    let events: BTreeMap<&str, Vec<String>> = [
        (
            "recognize",
            event_row(&EventQos::for_request_response(&qos::RECOGNIZE)),
        ),
        ("feed/<task>", event_row(&EventQos::for_pubsub(&qos::FEED))),
        (
            "posterior/<task>",
            event_row(&EventQos::for_pubsub(&qos::POSTERIOR)),
        ),
        (
            "outcome",
            event_row(&EventQos::for_request_response(&qos::OUTCOME)),
        ),
    ]
    .into_iter()
    .collect();
    let (_, rows) = table_after(WIRE_MD, "The event service beside each");
    let doc: BTreeMap<&str, Vec<String>> = rows
        .iter()
        .map(|r| (r[0].as_str(), r[1..].to_vec()))
        .collect();
    assert_eq!(doc, events, "docs/WIRE.md event QoS table vs gdgr_msg::qos");
    assert!(
        WIRE_MD.contains(&format!("`event_id_max_value` {}", qos::event::MAX_ID)),
        "docs/WIRE.md must give event_id_max_value {}",
        qos::event::MAX_ID
    );

    let (_, rows) = table_after(WIRE_MD, "Event ids");
    let doc: Vec<(String, usize)> = rows
        .iter()
        .map(|r| (r[0].clone(), num(&r[1], "event id")))
        .collect();
    let real = vec![
        (
            "SAMPLE_SENT".to_string(),
            qos::event::SAMPLE_SENT.as_value(),
        ),
        (
            "REQUEST_SENT".to_string(),
            qos::event::REQUEST_SENT.as_value(),
        ),
        (
            "RESPONSE_SENT".to_string(),
            qos::event::RESPONSE_SENT.as_value(),
        ),
    ];
    assert_eq!(doc, real, "docs/WIRE.md event ids vs gdgr_msg::qos::event");
}

#[test]
fn codes_match() {
    let (_, rows) = table_after(WIRE_MD, "## Codes");
    let doc: BTreeMap<String, u64> = rows
        .iter()
        .map(|r| (r[0].replace('`', ""), num(&r[1], &r[0]) as u64))
        .collect();
    let mut real: BTreeMap<String, u64> = BTreeMap::new();
    for s in RequestStatus::ALL {
        real.insert(format!("TaskAck.status {s:?}"), s.code() as u64);
    }
    real.insert("TaskAck.reason none".into(), 0);
    for r in TaskRejection::ALL {
        real.insert(format!("TaskAck.reason {r:?}"), r.code() as u64);
    }
    real.insert(
        "FeedObservation.flags END_OF_TRACE".into(),
        FeedObservation::END_OF_TRACE as u64,
    );
    real.insert(
        "FeedObservation.flags ABORTED".into(),
        FeedObservation::ABORTED as u64,
    );
    real.insert(
        "RecognitionTask.flags STATES_ONLY".into(),
        RecognitionTask::STATES_ONLY as u64,
    );
    real.insert("Posterior.flags FINAL".into(), Posterior::FINAL as u64);
    assert_eq!(doc, real, "docs/WIRE.md codes (left) vs gdgr-msg (right)");
}

#[test]
fn domain_hashes_match() {
    let (_, rows) = table_after(WIRE_MD, "## Domain hashes");
    assert!(!rows.is_empty());
    for r in rows {
        let maze = gdgr_core::Maze::load(&r[0]).expect("documented map loads");
        let real = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
        let doc = u64::from_str_radix(r[1].trim_start_matches("0x"), 16).expect("hex hash");
        assert_eq!(
            doc, real,
            "docs/WIRE.md: domain hash of {} is {doc:#018x}, dynamics_hash gives {real:#018x}",
            r[0]
        );
    }
}
