//! `horde bench`: the horde step on the `nexting` workload, timed and set
//! against the machine's memory bandwidth and the plain per-demon reference.
//!
//! Every figure comes from one run of [`run`]: the step times, the memory
//! floor (a pass that reads and writes back as many bytes as a step's active
//! weights, with the same threads) and the baseline. The steps, the floor's
//! passes and, in the sweep, the same horde's steps on one thread alternate
//! in blocks of about a quarter of a second, so that every ratio compares figures taken in
//! the same moments of a machine whose speed drifts with its neighbours'
//! work. This module measures; it asserts nothing.

use std::hint::black_box;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::horde::{
    CHUNK_STEPS, Horde, PhaseMeans, ReferenceHorde, StepPhases, TraceMethod, WeightStore,
};

/// Steps of the pass timed part by part.
const PHASE_STEPS: usize = 500;
use crate::system::{peak_resident_bytes, reset_peak_resident};
use crate::workload;

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Number of demons.
    pub demons: usize,
    /// Steps timed after the warm-up.
    pub steps: usize,
    /// Steps run before timing.
    pub warmup: usize,
    /// Worker threads (the horde's and the bandwidth kernel's).
    pub threads: usize,
    /// Seed of the sensors and the demons' thresholds.
    pub seed: u64,
    /// Steps timed through the per-demon reference (0 skips it).
    pub baseline_steps: usize,
    /// How every group holds its trace.
    pub method: TraceMethod,
    /// The values the weights are held as (16-bit stores are emulated, for their error).
    pub store: WeightStore,
    /// Also times the same horde's step kept on one thread, alternating with
    /// the others in rounds of 20 ms (the sweep's speedup and one-thread bound).
    pub one_thread_too: bool,
    /// Also times the same stream learned as a recording
    /// ([`Horde::step_recorded`]), after the steps of each block.
    pub recorded: bool,
    /// Steps an exact f32 twin beside an approximate horde (a truncating
    /// method or a 16-bit store), untimed, for its error; off in the sweep,
    /// whose largest points would not fit beside one.
    pub twin: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            demons: workload::DEMONS,
            steps: 2_000,
            warmup: 200,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            seed: 1,
            baseline_steps: 10,
            method: TraceMethod::default(),
            store: WeightStore::F32,
            one_thread_too: false,
            recorded: false,
            twin: true,
        }
    }
}

/// Mean trace size of one timescale's group.
#[derive(Clone, Debug, Serialize)]
pub struct TraceSize {
    /// The group's continuation.
    pub gamma: f64,
    /// Mean nonzero trace entries over the timed steps.
    pub mean_nnz: f64,
    /// How the group holds its trace (what `auto` picked, or the forced method).
    pub method: TraceMethod,
}

/// The figures of one bench run.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Demons in the horde.
    pub demons: usize,
    /// Feature vector length n.
    pub features: usize,
    /// Active features per step m.
    pub active: usize,
    /// Steps timed.
    pub steps: usize,
    /// Threads used.
    pub threads: usize,
    /// Median step time.
    pub median_step_us: f64,
    /// 99th percentile step time.
    pub p99_step_us: f64,
    /// Timed steps divided by their total time.
    pub steps_per_s: f64,
    /// steps_per_s times demons.
    pub demon_updates_per_s: f64,
    /// Mean nonzero trace entries over all groups and timed steps.
    pub mean_trace_nnz: f64,
    /// The same per timescale.
    pub trace_nnz_by_gamma: Vec<TraceSize>,
    /// 8 m d (4 m d for the f16 store): every demon's weight of each active
    /// feature read once and written once.
    pub min_bytes_per_step: f64,
    /// Read-modify-write bandwidth in this run, GB/s: `min_bytes_per_step`
    /// over the median time of a pass that reads and writes back as many
    /// bytes of a large buffer, the passes timed in blocks between the steps'.
    pub bandwidth_gbps: f64,
    /// Bytes of the buffer the floor's passes stream through.
    pub bandwidth_buffer_bytes: usize,
    /// Median step time / median floor pass (min_bytes_per_step / bandwidth): 1 is the memory floor.
    pub bound_ratio: f64,
    /// Steps per second of the plain per-demon reference on the same workload (0 if skipped).
    pub baseline_steps_per_s: f64,
    /// steps_per_s / baseline_steps_per_s (0 if skipped).
    pub speedup_vs_baseline: f64,
    /// Bytes of weights the horde holds.
    pub weight_bytes: usize,
    /// Where a step goes, in mean microseconds per step of a pass timed part
    /// by part on one thread (tile coding, planning, epoch bookkeeping, pass 1,
    /// per-demon work, pass 2, other demons and monitors).
    pub phases: PhaseMeans,
    /// Median step less the timed pass's step divided by the threads the step
    /// runs on: on several threads mostly the cost of handing the blocks to
    /// them (negative when the parallel step beats ideal scaling of the timed
    /// one, which reads clocks); on one thread, where nothing is dispatched,
    /// only the difference of the two measurements (the timed steps alternate
    /// with the floor's passes, the timed pass runs on its own), of either sign.
    pub dispatch_us: f64,
    /// Peak resident memory of the process while the horde was built and run,
    /// less the floor's buffer (Linux, 0 elsewhere).
    pub peak_resident_bytes: u64,
    /// The values the weights were held as.
    pub store: WeightStore,
    /// For a truncating method or a 16-bit store, its predictions against the
    /// exact f32 horde's on the same stream (an exact twin run beside it, untimed).
    pub error_vs_exact: Option<ErrorVsExact>,
    /// The same horde's step kept on one thread, timed in rounds between the
    /// others (with `one_thread_too`).
    pub one_thread: Option<OneThread>,
    /// The same stream learned as a recording, in chunks of
    /// [`crate::horde::CHUNK_STEPS`], timed after the steps of each block
    /// (with `recorded`).
    pub recorded: Option<RecordedSteps>,
}

