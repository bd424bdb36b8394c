//! What a demon asks: its cumulant, its continuation (gamma) and terminal value (z),
//! and the policy its prediction is about.
//!
//! Every question function reads the observation the environment just handed
//! out (S_{t+1}). Declarative variants (a sensor, a threshold, a constant) cover
//! presets; the `Custom` variants take user code. Two demons' continuations or
//! trace decays are "the same" when they are equal constants or the same shared
//! function (`Arc::ptr_eq`): that is what lets the horde give them one trace.
//! This module does not learn; `learn` and `horde` do.

use std::fmt;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_unit};

/// A user-written function of the observation.
pub type ObservationFn = Arc<dyn Fn(&[f64]) -> f64 + Send + Sync>;

/// The signal a demon predicts the discounted sum of.
#[derive(Clone)]
pub enum Cumulant {
    /// The reading of one sensor.
    Sensor(usize),
    /// 1 when `sensor` reads strictly above `threshold`, else 0.
    Above {
        /// Sensor index.
        sensor: usize,
        /// Threshold the reading must exceed.
        threshold: f64,
    },
    /// A constant (1 makes the demon predict the discounted time to termination).
    Constant(f64),
    /// User code: any function of the observation.
    Custom(ObservationFn),
}

impl Cumulant {
    /// A user-written cumulant.
    pub fn custom(f: impl Fn(&[f64]) -> f64 + Send + Sync + 'static) -> Self {
        Cumulant::Custom(Arc::new(f))
    }

    /// The cumulant's value on `observation`.
    #[inline]
    pub fn eval(&self, observation: &[f64]) -> f64 {
        match self {
            Cumulant::Sensor(k) => observation[*k],
            Cumulant::Above { sensor, threshold } => {
                f64::from(u8::from(observation[*sensor] > *threshold))
            }
            Cumulant::Constant(c) => *c,
            Cumulant::Custom(f) => f(observation),
        }
    }

    /// Checks the cumulant against an observation length.
    pub fn validate(&self, what: &str, sensors: usize) -> Result<()> {
        let sensor = match self {
            Cumulant::Above { threshold, .. } if !threshold.is_finite() => {
                return Err(Error::invalid(
                    what,
                    format!("threshold {threshold} is not finite"),
                ));
            }
            Cumulant::Sensor(k) | Cumulant::Above { sensor: k, .. } => Some(*k),
            Cumulant::Constant(c) if !c.is_finite() => {
                return Err(Error::invalid(what, format!("constant {c} is not finite")));
            }
            _ => None,
        };
        match sensor {
            Some(k) if k >= sensors => Err(Error::invalid(
                what,
                format!("sensor {k} does not exist (observations have {sensors} sensors)"),
            )),
            _ => Ok(()),
        }
    }
}

impl fmt::Debug for Cumulant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cumulant::Sensor(k) => write!(f, "Sensor({k})"),
            Cumulant::Above { sensor, threshold } => write!(f, "Above({sensor} > {threshold})"),
            Cumulant::Constant(c) => write!(f, "Constant({c})"),
            Cumulant::Custom(_) => write!(f, "Custom"),
        }
    }
}

/// A value in [0, 1] that may depend on the state: the continuation gamma or the trace decay lambda.
///
/// A continuation of 0 on S_{t+1} ends the demon's episode there.
#[derive(Clone)]
pub enum StateValue {
    /// The same value in every state.
    Constant(f64),
    /// User code; it must return a value in [0, 1] (checked every step).
    Custom(ObservationFn),
}

impl StateValue {
    /// A user-written state-dependent value.
    pub fn custom(f: impl Fn(&[f64]) -> f64 + Send + Sync + 'static) -> Self {
        StateValue::Custom(Arc::new(f))
    }

    /// The value on `observation`.
    #[inline]
    pub fn eval(&self, observation: &[f64]) -> f64 {
        match self {
            StateValue::Constant(v) => *v,
            StateValue::Custom(f) => f(observation),
        }
    }

    /// Whether two specifications always give the same value (equal constants or one shared function).
    pub fn same_as(&self, other: &StateValue) -> bool {
        match (self, other) {
            (StateValue::Constant(a), StateValue::Constant(b)) => a.to_bits() == b.to_bits(),
            (StateValue::Custom(a), StateValue::Custom(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }

    /// The constant, if it is one.
    pub fn constant(&self) -> Option<f64> {
        match self {
            StateValue::Constant(v) => Some(*v),
            StateValue::Custom(_) => None,
        }
    }

    /// Checks a constant lies in [0, 1].
    pub fn validate(&self, what: &str) -> Result<()> {
        match self {
            StateValue::Constant(v) => check_unit(what, *v),
            StateValue::Custom(_) => Ok(()),
        }
    }
}

impl fmt::Debug for StateValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StateValue::Constant(v) => write!(f, "{v}"),
            StateValue::Custom(_) => write!(f, "Custom"),
        }
    }
}

impl From<f64> for StateValue {
    fn from(v: f64) -> Self {
        StateValue::Constant(v)
    }
}

