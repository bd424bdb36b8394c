//! A group of demons that share one eligibility trace, and its batched update.
//!
//! Demons with the same features, continuation, trace decay, target policy
//! and trace rule have identical traces, so a group keeps one sparse trace
//! and stores its demons' weights feature-major in blocks: for each feature,
//! a block's demons' weights are contiguous. A step is then, per block,
//!
//! 1. pass 1: v'_i = sum over active j of W[j][i] (a vertical sum of m columns);
//! 2. per demon: delta_i, the weight-change vectors A (and B for true online);
//! 3. pass 2: for each planned column j, W[j] += a_j A + b_j B (an axpy);
//!
//! and blocks run in parallel with nothing shared but the read-only plan.
//!
//! Two exact ways to hold the trace:
//!
//! - `Direct`: the trace e itself, sparse; pass 2 runs over every nonzero
//!   trace entry. Exact when entries are dropped only once they are exactly 0.
//! - `Deferred`: e_t = P_t * ê_t and W = U + ê ⊗ S (U stored, S one scalar per
//!   demon). Decaying the trace only scales P; adding the active features
//!   changes ê on those m columns, and keeping W fixed while ê changes means
//!   U_j -= Δê_j S there. The weight update W += A ⊗ e becomes S += P A. A step
//!   costs O(m d) whatever the trace's length. As P shrinks, U's entries grow
//!   like 1/P and cancel, so when P would fall below `rebase_below` (or the
//!   trace is cut by gamma lambda = 0 or rho = 0) the *epoch* ends: S is
//!   kept (as R'_k, below), S restarts at 0 and P at 1.
//!
//!   Folding the old epoch's ê ⊗ S into U at once would touch the whole trace
//!   (thousands of columns) every few steps. Instead each column keeps its
//!   coefficient c_j in the units of the epoch k_j it was last touched in, and
//!   every closed epoch k keeps R'_k = sum over closed epochs l >= k of
//!   π(k, l) S_l, with π(k, l) the product of the closing scales of epochs
//!   k..l-1. Then W_j = U_j + c_j R'_{k_j} for a column of a closed epoch, and
//!   a column is brought into the open epoch (U_j += c_j R'_{k_j}, c_j *=
//!   π(k_j, now)) when it is next active, which the step touches anyway. Only
//!   columns idle for [`EPOCHS`]/2 epochs are ever folded on their own.
//!
//! `Auto` picks per group: `Direct` where the trace never outlives a step
//! (gamma or lambda constant 0, so the trace is x_t and direct costs m columns),
//! `Deferred` elsewhere. GTD(lambda) groups always hold their trace directly.
//!
//! Both produce the same numbers as the per-demon reference up to rounding
//! (`tests/horde_matches_reference.rs`).

use super::columns::Columns;
use super::kernels;
use crate::error::Result;
use crate::learn::{Learner, StepSize, Trace};
use crate::question::{ActionTaken, Cumulant, StateValue, TargetPolicy};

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
    /// The deferred method with its default rebase threshold (1/16: U's entries
    /// grow at most 16-fold, costing 4 of f32's 24 bits before they cancel).
    pub const DEFERRED: TraceMethod = TraceMethod::Deferred {
        rebase_below: 1.0 / 16.0,
    };

    /// The exact direct method.
    pub const DIRECT: TraceMethod = TraceMethod::Direct { threshold: 0.0 };
}

/// Epochs a deferred group keeps at most; when the ring is nearly full, the
/// columns idle since the older half are folded into U.
pub(crate) const EPOCHS: u64 = 32;

/// The most closed epochs a deferred trace holds besides the open one
/// (`cur - oldest`): one slot of the ring each. A step closes at most two
/// (a rho = 0 cut and a fold), so it begins with at most `MAX_CLOSED - 2`.
const MAX_CLOSED: u64 = EPOCHS - 1;

/// What makes demons share a trace.
#[derive(Clone, Debug)]
pub(crate) struct GroupKey {
    pub learner: Learner,
    pub gamma: StateValue,
    pub lambda: StateValue,
    pub policy: TargetPolicy,
    /// True online folds the step size into the trace, so it is part of the key.
    pub trace_step: Option<StepSize>,
}

impl GroupKey {
    pub fn same_as(&self, other: &GroupKey) -> bool {
        self.learner == other.learner
            && self.gamma.same_as(&other.gamma)
            && self.lambda.same_as(&other.lambda)
            && self.policy.same_as(&other.policy)
            && self.trace_step == other.trace_step
    }
}

/// One demon's part of a block, as the builder hands it over.
pub(crate) struct Member {
    pub id: usize,
    pub cumulant: Cumulant,
    pub terminal: Cumulant,
    pub step_size: StepSize,
    pub secondary_step_size: StepSize,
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

/// The shared sparse trace: e_j = scale * val_j for j in idx (sorted).
#[derive(Clone, Debug, Default)]
struct SparseTrace {
    idx: Vec<u32>,
    val: Vec<f64>,
    scale: f64,
    next_idx: Vec<u32>,
    next_val: Vec<f64>,
}

impl SparseTrace {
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

/// The deferred trace: e_j = P c_j π(k_j) (see the module docs), kept dense.
#[derive(Clone, Debug, Default)]
struct EpochTrace {
    /// c_j, in the units of epoch k_j; 0 off the trace.
    coef: Vec<f64>,
    /// k_j.
    epoch: Vec<u64>,
    /// The open epoch.
    cur: u64,
    /// No coefficient is in an epoch older than this.
    oldest: u64,
    /// π(k, cur) at slot k % EPOCHS for oldest <= k <= cur (1 at cur).
    pi: Vec<f64>,
    /// P.
    scale: f64,
}

fn slot(k: u64) -> u32 {
    (k % EPOCHS) as u32
}

impl EpochTrace {
    fn new(features: usize) -> Self {
        EpochTrace {
            coef: vec![0.0; features],
            epoch: vec![0; features],
            cur: 0,
            oldest: 0,
            pi: vec![1.0; EPOCHS as usize],
            scale: 1.0,
        }
    }

