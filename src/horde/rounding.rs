//! Half-precision weight stores, emulated to measure their accuracy.
//!
//! A 16-bit store (bf16 or f16) would halve the bytes a step moves. Whether
//! it keeps the predictions is a question of numbers, not of speed, so this
//! module answers it without a second set of kernels: after every write of a
//! column, its f32 values are rounded to the values the 16-bit store would
//! hold, stochastically (up with probability equal to the fraction of the
//! 16-bit spacing below), so that updates smaller than the spacing are kept
//! on average. Every value held is then exactly a 16-bit value, and the
//! predictions are those a real 16-bit store with the same rounding would
//! make. `horde bench --store bf16|f16` measures them against the f32 horde.
//!
//! The random bits come from (the block's seed, a count of the block's
//! rounding passes, the column, the lane), so they do not depend on the
//! number of threads.

use crate::error::{Error, Result};

/// The values the weights are held as.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightStore {
    /// f32, exact (the default).
    #[default]
    F32,
    /// bfloat16 (8 bits of precision, f32's range), emulated.
    Bf16,
    /// IEEE half (11 bits of precision, at most 65,504), emulated.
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
}

/// A block's stochastic rounding to its store.
#[derive(Clone, Debug)]
pub(crate) struct Rounder {
    store: WeightStore,
    seed: u64,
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

/// `x` rounded to an f16 value the same way: 13 low bits dropped in the
/// normal range, a multiple of 2^-24 below it, infinite beyond 65,504.
pub(crate) fn f16_stochastic(x: f32, random: u32) -> f32 {
    const MIN_NORMAL: f32 = 6.103_515_6e-5; // 2^-14
    let a = x.abs();
    let y = if a >= MIN_NORMAL {
        f32::from_bits(a.to_bits().wrapping_add(random & 0x1FFF) & !0x1FFF)
    } else {
        let units = f64::from(a) * (1u64 << 24) as f64;
        let up = f64::from(random) / (1u64 << 32) as f64;
        ((units + up).floor() / (1u64 << 24) as f64) as f32
    };
    let y = if y > 65_504.0 { f32::INFINITY } else { y };
    y.copysign(x)
}

impl Rounder {
    /// The rounding to `store` of the block seeded `seed`; None for f32.
    pub fn new(store: WeightStore, seed: u64) -> Option<Rounder> {
        (store != WeightStore::F32).then_some(Rounder {
            store,
            seed: splitmix(seed),
            passes: 0,
        })
    }

    /// Rounds columns `cols` of `w` (feature-major, `len` lanes) to the store.
    pub fn round(&mut self, w: &mut [f32], len: usize, cols: &[u32]) {
        self.passes += 1;
        let pass = splitmix(self.seed ^ self.passes);
        for &j in cols {
            let base = splitmix(pass ^ u64::from(j));
            let col = &mut w[j as usize * len..][..len];
            for (i, x) in col.iter_mut().enumerate() {
                let r = splitmix(base.wrapping_add(i as u64)) as u32;
                *x = match self.store {
                    WeightStore::Bf16 => bf16_stochastic(*x, r),
                    WeightStore::F16 => f16_stochastic(*x, r),
                    WeightStore::F32 => *x,
                };
            }
        }
    }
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
        assert_eq!(f16_stochastic(70_000.0, 0), f32::INFINITY);
        assert_eq!(f16_stochastic(-70_000.0, 0), f32::NEG_INFINITY);
    }

    #[test]
    fn parse_names_the_store_or_refuses() {
        assert_eq!(WeightStore::parse("bf16").unwrap(), WeightStore::Bf16);
        let e = WeightStore::parse("f8").unwrap_err().to_string();
        assert!(e.contains("f8") && e.contains("bf16"), "{e}");
    }
}
