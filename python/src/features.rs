//! Feature constructions a horde is built over: tile coding and one-hot coding.

use horde::features::{FeatureMap, Layout, OneHot as CoreOneHot, TileCoder as CoreTileCoder};
use horde::features::{TileCoderBuilder, TileGroup as CoreTileGroup};
use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::arrays::{index, read_floats};
use crate::errors::raise;

/// One value per input, or one for all of them.
fn per_input<'py, T>(value: &Bound<'py, PyAny>, inputs: usize, what: &str) -> PyResult<Vec<T>>
where
    T: for<'a> FromPyObject<'a, 'py> + Clone,
{
    if let Ok(one) = value.extract::<T>() {
        return Ok(vec![one; inputs]);
    }
    let many: Vec<T> = value.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "tile group: {what} must be one value or a sequence of one value per sensor"
        ))
    })?;
    if many.len() != inputs {
        return Err(PyValueError::new_err(format!(
            "tile group: {what} has {} values for {inputs} sensors",
            many.len()
        )));
    }
    Ok(many)
}

/// Sensors tile-coded jointly, each over its own range.
///
/// `sensors` is one sensor index or a sequence of them (coded jointly);
/// `lo`, `hi`, `tiles` and `wrap` are one value for every sensor of the group
/// or a sequence of one value per sensor. A wrapping input is periodic over
/// `[lo, hi)` (an angle).
#[pyclass(frozen, module = "horde", name = "TileGroup")]
#[derive(Clone)]
pub struct TileGroup {
    pub group: CoreTileGroup,
}

#[pymethods]
impl TileGroup {
    #[new]
    #[pyo3(signature = (sensors, lo, hi, tiles, wrap = None))]
    fn new(
        sensors: &Bound<'_, PyAny>,
        lo: &Bound<'_, PyAny>,
        hi: &Bound<'_, PyAny>,
        tiles: &Bound<'_, PyAny>,
        wrap: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let indices: Vec<i64> = match sensors.extract::<i64>() {
            Ok(k) => vec![k],
            Err(_) => sensors.extract().map_err(|_| {
                PyTypeError::new_err(
                    "tile group: sensors must be a sensor index or a sequence of them",
                )
            })?,
        };
        let inputs = indices
            .iter()
            .map(|&k| index(k, "tile group: sensor index"))
            .collect::<PyResult<Vec<usize>>>()?;
        let k = inputs.len();
        let tiles = per_input::<i64>(tiles, k, "tiles")?
            .into_iter()
            .map(|t| index(t, "tile group: tiles"))
            .collect::<PyResult<Vec<usize>>>()?;
        let wrap = match wrap {
            Some(w) => per_input::<bool>(w, k, "wrap")?,
            None => Vec::new(),
        };
        Ok(TileGroup {
            group: CoreTileGroup {
                inputs,
                lo: per_input(lo, k, "lo")?,
                hi: per_input(hi, k, "hi")?,
                tiles,
                wrap,
            },
        })
    }

    /// The sensor indices coded jointly.
    #[getter]
    fn sensors(&self) -> Vec<usize> {
        self.group.inputs.clone()
    }

    /// Lower end of each sensor's range.
    #[getter]
    fn lo(&self) -> Vec<f64> {
        self.group.lo.clone()
    }

    /// Upper end of each sensor's range.
    #[getter]
    fn hi(&self) -> Vec<f64> {
        self.group.hi.clone()
    }

    /// Tiles across each sensor's range.
    #[getter]
    fn tiles(&self) -> Vec<usize> {
        self.group.tiles.clone()
    }

    /// Whether each sensor wraps around.
    #[getter]
    fn wrap(&self) -> Vec<bool> {
        (0..self.group.len()).map(|p| self.group.wraps(p)).collect()
    }

    fn __repr__(&self) -> String {
        let g = &self.group;
        format!(
            "TileGroup(sensors={:?}, lo={:?}, hi={:?}, tiles={:?}, wrap={:?})",
            g.inputs,
            g.lo,
            g.hi,
            g.tiles,
            self.wrap()
        )
    }
}

/// Tile coding of observations, exactly as Sutton's `tiles3`: `tilings`
/// offset tilings over each group of sensors, plus an always-on bias feature
/// if `bias`. Dense by default; `hashed_size` hashes the tiles into that many
/// indices with a fixed hash keyed by `hash_seed`.
#[pyclass(frozen, module = "horde", name = "TileCoder")]
#[derive(Clone)]
pub struct TileCoder {
    pub coder: CoreTileCoder,
}

