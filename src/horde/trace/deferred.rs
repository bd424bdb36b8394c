//! The deferred trace: e_t = P_t * ê_t and W = U + ê ⊗ S (U stored, S one
//! scalar per demon).
//!
//! Decaying the trace only scales P; adding the active features
//! changes ê on those m columns, and keeping W fixed while ê changes means
//! U_j -= Δê_j S there. The weight update W += A ⊗ e becomes S += P A. A step
//! costs O(m d) whatever the trace's length. As P shrinks, U's entries grow
//! like 1/P and cancel, so when P would fall below `rebase_below` (or the
//! trace is cut by gamma lambda = 0 or rho = 0) the *epoch* ends: S is
//! kept (as R'_k, below), S restarts at 0 and P at 1.
//!
//! Folding the old epoch's ê ⊗ S into U at once would touch the whole trace
//! (thousands of columns) every few steps. Instead each column keeps its
//! coefficient c_j in the units of the epoch k_j it was last touched in, and
//! every closed epoch k keeps R'_k = sum over closed epochs l >= k of
//! π(k, l) S_l, with π(k, l) the product of the closing scales of epochs
//! k..l-1. Then W_j = U_j + c_j R'_{k_j} for a column of a closed epoch, and
//! a column is brought into the open epoch (U_j += c_j R'_{k_j}, c_j *=
//! π(k_j, now)) when it is next active, which the step touches anyway. Only
//! columns idle for [`EPOCHS`]/2 epochs are ever folded on their own.
//!
//! The columns of the last x_{t+1} keep their c_j in a list of their own, in
//! x's order, while they stay active: a step reads the entries of the
//! columns entering x and writes those of the columns leaving it (on nexting
//! 86 of 457 at a step), the same values in the same order as if it read and
//! wrote every entry of x. Which columns those are, and where they sit in x
//! and x_{t+1}, is found once a step for every group
//! ([`Changes`](crate::horde::stream::Changes)), so a group's step gathers
//! the staying coefficients without a walk of its own over x.

use super::{Advance, Plan, TraceRule, merge_cols};
use crate::horde::kernels::prefetch_column;
use crate::horde::stream::Change;

/// Epochs a deferred group keeps at most; when the ring is nearly full, the
/// columns idle since the older half are folded into U.
pub(crate) const EPOCHS: u64 = 32;

/// The most closed epochs a deferred trace holds besides the open one
/// (`cur - oldest`): one slot of the ring each. A step closes at most two
/// (a rho = 0 cut and a fold), so it begins with at most `MAX_CLOSED - 2`.
pub(crate) const MAX_CLOSED: u64 = EPOCHS - 1;

/// How many leaving or entering columns ahead a plan asks for their entries.
const AHEAD: usize = 8;

/// A column's entry of the deferred trace: c_j and k_j side by side, so
/// that a step reads one cache line for each active column.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Entry {
    /// c_j, in the units of epoch k_j; 0 off the trace.
    pub coef: f64,
    /// k_j.
    pub epoch: u64,
}

/// The deferred trace: e_j = P c_j π(k_j) (see the module docs), kept dense.
#[derive(Clone, Debug, Default)]
pub(crate) struct EpochTrace {
    /// Every column's entry, but for the columns in `live`.
    entries: Vec<Entry>,
    /// The last planned x_{t+1} (sorted) and its columns' coefficients, all
    /// in the open epoch: a column active at consecutive steps keeps its c_j
    /// here, in x's order, and its entry is read when it enters and written
    /// when it leaves, not at every step.
    live: Vec<u32>,
    live_coef: Vec<f64>,
    /// The next step's `live_coef` (a reused buffer).
    next_coef: Vec<f64>,
    /// The open epoch.
    pub cur: u64,
    /// No coefficient is in an epoch older than this.
    pub oldest: u64,
    /// π(k, cur) at slot k % EPOCHS for oldest <= k <= cur (1 at cur).
    pub pi: Vec<f64>,
    /// P.
    pub scale: f64,
}

pub(crate) fn slot(k: u64) -> u32 {
    (k % EPOCHS) as u32
}

impl EpochTrace {
    pub fn new(features: usize) -> Self {
        EpochTrace {
            entries: vec![Entry::default(); features],
            live: Vec::new(),
            live_coef: Vec::new(),
            next_coef: Vec::new(),
            cur: 0,
            oldest: 0,
            pi: vec![1.0; EPOCHS as usize],
            scale: 1.0,
        }
    }

    pub fn pi(&self, k: u64) -> f64 {
        self.pi[slot(k) as usize]
    }

