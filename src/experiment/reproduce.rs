//! `horde reproduce`: the paper's experiments regenerated on this machine,
//! with real demon loads, unit by unit into a run directory, then summarised
//! into CSVs, `summary.json`, `report.md` and the figures.
//!
//! 1. calibrate: demon counts for the protocol's target step durations,
//!    written to `run.json` (every shard of a run starts from the same counts);
//! 2. the run's units ([`units`]), each written as it finishes: Experiment 1
//!    (emergency stop) at every load and schedule, Experiment 2 (impact
//!    prevention) per participant, Hallway World at its loads;
//! 3. once every unit is there, the outputs ([`super::report`]).
//!
//! Fair conditions: a load's horde is built with its weights resident and
//! kept from unit to unit; before each unit it takes the same few warm-up
//! steps, and the schedules of each trial run in an order shuffled by the
//! trial's seed, so no order always runs first.
//!
//! Steps held at their targets: this machine's step at a fixed count drifts
//! by 10% to 25% from one minute to the next, so between a trial's rounds
//! ([`Hold`]) a load whose latest rounds put its step more than 6% off its
//! target is rebuilt at the count that brings it back. Every schedule of a round
//! has the same horde; each episode's row records its count.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::impact::{condition_names, impact_participant};
use super::protocol::Protocol;
use super::record::{Place, rows};
use super::report::{self, Summary};
use super::stop::{flag_features, stop_trial};
use super::trial::{Watch, interleaved};
use super::unit::{Experiment, Manifest, Recheck, RunDir, Shard, Unit, UnitId, trial_seed, units};
use super::{
    CLOSE_ENOUGH, NO_ROOM, Padded, arm_preset, build_load, calibrate_by, pick, time_steps,
};
use crate::agent::{Agent, AgentParams, EpisodeRecord};
use crate::clock::Clock;
use crate::control::{ControlParams, HardWired, SarsaLambda};
use crate::env::{EMERGENCY, HallwayParams, HallwayWorld, MOVE, STOP};
use crate::error::{Error, Result};
use crate::horde::Horde;
use crate::preset::Preset;
use crate::schedule::Schedule;
use crate::stats::median;

/// What `horde reproduce` runs.
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// The run directory: units, manifest and outputs.
    pub out: PathBuf,
    /// The protocol.
    pub protocol: Protocol,
    /// Seed of tasks and learners.
    pub seed: u64,
    /// Continue the run in `out` rather than start afresh.
    pub resume: bool,
    /// The part of the run's units to run (a shard continues the run in `out`).
    pub shard: Shard,
    /// Calibrate and write `run.json`, run no unit (the first step of a sharded run).
    pub calibrate_only: bool,
    /// In an unsharded run whose counts are not held, measure each load's
    /// step again when the run first builds it and pick its count again if
    /// it is off by more than 5%.
    pub recheck: bool,
    /// Hold each load's step at its target between a trial's rounds (the
    /// horde rebuilt at another count when the median step of the latest
    /// rounds' episodes asks for one).
    pub hold: bool,
}

impl ReproduceOptions {
    /// A fresh, whole run of `protocol` into `out`.
    pub fn new(out: impl Into<PathBuf>, protocol: Protocol) -> Self {
        ReproduceOptions {
            out: out.into(),
            protocol,
            seed: 1,
            resume: false,
            shard: Shard::ALL,
            calibrate_only: false,
            recheck: true,
            hold: true,
        }
    }
}

/// How a call of [`reproduce`] ended.
#[derive(Clone, Debug)]
pub enum Outcome {
    /// Every unit is there; the outputs are written.
    Complete(Box<Summary>),
    /// Units are missing (other shards', or the run was stopped): `done` of `total` are there.
    Partial {
        /// Units finished.
        done: usize,
        /// Units of the run.
        total: usize,
    },
    /// Only the calibration was asked for.
    Calibrated,
}

