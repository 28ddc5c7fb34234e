//! Fuzzing the store's decoders: random bytes, and valid records truncated or with a byte
//! changed, fed to the decoder of every tree (and of the ledger file and observer exports)
//! through `gdgr_store::fuzz_decode`: never a panic, and valid bytes decode.

mod common;

use common::*;
use gdgr_core::Goal;
use gdgr_store::*;
use proptest::prelude::*;

/// Valid values of every tree, as the store writes them (read back raw from a real store).
fn valid_values() -> Vec<(String, Vec<u8>)> {
    let dir = TempDir::new("fuzz");
    {
        let (s, d, v) = store_with_gc(dir.path());
        let g = Goal([1.0, 2.0]);
        s.put_goal_policy(&goal_policy(d, v, g, vec![9; 64]))
            .unwrap();
        s.put_adapted(&AdaptedTask {
            wire_id: 7,
            task: task(d, v, &[g]),
            goal_evals: vec![],
            policy_ids: vec![0],
            experiences: vec![],
            state: AdaptedState::Pending,
            adapted_at_ms: 1,
        })
        .unwrap();
        s.update_information_state(
            Some(7),
            task(d, v, &[g, Goal([3.0, 3.0])]),
            &[GoalEval::new(d, v, g, eval(0.5), 0.1)],
            &[],
            &[experience(d, g, 8)],
        )
        .unwrap();
    }
    let mut out = Vec::new();
    let db = open_raw(dir.path()).unwrap();
    for t in TREES {
        for kv in db.open_tree(t).unwrap().iter() {
            let (_, v) = kv.unwrap();
            out.push((t.to_string(), v.to_vec()));
        }
    }
    drop(db);
    out.push((
        "ledger_file".into(),
        std::fs::read(dir.path().join(LEDGER_FILE)).unwrap(),
    ));
    out
}

fn values() -> &'static [(String, Vec<u8>)] {
    static V: std::sync::OnceLock<Vec<(String, Vec<u8>)>> = std::sync::OnceLock::new();
    V.get_or_init(valid_values)
}

#[test]
fn valid_values_decode_and_every_tree_is_covered() {
    for (t, v) in values() {
        assert_eq!(fuzz_decode(t, v), Ok(()), "{t}: {v:?}");
    }
    for t in [
        "domains",
        "gc_policies",
        "goal_evals",
        "goal_policies",
        "tasks",
        "experiences",
        "adapted_tasks",
        "ledger_file",
    ] {
        assert!(values().iter().any(|(n, _)| n == t), "no valid {t} value");
    }
    assert!(fuzz_decode("no_such_tree", b"x").is_err());
}

fn cases() -> u32 {
    std::env::var("GDGR_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_000)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(target in 0usize..14, bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let t = fuzz_targets()[target % fuzz_targets().len()];
        let _ = fuzz_decode(t, &bytes);
        // with a valid format byte in front, postcard gets to decode the rest
        let mut b = vec![1u8];
        b.extend_from_slice(&bytes);
        let _ = fuzz_decode(t, &b);
        b[0] = 2;
        let _ = fuzz_decode(t, &b);
    }

    #[test]
    fn truncated_and_mutated_values_never_panic(i in any::<usize>(), cut in any::<usize>(), at in any::<usize>(), x in any::<u8>()) {
        let (t, v) = &values()[i % values().len()];
        let n = cut % (v.len() + 1);
        let r = fuzz_decode(t, &v[..n]);
        if n < v.len() && t != "gc_weights" && t != "goal_policy_weights" && t != "meta" {
            // a record cut short is never read as a record (postcard reads every field)
            prop_assert!(r.is_err() || t == "ledger_file", "{t} cut to {n} of {} decoded", v.len());
        }
        if !v.is_empty() {
            let mut m = v.clone();
            m[at % v.len()] ^= x;
            let _ = fuzz_decode(t, &m);
        }
    }
}
