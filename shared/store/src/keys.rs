//! Key layouts. Every integer is big-endian so that sled's byte order is numeric order and a
//! prefix selects a range: a domain's GC versions, a (domain, GC version)'s cached goals, a strip
//! of goals around x.
//!
//! | tree | key | bytes |
//! | --- | --- | --- |
//! | `meta` | ASCII names (`schema_version`, `next_task_id`, `exp_head`, ...) | - |
//! | `domains` | dynamics hash `u64` | 8 |
//! | `gc_policies`, `gc_weights` | dynamics hash `u64` ++ version `u32` | 12 |
//! | `goal_evals`, `goal_policies`, `goal_policy_weights` | dynamics hash `u64` ++ GC version `u32` ++ x mm `i32`* ++ y mm `i32`* | 20 |
//! | `tasks` | task id `u64` | 8 |
//! | `experiences` | sequence number `u64` | 8 |
//!
//! `i32`*: the goal in millimetres, rounded, with the sign bit flipped so negative coordinates sort
//! before positive ones.

use gdgr_core::Goal;

use crate::error::{Result, StoreError};
use crate::records::{DomainId, TaskId};

/// One key unit of a goal, metres: goals are quantised to millimetres.
pub const GOAL_QUANTUM_M: f64 = 0.001;

pub const DOMAIN_KEY_LEN: usize = 8;
pub const GC_KEY_LEN: usize = 12;
pub const GOAL_KEY_LEN: usize = 20;

/// Quantises a goal to millimetres; refuses non-finite or absurdly far goals.
pub fn quantise(goal: Goal) -> Result<[i32; 2]> {
    let mut q = [0i32; 2];
    for (k, v) in goal.0.iter().enumerate() {
        if !v.is_finite() {
            return Err(StoreError::Invalid {
                what: "goal",
                reason: format!("{goal} has a non-finite coordinate"),
            });
        }
        let m = (f64::from(*v) / GOAL_QUANTUM_M).round();
        if m.abs() > f64::from(i32::MAX / 2) {
            return Err(StoreError::Invalid {
                what: "goal",
                reason: format!("{goal} is out of range (|x| > 1000 km)"),
            });
        }
        q[k] = m as i32;
    }
    Ok(q)
}

pub fn enc_i32(v: i32) -> [u8; 4] {
    ((v as u32) ^ 0x8000_0000).to_be_bytes()
}

pub fn dec_i32(b: [u8; 4]) -> i32 {
    (u32::from_be_bytes(b) ^ 0x8000_0000) as i32
}

pub fn domain_key(d: DomainId) -> [u8; 8] {
    d.0.to_be_bytes()
}

pub fn gc_key(d: DomainId, version: u32) -> [u8; GC_KEY_LEN] {
    let mut k = [0u8; GC_KEY_LEN];
    k[..8].copy_from_slice(&d.0.to_be_bytes());
    k[8..].copy_from_slice(&version.to_be_bytes());
    k
}

pub fn goal_prefix(d: DomainId, gc_version: u32) -> [u8; 12] {
    gc_key(d, gc_version)
}

pub fn goal_key(d: DomainId, gc_version: u32, q: [i32; 2]) -> [u8; GOAL_KEY_LEN] {
    let mut k = [0u8; GOAL_KEY_LEN];
    k[..12].copy_from_slice(&gc_key(d, gc_version));
    k[12..16].copy_from_slice(&enc_i32(q[0]));
    k[16..].copy_from_slice(&enc_i32(q[1]));
    k
}

pub fn u64_key(v: u64) -> [u8; 8] {
    v.to_be_bytes()
}

pub fn task_key(id: TaskId) -> [u8; 8] {
    id.0.to_be_bytes()
}

pub fn parse_u64(k: &[u8]) -> Option<u64> {
    Some(u64::from_be_bytes(k.try_into().ok()?))
}