    /// Ends the open epoch, whose ê becomes the next one's at scale `rho`:
    /// `ring` gets (slot, π(k, cur)) of every live epoch, the closing one last,
    /// for the blocks' R'_k += π S (R'_cur = S).
    fn close(&mut self, rho: f64, ring: &mut Vec<(u32, f64)>) {
        ring.clear();
        for k in self.oldest..=self.cur {
            ring.push((slot(k), self.pi(k)));
            self.pi[slot(k) as usize] *= rho;
        }
        self.cur += 1;
        self.pi[slot(self.cur) as usize] = 1.0;
    }

    /// Brings column j into the open epoch; if it carries deferred weight,
    /// records (j, c_j, slot of k_j) for the blocks' U_j += c_j R'_{k_j}.
    #[inline]
    fn catch_up(&mut self, j: u32, out: &mut Folds) {
        let Entry { coef: c, epoch: k } = self.entries[j as usize];
        if k == self.cur {
            return;
        }
        let coef = if c != 0.0 {
            out.push(j, c, slot(k));
            c * self.pi(k)
        } else {
            c
        };
        self.entries[j as usize] = Entry {
            coef,
            epoch: self.cur,
        };
    }

    /// Nonzero entries of e.
    pub fn nnz(&self) -> usize {
        self.entries()
            .filter(|e| e.coef != 0.0 && self.pi(e.epoch) != 0.0)
            .count()
    }

    /// Column j's entry.
    pub fn entry(&self, j: usize) -> Entry {
        match self.live.binary_search(&(j as u32)) {
            Ok(n) => Entry {
                coef: self.live_coef[n],
                epoch: self.cur,
            },
            _ => self.entries[j],
        }
    }

    /// Every column's entry, in column order.
    pub fn entries(&self) -> impl Iterator<Item = Entry> + '_ {
        let mut live = self.live.iter().zip(&self.live_coef).peekable();
        self.entries.iter().enumerate().map(move |(j, &e)| {
            match live.next_if(|&(&l, _)| l as usize == j) {
                Some((_, &coef)) => Entry {
                    coef,
                    epoch: self.cur,
                },
                None => e,
            }
        })
    }

    /// Columns of the trace.
    pub fn features(&self) -> usize {
        self.entries.len()
    }

    /// Takes a saved trace over: every column off it in epoch `cur` but
    /// those of `idx` (coefficients `coef`, epochs `epoch`).
    pub fn load(&mut self, idx: &[u32], coef: &[f64], epoch: &[u64], cur: u64) {
        self.live.clear();
        self.live_coef.clear();
        self.entries.iter_mut().for_each(|e| {
            *e = Entry {
                coef: 0.0,
                epoch: cur,
            }
        });
        for ((&j, &coef), &epoch) in idx.iter().zip(coef).zip(epoch) {
            self.entries[j as usize] = Entry { coef, epoch };
        }
        self.cur = cur;
    }

    /// Writes the live columns' coefficients back into their entries.
    fn flush_live(&mut self) {
        for (&j, &coef) in self.live.iter().zip(&self.live_coef) {
            self.entries[j as usize] = Entry {
                coef,
                epoch: self.cur,
            };
        }
        self.live.clear();
        self.live_coef.clear();
    }

    /// Brings x_{t+1}'s columns into the open epoch and makes them the live
    /// ones, their coefficients in `live_coef` (in x_{t+1}'s order): a live
    /// column that stays keeps its c_j, one that leaves is written back, one
    /// that enters is caught up. Returns x̂ = sum of their c_j, in x_{t+1}'s
    /// order. Where the live columns are not x_t (written back since, or no
    /// `change` given), every column of x_{t+1} is caught up.
    fn enter(&mut self, x_next: &[u32], change: Option<Change<'_>>, lazy: &mut Folds) -> f64 {
        let mut next = std::mem::take(&mut self.next_coef);
        next.clear();
        match change.filter(|c| !self.live.is_empty() && self.live == c.x) {
            Some(c) => {
                let cur = self.cur;
                // The entries are scattered: each is asked for a few ahead.
                for (n, &k) in c.left_at.iter().enumerate() {
                    if let Some(&l) = c.left.get(n + AHEAD) {
                        prefetch_column(&self.entries, 1, l);
                    }
                    let k = k as usize;
                    self.entries[self.live[k] as usize] = Entry {
                        coef: self.live_coef[k],
                        epoch: cur,
                    };
                }
                let live = &self.live_coef;
                next.extend(
                    c.from
                        .iter()
                        .map(|&k| live.get(k as usize).copied().unwrap_or(0.0)),
                );
                for (n, (&i, &j)) in c.entered_at.iter().zip(c.entered).enumerate() {
                    if let Some(&l) = c.entered.get(n + AHEAD) {
                        prefetch_column(&self.entries, 1, l);
                    }
                    self.catch_up(j, lazy);
                    next[i as usize] = self.entries[j as usize].coef;
                }
            }
            None => {
                self.flush_live();
                for &j in x_next {
                    self.catch_up(j, lazy);
                    next.push(self.entries[j as usize].coef);
                }
            }
        }
        self.live.clear();
        self.live.extend_from_slice(x_next);
        self.next_coef = std::mem::replace(&mut self.live_coef, next);
        self.live_coef.iter().fold(0.0, |s, &c| s + c)
    }

    /// The trace of an episode's start, `add` on every feature of x_0. The
    /// open epoch ends carrying nothing into the next (a cut, as by rho = 0),
    /// so only x_0's columns are brought into the new epoch now; the rest
    /// catch up when next active, as after any cut. The blocks then apply, in
    /// order, `evict` (room in the ring), `cut` (the ring's update) and `lazy`
    /// (x_0's columns): O(m d), whatever the trace's length.
    pub fn restart(
        &mut self,
        x: &[u32],
        add: f64,
        evict: &mut Folds,
        cut: &mut Vec<(u32, f64)>,
        lazy: &mut Folds,
    ) {
        evict.clear();
        lazy.clear();
        self.flush_live();
        self.make_room(evict);
        self.close(0.0, cut);
        self.scale = 1.0;
        for &j in x {
            self.catch_up(j, lazy);
            self.entries[j as usize].coef = add;
        }
    }

    /// Keeps room in the ring for two closes this step: when it is nearly full,
    /// brings every column of the older half into the open epoch.
    fn make_room(&mut self, out: &mut Folds) {
        if self.cur - self.oldest + 2 <= MAX_CLOSED {
            return;
        }
        self.flush_live();
        let keep = self.cur - EPOCHS / 2;
        for j in 0..self.entries.len() {
            if self.entries[j].epoch < keep {
                self.catch_up(j as u32, out);
            }
        }
        self.oldest = keep;
    }
}

