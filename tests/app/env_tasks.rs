//! The tasks behave as documented: state as a function of time, onsets in
//! their window, reward accounting that adds up, reaction-time records that
//! split exactly, determinism by seed, and each task's outcomes.
//!
//! Every test but one drives the environments with a `ManualClock`, so the
//! numbers are exact and independent of the machine's load; the one that reads
//! the real clock asserts only a relation between the timestamps it was given.

use std::time::Duration;

use horde::clock::{Clock, ManualClock, Time};
use horde::env::{
    AsyncEnv, EMERGENCY, EmergencyStop, EmergencyStopParams, EndReason, EpisodeLog, HallwayParams,
    HallwayWorld, ImpactParams, ImpactPrevention, LEFT, MOVE, NORMAL, OPENING, RewardReading, STOP,
    SyncEmergencyStop, SyncEmergencyStopParams, SyncEnv, UP, WALL,
};

use crate::common::Lcg;

fn stop_env(seed: u64) -> (EmergencyStop<ManualClock>, ManualClock) {
    stop_env_reading(seed, RewardReading::Onset)
}

fn stop_env_reading(
    seed: u64,
    reward_from: RewardReading,
) -> (EmergencyStop<ManualClock>, ManualClock) {
    let clock = ManualClock::new();
    let params = EmergencyStopParams {
        seed,
        reward_from,
        ..Default::default()
    };
    (EmergencyStop::new(params, clock.clone()).unwrap(), clock)
}

const V: f64 = 4.0; // default angular speed, rad/s

#[test]
fn async_stop_angle_advances_by_v_dt_on_a_manual_clock() {
    let (mut env, clock) = stop_env(1);
    clock.advance_secs(5.0); // the episode may begin at any clock time
    env.reset().unwrap();
    let a = env.observe().unwrap();
    assert_eq!(a.sensors[1], -1.2);
    assert_eq!(a.sensors[2], V);
    for dt in [0.001, 0.0137, 0.05] {
        let before = env.observe().unwrap();
        clock.advance_secs(dt);
        let after = env.observe().unwrap();
        assert!(
            (after.sensors[1] - before.sensors[1] - V * dt).abs() < 1e-9,
            "angle advanced {} for dt {dt}",
            after.sensors[1] - before.sensors[1]
        );
        assert_eq!(after.time.micros_since(before.time), dt * 1e6);
    }
}

#[test]
fn async_stop_angle_is_the_function_of_the_real_clock_its_timestamps_say() {
    // A long range so that no machine load can reach its end during the test.
    let params = EmergencyStopParams {
        speed: 0.1,
        onset_min: 20.0,
        onset_max: 21.0,
        ..Default::default()
    };
    let clock = Clock::new();
    let mut env = EmergencyStop::new(params, clock).unwrap();
    env.reset().unwrap();
    let first = env.observe().unwrap();
    let spin_until = first.time + Duration::from_millis(2);
    while clock.now() < spin_until {
        std::hint::spin_loop();
    }
    let second = env.observe().unwrap();
    let dt = second.time.secs_since(first.time);
    assert!(dt >= 0.002);
    let moved = second.sensors[1] - first.sensors[1];
    assert!(
        (moved - 0.1 * dt).abs() < 1e-9,
        "moved {moved} rad in {dt} s"
    );
    assert_eq!(second.control_state, NORMAL);
}

#[test]
fn async_stop_onset_falls_uniformly_inside_its_window_over_many_seeds() {
    let mut offsets = Vec::new();
    for seed in 0..400 {
        let (mut env, clock) = stop_env(seed);
        env.reset().unwrap();
        let onset = env.scheduled_onset().unwrap();
        // Just before the onset: Normal, no onset in the log yet.
        clock.set(Time::from_nanos(onset.as_nanos() - 1));
        let o = env.observe().unwrap();
        assert_eq!((o.control_state, o.sensors[0]), (NORMAL, 0.0));
        assert_eq!(env.log().onset, None);
        // At the onset: Emergency, and the log has it.
        clock.set(onset);
        let o = env.observe().unwrap();
        assert_eq!((o.control_state, o.sensors[0]), (EMERGENCY, 1.0));
        assert_eq!(env.log().onset, Some(onset));
        assert_eq!(env.log().stimulus_observed, Some(onset));
        offsets.push(onset.secs_since(env.log().start));
    }
    let min = offsets.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = offsets.iter().cloned().fold(0.0, f64::max);
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    assert!(min >= 0.1 && max <= 0.3, "onsets in [{min}, {max}] s");
    // Uniform on [0.1, 0.3]: mean 0.2 (standard error 0.0029), extremes near the ends.
    assert!((mean - 0.2).abs() < 0.012, "mean onset {mean}");
    assert!(min < 0.105 && max > 0.295, "onsets in [{min}, {max}] s");
}

