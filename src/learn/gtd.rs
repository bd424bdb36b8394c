//! Off-policy state-value learners for one demon: GTD(lambda), TDC and
//! semi-gradient off-policy TD(lambda), dense and plain.
//!
//! GTD(lambda) is the learner of the Horde architecture (Sutton et al. 2011;
//! Maei & Sutton 2010; Maei 2011). TDC (Sutton et al. 2009) is its
//! lambda = 0 case. Semi-gradient off-policy TD is here as the algorithm that
//! diverges on Baird's counterexample (Sutton & Barto, 2nd ed., Section 11.2).
//!
//! Every learner takes its features either as sparse binary vectors (sorted
//! active indices, `&[u32]`, the crate's usual form) or as dense real vectors
//! (`&[f64]`, the `*_dense` methods); both run the same generic code, so each
//! equation is written once.

use super::{OffPolicySignals, check_features, dot};
use crate::error::Result;

/// A feature vector as the learners read it, sparse binary or dense real.
pub(crate) trait FeatureVector {
    /// The inner product v . x.
    fn dot(&self, v: &[f64]) -> f64;
    /// v += c x.
    fn add_to(&self, c: f64, v: &mut [f64]);
    /// Calls `f(i, x_i)` for every i where x_i may be non-zero, in increasing i.
    fn for_each_nonzero(&self, f: impl FnMut(usize, f64));
}

/// Sorted active indices of a binary vector.
impl FeatureVector for [u32] {
    #[inline]
    fn dot(&self, v: &[f64]) -> f64 {
        dot(v, self)
    }

    #[inline]
    fn add_to(&self, c: f64, v: &mut [f64]) {
        for &j in self {
            v[j as usize] += c;
        }
    }

    #[inline]
    fn for_each_nonzero(&self, mut f: impl FnMut(usize, f64)) {
        for &j in self {
            f(j as usize, 1.0);
        }
    }
}

/// A dense real vector, one value per feature.
impl FeatureVector for [f64] {
    #[inline]
    fn dot(&self, v: &[f64]) -> f64 {
        self.iter().zip(v).map(|(x, v)| x * v).sum()
    }

    #[inline]
    fn add_to(&self, c: f64, v: &mut [f64]) {
        for (v, x) in v.iter_mut().zip(self) {
            *v += c * x;
        }
    }

    #[inline]
    fn for_each_nonzero(&self, mut f: impl FnMut(usize, f64)) {
        for (i, &x) in self.iter().enumerate() {
            f(i, x);
        }
    }
}

/// The vector c x, without storing it.
pub(crate) struct Scaled<'a, X: ?Sized> {
    /// The factor c.
    pub c: f64,
    /// The vector x.
    pub x: &'a X,
}

impl<X: FeatureVector + ?Sized> FeatureVector for Scaled<'_, X> {
    #[inline]
    fn dot(&self, v: &[f64]) -> f64 {
        self.c * self.x.dot(v)
    }

    #[inline]
    fn add_to(&self, k: f64, v: &mut [f64]) {
        self.x.add_to(k * self.c, v);
    }

    #[inline]
    fn for_each_nonzero(&self, mut f: impl FnMut(usize, f64)) {
        let c = self.c;
        self.x.for_each_nonzero(|i, x| f(i, c * x));
    }
}

/// The off-policy accumulating trace with per-decision importance sampling:
/// e_t = rho_t (x_t + gamma_t lambda_t e_{t-1}).
fn importance_trace<X: FeatureVector + ?Sized>(e: &mut [f64], x_t: &X, s: &OffPolicySignals) {
    let decay = s.rho * s.trace_decay;
    for e in e.iter_mut() {
        *e *= decay;
    }
    x_t.add_to(s.rho, e);
}

