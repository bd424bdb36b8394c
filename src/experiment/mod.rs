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
mod reproduce;
mod stop;

pub use calibrate::{Calibration, Load, StepTiming, calibrate, time_steps};
pub use impact::{ImpactOptions, ImpactRun, run_impact};
pub use reproduce::{
    LoadResult, PaperDirection, Progress, Quiet, ReproduceOptions, Summary, reproduce,
};
pub use stop::{StopOptions, StopRun, run_stop};

use serde::Serialize;

use crate::agent::EpisodeRecord;
use crate::error::{Error, Result};
use crate::horde::Horde;
use crate::preset::Preset;
use crate::schedule::Schedule;
use crate::stats::{median, quantile};

/// The built-in arm preset (`demons/arm.toml`), the experiments' load.
pub fn arm_preset() -> Preset {
    Preset::built_in("arm").expect("arm is a built-in preset")
}

/// Bytes of weights a load of `demons` demons over `features` features needs.
pub fn load_bytes(demons: usize, features: usize) -> u64 {
    demons as u64 * features as u64 * 4
}

/// A horde of `demons` demons of `preset` on `threads` threads, after checking it fits in memory.
pub fn build_load(preset: &Preset, demons: usize, threads: usize) -> Result<Horde> {
    use crate::features::FeatureMap;
    let coder = preset.tile_coder();
    crate::system::weights_fit(Some(load_bytes(demons, coder.len()))).map_err(|why| {
        Error::invalid(
            "load",
            format!("{demons} demons of '{}' need {why}", preset.name),
        )
    })?;
    let mut b = Horde::builder(coder).threads(threads.max(1));
    for spec in preset.demons(demons) {
        b.add(spec)?;
    }
    b.build()
}

/// One schedule's figures over a run, as `horde stop --json` prints them.
#[derive(Clone, Debug, Serialize)]
pub struct ScheduleSummary {
    /// The loop order (or `hard_wired` for the control condition).
    pub schedule: String,
    /// Demons in the load.
    pub demons: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Median learning-step duration.
    pub learning_step_us_median: f64,
    /// Median onset to stopping action's arrival.
    pub reaction_us_median: f64,
    /// 90th percentile of the same.
    pub reaction_us_p90: f64,
    /// Median onset to the first observation of the stimulus.
    pub onset_to_observe_us_median: f64,
    /// Median of that observation to the stopping action's arrival.
    pub observe_to_act_us_median: f64,
    /// Mean over trials of the summed reward of each trial's last 10 episodes.
    pub last10_reward_mean: f64,
    /// Episodes ended by a failed stop.
    pub failed_stops: usize,
    /// Transitions the horde learned (concurrent: of those handed over).
    pub horde_learned: u64,
    /// Transitions the concurrent horde skipped.
    pub horde_skipped: u64,
    /// Median microseconds the concurrent horde lagged behind acting.
    pub horde_lag_us_median: f64,
}

/// Summarises `trials` (each a list of episodes) of one schedule.
pub fn summarise(name: &str, demons: usize, trials: &[Vec<EpisodeRecord>]) -> ScheduleSummary {
    let all = || trials.iter().flatten();
    let reactions = || all().filter_map(|e| e.reaction);
    let last10: Vec<f64> = trials
        .iter()
        .map(|t| t.iter().rev().take(10).map(|e| e.reward).sum())
        .collect();
    ScheduleSummary {
        schedule: name.to_string(),
        demons,
        episodes: all().count(),
        learning_step_us_median: median(all().map(EpisodeRecord::learning_step_us_median)),
        reaction_us_median: median(reactions().map(|r| r.total_us())),
        reaction_us_p90: quantile(reactions().map(|r| r.total_us()), 0.9),
        onset_to_observe_us_median: median(reactions().filter_map(|r| r.onset_to_observation_us())),
        observe_to_act_us_median: median(reactions().filter_map(|r| r.observation_to_action_us())),
        last10_reward_mean: last10.iter().sum::<f64>() / last10.len().max(1) as f64,
        failed_stops: all().filter(|e| e.failed_stop).count(),
        horde_learned: all().map(|e| e.horde_steps).sum(),
        horde_skipped: all().map(|e| e.lag.skipped).sum(),
        horde_lag_us_median: median(
            all()
                .filter(|e| e.schedule == Schedule::Concurrent)
                .map(|e| e.lag.lag_us_median),
        ),
    }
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
