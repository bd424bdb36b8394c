//! A block of a group's demons and its part of the batched step.
//!
//! A block's weights are feature-major: for each feature, its demons'
//! weights are contiguous, so that the step's three passes are vertical
//! operations over the block's demons:
//!
//! 1. pass 1: v'_i = sum over active j of W[j][i] (a vertical sum of m columns);
//! 2. per demon: delta_i, the weight-change vectors A (and B for true online);
//! 3. pass 2: for each planned column j, W[j] += a_j A + b_j B (an axpy).

use super::columns::Columns;
pub(crate) use super::group::Member;
use super::group::{Epochs, GroupView};
use super::gtd::Gtd;
use super::half;
use super::kernels;
use super::lanes::{LaneStep, Lanes, lanes_delta, lanes_update};
use super::rounding::{
    F16_MAX, Rounder, WeightStore, check_f16_range, f16_nearest, f16_to_f32, f32_to_f16,
};
use super::runs::Runs;
use super::stream::Change;
use super::trace::{EPOCHS, Entry, EpochTrace, Folds, max_abs, slot};
use crate::learn::{Learner, StepSize};
use crate::question::Cumulant;

/// A block of a group's demons: weights feature-major, a column of `stride`
/// lanes per feature, the first `len` of them the demons'.
pub(crate) struct Block {
    pub ids: Vec<usize>,
    /// Demons.
    pub len: usize,
    /// Lanes of a column (see [`stride`]): the lanes past `len` hold zeros
    /// in every array the kernels read, so they stay zero and cost no result.
    pub stride: usize,
    /// U (deferred) or W (direct), `features * stride`, feature-major (empty
    /// for the f16 store).
    pub w: Columns,
    /// The same as f16 bit patterns, for the f16 store (empty otherwise).
    pub w16: Columns<u16>,
    /// The weights are held in f16 (`w16`), written through [`super::half`].
    pub half: bool,
    /// Cached prediction W_t . x_t.
    pub v: Vec<f64>,
    /// w_{t-1} . x_t (true online).
    pub v_old: Vec<f64>,
    /// Deferred weight scalars.
    pub s: Vec<f64>,
    /// Deferred: R'_k of each closed live epoch k, `stride` at slot k % EPOCHS.
    pub r: Vec<f64>,
    pub alpha: Vec<f64>,
    pub per_active: Vec<bool>,
    /// GTD(lambda) groups only: the secondary weights and their step.
    pub gtd: Option<Gtd>,
    pub cumulant: Vec<Cumulant>,
    pub terminal: Vec<Cumulant>,
    /// Exponential averages of delta and delta^2 (UDE).
    pub delta_mean: Vec<f64>,
    pub delta_sq: Vec<f64>,
    /// The step at which the demon's prediction or TD error first became non-finite.
    pub nonfinite: Vec<Option<u64>>,
    /// The latest TD error delta_t.
    pub delta: Vec<f64>,
    pub acc: Vec<f64>,
    pub a32: Vec<f32>,
    pub b32: Vec<f32>,
    /// Lanes a kernel could not store a weight for this step (see `kernels`).
    pub bad: Vec<u32>,
    /// A column widened to f32 while the f16 kernels write it (f16 store only).
    pub wide: Vec<f32>,
    /// A bound on the magnitude of every stored weight (W or U, and H) of
    /// the demons still learning, the only weights a write changes (a frozen
    /// demon's updates are 0): a write is checked only when its changes
    /// could carry one past the limit.
    pub w_max: f64,
    /// A bound on the magnitude of the live rows R' (deferred groups).
    pub r_max: f64,
    /// A demon froze since the block last looked.
    pub froze: bool,
    /// The columns whose uniform pass-2 writes wait (see [`super::runs`]).
    pub(crate) runs: Runs,
    /// The emulated 16-bit store's rounding, if the weights are held so.
    pub rounder: Option<Rounder>,
    /// Demons frozen (those with `nonfinite` set).
    pub frozen: usize,
    /// Demons frozen since the block was made (a thawed one stays counted),
    /// and that count when `w_max` was last measured from the weights.
    freezes: (u64, u64),
    /// alpha_t of each demon for `alpha_for` active features.
    alpha_now: Vec<f64>,
    alpha_for: Option<usize>,
    /// This step's c + (1 - gamma) z, A and B of each demon (`learn_all`).
    cz: Vec<f64>,
    ta: Vec<f64>,
    tb: Vec<f64>,
}

/// Lanes of a column for a block of `len` demons: `len` rounded up to a
/// whole number of 64-byte lines of f32 (16 lanes), so that every column
/// starts on a line and the kernels' vector loops have no scalar tail, where
/// that adds at most an eighth (blocks of 128 demons or more); `len` itself
/// below. On nexting at 100,000 demons, blocks of 1,136 demons (whole lines)
/// had bound ratios 4 to 9% lower than blocks of 1,111 and 1,112.
pub(crate) fn stride(len: usize) -> usize {
    if len >= 128 {
        len.next_multiple_of(16)
    } else {
        len
    }
}

/// The bound below which a write need not be checked: the limit, less room
/// for the rounding of the f32 arithmetic.
const UNCHECKED_BELOW: f64 = kernels::WEIGHT_LIMIT as f64 * (1.0 - 1.0 / (1u64 << 20) as f64);

/// `bad`, for the kernels to check a write whose changes are at most
/// `change` in magnitude, if that could carry a weight past the bound
/// `w_max`; otherwise None (the plain write), with the bound raised by `change`.
pub(crate) fn checked<'a>(
    w_max: &mut f64,
    bad: &'a mut [u32],
    change: f64,
) -> Option<&'a mut [u32]> {
    let next = *w_max + change;
    if next <= UNCHECKED_BELOW {
        *w_max = next;
        None
    } else {
        // Checked writes keep every weight within the limit.
        *w_max = kernels::WEIGHT_LIMIT as f64;
        Some(bad)
    }
}