/// Steps learned as a recording ([`Horde::step_recorded`]), from the same run:
/// each figure is a chunk's time divided by its steps.
#[derive(Clone, Debug, Serialize)]
pub struct RecordedSteps {
    /// Steps per second on all threads.
    pub steps_per_s: f64,
    /// Median step time on all threads.
    pub median_step_us: f64,
    /// Median step / median floor pass, on all threads.
    pub bound_ratio: f64,
    /// The same on one thread (with `one_thread_too`; else NaN).
    pub steps_per_s_one_thread: f64,
    /// Median step / median floor pass, on one thread (NaN without `one_thread_too`).
    pub bound_ratio_one_thread: f64,
}

/// The step on one thread, and its floor on one thread, from the same run.
#[derive(Clone, Debug, Serialize)]
pub struct OneThread {
    /// Steps per second.
    pub steps_per_s: f64,
    /// Median step time.
    pub median_step_us: f64,
    /// One thread's read-modify-write bandwidth, GB/s.
    pub bandwidth_gbps: f64,
    /// Median step / median floor pass, both on one thread.
    pub bound_ratio: f64,
}

/// How far an approximate horde's predictions are from the exact ones.
#[derive(Clone, Debug, Serialize)]
pub struct ErrorVsExact {
    /// Largest |v - v_exact| over every demon and timed step.
    pub max_abs: f64,
    /// Root mean square of v - v_exact over every demon and timed step.
    pub rms: f64,
    /// Root mean square of v_exact itself, for scale.
    pub exact_rms: f64,
    /// rms / exact_rms.
    pub relative_rms: f64,
}

/// Builds the `nexting` horde with `demons` demons.
pub fn nexting_horde(
    demons: usize,
    seed: u64,
    threads: usize,
    method: TraceMethod,
) -> Result<Horde> {
    nexting_horde_stored(demons, seed, threads, method, WeightStore::F32)
}

/// The same with its weights held as `store` (bf16 emulated on f32).
pub fn nexting_horde_stored(
    demons: usize,
    seed: u64,
    threads: usize,
    method: TraceMethod,
    store: WeightStore,
) -> Result<Horde> {
    let real = if store == WeightStore::Bf16 {
        WeightStore::F32
    } else {
        store
    };
    let mut b = Horde::builder(workload::tile_coder())
        .threads(threads)
        .trace_method(method)
        .weight_store(real);
    for spec in workload::demons(demons, seed) {
        b.add(spec)?;
    }
    let mut horde = b.build()?;
    if store == WeightStore::Bf16 {
        horde.emulate_store(store);
    }
    Ok(horde)
}

/// The traces' nonzero entries are counted after every this many timed
/// steps: a count reads every group's whole trace, which between every two
/// steps would push their columns out of the caches.
const NNZ_EVERY: usize = 16;

