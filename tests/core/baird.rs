//! Baird's counterexample (Baird 1995; Sutton & Barto, 2nd ed., Example 11.1,
//! Figures 11.2 and 11.5): off-policy semi-gradient TD(0) diverges, the
//! gradient-TD learners TDC and GTD(0) drive the projected Bellman error to 0.
//!
//! Seven states, eight weights. Upper state i (i = 1..6) has value
//! 2 w_i + w_8, the lower state 7 has w_7 + 2 w_8. The behaviour policy takes
//! the dashed action with probability 6/7 (to one of the six upper states
//! uniformly) and the solid action with probability 1/7 (to state 7); the
//! target policy always takes the solid action, so rho = 7 after solid and 0
//! after dashed. Every reward is 0, gamma = 0.99, the task is continuing, and
//! the weights start at (1, 1, 1, 1, 1, 1, 10, 1). The next state does not
//! depend on the current one, so the behaviour's state distribution d is
//! uniform, 1/7 each.
//!
//! The projected Bellman error is computed exactly with faer:
//! PBE(w) = ||Pi (T_pi v_w - v_w)||^2_D = g^T C^+ g, with D = diag(d),
//! g = Phi^T D delta_w, C = Phi^T D Phi (8 x 8 of rank 7, hence the
//! pseudo-inverse) and delta_w(s) = gamma v_w(7) - v_w(s) the expected TD
//! error under pi.

use faer::{Mat, Side};
use horde::learn::{GtdLambda, OffPolicySignals, OffPolicyTd, Tdc};

use crate::common::Lcg;

const STATES: usize = 7;
const WEIGHTS: usize = 8;
const GAMMA: f64 = 0.99;
const W0: [f64; WEIGHTS] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 1.0];
/// The lower state, index 6 (state 7 of the book).
const LOWER: usize = 6;

/// The feature vector of state `s` (0-based; 6 is the lower state).
fn features(s: usize) -> [f64; WEIGHTS] {
    let mut x = [0.0; WEIGHTS];
    if s == LOWER {
        x[6] = 1.0;
        x[7] = 2.0;
    } else {
        x[s] = 2.0;
        x[7] = 1.0;
    }
    x
}

fn value(w: &[f64], s: usize) -> f64 {
    features(s).iter().zip(w).map(|(x, w)| x * w).sum()
}

fn norm(w: &[f64]) -> f64 {
    w.iter().map(|w| w * w).sum::<f64>().sqrt()
}

/// Everything needed for PBE(w) = g^T C^+ g.
struct Pbe {
    /// C^+, the pseudo-inverse of C = Phi^T D Phi.
    c_pinv: Mat<f64>,
    /// Eigenvalues of C, nondecreasing.
    eigenvalues: Vec<f64>,
}

impl Pbe {
    fn new() -> Self {
        let d = 1.0 / STATES as f64;
        let phi = Mat::from_fn(STATES, WEIGHTS, |s, i| features(s)[i]);
        let c = phi.transpose() * &phi * d;
        let evd = c.self_adjoint_eigen(Side::Lower).unwrap();
        let eigenvalues: Vec<f64> = (0..WEIGHTS).map(|k| evd.S()[k]).collect();
        let largest = eigenvalues.iter().fold(0.0f64, |m, &s| m.max(s.abs()));
        let u = evd.U();
        // C^+ = sum over the non-zero eigenvalues of u_k u_k^T / s_k.
        let mut c_pinv = Mat::zeros(WEIGHTS, WEIGHTS);
        for (k, &s) in eigenvalues.iter().enumerate() {
            if s.abs() > 1e-9 * largest {
                for i in 0..WEIGHTS {
                    for j in 0..WEIGHTS {
                        c_pinv[(i, j)] += u[(i, k)] * u[(j, k)] / s;
                    }
                }
            }
        }
        Pbe {
            c_pinv,
            eigenvalues,
        }
    }

    /// The expected TD error of each state under the target policy.
    fn td_errors(w: &[f64]) -> Vec<f64> {
        let next = value(w, LOWER);
        (0..STATES).map(|s| GAMMA * next - value(w, s)).collect()
    }

    /// The projected Bellman error PBE(w).
    fn at(&self, w: &[f64]) -> f64 {
        let d = 1.0 / STATES as f64;
        let delta = Self::td_errors(w);
        let g = Mat::from_fn(WEIGHTS, 1, |i, _| {
            (0..STATES)
                .map(|s| features(s)[i] * d * delta[s])
                .sum::<f64>()
        });
        let pbe = g.transpose() * &self.c_pinv * &g;
        pbe[(0, 0)]
    }

    /// The Bellman error ||delta_w||^2_D, without the projection.
    fn bellman_error(w: &[f64]) -> f64 {
        Self::td_errors(w).iter().map(|e| e * e).sum::<f64>() / STATES as f64
    }
}

/// One behaviour step from any state: (next state, rho).
fn behave(rng: &mut Lcg) -> (usize, f64) {
    if rng.next() < 1.0 / 7.0 {
        (LOWER, 7.0)
    } else {
        ((rng.next() * 6.0) as usize % 6, 0.0)
    }
}

fn signals(rho: f64, alpha: f64, beta: f64) -> OffPolicySignals {
    OffPolicySignals {
        rho,
        trace_decay: 0.0,
        alpha,
        beta,
        reward: 0.0,
        gamma: GAMMA,
        lambda_next: 0.0,
    }
}