    fn pi(&self, k: u64) -> f64 {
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
    fn catch_up(&mut self, j: u32, out: &mut Folds) {
        let ju = j as usize;
        let k = self.epoch[ju];
        if k == self.cur {
            return;
        }
        let c = self.coef[ju];
        if c != 0.0 {
            out.cols.push(j);
            out.coef.push(c);
            out.slots.push(slot(k));
            self.coef[ju] = c * self.pi(k);
        }
        self.epoch[ju] = self.cur;
    }

    /// Keeps room in the ring for two closes this step: when it is nearly full,
    /// brings every column of the older half into the open epoch.
    fn make_room(&mut self, out: &mut Folds) {
        if self.cur - self.oldest + 2 <= MAX_CLOSED {
            return;
        }
        let keep = self.cur - EPOCHS / 2;
        for j in 0..self.coef.len() {
            if self.epoch[j] < keep {
                self.catch_up(j as u32, out);
            }
        }
        self.oldest = keep;
    }
}

/// Columns to bring into the open epoch: U_j += coef R'_slot.
#[derive(Clone, Debug, Default)]
struct Folds {
    cols: Vec<u32>,
    coef: Vec<f64>,
    slots: Vec<u32>,
}

impl Folds {
    fn clear(&mut self) {
        self.cols.clear();
        self.coef.clear();
        self.slots.clear();
    }
}

/// What every block of a group does this step; built once per group, read by all blocks.
#[derive(Clone, Debug, Default)]
struct Plan {
    /// Scale P of e_t (1 for the direct method).
    p: f64,
    /// sum over j in x' of the stored trace values (ê, or e for direct).
    x_hat: f64,
    /// e_t . x_{t+1} in true units.
    ex: f64,
    /// |x_t ∩ x_{t+1}| (true online only).
    overlap: f64,
    /// alpha_t of a true online group.
    alpha_t: f64,
    /// Fold x_{t+1} (U += ê ⊗ S there) and close the epoch at the end of this step (deferred only).
    fold: bool,
    /// Deferred: idle columns folded to make room in the ring, first of all.
    evict: Folds,
    /// Deferred: the ring update of an epoch cut (rho_t = 0) before pass 1.
    cut: Vec<(u32, f64)>,
    /// Deferred: the columns of x_{t+1} brought into the open epoch before pass 1.
    lazy: Folds,
    /// Deferred: the ring update closing the epoch after pass 2.
    close: Vec<(u32, f64)>,
    /// Pass 2 columns with coefficients on A and (true online) B.
    cols: Vec<u32>,
    a: Vec<f32>,
    b: Vec<f32>,
    /// Fold columns (x_{t+1}) with their ê_j.
    fold_cols: Vec<u32>,
    fold_a: Vec<f64>,
    /// Reused buffer.
    scratch: Vec<f32>,
}

/// A block of a group's demons: weights feature-major, n rows of `len` weights.
pub(crate) struct Block {
    pub ids: Vec<usize>,
    len: usize,
    /// U (deferred) or W (direct), `features * len`, feature-major.
    w: Columns,
    /// Cached prediction W_t . x_t.
    pub v: Vec<f64>,
    /// w_{t-1} . x_t (true online).
    v_old: Vec<f64>,
    /// Deferred weight scalars.
    s: Vec<f64>,
    /// Deferred: R'_k of each closed live epoch k, `len` at slot k % EPOCHS.
    r: Vec<f64>,
    alpha: Vec<f64>,
    per_active: Vec<bool>,
    /// GTD(lambda) only: secondary weights H (feature-major like w), h . x_t, beta.
    h: Columns,
    g: Vec<f64>,
    beta: Vec<StepSize>,
    gtd: GtdScratch,
    cumulant: Vec<Cumulant>,
    terminal: Vec<Cumulant>,
    /// Exponential averages of delta and delta^2 (UDE).
    pub delta_mean: Vec<f64>,
    pub delta_sq: Vec<f64>,
    /// The step at which the demon's prediction or TD error first became non-finite.
    pub nonfinite: Vec<Option<u64>>,
    /// The latest TD error delta_t.
    pub delta: Vec<f64>,
    acc: Vec<f64>,
    a32: Vec<f32>,
    b32: Vec<f32>,
    /// Lanes a kernel could not store a finite weight for this step (see `kernels`).
    bad: Vec<u32>,
}

/// Per-demon buffers of a GTD(lambda) step.
#[derive(Default)]
struct GtdScratch {
    /// e_t . h_i.
    eh: Vec<f64>,
    /// h_i . x_{t+1}.
    h_next: Vec<f64>,
    /// The x_{t+1} correction of w, the trace step of h, the x_t correction of h.
    w_next: Vec<f32>,
    h_trace: Vec<f32>,
    h_now: Vec<f32>,
}

impl GtdScratch {
    fn new(len: usize) -> Self {
        GtdScratch {
            eh: vec![0.0; len],
            h_next: vec![0.0; len],
            w_next: vec![0.0; len],
            h_trace: vec![0.0; len],
            h_now: vec![0.0; len],
        }
    }
}

/// Everything a block reads during a step.
pub(crate) struct StepInput<'a> {
    /// x_t.
    pub x: &'a [u32],
    /// lambda(S_{t+1}).
    pub lambda: f64,
    /// Index of this step (for diagnostics).
    pub step: u64,
    /// Rate of the UDE averages.
    pub ude_rate: f64,
    pub x_next: &'a [u32],
    pub active_now: usize,
    pub observation: &'a [f64],
    pub gamma: f64,
}

/// What a block has learned besides its weights W (or U) and H, which a
/// checkpoint holds as raw float arrays after the group's state.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct BlockState {
    v: Vec<f64>,
    v_old: Vec<f64>,
    s: Vec<f64>,
    /// R'_k of the closed live epochs, oldest first (deferred only).
    r: Vec<f64>,
    g: Vec<f64>,
    delta_mean: Vec<f64>,
    delta_sq: Vec<f64>,
    nonfinite: Vec<Option<u64>>,
    delta: Vec<f64>,
}

/// What a group has learned: its trace and its blocks.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct GroupState {
    /// The trace's columns and values (deferred: c_j, with its epoch in `epoch`).
    idx: Vec<u32>,
    val: Vec<f64>,
    epoch: Vec<u64>,
    scale: f64,
    alpha_t: f64,
    /// Deferred: the open and the oldest live epoch, π(k, cur) oldest first.
    cur: u64,
    oldest: u64,
    pi: Vec<f64>,
    blocks: Vec<BlockState>,
}

