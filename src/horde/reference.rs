//! The plain per-demon horde: every demon its own trace and weights, one after another.
//!
//! It is what the batched [`Horde`](super::Horde) must match, and the baseline
//! its speed is measured against. Nothing here is shared or parallel.

use super::DemonSpec;
use super::custom::{Demon, Experience, PlainDemon};
use super::stream::{FeatureStream, check_signal};
use crate::error::Result;
use crate::features::FeatureMap;
use crate::question::ActionTaken;

/// A horde of [`PlainDemon`]s stepped one by one.
pub struct ReferenceHorde {
    stream: FeatureStream,
    demons: Vec<PlainDemon>,
    predictions: Vec<f64>,
}

impl ReferenceHorde {
    /// A reference horde over `features` with the given demons (validated).
    pub fn new(features: impl FeatureMap + 'static, specs: Vec<DemonSpec>) -> Result<Self> {
        let sensors = features.sensors();
        let n = features.len();
        let demons = specs
            .into_iter()
            .enumerate()
            .map(|(i, s)| {
                s.validate(i, sensors)?;
                PlainDemon::new(s, n)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(ReferenceHorde {
            stream: FeatureStream::new(Box::new(features)),
            predictions: vec![0.0; demons.len()],
            demons,
        })
    }

    /// Begins an episode at `observation`.
    pub fn start(&mut self, observation: &[f64]) -> Result<()> {
        self.stream.next(observation)?;
        self.stream.advance(observation);
        for (p, d) in self.predictions.iter_mut().zip(&mut self.demons) {
            d.start(&self.stream.x, observation);
            *p = d.prediction();
        }
        Ok(())
    }

    /// Learns from the transition to `observation`; `terminal` ends the episode there.
    pub fn step(&mut self, observation: &[f64], terminal: bool) -> Result<()> {
        self.learn(None, observation, terminal)
    }

    /// [`step`](Self::step) for off-policy demons: `taken` is the action at S_t and mu(A_t | S_t).
    pub fn step_after(
        &mut self,
        taken: ActionTaken,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        taken.validate()?;
        self.learn(Some(taken), observation, terminal)
    }

    fn learn(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        self.stream.check_started()?;
        self.stream.next(observation)?;
        for d in &self.demons {
            let q = &d.spec().question;
            let owner = || d.name().to_string();
            check_signal("gamma", owner, q.continuation.eval(observation))?;
            check_signal("lambda", owner, d.spec().answer.lambda.eval(observation))?;
            q.policy.ratio(&self.stream.observation, taken, None)?;
        }
        let t = Experience {
            x_t: &self.stream.x,
            x_tp1: &self.stream.x_next,
            observation_t: &self.stream.observation,
            observation,
            terminal,
            taken,
        };
        for (p, d) in self.predictions.iter_mut().zip(&mut self.demons) {
            d.update(&t);
            *p = d.prediction();
        }
        self.stream.advance(observation);
        Ok(())
    }

    /// Every demon's prediction for the latest observation, in the order given.
    pub fn predictions(&self) -> &[f64] {
        &self.predictions
    }

    /// The demons.
    pub fn demons(&self) -> &[PlainDemon] {
        &self.demons
    }
}
