//! Linear TD(lambda) for one demon, dense and plain.

use super::{
    LearnStep, PredictionLearner, Trace, TransitionSignals, check_features, dot, load_learner,
    save_learner,
};
use crate::error::Result;

/// One demon's linear TD(lambda): weights w and eligibility trace e, both dense.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TdLambda {
    /// Weights.
    pub w: Vec<f64>,
    /// Eligibility trace.
    pub e: Vec<f64>,
    /// How the trace takes in active features.
    pub trace: Trace,
}

impl TdLambda {
    /// A learner over `features` features with zero weights.
    pub fn new(features: usize, trace: Trace) -> Result<Self> {
        check_features(features)?;
        Ok(TdLambda {
            w: vec![0.0; features],
            e: vec![0.0; features],
            trace,
        })
    }

    /// Forgets the trace: call at the start of every episode.
    pub fn start(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
    }

    /// The prediction w . x.
    pub fn predict(&self, x: &[u32]) -> f64 {
        dot(&self.w, x)
    }

    /// Learns from the transition x_t -> x_{t+1}; returns the TD error delta_t.
    ///
    /// e_t = gamma_t lambda_t e_{t-1} + x_t (or replaced);
    /// delta_t = c_{t+1} + (1 - gamma_{t+1}) z + gamma_{t+1} w.x_{t+1} - w.x_t;
    /// w += alpha delta_t e_t.
    pub fn update(&mut self, x_t: &[u32], x_tp1: &[u32], s: TransitionSignals) -> f64 {
        self.update_off_policy(x_t, x_tp1, s, 1.0)
    }

    /// Off-policy TD(lambda) with per-decision importance sampling:
    /// e_t = rho_t (gamma_t lambda_t e_{t-1} + x_t), the rest as [`update`](Self::update).
    pub fn update_off_policy(
        &mut self,
        x_t: &[u32],
        x_tp1: &[u32],
        s: TransitionSignals,
        rho: f64,
    ) -> f64 {
        for e in &mut self.e {
            *e *= s.trace_decay;
        }
        for &j in x_t {
            let e = &mut self.e[j as usize];
            *e = match self.trace {
                Trace::Accumulating => *e + 1.0,
                Trace::Replacing => 1.0,
            };
        }
        if rho != 1.0 {
            self.e.iter_mut().for_each(|e| *e *= rho);
        }
        let delta = s.reward + s.gamma * dot(&self.w, x_tp1) - dot(&self.w, x_t);
        let step = s.alpha * delta;
        for (w, e) in self.w.iter_mut().zip(&self.e) {
            *w += step * e;
        }
        delta
    }
}

impl PredictionLearner for TdLambda {
    fn kind(&self) -> &'static str {
        "TD(lambda)"
    }
    fn weights(&self) -> &[f64] {
        &self.w
    }
    fn start(&mut self) {
        TdLambda::start(self);
    }
    fn learn(&mut self, step: &LearnStep<'_>) -> f64 {
        self.update_off_policy(step.x_t, step.x_tp1, step.on_policy(), step.signals.rho)
    }
    fn save(&self) -> Vec<u8> {
        save_learner(self)
    }
    fn load(&mut self, bytes: &[u8]) -> Result<()> {
        load_learner(self, bytes, self.kind(), |a, b| {
            a.trace == b.trace && a.w.len() == b.w.len() && a.e.len() == b.e.len()
        })
    }
    fn boxed_clone(&self) -> Box<dyn PredictionLearner> {
        Box::new(self.clone())
    }
}
