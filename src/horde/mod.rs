//! The horde: thousands of demons learning at once from one shared feature vector.
//!
//! [`HordeBuilder`] groups demons that can share an eligibility trace (same
//! continuation, trace decay, target policy and trace rule) and lays out each
//! group's weights feature-major in blocks of demons; [`Horde::step`] then
//! updates every block in parallel, with user-written [`Demon`]s running in the
//! same step. Each block's arithmetic is fixed, so results do not depend on the
//! number of threads. [`Horde::step_recorded`] learns a recording with the
//! same numbers, each block taking a chunk of steps in a row. [`ReferenceHorde`] is the plain per-demon implementation
//! the fast path is tested against. This module does not act: control reads
//! predictions from here, never the other way round.

mod block;
mod builder;
mod checkpointing;
mod columns;
mod control;
mod custom;
mod dispatch;
mod group;
mod gtd;
mod half;
mod kernels;
mod lanes;
mod phases;
mod recorded;
mod reference;
mod rounding;
mod runs;
mod rupee;
mod state;
mod step;
mod stream;
mod trace;

pub use builder::HordeBuilder;
#[cfg(feature = "experiments")]
pub(crate) use columns::Columns;
pub use control::{ControlSpec, GqDemon};
pub use custom::{Demon, Experience, PlainDemon};
pub use phases::{PhaseMeans, StepPhases};
pub use recorded::{CHUNK_STEPS, Recorded};
pub use reference::ReferenceHorde;
pub use rounding::WeightStore;
pub use rupee::RupeeParams;
pub use stream::SensorPolicy;
pub use trace::TraceMethod;

use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::learn::{Answer, Learner, Trace};
use crate::question::{ActionTaken, Question, TargetPolicy};
use block::StepInput;
use group::Group;
use rupee::Rupee;
use stream::{FeatureStream, check_signal, first_nonfinite};
use trace::Signals;

/// A declarative demon: a question, an answer, and a name for reports.
#[derive(Clone, Debug)]
pub struct DemonSpec {
    /// A name for reports.
    pub name: String,
    /// What it predicts.
    pub question: Question,
    /// How it learns.
    pub answer: Answer,
}

impl DemonSpec {
    /// A demon named `name`.
    pub fn new(name: impl Into<String>, question: Question, answer: Answer) -> Self {
        DemonSpec {
            name: name.into(),
            question,
            answer,
        }
    }

    /// Checks every parameter; `index` and the name locate the demon in errors.
    pub fn validate(&self, index: usize, sensors: usize) -> Result<()> {
        // The context is written out only for a spec that fails.
        if self.check("", sensors).is_ok() {
            return Ok(());
        }
        self.check(&format!("demon {index} ('{}')", self.name), sensors)
    }

    fn check(&self, what: &str, sensors: usize) -> Result<()> {
        self.question.validate(what, sensors)?;
        self.answer.validate(what)?;
        if !self.answer.learner.off_policy() && !self.question.policy.is_on_policy() {
            return Err(Error::invalid(
                format!("{what}: learner"),
                format!(
                    "{:?} is on-policy only; use TD(lambda) or GTD(lambda) off-policy",
                    self.answer.learner
                ),
            ));
        }
        Ok(())
    }
}

/// Index of a demon in its horde, in the order demons were added.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct DemonId(pub(crate) usize);

impl DemonId {
    /// The demon's index: its place in the order demons were added, and in
    /// [`Horde::predictions`].
    pub fn index(self) -> usize {
        self.0
    }
}

/// Where a demon's state lives.
#[derive(Clone, Copy, Debug)]
enum Slot {
    Batched {
        group: usize,
        block: usize,
        slot: usize,
    },
    Custom(usize),
}

/// Summary of one trace-sharing group, for reports.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupStats {
    /// Learning rule.
    pub learner: Learner,
    /// The continuation if constant.
    pub gamma: Option<f64>,
    /// The trace decay if constant.
    pub lambda: Option<f64>,
    /// Demons in the group.
    pub demons: usize,
    /// Nonzero entries of the shared trace now.
    pub trace_nnz: usize,
    /// How the trace is held.
    pub method: TraceMethod,
}