#[test]
fn projected_bellman_error_is_the_bellman_error_here_and_vanishes_on_v_pi() {
    let pbe = Pbe::new();
    eprintln!("eigenvalues of Phi^T D Phi: {:?}", pbe.eigenvalues);
    // Eight weights, seven states: exactly one zero eigenvalue.
    assert!(pbe.eigenvalues[0].abs() < 1e-12);
    assert!(pbe.eigenvalues[1] > 0.1);
    // Phi has full row rank, so Pi is the identity on value functions and the
    // PBE is the plain Bellman error.
    for w in [W0.to_vec(), vec![0.3, -1.0, 2.0, 0.0, 5.0, 1.0, -7.0, 0.5]] {
        let (p, b) = (pbe.at(&w), Pbe::bellman_error(&w));
        eprintln!("PBE {p:.6}, BE {b:.6}");
        assert!((p - b).abs() <= 1e-9 * b.max(1.0), "PBE {p}, BE {b}");
    }
    assert!(pbe.at(&W0).sqrt() > 1.0);
    // v_pi = 0 is reached exactly by w = 0 and by w proportional to (1, ..., 1, 4, -2).
    assert_eq!(pbe.at(&[0.0; WEIGHTS]), 0.0);
    assert!(pbe.at(&[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.0, -2.0]) < 1e-20);
}

/// Seeds of the behaviour's random walk; each test runs all of them.
const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

/// The semi-gradient TD(0) step size of Sutton & Barto's Figure 11.2.
const ALPHA_TD: f64 = 0.01;
/// TDC's step sizes of Sutton & Barto's Figure 11.5.
const ALPHA_TDC: f64 = 0.005;
const BETA_TDC: f64 = 0.05;

#[test]
fn off_policy_semi_gradient_td0_diverges() {
    // Over 20 seeds ||w|| (10.3 at the start) was 292..586 after 1,000
    // steps, 2.7e3..7.5e3 after 2,000 and 2.6e6..1.4e7 after 5,000, growing
    // about tenfold every 1,000 steps.
    for seed in SEEDS {
        let mut td = OffPolicyTd::new(WEIGHTS).unwrap();
        td.w = W0.to_vec();
        let mut norms = vec![norm(&td.w)];
        let mut rng = Lcg(seed);
        let mut s = (rng.next() * 7.0) as usize % 7;
        for t in 1..=5_000 {
            let (next, rho) = behave(&mut rng);
            td.update_dense(&features(s), &features(next), signals(rho, ALPHA_TD, 0.0));
            s = next;
            if t % 1000 == 0 {
                norms.push(norm(&td.w));
            }
        }
        eprintln!("seed {seed}: ||w|| every 1,000 steps {norms:.0?}");
        assert!(
            norms.windows(2).all(|p| p[1] > 2.0 * p[0]),
            "seed {seed}: ||w|| should keep growing: {norms:?}"
        );
        assert!(
            norms[5] > 1e5,
            "seed {seed}: ||w|| {} after 5,000 steps",
            norms[5]
        );
    }
}

#[test]
fn tdc_and_gtd0_drive_the_projected_bellman_error_to_zero() {
    // Over 20 seeds sqrt(PBE) fell from 8.22 to 0.04..0.22 after 1,000
    // steps, 0.004..0.027 after 2,000 and 0.0001..0.017 after 5,000, then
    // stayed there (the noise floor of constant step sizes); ||w|| stays
    // near 9, far from the minimum-norm solution w = 0, as in the book.
    const STEPS: usize = 5_000;
    const TOLERANCE: f64 = 0.05;
    let pbe = Pbe::new();
    let start = pbe.at(&W0).sqrt();
    for seed in SEEDS {
        let mut tdc = Tdc::new(WEIGHTS).unwrap();
        tdc.w = W0.to_vec();
        let mut gtd = GtdLambda::new(WEIGHTS).unwrap();
        gtd.w = W0.to_vec();
        let mut gap: f64 = 0.0;
        let mut rng = Lcg(seed);
        let mut s = (rng.next() * 7.0) as usize % 7;
        for _ in 0..STEPS {
            let (next, rho) = behave(&mut rng);
            let (x, x1) = (features(s), features(next));
            let d_tdc = tdc.update_dense(&x, &x1, signals(rho, ALPHA_TDC, BETA_TDC));
            let d_gtd = gtd.update_dense(&x, &x1, signals(rho, ALPHA_TDC, BETA_TDC));
            s = next;
            gap = tdc
                .w
                .iter()
                .zip(&gtd.w)
                .map(|(a, b)| (a - b).abs())
                .fold(gap.max((d_tdc - d_gtd).abs()), f64::max);
        }
        let (root_tdc, root_gtd) = (pbe.at(&tdc.w).sqrt(), pbe.at(&gtd.w).sqrt());
        let ve = (0..STATES).map(|s| value(&tdc.w, s).powi(2)).sum::<f64>() / STATES as f64;
        eprintln!(
            "seed {seed}: sqrt(PBE) {start:.3} -> TDC {root_tdc:.5}, GTD(0) {root_gtd:.5}; \
             sqrt(VE) {:.3}; largest TDC-GTD(0) gap {gap:.1e}",
            ve.sqrt()
        );
        assert!(
            root_tdc < TOLERANCE,
            "seed {seed}: TDC sqrt(PBE) {root_tdc}"
        );
        assert!(
            root_gtd < TOLERANCE,
            "seed {seed}: GTD(0) sqrt(PBE) {root_gtd}"
        );
        // TDC is GTD(0) without a stored trace: the same numbers up to rounding.
        assert!(gap < 1e-10, "seed {seed}: TDC and GTD(0) differ by {gap}");
    }
}
