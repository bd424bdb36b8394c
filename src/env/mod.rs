//! Environments: the synchronous (Gymnasium-style) and asynchronous (wall-clock) interfaces, and the tasks.
//!
//! A [`SyncEnv`] waits for the agent: [`reset`](SyncEnv::reset) gives the
//! first observation, [`step`](SyncEnv::step) applies an action and returns
//! the next observation, the reward, and whether the episode terminated or was
//! truncated. It is for discrete-time experiments such as the equivalence of
//! the standard and reactive loop orders ([`SyncEmergencyStop`]).
//!
//! An [`AsyncEnv`] does not wait: its state is a function of the monotonic
//! clock, so it changes while the agent computes. [`observe`](AsyncEnv::observe)
//! returns the state at the instant of the call, timestamped, with the reward
//! accrued since the previous observation; [`act`](AsyncEnv::act) applies an
//! action at the instant it is called and returns that instant. The
//! environment records what happened in an [`EpisodeLog`]: the stimulus onset,
//! every observation handed out and every action arrival, and the end, from
//! which [`EpisodeLog::reaction`] computes the reaction time. The simulated
//! tasks need no thread: each call reads the clock and evaluates the state as
//! a closed-form function of time (`angle = p0 + v (t - t0)`).
//!
//! # Rewards in continuous time
//!
//! Every reward accrues at an instant (a -1 when a stop arrives in Normal, a
//! wall hit) or over an interval (minus one per microsecond in Emergency), and
//! is handed out exactly once, by the first observation after it accrued. With
//! one observation per action (observe, choose, act, ...) the reward of an
//! observation is everything since the previous observation, which contains the
//! consequences of the last action; the cut falls at observations because a
//! standard agent learns before it acts, so its reward must be known when it
//! observes. An agent that observes several times between actions (to poll the
//! control state) sums the rewards it was handed.
//!
//! # A real robot driver
//!
//! A driver for a real arm implements [`AsyncEnv`] with the same [`Clock`]
//! as the agent: `now` reads it; `observe` takes the latest sensor packet (a
//! reader thread or the serial port's buffer may hold it), timestamps it with
//! its arrival on the clock, evaluates the task's reward and control state from
//! it, and records it; `act` writes the command to the bus and returns, and
//! records, the instant the write completed (or the acknowledgement, if the
//! bus has one); `reset` homes the arm and begins an episode. The onset is
//! whatever the driver detects first (the button's edge, a flag in the packet),
//! stamped on the same clock. Nothing in the trait assumes simulation.
//!
//! Each task has its own submodule whose documentation states its dynamics,
//! rewards, sensors and default parameters; the types are re-exported here.
//!
//! This module does not choose actions or learn (see `control`), and it does
//! not schedule an agent's loop: the caller decides when to observe and act.
//!
//! [`Clock`]: crate::clock::Clock

pub mod hallway;
pub mod impact;
pub mod stop;
pub mod sync_stop;

pub use hallway::{
    HALLWAY_SENSORS, HallwayLayout, HallwayParams, HallwayWorld, LEFT, OPENING, UP, WALL,
};
pub use impact::{IMPACT_SENSORS, ImpactParams, ImpactPrevention, Participant, ParticipantParams};
pub use stop::{ARM_SENSORS, EmergencyStop, EmergencyStopParams};
pub use sync_stop::{SyncEmergencyStop, SyncEmergencyStopParams};

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::clock::Time;
use crate::error::{Error, Result};

/// Action index of "stop" in the arm tasks ([`EmergencyStop`], [`SyncEmergencyStop`], [`ImpactPrevention`]).
///
/// It is action 0 so that a greedy learner whose values start equal, and
/// which breaks ties toward the lowest index, tries stopping first in a state
/// it knows nothing about: the safe default on an arm.
pub const STOP: usize = 0;
/// Action index of "move" (keep moving) in the arm tasks.
pub const MOVE: usize = 1;
/// Control state of the arm tasks before the stimulus.
pub const NORMAL: u32 = 0;
/// Control state of the arm tasks from the stimulus on (the emergency, the button press).
pub const EMERGENCY: u32 = 1;

/// The default most observation (and action) records an [`EpisodeLog`] keeps per episode.
///
/// An agent cycling at a microsecond could otherwise fill memory in one
/// episode; past the limit records are counted, not kept, and the onset, the
/// first observation after it and the response are always kept.
pub const DEFAULT_RECORD_LIMIT: usize = 1 << 20;