/// Progress of a long run, for a progress bar.
pub trait Progress {
    /// A phase begins with `total` episodes.
    fn phase(&mut self, name: &str, total: u64);
    /// One episode finished.
    fn tick(&mut self);
    /// A unit was written; `Break` stops the run there (to be resumed).
    fn unit_done(&mut self, _id: &UnitId) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

/// No progress shown.
pub struct Quiet;

impl Progress for Quiet {
    fn phase(&mut self, _: &str, _: u64) {}
    fn tick(&mut self) {}
}

/// Steps every unit's horde takes before the unit, so that each starts equally warm.
pub(crate) const WARM_STEPS: usize = 3;

/// Runs (or continues) a reproduction; writes the outputs once every unit is there.
pub fn reproduce(opts: &ReproduceOptions, progress: &mut dyn Progress) -> Result<Outcome> {
    opts.protocol.validate()?;
    let dir = RunDir::new(&opts.out);
    let mut manifest = if opts.resume || opts.shard != Shard::ALL {
        let m = dir.manifest()?;
        if m.protocol != opts.protocol || m.seed != opts.seed {
            return Err(Error::invalid(
                opts.out.display().to_string(),
                format!(
                    "holds a run of protocol '{}' with seed {} and other settings than asked for: continue it with the flags it was started with",
                    m.protocol.name, m.seed
                ),
            ));
        }
        m
    } else {
        let started = Instant::now();
        progress.phase("calibrating", 1);
        // A held count needs only a start near its target: the hold does the rest.
        let tolerance = if opts.hold {
            CALIBRATION_TOLERANCE_HELD
        } else {
            CLOSE_ENOUGH
        };
        let calibration = calibrate_by(
            &arm_preset(),
            &opts.protocol.targets_ms,
            1,
            tolerance,
            &mut |horde| Ok(task_step(horde, &opts.protocol)?.0),
        )?;
        progress.tick();
        let m = Manifest {
            protocol: opts.protocol.clone(),
            seed: opts.seed,
            calibration,
            calibration_seconds: started.elapsed().as_secs_f64(),
            rechecks: Vec::new(),
        };
        dir.create(&m)?;
        m
    };
    if opts.calibrate_only {
        return Ok(Outcome::Calibrated);
    }
    let all = units(&manifest.protocol);
    let done = dir.units()?;
    let todo: Vec<&UnitId> = all
        .iter()
        .enumerate()
        .filter(|&(i, u)| opts.shard.holds(i) && !done.contains_key(u))
        .map(|(_, u)| u)
        .collect();
    let ticks: usize = todo
        .iter()
        .map(|u| episodes_of(&manifest.protocol, u))
        .sum();
    progress.phase(
        &format!(
            "{} units of {} (shard {})",
            todo.len(),
            all.len(),
            opts.shard
        ),
        ticks as u64,
    );
    // An unsharded run whose counts are not held measures each load again
    // when it first builds it (if none of its units is done): the shards of
    // a sharded run must start from the same counts.
    let unchecked = (0..manifest.protocol.targets_ms.len())
        .map(|l| {
            opts.recheck
                && !opts.hold
                && opts.shard == Shard::ALL
                && !done.keys().any(|u| u.load == l)
        })
        .collect();
    // Each load's count: the calibration's, or where a resumed run left it.
    let mut counts: Vec<usize> = manifest
        .calibration
        .loads
        .iter()
        .map(|l| l.demons)
        .collect();
    for unit in all.iter().filter_map(|u| done.get(u)) {
        if let Some(last) = unit.episodes.iter().max_by_key(|r| r.episode) {
            counts[unit.id.load] = last.demons;
        }
    }
    let mut runner = Runner {
        manifest: &mut manifest,
        dir: &dir,
        preset: arm_preset(),
        loaded: None,
        unchecked,
        counts,
        hold: opts.hold,
    };
    for id in todo {
        let unit = runner.run(id, progress)?;
        dir.save(&unit)?;
        if progress.unit_done(id).is_break() {
            break;
        }
    }
    drop(runner);
    let done = dir.units()?;
    let present = all.iter().filter(|u| done.contains_key(u)).count();
    if present < all.len() {
        return Ok(Outcome::Partial {
            done: present,
            total: all.len(),
        });
    }
    let summary = report::write(&opts.out, &manifest, &done)?;
    Ok(Outcome::Complete(Box::new(summary)))
}

/// Builds the outputs of a run whose units lie in `dirs` (the shards'
/// directories, each with the same `run.json`) into `out`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Summary> {
    let first = dirs
        .first()
        .ok_or_else(|| Error::invalid("merge", "no run directory given"))?;
    let manifest = RunDir::new(first).manifest()?;
    let mut found: BTreeMap<UnitId, Unit> = BTreeMap::new();
    for d in dirs {
        let run = RunDir::new(d);
        if run.manifest()? != manifest {
            return Err(Error::invalid(
                d.display().to_string(),
                format!(
                    "its run.json differs from {}'s: the directories hold different runs",
                    first.display()
                ),
            ));
        }
        for (id, unit) in run.units()? {
            if found.get(&id).is_some_and(|u| *u != unit) {
                return Err(Error::invalid(
                    d.display().to_string(),
                    format!("unit {id} is also in another directory, with other results"),
                ));
            }
            found.insert(id, unit);
        }
    }
    let all = units(&manifest.protocol);
    let missing: Vec<&UnitId> = all.iter().filter(|u| !found.contains_key(u)).collect();
    if let Some(m) = missing.first() {
        return Err(Error::invalid(
            "merge",
            format!(
                "{} of {} units are missing (the first: {m}): finish their shards with --resume",
                missing.len(),
                all.len()
            ),
        ));
    }
    found.retain(|id, _| all.contains(id));
    let target = RunDir::new(out);
    if !dirs.iter().any(|d| d == out) {
        target.create(&manifest)?;
        for unit in found.values() {
            target.save(unit)?;
        }
    }
    report::write(out, &manifest, &found)
}