/// Runs one EmergencyStop episode with random cycle lengths: observes (sometimes
/// twice), stops at random in Normal, and stops `after` cycles after the onset.
/// Returns (sum of rewards handed out, stops in Normal).
fn random_episode(
    env: &mut EmergencyStop<ManualClock>,
    clock: &ManualClock,
    rng: &mut Lcg,
    after: usize,
) -> (f64, usize) {
    env.reset().unwrap();
    let mut total = 0.0;
    let mut normal_stops = 0;
    let mut emergency_cycles = 0;
    loop {
        clock.advance_secs(rng.next() * 0.02);
        let o = env.observe().unwrap();
        total += o.reward;
        if o.terminated {
            return (total, normal_stops);
        }
        if rng.next() < 0.3 {
            clock.advance_secs(rng.next() * 0.005);
            total += env.observe().unwrap().reward; // a poll: its reward counts once
        }
        clock.advance_secs(rng.next() * 0.02);
        let action = if env.log().onset.is_some() {
            emergency_cycles += 1;
            if emergency_cycles > after { STOP } else { MOVE }
        } else if rng.next() < 0.2 {
            STOP
        } else {
            MOVE
        };
        let seen = env.log().stimulus_observed.is_some();
        env.act(action).unwrap();
        if action == STOP && !seen {
            normal_stops += 1;
        }
    }
}

#[test]
fn async_stop_rewards_add_up_to_minus_the_microseconds_in_emergency_by_either_reading() {
    let mut rng = Lcg(7);
    for (seed, reading) in (0..100).map(|s| {
        let r = [RewardReading::Onset, RewardReading::Observation][s as usize % 2];
        (s, r)
    }) {
        let (mut env, clock) = stop_env_reading(seed, reading);
        let (total, normal_stops) = random_episode(&mut env, &clock, &mut rng, (seed % 4) as usize);
        let log = env.log();
        let end = log.end.unwrap();
        assert_eq!(end.reason, EndReason::Stopped);
        let from = match reading {
            RewardReading::Onset => log.onset.unwrap(),
            RewardReading::Observation => log.stimulus_observed.unwrap(),
        };
        let expected = -end.time.micros_since(from) - normal_stops as f64;
        assert!(
            (total - expected).abs() < 1e-6,
            "seed {seed}: rewards {total}, expected {expected}"
        );
        assert!((log.reward - total).abs() < 1e-9);
        assert_eq!(log.response, Some(end.time));
    }
}

#[test]
fn async_stop_reaching_the_end_of_range_is_a_failed_stop() {
    let (mut env, clock) = stop_env(3);
    env.reset().unwrap();
    let onset = env.scheduled_onset().unwrap();
    let mut total = 0.0;
    for _ in 0..70 {
        clock.advance_secs(0.01);
        let o = env.observe().unwrap();
        total += o.reward;
        if !o.terminated {
            env.act(MOVE).unwrap();
        }
    }
    let o = env.observe().unwrap();
    assert!(o.terminated);
    assert_eq!((o.sensors[1], o.sensors[2]), (1.2, 0.0)); // at the end, halted
    let log = env.log();
    let end = log.end.unwrap();
    assert_eq!(end.reason, EndReason::FailedStop);
    assert!(log.failed_stop());
    assert_eq!(end.time, log.start.add_secs(0.6));
    assert_eq!(log.deadline, Some(end.time));
    let seen = log.stimulus_observed.unwrap();
    assert!(seen >= onset);
    // The time actually spent in Emergency, from the onset.
    assert!((total - -end.time.micros_since(onset)).abs() < 1e-6);
    // A stop after the end is recorded, has no effect and is no response.
    let late = env.act(STOP).unwrap();
    assert_eq!(env.log().actions.last().unwrap().time, late);
    assert_eq!(env.log().response, None);
    assert_eq!(env.log().reaction(), None);
    assert_eq!(env.observe().unwrap().reward, 0.0);
}

