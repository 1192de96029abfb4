//! Exit codes (DESIGN.md §4.1): 0 ok, 1 runtime failure, 2 bad input or usage.

use std::fmt;

use demo_score_data::DataError;

#[derive(Debug)]
pub struct CliError {
    message: String,
    bad_input: bool,
}

impl CliError {
    pub fn runtime(message: impl Into<String>) -> Self {
        CliError {
            message: message.into(),
            bad_input: false,
        }
    }
    pub fn bad_input(message: impl Into<String>) -> Self {
        CliError {
            message: message.into(),
            bad_input: true,
        }
    }
    pub fn code(&self) -> u8 {
        if self.bad_input {
            2
        } else {
            1
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl From<demo_score_experiment::Error> for CliError {
    fn from(e: demo_score_experiment::Error) -> Self {
        CliError {
            bad_input: e.is_bad_input(),
            message: e.to_string(),
        }
    }
}

impl From<demo_score_sim::SimError> for CliError {
    fn from(e: demo_score_sim::SimError) -> Self {
        CliError {
            bad_input: e.is_bad_input(),
            message: e.to_string(),
        }
    }
}

impl From<DataError> for CliError {
    fn from(e: DataError) -> Self {
        CliError {
            bad_input: e.is_bad_input(),
            message: e.to_string(),
        }
    }
}
