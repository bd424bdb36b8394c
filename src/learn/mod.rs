//! How a demon answers its question: the learners, their traces and step sizes.
//!
//! Each learner family has a plain per-demon implementation here (dense f64
//! weights and traces, the equations of the papers line by line), behind one
//! trait, [`PredictionLearner`]. They are the reference the horde's batched
//! fast path is tested against, and they are fine for a handful of demons.
//! The batched update lives in `horde`; a learner it has no batched kernel
//! for runs per demon inside the same step.
//!
//! Adding a learner: its own file here with a struct implementing
//! [`PredictionLearner`], a variant of [`Learner`], and its arm in
//! [`Learner::per_demon`], the one registration.
//!
//! Notation (White 2015): at step t the demon has features x_t, receives
//! cumulant c_{t+1} and continuation gamma_{t+1} = gamma(S_{t+1}) with the next
//! features x_{t+1}, and decays its trace by gamma_t * lambda_t, both taken at S_t.

mod autostep;
mod gq;
mod gtd;
mod td;
mod true_online;

pub use autostep::{AutostepLms, AutostepParams, AutostepTd};
pub use gq::{GqLambda, state_action_features, state_action_index};
pub use gtd::{GtdLambda, OffPolicyTd, Tdc};
pub use td::TdLambda;
pub use true_online::TrueOnlineTd;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_positive};
use crate::question::StateValue;

/// How an eligibility trace takes in the active features.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trace {
    /// e <- gamma lambda e + x.
    Accumulating,
    /// e <- gamma lambda e, then e_j = 1 for every active j.
    Replacing,
}

/// The learning rule of a demon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Learner {
    /// Linear TD(lambda) (Sutton 1988) with the given trace.
    Td(Trace),
    /// True online TD(lambda) with dutch traces (van Seijen et al. 2016).
    TrueOnline,
    /// TD(lambda) with accumulating traces and one step size per weight adapted
    /// by Autostep (Mahmood et al. 2012), starting from the answer's step size.
    /// Each such demon keeps its own state: they run unbatched.
    Autostep,
    /// GTD(lambda) (Maei & Sutton 2010), the off-policy learner of Horde, with
    /// secondary weights learned at [`Answer::secondary_step_size`].
    Gtd,
}

impl Learner {
    /// Whether the horde's batched groups run this learner (the others run
    /// per demon, through [`Learner::per_demon`], in the same parallel step).
    pub fn batched(self) -> bool {
        matches!(self, Learner::Td(_) | Learner::TrueOnline | Learner::Gtd)
    }

    /// Whether the learner learns off-policy (TD(lambda) by importance
    /// sampling, GTD(lambda)); the others take on-policy questions only.
    pub fn off_policy(self) -> bool {
        matches!(self, Learner::Td(_) | Learner::Gtd)
    }

    /// The per-demon implementation of this learner for `answer` over
    /// `features` features, whose feature vectors have up to `max_active`
    /// active features: the one place a learner is registered.
    pub fn per_demon(
        self,
        answer: &Answer,
        features: usize,
        max_active: usize,
    ) -> Result<Box<dyn PredictionLearner>> {
        Ok(match self {
            Learner::Td(trace) => Box::new(TdLambda::new(features, trace)?),
            Learner::TrueOnline => Box::new(TrueOnlineTd::new(features)?),
            Learner::Gtd => Box::new(GtdLambda::new(features)?),
            Learner::Autostep => {
                let alpha_0 = match answer.step_size {
                    StepSize::Fixed(a) => a,
                    StepSize::PerActive(a) => a / max_active.max(1) as f64,
                };
                let params = AutostepParams {
                    alpha_0,
                    ..AutostepParams::defaults(features)
                };
                Box::new(AutostepTd::with_params(features, params)?)
            }
        })
    }
}

/// One transition as a per-demon learner takes it: both feature vectors and
/// every signal a learner may use (an on-policy learner reads no `beta` or
/// `lambda_next`, and TD reads `rho` as per-decision importance sampling).
#[derive(Clone, Copy, Debug)]
pub struct LearnStep<'a> {
    /// Active features x_t.
    pub x_t: &'a [u32],
    /// Active features x_{t+1}.
    pub x_tp1: &'a [u32],
    /// The signals of the transition.
    pub signals: OffPolicySignals,
}

impl LearnStep<'_> {
    /// The on-policy part of the signals.
    pub fn on_policy(&self) -> TransitionSignals {
        let s = self.signals;
        TransitionSignals {
            trace_decay: s.trace_decay,
            alpha: s.alpha,
            reward: s.reward,
            gamma: s.gamma,
        }
    }
}

