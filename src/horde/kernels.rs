//! The column kernels of the batched step, compiled for the baseline target
//! and, on x86-64, for AVX2 and for AVX-512, the widest the CPU has chosen at
//! run time.
//!
//! A block's weights are `features * len` f32, feature-major: column j is
//! `w[j * len..][..len]`. Every kernel walks a list of columns and does the
//! same vertical operation on each, which the compiler vectorises across
//! demons. The arithmetic (and so every result) is identical on every path:
//! no path enables FMA contraction (`mul_add` is never called), so all
//! round alike.
//!
//! Every kernel that writes weights can check the f32 value it is about to
//! store: given a `bad` buffer, a value that is NaN or beyond [`WEIGHT_LIMIT`]
//! (an overflow, or an update that was already NaN or infinite) is not
//! stored, the weight keeps its last value, and the demon's lane is marked in
//! `bad` so that the block freezes it. A block asks for the check only when
//! its bound on its weights' magnitude says a write could leave the range.

/// Adds columns in f32 partial sums of this many, then into f64.
const CHUNK: usize = 16;

/// Columns ahead of the one being read whose cache lines are requested early.
pub(crate) const AHEAD: usize = 2;

/// The largest weight magnitude stored: f32::MAX / [`CHUNK`], so that the
/// f32 partial sums of the predictions (`CHUNK` columns each) stay finite.
pub(crate) const WEIGHT_LIMIT: f32 = f32::MAX / CHUNK as f32;

/// Whether a weight may be stored: within [`WEIGHT_LIMIT`], and not NaN.
#[inline(always)]
fn storable(x: f32) -> bool {
    x.abs() <= WEIGHT_LIMIT
}

/// Writes `new(w, lane)` over every weight w of a column, lane by lane.
///
/// Unchecked (`bad` None), it is the plain update. Checked, a value that is
/// not [`storable`] is not stored (the weight keeps its value) and the lanes
/// whose update is not storable from what they now hold are marked in
/// `bad`: those that kept their value (the update is recomputed exactly),
/// and any lane the same update would carry out of range next (frozen a
/// step early, never with a value out of range). The common checked case
/// costs a compare and a blend per weight and a flag per column.
#[inline(always)]
fn update_column<T>(
    col: &mut [f32],
    lanes: impl Iterator<Item = T> + Clone,
    bad: Option<&mut [u32]>,
    new: impl Fn(f32, T) -> f32,
) {
    let Some(bad) = bad else {
        col.iter_mut().zip(lanes).for_each(|(c, x)| *c = new(*c, x));
        return;
    };
    let mut kept = 0u32;
    for (c, x) in col.iter_mut().zip(lanes.clone()) {
        let v = new(*c, x);
        let ok = storable(v);
        *c = if ok { v } else { *c };
        kept |= u32::from(!ok);
    }
    if kept != 0 {
        mark(col, lanes, bad, new);
    }
}

#[cold]
#[inline(never)]
fn mark<T>(
    col: &[f32],
    lanes: impl Iterator<Item = T>,
    bad: &mut [u32],
    new: impl Fn(f32, T) -> f32,
) {
    for ((&c, x), b) in col.iter().zip(lanes).zip(bad.iter_mut()) {
        if !storable(new(c, x)) {
            *b = 1;
        }
    }
}

/// Cache lines at the head of a column [`prefetch_column`] asks for.
///
/// The columns of a step are scattered, so the hardware's prefetchers
/// cannot guess where the next one begins; within a column they follow the
/// stream once it has begun. Asking for a long column's every line ahead
/// cost more than it saved: on nexting, in one process, alternating, heads
/// of 16 lines (1 KiB of f32 weights) took 12% less time a step than whole
/// columns at 100,000 demons on two threads (144 lines each), 8% at 10,000
/// on one and 6.5% at 400,000 on two; no prefetch at all took 12% more at
/// 1,000 demons (11-line columns, asked for whole either way).
const PREFETCH_LINES: usize = 16;

