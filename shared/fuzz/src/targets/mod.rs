//! The fuzz targets: each feeds one input to a real parser or validator, the way its caller
//! does, and returns normally whatever the input (errors are fine, panics are bugs).

pub mod files;
pub mod gateway;
pub mod store;
pub mod text;
pub mod wire;

use crate::mutate::InputKind;

/// Builds a fresh harness (a target with its own scratch state, e.g. a temporary folder).
pub type HarnessFn = fn() -> Box<dyn FnMut(&[u8])>;

/// One fuzz target.
pub struct Target {
    /// `gdgr fuzz --target NAME`.
    pub name: &'static str,
    /// What it feeds the input to.
    pub about: &'static str,
    /// How the mutator edits its inputs.
    pub kind: InputKind,
    /// Valid inputs the cases are mutated from.
    pub seeds: fn() -> Result<Vec<Vec<u8>>, String>,
    pub harness: HarnessFn,
}

/// A harness from a plain function.
#[macro_export]
macro_rules! harness {
    ($f:expr) => {
        || Box::new($f) as Box<dyn FnMut(&[u8])>
    };
}

/// Every target, in the order `--target all` runs them.
pub fn targets() -> Vec<Target> {
    let mut t = text::targets();
    t.extend(files::targets());
    t.extend(store::targets());
    t.extend(wire::targets());
    t.extend(gateway::targets());
    t
}

/// The target of that name.
pub fn find(name: &str) -> Option<Target> {
    targets().into_iter().find(|t| t.name == name)
}

/// Input bytes as text the way a file read with `read_to_string` would fail or not: valid UTF-8
/// as is, anything else lossily (so random bytes still reach the parser).
pub fn text(input: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(input)
}
