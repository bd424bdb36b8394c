//! Autostep: tuning-free per-weight step sizes (Mahmood, Sutton, Degris &
//! Pilarski 2012, "Tuning-free step-size adaptation", ICASSP), for supervised
//! linear regression and for TD(lambda).
//!
//! Autostep is IDBD (Sutton 1992) with two normalisations. Its algorithm
//! (Table 1 of the paper), for one example (x, y*) with prediction
//! y = w . x and error delta = y* - y:
//!
//! ```text
//! for each i:
//!     v_i     <- max(|delta x_i h_i|, v_i + (1/tau) alpha_i x_i^2 (|delta x_i h_i| - v_i))
//!     if v_i != 0: alpha_i <- alpha_i exp(mu delta x_i h_i / v_i)
//! M <- max(sum_i alpha_i x_i^2, 1)
//! for each i:
//!     alpha_i <- alpha_i / M
//!     w_i     <- w_i + alpha_i delta x_i
//!     h_i     <- h_i (1 - alpha_i x_i^2) + alpha_i delta x_i
//! ```
//!
//! with h = v = 0 initially. v_i normalises the meta-gradient
//! delta x_i h_i so that log alpha_i moves by at most mu per step, whatever
//! the scale of x_i and delta; M keeps the effective step size
//! sum_i alpha_i x_i^2 at most 1, so a step never overshoots the example's
//! target. The paper recommends mu = 10^-2 and tau = 10^4 for all problems
//! ([`DEFAULT_MU`], [`DEFAULT_TAU`]); the initial step size matters little
//! because M cuts a too-large one down on the first example, and here
//! defaults to 1/n for n weights.
//!
//! [`AutostepTd`] carries this to TD(lambda) as the semi-gradient version of
//! the Autostep-normalised TIDBD of Kearney, Veeriah, Travnik, Pilarski &
//! Sutton (2019, "Learning feature relevance through step size adaptation in
//! temporal-difference learning", arXiv:1903.03252; their AutoTIDBD uses the
//! same normalisations with the ordinary gradient gamma x_{t+1} - x_t): the
//! trace e takes x's place where x multiplies delta in the weight update, and
//! the products x_i e_i take the place of x_i^2.

use super::gtd::FeatureVector;
use super::{check_features, dot};
use crate::error::{Error, Result, check_positive};

/// The paper's meta step size mu.
pub const DEFAULT_MU: f64 = 0.01;
/// The paper's normaliser time constant tau.
pub const DEFAULT_TAU: f64 = 1e4;

/// Autostep's parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AutostepParams {
    /// The meta step size mu: log alpha_i moves by at most mu per step (0 freezes the step sizes).
    pub mu: f64,
    /// The time constant tau of the normalisers v_i.
    pub tau: f64,
    /// The initial step size alpha_i of every weight.
    pub alpha_0: f64,
}

impl AutostepParams {
    /// The paper's mu = 0.01 and tau = 10^4, with alpha_0 = 1/n for `features` = n weights.
    pub fn defaults(features: usize) -> Self {
        AutostepParams {
            mu: DEFAULT_MU,
            tau: DEFAULT_TAU,
            alpha_0: 1.0 / features.max(1) as f64,
        }
    }

    /// Checks mu >= 0 and tau, alpha_0 > 0, all finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.mu.is_finite() && self.mu >= 0.0) {
            return Err(Error::invalid(
                "autostep: mu",
                format!("{} is not a non-negative finite number", self.mu),
            ));
        }
        check_positive("autostep: tau", self.tau)?;
        check_positive("autostep: initial step size", self.alpha_0)
    }
}

/// Per-weight step sizes alpha_i with their IDBD traces h_i and normalisers v_i.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct StepSizes {
    alpha: Vec<f64>,
    h: Vec<f64>,
    v: Vec<f64>,
    params: AutostepParams,
}

