//! Autostep (Mahmood, Sutton, Degris & Pilarski 2012) on badly scaled
//! inputs, where no single step size works, and Autostep-TD on the 5-state
//! random walk.
//!
//! The regression: y = w* . x + noise with x_1 ~ U[-1, 1],
//! x_2 ~ 1000 U[-1, 1], x_3 ~ 30 U[-1, 1], w* = (1.5, -0.002, 0.05) (each
//! term contributes O(1) to y) and noise ~ 0.1 U[-1, 1]. The error of a
//! weight vector is max_i |w_i - w*_i| * scale_i, each weight's error in
//! output units. LMS with a fixed alpha is stable only if alpha is below
//! about 2 / E[x_2^2] = 6e-6, and then x_1's weight moves by a fraction
//! alpha E[x_1^2] = 2e-6 of its distance per sample.

use horde::learn::{AutostepLms, AutostepParams, AutostepTd};

use crate::common::Lcg;

const SCALES: [f64; 3] = [1.0, 1000.0, 30.0];
const W_STAR: [f64; 3] = [1.5, -0.002, 0.05];
const NOISE: f64 = 0.1;
/// Samples every learner sees.
const SAMPLES: usize = 20_000;
const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

fn sample(rng: &mut Lcg) -> ([f64; 3], f64) {
    let x = SCALES.map(|s| s * rng.symmetric());
    let y = x.iter().zip(&W_STAR).map(|(x, w)| x * w).sum::<f64>() + NOISE * rng.symmetric();
    (x, y)
}

/// max_i |w_i - w*_i| scale_i, infinite if a weight is not finite.
fn error(w: &[f64]) -> f64 {
    if !w.iter().all(|w| w.is_finite()) {
        return f64::INFINITY;
    }
    w.iter()
        .zip(&W_STAR)
        .zip(&SCALES)
        .map(|((w, t), s)| ((w - t) * s).abs())
        .fold(0.0, f64::max)
}

/// Plain LMS with a fixed step size: w += alpha (y - w . x) x.
fn lms(alpha: f64, seed: u64) -> [f64; 3] {
    let mut rng = Lcg(seed);
    let mut w = [0.0; 3];
    for _ in 0..SAMPLES {
        let (x, y) = sample(&mut rng);
        let delta = y - x.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>();
        for (w, x) in w.iter_mut().zip(&x) {
            *w += alpha * delta * x;
        }
    }
    w
}

fn autostep(seed: u64) -> AutostepLms {
    let mut rng = Lcg(seed);
    let mut learner = AutostepLms::new(3).unwrap();
    for _ in 0..SAMPLES {
        let (x, y) = sample(&mut rng);
        learner.update(&x, y);
    }
    learner
}

#[test]
fn autostep_with_default_settings_fits_features_scaled_1000_apart() {
    // Over these seeds the error after 20,000 samples was 0.009..0.070 (it
    // is down to the noise floor of the adapted step sizes by 5,000
    // samples), with alpha settling near (0.011, 7e-7, 7e-6), that is
    // alpha_i E[x_i^2] near (0.004, 0.23, 0.002).
    const TOLERANCE: f64 = 0.25;
    for seed in SEEDS {
        let learner = autostep(seed);
        let e = error(&learner.w);
        eprintln!(
            "seed {seed}: Autostep error {e:.3}, w {:.5?}, alpha {:?}",
            learner.w,
            learner.alpha()
        );
        assert!(
            e < TOLERANCE,
            "seed {seed}: Autostep error {e}, w {:?}",
            learner.w
        );
    }
}

#[test]
fn a_fixed_step_size_tuned_for_the_small_feature_diverges() {
    // alpha = 0.1 suits x_1 (alpha E[x_1^2] = 0.03) but alpha x_2^2 is up to 1e5.
    for seed in SEEDS {
        let w = lms(0.1, seed);
        eprintln!("seed {seed}: LMS alpha 0.1 ends at {w:?}");
        assert!(
            error(&w) > 1e6,
            "seed {seed}: LMS with alpha 0.1 should diverge, got {w:?}"
        );
    }
}

#[test]
fn a_fixed_step_size_safe_for_the_large_feature_stalls() {
    // alpha = 1e-6 keeps alpha x_2^2 <= 1, but after 20,000 samples x_1's
    // weight has covered about 1% of the way: measured error 1.490 on every seed.
    for seed in SEEDS {
        let w = lms(1e-6, seed);
        let e = error(&w);
        eprintln!("seed {seed}: LMS alpha 1e-6 error {e:.3}, w {w:.5?}");
        assert!(e > 1.0, "seed {seed}: LMS with alpha 1e-6 error {e}");
        assert!((w[0] - W_STAR[0]).abs() > 1.0, "seed {seed}: w_1 {}", w[0]);
    }
}

#[test]
fn no_fixed_step_size_on_a_half_decade_grid_comes_close() {
    // From 1e-9 to 3: every alpha up to 3e-6 stalls (error 1.47 or more),
    // every alpha from 1e-5 diverges. Autostep's error on the same samples is 0.040.
    let autostep_error = error(&autostep(1).w);
    for k in -9..=0 {
        for factor in [1.0, 3.0] {
            let alpha = factor * 10f64.powi(k);
            let e = error(&lms(alpha, 1));
            eprintln!("alpha {alpha:.0e}: LMS error {e:.3} (Autostep {autostep_error:.3})");
            assert!(e > 1.0, "alpha {alpha}: LMS error {e}");
        }
    }
    assert!(autostep_error < 0.25);
}