#[test]
fn reaction_time_splits_at_the_first_observation_of_the_onset() {
    let (mut env, clock) = stop_env(4);
    env.reset().unwrap();
    let onset = env.scheduled_onset().unwrap();
    clock.set(onset);
    clock.advance(Duration::from_micros(7_000));
    assert_eq!(env.observe().unwrap().control_state, EMERGENCY);
    clock.advance(Duration::from_micros(13_000));
    env.act(STOP).unwrap();
    let r = env.log().reaction().unwrap();
    assert_eq!(r.total_us(), 20_000.0);
    assert_eq!(r.onset_to_observation_us(), Some(7_000.0));
    assert_eq!(r.observation_to_action_us(), Some(13_000.0));
    // The terminal observation hands out the last 13 ms of Emergency (the
    // first 7 came with the observation that showed it).
    let o = env.observe().unwrap();
    assert!(o.terminated);
    assert_eq!(o.reward, -13_000.0);
    assert_eq!(env.log().reward, -20_000.0);

    // With random cycles the parts still add up to the whole.
    // (A stop sent at random in Normal that lands after the onset has no split.)
    let mut rng = Lcg(11);
    let mut split = 0;
    for seed in 0..30 {
        let (mut env, clock) = stop_env(100 + seed);
        random_episode(&mut env, &clock, &mut rng, 1);
        let r = env.log().reaction().unwrap();
        if let (Some(a), Some(b)) = (r.onset_to_observation_us(), r.observation_to_action_us()) {
            assert!((a + b - r.total_us()).abs() < 1e-6);
            assert!(a >= 0.0 && b >= 0.0);
            split += 1;
        }
    }
    assert!(split >= 20, "{split} of 30 episodes had a split");
}

#[test]
fn a_stop_sent_before_the_emergency_was_seen_is_a_normal_stop_wherever_it_lands() {
    let (mut env, clock) = stop_env(5);
    env.reset().unwrap();
    let onset = env.scheduled_onset().unwrap();
    clock.set(Time::from_nanos(onset.as_nanos() - 1_000_000));
    assert_eq!(env.observe().unwrap().control_state, NORMAL);
    clock.advance(Duration::from_millis(2));
    env.act(STOP).unwrap(); // lands 1 ms into Emergency, unseen: -1, the arm keeps going
    assert_eq!(env.log().reaction(), None);
    assert!(!env.log().ended());
    clock.advance(Duration::from_millis(3));
    let o = env.observe().unwrap(); // 4 ms into Emergency, now seen: the 4 ms cost
    assert_eq!(
        (o.control_state, o.reward, o.terminated),
        (EMERGENCY, -1.0 - 4_000.0, false)
    );
    clock.advance(Duration::from_millis(5));
    env.act(STOP).unwrap();
    let r = env.log().reaction().unwrap();
    assert_eq!(r.total_us(), 9_000.0);
    assert_eq!(r.onset_to_observation_us(), Some(4_000.0));
    assert_eq!(env.log().end.unwrap().reason, EndReason::Stopped);
    assert_eq!(env.observe().unwrap().reward, -5_000.0);
}

#[test]
fn sync_stop_is_deterministic_by_seed() {
    let run = |seed: u64| {
        let mut env = SyncEmergencyStop::new(SyncEmergencyStopParams::seeded(seed)).unwrap();
        let mut rng = Lcg(99);
        let mut trace = Vec::new();
        for _ in 0..20 {
            trace.push((env.reset(), 0.0, false));
            loop {
                let a = if rng.next() < 0.15 { STOP } else { MOVE };
                let s = env.step(a).unwrap();
                let done = s.terminated;
                trace.push((s.observation, s.reward, s.terminated));
                if done {
                    break;
                }
            }
        }
        trace
    };
    let a = run(42);
    let b = run(42);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            x.0.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            y.0.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(x.1.to_bits(), y.1.to_bits());
        assert_eq!(x.2, y.2);
    }
    assert_ne!(run(43), a);
}