/// A per-demon prediction learner with dense weights of its own: what a
/// [`PlainDemon`](crate::horde::PlainDemon) runs.
pub trait PredictionLearner: Send + Sync + std::fmt::Debug {
    /// The learner's name, for messages ("TD(lambda)").
    fn kind(&self) -> &'static str;
    /// The weights: the prediction is w . x.
    fn weights(&self) -> &[f64];
    /// The prediction w . x for active features `x`.
    fn predict(&self, x: &[u32]) -> f64 {
        dot(self.weights(), x)
    }
    /// Forgets what belongs to an episode (traces): called at every episode's start.
    fn start(&mut self);
    /// Learns from one transition; returns its TD error.
    fn learn(&mut self, step: &LearnStep<'_>) -> f64;
    /// Everything learned, as bytes for a checkpoint.
    fn save(&self) -> Vec<u8>;
    /// Takes over what [`save`](Self::save) wrote, refusing a state of another
    /// shape (feature count, trace, parameters) and leaving itself as it was.
    fn load(&mut self, bytes: &[u8]) -> Result<()>;
    /// A copy.
    fn boxed_clone(&self) -> Box<dyn PredictionLearner>;
}

/// [`PredictionLearner::save`] for a serde learner.
pub(crate) fn save_learner<T: Serialize>(learner: &T) -> Vec<u8> {
    crate::checkpoint::to_bytes(learner).expect("a learner encodes")
}

/// [`PredictionLearner::load`] for a serde learner: decodes `bytes` and keeps
/// them only if `same_shape` holds for the decoded state.
pub(crate) fn load_learner<T: serde::de::DeserializeOwned>(
    into: &mut T,
    bytes: &[u8],
    kind: &str,
    same_shape: impl FnOnce(&T, &T) -> bool,
) -> Result<()> {
    let saved: T = crate::checkpoint::from_bytes(bytes)?;
    if !same_shape(into, &saved) {
        return Err(Error::invalid(
            kind,
            "the saved state has another feature count, trace or parameters than this demon's",
        ));
    }
    *into = saved;
    Ok(())
}

/// The step size alpha of a demon.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepSize {
    /// The same alpha every step.
    Fixed(f64),
    /// alpha / |x_t|, where |x_t| is the number of active features at step t (a normalised step).
    PerActive(f64),
}

impl StepSize {
    /// The step size for a step whose feature vector has `active` active entries.
    #[inline]
    pub fn at(self, active: usize) -> f64 {
        match self {
            StepSize::Fixed(a) => a,
            StepSize::PerActive(a) => a / active.max(1) as f64,
        }
    }

    /// Checks alpha is positive and finite.
    pub fn validate(self, what: &str) -> Result<()> {
        let (StepSize::Fixed(a) | StepSize::PerActive(a)) = self;
        check_positive(format!("{what}: step size"), a)
    }
}

/// A demon's answer: its learning rule, trace decay lambda and step size.
#[derive(Clone, Debug)]
pub struct Answer {
    /// The learning rule.
    pub learner: Learner,
    /// lambda(S_t), the trace decay.
    pub lambda: StateValue,
    /// The step size.
    pub step_size: StepSize,
    /// The step size beta of GTD(lambda)'s secondary weights (unused by other learners).
    pub secondary_step_size: StepSize,
}

impl Answer {
    /// TD(lambda) with accumulating traces.
    pub fn td(lambda: impl Into<StateValue>, step_size: StepSize) -> Self {
        Answer {
            learner: Learner::Td(Trace::Accumulating),
            lambda: lambda.into(),
            step_size,
            secondary_step_size: step_size,
        }
    }

    /// GTD(lambda) with step sizes alpha (`step_size`) and beta (`secondary`).
    pub fn gtd(lambda: impl Into<StateValue>, step_size: StepSize, secondary: StepSize) -> Self {
        Answer {
            learner: Learner::Gtd,
            lambda: lambda.into(),
            step_size,
            secondary_step_size: secondary,
        }
    }

    /// The same answer with another learner.
    pub fn with_learner(mut self, learner: Learner) -> Self {
        self.learner = learner;
        self
    }

    /// Checks lambda and the step size.
    pub fn validate(&self, what: &str) -> Result<()> {
        self.lambda.validate(&format!("{what}: lambda"))?;
        self.step_size.validate(what)?;
        if self.learner == Learner::Gtd {
            self.secondary_step_size
                .validate(&format!("{what}: secondary"))?;
        }
        Ok(())
    }
}

/// What a per-demon learner needs for one transition beyond the two feature vectors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TransitionSignals {
    /// gamma_t * lambda_t: the trace decay at S_t (0 at the start of an episode).
    pub trace_decay: f64,
    /// The step size alpha_t.
    pub alpha: f64,
    /// c_{t+1} + (1 - gamma_{t+1}) z_{t+1}: the cumulant plus the terminal value's share.
    pub reward: f64,
    /// gamma_{t+1}.
    pub gamma: f64,
}

/// Dot product of dense weights with a sparse binary vector.
#[inline]
pub(crate) fn dot(w: &[f64], x: &[u32]) -> f64 {
    x.iter().map(|&j| w[j as usize]).sum()
}

/// Checks a per-demon learner's feature count.
pub(crate) fn check_features(features: usize) -> Result<()> {
    if features == 0 {
        Err(Error::invalid(
            "features",
            "a learner needs at least one feature",
        ))
    } else {
        Ok(())
    }
}

/// What an off-policy learner (GTD(lambda), TDC, GQ(lambda), off-policy TD) needs
/// for one transition beyond the feature vectors.
///
/// Indices as in [`TransitionSignals`]: `rho` and `trace_decay` belong to S_t
/// (and the action A_t taken there), `gamma` and `lambda_next` to S_{t+1}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffPolicySignals {
    /// rho_t = pi(A_t|S_t) / mu(A_t|S_t): the importance-sampling ratio of the action taken.
    pub rho: f64,
    /// gamma_t * lambda_t: the trace decay at S_t (0 at the start of an episode).
    pub trace_decay: f64,
    /// The step size alpha of the main weights w.
    pub alpha: f64,
    /// The step size beta of the secondary weights h.
    pub beta: f64,
    /// c_{t+1} + (1 - gamma_{t+1}) z_{t+1}: the cumulant plus the terminal value's share.
    pub reward: f64,
    /// gamma_{t+1}.
    pub gamma: f64,
    /// lambda_{t+1}, the trace decay parameter at S_{t+1} (it weights the gradient correction).
    pub lambda_next: f64,
}
