//! What a group has learned, as a checkpoint holds it: the trace and each
//! block's per-demon values as serde values, the weights as raw float
//! arrays after them (see [`crate::checkpoint`]).
//!
//! One type per level serves both ways: saving borrows the group's own
//! buffers (`Cow::Borrowed`), loading decodes owned ones, so that the saved
//! and the loaded fields cannot drift apart.

use std::borrow::Cow;

use super::block::Block;
use super::group::Group;
use super::runs::{Runs, RunsState};
use super::trace::{MAX_CLOSED, Shared, slot};
use crate::checkpoint::{Reader, Writer};
use crate::error::Result;

/// What a group has learned besides its weights.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct GroupState<'a> {
    /// The trace's columns and values (deferred: c_j, with its epoch in `epoch`).
    idx: Cow<'a, [u32]>,
    val: Cow<'a, [f64]>,
    epoch: Vec<u64>,
    /// Deferred: P.
    scale: f64,
    alpha_t: f64,
    /// Deferred: the open and the oldest live epoch, π(k, cur) oldest first.
    cur: u64,
    oldest: u64,
    pi: Vec<f64>,
    blocks: Vec<BlockState<'a>>,
}

/// What a block has learned besides its weights W (or U) and H.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct BlockState<'a> {
    v: Cow<'a, [f64]>,
    v_old: Cow<'a, [f64]>,
    s: Cow<'a, [f64]>,
    /// R'_k of the closed live epochs, oldest first (deferred only).
    r: Vec<f64>,
    /// h . x_t (GTD(lambda) only).
    g: Cow<'a, [f64]>,
    delta_mean: Cow<'a, [f64]>,
    delta_sq: Cow<'a, [f64]>,
    nonfinite: Cow<'a, [Option<u64>]>,
    delta: Cow<'a, [f64]>,
    /// The columns whose writes wait (deferred f32 blocks, see [`super::runs`]).
    runs: RunsState,
}

/// A state as decoded from a file.
pub(crate) type LoadedGroup = GroupState<'static>;

impl Group {
    /// What the group has learned, borrowed where it lies.
    pub fn state(&self) -> GroupState<'_> {
        let (mut state, closed) = match &self.trace {
            Shared::Direct { trace, .. } => (
                GroupState {
                    idx: Cow::Borrowed(&trace.idx),
                    val: Cow::Borrowed(&trace.val),
                    epoch: Vec::new(),
                    scale: 1.0,
                    alpha_t: self.alpha_t,
                    cur: 0,
                    oldest: 0,
                    pi: Vec::new(),
                    blocks: Vec::new(),
                },
                0..0,
            ),
            Shared::Deferred { epochs: tr, .. } => {
                let support = || tr.entries().enumerate().filter(|(_, e)| e.coef != 0.0);
                (
                    GroupState {
                        idx: support().map(|(j, _)| j as u32).collect(),
                        val: support().map(|(_, e)| e.coef).collect(),
                        epoch: support().map(|(_, e)| e.epoch).collect(),
                        scale: tr.scale,
                        alpha_t: self.alpha_t,
                        cur: tr.cur,
                        oldest: tr.oldest,
                        pi: (tr.oldest..=tr.cur).map(|k| tr.pi(k)).collect(),
                        blocks: Vec::new(),
                    },
                    tr.oldest..tr.cur,
                )
            }
        };
        state.blocks = self
            .blocks
            .iter()
            .map(|b| b.state(closed.clone()))
            .collect();
        state
    }

    /// Why `state` cannot be this group's, if it cannot.
    pub fn mismatch(&self, state: &GroupState<'_>) -> Option<String> {
        if state.blocks.len() != self.blocks.len() {
            return Some(format!(
                "{} blocks of demons where this horde has {} (saved from a horde whose blocks \
                 were sized otherwise: another `block_demons`, or a version with another default)",
                state.blocks.len(),
                self.blocks.len()
            ));
        }
        let sorted = state.idx.windows(2).all(|w| w[0] < w[1]);
        if state.idx.len() != state.val.len()
            || !sorted
            || state
                .idx
                .last()
                .is_some_and(|&j| j as usize >= self.features)
        {
            return Some("a trace that is not a sorted list of this horde's features".into());
        }
        let closed = match &self.trace {
            Shared::Deferred { .. } => {
                let live = state.cur.checked_sub(state.oldest);
                let ok = live.is_some_and(|l| l <= MAX_CLOSED)
                    && state.pi.len() as u64 == live.unwrap_or(0) + 1
                    && state.epoch.len() == state.idx.len()
                    && state
                        .epoch
                        .iter()
                        .all(|k| (state.oldest..=state.cur).contains(k));
                if !ok {
                    return Some("a deferred trace whose epochs do not fit together".into());
                }
                (state.cur - state.oldest) as usize
            }
            Shared::Direct { .. } => {
                if !state.epoch.is_empty() || !state.pi.is_empty() {
                    return Some(
                        "a deferred trace where the horde holds its trace directly".into(),
                    );
                }
                0
            }
        };
        self.blocks
            .iter()
            .zip(&state.blocks)
            .find_map(|(b, s)| b.mismatch(s, closed))
    }

    /// Takes `state` over; [`mismatch`](Self::mismatch) must have passed.
    pub fn import(&mut self, state: LoadedGroup) {
        self.alpha_t = state.alpha_t;
        let closed = match &mut self.trace {
            Shared::Deferred { epochs: tr, .. } => {
                tr.load(&state.idx, &state.val, &state.epoch, state.cur);
                tr.oldest = state.oldest;
                for (k, &pi) in (state.oldest..=state.cur).zip(&state.pi) {
                    tr.pi[slot(k) as usize] = pi;
                }
                tr.scale = state.scale;
                state.oldest..state.cur
            }
            Shared::Direct { trace, .. } => {
                trace.idx = state.idx.into_owned();
                trace.val = state.val.into_owned();
                0..0
            }
        };
        for (b, s) in self.blocks.iter_mut().zip(&state.blocks) {
            b.import(s, closed.clone());
        }
    }

    /// Writes every block's W (or U) and H, raw, after the group's state.
    pub fn write_weights(&self, w: &mut Writer) -> Result<()> {
        for b in &self.blocks {
            w.put_floats(&b.stored_weights())?;
            w.put_floats(b.gtd.as_ref().map_or(&[], |g| &g.h))?;
        }
        Ok(())
    }

    /// Skips what [`write_weights`](Self::write_weights) wrote, checking every array's length.
    pub fn skip_weights(&self, r: &mut Reader) -> Result<()> {
        for b in &self.blocks {
            if b.half {
                // The f16 store takes only weights in its range: checked here,
                // before anything changes.
                let mut values = vec![0.0f32; b.stored_len()];
                r.read_floats(&mut values)?;
                super::rounding::check_f16_range(&values)?;
            } else {
                r.skip_floats(b.stored_len())?;
            }
            r.skip_floats(b.gtd.as_ref().map_or(0, |g| g.h.len()))?;
        }
        Ok(())
    }

    /// Reads what [`write_weights`](Self::write_weights) wrote straight into the blocks.
    pub fn read_weights(&mut self, r: &mut Reader) -> Result<()> {
        for b in &mut self.blocks {
            if b.half {
                let mut values = vec![0.0f32; b.stored_len()];
                r.read_floats(&mut values)?;
                b.set_stored_weights(&values)?;
            } else if b.stride == b.len {
                r.read_floats(&mut b.w)?;
            } else {
                let mut values = vec![0.0f32; b.stored_len()];
                r.read_floats(&mut values)?;
                b.set_stored_weights(&values)?;
            }
            match &mut b.gtd {
                Some(g) => r.read_floats(&mut g.h)?,
                None => r.read_floats(&mut [])?,
            }
            b.measure_bounds();
        }
        Ok(())
    }
}