/// Columns to bring into the open epoch: U_j += coef R'_slot.
#[derive(Clone, Debug, Default)]
pub(crate) struct Folds {
    pub cols: Vec<u32>,
    pub coef: Vec<f64>,
    pub slots: Vec<u32>,
    /// The largest |coef| (a bound for the blocks' checks).
    pub coef_max: f64,
}

impl Folds {
    /// Makes these folds `other`'s, in the buffers they have.
    pub fn copy_from(&mut self, other: &Folds) {
        self.cols.clone_from(&other.cols);
        self.coef.clone_from(&other.coef);
        self.slots.clone_from(&other.slots);
        self.coef_max = other.coef_max;
    }

    pub fn clear(&mut self) {
        self.cols.clear();
        self.coef.clear();
        self.slots.clear();
        self.coef_max = 0.0;
    }

    /// Adds column j with coefficient c on row `slot`.
    pub fn push(&mut self, j: u32, c: f64, slot: u32) {
        self.cols.push(j);
        self.coef.push(c);
        self.slots.push(slot);
        self.coef_max = if c.is_nan() {
            f64::INFINITY
        } else {
            self.coef_max.max(c.abs())
        };
    }
}

impl Advance<'_> {
    pub fn deferred(&self, tr: &mut EpochTrace, plan: &mut Plan, rebase_below: f64) {
        let (x, x_next, sig) = (self.x, self.x_next, self.sig);
        let beta = sig.gamma * sig.lambda;
        tr.make_room(&mut plan.evict);
        let mut p = tr.scale;
        if sig.rho == 0.0 {
            tr.flush_live();
            tr.close(0.0, &mut plan.cut);
            tr.scale = 1.0;
            p = 0.0;
        } else if sig.rho != 1.0 {
            tr.scale *= sig.rho;
            p = tr.scale;
        }
        let x_hat = tr.enter(x_next, self.change, &mut plan.lazy);
        plan.p = p;
        plan.x_hat = x_hat;
        plan.ex = p * x_hat;
        let increment = self.increment(beta, plan.ex);
        let p_next = tr.scale * beta;
        plan.fold = beta == 0.0 || p_next < rebase_below || p_next > 1.0 / rebase_below;
        plan.runs = self.rule == TraceRule::Accumulating && !x_next.is_empty();
        if plan.fold {
            // Pass 2 folds x_{t+1} (U += ê ⊗ S) and the epoch closes; x_{t+1}
            // starts the next one holding e_{t+1} itself (P = 1).
            plan.fold_cols.extend_from_slice(x_next);
            plan.fold_a.extend_from_slice(&tr.live_coef);
            if self.rule == TraceRule::Dutch {
                plan.cols.extend_from_slice(x);
                plan.a.resize(x.len(), 0.0);
                plan.b.resize(x.len(), 1.0);
            }
            // The live columns are in the open epoch, the new one after this.
            tr.close(p_next, &mut plan.close);
            for c in &mut tr.live_coef {
                let d = *c * p_next;
                *c = d + increment(d);
            }
            tr.scale = 1.0;
        } else {
            // ê_j += Δ_j on x_{t+1}; W stays fixed if U_j -= Δ_j S there.
            plan.scratch.clear();
            // Accumulating and dutch increments are the same on every column.
            if self.rule == TraceRule::Replacing {
                for c in &mut tr.live_coef {
                    let delta = increment(p_next * *c) / p_next;
                    plan.scratch.push(-delta as f32);
                    *c += delta;
                }
            } else {
                let delta = increment(0.0) / p_next;
                plan.scratch.resize(x_next.len(), -delta as f32);
                tr.live_coef.iter_mut().for_each(|c| *c += delta);
            }
            tr.scale = p_next;
            if self.rule == TraceRule::Dutch {
                merge_cols(
                    x_next,
                    &plan.scratch,
                    x,
                    &mut plan.cols,
                    &mut plan.a,
                    &mut plan.b,
                );
            } else {
                plan.cols.extend_from_slice(x_next);
                plan.a.extend_from_slice(&plan.scratch);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::horde::stream::Changes;
    use crate::horde::trace::Signals;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    const FEATURES: usize = 40;

    /// e_j in true units: P c_j π(k_j).
    fn value(tr: &EpochTrace, j: usize) -> f64 {
        let e = tr.entry(j);
        tr.scale * e.coef * tr.pi(e.epoch)
    }

    /// The deferred accumulating trace against the textbook one, e <- rho e
    /// then e <- gamma lambda e + x_{t+1}, held densely: with the step's
    /// change given (the live columns read and written where they enter
    /// and leave) and, on a third of the steps, not given (every column of
    /// x_{t+1} caught up); through cuts (rho = 0), off-policy scales,
    /// gamma lambda = 0 and epochs closing every few steps.
    #[test]
    fn entering_and_leaving_columns_keep_the_textbook_trace_with_or_without_the_change() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut dense = vec![0.0f64; FEATURES];
        let (mut tr, mut plan, mut changes) = (
            EpochTrace::new(FEATURES),
            Plan::default(),
            Changes::default(),
        );
        let mut x: Vec<u32> = Vec::new();
        let (mut given, mut cut_after) = (0, 0);
        for step in 0..3000 {
            let mut x_next: Vec<u32> = x
                .iter()
                .copied()
                .filter(|_| rng.random_range(0.0..1.0) < 0.8)
                .collect();
            while x_next.len() < 8 {
                let j = rng.random_range(0..FEATURES as u32);
                if !x_next.contains(&j) {
                    x_next.push(j);
                }
            }
            x_next.sort_unstable();
            let rho = match rng.random_range(0..20) {
                0 => 0.0,
                1..=5 => rng.random_range(0.2..1.8),
                _ => 1.0,
            };
            let gamma = if rng.random_range(0..15) == 0 {
                0.0
            } else {
                0.9
            };
            let sig = Signals {
                gamma,
                lambda: 0.8,
                rho,
            };
            changes.find(&x, &x_next);
            let change = (step % 3 != 0).then(|| changes.of(&x));
            given += usize::from(change.is_some() && !x.is_empty() && rho != 0.0);
            cut_after += usize::from(change.is_some() && rho == 0.0);
            plan.clear(0.0, None);
            let advance = Advance {
                rule: TraceRule::Accumulating,
                x: &x,
                x_next: &x_next,
                change,
                sig,
                alpha_next: 0.0,
            };
            advance.deferred(&mut tr, &mut plan, 0.3);
            dense.iter_mut().for_each(|e| *e *= rho);
            let ex: f64 = x_next.iter().map(|&j| dense[j as usize]).sum();
            assert!(
                (plan.ex - ex).abs() <= 1e-9 * (1.0 + ex.abs()),
                "step {step}: e.x' {} vs {ex}",
                plan.ex
            );
            dense.iter_mut().for_each(|e| *e *= gamma * 0.8);
            x_next.iter().for_each(|&j| dense[j as usize] += 1.0);
            for (j, &e) in dense.iter().enumerate() {
                let got = value(&tr, j);
                assert!(
                    (got - e).abs() <= 1e-9 * (1.0 + e.abs()),
                    "step {step}, column {j}: {got} vs {e}"
                );
            }
            x = x_next;
        }
        assert!(
            given > 1500 && cut_after > 50,
            "{given} steps given the change, {cut_after} cuts"
        );
    }
}
