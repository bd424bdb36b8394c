//! GTD(lambda) learns a target policy's values from another policy's
//! behaviour, and with rho = 1 and beta = 0 it is exactly TD(lambda).
//!
//! The MDP: 6 states, 2 actions, a seeded random transition matrix with every
//! entry positive (so every policy is ergodic), seeded rewards r(s, a) in
//! [-1, 1], gamma = 0.9, continuing. The behaviour mu(0|s) is drawn in
//! [0.3, 0.7], the target pi(0|s) is 0.9 in even states and 0.1 in odd ones.
//! v_pi = (I - gamma P_pi)^{-1} r_pi is solved with faer. Features are
//! tabular, so v_pi is representable and is the fixed point of GTD(lambda)
//! for every lambda.

use faer::Mat;
use faer::linalg::solvers::Solve;
use horde::learn::{GtdLambda, OffPolicySignals, TdLambda, Trace, TransitionSignals};

use crate::common::Lcg;

const STATES: usize = 6;
const ACTIONS: usize = 2;
const GAMMA: f64 = 0.9;

struct Mdp {
    /// p[s][a][s'].
    p: Vec<[[f64; STATES]; ACTIONS]>,
    /// r[s][a].
    r: Vec<[f64; ACTIONS]>,
    /// Behaviour mu[s][a].
    mu: Vec<[f64; ACTIONS]>,
    /// Target pi[s][a].
    pi: Vec<[f64; ACTIONS]>,
}

impl Mdp {
    fn new(seed: u64) -> Self {
        let mut rng = Lcg(seed);
        let mut p = vec![[[0.0; STATES]; ACTIONS]; STATES];
        let mut r = vec![[0.0; ACTIONS]; STATES];
        let mut mu = vec![[0.0; ACTIONS]; STATES];
        let mut pi = vec![[0.0; ACTIONS]; STATES];
        for s in 0..STATES {
            for a in 0..ACTIONS {
                let row: Vec<f64> = (0..STATES).map(|_| 0.05 + rng.next()).collect();
                let total: f64 = row.iter().sum();
                for (q, x) in p[s][a].iter_mut().zip(&row) {
                    *q = x / total;
                }
                r[s][a] = 2.0 * rng.next() - 1.0;
            }
            let m = 0.3 + 0.4 * rng.next();
            mu[s] = [m, 1.0 - m];
            let t = if s % 2 == 0 { 0.9 } else { 0.1 };
            pi[s] = [t, 1.0 - t];
        }
        Mdp { p, r, mu, pi }
    }

    /// v_pi from (I - gamma P_pi) v = r_pi.
    fn v_pi(&self) -> Vec<f64> {
        let a = Mat::from_fn(STATES, STATES, |s, s2| {
            let p: f64 = (0..ACTIONS).map(|a| self.pi[s][a] * self.p[s][a][s2]).sum();
            f64::from(s == s2) - GAMMA * p
        });
        let b = Mat::from_fn(STATES, 1, |s, _| {
            (0..ACTIONS).map(|a| self.pi[s][a] * self.r[s][a]).sum()
        });
        let v = a.partial_piv_lu().solve(&b);
        (0..STATES).map(|s| v[(s, 0)]).collect()
    }
}

/// Runs GTD(lambda) under mu for `steps` steps and returns the weights averaged over the second half.
fn learn(mdp: &Mdp, lambda: f64, alpha: f64, beta: f64, steps: usize, seed: u64) -> Vec<f64> {
    let mut rng = Lcg(seed);
    let mut gtd = GtdLambda::new(STATES).unwrap();
    let mut avg = [0.0; STATES];
    let mut s = 0;
    for t in 0..steps {
        let a = rng.sample(&mdp.mu[s]);
        let next = rng.sample(&mdp.p[s][a]);
        let signals = OffPolicySignals {
            rho: mdp.pi[s][a] / mdp.mu[s][a],
            trace_decay: GAMMA * lambda,
            alpha,
            beta,
            reward: mdp.r[s][a],
            gamma: GAMMA,
            lambda_next: lambda,
        };
        gtd.update(&[s as u32], &[next as u32], signals);
        s = next;
        if t >= steps / 2 {
            for (m, w) in avg.iter_mut().zip(&gtd.w) {
                *m += w;
            }
        }
    }
    let n = (steps - steps / 2) as f64;
    avg.iter().map(|m| m / n).collect()
}

