//! One error type for the command lines of `epwd` and `epw`, and the exit
//! statuses it maps to: 0 done, 1 failed (or refused by a running epwd,
//! or a check found something), 2 a bad input (a file, a flag, a value):
//! every refusal printed once, as `error: …`, by [`finish`].

use std::process::ExitCode;

/// Exit status for a refused input file or flag.
pub const EXIT_BAD_INPUT: u8 = 2;

/// Why a command did not do what it was asked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CliError {
    /// A bad input: a file that does not load, a flag out of range (exit 2).
    Input(String),
    /// It ran and failed: an interface that does not open, a file that
    /// cannot be written, a daemon that refused (exit 1).
    Failed(String),
}

impl CliError {
    /// A bad input.
    pub fn input(msg: impl Into<String>) -> CliError {
        CliError::Input(msg.into())
    }

    /// A failure.
    pub fn failed(msg: impl Into<String>) -> CliError {
        CliError::Failed(msg.into())
    }

    /// Its exit status.
    pub fn exit_code(&self) -> ExitCode {
        match self {
            CliError::Input(_) => ExitCode::from(EXIT_BAD_INPUT),
            CliError::Failed(_) => ExitCode::FAILURE,
        }
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::Input(m) | CliError::Failed(m) => f.write_str(m),
        }
    }
}

/// A command's result as its exit status, the error printed once.
pub fn finish(r: Result<ExitCode, CliError>) -> ExitCode {
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_exit_2_failures_exit_1() {
        assert_eq!(CliError::input("x").exit_code(), ExitCode::from(2));
        assert_eq!(CliError::failed("x").exit_code(), ExitCode::FAILURE);
        assert_eq!(CliError::input("`a.b`: must be in [0, 1] (got 2)").to_string(), "`a.b`: must be in [0, 1] (got 2)");
        assert_eq!(finish(Ok(ExitCode::SUCCESS)), ExitCode::SUCCESS);
    }
}
