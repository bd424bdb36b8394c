//! The sequential orders, each a loop to set beside the paper: [`standard`]
//! is Algorithm 1 (SARSA: observe, choose, learn, act), [`reactive`] is
//! Algorithm 2 (Reactive SARSA: observe, choose, act, learn), and
//! [`interruptible`] is the standard order whose learning step yields
//! between demon blocks to answer a changed situation at once. They share
//! the steps of one cycle ([`Run`]); only their order differs.
//!
//! Learning is the control learner's SARSA(lambda) update on
//! (S, A, R, S', A') followed by the horde's step on S', the learning step
//! whose length the horde's demons set.

use std::time::Instant;

use super::{Agent, Cycle, CycleRecord, Cycles, ns};
use crate::control::{ControlLearner, Transition};
use crate::env::{AsyncEnv, Observation};
use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::horde::Horde;

/// Algorithm 1, SARSA: observe, choose, learn, act.
pub(super) fn standard(
    agent: &mut Agent,
    env: &mut dyn AsyncEnv,
    cycles: &mut Cycles,
) -> Result<()> {
    let mut run = Run::begin(agent, env)?;
    while let Some(reward) = run.observe()? {
        let mut rec = run.choose()?;
        run.learn(&mut rec, reward)?;
        run.act(&mut rec)?;
        cycles.push(run.advance(rec, None));
    }
    Ok(())
}

/// Algorithm 2, Reactive SARSA: observe, choose, act, learn.
pub(super) fn reactive(
    agent: &mut Agent,
    env: &mut dyn AsyncEnv,
    cycles: &mut Cycles,
) -> Result<()> {
    let mut run = Run::begin(agent, env)?;
    while let Some(reward) = run.observe()? {
        let mut rec = run.choose()?;
        run.act(&mut rec)?;
        run.learn(&mut rec, reward)?;
        cycles.push(run.advance(rec, None));
    }
    Ok(())
}

/// The standard order with an interruptible learning step: a situation that
/// changed since the last decision is answered before learning (the step's
/// first block boundary); otherwise the horde learns block by block, polling
/// between blocks, and a change seen by a poll is chosen for and acted on at
/// once, that decision replacing the cycle's own.
pub(super) fn interruptible(
    agent: &mut Agent,
    env: &mut dyn AsyncEnv,
    cycles: &mut Cycles,
) -> Result<()> {
    let mut run = Run::begin_interruptibly(agent, env)?;
    while let Some(reward) = run.observe()? {
        let mut rec = run.choose()?;
        if run.situation_changed() {
            run.act(&mut rec)?;
            rec.interrupted = true;
            run.learn(&mut rec, reward)?;
            cycles.push(run.advance(rec, None));
            continue;
        }
        let taken_over = run.learn_interruptibly(&mut rec, reward)?;
        if taken_over.is_none() {
            run.act(&mut rec)?;
        }
        cycles.push(run.advance(rec, taken_over));
    }
    Ok(())
}

/// A decision an interruption made during the learning step: the control
/// features it chose from, the action, when it arrived, and the control state.
struct TakeOver {
    x: Vec<u32>,
    action: usize,
    acted: crate::clock::Time,
    state: u32,
}

/// The polls of an interruptible learning step: the first that sees another
/// control state than `state` chooses and acts on it at once (the take-over);
/// rewards the polls took in are carried into the next cycle.
struct Poller {
    state: u32,
    poll: Observation,
    x_poll: Vec<u32>,
    taken_over: Option<TakeOver>,
    failure: Option<Error>,
    carried: f64,
}

impl Poller {
    /// Runs `work` on the agent's horde with a poll between its blocks,
    /// starting from control state `state`; returns what the polls saw.
    fn around(
        agent: &mut Agent,
        env: &mut dyn AsyncEnv,
        state: u32,
        work: impl FnOnce(&mut Horde, &mut dyn FnMut()) -> Result<()>,
    ) -> Result<Poller> {
        let mut poller = Poller {
            state,
            poll: Observation::default(),
            x_poll: Vec::new(),
            taken_over: None,
            failure: None,
            carried: 0.0,
        };
        let Agent {
            controller,
            control_features,
            horde,
            ..
        } = agent;
        work(horde, &mut || {
            poller.poll(env, controller.as_mut(), control_features.as_ref())
        })?;
        Ok(poller)
    }

