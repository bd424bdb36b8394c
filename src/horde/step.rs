//! The horde's step: check and code the observation, evaluate every group's
//! signals, step the groups' blocks (in parallel, on this thread, or block by
//! block with a hook between) and the user-written demons, then the monitors.

use std::sync::atomic::Ordering::Relaxed;

use super::*;

impl Horde {
    /// Begins an episode (or the stream) at `observation`, without learning.
    ///
    /// Under [`SensorPolicy::Skip`] an observation with a NaN or infinite
    /// reading is skipped, and the next finite one begins the episode.
    pub fn start(&mut self, observation: &[f64]) -> Result<()> {
        self.start_interruptible(observation, &mut || {})
    }

    /// [`start`](Self::start) run block by block on this thread, calling
    /// `between` after each block of demons (see
    /// [`step_interruptible`](Self::step_interruptible)); the numbers are
    /// those of `start`.
    pub fn start_interruptible(
        &mut self,
        observation: &[f64],
        between: &mut dyn FnMut(),
    ) -> Result<()> {
        if !self.skip_nonfinite(observation)? {
            self.restart(observation, between)?;
        }
        self.observations += 1;
        Ok(())
    }

    /// Under [`SensorPolicy::Skip`], counts and skips an observation with a
    /// non-finite reading (returns true); a wrong length is an error under either policy.
    fn skip_nonfinite(&mut self, observation: &[f64]) -> Result<bool> {
        if self.sensor_policy != SensorPolicy::Skip {
            return Ok(false);
        }
        self.stream.check_length(observation)?;
        if first_nonfinite(observation).is_none() {
            return Ok(false);
        }
        self.skipped += 1;
        self.awaiting = true;
        Ok(true)
    }

    fn restart(&mut self, observation: &[f64], between: &mut dyn FnMut()) -> Result<()> {
        self.stream.next(observation)?;
        self.stream.advance(observation);
        let x = &self.stream.x;
        for g in &mut self.groups {
            g.start(&self.stream.cols, self.steps, between);
        }
        for (_, d) in &mut self.custom {
            d.start(x, observation);
            between();
        }
        for r in &mut self.rupee {
            r.start();
        }
        self.awaiting = false;
        self.gather();
        Ok(())
    }

    /// Learns from the transition to `observation`; `terminal` ends the episode
    /// there (every continuation is 0 on this step). After a terminal step call
    /// [`start`](Self::start) for the next episode, or keep stepping: the
    /// traces were reset by the zero continuation.
    ///
    /// The observation is checked first: a wrong length, a NaN or infinite
    /// reading (under the default [`SensorPolicy::Reject`]), or a
    /// state-dependent gamma or lambda outside [0, 1] refuses the step with
    /// an error and changes nothing. Under [`SensorPolicy::Skip`] a NaN or
    /// infinite reading skips the step instead, and the next finite
    /// observation begins a new episode without learning.
    pub fn step(&mut self, observation: &[f64], terminal: bool) -> Result<()> {
        self.learn(None, observation, terminal)
    }

    /// [`step`](Self::step) with the action the agent took at S_t and its
    /// behaviour probability mu(A_t | S_t), which off-policy demons need.
    pub fn step_after(
        &mut self,
        taken: ActionTaken,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        taken.validate()?;
        self.learn(Some(taken), observation, terminal)
    }

    /// [`step_after`](Self::step_after) (or [`step`](Self::step) with `taken` None)
    /// run block by block on this thread, calling `between` after each block
    /// of demons: the hook of an agent that must be able to act in the middle
    /// of its learning step. Blocks are independent, so the numbers are those
    /// of an uninterrupted step.
    pub fn step_interruptible(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
        between: &mut dyn FnMut(),
    ) -> Result<()> {
        if let Some(t) = taken {
            t.validate()?;
        }
        self.learn_with(taken, observation, terminal, Some(between), None)
    }

    /// [`step`](Self::step) run on this thread block after block, adding the
    /// time of each part of the step to `phases` (see [`StepPhases`]): the
    /// numbers are those of any other step; the clock reads cost a little.
    pub fn step_timed(
        &mut self,
        observation: &[f64],
        terminal: bool,
        phases: &StepPhases,
    ) -> Result<()> {
        self.learn_with(None, observation, terminal, None, Some(phases))
    }

    fn learn(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
    ) -> Result<()> {
        self.learn_with(taken, observation, terminal, None, None)
    }

    fn learn_with(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
        between: Option<&mut dyn FnMut()>,
        phases: Option<&StepPhases>,
    ) -> Result<()> {
        let began = std::time::Instant::now();
        if !self.awaiting {
            self.stream.check_started()?;
        }
        if self.skip_nonfinite(observation)? {
            self.observations += 1;
            return Ok(());
        }
        if self.awaiting {
            self.restart(observation, between.unwrap_or(&mut || {}))?;
            self.observations += 1;
            return Ok(());
        }
        // Only a step whose blocks go to the pool wakes it (one stepped block
        // by block, or timed part by part, stays on this thread).
        if self.runs_parallel() && between.is_none() && phases.is_none() {
            dispatch::wake(self.pool.as_ref());
        }
        let coding = std::time::Instant::now();
        self.stream.next(observation)?;
        self.coding_ns = coding.elapsed().as_nanos() as u64;
        if self.actions > 0 {
            let Some(taken) = taken else {
                return Err(Error::invalid(
                    "step",
                    "a horde with control demons needs the action taken and its behaviour probability (use step_after)",
                ));
            };
            control::check_action(self.actions, taken.action)?;
        }
        let mut clock = std::time::Instant::now();
        self.evaluate_signals(observation, terminal, taken)?;
        if let Some(p) = phases {
            p.coding.fetch_add(self.coding_ns, Relaxed);
            p.lap(&mut clock, |p| &p.planning);
        }
        // Nothing has changed so far; from here the step cannot fail.
        self.run_demons(taken, observation, terminal, between, phases);
        clock = std::time::Instant::now();
        self.update_monitors();
        self.stream.advance(observation);
        self.gather();
        self.steps += 1;
        self.observations += 1;
        if let Some(p) = phases {
            p.lap(&mut clock, |p| &p.others);
            p.total
                .fetch_add(began.elapsed().as_nanos() as u64, Relaxed);
            p.steps.fetch_add(1, Relaxed);
        }
        Ok(())
    }