/// A user-written target policy: pi(action | observation).
pub type PolicyFn = Arc<dyn Fn(&[f64], usize) -> f64 + Send + Sync>;

/// The policy a demon's prediction is conditioned on.
///
/// Off-policy demons learn about their target policy while the agent follows
/// its behaviour policy mu; each step the agent reports the action A_t it took
/// and mu(A_t | S_t) (see [`ActionTaken`]), and the demon weighs the step by
/// the importance ratio rho_t = pi(A_t | S_t) / mu(A_t | S_t).
#[derive(Clone)]
pub enum TargetPolicy {
    /// Whatever the agent does: rho = 1 and no action is needed.
    OnPolicy,
    /// Always the given action: pi(a | s) = 1 for that action, 0 for the others.
    Fixed(usize),
    /// User code giving pi(a | s) for the observation S_t.
    Custom(PolicyFn),
    /// Greedy, epsilon-greedy or fixed with respect to the action values of
    /// the control demon with index `demon` (a [`DemonId`](crate::DemonId)'s number).
    Control {
        /// The control demon's index in the horde.
        demon: usize,
        /// How its action values make the policy.
        target: Target,
    },
}

impl TargetPolicy {
    /// A user-written policy pi(action | observation).
    pub fn custom(f: impl Fn(&[f64], usize) -> f64 + Send + Sync + 'static) -> Self {
        TargetPolicy::Custom(Arc::new(f))
    }

    /// pi(action | observation); 1 for the on-policy case. A `Control` policy
    /// reads the control demon's action values `values` (0 without them).
    #[inline]
    pub fn prob(&self, observation: &[f64], action: usize, values: Option<&[f64]>) -> f64 {
        match self {
            TargetPolicy::OnPolicy => 1.0,
            TargetPolicy::Fixed(a) => f64::from(u8::from(*a == action)),
            TargetPolicy::Custom(f) => f(observation, action),
            TargetPolicy::Control { target, .. } => match values {
                Some(q) if action < q.len() => target.prob(q, action),
                _ => 0.0,
            },
        }
    }

    /// The control demon this policy depends on, if any.
    pub fn control_demon(&self) -> Option<usize> {
        match self {
            TargetPolicy::Control { demon, .. } => Some(*demon),
            _ => None,
        }
    }

    /// The importance ratio rho_t for a step, or why it cannot be formed;
    /// `values` are the control demon's action values at S_t for a `Control` policy.
    pub fn ratio(
        &self,
        observation: &[f64],
        taken: Option<ActionTaken>,
        values: Option<&[f64]>,
    ) -> Result<f64> {
        if matches!(self, TargetPolicy::OnPolicy) {
            return Ok(1.0);
        }
        let Some(taken) = taken else {
            return Err(Error::invalid(
                "step",
                "an off-policy demon needs the action taken and its behaviour probability (use step_after)",
            ));
        };
        if self.control_demon().is_some() && values.is_none() {
            return Err(Error::invalid(
                "target policy",
                "a policy greedy in a control demon needs that demon's action values (add both to one horde)",
            ));
        }
        let pi = self.prob(observation, taken.action, values);
        if !(0.0..=1.0).contains(&pi) {
            return Err(Error::invalid(
                "target policy",
                format!(
                    "pi(action {} | s) = {pi} is not a probability",
                    taken.action
                ),
            ));
        }
        Ok(pi / taken.probability)
    }

    /// Whether two policies are always equal (same variant and action, or one shared function).
    pub fn same_as(&self, other: &TargetPolicy) -> bool {
        match (self, other) {
            (TargetPolicy::OnPolicy, TargetPolicy::OnPolicy) => true,
            (TargetPolicy::Fixed(a), TargetPolicy::Fixed(b)) => a == b,
            (TargetPolicy::Custom(a), TargetPolicy::Custom(b)) => Arc::ptr_eq(a, b),
            (
                TargetPolicy::Control {
                    demon: a,
                    target: s,
                },
                TargetPolicy::Control {
                    demon: b,
                    target: t,
                },
            ) => a == b && s == t,
            _ => false,
        }
    }

    /// Whether the policy is [`TargetPolicy::OnPolicy`].
    pub fn is_on_policy(&self) -> bool {
        matches!(self, TargetPolicy::OnPolicy)
    }
}

impl fmt::Debug for TargetPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TargetPolicy::OnPolicy => write!(f, "OnPolicy"),
            TargetPolicy::Fixed(a) => write!(f, "Fixed({a})"),
            TargetPolicy::Custom(_) => write!(f, "Custom"),
            TargetPolicy::Control { demon, target } => write!(f, "Control({demon}, {target:?})"),
        }
    }
}

/// The action the agent took at S_t and the probability its behaviour policy gave it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActionTaken {
    /// Index of the action A_t.
    pub action: usize,
    /// mu(A_t | S_t), in (0, 1].
    pub probability: f64,
}

