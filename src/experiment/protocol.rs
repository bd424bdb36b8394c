//! What a reproduction runs: its loads, trials, episodes and tasks, at three
//! named levels.
//!
//! | level | loads (ms) | Exp. 1 trials x episodes | Exp. 2 participants | Hallway trials |
//! |---|---|---|---|---|
//! | `quick` (default) | 0, 5, 10, 25, 50 | 1 x 20 | 1 | 1, at 25 and 50 ms |
//! | `paper` | 0, 5, 10, 25, 50 | 30 x 20 | 4 | 5, at 5 to 50 ms |
//! | `full` | 0, 50, 100, 250, 500 | 30 x 20 | 4 | 5, at 50 to 500 ms |
//!
//! Every level scores the last 10 episodes of each trial, once both orders
//! have learned (the paper: "the last 10 of 20"); Experiment 2 scores its 20
//! test episodes per condition after 10 hard-wired training episodes. The
//! quick and paper levels run faster tasks than the paper's robot, scaled to
//! steps of up to 50 ms; the full level's tasks are slow enough for 500 ms.

use serde::{Deserialize, Serialize};

use crate::control::{ControlParams, Policy};
use crate::env::{EmergencyStopParams, HallwayParams, ImpactParams, RewardReading};
use crate::error::{Error, Result};
use crate::schedule::Schedule;

/// A reproduction's protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// `quick`, `paper`, `full`, or a name of one's own.
    pub name: String,
    /// The learning-step loads, milliseconds (0: no demons).
    pub targets_ms: Vec<f64>,
    /// The loop orders compared.
    pub schedules: Vec<Schedule>,
    /// Experiment 1 trials per load and schedule (each a fresh control learner).
    pub trials: usize,
    /// Episodes per trial.
    pub episodes: usize,
    /// The trial's last episodes that are scored.
    pub scored_last: usize,
    /// Experiment 1's task.
    pub arm: EmergencyStopParams,
    /// Experiment 2's simulated participants.
    pub participants: usize,
    /// Experiment 2's test episodes per condition and participant.
    pub test_episodes: usize,
    /// Experiment 2's task.
    pub impact: ImpactParams,
    /// Index of Experiment 2's load in `targets_ms`.
    pub impact_load: usize,
    /// Indices of Hallway World's loads in `targets_ms`.
    pub hallway_loads: Vec<usize>,
    /// Hallway World trials per load and schedule.
    pub hallway_trials: usize,
    /// Hallway World episodes per trial (the last `scored_last` scored).
    pub hallway_episodes: usize,
    /// Hallway World's task.
    pub hallway: HallwayParams,
    /// Hallway World's control learner. The paper names none: SARSA(lambda)
    /// as in Experiment 1 but with gamma 0.99 (at 0.9 per step of 25 ms the
    /// one-second time limit is discounted away) and epsilon-greedy 0.05
    /// (one wall observation stands for below the opening, above it and at
    /// the wall, and a greedy learner settles on whichever it saw last).
    pub hallway_control: ControlParams,
    /// Episodes of Experiment 1's task each calibration measurement runs,
    /// the first not counted: a longer measure averages more of the
    /// machine's drift from one second to the next (the paper-sized
    /// protocols, whose units run for many minutes, afford 12; quick 3).
    #[serde(default = "short_measure")]
    pub calibration_episodes: usize,
}

fn short_measure() -> usize {
    3
}

/// Observation and action records kept per episode: an unloaded agent cycles
/// every microsecond, and the onset, the first observation of it and the
/// response are kept whatever the limit.
const RECORDS: usize = 1024;

/// Calibration episodes of the paper-sized protocols.
const LONG_MEASURE: usize = 12;

impl Protocol {
    /// The default level: the paper's scoring with few trials, in minutes.
    pub fn quick() -> Protocol {
        Protocol {
            name: "quick".into(),
            targets_ms: vec![0.0, 5.0, 10.0, 25.0, 50.0],
            schedules: Schedule::ALL.to_vec(),
            // One trial: with a first build, a run from a fresh clone stays
            // within six minutes on a 2-core machine.
            trials: 1,
            episodes: 20,
            scored_last: 10,
            // The range takes 0.3 s, the onset comes 50 to 150 ms after the
            // reset, leaving at least three 50-ms steps to stop.
            arm: EmergencyStopParams {
                speed: 8.0,
                onset_min: 0.05,
                onset_max: 0.15,
                record_limit: RECORDS,
                ..EmergencyStopParams::default()
            },
            participants: 1,
            test_episodes: 20,
            impact: ImpactParams {
                record_limit: RECORDS,
                ..ImpactParams::default()
            },
            impact_load: 4,
            hallway_loads: vec![3, 4],
            hallway_trials: 1,
            hallway_episodes: 20,
            hallway: fast_hallway(),
            hallway_control: ControlParams {
                gamma: 0.99,
                ..ControlParams::default()
            }
            .with_policy(Policy::EpsilonGreedy(0.05)),
            calibration_episodes: short_measure(),
        }
    }