/// Runs the bench.
pub fn run(opts: &BenchOptions) -> Result<BenchReport> {
    if opts.demons == 0 || opts.steps == 0 {
        return Err(Error::invalid(
            "bench",
            "--demons and --steps must be at least 1",
        ));
    }
    reset_peak_resident();
    let mut horde = nexting_horde_stored(
        opts.demons,
        opts.seed,
        opts.threads,
        opts.method,
        opts.store,
    )?;
    let truncates = matches!(opts.method, TraceMethod::Direct { threshold } if threshold > 0.0);
    let twin = opts.twin && (truncates || opts.store != WeightStore::F32);
    let mut exact = if twin {
        Some(nexting_horde(
            opts.demons,
            opts.seed,
            opts.threads,
            TraceMethod::Auto,
        )?)
    } else {
        None
    };
    // Every page of the weights in before the warm-up, as the timing
    // experiments start: the first write to a page of columns no step has
    // reached yet would otherwise fault it in, clearing 2 MiB, inside a step.
    horde.make_resident();
    let mut sensors = workload::Sensors::new(opts.seed);
    horde.start(sensors.values())?;
    if let Some(e) = &mut exact {
        e.start(sensors.values())?;
    }
    let mut warm = Vec::with_capacity(opts.warmup);
    for _ in 0..opts.warmup {
        let o = sensors.step();
        let t = Instant::now();
        horde.step(o, false)?;
        warm.push(t.elapsed().as_secs_f64());
        if let Some(e) = &mut exact {
            e.step(o, false)?;
        }
    }
    let (mut max_abs, mut sq, mut exact_sq) = (0.0f64, 0.0, 0.0);
    let groups = horde.groups();
    let mut nnz = vec![0.0; groups.len()];
    let active = horde.feature_map().max_active();
    let features = horde.features();
    let weight_bytes = features * opts.demons * opts.store.bytes();
    // The floor: a read-modify-write of as many bytes as a step's active
    // weights, a new stretch of a buffer as large as the weights (up to
    // FLOOR_BUFFER_MAX, far beyond any cache) each time.
    let touched = opts.store.bytes() * active * opts.demons;
    let mut floor = Floor::new(opts.threads, weight_bytes.min(FLOOR_BUFFER_MAX), touched);
    // Steps and floor passes alternate in blocks of about BLOCK_SECS, so that
    // both meet the machine in the same moments (its speed drifts with the
    // host's other work from one second to the next).
    let estimate = crate::stats::median(warm.iter().copied());
    let block = if estimate > 0.0 {
        ((BLOCK_SECS / estimate) as usize).clamp(4, 4096)
    } else {
        8
    };
    let mut step = 0;
    let mut timed = |horde: &mut Horde,
                     exact: &mut Option<Horde>,
                     times: &mut Vec<f64>,
                     o: &[f64]|
     -> Result<()> {
        let t = Instant::now();
        horde.step(o, false)?;
        times.push(t.elapsed().as_secs_f64());
        if let Some(e) = exact {
            e.step(o, false)?;
            for (&v, &x) in horde.predictions().iter().zip(e.predictions()) {
                max_abs = max_abs.max((v - x).abs());
                sq += (v - x) * (v - x);
                exact_sq += x * x;
            }
        }
        if step % NNZ_EVERY == 0 {
            for (n, g) in nnz.iter_mut().zip(horde.groups()) {
                *n += g.trace_nnz as f64;
            }
        }
        step += 1;
        Ok(())
    };
    // A recording's chunks: each timed whole, its time shared by its steps;
    // the twin steps them too (untimed), to stay on the same stream.
    let chunk = |horde: &mut Horde,
                 exact: &mut Option<Horde>,
                 times: &mut Vec<f64>,
                 s: &mut workload::Sensors| {
        let o: Vec<Vec<f64>> = (0..CHUNK_STEPS).map(|_| s.step().to_vec()).collect();
        let t = Instant::now();
        horde.step_recorded(&o, |_, _| {})?;
        times.push(t.elapsed().as_secs_f64() / CHUNK_STEPS as f64);
        if let Some(e) = exact {
            for o in &o {
                e.step(o, false)?;
            }
        }
        Result::Ok(())
    };
    let (mut times, mut times_one) = (Vec::new(), Vec::new());
    let (mut floors, mut floors_one) = (Vec::new(), Vec::new());
    let (mut chunks, mut chunks_one) = (Vec::new(), Vec::new());
    // Within a block, the ways of stepping (all threads, and one) alternate
    // in rounds of about ROUND_SECS of steps, then of chunks, which touch
    // the same columns and keep them warm, so that a drift of the machine's
    // speed meets both alike; then each way's floor passes. The way that
    // comes first after floor passes (whose columns are cold) alternates
    // from block to block.
    let round = if estimate > 0.0 {
        ((ROUND_SECS / estimate) as usize).clamp(1, block)
    } else {
        1
    };
    let mut blocks = 0;
    while times.len() < opts.steps {
        let b = block.min(opts.steps - times.len());
        let c = b.div_ceil(CHUNK_STEPS);
        let ways: &[bool] = match (opts.one_thread_too, blocks % 2) {
            (false, _) => &[false],
            (true, 0) => &[false, true],
            (true, _) => &[true, false],
        };
        blocks += 1;
        alternate(b, round, ways, |single| {
            horde.set_single_threaded(single);
            let times = if single { &mut times_one } else { &mut times };
            timed(&mut horde, &mut exact, times, sensors.step())
        })?;
        if opts.recorded {
            alternate(c, round.div_ceil(CHUNK_STEPS), ways, |single| {
                horde.set_single_threaded(single);
                let chunks = if single { &mut chunks_one } else { &mut chunks };
                chunk(&mut horde, &mut exact, chunks, &mut sensors)
            })?;
        }
        horde.set_single_threaded(false);
        for &single in ways {
            let floors = if single { &mut floors_one } else { &mut floors };
            floors.extend((0..b).map(|_| floor.pass(!single)));
        }
    }
    let floor_bytes = floor.buf.len() * 4;
    drop(floor);
    let samples = step.div_ceil(NNZ_EVERY) as f64;
    let rate = |t: &[f64]| t.len() as f64 / t.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let steps_per_s = rate(&times);
    times.sort_by(f64::total_cmp);
    let median = crate::stats::quantile_sorted(&times, 0.5);
    let p99 = crate::stats::quantile_sorted(&times, 0.99);
    let min_bytes = 2.0 * touched as f64;
    let floor_median = crate::stats::median(floors.iter().copied());
    let one_thread = opts.one_thread_too.then(|| {
        let floor = crate::stats::median(floors_one.iter().copied());
        let step = crate::stats::median(times_one.iter().copied());
        OneThread {
            steps_per_s: rate(&times_one),
            median_step_us: step * 1e6,
            bandwidth_gbps: min_bytes / floor / 1e9,
            bound_ratio: step / floor,
        }
    });
    let trace_nnz_by_gamma: Vec<TraceSize> = groups
        .iter()
        .zip(&nnz)
        .map(|(g, &n)| TraceSize {
            gamma: g.gamma.unwrap_or(f64::NAN),
            mean_nnz: n / samples,
            method: g.method,
        })
        .collect();
    let demons_total: usize = groups.iter().map(|g| g.demons).sum();
    let mean_trace_nnz = groups
        .iter()
        .zip(&nnz)
        .map(|(g, &n)| n / samples * g.demons as f64)
        .sum::<f64>()
        / demons_total.max(1) as f64;
    // The floor's buffer was resident beside the horde: not the horde's.
    let peak = peak_resident_bytes().saturating_sub(floor_bytes as u64);
    // Where a step goes: a separate pass of the same horde, timed part by part
    // on this thread; what the parallel step costs beyond dividing that by
    // the threads it runs on is the dispatch.
    let phases = StepPhases::default();
    for _ in 0..opts.steps.min(PHASE_STEPS) {
        horde.step_timed(sensors.step(), false, &phases)?;
    }
    let phases = phases.means();
    let dispatch_us = median * 1e6 - phases.total_us / horde.threads_in_step() as f64;
    drop(horde);
    drop(exact);
    let samples = (step * opts.demons) as f64;
    let error_vs_exact = twin.then(|| {
        let (rms, exact_rms) = ((sq / samples).sqrt(), (exact_sq / samples).sqrt());
        ErrorVsExact {
            max_abs,
            rms,
            exact_rms,
            relative_rms: rms / exact_rms.max(f64::MIN_POSITIVE),
        }
    });

    let bandwidth = min_bytes / floor_median / 1e9;
    let bound_ratio = median / floor_median;
    let recorded = opts.recorded.then(|| {
        let one = if opts.one_thread_too {
            let floor = crate::stats::median(floors_one.iter().copied());
            let step = crate::stats::median(chunks_one.iter().copied());
            (rate(&chunks_one), step / floor)
        } else {
            (f64::NAN, f64::NAN)
        };
        let step = crate::stats::median(chunks.iter().copied());
        RecordedSteps {
            steps_per_s: rate(&chunks),
            median_step_us: step * 1e6,
            bound_ratio: step / floor_median,
            steps_per_s_one_thread: one.0,
            bound_ratio_one_thread: one.1,
        }
    });

    let baseline_steps_per_s = if opts.baseline_steps > 0 {
        baseline(opts)?
    } else {
        0.0
    };
    Ok(BenchReport {
        demons: opts.demons,
        features,
        active,
        steps: opts.steps,
        threads: opts.threads,
        median_step_us: median * 1e6,
        p99_step_us: p99 * 1e6,
        steps_per_s,
        demon_updates_per_s: steps_per_s * opts.demons as f64,
        mean_trace_nnz,
        trace_nnz_by_gamma,
        min_bytes_per_step: min_bytes,
        bandwidth_gbps: bandwidth,
        bandwidth_buffer_bytes: floor_bytes,
        bound_ratio,
        baseline_steps_per_s,
        speedup_vs_baseline: if baseline_steps_per_s > 0.0 {
            steps_per_s / baseline_steps_per_s
        } else {
            0.0
        },
        weight_bytes,
        peak_resident_bytes: peak,
        store: opts.store,
        error_vs_exact,
        phases,
        dispatch_us,
        one_thread,
        recorded,
    })
}