/// Asks for the first [`PREFETCH_LINES`] cache lines of column `j` ahead of use.
#[inline(always)]
pub(crate) fn prefetch_column<T>(w: &[T], len: usize, j: u32) {
    #[cfg(target_arch = "x86_64")]
    {
        let start = j as usize * len;
        if start + len <= w.len() {
            let p = w[start..].as_ptr();
            let line = 64 / std::mem::size_of::<T>().max(1);
            let head = len.min(PREFETCH_LINES * line);
            let mut k = 0;
            while k < head {
                // SAFETY: prefetching is a hint with no memory access of its own;
                // the address lies inside `w`.
                unsafe {
                    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                        p.add(k).cast(),
                    )
                };
                k += line;
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (w, len, j);
}

/// Columns pass 1 reads in one sweep over the lanes.
///
/// Each lane's sum still adds the columns one by one in their order (the
/// same bits as one column after another), but eight streams at once keep
/// more of the memory system busy than one column at a time with its
/// successors prefetched: on nexting, 19% less step at 100,000 demons on one
/// thread and 8% at 6,156 on two (16 at once was no faster).
pub(crate) const STREAMS: usize = 8;

#[inline(always)]
fn sum_columns_impl(w: &[f32], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32]) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    let tmp = &mut tmp[..len];
    for chunk in x.chunks(CHUNK) {
        tmp.iter_mut().for_each(|t| *t = 0.0);
        let mut streams = chunk.chunks_exact(STREAMS);
        for group in streams.by_ref() {
            add_group(w, len, group, tmp);
        }
        for &j in streams.remainder() {
            add_column(w, len, j, tmp);
        }
        add_partial(acc, tmp);
    }
}

/// tmp += the STREAMS columns of `group`, each lane adding them in order.
#[inline(always)]
fn add_group(w: &[f32], len: usize, group: &[u32], tmp: &mut [f32]) {
    let cols: [&[f32]; STREAMS] = std::array::from_fn(|k| &w[group[k] as usize * len..][..len]);
    for (i, t) in tmp.iter_mut().enumerate() {
        let mut sum = *t;
        for c in &cols {
            sum += c[i];
        }
        *t = sum;
    }
}

/// tmp += column j.
#[inline(always)]
fn add_column(w: &[f32], len: usize, j: u32, tmp: &mut [f32]) {
    for (t, &v) in tmp.iter_mut().zip(&w[j as usize * len..][..len]) {
        *t += v;
    }
}

/// acc += a chunk's f32 partial sums.
#[inline(always)]
fn add_partial(acc: &mut [f64], tmp: &[f32]) {
    for (a, &t) in acc.iter_mut().zip(tmp.iter()) {
        *a += f64::from(t);
    }
}

#[inline(always)]
fn sum_weighted_impl(
    w: &[f32],
    len: usize,
    cols: &[u32],
    coef: &[f32],
    acc: &mut [f64],
    tmp: &mut [f32],
) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    for (chunk, coefs) in cols.chunks(CHUNK).zip(coef.chunks(CHUNK)) {
        tmp.iter_mut().for_each(|t| *t = 0.0);
        for (&j, &c) in chunk.iter().zip(coefs) {
            let col = &w[j as usize * len..][..len];
            for (t, &v) in tmp.iter_mut().zip(col) {
                *t += c * v;
            }
        }
        for (a, &t) in acc.iter_mut().zip(tmp.iter()) {
            *a += f64::from(t);
        }
    }
}

#[inline(always)]
fn add_impl(w: &mut [f32], len: usize, cols: &[u32], va: &[f32], mut bad: Option<&mut [u32]>) {
    for &j in cols {
        let col = &mut w[j as usize * len..][..len];
        update_column(col, va.iter(), bad.as_deref_mut(), |c, &v| c + v);
    }
}

#[inline(always)]
fn axpy_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    a: &[f32],
    va: &[f32],
    mut bad: Option<&mut [u32]>,
) {
    for (&j, &aj) in cols.iter().zip(a) {
        let col = &mut w[j as usize * len..][..len];
        update_column(col, va.iter(), bad.as_deref_mut(), |c, &v| c + aj * v);
    }
}

#[inline(always)]
fn axpy2_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    (a, va): (&[f32], &[f32]),
    (b, vb): (&[f32], &[f32]),
    mut bad: Option<&mut [u32]>,
) {
    for ((&j, &aj), &bj) in cols.iter().zip(a).zip(b) {
        let col = &mut w[j as usize * len..][..len];
        let lanes = va.iter().zip(vb);
        update_column(col, lanes, bad.as_deref_mut(), |c, (&x, &y)| {
            c + aj * x + bj * y
        });
    }
}