/// Median learning step of `horde` in Experiment 1's task under the
/// standard order, ms: the median over the episodes after a first one (the
/// step's cost depends on the observations, so it is measured on the task);
/// and the horde back.
fn task_step(horde: Horde, p: &Protocol) -> Result<(f64, Horde)> {
    let sensors = horde.feature_map().sensors();
    let mut agent = Agent::new(
        Box::new(SarsaLambda::new(2, 2, ControlParams::default())?),
        Box::new(flag_features(sensors)),
        horde,
        AgentParams::default(),
    )?;
    let mut eps = stop_trial(
        &mut agent,
        &[crate::schedule::Schedule::Standard],
        p.calibration_episodes,
        0xca1,
        &p.arm,
        ControlParams::default(),
        Watch::episodes(|_, _| {}),
    )?;
    let eps = eps.pop().expect("one schedule's episodes");
    let ms = crate::stats::median(
        eps.iter()
            .skip(1)
            .flat_map(|e| e.cycles.iter())
            .filter(|c| c.learn_ns > 0)
            .map(|c| c.learn_ns as f64 / 1e6),
    );
    Ok((ms, agent.into_horde()))
}

/// How far (relative) a load's step may be from its target when a run
/// first builds it before its count is picked again.
const RECHECK_TOLERANCE: f64 = 0.05;

/// How far (relative) the step [`Hold`] expects at the current count may be
/// from the load's target before it rebuilds the horde.
pub(crate) const HOLD_TOLERANCE: f64 = 0.06;
/// How close (relative) the calibration of a run whose counts are held
/// brings each count to its target before the run starts.
const CALIBRATION_TOLERANCE_HELD: f64 = 0.10;
/// Rounds whose steps [`Hold`] reads: the trial's latest.
pub(crate) const HOLD_ROUNDS: usize = 5;
/// Rounds a trial runs before [`Hold`] acts.
const HOLD_FIRST: usize = 2;
// The report says "after each round but the first and the last".
const _: () = assert!(HOLD_FIRST == 2);

/// The count that brings a step of `measured_ms` at `demons` demons to
/// `target_ms`, if it is more than [`HOLD_TOLERANCE`] off: in proportion
/// (at these sizes the step is nearly linear in the count), by at most a
/// factor of two either way.
pub(crate) fn held_count(demons: usize, target_ms: f64, measured_ms: f64) -> Option<usize> {
    if demons == 0 || target_ms <= 0.0 || !(measured_ms > 0.0 && measured_ms.is_finite()) {
        return None;
    }
    if (measured_ms / target_ms - 1.0).abs() <= HOLD_TOLERANCE {
        return None;
    }
    let ratio = (target_ms / measured_ms).clamp(0.5, 2.0);
    let next = ((demons as f64 * ratio).round() as usize).max(1);
    (next != demons).then_some(next)
}

/// Holds a load's learning step at its target between a trial's rounds.
/// After each round from the [`HOLD_FIRST`]th to the last but one, the step
/// per demon is read as the median over the sequential orders' episodes of
/// the latest [`HOLD_ROUNDS`] rounds (each episode's median step over its count), and
/// where the step it gives at the current count asks [`held_count`] for
/// another, the agent's horde is rebuilt at that count (the old one freed
/// first, the new one resident and warmed as every unit's is). A single
/// episode's step moves by 10% or more, so the median of a dozen, not the
/// last round, decides. The load is what the experiments vary, not what
/// they learn from: the control learner's features are the emergency flag.
struct Hold<'a> {
    preset: &'a Preset,
    /// The load's target step, ms (0: nothing held).
    target_ms: f64,
    /// The trial's rounds: after the last, the next unit's own hold decides.
    rounds: usize,
}

