//! The adapter service binary (`gdgr-adapter`), for the multi-process tests.

fn main() -> std::process::ExitCode {
    gdgr_adapter::main()
}
