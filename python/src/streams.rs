//! Sensor streams for benchmarks and tests, and the built-in presets.

use horde::workload::Drift;
use numpy::PyArray2;
use numpy::ndarray::Array2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::arrays::index;

/// The `nexting` workload's preset: 57 drifting sensors, 6,156 threshold
/// demons at six timescales over 5,929 tile-coded features.
pub const NEXTING_PRESET: &str = include_str!("../../demons/nexting.toml");

/// Predictions about the arm of the wall-clock stop task: its five sensors
/// and thresholds on its angle at six timescales.
pub const ARM_PRESET: &str = include_str!("../../demons/arm.toml");

/// `steps` successive readings of `sensors` sensors drifting in [0, 1] like
/// the nexting workload's (independent Gaussian steps of sd 0.02, reflected),
/// one observation a row: the first row is the initial readings (all 0.5),
/// each next one a step of the drift. The same `seed` gives the same stream.
#[pyfunction]
#[pyo3(signature = (sensors, steps, seed = 1))]
pub fn drifting_sensors(
    py: Python<'_>,
    sensors: i64,
    steps: i64,
    seed: u64,
) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let (sensors, steps) = (index(sensors, "sensors")?, index(steps, "steps")?);
    let readings = py.detach(|| {
        let mut drift = Drift::new(sensors, seed);
        let mut readings = Vec::with_capacity(sensors * steps);
        if steps > 0 {
            readings.extend_from_slice(drift.values());
        }
        for _ in 1..steps {
            readings.extend_from_slice(drift.step());
        }
        readings
    });
    let rows = Array2::from_shape_vec((steps, sensors), readings)
        .map_err(|e| PyValueError::new_err(format!("sensor stream: {e}")))?;
    Ok(PyArray2::from_owned_array(py, rows))
}
