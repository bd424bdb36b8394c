//! Where a step's time goes: nanoseconds per part of the step, summed over
//! the steps and blocks of a timed pass ([`Horde::step_timed`]). The parts
//! are atomics, so blocks add to them from any thread; the step reads the
//! clock only when it is given a set to fill.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use serde::Serialize;

/// Nanoseconds spent in each part of the step, summed.
#[derive(Debug, Default)]
pub struct StepPhases {
    /// Checking and tile coding the observation.
    pub coding: AtomicU64,
    /// Evaluating the groups' signals and planning their steps (the shared traces).
    pub planning: AtomicU64,
    /// The deferred trace's bookkeeping in the blocks: catching columns up
    /// to the open epoch, closing epochs, folding.
    pub epochs: AtomicU64,
    /// Pass 1: the predictions (vertical sums of the active columns).
    pub pass1: AtomicU64,
    /// Per demon: TD errors, containment, update coefficients.
    pub per_demon: AtomicU64,
    /// Pass 2: the weight updates.
    pub pass2: AtomicU64,
    /// User-written and control demons, RUPEE monitors, and gathering the predictions.
    pub others: AtomicU64,
    /// The whole timed steps.
    pub total: AtomicU64,
    /// Steps timed.
    pub steps: AtomicU64,
}

/// [`StepPhases`] as mean microseconds per step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PhaseMeans {
    /// See [`StepPhases::coding`].
    pub coding_us: f64,
    /// See [`StepPhases::planning`].
    pub planning_us: f64,
    /// See [`StepPhases::epochs`].
    pub epochs_us: f64,
    /// See [`StepPhases::pass1`].
    pub pass1_us: f64,
    /// See [`StepPhases::per_demon`].
    pub per_demon_us: f64,
    /// See [`StepPhases::pass2`].
    pub pass2_us: f64,
    /// See [`StepPhases::others`].
    pub others_us: f64,
    /// What the timed pass spent outside the parts above (the loop, gathering predictions).
    pub rest_us: f64,
    /// The whole timed step.
    pub total_us: f64,
}

impl StepPhases {
    /// Adds the time since `*since` to `part` and restarts the clock.
    pub(crate) fn lap(&self, since: &mut Instant, part: fn(&StepPhases) -> &AtomicU64) {
        let now = Instant::now();
        part(self).fetch_add(
            now.duration_since(*since).as_nanos() as u64,
            Ordering::Relaxed,
        );
        *since = now;
    }

    /// Mean microseconds per timed step of each part.
    pub fn means(&self) -> PhaseMeans {
        let steps = self.steps.load(Ordering::Relaxed).max(1) as f64;
        let us = |a: &AtomicU64| a.load(Ordering::Relaxed) as f64 / 1e3 / steps;
        let parts = [
            us(&self.coding),
            us(&self.planning),
            us(&self.epochs),
            us(&self.pass1),
            us(&self.per_demon),
            us(&self.pass2),
            us(&self.others),
        ];
        let total = us(&self.total);
        PhaseMeans {
            coding_us: parts[0],
            planning_us: parts[1],
            epochs_us: parts[2],
            pass1_us: parts[3],
            per_demon_us: parts[4],
            pass2_us: parts[5],
            others_us: parts[6],
            rest_us: (total - parts.iter().sum::<f64>()).max(0.0),
            total_us: total,
        }
    }
}
