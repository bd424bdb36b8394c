//! Control learners: action values over binary features, action selection, and the hard-wired controller.
//!
//! A [`ControlLearner`] keeps action values `q(x, a) = sum_{j in x} w[a][j]`
//! over the sorted active indices x of a binary feature vector (one index for
//! tabular learning, through `features::OneHot`; many for tile coding). Its
//! API is split so that an agent can run the parts of a cycle in any order:
//! [`choose`](ControlLearner::choose) picks `A_{t+1}` from `x_{t+1}` with the
//! current weights; [`learn`](ControlLearner::learn) takes the whole
//! transition `(x_t, A_t, R_{t+1}, x_{t+1}, A_{t+1})`. The standard order
//! (choose, learn, act) and the reactive order (choose, act, learn) make the
//! same calls on the same values and so end with identical weights.
//!
//! Learners: [`SarsaLambda`] (on-policy) and [`QLambda`] (Watkins, traces cut
//! after exploratory actions), with accumulating or replacing traces and
//! [`Policy::Greedy`] or [`Policy::EpsilonGreedy`] selection from a seeded
//! generator. [`HardWired`] is the paper's control condition behind the same
//! trait. Defaults are the paper's: gamma 0.9, lambda 0.9, alpha 0.1, greedy.
//!
//! Ties between equal action values go to the lowest action index, always:
//! the choice is then a pure function of the weights, which the loop-order
//! equivalence needs, and the tasks number their actions so that the lowest
//! is the safe one (`env::STOP`).
//!
//! This module does not build features, read environments or time anything;
//! the agent does.

mod linear;
mod q_lambda;
mod sarsa;

pub use linear::{Linear, TargetRule};
pub use q_lambda::{QLambda, Watkins};
pub use sarsa::{Sarsa, SarsaLambda};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_unit};
use crate::learn::{StepSize, Trace};

/// One transition `(x_t, A_t, R_{t+1}, x_{t+1}, A_{t+1})` for [`ControlLearner::learn`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// Active features of S_t.
    pub x_t: &'a [u32],
    /// A_t, the action taken in S_t.
    pub a_t: usize,
    /// R_{t+1}.
    pub reward: f64,
    /// Active features of S_{t+1} (ignored when `terminal`).
    pub x_tp1: &'a [u32],
    /// A_{t+1}, already chosen from S_{t+1} (ignored when `terminal`).
    pub a_tp1: usize,
    /// S_{t+1} is terminal: the target is R_{t+1} alone, and the trace is cleared afterwards.
    pub terminal: bool,
}

impl<'a> Transition<'a> {
    /// A transition into a non-terminal state.
    pub fn new(x_t: &'a [u32], a_t: usize, reward: f64, x_tp1: &'a [u32], a_tp1: usize) -> Self {
        Transition {
            x_t,
            a_t,
            reward,
            x_tp1,
            a_tp1,
            terminal: false,
        }
    }

    /// A transition into a terminal state.
    pub fn terminal(x_t: &'a [u32], a_t: usize, reward: f64) -> Self {
        Transition {
            x_t,
            a_t,
            reward,
            x_tp1: &[],
            a_tp1: 0,
            terminal: true,
        }
    }
}

/// A learner (or fixed controller) that chooses actions from binary features.
///
/// Feature vectors are active indices in `0..features()`, without repeats
/// (what a `FeatureMap` writes). A truncated episode (cut short, not
/// terminal) is learned with [`Transition::new`] and then [`start`](Self::start).
pub trait ControlLearner: Send {
    /// Number of actions.
    fn actions(&self) -> usize;

    /// Length of the feature vector.
    fn features(&self) -> usize;

    /// Begins an episode: clears the eligibility trace.
    fn start(&mut self);

    /// Chooses an action for `x` with the behaviour policy (may draw from the seeded generator).
    fn choose(&mut self, x: &[u32]) -> Result<usize>;

    /// The greedy action for `x` (ties to the lowest index).
    fn greedy(&self, x: &[u32]) -> Result<usize>;

