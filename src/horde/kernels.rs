//! The column kernels of the batched step, compiled twice: for the baseline
//! target and, on x86-64, for AVX2 + FMA, chosen once at run time.
//!
//! A block's weights are `features * len` f32, feature-major: column j is
//! `w[j * len..][..len]`. Every kernel walks a list of columns and does the
//! same vertical operation on each, which the compiler vectorises across
//! demons. The arithmetic (and so every result) is identical on every path
//! except for FMA contraction, which the AVX2 path does not enable for the
//! f32 axpys: `mul_add` is never called, so both paths round alike.
//!
//! Every kernel that writes weights checks the f32 value it is about to store:
//! a value that is NaN or beyond [`WEIGHT_LIMIT`] (an overflow, or an update
//! that was already NaN or infinite) is not stored, the weight keeps its last
//! value, and the demon's lane is marked in `bad` so that the block freezes it.

/// Adds columns in f32 partial sums of this many, then into f64.
const CHUNK: usize = 16;

/// Columns ahead of the one being read whose cache lines are requested early.
const AHEAD: usize = 2;

/// The largest weight magnitude stored: f32::MAX / [`CHUNK`], so that the
/// f32 partial sums of the predictions (`CHUNK` columns each) stay finite.
pub(crate) const WEIGHT_LIMIT: f32 = f32::MAX / CHUNK as f32;

/// Stores `new` over `*c` if it is within [`WEIGHT_LIMIT`]; otherwise (NaN,
/// infinite or too large) keeps `*c` and marks the lane.
#[inline(always)]
fn store(c: &mut f32, new: f32, bad: &mut u32) {
    let ok = new.abs() <= WEIGHT_LIMIT;
    *c = if ok { new } else { *c };
    *bad |= u32::from(!ok);
}

/// Asks for column `j`'s cache lines ahead of use: the columns of a step are
/// scattered, so the hardware prefetcher cannot guess the next one.
#[inline(always)]
fn prefetch_column(w: &[f32], len: usize, j: u32) {
    #[cfg(target_arch = "x86_64")]
    {
        let start = j as usize * len;
        if start + len <= w.len() {
            let p = w[start..].as_ptr();
            let mut k = 0;
            while k < len {
                // SAFETY: prefetching is a hint with no memory access of its own;
                // the address lies inside `w`.
                unsafe {
                    std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                        p.add(k).cast(),
                    )
                };
                k += 16;
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (w, len, j);
}

#[inline(always)]
fn sum_columns_impl(w: &[f32], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32]) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    for (c, chunk) in x.chunks(CHUNK).enumerate() {
        tmp.iter_mut().for_each(|t| *t = 0.0);
        for (k, &j) in chunk.iter().enumerate() {
            if let Some(&next) = x.get(c * CHUNK + k + AHEAD) {
                prefetch_column(w, len, next);
            }
            let col = &w[j as usize * len..][..len];
            for (t, &v) in tmp.iter_mut().zip(col) {
                *t += v;
            }
        }
        for (a, &t) in acc.iter_mut().zip(tmp.iter()) {
            *a += f64::from(t);
        }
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
fn add_impl(w: &mut [f32], len: usize, cols: &[u32], va: &[f32], bad: &mut [u32]) {
    for &j in cols {
        let col = &mut w[j as usize * len..][..len];
        for ((c, &v), b) in col.iter_mut().zip(va).zip(bad.iter_mut()) {
            store(c, *c + v, b);
        }
    }
}

#[inline(always)]
fn axpy_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f32], va: &[f32], bad: &mut [u32]) {
    for (&j, &aj) in cols.iter().zip(a) {
        let col = &mut w[j as usize * len..][..len];
        for ((c, &v), b) in col.iter_mut().zip(va).zip(bad.iter_mut()) {
            store(c, *c + aj * v, b);
        }
    }
}

#[inline(always)]
fn axpy2_impl(
    w: &mut [f32],
    len: usize,
    cols: &[u32],
    (a, va): (&[f32], &[f32]),
    (b, vb): (&[f32], &[f32]),
    bad: &mut [u32],
) {
    for ((&j, &aj), &bj) in cols.iter().zip(a).zip(b) {
        let col = &mut w[j as usize * len..][..len];
        for (((c, &x), &y), flag) in col.iter_mut().zip(va).zip(vb).zip(bad.iter_mut()) {
            store(c, *c + aj * x + bj * y, flag);
        }
    }
}

#[inline(always)]
fn fold_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], s: &[f64], bad: &mut [u32]) {
    for (k, (&j, &aj)) in cols.iter().zip(a).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        for ((c, &v), b) in col.iter_mut().zip(s).zip(bad.iter_mut()) {
            store(c, (f64::from(*c) + aj * v) as f32, b);
        }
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
    bad: &mut [u32],
) {
    for (k, ((&j, &aj), &row)) in cols.iter().zip(a).zip(rows).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        let r = &r[row as usize * len..][..len];
        for ((c, &v), b) in col.iter_mut().zip(r).zip(bad.iter_mut()) {
            store(c, (f64::from(*c) + aj * v) as f32, b);
        }
    }
}

macro_rules! dispatch {
    ($(#[$doc:meta])* $name:ident => $impl_:ident ($($arg:ident : $ty:ty),*)) => {
        $(#[$doc])*
        #[inline]
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn fast($($arg: $ty),*) {
                    $impl_($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { fast($($arg),*) };
                }
            }
            $impl_($($arg),*)
        }
    };
}

dispatch!(
    /// acc = sum over j in x of column j (f32 partial sums of 16 columns, then f64).
    sum_columns => sum_columns_impl(w: &[f32], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(
    /// acc = sum over k of coef[k] times column cols[k] (f32 partial sums, then f64).
    sum_weighted => sum_weighted_impl(w: &[f32], len: usize, cols: &[u32], coef: &[f32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(
    /// Column j += va for every j in cols.
    add => add_impl(w: &mut [f32], len: usize, cols: &[u32], va: &[f32], bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * va.
    axpy => axpy_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f32], va: &[f32], bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * va + b[k] * vb.
    axpy2 => axpy2_impl(w: &mut [f32], len: usize, cols: &[u32], a: (&[f32], &[f32]), b: (&[f32], &[f32]), bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * s, computed in f64 and rounded once.
    fold => fold_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], s: &[f64], bad: &mut [u32])
);
dispatch!(
    /// Column cols[k] += a[k] * row rows[k] of `r` (rows of `len`), in f64, rounded once.
    fold_rows => fold_rows_impl(w: &mut [f32], len: usize, cols: &[u32], a: &[f64], rows: &[u32], r: &[f64], bad: &mut [u32])
);
