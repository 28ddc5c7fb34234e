//! `gdgr-learner`: see the library crate.

fn main() -> std::process::ExitCode {
    gdgr_learner::main()
}