impl StepInput<'_> {
    /// A clock for a timed pass (None otherwise: the step reads no clock).
    pub(crate) fn clock(&self) -> Option<std::time::Instant> {
        self.phases.map(|_| std::time::Instant::now())
    }

    /// In a timed pass, adds the time since `clock` to `part` and restarts it.
    pub(crate) fn lap(
        &self,
        clock: &mut Option<std::time::Instant>,
        part: fn(&super::StepPhases) -> &std::sync::atomic::AtomicU64,
    ) {
        if let (Some(phases), Some(since)) = (self.phases, clock.as_mut()) {
            phases.lap(since, part);
        }
    }
}

/// Everything a block reads during a step.
pub(crate) struct StepInput<'a> {
    /// x_t, as weight columns.
    pub x: &'a [u32],
    /// x_{t+1}, as weight columns.
    pub x_next: &'a [u32],
    /// The columns that leave and enter between them, if the step has them.
    pub change: Option<Change<'a>>,
    /// |x_t|, for per-active step sizes.
    pub active_now: usize,
    /// S_{t+1}, for the cumulants.
    pub observation: &'a [f64],
    /// Index of this step (for diagnostics).
    pub step: u64,
    /// Rate of the UDE averages.
    pub ude_rate: f64,
    /// Where to add the time of each part of the step (a timed pass only).
    pub phases: Option<&'a super::StepPhases>,
}

impl Block {
    /// A block of `members` over `features` columns, with GTD(lambda)'s
    /// secondary weights if `gtd`, the deferred method's ring if `deferred`,
    /// and its weights in f16 if `half` (never with `gtd`).
    pub fn new(
        members: Vec<Member>,
        features: usize,
        gtd: bool,
        deferred: bool,
        half: bool,
    ) -> Self {
        let len = members.len();
        let half = half && !gtd;
        // GTD's own buffers are per demon: its blocks are not padded.
        let lanes = if gtd { len } else { stride(len) };
        let (n32, n16) = if half {
            (0, features * lanes)
        } else {
            (features * lanes, 0)
        };
        let mut block = Block {
            gtd: gtd.then(|| Gtd::new(&members, features)),
            ids: Vec::with_capacity(len),
            len,
            stride: lanes,
            w: Columns::zeroed(n32),
            w16: Columns::zeroed(n16),
            half,
            v: vec![0.0; len],
            v_old: vec![0.0; len],
            s: vec![0.0; lanes],
            r: vec![0.0; if deferred { EPOCHS as usize * lanes } else { 0 }],
            alpha: Vec::with_capacity(len),
            per_active: Vec::with_capacity(len),
            cumulant: Vec::with_capacity(len),
            terminal: Vec::with_capacity(len),
            delta_mean: vec![0.0; len],
            delta_sq: vec![0.0; len],
            nonfinite: vec![None; len],
            delta: vec![0.0; len],
            acc: vec![0.0; lanes],
            a32: vec![0.0; lanes],
            b32: vec![0.0; lanes],
            bad: vec![0; lanes],
            wide: vec![0.0; if half { lanes } else { 0 }],
            w_max: 0.0,
            r_max: 0.0,
            froze: false,
            runs: Runs::default(),
            rounder: None,
            frozen: 0,
            freezes: (0, 0),
            alpha_now: vec![0.0; len],
            alpha_for: None,
            cz: vec![0.0; len],
            ta: vec![0.0; len],
            tb: vec![0.0; len],
        };
        for m in members {
            block.ids.push(m.id);
            let (base, per_active) = match m.step_size {
                StepSize::Fixed(a) => (a, false),
                StepSize::PerActive(a) => (a, true),
            };
            block.alpha.push(base);
            block.per_active.push(per_active);
            block.cumulant.push(m.cumulant);
            block.terminal.push(m.terminal);
        }
        if half {
            block.round_to(WeightStore::F16);
            // Every f16 write is checked: the bound never spares one.
            block.w_max = f64::INFINITY;
        }
        block
    }

    /// Rounds every write from now on to `store` (none for f32), seeded by
    /// the block's first demon.
    pub(crate) fn round_to(&mut self, store: WeightStore) {
        self.flush_runs();
        let seed = self.ids.first().map_or(0, |&id| id as u64);
        self.rounder = Rounder::new(store, seed);
    }

    /// The writes that follow belong to horde step `step` (an episode's start if `start`).
    pub(crate) fn writes_at(&mut self, step: u64, start: bool) {
        if let Some(r) = &mut self.rounder {
            r.at(step, start);
        }
    }

    /// The next writing pass of the f16 store (or of an emulated rounding).
    fn next_pass(&mut self) -> u64 {
        self.rounder.as_mut().map_or(0, Rounder::next_pass)
    }

    /// The weight of lane `slot` on column `j`, as stored (U for deferred groups).
    pub(crate) fn weight(&self, j: usize, slot: usize) -> f32 {
        let k = j * self.stride + slot;
        if self.half {
            f16_to_f32(self.w16[k])
        } else {
            self.w[k]
        }
    }

