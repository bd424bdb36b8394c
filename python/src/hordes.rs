//! `horde.Horde`: the core horde behind a lock, stepped without the GIL.
//!
//! Every call that learns (a step, loading a checkpoint) and every call that
//! writes a file runs with the GIL released, so other Python threads run
//! meanwhile; a call that finds the horde busy in another thread waits for it
//! without the GIL. Reads copy what they need out under the lock and build
//! their arrays afterwards.
//!
//! Custom cumulants are computed in Python once per step, before the lock is
//! taken (so the callable may read the horde): one vectorised call returns
//! every custom demon's value, each value is written into that demon's slot,
//! and each demon's `Cumulant::custom` closure reads its own slot in the step.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, TryLockError};

use horde::horde::{ControlSpec, Diagnostics as CoreDiagnostics, RupeeParams, SensorPolicy};
use horde::horde::{TraceMethod, WeightStore};
use horde::preset::Preset;
use horde::question::{ActionTaken, Cumulant as CoreCumulant, Question, StateValue, TargetPolicy};
use horde::{DemonId, DemonSpec, Horde as CoreHorde, HordeBuilder};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::PyTraverseError;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::gc::PyVisit;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{index, read_floats};
use crate::errors::{poisoned, raise};
use crate::features::horde_builder;
use crate::spec::{ControlDemon, CumulantKind, Demon, PolicyKind, learner_name};

/// The Python callable behind the custom cumulants, and the slots it fills.
struct CustomCumulants {
    callable: Py<PyAny>,
    /// One f64 (as bits) per demon with a custom cumulant, in demon order.
    slots: Arc<[AtomicU64]>,
    /// The demon of each slot, for errors.
    demons: Vec<usize>,
}

/// A Horde of demons learning online from one stream of observations.
///
/// Build one from a feature construction and a list of `Demon` and
/// `ControlDemon` specifications (a demon's id is its index in the list), or
/// from a preset with `Horde.from_preset` / `Horde.from_toml`.
///
/// Observations are one-dimensional arrays of real numbers (float64, or
/// anything NumPy converts to it); predictions come back as one float64
/// array. Steps, checkpoint saves and loads release the GIL.
#[pyclass(frozen, module = "horde", name = "Horde")]
pub struct Horde {
    core: Mutex<CoreHorde>,
    custom: Option<CustomCumulants>,
    sensors: usize,
    /// Every demon's id, in order: the binding checks an index against them.
    ids: Vec<DemonId>,
}

/// What a horde is built with beyond its features and demons.
struct Options<'a> {
    threads: Option<i64>,
    sensor_policy: &'a str,
    trace_method: &'a str,
    weight_store: &'a str,
    ude_rate: f64,
}

impl Options<'_> {
    fn apply(&self, mut builder: HordeBuilder) -> PyResult<HordeBuilder> {
        if let Some(n) = self.threads {
            builder = builder.threads(index(n, "threads")?);
        }
        let policy = match self.sensor_policy {
            "reject" => SensorPolicy::Reject,
            "skip" => SensorPolicy::Skip,
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown sensor_policy '{other}'; expected 'reject' or 'skip'"
                )));
            }
        };
        let method = match self.trace_method {
            "auto" => TraceMethod::Auto,
            "deferred" => TraceMethod::DEFERRED,
            "direct" => TraceMethod::Direct { threshold: 0.0 },
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown trace_method '{other}'; expected 'auto', 'deferred' or 'direct'"
                )));
            }
        };
        let store = match self.weight_store {
            "f32" => WeightStore::F32,
            "f16" => WeightStore::F16,
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown weight_store '{other}'; expected 'f32' or 'f16'"
                )));
            }
        };
        Ok(builder
            .sensor_policy(policy)
            .trace_method(method)
            .weight_store(store)
            .ude_rate(self.ude_rate))
    }
}

/// Turns Python demon specifications into the core's, giving each custom
/// cumulant its slot and equal probability vectors one shared policy (so
/// their demons can share a trace).
struct Translation {
    slots: Arc<[AtomicU64]>,
    next_slot: usize,
    shared_policies: Vec<(Vec<u64>, TargetPolicy)>,
}

