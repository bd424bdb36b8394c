//! 16-bit weight stores and their stochastic rounding.
//!
//! A 16-bit store halves the bytes a step moves. Every value written is
//! rounded to a 16-bit value stochastically (up with probability equal to the
//! fraction of the 16-bit spacing below), so that updates smaller than the
//! spacing are kept on average. The f16 store is real ([`super::half`]: the
//! columns hold f16 bit patterns); both f16 and bf16 can also be *emulated*
//! on the f32 store ([`Rounder::round`] after every write of a column), which
//! holds exactly the values a 16-bit store would and so measures its
//! accuracy. The real f16 store and its emulation use the same random bits
//! and make the same predictions, bit for bit.
//!
//! The random bits come from (the block's seed, the horde's step, the
//! count of the block's writing passes in it, the column, the lane), so they
//! depend neither on the number of threads nor on where a run was resumed
//! from a checkpoint.

use crate::error::{Error, Result};

/// The values the weights are held as.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightStore {
    /// f32, exact (the default).
    #[default]
    F32,
    /// bfloat16 (8 bits of precision, f32's range): emulated only.
    Bf16,
    /// IEEE half (11 bits of precision, at most 65,504): half the bytes.
    F16,
}

impl WeightStore {
    /// Parses `f32`, `bf16` or `f16`.
    pub fn parse(s: &str) -> Result<WeightStore> {
        match s {
            "f32" => Ok(WeightStore::F32),
            "bf16" => Ok(WeightStore::Bf16),
            "f16" => Ok(WeightStore::F16),
            other => Err(Error::invalid(
                "store",
                format!("'{other}' is not a weight store (f32, bf16 or f16)"),
            )),
        }
    }

    /// Bytes a weight takes (bf16 exists only emulated, on f32).
    pub fn bytes(self) -> usize {
        if self == WeightStore::F16 { 2 } else { 4 }
    }

    /// `f32`, `bf16` or `f16`, as [`WeightStore::parse`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            WeightStore::F32 => "f32",
            WeightStore::Bf16 => "bf16",
            WeightStore::F16 => "f16",
        }
    }
}

/// A block's stochastic rounding to its store: the seed, the step and the
/// count of its writing passes in that step, from which every written
/// value's random bits come.
#[derive(Clone, Debug)]
pub(crate) struct Rounder {
    store: WeightStore,
    seed: u64,
    /// The step (twice, plus 1 for an episode's start) the passes count in.
    key: u64,
    passes: u64,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `x` rounded to bf16: the low 16 bits of its pattern dropped after adding
/// 16 random bits to them (the magnitude rounds up with probability equal
/// to the dropped fraction; 0 stays 0).
pub(crate) fn bf16_stochastic(x: f32, random: u32) -> f32 {
    f32::from_bits(x.to_bits().wrapping_add(random & 0xFFFF) & 0xFFFF_0000)
}

/// The largest finite f16.
pub(crate) const F16_MAX: f32 = 65_504.0;
/// The smallest normal f16, 2^-14.
const F16_MIN_NORMAL: f32 = 6.103_515_6e-5;
/// The f16 spacing below the normal range, 2^-24.
const F16_TINY: f32 = 5.960_464_5e-8;

/// `x` rounded to an f16 value the same way: 13 low bits dropped after
/// adding 13 random bits to them, in the normal range and (shifted there)
/// below it; infinite beyond 65,504. An f16 value is returned unchanged.
/// Branch-free, so that a column's loop vectorises.
#[inline(always)]
pub(crate) fn f16_stochastic(x: f32, random: u32) -> f32 {
    let y = f16_stochastic_magnitude(x, random);
    let y = if y > F16_MAX { f32::INFINITY } else { y };
    y.copysign(x)
}

/// The magnitude [`f16_stochastic`] rounds `x` to, before a value beyond
/// 65,504 becomes infinite (NaN stays NaN): what a kernel that checks
/// every value it stores needs.
#[inline(always)]
pub(crate) fn f16_stochastic_magnitude(x: f32, random: u32) -> f32 {
    // Below the normal range the f16 spacing is 2^-24, f32's in [2^-14,
    // 2^-13): |x| moved there by adding 2^-14 (kept to 2^-37, 2^-13 of a
    // spacing) rounds as a normal value does, and moves back exactly. NaN
    // takes the normal path as the quiet NaN (whose pattern the random bits
    // cannot carry out of NaN's) and stays NaN (never storable).
    let a = x.abs();
    let shift = if a < F16_MIN_NORMAL {
        F16_MIN_NORMAL
    } else {
        0.0
    };
    let b = (a + shift).to_bits().min(0x7FC0_0000);
    f32::from_bits(b.wrapping_add(random & 0x1FFF) & !0x1FFF) - shift
}

/// `x` rounded to the nearest f16 value (ties away from zero): the rounding
/// of writes that are not a step's (a frozen demon's weights, a checkpoint's).
pub(crate) fn f16_nearest(x: f32) -> f32 {
    f16_stochastic(x, 0x8000_1000)
}

/// The f32 value of f16 bits `h` (finite patterns only; exact).
#[inline(always)]
pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let h = u32::from(h);
    let magnitude = h & 0x7FFF;
    let normal = (magnitude << 13) + (112 << 23);
    let below = ((magnitude as i32) as f32 * F16_TINY).to_bits();
    let bits = if magnitude < 0x400 { below } else { normal };
    f32::from_bits(bits | ((h & 0x8000) << 16))
}

