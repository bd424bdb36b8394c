//! True online TD(lambda) is the online lambda-return algorithm, computed in
//! O(n) a step (van Seijen & Sutton 2014; van Seijen, Mahmood, Pilarski,
//! Machado & Sutton 2016, "True online temporal-difference learning", JMLR).
//!
//! The online lambda-return algorithm is written out plainly here, O(T^2) per
//! episode: for each horizon h = 1..=T it restarts from the episode's initial
//! weights theta_0 and applies, for k = 0..h,
//!
//!   theta <- theta + alpha_k (G_{k:h} - theta . x_k) x_k,
//!
//! where the interim lambda-return bootstraps at S_j with theta_{j-1}, the
//! final weights of horizon j - 1:
//!
//!   G_{h-1:h} = R_h + gamma_h theta_{h-1} . x_h,
//!   G_{k:h}   = R_{k+1} + gamma_{k+1} [(1 - lambda_{k+1}) theta_k . x_{k+1}
//!                                      + lambda_{k+1} G_{k+1:h}],
//!
//! gamma_t and lambda_t being those of S_t (gamma_T = 0 at the episode's end).
//! The weights of true online TD(lambda) after h steps must equal theta_h.
//! Checked on random binary features (8 features, 2 to 4 active) and random
//! rewards over episodes of 30 to 60 steps: with constant gamma, lambda and
//! alpha; with state-dependent gamma and lambda; with a step size that varies
//! with the number of active features; for the plain learner (f64) and for the
//! horde's batched true online demon (f32) with both trace methods. Two cases
//! with a closed form check the lambda-return code itself.

use std::sync::Arc;

use horde::features::FeatureMap;
use horde::horde::TraceMethod;
use horde::learn::{Answer, Learner, StepSize, TdLambda, Trace, TransitionSignals, TrueOnlineTd};
use horde::question::{Cumulant, Question, StateValue};
use horde::{DemonSpec, Horde};

use crate::common::Lcg;

const FEATURES: usize = 8;
const STATES: usize = 12;
const EPISODES: usize = 8;

/// A pool of states, each with a fixed random binary feature vector; the
/// state index travels in sensor 0 of an observation.
#[derive(Clone)]
struct Pool {
    features: Vec<Vec<u32>>,
}

impl Pool {
    fn new(rng: &mut Lcg) -> Self {
        let features = (0..STATES)
            .map(|_| {
                let active = 2 + rng.below(3);
                let mut x: Vec<u32> = Vec::new();
                while x.len() < active {
                    let j = rng.below(FEATURES) as u32;
                    if !x.contains(&j) {
                        x.push(j);
                    }
                }
                x.sort_unstable();
                x
            })
            .collect();
        Pool { features }
    }
}

impl FeatureMap for Pool {
    fn len(&self) -> usize {
        FEATURES
    }
    fn max_active(&self) -> usize {
        4
    }
    fn sensors(&self) -> usize {
        2
    }
    fn active(&self, observation: &[f64], out: &mut Vec<u32>) {
        out.clear();
        out.extend_from_slice(&self.features[observation[0] as usize]);
    }
}

/// One episode: S_0..=S_T as state indices and R_1..=R_T.
struct Episode {
    states: Vec<usize>,
    rewards: Vec<f64>,
}

impl Episode {
    fn len(&self) -> usize {
        self.rewards.len()
    }
}

fn episodes(rng: &mut Lcg) -> Vec<Episode> {
    (0..EPISODES)
        .map(|_| {
            let steps = 30 + rng.below(31);
            Episode {
                states: (0..=steps).map(|_| rng.below(STATES)).collect(),
                rewards: (0..steps).map(|_| 2.0 * rng.next() - 1.0).collect(),
            }
        })
        .collect()
}

/// gamma and lambda of each state, and the step-size rule.
#[derive(Clone)]
struct Params {
    gamma: Vec<f64>,
    lambda: Vec<f64>,
    step: StepSize,
}

