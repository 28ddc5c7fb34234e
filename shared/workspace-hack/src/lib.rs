//! Build-only (see `Cargo.toml`): no code. Every gdgr crate reaches it through `gdgr-core`, so
//! a build of any subset of the workspace resolves the shared dependencies with the same
//! features as `cargo test --workspace`, and the compiled dependencies are reused.
