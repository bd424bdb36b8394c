//! The trace a group's demons share, and one step's advance of it.
//!
//! Two exact ways to hold it:
//!
//! - direct ([`direct`]): the trace e itself, sparse; pass 2 runs over every
//!   nonzero trace entry. Exact when entries are dropped only once they are
//!   exactly 0.
//! - deferred ([`deferred`]): e_t = P_t * ê_t and W = U + ê ⊗ S, so that a
//!   step costs O(m d) whatever the trace's length (the derivation is there).
//!
//! [`TraceMethod::Auto`] picks per group: direct where the trace never
//! outlives a step (gamma or lambda constant 0, so the trace is x_t and direct
//! costs m columns), deferred elsewhere. GTD(lambda) groups always hold their
//! trace directly. The resolved choice is a [`Shared`] trace, which holds
//! only what its method uses.

mod deferred;
mod direct;

pub(crate) use deferred::{EPOCHS, Entry, EpochTrace, Folds, MAX_CLOSED, slot};
pub(crate) use direct::SparseTrace;

/// The largest magnitude in `v`, infinite if any is NaN. The magnitudes of
/// IEEE floats order as their bit patterns without the sign, and NaN's lie
/// above infinity's, so this is an integer maximum, which vectorises.
pub(crate) fn max_abs(v: &[f64]) -> f64 {
    let m = v
        .iter()
        .fold(0, |m: u64, x| m.max(x.to_bits() & !(1 << 63)));
    if m > f64::INFINITY.to_bits() {
        f64::INFINITY
    } else {
        f64::from_bits(m)
    }
}

/// [`max_abs`] of f32 values.
pub(crate) fn max_abs32(v: &[f32]) -> f64 {
    let m = v
        .iter()
        .fold(0, |m: u32, x| m.max(x.to_bits() & !(1 << 31)));
    if m > f32::INFINITY.to_bits() {
        f64::INFINITY
    } else {
        f64::from(f32::from_bits(m))
    }
}

use super::stream::Change;
use crate::question::StateValue;

/// How a group holds its shared trace.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceMethod {
    /// Per group, the cheaper exact method: `Direct { threshold: 0 }` where the
    /// trace lasts one step (gamma or lambda constant 0), `Deferred` elsewhere.
    #[default]
    Auto,
    /// The trace itself; entries of magnitude at most `threshold` are dropped.
    /// `threshold: 0.0` is exact (only entries that are exactly 0 go); a positive
    /// threshold truncates the trace, an approximation.
    Direct {
        /// Entries with |e_j| <= threshold are dropped.
        threshold: f64,
    },
    /// Decay deferred into one scale per group: O(m d) per step, exact.
    Deferred {
        /// Fold and restart when the trace's scale P would fall below this.
        rebase_below: f64,
    },
}

impl TraceMethod {
    /// The deferred method's default rebase threshold, 1/64: U's entries grow at
    /// most 64-fold, costing 6 of f32's 24 bits before they cancel, and epochs
    /// last half again as long as at 1/16, so their folds come a third less
    /// often. On nexting (60 demons, 100,000 steps) the predictions' RMS error
    /// against the f64 reference is 6.5e-8 of the predictions' RMS (5.7e-8 at
    /// 1/16, 1.1e-7 at 1/128); on a random mix of demons the worst relative
    /// error over 1,000 steps is 2.8e-6 (1.1e-6 at 1/16, 1.3e-6 for the direct
    /// f32 trace). A step takes 5 to 8% less time than at 1/16 from 10,000 to
    /// 200,000 demons, 2 to 5% at 1,000 (in one process, alternating). Pass
    /// [`TraceMethod::Deferred`] a larger threshold for the tighter rounding.
    pub const REBASE_BELOW: f64 = 1.0 / 64.0;

    /// The deferred method with its default rebase threshold, [`Self::REBASE_BELOW`].
    pub const DEFERRED: TraceMethod = TraceMethod::Deferred {
        rebase_below: Self::REBASE_BELOW,
    };

    /// The exact direct method.
    pub const DIRECT: TraceMethod = TraceMethod::Direct { threshold: 0.0 };
}

/// The per-step values that only depend on the observation, evaluated before any state changes.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Signals {
    /// gamma(S_{t+1}), 0 on a terminal step.
    pub gamma: f64,
    /// lambda(S_{t+1}).
    pub lambda: f64,
    /// rho_t = pi(A_t | S_t) / mu(A_t | S_t); 1 on-policy.
    pub rho: f64,
}

