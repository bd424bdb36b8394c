//! GQ(lambda) with a greedy target (Greedy-GQ) learns the optimal action
//! values of a deterministic chain from a uniformly random behaviour policy.
//!
//! States 0..=5 in a row, actions left (0) and right (1). Right from state 5
//! ends the episode with reward 1; left from state 0 stays in state 0; every
//! other reward is 0; gamma = 0.9. Episodes start in a uniformly random
//! state. q* is computed by value iteration (it is gamma^k for k steps to
//! the right end). Features are tabular: state s is the single active
//! feature s, and phi(s, a) is feature a * 6 + s.

use horde::learn::{GqLambda, OffPolicySignals, state_action_features};
use horde::question::{Target, greedy_action};

use crate::common::Lcg;

const STATES: usize = 6;
const ACTIONS: usize = 2;
const GAMMA: f64 = 0.9;
const LEFT: usize = 0;
const RIGHT: usize = 1;

/// (next state, reward), or None for the next state when the episode ends.
fn step(s: usize, a: usize) -> (Option<usize>, f64) {
    match (s, a) {
        (s, RIGHT) if s == STATES - 1 => (None, 1.0),
        (s, RIGHT) => (Some(s + 1), 0.0),
        (s, _) => (Some(s.saturating_sub(1)), 0.0),
    }
}

/// The fixed point of q(s, a) = r + gamma sum_a' pi_q(a'|s') q(s', a') by
/// value iteration, where pi_q is `target` applied to q(s', .).
fn value_iteration(target: Target) -> [[f64; ACTIONS]; STATES] {
    let mut q = [[0.0; ACTIONS]; STATES];
    let mut pi = [0.0; ACTIONS];
    for _ in 0..2_000 {
        let old = q;
        for (s, row) in q.iter_mut().enumerate() {
            for (a, value) in row.iter_mut().enumerate() {
                let (next, r) = step(s, a);
                *value = r + next.map_or(0.0, |n| {
                    target.probs(&old[n], &mut pi);
                    GAMMA * pi.iter().zip(&old[n]).map(|(p, q)| p * q).sum::<f64>()
                });
            }
        }
    }
    q
}

/// Runs GQ(lambda) under the uniformly random behaviour, the target
/// recomputed from the current values at every step, and returns the learner.
fn learn(
    target: Target,
    lambda: f64,
    alpha: f64,
    beta: f64,
    episodes: usize,
    seed: u64,
) -> GqLambda {
    let mut rng = Lcg(seed);
    let mut gq = GqLambda::new(STATES, ACTIONS).unwrap();
    let (mut q, mut pi_t, mut pi_next) = ([0.0; ACTIONS], [0.0; ACTIONS], [0.0; ACTIONS]);
    let mu = 1.0 / ACTIONS as f64;
    for _ in 0..episodes {
        gq.start();
        let mut s = (rng.next() * STATES as f64) as usize % STATES;
        let mut trace_decay = 0.0;
        loop {
            let x = [s as u32];
            gq.q_values(&x, &mut q);
            target.probs(&q, &mut pi_t);
            let a = (rng.next() * ACTIONS as f64) as usize % ACTIONS;
            let (next, reward) = step(s, a);
            let (x_next, gamma) = match next {
                Some(n) => ([n as u32], GAMMA),
                None => ([0], 0.0),
            };
            if next.is_some() {
                gq.q_values(&x_next, &mut q);
                target.probs(&q, &mut pi_next);
            }
            let signals = OffPolicySignals {
                rho: pi_t[a] / mu,
                trace_decay,
                alpha,
                beta,
                reward,
                gamma,
                lambda_next: lambda,
            };
            gq.update(&x, a, &x_next, &pi_next, signals);
            match next {
                Some(n) => {
                    s = n;
                    trace_decay = gamma * lambda;
                }
                None => break,
            }
        }
    }
    gq
}

fn max_error(gq: &GqLambda, q_star: &[[f64; ACTIONS]; STATES]) -> f64 {
    let mut worst: f64 = 0.0;
    for (s, row) in q_star.iter().enumerate() {
        for (a, &v) in row.iter().enumerate() {
            worst = worst.max((gq.q(&[s as u32], a) - v).abs());
        }
    }
    worst
}

/// Episodes of every learning run, and the largest error allowed after them.
const EPISODES: usize = 2_000;
const TOLERANCE: f64 = 1e-4;
const SEEDS: std::ops::RangeInclusive<u64> = 1..=5;

