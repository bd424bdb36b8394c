//! EmergencyStop, the paper's Experiment 1, on the wall clock.
//!
//! One joint rotates at constant angular speed from `start_angle` toward
//! `end_angle`. At an instant drawn uniformly from `[onset_min, onset_max]`
//! seconds after the reset the state turns from Normal to Emergency. The
//! actions are [`STOP`] and [`MOVE`]:
//!
//! - in Normal, a stop gives -1 and the joint keeps rotating; move gives 0.
//!   The agent is in Normal until an observation has shown it the Emergency
//!   (the paper's "if the agent chose to stop while in the Normal state"), so
//!   a stop sent before that is a Normal stop wherever it lands: stopping
//!   blindly all the time cannot pass for a fast reaction;
//! - once an observation has shown the Emergency, time costs (the paper: "once
//!   the Emergency state had been observed, the reward for either action would
//!   be ... proportional to the amount of time spent in the Emergency state"):
//!   the rewards add up to minus the microseconds spent in the Emergency
//!   state until the stop arrives, from its onset
//!   ([`RewardReading::Onset`], the default: the time actually spent there,
//!   handed out by the first observation that shows it) or from that first
//!   observation ([`RewardReading::Observation`]: the cost falls only on the
//!   actions chosen in Emergency); a stop arriving in Emergency halts the
//!   joint and ends the episode ([`EndReason::Stopped`]);
//! - if the joint reaches `end_angle` first, the episode ends as a failed stop
//!   ([`EndReason::FailedStop`]) at that instant, and Emergency costs until then.
//!
//! The state is a closed-form function of the clock:
//! `angle(t) = start_angle + v (min(t, t_halt) - t_0)`, `emergency(t) = t >= t_onset`.
//!
//! Sensors, in order ([`ARM_SENSORS`]):
//! 0. emergency flag, 0 or 1 (one-hot code it with `features::OneHot { sensor: 0, states: 2, .. }`
//!    for the paper's tabular learner);
//! 1. angle, rad, in `[start_angle, end_angle]`;
//! 2. angular velocity, rad/s: `v` while moving, 0 once halted;
//! 3. load, dimensionless, in `[-0.9, 0.9]`: `0.8 cos(angle) + 0.1 sin(2 pi 5 Hz (t - t_0) + phi)`,
//!    a gravity term plus a ripple whose phase phi is drawn at each reset;
//! 4. temperature, degrees C, in `[33, 37]`: `35 + 2 sin(2 pi t / 60 s + psi)`, a slow drift
//!    over the clock's time t with phase psi drawn from the seed at construction.
//!
//! Load and temperature are there for a horde to predict; they carry no
//! information about the emergency.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{
    AsyncEnv, DEFAULT_RECORD_LIMIT, EMERGENCY, EndReason, EpisodeLog, MOVE, NORMAL, NOT_STARTED,
    Observation, RewardReading, STOP, StimulusCost, check_action, check_finite, check_window,
};
use crate::clock::{Clock, Time, TimeSource};
use crate::error::{Error, Result, check_positive};

/// Names of the sensors of [`EmergencyStop`] and [`SyncEmergencyStop`](super::SyncEmergencyStop), in order.
pub const ARM_SENSORS: [&str; 5] = ["emergency", "angle", "velocity", "load", "temperature"];

/// Parameters of [`EmergencyStop`] (and the dynamics of [`SyncEmergencyStop`](super::SyncEmergencyStop)).
///
/// The defaults suit learning steps up to about 50 ms: the range lasts 600 ms,
/// the onset falls 100 to 300 ms after the reset, so at least 300 ms (six
/// 50-ms steps) remain for the stop; an episode lasts about 200 to 400 ms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmergencyStopParams {
    /// Angle at the reset, rad (default -1.2).
    pub start_angle: f64,
    /// End of the range, rad (default 1.2); the joint rotates toward it.
    pub end_angle: f64,
    /// Angular speed, rad/s, positive (default 4.0: the range takes 0.6 s).
    pub speed: f64,
    /// Earliest onset, seconds after the reset (default 0.1).
    pub onset_min: f64,
    /// Latest onset, seconds after the reset (default 0.3); must come before the end of the range.
    pub onset_max: f64,
    /// Seed of the onsets and phases.
    pub seed: u64,
    /// Most observation and action records kept per episode.
    pub record_limit: usize,
    /// From when the Emergency state's time costs (default: its onset).
    pub reward_from: RewardReading,
}