/// A discrete-time environment that waits for the agent (Gymnasium-style).
pub trait SyncEnv {
    /// Number of actions; actions are `0..actions()`.
    fn actions(&self) -> usize;

    /// Number of sensor readings in an observation.
    fn sensors(&self) -> usize;

    /// Begins an episode and returns its first observation.
    fn reset(&mut self) -> Vec<f64>;

    /// Applies `action` for one step.
    ///
    /// Fails on an action out of range, before the first `reset`, or after
    /// the episode terminated or was truncated.
    fn step(&mut self, action: usize) -> Result<SyncStep>;
}

/// What one synchronous step returns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SyncStep {
    /// The next observation.
    pub observation: Vec<f64>,
    /// The reward for the step.
    pub reward: f64,
    /// The episode reached a terminal state (do not bootstrap from `observation`).
    pub terminated: bool,
    /// The episode was cut short (bootstrap from `observation`).
    pub truncated: bool,
}

/// An environment that keeps moving while the agent computes; it reads its own clock.
///
/// Calls may come in any order (observe, act, observe, observe, act, ...);
/// every call first brings the state up to the instant of the call.
pub trait AsyncEnv: Send {
    /// Number of actions; actions are `0..actions()`.
    fn actions(&self) -> usize;

    /// Number of sensor readings in an observation.
    fn sensors(&self) -> usize;

    /// The current time on the environment's clock, the clock of all its timestamps.
    fn now(&self) -> Time;

    /// Ends the current episode (if it has not ended) and begins a new one now.
    fn reset(&mut self) -> Result<()>;

    /// Writes the current observation into `out`, reusing its sensor buffer.
    ///
    /// Fails before the first `reset`.
    fn observe_into(&mut self, out: &mut Observation) -> Result<()>;

    /// The current observation, in a new buffer.
    fn observe(&mut self) -> Result<Observation> {
        let mut o = Observation::default();
        self.observe_into(&mut o)?;
        Ok(o)
    }

    /// Applies `action` now and returns the instant it arrived.
    ///
    /// An action arriving after the episode ended is recorded and has no
    /// effect. Fails on an action out of range or before the first `reset`.
    fn act(&mut self, action: usize) -> Result<Time>;

    /// The record of the current (or just ended) episode.
    fn log(&self) -> &EpisodeLog;
}

/// A timestamped observation from an [`AsyncEnv`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The instant the state was read.
    pub time: Time,
    /// Sensor readings at `time`.
    pub sensors: Vec<f64>,
    /// Reward accrued since the previous observation (or since the reset).
    pub reward: f64,
    /// The episode has ended in a terminal state (stopped, failed stop, reached the goal).
    pub terminated: bool,
    /// The episode was cut short without reaching a terminal state (none of the simulated tasks does this).
    pub truncated: bool,
    /// A small integer naming the task-relevant discrete situation (for the
    /// arm tasks [`NORMAL`] or [`EMERGENCY`]); a change tells an interruptible
    /// agent that it should act now.
    pub control_state: u32,
}

impl Observation {
    /// Whether the episode is over (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// A stop arrived in time (after the onset, before the deadline).
    Stopped,
    /// The response came too late: the arm reached the end of its range, or
    /// the stop arrived after contact (a broken egg).
    FailedStop,
    /// The goal was reached (the hallway's terminal square).
    Terminal,
    /// The task's time limit ran out.
    TimeLimit,
    /// `reset` was called before the episode ended.
    Abandoned,
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeEnd {
    /// The instant of the end (the stop's arrival, the instant the range ran out).
    pub time: Time,
    /// Why it ended.
    pub reason: EndReason,
}

/// One observation handed out.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservationRecord {
    /// When.
    pub time: Time,
    /// Its control state.
    pub control_state: u32,
    /// The reward it handed out.
    pub reward: f64,
}

/// One action arrival.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionRecord {
    /// When it arrived.
    pub time: Time,
    /// Which action.
    pub action: usize,
}