    /// Learns from one transition; returns the TD error delta.
    fn learn(&mut self, t: &Transition<'_>) -> Result<f64>;

    /// The weights, action-major: `w[a * features() + j]` (empty for a fixed controller).
    fn weights(&self) -> &[f64];

    /// Everything the learner has learned (weights, trace) and the state of
    /// its random generator, as bytes for a checkpoint (see
    /// [`Agent::save_checkpoint`](crate::agent::Agent::save_checkpoint)).
    ///
    /// The default, `None`, says it cannot be saved: an agent holding it
    /// refuses to save, and writes nothing.
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }

    /// Takes over a state [`save_state`](Self::save_state) returned; a state
    /// of another kind of learner, another shape or other parameters is
    /// refused with an error and the learner is left as it was.
    ///
    /// The default refuses every state.
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let _ = state;
        Err(Error::invalid(
            "control learner",
            "cannot load a saved state (it does not implement ControlLearner::load_state)",
        ))
    }
}

/// How a learner picks its action from the action values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Policy {
    /// The greedy action (ties to the lowest index); draws nothing.
    Greedy,
    /// With probability epsilon a uniformly random action, else the greedy one.
    ///
    /// Draws one uniform number per choice, and one action index when exploring.
    EpsilonGreedy(f64),
}

/// Parameters of [`SarsaLambda`] and [`QLambda`]; the defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlParams {
    /// Discount gamma (default 0.9).
    pub gamma: f64,
    /// Trace decay lambda (default 0.9).
    pub lambda: f64,
    /// Step size alpha (default `Fixed(0.1)`; use `PerActive` with tile coding).
    pub step_size: StepSize,
    /// How the trace takes in x_t (default accumulating).
    pub trace: Trace,
    /// Behaviour policy (default greedy, as in the paper).
    pub policy: Policy,
    /// Seed of the policy's generator.
    pub seed: u64,
}

impl Default for ControlParams {
    fn default() -> Self {
        ControlParams {
            gamma: 0.9,
            lambda: 0.9,
            step_size: StepSize::Fixed(0.1),
            trace: Trace::Accumulating,
            policy: Policy::Greedy,
            seed: 0,
        }
    }
}

impl ControlParams {
    /// The defaults with another policy.
    pub fn with_policy(mut self, policy: Policy) -> Self {
        self.policy = policy;
        self
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        check_unit("gamma", self.gamma)?;
        check_unit("lambda", self.lambda)?;
        self.step_size.validate("control learner")?;
        if let Policy::EpsilonGreedy(eps) = self.policy {
            check_unit("epsilon", eps)?;
        }
        Ok(())
    }
}

/// Linear action values over binary features: `q(x, a) = sum_{j in x} w[a * n + j]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionValues {
    actions: usize,
    features: usize,
    /// Weights, action-major.
    pub w: Vec<f64>,
}

impl ActionValues {
    /// Zero values for `actions` actions over `features` features.
    pub fn new(actions: usize, features: usize) -> Result<Self> {
        if actions == 0 {
            return Err(Error::invalid("actions", "a learner needs at least one"));
        }
        if features == 0 {
            return Err(Error::invalid("features", "a learner needs at least one"));
        }
        let len = actions.checked_mul(features).ok_or_else(|| {
            Error::invalid(
                "features",
                format!("{actions} actions x {features} features overflow"),
            )
        })?;
        Ok(ActionValues {
            actions,
            features,
            w: vec![0.0; len],
        })
    }

    /// Number of actions.
    pub fn actions(&self) -> usize {
        self.actions
    }

    /// Number of features.
    pub fn features(&self) -> usize {
        self.features
    }

    /// Checks that every index of `x` is a feature.
    pub fn check_features(&self, x: &[u32]) -> Result<()> {
        match x.iter().find(|&&j| j as usize >= self.features) {
            Some(j) => Err(Error::invalid(
                "features",
                format!("active index {j} is not below {}", self.features),
            )),
            None => Ok(()),
        }
    }

    /// Checks an action index.
    pub fn check_action(&self, a: usize) -> Result<()> {
        if a < self.actions {
            Ok(())
        } else {
            Err(Error::invalid(
                "action",
                format!("{a} is not one of {} actions", self.actions),
            ))
        }
    }

