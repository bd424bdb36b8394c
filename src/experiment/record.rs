//! One episode as a row of figures, and the statistics of many.
//!
//! A row keeps the times of the episode's events (since its start), so its
//! reward can be read both ways ([`RewardReading`]) and its reaction
//! censored: an episode whose response never came (a failed stop, an
//! overshot opening) has a reaction of at least the time from the onset to
//! the episode's end, and it is counted so in medians and percentiles (a
//! lower bound), never left out; the summaries say how many were censored.

use serde::{Deserialize, Serialize};

use super::unit::Experiment;
use crate::agent::EpisodeRecord;
use crate::env::{EndReason, RewardReading};
use crate::schedule::Schedule;
use crate::stats::{median, quantile};

/// One episode, a row of the CSVs and of a unit's file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// The experiment.
    pub experiment: Experiment,
    /// The load's target step, ms (none outside a reproduction).
    pub target_ms: Option<f64>,
    /// Demons of the horde in this episode.
    pub demons: usize,
    /// The trial (Experiment 2: the participant).
    pub trial: usize,
    /// The schedule, or `hard_wired`.
    pub condition: String,
    /// The episode's index in its trial (Experiment 2: in its condition).
    pub episode: usize,
    /// Whether it is scored (not a learning episode).
    pub scored: bool,
    /// The stimulus onset, ms since the episode's start.
    pub onset_ms: Option<f64>,
    /// Its first observation, ms since the start.
    pub observed_ms: Option<f64>,
    /// The response's arrival, ms since the start.
    pub response_ms: Option<f64>,
    /// The deadline (end of range, contact), ms since the start.
    pub deadline_ms: Option<f64>,
    /// The end, ms since the start.
    pub end_ms: Option<f64>,
    /// How it ended.
    pub end: Option<EndReason>,
    /// Sum of the rewards the agent received.
    pub reward: f64,
    /// The same, the stimulus state's time charged from its onset.
    pub reward_onset: f64,
    /// The same, charged from its first observation.
    pub reward_observation: f64,
    /// Onset to response, ms; if censored, onset to the end (a lower bound).
    pub reaction_ms: Option<f64>,
    /// No response came: `reaction_ms` is a lower bound.
    pub censored: bool,
    /// It ended as a failed stop.
    pub failed_stop: bool,
    /// Median learning step, ms (none if it took none).
    pub step_ms: Option<f64>,
    /// Transitions the horde learned.
    pub horde_steps: u64,
    /// Transitions the concurrent horde skipped.
    pub horde_skipped: u64,
    /// Median lag of the concurrent horde behind acting, ms.
    pub horde_lag_ms: Option<f64>,
}

/// Where an episode stands in a run.
#[derive(Clone, Debug)]
pub struct Place<'a> {
    /// The experiment.
    pub experiment: Experiment,
    /// The load's target step, ms (none outside a reproduction).
    pub target_ms: Option<f64>,
    /// The trial or participant.
    pub trial: usize,
    /// The schedule or `hard_wired`.
    pub condition: &'a str,
    /// The episode's index.
    pub episode: usize,
    /// Whether it is scored.
    pub scored: bool,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl EpisodeRow {
    /// The row of episode `e` at `place`; `reading` is the reward reading
    /// its task charged by (None: a task with no stimulus cost, whose reward
    /// reads one way).
    pub fn new(place: &Place<'_>, e: &EpisodeRecord, reading: Option<RewardReading>) -> Self {
        let log = &e.log;
        let ms = |t: crate::clock::Time| t.micros_since(log.start) / 1e3;
        let end = log.end.map(|x| x.time);
        let reaction = e.reaction.map(|r| r.total_us() / 1e3);
        let censored_at = match (reaction, log.onset, end) {
            (None, Some(onset), Some(end)) if end >= onset => Some(end.micros_since(onset) / 1e3),
            _ => None,
        };
        // The stimulus state's time before its first observation (all of it
        // if it was never observed before the end), in microseconds: what the
        // onset reading charges and the observation reading does not.
        let unseen_us = match (log.onset, end) {
            (Some(onset), Some(end)) if end >= onset => {
                let seen = log.stimulus_observed.map_or(end, |s| s.min(end));
                seen.micros_since(onset).max(0.0)
            }
            _ => 0.0,
        };
        let (reward_onset, reward_observation) = match reading {
            Some(RewardReading::Onset) => (e.reward, e.reward + unseen_us),
            Some(RewardReading::Observation) => (e.reward - unseen_us, e.reward),
            None => (e.reward, e.reward),
        };
        EpisodeRow {
            experiment: place.experiment,
            target_ms: place.target_ms,
            demons: e.demons,
            trial: place.trial,
            condition: place.condition.to_string(),
            episode: place.episode,
            scored: place.scored,
            onset_ms: log.onset.map(ms),
            observed_ms: log.stimulus_observed.map(ms),
            response_ms: log.response.map(ms),
            deadline_ms: log.deadline.map(ms),
            end_ms: end.map(ms),
            end: log.end.map(|x| x.reason),
            reward: e.reward,
            reward_onset,
            reward_observation,
            reaction_ms: reaction.or(censored_at),
            censored: reaction.is_none() && censored_at.is_some(),
            failed_stop: e.failed_stop,
            step_ms: finite(e.learning_step_us_median() / 1e3),
            horde_steps: e.horde_steps,
            horde_skipped: e.lag.skipped,
            horde_lag_ms: (e.schedule == Schedule::Concurrent)
                .then(|| e.lag.lag_us_median / 1e3)
                .and_then(finite),
        }
    }

    /// Onset to the first observation, ms (if both happened, the observation no later than the response).
    pub fn onset_to_observe_ms(&self) -> Option<f64> {
        let (o, s) = (self.onset_ms?, self.observed_ms?);
        (self.response_ms.is_none_or(|r| s <= r)).then_some(s - o)
    }

    /// That observation to the response, ms.
    pub fn observe_to_act_ms(&self) -> Option<f64> {
        let (s, r) = (self.observed_ms?, self.response_ms?);
        (s <= r).then_some(r - s)
    }

    /// The reward under `reading`.
    pub fn reward_by(&self, reading: RewardReading) -> f64 {
        match reading {
            RewardReading::Onset => self.reward_onset,
            RewardReading::Observation => self.reward_observation,
        }
    }
}