fn max_error(w: &[f64], v: &[f64]) -> f64 {
    w.iter()
        .zip(v)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn gtd_lambda_learns_the_target_policy_values_off_policy() {
    // Step sizes alpha = beta = 0.01, two million steps, weights averaged
    // over the second million (Polyak). Over seeds 1..=8 the largest
    // per-state error was 0.017 for lambda = 0 and 0.022 for lambda = 0.5,
    // against |v_mu - v_pi| of 0.54..3.1 and values of a few units.
    // (lambda = 0.9 is unstable here: E_mu[rho^2] (gamma lambda)^2 > 1, the
    // trace's variance is unbounded.)
    const STEPS: usize = 2_000_000;
    const TOLERANCE: f64 = 0.06;
    for seed in 1..=6 {
        let mdp = Mdp::new(seed);
        let v = mdp.v_pi();
        let v_mu = Mdp {
            pi: mdp.mu.clone(),
            ..Mdp::new(seed)
        }
        .v_pi();
        let far = max_error(&v_mu, &v);
        assert!(
            far > 0.5,
            "seed {seed}: mu's values are too close to pi's ({far})"
        );
        for lambda in [0.0, 0.5] {
            let w = learn(&mdp, lambda, 0.01, 0.01, STEPS, seed + 100);
            let error = max_error(&w, &v);
            eprintln!(
                "seed {seed}, lambda {lambda}: max |w - v_pi| {error:.4} (|v_mu - v_pi| {far:.3}, \
                 v_pi in [{:.2}, {:.2}])",
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            );
            assert!(
                error < TOLERANCE,
                "seed {seed}, lambda {lambda}: error {error}, w {w:?}, v_pi {v:?}"
            );
        }
    }
}

/// Random sorted active-index lists over `n` features, 1..=4 active.
fn random_features(rng: &mut Lcg, n: usize) -> Vec<u32> {
    let k = 1 + (rng.next() * 4.0) as usize;
    let mut x: Vec<u32> = (0..k).map(|_| (rng.next() * n as f64) as u32).collect();
    x.sort_unstable();
    x.dedup();
    x
}

#[test]
fn gtd_lambda_with_rho_one_and_beta_zero_is_td_lambda_bit_for_bit() {
    // With beta = 0, h stays 0, the correction term vanishes and e_t = 1 *
    // (x_t + gamma_t lambda_t e_{t-1}) is the accumulating trace.
    const N: usize = 20;
    let mut rng = Lcg(11);
    let mut gtd = GtdLambda::new(N).unwrap();
    let mut td = TdLambda::new(N, Trace::Accumulating).unwrap();
    let mut x = random_features(&mut rng, N);
    let mut trace_decay = 0.0;
    for step in 0..20_000 {
        let x_next = random_features(&mut rng, N);
        let end = rng.next() < 0.02;
        let gamma = if end { 0.0 } else { [0.5, 0.9, 0.99][step % 3] };
        let lambda = rng.next();
        let (reward, alpha) = (2.0 * rng.next() - 1.0, 0.01 + 0.05 * rng.next());
        let d_td = td.update(
            &x,
            &x_next,
            TransitionSignals {
                trace_decay,
                alpha,
                reward,
                gamma,
            },
        );
        let d_gtd = gtd.update(
            &x,
            &x_next,
            OffPolicySignals {
                rho: 1.0,
                trace_decay,
                alpha,
                beta: 0.0,
                reward,
                gamma,
                lambda_next: lambda,
            },
        );
        assert_eq!(d_td.to_bits(), d_gtd.to_bits(), "step {step}: delta");
        for (j, (a, b)) in td.w.iter().zip(&gtd.w).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "step {step}: w[{j}] {a} vs {b}");
        }
        if end {
            td.start();
            gtd.start();
            x = random_features(&mut rng, N);
            trace_decay = 0.0;
        } else {
            x = x_next;
            trace_decay = gamma * lambda;
        }
    }
    assert!(gtd.h.iter().all(|&h| h == 0.0));
    assert!(gtd.w.iter().any(|&w| w != 0.0));
}

#[test]
fn gtd_lambda_reads_binary_and_dense_features_alike() {
    const N: usize = 12;
    let dense = |x: &[u32]| {
        let mut v = vec![0.0; N];
        for &j in x {
            v[j as usize] = 1.0;
        }
        v
    };
    let mut rng = Lcg(5);
    let (mut sparse_gtd, mut dense_gtd) = (GtdLambda::new(N).unwrap(), GtdLambda::new(N).unwrap());
    let mut x = random_features(&mut rng, N);
    for _ in 0..5_000 {
        let x_next = random_features(&mut rng, N);
        let s = OffPolicySignals {
            rho: 2.0 * rng.next(),
            trace_decay: 0.6 * rng.next(),
            alpha: 0.02,
            beta: 0.05,
            reward: rng.next(),
            gamma: 0.8,
            lambda_next: rng.next(),
        };
        sparse_gtd.update(&x, &x_next, s);
        dense_gtd.update_dense(&dense(&x), &dense(&x_next), s);
        x = x_next;
    }
    let gap = sparse_gtd
        .w
        .iter()
        .chain(&sparse_gtd.h)
        .zip(dense_gtd.w.iter().chain(&dense_gtd.h))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!("largest binary-dense gap in w and h: {gap:.1e}");
    assert!(gap < 1e-12, "binary and dense GTD(lambda) differ by {gap}");
}
