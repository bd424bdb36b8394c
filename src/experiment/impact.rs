//! Experiment 2: impact prevention with simulated participants.
//!
//! Per participant: 10 training episodes under the hard-wired controller
//! (the participant calibrates their timing to it), then test episodes, an
//! equal number per algorithm in a seeded random order, with the control
//! learners trained beforehand on a task of their own ("previously learned").
//! The hard-wired controller acts before its learning step, which runs all
//! the same, so every condition carries the same load.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::agent::{Agent, AgentParams, EpisodeRecord};
use crate::clock::Clock;
use crate::control::{ControlLearner, ControlParams, HardWired, SarsaLambda};
use crate::env::{EMERGENCY, ImpactParams, ImpactPrevention, MOVE, STOP};
use crate::error::Result;
use crate::preset::Preset;
use crate::schedule::Schedule;

use super::record::{self, EpisodeRow, Place, ScheduleSummary, summarise};
use super::stop::flag_features;
use super::unit::{Experiment, trial_seed};
use super::{Padded, build_load};

/// What `horde impact` runs.
#[derive(Clone, Debug)]
pub struct ImpactOptions {
    /// The learning agents' schedules.
    pub schedules: Vec<Schedule>,
    /// Demons in the load.
    pub demons: usize,
    /// Simulated participants (the paper's 4).
    pub participants: usize,
    /// Test episodes per algorithm and participant (the paper's 20).
    pub episodes: usize,
    /// Seed.
    pub seed: u64,
    /// Threads of the horde's step.
    pub threads: usize,
    /// The demons of the load (over the arm's five sensors; see below).
    pub preset: Preset,
    /// The task.
    pub task: ImpactParams,
    /// The agent's loop parameters.
    pub agent: AgentParams,
    /// The control learners.
    pub control: ControlParams,
}

impl ImpactOptions {
    /// The paper's protocol with the given load.
    pub fn new(demons: usize, preset: Preset) -> Self {
        ImpactOptions {
            schedules: vec![Schedule::Standard, Schedule::Reactive],
            demons,
            participants: 4,
            episodes: 20,
            seed: 1,
            threads: 1,
            preset,
            task: ImpactParams::default(),
            agent: AgentParams::default(),
            control: ControlParams::default(),
        }
    }
}

/// Episodes each learner practises on a task of its own before the test
/// (greedy SARSA learns the stop in its first one or two).
const PRACTICE: usize = 3;

/// The condition of a test episode.
#[derive(Clone, Copy)]
enum Condition {
    HardWired,
    Learner(usize),
}

/// The conditions' names: `hard_wired`, then each schedule's.
pub(crate) fn condition_names(schedules: &[Schedule]) -> Vec<String> {
    std::iter::once("hard_wired".to_string())
        .chain(schedules.iter().map(|s| s.name().to_string()))
        .collect()
}