#[inline(always)]
fn fold_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    a: &[f64],
    s: &[f64],
    mut bad: Option<&mut [u32]>,
) {
    for (k, (&j, &aj)) in cols.iter().zip(a).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        update_column(col, s.iter(), bad.as_deref_mut(), |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
    }
}

#[inline(always)]
fn fold_rows_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    a: &[f64],
    rows: &[u32],
    r: &[f64],
    bad: Option<&mut [u32]>,
) {
    fold_rows_into(w, len, (cols, a, rows), r, None, bad);
}

/// Column `cols[k]` += `a[k]` times row `rows[k]` of `r`, in f64, rounded once;
/// with `t`, t += each new column in f64.
#[inline(always)]
fn fold_rows_into(
    w: &mut [f32],
    len: usize,
    (cols, a, rows): (&[u32], &[f64], &[u32]),
    r: &[f64],
    mut t: Option<&mut [f64]>,
    mut bad: Option<&mut [u32]>,
) {
    for (k, ((&j, &aj), &row)) in cols.iter().zip(a).zip(rows).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        let r = &r[row as usize * len..][..len];
        update_column(col, r.iter(), bad.as_deref_mut(), |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
        if let Some(t) = t.as_deref_mut() {
            for (t, &c) in t[..len].iter_mut().zip(col.iter()) {
                *t += f64::from(c);
            }
        }
    }
}

/// Columns a run kernel reads in one sweep over the lanes.
const RUN_STREAMS: usize = 4;

/// t += every column of `cols`, each in f64 ([`super::runs`]: columns entering runs).
#[inline(always)]
fn add_columns_f64_impl(w: &[f32], len: usize, cols: &[u32], t: &mut [f64]) {
    let mut groups = cols.chunks_exact(RUN_STREAMS);
    for (g, group) in groups.by_ref().enumerate() {
        for &next in cols.iter().skip((g + 1) * RUN_STREAMS).take(RUN_STREAMS) {
            prefetch_column(w, len, next);
        }
        let c: [&[f32]; RUN_STREAMS] =
            std::array::from_fn(|k| &w[group[k] as usize * len..][..len]);
        for (i, t) in t[..len].iter_mut().enumerate() {
            *t += (f64::from(c[0][i]) + f64::from(c[1][i]))
                + (f64::from(c[2][i]) + f64::from(c[3][i]));
        }
    }
    for &j in groups.remainder() {
        for (t, &c) in t[..len].iter_mut().zip(&w[j as usize * len..][..len]) {
            *t += f64::from(c);
        }
    }
}

/// For every column of `cols`: t -= the column (in f64), then the column += d
/// ([`super::runs`]: columns leaving runs that began at one snapshot).
#[inline(always)]
fn settle_columns_impl(w: &mut [f32], len: usize, cols: &[u32], d: &[f32], t: &mut [f64]) {
    let (d, t) = (&d[..len], &mut t[..len]);
    let mut groups = cols.chunks_exact(RUN_STREAMS);
    for (g, group) in groups.by_ref().enumerate() {
        for &next in cols.iter().skip((g + 1) * RUN_STREAMS).take(RUN_STREAMS) {
            prefetch_column(w, len, next);
        }
        let ranges: [std::ops::Range<usize>; RUN_STREAMS] =
            std::array::from_fn(|k| group[k] as usize * len..(group[k] as usize + 1) * len);
        let [c0, c1, c2, c3] = w
            .get_disjoint_mut(ranges)
            .expect("the columns of a step are distinct");
        for i in 0..len {
            let (v0, v1, v2, v3) = (c0[i], c1[i], c2[i], c3[i]);
            t[i] -= (f64::from(v0) + f64::from(v1)) + (f64::from(v2) + f64::from(v3));
            c0[i] = v0 + d[i];
            c1[i] = v1 + d[i];
            c2[i] = v2 + d[i];
            c3[i] = v3 + d[i];
        }
    }
    for &j in groups.remainder() {
        let col = &mut w[j as usize * len..][..len];
        for ((c, t), &d) in col.iter_mut().zip(t.iter_mut()).zip(d) {
            *t -= f64::from(*c);
            *c += d;
        }
    }
}