    /// Every group's rho_t, gamma and lambda for this step, checked.
    pub(super) fn evaluate_signals(
        &mut self,
        observation: &[f64],
        terminal: bool,
        taken: Option<ActionTaken>,
    ) -> Result<()> {
        self.signals.clear();
        for (k, g) in self.groups.iter().enumerate() {
            let values = g
                .key
                .policy
                .control_demon()
                .and_then(|id| match self.slots[id] {
                    Slot::Custom(k) => self.custom[k].1.action_values(),
                    Slot::Batched { .. } => None,
                });
            let s = g.signals(
                &self.stream.observation,
                observation,
                terminal,
                taken,
                values,
            )?;
            check_signal("gamma", || format!("group {k}"), s.gamma)?;
            check_signal("lambda", || format!("group {k}"), s.lambda)?;
            self.signals.push(s);
        }
        Ok(())
    }

    /// Steps every group (each plans its step, then its blocks run) and
    /// every user-written demon: in parallel, on this thread, or one block
    /// at a time with `between` called after each.
    fn run_demons(
        &mut self,
        taken: Option<ActionTaken>,
        observation: &[f64],
        terminal: bool,
        between: Option<&mut dyn FnMut()>,
        phases: Option<&StepPhases>,
    ) {
        // The groups' runs read which columns change.
        let runs = !self.groups.is_empty();
        if runs {
            self.stream.find_changes();
        }
        // The groups work in weight columns; user demons see feature indices.
        let (cols, cols_next) = (&self.stream.cols, &self.stream.cols_next);
        let input = StepInput {
            x: cols,
            x_next: cols_next,
            change: runs.then(|| self.stream.change()),
            active_now: self.stream.x.len(),
            observation,
            step: self.steps,
            ude_rate: self.ude_rate,
            phases,
        };
        let experience = Experience {
            x_t: &self.stream.x,
            x_tp1: &self.stream.x_next,
            observation_t: &self.stream.observation,
            observation,
            terminal,
            taken,
        };
        let parallel = self.runs_parallel();
        let (groups, custom, signals) = (&mut self.groups, &mut self.custom, &self.signals);
        if let Some(phases) = phases {
            for (g, &sig) in groups.iter_mut().zip(signals) {
                let mut clock = std::time::Instant::now();
                let (view, blocks) = g.plan(cols, cols_next, input.change, sig);
                phases.lap(&mut clock, |p| &p.planning);
                // Each block adds the time of its own parts.
                blocks.iter_mut().for_each(|b| b.step(&view, &input));
            }
            let mut clock = std::time::Instant::now();
            for (_, d) in custom.iter_mut() {
                d.update(&experience);
            }
            phases.lap(&mut clock, |p| &p.others);
        } else if let Some(between) = between {
            for (g, &sig) in groups.iter_mut().zip(signals) {
                let (view, blocks) = g.plan(cols, cols_next, input.change, sig);
                for b in blocks {
                    b.step(&view, &input);
                    between();
                }
            }
            for (_, d) in custom.iter_mut() {
                d.update(&experience);
                between();
            }
        } else if parallel {
            let pool = self.pool.as_ref();
            let x = (&cols[..], &cols_next[..]);
            dispatch::step_parallel(pool, groups, signals, x, custom, &input, &experience);
        } else {
            for (g, &sig) in groups.iter_mut().zip(signals) {
                let (view, blocks) = g.plan(cols, cols_next, input.change, sig);
                blocks.iter_mut().for_each(|b| b.step(&view, &input));
            }
            for (_, d) in custom.iter_mut() {
                d.update(&experience);
            }
        }
    }

    /// Feeds each RUPEE monitor its demon's TD error (a frozen demon's monitor waits).
    fn update_monitors(&mut self) {
        for r in &mut self.rupee {
            let Slot::Batched { group, block, slot } = self.slots[r.demon] else {
                continue;
            };
            let b = &self.groups[group].blocks[block];
            if b.nonfinite[slot].is_some() {
                continue; // a frozen demon learns nothing, and its monitor with it
            }
            let sig = self.signals[r.group];
            let alpha = b.alpha_at(slot, self.stream.x.len());
            r.update(
                &self.stream.x,
                b.delta[slot],
                alpha,
                sig.rho,
                sig.gamma,
                sig.lambda,
            );
        }
    }

    pub(crate) fn gather(&mut self) {
        for g in &self.groups {
            for b in &g.blocks {
                for (&id, &v) in b.ids.iter().zip(&b.v) {
                    self.predictions[id] = v;
                }
            }
        }
        for (id, d) in &self.custom {
            self.predictions[*id] = d.prediction();
        }
    }
}
