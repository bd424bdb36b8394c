//! The incremental step of a deferred group whose pass-2 writes are uniform:
//! a column written on consecutive steps is read and written once per run
//! of steps, not once per step.
//!
//! With an accumulating trace on binary features, pass 2 of a deferred step
//! adds the same vector to every column of x_{t+1}: U_j += a_t S_t with a_t =
//! -1/P_{t+1} ([`super::trace`]). Keep, per demon, the sum of those vectors
//! since the runs were last flushed,
//!
//!   Q_t = sum over steps tau <= t of a_tau S_tau,
//!
//! and let a column that stays in x hold its stored U_j while its writes
//! wait: with Q_j the value of Q when its run began, its true weight is
//! U_j + Q - Q_j. A column is read when it enters x, and written when it
//! leaves (U_j += Q - Q_j, one f32 addition for the whole run); the
//! columns staying in x are not touched. Pass 1 needs the sum of the true
//! weights over x_{t+1}, and with
//!
//!   T = sum over the runs' columns of the stored U_j,
//!   B = sum over the runs' columns of Q_j,
//!
//! kept per demon as columns enter and leave, that sum is T + |x_{t+1}| Q - B:
//! O(|x_t Δ x_{t+1}| d) for the step instead of O(m d). On nexting 86 of the
//! 457 active columns enter at a step. Which columns leave and enter is
//! found once a step for every block ([`Changes`](super::stream::Changes)); a block reads the marks
//! of those columns only, unless a column was settled on its own since or
//! (in a deferred step) a run ends for its age, when it marks the whole of
//! x. A direct step's runs that end for their age are found among the
//! columns whose runs began at that snapshot, kept per snapshot.
//!
//! A direct group whose trace is x_t itself (gamma or lambda 0) writes
//! x_t after summing x_{t+1}: its runs move to x_{t+1} in pass 1 and the
//! step's write reaches the staying columns through Q, the leaving ones
//! directly, while the entering ones begin their runs after it.
//!
//! When an epoch closes, the fold writes every run with its waiting writes
//! and the runs begin again with Q = 0. Q_j is one of the last [`SNAPSHOTS`]
//! values of Q; a run as old as that is settled and begins again. A demon
//! read or rewritten on its own (it froze, or is reset) has its lane
//! settled, which touches no other demon; a write the block's bounds do not
//! spare checks every run's true weight. Any other step (a cut, a replacing
//! or dutch trace, a 16-bit store) flushes the runs first and takes the two
//! passes. The sums are in f64.

use super::kernels;
use super::stream::Change;
use super::trace::Folds;

/// Values of Q kept for the runs' beginnings: a run that lasts this many steps is settled.
pub(crate) const SNAPSHOTS: usize = 32;

/// The runs of one block (see the module docs); empty until its first incremental step.
#[derive(Clone, Debug, Default)]
pub(crate) struct Runs {
    /// `slot[j] = k + 1` while column j is in a run that began at snapshot k;
    /// 0 otherwise. A byte a feature, so that a step's marks over x stay in
    /// few cache lines.
    slot: Vec<u8>,
    /// The columns of the last incremental step's x_{t+1}, in its order (a
    /// column settled since has slot 0).
    cols: Vec<u32>,
    /// Q, T and B, a lane each.
    q: Vec<f64>,
    t: Vec<f64>,
    b: Vec<f64>,
    /// Q before the last pass 2 (the weights a step's unstorable write keeps).
    q_prev: Vec<f64>,
    /// Q at the beginning of runs, `stride` lanes at snapshot k.
    snaps: Vec<f64>,
    /// Snapshots taken since the last flush: the next is at `taken % SNAPSHOTS`.
    taken: u64,
    /// A column of `cols` was settled on its own since the last pass 1 (its
    /// run begins again when it stays in x).
    gaps: bool,
    /// Columns entering at this step (reused buffer), and how many entered with those of `lazy`.
    entering: Vec<u32>,
    entered: usize,
    /// A direct step's runs that reach the snapshots' age while staying in x.
    aged: Vec<u32>,
    /// The columns whose runs began at snapshot k, sorted (some may have
    /// left since, or begun again): a direct step finds its aged runs there.
    began: Vec<Vec<u32>>,
    /// The columns leaving runs at this step, by snapshot (reused buffers).
    leaving: Vec<Vec<u32>>,
    /// Q - Q_k as f32 for one snapshot k (reused buffer).
    d: Vec<f32>,
}