/// What an [`AsyncEnv`] records about one episode, kept by the environment itself.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Index of the episode since the environment was made (0 for the first).
    pub episode: u64,
    /// When the episode began.
    pub start: Time,
    /// The stimulus onset (Normal to Emergency, the button press, the opening
    /// appearing), filled in once the clock has passed it.
    pub onset: Option<Time>,
    /// The instant by which the response must arrive (end of range, contact), if the task has one.
    pub deadline: Option<Time>,
    /// The action that answers the stimulus ([`STOP`], or the hallway's left).
    pub response_action: usize,
    /// The first observation handed out at or after the onset.
    pub stimulus_observed: Option<Time>,
    /// Arrival of the first response action after an observation showed the stimulus, while the episode was running.
    pub response: Option<Time>,
    /// Observations handed out, in order (at most `record_limit`).
    pub observations: Vec<ObservationRecord>,
    /// Action arrivals, in order, including any after the end (at most `record_limit`).
    pub actions: Vec<ActionRecord>,
    /// Observations handed out, including those past the limit.
    pub observation_count: u64,
    /// Actions that arrived, including those past the limit.
    pub action_count: u64,
    /// Sum of the rewards handed out.
    pub reward: f64,
    /// How the episode ended, once it has.
    pub end: Option<EpisodeEnd>,
    /// The most records kept in `observations` and in `actions`.
    pub record_limit: usize,
}

/// Reaction time of one episode: onset to the response's arrival, split at the first observation of the stimulus.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Reaction {
    /// The stimulus onset.
    pub onset: Time,
    /// The first observation at or after the onset, if it came no later than
    /// the response (an anticipated response, chosen before the stimulus was
    /// seen, has none).
    pub observed: Option<Time>,
    /// Arrival of the response.
    pub response: Time,
}

impl Reaction {
    /// Onset to response, microseconds.
    pub fn total_us(&self) -> f64 {
        self.response.micros_since(self.onset)
    }

    /// Onset to the first observation of the stimulus, microseconds.
    pub fn onset_to_observation_us(&self) -> Option<f64> {
        self.observed.map(|o| o.micros_since(self.onset))
    }

    /// That observation to the response's arrival, microseconds.
    pub fn observation_to_action_us(&self) -> Option<f64> {
        self.observed.map(|o| self.response.micros_since(o))
    }
}

impl EpisodeLog {
    /// The log of an episode beginning at `start`.
    pub(crate) fn begin(
        episode: u64,
        start: Time,
        response_action: usize,
        deadline: Option<Time>,
        record_limit: usize,
    ) -> Self {
        EpisodeLog {
            episode,
            start,
            response_action,
            deadline,
            record_limit,
            ..Default::default()
        }
    }

    /// The reaction time, if a response arrived after an onset.
    pub fn reaction(&self) -> Option<Reaction> {
        let onset = self.onset?;
        let response = self.response?;
        Some(Reaction {
            onset,
            observed: self.stimulus_observed.filter(|&o| o <= response),
            response,
        })
    }

    /// Start to end, once the episode has ended.
    pub fn duration(&self) -> Option<Duration> {
        self.end.map(|e| e.time.saturating_since(self.start))
    }

    /// Whether the episode ended as a failed stop.
    pub fn failed_stop(&self) -> bool {
        matches!(
            self.end,
            Some(EpisodeEnd {
                reason: EndReason::FailedStop,
                ..
            })
        )
    }

    /// Whether the episode has ended.
    pub fn ended(&self) -> bool {
        self.end.is_some()
    }

    /// Notes the onset (the first call wins).
    pub(crate) fn note_onset(&mut self, t: Time) {
        if self.onset.is_none() {
            self.onset = Some(t);
        }
    }

    /// Records an observation handed out (after any onset up to `t` was noted).
    /// Completes `out` (its sensors written) as the observation handed out at
    /// `t`, and records it.
    pub(crate) fn hand_out(
        &mut self,
        out: &mut Observation,
        t: Time,
        reward: f64,
        terminated: bool,
        control_state: u32,
    ) {
        out.time = t;
        out.reward = reward;
        out.terminated = terminated;
        out.truncated = false;
        out.control_state = control_state;
        self.record_observation(t, control_state, reward);
    }

    fn record_observation(&mut self, t: Time, control_state: u32, reward: f64) {
        self.observation_count += 1;
        self.reward += reward;
        if self.observations.len() < self.record_limit {
            self.observations.push(ObservationRecord {
                time: t,
                control_state,
                reward,
            });
        }
        if self.stimulus_observed.is_none() && self.onset.is_some_and(|o| t >= o) {
            self.stimulus_observed = Some(t);
        }
    }

