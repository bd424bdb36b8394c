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
//!   trace is reset by gamma lambda = 0) the group folds U += ê ⊗ S over the
//!   trace's nonzeros and restarts from P = 1.
//!
//! Both produce the same numbers as the per-demon reference up to rounding
//! (`tests/horde_matches_reference.rs`).

use super::columns::Columns;
use super::kernels;
use crate::error::Result;
use crate::learn::{Learner, StepSize, Trace};
use crate::question::{ActionTaken, Cumulant, StateValue, TargetPolicy};

/// How a group holds its shared trace.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceMethod {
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

impl Default for TraceMethod {
    fn default() -> Self {
        TraceMethod::Deferred {
            rebase_below: 1.0 / 16.0,
        }
    }
}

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
    /// Fold U += ê ⊗ S at the end of this step (deferred only).
    fold: bool,
    /// Columns to fold before pass 1, with their ê_j: a zero ratio cut the trace.
    cut_cols: Vec<u32>,
    cut_a: Vec<f64>,
    /// Pass 2 columns with coefficients on A and (true online) B.
    cols: Vec<u32>,
    a: Vec<f32>,
    b: Vec<f32>,
    /// Fold columns with their ê_j.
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

/// What a block has learned: everything a checkpoint keeps of it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct BlockState {
    #[serde(with = "crate::checkpoint::f32s")]
    w: Vec<f32>,
    v: Vec<f64>,
    v_old: Vec<f64>,
    s: Vec<f64>,
    #[serde(with = "crate::checkpoint::f32s")]
    h: Vec<f32>,
    g: Vec<f64>,
    delta_mean: Vec<f64>,
    delta_sq: Vec<f64>,
    nonfinite: Vec<Option<u64>>,
    delta: Vec<f64>,
}

/// What a group has learned: its trace and its blocks.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct GroupState {
    idx: Vec<u32>,
    val: Vec<f64>,
    scale: f64,
    alpha_t: f64,
    blocks: Vec<BlockState>,
}

