//! SARSA(lambda): on-policy TD control with eligibility traces (Rummery & Niranjan 1994; Sutton & Barto 1998, 7.5).

use super::linear::{Linear, TargetRule};
use super::{ActionValues, Transition};

/// SARSA's target: the value of the action the policy chose, q(x_{t+1}, A_{t+1}).
#[derive(Clone, Copy, Debug)]
pub struct Sarsa;

impl TargetRule for Sarsa {
    const NAME: &'static str = "SARSA(lambda)";

    fn target(values: &ActionValues, t: &Transition<'_>) -> (f64, bool) {
        (values.q(t.x_tp1, t.a_tp1), false)
    }
}

/// Linear (or tabular) SARSA(lambda) with a dense trace:
/// delta = R_{t+1} + gamma q(x_{t+1}, A_{t+1}) - q(x_t, A_t). A step costs
/// O(actions x features) for the trace; with one-hot features that is a
/// handful of numbers.
pub type SarsaLambda = Linear<Sarsa>;
