//! One error type for every stage: bad input (exit 2) or a runtime failure
//! (exit 1), keeping the data crate's file/episode/field location.

use demo_score_data::DataError;

/// Why an experiment stage stopped.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The user's config, flags or files are wrong: they must change them.
    #[error("{0}")]
    BadInput(String),
    /// Something failed that is not the input's fault.
    #[error("{0}")]
    Runtime(String),
    /// A dataset read or write, with its own location and kind.
    #[error(transparent)]
    Data(#[from] DataError),
}

impl Error {
    /// A bad-input error.
    pub fn bad(message: impl Into<String>) -> Error {
        Error::BadInput(message.into())
    }
    /// A runtime error.
    pub fn runtime(message: impl std::fmt::Display) -> Error {
        Error::Runtime(message.to_string())
    }
    /// True when the user's input caused it (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        match self {
            Error::BadInput(_) => true,
            Error::Runtime(_) => false,
            Error::Data(e) => e.is_bad_input(),
        }
    }
}

/// A simulator's error keeps its kind: the user's task, strategy or env
/// config (exit 2), or the simulator's own failure (exit 1).
impl From<demo_score_sim::SimError> for Error {
    fn from(e: demo_score_sim::SimError) -> Error {
        match e {
            demo_score_sim::SimError::BadInput(m) => Error::BadInput(m),
            demo_score_sim::SimError::Runtime(m) => Error::Runtime(m),
        }
    }
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