/// One simulated participant, seeded by `seed`: training under the
/// hard-wired controller, learners that practised on a task of their own,
/// then `test_episodes` per condition in an order shuffled by the seed. The
/// agent's control features are the flag over `sensors`; returns each
/// condition's test episodes, the hard-wired one first.
#[allow(clippy::too_many_arguments)]
pub(crate) fn impact_participant(
    agent: &mut Agent,
    schedules: &[Schedule],
    test_episodes: usize,
    task: &ImpactParams,
    control: ControlParams,
    sensors: usize,
    seed: u64,
    mut progress: impl FnMut(&str, &EpisodeRecord),
) -> Result<Vec<Vec<EpisodeRecord>>> {
    let names = condition_names(schedules);
    let hard = HardWired::new(2, 2, EMERGENCY, STOP, MOVE)?;
    let mut episodes: Vec<Vec<EpisodeRecord>> = vec![Vec::new(); names.len()];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x0bde);
    let mut env = Padded::new(
        ImpactPrevention::new(
            ImpactParams {
                seed,
                ..task.clone()
            },
            Clock::new(),
        )?,
        sensors,
    );
    // Training: the participant calibrates to the hard-wired controller.
    agent.set_controller(Box::new(hard.clone()))?;
    agent.set_schedule(Schedule::Reactive);
    for _ in 0..task.training_episodes {
        agent.run_episode(&mut env)?;
    }
    // The learners, trained beforehand on a task of their own.
    let mut learners: Vec<Box<dyn ControlLearner>> = Vec::new();
    for (k, &schedule) in schedules.iter().enumerate() {
        let control = ControlParams {
            seed: seed + k as u64,
            ..control
        };
        agent.set_controller(Box::new(SarsaLambda::new(2, 2, control)?))?;
        agent.set_schedule(schedule);
        let mut practice = Padded::new(
            ImpactPrevention::new(
                ImpactParams {
                    seed: seed ^ 0x5eed,
                    training_episodes: 0,
                    ..task.clone()
                },
                Clock::new(),
            )?,
            sensors,
        );
        for _ in 0..PRACTICE {
            agent.run_episode(&mut practice)?;
        }
        learners.push(agent.take_controller(Box::new(hard.clone())));
    }
    let mut order: Vec<Condition> = (0..test_episodes)
        .flat_map(|_| {
            std::iter::once(Condition::HardWired)
                .chain((0..schedules.len()).map(Condition::Learner))
        })
        .collect();
    order.shuffle(&mut rng);
    for condition in order {
        let (k, schedule) = match condition {
            Condition::HardWired => {
                agent.set_controller(Box::new(hard.clone()))?;
                (0, Schedule::Reactive)
            }
            Condition::Learner(i) => {
                let learner = std::mem::replace(&mut learners[i], Box::new(hard.clone()));
                agent.set_controller(learner)?;
                (i + 1, schedules[i])
            }
        };
        agent.set_schedule(schedule);
        let e = agent.run_episode(&mut env)?;
        progress(&names[k], &e);
        episodes[k].push(e);
        if let Condition::Learner(i) = condition {
            learners[i] = agent.take_controller(Box::new(hard.clone()));
        }
    }
    Ok(episodes)
}

/// Runs Experiment 2: the hard-wired condition first in the summaries, then each schedule.
pub fn run_impact(
    opts: &ImpactOptions,
    mut progress: impl FnMut(&str, &EpisodeRecord),
) -> Result<ImpactRun> {
    opts.task.validate()?;
    // The load's preset is over the arm's five sensors; the impact task has
    // three, so it learns from them padded with zeros for load and temperature.
    let horde = build_load(&opts.preset, opts.demons, opts.threads)?;
    let sensors = opts.preset.sensors.len();
    let mut agent = Agent::new(
        Box::new(HardWired::new(2, 2, EMERGENCY, STOP, MOVE)?),
        Box::new(flag_features(sensors)),
        horde,
        opts.agent,
    )?;
    let names = condition_names(&opts.schedules);
    let mut episodes: Vec<Vec<EpisodeRecord>> = vec![Vec::new(); names.len()];
    let mut rows: Vec<Vec<EpisodeRow>> = vec![Vec::new(); names.len()];
    for p in 0..opts.participants {
        let seed = trial_seed(opts.seed, Experiment::Exp2, p);
        let per = impact_participant(
            &mut agent,
            &opts.schedules,
            opts.episodes,
            &opts.task,
            opts.control,
            sensors,
            seed,
            &mut progress,
        )?;
        for (k, eps) in per.into_iter().enumerate() {
            let place = Place {
                experiment: Experiment::Exp2,
                target_ms: None,
                trial: p,
                condition: &names[k],
                episode: 0,
                scored: true,
            };
            rows[k].extend(record::rows(
                place,
                &eps,
                eps.len(),
                Some(opts.task.reward_from),
            ));
            episodes[k].extend(eps);
        }
    }
    let summaries = names
        .iter()
        .zip(&rows)
        .map(|(n, r)| summarise(n, opts.demons, &r.iter().collect::<Vec<_>>()))
        .collect();
    Ok(ImpactRun {
        summaries,
        episodes: names.into_iter().zip(episodes).collect(),
    })
}

/// What Experiment 2 produced.
#[derive(Clone, Debug)]
pub struct ImpactRun {
    /// One summary per condition, the hard-wired control first.
    pub summaries: Vec<ScheduleSummary>,
    /// Per condition, its test episodes.
    pub episodes: Vec<(String, Vec<EpisodeRecord>)>,
}
