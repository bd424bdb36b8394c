//! A trial: every schedule with a learner and a task of its own, their
//! episodes interleaved round by round on one loaded agent.
//!
//! The machine a learning step runs on changes speed from one second to the
//! next (caches and memory shared with other work), so schedules run one
//! after another meet different machines. Interleaved, every round runs each
//! schedule's next episode in an order shuffled by the trial's seed, and the
//! schedules share the machine's moments as evenly as the episodes allow.
//! Each schedule's task and learner are seeded alike, so the orders still
//! meet the same onsets in the same episodes (common random numbers).

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::agent::{Agent, EpisodeRecord};
use crate::control::ControlLearner;
use crate::env::AsyncEnv;
use crate::error::{Error, Result};
use crate::schedule::Schedule;

/// What a trial tells as it runs: `episode` hears of each finished episode,
/// and `round`, after each round, is given the agent and every schedule's
/// episodes so far (to change the agent's load between rounds, say).
pub(crate) struct Watch<E, R> {
    /// Called with each finished episode.
    pub episode: E,
    /// Called after each round.
    pub round: R,
}

impl<E: FnMut(Schedule, &EpisodeRecord)>
    Watch<E, fn(&mut Agent, &[Vec<EpisodeRecord>]) -> Result<()>>
{
    /// A watch of the episodes alone.
    pub(crate) fn episodes(episode: E) -> Self {
        Watch {
            episode,
            round: |_, _| Ok(()),
        }
    }
}

