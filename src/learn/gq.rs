//! GQ(lambda) for one demon: off-policy action values with gradient
//! correction (Maei & Sutton 2010), and Greedy-GQ for control (Maei,
//! Szepesvari, Bhatnagar & Sutton 2010), dense and plain.
//!
//! Action values are q(s, a) = w . phi(s, a), where phi(s, a) places the
//! state's n binary features in action a's block of weights: active index
//! a * n + j for every active state feature j ([`state_action_index`]).

use serde::{Deserialize, Serialize};

use super::gtd::{FeatureVector, gradient_correction};
use super::{OffPolicySignals, check_features};
use crate::error::{Error, Result};

/// The index of state feature `j` in action `action`'s block: action * n + j
/// for `state_features` = n state features.
#[inline]
pub fn state_action_index(state_features: usize, action: usize, j: u32) -> u32 {
    (action * state_features) as u32 + j
}

/// Writes phi(s, a), the active indices of the state's active features `x`
/// placed in action `action`'s block, into `out` (cleared first; stays sorted).
pub fn state_action_features(x: &[u32], action: usize, state_features: usize, out: &mut Vec<u32>) {
    out.clear();
    out.extend(
        x.iter()
            .map(|&j| state_action_index(state_features, action, j)),
    );
}

/// phi(s, a) without storing it: the state's active indices in one action block.
struct ActionBlock<'a> {
    x: &'a [u32],
    offset: usize,
}

impl FeatureVector for ActionBlock<'_> {
    #[inline]
    fn dot(&self, v: &[f64]) -> f64 {
        self.x.iter().map(|&j| v[self.offset + j as usize]).sum()
    }

    #[inline]
    fn add_to(&self, c: f64, v: &mut [f64]) {
        for &j in self.x {
            v[self.offset + j as usize] += c;
        }
    }

    #[inline]
    fn for_each_nonzero(&self, mut f: impl FnMut(usize, f64)) {
        for &j in self.x {
            f(self.offset + j as usize, 1.0);
        }
    }
}

/// phi_bar = sum_a pi(a|s) phi(s, a) without storing it.
struct PolicyWeighted<'a> {
    x: &'a [u32],
    state_features: usize,
    pi: &'a [f64],
}

impl PolicyWeighted<'_> {
    fn blocks(&self) -> impl Iterator<Item = (ActionBlock<'_>, f64)> {
        self.pi
            .iter()
            .enumerate()
            .filter(|&(_, &p)| p != 0.0)
            .map(|(a, &p)| {
                let block = ActionBlock {
                    x: self.x,
                    offset: a * self.state_features,
                };
                (block, p)
            })
    }
}

impl FeatureVector for PolicyWeighted<'_> {
    #[inline]
    fn dot(&self, v: &[f64]) -> f64 {
        self.blocks().map(|(b, p)| p * b.dot(v)).sum()
    }

    #[inline]
    fn add_to(&self, c: f64, v: &mut [f64]) {
        for (b, p) in self.blocks() {
            b.add_to(c * p, v);
        }
    }

    #[inline]
    fn for_each_nonzero(&self, mut f: impl FnMut(usize, f64)) {
        for (b, p) in self.blocks() {
            b.for_each_nonzero(|i, x| f(i, p * x));
        }
    }
}

/// One demon's GQ(lambda) (Maei & Sutton 2010): action values
/// q(s, a) = w . phi(s, a) learned off-policy, with secondary weights h and
/// trace e, all dense over actions * state_features weights.
///
/// With a [`Target::Greedy`](crate::question::Target::Greedy) target recomputed from the current values every
/// step this is Greedy-GQ (lambda = 0 in Maei et al. 2010; lambda > 0 cuts
/// the trace whenever a non-greedy action is taken, since then rho_t = 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GqLambda {
    /// Weights, action a's block at a * state_features.
    pub w: Vec<f64>,
    /// Secondary weights.
    pub h: Vec<f64>,
    /// Eligibility trace.
    pub e: Vec<f64>,
    state_features: usize,
    actions: usize,
}

