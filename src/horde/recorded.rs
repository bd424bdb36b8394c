//! Learning from a recording: a run of observations stepped in chunks, each
//! block taking a chunk's steps one after another while its active columns
//! are still in cache.
//!
//! A group's plan for a step depends on the features and the signals only,
//! never on the weights, so a chunk's plans are made first, in order, and
//! each block then applies them in order: the arithmetic of stepping one
//! observation at a time, so the same bits. What changes is the memory
//! traffic. Consecutive feature vectors share most of their columns, so a
//! block whose columns are far beyond the caches reads them from memory
//! about once a chunk instead of once a step.

use rayon::prelude::*;

use super::block::{Block, StepInput};
use super::group::{Epochs, GroupView};
use super::stream::{Changes, SensorPolicy, first_nonfinite};
use super::trace::{Advance, EpochTrace, Plan, Shared, Signals, TraceRule};
use super::{Group, Horde};
use crate::error::Result;
use crate::question::ActionTaken;

/// Steps a chunk holds. The columns a block touches over a chunk stay in
/// the last-level cache beside another thread's block: on nexting, 32
/// consecutive steps touch about 1,270 distinct columns (457 a step, 86 of
/// them new), 5.6 MB for a block of 1,111 demons. Chunks of 8 and 16 steps
/// were slower at 100,000 demons, 64 no faster.
pub const CHUNK_STEPS: usize = 32;

/// One recorded transition: the observation it reached, whether the
/// episode ended there, and (for off-policy demons) the action taken before
/// it with its behaviour probability.
#[derive(Clone, Copy, Debug)]
pub struct Recorded<'a> {
    /// S_{t+1}.
    pub observation: &'a [f64],
    /// The episode ends at S_{t+1} (every continuation is 0 on this step).
    pub terminal: bool,
    /// A_t and mu(A_t | S_t), as [`Horde::step_after`] takes them.
    pub taken: Option<ActionTaken>,
}

impl<'a> From<&'a [f64]> for Recorded<'a> {
    /// A step of a continuing, on-policy stream to `observation`.
    fn from(observation: &'a [f64]) -> Self {
        Recorded {
            observation,
            terminal: false,
            taken: None,
        }
    }
}

impl<'a> From<&'a Vec<f64>> for Recorded<'a> {
    fn from(observation: &'a Vec<f64>) -> Self {
        Recorded::from(observation.as_slice())
    }
}

/// One step of one group, as planned.
#[derive(Default)]
struct Planned {
    plan: Plan,
    /// alpha_{t+1} of a true online group.
    alpha_next: f64,
}

/// What every group reads of one step.
#[derive(Default)]
struct Transition {
    x: Vec<u32>,
    x_next: Vec<u32>,
    /// How x_next differs from x.
    changes: Changes,
    active_now: usize,
    observation: Vec<f64>,
    step: u64,
    /// Each group's signals.
    signals: Vec<Signals>,
}

/// A group's part of a chunk.
#[derive(Default)]
struct GroupChunk {
    /// The plan of each step.
    plans: Vec<Planned>,
    /// The trace rule, and the deferred trace as the chunk began.
    rule: Option<TraceRule>,
    start: Option<Shared>,
    /// Each block's predictions after each step (`[s * len + slot]`).
    seen: Vec<Vec<f64>>,
}

impl Horde {
    /// Whether [`step_recorded`](Self::step_recorded) takes its steps in
    /// chunks: not with user-written or control demons or RUPEE monitors.
    /// Under [`SensorPolicy::Skip`] a skipped observation and the one that
    /// begins the next episode are taken alone, between chunks.
    pub fn learns_in_chunks(&self) -> bool {
        self.custom.is_empty() && self.rupee.is_empty() && self.actions == 0
    }

    /// Whether `observation` must be taken by a step of its own: under
    /// [`SensorPolicy::Skip`], one with a non-finite reading (skipped) or
    /// the one after a skip (which begins an episode without learning).
    fn taken_alone(&self, observation: &[f64]) -> bool {
        self.awaiting
            || (self.sensor_policy == SensorPolicy::Skip && first_nonfinite(observation).is_some())
    }

    /// One transition stepped as [`step_after`](Self::step_after) (or
    /// [`step`](Self::step)) steps it.
    fn step_alone(&mut self, r: Recorded<'_>) -> Result<()> {
        match r.taken {
            Some(taken) => self.step_after(taken, r.observation, r.terminal),
            None => self.step(r.observation, r.terminal),
        }
    }

