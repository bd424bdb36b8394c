//! TD(lambda) learns the values of the 19-state random walk (Sutton & Barto,
//! 2nd ed., Example 7.1 and Figure 12.3).
//!
//! States 1..=19, episodes start in state 10 and step left or right with
//! probability 1/2; leaving state 1 ends the episode with reward -1, leaving
//! state 19 with reward +1, every other reward is 0, gamma = 1. The true values
//! are solved from the Bellman equations (I - P) v = r with faer (they are
//! -0.9, -0.8, ..., 0.9). One horde with tabular features holds TD(lambda) with
//! accumulating traces, TD(lambda) with replacing traces and true online
//! TD(lambda) (lambda = 0.8, alpha = 0.01). After 5,000 episodes each one's
//! weights, averaged over the ends of the second half's episodes, are within
//! an RMS error of 0.05 of the true values, and its final weights (which keep
//! fluctuating under a constant step size) within 0.1; the plain per-demon
//! reference learns the same weights.

use faer::Mat;
use faer::linalg::solvers::Solve;
use horde::features::OneHot;
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::{Cumulant, Question};
use horde::{DemonId, DemonSpec, Horde, ReferenceHorde};

use crate::common::Lcg;

/// Nonterminal states 1..=N; 0 and N + 1 are the terminal states.
const N: usize = 19;
const START: usize = 10;
const LAMBDA: f64 = 0.8;
const ALPHA: f64 = 0.01;
const EPISODES: usize = 5_000;
/// The RMS error over the 19 states of each learner's weights averaged over
/// the ends of the second half's episodes (Polyak averaging). With a constant
/// step size the weights keep fluctuating around the true values; the
/// average removes most of that noise (over 30 seeds it stayed below 0.032).
const TOLERANCE: f64 = 0.05;
/// The RMS error of the final weights, fluctuation included (over 30 seeds
/// the largest was 0.062).
const FINAL_TOLERANCE: f64 = 0.1;

/// True values of states 1..=N from (I - P) v = r over the nonterminal states.
fn true_values() -> Vec<f64> {
    // Row/column i is state i + 1.
    let i_minus_p = Mat::from_fn(N, N, |i, j| {
        if i == j {
            1.0
        } else if i.abs_diff(j) == 1 {
            -0.5
        } else {
            0.0
        }
    });
    // Expected reward of the next step: only the two end states can terminate.
    let r = Mat::from_fn(N, 1, |i, _| match i {
        0 => -0.5,
        i if i == N - 1 => 0.5,
        _ => 0.0,
    });
    let v = i_minus_p.partial_piv_lu().solve(&r);
    (0..N).map(|i| v[(i, 0)]).collect()
}

/// The observation of being in `state` after receiving `reward`: [state, reward].
fn observation(state: usize, reward: f64) -> [f64; 2] {
    [state as f64, reward]
}

/// RMS error of tabular weights (indexed by state) over the nonterminal states.
fn rms_error(weights: &[f64], truth: &[f64]) -> f64 {
    let sum: f64 = (1..=N).map(|s| (weights[s] - truth[s - 1]).powi(2)).sum();
    (sum / N as f64).sqrt()
}

#[test]
fn bellman_solve_gives_the_textbook_values() {
    let v = true_values();
    for (i, &vi) in v.iter().enumerate() {
        let expected = -1.0 + 2.0 * (i + 1) as f64 / (N + 1) as f64;
        assert!(
            (vi - expected).abs() < 1e-9,
            "state {}: solved {vi}, expected {expected}",
            i + 1
        );
    }
}

