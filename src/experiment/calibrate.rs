//! `horde calibrate`: this machine's learning-step time against demon count,
//! and the demon counts that give target step durations.
//!
//! A step's cost grows with the number of demons, nearly linearly, but the
//! slope rises once the weights leave the caches. Two small measurements fix
//! a first line (reported); each target's first count is the count measured
//! nearest it so far, in proportion, and is then built (its weights
//! resident), measured and corrected (see [`pick`]) until a measurement falls
//! within a tolerance of the target (3% for `horde calibrate`; at most six
//! rounds; the nearest is kept). A count whose weights the memory cannot
//! hold at that moment is not built: it counts as too many. The memory each
//! count needs is stated.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{build_load, build_load_if_room, load_bytes};
use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::horde::Horde;
use crate::preset::Preset;
use crate::stats::median;

/// Most measurements per target.
const ROUNDS: usize = 6;
/// A count whose measured step is this close to its target (relative) is
/// kept, where nothing corrects it later.
pub const CLOSE_ENOUGH: f64 = 0.03;

/// One measured point of the line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepTiming {
    /// Demons.
    pub demons: usize,
    /// Median step, milliseconds.
    pub step_ms: f64,
}

/// A demon count picked for a target step duration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Load {
    /// The target, milliseconds (0: no demons).
    pub target_ms: f64,
    /// Demons that should take that long.
    pub demons: usize,
    /// Bytes of weights they need.
    pub weight_bytes: u64,
}

/// What a calibration found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Threads of the horde's step.
    pub threads: usize,
    /// The measured points.
    pub measured: Vec<StepTiming>,
    /// Milliseconds per step with no demons.
    pub intercept_ms: f64,
    /// Microseconds per demon per step.
    pub per_demon_us: f64,
    /// The picked loads.
    pub loads: Vec<Load>,
}

/// Sensor readings spread over the arm preset's ranges, drifting.
fn observations(sensors: usize, count: usize) -> Vec<Vec<f64>> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(17);
    let mut o: Vec<f64> = (0..sensors).map(|_| rng.random::<f64>()).collect();
    (0..count)
        .map(|_| {
            for x in &mut o {
                *x = (*x + 0.1 * (rng.random::<f64>() - 0.5)).clamp(0.0, 1.0);
            }
            o.clone()
        })
        .collect()
}

/// Steps taken before the timed ones.
const WARM: usize = 5;

/// Median step time of a horde over some observations, milliseconds.
pub fn time_steps(horde: &mut Horde, steps: usize) -> Result<f64> {
    let sensors = horde.feature_map().sensors();
    let obs = observations(sensors, steps + WARM);
    horde.start(&obs[0])?;
    for o in &obs[1..WARM] {
        horde.step(o, false)?;
    }
    let mut times = Vec::with_capacity(steps);
    for o in &obs[WARM..] {
        let t = Instant::now();
        horde.step(o, false)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(times))
}

/// What a measure returns for a count whose weights the memory cannot hold
/// now: too many demons, whatever the step would take.
pub(crate) const NO_ROOM: f64 = f64::INFINITY;

/// The demon count whose measured step is nearest `target_ms`, stopping at
/// one within `tolerance` (relative): starting at `guess`, rescaled by
/// target / measured until the target is bracketed,
/// then interpolated within the bracket (the step grows with the count, but
/// not in proportion: its slope rises as the weights leave the caches).
/// No count beyond `most` is tried; a count `measure` finds no room for
/// ([`NO_ROOM`]) lowers `most` below it and the next count halves the way
/// down to the largest measured below the target.
pub(crate) fn pick(
    target_ms: f64,
    guess: f64,
    tolerance: f64,
    most: usize,
    mut measure: impl FnMut(usize) -> Result<f64>,
) -> Result<usize> {
    let mut below: Option<(usize, f64)> = None;
    let mut above: Option<(usize, f64)> = None;
    let mut best = (usize::MAX, f64::INFINITY);
    let mut most = most.max(1);
    let mut demons = (guess.round() as usize).clamp(1, most);
    for _ in 0..ROUNDS {
        let step = measure(demons)?;
        let next = if step == NO_ROOM {
            if demons == 1 {
                break;
            }
            most = demons - 1;
            let low = below.map_or(0, |(d, _)| d);
            (low + demons) as f64 / 2.0
        } else {
            let miss = (step / target_ms - 1.0).abs();
            if miss < best.1 {
                best = (demons, miss);
            }
            if miss <= tolerance {
                break;
            }
            if step < target_ms {
                below = Some((demons, step));
            } else {
                above = Some((demons, step));
            }
            match (below, above) {
                (Some((d0, s0)), Some((d1, s1))) if s1 > s0 => {
                    d0 as f64 + (d1 as f64 - d0 as f64) * (target_ms - s0) / (s1 - s0)
                }
                // At most 4x either way: one spiked measurement does not send
                // the next count to sizes no memory holds.
                _ => demons as f64 * (target_ms / step.max(1e-6)).clamp(0.25, 4.0),
            }
        };
        let next = (next.round() as usize).clamp(1, most);
        if next == demons {
            break;
        }
        demons = next;
    }
    if best.0 == usize::MAX {
        return Err(Error::invalid(
            "calibration",
            format!("no demon count tried for {target_ms} ms fits in the memory available"),
        ));
    }
    Ok(best.0)
}