impl Hold<'_> {
    fn after_round(&self, agent: &mut Agent, episodes: &[Vec<EpisodeRecord>]) -> Result<()> {
        let rounds = episodes.iter().map(Vec::len).min().unwrap_or(0);
        if rounds < HOLD_FIRST || rounds == self.rounds {
            return Ok(());
        }
        let per_demon_ms = median(
            episodes
                .iter()
                .flat_map(|eps| &eps[rounds.saturating_sub(HOLD_ROUNDS)..rounds])
                .filter(|e| e.schedule != Schedule::Concurrent && e.demons > 0)
                .map(|e| e.learning_step_us_median() / 1e3 / e.demons as f64)
                .filter(|ms| ms.is_finite()),
        );
        let demons = agent.horde().len();
        let Some(next) = held_count(demons, self.target_ms, per_demon_ms * demons as f64) else {
            return Ok(());
        };
        *agent.horde_mut() = build_load(self.preset, 0, 1)?;
        let mut horde = build_load(self.preset, next, 1)?;
        time_steps(&mut horde, WARM_STEPS)?;
        *agent.horde_mut() = horde;
        Ok(())
    }
}

/// Episodes of a unit that tick the progress bar.
fn episodes_of(p: &Protocol, id: &UnitId) -> usize {
    match id.experiment {
        Experiment::Exp1 => p.episodes * p.schedules.len(),
        Experiment::Exp2 => p.test_episodes * (p.schedules.len() + 1),
        Experiment::Hallway => p.hallway_episodes * p.schedules.len(),
    }
}

/// Runs units, keeping the horde of the latest load.
struct Runner<'a> {
    manifest: &'a mut Manifest,
    dir: &'a RunDir,
    preset: Preset,
    loaded: Option<(usize, Horde)>,
    /// Loads to measure again when first built.
    unchecked: Vec<bool>,
    /// Each load's current count.
    counts: Vec<usize>,
    /// Hold the steps at their targets.
    hold: bool,
}

