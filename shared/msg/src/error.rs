//! Errors of this crate: a message that fails validation, a bad instance prefix, an IPC failure.

use core::fmt;

/// What is wrong with one field of a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// NaN or an infinity where a finite number is required.
    #[error("not finite")]
    NotFinite,
    /// A number outside its allowed range.
    #[error("{value} is outside [{min}, {max}]")]
    OutOfRange { value: f64, min: f64, max: f64 },
    /// A count above the fixed capacity of the message (or below its minimum).
    #[error("count {value} is outside [{min}, {capacity}]")]
    BadCount { value: u64, min: u64, capacity: u64 },
    /// A code byte (enum, boolean flag, bit set) with a value nobody defined.
    #[error("unknown code {value}")]
    UnknownCode { value: u64 },
    /// Two fields that must agree do not.
    #[error("expected {expected}, found {found}")]
    Mismatch { expected: u64, found: u64 },
    /// An entry that repeats an earlier one where each must be distinct (a task's goals).
    #[error("repeats entry {first}")]
    Duplicate { first: usize },
    /// Reserved bytes or entries past the count must be zero (keeps equality and future use sane).
    #[error("must be zero")]
    NotZero,
}

/// A message failed validation: `message.field[index]: problem`.
///
/// Constructors return it for bad input; receivers get it from `validate()` on a sample a peer sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}.{field}{}: {problem}", index_suffix(.index))]
pub struct ValidationError {
    /// The message type, e.g. `"FeedObservation"`.
    pub message: &'static str,
    /// The field, e.g. `"state"` or `"transitions.reward"`.
    pub field: &'static str,
    /// The element index for array fields.
    pub index: Option<usize>,
    pub problem: Problem,
}

fn index_suffix(index: &Option<usize>) -> IndexSuffix {
    IndexSuffix(*index)
}

struct IndexSuffix(Option<usize>);

impl fmt::Display for IndexSuffix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(i) => write!(f, "[{i}]"),
            None => Ok(()),
        }
    }
}

/// A code byte that is not one of an enum's values (the error of the `TryFrom<u8>` impls).
pub use gdgr_core::UnknownCode;

/// An instance prefix that cannot be part of a service name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("instance prefix is empty")]
    Empty,
    #[error("instance prefix has {len} characters, at most {max} allowed")]
    TooLong { len: usize, max: usize },
    #[error("instance prefix {prefix:?} has {found:?}; only A-Z a-z 0-9 _ - are allowed")]
    BadCharacter { prefix: String, found: char },
    #[error("service name {name:?} rejected by iceoryx2: {detail}")]
    Iceoryx { name: String, detail: String },
}

/// A failure talking to another process.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The message to send (or the response received) failed validation.
    #[error("invalid message: {0}")]
    Invalid(#[from] ValidationError),
    #[error(transparent)]
    Name(#[from] NameError),
    /// An iceoryx2 call failed; `detail` is its error, `service` the service name.
    #[error("iceoryx2 {op} on {service:?} failed: {detail}")]
    Iceoryx {
        op: &'static str,
        service: String,
        detail: String,
    },
    /// The server dropped the request without answering (it rejected the request or went away).
    #[error("no response from {service:?}: the server dropped the request")]
    NoResponse { service: String },
}

impl IpcError {
    /// A wait that a signal interrupted (iceoryx2's `InterruptSignal`): not a failure unless
    /// the signal asked the process to stop.
    pub fn is_interrupt(&self) -> bool {
        matches!(self, IpcError::Iceoryx { op: "wait", detail, .. } if detail.contains("InterruptSignal"))
    }
}

/// Maps any iceoryx2 error into [`IpcError::Iceoryx`] naming the operation and the service.
pub(crate) fn ice<E: fmt::Debug>(op: &'static str, service: &str) -> impl FnOnce(E) -> IpcError {
    let service = service.to_owned();
    move |e| IpcError::Iceoryx {
        op,
        service,
        detail: format!("{e:?}"),
    }
}
