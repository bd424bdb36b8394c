//! The paper's tasks: the synchronous emergency stop, and the wall-clock
//! tasks (emergency stop, impact prevention, Hallway World) whose state moves
//! with the clock while the agent computes. `horde.gym` wraps them as
//! Gymnasium environments.
//!
//! Parameters are dictionaries with the fields of the core's parameter
//! structs (`EmergencyStopParams` and the others); an unknown field or a bad
//! value raises `ValueError`. Times are seconds on the task's own clock.

use std::sync::Mutex;

use horde::clock::{Clock, Time};
use horde::env::{
    ARM_SENSORS, AsyncEnv, EmergencyStop, EmergencyStopParams, EndReason, EpisodeEnd, EpisodeLog,
    HALLWAY_SENSORS, HallwayParams, HallwayWorld, IMPACT_SENSORS, ImpactParams, ImpactPrevention,
    Observation, Reaction, SyncEmergencyStop, SyncEmergencyStopParams, SyncEnv,
};
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::arrays::index;
use crate::errors::{poisoned, raise};

/// Parameters from a dictionary (None: the defaults).
fn parameters<T: DeserializeOwned + Default>(
    py: Python<'_>,
    value: Option<&Bound<'_, PyDict>>,
    task: &str,
) -> PyResult<T> {
    let Some(value) = value else {
        return Ok(T::default());
    };
    let text: String = py
        .import("json")?
        .call_method1("dumps", (value,))?
        .extract()?;
    serde_json::from_str(&text)
        .map_err(|e| PyValueError::new_err(format!("{task} parameters: {e}")))
}

/// A value of the core as a dictionary.
fn dictionary<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| PyValueError::new_err(format!("parameters: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn secs(t: Time) -> f64 {
    t.as_secs_f64()
}

fn end_reason(reason: EndReason) -> &'static str {
    match reason {
        EndReason::Stopped => "stopped",
        EndReason::FailedStop => "failed_stop",
        EndReason::Terminal => "terminal",
        EndReason::TimeLimit => "time_limit",
        EndReason::Abandoned => "abandoned",
    }
}

/// What an episode's log says, without its per-observation records.
struct LogSummary {
    episode: u64,
    start: Time,
    onset: Option<Time>,
    deadline: Option<Time>,
    stimulus_observed: Option<Time>,
    response: Option<Time>,
    end: Option<EpisodeEnd>,
    reward: f64,
    observations: u64,
    actions: u64,
    reaction: Option<Reaction>,
}

impl LogSummary {
    fn of(log: &EpisodeLog) -> Self {
        LogSummary {
            episode: log.episode,
            start: log.start,
            onset: log.onset,
            deadline: log.deadline,
            stimulus_observed: log.stimulus_observed,
            response: log.response,
            end: log.end,
            reward: log.reward,
            observations: log.observation_count,
            actions: log.action_count,
            reaction: log.reaction(),
        }
    }

    /// As a dictionary of seconds, counts and microseconds.
    fn dictionary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let reaction = self.reaction;
        d.set_item("episode", self.episode)?;
        d.set_item("start", secs(self.start))?;
        d.set_item("onset", self.onset.map(secs))?;
        d.set_item("deadline", self.deadline.map(secs))?;
        d.set_item("stimulus_observed", self.stimulus_observed.map(secs))?;
        d.set_item("response", self.response.map(secs))?;
        d.set_item("end_time", self.end.map(|e| secs(e.time)))?;
        d.set_item("end_reason", self.end.map(|e| end_reason(e.reason)))?;
        d.set_item(
            "failed_stop",
            self.end.is_some_and(|e| e.reason == EndReason::FailedStop),
        )?;
        d.set_item("reward", self.reward)?;
        d.set_item("observations", self.observations)?;
        d.set_item("actions", self.actions)?;
        d.set_item("reaction_us", reaction.map(|r| r.total_us()))?;
        d.set_item(
            "onset_to_observation_us",
            reaction.and_then(|r| r.onset_to_observation_us()),
        )?;
        d.set_item(
            "observation_to_action_us",
            reaction.and_then(|r| r.observation_to_action_us()),
        )?;
        Ok(d)
    }
}

/// `(sensors, reward, terminated, truncated, time, control_state)`.
type TaskObservation<'py> = (Bound<'py, PyArray1<f64>>, f64, bool, bool, f64, u32);

struct Running {
    env: Box<dyn AsyncEnv>,
    observation: Observation,
}

/// One of the wall-clock tasks: `"emergency_stop"`, `"impact_prevention"` or
/// `"hallway"`, with parameters `params` (the defaults where not given).
///
/// `observe` and `act` read the clock at the instant of the call; nothing
/// waits for the agent. Every call is short and safe from any thread.
#[pyclass(frozen, module = "horde", name = "WallClockTask")]
pub struct WallClockTask {
    running: Mutex<Running>,
    task: &'static str,
    sensor_names: &'static [&'static str],
    params: Py<PyAny>,
}

impl WallClockTask {
    fn with<R>(&self, f: impl FnOnce(&mut Running) -> R) -> PyResult<R> {
        let mut running = self.running.lock().map_err(|_| poisoned())?;
        Ok(f(&mut running))
    }
}

