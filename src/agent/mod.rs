//! The agent: a control learner and a horde learning from the same
//! observations of an asynchronous environment, in the order a
//! [`Schedule`] prescribes, with every event timestamped on the environment's clock.
//!
//! The horde is the learning step's load: its cost is whatever its demons
//! really cost, set by their number. The control learner acts on its own
//! features of the observation (for the arm tasks the one-hot emergency flag,
//! as in the paper). Per cycle the agent records when it observed, chose,
//! acted, and when its learning step began and ended with its parts; the
//! environment records the onset and every observation and action arrival.
//! This module does not build experiments (see `experiment`).

mod concurrent;
mod sequential;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::checkpoint::Contents;
use crate::clock::Time;
use crate::control::{ControlLearner, Transition};
use crate::env::{AsyncEnv, EpisodeLog, Observation, Reaction, SyncEnv};
use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::horde::Horde;
use crate::schedule::Schedule;

/// Most cycle records an episode keeps (an unloaded agent cycles every microsecond);
/// later cycles are counted in [`EpisodeRecord::cycle_count`].
pub const CYCLE_RECORD_LIMIT: usize = 4096;

/// How the agent runs, beyond the schedule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentParams {
    /// The loop order.
    pub schedule: Schedule,
    /// Seconds between the acting loop's cycles (concurrent; default 1 ms).
    pub control_period: f64,
    /// Observations the concurrent horde may fall behind by before it skips (default 64).
    pub queue: usize,
    /// An episode still running after this many seconds is abandoned (default 30).
    pub episode_limit: f64,
}

impl Default for AgentParams {
    fn default() -> Self {
        AgentParams {
            schedule: Schedule::Standard,
            control_period: 1e-3,
            queue: 64,
            episode_limit: 30.0,
        }
    }
}

impl AgentParams {
    /// Checks the period, queue and limit.
    pub fn validate(&self) -> Result<()> {
        crate::error::check_positive("control_period", self.control_period)?;
        crate::error::check_positive("episode_limit", self.episode_limit)?;
        if self.queue == 0 {
            return Err(Error::invalid(
                "queue",
                "must hold at least one observation",
            ));
        }
        Ok(())
    }
}

/// What happened in one agent cycle (times on the environment's clock).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    /// The observation this cycle answers.
    pub observed: Time,
    /// The action was chosen.
    pub chosen: Time,
    /// The action arrived at the environment (None if an interruption acted instead).
    pub acted: Option<Time>,
    /// The horde's update began and ended (equal when this cycle did not run it).
    pub horde_start: Time,
    /// See `horde_start`.
    pub horde_end: Time,
    /// The action chosen.
    pub action: usize,
    /// Nanoseconds choosing took.
    pub choose_ns: u64,
    /// Nanoseconds the control learner's update took.
    pub control_ns: u64,
    /// Nanoseconds the horde spent coding features.
    pub features_ns: u64,
    /// Nanoseconds of the whole learning step (control update, features, horde).
    pub learn_ns: u64,
    /// An interruption chose and acted during this cycle's learning step.
    pub interrupted: bool,
}

/// How the concurrent horde kept up.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HordeLag {
    /// Transitions the horde learned.
    pub learned: u64,
    /// Transitions it skipped (folded into a longer step) to keep its queue bounded.
    pub skipped: u64,
    /// Median microseconds from an observation to the end of the horde's step on it.
    pub lag_us_median: f64,
    /// Median microseconds of the horde's steps, the terminal one left out
    /// (it runs after the episode's end in every schedule).
    pub step_us_median: f64,
}

