//! Demon specifications written in Python: what a demon asks and how it learns.
//!
//! They hold plain values and are checked as they are made (a gamma outside
//! [0, 1], an unknown learner, a GTD demon without its second step size are
//! refused at once); what needs the horde (sensor indices, control demons'
//! ids, the custom cumulant's slots) is checked when the horde is built.

use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::Target;
use horde::question::{Cumulant as CoreCumulant, StateValue};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::arrays::index;
use crate::errors::raise;

/// A cumulant, before the horde gives a custom one its slot.
#[derive(Clone, Debug, PartialEq)]
pub enum CumulantKind {
    Sensor(usize),
    Above { sensor: usize, threshold: f64 },
    Constant(f64),
    Custom,
}

impl CumulantKind {
    /// The core's cumulant; `custom` gives a custom one (called only for `Custom`).
    pub fn core(&self, custom: impl FnOnce() -> CoreCumulant) -> CoreCumulant {
        match *self {
            CumulantKind::Sensor(k) => CoreCumulant::Sensor(k),
            CumulantKind::Above { sensor, threshold } => CoreCumulant::Above { sensor, threshold },
            CumulantKind::Constant(c) => CoreCumulant::Constant(c),
            CumulantKind::Custom => custom(),
        }
    }

    fn repr(&self) -> String {
        match self {
            CumulantKind::Sensor(k) => format!("Cumulant.sensor({k})"),
            CumulantKind::Above { sensor, threshold } => {
                format!("Cumulant.above({sensor}, {threshold:?})")
            }
            CumulantKind::Constant(c) => format!("Cumulant.constant({c:?})"),
            CumulantKind::Custom => "Cumulant.custom()".into(),
        }
    }
}

/// The signal a demon predicts the discounted sum of: a sensor's reading, 1
/// when a sensor reads above a threshold, a constant, or a custom value
/// computed in Python (see `Horde`'s `custom_cumulant`).
#[pyclass(frozen, from_py_object, module = "horde", name = "Cumulant")]
#[derive(Clone)]
pub struct Cumulant {
    pub kind: CumulantKind,
}

#[pymethods]
impl Cumulant {
    /// The reading of sensor `index`.
    #[staticmethod]
    fn sensor(index: i64) -> PyResult<Self> {
        Ok(Cumulant {
            kind: CumulantKind::Sensor(crate::arrays::index(index, "cumulant: sensor")?),
        })
    }

    /// 1 when sensor `sensor` reads strictly above `threshold`, else 0.
    #[staticmethod]
    fn above(sensor: i64, threshold: f64) -> PyResult<Self> {
        let kind = CumulantKind::Above {
            sensor: index(sensor, "cumulant: sensor")?,
            threshold,
        };
        check_cumulant(&kind, "cumulant")?;
        Ok(Cumulant { kind })
    }

    /// The same `value` every step (1 predicts the discounted time to termination).
    #[staticmethod]
    fn constant(value: f64) -> PyResult<Self> {
        let kind = CumulantKind::Constant(value);
        check_cumulant(&kind, "cumulant")?;
        Ok(Cumulant { kind })
    }

    /// A value computed in Python each step: the horde's `custom_cumulant`
    /// callable returns one value for every demon with a custom cumulant, in
    /// the order of the demons.
    #[staticmethod]
    fn custom() -> Self {
        Cumulant {
            kind: CumulantKind::Custom,
        }
    }

    /// `"sensor"`, `"above"`, `"constant"` or `"custom"`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.kind {
            CumulantKind::Sensor(_) => "sensor",
            CumulantKind::Above { .. } => "above",
            CumulantKind::Constant(_) => "constant",
            CumulantKind::Custom => "custom",
        }
    }

    fn __repr__(&self) -> String {
        self.kind.repr()
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Cumulant>()
            .is_ok_and(|o| o.get().kind == self.kind)
    }
}

/// Checks a cumulant's constants with the core's own check (sensors are checked at build).
fn check_cumulant(kind: &CumulantKind, what: &str) -> PyResult<()> {
    kind.core(|| CoreCumulant::Constant(0.0))
        .validate(what, usize::MAX)
        .map_err(raise)
}

