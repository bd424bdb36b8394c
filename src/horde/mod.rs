//! The horde: thousands of demons learning at once from one shared feature vector.
//!
//! [`HordeBuilder`] groups demons that can share an eligibility trace (same
//! continuation, trace decay, target policy and trace rule) and lays out each
//! group's weights feature-major in blocks of demons; [`Horde::step`] then
//! updates every block in parallel, with user-written [`Demon`]s running in the
//! same step. Each block's arithmetic is fixed, so results do not depend on the
//! number of threads. [`ReferenceHorde`] is the plain per-demon implementation
//! the fast path is tested against. This module does not act: control reads
//! predictions from here, never the other way round.

mod columns;
mod control;
mod custom;
mod group;
mod kernels;
mod reference;
mod rupee;
mod stream;

#[cfg(feature = "experiments")]
pub(crate) use columns::Columns;
pub use control::{ControlSpec, GqDemon};
pub use custom::{Demon, PlainDemon, Transition};
pub use group::TraceMethod;
pub use reference::ReferenceHorde;
pub use rupee::RupeeParams;
pub use stream::SensorPolicy;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::learn::{Answer, Learner, Trace};
use crate::question::{ActionTaken, Question, TargetPolicy};
use group::{Block, Group, GroupKey, GroupView, Member, Signals, StepInput};
use rupee::Rupee;
use stream::{FeatureStream, check_signal, first_nonfinite};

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
        let what = format!("demon {index} ('{}')", self.name);
        self.question.validate(&what, sensors)?;
        self.answer.validate(&what)?;
        let on_policy_only = matches!(self.answer.learner, Learner::TrueOnline | Learner::Autostep);
        if on_policy_only && !self.question.policy.is_on_policy() {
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
pub struct DemonId(pub usize);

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

/// Collects demons and builds a [`Horde`].
pub struct HordeBuilder {
    features: Box<dyn FeatureMap>,
    specs: Vec<DemonSpec>,
    custom: Vec<(usize, Box<dyn Demon>)>,
    count: usize,
    threads: Option<usize>,
    method: TraceMethod,
    block_demons: Option<usize>,
    ude_rate: f64,
    rupee: Vec<(DemonId, RupeeParams)>,
    sensor_policy: SensorPolicy,
}

impl HordeBuilder {
    /// Adds a demon after checking it; it is batched unless its learner keeps
    /// per-weight state of its own (Autostep), which then runs unbatched in the same step.
    pub fn add(&mut self, spec: DemonSpec) -> Result<DemonId> {
        spec.validate(self.count, self.features.sensors())?;
        if spec.answer.learner == Learner::Autostep {
            let (n, m) = (self.features.len(), self.features.max_active());
            return Ok(self.add_custom(Box::new(PlainDemon::with_active(spec, n, m)?)));
        }
        self.specs.push(spec);
        self.count += 1;
        Ok(DemonId(self.count - 1))
    }

    /// Adds a GQ(lambda) control demon over the horde's features.
    pub fn add_control(&mut self, spec: ControlSpec) -> Result<DemonId> {
        spec.cumulant.validate(
            &format!("control demon '{}': cumulant", spec.name),
            self.features.sensors(),
        )?;
        let demon = GqDemon::new(spec, self.features.len())?;
        Ok(self.add_custom(Box::new(demon)))
    }

    /// Adds a user-written demon; it runs inside the same parallel step.
    pub fn add_custom(&mut self, demon: Box<dyn Demon>) -> DemonId {
        self.custom.push((self.count, demon));
        self.count += 1;
        DemonId(self.count - 1)
    }

    /// Runs the step on a pool of `n` threads (default: rayon's global pool).
    pub fn threads(mut self, n: usize) -> Self {
        self.threads = Some(n);
        self
    }

    /// How every group holds its trace (default: [`TraceMethod::Auto`], exact).
    pub fn trace_method(mut self, method: TraceMethod) -> Self {
        self.method = method;
        self
    }

    /// Demons per block (default: sized so a block's active columns fit in cache).
    pub fn block_demons(mut self, n: usize) -> Self {
        self.block_demons = Some(n);
        self
    }

    /// Tracks RUPEE for a batched TD(lambda) (accumulating) or GTD(lambda) demon.
    /// It costs O(n) per step per monitored demon.
    pub fn monitor_rupee(mut self, id: DemonId, params: RupeeParams) -> Self {
        self.rupee.push((id, params));
        self
    }

    /// Rate of the exponential averages behind UDE (default 0.01, about the last 100 steps).
    pub fn ude_rate(mut self, rate: f64) -> Self {
        self.ude_rate = rate;
        self
    }

    /// What to do with an observation holding a NaN or infinite reading
    /// (default [`SensorPolicy::Reject`]: the step is refused with an error).
    pub fn sensor_policy(mut self, policy: SensorPolicy) -> Self {
        self.sensor_policy = policy;
        self
    }

    /// Groups the demons and allocates their weights, after checking every
    /// parameter, the feature map, and that the weights fit in the memory
    /// this machine has available.
    pub fn build(self) -> Result<Horde> {
        self.features.validate()?;
        if !(self.ude_rate > 0.0 && self.ude_rate <= 1.0) {
            return Err(Error::invalid(
                "ude_rate",
                format!("{} must lie in (0, 1]", self.ude_rate),
            ));
        }
        match self.method {
            TraceMethod::Direct { threshold } if !(threshold >= 0.0 && threshold.is_finite()) => {
                return Err(Error::invalid(
                    "trace method: threshold",
                    format!("{threshold} must be finite and at least 0"),
                ));
            }
            TraceMethod::Deferred { rebase_below }
                if !(rebase_below > 0.0 && rebase_below < 1.0) =>
            {
                return Err(Error::invalid(
                    "trace method: rebase_below",
                    format!("{rebase_below} must lie strictly between 0 and 1"),
                ));
            }
            _ => {}
        }
        if self.block_demons == Some(0) {
            return Err(Error::invalid("block_demons", "must be at least 1"));
        }
        let pool = match self.threads {
            None => None,
            Some(0) => return Err(Error::invalid("threads", "must be at least 1")),
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| Error::invalid("threads", e.to_string()))?,
            ),
        };
        let n = self.features.len();
        // f32 weights per batched demon, twice for GTD(lambda)'s secondary weights.
        let columns: u64 = self
            .specs
            .iter()
            .map(|s| {
                if s.answer.learner == Learner::Gtd {
                    2
                } else {
                    1
                }
            })
            .sum();
        let need = (n as u64)
            .checked_mul(columns)
            .and_then(|w| w.checked_mul(4));
        let avail = crate::system::available_memory();
        if need.is_none_or(|need| avail.is_some_and(|a| need > a)) {
            return Err(Error::invalid(
                "horde",
                format!(
                    "{} batched demons over {n} features need {} of weights, more than the {:.1} GiB available",
                    self.specs.len(),
                    need.map_or("more bytes than exist".to_string(), |b| format!(
                        "{:.1} GiB",
                        b as f64 / (1u64 << 30) as f64
                    )),
                    avail.unwrap_or(0) as f64 / (1u64 << 30) as f64
                ),
            ));
        }
        let max_active = self.features.max_active().max(1);
        // Pass 1 reads a block's active columns and pass 2 writes them again:
        // keep them (max_active * len * 4 bytes) within about 512 KiB of cache.
        let block_len = self
            .block_demons
            .unwrap_or_else(|| (((512 << 10) / (4 * max_active)) / 16 * 16).clamp(16, 4096));

        let mut keys: Vec<GroupKey> = Vec::new();
        let mut members: Vec<Vec<Member>> = Vec::new();
        let mut slots = vec![Slot::Custom(0); self.count];
        let mut names = vec![String::new(); self.count];
        let mut demon_ids = (0..self.count).filter(|i| !self.custom.iter().any(|(c, _)| c == i));
        for spec in self.specs {
            let id = demon_ids.next().expect("one id per spec");
            let key = GroupKey {
                learner: spec.answer.learner,
                gamma: spec.question.continuation.clone(),
                lambda: spec.answer.lambda.clone(),
                policy: spec.question.policy.clone(),
                trace_step: (spec.answer.learner == Learner::TrueOnline)
                    .then_some(spec.answer.step_size),
            };
            let g = match keys.iter().position(|k| k.same_as(&key)) {
                Some(g) => g,
                None => {
                    keys.push(key);
                    members.push(Vec::new());
                    keys.len() - 1
                }
            };
            let k = members[g].len();
            slots[id] = Slot::Batched {
                group: g,
                block: k / block_len,
                slot: k % block_len,
            };
            names[id] = spec.name;
            members[g].push(Member {
                id,
                cumulant: spec.question.cumulant,
                terminal: spec.question.terminal,
                step_size: spec.answer.step_size,
                secondary_step_size: spec.answer.secondary_step_size,
            });
        }
        let groups: Vec<Group> = keys
            .into_iter()
            .zip(members)
            .map(|(key, m)| Group::new(key, self.method, n, m, block_len))
            .collect();
        let mut custom = Vec::with_capacity(self.custom.len());
        for (k, (id, demon)) in self.custom.into_iter().enumerate() {
            slots[id] = Slot::Custom(k);
            names[id] = demon.name().to_string();
            custom.push((id, demon));
        }
        let actions = custom.iter().map(|(_, d)| d.actions()).max().unwrap_or(0);
        if let Some((_, d)) = custom
            .iter()
            .find(|(_, d)| d.actions() != 0 && d.actions() != actions)
        {
            return Err(Error::invalid(
                format!("control demon '{}'", d.name()),
                format!("has {} actions where another has {actions}", d.actions()),
            ));
        }
        for g in &groups {
            if let TargetPolicy::Fixed(a) = g.key.policy
                && actions > 0
                && a >= actions
            {
                return Err(Error::invalid(
                    "target policy",
                    format!("action {a} is not one of the control demons' {actions} actions"),
                ));
            }
            if let Some(id) = g.key.policy.control_demon() {
                let ok =
                    matches!(slots.get(id), Some(Slot::Custom(k)) if custom[*k].1.actions() > 0);
                if !ok {
                    return Err(Error::invalid(
                        "target policy",
                        format!("demon {id} is not a control demon of this horde"),
                    ));
                }
            }
        }
        let mut rupee = Vec::with_capacity(self.rupee.len());
        for (id, params) in self.rupee {
            params.validate()?;
            let Some(&Slot::Batched { group, .. }) = slots.get(id.0) else {
                return Err(Error::invalid(
                    format!("rupee for demon {}", id.0),
                    "RUPEE monitors batched demons only",
                ));
            };
            if !matches!(
                groups[group].key.learner,
                Learner::Td(Trace::Accumulating) | Learner::Gtd
            ) {
                return Err(Error::invalid(
                    format!("rupee for demon {}", id.0),
                    "RUPEE monitors demons with accumulating traces (TD(lambda) or GTD(lambda))",
                ));
            }
            rupee.push(Rupee::new(id.0, group, n, params));
        }
        let work = groups.iter().map(Group::len).sum::<usize>() * max_active;
        let stream = FeatureStream::new(self.features);
        if let Some(why) = stream.order_problem() {
            return Err(Error::invalid("feature map: column_order", why));
        }
        Ok(Horde {
            stream,
            signals: Vec::with_capacity(groups.len()),
            groups,
            custom,
            slots,
            names,
            predictions: vec![0.0; self.count],
            parallel: work >= PARALLEL_MIN_WORK
                && pool.as_ref().is_none_or(|p| p.current_num_threads() > 1),
            pool,
            steps: 0,
            ude_rate: self.ude_rate,
            actions,
            rupee,
            coding_ns: 0,
            sensor_policy: self.sensor_policy,
            skipped: 0,
            observations: 0,
            awaiting: false,
        })
    }
}