/// Whether a weight may be stored: within `limit`, and not NaN.
fn storable(v: f32, limit: f32) -> bool {
    v.abs() <= limit
}

/// The marks of x_{t+1}'s columns in `slot` while a step sorts them.
const NEXT: u8 = 1 << 7;
const _: () = assert!(
    SNAPSHOTS < NEXT as usize,
    "a snapshot's mark k + 1 fits below NEXT"
);

/// Writes into `out` the sorted union of two sorted lists with nothing in common.
fn merge(a: &[u32], b: &[u32], out: &mut Vec<u32>) {
    out.clear();
    let (mut i, mut k) = (0, 0);
    while i < a.len() && k < b.len() {
        if a[i] < b[k] {
            out.push(a[i]);
            i += 1;
        } else {
            out.push(b[k]);
            k += 1;
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[k..]);
}

/// What a checkpoint keeps of a block's runs (empty when none are open).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct RunsState {
    /// The last step's x_{t+1} and each column's `slot` (0: settled since).
    pub cols: Vec<u32>,
    pub slots: Vec<u32>,
    /// Q, T and B of the demons, then every snapshot's Q, `len` values each.
    pub q: Vec<f64>,
    pub t: Vec<f64>,
    pub b: Vec<f64>,
    pub q_prev: Vec<f64>,
    pub snaps: Vec<f64>,
    pub taken: u64,
}

impl Runs {
    /// Whether any column's writes wait.
    pub fn is_open(&self) -> bool {
        !self.cols.is_empty()
    }

    /// Whether every column of `x` is in a run, and no other (as the last step left them).
    pub fn hold(&self, x: &[u32]) -> bool {
        self.is_open() && self.cols == x && x.iter().all(|&j| self.slot[j as usize] != 0)
    }

    fn size(&mut self, features: usize, stride: usize) {
        if self.slot.len() != features || self.q.len() != stride {
            self.slot = vec![0; features];
            self.q = vec![0.0; stride];
            self.t = vec![0.0; stride];
            self.b = vec![0.0; stride];
            self.q_prev = vec![0.0; stride];
            self.snaps = vec![0.0; SNAPSHOTS * stride];
            self.leaving = vec![Vec::new(); SNAPSHOTS];
            self.began = vec![Vec::new(); SNAPSHOTS];
            self.d = vec![0.0; stride];
        }
    }

    /// The writes column j's lane `i` waits for: Q - Q_j (0 off the runs).
    pub fn pending(&self, j: usize, i: usize) -> f64 {
        match self.slot.get(j) {
            Some(&k) if k != 0 => {
                let stride = self.q.len();
                self.q[i] - self.snaps[(k as usize - 1) * stride + i]
            }
            _ => 0.0,
        }
    }

    /// Writes column j's waiting writes, U_j += Q - Q_j, and ends its run (T and B lose it).
    fn end(&mut self, w: &mut [f32], j: u32) {
        let k = std::mem::take(&mut self.slot[j as usize]) as usize;
        if k == 0 {
            return;
        }
        let stride = self.q.len();
        let snap = &self.snaps[(k - 1) * stride..][..stride];
        let col = &mut w[j as usize * stride..][..stride];
        let lanes = col.iter_mut().zip(&mut self.t).zip(&mut self.b);
        for (((c, t), b), (&q, &s)) in lanes.zip(self.q.iter().zip(snap)) {
            *t -= f64::from(*c);
            *b -= s;
            *c += (q - s) as f32;
        }
    }

    /// Settles column j if it is in a run (before another write reads or writes it).
    pub fn settle(&mut self, w: &mut [f32], j: u32) {
        if self.slot.get(j as usize).is_some_and(|&k| k != 0) {
            self.end(w, j);
            self.gaps = true;
        }
    }

    /// Settles every run: afterwards the stored U is every weight's own and Q, T, B are 0.
    pub fn flush(&mut self, w: &mut [f32]) {
        if !self.is_open() {
            return;
        }
        for bucket in &mut self.leaving {
            bucket.clear();
        }
        for &j in &self.cols {
            let run = std::mem::take(&mut self.slot[j as usize]);
            if run != 0 {
                self.leaving[run as usize - 1].push(j);
            }
        }
        self.settle_leaving(w);
        self.cols.clear();
        for v in [&mut self.q, &mut self.t, &mut self.b, &mut self.q_prev] {
            v.iter_mut().for_each(|v| *v = 0.0);
        }
        self.taken = 0;
    }

