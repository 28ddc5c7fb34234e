//! Exit codes and how errors reach the user: one line per cause, like ripgrep.

use std::process::ExitCode;

/// Everything went as asked.
pub const OK: u8 = 0;
/// Something failed while working (I/O, a peer, an internal error).
pub const FAILURE: u8 = 1;
/// The input was wrong: an argument, a file, a value. Nothing was changed.
pub const INPUT: u8 = 2;

/// Marks an error as the user's input being wrong (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// Wraps any displayable error as bad input.
pub fn input(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(InputError(e.to_string()))
}

/// The exit code of an error: [`INPUT`] when its cause is bad input (an [`InputError`], or a
/// deployment that went down because a process exited with code 2), else [`FAILURE`].
pub fn code_of(e: &anyhow::Error) -> u8 {
    use crate::watch::{DeploymentDown, Halt};
    let input = e.chain().any(|c| {
        c.downcast_ref::<InputError>().is_some()
            || c.downcast_ref::<DeploymentDown>().is_some_and(|d| d.input)
            || matches!(c.downcast_ref::<Halt>(), Some(Halt::Down(d)) if d.input)
    });
    if input { INPUT } else { FAILURE }
}

/// Prints the error chain and maps it to an exit code.
pub fn report(result: anyhow::Result<()>) -> ExitCode {
    report_as("gdgr", result)
}

/// [`report`] for a program of another name (the service binaries).
pub fn report_as(program: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::from(OK),
        Err(e) => {
            eprintln!("{program}: error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            if crate::logging::has_log_file() {
                // The log file (what `gdgr run` quotes when the supervisor gives up on this
                // process) ends with the reason too, not only stderr.
                tracing::error!(error = %format!("{e:#}"), "{program} exits with an error");
            }
            ExitCode::from(code_of(&e))
        }
    }
}
