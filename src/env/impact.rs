//! ImpactPrevention, the paper's Experiment 2: stop the arm before it reaches the egg.
//!
//! The arm approaches a fragile object at constant speed: the distance is
//! `d(t) = distance - speed (min(t, t_halt) - t_0)`, contact comes at
//! `t_c = t_0 + distance / speed`, and past contact the arm keeps crushing for
//! `overtravel` metres, until its end stop at `t_e = t_c + overtravel / speed`.
//! A simulated [`Participant`] presses a button at an instant drawn at the
//! reset; the press is the onset (Normal to Emergency). The actions and
//! rewards are EmergencyStop's ([`STOP`], [`MOVE`](super::MOVE); -1 for a stop arriving in
//! Normal; minus the microseconds from the press, or from its first
//! observation by [`ImpactParams::reward_from`], until the stop arrives). A
//! stop arriving in Emergency halts the arm and ends the episode: before
//! contact it is [`EndReason::Stopped`], at or after contact a failed stop (a
//! broken egg); reaching the end stop is a failed stop too. The log's
//! `deadline` is the contact instant.
//!
//! The participant aims to have the arm stop `aim_margin` seconds before
//! contact. Believing the stop arrives `offset` seconds after their press,
//! they press at `t_c - aim_margin - offset + e`, `e ~ N(0, timing_sd^2)`.
//! During the first `training_episodes` episodes (the paper's 10, which the
//! protocol runs under the hard-wired controller, `control::HardWired`) they
//! calibrate after each episode with a delta rule on their timing error:
//! `offset <- offset + learning_rate (t_stop - (t_c - aim_margin))`, where
//! `t_stop` is the stop's arrival (or the end stop's instant if none came).
//! After training the offset stays fixed.
//!
//! The timing noise is Gaussian with a default standard deviation of 30 ms:
//! human timing of a press against a moving target varies by a few tens of
//! milliseconds from trial to trial, the order of the spread of simple
//! reaction times (Luce 1986, *Response Times*, ch. 2 and 6, reports standard
//! deviations of roughly 20 to 50 ms for simple visual reaction times). The
//! delta rule is the simplest model of a participant adapting to a constant
//! delay; its gain of 0.3 removes 97% of a constant delay in 10 episodes while
//! keeping the offset's own noise near `timing_sd * sqrt(0.3 / 1.7)`, about 13 ms.
//!
//! Sensors, in order ([`IMPACT_SENSORS`]):
//! 0. button pressed, 0 or 1;
//! 1. distance to the object, m (negative past contact);
//! 2. approach speed, m/s (0 once halted).

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use super::{
    AsyncEnv, DEFAULT_RECORD_LIMIT, EMERGENCY, EndReason, EpisodeLog, NORMAL, NOT_STARTED,
    Observation, RewardReading, STOP, StimulusCost, check_action, check_finite, standard_normal,
};
use crate::clock::{Clock, Time, TimeSource};
use crate::error::{Error, Result, check_positive, check_unit};

/// Names of the sensors of [`ImpactPrevention`], in order.
pub const IMPACT_SENSORS: [&str; 3] = ["button", "distance", "speed"];

/// How a simulated participant times their press.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParticipantParams {
    /// How long before contact the participant wants the arm stopped, seconds (default 0.04).
    pub aim_margin: f64,
    /// Standard deviation of the press time, seconds (default 0.03).
    pub timing_sd: f64,
    /// Gain of the calibration's delta rule, in [0, 1] (default 0.3).
    pub learning_rate: f64,
    /// The participant's belief, before training, of the delay from press to stop, seconds (default 0).
    pub initial_offset: f64,
}

impl Default for ParticipantParams {
    fn default() -> Self {
        ParticipantParams {
            aim_margin: 0.04,
            timing_sd: 0.03,
            learning_rate: 0.3,
            initial_offset: 0.0,
        }
    }
}

impl ParticipantParams {
    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        check_finite("participant: aim_margin", self.aim_margin)?;
        if self.aim_margin < 0.0 {
            return Err(Error::invalid(
                "participant: aim_margin",
                format!("{} s is negative", self.aim_margin),
            ));
        }
        check_finite("participant: timing_sd", self.timing_sd)?;
        if self.timing_sd < 0.0 {
            return Err(Error::invalid(
                "participant: timing_sd",
                format!("{} s is negative", self.timing_sd),
            ));
        }
        check_unit("participant: learning_rate", self.learning_rate)?;
        check_finite("participant: initial_offset", self.initial_offset)
    }
}