#[test]
fn td_lambda_accumulating_replacing_and_true_online_learn_the_random_walk_values() {
    let truth = true_values();
    let features = || OneHot {
        sensor: 0,
        states: N + 2,
        sensors: 2,
    };
    let question = Question::new(Cumulant::Sensor(1), 1.0);
    let answer = Answer::td(LAMBDA, StepSize::Fixed(ALPHA));
    let specs = vec![
        DemonSpec::new(
            "TD(lambda), accumulating",
            question.clone(),
            answer
                .clone()
                .with_learner(Learner::Td(Trace::Accumulating)),
        ),
        DemonSpec::new(
            "TD(lambda), replacing",
            question.clone(),
            answer.clone().with_learner(Learner::Td(Trace::Replacing)),
        ),
        DemonSpec::new(
            "true online TD(lambda)",
            question,
            answer.with_learner(Learner::TrueOnline),
        ),
    ];
    let mut b = Horde::builder(features());
    let ids: Vec<DemonId> = specs.iter().map(|s| b.add(s.clone()).unwrap()).collect();
    let mut fast = b.build().unwrap();
    let mut slow = ReferenceHorde::new(features(), specs.clone()).unwrap();

    let started = std::time::Instant::now();
    let mut rng = Lcg(19);
    let mut steps = 0usize;
    // Sums of each demon's weights at the end of the episodes of the second half.
    let mut fast_sums = vec![vec![0.0; N + 2]; ids.len()];
    let mut slow_sums = fast_sums.clone();
    let mut averaged = 0usize;
    for episode in 0..EPISODES {
        let mut s = START;
        fast.start(&observation(s, 0.0)).unwrap();
        slow.start(&observation(s, 0.0)).unwrap();
        loop {
            s = if rng.next() < 0.5 { s - 1 } else { s + 1 };
            let (reward, terminal) = match s {
                0 => (-1.0, true),
                s if s == N + 1 => (1.0, true),
                _ => (0.0, false),
            };
            let o = observation(s, reward);
            fast.step(&o, terminal).unwrap();
            slow.step(&o, terminal).unwrap();
            steps += 1;
            if terminal {
                break;
            }
        }
        if episode >= EPISODES / 2 {
            for (k, &id) in ids.iter().enumerate() {
                add_to(&mut fast_sums[k], &fast.weights(id).unwrap());
                add_to(&mut slow_sums[k], slow.demons()[k].weights());
            }
            averaged += 1;
        }
    }
    let elapsed = started.elapsed();
    eprintln!("{EPISODES} episodes, {steps} steps, {elapsed:?} (horde and reference)");

    let mean = |sum: &[f64]| sum.iter().map(|a| a / averaged as f64).collect::<Vec<_>>();
    for (k, (&id, spec)) in ids.iter().zip(&specs).enumerate() {
        let name = &spec.name;
        let w = fast.weights(id).unwrap();
        let reference = slow.demons()[k].weights();
        let horde_final = rms_error(&w, &truth);
        let reference_final = rms_error(reference, &truth);
        let horde_mean = rms_error(&mean(&fast_sums[k]), &truth);
        let reference_mean = rms_error(&mean(&slow_sums[k]), &truth);
        let gap = w
            .iter()
            .zip(reference)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        eprintln!(
            "{name}: RMS error of the averaged weights horde {horde_mean:.4}, reference \
             {reference_mean:.4}; of the final weights horde {horde_final:.4}, reference \
             {reference_final:.4}; largest horde-reference weight gap {gap:.2e}"
        );
        assert!(
            horde_mean < TOLERANCE,
            "{name}: RMS error of the horde's averaged weights {horde_mean}"
        );
        assert!(
            reference_mean < TOLERANCE,
            "{name}: RMS error of the reference's averaged weights {reference_mean}"
        );
        assert!(
            horde_final < FINAL_TOLERANCE,
            "{name}: RMS error of the horde's final weights {horde_final} (weights {w:?})"
        );
        assert!(
            reference_final < FINAL_TOLERANCE,
            "{name}: RMS error of the reference's final weights {reference_final}"
        );
        assert!(gap < 1e-4, "{name}: horde and reference differ by {gap}");
    }
}

fn add_to(sum: &mut [f64], w: &[f64]) {
    for (a, b) in sum.iter_mut().zip(w) {
        *a += b;
    }
}