    /// The columns in runs, each with its snapshot's lanes.
    fn open_runs(&self) -> impl Iterator<Item = (usize, &[f64])> {
        let stride = self.q.len();
        self.cols.iter().filter_map(move |&j| {
            let k = self.slot[j as usize] as usize;
            (k != 0).then(|| (j as usize, &self.snaps[(k - 1) * stride..][..stride]))
        })
    }

    /// Marks in `bad` every lane of which a column's true weight is not
    /// storable (NaN or beyond `limit`), the check of a write the block's
    /// bounds do not spare: it reads every run, and changes nothing.
    pub fn check(&self, w: &[f32], limit: f32, bad: &mut [u32]) {
        let stride = self.q.len();
        for (j, snap) in self.open_runs() {
            let col = &w[j * stride..][..stride];
            for (((bad, &c), &q), &s) in bad.iter_mut().zip(col).zip(&self.q).zip(snap) {
                let v = c + (q - s) as f32;
                *bad |= u32::from(!storable(v, limit));
            }
        }
    }

    /// Writes lane i's waiting writes on every run and leaves it none (its
    /// snapshots at Q), touching no other lane: before a demon's weights are
    /// read or rewritten on their own (it froze, or is reset). A weight
    /// whose write is not storable keeps its value before the last pass 2.
    pub fn settle_lane(&mut self, w: &mut [f32], i: usize, limit: f32) {
        if !self.is_open() {
            return;
        }
        let stride = self.q.len();
        let (q, q_prev) = (self.q[i], self.q_prev[i]);
        for n in 0..self.cols.len() {
            let j = self.cols[n] as usize;
            let k = self.slot[j] as usize;
            if k == 0 {
                continue;
            }
            let s = self.snaps[(k - 1) * stride + i];
            let c = &mut w[j * stride + i];
            let mut v = *c + (q - s) as f32;
            if !storable(v, limit) {
                v = *c + (q_prev - s) as f32;
            }
            if v.abs() <= limit {
                *c = v;
            }
        }
        for snap in self.snaps.chunks_exact_mut(stride) {
            snap[i] = q;
        }
        self.q_prev[i] = q;
        self.recount_lane(w, i);
    }

    /// T and B of lane i from the stored weights, after they were written on
    /// their own and with no writes waiting on the lane.
    pub fn recount_lane(&mut self, w: &[f32], i: usize) {
        if !self.is_open() {
            return;
        }
        let stride = self.q.len();
        let (mut t, mut n) = (0.0, 0.0);
        for (j, _) in self.open_runs() {
            t += f64::from(w[j * stride + i]);
            n += 1.0;
        }
        self.t[i] = t;
        self.b[i] = n * self.q[i];
    }

    /// Writes the waiting writes of the columns in `leaving`, whose runs have ended.
    fn settle_leaving(&mut self, w: &mut [f32]) {
        let stride = self.q.len();
        for (r, cols) in self.leaving.iter().enumerate() {
            if !cols.is_empty() {
                let snap = &self.snaps[r * stride..][..stride];
                let n = cols.len() as f64;
                kernels::run_delta(&self.q, snap, n, &mut self.b, &mut self.d);
                kernels::settle_columns(w, stride, cols, &self.d, &mut self.t);
            }
        }
    }

