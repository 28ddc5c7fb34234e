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

/// The shipped transferable policy's files ([`TRANSFER_POLICY_DIR`]), as they were at build
/// time: the candidate DomainAdaptationPhase measures on every new domain, there even when the
/// binary runs away from the repository.
pub const TRANSFER_FILES: [(&str, &[u8]); 3] = [
    (
        "policy.json",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/transfer/policy.json"
        )),
    ),
    (
        "actor.bpk",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/transfer/actor.bpk"
        )),
    ),
    (
        "critic.bpk",
        include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../policies/transfer/critic.bpk"
        )),
    ),
];

/// The compiled files of a shipped policy folder ([`SHIPPED_POLICY_DIR`] or
/// [`TRANSFER_POLICY_DIR`]); `None` for any other folder.
pub fn compiled_files(dir: &Path) -> Option<&'static [(&'static str, &'static [u8]); 3]> {
    if dir == Path::new(SHIPPED_POLICY_DIR) {
        Some(&FILES)
    } else if dir == Path::new(TRANSFER_POLICY_DIR) {
        Some(&TRANSFER_FILES)
    } else {
        None
    }
}

/// Decodes compiled policy files; errors name them as `<compiled>/<dir>/...`.
fn decode(dir: &str, files: &[(&str, &[u8]); 3]) -> Result<(Policy, PolicyMeta)> {
    let [(j, json), (a, actor), (c, critic)] = *files;
    debug_assert_eq!([j, a, c], ["policy.json", "actor.bpk", "critic.bpk"]);
    Policy::from_bytes(
        &Path::new("<compiled>").join(dir),
        json,
        actor.to_vec(),
        critic.to_vec(),
    )
}

/// The shipped transferable policy from the copy compiled into this binary (as
/// [`compiled_policy`] for the four-rooms one).
pub fn compiled_transfer_policy() -> Result<(Policy, PolicyMeta)> {
    decode(TRANSFER_POLICY_DIR, &TRANSFER_FILES)
}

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
    decode(SHIPPED_POLICY_DIR, &FILES)
}

/// Loads the policy in `dir`; when `dir` is a shipped folder ([`SHIPPED_POLICY_DIR`],
/// [`TRANSFER_POLICY_DIR`]) and holds no policy here, the compiled copy of it. Any other folder
/// that does not load is an error naming it.
pub fn load_policy(dir: &Path) -> Result<(Policy, PolicyMeta, PolicySource)> {
    if let Some(files) = compiled_files(dir)
        && !dir.join("policy.json").exists()
    {
        let (p, m) = decode(&dir.display().to_string(), files)?;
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

    #[test]
    fn the_compiled_transfer_policy_is_the_repository_folder() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let folder = root.join(TRANSFER_POLICY_DIR);
        let (a, ma) = Policy::load(&folder).unwrap();
        let (b, mb) = compiled_transfer_policy().unwrap();
        assert_eq!(ma, mb);
        assert_eq!(
            mb.config.input,
            crate::InputKind::Local,
            "the transferable policy is local-input"
        );
        // Same packed weights as the folder: the store's import dedups them.
        assert_eq!(
            crate::pack_policy_files("<compiled>", &TRANSFER_FILES).unwrap(),
            crate::pack_policy_dir(&folder).unwrap()
        );
        // Acts the same on the maze its metadata names.
        let maze = gdgr_core::Maze::parse(&mb.map, &mb.maze_ascii).unwrap();
        let pa = a.for_maze(&maze);
        let pb = b.for_maze(&maze);
        let c = maze.cell_center(maze.free_cells()[0]);
        let g = maze.cell_center(*maze.free_cells().last().unwrap());
        let obs = [[c[0], c[1], 0.1, -0.2]];
        assert_eq!(pa.act(&obs, &[g]), pb.act(&obs, &[g]));
        // The two compiled copies differ (not the same bytes twice).
        assert_ne!(FILES[1].1, TRANSFER_FILES[1].1);
    }

    #[test]
    fn a_missing_shipped_folder_loads_its_compiled_copy_and_another_is_an_error() {
        // Relative to a working directory that does not hold them: the test's own.
        let cwd = std::env::current_dir().unwrap();
        if cwd.join(TRANSFER_POLICY_DIR).join("policy.json").exists() {
            // Run from the repository root: the folder is there and loads from it.
            let (_, _, s) = load_policy(Path::new(TRANSFER_POLICY_DIR)).unwrap();
            assert_eq!(s, PolicySource::Folder);
        } else {
            let (_, m, s) = load_policy(Path::new(TRANSFER_POLICY_DIR)).unwrap();
            assert_eq!(s, PolicySource::Compiled);
            assert_eq!(m.config.input, crate::InputKind::Local);
        }
        let e = load_policy(Path::new("policies/not-shipped")).unwrap_err();
        assert!(e.to_string().contains("not-shipped"), "{e}");
    }
}