impl ActionTaken {
    /// Checks the behaviour probability lies in (0, 1].
    pub fn validate(&self) -> Result<()> {
        if self.probability > 0.0 && self.probability <= 1.0 {
            Ok(())
        } else {
            Err(Error::invalid(
                "behaviour probability",
                format!(
                    "mu = {} for action {} must lie in (0, 1]",
                    self.probability, self.action
                ),
            ))
        }
    }
}

/// A demon's question: what to sum, how far ahead, what is left at the end, under which policy.
#[derive(Clone, Debug)]
pub struct Question {
    /// The signal summed.
    pub cumulant: Cumulant,
    /// gamma(S_{t+1}); 0 ends the episode.
    pub continuation: StateValue,
    /// z(S_{t+1}): the value credited at termination, weighted by 1 - gamma. Usually 0.
    pub terminal: Cumulant,
    /// The policy predicted about.
    pub policy: TargetPolicy,
}

impl Question {
    /// An on-policy question with a constant continuation and no terminal value.
    pub fn new(cumulant: Cumulant, gamma: impl Into<StateValue>) -> Self {
        Question {
            cumulant,
            continuation: gamma.into(),
            terminal: Cumulant::Constant(0.0),
            policy: TargetPolicy::OnPolicy,
        }
    }

    /// The same question about another target policy.
    pub fn with_policy(mut self, policy: TargetPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// The same question with terminal value `z`.
    pub fn with_terminal(mut self, z: Cumulant) -> Self {
        self.terminal = z;
        self
    }

    /// Checks every part against an observation length.
    pub fn validate(&self, what: &str, sensors: usize) -> Result<()> {
        // A part's context is written out only if it fails.
        if self.cumulant.validate("", sensors).is_err() {
            self.cumulant
                .validate(&format!("{what}: cumulant"), sensors)?;
        }
        if self.terminal.validate("", sensors).is_err() {
            self.terminal
                .validate(&format!("{what}: terminal value"), sensors)?;
        }
        if self.continuation.validate("").is_err() {
            self.continuation.validate(&format!("{what}: gamma"))?;
        }
        Ok(())
    }
}

/// The greedy action of the action values `q`: the largest, ties broken by the
/// lowest action index. Panics if `q` is empty.
pub fn greedy_action(q: &[f64]) -> usize {
    assert!(!q.is_empty(), "greedy_action of no actions");
    let mut best = 0;
    for (a, &v) in q.iter().enumerate().skip(1) {
        if v > q[best] {
            best = a;
        }
    }
    best
}

/// A target policy pi(.|s) defined by the current action values: the shape of
/// the horde's target policies.
///
/// [`Target::probs`] turns the action values q(s, .) into the probabilities
/// pi(.|s). A greedy target is greedy with respect to the learner's own
/// current estimates (Greedy-GQ), so its probabilities change as it learns;
/// the caller computes rho_t = pi(A_t|S_t) / mu(A_t|S_t) from them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// All probability on [`greedy_action`] (ties to the lowest index).
    Greedy,
    /// epsilon / |A| on every action, plus 1 - epsilon on the greedy one.
    EpsilonGreedy(f64),
    /// All probability on the given action, whatever the values.
    Fixed(usize),
}

impl Target {
    /// Writes pi(a|s) for every action a into `out`, given q(s, .) in `q`.
    ///
    /// Panics if `q` is empty, `out` has another length, or a fixed action is
    /// out of range: check the target once with [`Target::validate`].
    pub fn probs(&self, q: &[f64], out: &mut [f64]) {
        assert_eq!(q.len(), out.len(), "one probability per action value");
        match *self {
            Target::Greedy => {
                out.fill(0.0);
                out[greedy_action(q)] = 1.0;
            }
            Target::EpsilonGreedy(eps) => {
                out.fill(eps / q.len() as f64);
                out[greedy_action(q)] += 1.0 - eps;
            }
            Target::Fixed(a) => {
                out.fill(0.0);
                out[a] = 1.0;
            }
        }
    }

    /// pi(action | s) given q(s, .): what [`Target::probs`] writes for one action.
    pub fn prob(&self, q: &[f64], action: usize) -> f64 {
        let greedy = f64::from(u8::from(greedy_action(q) == action));
        match *self {
            Target::Greedy => greedy,
            Target::EpsilonGreedy(eps) => eps / q.len() as f64 + (1.0 - eps) * greedy,
            Target::Fixed(a) => f64::from(u8::from(a == action)),
        }
    }

    /// Checks the target makes sense for `actions` actions.
    pub fn validate(&self, actions: usize) -> Result<()> {
        if actions == 0 {
            return Err(Error::invalid("target policy", "there are no actions"));
        }
        match *self {
            Target::Greedy => Ok(()),
            Target::EpsilonGreedy(eps) => check_unit("target policy: epsilon", eps),
            Target::Fixed(a) if a < actions => Ok(()),
            Target::Fixed(a) => Err(Error::invalid(
                "target policy: action",
                format!("{a} is not one of the {actions} actions"),
            )),
        }
    }
}
