//! `horde::Error` as Python exceptions, each with the core's message.
//!
//! Bad values (a gamma outside [0, 1], an observation of the wrong length, a
//! NaN reading under the reject policy, a malformed recorded log) are `ValueError`; a call out of order
//! (a step before `start`) is `RuntimeError`; a malformed preset is
//! `PresetError` and a refused checkpoint `CheckpointError`, both subclasses
//! of `ValueError`; a file that cannot be read or written is `OSError` (its
//! subclass for the cause, such as `FileNotFoundError`).

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    horde,
    PresetError,
    PyValueError,
    "A demon preset is malformed; the message names the file, the line and the field."
);

pyo3::create_exception!(
    horde,
    CheckpointError,
    PyValueError,
    "A checkpoint is corrupt, truncated, of another format version, or of a horde of \
     another shape; the horde that tried to load it is left as it was."
);

/// The Python exception for a core error.
pub fn raise(error: horde::Error) -> PyErr {
    use horde::Error;
    let message = error.to_string();
    match error {
        Error::Invalid { .. }
        | Error::Argument { .. }
        | Error::ObservationLength { .. }
        | Error::NonFiniteSensor { .. }
        | Error::Data { .. } => PyValueError::new_err(message),
        Error::Order(_) => PyRuntimeError::new_err(message),
        Error::Preset { .. } => PresetError::new_err(message),
        Error::Checkpoint { .. } => CheckpointError::new_err(message),
        Error::Io { path, source } => match source.raw_os_error() {
            // OSError(errno, strerror, filename) becomes the errno's subclass.
            Some(code) => {
                PyOSError::new_err((code, source.to_string(), path.display().to_string()))
            }
            None => PyOSError::new_err(message),
        },
    }
}

/// The error for a horde whose state was left inconsistent by a panic in an earlier call.
pub fn poisoned() -> PyErr {
    PyRuntimeError::new_err(
        "an earlier call failed inside the Rust core and left this object unusable; build a new one",
    )
}