impl Params {
    fn constant(gamma: f64, lambda: f64, step: StepSize) -> Self {
        Params {
            gamma: vec![gamma; STATES],
            lambda: vec![lambda; STATES],
            step,
        }
    }

    /// State-dependent gamma and lambda, including 0 and 1 (a pseudo-termination
    /// mid-episode, no bootstrapping, full bootstrapping).
    fn state_dependent(rng: &mut Lcg, step: StepSize) -> Self {
        let mut gamma: Vec<f64> = (0..STATES).map(|_| 0.5 + 0.5 * rng.next()).collect();
        let mut lambda: Vec<f64> = (0..STATES).map(|_| rng.next()).collect();
        gamma[0] = 0.0;
        gamma[1] = 1.0;
        lambda[2] = 0.0;
        lambda[3] = 1.0;
        Params {
            gamma,
            lambda,
            step,
        }
    }

    /// gamma_t of an episode: that of S_t, except gamma_T = 0.
    fn gamma_at(&self, ep: &Episode, t: usize) -> f64 {
        if t == ep.len() {
            0.0
        } else {
            self.gamma[ep.states[t]]
        }
    }

    fn lambda_at(&self, ep: &Episode, t: usize) -> f64 {
        self.lambda[ep.states[t]]
    }
}

fn dot(w: &[f64], x: &[u32]) -> f64 {
    x.iter().map(|&j| w[j as usize]).sum()
}

/// The online lambda-return algorithm over one episode from `theta0`:
/// element h of the result is theta_h (element 0 is theta0).
fn online_lambda_return(pool: &Pool, p: &Params, ep: &Episode, theta0: &[f64]) -> Vec<Vec<f64>> {
    let x = |t: usize| pool.features[ep.states[t]].as_slice();
    let reward = |t: usize| ep.rewards[t - 1];
    let mut thetas = vec![theta0.to_vec()];
    let mut g = vec![0.0; ep.len()];
    for h in 1..=ep.len() {
        g[h - 1] = reward(h) + p.gamma_at(ep, h) * dot(&thetas[h - 1], x(h));
        for k in (0..h - 1).rev() {
            let (gamma, lambda) = (p.gamma_at(ep, k + 1), p.lambda_at(ep, k + 1));
            g[k] = reward(k + 1)
                + gamma * ((1.0 - lambda) * dot(&thetas[k], x(k + 1)) + lambda * g[k + 1]);
        }
        let mut theta = theta0.to_vec();
        for (k, &target) in g.iter().enumerate().take(h) {
            let step = p.step.at(x(k).len()) * (target - dot(&theta, x(k)));
            for &j in x(k) {
                theta[j as usize] += step;
            }
        }
        thetas.push(theta);
    }
    thetas
}

/// The signals of transition t -> t + 1 as the plain learners take them.
fn signals(pool: &Pool, p: &Params, ep: &Episode, t: usize) -> TransitionSignals {
    TransitionSignals {
        trace_decay: if t == 0 {
            0.0
        } else {
            p.gamma_at(ep, t) * p.lambda_at(ep, t)
        },
        alpha: p.step.at(pool.features[ep.states[t]].len()),
        reward: ep.rewards[t],
        gamma: p.gamma_at(ep, t + 1),
    }
}

fn random_weights(rng: &mut Lcg) -> Vec<f64> {
    (0..FEATURES).map(|_| 2.0 * rng.next() - 1.0).collect()
}

