//! The direct trace: e itself, sparse, as sorted columns and values.

use super::{Advance, Plan, TraceRule, max_abs, merge_cols};
use crate::horde::stream::Change;

/// The shared sparse trace: e_j = val_j for j in idx (sorted).
#[derive(Clone, Debug, Default)]
pub(crate) struct SparseTrace {
    pub idx: Vec<u32>,
    pub val: Vec<f64>,
    next_idx: Vec<u32>,
    next_val: Vec<f64>,
}

impl SparseTrace {
    /// An empty trace.
    pub fn new() -> Self {
        SparseTrace::default()
    }

    /// Nonzero entries.
    pub fn nnz(&self) -> usize {
        self.idx.len()
    }

    /// The trace of an episode's start: `add` on every feature of x_0.
    pub fn restart(&mut self, x: &[u32], add: f64) {
        self.idx.clear();
        self.val.clear();
        self.idx.extend_from_slice(x);
        self.val.resize(x.len(), add);
    }

    /// sum over j in x of val_j (in val's units).
    fn dot(&self, x: &[u32]) -> f64 {
        let (mut a, mut b, mut sum) = (0, 0, 0.0);
        while a < self.idx.len() && b < x.len() {
            match self.idx[a].cmp(&x[b]) {
                std::cmp::Ordering::Less => a += 1,
                std::cmp::Ordering::Greater => b += 1,
                std::cmp::Ordering::Equal => {
                    sum += self.val[a];
                    a += 1;
                    b += 1;
                }
            }
        }
        sum
    }

    /// [`dot`](Self::dot) over x_{t+1} where the trace's columns are x_t
    /// itself, from where each of x_{t+1}'s columns was in x_t: the same
    /// sum, in the same order (an entering column adds +0, which changes no
    /// sum that began at +0), without a walk over both lists.
    fn dot_staying(&self, change: &Change<'_>) -> f64 {
        let val = &self.val;
        change
            .from
            .iter()
            .fold(0.0, |s, &k| s + val.get(k as usize).copied().unwrap_or(0.0))
    }

    /// Rewrites the trace: entries outside x become `keep(val)`, entries in x
    /// become `hit(val or 0)`; results with |value| <= `drop_at_most` are removed
    /// unless in x.
    fn merge(
        &mut self,
        x: &[u32],
        keep: impl Fn(f64) -> f64,
        mut hit: impl FnMut(f64) -> f64,
        drop_at_most: f64,
    ) {
        self.next_idx.clear();
        self.next_val.clear();
        let (mut a, mut b) = (0, 0);
        loop {
            let ia = self.idx.get(a).copied().unwrap_or(u32::MAX);
            let ib = x.get(b).copied().unwrap_or(u32::MAX);
            if ia == u32::MAX && ib == u32::MAX {
                break;
            }
            if ia < ib {
                let v = keep(self.val[a]);
                if v.abs() > drop_at_most {
                    self.next_idx.push(ia);
                    self.next_val.push(v);
                }
                a += 1;
            } else {
                let old = if ia == ib {
                    a += 1;
                    self.val[a - 1]
                } else {
                    0.0
                };
                self.next_idx.push(ib);
                self.next_val.push(hit(old));
                b += 1;
            }
        }
        std::mem::swap(&mut self.idx, &mut self.next_idx);
        std::mem::swap(&mut self.val, &mut self.next_val);
    }
}

impl Advance<'_> {
    pub fn direct(&self, tr: &mut SparseTrace, plan: &mut Plan, drop_at_most: f64) {
        let (x, x_next, sig) = (self.x, self.x_next, self.sig);
        let beta = sig.gamma * sig.lambda;
        if sig.rho == 0.0 {
            tr.idx.clear();
            tr.val.clear();
        } else if sig.rho != 1.0 {
            tr.val.iter_mut().for_each(|v| *v *= sig.rho);
        }
        plan.p = if tr.idx.is_empty() { 0.0 } else { 1.0 };
        plan.x_hat = match self.change {
            Some(c) if tr.idx == c.x => tr.dot_staying(&c),
            _ => tr.dot(x_next),
        };
        plan.ex = plan.x_hat;
        // Pass 2 uses e_t itself (plus x_t for true online).
        if self.rule == TraceRule::Dutch {
            plan.scratch.clear();
            plan.scratch.extend(tr.val.iter().map(|&v| v as f32));
            merge_cols(
                &tr.idx,
                &plan.scratch,
                x,
                &mut plan.cols,
                &mut plan.a,
                &mut plan.b,
            );
        } else {
            plan.cols.extend_from_slice(&tr.idx);
            plan.a.extend(tr.val.iter().map(|&v| v as f32));
            // A trace of x_t alone, the same on every column: see `super::super::runs`.
            plan.runs = !x.is_empty() && tr.idx == x && plan.a.iter().all(|&a| a == plan.a[0]);
        }
        let increment = self.increment(beta, plan.ex);
        if beta == 0.0 && drop_at_most >= 0.0 && max_abs(&tr.val).is_finite() {
            // No continuation: every entry decays to (a signed) 0, which is
            // dropped off x_{t+1} and gives 0 + increment(0) on it.
            tr.restart(x_next, 0.0 + increment(0.0));
            return;
        }
        tr.merge(
            x_next,
            |e| beta * e,
            |e| {
                let d = beta * e;
                d + increment(d)
            },
            drop_at_most,
        );
    }
}
