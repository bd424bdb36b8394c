//! Building a horde: demons are checked as they are added, then grouped by
//! what makes their traces identical, and their weights laid out in blocks.

use super::group::{Group, GroupKey, Member};
use super::rupee::Rupee;
use super::stream::FeatureStream;
use super::*;

/// Collects demons and builds a [`Horde`].
pub struct HordeBuilder {
    features: Box<dyn FeatureMap>,
    specs: Vec<DemonSpec>,
    custom: Vec<(usize, Box<dyn Demon>)>,
    count: usize,
    threads: Option<usize>,
    method: TraceMethod,
    store: WeightStore,
    block_demons: Option<usize>,
    ude_rate: f64,
    rupee: Vec<(DemonId, RupeeParams)>,
    sensor_policy: SensorPolicy,
}

impl HordeBuilder {
    /// Adds a demon after checking it; it is batched if the groups have a
    /// kernel for its learner ([`Learner::batched`]), else it runs per demon
    /// in the same step (Autostep, whose step sizes are per weight).
    pub fn add(&mut self, spec: DemonSpec) -> Result<DemonId> {
        spec.validate(self.count, self.features.sensors())?;
        if !spec.answer.learner.batched() {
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

    /// Runs the step on `n` threads, the calling thread and a pool of the
    /// horde's own (default: the calling thread and rayon's global pool, as
    /// many as it has threads).
    pub fn threads(mut self, n: usize) -> Self {
        self.threads = Some(n);
        self
    }

    /// How every group holds its trace (default: [`TraceMethod::Auto`], exact).
    pub fn trace_method(mut self, method: TraceMethod) -> Self {
        self.method = method;
        self
    }

    /// How the batched TD and true online demons' weights are held (default
    /// [`WeightStore::F32`], exact). [`WeightStore::F16`] halves their bytes,
    /// each write rounded stochastically to f16 (at most 65,504: a demon whose
    /// weight would pass it freezes); GTD groups stay f32. [`WeightStore::Bf16`]
    /// exists only emulated ([`Horde::emulate_store`]) and is refused here.
    pub fn weight_store(mut self, store: WeightStore) -> Self {
        self.store = store;
        self
    }

    /// The most demons a block holds; a group is split into blocks of
    /// lengths within one of each other (default: sized by the feature map,
    /// column runs of about 32 KiB for groups stepped through runs and
    /// otherwise so that a block's active columns stay in the last-level
    /// cache). The f32 store's results do not depend on it (a 16-bit
    /// store's rounding is seeded per block); a checkpoint loads only into a
    /// horde with the same blocks.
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
        let pool = self.check_settings()?;
        self.check_memory()?;
        let stream = FeatureStream::new(self.features);
        if let Some(why) = stream.order_problem() {
            return Err(Error::invalid("feature map: column_order", why));
        }
        let (n, max_active) = (stream.map.len(), stream.map.max_active().max(1));
        // Demons per block, for a group's weights of `bytes` each, stepped through runs or not.
        let block_demons = self.block_demons;
        let most_per_block = move |bytes: usize, runs: bool| {
            block_demons.unwrap_or_else(|| match runs {
                true => run_block_len(n, bytes),
                false => block_len(n, max_active, bytes),
            })
        };
        let mut slots = vec![Slot::Custom(0); self.count];
        let mut names = vec![String::new(); self.count];
        let custom_ids: Vec<usize> = self.custom.iter().map(|(id, _)| *id).collect();
        let batched_ids = (0..self.count).filter(|i| !custom_ids.contains(i));
        let groups = group(
            self.specs,
            batched_ids,
            self.method,
            self.store,
            n,
            most_per_block,
            &mut slots,
            &mut names,
        );
        let mut custom = Vec::with_capacity(self.custom.len());
        for (k, (id, demon)) in self.custom.into_iter().enumerate() {
            slots[id] = Slot::Custom(k);
            names[id] = demon.name().to_string();
            custom.push((id, demon));
        }
        let actions = check_targets(&groups, &slots, &custom)?;
        let rupee = self
            .rupee
            .into_iter()
            .map(|(id, params)| monitor(id, params, &groups, &slots, n))
            .collect::<Result<Vec<_>>>()?;
        // A block's step is one task (its group's plan comes first): one
        // block and no user demon leave nothing to share.
        let blocks: usize = groups.iter().map(|g| g.blocks.len()).sum();
        let demons: usize = groups.iter().map(Group::len).sum();
        let work = (demons + BLOCK_FIXED_DEMONS * blocks) * max_active;
        let tasks = blocks + custom.len();
        Ok(Horde {
            stream,
            signals: Vec::with_capacity(groups.len()),
            groups,
            custom,
            slots,
            names,
            predictions: vec![0.0; self.count],
            parallel: work >= PARALLEL_MIN_WORK
                && tasks >= 2
                && pool.as_ref().is_none_or(|p| p.current_num_threads() > 1),
            single_threaded: false,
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

    /// Checks the feature map and the builder's settings; makes the thread pool asked for.
    fn check_settings(&self) -> Result<Option<rayon::ThreadPool>> {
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
        if self.store == WeightStore::Bf16 {
            return Err(Error::invalid(
                "weight_store",
                "bf16 is only emulated (Horde::emulate_store): the stores are f32 and f16",
            ));
        }
        if self.block_demons == Some(0) {
            return Err(Error::invalid("block_demons", "must be at least 1"));
        }
        match self.threads {
            None => Ok(None),
            Some(0) => Err(Error::invalid("threads", "must be at least 1")),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map(Some)
                .map_err(|e| Error::invalid("threads", e.to_string())),
        }
    }

    /// Checks the batched demons' weights fit in memory, before anything is
    /// allocated: 4 bytes each (2 in the f16 store), and GTD(lambda)'s f32
    /// secondary weights beside its f32 primary ones.
    fn check_memory(&self) -> Result<()> {
        let n = self.features.len();
        crate::system::weights_fit(self.weight_bytes()).map_err(|why| {
            Error::invalid(
                "horde",
                format!(
                    "{} batched demons over {n} features need {why}",
                    self.specs.len()
                ),
            )
        })
    }

    /// The batched demons' weights' bytes (None past u64): GTD(lambda)'s
    /// secondary weights as many as its primary ones.
    fn weight_bytes(&self) -> Option<u64> {
        let bytes: u64 = self
            .specs
            .iter()
            .map(|s| {
                let vectors = if s.answer.learner == Learner::Gtd {
                    2
                } else {
                    1
                };
                vectors * weight_bytes(self.store, s.answer.learner) as u64
            })
            .sum();
        (self.features.len() as u64).checked_mul(bytes)
    }
}

/// Bytes a weight of a `learner` demon takes in `store`: GTD(lambda) groups
/// stay f32 in the f16 store.
fn weight_bytes(store: WeightStore, learner: Learner) -> usize {
    if learner == Learner::Gtd {
        4
    } else {
        store.bytes()
    }
}

/// Below this much work a step (weight updates, and each block's fixed work
/// as [`BLOCK_FIXED_DEMONS`] demons' updates) runs on the calling thread:
/// waking a second thread would cost more than it saves. With the caller
/// working beside the pool ([`super::dispatch`]), on the nexting workload
/// (2 vCPUs, in one process, alternating) two threads took 1.26x less time
/// than one for 6 demons (one in each of six groups: 2.7k updates, 178k
/// with the blocks' fixed work), 1.32x for 12, 1.62x for 30, 1.19x to 1.39x
/// for 60 to 300 and 1.4x to 1.6x for 600 and 1,000.
const PARALLEL_MIN_WORK: usize = 1 << 15;

/// A block's work beside its demons' updates (its plan's and its runs'
/// passes over the active columns), in demons: about 9 us a block on
/// nexting, where a demon's share of a step is about 0.14 us.
const BLOCK_FIXED_DEMONS: usize = 64;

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
            store: WeightStore::F32,
            block_demons: None,
            ude_rate: 0.01,
            rupee: Vec::new(),
            sensor_policy: SensorPolicy::default(),
        }
    }
}

/// Demons per block for `features` columns of weights of `bytes` each, with
/// at most `max_active` active, for a group that steps in two passes (one
/// stepped through runs takes [`run_block_len`]): about a million active weights a block
/// (4 MiB of f32 columns, 2 MiB of f16), each column's run (bytes * len)
/// long enough for the memory system to stream it; a block of a megabyte
/// or more is then sized to fill whole 2 MiB pages (see
/// [`Columns`](super::Columns)), a multiple of 16 demons. The two passes
/// of the f16 store read and write every active column: their 2 MiB stay in the last-level cache between the passes
/// (blocks of half as many active bytes, within a core's L2, took 6 to 22%
/// longer, their short runs streaming worse).
pub(crate) fn block_len(features: usize, max_active: usize, bytes: usize) -> usize {
    // Column runs of at most 16 KiB.
    let most = (16 << 10) / bytes;
    let len = ((1 << 20) / max_active.max(1)).clamp(16, most);
    let size = |len: usize| bytes * features * len;
    if size(len) < 1 << 20 {
        return (len / 16 * 16).max(16);
    }
    on_whole_pages(len, size(1)).clamp(16, most)
}

/// The demon count nearest `len` whose weights, `demon_bytes` a demon,
/// fill whole 2 MiB pages (one at least), a multiple of 16.
fn on_whole_pages(len: usize, demon_bytes: usize) -> usize {
    let per_page = (2 << 20) as f64 / demon_bytes.max(1) as f64;
    let pages = (len as f64 / per_page).round().max(1.0);
    ((pages * per_page) as usize) / 16 * 16
}

/// Demons per block for a group whose step goes through runs
/// ([`super::runs`]), over `features` columns of weights of `bytes` each:
/// column runs of about 32 KiB, filling whole 2 MiB pages as [`block_len`]'s do.
/// Such a step touches only the columns that change, not every active
/// one, so its block need not keep its active columns in the last-level
/// cache; longer runs stream better and fewer blocks cost less. On
/// nexting (one process, alternating), blocks of 8,208 demons took 15% less
/// time a step than blocks of 2,288 at 100,000 and 200,000 demons on one
/// thread and on two, 12% less on two at 300,000 and 60,000, and 5% at
/// 40,000, whose six groups are then one block each (on one thread 17%); blocks of
/// 16,672 were no faster on one thread and slower on two.
fn run_block_len(features: usize, bytes: usize) -> usize {
    let len = (32 << 10) / bytes.max(1);
    // Rounded to whole pages where a block spans eight or more (the run
    // then within a sixteenth of 32 KiB).
    if len * bytes * features < 8 * (2 << 20) {
        return len;
    }
    on_whole_pages(len, bytes * features)
}

/// Whether a group's step goes through runs: an accumulating TD trace on
/// f32 weights (see [`super::runs`]; cuts and flushes aside).
fn steps_through_runs(store: WeightStore, learner: Learner) -> bool {
    store == WeightStore::F32 && learner == Learner::Td(Trace::Accumulating)
}

/// Sorts `specs` (the demons `ids`, in order) into groups of demons whose
/// traces are identical, with weights over `features` columns in blocks of
/// at most `most_per_block` of their bytes per weight (see [`balanced`]);
/// records each demon's slot and name.
#[allow(clippy::too_many_arguments)]
fn group(
    specs: Vec<DemonSpec>,
    ids: impl Iterator<Item = usize>,
    method: TraceMethod,
    store: WeightStore,
    features: usize,
    most_per_block: impl Fn(usize, bool) -> usize,
    slots: &mut [Slot],
    names: &mut [String],
) -> Vec<Group> {
    let mut keys: Vec<GroupKey> = Vec::new();
    let mut members: Vec<Vec<Member>> = Vec::new();
    for (spec, id) in specs.into_iter().zip(ids) {
        let key = GroupKey {
            learner: spec.answer.learner,
            gamma: spec.question.continuation.clone(),
            lambda: spec.answer.lambda.clone(),
            policy: spec.question.policy.clone(),
            trace_step: (spec.answer.learner == Learner::TrueOnline)
                .then_some(spec.answer.step_size),
        };
        let g = keys
            .iter()
            .position(|k| k.same_as(&key))
            .unwrap_or_else(|| {
                keys.push(key);
                members.push(Vec::new());
                keys.len() - 1
            });
        names[id] = spec.name;
        members[g].push(Member {
            id,
            cumulant: spec.question.cumulant,
            terminal: spec.question.terminal,
            step_size: spec.answer.step_size,
            secondary_step_size: spec.answer.secondary_step_size,
        });
    }
    keys.into_iter()
        .zip(members)
        .enumerate()
        .map(|(g, (key, m))| {
            let bytes = weight_bytes(store, key.learner);
            let lens = balanced(
                m.len(),
                most_per_block(bytes, steps_through_runs(store, key.learner)),
            );
            let mut at = 0;
            for (block, &len) in lens.iter().enumerate() {
                for (slot, member) in m[at..at + len].iter().enumerate() {
                    slots[member.id] = Slot::Batched {
                        group: g,
                        block,
                        slot,
                    };
                }
                at += len;
            }
            Group::new(key, method, features, m, &lens, store)
        })
        .collect()
}

/// Block lengths that split `n` demons into as few blocks of at most `most`
/// as they can, their lengths within one of each other: no block is left
/// with a few demons (a group of 1,026 in blocks of 1,024 is two of 513, not
/// one of 1,024 and one of 2).
fn balanced(n: usize, most: usize) -> Vec<usize> {
    let blocks = n.div_ceil(most.max(1)).max(1);
    (0..blocks)
        .map(|b| n / blocks + usize::from(b < n % blocks))
        .collect()
}

/// Checks the control demons agree on their actions and every target policy
/// names one of them (or one of their actions); returns the actions (0 without control demons).
fn check_targets(
    groups: &[Group],
    slots: &[Slot],
    custom: &[(usize, Box<dyn Demon>)],
) -> Result<usize> {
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
    for g in groups {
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
            let ok = matches!(slots.get(id), Some(Slot::Custom(k)) if custom[*k].1.actions() > 0);
            if !ok {
                return Err(Error::invalid(
                    "target policy",
                    format!("demon {id} is not a control demon of this horde"),
                ));
            }
        }
    }
    Ok(actions)
}

