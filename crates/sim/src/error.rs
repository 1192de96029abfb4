//! Why a simulator call failed, typed so that a caller can tell the user's
//! mistake (exit 2: a task name, a strategy, an env config, a dataset that
//! lacks a field) from a failure of the simulator itself (exit 1: MuJoCo,
//! the renderer, a Python env worker that crashed or hung).

/// A simulator error: what went wrong, and whose it is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimError {
    /// The user's input is wrong; they must change it.
    #[error("{0}")]
    BadInput(String),
    /// The simulator, renderer or env worker failed.
    #[error("{0}")]
    Runtime(String),
}

impl SimError {
    /// The user's input is wrong.
    pub fn bad(message: impl Into<String>) -> SimError {
        SimError::BadInput(message.into())
    }
    /// Something failed that is not the input's fault.
    pub fn runtime(message: impl std::fmt::Display) -> SimError {
        SimError::Runtime(message.to_string())
    }
    /// True when the user's input caused it (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        matches!(self, SimError::BadInput(_))
    }
    /// The same kind, with `context` in front of the message.
    pub fn context(self, context: impl std::fmt::Display) -> SimError {
        match self {
            SimError::BadInput(m) => SimError::BadInput(format!("{context}: {m}")),
            SimError::Runtime(m) => SimError::Runtime(format!("{context}: {m}")),
        }
    }
}

/// For callers that still carry errors as text.
impl From<SimError> for String {
    fn from(e: SimError) -> String {
        e.to_string()
    }
}

/// The crate's result type.
pub type Result<T, E = SimError> = std::result::Result<T, E>;