#[test]
fn sync_stop_steps_follow_the_task_definition() {
    let p = SyncEmergencyStopParams::seeded(8);
    assert_eq!(p.onset_steps(), (10, 30));
    assert_eq!(p.range_steps(), 60);
    let mut env = SyncEmergencyStop::new(p).unwrap();
    let mut onsets = std::collections::BTreeSet::new();
    for _ in 0..200 {
        let mut obs = env.reset();
        let k = env.onset_step().unwrap();
        assert!((10..=30).contains(&k));
        onsets.insert(k);
        for step in 0..k {
            assert_eq!(obs[0], 0.0, "Normal before the onset");
            let a = if step == 0 { STOP } else { MOVE };
            let s = env.step(a).unwrap();
            assert_eq!(s.reward, if step == 0 { -1.0 } else { 0.0 });
            assert!(
                (s.observation[1] - obs[1] - 0.04).abs() < 1e-12,
                "0.04 rad per step"
            );
            obs = s.observation;
        }
        assert_eq!(
            obs[0], 1.0,
            "the observation after step K - 1 shows the emergency"
        );
        let s = env.step(MOVE).unwrap();
        assert_eq!((s.reward, s.terminated), (-10_000.0, false));
        let s = env.step(STOP).unwrap();
        assert_eq!((s.reward, s.terminated), (0.0, true));
        assert_eq!(s.observation[2], 0.0, "halted");
        assert_eq!(env.end(), Some(EndReason::Stopped));
        assert!(env.step(MOVE).is_err());
    }
    assert_eq!(onsets.len(), 21, "every boundary 10..=30 occurs");

    // Never stopping runs the range out at step 60: a failed stop.
    env.reset();
    let k = env.onset_step().unwrap();
    let mut total = 0.0;
    for step in 1..=60 {
        let s = env.step(MOVE).unwrap();
        total += s.reward;
        assert_eq!(s.terminated, step == 60);
    }
    assert_eq!(env.end(), Some(EndReason::FailedStop));
    assert_eq!(total, -10_000.0 * (60 - k) as f64);
}

fn impact_env(seed: u64) -> (ImpactPrevention<ManualClock>, ManualClock) {
    let clock = ManualClock::new();
    let params = ImpactParams {
        seed,
        ..Default::default()
    };
    (ImpactPrevention::new(params, clock.clone()).unwrap(), clock)
}

#[test]
fn impact_stop_after_contact_is_a_failed_stop_and_before_it_a_stop() {
    let mut failed = 0;
    let mut stopped = 0;
    for seed in 0..40 {
        let (mut env, clock) = impact_env(seed);
        env.reset().unwrap();
        let press = env.scheduled_press().unwrap();
        let contact = env.contact().unwrap();
        assert_eq!(contact, env.log().start.add_secs(0.3));
        assert_eq!(env.log().deadline, Some(contact));
        // Seed parity picks a stop 1 ms after contact or 1 ms after the press.
        let late = seed % 2 == 0;
        let at = if late { contact.max(press) } else { press };
        clock.set(at + Duration::from_millis(1));
        let o = env.observe().unwrap();
        assert_eq!(o.control_state, EMERGENCY);
        env.act(STOP).unwrap();
        let log = env.log();
        let reason = log.end.unwrap().reason;
        if late || press + Duration::from_millis(1) >= contact {
            assert_eq!(reason, EndReason::FailedStop, "seed {seed}");
            assert!(log.failed_stop());
            failed += 1;
        } else {
            assert_eq!(reason, EndReason::Stopped, "seed {seed}");
            stopped += 1;
        }
        assert_eq!(
            log.reaction().unwrap().response,
            at + Duration::from_millis(1)
        );
        let o = env.observe().unwrap();
        assert!(o.terminated);
        assert_eq!(o.sensors[2], 0.0, "halted");
    }
    assert!(
        failed >= 20 && stopped >= 10,
        "{failed} failed, {stopped} stopped"
    );
}