/// Below this many weight updates per step the horde runs on the calling
/// thread: waking the pool costs more than it saves. On the nexting workload
/// 1,000 demons (457k updates, 0.18 ms) ran faster on one thread of two, 2,000
/// demons faster on both.
const PARALLEL_MIN_WORK: usize = 1 << 19;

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
    parallel: bool,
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

/// What identifies a horde's shape: a checkpoint loads only into a horde with the same.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct Fingerprint {
    features: usize,
    sensors: usize,
    demons: usize,
    /// Per group: learner, demons, constant gamma and lambda.
    groups: Vec<(String, usize, Option<f64>, Option<f64>)>,
    /// FNV-1a of the weights' column order (0: index order).
    columns: u64,
    /// Per user-written or control demon: its id, name and actions.
    custom: Vec<(usize, String, usize)>,
}

/// What a checkpoint file holds; it comes first in the payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub(crate) enum Contents {
    /// A horde ([`Horde::save_checkpoint`]).
    Horde,
    /// An agent: its controller, then its horde.
    Agent,
}

impl Contents {
    /// Reads the first value of a checkpoint and checks it is `self`.
    pub(crate) fn expect(self, r: &mut crate::checkpoint::Reader) -> Result<()> {
        let got: Contents = r.take()?;
        if got == self {
            return Ok(());
        }
        let name = |c: Contents| match c {
            Contents::Horde => "a horde",
            Contents::Agent => "an agent",
        };
        Err(Error::Checkpoint {
            path: r.path().to_path_buf(),
            why: format!(
                "holds {}, not {}: load it with the matching load_checkpoint",
                name(got),
                name(self)
            ),
        })
    }
}