impl Translation {
    fn cumulant(&mut self, kind: &CumulantKind) -> CoreCumulant {
        kind.core(|| {
            let (slots, k) = (Arc::clone(&self.slots), self.next_slot);
            self.next_slot += 1;
            CoreCumulant::custom(move |_| f64::from_bits(slots[k].load(Ordering::Relaxed)))
        })
    }

    fn policy(&mut self, kind: &PolicyKind) -> TargetPolicy {
        match kind {
            PolicyKind::OnPolicy => TargetPolicy::OnPolicy,
            PolicyKind::Fixed(a) => TargetPolicy::Fixed(*a),
            PolicyKind::Control { demon, target } => TargetPolicy::Control {
                demon: *demon,
                target: *target,
            },
            PolicyKind::Probabilities(p) => {
                let bits: Vec<u64> = p.iter().map(|v| v.to_bits()).collect();
                if let Some((_, shared)) = self.shared_policies.iter().find(|(b, _)| *b == bits) {
                    return shared.clone();
                }
                let probabilities = p.clone();
                let policy =
                    TargetPolicy::custom(move |_, a| probabilities.get(a).copied().unwrap_or(0.0));
                self.shared_policies.push((bits, policy.clone()));
                policy
            }
        }
    }
}

/// One entry of a horde's demon list.
enum Entry {
    Prediction(Demon),
    Control(ControlDemon),
}

impl Entry {
    fn from_python(value: &Bound<'_, PyAny>, k: usize) -> PyResult<Entry> {
        if let Ok(d) = value.cast::<Demon>() {
            return Ok(Entry::Prediction(d.get().clone()));
        }
        if let Ok(c) = value.cast::<ControlDemon>() {
            return Ok(Entry::Control(c.get().clone()));
        }
        Err(PyTypeError::new_err(format!(
            "demons[{k}] is a {}, not a Demon or a ControlDemon",
            value.get_type().name()?
        )))
    }

    fn cumulant(&self) -> &CumulantKind {
        match self {
            Entry::Prediction(d) => &d.cumulant,
            Entry::Control(c) => &c.cumulant,
        }
    }
}

impl Horde {
    fn build(
        py: Python<'_>,
        builder: HordeBuilder,
        custom: Option<CustomCumulants>,
    ) -> PyResult<Self> {
        let core = py.detach(move || builder.build()).map_err(raise)?;
        Ok(Horde {
            sensors: core.feature_map().sensors(),
            ids: core.ids().collect(),
            core: Mutex::new(core),
            custom,
        })
    }

    fn from_parsed(
        py: Python<'_>,
        preset: Preset,
        demons: Option<i64>,
        options: &Options<'_>,
    ) -> PyResult<Self> {
        let count = match demons {
            None => preset.len(),
            Some(n) => match index(n, "demons")? {
                0 => return Err(PyValueError::new_err("demons must be at least 1")),
                n => n,
            },
        };
        let mut builder = options.apply(CoreHorde::builder(preset.tile_coder()))?;
        for spec in preset.demons(count) {
            builder.add(spec).map_err(raise)?;
        }
        Self::build(py, builder, None)
    }