    /// Pass 1 of an incremental step: the runs move from the last step's
    /// x_{t+1} to this step's `x` (the leaving columns written, the
    /// entering ones read, those of `lazy` first brought into the open epoch
    /// from the rows `r`, checked if `bad`) and `acc` gets the sum of x's
    /// true weights. No column of `lazy` may be in a run. With the step's
    /// `change` from the runs' columns to `x`, a step whose every staying
    /// column stays in its run reads the marks of the changed columns only.
    #[allow(clippy::too_many_arguments)]
    pub fn pass1(
        &mut self,
        w: &mut [f32],
        stride: usize,
        x: &[u32],
        change: Option<Change<'_>>,
        acc: &mut [f64],
        (lazy, r, bad): (&Folds, &[f64], Option<&mut [u32]>),
        direct: bool,
    ) {
        self.size(w.len() / stride.max(1), stride);
        let k = (self.taken % SNAPSHOTS as u64) as u8;
        // Runs begun at snapshot k are as old as the snapshots go: they end (and begin again).
        let aged = if self.taken >= SNAPSHOTS as u64 {
            k + 1
        } else {
            0
        };
        for bucket in &mut self.leaving {
            bucket.clear();
        }
        self.aged.clear();
        self.entering.clear();
        // No run was settled and none in x ends for its age (in a direct
        // step, those that do take its write first, found where they began):
        // the runs of the columns that leave end, those of the columns that
        // enter (lazy ones among them) begin: the same lists, in the same
        // order, as the marks over x give.
        let change = change.filter(|c| (aged == 0 || direct) && !self.gaps && self.cols == c.x);
        if let Some(c) = change {
            for &j in c.left {
                let s = std::mem::take(&mut self.slot[j as usize]);
                if s != 0 {
                    self.leaving[s as usize - 1].push(j);
                }
            }
            if aged != 0 {
                let slot = &self.slot;
                let staying = self.began[aged as usize - 1]
                    .iter()
                    .filter(|&&j| slot[j as usize] == aged);
                self.aged.extend(staying);
            }
        } else {
            for &j in x {
                self.slot[j as usize] |= NEXT;
            }
            for &j in &self.cols {
                let s = &mut self.slot[j as usize];
                let run = *s & !NEXT;
                let stays = *s & NEXT != 0;
                if run != 0 && stays && run == aged && direct {
                    // Its run takes this step's write through Q first (pass2_direct).
                    self.aged.push(j);
                } else if run != 0 && (!stays || run == aged) {
                    self.leaving[run as usize - 1].push(j);
                    *s &= NEXT;
                }
            }
        }
        self.settle_leaving(w);
        for &j in &lazy.cols {
            self.slot[j as usize] = (k + 1) | NEXT;
        }
        // Without marks, every column of lazy enters.
        let entering = change.map_or(x, |c| c.entered);
        for &j in entering {
            let s = &mut self.slot[j as usize];
            *s &= !NEXT;
            if *s == 0 {
                *s = k + 1;
                self.entering.push(j);
            }
        }
        self.gaps = false;
        if !self.entering.is_empty() || !lazy.cols.is_empty() {
            // Entering columns: T += U_j, B += Q.
            let n = (self.entering.len() + lazy.cols.len()) as f64;
            for (b, &q) in self.b.iter_mut().zip(&self.q) {
                *b += n * q;
            }
            let (cols, coef, rows) = (&lazy.cols, &lazy.coef, &lazy.slots);
            kernels::fold_rows_add(w, stride, cols, coef, rows, r, &mut self.t, bad);
            kernels::add_columns_f64(w, stride, &self.entering, &mut self.t);
            if !direct {
                self.snaps[k as usize * stride..][..stride].copy_from_slice(&self.q);
            }
        }
        self.entered = self.entering.len() + lazy.cols.len();
        if self.entered > 0 || !self.aged.is_empty() {
            self.taken += 1;
            let began = &mut self.began[k as usize];
            merge(&self.entering, &lazy.cols, began);
        }
        self.cols.clear();
        self.cols.extend_from_slice(x);
        let m = x.len() as f64;
        for (((a, &t), &q), &b) in acc.iter_mut().zip(&self.t).zip(&self.q).zip(&self.b) {
            *a = t + m * q - b;
        }
    }

    /// Pass 2 of an incremental step: Q += a S, the write to every column of x_{t+1}.
    pub fn pass2(&mut self, a: f32, s: &[f64]) {
        self.q_prev.copy_from_slice(&self.q);
        let a = f64::from(a);
        for (q, &s) in self.q.iter_mut().zip(s) {
            *q += a * s;
        }
    }

