//! NumPy arrays in and out: observations and other vectors of real numbers.
//!
//! A C-contiguous float64 array is read without conversion. Anything else is
//! converted with `numpy.asarray(x, dtype=float64, order="C")` when it holds
//! real numbers (bool, integer or floating dtypes, or a sequence of numbers);
//! other dtypes (complex, object, strings, dates) and strings are refused with
//! a `TypeError`, and an array that is not one-dimensional with a `ValueError`.

use numpy::{PyArray1, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyString};

/// Reads a one-dimensional vector of real numbers named `what` (for errors),
/// returning it as a float64 array (the argument itself when it already is one).
pub fn float_vector<'py>(
    value: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    if let Ok(array) = value.cast::<PyArray1<f64>>()
        && array.is_c_contiguous()
    {
        return Ok(array.clone());
    }
    let py = value.py();
    if let Ok(array) = value.cast::<PyUntypedArray>() {
        let dtype = array.dtype();
        if !matches!(dtype.kind(), b'f' | b'i' | b'u' | b'b') {
            return Err(PyTypeError::new_err(format!(
                "{what} has dtype {}; expected real numbers (float64)",
                dtype.str()?
            )));
        }
    } else if value.is_instance_of::<PyString>() || value.is_instance_of::<PyBytes>() {
        return Err(PyTypeError::new_err(format!(
            "{what} is a string; expected a 1-D array of real numbers (float64)"
        )));
    } else if value.is_none() {
        return Err(PyTypeError::new_err(format!(
            "{what} is None; expected a 1-D array of real numbers (float64)"
        )));
    }
    let numpy = py.import("numpy")?;
    let converted = numpy
        .call_method1("asarray", (value, numpy.getattr("float64")?, "C"))
        .map_err(|e| {
            PyTypeError::new_err(format!(
                "{what} cannot be read as real numbers (float64): {e}"
            ))
        })?;
    let array = converted
        .cast_into::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err(format!("{what} did not convert to a NumPy array")))?;
    if array.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{what} must be one-dimensional, not of shape {}",
            array.getattr("shape")?
        )));
    }
    Ok(array.cast_into::<PyArray1<f64>>()?)
}

/// Copies a one-dimensional vector of real numbers (see [`float_vector`]) into `out`.
pub fn read_floats<'py>(
    value: &Bound<'py, PyAny>,
    what: &str,
    out: &mut Vec<f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let array = float_vector(value, what)?;
    let readonly = array.try_readonly().map_err(|e| {
        PyValueError::new_err(format!(
            "{what} cannot be read while it is being written: {e}"
        ))
    })?;
    out.clear();
    out.extend_from_slice(readonly.as_slice()?);
    drop(readonly);
    Ok(array)
}

/// A non-negative integer argument named `what`, refused with a `ValueError` if negative.
pub fn index(value: i64, what: &str) -> PyResult<usize> {
    usize::try_from(value).map_err(|_| {
        PyValueError::new_err(format!(
            "{what} must be a non-negative integer, not {value}"
        ))
    })
}
