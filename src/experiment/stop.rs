//! Experiment 1: the emergency stop, trials of every schedule's episodes interleaved.

use crate::agent::{Agent, AgentParams, EpisodeRecord};
use crate::clock::Clock;
use crate::control::{ControlParams, SarsaLambda};
use crate::env::{ARM_SENSORS, EmergencyStop, EmergencyStopParams};
use crate::error::Result;
use crate::features::OneHot;
use crate::preset::Preset;
use crate::schedule::Schedule;

use super::build_load;
use super::record::{self, EpisodeRow, Place, ScheduleSummary, summarise};
use super::trial::{Watch, interleaved};
use super::unit::{Experiment, trial_seed};

/// What `horde stop` runs.
#[derive(Clone, Debug)]
pub struct StopOptions {
    /// Schedules to compare.
    pub schedules: Vec<Schedule>,
    /// Demons in the learning-step load.
    pub demons: usize,
    /// Trials (a fresh control learner and task for every schedule in each).
    pub trials: usize,
    /// Episodes per trial.
    pub episodes: usize,
    /// The trial's last episodes that are scored.
    pub scored_last: usize,
    /// Seed of the tasks and learners.
    pub seed: u64,
    /// Threads of the horde's step (1: the paper's single-threaded agent).
    pub threads: usize,
    /// The demons of the load.
    pub preset: Preset,
    /// The task.
    pub task: EmergencyStopParams,
    /// The agent's loop parameters (its schedule is set per run).
    pub agent: AgentParams,
    /// The control learner (the paper's SARSA(lambda): gamma 0.9, lambda 0.9, alpha 0.1, greedy).
    pub control: ControlParams,
}

impl StopOptions {
    /// The paper's settings with the given load.
    pub fn new(demons: usize, preset: Preset) -> Self {
        StopOptions {
            schedules: Schedule::ALL.to_vec(),
            demons,
            trials: 3,
            episodes: 20,
            scored_last: 10,
            seed: 1,
            threads: 1,
            preset,
            task: EmergencyStopParams::default(),
            agent: AgentParams::default(),
            control: ControlParams::default(),
        }
    }
}

/// The control learner's features: the one-hot emergency flag, as in the paper.
pub(super) fn flag_features(sensors: usize) -> OneHot {
    OneHot {
        sensor: 0,
        states: 2,
        sensors,
    }
}

/// One trial: every schedule of `schedules` with a fresh control learner
/// and a fresh task, all seeded by `seed`, for `episodes` episodes each,
/// interleaved round by round, told to `watch`. Returns each schedule's
/// episodes.
pub(crate) fn stop_trial(
    agent: &mut Agent,
    schedules: &[Schedule],
    episodes: usize,
    seed: u64,
    task: &EmergencyStopParams,
    control: ControlParams,
    watch: Watch<
        impl FnMut(Schedule, &EpisodeRecord),
        impl FnMut(&mut Agent, &[Vec<EpisodeRecord>]) -> Result<()>,
    >,
) -> Result<Vec<Vec<EpisodeRecord>>> {
    interleaved(
        agent,
        schedules,
        episodes,
        seed,
        |_| {
            Ok(Box::new(SarsaLambda::new(
                2,
                2,
                ControlParams { seed, ..control },
            )?))
        },
        |_| {
            let task = EmergencyStopParams {
                seed,
                ..task.clone()
            };
            Ok(Box::new(EmergencyStop::new(task, Clock::new())?))
        },
        watch,
    )
}

/// Runs Experiment 1; `progress` hears of every finished episode.
pub fn run_stop(
    opts: &StopOptions,
    mut progress: impl FnMut(Schedule, &EpisodeRecord),
) -> Result<StopRun> {
    opts.task.validate()?;
    let horde = build_load(&opts.preset, opts.demons, opts.threads)?;
    let controller = SarsaLambda::new(2, 2, opts.control)?;
    let mut agent = Agent::new(
        Box::new(controller),
        Box::new(flag_features(ARM_SENSORS.len())),
        horde,
        opts.agent,
    )?;
    let mut per_schedule = vec![Vec::new(); opts.schedules.len()];
    for trial in 0..opts.trials {
        let seed = trial_seed(opts.seed, Experiment::Exp1, trial);
        let episodes = stop_trial(
            &mut agent,
            &opts.schedules,
            opts.episodes,
            seed,
            &opts.task,
            opts.control,
            Watch::episodes(&mut progress),
        )?;
        for (all, eps) in per_schedule.iter_mut().zip(episodes) {
            all.push(eps);
        }
    }
    let mut summaries = Vec::new();
    for (&schedule, trials) in opts.schedules.iter().zip(&per_schedule) {
        let mut rows = Vec::new();
        for (trial, episodes) in trials.iter().enumerate() {
            let place = Place {
                experiment: Experiment::Exp1,
                target_ms: None,
                trial,
                condition: schedule.name(),
                episode: 0,
                scored: true,
            };
            rows.extend(record::rows(
                place,
                episodes,
                opts.scored_last,
                Some(opts.task.reward_from),
            ));
        }
        let refs: Vec<&EpisodeRow> = rows.iter().collect();
        summaries.push(summarise(schedule.name(), opts.demons, &refs));
    }
    Ok(StopRun {
        summaries,
        trials: opts.schedules.iter().copied().zip(per_schedule).collect(),
    })
}

/// What Experiment 1 produced.
#[derive(Clone, Debug)]
pub struct StopRun {
    /// One summary per schedule, over each trial's last `scored_last` episodes.
    pub summaries: Vec<ScheduleSummary>,
    /// Per schedule, its trials' episodes.
    pub trials: Vec<(Schedule, Vec<Vec<EpisodeRecord>>)>,
}