impl StepSizes {
    fn new(features: usize, params: AutostepParams) -> Result<Self> {
        check_features(features)?;
        params.validate()?;
        Ok(StepSizes {
            alpha: vec![params.alpha_0; features],
            h: vec![0.0; features],
            v: vec![0.0; features],
            params,
        })
    }

    /// One Autostep step: adapts alpha from the features x and the error
    /// delta, then moves w by alpha_i delta z_i, where z is the vector the
    /// error is credited to (x itself for regression, the trace for TD).
    ///
    /// g_i = delta x_i h_i;
    /// v_i = max(|g_i|, v_i + (1/tau) alpha_i x_i z_i (|g_i| - v_i));
    /// alpha_i *= exp(mu g_i / v_i) if v_i != 0;
    /// M = max(sum_i alpha_i x_i z_i, 1); alpha /= M;
    /// w_i += alpha_i delta z_i; h_i = h_i [1 - alpha_i x_i z_i]^+ + alpha_i delta z_i.
    ///
    /// Entries with x_i = 0 keep their v_i and alpha_i (bar the division by
    /// M) and their h_i decays by nothing, as in the dense algorithm.
    fn step<X: FeatureVector + ?Sized>(&mut self, w: &mut [f64], x: &X, z: &[f64], delta: f64) {
        let AutostepParams { mu, tau, .. } = self.params;
        let (alpha, h, v) = (&mut self.alpha, &mut self.h, &mut self.v);
        let mut effective = 0.0;
        x.for_each_nonzero(|i, x_i| {
            let g = delta * x_i * h[i];
            let xz = x_i * z[i];
            v[i] = g.abs().max(v[i] + alpha[i] * xz * (g.abs() - v[i]) / tau);
            if v[i] != 0.0 {
                alpha[i] *= (mu * g / v[i]).exp();
            }
            effective += alpha[i] * xz;
        });
        let m = effective.max(1.0);
        if m > 1.0 {
            for a in alpha.iter_mut() {
                *a /= m;
            }
        }
        x.for_each_nonzero(|i, x_i| {
            h[i] *= (1.0 - alpha[i] * x_i * z[i]).max(0.0);
        });
        for (((w, h), &a), &z) in w.iter_mut().zip(h.iter_mut()).zip(alpha.iter()).zip(z) {
            let step = a * delta * z;
            *w += step;
            *h += step;
        }
    }
}

/// Linear regression (LMS) with Autostep step sizes: the paper's setting,
/// dense real features.
#[derive(Clone, Debug, PartialEq)]
pub struct AutostepLms {
    /// Weights: the prediction is w . x.
    pub w: Vec<f64>,
    steps: StepSizes,
}

impl AutostepLms {
    /// A learner over `features` features with zero weights and the default parameters.
    pub fn new(features: usize) -> Result<Self> {
        Self::with_params(features, AutostepParams::defaults(features))
    }

    /// A learner over `features` features with zero weights and the given parameters.
    pub fn with_params(features: usize, params: AutostepParams) -> Result<Self> {
        Ok(AutostepLms {
            w: vec![0.0; features],
            steps: StepSizes::new(features, params)?,
        })
    }

    /// The per-weight step sizes alpha_i.
    pub fn alpha(&self) -> &[f64] {
        &self.steps.alpha
    }

    /// The parameters.
    pub fn params(&self) -> AutostepParams {
        self.steps.params
    }

    /// The prediction w . x.
    pub fn predict(&self, x: &[f64]) -> f64 {
        x.dot(&self.w)
    }

    /// Learns from the example (x, y); returns the error delta = y - w . x
    /// before the step.
    ///
    /// Panics if `x` does not hold one value per weight.
    pub fn update(&mut self, x: &[f64], y: f64) -> f64 {
        assert_eq!(x.len(), self.w.len(), "one feature value per weight");
        let delta = y - x.dot(&self.w);
        self.steps.step(&mut self.w, x, x, delta);
        delta
    }
}