fn max_abs_gap(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// Runs the plain true online learner from random initial weights against the
/// online lambda-return over several episodes; returns the largest weight gap
/// after any step and the largest weight seen.
fn plain_learner_gap(seed: u64, params: impl Fn(&mut Lcg) -> Params) -> (f64, f64) {
    let mut rng = Lcg(seed);
    let pool = Pool::new(&mut rng);
    let p = params(&mut rng);
    let eps = episodes(&mut rng);
    let mut learner = TrueOnlineTd::new(FEATURES).unwrap();
    learner.w = random_weights(&mut rng);
    let (mut worst, mut biggest) = (0.0f64, 0.0f64);
    for (e, ep) in eps.iter().enumerate() {
        let thetas = online_lambda_return(&pool, &p, ep, &learner.w);
        learner.start();
        for t in 0..ep.len() {
            let x_t = &pool.features[ep.states[t]];
            let x_next = &pool.features[ep.states[t + 1]];
            learner.update(x_t, x_next, signals(&pool, &p, ep, t));
            let gap = max_abs_gap(&learner.w, &thetas[t + 1]);
            assert!(
                gap < 1e-6,
                "episode {e}, after step {t}: true online {:?} vs lambda-return {:?}",
                learner.w,
                thetas[t + 1]
            );
            worst = worst.max(gap);
            biggest = learner.w.iter().fold(biggest, |m, w| m.max(w.abs()));
        }
    }
    (worst, biggest)
}

#[test]
fn online_lambda_return_with_lambda_zero_is_linear_td0() {
    // With lambda = 0 the targets R_{k+1} + gamma theta_k . x_{k+1} do not
    // depend on the horizon, so theta_h is TD(0)'s weights after h steps.
    let mut rng = Lcg(3);
    let pool = Pool::new(&mut rng);
    let p = Params::state_dependent(&mut rng, StepSize::Fixed(0.1));
    let p = Params {
        lambda: vec![0.0; STATES],
        ..p
    };
    let eps = episodes(&mut rng);
    let mut td0 = TdLambda::new(FEATURES, Trace::Accumulating).unwrap();
    td0.w = random_weights(&mut rng);
    for ep in &eps {
        let thetas = online_lambda_return(&pool, &p, ep, &td0.w);
        td0.start();
        for t in 0..ep.len() {
            let x_t = &pool.features[ep.states[t]];
            let x_next = &pool.features[ep.states[t + 1]];
            td0.update(x_t, x_next, signals(&pool, &p, ep, t));
            let gap = max_abs_gap(&td0.w, &thetas[t + 1]);
            assert!(gap < 1e-12, "step {t}: {gap}");
        }
    }
}

#[test]
fn online_lambda_return_final_horizon_with_lambda_one_regresses_on_monte_carlo_returns() {
    // With lambda = 1 and the episode's end as horizon the targets are the
    // discounted Monte-Carlo returns, applied in order from theta_0.
    let mut rng = Lcg(4);
    let pool = Pool::new(&mut rng);
    let p = Params::state_dependent(&mut rng, StepSize::PerActive(0.3));
    let p = Params {
        lambda: vec![1.0; STATES],
        ..p
    };
    let ep = &episodes(&mut rng)[0];
    let theta0 = random_weights(&mut rng);
    let thetas = online_lambda_return(&pool, &p, ep, &theta0);
    let t_end = ep.len();
    let mut returns = vec![0.0; t_end + 1];
    for k in (0..t_end).rev() {
        returns[k] = ep.rewards[k] + p.gamma_at(ep, k + 1) * returns[k + 1];
    }
    let mut theta = theta0;
    for (k, &target) in returns.iter().enumerate().take(t_end) {
        let x = &pool.features[ep.states[k]];
        let step = p.step.at(x.len()) * (target - dot(&theta, x));
        for &j in x {
            theta[j as usize] += step;
        }
    }
    let gap = max_abs_gap(&theta, &thetas[t_end]);
    assert!(gap < 1e-12, "{gap}: {theta:?} vs {:?}", thetas[t_end]);
}

#[test]
fn true_online_td_matches_online_lambda_return_with_constant_gamma_lambda_alpha() {
    let (gap, biggest) =
        plain_learner_gap(11, |_| Params::constant(0.9, 0.8, StepSize::Fixed(0.1)));
    eprintln!("constant: largest weight gap {gap:.2e} (largest |w| {biggest:.2})");
}

#[test]
fn true_online_td_matches_online_lambda_return_with_state_dependent_gamma_and_lambda() {
    let (gap, biggest) =
        plain_learner_gap(12, |rng| Params::state_dependent(rng, StepSize::Fixed(0.1)));
    eprintln!("state-dependent: largest weight gap {gap:.2e} (largest |w| {biggest:.2})");
}

#[test]
fn true_online_td_matches_online_lambda_return_with_a_step_size_that_varies_in_time() {
    let (gap, biggest) = plain_learner_gap(13, |rng| {
        Params::state_dependent(rng, StepSize::PerActive(0.4))
    });
    eprintln!(
        "state-dependent, alpha / |x_t|: largest weight gap {gap:.2e} (largest |w| {biggest:.2})"
    );
}

/// The horde's true online demon against the online lambda-return from zero
/// weights; returns the largest relative gap of weights and predictions.
fn horde_gap(seed: u64, method: TraceMethod, params: impl Fn(&mut Lcg) -> Params) -> f64 {
    let mut rng = Lcg(seed);
    let pool = Pool::new(&mut rng);
    let p = params(&mut rng);
    let eps = episodes(&mut rng);
    let gamma = Arc::new(p.gamma.clone());
    let lambda = Arc::new(p.lambda.clone());
    let question = Question::new(
        Cumulant::Sensor(1),
        StateValue::custom(move |o| gamma[o[0] as usize]),
    );
    let answer = Answer::td(StateValue::custom(move |o| lambda[o[0] as usize]), p.step)
        .with_learner(Learner::TrueOnline);
    let mut b = Horde::builder(pool.clone()).trace_method(method);
    let id = b
        .add(DemonSpec::new("true online", question, answer))
        .unwrap();
    let mut h = b.build().unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1.0);
    let mut theta = vec![0.0; FEATURES];
    let mut worst = 0.0f64;
    for (e, ep) in eps.iter().enumerate() {
        let thetas = online_lambda_return(&pool, &p, ep, &theta);
        h.start(&[ep.states[0] as f64, 0.0]).unwrap();
        for t in 0..ep.len() {
            let s = ep.states[t + 1];
            h.step(&[s as f64, ep.rewards[t]], t + 1 == ep.len())
                .unwrap();
            let w = h.weights(id).unwrap();
            let expected = &thetas[t + 1];
            for (j, (&a, &b)) in w.iter().zip(expected).enumerate() {
                worst = worst.max((a - b).abs() / b.abs().max(1.0));
                assert!(
                    close(a, b),
                    "{method:?}, episode {e}, after step {t}, weight {j}: horde {a} vs \
                     lambda-return {b}\nhorde {w:?}\nlambda-return {expected:?}"
                );
            }
            let v = dot(expected, &pool.features[s]);
            let prediction = h.prediction(id).unwrap();
            worst = worst.max((prediction - v).abs() / v.abs().max(1.0));
            assert!(
                close(prediction, v),
                "{method:?}, episode {e}, after step {t}: prediction {prediction} vs {v}"
            );
        }
        theta.clone_from(thetas.last().unwrap());
    }
    worst
}

#[test]
fn horde_true_online_demon_matches_online_lambda_return() {
    let methods = [
        TraceMethod::default(),
        TraceMethod::Deferred { rebase_below: 0.5 },
        TraceMethod::Direct { threshold: 0.0 },
    ];
    for method in methods {
        let constant = horde_gap(21, method, |_| {
            Params::constant(0.9, 0.8, StepSize::Fixed(0.1))
        });
        let state_dependent = horde_gap(22, method, |rng| {
            Params::state_dependent(rng, StepSize::Fixed(0.1))
        });
        let varying_alpha = horde_gap(23, method, |rng| {
            Params::state_dependent(rng, StepSize::PerActive(0.4))
        });
        eprintln!(
            "{method:?}: largest relative gap, constant {constant:.2e}, state-dependent \
             {state_dependent:.2e}, alpha / |x_t| {varying_alpha:.2e}"
        );
    }
}