/// A first count for `target_ms`: the measured count whose step came
/// nearest the target, scaled in proportion. Once a target is picked, the
/// next starts from a count measured near it rather than from the two small
/// first measurements extrapolated 20-fold and more, their noise with them
/// (as the step grows faster than the count where the weights leave the
/// caches, the guess errs high, by less the nearer the count measured).
fn first_guess(measured: &[StepTiming], target_ms: f64) -> f64 {
    let off = |m: &StepTiming| (m.step_ms / target_ms).ln().abs();
    measured
        .iter()
        .filter(|m| m.step_ms > 0.0 && m.step_ms.is_finite() && m.demons > 0)
        .min_by(|a, b| off(a).total_cmp(&off(b)))
        .map_or(1.0, |m| m.demons as f64 * target_ms / m.step_ms)
}

/// The step's cost per demon and its cost without demons (ms), from two
/// timings: the line through them, or, if the larger horde's median came out
/// hardly slower (a spike on the smaller one's: the line's slope under a
/// quarter of the larger horde's cost per demon), the step in proportion to
/// the demons through the larger one (a flat line would send the next guess
/// to counts no memory holds).
fn line(a: &StepTiming, b: &StepTiming) -> (f64, f64) {
    let proportional = b.step_ms / b.demons.max(1) as f64;
    if b.step_ms > a.step_ms && b.demons > a.demons {
        let slope = (b.step_ms - a.step_ms) / (b.demons - a.demons) as f64;
        if slope >= proportional / 4.0 {
            return (slope, (a.step_ms - slope * a.demons as f64).max(0.0));
        }
    }
    (proportional.max(1e-9), 0.0)
}

/// Measures the step at two demon counts and picks counts for `targets_ms`,
/// timing steps over a drifting stream of observations ([`time_steps`]).
pub fn calibrate(preset: &Preset, targets_ms: &[f64], threads: usize) -> Result<Calibration> {
    calibrate_by(
        preset,
        targets_ms,
        threads,
        CLOSE_ENOUGH,
        &mut |mut horde| time_steps(&mut horde, 21),
    )
}