#[test]
fn value_iteration_gives_gamma_to_the_distance() {
    let q = value_iteration(Target::Greedy);
    for (s, row) in q.iter().enumerate() {
        let to_go = (STATES - 1 - s) as i32;
        assert!(
            (row[RIGHT] - GAMMA.powi(to_go)).abs() < 1e-12,
            "q*({s}, right) = {}",
            row[RIGHT]
        );
        let left = GAMMA.powi(to_go + if s == 0 { 1 } else { 2 });
        assert!(
            (row[LEFT] - left).abs() < 1e-12,
            "q*({s}, left) = {}",
            row[LEFT]
        );
    }
}

#[test]
fn greedy_gq_learns_the_optimal_action_values_from_random_behaviour() {
    // alpha = beta = 0.1. The chain is deterministic, so the greedy target
    // makes every update's target exact and the error falls to rounding:
    // over these seeds the largest |q - q*| after 2,000 episodes was
    // 3.6e-7 for lambda = 0 (Greedy-GQ proper; 2e-2 after 500 episodes),
    // 1.4e-15 for lambda = 0.5 and 5.6e-16 for lambda = 0.9, the trace
    // carrying the reward back faster (and cut by rho = 0 off the greedy path).
    let q_star = value_iteration(Target::Greedy);
    for lambda in [0.0, 0.5, 0.9] {
        for seed in SEEDS {
            let gq = learn(Target::Greedy, lambda, 0.1, 0.1, EPISODES, seed);
            let error = max_error(&gq, &q_star);
            eprintln!("lambda {lambda}, seed {seed}: max |q - q*| {error:.1e}");
            assert!(
                error < TOLERANCE,
                "lambda {lambda}, seed {seed}: max |q - q*| {error}"
            );
            let mut q = [0.0; ACTIONS];
            for s in 0..STATES {
                gq.q_values(&[s as u32], &mut q);
                assert_eq!(
                    greedy_action(&q),
                    RIGHT,
                    "lambda {lambda}, seed {seed}: state {s}, q {q:?}"
                );
            }
        }
    }
}

#[test]
fn gq_with_an_epsilon_greedy_target_learns_that_targets_fixed_point() {
    // The epsilon-greedy backup (1 - eps) max + eps mean is a gamma-contraction;
    // its fixed point differs from q* by up to 0.06 here. Largest error
    // after 2,000 episodes over these seeds: 6.2e-7.
    let target = Target::EpsilonGreedy(0.2);
    let q_eps = value_iteration(target);
    let q_star = value_iteration(Target::Greedy);
    let apart = q_eps
        .iter()
        .flatten()
        .zip(q_star.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(apart > 0.05, "the two fixed points should differ ({apart})");
    for seed in SEEDS {
        let error = max_error(&learn(target, 0.0, 0.1, 0.1, EPISODES, seed), &q_eps);
        eprintln!("seed {seed}: max |q - q_eps| {error:.1e} (q_eps is {apart:.3} from q*)");
        assert!(error < TOLERANCE, "seed {seed}: max |q - q_eps| {error}");
    }
}

#[test]
fn target_policies_give_the_documented_probabilities() {
    let mut pi = [0.0; 3];
    Target::Greedy.probs(&[1.0, 3.0, 3.0], &mut pi);
    assert_eq!(pi, [0.0, 1.0, 0.0], "ties go to the lowest index");
    Target::EpsilonGreedy(0.3).probs(&[5.0, 1.0, 2.0], &mut pi);
    assert!(
        (pi[0] - 0.8).abs() < 1e-15 && (pi[1] - 0.1).abs() < 1e-15 && (pi[2] - 0.1).abs() < 1e-15
    );
    Target::Fixed(2).probs(&[5.0, 1.0, 2.0], &mut pi);
    assert_eq!(pi, [0.0, 0.0, 1.0]);
    assert_eq!(greedy_action(&[0.0, 0.0]), 0);

    assert!(Target::Greedy.validate(2).is_ok());
    assert!(Target::EpsilonGreedy(1.0).validate(2).is_ok());
    assert!(Target::EpsilonGreedy(1.5).validate(2).is_err());
    assert!(Target::Fixed(1).validate(2).is_ok());
    assert!(Target::Fixed(2).validate(2).is_err());
    assert!(Target::Greedy.validate(0).is_err());

    let mut phi = Vec::new();
    state_action_features(&[0, 3, 4], 2, 5, &mut phi);
    assert_eq!(phi, [10, 13, 14]);
    assert!(GqLambda::new(0, 2).is_err());
    assert!(GqLambda::new(5, 0).is_err());
    assert!(
        GqLambda::new(1 << 20, 1 << 13).is_err(),
        "2^33 weights do not fit u32 indices"
    );
    let gq = GqLambda::new(5, 3).unwrap();
    assert_eq!((gq.w.len(), gq.state_features(), gq.actions()), (15, 5, 3));
}