/// A group of demons with one shared trace.
pub(crate) struct Group {
    pub key: GroupKey,
    pub method: TraceMethod,
    trace: SparseTrace,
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
        let method = match method {
            TraceMethod::Deferred { .. } if gtd => TraceMethod::Direct { threshold: 0.0 },
            m => m,
        };
        let mut blocks = Vec::new();
        let mut members = members.into_iter().peekable();
        while members.peek().is_some() {
            let chunk: Vec<Member> = members.by_ref().take(block_len).collect();
            blocks.push(Block::new(chunk, features, gtd));
        }
        Group {
            key,
            method,
            trace: SparseTrace {
                scale: 1.0,
                ..SparseTrace::default()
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

    /// Nonzero entries of the shared trace.
    pub fn trace_nnz(&self) -> usize {
        self.trace.idx.len()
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

    fn drop_at_most(&self) -> f64 {
        match self.method {
            TraceMethod::Direct { threshold } => threshold,
            TraceMethod::Deferred { .. } => 0.0,
        }
    }

    /// Begins an episode at x_0: folds any deferred weight, resets the trace to
    /// e_0 = x_0 (alpha_0 x_0 for dutch traces) and computes the predictions.
    pub fn start(&mut self, x: &[u32]) {
        if !self.trace.idx.is_empty() && matches!(self.method, TraceMethod::Deferred { .. }) {
            let (cols, a) = (&self.trace.idx, &self.trace.val);
            for block in &mut self.blocks {
                block.fold(cols, a);
            }
        }
        self.alpha_t = self.key.trace_step.map_or(0.0, |s| s.at(x.len()));
        let add = if self.trace_rule() == TraceRule::Dutch {
            self.alpha_t
        } else {
            1.0
        };
        self.trace.idx.clear();
        self.trace.val.clear();
        self.trace.idx.extend_from_slice(x);
        self.trace.val.resize(x.len(), add);
        self.trace.scale = 1.0;
        for block in &mut self.blocks {
            block.start(x);
        }
    }

    /// Plans this step and advances the shared trace to e_{t+1}; the blocks then
    /// run [`Block::step`] with the plan. `x` is x_t, `x_next` is x_{t+1}.
    pub fn prepare(&mut self, x: &[u32], x_next: &[u32], sig: Signals) {
        let beta = sig.gamma * sig.lambda;
        let rule = self.trace_rule();
        let drop_at_most = self.drop_at_most();
        let deferred = matches!(self.method, TraceMethod::Deferred { .. });
        let tr = &mut self.trace;
        let plan = &mut self.plan;
        plan.cut_cols.clear();
        plan.cut_a.clear();
        // e_t = rho_t (x_t + gamma_t lambda_t e_{t-1}): the bracket was formed last step.
        if sig.rho == 0.0 {
            if deferred {
                plan.cut_cols.extend_from_slice(&tr.idx);
                plan.cut_a.extend_from_slice(&tr.val);
            }
            tr.idx.clear();
            tr.val.clear();
            tr.scale = 1.0;
        } else if sig.rho != 1.0 {
            if deferred {
                tr.scale *= sig.rho;
            } else {
                tr.val.iter_mut().for_each(|v| *v *= sig.rho);
            }
        }
        plan.p = if tr.idx.is_empty() { 0.0 } else { tr.scale };
        plan.x_hat = tr.dot(x_next);
        plan.ex = tr.scale * plan.x_hat;
        plan.alpha_t = self.alpha_t;
        plan.overlap = if rule == TraceRule::Dutch || self.key.learner == Learner::Gtd {
            intersection_len(x, x_next) as f64
        } else {
            0.0
        };
        plan.cols.clear();
        plan.a.clear();
        plan.b.clear();
        plan.fold_cols.clear();
        plan.fold_a.clear();
        let alpha_next = self.key.trace_step.map_or(0.0, |s| s.at(x_next.len()));
        let dutch_add = alpha_next * (1.0 - beta * plan.ex);
        let increment = move |decayed: f64| match rule {
            TraceRule::Accumulating => 1.0,
            TraceRule::Replacing => 1.0 - decayed,
            TraceRule::Dutch => dutch_add,
        };
        match self.method {
            TraceMethod::Direct { .. } => {
                plan.fold = false;
                // Pass 2 uses e_t itself (plus x_t for true online).
                if rule == TraceRule::Dutch {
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
            TraceMethod::Deferred { rebase_below } => {
                let p_next = tr.scale * beta;
                plan.fold = beta == 0.0 || p_next < rebase_below || p_next > 1.0 / rebase_below;
                if plan.fold {
                    plan.fold_cols.extend_from_slice(&tr.idx);
                    plan.fold_a.extend_from_slice(&tr.val);
                    if rule == TraceRule::Dutch {
                        plan.cols.extend_from_slice(x);
                        plan.a.resize(x.len(), 0.0);
                        plan.b.resize(x.len(), 1.0);
                    }
                    // Restart at P = 1 holding e_{t+1} itself.
                    let to_true = tr.scale * beta;
                    tr.merge(
                        x_next,
                        |v| v * to_true,
                        |v| {
                            let d = v * to_true;
                            d + increment(d)
                        },
                        0.0,
                    );
                    tr.scale = 1.0;
                } else {
                    // ê_j += Δ_j on x_{t+1}; W stays fixed if U_j -= Δ_j S there.
                    plan.scratch.clear();
                    let deltas = &mut plan.scratch;
                    tr.merge(
                        x_next,
                        |v| v,
                        |v| {
                            let delta = increment(p_next * v) / p_next;
                            deltas.push(-delta as f32);
                            v + delta
                        },
                        f64::NEG_INFINITY,
                    );
                    tr.scale = p_next;
                    if rule == TraceRule::Dutch {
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
        self.alpha_t = alpha_next;
    }

    /// The weights of the demon at `slot` of block `block`, as f64 (U + ê S for deferred).
    pub fn weights(&self, block: usize, slot: usize) -> Vec<f64> {
        let b = &self.blocks[block];
        let mut w: Vec<f64> = (0..self.features)
            .map(|j| f64::from(b.w[j * b.len + slot]))
            .collect();
        if matches!(self.method, TraceMethod::Deferred { .. }) {
            for (&j, &v) in self.trace.idx.iter().zip(&self.trace.val) {
                w[j as usize] += v * b.s[slot];
            }
        }
        w
    }

    /// Zeroes the demon at `slot` of block `block`. Its deferred share
    /// (ê S) goes with S, so its weights are exactly 0 afterwards.
    pub fn reset(&mut self, block: usize, slot: usize) {
        self.blocks[block].reset(slot, self.features);
    }

    /// A copy of what the group has learned.
    pub fn export(&self) -> GroupState {
        GroupState {
            idx: self.trace.idx.clone(),
            val: self.trace.val.clone(),
            scale: self.trace.scale,
            alpha_t: self.alpha_t,
            blocks: self.blocks.iter().map(Block::export).collect(),
        }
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
        self.blocks
            .iter()
            .zip(&state.blocks)
            .find_map(|(b, s)| b.mismatch(s, self.features))
    }

    /// Takes `state` over; [`mismatch`](Self::mismatch) must have passed.
    pub fn import(&mut self, state: GroupState) {
        self.trace.idx = state.idx;
        self.trace.val = state.val;
        self.trace.scale = state.scale;
        self.alpha_t = state.alpha_t;
        for (b, s) in self.blocks.iter_mut().zip(&state.blocks) {
            b.import(s);
        }
    }

    /// Read-only view the blocks use while they are borrowed mutably.
    pub fn split(&mut self) -> (GroupView<'_>, &mut [Block]) {
        (
            GroupView {
                plan: &self.plan,
                learner: self.key.learner,
                deferred: matches!(self.method, TraceMethod::Deferred { .. }),
            },
            &mut self.blocks,
        )
    }
}

/// A group's read-only step data, shared by its blocks.
#[derive(Clone, Copy)]
pub(crate) struct GroupView<'a> {
    plan: &'a Plan,
    learner: Learner,
    deferred: bool,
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
    fn new(members: Vec<Member>, features: usize, gtd: bool) -> Self {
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

    fn export(&self) -> BlockState {
        BlockState {
            w: self.w.to_vec(),
            v: self.v.clone(),
            v_old: self.v_old.clone(),
            s: self.s.clone(),
            h: self.h.to_vec(),
            g: self.g.clone(),
            delta_mean: self.delta_mean.clone(),
            delta_sq: self.delta_sq.clone(),
            nonfinite: self.nonfinite.clone(),
            delta: self.delta.clone(),
        }
    }

    fn mismatch(&self, s: &BlockState, features: usize) -> Option<String> {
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
        let ok = s.w.len() == features * len
            && s.h.len() == self.h.len()
            && s.nonfinite.len() == len
            && per_demon.iter().all(|v| v.len() == len);
        (!ok).then(|| {
            format!("a block of another shape than this horde's {len} demons x {features} features")
        })
    }

    /// Copies `s` in (the shapes were checked), keeping this block's own
    /// buffers so that repeated loads do not fragment the heap.
    fn import(&mut self, s: &BlockState) {
        self.w.copy_from_slice(&s.w);
        self.v.copy_from_slice(&s.v);
        self.v_old.copy_from_slice(&s.v_old);
        self.s.copy_from_slice(&s.s);
        self.h.copy_from_slice(&s.h);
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
    /// averages and the first step it was non-finite:
    /// delta = c + (1 - gamma) z + gamma v' - v.
    ///
    /// Containment: from the step its TD error is first NaN or infinite, a
    /// demon is frozen. Its weights keep their last finite values and take no
    /// further update (the callers zero its step), so a bad cumulant or a
    /// diverging demon never writes a non-finite weight, and no other demon's
    /// numbers change (every kernel is per demon). `Horde::reset` thaws it.
    fn td_error(&mut self, i: usize, v_next: f64, input: &StepInput<'_>) -> f64 {
        let (gamma, o) = (input.gamma, input.observation);
        let z = if gamma < 1.0 {
            (1.0 - gamma) * self.terminal[i].eval(o)
        } else {
            0.0
        };
        let delta = self.cumulant[i].eval(o) + z + gamma * v_next - self.v[i];
        if !delta.is_finite() && self.nonfinite[i].is_none() {
            self.nonfinite[i] = Some(input.step);
        }
        self.delta[i] = delta;
        if self.nonfinite[i].is_none() {
            let r = input.ude_rate;
            self.delta_mean[i] += r * (delta - self.delta_mean[i]);
            self.delta_sq[i] += r * (delta * delta - self.delta_sq[i]);
        }
        delta
    }

    fn sum_columns(&mut self, x: &[u32]) {
        kernels::sum_columns(&self.w, self.len, x, &mut self.acc, &mut self.a32);
    }

    fn start(&mut self, x: &[u32]) {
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
        kernels::fold(&mut self.w, self.len, cols, a, &self.s);
        self.s.iter_mut().for_each(|s| *s = 0.0);
    }

    pub fn step(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        if view.learner == Learner::Gtd {
            return self.step_gtd(view, input);
        }
        let plan = view.plan;
        if !plan.cut_cols.is_empty() {
            self.fold(&plan.cut_cols, &plan.cut_a);
        }
        self.sum_columns(input.x_next);
        let dutch = view.learner == Learner::TrueOnline;
        for i in 0..self.len {
            let v_next = self.acc[i] + plan.x_hat * self.s[i];
            let delta = self.td_error(i, v_next, input);
            let (a, b) = if self.nonfinite[i].is_some() {
                (0.0, 0.0) // frozen: see `td_error`
            } else if dutch {
                let dv = self.v[i] - self.v_old[i];
                (delta + dv, -plan.alpha_t * dv)
            } else {
                (self.alpha_at(i, input.active_now) * delta, 0.0)
            };
            if view.deferred {
                self.s[i] += plan.p * a;
            }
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
            kernels::axpy(&mut self.w, self.len, &plan.cols, &plan.a, &self.a32);
        } else {
            kernels::axpy2(
                &mut self.w,
                self.len,
                &plan.cols,
                (&plan.a, &self.a32),
                (&plan.b, &self.b32),
            );
        }
        if plan.fold {
            self.fold(&plan.fold_cols, &plan.fold_a);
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
            let frozen = self.nonfinite[i].is_some();
            let alpha = if frozen {
                0.0
            } else {
                self.alpha_at(i, input.active_now)
            };
            let beta = if frozen {
                0.0
            } else {
                self.beta[i].at(input.active_now)
            };
            let sc = &mut self.gtd;
            let a = alpha * delta;
            let b = -alpha * correction * sc.eh[i];
            let c = beta * delta;
            let d = -beta * self.g[i];
            self.v[i] = v_next + a * plan.ex + b * input.x_next.len() as f64;
            self.g[i] = sc.h_next[i] + c * plan.ex + d * plan.overlap;
            self.a32[i] = a as f32;
            sc.w_next[i] = b as f32;
            sc.h_trace[i] = c as f32;
            sc.h_now[i] = d as f32;
        }
        let sc = &self.gtd;
        kernels::axpy(&mut self.w, len, &plan.cols, &plan.a, &self.a32);
        kernels::add(&mut self.w, len, input.x_next, &sc.w_next);
        kernels::axpy(&mut self.h, len, &plan.cols, &plan.a, &sc.h_trace);
        kernels::add(&mut self.h, len, input.x, &sc.h_now);
    }
}
