//! True online TD(lambda) for one demon (van Seijen, Mahmood, Pilarski, Machado & Sutton 2016), dense and plain.

use super::{
    LearnStep, PredictionLearner, TransitionSignals, check_features, dot, load_learner,
    save_learner,
};
use crate::error::Result;

/// One demon's true online TD(lambda) with a dutch trace that carries the step size.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrueOnlineTd {
    /// Weights.
    pub w: Vec<f64>,
    /// Dutch trace (step size folded in).
    pub e: Vec<f64>,
    /// w_{t-1} . x_t, kept from the previous step (0 at an episode's start).
    pub v_old: f64,
}

impl TrueOnlineTd {
    /// A learner over `features` features with zero weights.
    pub fn new(features: usize) -> Result<Self> {
        check_features(features)?;
        Ok(TrueOnlineTd {
            w: vec![0.0; features],
            e: vec![0.0; features],
            v_old: 0.0,
        })
    }

    /// The prediction w . x.
    pub fn predict(&self, x: &[u32]) -> f64 {
        dot(&self.w, x)
    }

    /// Forgets the trace and v_old: call at the start of every episode.
    pub fn start(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
        self.v_old = 0.0;
    }

    /// Learns from x_t -> x_{t+1}; returns delta_t.
    ///
    /// v = w.x_t, v' = w.x_{t+1}, delta = r + gamma' v' - v;
    /// e = gl e + alpha x - alpha gl (e.x) x  with gl = gamma_t lambda_t;
    /// w += (delta + v - v_old) e - alpha (v - v_old) x;  v_old = v'.
    pub fn update(&mut self, x_t: &[u32], x_tp1: &[u32], s: TransitionSignals) -> f64 {
        let v = dot(&self.w, x_t);
        let v_next = dot(&self.w, x_tp1);
        let delta = s.reward + s.gamma * v_next - v;
        let e_dot_x = dot(&self.e, x_t);
        for e in &mut self.e {
            *e *= s.trace_decay;
        }
        let add = s.alpha * (1.0 - s.trace_decay * e_dot_x);
        for &j in x_t {
            self.e[j as usize] += add;
        }
        let a = delta + v - self.v_old;
        for (w, e) in self.w.iter_mut().zip(&self.e) {
            *w += a * e;
        }
        let b = s.alpha * (v - self.v_old);
        for &j in x_t {
            self.w[j as usize] -= b;
        }
        self.v_old = v_next;
        delta
    }
}

impl PredictionLearner for TrueOnlineTd {
    fn kind(&self) -> &'static str {
        "true online TD(lambda)"
    }
    fn weights(&self) -> &[f64] {
        &self.w
    }
    fn start(&mut self) {
        TrueOnlineTd::start(self);
    }
    fn learn(&mut self, step: &LearnStep<'_>) -> f64 {
        self.update(step.x_t, step.x_tp1, step.on_policy())
    }
    fn save(&self) -> Vec<u8> {
        save_learner(self)
    }
    fn load(&mut self, bytes: &[u8]) -> Result<()> {
        load_learner(self, bytes, self.kind(), |a, b| {
            a.w.len() == b.w.len() && a.e.len() == b.e.len()
        })
    }
    fn boxed_clone(&self) -> Box<dyn PredictionLearner> {
        Box::new(self.clone())
    }
}