/// The same, each count's step measured by `measure`, which takes the built
/// horde and returns its median step in milliseconds, and a count kept once
/// it is within `tolerance` of its target: an
/// experiment calibrates on the steps of its own task, since the step's cost
/// depends on the observations (how many features' traces are live).
pub fn calibrate_by(
    preset: &Preset,
    targets_ms: &[f64],
    threads: usize,
    tolerance: f64,
    measure: &mut dyn FnMut(Horde) -> Result<f64>,
) -> Result<Calibration> {
    if let Some(t) = targets_ms.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
        return Err(Error::invalid(
            "targets",
            format!("{t} ms is not a duration"),
        ));
    }
    let mut measured = Vec::new();
    for demons in [10_000, 40_000] {
        let horde = build_load(preset, demons, threads)?;
        measured.push(StepTiming {
            demons,
            step_ms: measure(horde)?,
        });
    }
    let (slope, intercept) = line(&measured[0], &measured[1]);
    let features = preset.tile_coder().len();
    let most = super::most_demons(features);
    let mut loads = Vec::with_capacity(targets_ms.len());
    for &target_ms in targets_ms {
        let mut demons = 0;
        if target_ms > 0.0 {
            let guess = first_guess(&measured, target_ms);
            demons = pick(target_ms, guess, tolerance, most, |d| {
                let Some(horde) = build_load_if_room(preset, d, threads)? else {
                    return Ok(NO_ROOM);
                };
                let step_ms = measure(horde)?;
                measured.push(StepTiming { demons: d, step_ms });
                Ok(step_ms)
            })?;
        }
        loads.push(Load {
            target_ms,
            demons,
            weight_bytes: load_bytes(demons, features),
        });
    }
    Ok(Calibration {
        threads,
        measured,
        intercept_ms: intercept,
        per_demon_us: slope * 1e3,
        loads,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pick_brackets_a_convex_cost_and_lands_within_its_tolerance() {
        // A step whose cost per demon doubles past 100,000 demons (the caches).
        let cost = |d: usize| {
            let d = d as f64;
            0.05 + 6e-5 * d.min(1e5) + 1.2e-4 * (d - 1e5).max(0.0)
        };
        for target in [2.0, 5.0, 10.0, 25.0, 50.0] {
            let mut calls = 0;
            let d = pick(target, target / 6e-5, CLOSE_ENOUGH, usize::MAX, |d| {
                calls += 1;
                Ok(cost(d))
            })
            .unwrap();
            let miss = (cost(d) / target - 1.0).abs();
            assert!(
                miss <= CLOSE_ENOUGH,
                "target {target}: {d} demons, off by {miss}"
            );
            assert!(calls <= ROUNDS);
        }
    }

    #[test]
    fn pick_keeps_the_nearest_count_when_no_count_is_close_enough() {
        // A cost that jumps from 4 to 8 ms at 50,000 demons: 5 ms cannot be hit.
        let cost = |d: usize| if d < 50_000 { 4.0 } else { 8.0 };
        let d = pick(5.0, 40_000.0, CLOSE_ENOUGH, usize::MAX, |d| Ok(cost(d))).unwrap();
        assert_eq!(cost(d), 4.0, "4 ms is nearer 5 than 8 ms is");
    }

    #[test]
    fn timings_in_the_wrong_order_give_a_step_in_proportion_not_a_flat_line() {
        let t = |demons, step_ms| StepTiming { demons, step_ms };
        let (slope, intercept) = line(&t(10_000, 2.0), &t(40_000, 5.0));
        assert!((slope - 1e-4).abs() < 1e-12 && (intercept - 1.0).abs() < 1e-9);
        // A spike on the smaller horde: 40,000 demons measured faster, or
        // hardly slower.
        for smaller in [6.0, 4.9] {
            let (slope, intercept) = line(&t(10_000, smaller), &t(40_000, 5.0));
            assert!((slope - 5.0 / 40_000.0).abs() < 1e-12 && intercept == 0.0);
            assert!(
                ((50.0 - intercept) / slope) < 1e6,
                "a guess no memory holds"
            );
        }
    }

    #[test]
    fn one_spiked_measurement_moves_the_next_count_at_most_fourfold() {
        let mut tried = Vec::new();
        // The first count's step came out 100 times too fast.
        let d = pick(10.0, 100_000.0, CLOSE_ENOUGH, usize::MAX, |d| {
            tried.push(d);
            Ok(if tried.len() == 1 {
                0.1
            } else {
                1e-4 * d as f64
            })
        })
        .unwrap();
        assert!(tried.iter().all(|&d| d <= 400_000), "{tried:?}");
        // The spiked count bounds the bracket from below, so the rounds end
        // short of the tolerance; the nearest of them is kept.
        assert!(
            (1e-4 * d as f64 / 10.0 - 1.0).abs() < 0.3,
            "{d} of {tried:?}"
        );
    }

    #[test]
    fn a_count_with_no_room_counts_as_too_many_and_is_not_measured() {
        // Room for 100,000 demons; the target would take 300,000.
        let mut tried = Vec::new();
        let d = pick(30.0, 2e6, CLOSE_ENOUGH, usize::MAX, |d| {
            tried.push(d);
            Ok(if d > 100_000 {
                NO_ROOM
            } else {
                1e-4 * d as f64
            })
        })
        .unwrap();
        // The nearest the target with room: halving the way down to the
        // last count measured below finds counts near the room's edge.
        assert!((60_000..=100_000).contains(&d), "{d} of {tried:?}");
        assert!(tried.len() <= ROUNDS, "{tried:?}");
        // Each count with no room lowers the most: none is tried twice.
        let mut sorted = tried.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), tried.len(), "{tried:?}");
        // No count fits at all: a clear error, not a count.
        let err = pick(30.0, 1e6, CLOSE_ENOUGH, usize::MAX, |_| Ok(NO_ROOM)).unwrap_err();
        assert!(err.to_string().contains("fits in the memory"), "{err}");
    }

    #[test]
    fn a_first_guess_scales_the_count_measured_nearest_its_target() {
        let t = |demons, step_ms| StepTiming { demons, step_ms };
        let measured = [
            t(10_000, 0.18),
            t(40_000, 0.86),
            t(180_000, 4.6),
            t(330_000, 9.4),
        ];
        let guess = first_guess(&measured, 10.0);
        assert!((guess - 330_000.0 * 10.0 / 9.4).abs() < 1e-6, "{guess}");
        assert!((first_guess(&measured[..2], 5.0) - 40_000.0 * 5.0 / 0.86).abs() < 1e-6);
        assert_eq!(first_guess(&[], 5.0), 1.0);
    }

    #[test]
    fn pick_tries_no_count_beyond_the_most() {
        let mut tried = Vec::new();
        let d = pick(2.0, 1e12, CLOSE_ENOUGH, 300_000, |d| {
            tried.push(d);
            Ok(1e-5 * d as f64)
        })
        .unwrap();
        assert!(tried.iter().all(|&d| d <= 300_000), "{tried:?}");
        assert!((1e-5 * d as f64 / 2.0 - 1.0).abs() <= CLOSE_ENOUGH);
    }
}