    /// Learns from `transitions` in order (observations, or [`Recorded`]
    /// transitions), with the numbers of as many calls of
    /// [`step_after`](Self::step_after) (the same bits), calling
    /// `each(k, predictions)` with the predictions after the k-th.
    /// The steps run in chunks of [`CHUNK_STEPS`], each block taking a
    /// chunk's steps one after another: for a horde whose weights are far
    /// beyond the caches, fewer trips to memory than stepping one
    /// observation at a time (`horde bench --recorded`: 1.4 to 1.8 times
    /// the steps per second at 100,000 nexting demons; at 1,000, whose
    /// weights live in the last-level cache, 0.7 to 1.5 times).
    ///
    /// `each` hears of a chunk's steps once the whole chunk is learned. A
    /// transition [`step_after`](Self::step_after) would refuse stops the
    /// run there with its error: the steps before it are learned (and
    /// reported), it and the rest are not. A horde with user-written demons,
    /// control demons or RUPEE monitors takes its steps one at a time here,
    /// with the same results; under [`SensorPolicy::Skip`] a skipped
    /// observation and the one after it are stepped alone, between chunks
    /// (`each` hears of them too, the predictions unchanged by a skip).
    ///
    /// ```
    /// use horde::features::{TileCoderBuilder, TileGroup};
    /// use horde::horde::{DemonSpec, Horde};
    /// use horde::learn::{Answer, StepSize};
    /// use horde::question::{Cumulant, Question};
    ///
    /// let coder = TileCoderBuilder::new(1, 8)
    ///     .group(TileGroup::single(0, 0.0, 1.0, 10))
    ///     .build()
    ///     .unwrap();
    /// let spec = DemonSpec::new(
    ///     "sensor 0, 10 steps ahead",
    ///     Question::new(Cumulant::Sensor(0), 0.9),
    ///     Answer::td(0.9, StepSize::PerActive(0.1)),
    /// );
    /// let (mut online, mut recorded) = (Horde::builder(coder.clone()), Horde::builder(coder));
    /// online.add(spec.clone()).unwrap();
    /// recorded.add(spec).unwrap();
    /// let (mut online, mut recorded) = (online.build().unwrap(), recorded.build().unwrap());
    /// let log: Vec<Vec<f64>> = (0..100).map(|t| vec![(t as f64 * 0.1).sin() * 0.5 + 0.5]).collect();
    /// online.start(&log[0]).unwrap();
    /// recorded.start(&log[0]).unwrap();
    /// let mut predictions = Vec::new();
    /// recorded
    ///     .step_recorded(&log[1..], |_, v| predictions.push(v[0]))
    ///     .unwrap();
    /// for (o, &v) in log[1..].iter().zip(&predictions) {
    ///     online.step(o, false).unwrap();
    ///     assert_eq!(online.predictions()[0].to_bits(), v.to_bits());
    /// }
    /// ```
    pub fn step_recorded<'a, T: Into<Recorded<'a>>>(
        &mut self,
        transitions: impl IntoIterator<Item = T>,
        mut each: impl FnMut(usize, &[f64]),
    ) -> Result<()> {
        let one_at_a_time = !self.learns_in_chunks();
        let mut transitions = transitions.into_iter().map(Into::into);
        if one_at_a_time {
            for (k, r) in transitions.enumerate() {
                self.step_alone(r)?;
                each(k, &self.predictions);
            }
            return Ok(());
        }
        let mut steps: Vec<Transition> = Vec::new();
        let mut groups: Vec<GroupChunk> = Vec::new();
        groups.resize_with(self.groups.len(), GroupChunk::default);
        let mut done = 0;
        loop {
            let (mut n, mut failure, mut alone) = (0, None, None);
            while n < CHUNK_STEPS {
                let Some(r) = transitions.next() else { break };
                if self.taken_alone(r.observation) {
                    alone = Some(r);
                    break;
                }
                if steps.len() == n {
                    steps.push(Transition::default());
                }
                if let Err(e) = self.take_in(r, &mut steps[n]) {
                    failure = Some(e);
                    break;
                }
                n += 1;
            }
            self.run_chunk(&steps[..n], &mut groups);
            self.report(&steps[..n], &groups, done, &mut each);
            done += n;
            if let Some(e) = failure {
                return Err(e);
            }
            match alone {
                Some(r) => {
                    self.step_alone(r)?;
                    each(done, &self.predictions);
                    done += 1;
                }
                None if n < CHUNK_STEPS => return Ok(()),
                None => {}
            }
        }
    }

    /// Checks and codes the transition's observation and evaluates every
    /// group's signals for the step to it, into `t`, and moves the stream
    /// on; no group has planned the step yet. Fails, having changed
    /// nothing, where [`step`](Self::step) would.
    fn take_in(&mut self, r: Recorded<'_>, t: &mut Transition) -> Result<()> {
        let observation = r.observation;
        if let Some(taken) = r.taken {
            taken.validate()?;
        }
        self.stream.check_started()?;
        let coding = std::time::Instant::now();
        self.stream.next(observation)?;
        self.coding_ns = coding.elapsed().as_nanos() as u64;
        self.evaluate_signals(observation, r.terminal, r.taken)?;
        t.x.clone_from(&self.stream.cols);
        t.x_next.clone_from(&self.stream.cols_next);
        if !self.groups.is_empty() {
            t.changes.find(&t.x, &t.x_next);
        }
        t.active_now = self.stream.x.len();
        t.observation.clear();
        t.observation.extend_from_slice(observation);
        t.step = self.steps;
        t.signals.clone_from(&self.signals);
        self.stream.advance(observation);
        self.steps += 1;
        self.observations += 1;
        Ok(())
    }