/// The gradient-corrected update shared by GTD(lambda), TDC and GQ(lambda)
/// (Maei & Sutton 2010; Maei 2011):
///
/// w += alpha (delta e - gamma_{t+1} (1 - lambda_{t+1}) (e . h) x_bar);
/// h += beta (delta e - (h . x_t) x_t),
///
/// both with h as it was before the step. For state values x_bar is
/// x_{t+1}; for action values it is the target policy's expected next
/// feature vector phi_bar_{t+1}.
pub(crate) fn gradient_correction<E, X, Y>(
    w: &mut [f64],
    h: &mut [f64],
    e: &E,
    x_t: &X,
    x_bar: &Y,
    delta: f64,
    s: &OffPolicySignals,
) where
    E: FeatureVector + ?Sized,
    X: FeatureVector + ?Sized,
    Y: FeatureVector + ?Sized,
{
    let e_dot_h = e.dot(h);
    let h_dot_x = x_t.dot(h);
    e.add_to(s.alpha * delta, w);
    x_bar.add_to(-s.alpha * s.gamma * (1.0 - s.lambda_next) * e_dot_h, w);
    e.add_to(s.beta * delta, h);
    x_t.add_to(-s.beta * h_dot_x, h);
}

/// delta_t = r + gamma_{t+1} w . x_{t+1} - w . x_t.
#[inline]
fn td_error<X: FeatureVector + ?Sized>(w: &[f64], x_t: &X, x_tp1: &X, s: &OffPolicySignals) -> f64 {
    s.reward + s.gamma * x_tp1.dot(w) - x_t.dot(w)
}

/// Checks dense vectors have one value per weight.
#[track_caller]
fn check_dense(features: usize, x_t: &[f64], x_tp1: &[f64]) {
    assert!(
        x_t.len() == features && x_tp1.len() == features,
        "dense features have lengths {} and {}, the learner has {features} weights",
        x_t.len(),
        x_tp1.len()
    );
}

/// The methods the off-policy learners below share, all on their `learn`:
/// `predict` and `update` for binary features, `predict_dense` and
/// `update_dense` for dense ones, and (with a trace) `start`.
macro_rules! off_policy_api {
    ($name:ident $(, trace $e:ident)?) => {
        impl $name {
            $(
                /// Forgets the trace: call at the start of every episode.
                pub fn start(&mut self) {
                    self.$e.iter_mut().for_each(|e| *e = 0.0);
                }
            )?

            /// The prediction w . x for binary features.
            pub fn predict(&self, x: &[u32]) -> f64 {
                dot(&self.w, x)
            }

            /// The prediction w . x for dense features.
            pub fn predict_dense(&self, x: &[f64]) -> f64 {
                x.dot(&self.w)
            }

            /// Learns from x_t -> x_{t+1} (binary features); returns delta_t.
            pub fn update(&mut self, x_t: &[u32], x_tp1: &[u32], s: OffPolicySignals) -> f64 {
                self.learn(x_t, x_tp1, &s)
            }

            /// [`update`](Self::update) for dense features.
            ///
            /// Panics if a vector's length is not the number of features.
            pub fn update_dense(&mut self, x_t: &[f64], x_tp1: &[f64], s: OffPolicySignals) -> f64 {
                check_dense(self.w.len(), x_t, x_tp1);
                self.learn(x_t, x_tp1, &s)
            }
        }
    };
}

off_policy_api!(GtdLambda, trace e);
off_policy_api!(Tdc);
off_policy_api!(OffPolicyTd, trace e);

/// One demon's GTD(lambda) (Maei & Sutton 2010; Maei 2011): weights w,
/// secondary weights h and the importance-weighted trace e, all dense.
///
/// Converges off-policy with linear features to the fixed point of the
/// projected lambda-return Bellman operator of the target policy, where
/// semi-gradient TD may diverge. A step from x_t to x_{t+1}:
///
/// e_t = rho_t (x_t + gamma_t lambda_t e_{t-1});
/// delta_t = r + gamma_{t+1} w . x_{t+1} - w . x_t;
/// w += alpha (delta_t e_t - gamma_{t+1} (1 - lambda_{t+1}) (e_t . h) x_{t+1});
/// h += beta (delta_t e_t - (h . x_t) x_t).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GtdLambda {
    /// Weights: the prediction is w . x.
    pub w: Vec<f64>,
    /// Secondary weights, an estimate of the expected TD update's preimage.
    pub h: Vec<f64>,
    /// Eligibility trace.
    pub e: Vec<f64>,
}

impl GtdLambda {
    /// A learner over `features` features with w = h = e = 0.
    pub fn new(features: usize) -> Result<Self> {
        check_features(features)?;
        Ok(GtdLambda {
            w: vec![0.0; features],
            h: vec![0.0; features],
            e: vec![0.0; features],
        })
    }

