//! Linear TD converges to its fixed point, not to the least-squares fit
//! (Tsitsiklis & Van Roy 1997; Sutton & Barto, 2nd ed., Section 9.4).
//!
//! A continuing 6-state ergodic Markov chain (a fixed, seeded transition
//! matrix, rewards on entering states, gamma = 0.9) is seen through 3
//! overlapping binary features, so the true values are not representable. The
//! stationary distribution d, the true values v = (I - gamma P)^{-1} r, the TD
//! fixed point w_TD (A w = b with A = Phi^T D (I - gamma P) Phi,
//! b = Phi^T D r) and the least-squares (Monte-Carlo) fit w_MC minimising
//! ||Phi w - v||_D are solved with faer; the chain is chosen so that the two
//! differ clearly. The horde's TD(0) demon, run for four million steps with a
//! small constant step size and its weights averaged over the second half
//! (Polyak averaging), lands on Phi w_TD and clearly away from Phi w_MC; its
//! TD(1) demon (accumulating traces) lands on the TD(1) fixed point, which is
//! the least-squares fit.

use faer::Mat;
use faer::linalg::solvers::Solve;
use horde::features::FeatureMap;
use horde::learn::{Answer, StepSize};
use horde::question::{Cumulant, Question};
use horde::{DemonSpec, Horde};

use crate::common::Lcg;

const STATES: usize = 6;
const FEATURES: usize = 3;
const GAMMA: f64 = 0.9;
/// Active features of each state: a ring of overlapping pairs.
const PHI: [&[u32]; STATES] = [&[0], &[0, 1], &[1], &[1, 2], &[2], &[0, 2]];

/// Step size of the TD(0) demon.
const ALPHA_TD0: f64 = 0.002;
/// Step size of the TD(1) demon: smaller, since constant-step TD(1)'s average
/// is biased by O(alpha) (about 0.05 at alpha = 0.002, 0.015 at 0.0005).
const ALPHA_TD1: f64 = 0.0005;
const STEPS: usize = 4_000_000;
/// Weights are sampled for the average every this many steps of the second half.
const SAMPLE_EVERY: usize = 10;
/// Largest allowed |(Phi w_avg)_s - (Phi w_TD)_s| over the states for TD(0)
/// (over 16 seeds of the walk the largest error was 0.013).
const TOLERANCE_TD0: f64 = 0.04;
/// The same for TD(1) against Phi w_MC: its targets are Monte-Carlo returns,
/// noisier (over 16 seeds the largest error was 0.027).
const TOLERANCE_TD1: f64 = 0.06;

/// The feature map of the test: the state index in sensor 0 picks a row of PHI.
struct Table;

impl FeatureMap for Table {
    fn len(&self) -> usize {
        FEATURES
    }
    fn max_active(&self) -> usize {
        2
    }
    fn sensors(&self) -> usize {
        2
    }
    fn active(&self, observation: &[f64], out: &mut Vec<u32>) {
        out.clear();
        out.extend_from_slice(PHI[observation[0] as usize]);
    }
}

/// The chain and everything solved about it.
struct Chain {
    /// Transition matrix, rows sum to 1.
    p: Vec<[f64; STATES]>,
    /// Reward received on entering each state.
    reward: [f64; STATES],
    /// Stationary distribution.
    d: Vec<f64>,
    /// True values.
    v: Vec<f64>,
    /// TD(0) fixed point.
    w_td: Vec<f64>,
    /// TD(1) fixed point.
    w_td1: Vec<f64>,
    /// Least-squares fit of v under d.
    w_mc: Vec<f64>,
}

fn phi() -> Mat<f64> {
    Mat::from_fn(STATES, FEATURES, |s, j| {
        f64::from(u8::from(PHI[s].contains(&(j as u32))))
    })
}

fn column(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, 0)]).collect()
}

fn col(v: &[f64]) -> Mat<f64> {
    Mat::from_fn(v.len(), 1, |i, _| v[i])
}

/// Phi w as a vector over the states.
fn values(w: &[f64]) -> Vec<f64> {
    (0..STATES)
        .map(|s| PHI[s].iter().map(|&j| w[j as usize]).sum())
        .collect()
}

