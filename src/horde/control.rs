//! Control demons: action values q(s, a) learned off-policy by GQ(lambda),
//! greedy in their own estimates (Greedy-GQ) or toward another target.
//!
//! A control demon runs through the [`Demon`] trait inside the horde's step
//! (its importance ratio is its own, so it keeps its own trace) and exposes
//! its action values, so that other demons' target policies can be greedy
//! with respect to it ([`TargetPolicy::Control`](crate::question::TargetPolicy::Control))
//! and an agent can act on it.

use super::custom::{Demon, Experience};
use crate::error::{Error, Result};
use crate::learn::{GqLambda, OffPolicySignals, StepSize};
use crate::question::Target;
use crate::question::{Cumulant, StateValue};

/// A GQ(lambda) control demon over the horde's features and `actions` actions.
pub struct GqDemon {
    name: String,
    cumulant: Cumulant,
    continuation: StateValue,
    lambda: StateValue,
    target: Target,
    alpha: StepSize,
    beta: StepSize,
    learner: GqLambda,
    /// q(S_t, .) after the latest update.
    q: Vec<f64>,
    pi: Vec<f64>,
    trace_decay: f64,
    value: f64,
    /// Updates seen.
    updates: u64,
    /// The update at which its TD error turned non-finite (it learns nothing since).
    frozen: Option<u64>,
}

/// The question and answer of a [`GqDemon`].
#[derive(Clone, Debug)]
pub struct ControlSpec {
    /// A name for reports.
    pub name: String,
    /// The reward it maximises (or the cumulant under its target).
    pub cumulant: Cumulant,
    /// gamma(S_{t+1}).
    pub continuation: StateValue,
    /// lambda(S_{t+1}).
    pub lambda: StateValue,
    /// The target policy in terms of its own action values.
    pub target: Target,
    /// Step size of the action values.
    pub alpha: StepSize,
    /// Step size of the secondary weights.
    pub beta: StepSize,
    /// Number of actions.
    pub actions: usize,
}

impl GqDemon {
    /// A control demon over `features` state features.
    pub fn new(spec: ControlSpec, features: usize) -> Result<Self> {
        let what = format!("control demon '{}'", spec.name);
        spec.continuation.validate(&format!("{what}: gamma"))?;
        spec.lambda.validate(&format!("{what}: lambda"))?;
        spec.alpha.validate(&what)?;
        spec.beta.validate(&format!("{what}: secondary"))?;
        spec.target.validate(spec.actions)?;
        Ok(GqDemon {
            learner: GqLambda::new(features, spec.actions)?,
            q: vec![0.0; spec.actions],
            pi: vec![0.0; spec.actions],
            name: spec.name,
            cumulant: spec.cumulant,
            continuation: spec.continuation,
            lambda: spec.lambda,
            target: spec.target,
            alpha: spec.alpha,
            beta: spec.beta,
            trace_decay: 0.0,
            value: 0.0,
            updates: 0,
            frozen: None,
        })
    }

    /// The underlying learner (weights, traces).
    pub fn learner(&self) -> &GqLambda {
        &self.learner
    }

    fn refresh(&mut self, x: &[u32]) {
        self.learner.q_values(x, &mut self.q);
        self.target.probs(&self.q, &mut self.pi);
        self.value = self.q.iter().zip(&self.pi).map(|(q, p)| q * p).sum();
    }
}

impl Demon for GqDemon {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self, x: &[u32], _observation: &[f64]) {
        self.learner.start();
        self.trace_decay = 0.0;
        self.refresh(x);
    }

    fn update(&mut self, t: &Experience<'_>) {
        // The horde refuses a step without the action when it holds a control demon.
        let Some(taken) = t.taken else { return };
        // rho_t from pi(.|S_t) under the current estimates (self.pi holds it).
        let rho = self.pi.get(taken.action).copied().unwrap_or(0.0) / taken.probability;
        let o = t.observation;
        let gamma = if t.terminal {
            0.0
        } else {
            self.continuation.eval(o)
        };
        let lambda = self.lambda.eval(o);
        let q_t = self.q.get(taken.action).copied().unwrap_or(0.0);
        self.refresh(t.x_tp1);
        let reward = self.cumulant.eval(o);
        // Containment, as in the batched groups: a non-finite TD error freezes the demon.
        let delta = reward + gamma * self.value - q_t;
        if !delta.is_finite() {
            self.frozen.get_or_insert(self.updates);
        }
        self.updates += 1;
        if self.frozen.is_some() {
            self.trace_decay = gamma * lambda;
            return;
        }
        let s = OffPolicySignals {
            rho,
            trace_decay: self.trace_decay,
            alpha: self.alpha.at(t.x_t.len()),
            beta: self.beta.at(t.x_t.len()),
            reward,
            gamma,
            lambda_next: lambda,
        };
        self.learner
            .update(t.x_t, taken.action, t.x_tp1, &self.pi, s);
        self.trace_decay = gamma * lambda;
        self.refresh(t.x_tp1);
    }

    fn prediction(&self) -> f64 {
        self.value
    }

    fn action_values(&self) -> Option<&[f64]> {
        Some(&self.q)
    }

    fn actions(&self) -> usize {
        self.q.len()
    }

    fn nonfinite_since(&self) -> Option<u64> {
        self.frozen
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        crate::checkpoint::to_bytes(&GqState {
            learner: self.learner.clone(),
            q: self.q.clone(),
            pi: self.pi.clone(),
            trace_decay: self.trace_decay,
            value: self.value,
            updates: self.updates,
            frozen: self.frozen,
        })
        .ok()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let what = || format!("control demon '{}'", self.name);
        let s: GqState = crate::checkpoint::from_bytes(state)
            .map_err(|e| Error::invalid(what(), e.to_string()))?;
        let (l, mine) = (&s.learner, &self.learner);
        let n = mine.w.len();
        let fits = l.state_features() == mine.state_features()
            && l.actions() == mine.actions()
            && l.w.len() == n
            && l.h.len() == n
            && l.e.len() == n
            && s.q.len() == self.q.len()
            && s.pi.len() == self.pi.len();
        if !fits {
            return Err(Error::invalid(
                what(),
                format!(
                    "the saved state is for {} actions over {} features, this demon has {} over {}",
                    l.actions(),
                    l.state_features(),
                    mine.actions(),
                    mine.state_features()
                ),
            ));
        }
        self.learner = s.learner;
        self.q = s.q;
        self.pi = s.pi;
        self.trace_decay = s.trace_decay;
        self.value = s.value;
        self.updates = s.updates;
        self.frozen = s.frozen;
        Ok(())
    }
}

/// What a [`GqDemon`] saves: its learner and the values it last read.
#[derive(serde::Serialize, serde::Deserialize)]
struct GqState {
    learner: GqLambda,
    q: Vec<f64>,
    pi: Vec<f64>,
    trace_decay: f64,
    value: f64,
    updates: u64,
    frozen: Option<u64>,
}

/// Checks a control demon's action exists (used when the agent reports one).
pub(crate) fn check_action(actions: usize, action: usize) -> Result<()> {
    if action < actions {
        Ok(())
    } else {
        Err(Error::invalid(
            "action taken",
            format!("{action} is not one of the {actions} actions"),
        ))
    }
}
