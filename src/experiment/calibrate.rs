//! `horde calibrate`: this machine's learning-step time against demon count,
//! and the demon counts that give target step durations.
//!
//! A step's cost grows with the number of demons, nearly linearly, but the
//! slope rises once the weights leave the caches. Two small measurements fix
//! a first line; each target's count read off it is then built, measured and
//! rescaled once by target / measured. The memory each count needs is stated.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use super::{build_load, load_bytes};
use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::horde::Horde;
use crate::preset::Preset;
use crate::stats::median;

/// One measured point of the line.
#[derive(Clone, Debug, Serialize)]
pub struct StepTiming {
    /// Demons.
    pub demons: usize,
    /// Median step, milliseconds.
    pub step_ms: f64,
}

/// A demon count picked for a target step duration.
#[derive(Clone, Debug, Serialize)]
pub struct Load {
    /// The target, milliseconds (0: no demons).
    pub target_ms: f64,
    /// Demons that should take that long.
    pub demons: usize,
    /// Bytes of weights they need.
    pub weight_bytes: u64,
}

/// What a calibration found.
#[derive(Clone, Debug, Serialize)]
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

/// Median step time of a horde over some observations, milliseconds.
pub fn time_steps(horde: &mut Horde, steps: usize) -> Result<f64> {
    let sensors = horde.feature_map().sensors();
    let obs = observations(sensors, steps + 4);
    horde.start(&obs[0])?;
    for o in &obs[1..4] {
        horde.step(o, false)?;
    }
    let mut times = Vec::with_capacity(steps);
    for o in &obs[4..] {
        let t = Instant::now();
        horde.step(o, false)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(times))
}

/// Measures the step at two demon counts and picks counts for `targets_ms`.
pub fn calibrate(preset: &Preset, targets_ms: &[f64], threads: usize) -> Result<Calibration> {
    if let Some(t) = targets_ms.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
        return Err(Error::invalid(
            "targets",
            format!("{t} ms is not a duration"),
        ));
    }
    let mut measured = Vec::new();
    for demons in [10_000, 40_000] {
        let mut horde = build_load(preset, demons, threads)?;
        measured.push(StepTiming {
            demons,
            step_ms: time_steps(&mut horde, 15)?,
        });
    }
    let (a, b) = (&measured[0], &measured[1]);
    let slope = ((b.step_ms - a.step_ms) / (b.demons - a.demons) as f64).max(1e-9);
    let intercept = (a.step_ms - slope * a.demons as f64).max(0.0);
    let features = preset.tile_coder().len();
    let mut loads = Vec::with_capacity(targets_ms.len());
    for &target_ms in targets_ms {
        let mut demons = 0;
        if target_ms > 0.0 {
            let guess = ((target_ms - intercept) / slope).max(1.0).round() as usize;
            let mut horde = build_load(preset, guess, threads)?;
            let step = time_steps(&mut horde, 9)?;
            measured.push(StepTiming {
                demons: guess,
                step_ms: step,
            });
            demons = ((guess as f64 * target_ms / step.max(1e-6)).round() as usize).max(1);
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
