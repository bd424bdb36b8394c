//! RUPEE, the recent unsigned projected error (White 2015, Section 6.2): a
//! per-demon measure of how far the demon still is from its TD fixed point,
//! for the demons a user asks to monitor.
//!
//! RUPEE_t = sqrt(|h_t . ē_t|), where h tracks the projection of the
//! expected TD update (the secondary weights of GTD, learned on the side) and
//! ē is a recency-weighted average of delta_t e_t:
//!
//! h += alpha_h (delta e - (h . x) x);
//! tau = (1 - beta0) tau + beta0;  ē += (beta0 / tau) (delta e - ē).
//!
//! The monitor keeps its own dense copy of the demon's trace (accumulating,
//! importance-weighted as the demon's), reads the demon's TD error after each
//! step, and costs O(n) per monitored demon per step: it is for a handful of
//! demons, not the whole horde.

use serde::{Deserialize, Serialize};

use crate::error::{Result, check_positive, check_unit};

/// RUPEE's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RupeeParams {
    /// Step size of h, as a multiple of the demon's own step size at the step.
    pub alpha_scale: f64,
    /// Rate beta0 of the average of delta e.
    pub beta0: f64,
}

impl Default for RupeeParams {
    fn default() -> Self {
        RupeeParams {
            alpha_scale: 1.0,
            beta0: 0.01,
        }
    }
}

impl RupeeParams {
    /// Checks alpha_scale > 0 and beta0 in (0, 1].
    pub fn validate(&self) -> Result<()> {
        check_positive("rupee: alpha_scale", self.alpha_scale)?;
        check_positive("rupee: beta0", self.beta0)?;
        check_unit("rupee: beta0", self.beta0)
    }
}

/// One monitored demon's RUPEE state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Rupee {
    pub demon: usize,
    pub group: usize,
    params: RupeeParams,
    e: Vec<f64>,
    h: Vec<f64>,
    e_bar: Vec<f64>,
    tau: f64,
    /// gamma_t lambda_t for the next trace decay.
    decay: f64,
}

impl Rupee {
    pub fn new(demon: usize, group: usize, features: usize, params: RupeeParams) -> Self {
        Rupee {
            demon,
            group,
            params,
            e: vec![0.0; features],
            h: vec![0.0; features],
            e_bar: vec![0.0; features],
            tau: 0.0,
            decay: 0.0,
        }
    }

    /// Length of the monitored feature vector.
    pub fn features(&self) -> usize {
        self.e.len()
    }

    /// Whether `saved` is a state of this monitor: same demon, group,
    /// parameters and feature count in every vector.
    pub fn fits(&self, saved: &Rupee) -> bool {
        let n = self.features();
        saved.demon == self.demon
            && saved.group == self.group
            && saved.params == self.params
            && saved.e.len() == n
            && saved.h.len() == n
            && saved.e_bar.len() == n
    }

    /// Forgets everything: the monitor of a demon that starts afresh.
    pub fn reset(&mut self) {
        *self = Rupee::new(self.demon, self.group, self.features(), self.params);
    }

    /// Forgets the trace at an episode's start.
    pub fn start(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
        self.decay = 0.0;
    }

    /// One step: x_t, the demon's delta_t and step size alpha_t, rho_t, and gamma, lambda at S_{t+1}.
    #[allow(clippy::too_many_arguments)]
    pub fn update(&mut self, x: &[u32], delta: f64, alpha: f64, rho: f64, gamma: f64, lambda: f64) {
        let decay = rho * self.decay;
        for e in &mut self.e {
            *e *= decay;
        }
        for &j in x {
            self.e[j as usize] += rho;
        }
        let h_dot_x: f64 = x.iter().map(|&j| self.h[j as usize]).sum();
        let alpha_h = self.params.alpha_scale * alpha;
        for (h, e) in self.h.iter_mut().zip(&self.e) {
            *h += alpha_h * delta * e;
        }
        for &j in x {
            self.h[j as usize] -= alpha_h * h_dot_x;
        }
        let b0 = self.params.beta0;
        self.tau = (1.0 - b0) * self.tau + b0;
        let beta = b0 / self.tau;
        for (m, e) in self.e_bar.iter_mut().zip(&self.e) {
            *m += beta * (delta * e - *m);
        }
        self.decay = gamma * lambda;
    }

    /// sqrt(|h . ē|).
    pub fn value(&self) -> f64 {
        self.h
            .iter()
            .zip(&self.e_bar)
            .map(|(h, m)| h * m)
            .sum::<f64>()
            .abs()
            .sqrt()
    }
}
