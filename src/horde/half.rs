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
//!
//! Where the CPU has F16C, the conversions are its instructions (8 lanes
//! each, exact both ways), and the kernels are compiled for AVX-512 where it
//! is there too, else AVX2; elsewhere they convert with integer arithmetic.
//! Every path gives the same bits (the tests below).

use super::kernels::{AHEAD, STREAMS, dispatch, prefetch_column};
use super::rounding::{
    F16_MAX, LANE_STEP, column_base, f16_stochastic, f16_stochastic_magnitude, f16_storable,
    f16_to_f32, f32_to_f16, lane_bits, lane_mix,
};

/// Adds columns in f32 partial sums of this many, then into f64 (as the f32 kernels).
const CHUNK: usize = 16;

/// Writes `new(w, lane)`, rounded to f16 with the bits of `base`, over every
/// weight w of a column; marks in `bad` the lanes whose value is not storable.
/// The column is widened into `wide` (with `F16C`, by the conversion
/// instructions; exact both ways, as every value stored is an f16 value),
/// updated there and narrowed back. The rare lane whose value may not be
/// stored gets its weight back from the column before the narrowing: a
/// select in the update's loop would be a masked store, which costs more
/// than the rest of the loop on Zen 3.
#[inline(always)]
fn update_column<const F16C: bool, T>(
    col: &mut [u16],
    lanes: impl Iterator<Item = T> + Clone,
    base: u32,
    bad: &mut [u32],
    wide: &mut [f32],
    new: impl Fn(f32, T) -> f32,
) {
    let wide = &mut wide[..col.len()];
    widen::<F16C>(col, wide);
    // The largest magnitude written, as bits (NaN's lie above every finite
    // one), and lane i's i * LANE_STEP of `lane_bits`, counted up.
    let (mut largest, mut step) = (0u32, 0u32);
    for (c, x) in wide.iter_mut().zip(lanes.clone()) {
        let v = new(*c, x);
        let y = f16_stochastic_magnitude(v, lane_mix(base ^ step));
        step = step.wrapping_add(LANE_STEP);
        largest = largest.max(y.to_bits());
        *c = y.copysign(v);
    }
    let kept = largest > F16_MAX.to_bits();
    if kept {
        keep_unstorable(col, wide);
    }
    narrow::<F16C>(wide, col);
    if kept {
        mark(col, lanes, base, bad, new);
    }
}

/// Puts column `col`'s weight back wherever `wide` holds a value the store
/// may not take.
#[cold]
#[inline(never)]
fn keep_unstorable(col: &[u16], wide: &mut [f32]) {
    for (c, &h) in wide.iter_mut().zip(col) {
        if !f16_storable(*c) {
            *c = f16_to_f32(h);
        }
    }
}

/// The first lanes of `n` that whole vectors of 8 cover (none off x86-64).
#[inline(always)]
fn whole_vectors(n: usize) -> usize {
    if cfg!(target_arch = "x86_64") {
        n / 8 * 8
    } else {
        0
    }
}

/// `wide` = the f32 values of f16 bits `h` (exact; with `F16C`, its
/// instructions for whole vectors of 8).
#[inline(always)]
fn widen<const F16C: bool>(h: &[u16], wide: &mut [f32]) {
    let n = h.len().min(wide.len());
    let whole = if F16C { whole_vectors(n) } else { 0 };
    #[cfg(target_arch = "x86_64")]
    for k in (0..whole).step_by(8) {
        use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm256_cvtph_ps, _mm256_storeu_ps};
        // SAFETY: k + 8 <= n, within both slices; the kernels that call this
        // run only where the CPU has F16C (checked by their dispatch).
        unsafe {
            let v = _mm256_cvtph_ps(_mm_loadu_si128(h.as_ptr().add(k).cast::<__m128i>()));
            _mm256_storeu_ps(wide.as_mut_ptr().add(k), v);
        }
    }
    for k in whole..n {
        wide[k] = f16_to_f32(h[k]);
    }
}

