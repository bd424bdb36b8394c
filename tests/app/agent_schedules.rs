//! The agent's loop orders: equivalent in discrete time, ordered as promised
//! on the wall clock, learning the stop task, and accounting for every
//! transition. Orders are checked on event logs, never on durations.

use horde::agent::{Agent, AgentParams};
use horde::clock::Clock;
use horde::control::{ControlLearner, ControlParams, Policy, SarsaLambda};
use horde::env::{
    ARM_SENSORS, EMERGENCY, EmergencyStop, EmergencyStopParams, MOVE, NORMAL, STOP,
    SyncEmergencyStop, SyncEmergencyStopParams,
};
use horde::experiment::{arm_preset, build_load};
use horde::features::OneHot;
use horde::schedule::Schedule;

fn flag() -> Box<OneHot> {
    Box::new(OneHot {
        sensor: 0,
        states: 2,
        sensors: ARM_SENSORS.len(),
    })
}

fn agent(schedule: Schedule, demons: usize, control: ControlParams, period: f64) -> Agent {
    let horde = build_load(&arm_preset(), demons, 1).unwrap();
    let params = AgentParams {
        schedule,
        control_period: period,
        ..AgentParams::default()
    };
    Agent::new(
        Box::new(SarsaLambda::new(2, 2, control).unwrap()),
        flag(),
        horde,
        params,
    )
    .unwrap()
}

/// A quick arm: the range takes 150 ms, the onset comes 30 to 80 ms after the reset.
fn quick_arm(seed: u64) -> EmergencyStop {
    let p = EmergencyStopParams {
        speed: 16.0,
        onset_min: 0.03,
        onset_max: 0.08,
        seed,
        ..EmergencyStopParams::default()
    };
    EmergencyStop::new(p, Clock::new()).unwrap()
}

#[test]
fn standard_and_reactive_sarsa_choose_the_same_actions_and_end_with_identical_weights_in_discrete_time()
 {
    let control = ControlParams {
        policy: Policy::EpsilonGreedy(0.1),
        seed: 7,
        ..ControlParams::default()
    };
    let run = |schedule| {
        let mut a = agent(schedule, 300, control, 1e-3);
        let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(3)).unwrap();
        let actions: Vec<Vec<usize>> = (0..40)
            .map(|_| a.run_sync_episode(&mut env).unwrap().actions)
            .collect();
        let w: Vec<u64> = a
            .controller()
            .weights()
            .iter()
            .map(|w| w.to_bits())
            .collect();
        let h: Vec<u64> = (0..300)
            .flat_map(|i| a.horde().weights(a.horde().id(i).unwrap()).unwrap())
            .map(f64::to_bits)
            .collect();
        (actions, w, h)
    };
    let (standard, reactive) = (run(Schedule::Standard), run(Schedule::Reactive));
    assert!(
        standard.0.iter().map(Vec::len).sum::<usize>() > 500,
        "the episodes had substance"
    );
    assert_eq!(standard.0, reactive.0, "the same actions");
    assert!(standard.1 == reactive.1, "bit-identical control weights");
    assert!(standard.2 == reactive.2, "bit-identical horde weights");
}

#[test]
fn reactive_acts_before_the_horde_update_and_standard_after_it() {
    for schedule in [Schedule::Standard, Schedule::Reactive] {
        let mut a = agent(schedule, 2_000, ControlParams::default(), 1e-3);
        let mut env = quick_arm(1);
        for _ in 0..3 {
            let e = a.run_episode(&mut env).unwrap();
            assert!(!e.cycles.is_empty());
            for c in &e.cycles {
                let acted = c.acted.expect("every cycle acts");
                assert!(c.observed <= c.chosen && c.horde_start < c.horde_end);
                match schedule {
                    Schedule::Reactive => assert!(acted <= c.horde_start, "{c:?}"),
                    _ => assert!(acted >= c.horde_end, "{c:?}"),
                }
            }
        }
    }
}