#[test]
fn impact_without_a_stop_ends_at_the_end_stop_as_a_failed_stop() {
    let (mut env, clock) = impact_env(1);
    env.reset().unwrap();
    clock.advance_secs(1.0);
    let o = env.observe().unwrap();
    assert!(o.terminated);
    assert!(
        (o.sensors[1] - -0.05).abs() < 1e-9,
        "crushed 5 cm past contact"
    );
    let end = env.log().end.unwrap();
    assert_eq!(end.reason, EndReason::FailedStop);
    assert_eq!(end.time, env.log().start.add_secs(0.35));
}

/// Runs `episodes` episodes in which the stop arrives `delay` seconds after the
/// press (a hard-wired controller with a fixed delay); returns the participant's
/// calibration errors.
fn calibrate(seed: u64, delay: f64, episodes: usize) -> (Vec<f64>, f64) {
    let (mut env, clock) = impact_env(seed);
    for _ in 0..episodes {
        env.reset().unwrap();
        clock.set(env.scheduled_press().unwrap());
        assert_eq!(env.observe().unwrap().control_state, EMERGENCY);
        clock.advance_secs(delay);
        env.act(STOP).unwrap();
        clock.advance_secs(0.5);
    }
    (env.participant().errors.clone(), env.participant().offset)
}

#[test]
fn impact_participant_calibration_removes_the_controllers_delay() {
    let delay = 0.05;
    let seeds = 400;
    let mut signed = [0.0; 10];
    let mut absolute = [0.0; 10];
    for seed in 0..seeds {
        let (errors, _) = calibrate(seed, delay, 14);
        assert_eq!(
            errors.len(),
            10,
            "calibrates on the 10 training episodes only"
        );
        for (k, e) in errors.iter().enumerate() {
            signed[k] += e / seeds as f64;
            absolute[k] += e.abs() / seeds as f64;
        }
    }
    // Episode 1: late by the whole delay (50 ms) plus noise of sd 30 ms.
    assert!(
        (signed[0] - delay).abs() < 0.006,
        "first mean error {}",
        signed[0]
    );
    // Episodes 8 to 10: the delta rule has removed all but 0.7^7 to 0.7^9 of it.
    let late = signed[7..].iter().sum::<f64>() / 3.0;
    let late_abs = absolute[7..].iter().sum::<f64>() / 3.0;
    assert!(late.abs() < 0.008, "late mean error {late}");
    assert!(
        late_abs < 0.65 * absolute[0],
        "mean |error| {} -> {late_abs}",
        absolute[0]
    );

    // The offset learned is close to the delay, and frozen after training.
    let (_, offset) = calibrate(3, delay, 10);
    let (_, offset_after) = calibrate(3, delay, 30);
    assert_eq!(offset, offset_after);
    assert!((offset - delay).abs() < 0.05);
}

#[test]
fn hardwired_controller_stops_within_one_cycle_of_the_press() {
    use horde::control::{ControlLearner, HardWired};
    use horde::features::{FeatureMap, OneHot};
    let onehot = OneHot {
        sensor: 0,
        states: 2,
        sensors: 3,
    };
    let mut controller = HardWired::new(
        2,
        2,
        horde::env::EMERGENCY,
        horde::env::STOP,
        horde::env::MOVE,
    )
    .unwrap();
    let (mut env, clock) = impact_env(9);
    let mut x = Vec::new();
    env.reset().unwrap();
    loop {
        let o = env.observe().unwrap();
        if o.terminated {
            break;
        }
        onehot.active(&o.sensors, &mut x);
        let a = controller.choose(&x).unwrap();
        env.act(a).unwrap();
        clock.advance(Duration::from_micros(250));
    }
    let log = env.log();
    let r = log.reaction().unwrap();
    assert!(r.total_us() <= 250.0, "reaction {} us", r.total_us());
    assert_eq!(r.observation_to_action_us(), Some(0.0));
    assert_eq!(log.end.unwrap().reason, EndReason::Stopped);
    // Time costs from the press, and the stop left at once after its observation.
    assert!((log.reward - -r.total_us()).abs() < 1e-6);
}

