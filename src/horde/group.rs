//! A group of demons that share one eligibility trace, and its batched update.
//!
//! Demons with the same features, continuation, trace decay, target policy
//! and trace rule have identical traces, so a group keeps one trace
//! ([`super::trace`]) and its demons' weights in blocks ([`super::block`]).
//! Each step the group plans once what every block does (the columns and
//! their coefficients, from the trace); the blocks then run in parallel with
//! nothing shared but the read-only plan.
//!
//! Both trace methods produce the same numbers as the per-demon reference
//! up to rounding (`tests/core/horde_matches_reference.rs`, `tests/core`).

use super::block::Block;
use super::rounding::WeightStore;
use super::stream::Change;
use super::trace::{Advance, EpochTrace, Plan, Shared, Signals, TraceMethod, TraceRule};
use crate::error::Result;
use crate::learn::{Learner, StepSize, Trace};
use crate::question::{ActionTaken, Cumulant, StateValue, TargetPolicy};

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

/// A group of demons with one shared trace.
pub(crate) struct Group {
    pub key: GroupKey,
    /// The shared trace, as the group's resolved method holds it.
    pub trace: Shared,
    pub plan: Plan,
    pub blocks: Vec<Block>,
    pub features: usize,
    /// alpha_t for the current x_t (true online groups).
    pub alpha_t: f64,
}

impl Group {
    /// A group of `members` over `features` columns in blocks of the lengths
    /// `block_lens` (in order), its trace held as `method` resolves for it.
    pub fn new(
        key: GroupKey,
        method: TraceMethod,
        features: usize,
        members: Vec<Member>,
        block_lens: &[usize],
        store: WeightStore,
    ) -> Self {
        let gtd = key.learner == Learner::Gtd;
        let half = store == WeightStore::F16;
        let trace = Shared::new(method, gtd, &key.gamma, &key.lambda, features);
        let deferred = trace.epochs().is_some();
        let mut members = members.into_iter();
        let blocks = block_lens
            .iter()
            .map(|&len| {
                let chunk: Vec<Member> = members.by_ref().take(len).collect();
                Block::new(chunk, features, gtd, deferred, half)
            })
            .collect();
        Group {
            key,
            trace,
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

    /// How the group holds its trace.
    pub fn method(&self) -> TraceMethod {
        self.trace.method()
    }

    /// Nonzero entries of the shared trace.
    pub fn trace_nnz(&self) -> usize {
        self.trace.nnz()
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

    pub fn trace_rule(&self) -> TraceRule {
        match self.key.learner {
            Learner::Td(Trace::Accumulating) => TraceRule::Accumulating,
            Learner::Td(Trace::Replacing) => TraceRule::Replacing,
            Learner::TrueOnline => TraceRule::Dutch,
            // GTD accumulates; a learner the groups have no kernel for never
            // reaches one (the builder runs it per demon).
            _ => TraceRule::Accumulating,
        }
    }

    /// Begins an episode at x_0 (at horde step `step`): cuts the trace to
    /// e_0 = x_0 (alpha_0 x_0 for dutch traces) and computes the predictions,
    /// block by block, calling `after_block` after each.
    pub fn start(&mut self, x: &[u32], step: u64, after_block: &mut dyn FnMut()) {
        self.alpha_t = self.key.trace_step.map_or(0.0, |s| s.at(x.len()));
        let add = if self.trace_rule() == TraceRule::Dutch {
            self.alpha_t
        } else {
            1.0
        };
        let plan = &mut self.plan;
        let deferred = match &mut self.trace {
            Shared::Deferred { epochs, .. } => {
                epochs.restart(x, add, &mut plan.evict, &mut plan.cut, &mut plan.lazy);
                true
            }
            Shared::Direct { trace, .. } => {
                trace.restart(x, add);
                false
            }
        };
        for block in &mut self.blocks {
            block.flush_runs();
            if deferred {
                block.writes_at(step, true);
                block.enter_epoch(plan);
            }
            block.start(x, step);
            after_block();
        }
    }

    /// Plans this step from x_t (`x`) to x_{t+1} (`x_next`) under `sig` and
    /// advances the shared trace to e_{t+1}; the blocks then each run
    /// [`Block::step`] with the view returned beside them.
    pub fn plan(
        &mut self,
        x: &[u32],
        x_next: &[u32],
        change: Option<Change<'_>>,
        sig: Signals,
    ) -> (GroupView<'_>, &mut [Block]) {
        let rule = self.trace_rule();
        let gtd = self.key.learner == Learner::Gtd;
        self.plan.clear(
            self.alpha_t,
            (rule == TraceRule::Dutch || gtd).then_some((x, x_next)),
        );
        let alpha_next = self.key.trace_step.map_or(0.0, |s| s.at(x_next.len()));
        let step = Advance {
            rule,
            x,
            x_next,
            change,
            sig,
            alpha_next,
        };
        self.trace.advance(&step, &mut self.plan);
        self.alpha_t = alpha_next;
        (
            GroupView {
                plan: &self.plan,
                learner: self.key.learner,
                epochs: self.trace.epochs().map_or(Epochs::Direct, Epochs::Now),
                sig,
            },
            &mut self.blocks,
        )
    }

    /// The weights of the demon at `slot` of block `block`, as f64 (U, its
    /// waiting writes and ê S for deferred).
    pub fn weights(&self, block: usize, slot: usize) -> Vec<f64> {
        let b = &self.blocks[block];
        let mut w: Vec<f64> = (0..self.features)
            .map(|j| f64::from(b.weight(j, slot)) + b.runs.pending(j, slot))
            .collect();
        if let Some(tr) = self.trace.epochs() {
            for (j, w) in w.iter_mut().enumerate() {
                *w += b.deferred_share(tr, j, slot);
            }
        }
        w
    }

    /// Zeroes the demon at `slot` of block `block`. Its deferred share
    /// (ê S) goes with S, so its weights are exactly 0 afterwards.
    pub fn reset(&mut self, block: usize, slot: usize) {
        self.blocks[block].reset(slot, self.features);
    }
}

/// The group's trace as a block's step sees it.
#[derive(Clone, Copy)]
pub(crate) enum Epochs<'a> {
    /// The trace is held directly.
    Direct,
    /// Deferred, as this step's plan left it (e_{t+1}).
    Now(&'a EpochTrace),
    /// Deferred, planned steps ahead already ([`super::recorded`]): the
    /// demons frozen at this step wait for [`Block::settle_frozen`].
    Later,
}

/// A group's read-only step data, shared by its blocks.
#[derive(Clone, Copy)]
pub(crate) struct GroupView<'a> {
    pub plan: &'a Plan,
    pub learner: Learner,
    /// The deferred trace, if the group holds one.
    pub epochs: Epochs<'a>,
    /// rho_t, gamma(S_{t+1}) and lambda(S_{t+1}).
    pub sig: Signals,
}
