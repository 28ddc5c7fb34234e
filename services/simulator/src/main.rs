//! `gdgr-simulator`: see the library crate.

fn main() -> std::process::ExitCode {
    gdgr_simulator::main()
}