    /// q(x, a), unchecked (callers check x and a).
    #[inline]
    pub(crate) fn q(&self, x: &[u32], a: usize) -> f64 {
        let row = &self.w[a * self.features..(a + 1) * self.features];
        x.iter().map(|&j| row[j as usize]).sum()
    }

    /// The greedy action and its value, unchecked; ties go to the lowest index.
    pub(crate) fn argmax(&self, x: &[u32]) -> (usize, f64) {
        let mut best = (0, self.q(x, 0));
        for a in 1..self.actions {
            let q = self.q(x, a);
            if q > best.1 {
                best = (a, q);
            }
        }
        best
    }

    /// q(x, a) for one action.
    pub fn value(&self, x: &[u32], a: usize) -> Result<f64> {
        self.check_features(x)?;
        self.check_action(a)?;
        Ok(self.q(x, a))
    }

    /// q(x, a) for every action, into `out`.
    pub fn values(&self, x: &[u32], out: &mut Vec<f64>) -> Result<()> {
        self.check_features(x)?;
        out.clear();
        out.extend((0..self.actions).map(|a| self.q(x, a)));
        Ok(())
    }
}

/// What SARSA(lambda) and Q(lambda) share: values, a dense trace, the policy's generator.
///
/// It is also what a checkpoint saves of them: the generator's whole state
/// goes with the weights, so a resumed learner draws what it would have drawn.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Core {
    pub params: ControlParams,
    pub values: ActionValues,
    /// Eligibility trace, laid out as the weights.
    pub e: Vec<f64>,
    pub rng: Xoshiro256PlusPlus,
}

impl Core {
    pub fn new(actions: usize, features: usize, params: ControlParams) -> Result<Self> {
        params.validate()?;
        let values = ActionValues::new(actions, features)?;
        Ok(Core {
            e: vec![0.0; values.w.len()],
            values,
            rng: Xoshiro256PlusPlus::seed_from_u64(params.seed),
            params,
        })
    }

    /// Why `saved` cannot stand in for this core, if it cannot: other
    /// actions, features, parameters (the seed aside, since the generator's
    /// state is saved) or a generator state no seeded generator reaches.
    pub fn mismatch(&self, saved: &Core) -> Option<String> {
        let (a, b) = (&self.values, &saved.values);
        if a.actions != b.actions || a.features != b.features {
            return Some(format!(
                "the saved learner has {} actions over {} features, this one {} over {}",
                b.actions, b.features, a.actions, a.features
            ));
        }
        if b.w.len() != a.w.len() || saved.e.len() != self.e.len() {
            return Some("the saved weights or trace have the wrong length".into());
        }
        let unseeded = |p: &ControlParams| ControlParams { seed: 0, ..*p };
        if unseeded(&self.params) != unseeded(&saved.params) {
            return Some(format!(
                "the saved learner has other parameters ({:?}; this one {:?})",
                saved.params, self.params
            ));
        }
        let words: Option<[u64; 4]> = crate::checkpoint::to_bytes(&saved.rng)
            .and_then(|b| crate::checkpoint::from_bytes(&b))
            .ok();
        if words.is_none_or(|w| w == [0; 4]) {
            return Some("the saved random generator state is all zero".into());
        }
        None
    }

    pub fn clear_trace(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
    }

    pub fn choose(&mut self, x: &[u32]) -> Result<usize> {
        self.values.check_features(x)?;
        let greedy = self.values.argmax(x).0;
        Ok(match self.params.policy {
            Policy::Greedy => greedy,
            Policy::EpsilonGreedy(eps) => {
                if self.rng.random::<f64>() < eps {
                    self.rng.random_range(0..self.values.actions)
                } else {
                    greedy
                }
            }
        })
    }