    /// The paper's trial and episode counts for both experiments, at the quick loads.
    pub fn paper() -> Protocol {
        Protocol {
            name: "paper".into(),
            trials: 30,
            participants: 4,
            hallway_loads: vec![1, 2, 3, 4],
            hallway_trials: 5,
            calibration_episodes: LONG_MEASURE,
            ..Protocol::quick()
        }
    }

    /// The paper's counts at the paper's loads, 50 to 500 ms; takes hours.
    pub fn full() -> Protocol {
        Protocol {
            name: "full".into(),
            targets_ms: vec![0.0, 50.0, 100.0, 250.0, 500.0],
            // The range takes 4.8 s, the onset comes 0.5 to 1.5 s after the reset.
            arm: EmergencyStopParams {
                speed: 0.5,
                onset_min: 0.5,
                onset_max: 1.5,
                record_limit: RECORDS,
                ..EmergencyStopParams::default()
            },
            impact_load: 1,
            hallway: HallwayParams {
                speed: 0.25,
                time_limit: 10.0,
                ..fast_hallway()
            },
            ..Protocol::paper()
        }
    }

    /// The level named `name`.
    pub fn level(name: &str) -> Result<Protocol> {
        match name {
            "quick" => Ok(Protocol::quick()),
            "paper" => Ok(Protocol::paper()),
            "full" => Ok(Protocol::full()),
            _ => Err(Error::invalid(
                "protocol",
                format!("'{name}' is none of quick, paper, full"),
            )),
        }
    }

    /// The same protocol with Experiment 1's and 2's rewards charged by `reading`.
    pub fn with_reading(mut self, reading: RewardReading) -> Protocol {
        self.arm.reward_from = reading;
        self.impact.reward_from = reading;
        self
    }

    /// From when the tasks charge the stimulus state's time.
    pub fn reward_reading(&self) -> RewardReading {
        self.arm.reward_from
    }

    /// Checks the counts and the tasks.
    pub fn validate(&self) -> Result<()> {
        let loads = self.targets_ms.len();
        if let Some(t) = self
            .targets_ms
            .iter()
            .find(|t| !(t.is_finite() && **t >= 0.0))
        {
            return Err(Error::invalid(
                "targets",
                format!("{t} ms is not a duration"),
            ));
        }
        if self.schedules.is_empty() {
            return Err(Error::invalid("schedules", "none to compare"));
        }
        if self.calibration_episodes < 2 {
            return Err(Error::invalid(
                "calibration_episodes",
                format!(
                    "{} leaves no episode to measure after the first",
                    self.calibration_episodes
                ),
            ));
        }
        if self.scored_last == 0 || self.scored_last > self.episodes.min(self.hallway_episodes) {
            return Err(Error::invalid(
                "scored_last",
                format!(
                    "{} is not between 1 and the episodes of a trial",
                    self.scored_last
                ),
            ));
        }
        if let Some(&l) = self
            .hallway_loads
            .iter()
            .chain([&self.impact_load])
            .find(|&&l| l >= loads)
        {
            return Err(Error::invalid(
                "loads",
                format!("load {l} is not one of the {loads} targets"),
            ));
        }
        self.arm.validate()?;
        self.impact.validate()?;
        self.hallway_control.validate()?;
        self.hallway.validate()
    }
}

/// A Hallway World for steps of up to 50 ms: at 2.5 m/s the opening takes
/// 40 ms to pass, so an order that answers within about 40 ms of reaching it
/// turns in and one that takes longer overshoots.
fn fast_hallway() -> HallwayParams {
    HallwayParams {
        speed: 2.5,
        time_limit: 1.0,
        record_limit: RECORDS,
        ..HallwayParams::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_level_is_valid_and_scores_learned_episodes_only() {
        for p in [Protocol::quick(), Protocol::paper(), Protocol::full()] {
            p.validate().unwrap();
            assert!(p.episodes >= 20 && p.hallway_episodes >= 20, "{}", p.name);
            assert_eq!(p.scored_last, 10);
            assert_eq!(Protocol::level(&p.name).unwrap(), p);
        }
        assert_eq!(Protocol::paper().trials, 30);
        assert_eq!(Protocol::paper().participants, 4);
        assert_eq!(Protocol::full().targets_ms[4], 500.0);
        assert!(Protocol::level("fast").is_err());
        let one = Protocol {
            calibration_episodes: 1,
            ..Protocol::quick()
        };
        let e = one.validate().unwrap_err().to_string();
        assert!(e.contains("calibration_episodes"), "{e}");
        // A manifest written before the field existed reads as the short measure.
        let mut old = serde_json::to_value(Protocol::paper()).unwrap();
        old.as_object_mut().unwrap().remove("calibration_episodes");
        let old: Protocol = serde_json::from_value(old).unwrap();
        assert_eq!(old.calibration_episodes, 3);
    }
}