/// A RUPEE monitor for demon `id`, which must be a batched demon with an accumulating trace.
fn monitor(
    id: DemonId,
    params: RupeeParams,
    groups: &[Group],
    slots: &[Slot],
    features: usize,
) -> Result<Rupee> {
    params.validate()?;
    let what = || format!("rupee for demon {}", id.0);
    let Some(&Slot::Batched { group, .. }) = slots.get(id.0) else {
        return Err(Error::invalid(what(), "RUPEE monitors batched demons only"));
    };
    if !matches!(
        groups[group].key.learner,
        Learner::Td(Trace::Accumulating) | Learner::Gtd
    ) {
        return Err(Error::invalid(
            what(),
            "RUPEE monitors demons with accumulating traces (TD(lambda) or GTD(lambda))",
        ));
    }
    Ok(Rupee::new(id.0, group, features, params))
}

#[cfg(test)]
mod tests {
    use super::{balanced, block_len, run_block_len, steps_through_runs};
    use crate::horde::{Horde, WeightStore};
    use crate::learn::{Answer, Learner, StepSize, Trace};

    #[test]
    fn the_memory_check_counts_what_each_store_holds() {
        let bytes = |store, gtd: bool| {
            let mut b = Horde::builder(crate::workload::tile_coder()).weight_store(store);
            for mut spec in crate::workload::demons(12, 1) {
                if gtd {
                    spec.answer =
                        Answer::gtd(0.9, StepSize::PerActive(0.1), StepSize::PerActive(0.01));
                    assert_eq!(spec.answer.learner, Learner::Gtd);
                }
                b.add(spec).unwrap();
            }
            b.weight_bytes().unwrap()
        };
        let weights = 12 * 5_929;
        assert_eq!(bytes(WeightStore::F32, false), 4 * weights);
        assert_eq!(bytes(WeightStore::F16, false), 2 * weights);
        // GTD groups stay f32, and hold a second vector.
        assert_eq!(bytes(WeightStore::F16, true), 8 * weights);
    }