/// The f16 bits of `x`, which must be an f16 value of magnitude at most
/// [`F16_MAX`] (what [`f16_stochastic`] returns short of infinity).
#[inline(always)]
pub(crate) fn f32_to_f16(x: f32) -> u16 {
    let b = x.to_bits();
    let a = b & 0x7FFF_FFFF;
    let normal = a.wrapping_sub(112 << 23) >> 13;
    // In units of 2^-24 below the normal range (exact: x is an f16 value), as
    // a conversion without saturation checks, so that it vectorises.
    let units = f32::from_bits(a).min(F16_MIN_NORMAL) * (1 << 24) as f32;
    // SAFETY: 0 <= units <= 2^10 (min() of a NaN is the bound), an
    // integer-representable finite value.
    let below = unsafe { units.to_int_unchecked::<i32>() } as u32;
    let h = if f32::from_bits(a) >= F16_MIN_NORMAL {
        normal
    } else {
        below
    };
    (h | ((b >> 16) & 0x8000)) as u16
}

/// Random bits of lane `i` of a column whose pass and column give `base`:
/// one multiply and two shifts of a 32-bit mix (the column's base is a full
/// 64-bit mix), cheap enough that a column's loop stays near memory speed.
#[inline(always)]
pub(crate) fn lane_bits(base: u32, i: usize) -> u32 {
    lane_mix(base ^ (i as u32).wrapping_mul(LANE_STEP))
}

/// What lane i adds to the column's base before the mix of [`lane_bits`]:
/// i * LANE_STEP, which a loop over the lanes can count up.
pub(crate) const LANE_STEP: u32 = 0x9E37_79B9;

/// The mix of [`lane_bits`].
#[inline(always)]
pub(crate) fn lane_mix(mut h: u32) -> u32 {
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^ (h >> 16)
}

/// Refuses `values` if any lies beyond the f16 store's range (a checkpoint's
/// weights, checked before any is taken).
pub(crate) fn check_f16_range(values: &[f32]) -> crate::error::Result<()> {
    match values.iter().find(|&&v| !f16_storable(v)) {
        Some(v) => Err(Error::invalid(
            "checkpoint",
            format!("the weight {v} does not fit the f16 store (at most 65504)"),
        )),
        None => Ok(()),
    }
}

/// Whether `v` may be stored in f16: finite and at most 65,504 (an integer
/// compare of the magnitude's bits, which vectorises; NaN's lie above).
#[inline(always)]
pub(crate) fn f16_storable(v: f32) -> bool {
    v.to_bits() & 0x7FFF_FFFF <= F16_MAX.to_bits()
}