pub fn parse_gc_key(k: &[u8]) -> Option<(DomainId, u32)> {
    if k.len() != GC_KEY_LEN {
        return None;
    }
    Some((
        DomainId(u64::from_be_bytes(k[..8].try_into().ok()?)),
        u32::from_be_bytes(k[8..].try_into().ok()?),
    ))
}

pub fn parse_goal_key(k: &[u8]) -> Option<(DomainId, u32, [i32; 2])> {
    if k.len() != GOAL_KEY_LEN {
        return None;
    }
    let (d, v) = parse_gc_key(&k[..12])?;
    Some((
        d,
        v,
        [
            dec_i32(k[12..16].try_into().ok()?),
            dec_i32(k[16..].try_into().ok()?),
        ],
    ))
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A readable decoding of a key of `tree`, for messages.
pub fn describe_key(tree: &str, k: &[u8]) -> String {
    match tree {
        crate::store::META => format!("meta {:?}", String::from_utf8_lossy(k)),
        crate::store::DOMAINS | crate::store::DOMAIN_DECISIONS => match parse_u64(k) {
            Some(h) => format!("domain {}", DomainId(h)),
            None => format!("malformed domain key of {} bytes", k.len()),
        },
        crate::store::GC_POLICIES | crate::store::GC_WEIGHTS => match parse_gc_key(k) {
            Some((d, v)) => format!("domain {d}, GC v{v}"),
            None => format!("malformed GC key of {} bytes", k.len()),
        },
        crate::store::GOAL_EVALS
        | crate::store::GOAL_POLICIES
        | crate::store::GOAL_POLICY_WEIGHTS => match parse_goal_key(k) {
            Some((d, v, q)) => format!(
                "domain {d}, GC v{v}, goal ({:.3},{:.3})",
                f64::from(q[0]) * GOAL_QUANTUM_M,
                f64::from(q[1]) * GOAL_QUANTUM_M
            ),
            None => format!("malformed goal key of {} bytes", k.len()),
        },
        crate::store::TASKS => match parse_u64(k) {
            Some(id) => format!("task {id}"),
            None => format!("malformed task key of {} bytes", k.len()),
        },
        crate::store::ADAPTED_TASKS => match parse_u64(k) {
            Some(id) => format!("adapted task {id} (wire id)"),
            None => format!("malformed adapted-task key of {} bytes", k.len()),
        },
        crate::store::EXPERIENCES => match parse_u64(k) {
            Some(s) => format!("experience #{s}"),
            None => format!("malformed experience key of {} bytes", k.len()),
        },
        _ => format!("{} bytes", k.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn i32_encoding_sorts_numerically(a in any::<i32>(), b in any::<i32>()) {
            prop_assert_eq!(a.cmp(&b), enc_i32(a).cmp(&enc_i32(b)));
            prop_assert_eq!(dec_i32(enc_i32(a)), a);
        }

        #[test]
        fn goal_keys_round_trip_and_sort(d in any::<u64>(), v in any::<u32>(), x in -1.0e5f32..1.0e5, y in -1.0e5f32..1.0e5) {
            let q = quantise(Goal([x, y])).unwrap();
            let k = goal_key(DomainId(d), v, q);
            prop_assert_eq!(parse_goal_key(&k), Some((DomainId(d), v, q)));
            prop_assert!((f64::from(q[0]) * GOAL_QUANTUM_M - f64::from(x)).abs() <= 0.0005 + 1e-2 * 1e-3 * f64::from(x.abs()));
        }
    }

    #[test]
    fn quantise_refuses_nan_and_huge() {
        assert!(quantise(Goal([f32::NAN, 0.0])).is_err());
        assert!(quantise(Goal([f32::INFINITY, 0.0])).is_err());
        assert!(quantise(Goal([2.0e9, 0.0])).is_err());
        assert_eq!(quantise(Goal([-1.2345, 0.0004])).unwrap(), [-1235, 0]);
    }
}
