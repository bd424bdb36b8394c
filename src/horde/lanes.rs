//! The per-demon part of a block's step as passes over its lanes: for a
//! block none of whose demons is frozen, every lane does the same arithmetic
//! as [`Block::learn_each`](super::block::Block) does demon by demon (so the
//! same bits), in loops the compiler vectorises, compiled like the column
//! kernels for the widest vector unit the CPU has ([`super::kernels`]).

use super::kernels::dispatch;
use super::trace::Plan;

/// What every lane of a step shares.
#[derive(Clone, Copy)]
pub(crate) struct LaneStep {
    /// gamma(S_{t+1}).
    pub gamma: f64,
    /// x̂: v' = U x_{t+1} + x̂ S (S is 0 in direct groups).
    pub x_hat: f64,
    /// P (deferred groups).
    pub p: f64,
    /// alpha_t (true online).
    pub alpha_t: f64,
    /// e_t . x_{t+1} in true units.
    pub ex: f64,
    /// |x_t ∩ x_{t+1}| (true online).
    pub overlap: f64,
    /// Rate of the UDE averages.
    pub ude_rate: f64,
    /// True online: A = delta + v - v_old and B = -alpha_t (v - v_old);
    /// otherwise A = alpha delta and B = 0.
    pub dutch: bool,
    /// The group defers its trace: S' = S + P A (otherwise S stays 0).
    pub deferred: bool,
}

impl LaneStep {
    /// A step's shared quantities: its plan's, gamma(S_{t+1}) and the UDE rate.
    pub fn new(plan: &Plan, gamma: f64, ude_rate: f64, dutch: bool, deferred: bool) -> Self {
        LaneStep {
            gamma,
            x_hat: plan.x_hat,
            p: plan.p,
            alpha_t: plan.alpha_t,
            ex: plan.ex,
            overlap: plan.overlap,
            ude_rate,
            dutch,
            deferred,
        }
    }
}

/// The lanes' state a step reads first.
pub(crate) struct Lanes<'a> {
    /// Pass 1's sums U x_{t+1} (or W x_{t+1}).
    pub acc: &'a [f64],
    pub s: &'a [f64],
    pub v: &'a [f64],
    pub v_old: &'a [f64],
    /// c + (1 - gamma) z of this step.
    pub cz: &'a [f64],
    /// alpha_t of each demon.
    pub alpha: &'a [f64],
}

/// delta_i = c + (1 - gamma) z + gamma v' - v and the update's A_i and B_i
/// of every lane, into `delta`, `a` and `b`; `bad` counts the lanes whose
/// delta, or whose update (A, B, S' as `Block::contain` sums them), is not finite.
#[inline(always)]
fn delta_impl(
    l: &Lanes<'_>,
    k: LaneStep,
    delta: &mut [f64],
    a: &mut [f64],
    b: &mut [f64],
    bad: &mut u32,
) {
    let n = l.acc.len();
    let (s, v, v_old, cz, alpha) = (
        &l.s[..n],
        &l.v[..n],
        &l.v_old[..n],
        &l.cz[..n],
        &l.alpha[..n],
    );
    let (delta, a, b) = (&mut delta[..n], &mut a[..n], &mut b[..n]);
    let mut count = 0u32;
    for i in 0..n {
        let v_next = l.acc[i] + k.x_hat * s[i];
        let d = cz[i] + k.gamma * v_next - v[i];
        let (ai, bi) = if k.dutch {
            let dv = v[i] - v_old[i];
            (d + dv, -k.alpha_t * dv)
        } else {
            (alpha[i] * d, 0.0)
        };
        let s_next = if k.deferred { s[i] + k.p * ai } else { 0.0 };
        let sum = ai.abs() + bi.abs() + s_next.abs();
        count += u32::from(!(sum as f32).is_finite()) + u32::from(!d.is_finite());
        delta[i] = d;
        a[i] = ai;
        b[i] = bi;
    }
    *bad = count;
}

/// Commits what [`lanes_delta`] computed: S' = S + P A (deferred; 0 for
/// direct groups), v = v' + A e.x' + B overlap, v_old = v', A and B as f32
/// for pass 2, and the UDE averages of delta.
#[inline(always)]
fn update_impl(
    k: LaneStep,
    (acc, delta, a, b): (&[f64], &[f64], &[f64], &[f64]),
    (s, v, v_old): (&mut [f64], &mut [f64], &mut [f64]),
    (a32, b32): (&mut [f32], &mut [f32]),
    (mean, sq): (&mut [f64], &mut [f64]),
) {
    let n = acc.len();
    let (delta, a, b) = (&delta[..n], &a[..n], &b[..n]);
    let (s, v, v_old) = (&mut s[..n], &mut v[..n], &mut v_old[..n]);
    let (a32, b32, mean, sq) = (&mut a32[..n], &mut b32[..n], &mut mean[..n], &mut sq[..n]);
    for i in 0..n {
        // v' and S' again from what `delta_impl` read (the same bits), not stored.
        let v_next = acc[i] + k.x_hat * s[i];
        s[i] = if k.deferred { s[i] + k.p * a[i] } else { 0.0 };
        v[i] = v_next + a[i] * k.ex + b[i] * k.overlap;
        v_old[i] = v_next;
        a32[i] = a[i] as f32;
        b32[i] = b[i] as f32;
        mean[i] += k.ude_rate * (delta[i] - mean[i]);
        sq[i] += k.ude_rate * (delta[i] * delta[i] - sq[i]);
    }
}

dispatch!(
    /// delta, A and B of every lane; `bad` counts the lanes with a non-finite one.
    lanes_delta => delta_impl(l: &Lanes<'_>, k: LaneStep, delta: &mut [f64], a: &mut [f64], b: &mut [f64], bad: &mut u32)
);
dispatch!(
    /// Commits every lane's step (see `update_impl`).
    lanes_update => update_impl(k: LaneStep, r: (&[f64], &[f64], &[f64], &[f64]), st: (&mut [f64], &mut [f64], &mut [f64]), w: (&mut [f32], &mut [f32]), u: (&mut [f64], &mut [f64]))
);
