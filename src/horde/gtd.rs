//! GTD(lambda) in a block: the secondary weights H, which only GTD groups
//! keep, and their step (Maei 2011).

use super::block::{Block, Member, StepInput, checked};
use super::columns::Columns;
use super::group::GroupView;
use super::kernels;
use super::trace::max_abs32;
use crate::learn::StepSize;

/// A GTD(lambda) block's secondary weights and the buffers of its step.
pub(crate) struct Gtd {
    /// H, `features * len`, feature-major like the block's weights.
    pub h: Columns,
    /// h_i . x_t.
    pub g: Vec<f64>,
    /// Each demon's step size beta of H.
    beta: Vec<StepSize>,
    /// e_t . h_i.
    eh: Vec<f64>,
    /// h_i . x_{t+1}.
    h_next: Vec<f64>,
    /// The x_{t+1} correction of w, the trace step of h, the x_t correction of h.
    w_next: Vec<f32>,
    h_trace: Vec<f32>,
    h_now: Vec<f32>,
}

impl Gtd {
    /// Zero secondary weights for `members` over `features` columns.
    pub fn new(members: &[Member], features: usize) -> Self {
        let len = members.len();
        Gtd {
            h: Columns::zeroed(features * len),
            g: vec![0.0; len],
            beta: members.iter().map(|m| m.secondary_step_size).collect(),
            eh: vec![0.0; len],
            h_next: vec![0.0; len],
            w_next: vec![0.0; len],
            h_trace: vec![0.0; len],
            h_now: vec![0.0; len],
        }
    }
}

impl Block {
    /// One GTD(lambda) step with the trace held directly (Maei 2011):
    /// w += alpha (delta e - gamma' (1 - lambda') (e . h) x'), h += beta (delta e - (h . x) x),
    /// with e . h and h . x read from h as it was before the step.
    pub(crate) fn step_gtd(&mut self, view: &GroupView<'_>, input: &StepInput<'_>) {
        let mut gtd = self
            .gtd
            .take()
            .expect("a GTD(lambda) block keeps its secondary weights");
        let plan = view.plan;
        let len = self.len;
        let mut clock = input.clock();
        // e_t . h_i over the trace's columns, h_i . x_{t+1}, then w_i . x_{t+1}.
        kernels::sum_weighted(&gtd.h, len, &plan.cols, &plan.a, &mut gtd.eh, &mut self.a32);
        kernels::sum_columns(&gtd.h, len, input.x_next, &mut gtd.h_next, &mut self.a32);
        kernels::sum_columns(&self.w, len, input.x_next, &mut self.acc, &mut self.a32);
        input.lap(&mut clock, |p| &p.pass1);
        let correction = view.sig.gamma * (1.0 - view.sig.lambda);
        for i in 0..len {
            let v_next = self.acc[i];
            let delta = self.td_error(i, v_next, view.sig.gamma, input);
            let alpha = self.alpha_at(i, input.active_now);
            let beta = gtd.beta[i].at(input.active_now);
            let update = [
                alpha * delta,
                -alpha * correction * gtd.eh[i],
                beta * delta,
                -beta * gtd.g[i],
            ];
            let [a, b, c, d] = self.contain(i, input.step, update).unwrap_or([0.0; 4]);
            self.v[i] = v_next + a * plan.ex + b * input.x_next.len() as f64;
            gtd.g[i] = gtd.h_next[i] + c * plan.ex + d * plan.overlap;
            self.a32[i] = a as f32;
            gtd.w_next[i] = b as f32;
            gtd.h_trace[i] = c as f32;
            gtd.h_now[i] = d as f32;
        }
        input.lap(&mut clock, |p| &p.per_demon);
        // One bound covers W and H: the larger of the two arrays' changes.
        let trace = plan.a_max;
        let change = (trace * max_abs32(&self.a32) + max_abs32(&gtd.w_next))
            .max(trace * max_abs32(&gtd.h_trace) + max_abs32(&gtd.h_now));
        let mut bad = checked(&mut self.w_max, &mut self.bad, change);
        let a32 = &self.a32;
        kernels::axpy(
            &mut self.w,
            len,
            &plan.cols,
            &plan.a,
            a32,
            bad.as_deref_mut(),
        );
        kernels::add(
            &mut self.w,
            len,
            input.x_next,
            &gtd.w_next,
            bad.as_deref_mut(),
        );
        kernels::axpy(
            &mut gtd.h,
            len,
            &plan.cols,
            &plan.a,
            &gtd.h_trace,
            bad.as_deref_mut(),
        );
        kernels::add(&mut gtd.h, len, input.x, &gtd.h_now, bad);
        self.gtd = Some(gtd);
        self.freeze_bad(input.step);
        self.rebound_after_freezing();
        input.lap(&mut clock, |p| &p.pass2);
    }
}