    /// Records an action arrival; `running` says the episode had not ended before it.
    pub(crate) fn record_action(&mut self, t: Time, action: usize, running: bool) {
        self.action_count += 1;
        if self.actions.len() < self.record_limit {
            self.actions.push(ActionRecord { time: t, action });
        }
        // A response answers the stimulus once an observation has shown it;
        // an action sent before that is no response, whenever it lands.
        if running
            && self.response.is_none()
            && action == self.response_action
            && self.stimulus_observed.is_some_and(|o| t >= o)
        {
            self.response = Some(t);
        }
    }

    /// Ends the episode (the first call wins).
    pub(crate) fn finish(&mut self, t: Time, reason: EndReason) {
        if self.end.is_none() {
            self.end = Some(EpisodeEnd { time: t, reason });
        }
    }
}

/// From when an arm task charges the time spent in its stimulus state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardReading {
    /// From the onset: the time actually spent in the stimulus state (the default).
    #[default]
    Onset,
    /// From the first observation that showed the stimulus: the time the
    /// agent knew of it, leaving out the onset-to-observation time.
    Observation,
}

impl RewardReading {
    /// `onset` or `observation`.
    pub fn name(self) -> &'static str {
        match self {
            RewardReading::Onset => "onset",
            RewardReading::Observation => "observation",
        }
    }
}

/// The arm tasks' reward bookkeeping: -1 for each stop in Normal, and one
/// per microsecond in the stimulus state (from the onset or from its first
/// observation, by the [`RewardReading`]), each reward handed out once, by
/// the first observation after it accrued.
#[derive(Clone, Debug)]
pub(crate) struct StimulusCost {
    /// From when time costs.
    reading: RewardReading,
    /// The last instant rewards were handed out.
    handed_out: Time,
    /// Impulse rewards (the -1 of stops in Normal) not yet handed out.
    pending: f64,
    /// The first observation that showed the stimulus: time costs from here.
    seen: Option<Time>,
}

impl StimulusCost {
    /// The bookkeeping of an episode that begins at `now`.
    pub(crate) fn begin(now: Time, reading: RewardReading) -> Self {
        StimulusCost {
            reading,
            handed_out: now,
            pending: 0.0,
            seen: None,
        }
    }

    /// Whether an observation has shown the stimulus: until then the agent is in Normal.
    pub(crate) fn seen(&self) -> bool {
        self.seen.is_some()
    }

    /// A stop arrived in Normal.
    pub(crate) fn stop_in_normal(&mut self) {
        self.pending -= 1.0;
    }

    /// The reward an observation at `now` hands out, for a stimulus at
    /// `onset` and an episode that ended at `end`, if it has: minus the
    /// microseconds over [from, end) within (handed_out, now], where `from`
    /// is the onset or the first observation of it, in integer nanoseconds
    /// so that the parts add up exactly, plus the pending stops.
    pub(crate) fn hand_out(&mut self, now: Time, onset: Time, end: Option<Time>) -> f64 {
        if now >= onset && end.is_none_or(|e| now <= e) && self.seen.is_none() {
            self.seen = Some(now);
        }
        let until = end.map_or(now, |e| e.min(now));
        let from = match self.reading {
            RewardReading::Onset => Some(onset).filter(|&o| now >= o),
            RewardReading::Observation => self.seen,
        };
        let cost_ns = from.map_or(0, |seen| {
            until
                .as_nanos()
                .saturating_sub(self.handed_out.max(seen).as_nanos())
        });
        let reward = self.pending - cost_ns as f64 / 1e3;
        self.handed_out = now;
        self.pending = 0.0;
        reward
    }
}

/// Checks an action index.
pub(crate) fn check_action(action: usize, actions: usize) -> Result<()> {
    if action < actions {
        Ok(())
    } else {
        Err(Error::invalid(
            "action",
            format!("{action} is not one of the task's {actions} actions"),
        ))
    }
}

/// Checks that `value` is finite.
pub(crate) fn check_finite(what: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(what, format!("{value} is not finite")))
    }
}

/// Checks `lo <= hi`, both finite and non-negative.
pub(crate) fn check_window(what: &str, lo: f64, hi: f64) -> Result<()> {
    if lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi {
        Ok(())
    } else {
        Err(Error::invalid(
            what,
            format!("[{lo}, {hi}] is not a window 0 <= lo <= hi of finite seconds"),
        ))
    }
}

/// The error for a call before the first reset.
pub(crate) const NOT_STARTED: &str = "the environment has no episode yet: call reset first";

/// Draws a standard normal variate (Box-Muller).
pub(crate) fn standard_normal(rng: &mut impl rand::RngExt) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
