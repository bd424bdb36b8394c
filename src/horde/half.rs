//! The column kernels of the 16-bit (f16) store: the f32 kernels'
//! arithmetic on weights held as f16 bit patterns.
//!
//! Each kernel widens a weight to f32 (exactly), does what the f32 kernel
//! of the same name does, in the same order and precision, and stores the
//! result rounded stochastically to f16 ([`f16_stochastic`], with the random
//! bits of the block's writing pass, column and lane). The numbers are so
//! those of the f32 kernels followed by the emulated rounding, bit for bit
//! (`tests/core/thread_independence.rs`). A value beyond the largest f16
//! (65,504) or NaN is not stored: the weight keeps its value and the lane is
//! marked in `bad`, which the block then freezes (the containment rule of
//! [`super::kernels`], at the store's own limit); f16 writes are always
//! checked.

use super::kernels::dispatch;
use super::rounding::{
    column_base, f16_stochastic, f16_storable, f16_to_f32, f32_to_f16, lane_bits,
};

/// Adds columns in f32 partial sums of this many, then into f64 (as the f32 kernels).
const CHUNK: usize = 16;

/// Writes `new(w, lane)`, rounded to f16 with the bits of `base`, over every
/// weight w of a column; marks in `bad` the lanes whose value is not storable.
#[inline(always)]
fn update_column<T>(
    col: &mut [u16],
    lanes: impl Iterator<Item = T> + Clone,
    base: u32,
    bad: &mut [u32],
    new: impl Fn(f32, T) -> f32,
) {
    let mut kept = 0u32;
    for (i, (h, x)) in col.iter_mut().zip(lanes.clone()).enumerate() {
        let v = f16_stochastic(new(f16_to_f32(*h), x), lane_bits(base, i));
        let ok = f16_storable(v);
        *h = if ok { f32_to_f16(v) } else { *h };
        kept |= u32::from(!ok);
    }
    if kept != 0 {
        mark(col, lanes, base, bad, new);
    }
}

#[cold]
#[inline(never)]
fn mark<T>(
    col: &[u16],
    lanes: impl Iterator<Item = T>,
    base: u32,
    bad: &mut [u32],
    new: impl Fn(f32, T) -> f32,
) {
    for (i, ((&h, x), b)) in col.iter().zip(lanes).zip(bad.iter_mut()).enumerate() {
        let v = f16_stochastic(new(f16_to_f32(h), x), lane_bits(base, i));
        if !f16_storable(v) {
            *b = 1;
        }
    }
}

#[inline(always)]
fn sum_columns_impl(w: &[u16], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32]) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    for chunk in x.chunks(CHUNK) {
        tmp.iter_mut().for_each(|t| *t = 0.0);
        for &j in chunk {
            let col = &w[j as usize * len..][..len];
            for (t, &h) in tmp.iter_mut().zip(col) {
                *t += f16_to_f32(h);
            }
        }
        for (a, &t) in acc.iter_mut().zip(tmp.iter()) {
            *a += f64::from(t);
        }
    }
}

#[inline(always)]
fn axpy_impl(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f32],
    va: &[f32],
    pass: u64,
    bad: &mut [u32],
) {
    for (&j, &aj) in cols.iter().zip(a) {
        let col = &mut w[j as usize * len..][..len];
        update_column(col, va.iter(), column_base(pass, j), bad, |c, &v| {
            c + aj * v
        });
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn axpy2_impl(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    (a, va): (&[f32], &[f32]),
    (b, vb): (&[f32], &[f32]),
    pass: u64,
    bad: &mut [u32],
) {
    for ((&j, &aj), &bj) in cols.iter().zip(a).zip(b) {
        let col = &mut w[j as usize * len..][..len];
        let lanes = va.iter().zip(vb);
        update_column(col, lanes, column_base(pass, j), bad, |c, (&x, &y)| {
            c + aj * x + bj * y
        });
    }
}

#[inline(always)]
fn fold_impl(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f64],
    s: &[f64],
    pass: u64,
    bad: &mut [u32],
) {
    for (&j, &aj) in cols.iter().zip(a) {
        let col = &mut w[j as usize * len..][..len];
        update_column(col, s.iter(), column_base(pass, j), bad, |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fold_rows_impl(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f64],
    rows: &[u32],
    r: &[f64],
    pass: u64,
    bad: &mut [u32],
) {
    for ((&j, &aj), &row) in cols.iter().zip(a).zip(rows) {
        let col = &mut w[j as usize * len..][..len];
        let r = &r[row as usize * len..][..len];
        update_column(col, r.iter(), column_base(pass, j), bad, |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
    }
}

dispatch!(
    /// acc = sum over j in x of column j (f32 partial sums of 16 columns, then f64).
    sum_columns => sum_columns_impl(w: &[u16], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(
    /// Column cols[k] += a[k] * va, rounded to f16 in writing pass `pass`.
    axpy => axpy_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f32], va: &[f32], pass: u64, bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * va + b[k] * vb, rounded to f16.
    axpy2 => axpy2_impl(w: &mut [u16], len: usize, cols: &[u32], a: (&[f32], &[f32]), b: (&[f32], &[f32]), pass: u64, bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * s, computed in f64, rounded to f16.
    fold => fold_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f64], s: &[f64], pass: u64, bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * row rows[k] of `r`, in f64, rounded to f16.
    fold_rows => fold_rows_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f64], rows: &[u32], r: &[f64], pass: u64, bad: &mut [u32])
);
