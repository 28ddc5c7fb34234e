//! Asking a service and waiting for its answer with a deadline: the one request loop of every
//! client (the lifelong job, `gdgr adapt`, `gdgr feed`).
//!
//! The wait is cut into slices of at most [`WAIT_SLICE`]; between slices the caller's
//! `keep_going` runs (a process beats and checks for a stop there). A request the server
//! dropped ([`IpcError::NoResponse`]: it exited or restarted mid-request), or one that could not
//! be sent, is sent again after [`RETRY_PAUSE`] when the [`Ask`] says `resend`, until the
//! deadline.

use std::time::{Duration, Instant};

use gdgr_msg::{Client, IpcError, Message};

/// Longest single wait between two calls of `keep_going`.
pub const WAIT_SLICE: Duration = Duration::from_millis(100);
/// Pause before sending a dropped or unsendable request again.
pub const RETRY_PAUSE: Duration = Duration::from_millis(200);

/// What to ask for and how long to wait.
#[derive(Debug, Clone, Copy)]
pub struct Ask<'a> {
    /// What is asked, for messages ("the adapter", "the recognizer").
    pub what: &'a str,
    pub timeout: Duration,
    /// Send again when the server dropped the request or the send failed (the server may be
    /// restarting); otherwise that is the answer.
    pub resend: bool,
}

/// Why no answer came.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("no answer to {what} within {:.0} s{}", timeout.as_secs_f64(), last.as_ref().map(|e| format!(" (last: {e})")).unwrap_or_default())]
    Timeout {
        what: String,
        timeout: Duration,
        /// The last failure before the deadline (a dropped request, a failed send).
        last: Option<String>,
    },
    #[error("interrupted while waiting for {what}")]
    Interrupted { what: String },
    /// The watched deployment went down while waiting ([`crate::watch`]).
    #[error("stopped waiting for {what}")]
    Down {
        what: String,
        #[source]
        source: crate::watch::DeploymentDown,
    },
    /// The server dropped the request (without `resend`).
    #[error("{what}: the server dropped the request")]
    Dropped { what: String },
    #[error("waiting for {what}: {source}")]
    Ipc {
        what: String,
        #[source]
        source: IpcError,
    },
}

/// Sends `req` on `client` and returns its first valid response, waiting at most
/// `ask.timeout`; `keep_going()` runs between waits and stops the wait (`Interrupted`) when it
/// returns false.
pub fn request<Req: Message, Resp: Message>(
    client: &Client<Req, Resp>,
    req: &Req,
    ask: &Ask<'_>,
    keep_going: &mut dyn FnMut() -> bool,
) -> Result<Resp, RequestError> {
    let what = || ask.what.to_string();
    let deadline = Instant::now() + ask.timeout;
    let mut last: Option<String> = None;
    while Instant::now() < deadline {
        if !keep_going() {
            return Err(RequestError::Interrupted { what: what() });
        }
        let pending = match client.send(req) {
            Ok(p) => p,
            Err(e) if ask.resend => {
                last = Some(e.to_string());
                std::thread::sleep(RETRY_PAUSE);
                continue;
            }
            Err(source) => {
                return Err(RequestError::Ipc {
                    what: what(),
                    source,
                });
            }
        };
        loop {
            if !keep_going() {
                return Err(RequestError::Interrupted { what: what() });
            }
            let slice = deadline
                .saturating_duration_since(Instant::now())
                .min(WAIT_SLICE);
            match client.wait_response(&pending, slice) {
                Ok(Some(resp)) => return Ok(resp),
                Ok(None) if Instant::now() < deadline => continue,
                Ok(None) => break,
                Err(IpcError::NoResponse { .. }) if ask.resend => {
                    last = Some(format!("{}: the server dropped the request", ask.what));
                    std::thread::sleep(RETRY_PAUSE);
                    break;
                }
                Err(IpcError::NoResponse { .. }) => {
                    return Err(RequestError::Dropped { what: what() });
                }
                Err(source) => {
                    return Err(RequestError::Ipc {
                        what: what(),
                        source,
                    });
                }
            }
        }
    }
    Err(RequestError::Timeout {
        what: what(),
        timeout: ask.timeout,
        last,
    })
}
