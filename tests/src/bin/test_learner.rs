//! The learner service binary, for the multi-process tests.

fn main() -> std::process::ExitCode {
    gdgr_learner::main()
}