/// The rows of a trial's (or a condition's) episodes at `place`, its last `scored_last` scored.
pub(crate) fn rows(
    place: Place<'_>,
    episodes: &[EpisodeRecord],
    scored_last: usize,
    reading: Option<RewardReading>,
) -> Vec<EpisodeRow> {
    let first_scored = episodes.len().saturating_sub(scored_last);
    episodes
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let place = Place {
                episode: k,
                scored: k >= first_scored,
                ..place.clone()
            };
            EpisodeRow::new(&place, e, reading)
        })
        .collect()
}

/// One schedule's (or condition's) figures, over its scored episodes.
#[derive(Clone, Debug, Serialize)]
pub struct ScheduleSummary {
    /// The loop order (or `hard_wired` for the control condition).
    pub schedule: String,
    /// Demons in the load.
    pub demons: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes scored.
    pub scored: usize,
    /// Median learning step, ms (over every episode).
    pub step_ms: f64,
    /// Median reaction, ms, censored reactions counted at their lower bound.
    pub reaction_median_ms: f64,
    /// 90th percentile of the same.
    pub reaction_p90_ms: f64,
    /// Scored episodes whose reaction is censored (no response came).
    pub censored: usize,
    /// Median onset to the first observation of the stimulus, ms.
    pub onset_to_observe_ms: f64,
    /// Median of that observation to the response, ms.
    pub observe_to_act_ms: f64,
    /// Mean over trials of the summed reward of each trial's scored episodes.
    pub scored_reward_mean: f64,
    /// The same under the onset reading.
    pub scored_reward_mean_onset: f64,
    /// The same under the observation reading.
    pub scored_reward_mean_observation: f64,
    /// Scored episodes ended by a failed stop.
    pub failed_stops: usize,
    /// Transitions the horde learned (concurrent: of those handed over).
    pub horde_learned: u64,
    /// Transitions the concurrent horde skipped.
    pub horde_skipped: u64,
    /// Median ms the concurrent horde lagged behind acting.
    pub horde_lag_ms: f64,
}

/// Summarises the rows of one schedule at one load.
pub fn summarise(name: &str, demons: usize, rows: &[&EpisodeRow]) -> ScheduleSummary {
    let scored = || rows.iter().filter(|r| r.scored);
    let reactions = || scored().filter_map(|r| r.reaction_ms);
    let mean_over_trials = |reward: &dyn Fn(&EpisodeRow) -> f64| {
        let mut sums = std::collections::BTreeMap::<usize, f64>::new();
        for r in scored() {
            *sums.entry(r.trial).or_default() += reward(r);
        }
        sums.values().sum::<f64>() / sums.len().max(1) as f64
    };
    ScheduleSummary {
        schedule: name.to_string(),
        demons,
        episodes: rows.len(),
        scored: scored().count(),
        step_ms: median(rows.iter().filter_map(|r| r.step_ms)),
        reaction_median_ms: median(reactions()),
        reaction_p90_ms: quantile(reactions(), 0.9),
        censored: scored().filter(|r| r.censored).count(),
        onset_to_observe_ms: median(scored().filter_map(|r| r.onset_to_observe_ms())),
        observe_to_act_ms: median(scored().filter_map(|r| r.observe_to_act_ms())),
        scored_reward_mean: mean_over_trials(&|r| r.reward),
        scored_reward_mean_onset: mean_over_trials(&|r| r.reward_onset),
        scored_reward_mean_observation: mean_over_trials(&|r| r.reward_observation),
        failed_stops: scored().filter(|r| r.failed_stop).count(),
        horde_learned: rows.iter().map(|r| r.horde_steps).sum(),
        horde_skipped: rows.iter().map(|r| r.horde_skipped).sum(),
        horde_lag_ms: median(rows.iter().filter_map(|r| r.horde_lag_ms)),
    }
}
