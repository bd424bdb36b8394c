//! The paper's experiments on the simulated robot tasks: the agent in each
//! schedule, loaded by a horde of real demons, episode after episode, and
//! the figures a run is summarised by.
//!
//! A load is a number of demons of a preset (by default `demons/arm.toml`,
//! built in): [`build_load`] states the memory it needs and refuses one that
//! would not fit. This module runs and summarises; the command line prints.

mod calibrate;
pub mod figures;
mod impact;
mod protocol;
mod record;
mod report;
mod reproduce;
mod stop;
mod trial;
mod unit;

pub use calibrate::{
    CLOSE_ENOUGH, Calibration, Load, StepTiming, calibrate, calibrate_by, time_steps,
};
pub(crate) use calibrate::{NO_ROOM, pick};
pub use impact::{ImpactOptions, ImpactRun, run_impact};
pub use protocol::Protocol;
pub use record::{EpisodeRow, Place, ScheduleSummary, summarise};
pub use report::{
    CalibrationPoint, HallwayResult, LoadResult, PaperDirection, ProtocolSummary, Summary,
};
pub use reproduce::{Outcome, Progress, Quiet, ReproduceOptions, merge, reproduce};
pub use stop::{StopOptions, StopRun, run_stop};
pub use unit::{Experiment, Manifest, Recheck, RunDir, Shard, Unit, UnitId, trial_seed, units};

use crate::error::{Error, Result};
use crate::horde::Horde;
use crate::preset::Preset;

/// The built-in arm preset (`demons/arm.toml`), the experiments' load.
pub fn arm_preset() -> Preset {
    Preset::built_in("arm").expect("arm is a built-in preset")
}

/// Bytes of weights a load of `demons` demons over `features` features needs.
pub fn load_bytes(demons: usize, features: usize) -> u64 {
    demons as u64 * features as u64 * 4
}

/// The most demons over `features` features whose weights fit in memory
/// ([`crate::system::weights_fit`]); unbounded where the memory is unknown.
pub fn most_demons(features: usize) -> usize {
    crate::system::weights_budget().map_or(usize::MAX, |budget| {
        usize::try_from(budget / load_bytes(1, features).max(1)).unwrap_or(usize::MAX)
    })
}

/// Whether the weights of `demons` demons of `preset` fit in the memory
/// available now; if not, why ([`crate::system::weights_fit`]).
fn room_for(preset: &Preset, demons: usize) -> std::result::Result<(), String> {
    use crate::features::FeatureMap;
    let features = preset.tile_coder().len();
    crate::system::weights_fit(Some(load_bytes(demons, features)))
}

/// A horde of `demons` demons of `preset` on `threads` threads, after
/// checking it fits in memory, its weights made resident.
pub fn build_load(preset: &Preset, demons: usize, threads: usize) -> Result<Horde> {
    room_for(preset, demons).map_err(|why| {
        Error::invalid(
            "load",
            format!("{demons} demons of '{}' need {why}", preset.name),
        )
    })?;
    built_load(preset, demons, threads)
}

/// [`build_load`], or None where the weights do not fit in the memory
/// available now.
pub fn build_load_if_room(preset: &Preset, demons: usize, threads: usize) -> Result<Option<Horde>> {
    if room_for(preset, demons).is_err() {
        return Ok(None);
    }
    built_load(preset, demons, threads).map(Some)
}

fn built_load(preset: &Preset, demons: usize, threads: usize) -> Result<Horde> {
    let mut b = Horde::builder(preset.tile_coder()).threads(threads.max(1));
    for spec in preset.demons(demons) {
        b.add(spec)?;
    }
    let mut horde = b.build()?;
    horde.make_resident();
    Ok(horde)
}

/// An environment whose observations are padded with zeros to `sensors` readings
/// (so that the arm preset's load can learn from a task with fewer sensors).
pub(crate) struct Padded<E> {
    inner: E,
    sensors: usize,
}

impl<E> Padded<E> {
    pub(crate) fn new(inner: E, sensors: usize) -> Self {
        Padded { inner, sensors }
    }
}

impl<E: crate::env::AsyncEnv> crate::env::AsyncEnv for Padded<E> {
    fn actions(&self) -> usize {
        self.inner.actions()
    }
    fn sensors(&self) -> usize {
        self.sensors.max(self.inner.sensors())
    }
    fn now(&self) -> crate::clock::Time {
        self.inner.now()
    }
    fn reset(&mut self) -> Result<()> {
        self.inner.reset()
    }
    fn observe_into(&mut self, out: &mut crate::env::Observation) -> Result<()> {
        self.inner.observe_into(out)?;
        out.sensors.resize(self.sensors.max(out.sensors.len()), 0.0);
        Ok(())
    }
    fn act(&mut self, action: usize) -> Result<crate::clock::Time> {
        self.inner.act(action)
    }
    fn log(&self) -> &crate::env::EpisodeLog {
        self.inner.log()
    }
}
