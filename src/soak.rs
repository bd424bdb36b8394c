//! `horde soak`: a long run of the `nexting` horde, or of a mix of every
//! kind of demon, with periodic checkpoint round trips, watching resident
//! memory and non-finite values.
//!
//! The mix ([`mixed_horde`]) holds on-policy TD(lambda) at the nexting
//! timescales, true online TD(lambda), off-policy TD(lambda) and GTD(lambda)
//! under fixed and soft targets, a greedy-GQ control demon with GTD demons
//! about its greedy policy, Autostep demons and RUPEE monitors, stepped with
//! the action a seeded behaviour took and its probability, with episode ends.
//!
//! Every `every` steps the running horde saves a checkpoint and a second
//! horde of the same shape (the twin) loads it; the twin must then predict
//! bit for bit what the running horde does. Resident memory is read at the
//! end of the warm-up and at the end of the run.
//!
//! Warm-up: one round trip before the first step, in which the running
//! horde also loads its own checkpoint back. Afterwards every page of both
//! hordes' weights is resident (a fresh horde's weights are zero pages that
//! the step would otherwise touch for the first time as the sensors wander
//! into new tiles, over the first few thousand steps: growth that is the
//! weights arriving, not the run leaking). Everything the checkpoints
//! allocate after that, the first reuse of the encoding and decoding buffers
//! included, counts against the end. Flat memory means the end is within a
//! few percent of the start. This module measures; it asserts nothing.

use std::path::PathBuf;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::bench::nexting_horde;
use crate::error::{Error, Result};
use crate::horde::{ControlSpec, DemonSpec, Horde, RupeeParams, TraceMethod};
use crate::learn::{Answer, Learner, StepSize, Trace};
use crate::question::Target;
use crate::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use crate::system::{peak_resident_bytes, resident_bytes};
use crate::workload;

/// What to run.
#[derive(Clone, Debug)]
pub struct SoakOptions {
    /// Demons of the nexting workload.
    pub demons: usize,
    /// Steps to run.
    pub steps: u64,
    /// Steps between checkpoint round trips.
    pub every: u64,
    /// Threads of the running horde's step (the twin only loads).
    pub threads: usize,
    /// Where the checkpoints go; the file is removed at the end.
    pub checkpoint: PathBuf,
    /// Run [`mixed_horde`] instead of the nexting horde.
    pub mix: bool,
}

impl SoakOptions {
    /// The nexting horde for `steps` steps with a round trip every `every`,
    /// on all threads, checkpointing to the system's temporary directory.
    pub fn new(steps: u64, every: u64) -> Self {
        SoakOptions {
            demons: workload::DEMONS,
            steps,
            every,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            checkpoint: std::env::temp_dir()
                .join(format!("horde-soak-{}.ckpt", std::process::id())),
            mix: false,
        }
    }
}

/// What a soak run found.
#[derive(Clone, Debug, Serialize)]
pub struct SoakReport {
    /// Which horde: "nexting" or "mix".
    pub horde: &'static str,
    /// Demons.
    pub demons: usize,
    /// Steps run.
    pub steps: u64,
    /// Episodes ended (the mix ends one with probability 1/100 a step).
    pub episodes: u64,
    /// Threads of the running horde.
    pub threads: usize,
    /// Resident memory after the warm-up: the first round trip, before the first step.
    pub rss_start_bytes: u64,
    /// Resident memory at the end.
    pub rss_end_bytes: u64,
    /// (end - start) / start, percent.
    pub rss_growth_percent: f64,
    /// The most resident memory seen after any later round trip.
    pub rss_max_after_warm_up_bytes: u64,
    /// Peak resident memory of the whole process (Linux `VmHWM`), warm-up included.
    pub rss_peak_bytes: u64,
    /// Demons flagged non-finite, plus non-finite predictions at the end.
    pub nonfinite: usize,
    /// Checkpoint saves that were loaded back into a second horde (the warm-up's included).
    pub round_trips: u64,
    /// Whether every reloaded horde predicted bit for bit what the running one did.
    pub round_trips_identical: bool,
    /// Size of one checkpoint file.
    pub checkpoint_bytes: u64,
    /// Median milliseconds of a save, and of a load.
    pub save_ms_median: f64,
    /// See `save_ms_median`.
    pub load_ms_median: f64,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
}