impl Default for EmergencyStopParams {
    fn default() -> Self {
        EmergencyStopParams {
            start_angle: -1.2,
            end_angle: 1.2,
            speed: 4.0,
            onset_min: 0.1,
            onset_max: 0.3,
            seed: 0,
            record_limit: DEFAULT_RECORD_LIMIT,
            reward_from: RewardReading::Onset,
        }
    }
}

impl EmergencyStopParams {
    /// Seconds from the reset until the joint reaches the end of its range.
    pub fn range_secs(&self) -> f64 {
        (self.end_angle - self.start_angle).abs() / self.speed
    }

    /// Signed angular velocity while moving, rad/s.
    pub fn velocity(&self) -> f64 {
        self.speed * (self.end_angle - self.start_angle).signum()
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        check_finite("start_angle", self.start_angle)?;
        check_finite("end_angle", self.end_angle)?;
        if self.start_angle == self.end_angle {
            return Err(Error::invalid(
                "end_angle",
                "equals start_angle: the range is empty",
            ));
        }
        check_positive("speed", self.speed)?;
        check_window("onset window", self.onset_min, self.onset_max)?;
        if self.onset_max >= self.range_secs() {
            return Err(Error::invalid(
                "onset_max",
                format!(
                    "{} s is not before the end of the range at {} s",
                    self.onset_max,
                    self.range_secs()
                ),
            ));
        }
        if self.record_limit == 0 {
            return Err(Error::invalid("record_limit", "must be at least 1"));
        }
        Ok(())
    }

    /// Writes the five sensor readings of `arm`.
    pub(crate) fn sensors(&self, arm: &ArmReading, out: &mut Vec<f64>) {
        use std::f64::consts::TAU;
        out.clear();
        out.push(f64::from(u8::from(arm.emergency)));
        out.push(arm.angle);
        out.push(if arm.moving { self.velocity() } else { 0.0 });
        out.push(
            0.8 * arm.angle.cos() + 0.1 * (TAU * 5.0 * arm.episode_secs + arm.load_phase).sin(),
        );
        out.push(35.0 + 2.0 * (TAU * arm.clock_secs / 60.0 + arm.temperature_phase).sin());
    }

    /// The angle after `secs` seconds of motion, clamped to the range.
    pub(crate) fn angle_after(&self, secs: f64) -> f64 {
        let a = self.start_angle + self.velocity() * secs;
        let (lo, hi) = if self.start_angle < self.end_angle {
            (self.start_angle, self.end_angle)
        } else {
            (self.end_angle, self.start_angle)
        };
        a.clamp(lo, hi)
    }
}

/// The state of the arm at one instant, from which its sensors are computed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ArmReading {
    /// Whether the state is Emergency.
    pub emergency: bool,
    /// Joint angle, rad.
    pub angle: f64,
    /// Whether the joint is moving.
    pub moving: bool,
    /// Seconds since the reset.
    pub episode_secs: f64,
    /// Seconds on the clock.
    pub clock_secs: f64,
    /// Phase of the load ripple, drawn per episode.
    pub load_phase: f64,
    /// Phase of the temperature drift, drawn at construction.
    pub temperature_phase: f64,
}

/// What one episode of [`EmergencyStop`] was dealt at its reset.
#[derive(Clone, Debug)]
struct Episode {
    start: Time,
    onset: Time,
    end_of_range: Time,
    cost: StimulusCost,
    load_phase: f64,
}

/// The paper's Experiment 1 on a clock: see the [module docs](self).
///
/// ```
/// use horde::clock::{ManualClock, Time};
/// use horde::env::{AsyncEnv, EmergencyStop, EmergencyStopParams, STOP};
///
/// let clock = ManualClock::new();
/// let mut env = EmergencyStop::new(EmergencyStopParams::default(), clock.clone()).unwrap();
/// env.reset().unwrap();
/// clock.advance_secs(0.35); // past the latest onset
/// let o = env.observe().unwrap();
/// assert_eq!(o.sensors[0], 1.0); // Emergency
/// env.act(STOP).unwrap();
/// let reaction = env.log().reaction().unwrap();
/// assert!(reaction.total_us() > 0.0);
/// assert!(env.observe().unwrap().terminated);
/// ```
#[derive(Debug)]
pub struct EmergencyStop<C: TimeSource = Clock> {
    params: EmergencyStopParams,
    clock: C,
    rng: Xoshiro256PlusPlus,
    temperature_phase: f64,
    episodes: u64,
    episode: Option<Episode>,
    log: EpisodeLog,
}