impl Runner<'_> {
    /// The horde of load `load`, built (weights resident) if it is not the one kept.
    fn horde(&mut self, load: usize) -> Result<Horde> {
        match self.loaded.take() {
            Some((l, h)) if l == load => Ok(h),
            other => {
                drop(other);
                let horde = build_load(&self.preset, self.demons(load), 1)?;
                if std::mem::take(&mut self.unchecked[load]) {
                    self.recheck(load, horde)
                } else {
                    Ok(horde)
                }
            }
        }
    }

    /// Measures load `load`'s step on `horde` as the calibration did; if it
    /// is off its target by more than [`RECHECK_TOLERANCE`], picks the count
    /// again from there and records it in the manifest before any unit uses it.
    /// The machine's step at a count drifts between moments (caches shared
    /// with other work), and the nearer in time the measure, the better.
    fn recheck(&mut self, load: usize, horde: Horde) -> Result<Horde> {
        let target_ms = self.manifest.protocol.targets_ms[load];
        let demons = self.demons(load);
        if target_ms <= 0.0 || demons == 0 {
            return Ok(horde);
        }
        let p = self.manifest.protocol.clone();
        let (measured_ms, horde) = task_step(horde, &p)?;
        let mut picked = demons;
        let horde = if (measured_ms / target_ms - 1.0).abs() <= RECHECK_TOLERANCE {
            horde
        } else {
            drop(horde);
            let preset = &self.preset;
            let guess = demons as f64 * target_ms / measured_ms.max(1e-6);
            let most = super::most_demons(crate::features::FeatureMap::len(&preset.tile_coder()));
            picked = pick(target_ms, guess, CLOSE_ENOUGH, most, |d| {
                let Some(horde) = super::build_load_if_room(preset, d, 1)? else {
                    return Ok(NO_ROOM);
                };
                Ok(task_step(horde, &p)?.0)
            })?;
            self.counts[load] = picked;
            let l = &mut self.manifest.calibration.loads[load];
            l.demons = picked;
            l.weight_bytes = super::load_bytes(
                picked,
                crate::features::FeatureMap::len(&preset.tile_coder()),
            );
            build_load(preset, picked, 1)?
        };
        self.manifest.rechecks.push(Recheck {
            target_ms,
            demons,
            measured_ms,
            picked,
        });
        self.dir.update(self.manifest)?;
        Ok(horde)
    }

    fn demons(&self, load: usize) -> usize {
        self.counts[load]
    }

    fn run(&mut self, id: &UnitId, progress: &mut dyn Progress) -> Result<Unit> {
        let started = Instant::now();
        let mut horde = self.horde(id.load)?;
        let p = &self.manifest.protocol;
        time_steps(&mut horde, WARM_STEPS)?;
        let demons = self.demons(id.load);
        let target_ms = Some(p.targets_ms[id.load]);
        let sensors = self.preset.sensors.len();
        let seed = trial_seed(self.manifest.seed, id.experiment, id.trial);
        let control = ControlParams::default();
        // Each experiment sets its own controller and schedule.
        let mut agent = Agent::new(
            Box::new(HardWired::new(2, 2, EMERGENCY, STOP, MOVE)?),
            Box::new(flag_features(sensors)),
            horde,
            AgentParams::default(),
        )?;
        let hold = Hold {
            preset: &self.preset,
            target_ms: if self.hold {
                p.targets_ms[id.load]
            } else {
                0.0
            },
            rounds: match id.experiment {
                Experiment::Hallway => p.hallway_episodes,
                _ => p.episodes,
            },
        };
        let place = |condition| Place {
            experiment: id.experiment,
            target_ms,
            trial: id.trial,
            condition,
            episode: 0,
            scored: true,
        };
        let per_schedule = |eps: Vec<Vec<EpisodeRecord>>, scored: usize, reading| {
            p.schedules
                .iter()
                .zip(&eps)
                .flat_map(|(s, eps)| rows(place(s.name()), eps, scored, reading))
                .collect::<Vec<_>>()
        };
        let episodes = match id.experiment {
            Experiment::Exp1 => {
                let eps = stop_trial(
                    &mut agent,
                    &p.schedules,
                    p.episodes,
                    seed,
                    &p.arm,
                    control,
                    Watch {
                        episode: |_, _: &EpisodeRecord| progress.tick(),
                        round: |agent: &mut Agent, eps: &[Vec<EpisodeRecord>]| {
                            hold.after_round(agent, eps)
                        },
                    },
                )?;
                per_schedule(eps, p.scored_last, Some(p.reward_reading()))
            }
            Experiment::Exp2 => {
                let per = impact_participant(
                    &mut agent,
                    &p.schedules,
                    p.test_episodes,
                    &p.impact,
                    control,
                    sensors,
                    seed,
                    |_, _| progress.tick(),
                )?;
                let names = condition_names(&p.schedules);
                per.iter()
                    .zip(&names)
                    .flat_map(|(eps, name)| {
                        rows(place(name), eps, eps.len(), Some(p.reward_reading()))
                    })
                    .collect()
            }
            Experiment::Hallway => {
                let eps = interleaved(
                    &mut agent,
                    &p.schedules,
                    p.hallway_episodes,
                    seed,
                    |_| {
                        let control = ControlParams {
                            seed,
                            ..p.hallway_control
                        };
                        Ok(Box::new(SarsaLambda::new(2, 2, control)?))
                    },
                    |_| {
                        let task = HallwayParams {
                            seed,
                            ..p.hallway.clone()
                        };
                        let world = HallwayWorld::new(task, Clock::new())?;
                        Ok(Box::new(Padded::new(world, sensors)))
                    },
                    Watch {
                        episode: |_, _: &EpisodeRecord| progress.tick(),
                        round: |agent: &mut Agent, eps: &[Vec<EpisodeRecord>]| {
                            hold.after_round(agent, eps)
                        },
                    },
                )?;
                per_schedule(eps, p.scored_last, None)
            }
        };
        let horde = agent.into_horde();
        self.counts[id.load] = horde.len();
        self.loaded = Some((id.load, horde));
        Ok(Unit {
            id: id.clone(),
            demons,
            seconds: started.elapsed().as_secs_f64(),
            episodes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::held_count;

    #[test]
    fn a_count_is_held_in_proportion_beyond_six_percent_and_at_most_doubled_or_halved() {
        // Within 6% either way: kept.
        for measured in [9.6, 10.0, 10.4] {
            assert_eq!(held_count(1_000, 10.0, measured), None, "{measured}");
        }
        assert_eq!(held_count(1_000, 10.0, 12.5), Some(800));
        assert_eq!(held_count(1_000, 10.0, 8.0), Some(1_250));
        assert_eq!(held_count(1_000, 10.0, 100.0), Some(500));
        assert_eq!(held_count(1_000, 10.0, 1.0), Some(2_000));
        // No demons, no target or no measure: nothing to hold.
        assert_eq!(held_count(0, 10.0, 20.0), None);
        assert_eq!(held_count(1_000, 0.0, 20.0), None);
        assert_eq!(held_count(1_000, 10.0, f64::NAN), None);
        assert_eq!(held_count(1, 10.0, 12.0), None, "one demon cannot go lower");
    }
}