/// Steps per second of the plain per-demon reference on the same workload.
fn baseline(opts: &BenchOptions) -> Result<f64> {
    let mut reference = ReferenceHorde::new(
        workload::tile_coder(),
        workload::demons(opts.demons, opts.seed),
    )?;
    let mut sensors = workload::Sensors::new(opts.seed);
    reference.start(sensors.values())?;
    for _ in 0..2 {
        reference.step(sensors.step(), false)?;
    }
    let t = Instant::now();
    for _ in 0..opts.baseline_steps {
        reference.step(sensors.step(), false)?;
    }
    Ok(opts.baseline_steps as f64 / t.elapsed().as_secs_f64())
}

/// Takes `n` turns of each of `ways`, `per_round` of one in a row before the next's.
fn alternate(
    n: usize,
    per_round: usize,
    ways: &[bool],
    mut turn: impl FnMut(bool) -> Result<()>,
) -> Result<()> {
    let mut done = 0;
    while done < n {
        let k = per_round.max(1).min(n - done);
        for &way in ways {
            for _ in 0..k {
                turn(way)?;
            }
        }
        done += k;
    }
    Ok(())
}

/// Largest buffer the floor's passes stream through: far beyond any cache,
/// so that each pass reads from memory as a large horde's step does.
const FLOOR_BUFFER_MAX: usize = 1 << 30;