/// [`fold_rows_impl`], then t += each new column in f64 ([`super::runs`]:
/// columns entering runs that first catch up with the epochs they missed).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fold_rows_add_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    a: &[f64],
    rows: &[u32],
    r: &[f64],
    t: &mut [f64],
    bad: Option<&mut [u32]>,
) {
    fold_rows_into(w, len, (cols, a, rows), r, Some(t), bad);
}

/// d = Q - s as f32 and b -= n s: the writes of the runs begun at snapshot s,
/// and B without the n of them that end.
#[inline(always)]
fn run_delta_impl(q: &[f64], s: &[f64], n: f64, b: &mut [f64], d: &mut [f32]) {
    for (((d, b), &q), &s) in d.iter_mut().zip(b.iter_mut()).zip(q).zip(s) {
        *d = (q - s) as f32;
        *b -= n * s;
    }
}

/// The fold of columns in runs ([`super::runs`]): column `cols[k]` += its
/// waiting writes Q - Q_j (Q_j at snapshot `slot[j] - 1` of `snaps`) and
/// `a[k] * s`, in f64 and rounded once; t = the sum of the new columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fold_runs_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    a: &[f64],
    slot: &[u8],
    snaps: &[f64],
    q: &[f64],
    s: &[f64],
    t: &mut [f64],
    mut bad: Option<&mut [u32]>,
) {
    t.iter_mut().for_each(|t| *t = 0.0);
    for (k, (&j, &aj)) in cols.iter().zip(a).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let snap = &snaps[(slot[j as usize] as usize - 1) * len..][..len];
        let col = &mut w[j as usize * len..][..len];
        let lanes = q[..len].iter().zip(snap).zip(&s[..len]);
        update_column(col, lanes, bad.as_deref_mut(), |c, ((&q, &qj), &s)| {
            (f64::from(c) + (q - qj) + aj * s) as f32
        });
        for (t, &c) in t[..len].iter_mut().zip(col.iter()) {
            *t += f64::from(c);
        }
    }
}