/// The horde's state apart from its groups' weights, which follow it in the
/// file group by group, so that no copy of the whole horde is ever held.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub(crate) struct HordeHead {
    fingerprint: Fingerprint,
    steps: u64,
    started: bool,
    awaiting: bool,
    skipped: u64,
    observations: u64,
    x: Vec<u32>,
    observation: Vec<f64>,
    rupee: Vec<Rupee>,
    /// Each user-written or control demon's own state, in the order they were added.
    custom: Vec<Vec<u8>>,
}

/// Custom demons' states from before a load, to put back if a later part of it fails.
pub(crate) struct Undo(Vec<(usize, Vec<u8>)>);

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
    /// Starts a builder over the shared feature construction.
    pub fn builder(features: impl FeatureMap + 'static) -> HordeBuilder {
        HordeBuilder {
            features: Box::new(features),
            specs: Vec::new(),
            custom: Vec::new(),
            count: 0,
            threads: None,
            method: TraceMethod::default(),
            block_demons: None,
            ude_rate: 0.01,
            rupee: Vec::new(),
            sensor_policy: SensorPolicy::default(),
        }
    }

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

    /// Learning steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// A demon's name.
    pub fn name(&self, id: DemonId) -> &str {
        &self.names[id.0]
    }

    /// Every demon's prediction for the latest observation, indexed by [`DemonId`].
    pub fn predictions(&self) -> &[f64] {
        &self.predictions
    }

    /// One demon's prediction for the latest observation.
    pub fn prediction(&self, id: DemonId) -> f64 {
        self.predictions[id.0]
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

    /// RUPEE of a monitored demon (see [`HordeBuilder::monitor_rupee`]).
    pub fn rupee(&self, id: DemonId) -> Option<f64> {
        self.rupee
            .iter()
            .find(|r| r.demon == id.0)
            .map(Rupee::value)
    }

    /// Zeroes a batched demon's weights and diagnostics and lets a frozen demon learn again.
    pub fn reset(&mut self, id: DemonId) -> Result<()> {
        match self.slots.get(id.0) {
            Some(&Slot::Batched { group, block, slot }) => {
                self.groups[group].reset(block, slot);
                self.predictions[id.0] = 0.0;
                Ok(())
            }
            _ => Err(Error::invalid(
                format!("demon {}", id.0),
                "is not a batched demon of this horde",
            )),
        }
    }

    /// Every batched demon whose TD error became non-finite, with the step it happened.
    pub fn nonfinite(&self) -> Vec<(DemonId, u64)> {
        let mut out: Vec<(DemonId, u64)> = self
            .groups
            .iter()
            .flat_map(|g| &g.blocks)
            .flat_map(|b| b.ids.iter().zip(&b.nonfinite))
            .filter_map(|(&id, f)| f.map(|t| (DemonId(id), t)))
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
                method: g.method,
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

    fn fingerprint(&self) -> Fingerprint {
        Fingerprint {
            features: self.stream.map.len(),
            sensors: self.stream.map.sensors(),
            demons: self.len(),
            groups: self
                .groups()
                .into_iter()
                .map(|g| (format!("{:?}", g.learner), g.demons, g.gamma, g.lambda))
                .collect(),
            columns: self.stream.order.as_ref().map_or(0, |order| {
                order.iter().fold(0xcbf2_9ce4_8422_2325, |h, &c| {
                    (h ^ u64::from(c)).wrapping_mul(0x0000_0100_0000_01b3)
                })
            }),
            custom: self
                .custom
                .iter()
                .map(|(id, d)| (*id, d.name().to_string(), d.actions()))
                .collect(),
        }
    }

    /// Saves everything the horde has learned to `path`, atomically: the
    /// weights and traces of every demon (batched, Autostep, control and
    /// user-written), step-size and diagnostic state, RUPEE monitors, the
    /// count of skipped observations and the horde's place in the stream. The
    /// previous file at `path` survives a failed or interrupted write.
    ///
    /// The state is streamed to the file one trace-sharing group at a time,
    /// encoded from where it lies: saving copies no weights.
    ///
    /// A user-written demon that cannot save its state
    /// ([`Demon::save_state`] returns `None`) makes the save fail with an
    /// error naming it, before anything is written.
    pub fn save_checkpoint(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let path = path.as_ref();
        let head = self.checkpoint_head(path)?;
        let mut w = crate::checkpoint::Writer::create(path)?;
        w.put(&Contents::Horde)?;
        self.write_checkpoint(&mut w, &head)?;
        w.finish()
    }

    /// Replaces what the horde has learned with a checkpoint made by a horde
    /// of the same shape (features, sensors, groups, demons and their kinds).
    /// A corrupt, truncated, wrong-version or wrong-shape file, or a demon
    /// that refuses its saved state, is refused with an error naming the file
    /// and the horde is left untouched.
    ///
    /// The file is checked whole (checksum) and then decoded twice, one
    /// group at a time: once to check every part fits, once to copy it into
    /// the horde's own buffers, so that loading holds at most one group's
    /// state beside the horde.
    pub fn load_checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let mut r = crate::checkpoint::Reader::open(path)?;
        Contents::Horde.expect(&mut r)?;
        let head = self.check_checkpoint(&mut r)?;
        r.finish()?;
        let undo = self.load_custom(&head, r.path())?;
        let reread = r.rewind().and_then(|()| Contents::Horde.expect(&mut r));
        if let Err(e) = reread {
            self.undo_custom(undo);
            return Err(e);
        }
        self.import_checkpoint(&mut r, head)
    }

    /// The head of a checkpoint of this horde, with every custom demon's state;
    /// refuses (naming the demon) if one cannot save.
    pub(crate) fn checkpoint_head(&self, path: &std::path::Path) -> Result<HordeHead> {
        let mut custom = Vec::with_capacity(self.custom.len());
        for (id, d) in &self.custom {
            let Some(state) = d.save_state() else {
                return Err(Error::Checkpoint {
                    path: path.to_path_buf(),
                    why: format!(
                        "demon {id} ('{}') cannot save its state (its type does not implement \
                         Demon::save_state and Demon::load_state); nothing was written",
                        d.name()
                    ),
                });
            };
            custom.push(state);
        }
        Ok(HordeHead {
            fingerprint: self.fingerprint(),
            steps: self.steps,
            started: self.stream.started,
            awaiting: self.awaiting,
            skipped: self.skipped,
            observations: self.observations,
            x: self.stream.x.clone(),
            observation: self.stream.observation.clone(),
            rupee: self.rupee.clone(),
            custom,
        })
    }

    /// Writes `head`, then each group's state, one group at a time.
    pub(crate) fn write_checkpoint(
        &self,
        w: &mut crate::checkpoint::Writer,
        head: &HordeHead,
    ) -> Result<()> {
        w.put(head)?;
        for g in &self.groups {
            w.put(&g.view())?;
        }
        Ok(())
    }

    /// Reads a head and every group's state from `r`, checking each fits this
    /// horde; changes nothing. Returns the head.
    pub(crate) fn check_checkpoint(&self, r: &mut crate::checkpoint::Reader) -> Result<HordeHead> {
        let path = r.path().to_path_buf();
        let refuse = |why: String| Error::Checkpoint {
            path: path.clone(),
            why,
        };
        let head: HordeHead = r.take()?;
        let (theirs, mine) = (&head.fingerprint, self.fingerprint());
        if theirs.features != mine.features
            || theirs.sensors != mine.sensors
            || theirs.demons != mine.demons
            || theirs.groups != mine.groups
            || theirs.columns != mine.columns
        {
            return Err(refuse(format!(
                "made by another horde ({} demons in {} groups over {} features; this one has {} in {} over {})",
                theirs.demons,
                theirs.groups.len(),
                theirs.features,
                mine.demons,
                mine.groups.len(),
                mine.features
            )));
        }
        if theirs.custom != mine.custom || head.custom.len() != self.custom.len() {
            let show = |c: &[(usize, String, usize)]| {
                c.iter()
                    .map(|(id, name, _)| format!("{id} '{name}'"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            return Err(refuse(format!(
                "made by a horde with other user-written or control demons (it has [{}], this one [{}])",
                show(&theirs.custom),
                show(&mine.custom)
            )));
        }
        let n = self.stream.map.len();
        let sensors = self.stream.map.sensors();
        let monitors_match = head.rupee.len() == self.rupee.len()
            && head.rupee.iter().zip(&self.rupee).all(|(a, b)| b.fits(a));
        let sorted = head.x.windows(2).all(|w| w[0] < w[1]);
        if !monitors_match
            || !sorted
            || head.x.iter().any(|&j| j as usize >= n)
            || (head.started && head.observation.len() != sensors)
            || head.observation.iter().any(|v| !v.is_finite())
        {
            return Err(refuse(
                "state that does not fit this horde's features, sensors or RUPEE monitors".into(),
            ));
        }
        for (k, g) in self.groups.iter().enumerate() {
            let state: group::GroupState = r.take()?;
            if let Some(why) = g.mismatch(&state) {
                return Err(refuse(format!("group {k}: {why}")));
            }
        }
        Ok(head)
    }

    /// Loads each custom demon's state from `head`; if one refuses, puts
    /// back those already loaded and returns its error. Returns what to put
    /// back should a later part of the load fail.
    pub(crate) fn load_custom(&mut self, head: &HordeHead, path: &std::path::Path) -> Result<Undo> {
        let mut undo = Undo(Vec::with_capacity(self.custom.len()));
        for (k, state) in head.custom.iter().enumerate() {
            let (id, d) = &mut self.custom[k];
            let failed = match d.save_state() {
                None => Some(format!(
                    "demon {id} ('{}') cannot save its current state, so a failed load could not be undone",
                    d.name()
                )),
                Some(before) => match d.load_state(state) {
                    Ok(()) => {
                        undo.0.push((k, before));
                        None
                    }
                    Err(e) => Some(format!("demon {id}: {e}")),
                },
            };
            if let Some(why) = failed {
                self.undo_custom(undo);
                return Err(Error::Checkpoint {
                    path: path.to_path_buf(),
                    why,
                });
            }
        }
        Ok(undo)
    }

    /// Puts back custom demons' states saved by [`load_custom`](Self::load_custom).
    pub(crate) fn undo_custom(&mut self, undo: Undo) {
        for (k, before) in undo.0 {
            // The demon saved this state itself a moment ago.
            let _ = self.custom[k].1.load_state(&before);
        }
        self.gather();
    }

    /// Reads a head and every group's state again (checked by
    /// [`check_checkpoint`](Self::check_checkpoint)) and copies the groups
    /// into the horde's own buffers, one at a time; then takes the head over.
    pub(crate) fn import_checkpoint(
        &mut self,
        r: &mut crate::checkpoint::Reader,
        head: HordeHead,
    ) -> Result<()> {
        let path = r.path().to_path_buf();
        let changed = |e: Error| Error::Checkpoint {
            path: path.clone(),
            why: format!("changed while it was being loaded ({e}); the horde may be partly loaded"),
        };
        let _: HordeHead = r.take().map_err(changed)?;
        for g in &mut self.groups {
            let state: group::GroupState = r.take().map_err(changed)?;
            if let Some(why) = g.mismatch(&state) {
                return Err(changed(Error::invalid("group", why)));
            }
            g.import(state);
        }
        self.rupee = head.rupee;
        self.steps = head.steps;
        self.awaiting = head.awaiting;
        self.skipped = head.skipped;
        self.observations = head.observations;
        self.stream.started = head.started;
        self.stream.x = head.x;
        self.stream.recode_columns();
        self.stream.observation = head.observation;
        self.gather();
        Ok(())
    }

    /// Begins an episode (or the stream) at `observation`, without learning.
    ///
    /// Under [`SensorPolicy::Skip`] an observation with a NaN or infinite
    /// reading is skipped, and the next finite one begins the episode.
    pub fn start(&mut self, observation: &[f64]) -> Result<()> {
        if !self.skip_nonfinite(observation)? {
            self.restart(observation)?;
        }
        self.observations += 1;
        Ok(())
    }

    /// Under [`SensorPolicy::Skip`], counts and skips an observation with a
    /// non-finite reading (returns true); a wrong length is an error under either policy.
    fn skip_nonfinite(&mut self, observation: &[f64]) -> Result<bool> {
        if self.sensor_policy != SensorPolicy::Skip {
            return Ok(false);
        }
        self.stream.check_length(observation)?;
        if first_nonfinite(observation).is_none() {
            return Ok(false);
        }
        self.skipped += 1;
        self.awaiting = true;
        Ok(true)
    }

    fn restart(&mut self, observation: &[f64]) -> Result<()> {
        self.stream.next(observation)?;
        self.stream.advance(observation);
        let x = &self.stream.x;
        for g in &mut self.groups {
            g.start(&self.stream.cols);
        }
        for (_, d) in &mut self.custom {
            d.start(x, observation);
        }
        for r in &mut self.rupee {
            r.start();
        }
        self.awaiting = false;
        self.gather();
        Ok(())
    }

    /// Learns from the transition to `observation`; `terminal` ends the episode
    /// there (every continuation is 0 on this step). After a terminal step call
    /// [`start`](Self::start) for the next episode, or keep stepping: the
    /// traces were reset by the zero continuation.
    ///
    /// The observation is checked first: a wrong length, a NaN or infinite
    /// reading (under the default [`SensorPolicy::Reject`]), or a
    /// state-dependent gamma or lambda outside [0, 1] refuses the step with
    /// an error and changes nothing. Under [`SensorPolicy::Skip`] a NaN or
    /// infinite reading skips the step instead, and the next finite
    /// observation begins a new episode without learning.
    pub fn step(&mut self, observation: &[f64], terminal: bool) -> Result<()> {
        self.learn(None, observation, terminal)
    }

    /// [`step`](Self::step) with the action the agent took at S_t and its
    /// behaviour probability mu(A_t | S_t), which off-policy demons need.
    pub fn step_after(
        &mut self,
        taken: ActionTaken,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        taken.validate()?;
        self.learn(Some(taken), observation, terminal)
    }

    /// [`step_after`](Self::step_after) (or [`step`](Self::step) with `taken` None)
    /// run block by block on this thread, calling `between` after each block
    /// of demons: the hook of an agent that must be able to act in the middle
    /// of its learning step. Blocks are independent, so the numbers are those
    /// of an uninterrupted step.
    pub fn step_interruptible(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
        between: &mut dyn FnMut(),
    ) -> Result<()> {
        if let Some(t) = taken {
            t.validate()?;
        }
        self.learn_with(taken, observation, terminal, Some(between))
    }

    fn learn(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        self.learn_with(taken, observation, terminal, None)
    }

    fn learn_with(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
        between: Option<&mut dyn FnMut()>,
    ) -> Result<()> {
        if !self.awaiting {
            self.stream.check_started()?;
        }
        if self.skip_nonfinite(observation)? {
            self.observations += 1;
            return Ok(());
        }
        if self.awaiting {
            self.restart(observation)?;
            self.observations += 1;
            return Ok(());
        }
        let coding = std::time::Instant::now();
        self.stream.next(observation)?;
        self.coding_ns = coding.elapsed().as_nanos() as u64;
        if self.actions > 0 {
            let Some(taken) = taken else {
                return Err(Error::invalid(
                    "step",
                    "a horde with control demons needs the action taken and its behaviour probability (use step_after)",
                ));
            };
            control::check_action(self.actions, taken.action)?;
        }
        self.signals.clear();
        for (k, g) in self.groups.iter().enumerate() {
            let values = g
                .key
                .policy
                .control_demon()
                .and_then(|id| match self.slots[id] {
                    Slot::Custom(k) => self.custom[k].1.action_values(),
                    Slot::Batched { .. } => None,
                });
            let s = g.signals(
                &self.stream.observation,
                observation,
                terminal,
                taken,
                values,
            )?;
            check_signal("gamma", || format!("group {k}"), s.gamma)?;
            check_signal("lambda", || format!("group {k}"), s.lambda)?;
            self.signals.push(s);
        }
        let (x, x_next) = (&self.stream.x, &self.stream.x_next);
        // The groups work in weight columns; user demons see feature indices.
        let (cols, cols_next) = (&self.stream.cols, &self.stream.cols_next);
        let input = StepInput {
            x: cols,
            lambda: 0.0,
            step: self.steps,
            ude_rate: self.ude_rate,
            x_next: cols_next,
            active_now: x.len(),
            observation,
            gamma: 0.0,
        };
        let groups = &mut self.groups;
        let signals = &self.signals;
        let custom = &mut self.custom;
        let transition = Transition {
            x_t: x,
            x_tp1: x_next,
            observation_t: &self.stream.observation,
            observation,
            terminal,
            taken,
        };
        // A group plans its step (its shared trace), then `run` steps its blocks.
        type RunBlocks<'r> = dyn FnMut(&mut [Block], &GroupView<'_>, &StepInput<'_>) + 'r;
        let plan_group = |(g, sig): (&mut Group, &Signals), run: &mut RunBlocks<'_>| {
            g.prepare(cols, cols_next, *sig);
            let (view, blocks) = g.split();
            let input = StepInput {
                gamma: sig.gamma,
                lambda: sig.lambda,
                ..input
            };
            run(blocks, &view, &input);
        };
        let step_group = |gs: (&mut Group, &Signals), parallel: bool| {
            plan_group(gs, &mut |blocks, view, input| {
                if parallel {
                    blocks.par_iter_mut().for_each(|b| b.step(view, input));
                } else {
                    blocks.iter_mut().for_each(|b| b.step(view, input));
                }
            })
        };
        if let Some(between) = between {
            for gs in groups.iter_mut().zip(signals) {
                plan_group(gs, &mut |blocks, view, input| {
                    for b in blocks {
                        b.step(view, input);
                        between();
                    }
                });
            }
            for (_, d) in custom.iter_mut() {
                d.update(&transition);
                between();
            }
        } else if self.parallel {
            let mut run = || {
                rayon::join(
                    || {
                        groups
                            .par_iter_mut()
                            .zip(signals)
                            .for_each(|gs| step_group(gs, true))
                    },
                    || {
                        custom
                            .par_iter_mut()
                            .for_each(|(_, d)| d.update(&transition))
                    },
                )
            };
            match &self.pool {
                Some(pool) => pool.install(run),
                None => run(),
            };
        } else {
            groups
                .iter_mut()
                .zip(signals)
                .for_each(|gs| step_group(gs, false));
            for (_, d) in custom.iter_mut() {
                d.update(&transition);
            }
        }
        for r in &mut self.rupee {
            let Slot::Batched { group, block, slot } = self.slots[r.demon] else {
                continue;
            };
            let b = &self.groups[group].blocks[block];
            let sig = self.signals[r.group];
            let alpha = b.alpha_at(slot, self.stream.x.len());
            r.update(
                &self.stream.x,
                b.delta[slot],
                alpha,
                sig.rho,
                sig.gamma,
                sig.lambda,
            );
        }
        self.stream.advance(observation);
        self.gather();
        self.steps += 1;
        self.observations += 1;
        Ok(())
    }

    fn gather(&mut self) {
        for g in &self.groups {
            for b in &g.blocks {
                for (&id, &v) in b.ids.iter().zip(&b.v) {
                    self.predictions[id] = v;
                }
            }
        }
        for (id, d) in &self.custom {
            self.predictions[*id] = d.prediction();
        }
    }
}