/// Seconds of steps (or of floor passes) in a row before the other kind:
/// well inside the seconds over which the machine's speed drifts, and long
/// enough that the steps after a block of floor passes (which push the
/// horde's columns out of the caches) are few among the block's (at 6,156
/// demons on 2 threads, blocks of 20 ms cost a quarter of the steps/s).
const BLOCK_SECS: f64 = 0.25;

/// Seconds of steps on one way of stepping before the other takes its turn
/// within a block: short beside the machine's drifts.
const ROUND_SECS: f64 = 0.02;

/// The memory floor, timed: each pass reads and writes back `touched` bytes
/// (a step's active weights), a new stretch of a larger buffer each time.
struct Floor {
    buf: crate::horde::Columns<f32>,
    window: usize,
    at: usize,
    pool: rayon::ThreadPool,
}

impl Floor {
    fn new(threads: usize, buffer_bytes: usize, touched: usize) -> Self {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .expect("a thread pool");
        let window = (touched / 4).max(1);
        // The same storage as the weights (2 MiB pages where offered).
        let mut buf = crate::horde::Columns::<f32>::zeroed((buffer_bytes / 4).max(window));
        pool.install(|| buf.par_chunks_mut(1 << 16).for_each(|c| c.fill(1.0)));
        Floor {
            buf,
            window,
            at: 0,
            pool,
        }
    }

    /// Seconds one pass takes on the pool (`parallel`) or on this thread.
    fn pass(&mut self, parallel: bool) -> f64 {
        if self.at + self.window > self.buf.len() {
            self.at = 0;
        }
        let w = &mut self.buf[self.at..self.at + self.window];
        self.at += self.window;
        let rmw = |c: &mut [f32]| {
            for x in c.iter_mut() {
                *x = *x * 0.999 + 0.001;
            }
        };
        let t = Instant::now();
        if parallel {
            self.pool
                .install(|| w.par_chunks_mut(1 << 14).for_each(rmw));
        } else {
            rmw(w);
        }
        black_box(&w);
        t.elapsed().as_secs_f64()
    }
}

impl BenchReport {
    /// A readable table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let row = |s: &mut String, k: &str, v: String| s.push_str(&format!("{k:<28} {v}\n"));
        row(&mut s, "demons", self.demons.to_string());
        row(
            &mut s,
            "features / active",
            format!("{} / {}", self.features, self.active),
        );
        row(&mut s, "threads", self.threads.to_string());
        row(&mut s, "steps timed", self.steps.to_string());
        row(
            &mut s,
            "median step",
            format!("{:.1} us", self.median_step_us),
        );
        row(&mut s, "p99 step", format!("{:.1} us", self.p99_step_us));
        row(
            &mut s,
            "steps per second",
            format!("{:.0}", self.steps_per_s),
        );
        row(
            &mut s,
            "demon updates per second",
            format!("{:.3e}", self.demon_updates_per_s),
        );
        for t in &self.trace_nnz_by_gamma {
            row(
                &mut s,
                &format!("trace nnz, gamma {}", t.gamma),
                format!(
                    "{:.0} ({})",
                    t.mean_nnz,
                    match t.method {
                        TraceMethod::Direct { .. } => "direct",
                        TraceMethod::Deferred { .. } => "deferred",
                        TraceMethod::Auto => "auto",
                    }
                ),
            );
        }
        row(
            &mut s,
            "floor bytes per step",
            format!("{:.1} MB", self.min_bytes_per_step / 1e6),
        );
        row(
            &mut s,
            "bandwidth",
            format!("{:.1} GB/s", self.bandwidth_gbps),
        );
        row(
            &mut s,
            "bound ratio",
            format!("{:.2} (1 = memory floor)", self.bound_ratio),
        );
        if let Some(one) = &self.one_thread {
            row(
                &mut s,
                "one thread",
                format!(
                    "{:.1} steps/s, median {:.1} us, bound ratio {:.2} ({:.1} GB/s); speedup {:.2}, the floor's {:.2}",
                    one.steps_per_s,
                    one.median_step_us,
                    one.bound_ratio,
                    one.bandwidth_gbps,
                    self.steps_per_s / one.steps_per_s,
                    self.bandwidth_gbps / one.bandwidth_gbps
                ),
            );
        }
        if let Some(r) = &self.recorded {
            let one = if r.steps_per_s_one_thread.is_nan() {
                String::new()
            } else {
                format!(
                    "; one thread {:.1} steps/s, bound ratio {:.2}",
                    r.steps_per_s_one_thread, r.bound_ratio_one_thread
                )
            };
            row(
                &mut s,
                "as a recording",
                format!(
                    "{:.1} steps/s, median {:.1} us, bound ratio {:.2}{one} (chunks of {CHUNK_STEPS})",
                    r.steps_per_s, r.median_step_us, r.bound_ratio
                ),
            );
        }
        let p = &self.phases;
        row(
            &mut s,
            "where a step goes (1 thread)",
            format!(
                "coding {:.1}, planning {:.1}, epochs {:.1}, pass 1 {:.1}, per demon {:.1}, pass 2 {:.1}, others {:.1}, rest {:.1} of {:.1} us",
                p.coding_us,
                p.planning_us,
                p.epochs_us,
                p.pass1_us,
                p.per_demon_us,
                p.pass2_us,
                p.others_us,
                p.rest_us,
                p.total_us
            ),
        );
        row(
            &mut s,
            "step beyond timed pass",
            format!("{:.1} us", self.dispatch_us),
        );
        if let Some(e) = &self.error_vs_exact {
            row(
                &mut s,
                "error against the exact f32 horde",
                format!(
                    "max {:.2e}, rms {:.2e} (exact predictions' rms {:.3}: {:.3}%)",
                    e.max_abs,
                    e.rms,
                    e.exact_rms,
                    100.0 * e.relative_rms
                ),
            );
        }
        if self.baseline_steps_per_s > 0.0 {
            row(
                &mut s,
                "reference steps per second",
                format!("{:.2}", self.baseline_steps_per_s),
            );
            row(
                &mut s,
                "speedup over reference",
                format!("{:.0}x", self.speedup_vs_baseline),
            );
        }
        s
    }
}