#[test]
fn autostep_parameters_are_validated() {
    assert!(AutostepLms::new(0).is_err());
    let ok = AutostepParams::defaults(4);
    assert_eq!((ok.mu, ok.tau, ok.alpha_0), (0.01, 1e4, 0.25));
    for bad in [
        AutostepParams { mu: -0.1, ..ok },
        AutostepParams { mu: f64::NAN, ..ok },
        AutostepParams { tau: 0.0, ..ok },
        AutostepParams { alpha_0: 0.0, ..ok },
        AutostepParams {
            alpha_0: f64::INFINITY,
            ..ok
        },
    ] {
        assert!(AutostepLms::with_params(4, bad).is_err(), "{bad:?}");
        assert!(AutostepTd::with_params(4, bad).is_err(), "{bad:?}");
    }
    assert!(AutostepTd::with_params(4, AutostepParams { mu: 0.0, ..ok }).is_ok());
}

/// Random sorted active-index lists over `n` features, 1..=3 active.
fn random_features(rng: &mut Lcg, n: usize) -> Vec<u32> {
    let k = 1 + (rng.next() * 3.0) as usize;
    let mut x: Vec<u32> = (0..k).map(|_| (rng.next() * n as f64) as u32).collect();
    x.sort_unstable();
    x.dedup();
    x
}

#[test]
fn autostep_td_with_gamma_and_lambda_zero_is_autostep_lms_on_0_1_inputs() {
    const N: usize = 8;
    let mut rng = Lcg(3);
    let mut td = AutostepTd::new(N).unwrap();
    let mut lms = AutostepLms::new(N).unwrap();
    for step in 0..5_000 {
        let x = random_features(&mut rng, N);
        let mut dense = [0.0; N];
        for &j in &x {
            dense[j as usize] = 1.0;
        }
        let y = x.iter().map(|&j| f64::from(j) - 3.0).sum::<f64>() + rng.symmetric();
        let d_td = td.update(&x, &[], 0.0, y, 0.0);
        let d_lms = lms.update(&dense, y);
        assert_eq!(d_td, d_lms, "step {step}");
        assert_eq!(td.w, lms.w, "step {step}");
        assert_eq!(td.alpha(), lms.alpha(), "step {step}");
    }
}

#[test]
fn autostep_td_learns_the_five_state_random_walk() {
    // Sutton & Barto, 2nd ed., Example 6.2: states A..E, start in C, step
    // left or right with probability 1/2, reward 1 only on leaving E to the
    // right, gamma = 1; the values are 1/6, ..., 5/6. Tabular features,
    // default Autostep settings (alpha_0 = 1/5), 5,000 episodes, weights
    // averaged over the second half. Measured over these seeds: RMS error of
    // the average at most 0.018, of the final weights at most 0.085; every
    // alpha_i fell from 0.2 to between 0.04 and 0.15 as the noise of the
    // returns showed.
    let truth: Vec<f64> = (1..=5).map(|i| f64::from(i) / 6.0).collect();
    let rms = |w: &[f64]| {
        (w.iter()
            .zip(&truth)
            .map(|(w, t)| (w - t).powi(2))
            .sum::<f64>()
            / 5.0)
            .sqrt()
    };
    const EPISODES: usize = 5_000;
    for lambda in [0.0, 0.5] {
        for seed in 1..=5 {
            let mut rng = Lcg(seed);
            let mut td = AutostepTd::new(5).unwrap();
            let mut avg = [0.0; 5];
            for episode in 0..EPISODES {
                td.start();
                let mut s = 2usize;
                let mut trace_decay = 0.0;
                loop {
                    let right = rng.next() < 0.5;
                    let next = match (s, right) {
                        (0, false) => None,
                        (4, true) => None,
                        (s, true) => Some(s + 1),
                        (s, false) => Some(s - 1),
                    };
                    let reward = if s == 4 && right { 1.0 } else { 0.0 };
                    match next {
                        Some(n) => {
                            td.update(&[s as u32], &[n as u32], trace_decay, reward, 1.0);
                            s = n;
                            trace_decay = lambda;
                        }
                        None => {
                            td.update(&[s as u32], &[], trace_decay, reward, 0.0);
                            break;
                        }
                    }
                }
                if episode >= EPISODES / 2 {
                    for (a, w) in avg.iter_mut().zip(&td.w) {
                        *a += w / (EPISODES - EPISODES / 2) as f64;
                    }
                }
            }
            let (final_rms, avg_rms) = (rms(&td.w), rms(&avg));
            eprintln!(
                "lambda {lambda}, seed {seed}: RMS final {final_rms:.3}, averaged {avg_rms:.3}, alpha {:.3?}",
                td.alpha()
            );
            assert!(
                avg_rms < 0.05,
                "lambda {lambda}, seed {seed}: averaged RMS {avg_rms}"
            );
            assert!(
                final_rms < 0.2,
                "lambda {lambda}, seed {seed}: final RMS {final_rms}"
            );
            assert!(
                td.alpha().iter().all(|&a| a < 0.2),
                "lambda {lambda}, seed {seed}: step sizes should shrink in a noisy problem: {:?}",
                td.alpha()
            );
        }
    }
}