fn hallway(params: HallwayParams) -> (HallwayWorld<ManualClock>, ManualClock) {
    let clock = ManualClock::new();
    (HallwayWorld::new(params, clock.clone()).unwrap(), clock)
}

#[test]
fn hallway_wall_hit_gives_minus_one_and_stops() {
    let (mut env, clock) = hallway(HallwayParams::default());
    env.reset().unwrap();
    let o = env.observe().unwrap();
    assert_eq!((o.sensors[0], o.control_state), (1.0, WALL));
    env.act(LEFT).unwrap(); // 0.1 m from the wall at 1 m/s
    clock.advance_secs(0.05);
    let o = env.observe().unwrap();
    assert!((o.reward - -0.05).abs() < 1e-9, "time costs 1 per second");
    assert!((o.sensors[1] - 0.05).abs() < 1e-9);
    clock.advance_secs(0.2);
    let o = env.observe().unwrap();
    assert!((o.reward - -1.2).abs() < 1e-9, "one hit, and the time");
    assert_eq!(o.sensors[1], 0.0, "at the wall");
    assert!(!o.terminated);
    clock.advance_secs(0.2);
    let o = env.observe().unwrap();
    assert_eq!(o.sensors[1], 0.0, "stopped");
    assert!((o.reward - -0.2).abs() < 1e-9, "no further hit, only time");
    env.act(LEFT).unwrap(); // pushing into the wall: another hit at once
    assert_eq!(env.observe().unwrap().reward, -1.0);
    // Up to the top wall: overshooting the opening, then hitting the top.
    env.act(UP).unwrap();
    clock.advance_secs(1.0);
    let o = env.observe().unwrap();
    assert_eq!(o.sensors[2], 1.0);
    assert!(
        (o.reward - -2.0).abs() < 1e-9,
        "the top wall's hit, and the time"
    );
    // The agent can never come back down: the time limit ends the episode,
    // and the episode's rewards add up to the whole limit and the two hits.
    clock.advance_secs(3.0);
    let o = env.observe().unwrap();
    assert!(o.terminated);
    assert!((o.reward - -1.55).abs() < 1e-9);
    assert!((env.log().reward - -6.0).abs() < 1e-9);
    assert_eq!(env.log().end.unwrap().reason, EndReason::TimeLimit);
}

#[test]
fn hallway_rewards_add_up_to_minus_the_cost_of_the_episode_duration() {
    for (seed, cost) in [(0, 1.0), (1, 1.0), (2, 2.5), (3, 10.0)] {
        for delay in [0.001, 0.03, 0.07] {
            let (mut env, clock) = hallway(HallwayParams {
                seed,
                duration_cost: cost,
                ..Default::default()
            });
            clock.advance_secs(2.0);
            env.reset().unwrap();
            let l = env.layout().unwrap();
            env.act(UP).unwrap();
            let to_opening = l.opening_lo - l.start_y;
            clock.advance_secs(to_opening + delay);
            let o = env.observe().unwrap();
            assert_eq!(
                (o.sensors[0], o.control_state),
                (0.0, OPENING),
                "the opening shows"
            );
            let first = o.reward;
            assert!(
                (first - -cost * (to_opening + delay)).abs() < 1e-7,
                "time costs as it passes: {first} at {cost}/s over {} s",
                to_opening + delay
            );
            env.act(LEFT).unwrap();
            clock.advance_secs(1.0);
            let o = env.observe().unwrap();
            assert!(o.terminated);
            let total = o.reward + first;
            let log = env.log();
            assert_eq!(log.end.unwrap().reason, EndReason::Terminal);
            let duration = to_opening + delay + (l.start_x + 0.2) / 1.0;
            assert!((log.duration().unwrap().as_secs_f64() - duration).abs() < 1e-8);
            assert!(
                (total - -cost * duration).abs() < 1e-7,
                "reward {total} for {duration} s at {cost}/s"
            );
            // The onset is the instant the opening's edge was reached; the response is left.
            let r = log.reaction().unwrap();
            assert!((r.total_us() - delay * 1e6).abs() < 1e-3);
        }
    }
}