/// `h` = the f16 bits of `wide`, every one an f16 value of magnitude at
/// most 65,504 (exact; with `F16C`, its instructions for whole vectors of 8).
#[inline(always)]
fn narrow<const F16C: bool>(wide: &[f32], h: &mut [u16]) {
    let n = h.len().min(wide.len());
    let whole = if F16C { whole_vectors(n) } else { 0 };
    #[cfg(target_arch = "x86_64")]
    for k in (0..whole).step_by(8) {
        use std::arch::x86_64::{
            __m128i, _MM_FROUND_TO_NEAREST_INT, _mm_storeu_si128, _mm256_cvtps_ph, _mm256_loadu_ps,
        };
        // SAFETY: as in `widen`.
        unsafe {
            let v =
                _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(_mm256_loadu_ps(wide.as_ptr().add(k)));
            _mm_storeu_si128(h.as_mut_ptr().add(k).cast::<__m128i>(), v);
        }
    }
    for k in whole..n {
        h[k] = f32_to_f16(wide[k]);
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

/// `tmp` += the f32 values of the `N` columns `cols` of `w` (`len` lanes
/// each), each lane adding them in order (the bits of one column after
/// another), all read in one sweep over the lanes as the f32 pass 1 reads
/// them; with `F16C`, its instructions for whole vectors of 8.
#[inline(always)]
fn add_widened<const F16C: bool, const N: usize>(
    w: &[u16],
    len: usize,
    cols: [u32; N],
    tmp: &mut [f32],
) {
    let cols: [&[u16]; N] = cols.map(|j| &w[j as usize * len..][..len]);
    let n = len.min(tmp.len());
    let whole = if F16C { whole_vectors(n) } else { 0 };
    #[cfg(target_arch = "x86_64")]
    for k in (0..whole).step_by(8) {
        use std::arch::x86_64::{
            __m128i, _mm_loadu_si128, _mm256_add_ps, _mm256_cvtph_ps, _mm256_loadu_ps,
            _mm256_storeu_ps,
        };
        // SAFETY: as in `widen`: k + 8 <= n, within `tmp` and every column.
        unsafe {
            let t = tmp.as_mut_ptr().add(k);
            let mut sum = _mm256_loadu_ps(t);
            for c in &cols {
                let v = _mm256_cvtph_ps(_mm_loadu_si128(c.as_ptr().add(k).cast::<__m128i>()));
                sum = _mm256_add_ps(sum, v);
            }
            _mm256_storeu_ps(t, sum);
        }
    }
    for (i, t) in tmp.iter_mut().enumerate().take(n).skip(whole) {
        let mut sum = *t;
        for c in &cols {
            sum += f16_to_f32(c[i]);
        }
        *t = sum;
    }
}

#[inline(always)]
fn sum_columns_impl<const F16C: bool>(
    w: &[u16],
    len: usize,
    x: &[u32],
    acc: &mut [f64],
    tmp: &mut [f32],
) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    for chunk in x.chunks(CHUNK) {
        tmp.iter_mut().for_each(|t| *t = 0.0);
        let (groups, rest) = chunk.as_chunks::<STREAMS>();
        for &group in groups {
            add_widened::<F16C, STREAMS>(w, len, group, tmp);
        }
        for &j in rest {
            add_widened::<F16C, 1>(w, len, [j], tmp);
        }
        for (a, &t) in acc.iter_mut().zip(tmp.iter()) {
            *a += f64::from(t);
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn axpy_impl<const F16C: bool>(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f32],
    va: &[f32],
    pass: u64,
    bad: &mut [u32],
    wide: &mut [f32],
) {
    for (&j, &aj) in cols.iter().zip(a) {
        let col = &mut w[j as usize * len..][..len];
        update_column::<F16C, _>(col, va.iter(), column_base(pass, j), bad, wide, |c, &v| {
            c + aj * v
        });
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn axpy2_impl<const F16C: bool>(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    (a, va): (&[f32], &[f32]),
    (b, vb): (&[f32], &[f32]),
    pass: u64,
    bad: &mut [u32],
    wide: &mut [f32],
) {
    for ((&j, &aj), &bj) in cols.iter().zip(a).zip(b) {
        let col = &mut w[j as usize * len..][..len];
        let lanes = va.iter().zip(vb);
        update_column::<F16C, _>(
            col,
            lanes,
            column_base(pass, j),
            bad,
            wide,
            |c, (&x, &y)| c + aj * x + bj * y,
        );
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fold_impl<const F16C: bool>(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f64],
    s: &[f64],
    pass: u64,
    bad: &mut [u32],
    wide: &mut [f32],
) {
    for (k, (&j, &aj)) in cols.iter().zip(a).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        update_column::<F16C, _>(col, s.iter(), column_base(pass, j), bad, wide, |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fold_rows_impl<const F16C: bool>(
    w: &mut [u16],
    len: usize,
    cols: &[u32],
    a: &[f64],
    rows: &[u32],
    r: &[f64],
    pass: u64,
    bad: &mut [u32],
    wide: &mut [f32],
) {
    for (k, ((&j, &aj), &row)) in cols.iter().zip(a).zip(rows).enumerate() {
        if let Some(&next) = cols.get(k + AHEAD) {
            prefetch_column(w, len, next);
        }
        let col = &mut w[j as usize * len..][..len];
        let r = &r[row as usize * len..][..len];
        update_column::<F16C, _>(col, r.iter(), column_base(pass, j), bad, wide, |c, &v| {
            (f64::from(c) + aj * v) as f32
        });
    }
}

dispatch!(f16c:
    /// acc = sum over j in x of column j (f32 partial sums of 16 columns, then f64).
    sum_columns => sum_columns_impl(w: &[u16], len: usize, x: &[u32], acc: &mut [f64], tmp: &mut [f32])
);
dispatch!(f16c:
    /// Column cols[k] += a[k] * va, rounded to f16 in writing pass `pass`.
    axpy => axpy_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f32], va: &[f32], pass: u64, bad: &mut [u32], wide: &mut [f32])
);
dispatch!(f16c:
    /// Column cols[k] += a[k] * va + b[k] * vb, rounded to f16.
    axpy2 => axpy2_impl(w: &mut [u16], len: usize, cols: &[u32], a: (&[f32], &[f32]), b: (&[f32], &[f32]), pass: u64, bad: &mut [u32], wide: &mut [f32])
);
dispatch!(f16c:
    /// Column cols[k] += a[k] * s, computed in f64, rounded to f16.
    fold => fold_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f64], s: &[f64], pass: u64, bad: &mut [u32], wide: &mut [f32])
);
dispatch!(f16c:
    /// Column cols[k] += a[k] * row rows[k] of `r`, in f64, rounded to f16.
    fold_rows => fold_rows_impl(w: &mut [u16], len: usize, cols: &[u32], a: &[f64], rows: &[u32], r: &[f64], pass: u64, bad: &mut [u32], wide: &mut [f32])
);

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn has_f16c() -> bool {
        #[cfg(target_arch = "x86_64")]
        return std::arch::is_x86_feature_detected!("f16c");
        #[cfg(not(target_arch = "x86_64"))]
        false
    }

    /// Every finite f16 pattern, in a length that leaves a tail past whole vectors.
    fn finite_patterns() -> Vec<u16> {
        let mut h: Vec<u16> = (0..=u16::MAX).filter(|h| h & 0x7C00 != 0x7C00).collect();
        h.extend([0x0001, 0x8400, 0x7BFF]);
        h
    }

    #[test]
    fn the_conversion_instructions_agree_with_the_integer_conversions() {
        if !has_f16c() {
            return;
        }
        let h = finite_patterns();
        assert_ne!(h.len() % 8, 0);
        let mut wide = vec![0.0f32; h.len()];
        widen::<true>(&h, &mut wide);
        for (&h, &v) in h.iter().zip(&wide) {
            assert_eq!(v.to_bits(), f16_to_f32(h).to_bits(), "pattern {h:#06x}");
        }
        let mut back = vec![0u16; h.len()];
        narrow::<true>(&wide, &mut back);
        assert_eq!(back, h);
        let mut tmp = vec![1.5f32; h.len()];
        add_widened::<true, 1>(&h, h.len(), [0], &mut tmp);
        for (&h, &t) in h.iter().zip(&tmp) {
            assert_eq!(
                t.to_bits(),
                (1.5 + f16_to_f32(h)).to_bits(),
                "pattern {h:#06x}"
            );
        }
    }

    #[test]
    fn a_lane_whose_update_is_nan_keeps_its_weight_and_is_marked() {
        // Lane 1: f32::MAX * 4 - f32::MAX * 4 is inf - inf, NaN.
        let len = 20;
        let (mut va, mut vb) = (vec![0.5f32; len], vec![0.25f32; len]);
        (va[1], vb[1]) = (f32::MAX, f32::MAX);
        let w0: Vec<u16> = (0..2 * len as u16).map(|k| 0x3C00 + k).collect();
        for f16c in [false, true] {
            if f16c && !has_f16c() {
                continue;
            }
            let (mut w, mut bad, mut wide) = (w0.clone(), vec![0u32; len], vec![0.0; len]);
            let (a, b) = ((&[4.0f32][..], &va[..]), (&[-4.0f32][..], &vb[..]));
            if f16c {
                axpy2_impl::<true>(&mut w, len, &[1], a, b, 3, &mut bad, &mut wide);
            } else {
                axpy2_impl::<false>(&mut w, len, &[1], a, b, 3, &mut bad, &mut wide);
            }
            assert_eq!(w[len + 1], w0[len + 1], "the NaN lane's weight changed");
            assert_eq!(bad[1], 1, "the NaN lane is not marked");
            assert_ne!(w[len..], w0[len..], "the other lanes were not written");
            assert_eq!(w[..len], w0[..len], "another column was written");
        }
    }

    /// Columns of f16 weights across the range (subnormal, near the limit)
    /// and update lanes large enough that some writes overflow.
    fn columns(rng: &mut Xoshiro256PlusPlus, features: usize, len: usize) -> Vec<u16> {
        let patterns = finite_patterns();
        (0..features * len)
            .map(|_| patterns[rng.random_range(0..patterns.len())])
            .collect()
    }

    #[test]
    fn every_kernel_writes_the_same_with_and_without_the_conversion_instructions() {
        if !has_f16c() {
            return;
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let (features, len) = (24, 45);
        let w0 = columns(&mut rng, features, len);
        let cols: Vec<u32> = vec![3, 17, 0, 23, 9, 11];
        let a: Vec<f32> = cols.iter().map(|_| rng.random_range(-2.0..2.0)).collect();
        let b: Vec<f32> = cols.iter().map(|_| rng.random_range(-2.0..2.0)).collect();
        let a64: Vec<f64> = a.iter().map(|&x| f64::from(x)).collect();
        let lane = |rng: &mut Xoshiro256PlusPlus| -> f32 {
            let scale = [1e-7, 1e-3, 1.0, 1e4, 1e5][rng.random_range(0..5)];
            rng.random_range(-1.0..1.0) * scale
        };
        let va: Vec<f32> = (0..len).map(|_| lane(&mut rng)).collect();
        let vb: Vec<f32> = (0..len).map(|_| lane(&mut rng)).collect();
        let s: Vec<f64> = va.iter().map(|&x| f64::from(x)).collect();
        let rows: Vec<u32> = cols.iter().map(|_| rng.random_range(0..3)).collect();
        let r: Vec<f64> = (0..3 * len).map(|_| f64::from(lane(&mut rng))).collect();
        // `kernel!(f, name(args))` calls `name::<true>` if f, else `name::<false>`.
        macro_rules! kernel {
            ($f:expr, $k:ident($($arg:expr),*)) => {
                if $f { $k::<true>($($arg),*) } else { $k::<false>($($arg),*) }
            };
        }
        type Kernel<'a> = dyn Fn(bool, &mut [u16], &mut [u32], &mut [f32]) + 'a;
        let (x, y) = ((&a[..], &va[..]), (&b[..], &vb[..]));
        let kernels: [(&str, Box<Kernel<'_>>); 4] = [
            (
                "axpy",
                Box::new(|f, w, bad, wide| {
                    kernel!(f, axpy_impl(w, len, &cols, &a, &va, 7, bad, wide))
                }),
            ),
            (
                "axpy2",
                Box::new(|f, w, bad, wide| {
                    kernel!(f, axpy2_impl(w, len, &cols, x, y, 7, bad, wide))
                }),
            ),
            (
                "fold",
                Box::new(|f, w, bad, wide| {
                    kernel!(f, fold_impl(w, len, &cols, &a64, &s, 7, bad, wide))
                }),
            ),
            (
                "fold_rows",
                Box::new(|f, w, bad, wide| {
                    kernel!(
                        f,
                        fold_rows_impl(w, len, &cols, &a64, &rows, &r, 7, bad, wide)
                    )
                }),
            ),
        ];
        // What each kernel computes for lane i of the k-th column from weight c.
        type Update<'a> = dyn Fn(usize, usize, f32) -> f32 + 'a;
        let updates: [Box<Update<'_>>; 4] = [
            Box::new(|k, i, c| c + a[k] * va[i]),
            Box::new(|k, i, c| c + a[k] * va[i] + b[k] * vb[i]),
            Box::new(|k, i, c| (f64::from(c) + a64[k] * s[i]) as f32),
            Box::new(|k, i, c| (f64::from(c) + a64[k] * r[rows[k] as usize * len + i]) as f32),
        ];
        for ((name, kernel), update) in kernels.iter().zip(&updates) {
            let mut out = Vec::new();
            for f16c in [false, true] {
                let (mut w, mut bad, mut wide) = (w0.clone(), vec![0u32; len], vec![0.0; len]);
                kernel(f16c, &mut w, &mut bad, &mut wide);
                out.push((w, bad));
            }
            assert_ne!(out[0].0, w0, "{name} wrote nothing");
            assert!(out[0].1.contains(&1), "{name} marked no lane");
            assert_eq!(out[0], out[1], "{name}");
            // Lane by lane, as the store's rule says: a value that is not
            // storable is not stored and its lane is marked; in a column with
            // such a lane, so is every lane the same update would carry out
            // of range next.
            let (mut w, mut bad) = (w0.clone(), vec![0u32; len]);
            for (k, &j) in cols.iter().enumerate() {
                let base = column_base(7, j);
                let col = &mut w[j as usize * len..][..len];
                let rounded = |i: usize, h: u16| {
                    f16_stochastic(update(k, i, f16_to_f32(h)), lane_bits(base, i))
                };
                let mut refused = false;
                for (i, h) in col.iter_mut().enumerate() {
                    let v = rounded(i, *h);
                    if f16_storable(v) {
                        *h = f32_to_f16(v);
                    } else {
                        refused = true;
                    }
                }
                for (i, &h) in col.iter().enumerate() {
                    if refused && !f16_storable(rounded(i, h)) {
                        bad[i] = 1;
                    }
                }
            }
            assert_eq!(out[0], (w, bad), "{name} against the lane-by-lane rule");
        }
        let every: Vec<u32> = (0..features as u32).rev().collect();
        let mut sums = Vec::new();
        for f16c in [false, true] {
            let (mut acc, mut tmp) = (vec![0.0; len], vec![0.0; len]);
            kernel!(f16c, sum_columns_impl(&w0, len, &every, &mut acc, &mut tmp));
            sums.push(acc.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        }
        assert_eq!(sums[0], sums[1]);
    }
}