/// Thousands of demons learning from one stream; see the [module docs](self).
pub struct Horde {
    stream: FeatureStream,
    groups: Vec<Group>,
    signals: Vec<Signals>,
    custom: Vec<(usize, Box<dyn Demon>)>,
    slots: Vec<Slot>,
    names: Vec<String>,
    predictions: Vec<f64>,
    pool: Option<rayon::ThreadPool>,
    /// Whether the horde is large enough to pay for its pool.
    parallel: bool,
    /// Steps kept on the calling thread whatever the size ([`Horde::set_single_threaded`]).
    single_threaded: bool,
    steps: u64,
    ude_rate: f64,
    /// Actions of the control demons (0 if there are none).
    actions: usize,
    rupee: Vec<Rupee>,
    /// Nanoseconds the latest step spent coding features.
    coding_ns: u64,
    sensor_policy: SensorPolicy,
    /// Observations skipped for a non-finite reading.
    skipped: u64,
    /// Observations taken in: started on, learned from or skipped.
    observations: u64,
    /// A skipped observation broke the stream: the next finite one restarts it.
    awaiting: bool,
}

/// What a demon's recent TD errors say about its learning.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Diagnostics {
    /// Unexpected demon error (White 2015): |mean delta| / (sd delta + 1e-12),
    /// over exponential averages; large when the demon is surprised in a consistent direction.
    pub ude: f64,
    /// The exponential average of delta.
    pub delta_mean: f64,
    /// The exponential standard deviation of delta.
    pub delta_sd: f64,
    /// The step at which the demon's TD error first became NaN or infinite.
    pub nonfinite_since: Option<u64>,
}

impl Horde {
    /// Number of demons.
    pub fn len(&self) -> usize {
        self.predictions.len()
    }

    /// Whether the horde has no demons.
    pub fn is_empty(&self) -> bool {
        self.predictions.is_empty()
    }

    /// Length of the shared feature vector.
    pub fn features(&self) -> usize {
        self.stream.map.len()
    }

    /// The shared feature construction.
    pub fn feature_map(&self) -> &dyn FeatureMap {
        self.stream.map.as_ref()
    }

    /// Active features of the latest observation, sorted.
    pub fn active(&self) -> &[u32] {
        &self.stream.x
    }

    /// Nanoseconds the latest step spent checking and coding the observation.
    pub fn last_coding_ns(&self) -> u64 {
        self.coding_ns
    }

    /// Threads a step runs its blocks on: 1 when the horde is too small to pay
    /// for waking a pool, else the pool's.
    pub fn threads_in_step(&self) -> usize {
        if !self.runs_parallel() {
            return 1;
        }
        dispatch::threads(self.pool.as_ref())
    }

    /// Keeps the steps on the calling thread (`true`), or lets them run on the
    /// pool again where the horde is large enough (`false`, as built). The
    /// results are the same bits either way; what differs is the time.
    pub fn set_single_threaded(&mut self, single: bool) {
        self.single_threaded = single;
    }

    fn runs_parallel(&self) -> bool {
        self.parallel && !self.single_threaded
    }

    /// Faults every page of the weights in (a write to each), so that the
    /// first step over features not yet seen pays no page faults: timing
    /// experiments start here from equally resident weights.
    pub fn make_resident(&mut self) {
        for b in self.groups.iter_mut().flat_map(|g| &mut g.blocks) {
            b.make_resident();
            if let Some(g) = &mut b.gtd {
                g.h.make_resident();
            }
        }
    }

    /// Holds the batched TD and true online demons' weights as `store` from
    /// now on, emulated: every column written is rounded stochastically to
    /// the store's values (see `horde::rounding`; GTD groups stay f32). For
    /// measuring what a 16-bit store would cost in accuracy, not its speed.
    pub fn emulate_store(&mut self, store: WeightStore) {
        for b in self.groups.iter_mut().flat_map(|g| &mut g.blocks) {
            if !b.half {
                b.round_to(store);
            }
        }
    }

    /// Learning steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Every demon's id, in the order they were added.
    pub fn ids(&self) -> impl Iterator<Item = DemonId> + use<> {
        (0..self.len()).map(DemonId)
    }

    /// The id of the demon at `index` (None past the last demon).
    pub fn id(&self, index: usize) -> Option<DemonId> {
        (index < self.len()).then_some(DemonId(index))
    }

    /// A demon's name (None for an id of another, larger horde).
    pub fn name(&self, id: DemonId) -> Option<&str> {
        self.names.get(id.0).map(String::as_str)
    }

    /// Every demon's prediction for the latest observation, indexed by [`DemonId`].
    pub fn predictions(&self) -> &[f64] {
        &self.predictions
    }

