//! Watkins's Q(lambda): off-policy TD control toward the greedy policy (Watkins 1989; Sutton & Barto 1998, 7.6).

use super::linear::{Linear, TargetRule};
use super::{ActionValues, Transition};

/// Watkins's target: q* = max_a q(x_{t+1}, a), taken before the update; the
/// trace is cut when A_{t+1} explores (q(x_{t+1}, A_{t+1}) < q*). An action
/// that ties for the maximum counts as greedy, so the trace survives it.
#[derive(Clone, Copy, Debug)]
pub struct Watkins;

impl TargetRule for Watkins {
    const NAME: &'static str = "Watkins Q(lambda)";

    fn target(values: &ActionValues, t: &Transition<'_>) -> (f64, bool) {
        let (_, q_max) = values.argmax(t.x_tp1);
        (q_max, values.q(t.x_tp1, t.a_tp1) < q_max)
    }
}

/// Linear (or tabular) Watkins Q(lambda) with a dense trace.
pub type QLambda = Linear<Watkins>;
