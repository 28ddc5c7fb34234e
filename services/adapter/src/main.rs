//! `gdgr-adapter`: the goal-adaptation worker; see `lib.rs`.
fn main() -> std::process::ExitCode {
    gdgr_adapter::main()
}