    /// Runs `f` on the core horde: at once if no other thread holds it,
    /// else after waiting for it without the GIL.
    fn with<R: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut CoreHorde) -> R + Send,
    ) -> PyResult<R> {
        match self.core.try_lock() {
            Ok(mut core) => Ok(f(&mut core)),
            Err(TryLockError::WouldBlock) => self.detached(py, f),
            Err(TryLockError::Poisoned(_)) => Err(poisoned()),
        }
    }

    /// Runs `f` on the core horde with the GIL released.
    fn detached<R: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut CoreHorde) -> R + Send,
    ) -> PyResult<R> {
        py.detach(|| {
            let mut core = self.core.lock().map_err(|_| poisoned())?;
            Ok(f(&mut core))
        })
    }

    /// Checks a demon id.
    fn id(&self, id: i64) -> PyResult<DemonId> {
        match usize::try_from(id).ok().and_then(|k| self.ids.get(k)) {
            Some(&id) => Ok(id),
            None => Err(PyValueError::new_err(format!(
                "demon {id} does not exist (the horde has demons 0 to {})",
                self.ids.len().saturating_sub(1)
            ))),
        }
    }

    /// Every custom demon's value for this observation, from one call of the
    /// callable; None when the horde has none, or when the core will refuse
    /// or skip the observation (a wrong length or a non-finite reading).
    fn custom_values(
        &self,
        array: &Bound<'_, PyArray1<f64>>,
        readings: &[f64],
    ) -> PyResult<Option<Vec<f64>>> {
        let Some(custom) = &self.custom else {
            return Ok(None);
        };
        if readings.len() != self.sensors || readings.iter().any(|v| !v.is_finite()) {
            return Ok(None);
        }
        let result = custom.callable.bind(array.py()).call1((array,))?;
        let mut values = Vec::with_capacity(custom.slots.len());
        read_floats(&result, "the custom_cumulant's result", &mut values)?;
        if values.len() != custom.slots.len() {
            return Err(PyValueError::new_err(format!(
                "custom_cumulant returned {} values; the horde has {} demons with custom cumulants",
                values.len(),
                custom.slots.len()
            )));
        }
        if let Some((k, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "custom_cumulant returned {v} at index {k} (demon {}), which is not finite; the step was refused",
                custom.demons[k]
            )));
        }
        Ok(Some(values))
    }

    fn learn(
        &self,
        py: Python<'_>,
        taken: Option<ActionTaken>,
        observation: &Bound<'_, PyAny>,
        terminal: bool,
    ) -> PyResult<()> {
        let mut readings = Vec::with_capacity(self.sensors);
        let array = read_floats(observation, "observation", &mut readings)?;
        let values = self.custom_values(&array, &readings)?;
        let slots = self.custom.as_ref().map(|c| &*c.slots);
        self.detached(py, |core| {
            if let (Some(values), Some(slots)) = (&values, slots) {
                for (slot, v) in slots.iter().zip(values) {
                    slot.store(v.to_bits(), Ordering::Relaxed);
                }
            }
            match taken {
                Some(t) => core.step_after(t, &readings, terminal),
                None => core.step(&readings, terminal),
            }
        })?
        .map_err(raise)
    }
}