/// On the synchronous stop task (the paper's greedy SARSA(lambda), gamma 0.9,
/// lambda 0.9, alpha 0.1). On the wall-clock task the cost between the onset and
/// the first observation of it falls on whichever Normal action was in effect,
/// so Normal's two values stay noisy there; Emergency's are not.
#[test]
fn standard_and_reactive_sarsa_learn_to_move_in_normal_and_stop_in_emergency() {
    for schedule in [Schedule::Standard, Schedule::Reactive] {
        let mut a = agent(schedule, 500, ControlParams::default(), 1e-3);
        let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(2)).unwrap();
        let episodes: Vec<_> = (0..20)
            .map(|_| a.run_sync_episode(&mut env).unwrap())
            .collect();
        let c: &dyn ControlLearner = a.controller();
        assert_eq!(
            c.greedy(&[NORMAL]).unwrap(),
            MOVE,
            "{schedule}: move in Normal"
        );
        assert_eq!(
            c.greedy(&[EMERGENCY]).unwrap(),
            STOP,
            "{schedule}: stop in Emergency"
        );
        assert!(
            episodes.iter().rev().take(10).all(|e| e.reward == 0.0),
            "{schedule}: optimal at the end"
        );
    }
    // On the wall clock, with a learning step of about a millisecond, both
    // orders stop every episode once trained (which of Emergency's two values
    // is ahead still alternates there: each episode updates one of them by a
    // cost of about one cycle, so they separate only slowly).
    for schedule in [Schedule::Standard, Schedule::Reactive] {
        let mut a = agent(schedule, 15_000, ControlParams::default(), 1e-3);
        let mut env = quick_arm(2);
        let episodes: Vec<_> = (0..20).map(|_| a.run_episode(&mut env).unwrap()).collect();
        assert!(
            episodes
                .iter()
                .rev()
                .take(10)
                .all(|e| !e.failed_stop && e.reaction.is_some()),
            "{schedule}: every late episode stops after the onset"
        );
    }
}

#[test]
fn interruptible_learns_every_transition_once_and_reacts_within_the_step() {
    let mut a = agent(
        Schedule::Interruptible,
        20_000,
        ControlParams::default(),
        1e-3,
    );
    let mut env = quick_arm(3);
    let mut interrupted = 0;
    for _ in 0..8 {
        let e = a.run_episode(&mut env).unwrap();
        // One horde step per cycle, plus the terminal transition; none twice.
        assert_eq!(e.horde_steps, e.cycle_count + 1);
        interrupted += e.cycles.iter().filter(|c| c.interrupted).count();
    }
    assert!(
        interrupted > 0,
        "the emergency came during a learning step at least once"
    );
}

#[test]
fn concurrent_horde_learns_every_transition_when_it_keeps_up_and_accounts_for_skips_when_not() {
    // Keeping up: a small horde (microseconds a step) and an actor cycling
    // every 20 ms, so only a thread stalled for 20 ms could make it skip.
    let mut a = agent(Schedule::Concurrent, 50, ControlParams::default(), 2e-2);
    let mut env = quick_arm(4);
    for _ in 0..3 {
        let e = a.run_episode(&mut env).unwrap();
        assert_eq!(e.lag.skipped, 0);
        assert_eq!(e.lag.learned, e.cycle_count + 1);
    }
    // Falling behind: a horde step far longer than the control period.
    let mut a = agent(Schedule::Concurrent, 60_000, ControlParams::default(), 1e-4);
    let mut env = quick_arm(5);
    let mut skipped = 0;
    for _ in 0..3 {
        let e = a.run_episode(&mut env).unwrap();
        assert_eq!(e.lag.learned + e.lag.skipped, e.cycle_count + 1);
        skipped += e.lag.skipped;
    }
    assert!(skipped > 0, "the horde could not keep up and skipped");
}
