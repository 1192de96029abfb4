//! Errors that point at the exact place in the user's data that is wrong.
//!
//! Every bad-input error names the file, and where it applies the episode and the
//! field, because a robot dataset can hold thousands of episodes and "invalid data"
//! alone sends a user hunting. The CLI maps [`DataError::BadInput`] to exit code 2.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a dataset a problem was found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Location {
    /// The file (or folder).
    pub file: PathBuf,
    /// The episode, where one is at fault.
    pub episode: Option<i64>,
    /// The field (feature, column, attribute, option), where one is at fault.
    pub field: Option<String>,
}

impl Location {
    /// A location in `file`.
    pub fn file(file: impl AsRef<Path>) -> Self {
        Location {
            file: file.as_ref().to_path_buf(),
            ..Default::default()
        }
    }
    /// Narrowed to `episode`.
    pub fn episode(mut self, episode: i64) -> Self {
        self.episode = Some(episode);
        self
    }
    /// Narrowed to `field`.
    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(ep) = self.episode {
            write!(f, ", episode {ep}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ", field '{field}'")?;
        }
        Ok(())
    }
}

/// What went wrong, and whose fault it is.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The input is malformed or unsupported: the user must fix it (exit code 2).
    #[error("{at}: {message}")]
    BadInput {
        /// Where.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// Something failed while reading or writing that is not the data's fault (exit code 1).
    #[error("{context}: {source}")]
    Io {
        /// What was being done, naming the file.
        context: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A library error while writing output (exit code 1).
    #[error("{context}: {message}")]
    Runtime {
        /// What was being done.
        context: String,
        /// The library's message.
        message: String,
    },
}

impl DataError {
    /// A bad-input error at `at`.
    pub fn bad(at: Location, message: impl Into<String>) -> Self {
        DataError::BadInput {
            at,
            message: message.into(),
        }
    }
    /// A bad option (a command-line flag or a Python keyword argument, named
    /// as the user spelt it): shown as `OPTION: message`.
    pub fn option(option: impl Into<String>, message: impl Into<String>) -> Self {
        DataError::BadInput {
            at: Location::file(option.into()),
            message: message.into(),
        }
    }
    /// An I/O error while doing `context` (name the file in it).
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        DataError::Io {
            context: context.into(),
            source,
        }
    }
    /// A library error while doing `context`.
    pub fn runtime(context: impl Into<String>, message: impl fmt::Display) -> Self {
        DataError::Runtime {
            context: context.into(),
            message: message.to_string(),
        }
    }
    /// True for errors caused by the user's input (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        matches!(self, DataError::BadInput { .. })
    }
}

/// The crate's result type.
pub type Result<T, E = DataError> = std::result::Result<T, E>;

thread_local! {
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run `f`, catching a panic inside a dependency (which the caller turns
/// into an error) and telling [`panic_is_quiet`] to hold back its message.
pub(crate) fn quietly<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    QUIET.with(|q| q.set(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(false));
    r
}

/// Whether the panic now being raised on this thread is one a reader
/// catches and reports as bad input. A binary's panic hook can skip printing
/// those, so a corrupt file gives one clean error line, not a panic message.
pub fn panic_is_quiet() -> bool {
    QUIET.with(|q| q.get())
}

/// Shorthand: a bad-input error at `file`.
pub(crate) fn bad_file<T>(file: impl AsRef<Path>, message: impl Into<String>) -> Result<T> {
    Err(DataError::bad(Location::file(file), message))
}