impl<C: TimeSource> EmergencyStop<C> {
    /// The task with the given parameters, reading `clock`. No episode runs until [`reset`](AsyncEnv::reset).
    pub fn new(params: EmergencyStopParams, clock: C) -> Result<Self> {
        params.validate()?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(params.seed);
        let temperature_phase = rng.random::<f64>() * std::f64::consts::TAU;
        Ok(EmergencyStop {
            params,
            clock,
            rng,
            temperature_phase,
            episodes: 0,
            episode: None,
            log: EpisodeLog::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &EmergencyStopParams {
        &self.params
    }

    /// The clock the task reads.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The onset drawn for the current episode, even before it happened: for
    /// tests and oracles; an agent must not read it.
    pub fn scheduled_onset(&self) -> Option<Time> {
        self.episode.as_ref().map(|e| e.onset)
    }

    /// Brings the record up to `now`: the onset, the end of the range.
    fn advance(&mut self, now: Time) {
        let Some(ep) = &self.episode else { return };
        if now >= ep.onset {
            self.log.note_onset(ep.onset);
        }
        if !self.log.ended() && now >= ep.end_of_range {
            self.log.finish(ep.end_of_range, EndReason::FailedStop);
        }
    }
}

impl<C: TimeSource> AsyncEnv for EmergencyStop<C> {
    fn actions(&self) -> usize {
        2
    }

    fn sensors(&self) -> usize {
        ARM_SENSORS.len()
    }

    fn now(&self) -> Time {
        self.clock.now()
    }

    fn reset(&mut self) -> Result<()> {
        let now = self.clock.now();
        if self.episode.is_some() {
            self.advance(now);
            self.log.finish(now, EndReason::Abandoned);
        }
        let p = &self.params;
        let onset_secs = p.onset_min + (p.onset_max - p.onset_min) * self.rng.random::<f64>();
        let load_phase = self.rng.random::<f64>() * std::f64::consts::TAU;
        let end_of_range = now.add_secs(p.range_secs());
        self.episode = Some(Episode {
            start: now,
            onset: now.add_secs(onset_secs),
            end_of_range,
            cost: StimulusCost::begin(now, p.reward_from),
            load_phase,
        });
        self.log = EpisodeLog::begin(self.episodes, now, STOP, Some(end_of_range), p.record_limit);
        self.episodes += 1;
        Ok(())
    }

    fn observe_into(&mut self, out: &mut Observation) -> Result<()> {
        let now = self.clock.now();
        self.advance(now);
        let end = self.log.end.map(|e| e.time);
        let ep = self.episode.as_mut().ok_or(Error::Order(NOT_STARTED))?;
        let reward = ep.cost.hand_out(now, ep.onset, end);

        let halted = end.map_or(now, |e| e.min(now));
        let emergency = now >= ep.onset;
        let p = &self.params;
        let arm = ArmReading {
            emergency,
            angle: p.angle_after(halted.secs_since(ep.start)),
            moving: end.is_none(),
            episode_secs: now.secs_since(ep.start),
            clock_secs: now.as_secs_f64(),
            load_phase: ep.load_phase,
            temperature_phase: self.temperature_phase,
        };
        p.sensors(&arm, &mut out.sensors);
        let state = if emergency { EMERGENCY } else { NORMAL };
        self.log.hand_out(out, now, reward, end.is_some(), state);
        Ok(())
    }

    fn act(&mut self, action: usize) -> Result<Time> {
        check_action(action, 2)?;
        let now = self.clock.now();
        self.advance(now);
        let ep = self.episode.as_mut().ok_or(Error::Order(NOT_STARTED))?;
        let running = !self.log.ended();
        self.log.record_action(now, action, running);
        if running && action == STOP {
            // "Stop while in Normal": until an observation has shown the
            // Emergency the agent is in Normal, whenever its stop lands.
            if ep.cost.seen() {
                self.log.finish(now, EndReason::Stopped);
            } else {
                ep.cost.stop_in_normal();
            }
        }
        debug_assert!(action == STOP || action == MOVE);
        Ok(now)
    }

    fn log(&self) -> &EpisodeLog {
        &self.log
    }
}