/// A simulated participant: when they press, and how they calibrate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Participant {
    /// Their timing model.
    pub params: ParticipantParams,
    /// Their current belief of the delay from press to stop, seconds.
    pub offset: f64,
    /// Timing errors `t_stop - t_aim` (seconds) of the episodes they calibrated on, in order.
    pub errors: Vec<f64>,
}

impl Participant {
    /// A participant before training.
    pub fn new(params: ParticipantParams) -> Result<Self> {
        params.validate()?;
        Ok(Participant {
            offset: params.initial_offset,
            params,
            errors: Vec::new(),
        })
    }

    /// Seconds after the reset at which they press, for contact `contact_secs`
    /// after the reset and a standard normal draw `z` (never before the reset).
    pub fn press_secs(&self, contact_secs: f64, z: f64) -> f64 {
        let aim = contact_secs - self.params.aim_margin;
        (aim - self.offset + self.params.timing_sd * z).max(0.0)
    }

    /// Calibrates on one episode's timing error `t_stop - t_aim`, seconds.
    pub fn calibrate(&mut self, error: f64) {
        self.offset += self.params.learning_rate * error;
        self.errors.push(error);
    }
}

/// Parameters of [`ImpactPrevention`].
///
/// With the defaults contact comes 300 ms after the reset and the end stop at
/// 350 ms; a participant who has calibrated to a 50-ms controller presses
/// around 200 ms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpactParams {
    /// Distance to the object at the reset, m (default 0.3).
    pub distance: f64,
    /// Approach speed, m/s (default 1.0).
    pub speed: f64,
    /// Travel past contact before the arm's end stop, m (default 0.05).
    pub overtravel: f64,
    /// The participant.
    pub participant: ParticipantParams,
    /// Episodes, from the first, after which the participant calibrates (default 10).
    pub training_episodes: u64,
    /// Seed of the participant's timing noise.
    pub seed: u64,
    /// Most observation and action records kept per episode.
    pub record_limit: usize,
    /// From when the time after the press costs (default: the press itself).
    pub reward_from: RewardReading,
}

impl Default for ImpactParams {
    fn default() -> Self {
        ImpactParams {
            distance: 0.3,
            speed: 1.0,
            overtravel: 0.05,
            participant: ParticipantParams::default(),
            training_episodes: 10,
            seed: 0,
            record_limit: DEFAULT_RECORD_LIMIT,
            reward_from: RewardReading::Onset,
        }
    }
}

impl ImpactParams {
    /// Seconds from the reset to contact.
    pub fn contact_secs(&self) -> f64 {
        self.distance / self.speed
    }

    /// Seconds from the reset to the end stop.
    pub fn end_secs(&self) -> f64 {
        (self.distance + self.overtravel) / self.speed
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        check_positive("distance", self.distance)?;
        check_positive("speed", self.speed)?;
        check_finite("overtravel", self.overtravel)?;
        if self.overtravel < 0.0 {
            return Err(Error::invalid(
                "overtravel",
                format!("{} m is negative", self.overtravel),
            ));
        }
        if self.record_limit == 0 {
            return Err(Error::invalid("record_limit", "must be at least 1"));
        }
        self.participant.validate()
    }
}

#[derive(Clone, Debug)]
struct Episode {
    start: Time,
    press: Time,
    contact: Time,
    end_stop: Time,
    cost: StimulusCost,
    calibrates: bool,
}

/// The paper's Experiment 2 on a clock: see the [module docs](self).
#[derive(Debug)]
pub struct ImpactPrevention<C: TimeSource = Clock> {
    params: ImpactParams,
    clock: C,
    rng: Xoshiro256PlusPlus,
    participant: Participant,
    episodes: u64,
    episode: Option<Episode>,
    log: EpisodeLog,
}