#[pymethods]
impl TileCoder {
    #[new]
    #[pyo3(signature = (sensors, tilings, groups, *, bias = false, hashed_size = None, hash_seed = 0))]
    fn new(
        sensors: i64,
        tilings: i64,
        groups: Vec<Bound<'_, TileGroup>>,
        bias: bool,
        hashed_size: Option<i64>,
        hash_seed: u64,
    ) -> PyResult<Self> {
        let mut builder = TileCoderBuilder::new(
            index(sensors, "tile coder: sensors")?,
            index(tilings, "tile coder: tilings")?,
        )
        .groups(groups.iter().map(|g| g.get().group.clone()))
        .bias(bias);
        if let Some(size) = hashed_size {
            builder = builder.layout(Layout::Hashed {
                size: index(size, "tile coder: hashed_size")?,
                seed: hash_seed,
            });
        }
        let coder = builder.build().map_err(raise)?;
        coder.validate().map_err(raise)?;
        Ok(TileCoder { coder })
    }

    /// Length of the feature vector.
    #[getter]
    fn features(&self) -> usize {
        self.coder.len()
    }

    /// The most features active for one observation.
    #[getter]
    fn max_active(&self) -> usize {
        self.coder.max_active()
    }

    /// Sensor readings an observation has.
    #[getter]
    fn sensors(&self) -> usize {
        self.coder.sensors()
    }

    /// Number of tilings.
    #[getter]
    fn tilings(&self) -> usize {
        self.coder.tilings()
    }

    /// The sorted indices of the features active for `observation`, as uint32.
    fn active<'py>(
        &self,
        py: Python<'py>,
        observation: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<u32>>> {
        active(py, &self.coder, observation)
    }

    fn __len__(&self) -> usize {
        self.coder.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "TileCoder({} sensors, {} tilings, {} groups, {} features, {} active)",
            self.coder.sensors(),
            self.coder.tilings(),
            self.coder.groups().len(),
            self.coder.len(),
            self.coder.max_active()
        )
    }
}

/// One-hot coding of a discrete state carried in one sensor (tabular
/// learning): the reading is rounded and clamped into `0..states`.
#[pyclass(frozen, module = "horde", name = "OneHot")]
#[derive(Clone)]
pub struct OneHot {
    pub map: CoreOneHot,
}

#[pymethods]
impl OneHot {
    #[new]
    #[pyo3(signature = (sensor, states, sensors))]
    fn new(sensor: i64, states: i64, sensors: i64) -> PyResult<Self> {
        let map = CoreOneHot {
            sensor: index(sensor, "one-hot features: sensor")?,
            states: index(states, "one-hot features: states")?,
            sensors: index(sensors, "one-hot features: sensors")?,
        };
        map.validate().map_err(raise)?;
        Ok(OneHot { map })
    }

    /// Length of the feature vector (the number of states).
    #[getter]
    fn features(&self) -> usize {
        self.map.len()
    }

    /// Sensor readings an observation has.
    #[getter]
    fn sensors(&self) -> usize {
        self.map.sensors
    }

    /// The index of the active feature for `observation`, as a uint32 array of one.
    fn active<'py>(
        &self,
        py: Python<'py>,
        observation: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<u32>>> {
        active(py, &self.map, observation)
    }

    fn __len__(&self) -> usize {
        self.map.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "OneHot(sensor={}, states={}, sensors={})",
            self.map.sensor, self.map.states, self.map.sensors
        )
    }
}

/// Checks and codes one observation.
fn active<'py>(
    py: Python<'py>,
    map: &dyn FeatureMap,
    observation: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<u32>>> {
    let mut readings = Vec::new();
    read_floats(observation, "observation", &mut readings)?;
    if readings.len() != map.sensors() {
        return Err(raise(horde::Error::ObservationLength {
            got: readings.len(),
            expected: map.sensors(),
        }));
    }
    if let Some((sensor, &value)) = readings.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(raise(horde::Error::NonFiniteSensor { sensor, value }));
    }
    let mut out = Vec::with_capacity(map.max_active());
    map.active(&readings, &mut out);
    Ok(PyArray1::from_vec(py, out))
}

/// A horde builder over the feature construction `value`, a `TileCoder` or a `OneHot`.
pub fn horde_builder(value: &Bound<'_, PyAny>) -> PyResult<horde::HordeBuilder> {
    if let Ok(tiles) = value.cast::<TileCoder>() {
        return Ok(horde::Horde::builder(tiles.get().coder.clone()));
    }
    if let Ok(one_hot) = value.cast::<OneHot>() {
        return Ok(horde::Horde::builder(one_hot.get().map.clone()));
    }
    Err(PyTypeError::new_err(format!(
        "features must be a TileCoder or a OneHot, not {}",
        value.get_type().name()?
    )))
}