/// [`GroupState`] borrowed from a group: it encodes to the same bytes.
#[derive(serde::Serialize)]
pub(crate) struct GroupStateView<'a> {
    idx: std::borrow::Cow<'a, [u32]>,
    val: std::borrow::Cow<'a, [f64]>,
    epoch: Vec<u64>,
    scale: f64,
    alpha_t: f64,
    cur: u64,
    oldest: u64,
    pi: Vec<f64>,
    blocks: Vec<BlockStateView<'a>>,
}

/// [`BlockState`] borrowed from a block (field for field).
#[derive(serde::Serialize)]
struct BlockStateView<'a> {
    v: &'a [f64],
    v_old: &'a [f64],
    s: &'a [f64],
    r: Vec<f64>,
    g: &'a [f64],
    delta_mean: &'a [f64],
    delta_sq: &'a [f64],
    nonfinite: &'a [Option<u64>],
    delta: &'a [f64],
}

/// A group of demons with one shared trace.
pub(crate) struct Group {
    pub key: GroupKey,
    pub method: TraceMethod,
    /// The trace of a direct group.
    trace: SparseTrace,
    /// The trace of a deferred group.
    epochs: EpochTrace,
    plan: Plan,
    pub blocks: Vec<Block>,
    features: usize,
    /// alpha_t for the current x_t (true online groups).
    alpha_t: f64,
}

impl Group {
    pub fn new(
        key: GroupKey,
        method: TraceMethod,
        features: usize,
        members: Vec<Member>,
        block_len: usize,
    ) -> Self {
        // GTD(lambda) needs e . h for every demon, which the deferred form
        // does not give cheaply: its groups hold the trace directly.
        let gtd = key.learner == Learner::Gtd;
        let zero = |v: &StateValue| matches!(v, StateValue::Constant(c) if *c == 0.0);
        let one_step = zero(&key.gamma) || zero(&key.lambda);
        let method = match method {
            TraceMethod::Deferred { .. } | TraceMethod::Auto if gtd => TraceMethod::DIRECT,
            TraceMethod::Auto if one_step => TraceMethod::DIRECT,
            TraceMethod::Auto => TraceMethod::DEFERRED,
            m => m,
        };
        let deferred = matches!(method, TraceMethod::Deferred { .. });
        let mut blocks = Vec::new();
        let mut members = members.into_iter().peekable();
        while members.peek().is_some() {
            let chunk: Vec<Member> = members.by_ref().take(block_len).collect();
            blocks.push(Block::new(chunk, features, gtd, deferred));
        }
        Group {
            key,
            method,
            trace: SparseTrace {
                scale: 1.0,
                ..SparseTrace::default()
            },
            epochs: if deferred {
                EpochTrace::new(features)
            } else {
                EpochTrace::default()
            },
            plan: Plan::default(),
            blocks,
            features,
            alpha_t: 0.0,
        }
    }

    /// Number of demons.
    pub fn len(&self) -> usize {
        self.blocks.iter().map(|b| b.len).sum()
    }

    fn deferred(&self) -> bool {
        matches!(self.method, TraceMethod::Deferred { .. })
    }

    /// Nonzero entries of the shared trace.
    pub fn trace_nnz(&self) -> usize {
        if !self.deferred() {
            return self.trace.idx.len();
        }
        let tr = &self.epochs;
        (0..tr.coef.len())
            .filter(|&j| tr.coef[j] != 0.0 && tr.pi(tr.epoch[j]) != 0.0)
            .count()
    }

    /// Evaluates rho_t on S_t, gamma and lambda on S_{t+1}.
    pub fn signals(
        &self,
        observation_t: &[f64],
        observation: &[f64],
        terminal: bool,
        taken: Option<ActionTaken>,
        values: Option<&[f64]>,
    ) -> Result<Signals> {
        Ok(Signals {
            gamma: if terminal {
                0.0
            } else {
                self.key.gamma.eval(observation)
            },
            lambda: self.key.lambda.eval(observation),
            rho: self.key.policy.ratio(observation_t, taken, values)?,
        })
    }