    /// Every stored weight of the demons, as f32, column after column (for
    /// checkpoints: `len` per column, whatever the stride).
    pub(crate) fn stored_weights(&self) -> std::borrow::Cow<'_, [f32]> {
        let (len, stride) = (self.len, self.stride);
        if self.half {
            let demons = self.w16.chunks_exact(stride).flat_map(|c| &c[..len]);
            std::borrow::Cow::Owned(demons.map(|&h| f16_to_f32(h)).collect())
        } else if stride == len {
            std::borrow::Cow::Borrowed(&self.w)
        } else {
            let demons = self.w.chunks_exact(stride).flat_map(|c| &c[..len]);
            std::borrow::Cow::Owned(demons.copied().collect())
        }
    }

    /// Columns (features) of the block.
    pub(crate) fn features(&self) -> usize {
        let stored = if self.half {
            self.w16.len()
        } else {
            self.w.len()
        };
        stored / self.stride.max(1)
    }

    /// Number of stored weights of the demons (`features * len`).
    pub(crate) fn stored_len(&self) -> usize {
        self.features() * self.len
    }

    /// Takes stored weights back from f32 values as [`stored_weights`](Self::stored_weights)
    /// gives them (rounded to the nearest f16 for the f16 store, exact for
    /// values it wrote); any beyond its range is refused.
    pub(crate) fn set_stored_weights(&mut self, values: &[f32]) -> crate::error::Result<()> {
        let (len, stride) = (self.len, self.stride);
        if !self.half {
            for (c, v) in self
                .w
                .chunks_exact_mut(stride)
                .zip(values.chunks_exact(len.max(1)))
            {
                c[..len].copy_from_slice(v);
            }
            return Ok(());
        }
        check_f16_range(values)?;
        for (c, v) in self
            .w16
            .chunks_exact_mut(stride)
            .zip(values.chunks_exact(len.max(1)))
        {
            for (h, &v) in c.iter_mut().zip(v) {
                *h = f32_to_f16(f16_nearest(v));
            }
        }
        Ok(())
    }

    /// Faults every page of the stored weights in.
    pub(crate) fn make_resident(&mut self) {
        self.w.make_resident();
        self.w16.make_resident();
    }

    /// Writes every run's waiting writes ([`super::runs`]): U is then as the two passes leave it.
    pub(crate) fn flush_runs(&mut self) {
        self.runs.flush(&mut self.w);
    }

    /// Zeroes one demon's weights and state and thaws it.
    pub fn reset(&mut self, slot: usize, features: usize) {
        self.runs
            .settle_lane(&mut self.w, slot, kernels::WEIGHT_LIMIT);
        let stride = self.stride;
        for j in 0..features {
            if self.half {
                self.w16[j * stride + slot] = 0;
            } else {
                self.w[j * stride + slot] = 0.0;
            }
        }
        if let Some(gtd) = &mut self.gtd {
            for j in 0..features {
                gtd.h[j * stride + slot] = 0.0;
            }
            gtd.g[slot] = 0.0;
        }
        for r in self.r.chunks_exact_mut(stride) {
            r[slot] = 0.0;
        }
        for v in [
            &mut self.v,
            &mut self.v_old,
            &mut self.s,
            &mut self.delta_mean,
            &mut self.delta_sq,
            &mut self.delta,
        ] {
            v[slot] = 0.0;
        }
        if self.nonfinite[slot].take().is_some() {
            self.frozen -= 1;
        }
        self.runs.recount_lane(&self.w, slot);
    }

    /// R'_k of epoch k (deferred groups).
    pub(crate) fn ring(&self, k: u64) -> &[f64] {
        &self.r[slot(k) as usize * self.stride..][..self.len]
    }

    /// alpha_t of the demon at `slot` for a step with `active` active features.
    pub fn alpha_at(&self, slot: usize, active: usize) -> f64 {
        if self.per_active[slot] {
            self.alpha[slot] / active.max(1) as f64
        } else {
            self.alpha[slot]
        }
    }

    /// c + (1 - gamma) z of demon `i` on `observation`: the TD error's part
    /// that does not depend on the weights.
    fn cumulant_term(&self, i: usize, gamma: f64, observation: &[f64]) -> f64 {
        let z = if gamma < 1.0 {
            (1.0 - gamma) * self.terminal[i].eval(observation)
        } else {
            0.0
        };
        self.cumulant[i].eval(observation) + z
    }

    /// delta_t of demon `i` given its v(x_{t+1}), recorded with its UDE
    /// averages: delta = c + (1 - gamma) z + gamma v' - v. A non-finite delta
    /// freezes the demon (see [`contain`](Self::contain)).
    pub(crate) fn td_error(
        &mut self,
        i: usize,
        v_next: f64,
        gamma: f64,
        input: &StepInput<'_>,
    ) -> f64 {
        let delta = self.cumulant_term(i, gamma, input.observation) + gamma * v_next - self.v[i];
        self.delta[i] = delta;
        if !delta.is_finite() {
            self.freeze(i, input.step);
        }
        if self.nonfinite[i].is_none() {
            let r = input.ude_rate;
            self.delta_mean[i] += r * (delta - self.delta_mean[i]);
            self.delta_sq[i] += r * (delta * delta - self.delta_sq[i]);
        }
        delta
    }

    /// Containment, the one rule every learner and trace method follows: a
    /// demon's update is void once its TD error or any coefficient of its
    /// update (in f64 or as the f32 the kernels use) is NaN or infinite, or
    /// a weight a kernel would store is NaN or beyond
    /// [`kernels::WEIGHT_LIMIT`] (f32::MAX / 16). From that step the demon is frozen: its
    /// weights keep their last finite values and take no further update, and
    /// no other demon's numbers change (every kernel is per demon).
    /// `Horde::reset` thaws it.
    ///
    /// Returns `update` if demon `i` learns this step, None if it is frozen.
    pub(crate) fn contain<const N: usize>(
        &mut self,
        i: usize,
        step: u64,
        update: [f64; N],
    ) -> Option<[f64; N]> {
        // One test for all: a NaN or a value beyond f32 makes the sum so.
        let finite = (update.iter().map(|c| c.abs()).sum::<f64>() as f32).is_finite();
        if !finite {
            self.freeze(i, step);
        }
        self.nonfinite[i].is_none().then_some(update)
    }

    /// Freezes demon `i` from `step` on (if it is not frozen already).
    fn freeze(&mut self, i: usize, step: u64) {
        if self.nonfinite[i].is_none() {
            self.nonfinite[i] = Some(step);
            self.froze = true;
            self.frozen += 1;
            self.freezes.0 += 1;
        }
    }

    /// Freezes every demon a kernel could not store a weight for.
    pub(crate) fn freeze_bad(&mut self, step: u64) {
        if self.w_max < UNCHECKED_BELOW {
            return; // no write was checked since the bound was measured: nothing is marked
        }
        for i in 0..self.len {
            if self.bad[i] != 0 {
                self.bad[i] = 0;
                self.freeze(i, step);
            }
        }
    }

    fn sum_columns(&mut self, x: &[u32]) {
        if self.half {
            half::sum_columns(&self.w16, self.stride, x, &mut self.acc, &mut self.a32);
        } else {
            kernels::sum_columns(&self.w, self.stride, x, &mut self.acc, &mut self.a32);
        }
    }

    pub(crate) fn start(&mut self, x: &[u32], step: u64) {
        self.freeze_bad(step);
        if let Some(gtd) = &mut self.gtd {
            kernels::sum_columns(&gtd.h, self.stride, x, &mut self.acc, &mut self.a32);
            gtd.g.copy_from_slice(&self.acc[..self.len]);
        }
        self.sum_columns(x);
        self.v.copy_from_slice(&self.acc[..self.len]);
        self.v_old.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Rounds the columns just written to the block's store (a no-op for f32).
    fn round(&mut self, cols: &[u32]) {
        if let Some(r) = &mut self.rounder {
            r.round(&mut self.w, self.stride, cols);
        }
    }

    /// U_j += c_j R'_k over columns of closed epochs (deferred groups).
    pub(crate) fn catch_up(&mut self, f: &Folds) {
        if !f.cols.is_empty() && self.half {
            let pass = self.next_pass();
            half::fold_rows(
                &mut self.w16,
                self.stride,
                &f.cols,
                &f.coef,
                &f.slots,
                &self.r,
                pass,
                &mut self.bad,
                &mut self.wide,
            );
        } else if !f.cols.is_empty() {
            let change = f.coef_max * self.r_max;
            let bad = checked(&mut self.w_max, &mut self.bad, change);
            kernels::fold_rows(
                &mut self.w,
                self.stride,
                &f.cols,
                &f.coef,
                &f.slots,
                &self.r,
                bad,
            );
            self.round(&f.cols);
        }
    }

    /// A deferred group's work before pass 1 (of a step or an episode's
    /// start): the evicted columns, the cut's ring update, then the columns
    /// brought into the open epoch.
    pub(crate) fn enter_epoch(&mut self, plan: &super::trace::Plan) {
        self.catch_up(&plan.evict);
        self.close_epoch(&plan.cut);
        self.catch_up(&plan.lazy);
    }

    /// Closes the open epoch: R'_k += π(k, cur) S for the live epochs in
    /// `ring` (the closing one last, where R' = S), then S = 0.
    fn close_epoch(&mut self, ring: &[(u32, f64)]) {
        let stride = self.stride;
        let Some((&(last, _), older)) = ring.split_last() else {
            return;
        };
        let mut r_max = max_abs(&self.s);
        for &(k, pi) in older {
            let r = &mut self.r[k as usize * stride..][..stride];
            for (r, &s) in r.iter_mut().zip(&self.s) {
                *r += pi * s;
            }
            r_max = r_max.max(max_abs(r));
        }
        self.r_max = r_max;
        self.r[last as usize * stride..][..stride].copy_from_slice(&self.s);
        self.s.iter_mut().for_each(|s| *s = 0.0);
    }

    /// One step of this block's demons with the group's plan: through runs
    /// where the step allows ([`super::runs`]), otherwise in two passes.
    pub fn step(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        if view.learner == Learner::Gtd {
            self.step_gtd(view, input);
            return;
        }
        let plan = view.plan;
        let deferred = !matches!(view.epochs, Epochs::Direct);
        let runs = !self.half && self.rounder.is_none();
        if runs && plan.runs && plan.cut.is_empty() {
            match deferred {
                true => self.step_incremental(view, input),
                false => self.step_incremental_direct(view, input),
            }
            return;
        }
        self.flush_runs();
        self.writes_at(input.step, false);
        let mut clock = input.clock();
        if deferred {
            self.enter_epoch(plan);
            self.freeze_bad(input.step);
            input.lap(&mut clock, |p| &p.epochs);
        }
        self.sum_columns(input.x_next);
        input.lap(&mut clock, |p| &p.pass1);
        let dutch = view.learner == Learner::TrueOnline;
        let k = LaneStep::new(plan, view.sig.gamma, input.ude_rate, dutch, deferred);
        let (mut a_max, b_max, s_max) = self.learn(k, input);
        if deferred && !plan.fold {
            // Pass 2 moves S into U on the trace's changed columns.
            for (a, &s) in self.a32.iter_mut().zip(&self.s) {
                *a = s as f32;
            }
            a_max = s_max;
        }
        input.lap(&mut clock, |p| &p.per_demon);
        let change = plan.a_max * a_max + plan.b_max * b_max;
        if self.half {
            self.pass2_half(plan);
            input.lap(&mut clock, |p| &p.pass2);
            if plan.fold {
                self.close_epoch(&plan.close);
            }
            self.after_step(view, input, clock);
            return;
        }
        let bad = checked(&mut self.w_max, &mut self.bad, change);
        if plan.b.is_empty() {
            kernels::axpy(
                &mut self.w,
                self.stride,
                &plan.cols,
                &plan.a,
                &self.a32,
                bad,
            );
        } else {
            kernels::axpy2(
                &mut self.w,
                self.stride,
                &plan.cols,
                (&plan.a, &self.a32),
                (&plan.b, &self.b32),
                bad,
            );
        }
        self.round(&plan.cols);
        if plan.fold {
            let change = plan.fold_max * s_max;
            let bad = checked(&mut self.w_max, &mut self.bad, change);
            kernels::fold(
                &mut self.w,
                self.stride,
                &plan.fold_cols,
                &plan.fold_a,
                &self.s,
                bad,
            );
            self.round(&plan.fold_cols);
            input.lap(&mut clock, |p| &p.pass2);
            self.close_epoch(&plan.close);
        }
        input.lap(&mut clock, |p| &p.pass2);
        self.after_step(view, input, clock);
    }

    /// A deferred accumulating step as runs ([`super::runs`]): pass 1 reads
    /// the columns entering x_{t+1} and writes those leaving it; pass 2 adds
    /// to Q, or folds x_{t+1} with its waiting writes when the epoch closes.
    fn step_incremental(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        let plan = view.plan;
        let mut clock = input.clock();
        // The epochs' folds write columns of their own.
        for &j in plan.evict.cols.iter().chain(&plan.lazy.cols) {
            self.runs.settle(&mut self.w, j);
        }
        // The cut is empty; the lazy columns catch up as they enter the runs.
        self.catch_up(&plan.evict);
        self.freeze_bad(input.step);
        input.lap(&mut clock, |p| &p.epochs);
        let lazy = &plan.lazy;
        let bad = match lazy.cols.is_empty() {
            true => None,
            false => checked(&mut self.w_max, &mut self.bad, lazy.coef_max * self.r_max),
        };
        let (w, stride) = (&mut self.w, self.stride);
        let catch_up = (lazy, &self.r[..], bad);
        self.runs.pass1(
            w,
            stride,
            input.x_next,
            input.change,
            &mut self.acc,
            catch_up,
            false,
        );
        input.lap(&mut clock, |p| &p.pass1);
        let k = LaneStep::new(plan, view.sig.gamma, input.ude_rate, false, true);
        let (_, _, s_max) = self.learn(k, input);
        input.lap(&mut clock, |p| &p.per_demon);
        if plan.fold {
            let bad = checked(&mut self.w_max, &mut self.bad, plan.fold_max * s_max);
            let (x, a) = (&plan.fold_cols, &plan.fold_a);
            self.runs.fold(&mut self.w, x, a, &self.s, bad);
            self.close_epoch(&plan.close);
        } else {
            let bad = checked(&mut self.w_max, &mut self.bad, plan.a_max * s_max);
            self.runs.pass2(plan.a[0], &self.s);
            if let Some(bad) = bad {
                self.runs.check(&self.w, kernels::WEIGHT_LIMIT, bad);
            }
        }
        input.lap(&mut clock, |p| &p.pass2);
        self.after_step(view, input, clock);
    }

    /// A direct step whose trace is x_t as runs ([`super::runs`]): pass 1
    /// moves the runs to x_{t+1}, pass 2 adds the step's write to Q and to
    /// the columns that left. A demon frozen by a write it could not store
    /// keeps the weights it had before.
    fn step_incremental_direct(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        let plan = view.plan;
        let mut clock = input.clock();
        let (w, stride) = (&mut self.w, self.stride);
        if !self.runs.hold(input.x) {
            // The step writes x_t: the runs begin there, with nothing waiting.
            self.runs.flush(w);
            let none = (&plan.lazy, &self.r[..], None);
            self.runs
                .pass1(w, stride, input.x, None, &mut self.acc, none, false);
        }
        let none = (&plan.lazy, &self.r[..], None);
        let change = input.change;
        self.runs
            .pass1(w, stride, input.x_next, change, &mut self.acc, none, true);
        input.lap(&mut clock, |p| &p.pass1);
        let k = LaneStep::new(plan, view.sig.gamma, input.ude_rate, false, false);
        let (a_max, _, _) = self.learn(k, input);
        input.lap(&mut clock, |p| &p.per_demon);
        let bad = checked(&mut self.w_max, &mut self.bad, plan.a_max * a_max);
        let checking = bad.is_some();
        self.runs
            .pass2_direct(&mut self.w, plan.a[0], &self.a32, bad);
        if checking {
            self.freeze_bad(input.step);
            for i in 0..self.len {
                if self.nonfinite[i] == Some(input.step) {
                    self.runs.settle_lane(&mut self.w, i, kernels::WEIGHT_LIMIT);
                }
            }
        }
        input.lap(&mut clock, |p| &p.pass2);
        self.after_step(view, input, clock);
    }

    /// The per-demon part of a step: in whole-block passes where no demon is
    /// frozen and every update is finite, otherwise demon by demon. Returns
    /// the largest |A_i|, |B_i| and |S_i|.
    fn learn(&mut self, k: LaneStep, input: &StepInput<'_>) -> (f64, f64, f64) {
        match self.learn_all(k, input) {
            Some(maxes) => maxes,
            None => self.learn_each(k, input),
        }
    }

    /// The per-demon part of a step, demon by demon: delta_i, A_i (and B_i for
    /// true online) and S_i, each demon contained on its own. Returns the
    /// largest |A_i|, |B_i| and |S_i|.
    fn learn_each(&mut self, k: LaneStep, input: &StepInput<'_>) -> (f64, f64, f64) {
        // The largest |A_i|, |B_i| and |S_i| (all finite here), for the write's bound.
        let (mut a_max, mut b_max, mut s_max) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..self.len {
            let v_next = self.acc[i] + k.x_hat * self.s[i];
            let delta = self.td_error(i, v_next, k.gamma, input);
            let (a, b) = if k.dutch {
                let dv = self.v[i] - self.v_old[i];
                (delta + dv, -k.alpha_t * dv)
            } else {
                (self.alpha_at(i, input.active_now) * delta, 0.0)
            };
            // S_i += P a moves W by a e_t (deferred); void, S_i stays as it is.
            let s_next = if k.deferred { self.s[i] + k.p * a } else { 0.0 };
            let (a, b) = match self.contain(i, input.step, [a, b, s_next]) {
                Some([a, b, s_next]) => {
                    self.s[i] = s_next;
                    (a, b)
                }
                None => (0.0, 0.0),
            };
            self.v[i] = v_next + a * k.ex + b * k.overlap;
            self.v_old[i] = v_next;
            self.a32[i] = a as f32;
            self.b32[i] = b as f32;
            a_max = a_max.max(a.abs());
            b_max = b_max.max(b.abs());
            s_max = s_max.max(self.s[i].abs());
        }
        (a_max, b_max, s_max)
    }

    /// [`learn_each`](Self::learn_each) for a block none of whose demons is
    /// frozen, in whole-block passes over its lanes ([`super::lanes`]):
    /// the same arithmetic on every lane, so the same bits. Returns None,
    /// having changed nothing that `learn_each` reads, if a demon's delta or
    /// update is not finite this step (`learn_each` then freezes it).
    fn learn_all(&mut self, k: LaneStep, input: &StepInput<'_>) -> Option<(f64, f64, f64)> {
        if self.frozen > 0 {
            return None;
        }
        if self.alpha_for != Some(input.active_now) {
            for i in 0..self.len {
                self.alpha_now[i] = self.alpha_at(i, input.active_now);
            }
            self.alpha_for = Some(input.active_now);
        }
        // cumulant_term of every demon, in one loop over the two lists.
        let (obs, gamma) = (input.observation, k.gamma);
        let terms = self.cumulant.iter().zip(&self.terminal);
        for (cz, (c, z)) in self.cz.iter_mut().zip(terms) {
            *cz = match gamma < 1.0 {
                true => c.eval(obs) + (1.0 - gamma) * z.eval(obs),
                false => c.eval(obs) + 0.0,
            };
        }
        let n = self.len;
        let lanes = Lanes {
            acc: &self.acc[..n],
            s: &self.s[..n],
            v: &self.v,
            v_old: &self.v_old,
            cz: &self.cz,
            alpha: &self.alpha_now,
        };
        let mut bad = 0;
        lanes_delta(
            &lanes,
            k,
            &mut self.delta,
            &mut self.ta,
            &mut self.tb,
            &mut bad,
        );
        if bad != 0 {
            return None;
        }
        lanes_update(
            k,
            (&self.acc[..n], &self.delta, &self.ta, &self.tb),
            (&mut self.s[..n], &mut self.v, &mut self.v_old),
            (&mut self.a32[..n], &mut self.b32[..n]),
            (&mut self.delta_mean, &mut self.delta_sq),
        );
        Some((max_abs(&self.ta), max_abs(&self.tb), max_abs(&self.s)))
    }

    /// Pass 2 of the f16 store: the same writes as the f32 path, each a
    /// writing pass of its own (as the emulation rounds them).
    fn pass2_half(&mut self, plan: &super::trace::Plan) {
        let pass = self.next_pass();
        if plan.b.is_empty() {
            half::axpy(
                &mut self.w16,
                self.stride,
                &plan.cols,
                &plan.a,
                &self.a32,
                pass,
                &mut self.bad,
                &mut self.wide,
            );
        } else {
            half::axpy2(
                &mut self.w16,
                self.stride,
                &plan.cols,
                (&plan.a, &self.a32),
                (&plan.b, &self.b32),
                pass,
                &mut self.bad,
                &mut self.wide,
            );
        }
        if plan.fold {
            let pass = self.next_pass();
            half::fold(
                &mut self.w16,
                self.stride,
                &plan.fold_cols,
                &plan.fold_a,
                &self.s,
                pass,
                &mut self.bad,
                &mut self.wide,
            );
        }
    }

    /// Freezes what the step's writes could not store, and moves a deferred
    /// group's newly frozen demons' weights into U.
    fn after_step(
        &mut self,
        view: &GroupView<'_>,
        input: &StepInput<'_>,
        mut clock: Option<std::time::Instant>,
    ) {
        self.freeze_bad(input.step);
        match view.epochs {
            Epochs::Now(epochs) => self.settle_frozen(input.step, epochs),
            Epochs::Later => {}
            Epochs::Direct => {
                self.froze = false;
                self.rebound_after_freezing();
            }
        }
        input.lap(&mut clock, |p| &p.epochs);
    }

    /// Once demons have frozen (and a deferred group's have had their
    /// deferred weight moved into U, their S and R' zeroed), measures the
    /// block's bounds again: a diverged demon stops raising them, so its
    /// block's writes go back to unchecked where the others' weights allow
    /// (checked writes cost about a third more step on nexting with one such
    /// demon). The same numbers either way: an unchecked write is one the
    /// bounds show to be storable.
    pub(crate) fn rebound_after_freezing(&mut self) {
        let (freezes, measured) = self.freezes;
        if freezes != measured && !self.half {
            self.freezes.1 = freezes;
            self.measure_bounds();
        }
    }

    /// Moves the deferred weight of the demons frozen at `step` into U, with
    /// `epochs` the group's trace as that step left it.
    pub(crate) fn settle_frozen(&mut self, step: u64, epochs: &EpochTrace) {
        if std::mem::take(&mut self.froze) {
            for i in 0..self.len {
                if self.nonfinite[i] == Some(step) {
                    self.materialize(i, epochs);
                }
            }
            self.rebound_after_freezing();
        }
    }

    /// The part of demon i's weight on column j that the deferred trace
    /// holds: W_j - U_j = c_j S_i in the open epoch, c_j (R'_{k_j} + π(k_j) S_i)
    /// for a column of a closed epoch (which also holds its share of the open one).
    pub fn deferred_share(&self, tr: &EpochTrace, j: usize, i: usize) -> f64 {
        let Entry { coef: c, epoch: k } = tr.entry(j);
        if c == 0.0 {
            0.0
        } else if k == tr.cur {
            c * self.s[i]
        } else {
            c * (self.ring(k)[i] + tr.pi(k) * self.s[i])
        }
    }

    /// Moves demon i's deferred weight into U (U_j += its
    /// [`deferred_share`](Self::deferred_share) over the trace) and zeroes its S
    /// and R': a demon frozen this way keeps exactly these f32 weights, since
    /// every later update of U scales its zero S. O(n), once per frozen demon.
    fn materialize(&mut self, i: usize, tr: &EpochTrace) {
        let stride = self.stride;
        self.runs.settle_lane(&mut self.w, i, kernels::WEIGHT_LIMIT);
        for j in 0..tr.features() {
            let share = self.deferred_share(tr, j, i);
            if share == 0.0 {
                continue;
            }
            let k = j * stride + i;
            let moved = (f64::from(self.weight(j, i)) + share) as f32;
            // The kernels' rule: a weight beyond the limit keeps its last value.
            if self.half {
                let moved = f16_nearest(moved);
                if moved.abs() <= F16_MAX {
                    self.w16[k] = f32_to_f16(moved);
                }
            } else if moved.abs() <= kernels::WEIGHT_LIMIT {
                // No write changes this weight again: `w_max` need not cover it.
                self.w[k] = moved;
            }
        }
        self.s[i] = 0.0;
        for r in self.r.chunks_exact_mut(stride) {
            r[i] = 0.0;
        }
        self.runs.recount_lane(&self.w, i);
    }
}