impl Rounder {
    /// The rounding to `store` of the block seeded `seed`; None for f32.
    pub fn new(store: WeightStore, seed: u64) -> Option<Rounder> {
        (store != WeightStore::F32).then_some(Rounder {
            store,
            seed: splitmix(seed),
            key: u64::MAX,
            passes: 0,
        })
    }

    /// Counts the next passes in horde step `step` (an episode's start at it if `start`).
    pub fn at(&mut self, step: u64, start: bool) {
        let key = step.wrapping_mul(2) | u64::from(start);
        if key != self.key {
            self.key = key;
            self.passes = 0;
        }
    }

    /// The next writing pass: every column it writes takes its random bits
    /// from [`column_base`] of this.
    pub fn next_pass(&mut self) -> u64 {
        self.passes += 1;
        splitmix(self.seed ^ splitmix(self.key) ^ self.passes)
    }

    /// Rounds columns `cols` of `w` (feature-major, `len` lanes) to the store,
    /// as one writing pass (the emulation).
    pub fn round(&mut self, w: &mut [f32], len: usize, cols: &[u32]) {
        let pass = self.next_pass();
        for &j in cols {
            let base = column_base(pass, j);
            let col = &mut w[j as usize * len..][..len];
            match self.store {
                WeightStore::Bf16 => col
                    .iter_mut()
                    .enumerate()
                    .for_each(|(i, x)| *x = bf16_stochastic(*x, lane_bits(base, i))),
                WeightStore::F16 => col
                    .iter_mut()
                    .enumerate()
                    .for_each(|(i, x)| *x = f16_stochastic(*x, lane_bits(base, i))),
                WeightStore::F32 => {}
            }
        }
    }
}