#[pymethods]
impl Horde {
    /// A horde over `features` (a `TileCoder` or a `OneHot`) of `demons`, a
    /// sequence of `Demon` and `ControlDemon` specifications.
    ///
    /// `custom_cumulant(observation) -> array` is called once per step with
    /// the new observation (a float64 array) and returns one value for each
    /// demon whose cumulant is `Cumulant.custom()`, in demon order.
    /// `threads` sizes the step's own thread pool (default: all cores),
    /// `sensor_policy` says what a NaN or infinite reading does (`"reject"`:
    /// the step raises `ValueError`; `"skip"`: it is skipped and counted),
    /// `trace_method` how traces are held (`"auto"`, `"deferred"`, `"direct"`;
    /// all exact), `weight_store` how the weights are (`"f32"`, exact; `"f16"`,
    /// half the memory, each write rounded stochastically), `rupee` lists
    /// demons to track RUPEE for, and `ude_rate` is the rate of the averages
    /// behind UDE.
    #[new]
    #[pyo3(signature = (features, demons, *, custom_cumulant = None, threads = None, sensor_policy = "reject", trace_method = "auto", weight_store = "f32", rupee = Vec::new(), ude_rate = 0.01))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        features: &Bound<'_, PyAny>,
        demons: &Bound<'_, PyAny>,
        custom_cumulant: Option<Bound<'_, PyAny>>,
        threads: Option<i64>,
        sensor_policy: &str,
        trace_method: &str,
        weight_store: &str,
        rupee: Vec<i64>,
        ude_rate: f64,
    ) -> PyResult<Self> {
        let entries = demons
            .try_iter()
            .map_err(|_| {
                PyTypeError::new_err("demons must be a sequence of Demon and ControlDemon")
            })?
            .enumerate()
            .map(|(k, d)| Entry::from_python(&d?, k))
            .collect::<PyResult<Vec<Entry>>>()?;
        let custom_demons: Vec<usize> = entries
            .iter()
            .enumerate()
            .filter(|(_, e)| *e.cumulant() == CumulantKind::Custom)
            .map(|(k, _)| k)
            .collect();
        let actions = entries
            .iter()
            .filter_map(|e| match e {
                Entry::Control(c) => Some(c.actions),
                Entry::Prediction(_) => None,
            })
            .max()
            .unwrap_or(0);
        let mut translation = Translation {
            slots: (0..custom_demons.len())
                .map(|_| AtomicU64::new(0))
                .collect(),
            next_slot: 0,
            shared_policies: Vec::new(),
        };
        let options = Options {
            threads,
            sensor_policy,
            trace_method,
            weight_store,
            ude_rate,
        };
        let mut builder = options.apply(horde_builder(features)?)?;
        let mut ids = Vec::with_capacity(entries.len());
        for (k, entry) in entries.iter().enumerate() {
            match entry {
                Entry::Prediction(d) => {
                    if let PolicyKind::Probabilities(p) = &d.policy
                        && actions > 0
                        && p.len() != actions
                    {
                        return Err(PyValueError::new_err(format!(
                            "demon {k} ('{}'): its policy gives the probabilities of {} actions; the control demons have {actions}",
                            d.name,
                            p.len()
                        )));
                    }
                    let question = Question::new(translation.cumulant(&d.cumulant), d.gamma)
                        .with_policy(translation.policy(&d.policy))
                        .with_terminal(translation.cumulant(&d.terminal));
                    let id = builder
                        .add(DemonSpec::new(d.name.clone(), question, d.answer.clone()))
                        .map_err(raise)?;
                    ids.push(id);
                }
                Entry::Control(c) => {
                    let id = builder
                        .add_control(ControlSpec {
                            name: c.name.clone(),
                            cumulant: translation.cumulant(&c.cumulant),
                            continuation: StateValue::Constant(c.gamma),
                            lambda: StateValue::Constant(c.lambda),
                            target: c.target,
                            alpha: c.alpha,
                            beta: c.beta,
                            actions: c.actions,
                        })
                        .map_err(raise)?;
                    ids.push(id);
                }
            }
        }
        for id in rupee {
            let k = index(id, "rupee: demon")?;
            let Some(&demon) = ids.get(k) else {
                return Err(PyValueError::new_err(format!(
                    "rupee: demon {k} does not exist ({} demons)",
                    ids.len()
                )));
            };
            builder = builder.monitor_rupee(demon, RupeeParams::default());
        }
        let custom = match (custom_cumulant, custom_demons.is_empty()) {
            (None, true) => None,
            (None, false) => {
                return Err(PyValueError::new_err(format!(
                    "demons {custom_demons:?} have custom cumulants: give custom_cumulant, a callable returning their values"
                )));
            }
            (Some(_), true) => {
                return Err(PyValueError::new_err(
                    "custom_cumulant was given but no demon has Cumulant.custom()",
                ));
            }
            (Some(f), false) if !f.is_callable() => {
                return Err(PyTypeError::new_err(format!(
                    "custom_cumulant must be callable, not {}",
                    f.get_type().name()?
                )));
            }
            (Some(f), false) => Some(CustomCumulants {
                callable: f.unbind(),
                slots: translation.slots,
                demons: custom_demons,
            }),
        };
        Self::build(py, builder, custom)
    }

    /// A horde of the demons of the preset file at `path` (the TOML format of
    /// the Rust crate's `demons/*.toml`), scaled to `demons` demons if given
    /// (its expansion cycled with fresh draws).
    #[staticmethod]
    #[pyo3(signature = (path, *, demons = None, threads = None, sensor_policy = "reject", trace_method = "auto", weight_store = "f32", ude_rate = 0.01))]
    fn from_preset(
        py: Python<'_>,
        path: PathBuf,
        demons: Option<i64>,
        threads: Option<i64>,
        sensor_policy: &str,
        trace_method: &str,
        weight_store: &str,
        ude_rate: f64,
    ) -> PyResult<Self> {
        let preset = Preset::load(&path).map_err(raise)?;
        let options = Options {
            threads,
            sensor_policy,
            trace_method,
            weight_store,
            ude_rate,
        };
        Self::from_parsed(py, preset, demons, &options)
    }

    /// `from_preset` for preset text; `name` stands for the file in error messages.
    #[staticmethod]
    #[pyo3(signature = (text, *, demons = None, threads = None, sensor_policy = "reject", trace_method = "auto", weight_store = "f32", ude_rate = 0.01, name = "<string>"))]
    #[allow(clippy::too_many_arguments)]
    fn from_toml(
        py: Python<'_>,
        text: &str,
        demons: Option<i64>,
        threads: Option<i64>,
        sensor_policy: &str,
        trace_method: &str,
        weight_store: &str,
        ude_rate: f64,
        name: &str,
    ) -> PyResult<Self> {
        let preset = Preset::parse(name, text).map_err(raise)?;
        let options = Options {
            threads,
            sensor_policy,
            trace_method,
            weight_store,
            ude_rate,
        };
        Self::from_parsed(py, preset, demons, &options)
    }

    /// Begins an episode (or the stream) at `observation`, without learning.
    fn start(&self, py: Python<'_>, observation: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut readings = Vec::with_capacity(self.sensors);
        read_floats(observation, "observation", &mut readings)?;
        self.with(py, |core| core.start(&readings))?.map_err(raise)
    }

    /// Learns from the transition to `observation`; `terminal` ends the
    /// episode there. Runs with the GIL released.
    ///
    /// A wrong length, a NaN or infinite reading (under the `"reject"`
    /// policy) or a step before `start` raises, and nothing changes.
    #[pyo3(signature = (observation, terminal = false))]
    fn step(&self, py: Python<'_>, observation: &Bound<'_, PyAny>, terminal: bool) -> PyResult<()> {
        self.learn(py, None, observation, terminal)
    }

    /// `step` after the agent took `action` with behaviour probability
    /// `probability` = mu(action | previous observation), in (0, 1]: what
    /// off-policy and control demons learn from.
    #[pyo3(signature = (action, probability, observation, terminal = false))]
    fn step_after(
        &self,
        py: Python<'_>,
        action: i64,
        probability: f64,
        observation: &Bound<'_, PyAny>,
        terminal: bool,
    ) -> PyResult<()> {
        let taken = ActionTaken {
            action: index(action, "action")?,
            probability,
        };
        taken.validate().map_err(raise)?;
        self.learn(py, Some(taken), observation, terminal)
    }

    /// Steps once per row of the 2-D array `observations`, with the GIL
    /// released: a recorded stream learned without a Python call per step,
    /// in chunks whose steps each block of demons takes in a row (the
    /// numbers of stepping row by row, fewer trips to memory). With
    /// `predictions=True`, returns every demon's prediction after each row
    /// (rows x demons, float64); else None. `chunks=False` steps row by row
    /// instead (the same numbers; for timing the step itself). Stops at the
    /// first row refused (raising), having learned the rows before it. Not
    /// for hordes with custom cumulants.
    #[pyo3(signature = (observations, *, predictions = false, chunks = true))]
    fn step_rows<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        predictions: bool,
        chunks: bool,
    ) -> PyResult<Option<Bound<'py, numpy::PyArray2<f64>>>> {
        if self.custom.is_some() {
            return Err(PyValueError::new_err(
                "step_rows cannot compute custom cumulants; step a horde with custom cumulants with step",
            ));
        }
        let numpy = py.import("numpy")?;
        let rows = numpy
            .call_method1("asarray", (observations, numpy.getattr("float64")?, "C"))
            .map_err(|e| {
                PyTypeError::new_err(format!(
                    "observations cannot be read as real numbers (float64): {e}"
                ))
            })?
            .cast_into::<numpy::PyArray2<f64>>()
            .map_err(|_| {
                PyValueError::new_err("observations must be a 2-D array, one observation a row")
            })?;
        let width = rows.shape()[1];
        if width != self.sensors {
            return Err(raise(horde::Error::ObservationLength {
                got: width,
                expected: self.sensors,
            }));
        }
        let readings = rows.to_vec()?;
        let count = rows.shape()[0];
        let (result, seen, demons) = self.detached(py, |core| {
            let demons = core.len();
            let mut seen = Vec::with_capacity(if predictions { count * demons } else { 0 });
            let rows = readings.chunks_exact(width.max(1));
            let mut keep = |v: &[f64]| {
                if predictions {
                    seen.extend_from_slice(v);
                }
            };
            let result = if chunks {
                core.step_recorded(rows, |_, v| keep(v))
            } else {
                rows.into_iter().try_for_each(|row| {
                    core.step(row, false)?;
                    keep(core.predictions());
                    Ok(())
                })
            };
            (result, seen, demons)
        })?;
        result.map_err(raise)?;
        if !predictions {
            return Ok(None);
        }
        let flat = numpy::PyArray1::from_vec(py, seen);
        Ok(Some(flat.reshape([count, demons])?))
    }

    /// Every demon's prediction for the latest observation, indexed by demon
    /// id, as a new float64 array (or written into `out`, a float64 array of
    /// one entry per demon, which is returned).
    #[pyo3(signature = (out = None))]
    fn predictions<'py>(
        &self,
        py: Python<'py>,
        out: Option<Bound<'py, PyArray1<f64>>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let values = self.with(py, |core| core.predictions().to_vec())?;
        let Some(out) = out else {
            return Ok(PyArray1::from_vec(py, values));
        };
        {
            let mut writable = out
                .try_readwrite()
                .map_err(|e| PyValueError::new_err(format!("out cannot be written: {e}")))?;
            let slice = writable
                .as_slice_mut()
                .map_err(|_| PyValueError::new_err("out must be C-contiguous"))?;
            if slice.len() != values.len() {
                return Err(PyValueError::new_err(format!(
                    "out has {} entries; the horde has {} demons",
                    slice.len(),
                    values.len()
                )));
            }
            slice.copy_from_slice(&values);
        }
        Ok(out)
    }

    /// One demon's prediction for the latest observation.
    fn prediction(&self, py: Python<'_>, demon: i64) -> PyResult<f64> {
        let id = self.id(demon)?;
        self.with(py, |core| core.prediction(id).unwrap_or(f64::NAN))
    }

    /// A control demon's action values q(S, .) for the latest observation.
    fn action_values<'py>(
        &self,
        py: Python<'py>,
        demon: i64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let id = self.id(demon)?;
        let values = self.with(py, |core| core.action_values(id).map(<[f64]>::to_vec))?;
        let values = values.ok_or_else(|| {
            PyValueError::new_err(format!("demon {demon} is not a control demon"))
        })?;
        Ok(PyArray1::from_vec(py, values))
    }

    /// A demon's weights, one per feature (batched demons: every learner but
    /// autostep, and not control demons).
    fn weights<'py>(&self, py: Python<'py>, demon: i64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let id = self.id(demon)?;
        let weights = self.with(py, |core| core.weights(id))?.ok_or_else(|| {
            PyValueError::new_err(format!(
                "demon {demon} keeps its weights to itself (autostep and control demons run unbatched)"
            ))
        })?;
        Ok(PyArray1::from_vec(py, weights))
    }

    /// What a batched demon's recent TD errors say about its learning: UDE,
    /// the average and spread of its TD error, when it turned non-finite,
    /// and its RUPEE if it is monitored.
    fn diagnostics(&self, py: Python<'_>, demon: i64) -> PyResult<Diagnostics> {
        let id = self.id(demon)?;
        let (d, rupee) = self.with(py, |core| (core.diagnostics(id), core.rupee(id)))?;
        let d = d.ok_or_else(|| {
            PyValueError::new_err(format!(
                "demon {demon} has no diagnostics (autostep and control demons run unbatched)"
            ))
        })?;
        Ok(Diagnostics { core: d, rupee })
    }

    /// Every demon's UDE as one float64 array (NaN for unbatched demons).
    fn ude<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let values = self.with(py, |core| {
            core.ids()
                .map(|id| core.diagnostics(id).map_or(f64::NAN, |d| d.ude))
                .collect::<Vec<f64>>()
        })?;
        Ok(PyArray1::from_vec(py, values))
    }

    /// Which demons' TD errors turned NaN or infinite (they are frozen at
    /// their last finite weights until `reset_demon`), as one bool array.
    fn nonfinite<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let mut flags = vec![false; self.ids.len()];
        for (id, _) in self.with(py, |core| core.nonfinite())? {
            flags[id.index()] = true;
        }
        Ok(PyArray1::from_vec(py, flags))
    }

    /// RUPEE of a demon monitored with the `rupee` argument.
    fn rupee(&self, py: Python<'_>, demon: i64) -> PyResult<f64> {
        let id = self.id(demon)?;
        self.with(py, |core| core.rupee(id))?.ok_or_else(|| {
            PyValueError::new_err(format!(
                "demon {demon} is not monitored for RUPEE (see Horde's rupee argument)"
            ))
        })
    }

    /// Zeroes a batched demon's weights and diagnostics and lets a frozen demon learn again.
    fn reset_demon(&self, py: Python<'_>, demon: i64) -> PyResult<()> {
        let id = self.id(demon)?;
        self.with(py, |core| core.reset(id))?.map_err(raise)
    }

    /// Faults every page of the weights in, so that no later step pays the
    /// page fault of a first write to a page (2 MiB of columns): call it once
    /// before the steps whose time matters, as a reactive agent does. The
    /// numbers are unchanged. Runs with the GIL released.
    fn make_resident(&self, py: Python<'_>) -> PyResult<()> {
        self.detached(py, |core| core.make_resident())
    }

    /// Saves everything the horde has learned to `path`, atomically, in the
    /// checkpoint format of the Rust crate. Runs with the GIL released.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        self.detached(py, |core| core.save_checkpoint(&path))?
            .map_err(raise)
    }

    /// Replaces what the horde has learned with the checkpoint at `path`,
    /// made by a horde of the same shape. A corrupt, truncated or foreign
    /// file raises `CheckpointError` and leaves the horde as it was; a
    /// missing one raises `FileNotFoundError`. Runs with the GIL released.
    fn load(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        self.detached(py, |core| core.load_checkpoint(&path))?
            .map_err(raise)
    }

    /// Every demon's name, in id order.
    fn names(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        self.with(py, |core| {
            core.ids()
                .map(|id| core.name(id).unwrap_or_default().to_string())
                .collect()
        })
    }

    /// One demon's name.
    fn name(&self, py: Python<'_>, demon: i64) -> PyResult<String> {
        let id = self.id(demon)?;
        self.with(py, |core| core.name(id).unwrap_or_default().to_string())
    }

    /// The trace-sharing groups of batched demons, in order of their first
    /// demon: learner, constant gamma and lambda, demons, trace entries now,
    /// and how the trace is held.
    fn groups<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let groups = self.with(py, |core| core.groups())?;
        let list = PyList::empty(py);
        for g in groups {
            let d = PyDict::new(py);
            d.set_item("learner", learner_name(g.learner))?;
            d.set_item("gamma", g.gamma)?;
            d.set_item("lambda", g.lambda)?;
            d.set_item("demons", g.demons)?;
            d.set_item("trace_nnz", g.trace_nnz)?;
            let method = match g.method {
                TraceMethod::Auto => "auto",
                TraceMethod::Direct { .. } => "direct",
                TraceMethod::Deferred { .. } => "deferred",
            };
            d.set_item("method", method)?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// The active features of the latest observation, sorted, as uint32.
    fn active<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        let x = self.with(py, |core| core.active().to_vec())?;
        Ok(PyArray1::from_vec(py, x))
    }

    /// Whether another thread is using the horde at this instant (a step, a
    /// checkpoint): a read now would wait for it. Never waits itself.
    #[getter]
    fn busy(&self) -> bool {
        matches!(self.core.try_lock(), Err(TryLockError::WouldBlock))
    }

    /// Sensor readings an observation has.
    #[getter]
    fn sensors(&self) -> usize {
        self.sensors
    }

    /// Length of the shared feature vector.
    #[getter]
    fn features(&self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |core| core.features())
    }

    /// Learning steps taken.
    #[getter]
    fn steps(&self, py: Python<'_>) -> PyResult<u64> {
        self.with(py, |core| core.steps())
    }

    /// Observations skipped for a NaN or infinite reading (`sensor_policy="skip"`).
    #[getter]
    fn skipped_observations(&self, py: Python<'_>) -> PyResult<u64> {
        self.with(py, |core| core.skipped_observations())
    }

    /// `"reject"` or `"skip"`.
    #[getter]
    fn sensor_policy(&self, py: Python<'_>) -> PyResult<&'static str> {
        self.with(py, |core| match core.sensor_policy() {
            SensorPolicy::Reject => "reject",
            SensorPolicy::Skip => "skip",
        })
    }

    /// Demons whose cumulant is `Cumulant.custom()`: the length of the
    /// array `custom_cumulant` must return.
    #[getter]
    fn custom_cumulants(&self) -> usize {
        self.custom.as_ref().map_or(0, |c| c.slots.len())
    }

    /// Nanoseconds the latest step spent checking and coding the observation.
    #[getter]
    fn last_coding_ns(&self, py: Python<'_>) -> PyResult<u64> {
        self.with(py, |core| core.last_coding_ns())
    }

    fn __len__(&self) -> usize {
        self.ids.len()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let (features, steps) = self.with(py, |core| (core.features(), core.steps()))?;
        Ok(format!(
            "Horde({} demons, {features} features, {} sensors, {steps} steps)",
            self.ids.len(),
            self.sensors
        ))
    }

    fn __traverse__(&self, visit: PyVisit<'_>) -> Result<(), PyTraverseError> {
        if let Some(custom) = &self.custom {
            visit.call(&custom.callable)?;
        }
        Ok(())
    }
}