impl<C: TimeSource> ImpactPrevention<C> {
    /// The task with the given parameters, reading `clock`. No episode runs until [`reset`](AsyncEnv::reset).
    pub fn new(params: ImpactParams, clock: C) -> Result<Self> {
        params.validate()?;
        let participant = Participant::new(params.participant.clone())?;
        Ok(ImpactPrevention {
            rng: Xoshiro256PlusPlus::seed_from_u64(params.seed),
            params,
            clock,
            participant,
            episodes: 0,
            episode: None,
            log: EpisodeLog::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ImpactParams {
        &self.params
    }

    /// The participant, with their current offset and calibration history.
    pub fn participant(&self) -> &Participant {
        &self.participant
    }

    /// The press drawn for the current episode, even before it happened: for
    /// tests and oracles; an agent must not read it.
    pub fn scheduled_press(&self) -> Option<Time> {
        self.episode.as_ref().map(|e| e.press)
    }

    /// Contact instant of the current episode.
    pub fn contact(&self) -> Option<Time> {
        self.episode.as_ref().map(|e| e.contact)
    }

    /// Ends the episode at `t` and lets the participant calibrate on it.
    fn finish(&mut self, t: Time, reason: EndReason) {
        let Some(ep) = &self.episode else { return };
        if self.log.ended() {
            return;
        }
        self.log.finish(t, reason);
        if ep.calibrates && reason != EndReason::Abandoned {
            // t_stop - t_aim, with t_aim = t_c - aim_margin.
            let error = t.secs_since(ep.contact) + self.participant.params.aim_margin;
            self.participant.calibrate(error);
        }
    }

    fn advance(&mut self, now: Time) {
        let Some(ep) = &self.episode else { return };
        let (press, end_stop) = (ep.press, ep.end_stop);
        if now >= press && press < end_stop {
            self.log.note_onset(press);
        }
        if now >= end_stop {
            self.finish(end_stop, EndReason::FailedStop);
        }
    }
}

impl<C: TimeSource> AsyncEnv for ImpactPrevention<C> {
    fn actions(&self) -> usize {
        2
    }

    fn sensors(&self) -> usize {
        IMPACT_SENSORS.len()
    }

    fn now(&self) -> Time {
        self.clock.now()
    }

    fn reset(&mut self) -> Result<()> {
        let now = self.clock.now();
        if self.episode.is_some() {
            self.advance(now);
            self.finish(now, EndReason::Abandoned);
        }
        let z = standard_normal(&mut self.rng);
        let contact_secs = self.params.contact_secs();
        let press_secs = self.participant.press_secs(contact_secs, z);
        let contact = now.add_secs(contact_secs);
        self.episode = Some(Episode {
            start: now,
            press: now.add_secs(press_secs),
            contact,
            end_stop: now.add_secs(self.params.end_secs()),
            cost: StimulusCost::begin(now, self.params.reward_from),
            calibrates: self.episodes < self.params.training_episodes,
        });
        self.log = EpisodeLog::begin(
            self.episodes,
            now,
            STOP,
            Some(contact),
            self.params.record_limit,
        );
        self.episodes += 1;
        Ok(())
    }

    fn observe_into(&mut self, out: &mut Observation) -> Result<()> {
        let now = self.clock.now();
        self.advance(now);
        let end = self.log.end.map(|e| e.time);
        let ep = self.episode.as_mut().ok_or(Error::Order(NOT_STARTED))?;
        let reward = ep.cost.hand_out(now, ep.press, end);
        let cost_until = end.map_or(now, |e| e.min(now));

        let pressed = now >= ep.press;
        let travelled = self.params.speed * cost_until.secs_since(ep.start).max(0.0);
        out.sensors.clear();
        out.sensors.push(f64::from(u8::from(pressed)));
        out.sensors.push(self.params.distance - travelled);
        out.sensors.push(if end.is_none() {
            self.params.speed
        } else {
            0.0
        });
        let state = if pressed { EMERGENCY } else { NORMAL };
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
            // As in EmergencyStop: a stop answers the press once it has been observed.
            if ep.cost.seen() {
                let reason = if now < ep.contact {
                    EndReason::Stopped
                } else {
                    EndReason::FailedStop
                };
                self.finish(now, reason);
            } else {
                ep.cost.stop_in_normal();
            }
        }
        Ok(now)
    }

    fn log(&self) -> &EpisodeLog {
        &self.log
    }
}