/// One row of `horde bench --sweep`.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    /// Demons.
    pub demons: usize,
    /// Steps per second on all threads.
    pub steps_per_s: f64,
    /// Steps per second on one thread.
    pub steps_per_s_one_thread: f64,
    /// Demon updates per second on all threads.
    pub demon_updates_per_s: f64,
    /// Median step / (floor bytes / bandwidth) on all threads.
    pub bound_ratio: f64,
    /// The same on one thread (against one thread's bandwidth).
    pub bound_ratio_one_thread: f64,
    /// Peak resident memory while the horde was built and run, divided by its weights' bytes.
    pub peak_memory_ratio: f64,
    /// Steps per second on all threads divided by those on one.
    pub speedup_over_one_thread: f64,
    /// The floor's bandwidth on all threads over one thread's: the speedup a
    /// step at the floor on both would have.
    pub floor_speedup_over_one_thread: f64,
    /// Where a step goes on one thread, mean microseconds.
    pub phases: crate::horde::PhaseMeans,
    /// The same stream learned as a recording ([`Horde::step_recorded`]).
    pub recorded: RecordedSteps,
}

/// A sweep point left out because its weights do not fit in memory.
#[derive(Clone, Debug, Serialize)]
pub struct SkippedPoint {
    /// Demons.
    pub demons: usize,
    /// Bytes its weights and the floor's buffer would need.
    pub needs_bytes: u64,
    /// Bytes of memory available.
    pub available_bytes: u64,
}

/// The performance goals, as ratios taken in the sweep's one run.
#[derive(Clone, Debug, Serialize)]
pub struct SweepGoals {
    /// The largest bound ratio from 10,000 to 400,000 demons on all threads (goal: at most 1.25).
    pub bound_ratio_max: f64,
    /// The same on one thread (goal: at most 1.25).
    pub bound_ratio_max_one_thread: f64,
    /// The largest over the smallest updates per second from 10,000 to 400,000 demons (goal: at most 1.25).
    pub updates_spread: f64,
    /// The smallest all-threads over one-thread speedup from 10,000 demons up (goal: at least 1.8 on 2 threads).
    pub speedup_min: f64,
    /// The smallest speedup of the floor itself from 10,000 demons up: what
    /// the step's speedup would be at the floor on both thread counts.
    pub floor_speedup_min: f64,
    /// Steps per second at 1,000 demons, all threads.
    pub steps_per_s_1000: f64,
    /// The same five for the stream learned as a recording.
    pub recorded: StepGoals,
}

/// The goals' ratios of one way of stepping ([`SweepGoals`] has the online
/// step's, and the recording's in `recorded`).
#[derive(Clone, Debug, Serialize)]
pub struct StepGoals {
    /// The largest bound ratio from 10,000 to 400,000 demons on all threads.
    pub bound_ratio_max: f64,
    /// The same on one thread.
    pub bound_ratio_max_one_thread: f64,
    /// The largest over the smallest updates per second from 10,000 to 400,000 demons.
    pub updates_spread: f64,
    /// The smallest all-threads over one-thread speedup from 10,000 demons up.
    pub speedup_min: f64,
    /// Steps per second at 1,000 demons, all threads.
    pub steps_per_s_1000: f64,
}

