//! Entry points for fuzzing the store's decoders: every record decoder, by tree, and the files
//! the store reads besides sled's (the ledger file, observer exports). They return an error for
//! bytes they cannot read and never panic; `gdgr fuzz` and this crate's property tests drive them.

use crate::adapted::AdaptedTask;
use crate::observers::{Demonstration, ObserverRecord};
use crate::records::*;
use crate::store::*;

/// What [`fuzz_decode`] can decode besides the trees: the ledger file and an observer export.
pub const LEDGER_FILE_TARGET: &str = "ledger_file";
pub const OBSERVER_EXPORT_TARGET: &str = "observer_export";

/// Every target [`fuzz_decode`] accepts: each tree of schema v1, then the two files.
pub fn fuzz_targets() -> Vec<&'static str> {
    let mut t: Vec<&'static str> = TREES.to_vec();
    t.push(LEDGER_FILE_TARGET);
    t.push(OBSERVER_EXPORT_TARGET);
    t
}

/// Decodes `bytes` as a value of `tree` (as the store reads it, including the checks `check`
/// makes on a decoded record), or as one of the files ([`LEDGER_FILE_TARGET`],
/// [`OBSERVER_EXPORT_TARGET`]). Weights trees hold opaque bytes: any bytes are a value there.
/// `Err` names why the bytes are not a record; an unknown target is an `Err` too.
pub fn fuzz_decode(tree: &str, bytes: &[u8]) -> Result<(), String> {
    fn rec<T: Record>(bytes: &[u8]) -> Result<T, String> {
        decode_raw::<T>(&[], bytes)
    }
    match tree {
        META => match bytes.len() {
            4 | 8 => Ok(()),
            _ if bytes == meta_keys::KIND_VALUE => Ok(()),
            n => Err(format!(
                "{n} bytes: a meta value is a 4- or 8-byte counter or the store's kind"
            )),
        },
        DOMAINS => {
            let d = rec::<DomainRecord>(bytes)?;
            d.recompute_id().map(|_| ())
        }
        GC_POLICIES => rec::<GcPolicyMeta>(bytes).map(|m| {
            let _ = m.training();
        }),
        GC_WEIGHTS | GOAL_POLICY_WEIGHTS => Ok(()),
        GOAL_EVALS => {
            let e = rec::<GoalEval>(bytes)?;
            crate::keys::quantise(e.goal)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        GOAL_POLICIES => {
            let m = rec::<GoalPolicyMeta>(bytes)?;
            crate::keys::quantise(m.goal)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        TASKS => {
            let t = rec::<TaskRecord>(bytes)?;
            match t.decisions.iter().find_map(|d| d.mismatch()) {
                Some(why) => Err(why),
                None => Ok(()),
            }
        }
        EXPERIENCES => rec::<Experience>(bytes).map(|_| ()),
        ADAPTED_TASKS => {
            let a = rec::<AdaptedTask>(bytes)?;
            match a.task.decisions.iter().find_map(|d| d.mismatch()) {
                Some(why) => Err(why),
                None => Ok(()),
            }
        }
        OBSERVERS => rec::<ObserverRecord>(bytes).map(|_| ()),
        DOMAIN_DECISIONS => rec::<crate::domains::DomainDecision>(bytes)?
            .validate()
            .map_err(|e| e.to_string()),
        DEMOS => rec::<Demonstration>(bytes)?
            .validate()
            .map_err(|e| e.to_string()),
        LEDGER_FILE_TARGET => {
            let text = std::str::from_utf8(bytes).map_err(|e| e.to_string())?;
            serde_json::from_str::<crate::ledger::LedgerFile>(text)
                .map(|_| ())
                .map_err(|e| e.to_string())
        }
        OBSERVER_EXPORT_TARGET => rec::<ObserverRecord>(bytes).map(|_| ()),
        other => Err(format!(
            "unknown fuzz target {other:?}; targets: {}",
            fuzz_targets().join(", ")
        )),
    }
}