/// The random base of column `j` in writing pass `pass`.
#[inline(always)]
pub(crate) fn column_base(pass: u64, j: u32) -> u32 {
    splitmix(pass ^ u64::from(j)) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 16-bit neighbours of `x` below and above (by magnitude).
    fn bf16_neighbours(x: f32) -> (f32, f32) {
        let down = f32::from_bits(x.to_bits() & 0xFFFF_0000);
        let up = f32::from_bits((x.to_bits() & 0xFFFF_0000) + 0x1_0000);
        (down, up)
    }

    #[test]
    fn bf16_rounding_lands_on_a_neighbour_and_is_unbiased() {
        let x = 0.123_456_7f32;
        let (down, up) = bf16_neighbours(x);
        let n = 200_000u32;
        let mut sum = 0.0f64;
        for k in 0..n {
            let y = bf16_stochastic(x, splitmix(u64::from(k)) as u32);
            assert!(y == down || y == up, "{y} is not {down} or {up}");
            sum += f64::from(y);
        }
        let mean = sum / f64::from(n);
        // The spacing is about 4.9e-4; the mean's standard error about 1e-6.
        assert!(
            (mean - f64::from(x)).abs() < 5e-6,
            "mean {mean} against {x}"
        );
        assert_eq!(bf16_stochastic(0.0, u32::MAX), 0.0);
        assert_eq!(bf16_stochastic(-x, 0), -down);
    }

    #[test]
    fn f16_rounding_matches_the_f16_grid_in_both_ranges() {
        // Normal range: spacing 2^-12 in [0.25, 0.5) (11 bits of precision).
        let x = 0.3f32;
        let q = 2f64.powi(-12);
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, 0.0f64, 0.0);
        let n = 100_000u32;
        for k in 0..n {
            let y = f64::from(f16_stochastic(x, splitmix(u64::from(k)) as u32));
            assert_eq!((y / q).fract(), 0.0, "{y} is off the f16 grid");
            (lo, hi, sum) = (lo.min(y), hi.max(y), sum + y);
        }
        assert!(hi - lo <= q * 1.0001);
        assert!((sum / f64::from(n) - f64::from(x)).abs() < q / 50.0);
        // Below the normal range the spacing is 2^-24, and small values survive on average.
        let tiny = 1e-7f32;
        let mut sum = 0.0;
        for k in 0..n {
            let y = f64::from(f16_stochastic(tiny, splitmix(u64::from(k)) as u32));
            assert_eq!((y * 2f64.powi(24)).fract(), 0.0);
            sum += y;
        }
        assert!((sum / f64::from(n) - 1e-7).abs() < 2e-9);
        // A value on the grid stays, whatever the bits (a frozen demon's weights).
        for h in [1u16, 0x3FF, 0x400, 0x3C00, 0x7BFF, 0x8001] {
            let x = f16_to_f32(h);
            for k in 0..1000u64 {
                assert_eq!(f16_stochastic(x, splitmix(k) as u32), x, "{h:#x}");
            }
        }
        for nan in [0x7FC0_0000u32, 0x7FFF_FFFF, 0xFFFF_FFFF, 0x7F80_0001] {
            for k in 0..1000u64 {
                let y = f16_stochastic(f32::from_bits(nan), splitmix(k) as u32);
                assert!(
                    y.is_nan() && !f16_storable(y),
                    "NaN {nan:#x} rounded to {y}"
                );
            }
        }
        assert_eq!(f16_stochastic(70_000.0, 0), f32::INFINITY);
        assert_eq!(f16_stochastic(-70_000.0, 0), f32::NEG_INFINITY);
    }

    /// The f16 value nearest `x` (ties away from zero), on the f16 grid in
    /// f64, below the normal range of |x| first kept to 2^-37 (ties to even),
    /// as adding 2^-14 in f32 keeps it.
    fn f16_nearest_by_grid(x: f32) -> f32 {
        let a = f64::from(x.abs());
        let fine = 2f64.powi(-37);
        let a = if a < 2f64.powi(-14) {
            (a / fine).round_ties_even() * fine
        } else {
            a
        };
        let e = a.log2().floor().max(-14.0);
        let q = 2f64.powi(e as i32 - 10);
        let y = ((a / q) + 0.5).floor() * q;
        (y as f32).copysign(x)
    }

    #[test]
    fn f16_nearest_rounds_to_the_nearest_grid_value_in_both_ranges() {
        // Values around every f16 spacing below the normal range and across
        // the normal range's binades, off the grid by fractions of a spacing.
        let mut rng = 0x1234_5678u64;
        for _ in 0..200_000 {
            rng = splitmix(rng);
            let e = (rng % 30) as i32 - 26;
            let x = f64::from_bits(rng >> 12 | 0x3FF0_0000_0000_0000) * 2f64.powi(e);
            let x = if rng & 1 == 1 { -x } else { x } as f32;
            let want = f16_nearest_by_grid(x);
            assert_eq!(f16_nearest(x), want, "{x:e}");
        }
        // Halfway below the normal range: 0.5 * 2^-24 rounds away from zero.
        assert_eq!(f16_nearest(0.5 * F16_TINY), F16_TINY);
        assert_eq!(f16_nearest(0.49 * F16_TINY), 0.0);
    }

    #[test]
    fn f16_bits_convert_exactly_both_ways() {
        // Every finite f16 pattern: to f32 and back is the identity, and the
        // f32 is the pattern's value (checked against the definition).
        for h in 0..=u16::MAX {
            let magnitude = h & 0x7FFF;
            if magnitude >= 0x7C00 {
                continue; // infinities and NaNs are never stored
            }
            let (e, m) = (i32::from(magnitude >> 10), f64::from(magnitude & 0x3FF));
            let value = if e == 0 {
                m * 2f64.powi(-24)
            } else {
                (1.0 + m / 1024.0) * 2f64.powi(e - 15)
            };
            let value = if h & 0x8000 != 0 { -value } else { value };
            let x = f16_to_f32(h);
            assert_eq!(f64::from(x), value, "{h:#x}");
            if magnitude != 0 {
                assert_eq!(f32_to_f16(x), h, "{h:#x}");
            }
        }
        assert_eq!(f32_to_f16(0.0), 0);
    }

    #[test]
    fn parse_names_the_store_or_refuses() {
        assert_eq!(WeightStore::parse("bf16").unwrap(), WeightStore::Bf16);
        let e = WeightStore::parse("f8").unwrap_err().to_string();
        assert!(e.contains("f8") && e.contains("bf16"), "{e}");
    }
}