    /// One poll, between two blocks of the horde's step.
    fn poll(
        &mut self,
        env: &mut dyn AsyncEnv,
        controller: &mut dyn ControlLearner,
        control_features: &dyn FeatureMap,
    ) {
        if self.taken_over.is_some() || self.failure.is_some() {
            return;
        }
        if let Err(e) = env.observe_into(&mut self.poll) {
            self.failure = Some(e);
            return;
        }
        self.carried += self.poll.reward;
        if self.poll.done() || self.poll.control_state == self.state {
            return;
        }
        control_features.active(&self.poll.sensors, &mut self.x_poll);
        match controller
            .choose(&self.x_poll)
            .and_then(|a| env.act(a).map(|t| (a, t)))
        {
            Ok((action, acted)) => {
                self.taken_over = Some(TakeOver {
                    x: std::mem::take(&mut self.x_poll),
                    action,
                    acted,
                    state: self.poll.control_state,
                })
            }
            Err(e) => self.failure = Some(e),
        }
    }

    /// Carries the polls' rewards into `c`; returns the take-over, if any,
    /// or the first failure of a poll.
    fn finish(self, c: &mut Cycle) -> Result<Option<TakeOver>> {
        c.carried += self.carried;
        match self.failure {
            Some(e) => Err(e),
            None => Ok(self.taken_over),
        }
    }
}

/// One episode of a sequential order: the agent, the environment, the
/// latest observation S' and the cycle's state (S, A).
struct Run<'a> {
    agent: &'a mut Agent,
    env: &'a mut dyn AsyncEnv,
    obs: Observation,
    c: Cycle,
    start: crate::clock::Time,
}

