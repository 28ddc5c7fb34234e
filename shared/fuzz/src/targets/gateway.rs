//! What a gateway receives from a peer over zenoh: an envelope (magic, version, type name) around
//! a message's bytes, opened for the type the service carries (`gdgr_gateway::envelope::open`)
//! and checked as the gateway's local sender, server or client checks it before anything reads
//! it (`gdgr_msg::carry::Carried::check_arrival`: exact size, then validation; a weights sample's
//! header against its payload), then the task a request announces. The input's first byte picks
//! the carried service (`Carried::ALL[b / 2 % 9]`) and whether the bytes are its response
//! (`b % 2`); the rest is the envelope.

use std::hint::black_box;

use gdgr_gateway::envelope;
use gdgr_msg::carry::Carried;

use super::Target;
use super::wire::{
    seed_gr_task, seed_observation, seed_posterior, seed_recognition_task, seed_reply, seed_weights,
};
use crate::mutate::InputKind;
use crate::wire::Wire;

pub fn targets() -> Vec<Target> {
    vec![Target {
        name: "gateway-arrival",
        about: "a peer gateway's envelope: opened for the carried type, then checked as the \
                local sender, server or client would",
        kind: InputKind::Binary,
        seeds: || Ok(seeds()),
        harness: crate::harness!(arrival),
    }]
}

fn pick(selector: u8) -> (Carried, bool) {
    let c = Carried::ALL[(selector as usize / 2) % Carried::ALL.len()];
    (c, selector % 2 == 1)
}

fn selector(c: Carried, response: bool) -> u8 {
    let i = Carried::ALL.iter().position(|&x| x == c).unwrap_or(0);
    (i * 2) as u8 + u8::from(response)
}

fn type_name(c: Carried, response: bool) -> Option<&'static str> {
    if response {
        c.response_type_name()
    } else {
        Some(c.type_name())
    }
}

fn arrival(input: &[u8]) {
    let Some((&sel, rest)) = input.split_first() else {
        return;
    };
    let (c, response) = pick(sel);
    let Some(name) = type_name(c, response) else {
        return;
    };
    if let Ok(payload) = envelope::open(rest, name)
        && black_box(c.check_arrival(payload, response)).is_ok()
        && !response
    {
        black_box(c.announced_task(payload));
    }
}

/// Valid arrivals: each a selector byte and a sealed message of the service's type.
fn seeds() -> Vec<Vec<u8>> {
    let ack = gdgr_msg::TaskAck::new(7, gdgr_msg::RequestStatus::Accepted, 100);
    let sealed = [
        (Carried::Feed, false, seed_observation().to_bytes()),
        (Carried::Posterior, false, seed_posterior().to_bytes()),
        (Carried::Weights, false, seed_weights().to_bytes()),
        (
            Carried::Recognize,
            false,
            seed_recognition_task().to_bytes(),
        ),
        (Carried::Recognize, true, ack.to_bytes()),
        (Carried::Adapt, false, seed_gr_task().to_bytes()),
        (Carried::Adapt, true, seed_reply().to_bytes()),
    ];
    sealed
        .into_iter()
        .map(|(c, response, bytes)| {
            let mut env = Vec::new();
            envelope::seal(
                type_name(c, response).expect("a carried type"),
                &bytes,
                &mut env,
            );
            let mut input = vec![selector(c, response)];
            input.extend_from_slice(&env);
            input
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_seed_arrives_and_a_changed_type_is_refused() {
        for s in seeds() {
            let (c, response) = pick(s[0]);
            let name = type_name(c, response).unwrap();
            let payload = envelope::open(&s[1..], name).unwrap();
            c.check_arrival(payload, response)
                .unwrap_or_else(|e| panic!("{name}: seed refused: {e}"));
            // the same bytes announced as the other direction's type are refused
            if let Some(other) = type_name(c, !response) {
                assert!(
                    envelope::open(&s[1..], other).is_err(),
                    "{name} read as {other}"
                );
            }
        }
    }
}