fn max_gap(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// The TD(lambda) fixed point: Phi^T D (I - g l P)^{-1} (I - g P) Phi w = Phi^T D (I - g l P)^{-1} r.
fn td_fixed_point(p: &Mat<f64>, d: &[f64], r: &Mat<f64>, lambda: f64) -> Vec<f64> {
    let eye = Mat::<f64>::identity(STATES, STATES);
    let phi = phi();
    let dm = Mat::from_fn(STATES, STATES, |i, j| if i == j { d[i] } else { 0.0 });
    let i_glp = Mat::from_fn(STATES, STATES, |i, j| {
        eye[(i, j)] - GAMMA * lambda * p[(i, j)]
    });
    let i_gp = Mat::from_fn(STATES, STATES, |i, j| eye[(i, j)] - GAMMA * p[(i, j)]);
    let lu = i_glp.partial_piv_lu();
    let phi_t_d = phi.transpose() * &dm;
    let a = &phi_t_d * lu.solve(&i_gp * &phi);
    let b = &phi_t_d * lu.solve(r);
    column(&a.partial_piv_lu().solve(&b))
}

fn chain() -> Chain {
    let mut rng = Lcg(2024);
    // Each state moves to two or three likely successors, with a small chance
    // of going anywhere (so the chain is ergodic).
    let mut p = vec![[0.0; STATES]; STATES];
    for row in &mut p {
        for x in row.iter_mut() {
            let u = rng.next();
            *x = 0.02 + if u < 0.45 { 4.0 * rng.next() } else { 0.0 };
        }
        let sum: f64 = row.iter().sum();
        row.iter_mut().for_each(|x| *x /= sum);
    }
    let mut reward = [0.0; STATES];
    for x in &mut reward {
        *x = 4.0 * rng.next() - 2.0;
    }

    let pm = Mat::from_fn(STATES, STATES, |i, j| p[i][j]);
    // Stationary distribution: (P^T - I) d = 0 with the last equation replaced by sum d = 1.
    let m = Mat::from_fn(STATES, STATES, |i, j| {
        if i == STATES - 1 {
            1.0
        } else {
            pm[(j, i)] - f64::from(u8::from(i == j))
        }
    });
    let e = Mat::from_fn(STATES, 1, |i, _| f64::from(u8::from(i == STATES - 1)));
    let d = column(&m.partial_piv_lu().solve(&e));
    // Expected reward of the next step from each state.
    let r = Mat::from_fn(STATES, 1, |i, _| {
        (0..STATES).map(|j| p[i][j] * reward[j]).sum::<f64>()
    });
    let i_gp = Mat::from_fn(STATES, STATES, |i, j| {
        f64::from(u8::from(i == j)) - GAMMA * pm[(i, j)]
    });
    let v = column(&i_gp.partial_piv_lu().solve(&r));

    // TD(0) fixed point, written out: A = Phi^T D (I - gamma P) Phi, b = Phi^T D r.
    let phi = phi();
    let dm = Mat::from_fn(STATES, STATES, |i, j| if i == j { d[i] } else { 0.0 });
    let phi_t_d = phi.transpose() * &dm;
    let a = &phi_t_d * (&i_gp * &phi);
    let b = &phi_t_d * &r;
    let w_td = column(&a.partial_piv_lu().solve(&b));
    // Least squares under D: Phi^T D Phi w = Phi^T D v.
    let g = &phi_t_d * &phi;
    let w_mc = column(&g.partial_piv_lu().solve(&phi_t_d * col(&v)));
    let w_td1 = td_fixed_point(&pm, &d, &r, 1.0);
    Chain {
        p,
        reward,
        d,
        v,
        w_td,
        w_td1,
        w_mc,
    }
}

/// ||a - b||_D.
fn d_norm(d: &[f64], a: &[f64], b: &[f64]) -> f64 {
    d.iter()
        .zip(a.iter().zip(b))
        .map(|(di, (x, y))| di * (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn solved_quantities_satisfy_their_defining_equations() {
    let c = chain();
    // d is a distribution and stationary.
    assert!(c.d.iter().all(|&x| x > 0.0));
    assert!((c.d.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    for j in 0..STATES {
        let pd: f64 = (0..STATES).map(|i| c.d[i] * c.p[i][j]).sum();
        assert!(
            (pd - c.d[j]).abs() < 1e-12,
            "(P^T d)_{j} = {pd} vs {}",
            c.d[j]
        );
    }
    // v satisfies the Bellman equation v = r + gamma P v.
    for i in 0..STATES {
        let next: f64 = (0..STATES)
            .map(|j| c.p[i][j] * (c.reward[j] + GAMMA * c.v[j]))
            .sum();
        assert!((next - c.v[i]).abs() < 1e-10);
    }
    // Phi w_TD is the fixed point of the projected Bellman operator: the TD
    // error under d is orthogonal to every feature.
    let v_td = values(&c.w_td);
    for j in 0..FEATURES as u32 {
        let corr: f64 = (0..STATES)
            .filter(|s| PHI[*s].contains(&j))
            .map(|s| {
                let target: f64 = (0..STATES)
                    .map(|t| c.p[s][t] * (c.reward[t] + GAMMA * v_td[t]))
                    .sum();
                c.d[s] * (target - v_td[s])
            })
            .sum();
        assert!(corr.abs() < 1e-12, "feature {j}: E_d[delta x_j] = {corr}");
    }
    // Phi w_MC is the D-projection of v: its error is orthogonal to every feature.
    let v_mc = values(&c.w_mc);
    for j in 0..FEATURES as u32 {
        let corr: f64 = (0..STATES)
            .filter(|s| PHI[*s].contains(&j))
            .map(|s| c.d[s] * (c.v[s] - v_mc[s]))
            .sum();
        assert!(
            corr.abs() < 1e-12,
            "feature {j}: E_d[(v - Phi w_MC) x_j] = {corr}"
        );
    }
    // The TD(1) fixed point is the least-squares fit.
    let gap = max_gap(&c.w_td1, &c.w_mc);
    assert!(gap < 1e-9, "w_TD(1) - w_MC = {gap}");
    // Tsitsiklis & Van Roy's bound: ||Phi w_TD - v||_D <= ||Pi v - v||_D / sqrt(1 - gamma^2),
    // and the value is not representable.
    let td_err = d_norm(&c.d, &v_td, &c.v);
    let mc_err = d_norm(&c.d, &v_mc, &c.v);
    eprintln!(
        "d {:?}\nv {:?}\nPhi w_TD {v_td:?}\nPhi w_MC {v_mc:?}\n\
         ||Phi w_TD - v||_D {td_err:.4}, ||Phi w_MC - v||_D {mc_err:.4}, \
         max |Phi w_TD - Phi w_MC| {:.4}",
        c.d,
        c.v,
        max_gap(&v_td, &v_mc)
    );
    assert!(mc_err > 0.1, "the value should not be representable");
    assert!(mc_err <= td_err && td_err <= mc_err / (1.0 - GAMMA * GAMMA).sqrt());
    // The two solutions differ clearly compared with the learning test's tolerances.
    assert!(max_gap(&v_td, &v_mc) > 5.0 * TOLERANCE_TD0.max(TOLERANCE_TD1));
}

#[test]
fn averaged_td0_weights_reach_the_td_fixed_point_and_td1_the_least_squares_fit() {
    let c = chain();
    let cumulant = Cumulant::Sensor(1);
    let mut b = Horde::builder(Table);
    let td0 = b
        .add(DemonSpec::new(
            "TD(0)",
            Question::new(cumulant.clone(), GAMMA),
            Answer::td(0.0, StepSize::Fixed(ALPHA_TD0)),
        ))
        .unwrap();
    let td1 = b
        .add(DemonSpec::new(
            "TD(1)",
            Question::new(cumulant, GAMMA),
            Answer::td(1.0, StepSize::Fixed(ALPHA_TD1)),
        ))
        .unwrap();
    let mut h = b.build().unwrap();

    let started = std::time::Instant::now();
    let mut rng = Lcg(99);
    let mut s = 0usize;
    h.start(&[s as f64, 0.0]).unwrap();
    let mut sums = [[0.0; FEATURES]; 2];
    let mut samples = 0usize;
    for t in 0..STEPS {
        let u = rng.next();
        let mut acc = 0.0;
        s = (0..STATES)
            .find(|&j| {
                acc += c.p[s][j];
                u < acc
            })
            .unwrap_or(STATES - 1);
        h.step(&[s as f64, c.reward[s]], false).unwrap();
        if t >= STEPS / 2 && t % SAMPLE_EVERY == 0 {
            for (sum, id) in sums.iter_mut().zip([td0, td1]) {
                for (a, w) in sum.iter_mut().zip(h.weights(id).unwrap()) {
                    *a += w;
                }
            }
            samples += 1;
        }
    }
    let elapsed = started.elapsed();
    eprintln!(
        "{STEPS} steps of a 2-demon horde in {elapsed:?} ({:.0} ns a step, sampling included)",
        elapsed.as_nanos() as f64 / STEPS as f64
    );

    let v_td = values(&c.w_td);
    let v_mc = values(&c.w_mc);
    for (k, (id, target, other, tolerance, name)) in [
        (td0, &v_td, &v_mc, TOLERANCE_TD0, "TD(0) vs w_TD"),
        (td1, &v_mc, &v_td, TOLERANCE_TD1, "TD(1) vs w_MC"),
    ]
    .into_iter()
    .enumerate()
    {
        let mean: Vec<f64> = sums[k].iter().map(|a| a / samples as f64).collect();
        let v_mean = values(&mean);
        let v_final = values(&h.weights(id).unwrap());
        let near = max_gap(&v_mean, target);
        let far = max_gap(&v_mean, other);
        eprintln!(
            "{name}: averaged values {v_mean:?}; max error to its fixed point {near:.4} \
             (final weights {:.4}), to the other solution {far:.4}",
            max_gap(&v_final, target)
        );
        assert!(near < tolerance, "{name}: {near} from its fixed point");
        assert!(
            far > 5.0 * tolerance,
            "{name}: only {far} from the other solution"
        );
    }
}
