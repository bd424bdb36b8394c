//! Autostep TD(lambda) demons inside a horde against Autostep written out
//! here from its equations (Mahmood et al. 2012, Table 1, with the trace in
//! place of x where it multiplies delta; the `learn::autostep` docs), over a
//! stream with episode ends and state-dependent continuations.

use horde::features::{FeatureMap, TileCoder};
use horde::learn::{Answer, Learner, StepSize};
use horde::question::{Cumulant, Question, StateValue};
use horde::{DemonSpec, Horde};

use crate::common::{Lcg, kinds};

const MU: f64 = 0.01;
const TAU: f64 = 1e4;

/// One Autostep-TD demon, dense and in f64.
struct Autostep {
    w: Vec<f64>,
    e: Vec<f64>,
    alpha: Vec<f64>,
    h: Vec<f64>,
    v: Vec<f64>,
}

impl Autostep {
    fn new(n: usize, alpha_0: f64) -> Self {
        Autostep {
            w: vec![0.0; n],
            e: vec![0.0; n],
            alpha: vec![alpha_0; n],
            h: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    fn value(&self, x: &[u32]) -> f64 {
        x.iter().map(|&j| self.w[j as usize]).sum()
    }

    /// e = gamma_t lambda_t e + x_t; delta = r + gamma' w . x' - w . x; then
    /// for active i: g = delta h_i, v_i = max(|g|, v_i + alpha_i e_i (|g| - v_i) / tau),
    /// alpha_i *= exp(mu g / v_i); alpha /= max(sum_i alpha_i e_i, 1);
    /// h_i *= max(0, 1 - alpha_i e_i) on active i; w += alpha delta e; h += alpha delta e.
    fn update(&mut self, x: &[u32], x_next: &[u32], decay: f64, reward: f64, gamma: f64) {
        for e in &mut self.e {
            *e *= decay;
        }
        for &j in x {
            self.e[j as usize] += 1.0;
        }
        let delta = reward + gamma * self.value(x_next) - self.value(x);
        let mut effective = 0.0;
        for &j in x {
            let i = j as usize;
            let g = delta * self.h[i];
            self.v[i] = g
                .abs()
                .max(self.v[i] + self.alpha[i] * self.e[i] * (g.abs() - self.v[i]) / TAU);
            if self.v[i] != 0.0 {
                self.alpha[i] *= (MU * g / self.v[i]).exp();
            }
            effective += self.alpha[i] * self.e[i];
        }
        if effective > 1.0 {
            self.alpha.iter_mut().for_each(|a| *a /= effective);
        }
        for &j in x {
            let i = j as usize;
            self.h[i] *= (1.0 - self.alpha[i] * self.e[i]).max(0.0);
        }
        for i in 0..self.w.len() {
            let step = self.alpha[i] * delta * self.e[i];
            self.w[i] += step;
            self.h[i] += step;
        }
    }
}

#[test]
fn autostep_demons_in_a_horde_compute_what_autostep_computes() {
    let coder: TileCoder = kinds::coder();
    let (n, m) = (coder.len(), coder.max_active());
    let gamma_fn = |o: &[f64]| if o[0] > 0.9 { 0.0 } else { 0.8 };
    let demons = [
        (Cumulant::Sensor(0), StateValue::Constant(0.9), 0.9, 0.5),
        (Cumulant::Sensor(1), StateValue::Constant(0.0), 0.0, 0.2),
        (
            Cumulant::Constant(1.0),
            StateValue::custom(gamma_fn),
            0.7,
            1.0,
        ),
    ];
    let mut b = Horde::builder(kinds::coder()).threads(1);
    let mut mine = Vec::new();
    for (k, (c, g, l, a)) in demons.iter().enumerate() {
        b.add(DemonSpec::new(
            format!("autostep {k}"),
            Question::new(c.clone(), g.clone()),
            Answer::td(*l, StepSize::PerActive(*a)).with_learner(Learner::Autostep),
        ))
        .unwrap();
        // A per-active step size starts every alpha_i at alpha / (most active features).
        mine.push(Autostep::new(n, a / m as f64));
    }
    let mut h = b.build().unwrap();
    let mut rng = Lcg(21);
    let mut o = vec![rng.next(), rng.next(), rng.next()];
    h.start(&o).unwrap();
    let mut x = h.active().to_vec();
    let mut decay = [0.0; 3];
    let mut worst = 0.0f64;
    for t in 0..2_000 {
        let next = vec![rng.next(), rng.next(), rng.next()];
        let terminal = t % 83 == 82;
        h.step(&next, terminal).unwrap();
        let x_next = h.active().to_vec();
        for (k, (c, g, l, _)) in demons.iter().enumerate() {
            let gamma = if terminal { 0.0 } else { g.eval(&next) };
            mine[k].update(&x, &x_next, decay[k], c.eval(&next), gamma);
            decay[k] = gamma * l;
            let (p, q) = (h.predictions()[k], mine[k].value(&x_next));
            worst = worst.max((p - q).abs() / q.abs().max(1.0));
        }
        (o, x) = (next, x_next);
    }
    let _ = o;
    eprintln!("worst relative difference {worst:.2e}");
    assert!(worst < 1e-9, "{worst:.2e}");
}