    fn trace_rule(&self) -> TraceRule {
        match self.key.learner {
            Learner::Td(Trace::Accumulating) => TraceRule::Accumulating,
            Learner::Td(Trace::Replacing) => TraceRule::Replacing,
            Learner::TrueOnline => TraceRule::Dutch,
            // Autostep demons never reach a group (the builder runs them unbatched).
            Learner::Gtd | Learner::Autostep => TraceRule::Accumulating,
        }
    }

    /// Begins an episode at x_0 (at horde step `step`): folds any deferred
    /// weight, resets the trace to e_0 = x_0 (alpha_0 x_0 for dutch traces)
    /// and computes the predictions.
    pub fn start(&mut self, x: &[u32], step: u64) {
        self.alpha_t = self.key.trace_step.map_or(0.0, |s| s.at(x.len()));
        let add = if self.trace_rule() == TraceRule::Dutch {
            self.alpha_t
        } else {
            1.0
        };
        if self.deferred() {
            // Fold every deferred weight into U, then restart the epochs.
            let tr = &mut self.epochs;
            let (mut old, mut open) = (Folds::default(), Folds::default());
            for j in 0..tr.coef.len() {
                tr.catch_up(j as u32, &mut old);
                if tr.coef[j] != 0.0 {
                    open.cols.push(j as u32);
                    open.coef.push(tr.coef[j]);
                }
            }
            for block in &mut self.blocks {
                block.catch_up(&old);
                block.fold(&open.cols, &open.coef);
            }
            tr.coef.iter_mut().for_each(|c| *c = 0.0);
            tr.cur += 1;
            tr.oldest = tr.cur;
            tr.epoch.iter_mut().for_each(|k| *k = tr.cur);
            tr.pi[slot(tr.cur) as usize] = 1.0;
            tr.scale = 1.0;
            for &j in x {
                tr.coef[j as usize] = add;
            }
        } else {
            self.trace.idx.clear();
            self.trace.val.clear();
            self.trace.idx.extend_from_slice(x);
            self.trace.val.resize(x.len(), add);
            self.trace.scale = 1.0;
        }
        for block in &mut self.blocks {
            block.start(x, step);
        }
    }

    /// Plans this step and advances the shared trace to e_{t+1}; the blocks then
    /// run [`Block::step`] with the plan. `x` is x_t, `x_next` is x_{t+1}.
    pub fn prepare(&mut self, x: &[u32], x_next: &[u32], sig: Signals) {
        let rule = self.trace_rule();
        let plan = &mut self.plan;
        plan.cols.clear();
        plan.a.clear();
        plan.b.clear();
        plan.fold_cols.clear();
        plan.fold_a.clear();
        plan.evict.clear();
        plan.lazy.clear();
        plan.cut.clear();
        plan.close.clear();
        plan.fold = false;
        plan.alpha_t = self.alpha_t;
        plan.overlap = if rule == TraceRule::Dutch || self.key.learner == Learner::Gtd {
            intersection_len(x, x_next) as f64
        } else {
            0.0
        };
        let alpha_next = self.key.trace_step.map_or(0.0, |s| s.at(x_next.len()));
        let step = Advance {
            rule,
            x,
            x_next,
            sig,
            alpha_next,
        };
        match self.method {
            TraceMethod::Deferred { rebase_below } => {
                step.deferred(&mut self.epochs, plan, rebase_below);
            }
            TraceMethod::Direct { threshold } => step.direct(&mut self.trace, plan, threshold),
            TraceMethod::Auto => unreachable!("resolved when the group is made"),
        }
        self.alpha_t = alpha_next;
    }

    /// The weights of the demon at `slot` of block `block`, as f64 (U + ê S for deferred).
    pub fn weights(&self, block: usize, slot: usize) -> Vec<f64> {
        let b = &self.blocks[block];
        let mut w: Vec<f64> = (0..self.features)
            .map(|j| f64::from(b.w[j * b.len + slot]))
            .collect();
        if self.deferred() {
            let tr = &self.epochs;
            for (j, w) in w.iter_mut().enumerate() {
                let (c, k) = (tr.coef[j], tr.epoch[j]);
                if c != 0.0 {
                    // A column of a closed epoch also holds its share of the open one.
                    *w += c * if k == tr.cur {
                        b.s[slot]
                    } else {
                        b.ring(k)[slot] + tr.pi(k) * b.s[slot]
                    };
                }
            }
        }
        w
    }

    /// Zeroes the demon at `slot` of block `block`. Its deferred share
    /// (ê S) goes with S, so its weights are exactly 0 afterwards.
    pub fn reset(&mut self, block: usize, slot: usize) {
        self.blocks[block].reset(slot, self.features);
    }