    /// One demon's prediction for the latest observation (None for an id of
    /// another, larger horde).
    pub fn prediction(&self, id: DemonId) -> Option<f64> {
        self.predictions.get(id.0).copied()
    }

    /// A control demon's action values q(S, .) for the latest observation.
    pub fn action_values(&self, id: DemonId) -> Option<&[f64]> {
        match self.slots.get(id.0)? {
            Slot::Custom(k) => self.custom[*k].1.action_values(),
            Slot::Batched { .. } => None,
        }
    }

    /// A batched demon's weights (None for user-written demons).
    pub fn weights(&self, id: DemonId) -> Option<Vec<f64>> {
        match self.slots.get(id.0)? {
            Slot::Batched { group, block, slot } => Some(
                self.stream
                    .by_feature(self.groups[*group].weights(*block, *slot)),
            ),
            Slot::Custom(_) => None,
        }
    }

    /// A batched demon's diagnostics (None for user-written demons).
    pub fn diagnostics(&self, id: DemonId) -> Option<Diagnostics> {
        let Slot::Batched { group, block, slot } = *self.slots.get(id.0)? else {
            return None;
        };
        let b = &self.groups[group].blocks[block];
        let mean = b.delta_mean[slot];
        let sd = (b.delta_sq[slot] - mean * mean).max(0.0).sqrt();
        Some(Diagnostics {
            ude: mean.abs() / (sd + 1e-12),
            delta_mean: mean,
            delta_sd: sd,
            nonfinite_since: b.nonfinite[slot],
        })
    }

    /// Every RUPEE monitor's value, in the order they were asked for.
    pub fn rupee_values(&self) -> impl Iterator<Item = f64> + '_ {
        self.rupee.iter().map(Rupee::value)
    }

    /// RUPEE of a monitored demon (see [`HordeBuilder::monitor_rupee`]).
    pub fn rupee(&self, id: DemonId) -> Option<f64> {
        self.rupee
            .iter()
            .find(|r| r.demon == id.0)
            .map(Rupee::value)
    }

    /// Zeroes a batched demon's weights and diagnostics, and the RUPEE
    /// monitor watching it, and lets a frozen demon learn again.
    pub fn reset(&mut self, id: DemonId) -> Result<()> {
        match self.slots.get(id.0) {
            Some(&Slot::Batched { group, block, slot }) => {
                self.groups[group].reset(block, slot);
                self.predictions[id.0] = 0.0;
                for r in self.rupee.iter_mut().filter(|r| r.demon == id.0) {
                    r.reset();
                }
                Ok(())
            }
            _ => Err(Error::invalid(
                format!("demon {}", id.0),
                "is not a batched demon of this horde",
            )),
        }
    }

    /// Every demon frozen because its TD error or a weight it would store
    /// became non-finite, with the step it happened (for a user-written demon,
    /// what its [`Demon::nonfinite_since`] says).
    pub fn nonfinite(&self) -> Vec<(DemonId, u64)> {
        let mut out: Vec<(DemonId, u64)> = self
            .groups
            .iter()
            .flat_map(|g| &g.blocks)
            .flat_map(|b| b.ids.iter().zip(&b.nonfinite))
            .filter_map(|(&id, f)| f.map(|t| (DemonId(id), t)))
            .chain(
                self.custom
                    .iter()
                    .filter_map(|(id, d)| d.nonfinite_since().map(|t| (DemonId(*id), t))),
            )
            .collect();
        out.sort();
        out
    }

    /// The trace-sharing groups, in order of their first demon.
    pub fn groups(&self) -> Vec<GroupStats> {
        self.groups
            .iter()
            .map(|g| GroupStats {
                learner: g.key.learner,
                gamma: g.key.gamma.constant(),
                lambda: g.key.lambda.constant(),
                demons: g.len(),
                trace_nnz: g.trace_nnz(),
                method: g.method(),
            })
            .collect()
    }

    /// What the step does with a NaN or infinite reading.
    pub fn sensor_policy(&self) -> SensorPolicy {
        self.sensor_policy
    }

    /// Observations skipped for a NaN or infinite reading ([`SensorPolicy::Skip`]).
    pub fn skipped_observations(&self) -> u64 {
        self.skipped
    }

    /// Observations taken in by [`start`](Self::start) and the steps, whether
    /// learned from, begun on or skipped; refused ones do not count. A
    /// checkpoint keeps it, so a reader of a recorded stream knows where to resume.
    pub fn observations(&self) -> u64 {
        self.observations
    }
}