/// One episode, as the agent and the environment saw it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The loop order.
    pub schedule: Schedule,
    /// The environment's record: onset, observations, action arrivals, end.
    pub log: EpisodeLog,
    /// The agent's first [`CYCLE_RECORD_LIMIT`] cycles.
    pub cycles: Vec<CycleRecord>,
    /// Cycles run, including those not kept.
    pub cycle_count: u64,
    /// Sum of the rewards.
    pub reward: f64,
    /// Onset to the stopping action's arrival, split at the first observation.
    pub reaction: Option<Reaction>,
    /// The response came too late.
    pub failed_stop: bool,
    /// Transitions the horde learned in this episode.
    pub horde_steps: u64,
    /// The concurrent horde's bookkeeping (zero for the other schedules).
    pub lag: HordeLag,
    /// Demons of the horde that learned in this episode.
    #[serde(default)]
    pub demons: usize,
}

impl EpisodeRecord {
    /// Median microseconds of this episode's learning steps before its
    /// terminal one, which every schedule runs after the episode's end (and
    /// which costs more: it folds the ended trace).
    /// NaN when the episode learned no such step.
    pub fn learning_step_us_median(&self) -> f64 {
        if self.schedule == Schedule::Concurrent {
            return self.lag.step_us_median;
        }
        crate::stats::median(
            self.cycles
                .iter()
                .filter(|c| c.learn_ns > 0)
                .map(|c| c.learn_ns as f64 / 1e3),
        )
    }
}

/// A control learner and a horde, run in a schedule's order.
pub struct Agent {
    controller: Box<dyn ControlLearner>,
    control_features: Box<dyn FeatureMap>,
    horde: Horde,
    params: AgentParams,
}

/// One episode of a synchronous task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SyncEpisode {
    /// Every action taken, in order.
    pub actions: Vec<usize>,
    /// Sum of the rewards.
    pub reward: f64,
}

/// The cycle records of an episode, capped.
#[derive(Default)]
pub(crate) struct Cycles {
    kept: Vec<CycleRecord>,
    count: u64,
}

impl Cycles {
    fn push(&mut self, c: CycleRecord) {
        if self.kept.len() < CYCLE_RECORD_LIMIT {
            self.kept.push(c);
        }
        self.count += 1;
    }
}

/// The agent's per-episode working state of the sequential schedules.
struct Cycle {
    x: Vec<u32>,
    x_next: Vec<u32>,
    a: usize,
    /// Rewards handed out by polls, owed to the next learned transition.
    carried: f64,
    /// The control state of the observation behind the latest decision.
    state: u32,
}

fn ns(since: Instant) -> u64 {
    since.elapsed().as_nanos() as u64
}

impl Agent {
    /// An agent; the control learner's features must match `control_features`.
    pub fn new(
        controller: Box<dyn ControlLearner>,
        control_features: Box<dyn FeatureMap>,
        horde: Horde,
        params: AgentParams,
    ) -> Result<Self> {
        params.validate()?;
        control_features.validate()?;
        if controller.features() != control_features.len() {
            return Err(Error::invalid(
                "agent",
                format!(
                    "the control learner has {} features, its feature map {}",
                    controller.features(),
                    control_features.len()
                ),
            ));
        }
        Ok(Agent {
            controller,
            control_features,
            horde,
            params,
        })
    }

    /// The horde.
    pub fn horde(&self) -> &Horde {
        &self.horde
    }

    /// The horde, to step or inspect between episodes.
    pub fn horde_mut(&mut self) -> &mut Horde {
        &mut self.horde
    }

    /// The agent taken apart: its horde, to build another agent around.
    pub fn into_horde(self) -> Horde {
        self.horde
    }

    /// The control learner.
    pub fn controller(&self) -> &dyn ControlLearner {
        self.controller.as_ref()
    }

    /// Replaces the control learner (a new trial), keeping the horde.
    pub fn set_controller(&mut self, controller: Box<dyn ControlLearner>) -> Result<()> {
        if controller.features() != self.control_features.len() {
            return Err(Error::invalid(
                "agent",
                "the new control learner's features do not match",
            ));
        }
        self.controller = controller;
        Ok(())
    }

