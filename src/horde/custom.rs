//! User-written demons: anything that learns from the shared stream through a trait.
//!
//! A [`Demon`] sees exactly what the batched groups see (the previous and the
//! new feature vectors, the new observation, whether the step ended an
//! episode) and runs inside the same parallel step. [`PlainDemon`] is the
//! per-demon reference implementation of a [`DemonSpec`] written this way:
//! its own dense weights and trace, equations line by line.

use serde::{Deserialize, Serialize};

use super::DemonSpec;
use crate::error::{Error, Result};
use crate::learn::{LearnStep, OffPolicySignals, PredictionLearner};
use crate::question::ActionTaken;

/// One step of experience, as every demon of a horde sees it.
#[derive(Clone, Copy, Debug)]
pub struct Experience<'a> {
    /// Active features x_t of S_t.
    pub x_t: &'a [u32],
    /// Active features x_{t+1} of S_{t+1}.
    pub x_tp1: &'a [u32],
    /// The observation S_t.
    pub observation_t: &'a [f64],
    /// The observation S_{t+1}.
    pub observation: &'a [f64],
    /// Whether the episode ended at S_{t+1}.
    pub terminal: bool,
    /// The action taken at S_t and its behaviour probability, if the agent reported it.
    pub taken: Option<ActionTaken>,
}

/// A demon written by the user. It must be deterministic for the horde's results to be.
pub trait Demon: Send {
    /// A name for reports.
    fn name(&self) -> &str;

    /// Begins an episode at features `x` of `observation`.
    fn start(&mut self, x: &[u32], observation: &[f64]);

    /// Learns from one transition.
    fn update(&mut self, t: &Experience<'_>);

    /// The prediction for the latest features, after the latest update.
    fn prediction(&self) -> f64;

    /// Action values q(S, .) for the latest features, for control demons.
    fn action_values(&self) -> Option<&[f64]> {
        None
    }

    /// Number of actions a control demon chooses among (0 for prediction demons).
    fn actions(&self) -> usize {
        0
    }

    /// The update (counted from 0) at which the demon froze because its TD
    /// error turned NaN or infinite, if it did; [`Horde::nonfinite`](super::Horde::nonfinite) lists it.
    fn nonfinite_since(&self) -> Option<u64> {
        None
    }

    /// Everything the demon has learned (weights, traces, step-size state),
    /// as bytes for a checkpoint; [`checkpoint::to_bytes`](crate::checkpoint::to_bytes)
    /// encodes any serde value.
    ///
    /// The default, `None`, says the demon cannot be saved: a horde holding it
    /// refuses to save, with an error naming it, and writes nothing.
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }

    /// Takes over a state [`save_state`](Self::save_state) returned. A state
    /// this demon cannot take (another kind of demon, another shape, damaged
    /// bytes) must be refused with an error, leaving the demon as it was; the
    /// horde then puts back every demon it had already loaded.
    ///
    /// The default refuses every state.
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let _ = state;
        Err(Error::invalid(
            format!("demon '{}'", self.name()),
            "cannot load a saved state (it does not implement Demon::load_state)",
        ))
    }
}

/// A [`DemonSpec`] learned with its own dense f64 weights and trace: the
/// reference, over any learner's [`PredictionLearner`].
#[derive(Debug)]
pub struct PlainDemon {
    spec: DemonSpec,
    learner: Box<dyn PredictionLearner>,
    /// gamma_t lambda_t at the current state.
    trace_decay: f64,
    /// alpha_t at the current state.
    alpha: f64,
    prediction: f64,
    /// Updates seen.
    updates: u64,
    /// The update at which the TD error or the prediction turned non-finite.
    frozen: Option<u64>,
}

impl PlainDemon {
    /// A demon over `features` features with zero weights; `max_active` sets
    /// Autostep's initial step size for a per-active step size.
    pub fn new(spec: DemonSpec, features: usize) -> Result<Self> {
        Self::with_active(spec, features, 1)
    }

    /// [`PlainDemon::new`] for feature vectors with up to `max_active` active features.
    pub fn with_active(spec: DemonSpec, features: usize, max_active: usize) -> Result<Self> {
        if spec.question.policy.control_demon().is_some() {
            return Err(crate::Error::invalid(
                format!("demon '{}': target policy", spec.name),
                "a plain demon cannot follow a control demon; add it to a horde as a batched demon",
            ));
        }
        let learner = spec
            .answer
            .learner
            .per_demon(&spec.answer, features, max_active)?;
        Ok(PlainDemon {
            spec,
            learner,
            trace_decay: 0.0,
            alpha: 0.0,
            prediction: 0.0,
            updates: 0,
            frozen: None,
        })
    }