    /// Pass 2 of a direct group's step whose trace is x_t ([`pass1`](Self::pass1)
    /// with `direct` moved the runs to x_{t+1} already): the step's write
    /// a A goes to the columns staying in x through Q, to those that left
    /// on their own (checked if `bad`), and not to those that entered,
    /// whose runs begin at Q after it.
    pub fn pass2_direct(&mut self, w: &mut [f32], a: f32, va: &[f32], mut bad: Option<&mut [u32]>) {
        self.q_prev.copy_from_slice(&self.q);
        let n = self.entered as f64;
        for (((d, &v), q), b) in self.d.iter_mut().zip(va).zip(&mut self.q).zip(&mut self.b) {
            *d = a * v;
            *q += f64::from(*d);
            *b += n * f64::from(*d);
        }
        let stride = self.q.len();
        if self.entered > 0 || !self.aged.is_empty() {
            // The runs as old as the snapshots go end with this step's write
            // and begin again at snapshot k, with those that entered.
            let k = ((self.taken - 1) % SNAPSHOTS as u64) as usize;
            for n in 0..self.aged.len() {
                let j = self.aged[n];
                self.end(w, j);
                self.slot[j as usize] = k as u8 + 1;
            }
            if !self.aged.is_empty() {
                let entered = std::mem::take(&mut self.began[k]);
                merge(&entered, &self.aged, &mut self.began[k]);
            }
            self.snaps[k * stride..][..stride].copy_from_slice(&self.q);
            let n = self.aged.len() as f64;
            for (b, &q) in self.b.iter_mut().zip(&self.q) {
                *b += n * q;
            }
            kernels::add_columns_f64(w, stride, &self.aged, &mut self.t);
        }
        for cols in &self.leaving {
            if !cols.is_empty() {
                kernels::add(w, stride, cols, &self.d, bad.as_deref_mut());
            }
        }
        if let Some(bad) = bad {
            self.check(w, kernels::WEIGHT_LIMIT, bad);
        }
    }

    /// Pass 2 of a step that closes the epoch: U_j += Q - Q_j + a_j S on
    /// every column of `x` (the runs' columns, as pass 1 left them), then
    /// the runs begin again there with nothing waiting (Q = 0).
    pub fn fold(
        &mut self,
        w: &mut [f32],
        x: &[u32],
        a: &[f64],
        s: &[f64],
        bad: Option<&mut [u32]>,
    ) {
        debug_assert_eq!(x, &self.cols[..]);
        let stride = self.q.len();
        let (slot, snaps) = (&self.slot, &self.snaps);
        kernels::fold_runs(w, stride, x, a, slot, snaps, &self.q, s, &mut self.t, bad);
        for &j in x {
            self.slot[j as usize] = 1;
        }
        self.began[0].clone_from(&self.cols);
        self.gaps = false;
        for v in [&mut self.q, &mut self.q_prev, &mut self.b] {
            v.iter_mut().for_each(|v| *v = 0.0);
        }
        self.snaps[..stride].iter_mut().for_each(|v| *v = 0.0);
        self.taken = 1;
    }

    /// The largest |U_j + Q - Q_j| over the runs' columns, lanes weighted by `learning`.
    pub fn largest(&self, w: &[f32], learning: &[f32]) -> f32 {
        let stride = self.q.len();
        let mut m = 0.0f32;
        for &j in &self.cols {
            let k = self.slot[j as usize] as usize;
            if k == 0 {
                continue;
            }
            let snap = &self.snaps[(k - 1) * stride..][..stride];
            let col = &w[j as usize * stride..][..stride];
            for (((&c, &q), &s), &l) in col.iter().zip(&self.q).zip(snap).zip(learning) {
                m = m.max(((c + (q - s) as f32) * l).abs());
            }
        }
        m
    }

    /// What a checkpoint keeps, the first `len` lanes of each vector.
    pub fn state(&self, len: usize) -> RunsState {
        if !self.is_open() {
            return RunsState::default();
        }
        let stride = self.q.len();
        RunsState {
            cols: self.cols.clone(),
            slots: self
                .cols
                .iter()
                .map(|&j| u32::from(self.slot[j as usize]))
                .collect(),
            q: self.q[..len].to_vec(),
            t: self.t[..len].to_vec(),
            b: self.b[..len].to_vec(),
            q_prev: self.q_prev[..len].to_vec(),
            snaps: self
                .snaps
                .chunks_exact(stride)
                .flat_map(|s| &s[..len])
                .copied()
                .collect(),
            taken: self.taken,
        }
    }

