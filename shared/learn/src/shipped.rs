//! The shipped four-rooms GC policy, compiled into every binary that links this crate.
//!
//! The commands name the policy by its folder in the repository ([`SHIPPED_POLICY_DIR`]), a path
//! relative to the working directory. Run from anywhere else (a script in another folder, an
//! installed binary), that folder is not there: [`load_policy`] then loads the copy compiled in
//! here, the same bytes as the repository's folder at build time, instead of recognizing
//! without a policy.

use std::path::Path;

use crate::error::Result;
use crate::policy::{Policy, PolicyMeta};

/// Where the shipped four-rooms policy lives, relative to the repository root: the default
/// policy folder of every command and service.
pub const SHIPPED_POLICY_DIR: &str = "policies/four_rooms";

/// Where the shipped transferable policy lives, relative to the repository root: a local-input
/// policy trained across generated mazes (the train example's header has its command), a
/// candidate of DomainAdaptationPhase for every new domain (`domain_candidates` of
/// `config/adapt.toml`).
pub const TRANSFER_POLICY_DIR: &str = "policies/transfer";

/// The shipped policy's files, as they were at build time (also the seeds of `gdgr fuzz`'s
/// policy target).
pub const FILES: [(&str, &[u8]); 3] = [
    (
        "policy.json",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/four_rooms/policy.json"
        )),
    ),
    (
        "actor.bpk",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/four_rooms/actor.bpk"
        )),
    ),
    (
        "critic.bpk",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/four_rooms/critic.bpk"
        )),
    ),
];

/// Where a policy was loaded from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicySource {
    /// The folder given (or the default folder, found).
    Folder,
    /// The copy compiled into the binary: the default folder was not found.
    Compiled,
}

/// The shipped policy from the copy compiled into this binary, decoded from memory (the one
/// decoding of a policy folder, [`Policy::from_bytes`]; errors name it as
/// `<compiled>/policies/four_rooms/...`). Nothing is written: an earlier version put the files
/// into the system's temporary directory first.
pub fn compiled_policy() -> Result<(Policy, PolicyMeta)> {
    let [(j, json), (a, actor), (c, critic)] = FILES;
    debug_assert_eq!([j, a, c], ["policy.json", "actor.bpk", "critic.bpk"]);
    Policy::from_bytes(
        &Path::new("<compiled>").join(SHIPPED_POLICY_DIR),
        json,
        actor.to_vec(),
        critic.to_vec(),
    )
}

/// Loads the policy in `dir`; when `dir` is the default ([`SHIPPED_POLICY_DIR`]) and holds no
/// policy here, the compiled copy of the shipped one. Any other folder that does not load is
/// an error naming it.
pub fn load_policy(dir: &Path) -> Result<(Policy, PolicyMeta, PolicySource)> {
    if dir == Path::new(SHIPPED_POLICY_DIR) && !dir.join("policy.json").exists() {
        let (p, m) = compiled_policy()?;
        return Ok((p, m, PolicySource::Compiled));
    }
    let (p, m) = Policy::load(dir)?;
    Ok((p, m, PolicySource::Folder))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiled_copy_is_the_shipped_policy() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (a, ma) = Policy::load(root.join(SHIPPED_POLICY_DIR)).unwrap();
        let (b, mb) = compiled_policy().unwrap();
        assert_eq!(ma, mb);
        let obs = [[-2.0f32, 1.5, 0.3, -0.2]];
        let goals = [[1.5f32, -2.5], [3.0, 3.0]];
        assert_eq!(a.act(&obs, &goals), b.act(&obs, &goals));
        // The default folder, not found from another working directory, falls back on it; any
        // other missing folder is an error.
        assert!(load_policy(Path::new("/nonexistent/policy")).is_err());
    }
}
