//! `horde._horde`, the compiled core of the Python package `horde`.
//!
//! A thin shell over the `horde` crate: it converts arguments (NumPy arrays
//! in, NumPy arrays out), maps every `horde::Error` to a Python exception
//! with its message, and releases the GIL for the work; all learning happens
//! in the crate. The Python package re-exports these classes and adds the
//! Gymnasium environments (`horde.gym`) and the benchmark (`horde.bench`).

mod arrays;
mod errors;
mod features;
mod hordes;
mod spec;
mod streams;
mod tasks;

use pyo3::prelude::*;

#[pymodule]
fn _horde(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<hordes::Horde>()?;
    m.add_class::<hordes::Diagnostics>()?;
    m.add_class::<spec::Demon>()?;
    m.add_class::<spec::ControlDemon>()?;
    m.add_class::<spec::Cumulant>()?;
    m.add_class::<spec::Policy>()?;
    m.add_class::<features::TileCoder>()?;
    m.add_class::<features::TileGroup>()?;
    m.add_class::<features::OneHot>()?;
    m.add_class::<tasks::WallClockTask>()?;
    m.add_class::<tasks::SyncStopTask>()?;
    m.add_function(wrap_pyfunction!(streams::drifting_sensors, m)?)?;
    m.add("PresetError", py.get_type::<errors::PresetError>())?;
    m.add("CheckpointError", py.get_type::<errors::CheckpointError>())?;
    m.add("NEXTING_PRESET", streams::NEXTING_PRESET)?;
    m.add("ARM_PRESET", streams::ARM_PRESET)?;
    Ok(())
}