/// A target policy, before the horde shares one function among equal probability vectors.
#[derive(Clone, Debug, PartialEq)]
pub enum PolicyKind {
    OnPolicy,
    Fixed(usize),
    Probabilities(Vec<f64>),
    Control { demon: usize, target: Target },
}

/// The policy a demon's prediction is about.
///
/// Off-policy demons (every policy but `on_policy`) learn from steps taken
/// with `Horde.step_after`, which reports the action the agent took and the
/// probability its behaviour policy gave that action.
#[pyclass(frozen, from_py_object, module = "horde", name = "Policy")]
#[derive(Clone)]
pub struct Policy {
    pub kind: PolicyKind,
}

#[pymethods]
impl Policy {
    /// Whatever the agent does (the default): no action needs reporting.
    #[staticmethod]
    fn on_policy() -> Self {
        Policy {
            kind: PolicyKind::OnPolicy,
        }
    }

    /// Always action `action`.
    #[staticmethod]
    fn fixed(action: i64) -> PyResult<Self> {
        Ok(Policy {
            kind: PolicyKind::Fixed(index(action, "policy: action")?),
        })
    }

    /// The same probability of each action in every state: `probabilities[a]`
    /// is pi(a), each in [0, 1], summing to 1.
    #[staticmethod]
    fn probabilities(probabilities: Vec<f64>) -> PyResult<Self> {
        if probabilities.is_empty() {
            return Err(PyValueError::new_err(
                "policy: probabilities must give at least one action's",
            ));
        }
        if let Some((a, p)) = probabilities
            .iter()
            .enumerate()
            .find(|(_, p)| !(0.0..=1.0).contains(*p))
        {
            return Err(PyValueError::new_err(format!(
                "policy: the probability {p} of action {a} is outside [0, 1]"
            )));
        }
        let sum: f64 = probabilities.iter().sum();
        if (sum - 1.0).abs() > 1e-9 * probabilities.len() as f64 {
            return Err(PyValueError::new_err(format!(
                "policy: the probabilities sum to {sum}, not 1"
            )));
        }
        Ok(Policy {
            kind: PolicyKind::Probabilities(probabilities),
        })
    }

    /// Greedy in the action values of the control demon at index `control`
    /// of the horde's demon list (ties to the lowest action).
    #[staticmethod]
    fn greedy(control: i64) -> PyResult<Self> {
        Ok(Policy {
            kind: PolicyKind::Control {
                demon: index(control, "policy: control demon")?,
                target: Target::Greedy,
            },
        })
    }

    /// Epsilon-greedy in the action values of the control demon at index `control`.
    #[staticmethod]
    fn epsilon_greedy(control: i64, epsilon: f64) -> PyResult<Self> {
        let target = Target::EpsilonGreedy(epsilon);
        target.validate(1).map_err(raise)?;
        Ok(Policy {
            kind: PolicyKind::Control {
                demon: index(control, "policy: control demon")?,
                target,
            },
        })
    }

    fn __repr__(&self) -> String {
        match &self.kind {
            PolicyKind::OnPolicy => "Policy.on_policy()".into(),
            PolicyKind::Fixed(a) => format!("Policy.fixed({a})"),
            PolicyKind::Probabilities(p) => format!("Policy.probabilities({p:?})"),
            PolicyKind::Control {
                demon,
                target: Target::EpsilonGreedy(e),
            } => format!("Policy.epsilon_greedy({demon}, {e:?})"),
            PolicyKind::Control { demon, .. } => format!("Policy.greedy({demon})"),
        }
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Policy>()
            .is_ok_and(|o| o.get().kind == self.kind)
    }
}

/// The learners a `Demon` may name.
const LEARNERS: &str = "td, td_replacing, true_online, gtd, autostep";

fn learner(name: &str) -> PyResult<Learner> {
    Ok(match name {
        "td" => Learner::Td(Trace::Accumulating),
        "td_replacing" => Learner::Td(Trace::Replacing),
        "true_online" => Learner::TrueOnline,
        "gtd" => Learner::Gtd,
        "autostep" => Learner::Autostep,
        other => {
            return Err(PyValueError::new_err(format!(
                "unknown learner '{other}'; expected one of {LEARNERS}"
            )));
        }
    })
}