/// A batched demon's diagnostics (see `Horde.diagnostics`).
#[pyclass(frozen, module = "horde", name = "Diagnostics")]
pub struct Diagnostics {
    core: CoreDiagnostics,
    rupee: Option<f64>,
}

#[pymethods]
impl Diagnostics {
    /// Unexpected demon error: |mean delta| / (sd delta + 1e-12) over recent
    /// steps; large when the demon is surprised in a consistent direction.
    #[getter]
    fn ude(&self) -> f64 {
        self.core.ude
    }

    /// The exponential average of the TD error.
    #[getter]
    fn delta_mean(&self) -> f64 {
        self.core.delta_mean
    }

    /// The exponential standard deviation of the TD error.
    #[getter]
    fn delta_sd(&self) -> f64 {
        self.core.delta_sd
    }

    /// The step at which the TD error first became NaN or infinite, or None.
    #[getter]
    fn nonfinite_since(&self) -> Option<u64> {
        self.core.nonfinite_since
    }

    /// Whether the TD error became NaN or infinite (the demon is frozen).
    #[getter]
    fn nonfinite(&self) -> bool {
        self.core.nonfinite_since.is_some()
    }

    /// RUPEE, if the demon is monitored; else None.
    #[getter]
    fn rupee(&self) -> Option<f64> {
        self.rupee
    }

    fn __repr__(&self) -> String {
        format!(
            "Diagnostics(ude={:?}, delta_mean={:?}, delta_sd={:?}, nonfinite_since={:?}, rupee={:?})",
            self.core.ude,
            self.core.delta_mean,
            self.core.delta_sd,
            self.core.nonfinite_since,
            self.rupee
        )
    }
}