    /// Takes the control learner out, leaving `replacement` in its place.
    pub fn take_controller(
        &mut self,
        replacement: Box<dyn ControlLearner>,
    ) -> Box<dyn ControlLearner> {
        std::mem::replace(&mut self.controller, replacement)
    }

    /// The parameters.
    pub fn params(&self) -> &AgentParams {
        &self.params
    }

    /// Saves the agent's learning state to `path`, atomically: the control
    /// learner's weights, trace and random generator, then the whole horde
    /// (as [`Horde::save_checkpoint`]). Between episodes this is everything
    /// that decides the agent's future actions; the environment, which the
    /// agent does not own, is not saved.
    ///
    /// A control learner or demon that cannot save its state makes the save
    /// fail with an error naming it, before anything is written.
    pub fn save_checkpoint(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let path = path.as_ref();
        let controller = self
            .controller
            .save_state()
            .ok_or_else(|| Error::Checkpoint {
                path: path.to_path_buf(),
                why: "the control learner cannot save its state (its type does not implement \
                  ControlLearner::save_state and load_state); nothing was written"
                    .into(),
            })?;
        let head = self.horde.checkpoint_head(path)?;
        let mut w = crate::checkpoint::Writer::create(path)?;
        w.put(&Contents::Agent)?;
        w.put(&controller)?;
        self.horde.write_checkpoint(&mut w, &head)?;
        w.finish()
    }

    /// Replaces the agent's learning state with a checkpoint written by
    /// [`save_checkpoint`](Self::save_checkpoint) from an agent of the same
    /// shape (control learner of the same kind, actions, features and
    /// parameters; a horde of the same shape). Anything that does not fit is
    /// refused with an error naming the file, and the agent is left untouched.
    pub fn load_checkpoint(&mut self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let mut r = crate::checkpoint::Reader::open(path)?;
        let path = r.path().to_path_buf();
        let refuse = |why: String| Error::Checkpoint {
            path: path.clone(),
            why,
        };
        Contents::Agent.expect(&mut r)?;
        let controller: Vec<u8> = r.take()?;
        let head = self.horde.check_checkpoint(&mut r)?;
        r.finish()?;
        let before = self.controller.save_state().ok_or_else(|| {
            refuse("the control learner cannot save its current state, so a failed load could not be undone".into())
        })?;
        self.controller
            .load_state(&controller)
            .map_err(|e| refuse(e.to_string()))?;
        let undo = match self.horde.load_custom(&head, &path) {
            Ok(undo) => undo,
            Err(e) => {
                let _ = self.controller.load_state(&before);
                return Err(e);
            }
        };
        let reread = (|| -> Result<()> {
            r.rewind()?;
            Contents::Agent.expect(&mut r)?;
            let _: Vec<u8> = r.take()?;
            Ok(())
        })();
        if let Err(e) = reread {
            self.horde.undo_custom(undo);
            let _ = self.controller.load_state(&before);
            return Err(e);
        }
        self.horde.import_checkpoint(&mut r, head)
    }

    /// Sets the schedule for the next episodes.
    pub fn set_schedule(&mut self, schedule: Schedule) {
        self.params.schedule = schedule;
    }

    /// Runs one episode of `env` from its reset to its end.
    pub fn run_episode(&mut self, env: &mut dyn AsyncEnv) -> Result<EpisodeRecord> {
        if env.actions() != self.controller.actions() {
            return Err(Error::invalid(
                "agent",
                format!(
                    "the environment has {} actions, the control learner {}",
                    env.actions(),
                    self.controller.actions()
                ),
            ));
        }
        let schedule = self.params.schedule;
        let mut cycles = Cycles::default();
        let (lag, horde_steps) = match schedule {
            Schedule::Concurrent => {
                let lag = concurrent::run(self, env, &mut cycles)?;
                let steps = lag.learned;
                (lag, steps)
            }
            Schedule::Standard => self.run_sequential(sequential::standard, env, &mut cycles)?,
            Schedule::Reactive => self.run_sequential(sequential::reactive, env, &mut cycles)?,
            Schedule::Interruptible => {
                self.run_sequential(sequential::interruptible, env, &mut cycles)?
            }
        };
        let log = env.log().clone();
        Ok(EpisodeRecord {
            schedule,
            reward: log.reward,
            reaction: log.reaction(),
            failed_stop: log.failed_stop(),
            log,
            cycles: cycles.kept,
            cycle_count: cycles.count,
            horde_steps,
            lag,
            demons: self.horde.len(),
        })
    }