/// `horde bench --sweep`: the rows, the points that did not fit, the fixed
/// per-step cost and the goals.
#[derive(Clone, Debug, Serialize)]
pub struct Sweep {
    /// The values the weights were held as.
    pub store: WeightStore,
    /// One row per demon count that fits.
    pub rows: Vec<SweepRow>,
    /// The counts that did not.
    pub skipped: Vec<SkippedPoint>,
    /// Median step of a one-demon horde of the same workload on one thread:
    /// what a step costs whatever the demons, microseconds.
    pub fixed_step_us: f64,
    /// The goals' ratios.
    pub goals: SweepGoals,
}

/// The demon counts of the sweep.
pub const SWEEP_DEMONS: [usize; 5] = [1_000, 10_000, 100_000, 400_000, 1_000_000];

/// The bench over 1,000 to 1,000,000 demons (those whose weights fit), each
/// horde's step on all threads and on one alternating in rounds.
pub fn sweep(opts: &BenchOptions) -> Result<Sweep> {
    let per_demon =
        (crate::features::FeatureMap::len(&workload::tile_coder()) * opts.store.bytes()) as u64;
    let avail = crate::system::available_memory().unwrap_or(u64::MAX);
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    for demons in SWEEP_DEMONS {
        // The weights plus the floor's buffer.
        let weights = per_demon * demons as u64;
        let needs_bytes = weights + weights.min(FLOOR_BUFFER_MAX as u64);
        if crate::system::weights_fit(Some(needs_bytes)).is_err() {
            skipped.push(SkippedPoint {
                demons,
                needs_bytes,
                available_bytes: avail,
            });
            continue;
        }
        let steps = (2_000_000_000 / (demons * 457)).clamp(20, opts.steps);
        let all = run(&BenchOptions {
            demons,
            steps,
            warmup: steps.min(opts.warmup),
            baseline_steps: 0,
            one_thread_too: true,
            recorded: true,
            twin: false,
            ..opts.clone()
        })?;
        let one = all.one_thread.clone().expect("timed on one thread too");
        let recorded = all.recorded.clone().expect("timed as a recording too");
        rows.push(SweepRow {
            demons,
            steps_per_s: all.steps_per_s,
            steps_per_s_one_thread: one.steps_per_s,
            demon_updates_per_s: all.demon_updates_per_s,
            bound_ratio: all.bound_ratio,
            bound_ratio_one_thread: one.bound_ratio,
            peak_memory_ratio: all.peak_resident_bytes as f64 / all.weight_bytes as f64,
            speedup_over_one_thread: all.steps_per_s / one.steps_per_s,
            floor_speedup_over_one_thread: all.bandwidth_gbps / one.bandwidth_gbps,
            phases: all.phases,
            recorded,
        });
    }
    let fixed = run(&BenchOptions {
        demons: 1,
        steps: opts.steps.max(200),
        warmup: opts.warmup,
        threads: 1,
        baseline_steps: 0,
        twin: false,
        ..opts.clone()
    })?;
    let step = goals_of(&rows, |r| {
        [
            r.steps_per_s,
            r.steps_per_s_one_thread,
            r.bound_ratio,
            r.bound_ratio_one_thread,
        ]
    });
    let goals = SweepGoals {
        bound_ratio_max: step.bound_ratio_max,
        bound_ratio_max_one_thread: step.bound_ratio_max_one_thread,
        updates_spread: step.updates_spread,
        speedup_min: step.speedup_min,
        floor_speedup_min: rows
            .iter()
            .filter(|r| r.demons >= 10_000)
            .map(|r| r.floor_speedup_over_one_thread)
            .fold(f64::INFINITY, f64::min),
        steps_per_s_1000: step.steps_per_s_1000,
        recorded: goals_of(&rows, |r| {
            let t = &r.recorded;
            [
                t.steps_per_s,
                t.steps_per_s_one_thread,
                t.bound_ratio,
                t.bound_ratio_one_thread,
            ]
        }),
    };
    Ok(Sweep {
        store: opts.store,
        rows,
        skipped,
        fixed_step_us: fixed.median_step_us,
        goals,
    })
}

/// The goals' ratios of one way of stepping, from each row's `figures` of
/// it: steps per second on all threads and on one, bound ratio on all and on one.
fn goals_of(rows: &[SweepRow], figures: impl Fn(&SweepRow) -> [f64; 4]) -> StepGoals {
    let mid = || {
        rows.iter()
            .filter(|r| (10_000..=400_000).contains(&r.demons))
    };
    let updates = |r: &SweepRow| figures(r)[0] * r.demons as f64;
    StepGoals {
        bound_ratio_max: mid().map(|r| figures(r)[2]).fold(0.0, f64::max),
        bound_ratio_max_one_thread: mid().map(|r| figures(r)[3]).fold(0.0, f64::max),
        updates_spread: mid().map(updates).fold(0.0, f64::max)
            / mid().map(updates).fold(f64::INFINITY, f64::min),
        speedup_min: rows
            .iter()
            .filter(|r| r.demons >= 10_000)
            .map(|r| figures(r)[0] / figures(r)[1])
            .fold(f64::INFINITY, f64::min),
        steps_per_s_1000: rows
            .iter()
            .find(|r| r.demons == 1_000)
            .map_or(f64::NAN, |r| figures(r)[0]),
    }
}