pub fn learner_name(learner: Learner) -> &'static str {
    match learner {
        Learner::Td(Trace::Accumulating) => "td",
        Learner::Td(Trace::Replacing) => "td_replacing",
        Learner::TrueOnline => "true_online",
        Learner::Gtd => "gtd",
        Learner::Autostep => "autostep",
    }
}

fn step_size(alpha: f64, per_active: bool) -> StepSize {
    if per_active {
        StepSize::PerActive(alpha)
    } else {
        StepSize::Fixed(alpha)
    }
}

fn alpha(s: StepSize) -> f64 {
    let (StepSize::Fixed(a) | StepSize::PerActive(a)) = s;
    a
}

/// A terminal value: a `Cumulant` that is not custom, or a number.
fn terminal(value: Option<&Bound<'_, PyAny>>) -> PyResult<CumulantKind> {
    let Some(value) = value else {
        return Ok(CumulantKind::Constant(0.0));
    };
    if let Ok(c) = value.cast::<Cumulant>() {
        let kind = c.get().kind.clone();
        if kind == CumulantKind::Custom {
            return Err(PyValueError::new_err(
                "terminal: a terminal value cannot be a custom cumulant",
            ));
        }
        return Ok(kind);
    }
    let z: f64 = value.extract().map_err(|_| {
        PyTypeError::new_err("terminal must be a number or a Cumulant (sensor, above or constant)")
    })?;
    let kind = CumulantKind::Constant(z);
    check_cumulant(&kind, "terminal value")?;
    Ok(kind)
}

/// A prediction demon: a question (cumulant, continuation `gamma`, terminal
/// value, target policy) and an answer (learner, trace decay `lambda_`, step
/// size).
///
/// `step_size` is divided by the number of active features each step unless
/// `per_active` is false. Learners: `"td"` (TD(lambda), accumulating traces),
/// `"td_replacing"`, `"true_online"` (dutch traces), `"gtd"` (GTD(lambda);
/// needs `secondary_step_size`, the step size of its second weights), and
/// `"autostep"` (per-weight step sizes, starting from `step_size`).
/// `true_online` and `autostep` are on-policy only.
#[pyclass(frozen, module = "horde", name = "Demon")]
#[derive(Clone)]
pub struct Demon {
    pub name: String,
    pub cumulant: CumulantKind,
    pub gamma: f64,
    pub lambda: f64,
    pub answer: Answer,
    pub policy: PolicyKind,
    pub terminal: CumulantKind,
}