impl GqLambda {
    /// A learner for `actions` actions over `state_features` binary state
    /// features, with w = h = e = 0.
    pub fn new(state_features: usize, actions: usize) -> Result<Self> {
        check_features(state_features)?;
        if actions == 0 {
            return Err(Error::invalid(
                "actions",
                "GQ(lambda) needs at least one action",
            ));
        }
        let features = state_features
            .checked_mul(actions)
            .filter(|&n| n <= u32::MAX as usize + 1)
            .ok_or_else(|| {
                Error::invalid(
                    "features",
                    format!(
                        "{actions} actions x {state_features} state features do not fit u32 indices"
                    ),
                )
            })?;
        Ok(GqLambda {
            w: vec![0.0; features],
            h: vec![0.0; features],
            e: vec![0.0; features],
            state_features,
            actions,
        })
    }

    /// The number n of state features.
    pub fn state_features(&self) -> usize {
        self.state_features
    }

    /// The number of actions.
    pub fn actions(&self) -> usize {
        self.actions
    }

    /// Forgets the trace: call at the start of every episode.
    pub fn start(&mut self) {
        self.e.iter_mut().for_each(|e| *e = 0.0);
    }

    fn phi<'a>(&self, x: &'a [u32], action: usize) -> ActionBlock<'a> {
        assert!(action < self.actions, "action {action} of {}", self.actions);
        ActionBlock {
            x,
            offset: action * self.state_features,
        }
    }

    /// q(s, a) = w . phi(s, a) for the state's active features `x`.
    pub fn q(&self, x: &[u32], action: usize) -> f64 {
        self.phi(x, action).dot(&self.w)
    }

    /// Writes q(s, a) for every action into `out` (one value per action).
    pub fn q_values(&self, x: &[u32], out: &mut [f64]) {
        assert_eq!(out.len(), self.actions, "one value per action");
        for (a, q) in out.iter_mut().enumerate() {
            *q = self.q(x, a);
        }
    }

    /// Learns from (S_t, A_t) -> S_{t+1}; returns delta_t.
    ///
    /// `x_t` and `x_tp1` are the active state features of S_t and S_{t+1},
    /// `a_t` the action taken, `pi_tp1` the target policy pi(.|S_{t+1}) (for
    /// example from [`Target::probs`](crate::question::Target::probs) on [`GqLambda::q_values`]); at the end of
    /// an episode gamma_{t+1} = 0 and `x_tp1`, `pi_tp1` do not matter.
    ///
    /// phi_t = phi(S_t, A_t); phi_bar_{t+1} = sum_a pi(a|S_{t+1}) phi(S_{t+1}, a);
    /// e_t = phi_t + gamma_t lambda_t rho_t e_{t-1};
    /// delta_t = r + gamma_{t+1} w . phi_bar_{t+1} - w . phi_t;
    /// w += alpha (delta_t e_t - gamma_{t+1} (1 - lambda_{t+1}) (e_t . h) phi_bar_{t+1});
    /// h += beta (delta_t e_t - (h . phi_t) phi_t).
    ///
    /// Panics if `a_t` is not an action or `pi_tp1` does not hold one
    /// probability per action.
    pub fn update(
        &mut self,
        x_t: &[u32],
        a_t: usize,
        x_tp1: &[u32],
        pi_tp1: &[f64],
        s: OffPolicySignals,
    ) -> f64 {
        assert_eq!(pi_tp1.len(), self.actions, "one probability per action");
        let phi_t = self.phi(x_t, a_t);
        let phi_bar = PolicyWeighted {
            x: x_tp1,
            state_features: self.state_features,
            pi: pi_tp1,
        };
        let decay = s.trace_decay * s.rho;
        for e in &mut self.e {
            *e *= decay;
        }
        phi_t.add_to(1.0, &mut self.e);
        let delta = s.reward + s.gamma * phi_bar.dot(&self.w) - phi_t.dot(&self.w);
        gradient_correction(
            &mut self.w,
            &mut self.h,
            &self.e[..],
            &phi_t,
            &phi_bar,
            delta,
            &s,
        );
        delta
    }
}