    /// The demon's specification.
    pub fn spec(&self) -> &DemonSpec {
        &self.spec
    }

    /// The demon's weights.
    pub fn weights(&self) -> &[f64] {
        self.learner.weights()
    }

    fn predict(&self, x: &[u32]) -> f64 {
        self.learner.predict(x)
    }
}

impl Clone for PlainDemon {
    fn clone(&self) -> Self {
        PlainDemon {
            spec: self.spec.clone(),
            learner: self.learner.boxed_clone(),
            trace_decay: self.trace_decay,
            alpha: self.alpha,
            prediction: self.prediction,
            updates: self.updates,
            frozen: self.frozen,
        }
    }
}

impl Demon for PlainDemon {
    fn name(&self) -> &str {
        &self.spec.name
    }

    fn start(&mut self, x: &[u32], _observation: &[f64]) {
        self.learner.start();
        self.trace_decay = 0.0;
        self.alpha = self.spec.answer.step_size.at(x.len());
        self.prediction = self.predict(x);
    }

    fn update(&mut self, t: &Experience<'_>) {
        let (x_t, x_tp1, o) = (t.x_t, t.x_tp1, t.observation);
        let q = &self.spec.question;
        let gamma = if t.terminal {
            0.0
        } else {
            q.continuation.eval(o)
        };
        let reward = q.cumulant.eval(o) + (1.0 - gamma) * q.terminal.eval(o);
        // The horde checked the ratio before any demon learned.
        let rho = q
            .policy
            .ratio(t.observation_t, t.taken, None)
            .unwrap_or(f64::NAN);
        let lambda = self.spec.answer.lambda.eval(o);
        // Containment, as in the batched groups: a demon whose TD error is not
        // finite learns nothing from then on, so its weights keep their values.
        // `self.prediction` is v(x_t) under the current weights.
        let delta = reward + gamma * self.predict(x_tp1) - self.prediction;
        if !delta.is_finite() {
            self.frozen.get_or_insert(self.updates);
        }
        let step = self.updates;
        self.updates += 1;
        let trace_decay = std::mem::replace(&mut self.trace_decay, gamma * lambda);
        if self.frozen.is_some() {
            self.alpha = self.spec.answer.step_size.at(x_tp1.len());
            self.prediction = self.predict(x_tp1);
            return;
        }
        self.learner.learn(&LearnStep {
            x_t,
            x_tp1,
            signals: OffPolicySignals {
                rho,
                trace_decay,
                alpha: self.alpha,
                beta: self.spec.answer.secondary_step_size.at(x_t.len()),
                reward,
                gamma,
                lambda_next: lambda,
            },
        });
        self.alpha = self.spec.answer.step_size.at(x_tp1.len());
        self.prediction = self.predict(x_tp1);
        if !self.prediction.is_finite() {
            // An f64 weight overflowed although delta was finite: flagged, never silent.
            self.frozen.get_or_insert(step);
        }
    }

    fn prediction(&self) -> f64 {
        self.prediction
    }

    fn nonfinite_since(&self) -> Option<u64> {
        self.frozen
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        crate::checkpoint::to_bytes(&PlainState {
            kind: self.learner.kind().to_string(),
            learner: self.learner.save(),
            trace_decay: self.trace_decay,
            alpha: self.alpha,
            prediction: self.prediction,
            updates: self.updates,
            frozen: self.frozen,
        })
        .ok()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let what = || format!("demon '{}'", self.spec.name);
        let s: PlainState = crate::checkpoint::from_bytes(state)
            .map_err(|e| Error::invalid(what(), e.to_string()))?;
        if s.kind != self.learner.kind() {
            return Err(Error::invalid(
                what(),
                format!(
                    "the saved state is a {} demon's, this demon learns by {}",
                    s.kind,
                    self.learner.kind()
                ),
            ));
        }
        self.learner
            .load(&s.learner)
            .map_err(|e| Error::invalid(what(), e.to_string()))?;
        self.trace_decay = s.trace_decay;
        self.alpha = s.alpha;
        self.prediction = s.prediction;
        self.updates = s.updates;
        self.frozen = s.frozen;
        Ok(())
    }
}

/// What a [`PlainDemon`] saves.
#[derive(Serialize, Deserialize)]
struct PlainState {
    /// The learner's [`PredictionLearner::kind`].
    kind: String,
    /// What it saved.
    learner: Vec<u8>,
    trace_decay: f64,
    alpha: f64,
    prediction: f64,
    updates: u64,
    frozen: Option<u64>,
}
