//! Exit codes and how errors reach the user: one line per cause, like ripgrep.

use std::process::ExitCode;

/// Everything went as asked.
pub const OK: u8 = 0;
/// Something failed while working (I/O, a peer, an internal error).
pub const FAILURE: u8 = 1;
/// The input was wrong: an argument, a file, a value. Nothing was changed.
pub const INPUT: u8 = 2;
/// `gdgr adapt`: the adaptation ran, but at least one goal was refused (in a wall, outside the
/// map, unreachable, or the policy failed it); the table says which and why.
pub const REFUSED: u8 = 3;
/// A job was stopped by a signal (SIGINT/SIGTERM) before it finished its work: `gdgr-learner`
/// before its `--updates` or `--until-success` (a learner without a target ends only by a
/// signal: 0), the supervisor of a job deployment whose finishing child exited so, and `gdgr
/// train` then. Its state is saved (the learner's final checkpoint): the same command resumes it.
pub const STOPPED: u8 = 4;
/// stdout was closed by its reader (`gdgr ... | head -1`): the output was cut short, nothing
/// else went wrong. 141 = 128 + SIGPIPE, the status a shell shows for any program the closed
/// pipe stopped, so that `set -o pipefail` scripts can tell.
pub const BROKEN_PIPE: u8 = 141;

/// Marks an error as the user's input being wrong (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// Wraps any displayable error as bad input. The whole cause chain of an `anyhow::Error` is kept
/// in the message (`{:#}`: "task sequence F: line 3, column 9: ..."), never just its outer context.
pub fn input(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(InputError(format!("{e:#}")))
}

/// An error that makes the command exit with `code` (e.g. [`REFUSED`]) after printing it.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CodedError {
    pub code: u8,
    pub message: String,
}

/// An error with its own exit code.
pub fn with_code(code: u8, message: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(CodedError {
        code,
        message: message.into(),
    })
}

/// The exit code of an error: the code of a [`CodedError`] in its chain; [`INPUT`] when its cause
/// is bad input (an [`InputError`], or a deployment that went down because a process exited with
/// code 2); else [`FAILURE`].
pub fn code_of(e: &anyhow::Error) -> u8 {
    use crate::watch::{DeploymentDown, Halt};
    if let Some(c) = e.chain().find_map(|c| c.downcast_ref::<CodedError>()) {
        return c.code;
    }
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

#[cfg(test)]
mod tests {
    use anyhow::Context;

    use super::*;

    #[test]
    fn bad_input_keeps_the_whole_cause_chain() {
        let inner: anyhow::Result<()> = Err(anyhow::anyhow!("line 3, column 9: expected `\"`"));
        let e = input(inner.context("task sequence F").unwrap_err());
        assert_eq!(
            e.to_string(),
            "task sequence F: line 3, column 9: expected `\"`"
        );
        assert!(e.downcast_ref::<InputError>().is_some());
        assert_eq!(input("plain").to_string(), "plain");
    }
}