    /// Runs one episode of a sequential order; returns the (zero) lag and the horde's steps.
    fn run_sequential(
        &mut self,
        order: fn(&mut Agent, &mut dyn AsyncEnv, &mut Cycles) -> Result<()>,
        env: &mut dyn AsyncEnv,
        cycles: &mut Cycles,
    ) -> Result<(HordeLag, u64)> {
        let before = self.horde.steps();
        order(self, env, cycles)?;
        Ok((HordeLag::default(), self.horde.steps() - before))
    }

    /// Runs one episode of a synchronous task in the standard or the reactive
    /// order: there the environment waits, so both orders learn from the same
    /// experience and must end with the same weights (the paper's Section 3).
    pub fn run_sync_episode(&mut self, env: &mut dyn SyncEnv) -> Result<SyncEpisode> {
        let schedule = self.params.schedule;
        if !matches!(schedule, Schedule::Standard | Schedule::Reactive) {
            return Err(Error::invalid(
                "schedule",
                format!(
                    "{schedule} has no meaning on a synchronous task; use standard or reactive"
                ),
            ));
        }
        let mut o = env.reset();
        self.controller.start();
        let mut x = Vec::new();
        let mut x_next = Vec::new();
        self.control_features.active(&o, &mut x);
        self.horde.start(&o)?;
        let mut a = self.controller.choose(&x)?;
        let mut episode = SyncEpisode {
            actions: vec![a],
            reward: 0.0,
        };
        let mut step = env.step(a)?;
        loop {
            episode.reward += step.reward;
            if step.terminated || step.truncated {
                if step.terminated {
                    self.controller
                        .learn(&Transition::terminal(&x, a, step.reward))?;
                } else {
                    self.control_features.active(&step.observation, &mut x_next);
                    let a_next = self.controller.choose(&x_next)?;
                    self.controller
                        .learn(&Transition::new(&x, a, step.reward, &x_next, a_next))?;
                }
                self.horde.step(&step.observation, step.terminated)?;
                return Ok(episode);
            }
            o.clone_from(&step.observation);
            self.control_features.active(&o, &mut x_next);
            let a_next = self.controller.choose(&x_next)?;
            episode.actions.push(a_next);
            let reward = step.reward;
            let next = if schedule == Schedule::Reactive {
                let next = env.step(a_next)?;
                self.controller
                    .learn(&Transition::new(&x, a, reward, &x_next, a_next))?;
                self.horde.step(&o, false)?;
                next
            } else {
                self.controller
                    .learn(&Transition::new(&x, a, reward, &x_next, a_next))?;
                self.horde.step(&o, false)?;
                env.step(a_next)?
            };
            step = next;
            std::mem::swap(&mut x, &mut x_next);
            a = a_next;
        }
    }

    /// Observes and codes the control features of the first observation, chooses and acts.
    fn begin(&mut self, env: &mut dyn AsyncEnv, obs: &mut Observation) -> Result<Cycle> {
        env.reset()?;
        env.observe_into(obs)?;
        self.controller.start();
        let mut x = Vec::with_capacity(self.control_features.max_active());
        self.control_features.active(&obs.sensors, &mut x);
        let a = self.controller.choose(&x)?;
        env.act(a)?;
        Ok(Cycle {
            x,
            x_next: Vec::with_capacity(self.control_features.max_active()),
            a,
            carried: 0.0,
            state: obs.control_state,
        })
    }
}