#[test]
fn hallway_a_late_turn_misses_the_opening() {
    let (mut env, clock) = hallway(HallwayParams::default());
    env.reset().unwrap();
    let l = env.layout().unwrap();
    env.act(UP).unwrap();
    clock.advance_secs(l.opening_lo - l.start_y + 0.12); // past the 0.1 m opening
    assert_eq!(env.observe().unwrap().control_state, WALL);
    env.act(LEFT).unwrap();
    clock.advance_secs(0.2);
    let o = env.observe().unwrap();
    assert!(!o.terminated, "the wall, not the terminal");
    assert!(
        (o.reward - -1.2).abs() < 1e-7,
        "a hit and 0.2 s: {}",
        o.reward
    );
}

#[test]
fn episode_logs_serialise_and_come_back_equal() {
    let mut rng = Lcg(5);
    let (mut env, clock) = stop_env(6);
    random_episode(&mut env, &clock, &mut rng, 2);
    let log = env.log().clone();
    assert!(log.observation_count as usize == log.observations.len() && log.observation_count > 2);
    let json = serde_json::to_string(&log).unwrap();
    let back: EpisodeLog = serde_json::from_str(&json).unwrap();
    assert_eq!(back, log);
    let r = serde_json::to_string(&log.reaction().unwrap()).unwrap();
    assert!(r.contains("\"onset\""));
}

#[test]
fn records_past_the_limit_are_counted_and_the_reaction_survives() {
    let clock = ManualClock::new();
    let params = EmergencyStopParams {
        record_limit: 5,
        ..Default::default()
    };
    let mut env = EmergencyStop::new(params, clock.clone()).unwrap();
    env.reset().unwrap();
    for _ in 0..40 {
        clock.advance_secs(0.01);
        env.observe().unwrap();
        env.act(MOVE).unwrap();
    }
    clock.advance_secs(0.001);
    env.act(STOP).unwrap();
    let log = env.log();
    assert_eq!(log.observations.len(), 5);
    assert_eq!(log.observation_count, 40);
    assert_eq!(log.action_count, 41);
    let r = log.reaction().unwrap();
    assert!(r.observed.is_some() && r.total_us() > 0.0);
}

#[test]
fn invalid_parameters_and_calls_are_refused() {
    let bad = [
        EmergencyStopParams {
            onset_max: 0.6,
            ..Default::default()
        },
        EmergencyStopParams {
            speed: 0.0,
            ..Default::default()
        },
        EmergencyStopParams {
            onset_min: 0.4,
            onset_max: 0.3,
            ..Default::default()
        },
        EmergencyStopParams {
            end_angle: f64::NAN,
            ..Default::default()
        },
    ];
    for p in bad {
        assert!(EmergencyStop::new(p, Clock::new()).is_err());
    }
    assert!(
        HallwayWorld::new(
            HallwayParams {
                opening_max: 0.95,
                ..Default::default()
            },
            Clock::new()
        )
        .is_err()
    );
    let mut imp = ImpactParams::default();
    imp.participant.learning_rate = 2.0;
    assert!(ImpactPrevention::new(imp, Clock::new()).is_err());
    assert!(
        SyncEmergencyStop::new(SyncEmergencyStopParams {
            step_secs: 0.5,
            ..Default::default()
        })
        .is_err()
    );

    let (mut env, _clock) = stop_env(0);
    assert!(env.observe().is_err(), "observe before reset");
    assert!(env.act(MOVE).is_err(), "act before reset");
    env.reset().unwrap();
    assert!(env.act(2).is_err(), "no action 2");
    let mut sync = SyncEmergencyStop::new(SyncEmergencyStopParams::default()).unwrap();
    assert!(sync.step(MOVE).is_err(), "step before reset");
    sync.reset();
    assert!(sync.step(7).is_err());
}

#[test]
fn reset_mid_episode_abandons_it_and_counts_episodes() {
    let (mut env, clock) = stop_env(2);
    env.reset().unwrap();
    clock.advance_secs(0.05);
    env.reset().unwrap();
    assert_eq!(env.log().episode, 1);
    assert_eq!(env.log().start, Time::from_secs_f64(0.05));
    assert!(env.log().end.is_none());
    let _: &dyn AsyncEnv = &env; // the trait is object safe
}