#[pymethods]
impl Demon {
    #[new]
    #[pyo3(signature = (name, cumulant, *, gamma, lambda_, step_size, learner = "td", per_active = true, secondary_step_size = None, policy = None, terminal = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        name: String,
        cumulant: Cumulant,
        gamma: f64,
        lambda_: f64,
        step_size: f64,
        learner: &str,
        per_active: bool,
        secondary_step_size: Option<f64>,
        policy: Option<Policy>,
        terminal: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let what = format!("demon '{name}'");
        let learner = self::learner(learner)?;
        let alpha = self::step_size(step_size, per_active);
        let answer = match (learner, secondary_step_size) {
            (Learner::Gtd, Some(beta)) => {
                Answer::gtd(lambda_, alpha, self::step_size(beta, per_active))
            }
            (Learner::Gtd, None) => {
                return Err(PyValueError::new_err(format!(
                    "{what}: learner 'gtd' needs secondary_step_size (the step size of its second weights)"
                )));
            }
            (_, Some(_)) => {
                return Err(PyValueError::new_err(format!(
                    "{what}: secondary_step_size is for learner 'gtd' only"
                )));
            }
            (_, None) => Answer::td(lambda_, alpha).with_learner(learner),
        };
        StateValue::Constant(gamma)
            .validate(&format!("{what}: gamma"))
            .map_err(raise)?;
        answer.validate(&what).map_err(raise)?;
        Ok(Demon {
            name,
            cumulant: cumulant.kind,
            gamma,
            lambda: lambda_,
            answer,
            policy: policy.map_or(PolicyKind::OnPolicy, |p| p.kind),
            terminal: self::terminal(terminal)?,
        })
    }

    /// The demon's name.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// What it sums.
    #[getter]
    fn cumulant(&self) -> Cumulant {
        Cumulant {
            kind: self.cumulant.clone(),
        }
    }

    /// Its continuation.
    #[getter]
    fn gamma(&self) -> f64 {
        self.gamma
    }

    /// Its trace decay.
    #[getter]
    fn lambda_(&self) -> f64 {
        self.lambda
    }

    /// Its step size alpha (before division by the active features when `per_active`).
    #[getter]
    fn step_size(&self) -> f64 {
        alpha(self.answer.step_size)
    }

    /// Whether the step size is divided by the number of active features.
    #[getter]
    fn per_active(&self) -> bool {
        matches!(self.answer.step_size, StepSize::PerActive(_))
    }

    /// The learner's name.
    #[getter]
    fn learner(&self) -> &'static str {
        learner_name(self.answer.learner)
    }

    /// The target policy.
    #[getter]
    fn policy(&self) -> Policy {
        Policy {
            kind: self.policy.clone(),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Demon({:?}, {}, gamma={:?}, lambda_={:?}, step_size={:?}, learner={:?})",
            self.name,
            self.cumulant.repr(),
            self.gamma,
            self.lambda,
            alpha(self.answer.step_size),
            learner_name(self.answer.learner)
        )
    }
}

/// A control demon: action values q(s, a) over the horde's features, learned
/// off-policy by GQ(lambda), greedy in its own estimates (Greedy-GQ), or
/// epsilon-greedy if `epsilon` is given.
///
/// Its `cumulant` is the reward it maximises. A horde with control demons
/// must be stepped with `Horde.step_after`, and every control demon of a
/// horde has the same number of `actions`.
#[pyclass(frozen, module = "horde", name = "ControlDemon")]
#[derive(Clone)]
pub struct ControlDemon {
    pub name: String,
    pub cumulant: CumulantKind,
    pub gamma: f64,
    pub lambda: f64,
    pub alpha: StepSize,
    pub beta: StepSize,
    pub target: Target,
    pub actions: usize,
}

#[pymethods]
impl ControlDemon {
    #[new]
    #[pyo3(signature = (name, cumulant, *, actions, gamma, lambda_, step_size, secondary_step_size, per_active = true, epsilon = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        name: String,
        cumulant: Cumulant,
        actions: i64,
        gamma: f64,
        lambda_: f64,
        step_size: f64,
        secondary_step_size: f64,
        per_active: bool,
        epsilon: Option<f64>,
    ) -> PyResult<Self> {
        let what = format!("control demon '{name}'");
        let actions = index(actions, &format!("{what}: actions"))?;
        let target = epsilon.map_or(Target::Greedy, Target::EpsilonGreedy);
        let alpha = self::step_size(step_size, per_active);
        let beta = self::step_size(secondary_step_size, per_active);
        let check = || -> horde::Result<()> {
            StateValue::Constant(gamma).validate(&format!("{what}: gamma"))?;
            StateValue::Constant(lambda_).validate(&format!("{what}: lambda"))?;
            alpha.validate(&what)?;
            beta.validate(&format!("{what}: secondary"))?;
            target.validate(actions)
        };
        check().map_err(raise)?;
        Ok(ControlDemon {
            name,
            cumulant: cumulant.kind,
            gamma,
            lambda: lambda_,
            alpha,
            beta,
            target,
            actions,
        })
    }

    /// The demon's name.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// Number of actions.
    #[getter]
    fn actions(&self) -> usize {
        self.actions
    }

    fn __repr__(&self) -> String {
        format!(
            "ControlDemon({:?}, {}, actions={}, gamma={:?}, lambda_={:?})",
            self.name,
            self.cumulant.repr(),
            self.actions,
            self.gamma,
            self.lambda
        )
    }
}