/// Runs `episodes` episodes of every schedule of `schedules` on `agent`:
/// schedule `k` with the learner `learner(k)` on the task `task(k)`, round by
/// round in an order shuffled by `seed`, told to `watch`.
/// Returns each schedule's episodes, in the order of `schedules`.
pub(crate) fn interleaved(
    agent: &mut Agent,
    schedules: &[Schedule],
    episodes: usize,
    seed: u64,
    mut learner: impl FnMut(usize) -> Result<Box<dyn ControlLearner>>,
    mut task: impl FnMut(usize) -> Result<Box<dyn AsyncEnv>>,
    mut watch: Watch<
        impl FnMut(Schedule, &EpisodeRecord),
        impl FnMut(&mut Agent, &[Vec<EpisodeRecord>]) -> Result<()>,
    >,
) -> Result<Vec<Vec<EpisodeRecord>>> {
    let mut learners = (0..schedules.len())
        .map(|k| learner(k).map(Some))
        .collect::<Result<Vec<_>>>()?;
    if let Some(Some(first)) = learners.first() {
        let shape = (first.features(), first.actions());
        if learners
            .iter()
            .flatten()
            .any(|l| (l.features(), l.actions()) != shape)
        {
            return Err(Error::invalid(
                "trial",
                "the schedules' control learners differ in features or actions",
            ));
        }
    }
    let mut tasks = (0..schedules.len())
        .map(&mut task)
        .collect::<Result<Vec<_>>>()?;
    let mut out = vec![Vec::with_capacity(episodes); schedules.len()];
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x0bde);
    let mut order: Vec<usize> = (0..schedules.len()).collect();
    // The schedule whose learner is in the agent.
    let mut in_agent: Option<usize> = None;
    for _ in 0..episodes {
        order.shuffle(&mut rng);
        for &k in &order {
            if in_agent != Some(k) {
                let next = learners[k].take().expect("a learner out of the agent");
                match in_agent.replace(k) {
                    Some(j) => learners[j] = Some(agent.take_controller(next)),
                    None => agent.set_controller(next)?,
                }
            }
            agent.set_schedule(schedules[k]);
            let e = agent.run_episode(tasks[k].as_mut())?;
            (watch.episode)(schedules[k], &e);
            out[k].push(e);
        }
        (watch.round)(agent, &out)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::agent::AgentParams;
    use crate::clock::Clock;
    use crate::control::Transition;
    use crate::env::{ARM_SENSORS, EmergencyStop, EmergencyStopParams, STOP};
    use crate::experiment::{arm_preset, build_load, stop::flag_features};

    /// Always stops; logs (its schedule, how many episodes it has begun).
    struct Counter {
        k: usize,
        begun: usize,
        log: Arc<Mutex<Vec<(usize, usize)>>>,
    }

    impl ControlLearner for Counter {
        fn actions(&self) -> usize {
            2
        }
        fn features(&self) -> usize {
            2
        }
        fn start(&mut self) {
            self.begun += 1;
            self.log.lock().unwrap().push((self.k, self.begun));
        }
        fn choose(&mut self, _: &[u32]) -> Result<usize> {
            Ok(STOP)
        }
        fn greedy(&self, _: &[u32]) -> Result<usize> {
            Ok(STOP)
        }
        fn learn(&mut self, _: &Transition<'_>) -> Result<f64> {
            Ok(0.0)
        }
        fn weights(&self) -> &[f64] {
            &[]
        }
    }

    /// Each round's order of the schedules, the learners' log, and each
    /// schedule's onsets, of 3 schedules over 4 episodes seeded `seed`.
    #[allow(clippy::type_complexity)]
    fn run(seed: u64) -> (Vec<Vec<Schedule>>, Vec<(usize, usize)>, Vec<Vec<f64>>) {
        let schedules = [
            Schedule::Standard,
            Schedule::Reactive,
            Schedule::Interruptible,
        ];
        let horde = build_load(&arm_preset(), 10, 1).unwrap();
        let mut agent = Agent::new(
            Box::new(Counter {
                k: usize::MAX,
                begun: 0,
                log: Arc::default(),
            }),
            Box::new(flag_features(ARM_SENSORS.len())),
            horde,
            AgentParams::default(),
        )
        .unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut made = vec![0; schedules.len()];
        let mut heard = Vec::new();
        let mut rounds_seen = Vec::new();
        let eps = interleaved(
            &mut agent,
            &schedules,
            4,
            seed,
            |k| {
                made[k] += 1;
                Ok(Box::new(Counter {
                    k,
                    begun: 0,
                    log: log.clone(),
                }))
            },
            |_| {
                let p = EmergencyStopParams {
                    speed: 16.0,
                    onset_min: 0.01,
                    onset_max: 0.03,
                    seed,
                    ..EmergencyStopParams::default()
                };
                Ok(Box::new(EmergencyStop::new(p, Clock::new())?))
            },
            Watch {
                episode: |s, _: &EpisodeRecord| heard.push(s),
                round: |_: &mut Agent, eps: &[Vec<EpisodeRecord>]| {
                    rounds_seen.push(eps.iter().map(Vec::len).collect::<Vec<_>>());
                    Ok(())
                },
            },
        )
        .unwrap();
        assert_eq!(
            rounds_seen,
            (1..=4).map(|r| vec![r; 3]).collect::<Vec<_>>(),
            "after each round, every schedule's episodes of the rounds so far"
        );
        assert_eq!(made, [1, 1, 1], "one learner per schedule");
        for (s, e) in schedules.iter().zip(&eps) {
            assert_eq!(e.len(), 4);
            assert!(e.iter().all(|e| e.schedule == *s));
        }
        let onsets = eps
            .iter()
            .map(|e| {
                e.iter()
                    .map(|e| e.log.onset.unwrap().micros_since(e.log.start).round())
                    .collect()
            })
            .collect();
        let rounds = heard.chunks(3).map(<[_]>::to_vec).collect();
        let log = log.lock().unwrap().clone();
        (rounds, log, onsets)
    }

    #[test]
    fn every_round_runs_each_schedule_once_with_its_own_learner_and_task() {
        let (rounds, log, onsets) = run(7);
        for r in &rounds {
            let mut sorted = r.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), 3, "{rounds:?}");
        }
        // Each learner kept its state: it begins episodes 1, 2, 3, 4 in turn.
        for k in 0..3 {
            let begun: Vec<usize> = log.iter().filter(|e| e.0 == k).map(|e| e.1).collect();
            assert_eq!(begun, [1, 2, 3, 4], "{log:?}");
        }
        // The tasks are seeded alike and each runs on its own: the same onsets.
        assert_eq!(onsets[0], onsets[1]);
        assert_eq!(onsets[0], onsets[2]);
        // The order is shuffled by the seed, and by nothing else.
        let (again, _, _) = run(7);
        assert_eq!(rounds, again);
        let orders: Vec<Vec<Vec<Schedule>>> = (0..4).map(|s| run(s).0).collect();
        assert!(
            orders.iter().flatten().any(|r| r != &rounds[0]),
            "{orders:?}"
        );
    }
}