/// What every block of a group does this step; built once per group, read by all blocks.
#[derive(Clone, Debug, Default)]
pub(crate) struct Plan {
    /// Scale P of e_t (1 for the direct method).
    pub p: f64,
    /// sum over j in x' of the stored trace values (ê, or e for direct).
    pub x_hat: f64,
    /// e_t . x_{t+1} in true units.
    pub ex: f64,
    /// |x_t ∩ x_{t+1}| (true online only).
    pub overlap: f64,
    /// alpha_t of a true online group.
    pub alpha_t: f64,
    /// Fold x_{t+1} (U += ê ⊗ S there) and close the epoch at the end of this step (deferred only).
    pub fold: bool,
    /// Deferred: idle columns folded to make room in the ring, first of all.
    pub evict: Folds,
    /// Deferred: the ring update of an epoch cut (rho_t = 0) before pass 1.
    pub cut: Vec<(u32, f64)>,
    /// Deferred: the columns of x_{t+1} brought into the open epoch before pass 1.
    pub lazy: Folds,
    /// Deferred: the ring update closing the epoch after pass 2.
    pub close: Vec<(u32, f64)>,
    /// Pass 2 columns with coefficients on A and (true online) B.
    pub cols: Vec<u32>,
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    /// The step can hold its writes as runs ([`super::runs`]): a deferred
    /// accumulating step (pass 2 adds the same `a` S to every column of
    /// x_{t+1}, or folds there), or a direct one whose trace is x_t with
    /// the same value on every column.
    pub runs: bool,
    /// Fold columns (x_{t+1}) with their ê_j.
    pub fold_cols: Vec<u32>,
    pub fold_a: Vec<f64>,
    /// Reused buffer.
    pub scratch: Vec<f32>,
    /// The largest |a|, |b| and |fold_a| (bounds for the blocks' checks).
    pub a_max: f64,
    pub b_max: f64,
    pub fold_max: f64,
}

impl Plan {
    /// Makes this plan `other`'s, in the buffers it has.
    pub fn copy_from(&mut self, other: &Plan) {
        let Plan {
            p,
            x_hat,
            ex,
            overlap,
            alpha_t,
            fold,
            evict,
            cut,
            lazy,
            close,
            cols,
            a,
            b,
            runs,
            fold_cols,
            fold_a,
            scratch: _,
            a_max,
            b_max,
            fold_max,
        } = other;
        (self.p, self.x_hat, self.ex, self.overlap) = (*p, *x_hat, *ex, *overlap);
        (self.alpha_t, self.fold, self.runs) = (*alpha_t, *fold, *runs);
        (self.a_max, self.b_max, self.fold_max) = (*a_max, *b_max, *fold_max);
        self.evict.copy_from(evict);
        self.lazy.copy_from(lazy);
        self.cut.clone_from(cut);
        self.close.clone_from(close);
        self.cols.clone_from(cols);
        self.a.clone_from(a);
        self.b.clone_from(b);
        self.fold_cols.clone_from(fold_cols);
        self.fold_a.clone_from(fold_a);
    }

    /// Empties the plan for a step from x_t to x_{t+1} at alpha_t; `overlap`
    /// gives the two feature vectors where |x_t ∩ x_{t+1}| is needed (true
    /// online and GTD(lambda)).
    pub fn clear(&mut self, alpha_t: f64, overlap: Option<(&[u32], &[u32])>) {
        self.cols.clear();
        self.a.clear();
        self.b.clear();
        self.fold_cols.clear();
        self.fold_a.clear();
        self.evict.clear();
        self.lazy.clear();
        self.cut.clear();
        self.close.clear();
        self.fold = false;
        self.runs = false;
        self.alpha_t = alpha_t;
        self.overlap = overlap.map_or(0.0, |(x, y)| intersection_len(x, y) as f64);
    }
}

/// A group's trace, as its resolved method holds it.
#[derive(Clone, Debug)]
pub(crate) enum Shared {
    /// The trace itself; entries of magnitude at most `threshold` are dropped.
    Direct { trace: SparseTrace, threshold: f64 },
    /// The deferred trace over `features` columns.
    Deferred {
        epochs: EpochTrace,
        rebase_below: f64,
    },
}

impl Shared {
    /// The trace `method` holds for a group over `features` columns, with
    /// `Auto` resolved: direct for GTD(lambda) (`gtd`) and for traces that
    /// last one step (gamma or lambda constant 0), deferred elsewhere.
    pub fn new(
        method: TraceMethod,
        gtd: bool,
        gamma: &StateValue,
        lambda: &StateValue,
        features: usize,
    ) -> Shared {
        let zero = |v: &StateValue| matches!(v, StateValue::Constant(c) if *c == 0.0);
        let one_step = zero(gamma) || zero(lambda);
        let direct = |threshold| Shared::Direct {
            trace: SparseTrace::new(),
            threshold,
        };
        match method {
            // GTD(lambda) needs e . h for every demon, which the deferred form
            // does not give cheaply: its groups hold the trace directly.
            TraceMethod::Deferred { .. } | TraceMethod::Auto if gtd => direct(0.0),
            TraceMethod::Auto if one_step => direct(0.0),
            TraceMethod::Auto => Shared::Deferred {
                epochs: EpochTrace::new(features),
                rebase_below: TraceMethod::REBASE_BELOW,
            },
            TraceMethod::Direct { threshold } => direct(threshold),
            TraceMethod::Deferred { rebase_below } => Shared::Deferred {
                epochs: EpochTrace::new(features),
                rebase_below,
            },
        }
    }