impl SoakReport {
    /// One readable line.
    pub fn line(&self) -> String {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        format!(
            "{} steps of {} demons ({}, {} episode ends) on {} thread(s) in {:.0} s: resident memory {:.1} MiB after warm-up, \
             {:.1} MiB at the end ({:+.2}%), at most {:.1} MiB after warm-up, peak {:.1} MiB; \
             {} non-finite values; {} checkpoint round trips of {:.1} MiB (save {:.0} ms, load {:.0} ms), all identical: {}",
            self.steps,
            self.demons,
            self.horde,
            self.episodes,
            self.threads,
            self.seconds,
            mib(self.rss_start_bytes),
            mib(self.rss_end_bytes),
            self.rss_growth_percent,
            mib(self.rss_max_after_warm_up_bytes),
            mib(self.rss_peak_bytes),
            self.nonfinite,
            self.round_trips,
            mib(self.checkpoint_bytes),
            self.save_ms_median,
            self.load_ms_median,
            self.round_trips_identical
        )
    }
}

/// Runs the soak; see the [module docs](self).
pub fn soak(opts: &SoakOptions) -> Result<SoakReport> {
    if opts.every == 0 {
        return Err(Error::invalid("--every", "must be at least 1"));
    }
    if opts.steps == 0 {
        return Err(Error::invalid("--steps", "must be at least 1"));
    }
    if opts.demons == 0 {
        return Err(Error::invalid("--demons", "must be at least 1"));
    }
    if opts.threads == 0 {
        return Err(Error::invalid("--threads", "must be at least 1"));
    }
    let began = Instant::now();
    let path = &opts.checkpoint;
    let build = |threads| {
        if opts.mix {
            mixed_horde(opts.demons, threads)
        } else {
            nexting_horde(opts.demons, 1, threads, TraceMethod::default())
        }
    };
    let mut horde = build(opts.threads)?;
    let mut twin = build(1)?;
    let mut sensors = workload::Sensors::new(1);
    let mut behaviour = Xoshiro256PlusPlus::seed_from_u64(2);
    let mut episodes = 0;
    horde.start(sensors.values())?;
    let (mut rss_max, mut round_trips, mut identical) = (0, 0, true);
    let (mut saves, mut loads, mut checkpoint_bytes) = (Vec::new(), Vec::new(), 0);
    let mut round_trip = |horde: &mut Horde, warm_up: bool| -> Result<()> {
        let t0 = Instant::now();
        horde.save_checkpoint(path)?;
        saves.push(t0.elapsed().as_secs_f64() * 1e3);
        checkpoint_bytes = std::fs::metadata(path).map_or(0, |m| m.len());
        if warm_up {
            // The running horde takes its own checkpoint back: it is left as
            // it was, and every page of its weights is now resident.
            horde.load_checkpoint(path)?;
        }
        let t1 = Instant::now();
        twin.load_checkpoint(path)?;
        loads.push(t1.elapsed().as_secs_f64() * 1e3);
        identical &= horde
            .predictions()
            .iter()
            .zip(twin.predictions())
            .all(|(a, b)| a.to_bits() == b.to_bits())
            && horde
                .rupee_values()
                .map(f64::to_bits)
                .eq(twin.rupee_values().map(f64::to_bits));
        round_trips += 1;
        Ok(())
    };
    let mut rss_start = 0;
    let run = (|| -> Result<()> {
        round_trip(&mut horde, true)?;
        rss_start = resident_bytes();
        for t in 1..=opts.steps {
            if opts.mix {
                let mu0 = behaviour.random_range(0.2..0.8);
                let action = usize::from(behaviour.random::<f64>() >= mu0);
                let probability = if action == 0 { mu0 } else { 1.0 - mu0 };
                let end = behaviour.random::<f64>() < 0.01;
                episodes += u64::from(end);
                let taken = ActionTaken {
                    action,
                    probability,
                };
                horde.step_after(taken, sensors.step(), end)?;
            } else {
                horde.step(sensors.step(), false)?;
            }
            if t % opts.every == 0 {
                round_trip(&mut horde, false)?;
                rss_max = rss_max.max(resident_bytes());
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_file(path);
    run?;
    let rss_end = resident_bytes();
    let nonfinite = horde.nonfinite().len()
        + horde
            .predictions()
            .iter()
            .filter(|p| !p.is_finite())
            .count();
    Ok(SoakReport {
        horde: if opts.mix { "mix" } else { "nexting" },
        demons: opts.demons,
        steps: opts.steps,
        episodes,
        threads: opts.threads,
        rss_start_bytes: rss_start,
        rss_end_bytes: rss_end,
        rss_growth_percent: if rss_start > 0 {
            (rss_end as f64 - rss_start as f64) / rss_start as f64 * 100.0
        } else {
            0.0
        },
        rss_max_after_warm_up_bytes: rss_max.max(rss_end),
        rss_peak_bytes: peak_resident_bytes(),
        nonfinite,
        round_trips,
        round_trips_identical: identical,
        checkpoint_bytes,
        save_ms_median: crate::stats::median(saves),
        load_ms_median: crate::stats::median(loads),
        seconds: began.elapsed().as_secs_f64(),
    })
}

/// A horde of about `demons` demons of every kind over the nexting features
/// (see the [module docs](self)): per 100 demons, 40 on-policy TD(lambda)
/// (accumulating and replacing), 10 true online, 25 off-policy TD(lambda),
/// 15 GTD(lambda), 10 GTD(lambda) about the control demon's greedy policy;
/// plus one control demon, two Autostep demons and four RUPEE monitors.
pub fn mixed_horde(demons: usize, threads: usize) -> Result<Horde> {
    let mut b = Horde::builder(workload::tile_coder()).threads(threads);
    let alpha = StepSize::PerActive(0.1);
    let beta = StepSize::PerActive(0.01);
    let control = b.add_control(ControlSpec {
        name: "control: sensor 0 high".into(),
        cumulant: Cumulant::Sensor(0),
        continuation: StateValue::Constant(0.9),
        lambda: StateValue::Constant(0.5),
        target: Target::Greedy,
        alpha,
        beta,
        actions: 2,
    })?;
    for k in 0..2 {
        b.add(DemonSpec::new(
            format!("autostep {k}"),
            Question::new(Cumulant::Sensor(k), 0.9),
            Answer::td(0.9, alpha).with_learner(Learner::Autostep),
        ))?;
    }
    let soft = TargetPolicy::custom(|o, a| if (a == 0) == (o[1] > 0.5) { 0.8 } else { 0.2 });
    let targets = [TargetPolicy::Fixed(0), TargetPolicy::Fixed(1), soft];
    let greedy = TargetPolicy::Control {
        demon: control.index(),
        target: Target::Greedy,
    };
    let mut monitors = Vec::new();
    for (i, spec) in workload::demons(demons, 3).into_iter().enumerate() {
        let gamma = spec.question.continuation.clone();
        let q = spec.question;
        let (question, answer) = match i % 100 {
            0..40 if i % 2 == 0 => (q, spec.answer),
            0..40 => (q, spec.answer.with_learner(Learner::Td(Trace::Replacing))),
            40..50 => (q, spec.answer.with_learner(Learner::TrueOnline)),
            50..75 => (
                q.with_policy(targets[i % 3].clone()),
                Answer::td(0.5, StepSize::PerActive(0.05)),
            ),
            75..90 => (
                q.with_policy(targets[i % 3].clone()),
                Answer::gtd(0.5, StepSize::PerActive(0.05), beta),
            ),
            _ => (
                Question::new(Cumulant::Constant(1.0), gamma).with_policy(greedy.clone()),
                Answer::gtd(0.3, StepSize::PerActive(0.05), beta),
            ),
        };
        let monitor = matches!(i % 100, 0 | 52 | 76 | 77) && monitors.len() < 4;
        let id = b.add(DemonSpec::new(spec.name, question, answer))?;
        if monitor {
            monitors.push(id);
        }
    }
    for id in monitors {
        b = b.monitor_rupee(id, RupeeParams::default());
    }
    b.build()
}