    /// What the group has learned, borrowed for encoding: it decodes as a [`GroupState`].
    pub fn view(&self) -> GroupStateView<'_> {
        use std::borrow::Cow;
        let mut view = GroupStateView {
            idx: Cow::Borrowed(&self.trace.idx),
            val: Cow::Borrowed(&self.trace.val),
            epoch: Vec::new(),
            scale: self.trace.scale,
            alpha_t: self.alpha_t,
            cur: 0,
            oldest: 0,
            pi: Vec::new(),
            blocks: Vec::new(),
        };
        let closed = if self.deferred() {
            let tr = &self.epochs;
            let support = (0..tr.coef.len()).filter(|&j| tr.coef[j] != 0.0);
            view.idx = Cow::Owned(support.clone().map(|j| j as u32).collect());
            view.val = Cow::Owned(support.clone().map(|j| tr.coef[j]).collect());
            view.epoch = support.map(|j| tr.epoch[j]).collect();
            view.scale = tr.scale;
            view.cur = tr.cur;
            view.oldest = tr.oldest;
            view.pi = (tr.oldest..=tr.cur).map(|k| tr.pi(k)).collect();
            tr.oldest..tr.cur
        } else {
            0..0
        };
        view.blocks = self.blocks.iter().map(|b| b.view(closed.clone())).collect();
        view
    }

    /// Why `state` cannot be this group's, if it cannot.
    pub fn mismatch(&self, state: &GroupState) -> Option<String> {
        if state.blocks.len() != self.blocks.len() {
            return Some(format!(
                "{} blocks where the horde has {}",
                state.blocks.len(),
                self.blocks.len()
            ));
        }
        let sorted = state.idx.windows(2).all(|w| w[0] < w[1]);
        if state.idx.len() != state.val.len()
            || !sorted
            || state
                .idx
                .last()
                .is_some_and(|&j| j as usize >= self.features)
        {
            return Some("a trace that is not a sorted list of this horde's features".into());
        }
        let closed = if self.deferred() {
            let live = state.cur.checked_sub(state.oldest);
            let ok = live.is_some_and(|l| l <= MAX_CLOSED)
                && state.pi.len() as u64 == live.unwrap_or(0) + 1
                && state.epoch.len() == state.idx.len()
                && state
                    .epoch
                    .iter()
                    .all(|k| (state.oldest..=state.cur).contains(k));
            if !ok {
                return Some("a deferred trace whose epochs do not fit together".into());
            }
            (state.cur - state.oldest) as usize
        } else {
            if !state.epoch.is_empty() || !state.pi.is_empty() {
                return Some("a deferred trace where the horde holds its trace directly".into());
            }
            0
        };
        self.blocks
            .iter()
            .zip(&state.blocks)
            .find_map(|(b, s)| b.mismatch(s, closed))
    }

    /// Writes every block's W (or U) and H, raw, after the group's state.
    pub fn write_weights(&self, w: &mut crate::checkpoint::Writer) -> Result<()> {
        for b in &self.blocks {
            w.put_floats(&b.w)?;
            w.put_floats(&b.h)?;
        }
        Ok(())
    }

    /// Skips what [`write_weights`](Self::write_weights) wrote, checking every array's length.
    pub fn skip_weights(&self, r: &mut crate::checkpoint::Reader) -> Result<()> {
        for b in &self.blocks {
            r.skip_floats(b.w.len())?;
            r.skip_floats(b.h.len())?;
        }
        Ok(())
    }

    /// Reads what [`write_weights`](Self::write_weights) wrote straight into the blocks.
    pub fn read_weights(&mut self, r: &mut crate::checkpoint::Reader) -> Result<()> {
        for b in &mut self.blocks {
            r.read_floats(&mut b.w)?;
            r.read_floats(&mut b.h)?;
        }
        Ok(())
    }

    /// Takes `state` over; [`mismatch`](Self::mismatch) must have passed.
    pub fn import(&mut self, state: GroupState) {
        self.alpha_t = state.alpha_t;
        let closed = if self.deferred() {
            let tr = &mut self.epochs;
            tr.coef.iter_mut().for_each(|c| *c = 0.0);
            tr.epoch.iter_mut().for_each(|k| *k = state.cur);
            for ((&j, &c), &k) in state.idx.iter().zip(&state.val).zip(&state.epoch) {
                tr.coef[j as usize] = c;
                tr.epoch[j as usize] = k;
            }
            tr.cur = state.cur;
            tr.oldest = state.oldest;
            for (k, &pi) in (state.oldest..=state.cur).zip(&state.pi) {
                tr.pi[slot(k) as usize] = pi;
            }
            tr.scale = state.scale;
            state.oldest..state.cur
        } else {
            self.trace.idx = state.idx;
            self.trace.val = state.val;
            self.trace.scale = state.scale;
            0..0
        };
        for (b, s) in self.blocks.iter_mut().zip(&state.blocks) {
            b.import(s, closed.clone());
        }
    }

    /// Read-only view the blocks use while they are borrowed mutably.
    pub fn split(&mut self) -> (GroupView<'_>, &mut [Block]) {
        (
            GroupView {
                plan: &self.plan,
                learner: self.key.learner,
                deferred: matches!(self.method, TraceMethod::Deferred { .. }),
                epochs: &self.epochs,
            },
            &mut self.blocks,
        )
    }
}

/// One step's trace advance: e_t = rho_t (x_t + beta_t e_{t-1}) was formed
/// last step up to rho_t; this forms e_t, plans the blocks' work and moves
/// the trace on to e_{t+1} = beta e_t + increment on x_{t+1}.
struct Advance<'a> {
    rule: TraceRule,
    x: &'a [u32],
    x_next: &'a [u32],
    sig: Signals,
    alpha_next: f64,
}

