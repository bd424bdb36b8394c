//! The linear TD control learner shared by SARSA(lambda) and Q(lambda): they
//! differ only in the target they bootstrap from and when they cut the trace.

use std::marker::PhantomData;

use super::{ActionValues, ControlLearner, ControlParams, Core, Transition};
use crate::error::{Error, Result};

/// What distinguishes one TD control algorithm from another.
pub trait TargetRule: Send + Sync + 'static {
    /// The algorithm's name, kept in checkpoints so that one loads only into its own kind.
    const NAME: &'static str;

    /// The value bootstrapped from at S_{t+1} (before discounting), and whether
    /// the trace must be cut after this transition.
    fn target(values: &ActionValues, t: &Transition<'_>) -> (f64, bool);
}

/// Linear (or tabular, through one-hot features) TD control with a dense trace:
///
/// ```text
/// e     <- gamma lambda e;  e[A_t][j] += 1 (or = 1, replacing) for j in x_t
/// delta  = R_{t+1} + gamma target(x_{t+1}) - q(x_t, A_t)   (no gamma term if terminal)
/// w     <- w + alpha_t delta e,   alpha_t = step_size.at(|x_t|)
/// ```
///
/// and the trace is cleared after a terminal transition or when the rule cuts it.
#[derive(Clone, Debug)]
pub struct Linear<R> {
    core: Core,
    rule: PhantomData<R>,
}

impl<R: TargetRule> Linear<R> {
    /// A learner with zero weights.
    pub fn new(actions: usize, features: usize, params: ControlParams) -> Result<Self> {
        Ok(Linear {
            core: Core::new(actions, features, params)?,
            rule: PhantomData,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ControlParams {
        &self.core.params
    }

    /// The action values.
    pub fn values(&self) -> &ActionValues {
        &self.core.values
    }

    /// The weights, to set them (for tests and warm starts).
    pub fn weights_mut(&mut self) -> &mut [f64] {
        &mut self.core.values.w
    }

    /// The eligibility trace, laid out as the weights.
    pub fn trace(&self) -> &[f64] {
        &self.core.e
    }

    /// q(x, a).
    pub fn q(&self, x: &[u32], a: usize) -> Result<f64> {
        self.core.values.value(x, a)
    }
}

impl<R: TargetRule> ControlLearner for Linear<R> {
    fn actions(&self) -> usize {
        self.core.values.actions()
    }

    fn features(&self) -> usize {
        self.core.values.features()
    }

    fn start(&mut self) {
        self.core.clear_trace();
    }

    fn choose(&mut self, x: &[u32]) -> Result<usize> {
        self.core.choose(x)
    }

    fn greedy(&self, x: &[u32]) -> Result<usize> {
        self.core.values.check_features(x)?;
        Ok(self.core.values.argmax(x).0)
    }

    fn learn(&mut self, t: &Transition<'_>) -> Result<f64> {
        self.core.check(t)?;
        let c = &mut self.core;
        let (next, cut) = if t.terminal {
            (0.0, true)
        } else {
            let (value, cut) = R::target(&c.values, t);
            (c.params.gamma * value, cut)
        };
        let delta = t.reward + next - c.values.q(t.x_t, t.a_t);
        c.decay_and_mark(t.x_t, t.a_t);
        c.apply(delta, t.x_t.len());
        if cut {
            c.clear_trace();
        }
        Ok(delta)
    }

    fn weights(&self) -> &[f64] {
        &self.core.values.w
    }

    /// Weights, trace, parameters and the generator's state.
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::checkpoint::to_bytes(&(R::NAME, &self.core)).ok()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        let refuse = |why: String| Error::invalid(format!("control learner ({})", R::NAME), why);
        let (name, core): (String, Core) =
            crate::checkpoint::from_bytes(state).map_err(|e| refuse(e.to_string()))?;
        if name != R::NAME {
            return Err(refuse(format!("the saved state is a {name} learner's")));
        }
        if let Some(why) = self.core.mismatch(&core) {
            return Err(refuse(why));
        }
        self.core = core;
        Ok(())
    }
}