/// The sweep as a readable table.
pub fn sweep_table(sweep: &Sweep) -> String {
    let mut s = format!("weights held as {}\n", sweep.store.name());
    s.push_str(&format!(
        "{:>9} {:>11} {:>11} {:>12} {:>8} {:>8} {:>10} {:>9} {:>9}\n",
        "demons",
        "steps/s",
        "1 thread",
        "updates/s",
        "bound",
        "bound 1",
        "peak/w",
        "speedup",
        "floor sp"
    ));
    for r in &sweep.rows {
        s.push_str(&format!(
            "{:>9} {:>11.1} {:>11.1} {:>12.3e} {:>8.2} {:>8.2} {:>10.2} {:>9.2} {:>9.2}\n",
            r.demons,
            r.steps_per_s,
            r.steps_per_s_one_thread,
            r.demon_updates_per_s,
            r.bound_ratio,
            r.bound_ratio_one_thread,
            r.peak_memory_ratio,
            r.speedup_over_one_thread,
            r.floor_speedup_over_one_thread
        ));
    }
    for k in &sweep.skipped {
        s.push_str(&format!(
            "{:>9} skipped: needs {:.1} GB, more than {}% of the {:.1} GB available\n",
            k.demons,
            k.needs_bytes as f64 / 1e9,
            crate::system::WEIGHTS_SHARE_PERCENT,
            k.available_bytes as f64 / 1e9
        ));
    }
    s.push_str(&format!(
        "as a recording (chunks of {CHUNK_STEPS}):\n{:>9} {:>11} {:>11} {:>12} {:>8} {:>8} {:>9}\n",
        "demons", "steps/s", "1 thread", "updates/s", "bound", "bound 1", "speedup"
    ));
    for r in &sweep.rows {
        let t = &r.recorded;
        s.push_str(&format!(
            "{:>9} {:>11.1} {:>11.1} {:>12.3e} {:>8.2} {:>8.2} {:>9.2}\n",
            r.demons,
            t.steps_per_s,
            t.steps_per_s_one_thread,
            t.steps_per_s * r.demons as f64,
            t.bound_ratio,
            t.bound_ratio_one_thread,
            t.steps_per_s / t.steps_per_s_one_thread
        ));
    }
    let g = &sweep.goals;
    s.push_str(&format!(
        "fixed step cost {:.1} us; 10k-400k: bound ratio at most {:.2} (1 thread {:.2}), updates/s within {:.2}x, speedup at least {:.2} (the floor's {:.2})\n",
        sweep.fixed_step_us,
        g.bound_ratio_max,
        g.bound_ratio_max_one_thread,
        g.updates_spread,
        g.speedup_min,
        g.floor_speedup_min
    ));
    let r = &g.recorded;
    s.push_str(&format!(
        "as a recording, 10k-400k: bound ratio at most {:.2} (1 thread {:.2}), updates/s within {:.2}x, speedup at least {:.2}\n",
        r.bound_ratio_max, r.bound_ratio_max_one_thread, r.updates_spread, r.speedup_min
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ways_of_stepping_alternate_in_rounds_and_each_takes_every_turn() {
        let mut turns = String::new();
        alternate(7, 3, &[false, true], |single| {
            turns.push(if single { '1' } else { 'a' });
            Ok(())
        })
        .unwrap();
        assert_eq!(turns, "aaa111aaa111a1");
        turns.clear();
        alternate(2, 0, &[true], |_| {
            turns.push('1');
            Ok(())
        })
        .unwrap();
        assert_eq!(turns, "11");
    }

    fn f16_bench(twin: bool) -> BenchReport {
        run(&BenchOptions {
            demons: 300,
            steps: 96,
            warmup: 8,
            threads: 2,
            baseline_steps: 0,
            store: WeightStore::F16,
            one_thread_too: true,
            recorded: true,
            twin,
            ..BenchOptions::default()
        })
        .unwrap()
    }

    #[test]
    fn a_16_bit_store_is_timed_as_a_recording_with_its_twin_on_the_same_stream() {
        let r = f16_bench(true);
        assert!(r.recorded.is_some());
        let e = r.error_vs_exact.expect("measured against the twin");
        // A twin that missed the recorded chunks' observations would predict
        // another stream: errors of the predictions' own size.
        assert!(e.exact_rms > 0.1 && e.relative_rms < 0.01, "{e:?}");
        let r = f16_bench(false);
        assert!(r.recorded.is_some() && r.error_vs_exact.is_none());
    }
}