    fn learn<X: FeatureVector + ?Sized>(
        &mut self,
        x_t: &X,
        x_tp1: &X,
        s: &OffPolicySignals,
    ) -> f64 {
        importance_trace(&mut self.e, x_t, s);
        let delta = td_error(&self.w, x_t, x_tp1, s);
        gradient_correction(&mut self.w, &mut self.h, &self.e[..], x_t, x_tp1, delta, s);
        delta
    }
}

/// One demon's linear TDC (Sutton, Maei, Precup, Bhatnagar, Silver,
/// Szepesvari & Wiewiora 2009) with an importance-sampling ratio: GTD(0)
/// without a stored trace.
///
/// w += alpha rho_t (delta_t x_t - gamma_{t+1} (x_t . h) x_{t+1});
/// h += beta (rho_t delta_t - x_t . h) x_t.
///
/// Reads `rho`, `alpha`, `beta`, `reward` and `gamma` of the signals; the
/// trace fields play no part (lambda = 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Tdc {
    /// Weights: the prediction is w . x.
    pub w: Vec<f64>,
    /// Secondary weights.
    pub h: Vec<f64>,
}

impl Tdc {
    /// A learner over `features` features with w = h = 0.
    pub fn new(features: usize) -> Result<Self> {
        check_features(features)?;
        Ok(Tdc {
            w: vec![0.0; features],
            h: vec![0.0; features],
        })
    }

    fn learn<X: FeatureVector + ?Sized>(
        &mut self,
        x_t: &X,
        x_tp1: &X,
        s: &OffPolicySignals,
    ) -> f64 {
        // GTD(0): e_t = rho_t x_t and lambda_{t+1} = 0.
        let s = OffPolicySignals {
            lambda_next: 0.0,
            ..*s
        };
        let e = Scaled { c: s.rho, x: x_t };
        let delta = td_error(&self.w, x_t, x_tp1, &s);
        gradient_correction(&mut self.w, &mut self.h, &e, x_t, x_tp1, delta, &s);
        delta
    }
}

/// One demon's semi-gradient off-policy TD(lambda) with per-decision
/// importance sampling (Precup, Sutton & Singh 2000; the state-value trace of
/// Sutton & Barto, 2nd ed., Section 12.9, without control variates).
///
/// e_t = rho_t (x_t + gamma_t lambda_t e_{t-1}); w += alpha delta_t e_t.
/// With lambda = 0 this is w += alpha rho_t delta_t x_t, the update that
/// diverges on Baird's counterexample. Reads every field of the signals but
/// `beta` and `lambda_next`.
#[derive(Clone, Debug, PartialEq)]
pub struct OffPolicyTd {
    /// Weights: the prediction is w . x.
    pub w: Vec<f64>,
    /// Eligibility trace.
    pub e: Vec<f64>,
}

impl OffPolicyTd {
    /// A learner over `features` features with zero weights.
    pub fn new(features: usize) -> Result<Self> {
        check_features(features)?;
        Ok(OffPolicyTd {
            w: vec![0.0; features],
            e: vec![0.0; features],
        })
    }

    fn learn<X: FeatureVector + ?Sized>(
        &mut self,
        x_t: &X,
        x_tp1: &X,
        s: &OffPolicySignals,
    ) -> f64 {
        importance_trace(&mut self.e, x_t, s);
        let delta = td_error(&self.w, x_t, x_tp1, s);
        self.e[..].add_to(s.alpha * delta, &mut self.w);
        delta
    }
}

impl super::PredictionLearner for GtdLambda {
    fn kind(&self) -> &'static str {
        "GTD(lambda)"
    }
    fn weights(&self) -> &[f64] {
        &self.w
    }
    fn start(&mut self) {
        GtdLambda::start(self);
    }
    fn learn(&mut self, step: &super::LearnStep<'_>) -> f64 {
        self.update(step.x_t, step.x_tp1, step.signals)
    }
    fn save(&self) -> Vec<u8> {
        super::save_learner(self)
    }
    fn load(&mut self, bytes: &[u8]) -> Result<()> {
        super::load_learner(self, bytes, self.kind(), |a, b| {
            a.w.len() == b.w.len() && a.h.len() == b.h.len() && a.e.len() == b.e.len()
        })
    }
    fn boxed_clone(&self) -> Box<dyn super::PredictionLearner> {
        Box::new(self.clone())
    }
}