impl Block {
    /// Sets the bounds from the weights and rows as they are (after a load,
    /// or once demons froze): `w_max` from the demons still learning, whose
    /// weights alone a write changes (see [`rebound_after_freezing`](Self::rebound_after_freezing)).
    pub(crate) fn measure_bounds(&mut self) {
        if self.half {
            self.w_max = f64::INFINITY;
        } else {
            let learning: Vec<f32> = (0..self.stride)
                .map(|i| f32::from(u8::from(self.nonfinite.get(i) == Some(&None))))
                .collect();
            let largest = |w: &[f32]| {
                w.chunks_exact(self.stride)
                    .map(|col| {
                        col.iter()
                            .zip(&learning)
                            .fold(0.0f32, |m, (&w, &l)| m.max((w * l).abs()))
                    })
                    .fold(0.0f32, f32::max)
            };
            let h = self.gtd.as_ref().map_or(0.0, |g| largest(&g.h));
            let runs = self.runs.largest(&self.w, &learning);
            self.w_max = f64::from(largest(&self.w).max(h).max(runs));
        }
        self.r_max = max_abs(&self.r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// A block of `n` demons in a random state.
    fn block(seed: u64, n: usize) -> Block {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let members = (0..n)
            .map(|id| Member {
                id,
                cumulant: if id % 3 == 0 {
                    Cumulant::Sensor(id % 4)
                } else {
                    Cumulant::Above {
                        sensor: id % 4,
                        threshold: 0.5,
                    }
                },
                terminal: Cumulant::Constant(id as f64 / 10.0),
                step_size: if id % 2 == 0 {
                    StepSize::Fixed(0.1)
                } else {
                    StepSize::PerActive(0.3)
                },
                secondary_step_size: StepSize::Fixed(0.0),
            })
            .collect();
        let mut b = Block::new(members, 8, false, true, false);
        for v in [
            &mut b.acc,
            &mut b.s,
            &mut b.v,
            &mut b.v_old,
            &mut b.delta_mean,
            &mut b.delta_sq,
        ] {
            v[..n]
                .iter_mut()
                .for_each(|x| *x = rng.random_range(-2.0..2.0));
        }
        b
    }

    /// The whole-block pass against the demon-by-demon one (the code every
    /// frozen block runs, and the per-demon reference's arithmetic): the same
    /// bits in every number a step leaves, for TD and true online, deferred
    /// and direct, in a block of 37 demons (a vector's tail) and one of 150
    /// (padded to 160 lanes, whose padding stays zero); and a NaN in one
    /// demon's update leaves the whole-block pass with nothing changed that
    /// the demon-by-demon pass reads.
    #[test]
    fn the_whole_block_pass_leaves_the_bits_of_the_demon_by_demon_pass() {
        let observation = [0.3, 0.7, 0.1, 0.9];
        let input = StepInput {
            x: &[],
            x_next: &[],
            change: None,
            active_now: 5,
            observation: &observation,
            step: 3,
            ude_rate: 0.01,
            phases: None,
        };
        let mut plan = super::super::trace::Plan::default();
        (plan.x_hat, plan.p, plan.ex, plan.overlap, plan.alpha_t) = (1.7, 0.6, 0.9, 3.0, 0.05);
        // s, v, v_old, delta, the UDE averages, A and B as f32: the demons' lanes.
        let state = |b: &Block| {
            let n = b.len;
            let all = [
                &b.s[..n],
                &b.v,
                &b.v_old,
                &b.delta,
                &b.delta_mean,
                &b.delta_sq,
            ];
            let mut bits: Vec<u64> = all
                .iter()
                .flat_map(|v| v.iter().map(|x| x.to_bits()))
                .collect();
            bits.extend(
                b.a32[..n]
                    .iter()
                    .chain(&b.b32[..n])
                    .map(|x| u64::from(x.to_bits())),
            );
            bits
        };
        let padding_is_zero = |b: &Block| {
            let n = b.len;
            b.s[n..].iter().all(|&x| x == 0.0)
                && b.a32[n..].iter().chain(&b.b32[n..]).all(|&x| x == 0.0)
        };
        assert_eq!((block(1, 37).stride, block(1, 150).stride), (37, 160));
        for n in [37, 150] {
            for (dutch, deferred, gamma) in
                [(false, true, 0.9), (false, false, 0.0), (true, true, 1.0)]
            {
                let (mut fast, mut each) = (block(1, n), block(1, n));
                let k = LaneStep::new(&plan, gamma, 0.01, dutch, deferred);
                let got = fast.learn_all(k, &input);
                let want = each.learn_each(k, &input);
                let bits = |(a, b, s): (f64, f64, f64)| [a.to_bits(), b.to_bits(), s.to_bits()];
                assert_eq!(got.map(bits), Some(bits(want)), "{n} {dutch} {deferred}");
                assert_eq!(state(&fast), state(&each), "{n} {dutch} {deferred}");
                assert!(padding_is_zero(&fast) && padding_is_zero(&each));
                assert!(each.nonfinite.iter().all(Option::is_none));
            }
        }
        let (mut fast, mut each) = (block(2, 37), block(2, 37));
        fast.acc[20] = f64::NAN;
        each.acc[20] = f64::NAN;
        // Everything but delta (each pass writes its own) is as it was.
        let without_delta = |mut bits: Vec<u64>| {
            bits.drain(3 * 37..4 * 37);
            bits
        };
        let before = without_delta(state(&fast));
        let k = LaneStep::new(&plan, 0.9, 0.01, false, true);
        assert!(fast.learn_all(k, &input).is_none());
        assert_eq!(without_delta(state(&fast)), before);
        let maxes = fast.learn_each(k, &input);
        assert_eq!(maxes, each.learn_each(k, &input));
        assert_eq!(state(&fast), state(&each));
        assert_eq!(fast.nonfinite[20], Some(3));
        assert_eq!(fast.frozen, 1);
        assert!(
            fast.learn_all(k, &input).is_none(),
            "a frozen block goes demon by demon"
        );
    }

    /// A padded block hands out and takes back its demons' weights only,
    /// column after column, in the f32 and the f16 store; the padding stays zero.
    #[test]
    fn a_padded_block_stores_and_returns_its_demons_weights_only() {
        let (features, n) = (7, 150);
        for half in [false, true] {
            let members = (0..n).map(|id| Member {
                id,
                cumulant: Cumulant::Constant(0.0),
                terminal: Cumulant::Constant(0.0),
                step_size: StepSize::Fixed(0.1),
                secondary_step_size: StepSize::Fixed(0.0),
            });
            let mut b = Block::new(members.collect(), features, false, true, half);
            assert_eq!((b.len, b.stride, b.stored_len()), (n, 160, features * n));
            // Values f16 holds exactly, so that both stores give them back.
            let values: Vec<f32> = (0..features * n).map(|k| (k % 97) as f32 - 48.0).collect();
            b.set_stored_weights(&values).unwrap();
            assert_eq!(&b.stored_weights()[..], &values[..]);
            assert_eq!(b.weight(5, 149), values[5 * n + 149]);
            b.reset(149, features);
            assert_eq!(b.weight(5, 149), 0.0);
            assert_eq!(b.weight(5, 148), values[5 * n + 148]);
            let padding = |k: usize| k % 160 >= n;
            if half {
                assert!(
                    b.w16
                        .iter()
                        .enumerate()
                        .all(|(k, &h)| !padding(k) || h == 0)
                );
            } else {
                assert!(
                    b.w.iter()
                        .enumerate()
                        .all(|(k, &w)| !padding(k) || w == 0.0)
                );
            }
        }
    }

    /// A demon that diverges (alpha = 3 / |x|) drives its block's bound to
    /// the limit, so that every write is checked; once it is frozen, the
    /// bound comes from the demons still learning and the writes are
    /// unchecked again, for every learner and trace method.
    #[test]
    fn a_block_whose_diverged_demon_froze_writes_unchecked_again() {
        use crate::DemonSpec;
        use crate::features::{TileCoderBuilder, TileGroup};
        use crate::horde::{Horde, TraceMethod};
        use crate::learn::{Answer, Learner, Trace};
        use crate::question::Question;
        let coder = TileCoderBuilder::new(3, 4)
            .group(TileGroup::joint(&[(0, 0.0, 1.0, 4), (1, 0.0, 1.0, 4)]))
            .group(TileGroup::single(2, 0.0, 1.0, 6))
            .bias(true)
            .build()
            .unwrap();
        let learners = [
            Learner::Td(Trace::Accumulating),
            Learner::Td(Trace::Replacing),
            Learner::Gtd,
        ];
        let methods = [TraceMethod::DIRECT, TraceMethod::DEFERRED];
        for (learner, method) in learners.into_iter().flat_map(|l| methods.map(|m| (l, m))) {
            let what = format!("{learner:?} {method:?}");
            let build = || {
                let mut b = Horde::builder(coder.clone())
                    .threads(1)
                    .trace_method(method);
                for (k, alpha) in [0.1, 3.0, 0.2].into_iter().enumerate() {
                    let a = StepSize::PerActive(alpha);
                    let answer = match learner {
                        Learner::Gtd => Answer::gtd(0.8, a, StepSize::PerActive(alpha / 10.0)),
                        _ => Answer::td(0.8, a).with_learner(learner),
                    };
                    let q = Question::new(Cumulant::Constant(1.0), 0.9);
                    b.add(DemonSpec::new(format!("demon {k}"), q, answer))
                        .unwrap();
                }
                b.build().unwrap()
            };
            let mut h = build();
            let mut x = 0.37f64;
            let mut next = || {
                x = (x * 3.7 + 0.11).fract();
                [x, (x * 7.3).fract(), (x * 1.9).fract()]
            };
            h.start(&next()).unwrap();
            let (mut checked, mut steps) = (false, 0);
            while h.nonfinite().is_empty() {
                h.step(&next(), false).unwrap();
                checked |= h.groups[0].blocks[0].w_max >= UNCHECKED_BELOW;
                steps += 1;
                assert!(steps < 50_000, "{what}: the demon never froze");
            }
            assert!(checked, "{what}: the writes were never checked");
            assert_eq!(h.nonfinite()[0].0.index(), 1, "{what}");
            for _ in 0..10 {
                h.step(&next(), false).unwrap();
            }
            assert_eq!((h.groups.len(), h.groups[0].blocks.len()), (1, 1), "{what}");
            let w_max = h.groups[0].blocks[0].w_max;
            assert!(w_max < 1e6, "{what}: the bound stays at {w_max}");
            // And so in a horde resumed from a checkpoint of it.
            let path = std::env::temp_dir().join(format!(
                "horde-rebound-{}-{learner:?}-{}.ckpt",
                std::process::id(),
                matches!(method, TraceMethod::Deferred { .. })
            ));
            h.save_checkpoint(&path).unwrap();
            let mut resumed = build();
            let loaded = resumed.load_checkpoint(&path);
            std::fs::remove_file(&path).unwrap();
            loaded.unwrap();
            let w_max = resumed.groups[0].blocks[0].w_max;
            assert!(w_max < 1e6, "{what}: the resumed bound is {w_max}");
        }
    }
}