    #[test]
    fn blocks_hold_about_a_million_active_weights_and_fill_their_huge_pages() {
        const HUGE: usize = 2 << 20;
        // The arm preset (641 features, 161 active) and nexting (5,929, 457),
        // f32 and f16.
        for (features, active, bytes, expected) in [
            (641, 161, 4, 4_080),
            (5_929, 457, 4, 2_288),
            (5_929, 457, 2, 2_288),
        ] {
            let len = block_len(features, active, bytes);
            assert_eq!(len, expected);
            assert_eq!(len % 16, 0);
            // About a million active weights but for the rounding to whole pages.
            let active_weights = (active * len) as f64;
            assert!(
                active_weights <= 1.05 * (1 << 20) as f64,
                "more active weights than a block holds"
            );
            let size = bytes * features * len;
            let pages = size.div_ceil(HUGE) * HUGE;
            assert!(size as f64 >= 0.95 * pages as f64, "{size} of {pages}");
        }
        // Small blocks keep the first rule alone, in runs of at most 16 KiB.
        assert_eq!(block_len(100, 10, 4), 4096);
        assert_eq!(block_len(100, 10, 2), 8192);
        assert_eq!(block_len(10, 100_000, 4), 16);
    }

    #[test]
    fn blocks_stepped_through_runs_hold_column_runs_of_about_32_kib_on_whole_pages() {
        const HUGE: usize = 2 << 20;
        // Nexting and the arm preset span many pages a block: whole ones;
        // 100 features span two: left at 32 KiB.
        for (features, expected, whole_pages) in [
            (5_929, 8_208, true),
            (641, 8_176, true),
            (100, 8_192, false),
        ] {
            let len = run_block_len(features, 4);
            assert_eq!(len, expected);
            assert_eq!(len % 16, 0);
            let run = 4 * len;
            assert!((31 << 10..=33 << 10).contains(&run), "a run of {run} bytes");
            let size = 4 * features * len;
            let pages = size.div_ceil(HUGE) * HUGE;
            assert_eq!(
                size as f64 >= 0.99 * pages as f64,
                whole_pages,
                "{size} of {pages}"
            );
        }
        assert!(steps_through_runs(
            WeightStore::F32,
            Learner::Td(Trace::Accumulating)
        ));
        assert!(!steps_through_runs(
            WeightStore::F16,
            Learner::Td(Trace::Accumulating)
        ));
        assert!(!steps_through_runs(
            WeightStore::F32,
            Learner::Td(Trace::Replacing)
        ));
        assert!(!steps_through_runs(WeightStore::F32, Learner::TrueOnline));
        assert!(!steps_through_runs(WeightStore::F32, Learner::Gtd));
    }

    #[test]
    fn groups_split_into_as_few_blocks_as_fit_of_lengths_within_one() {
        assert_eq!(balanced(1_026, 1_024), [513, 513]);
        assert_eq!(balanced(10, 3), [3, 3, 2, 2]);
        assert_eq!(balanced(7, 7), [7]);
        assert_eq!(balanced(5, 100), [5]);
        for (n, most) in [(16_667, 1_136), (1, 1), (4_097, 4_096), (999, 16)] {
            let lens = balanced(n, most);
            assert_eq!(lens.iter().sum::<usize>(), n);
            assert_eq!(lens.len(), n.div_ceil(most));
            let (lo, hi) = (lens.iter().min().unwrap(), lens.iter().max().unwrap());
            assert!(hi - lo <= 1 && *hi <= most, "{lens:?}");
        }
    }
}