    /// The method, as a report names it.
    pub fn method(&self) -> TraceMethod {
        match self {
            Shared::Direct { threshold, .. } => TraceMethod::Direct {
                threshold: *threshold,
            },
            Shared::Deferred { rebase_below, .. } => TraceMethod::Deferred {
                rebase_below: *rebase_below,
            },
        }
    }

    /// The deferred trace, if the group holds one.
    pub fn epochs(&self) -> Option<&EpochTrace> {
        match self {
            Shared::Deferred { epochs, .. } => Some(epochs),
            Shared::Direct { .. } => None,
        }
    }

    /// Nonzero entries of the trace.
    pub fn nnz(&self) -> usize {
        match self {
            Shared::Direct { trace, .. } => trace.nnz(),
            Shared::Deferred { epochs, .. } => epochs.nnz(),
        }
    }

    /// Plans this step's work and advances the trace to e_{t+1}.
    pub fn advance(&mut self, step: &Advance<'_>, plan: &mut Plan) {
        match self {
            Shared::Direct { trace, threshold } => step.direct(trace, plan, *threshold),
            Shared::Deferred {
                epochs,
                rebase_below,
            } => step.deferred(epochs, plan, *rebase_below),
        }
        plan.a_max = max_abs32(&plan.a);
        plan.b_max = max_abs32(&plan.b);
        plan.fold_max = max_abs(&plan.fold_a);
    }
}

/// One step's trace advance: e_t = rho_t (x_t + beta_t e_{t-1}) was formed
/// last step up to rho_t; this forms e_t, plans the blocks' work and moves
/// the trace on to e_{t+1} = beta e_t + increment on x_{t+1}.
pub(crate) struct Advance<'a> {
    pub rule: TraceRule,
    pub x: &'a [u32],
    pub x_next: &'a [u32],
    /// How x_{t+1} differs from x_t, where the step found it.
    pub change: Option<Change<'a>>,
    pub sig: Signals,
    pub alpha_next: f64,
}

impl Advance<'_> {
    /// The trace increment on an active feature whose decayed value is `decayed`.
    pub fn increment(&self, beta: f64, ex: f64) -> impl Fn(f64) -> f64 + use<> {
        let rule = self.rule;
        let dutch_add = self.alpha_next * (1.0 - beta * ex);
        move |decayed: f64| match rule {
            TraceRule::Accumulating => 1.0,
            TraceRule::Replacing => 1.0 - decayed,
            TraceRule::Dutch => dutch_add,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TraceRule {
    Accumulating,
    Replacing,
    Dutch,
}

/// Size of the intersection of two sorted index lists.
pub(crate) fn intersection_len(x: &[u32], y: &[u32]) -> usize {
    let (mut a, mut b, mut n) = (0, 0, 0);
    while a < x.len() && b < y.len() {
        match x[a].cmp(&y[b]) {
            std::cmp::Ordering::Less => a += 1,
            std::cmp::Ordering::Greater => b += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                a += 1;
                b += 1;
            }
        }
    }
    n
}

/// Writes the sorted union of `ys` (coefficients `ya` on A) and `x` (coefficient 1 on B).
pub(crate) fn merge_cols(
    ys: &[u32],
    ya: &[f32],
    x: &[u32],
    cols: &mut Vec<u32>,
    a_out: &mut Vec<f32>,
    b_out: &mut Vec<f32>,
) {
    let (mut a, mut b) = (0, 0);
    loop {
        let iy = ys.get(a).copied().unwrap_or(u32::MAX);
        let ix = x.get(b).copied().unwrap_or(u32::MAX);
        if iy == u32::MAX && ix == u32::MAX {
            break;
        }
        let j = iy.min(ix);
        cols.push(j);
        a_out.push(if iy == j { ya[a] } else { 0.0 });
        b_out.push(if ix == j { 1.0 } else { 0.0 });
        if iy == j {
            a += 1;
        }
        if ix == j {
            b += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{max_abs, max_abs32};

    #[test]
    fn the_largest_magnitude_is_an_integer_maximum_and_nan_is_infinite() {
        assert_eq!(max_abs(&[]), 0.0);
        assert_eq!(max_abs(&[-3.0, 2.0, -0.0]), 3.0);
        assert_eq!(max_abs(&[1e-310, -1e-320]), 1e-310);
        assert_eq!(max_abs(&[1.0, f64::NEG_INFINITY]), f64::INFINITY);
        assert_eq!(max_abs(&[1.0, f64::NAN, 2.0]), f64::INFINITY);
        assert_eq!(max_abs32(&[-7.5, 2.0]), 7.5);
        assert_eq!(max_abs32(&[f32::MAX, -f32::MAX]), f64::from(f32::MAX));
        assert_eq!(max_abs32(&[f32::NAN]), f64::INFINITY);
        assert_eq!(max_abs32(&[-f32::NAN, 0.0]), f64::INFINITY);
    }
}
