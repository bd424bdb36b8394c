//! The crate's error type: every failure says what was wrong and where.

use std::path::PathBuf;

/// Everything that can go wrong in `horde`, typed by cause.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter is out of its range or inconsistent with another.
    #[error("invalid {what}: {why}")]
    Invalid {
        /// The parameter, named as the user wrote it (`demon 3: gamma`).
        what: String,
        /// Why it is refused.
        why: String,
    },
    /// A command-line argument is unknown, malformed or out of range.
    #[error("{arg}: {why}")]
    Argument {
        /// The argument, as the command line spells it (`--steps`), or
        /// `<COMMAND>` for a missing or unknown subcommand.
        arg: String,
        /// What is wrong with it.
        why: String,
    },
    /// An observation has the wrong number of sensor readings.
    #[error("observation has {got} sensor readings, expected {expected}")]
    ObservationLength {
        /// Readings received.
        got: usize,
        /// Readings the feature construction needs.
        expected: usize,
    },
    /// A sensor reading is NaN or infinite; the step is refused and nothing is learned from it.
    #[error("sensor {sensor} reads {value}, which is not finite; the step was refused")]
    NonFiniteSensor {
        /// Index of the offending sensor.
        sensor: usize,
        /// Its reading.
        value: f64,
    },
    /// A call came in the wrong order (for example `step` before `start`).
    #[error("{0}")]
    Order(&'static str),
    /// A demon preset file is malformed.
    #[error("{file}:{line}: {field}{}{why}", if field.is_empty() { "" } else { ": " })]
    Preset {
        /// The file.
        file: String,
        /// The line (1-based; 0 when unknown).
        line: usize,
        /// The field, as a path (`demons[2].gamma`); empty for syntax errors.
        field: String,
        /// What is wrong.
        why: String,
    },
    /// A checkpoint is corrupt, of another version, or of another horde.
    #[error("{path}: {why}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// A recorded data file (a sensor log, a predictions file) is malformed
    /// or does not fit what reads it.
    #[error("{}:{line}: {why}", path.display())]
    Data {
        /// The file.
        path: PathBuf,
        /// The line (1-based: the header is line 1; 0 when unknown).
        line: u64,
        /// What is wrong.
        why: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying failure.
        source: std::io::Error,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, why: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            why: why.into(),
        }
    }
}

/// Checks that `value` is a probability-like parameter in [0, 1].
pub(crate) fn check_unit(what: impl Into<String>, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(Error::invalid(what, format!("{value} is outside [0, 1]")))
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(what: impl Into<String>, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            what,
            format!("{value} is not a positive finite number"),
        ))
    }
}