impl<'a> Run<'a> {
    /// Resets the environment, observes S_0, chooses and sends A_0, and starts the horde.
    fn begin(agent: &'a mut Agent, env: &'a mut dyn AsyncEnv) -> Result<Run<'a>> {
        let run = Self::open(agent, env)?;
        run.agent.horde.start(&run.obs.sensors)?;
        Ok(run)
    }

    /// [`begin`](Self::begin) with the horde started block by block, polling
    /// between blocks as [`learn_interruptibly`](Self::learn_interruptibly)
    /// does: a change from S_0's control state is chosen for and acted on at
    /// once, that decision replacing A_0.
    fn begin_interruptibly(agent: &'a mut Agent, env: &'a mut dyn AsyncEnv) -> Result<Run<'a>> {
        let mut run = Self::open(agent, env)?;
        let sensors = &run.obs.sensors;
        let poller = Poller::around(run.agent, run.env, run.c.state, |horde, between| {
            horde.start_interruptible(sensors, between)
        })?;
        if let Some(t) = poller.finish(&mut run.c)? {
            run.c.x = t.x;
            run.c.a = t.action;
            run.c.state = t.state;
        }
        Ok(run)
    }

    /// Resets the environment, observes S_0, chooses and sends A_0.
    fn open(agent: &'a mut Agent, env: &'a mut dyn AsyncEnv) -> Result<Run<'a>> {
        let mut obs = Observation::default();
        let c = agent.begin(env, &mut obs)?;
        let start = obs.time;
        Ok(Run {
            agent,
            env,
            obs,
            c,
            start,
        })
    }

    /// Observes S' and R (with the rewards polls took in since). At the
    /// episode's end, learns the last transition and returns None.
    fn observe(&mut self) -> Result<Option<f64>> {
        self.env.observe_into(&mut self.obs)?;
        let reward = self.obs.reward + std::mem::take(&mut self.c.carried);
        if self.obs.done() {
            let a = &mut *self.agent;
            a.controller
                .learn(&Transition::terminal(&self.c.x, self.c.a, reward))?;
            a.horde.step(&self.obs.sensors, self.obs.terminated)?;
            return Ok(None);
        }
        if self.obs.time.secs_since(self.start) > self.agent.params.episode_limit {
            return Err(Error::Order(
                "the episode ran past the agent's episode_limit",
            ));
        }
        Ok(Some(reward))
    }

    /// Chooses A' from S'; opens the cycle's record.
    fn choose(&mut self) -> Result<CycleRecord> {
        let t0 = Instant::now();
        let a = &mut *self.agent;
        a.control_features
            .active(&self.obs.sensors, &mut self.c.x_next);
        let action = a.controller.choose(&self.c.x_next)?;
        let choose_ns = ns(t0);
        let chosen = self.env.now();
        Ok(CycleRecord {
            observed: self.obs.time,
            chosen,
            acted: None,
            horde_start: chosen,
            horde_end: chosen,
            action,
            choose_ns,
            control_ns: 0,
            features_ns: 0,
            learn_ns: 0,
            interrupted: false,
        })
    }

    /// Sends A' to the environment.
    fn act(&mut self, rec: &mut CycleRecord) -> Result<()> {
        rec.acted = Some(self.env.act(rec.action)?);
        Ok(())
    }

    /// Whether S' is in another control state than the last decision's.
    fn situation_changed(&self) -> bool {
        self.obs.control_state != self.c.state
    }

    /// The control update on (S, A, R, S', A'), timed into `rec`.
    fn learn_control(&mut self, rec: &mut CycleRecord, reward: f64) -> Result<Instant> {
        let t_learn = Instant::now();
        let c = &self.c;
        self.agent
            .controller
            .learn(&Transition::new(&c.x, c.a, reward, &c.x_next, rec.action))?;
        rec.control_ns = ns(t_learn);
        rec.horde_start = self.env.now();
        Ok(t_learn)
    }

    /// Closes the learning step's record.
    fn learned(&mut self, rec: &mut CycleRecord, t_learn: Instant) {
        rec.horde_end = self.env.now();
        rec.features_ns = self.agent.horde.last_coding_ns();
        rec.learn_ns = ns(t_learn);
    }

    /// Learns: the control update, then the horde's step on S'.
    fn learn(&mut self, rec: &mut CycleRecord, reward: f64) -> Result<()> {
        let t_learn = self.learn_control(rec, reward)?;
        self.agent.horde.step(&self.obs.sensors, false)?;
        self.learned(rec, t_learn);
        Ok(())
    }

    /// Learns with the horde stepped block by block, polling the environment
    /// between blocks: the first poll that sees another control state than
    /// S' chooses and acts on it at once. Returns that decision, if any.
    fn learn_interruptibly(
        &mut self,
        rec: &mut CycleRecord,
        reward: f64,
    ) -> Result<Option<TakeOver>> {
        let t_learn = self.learn_control(rec, reward)?;
        let sensors = &self.obs.sensors;
        let poller = Poller::around(
            self.agent,
            self.env,
            self.obs.control_state,
            |horde, between| horde.step_interruptible(None, sensors, false, between),
        )?;
        let taken_over = poller.finish(&mut self.c)?;
        self.learned(rec, t_learn);
        Ok(taken_over)
    }

    /// Ends the cycle: S <- S', A <- A' (or the interruption's decision, which
    /// replaces this cycle's, never sent). Returns the cycle's record.
    fn advance(&mut self, mut rec: CycleRecord, taken_over: Option<TakeOver>) -> CycleRecord {
        let c = &mut self.c;
        match taken_over {
            Some(t) => {
                rec.interrupted = true;
                rec.action = t.action;
                rec.acted = Some(t.acted);
                c.x = t.x;
                c.a = t.action;
                c.state = t.state;
            }
            None => {
                std::mem::swap(&mut c.x, &mut c.x_next);
                c.a = rec.action;
                c.state = self.obs.control_state;
            }
        }
        rec
    }
}