    /// Each group plans the chunk's steps in order, then each of its blocks
    /// runs all of them in order, keeping its predictions after each.
    fn run_chunk(&mut self, steps: &[Transition], chunks: &mut [GroupChunk]) {
        if steps.is_empty() {
            return;
        }
        let ude_rate = self.ude_rate;
        let parallel = self.runs_parallel();
        let run = |g: usize, group: &mut Group, chunk: &mut GroupChunk| {
            let deferred = group.trace.epochs().is_some();
            let GroupChunk {
                plans,
                rule,
                start,
                seen,
            } = chunk;
            *rule = Some(group.trace_rule());
            match (start.as_mut(), deferred) {
                (Some(start), true) => start.clone_from(&group.trace),
                _ => *start = deferred.then(|| group.trace.clone()),
            }
            plans.resize_with(steps.len(), Planned::default);
            for (t, p) in steps.iter().zip(plans.iter_mut()) {
                let (view, _) = group.plan(&t.x, &t.x_next, Some(t.changes.of(&t.x)), t.signals[g]);
                p.plan.copy_from(view.plan);
                p.alpha_next = group.alpha_t;
            }
            let (learner, plans, rule, start) = (group.key.learner, &*plans, *rule, &*start);
            seen.resize_with(group.blocks.len(), Vec::new);
            let run_block = |(block, seen): (&mut Block, &mut Vec<f64>)| {
                let len = block.len;
                seen.resize(steps.len() * len, 0.0);
                for (s, (t, p)) in steps.iter().zip(plans).enumerate() {
                    let view = GroupView {
                        plan: &p.plan,
                        learner,
                        epochs: if deferred {
                            Epochs::Later
                        } else {
                            Epochs::Direct
                        },
                        sig: t.signals[g],
                    };
                    let input = StepInput {
                        x: &t.x,
                        x_next: &t.x_next,
                        change: Some(t.changes.of(&t.x)),
                        active_now: t.active_now,
                        observation: &t.observation,
                        step: t.step,
                        ude_rate,
                        phases: None,
                    };
                    block.step(&view, &input);
                    if block.froze
                        && let Some(trace) = trace_after(start, rule, plans, g, steps, s)
                    {
                        block.settle_frozen(t.step, &trace);
                    }
                    seen[s * len..][..len].copy_from_slice(&block.v);
                }
            };
            if parallel {
                let blocks = group.blocks.par_iter_mut().zip(seen.par_iter_mut());
                blocks.for_each(run_block);
            } else {
                group
                    .blocks
                    .iter_mut()
                    .zip(seen.iter_mut())
                    .for_each(run_block);
            }
        };
        let groups = &mut self.groups;
        if parallel {
            let mut run_all = || {
                let each = groups.par_iter_mut().zip(chunks.par_iter_mut());
                each.enumerate()
                    .for_each(|(g, (group, chunk))| run(g, group, chunk))
            };
            match &self.pool {
                Some(pool) => pool.install(run_all),
                None => run_all(),
            }
        } else {
            let each = groups.iter_mut().zip(chunks.iter_mut()).enumerate();
            each.for_each(|(g, (group, chunk))| run(g, group, chunk));
        }
    }

    /// Calls `each` with the predictions after each of the chunk's steps,
    /// numbered from `first`; the horde's predictions are then the last step's.
    fn report(
        &mut self,
        steps: &[Transition],
        chunks: &[GroupChunk],
        first: usize,
        each: &mut impl FnMut(usize, &[f64]),
    ) {
        for s in 0..steps.len() {
            for (group, chunk) in self.groups.iter().zip(chunks) {
                for (b, seen) in group.blocks.iter().zip(&chunk.seen) {
                    for (&id, &v) in b.ids.iter().zip(&seen[s * b.len..][..b.len]) {
                        self.predictions[id] = v;
                    }
                }
            }
            each(first + s, &self.predictions);
        }
    }
}

/// Group g's deferred trace as step s of the chunk left it, replayed from
/// `start`, the trace as the chunk began, with the group's `rule` and
/// `plans`: what a demon frozen at that step needs (rare).
fn trace_after(
    start: &Option<Shared>,
    rule: Option<TraceRule>,
    plans: &[Planned],
    g: usize,
    steps: &[Transition],
    s: usize,
) -> Option<EpochTrace> {
    let (mut trace, rule) = (start.clone()?, rule?);
    let mut plan = Plan::default();
    for (t, p) in steps.iter().zip(plans).take(s + 1) {
        plan.clear(0.0, None);
        let step = Advance {
            rule,
            x: &t.x,
            x_next: &t.x_next,
            change: Some(t.changes.of(&t.x)),
            sig: t.signals[g],
            alpha_next: p.alpha_next,
        };
        trace.advance(&step, &mut plan);
    }
    trace.epochs().cloned()
}