    /// Why `s` cannot be this block's runs, if it cannot (`features` columns, `len` demons).
    pub fn mismatch(s: &RunsState, features: usize, len: usize) -> Option<String> {
        if s.cols.is_empty() {
            let empty =
                s.slots.is_empty() && [&s.q, &s.t, &s.b, &s.q_prev].iter().all(|v| v.is_empty());
            return (!(empty && s.snaps.is_empty() && s.taken == 0))
                .then(|| "runs with values but no columns".to_string());
        }
        let ok = s.slots.len() == s.cols.len()
            && s.cols.iter().all(|&j| (j as usize) < features)
            && s.slots.iter().all(|&k| k as usize <= SNAPSHOTS)
            && [&s.q, &s.t, &s.b, &s.q_prev].iter().all(|v| v.len() == len)
            && s.snaps.len() == SNAPSHOTS * len;
        (!ok).then(|| {
            format!("runs of another size than this block's {len} demons over {features} columns")
        })
    }

    /// Takes the runs back from a checked `s` (padded lanes stay 0).
    pub fn import(&mut self, s: &RunsState, features: usize, len: usize, stride: usize) {
        self.size(features, stride);
        self.slot.iter_mut().for_each(|k| *k = 0);
        for v in [
            &mut self.q,
            &mut self.t,
            &mut self.b,
            &mut self.q_prev,
            &mut self.snaps,
        ] {
            v.iter_mut().for_each(|v| *v = 0.0);
        }
        self.cols.clone_from(&s.cols);
        self.began.iter_mut().for_each(Vec::clear);
        for (&j, &k) in s.cols.iter().zip(&s.slots) {
            self.slot[j as usize] = k as u8;
            if k != 0 {
                self.began[k as usize - 1].push(j);
            }
        }
        self.gaps = s.slots.contains(&0);
        if s.cols.is_empty() {
            self.taken = 0;
            return;
        }
        self.q[..len].copy_from_slice(&s.q);
        self.t[..len].copy_from_slice(&s.t);
        self.b[..len].copy_from_slice(&s.b);
        self.q_prev[..len].copy_from_slice(&s.q_prev);
        for (k, v) in s.snaps.chunks_exact(len.max(1)).enumerate() {
            self.snaps[k * stride..][..len].copy_from_slice(v);
        }
        self.taken = s.taken;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::horde::stream::Changes;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    const FEATURES: usize = 40;
    const LANES: usize = 19;

    fn bits<T: Copy + Into<f64>>(v: &[T]) -> Vec<u64> {
        v.iter().map(|&v| v.into().to_bits()).collect()
    }

    /// The next active set: each column stays with probability 0.93 (runs
    /// far longer than [`SNAPSHOTS`] steps), the rest drawn anew, sorted.
    fn next_x(rng: &mut Xoshiro256PlusPlus, x: &[u32]) -> Vec<u32> {
        // Column 0 is always active (a bias feature): its runs reach the
        // snapshots' age.
        let mut next: Vec<u32> = x
            .iter()
            .copied()
            .filter(|&j| j == 0 || rng.random_range(0.0..1.0) < 0.93)
            .collect();
        if next.first() != Some(&0) {
            next.insert(0, 0);
        }
        while next.len() < 9 {
            let j = rng.random_range(0..FEATURES as u32);
            if !next.contains(&j) {
                next.push(j);
            }
        }
        next.sort_unstable();
        next
    }

    /// The runs' weights (stored plus waiting) and sums against plain f64
    /// weights updated column by column, over 1,200 steps with runs of every
    /// length, columns settled alone, lanes settled alone and flushes; a
    /// block's runs given each step's changed columns against a twin that
    /// marks x instead, to the bit (a direct block's with runs as old as the
    /// snapshots go among them).
    #[test]
    fn runs_hold_the_weights_and_sums_of_the_plain_updates() {
        for direct in [false, true] {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
            let mut plain = vec![0.0f64; FEATURES * LANES];
            let mut w: Vec<f32> = (0..FEATURES * LANES)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            plain
                .iter_mut()
                .zip(&w)
                .for_each(|(p, &w)| *p = f64::from(w));
            let mut runs = Runs::default();
            let (none, mut acc) = (Folds::default(), vec![0.0; LANES]);
            let (mut marks, mut w_marks, mut acc_marks) = (Runs::default(), w.clone(), acc.clone());
            let (mut found, mut last) = (Changes::default(), Vec::new());
            let mut x = next_x(&mut rng, &[]);
            let (mut wrapped, mut changed_only, mut aged_fast) = (false, 0, 0);
            for step in 0..1200 {
                let x_next = next_x(&mut rng, &x);
                let a: f32 = rng.random_range(-2.0..2.0);
                let v: Vec<f32> = (0..LANES).map(|_| rng.random_range(-0.01..0.01)).collect();
                // The sum pass 1 needs, before the step's write: a direct
                // step's runs move from x_t to x_{t+1}, a deferred one's from
                // the last step's x to x_t.
                let (from, sum_over) = if direct { (&x, &x_next) } else { (&last, &x) };
                if direct {
                    for (runs, w, acc) in [
                        (&mut runs, &mut w, &mut acc),
                        (&mut marks, &mut w_marks, &mut acc_marks),
                    ] {
                        if !runs.hold(&x) {
                            runs.flush(w);
                            let none = (&none, &[][..], None);
                            runs.pass1(w, LANES, &x, None, acc, none, false);
                        }
                    }
                }
                found.find(from, sum_over);
                let change = found.of(from);
                // Counted: direct steps that may meet aged runs (found where
                // they began), deferred steps that meet none.
                let aged = runs.taken >= SNAPSHOTS as u64;
                let whole = if direct { aged } else { !aged };
                let fast = whole && !runs.gaps && runs.cols == *from;
                changed_only += usize::from(fast);
                let nothing = (&none, &[][..], None);
                runs.pass1(
                    &mut w,
                    LANES,
                    sum_over,
                    Some(change),
                    &mut acc,
                    nothing,
                    direct,
                );
                aged_fast += usize::from(fast && direct && !runs.aged.is_empty());
                let nothing = (&none, &[][..], None);
                marks.pass1(
                    &mut w_marks,
                    LANES,
                    sum_over,
                    None,
                    &mut acc_marks,
                    nothing,
                    direct,
                );
                assert_eq!(bits(&w), bits(&w_marks), "step {step}");
                assert_eq!(bits(&acc), bits(&acc_marks), "step {step}");
                for (i, &got) in acc.iter().enumerate() {
                    let want: f64 = sum_over
                        .iter()
                        .map(|&j| plain[j as usize * LANES + i])
                        .sum();
                    assert!(
                        (got - want).abs() < 1e-4,
                        "direct {direct}, step {step}, lane {i}: {got} vs {want}"
                    );
                }
                // The write: to x_t (direct) or to the columns just summed.
                for &j in &x {
                    for i in 0..LANES {
                        plain[j as usize * LANES + i] += f64::from(a * v[i]);
                    }
                }
                if direct {
                    runs.pass2_direct(&mut w, a, &v, None);
                    marks.pass2_direct(&mut w_marks, a, &v, None);
                    assert_eq!(bits(&w), bits(&w_marks), "step {step}");
                } else {
                    let s: Vec<f64> = v.iter().map(|&v| f64::from(v)).collect();
                    runs.pass2(a, &s);
                    marks.pass2(a, &s);
                }
                wrapped |= runs.taken > SNAPSHOTS as u64;
                match step % 300 {
                    17 => {
                        runs.settle(&mut w, x_next[0]);
                        marks.settle(&mut w_marks, x_next[0]);
                    }
                    29 => {
                        runs.settle_lane(&mut w, step % LANES, f32::MAX);
                        marks.settle_lane(&mut w_marks, step % LANES, f32::MAX);
                    }
                    131 => {
                        runs.flush(&mut w);
                        marks.flush(&mut w_marks);
                    }
                    _ => {}
                }
                for j in 0..FEATURES {
                    for i in 0..LANES {
                        let got = f64::from(w[j * LANES + i]) + runs.pending(j, i);
                        let want = plain[j * LANES + i];
                        assert!(
                            (got - want).abs() < 1e-4,
                            "direct {direct}, step {step}, column {j}, lane {i}: {got} vs {want}"
                        );
                    }
                }
                last = std::mem::replace(&mut x, x_next);
            }
            assert!(wrapped, "the snapshots never wrapped");
            assert!(
                changed_only > 100,
                "direct {direct}: {changed_only} steps read the changes only"
            );
            assert!(
                !direct || aged_fast >= 2,
                "{aged_fast} direct steps found aged runs from the changes"
            );
        }
    }
}