/// A kernel `$name` calling `$impl_`, compiled for the baseline and, on
/// x86-64, for AVX2 and AVX-512, chosen at run time (also used by [`super::half`]).
macro_rules! dispatch {
    ($(#[$doc:meta])* $name:ident => $impl_:ident ($($arg:ident : $ty:ty),*)) => {
        $(#[$doc])*
        #[inline]
        #[allow(clippy::too_many_arguments)]
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast512($($arg: $ty),*) {
                    $impl_($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast($($arg: $ty),*) {
                    $impl_($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                {
                    // SAFETY: the CPU supports AVX-512 (F, BW, VL), checked just above.
                    return unsafe { fast512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { fast($($arg),*) };
                }
            }
            $impl_($($arg),*)
        }
    };
    // A kernel generic over `const F16C: bool`: `true` compiled for AVX2 and
    // F16C where the CPU has both, `false` elsewhere.
    (f16c: $(#[$doc:meta])* $name:ident => $impl_:ident ($($arg:ident : $ty:ty),*)) => {
        $(#[$doc])*
        #[inline]
        #[allow(clippy::too_many_arguments)]
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,f16c")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast512($($arg: $ty),*) {
                    $impl_::<true>($($arg),*)
                }
                #[target_feature(enable = "avx2,f16c")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast($($arg: $ty),*) {
                    $impl_::<true>($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("f16c")
                {
                    // SAFETY: the CPU supports AVX-512 (F, BW, VL) and F16C, checked just above.
                    return unsafe { fast512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("f16c")
                {
                    // SAFETY: the CPU supports AVX2 and F16C, checked just above.
                    return unsafe { fast($($arg),*) };
                }
            }
            $impl_::<false>($($arg),*)
        }
    };
}

pub(crate) use dispatch;

dispatch!(
    /// acc = sum over j in x of column j (f32 partial sums of 16 columns, then f64).
    sum_columns => sum_columns_impl(w: &[f32], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(
    /// acc = sum over k of coef[k] times column cols[k] (f32 partial sums, then f64).
    sum_weighted => sum_weighted_impl(w: &[f32], len: usize, cols: &[u32], coef: &[f32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(
    /// t += every column of `cols` in f64.
    add_columns_f64 => add_columns_f64_impl(w: &[f32], len: usize, cols: &[u32], t: &mut [f64])
);
dispatch!(
    /// t -= each column of `cols` in f64, then the column += d.
    settle_columns => settle_columns_impl(w: &mut [f32], len: usize, cols: &[u32], d: &[f32], t: &mut [f64])
);
dispatch!(
    /// [`fold_rows`], then t += each new column in f64.
    fold_rows_add => fold_rows_add_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], rows: &[u32], r: &[f64], t: &mut [f64], bad: Option<&mut [u32]>)
);
dispatch!(
    /// d = q - s as f32, b -= n s.
    run_delta => run_delta_impl(q: &[f64], s: &[f64], n: f64, b: &mut [f64], d: &mut [f32])
);
dispatch!(
    /// The fold of columns in runs, their waiting writes with it; t = their sum.
    fold_runs => fold_runs_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], slot: &[u8], snaps: &[f64], q: &[f64], s: &[f64], t: &mut [f64], bad: Option<&mut [u32]>)
);
dispatch!(
    /// Column j += va for every j in cols.
    add => add_impl(w: &mut [f32], len: usize, cols: &[u32], va: &[f32], bad: Option<&mut [u32]>)
);
dispatch!(
    /// Column cols[k] += a[k] * va.
    axpy => axpy_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f32], va: &[f32], bad: Option<&mut [u32]>)
);
dispatch!(
    /// Column cols[k] += a[k] * va + b[k] * vb.
    axpy2 => axpy2_impl(w: &mut [f32], len: usize, cols: &[u32], a: (&[f32], &[f32]), b: (&[f32], &[f32]), bad: Option<&mut [u32]>)
);
dispatch!(
    /// Column cols[k] += a[k] * s, computed in f64 and rounded once.
    fold => fold_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], s: &[f64], bad: Option<&mut [u32]>)
);
dispatch!(
    /// Column cols[k] += a[k] * row rows[k] of `r` (rows of `len`), in f64, rounded once.
    fold_rows => fold_rows_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], rows: &[u32], r: &[f64], bad: Option<&mut [u32]>)
);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Pass 1's eight-at-once sum against the plain definition, one column
    /// after another in f32 partial sums of 16, then f64: the same bits, at
    /// every count of columns around the streams' and the chunks' edges.
    #[test]
    fn pass_one_sums_columns_in_their_order() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let (features, len) = (50, 37);
        let w: Vec<f32> = (0..features * len)
            .map(|_| rng.random_range(-1.0f32..1.0) * 10f32.powi(rng.random_range(-6..6)))
            .collect();
        for m in [0, 1, 7, 8, 9, 15, 16, 17, 24, 33, 50] {
            let x: Vec<u32> = (0..m)
                .map(|_| rng.random_range(0..features as u32))
                .collect();
            let mut want = vec![0.0f64; len];
            for chunk in x.chunks(16) {
                let mut part = vec![0.0f32; len];
                for &j in chunk {
                    for (p, &v) in part.iter_mut().zip(&w[j as usize * len..][..len]) {
                        *p += v;
                    }
                }
                for (a, &p) in want.iter_mut().zip(&part) {
                    *a += f64::from(p);
                }
            }
            let (mut acc, mut tmp) = (vec![1.0f64; len], vec![2.0f32; len]);
            sum_columns(&w, len, &x, &mut acc, &mut tmp);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&acc), bits(&want), "{m} columns");
        }
    }

    /// The dispatched kernels (the widest path this CPU has) against their
    /// bodies called directly (the baseline): the same bits, and the same
    /// lanes marked where a write would leave the range.
    #[test]
    fn every_path_computes_the_same_bits() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let (features, len) = (40, 77);
        let mut value = |big: f32| {
            let x: f32 = rng.random_range(-1.0..1.0);
            if rng.random_range(0..9) == 0 {
                x * big
            } else {
                x
            }
        };
        let w0: Vec<f32> = (0..features * len).map(|_| value(WEIGHT_LIMIT)).collect();
        let cols: Vec<u32> = vec![5, 39, 0, 12, 7, 30, 21];
        let a: Vec<f32> = cols.iter().map(|_| value(1.0)).collect();
        let b: Vec<f32> = cols.iter().map(|_| value(1.0)).collect();
        let va: Vec<f32> = (0..len).map(|_| value(3e38)).collect();
        let vb: Vec<f32> = (0..len).map(|_| value(3e38)).collect();
        let a64: Vec<f64> = a.iter().map(|&x| f64::from(x)).collect();
        let s: Vec<f64> = va.iter().map(|&x| f64::from(x)).collect();
        let rows: Vec<u32> = cols.iter().map(|&j| j % 3).collect();
        let r: Vec<f64> = (0..3 * len).map(|k| s[k % len] * 0.5).collect();
        let run = |direct: bool, k: usize| {
            let (mut w, mut bad) = (w0.clone(), vec![0u32; len]);
            let bad_ = Some(&mut bad[..]);
            match (k, direct) {
                (0, true) => add_impl(&mut w, len, &cols, &va, bad_),
                (0, false) => add(&mut w, len, &cols, &va, bad_),
                (1, true) => axpy_impl(&mut w, len, &cols, &a, &va, bad_),
                (1, false) => axpy(&mut w, len, &cols, &a, &va, bad_),
                (2, true) => axpy2_impl(&mut w, len, &cols, (&a, &va), (&b, &vb), bad_),
                (2, false) => axpy2(&mut w, len, &cols, (&a, &va), (&b, &vb), bad_),
                (3, true) => fold_impl(&mut w, len, &cols, &a64, &s, bad_),
                (3, false) => fold(&mut w, len, &cols, &a64, &s, bad_),
                (4, true) => fold_rows_impl(&mut w, len, &cols, &a64, &rows, &r, bad_),
                (4, false) => fold_rows(&mut w, len, &cols, &a64, &rows, &r, bad_),
                _ => unreachable!(),
            }
            (w.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), bad)
        };
        for k in 0..5 {
            let (direct, dispatched) = (run(true, k), run(false, k));
            assert!(direct.1.contains(&1), "kernel {k} marked no lane");
            assert_eq!(direct, dispatched, "kernel {k}");
        }
        let sums = |direct: bool, weighted: bool| {
            let (mut acc, mut tmp) = (vec![0.0; len], vec![0.0; len]);
            let small: Vec<f32> = w0.iter().map(|x| x / WEIGHT_LIMIT).collect();
            match (weighted, direct) {
                (false, true) => sum_columns_impl(&small, len, &cols, &mut acc, &mut tmp),
                (false, false) => sum_columns(&small, len, &cols, &mut acc, &mut tmp),
                (true, true) => sum_weighted_impl(&small, len, &cols, &a, &mut acc, &mut tmp),
                (true, false) => sum_weighted(&small, len, &cols, &a, &mut acc, &mut tmp),
            }
            acc.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(sums(true, false), sums(false, false));
        assert_eq!(sums(true, true), sums(false, true));
        // The runs' kernels: weights, T and the lanes marked.
        let slot: Vec<u8> = (0..features).map(|j| (j % 2 + 1) as u8).collect();
        let snaps: Vec<f64> = (0..2 * len).map(|k| s[k % len] * 0.25).collect();
        let d: Vec<f32> = va.iter().map(|x| x / 3e38).collect();
        let runs = |direct: bool, k: usize| {
            let (mut w, mut t, mut bad) = (w0.clone(), vec![0.5f64; len], vec![0u32; len]);
            let bad_ = Some(&mut bad[..]);
            let (w_, t_) = (&mut w, &mut t);
            match (k, direct) {
                (0, true) => settle_columns_impl(w_, len, &cols, &d, t_),
                (0, false) => settle_columns(w_, len, &cols, &d, t_),
                (1, true) => add_columns_f64_impl(w_, len, &cols, t_),
                (1, false) => add_columns_f64(w_, len, &cols, t_),
                (2, true) => fold_rows_add_impl(w_, len, &cols, &a64, &rows, &r, t_, bad_),
                (2, false) => fold_rows_add(w_, len, &cols, &a64, &rows, &r, t_, bad_),
                (3, true) => fold_runs_impl(w_, len, &cols, &a64, &slot, &snaps, &s, &s, t_, bad_),
                (3, false) => fold_runs(w_, len, &cols, &a64, &slot, &snaps, &s, &s, t_, bad_),
                _ => unreachable!(),
            }
            let w = w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            (w, t.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), bad)
        };
        for k in 0..4 {
            let (direct, dispatched) = (runs(true, k), runs(false, k));
            assert_eq!(direct, dispatched, "runs kernel {k}");
        }
        assert!(
            runs(true, 3).2.contains(&1),
            "the fold of runs marked no lane"
        );
    }
}