    pub fn check(&self, t: &Transition<'_>) -> Result<()> {
        self.values.check_features(t.x_t)?;
        self.values.check_action(t.a_t)?;
        if !t.reward.is_finite() {
            return Err(Error::invalid(
                "reward",
                format!("{} is not finite", t.reward),
            ));
        }
        if !t.terminal {
            self.values.check_features(t.x_tp1)?;
            self.values.check_action(t.a_tp1)?;
        }
        Ok(())
    }

    /// e <- gamma lambda e, then x_t enters the trace of a_t (added or replaced).
    pub fn decay_and_mark(&mut self, x_t: &[u32], a_t: usize) {
        let decay = self.params.gamma * self.params.lambda;
        if decay == 0.0 {
            self.clear_trace();
        } else {
            self.e.iter_mut().for_each(|e| *e *= decay);
        }
        let row = &mut self.e[a_t * self.values.features..(a_t + 1) * self.values.features];
        for &j in x_t {
            let e = &mut row[j as usize];
            *e = match self.params.trace {
                Trace::Accumulating => *e + 1.0,
                Trace::Replacing => 1.0,
            };
        }
    }

    /// w <- w + alpha delta e, with alpha for |x_t| active features.
    pub fn apply(&mut self, delta: f64, active: usize) {
        let step = self.params.step_size.at(active) * delta;
        if step == 0.0 {
            return;
        }
        for (w, e) in self.values.w.iter_mut().zip(&self.e) {
            *w += step * e;
        }
    }
}

/// The paper's control condition: a fixed rule, no learning.
///
/// Chooses `response` when feature `trigger` is active, else `otherwise`.
/// `HardWired::new(2, 2, env::EMERGENCY, env::STOP, env::MOVE)` is the
/// controller of Experiment 2: with features the one-hot code of the
/// emergency flag (`features::OneHot { sensor: 0, states: 2, .. }` on the arm
/// tasks), it stops as soon as an observation shows the emergency. It runs in the same loop as the learners, learning
/// step and all, so the comparison differs only in the rule.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HardWired {
    actions: usize,
    features: usize,
    /// The feature that triggers the response.
    pub trigger: u32,
    /// The action when the trigger is active.
    pub response: usize,
    /// The action otherwise.
    pub otherwise: usize,
}

impl HardWired {
    /// A rule over `features` features and `actions` actions.
    pub fn new(
        actions: usize,
        features: usize,
        trigger: u32,
        response: usize,
        otherwise: usize,
    ) -> Result<Self> {
        let v = ActionValues::new(actions, features)?;
        v.check_features(&[trigger])?;
        v.check_action(response)?;
        v.check_action(otherwise)?;
        Ok(HardWired {
            actions,
            features,
            trigger,
            response,
            otherwise,
        })
    }

    fn rule(&self, x: &[u32]) -> Result<usize> {
        if let Some(j) = x.iter().find(|&&j| j as usize >= self.features) {
            return Err(Error::invalid(
                "features",
                format!("active index {j} is not below {}", self.features),
            ));
        }
        Ok(if x.contains(&self.trigger) {
            self.response
        } else {
            self.otherwise
        })
    }
}

impl ControlLearner for HardWired {
    fn actions(&self) -> usize {
        self.actions
    }

    fn features(&self) -> usize {
        self.features
    }

    fn start(&mut self) {}

    fn choose(&mut self, x: &[u32]) -> Result<usize> {
        self.rule(x)
    }

    fn greedy(&self, x: &[u32]) -> Result<usize> {
        self.rule(x)
    }

    /// Learns nothing; returns 0.
    fn learn(&mut self, _t: &Transition<'_>) -> Result<f64> {
        Ok(0.0)
    }

    fn weights(&self) -> &[f64] {
        &[]
    }

    /// A fixed rule learns nothing: its state is the rule itself.
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::checkpoint::to_bytes(self).ok()
    }

    /// Accepts the state of the same rule only.
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let saved: HardWired = crate::checkpoint::from_bytes(state)
            .map_err(|e| Error::invalid("control learner", e.to_string()))?;
        if saved == *self {
            Ok(())
        } else {
            Err(Error::invalid(
                "control learner",
                format!("the saved state is another hard-wired rule ({saved:?})"),
            ))
        }
    }
}