impl Advance<'_> {
    /// The trace increment on an active feature whose decayed value is `decayed`.
    fn increment(&self, beta: f64, ex: f64) -> impl Fn(f64) -> f64 + use<> {
        let rule = self.rule;
        let dutch_add = self.alpha_next * (1.0 - beta * ex);
        move |decayed: f64| match rule {
            TraceRule::Accumulating => 1.0,
            TraceRule::Replacing => 1.0 - decayed,
            TraceRule::Dutch => dutch_add,
        }
    }

    fn direct(&self, tr: &mut SparseTrace, plan: &mut Plan, drop_at_most: f64) {
        let (x, x_next, sig) = (self.x, self.x_next, self.sig);
        let beta = sig.gamma * sig.lambda;
        if sig.rho == 0.0 {
            tr.idx.clear();
            tr.val.clear();
        } else if sig.rho != 1.0 {
            tr.val.iter_mut().for_each(|v| *v *= sig.rho);
        }
        tr.scale = 1.0;
        plan.p = if tr.idx.is_empty() { 0.0 } else { 1.0 };
        plan.x_hat = tr.dot(x_next);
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
        }
        let increment = self.increment(beta, plan.ex);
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

    fn deferred(&self, tr: &mut EpochTrace, plan: &mut Plan, rebase_below: f64) {
        let (x, x_next, sig) = (self.x, self.x_next, self.sig);
        let beta = sig.gamma * sig.lambda;
        tr.make_room(&mut plan.evict);
        let mut p = tr.scale;
        if sig.rho == 0.0 {
            tr.close(0.0, &mut plan.cut);
            tr.scale = 1.0;
            p = 0.0;
        } else if sig.rho != 1.0 {
            tr.scale *= sig.rho;
            p = tr.scale;
        }
        let mut x_hat = 0.0;
        for &j in x_next {
            tr.catch_up(j, &mut plan.lazy);
            x_hat += tr.coef[j as usize];
        }
        plan.p = p;
        plan.x_hat = x_hat;
        plan.ex = p * x_hat;
        let increment = self.increment(beta, plan.ex);
        let p_next = tr.scale * beta;
        plan.fold = beta == 0.0 || p_next < rebase_below || p_next > 1.0 / rebase_below;
        if plan.fold {
            // Pass 2 folds x_{t+1} (U += ê ⊗ S) and the epoch closes; x_{t+1}
            // starts the next one holding e_{t+1} itself (P = 1).
            plan.fold_cols.extend_from_slice(x_next);
            plan.fold_a
                .extend(x_next.iter().map(|&j| tr.coef[j as usize]));
            if self.rule == TraceRule::Dutch {
                plan.cols.extend_from_slice(x);
                plan.a.resize(x.len(), 0.0);
                plan.b.resize(x.len(), 1.0);
            }
            tr.close(p_next, &mut plan.close);
            for &j in x_next {
                let d = tr.coef[j as usize] * p_next;
                tr.coef[j as usize] = d + increment(d);
                tr.epoch[j as usize] = tr.cur;
            }
            tr.scale = 1.0;
        } else {
            // ê_j += Δ_j on x_{t+1}; W stays fixed if U_j -= Δ_j S there.
            plan.scratch.clear();
            for &j in x_next {
                let v = tr.coef[j as usize];
                let delta = increment(p_next * v) / p_next;
                plan.scratch.push(-delta as f32);
                tr.coef[j as usize] = v + delta;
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

/// A group's read-only step data, shared by its blocks.
#[derive(Clone, Copy)]
pub(crate) struct GroupView<'a> {
    plan: &'a Plan,
    learner: Learner,
    deferred: bool,
    /// The deferred trace as the plan left it (e_{t+1}).
    epochs: &'a EpochTrace,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TraceRule {
    Accumulating,
    Replacing,
    Dutch,
}

/// Size of the intersection of two sorted index lists.
fn intersection_len(x: &[u32], y: &[u32]) -> usize {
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
fn merge_cols(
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

impl Block {
    fn new(members: Vec<Member>, features: usize, gtd: bool, deferred: bool) -> Self {
        let len = members.len();
        let mut block = Block {
            h: Columns::zeroed(if gtd { features * len } else { 0 }),
            g: vec![0.0; len],
            beta: members.iter().map(|m| m.secondary_step_size).collect(),
            gtd: GtdScratch::new(if gtd { len } else { 0 }),
            ids: Vec::with_capacity(len),
            len,
            w: Columns::zeroed(features * len),
            v: vec![0.0; len],
            v_old: vec![0.0; len],
            s: vec![0.0; len],
            r: vec![0.0; if deferred { EPOCHS as usize * len } else { 0 }],
            alpha: Vec::with_capacity(len),
            per_active: Vec::with_capacity(len),
            cumulant: Vec::with_capacity(len),
            terminal: Vec::with_capacity(len),
            delta_mean: vec![0.0; len],
            delta_sq: vec![0.0; len],
            nonfinite: vec![None; len],
            delta: vec![0.0; len],
            acc: vec![0.0; len],
            a32: vec![0.0; len],
            b32: vec![0.0; len],
            bad: vec![0; len],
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
        block
    }

    /// Zeroes one demon's weights and state and thaws it.
    pub fn reset(&mut self, slot: usize, features: usize) {
        let len = self.len;
        for j in 0..features {
            self.w[j * len + slot] = 0.0;
            if !self.h.is_empty() {
                self.h[j * len + slot] = 0.0;
            }
        }
        for r in self.r.chunks_exact_mut(len) {
            r[slot] = 0.0;
        }
        for v in [
            &mut self.v,
            &mut self.v_old,
            &mut self.s,
            &mut self.g,
            &mut self.delta_mean,
            &mut self.delta_sq,
            &mut self.delta,
        ] {
            v[slot] = 0.0;
        }
        self.nonfinite[slot] = None;
    }

    /// R'_k of epoch k (deferred groups).
    fn ring(&self, k: u64) -> &[f64] {
        &self.r[slot(k) as usize * self.len..][..self.len]
    }

    fn view(&self, closed: std::ops::Range<u64>) -> BlockStateView<'_> {
        BlockStateView {
            v: &self.v,
            v_old: &self.v_old,
            s: &self.s,
            r: closed.flat_map(|k| self.ring(k).iter().copied()).collect(),
            g: &self.g,
            delta_mean: &self.delta_mean,
            delta_sq: &self.delta_sq,
            nonfinite: &self.nonfinite,
            delta: &self.delta,
        }
    }

    fn mismatch(&self, s: &BlockState, closed: usize) -> Option<String> {
        let len = self.len;
        let per_demon = [
            &s.v,
            &s.v_old,
            &s.s,
            &s.g,
            &s.delta_mean,
            &s.delta_sq,
            &s.delta,
        ];
        let ok = s.nonfinite.len() == len
            && s.r.len() == closed * len
            && per_demon.iter().all(|v| v.len() == len);
        (!ok).then(|| format!("a block of another size than this horde's {len} demons"))
    }

    /// Copies `s` in (the shapes were checked), keeping this block's own
    /// buffers so that repeated loads do not fragment the heap.
    fn import(&mut self, s: &BlockState, closed: std::ops::Range<u64>) {
        let len = self.len;
        for (k, r) in closed.zip(s.r.chunks_exact(len)) {
            self.r[slot(k) as usize * len..][..len].copy_from_slice(r);
        }
        self.v.copy_from_slice(&s.v);
        self.v_old.copy_from_slice(&s.v_old);
        self.s.copy_from_slice(&s.s);
        self.g.copy_from_slice(&s.g);
        self.delta_mean.copy_from_slice(&s.delta_mean);
        self.delta_sq.copy_from_slice(&s.delta_sq);
        self.nonfinite.copy_from_slice(&s.nonfinite);
        self.delta.copy_from_slice(&s.delta);
    }

    /// alpha_t of the demon at `slot` for a step with `active` active features.
    pub fn alpha_at(&self, slot: usize, active: usize) -> f64 {
        if self.per_active[slot] {
            self.alpha[slot] / active.max(1) as f64
        } else {
            self.alpha[slot]
        }
    }

    /// delta_t of demon `i` given its v(x_{t+1}), recorded with its UDE
    /// averages: delta = c + (1 - gamma) z + gamma v' - v. A non-finite delta
    /// freezes the demon (see [`contain`](Self::contain)).
    fn td_error(&mut self, i: usize, v_next: f64, input: &StepInput<'_>) -> f64 {
        let (gamma, o) = (input.gamma, input.observation);
        let z = if gamma < 1.0 {
            (1.0 - gamma) * self.terminal[i].eval(o)
        } else {
            0.0
        };
        let delta = self.cumulant[i].eval(o) + z + gamma * v_next - self.v[i];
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
    fn contain<const N: usize>(
        &mut self,
        i: usize,
        step: u64,
        update: [f64; N],
    ) -> Option<[f64; N]> {
        let finite = update
            .iter()
            .all(|&c| c.is_finite() && (c as f32).is_finite());
        if !finite {
            self.freeze(i, step);
        }
        self.nonfinite[i].is_none().then_some(update)
    }

    /// Freezes demon `i` from `step` on (if it is not frozen already).
    fn freeze(&mut self, i: usize, step: u64) {
        self.nonfinite[i].get_or_insert(step);
    }

    /// Freezes every demon a kernel could not store a finite weight for.
    fn freeze_bad(&mut self, step: u64) {
        for i in 0..self.len {
            if self.bad[i] != 0 {
                self.bad[i] = 0;
                self.freeze(i, step);
            }
        }
    }

    fn sum_columns(&mut self, x: &[u32]) {
        kernels::sum_columns(&self.w, self.len, x, &mut self.acc, &mut self.a32);
    }

    fn start(&mut self, x: &[u32], step: u64) {
        self.freeze_bad(step);
        if !self.h.is_empty() {
            kernels::sum_columns(&self.h, self.len, x, &mut self.acc, &mut self.a32);
            self.g.copy_from_slice(&self.acc);
        }
        self.sum_columns(x);
        self.v.copy_from_slice(&self.acc);
        self.v_old.iter_mut().for_each(|v| *v = 0.0);
    }

    /// U_j += a_j S over `cols`, in f64, then S = 0.
    fn fold(&mut self, cols: &[u32], a: &[f64]) {
        kernels::fold(&mut self.w, self.len, cols, a, &self.s, &mut self.bad);
        self.s.iter_mut().for_each(|s| *s = 0.0);
    }

    /// U_j += c_j R'_k over columns of closed epochs (deferred groups).
    fn catch_up(&mut self, f: &Folds) {
        if !f.cols.is_empty() {
            kernels::fold_rows(
                &mut self.w,
                self.len,
                &f.cols,
                &f.coef,
                &f.slots,
                &self.r,
                &mut self.bad,
            );
        }
    }

    /// Closes the open epoch: R'_k += π(k, cur) S for the live epochs in
    /// `ring` (the closing one last, where R' = S), then S = 0.
    fn close_epoch(&mut self, ring: &[(u32, f64)]) {
        let len = self.len;
        let Some((&(last, _), older)) = ring.split_last() else {
            return;
        };
        for &(k, pi) in older {
            let r = &mut self.r[k as usize * len..][..len];
            for (r, &s) in r.iter_mut().zip(&self.s) {
                *r += pi * s;
            }
        }
        self.r[last as usize * len..][..len].copy_from_slice(&self.s);
        self.s.iter_mut().for_each(|s| *s = 0.0);
    }

    pub fn step(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        if view.learner == Learner::Gtd {
            return self.step_gtd(view, input);
        }
        let plan = view.plan;
        if view.deferred {
            self.catch_up(&plan.evict);
            self.close_epoch(&plan.cut);
            self.catch_up(&plan.lazy);
            self.freeze_bad(input.step);
        }
        self.sum_columns(input.x_next);
        let dutch = view.learner == Learner::TrueOnline;
        for i in 0..self.len {
            let v_next = self.acc[i] + plan.x_hat * self.s[i];
            let delta = self.td_error(i, v_next, input);
            let (a, b) = if dutch {
                let dv = self.v[i] - self.v_old[i];
                (delta + dv, -plan.alpha_t * dv)
            } else {
                (self.alpha_at(i, input.active_now) * delta, 0.0)
            };
            // S_i += P a moves W by a e_t (deferred); void, S_i stays as it is.
            let s_next = if view.deferred {
                self.s[i] + plan.p * a
            } else {
                0.0
            };
            let (a, b) = match self.contain(i, input.step, [a, b, s_next]) {
                Some([a, b, s_next]) => {
                    self.s[i] = s_next;
                    (a, b)
                }
                None => (0.0, 0.0),
            };
            self.v[i] = v_next + a * plan.ex + b * plan.overlap;
            self.v_old[i] = v_next;
            self.a32[i] = a as f32;
            self.b32[i] = b as f32;
        }
        if view.deferred && !plan.fold {
            // Pass 2 moves S into U on the trace's changed columns.
            for (a, &s) in self.a32.iter_mut().zip(&self.s) {
                *a = s as f32;
            }
        }
        if plan.b.is_empty() {
            kernels::axpy(
                &mut self.w,
                self.len,
                &plan.cols,
                &plan.a,
                &self.a32,
                &mut self.bad,
            );
        } else {
            kernels::axpy2(
                &mut self.w,
                self.len,
                &plan.cols,
                (&plan.a, &self.a32),
                (&plan.b, &self.b32),
                &mut self.bad,
            );
        }
        if plan.fold {
            kernels::fold(
                &mut self.w,
                self.len,
                &plan.fold_cols,
                &plan.fold_a,
                &self.s,
                &mut self.bad,
            );
            self.close_epoch(&plan.close);
        }
        self.freeze_bad(input.step);
        if view.deferred {
            for i in 0..self.len {
                if self.nonfinite[i] == Some(input.step) {
                    self.materialize(i, view.epochs);
                }
            }
        }
    }

    /// Moves demon i's deferred weight into U (U_i += c (R'_k + π S_i) over the
    /// trace, as [`Group::weights`] sums it) and zeroes its S and R': a demon
    /// frozen this way keeps exactly these f32 weights, since every later
    /// update of U scales its zero S. O(n), once per frozen demon.
    fn materialize(&mut self, i: usize, tr: &EpochTrace) {
        let len = self.len;
        for (j, (&c, &k)) in tr.coef.iter().zip(&tr.epoch).enumerate() {
            if c == 0.0 {
                continue;
            }
            let share = if k == tr.cur {
                self.s[i]
            } else {
                self.ring(k)[i] + tr.pi(k) * self.s[i]
            };
            let u = &mut self.w[j * len + i];
            let moved = (f64::from(*u) + c * share) as f32;
            // The kernels' rule: a weight beyond the limit keeps its last value.
            if moved.abs() <= kernels::WEIGHT_LIMIT {
                *u = moved;
            }
        }
        self.s[i] = 0.0;
        for r in self.r.chunks_exact_mut(len) {
            r[i] = 0.0;
        }
    }

    /// One GTD(lambda) step with the trace held directly (Maei 2011):
    /// w += alpha (delta e - gamma' (1 - lambda') (e . h) x'), h += beta (delta e - (h . x) x),
    /// with e . h and h . x read from h as it was before the step.
    fn step_gtd(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        let plan = view.plan;
        let len = self.len;
        // e_t . h_i over the trace's columns, h_i . x_{t+1}, then w_i . x_{t+1}.
        let sc = &mut self.gtd;
        kernels::sum_weighted(&self.h, len, &plan.cols, &plan.a, &mut sc.eh, &mut self.a32);
        kernels::sum_columns(&self.h, len, input.x_next, &mut sc.h_next, &mut self.a32);
        kernels::sum_columns(&self.w, len, input.x_next, &mut self.acc, &mut self.a32);
        let correction = input.gamma * (1.0 - input.lambda);
        for i in 0..len {
            let v_next = self.acc[i];
            let delta = self.td_error(i, v_next, input);
            let alpha = self.alpha_at(i, input.active_now);
            let beta = self.beta[i].at(input.active_now);
            let update = [
                alpha * delta,
                -alpha * correction * self.gtd.eh[i],
                beta * delta,
                -beta * self.g[i],
            ];
            let [a, b, c, d] = self.contain(i, input.step, update).unwrap_or([0.0; 4]);
            let sc = &mut self.gtd;
            self.v[i] = v_next + a * plan.ex + b * input.x_next.len() as f64;
            self.g[i] = sc.h_next[i] + c * plan.ex + d * plan.overlap;
            self.a32[i] = a as f32;
            sc.w_next[i] = b as f32;
            sc.h_trace[i] = c as f32;
            sc.h_now[i] = d as f32;
        }
        let (sc, bad) = (&self.gtd, &mut self.bad);
        kernels::axpy(&mut self.w, len, &plan.cols, &plan.a, &self.a32, bad);
        kernels::add(&mut self.w, len, input.x_next, &sc.w_next, bad);
        kernels::axpy(&mut self.h, len, &plan.cols, &plan.a, &sc.h_trace, bad);
        kernels::add(&mut self.h, len, input.x, &sc.h_now, bad);
        self.freeze_bad(input.step);
    }
}