/// TD(lambda) with accumulating traces and Autostep step sizes, binary
/// features (semi-gradient Autostep-TD, see the module documentation).
///
/// e_t = gamma_t lambda_t e_{t-1} + x_t;
/// delta_t = r + gamma_{t+1} w . x_{t+1} - w . x_t;
/// then the Autostep step with g_i = delta_t x_i h_i, x_i e_i in place of
/// x_i^2 (so M = max(sum_i alpha_i x_i e_i, 1)), and
/// w_i += alpha_i delta_t e_i, h_i = h_i [1 - alpha_i x_i e_i]^+ + alpha_i delta_t e_i.
///
/// With gamma = 0 and lambda = 0 it is [`AutostepLms`] on the 0/1 feature
/// vector with target r.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AutostepTd {
    /// Weights: the prediction is w . x.
    pub w: Vec<f64>,
    /// Eligibility trace.
    pub e: Vec<f64>,
    steps: StepSizes,
}

impl AutostepTd {
    /// A learner over `features` features with zero weights and the default parameters.
    pub fn new(features: usize) -> Result<Self> {
        Self::with_params(features, AutostepParams::defaults(features))
    }

    /// A learner over `features` features with zero weights and the given parameters.
    pub fn with_params(features: usize, params: AutostepParams) -> Result<Self> {
        Ok(AutostepTd {
            w: vec![0.0; features],
            e: vec![0.0; features],
            steps: StepSizes::new(features, params)?,
        })
    }

    /// The per-weight step sizes alpha_i.
    pub fn alpha(&self) -> &[f64] {
        &self.steps.alpha
    }

    /// The parameters.
    pub fn params(&self) -> AutostepParams {
        self.steps.params
    }

    /// Whether `other` has this learner's feature count and parameters, so
    /// that its state can stand in for this one's (a checkpoint's check).
    pub fn same_shape(&self, other: &AutostepTd) -> bool {
        let n = self.w.len();
        let s = &other.steps;
        other.w.len() == n
            && other.e.len() == n
            && s.alpha.len() == n
            && s.h.len() == n
            && s.v.len() == n
            && s.params == self.steps.params
    }

    /// Forgets the trace (the step sizes and their traces stay): call at the
    /// start of every episode.
    pub fn start(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
    }

    /// The prediction w . x.
    pub fn predict(&self, x: &[u32]) -> f64 {
        dot(&self.w, x)
    }

    /// Learns from x_t -> x_{t+1}; returns delta_t.
    ///
    /// `trace_decay` is gamma_t lambda_t, `reward` is
    /// c_{t+1} + (1 - gamma_{t+1}) z_{t+1} and `gamma` is gamma_{t+1}, as in
    /// [`super::TransitionSignals`] (which also carries a step size, not
    /// needed here).
    pub fn update(
        &mut self,
        x_t: &[u32],
        x_tp1: &[u32],
        trace_decay: f64,
        reward: f64,
        gamma: f64,
    ) -> f64 {
        for e in &mut self.e {
            *e *= trace_decay;
        }
        x_t.add_to(1.0, &mut self.e);
        let delta = reward + gamma * dot(&self.w, x_tp1) - dot(&self.w, x_t);
        self.steps.step(&mut self.w, x_t, &self.e, delta);
        delta
    }
}

impl super::PredictionLearner for AutostepTd {
    fn kind(&self) -> &'static str {
        "Autostep TD(lambda)"
    }
    fn weights(&self) -> &[f64] {
        &self.w
    }
    fn start(&mut self) {
        AutostepTd::start(self);
    }
    fn learn(&mut self, step: &super::LearnStep<'_>) -> f64 {
        let s = step.signals;
        self.update(step.x_t, step.x_tp1, s.trace_decay, s.reward, s.gamma)
    }
    fn save(&self) -> Vec<u8> {
        super::save_learner(self)
    }
    fn load(&mut self, bytes: &[u8]) -> Result<()> {
        super::load_learner(self, bytes, self.kind(), |a, b| a.same_shape(b))
    }
    fn boxed_clone(&self) -> Box<dyn super::PredictionLearner> {
        Box::new(self.clone())
    }
}