impl Block {
    fn state(&self, closed: std::ops::Range<u64>) -> BlockState<'_> {
        BlockState {
            v: Cow::Borrowed(&self.v),
            v_old: Cow::Borrowed(&self.v_old),
            s: Cow::Borrowed(&self.s[..self.len]),
            r: closed.flat_map(|k| self.ring(k).iter().copied()).collect(),
            g: Cow::Borrowed(self.gtd.as_ref().map_or(&[], |g| &g.g)),
            delta_mean: Cow::Borrowed(&self.delta_mean),
            delta_sq: Cow::Borrowed(&self.delta_sq),
            nonfinite: Cow::Borrowed(&self.nonfinite),
            delta: Cow::Borrowed(&self.delta),
            runs: self.runs.state(self.len),
        }
    }

    fn mismatch(&self, s: &BlockState<'_>, closed: usize) -> Option<String> {
        let len = self.len;
        let per_demon = [&s.v, &s.v_old, &s.s, &s.delta_mean, &s.delta_sq, &s.delta];
        let g_len = self.gtd.as_ref().map_or(0, |_| len);
        let ok = s.nonfinite.len() == len
            && s.r.len() == closed * len
            && s.g.len() == g_len
            && per_demon.iter().all(|v| v.len() == len);
        if !ok {
            return Some(format!(
                "a block of another size or kind than this horde's {len} demons"
            ));
        }
        Runs::mismatch(&s.runs, self.features(), len)
    }

    /// Copies `s` in (the shapes were checked), keeping this block's own
    /// buffers so that repeated loads do not fragment the heap.
    fn import(&mut self, s: &BlockState<'_>, closed: std::ops::Range<u64>) {
        let (len, stride) = (self.len, self.stride);
        for (k, r) in closed.zip(s.r.chunks_exact(len.max(1))) {
            self.r[slot(k) as usize * stride..][..len].copy_from_slice(r);
        }
        self.v.copy_from_slice(&s.v);
        self.v_old.copy_from_slice(&s.v_old);
        self.s[..len].copy_from_slice(&s.s);
        if let Some(g) = &mut self.gtd {
            g.g.copy_from_slice(&s.g);
        }
        self.delta_mean.copy_from_slice(&s.delta_mean);
        self.delta_sq.copy_from_slice(&s.delta_sq);
        self.nonfinite.copy_from_slice(&s.nonfinite);
        self.frozen = self.nonfinite.iter().filter(|f| f.is_some()).count();
        self.delta.copy_from_slice(&s.delta);
        let features = self.features();
        self.runs.import(&s.runs, features, len, stride);
    }
}