#[pymethods]
impl WallClockTask {
    #[new]
    #[pyo3(signature = (task, params = None))]
    fn new(py: Python<'_>, task: &str, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let clock = Clock::new();
        let (env, task, sensor_names, params): (Box<dyn AsyncEnv>, _, &[&str], _) = match task {
            "emergency_stop" => {
                let p: EmergencyStopParams = parameters(py, params, task)?;
                let shown = dictionary(py, &p)?;
                let env = EmergencyStop::new(p, clock).map_err(raise)?;
                (Box::new(env), "emergency_stop", &ARM_SENSORS, shown)
            }
            "impact_prevention" => {
                let p: ImpactParams = parameters(py, params, task)?;
                let shown = dictionary(py, &p)?;
                let env = ImpactPrevention::new(p, clock).map_err(raise)?;
                (Box::new(env), "impact_prevention", &IMPACT_SENSORS, shown)
            }
            "hallway" => {
                let p: HallwayParams = parameters(py, params, task)?;
                let shown = dictionary(py, &p)?;
                let env = HallwayWorld::new(p, clock).map_err(raise)?;
                (Box::new(env), "hallway", &HALLWAY_SENSORS, shown)
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown task '{other}'; expected 'emergency_stop', 'impact_prevention' or 'hallway'"
                )));
            }
        };
        Ok(WallClockTask {
            running: Mutex::new(Running {
                env,
                observation: Observation::default(),
            }),
            task,
            sensor_names,
            params: params.unbind(),
        })
    }

    /// Ends the current episode (if it has not ended) and begins a new one now.
    fn reset(&self) -> PyResult<()> {
        self.with(|r| r.env.reset())?.map_err(raise)
    }

    /// The state now: `(sensors, reward, terminated, truncated, time, control_state)`,
    /// with the reward accrued since the previous observation and the time
    /// of the reading in seconds.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<TaskObservation<'py>> {
        let o = self
            .with(|r| {
                let Running { env, observation } = r;
                env.observe_into(observation).map(|()| observation.clone())
            })?
            .map_err(raise)?;
        Ok((
            PyArray1::from_vec(py, o.sensors),
            o.reward,
            o.terminated,
            o.truncated,
            secs(o.time),
            o.control_state,
        ))
    }

    /// Applies `action` now; returns the instant it arrived, in seconds.
    fn act(&self, action: i64) -> PyResult<f64> {
        let action = index(action, "action")?;
        Ok(secs(self.with(|r| r.env.act(action))?.map_err(raise)?))
    }

    /// The time now on the task's clock, in seconds.
    fn now(&self) -> PyResult<f64> {
        self.with(|r| secs(r.env.now()))
    }

    /// The current (or just ended) episode's record: onset, first
    /// observation of the stimulus, response, end and its reason (seconds),
    /// reward, counts, and the reaction time split at the observation (us).
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.with(|r| LogSummary::of(r.env.log()))?.dictionary(py)
    }

    /// The task's name.
    #[getter]
    fn task(&self) -> &'static str {
        self.task
    }

    /// The parameters, defaults filled in.
    #[getter]
    fn params(&self, py: Python<'_>) -> Py<PyAny> {
        self.params.clone_ref(py)
    }

    /// Names of the sensors, in order.
    #[getter]
    fn sensor_names(&self) -> Vec<&'static str> {
        self.sensor_names.to_vec()
    }

    /// Number of actions.
    #[getter]
    fn actions(&self) -> PyResult<usize> {
        self.with(|r| r.env.actions())
    }
}

/// The emergency stop in discrete time: it waits for the agent, and
/// `step` advances simulated time by one step (10 ms by default).
#[pyclass(frozen, module = "horde", name = "SyncStopTask")]
pub struct SyncStopTask {
    env: Mutex<SyncEmergencyStop>,
    params: Py<PyAny>,
}

#[pymethods]
impl SyncStopTask {
    #[new]
    #[pyo3(signature = (params = None))]
    fn new(py: Python<'_>, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let p: SyncEmergencyStopParams = parameters(py, params, "sync emergency stop")?;
        let shown = dictionary(py, &p)?;
        Ok(SyncStopTask {
            env: Mutex::new(SyncEmergencyStop::new(p).map_err(raise)?),
            params: shown.unbind(),
        })
    }

    /// Begins an episode and returns its first observation.
    fn reset<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let o = self.env.lock().map_err(|_| poisoned())?.reset();
        Ok(PyArray1::from_vec(py, o))
    }

    /// Applies `action` for one step: `(observation, reward, terminated, truncated)`.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let action = index(action, "action")?;
        let s = self
            .env
            .lock()
            .map_err(|_| poisoned())?
            .step(action)
            .map_err(raise)?;
        Ok((
            PyArray1::from_vec(py, s.observation),
            s.reward,
            s.terminated,
            s.truncated,
        ))
    }

    /// The parameters, defaults filled in.
    #[getter]
    fn params(&self, py: Python<'_>) -> Py<PyAny> {
        self.params.clone_ref(py)
    }

    /// Names of the sensors, in order.
    #[getter]
    fn sensor_names(&self) -> Vec<&'static str> {
        ARM_SENSORS.to_vec()
    }
}
