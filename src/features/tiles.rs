//! Tile coding of sensor readings, exactly as Sutton's `tiles3`, with a fixed hash.
//!
//! A [`TileCoder`] lays `N` offset tilings over groups of sensors and turns an
//! observation into the sorted indices of the tiles it falls in: one per
//! (group, tiling), plus an optional always-on bias feature. A [`TileGroup`]
//! codes one sensor or several jointly, each over a declared range `[lo, hi]`
//! cut into `tiles` tiles, optionally wrapping around (an angle).
//!
//! Quantisation follows `tiles3`: `f = (x - lo) / (hi - lo) * tiles` (clamped
//! to the range, or reduced modulo the period for a wrapping input),
//! `q = floor(f * N)`; in tiling `t` input `i` of a group has the offset
//! `b = t * (2i + 1)` and the coordinate `floor((q + b) / N)`, or
//! `floor((q + b mod N) / N) mod tiles` when it wraps (`tileswrap`).
//!
//! Two layouts map coordinates to indices. [`Layout::Dense`] gives every group
//! a contiguous block, and within it every tiling a contiguous sub-block of
//! `prod(count_i)` indices, `count_i = tiles` for a wrapping input and
//! `floor((tiles * N + (N - 1) * (2i + 1)) / N) + 1` otherwise; coordinates
//! are mixed-radix with the group's first input most significant, and the
//! bias is the last index. [`Layout::Hashed`] maps each (group, tiling,
//! coordinates) through a fixed 64-bit hash modulo `size`: with splitmix64's
//! finaliser `mix64`, `h = mix64(seed + GAMMA)`, then `h = mix64((h ^ w) + GAMMA)`
//! for each word `w` (group index, tiling, coordinates), wrapping arithmetic,
//! `GAMMA = 0x9E3779B97F4A7C15`, which never changes with the Rust version or
//! platform. Tiles that collide within one observation merge into one active
//! index (the features are binary), so the output is sorted and deduplicated;
//! the bias is index `size`.
//!
//! This module is not `tiles3`'s index hash table (no collision counting, no
//! state), does not normalise or check sensors (readings are finite, callers
//! check), and knows nothing of learning.

use serde::{Deserialize, Serialize};

use super::FeatureMap;
use crate::error::{Error, Result};

/// Sensors tile-coded jointly over a declared range each: one input or several.
///
/// `inputs`, `lo`, `hi` and `tiles` have one entry per input; `wrap` has one
/// per input or is empty (no input wraps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TileGroup {
    /// Sensor indices coded jointly, at least one and at most [`Self::MAX_INPUTS`].
    pub inputs: Vec<usize>,
    /// Lower end of each input's range.
    pub lo: Vec<f64>,
    /// Upper end of each input's range (greater than `lo`).
    pub hi: Vec<f64>,
    /// Number of tiles across each input's range, at least 1.
    pub tiles: Vec<usize>,
    /// Whether each input is periodic over `[lo, hi)`; empty means none is.
    #[serde(default)]
    pub wrap: Vec<bool>,
}

impl TileGroup {
    /// The most inputs one group may code jointly.
    pub const MAX_INPUTS: usize = 16;

    /// One sensor over `[lo, hi]` cut into `tiles` tiles.
    pub fn single(sensor: usize, lo: f64, hi: f64, tiles: usize) -> Self {
        Self::joint(&[(sensor, lo, hi, tiles)])
    }

    /// Several sensors coded jointly, each given as `(sensor, lo, hi, tiles)`.
    pub fn joint(inputs: &[(usize, f64, f64, usize)]) -> Self {
        TileGroup {
            inputs: inputs.iter().map(|i| i.0).collect(),
            lo: inputs.iter().map(|i| i.1).collect(),
            hi: inputs.iter().map(|i| i.2).collect(),
            tiles: inputs.iter().map(|i| i.3).collect(),
            wrap: Vec::new(),
        }
    }

    /// Makes the input at `position` (0-based, within this group) wrap around over `[lo, hi)`.
    ///
    /// A position past the last input makes [`TileCoderBuilder::build`] fail.
    pub fn wrapping(mut self, position: usize) -> Self {
        let k = self.inputs.len();
        if self.wrap.len() < k {
            self.wrap.resize(k, false);
        }
        match self.wrap.get_mut(position) {
            Some(w) => *w = true,
            None => self.wrap.push(true), // one entry too many: build refuses it
        }
        self
    }

    /// Number of inputs.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    /// Whether the group has no input (never true for a group that builds).
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// Whether the input at `position` wraps around.
    pub fn wraps(&self, position: usize) -> bool {
        self.wrap.get(position).copied().unwrap_or(false)
    }
}

/// How (group, tiling, coordinates) become feature indices.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// One contiguous block per group and per tiling; no collisions, output naturally sorted.
    #[default]
    Dense,
    /// Hash into `size` indices with a fixed hash keyed by `seed`; colliding tiles merge.
    Hashed {
        /// Number of hashed indices (the bias, if any, is index `size`), at least 1.
        size: usize,
        /// Key of the hash: different seeds give unrelated collision patterns.
        seed: u64,
    },
}

/// Builds a [`TileCoder`], validating the whole configuration at [`build`](Self::build).
#[derive(Clone, Debug, PartialEq)]
pub struct TileCoderBuilder {
    sensors: usize,
    tilings: usize,
    groups: Vec<TileGroup>,
    layout: Layout,
    bias: bool,
}

impl TileCoderBuilder {
    /// A coder for observations of `sensors` readings with `tilings` tilings; no groups, dense, no bias.
    pub fn new(sensors: usize, tilings: usize) -> Self {
        TileCoderBuilder {
            sensors,
            tilings,
            groups: Vec::new(),
            layout: Layout::Dense,
            bias: false,
        }
    }

    /// Adds a group after those already given.
    pub fn group(mut self, group: TileGroup) -> Self {
        self.groups.push(group);
        self
    }

    /// Adds groups in order after those already given.
    pub fn groups(mut self, groups: impl IntoIterator<Item = TileGroup>) -> Self {
        self.groups.extend(groups);
        self
    }

    /// Whether to add an always-on bias feature (the last index).
    pub fn bias(mut self, bias: bool) -> Self {
        self.bias = bias;
        self
    }

    /// Sets the layout (dense by default).
    pub fn layout(mut self, layout: Layout) -> Self {
        self.layout = layout;
        self
    }

    /// Shorthand for `layout(Layout::Hashed { size, seed })`.
    pub fn hashed(self, size: usize, seed: u64) -> Self {
        self.layout(Layout::Hashed { size, seed })
    }

    /// Checks the configuration and builds the coder; every refusal names the parameter.
    pub fn build(self) -> Result<TileCoder> {
        let TileCoderBuilder {
            sensors,
            tilings,
            groups,
            layout,
            bias,
        } = self;
        if tilings == 0 {
            return Err(Error::invalid("tilings", "must be at least 1"));
        }
        let n = tilings as u64;
        let too_many =
            |what: String| Error::invalid("tile coder", format!("{what} do not fit u32 indices"));

        let mut plans = Vec::with_capacity(groups.len());
        let mut inputs = Vec::new();
        let mut offset: u64 = 0;
        for (g, group) in groups.iter().enumerate() {
            let k = group.inputs.len();
            if k == 0 {
                return Err(Error::invalid(
                    format!("tile group {g}: inputs"),
                    "must name at least one sensor",
                ));
            }
            if k > TileGroup::MAX_INPUTS {
                return Err(Error::invalid(
                    format!("tile group {g}: inputs"),
                    format!("has {k}; at most {} are allowed", TileGroup::MAX_INPUTS),
                ));
            }
            for (name, len) in [
                ("lo", group.lo.len()),
                ("hi", group.hi.len()),
                ("tiles", group.tiles.len()),
            ] {
                if len != k {
                    return Err(Error::invalid(
                        format!("tile group {g}: {name}"),
                        format!("has {len} entries for {k} inputs"),
                    ));
                }
            }
            if !group.wrap.is_empty() && group.wrap.len() != k {
                return Err(Error::invalid(
                    format!("tile group {g}: wrap"),
                    format!(
                        "has {} entries for {k} inputs (one per input, or none; \
                         a wrapping position past the last input adds one too many)",
                        group.wrap.len()
                    ),
                ));
            }

            let first = inputs.len();
            let mut per_tiling: u64 = 1;
            for i in 0..k {
                let what = |name: &str| format!("tile group {g}, input {i}: {name}");
                let (sensor, lo, hi, tiles) =
                    (group.inputs[i], group.lo[i], group.hi[i], group.tiles[i]);
                let wrap = group.wraps(i);
                if sensor >= sensors {
                    return Err(Error::invalid(
                        what("sensor"),
                        format!("{sensor} is out of range: observations have {sensors} sensors"),
                    ));
                }
                let width = hi - lo;
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(Error::invalid(
                        what("range"),
                        format!("[{lo}, {hi}] must be finite with lo < hi"),
                    ));
                }
                if !width.is_finite() {
                    return Err(Error::invalid(
                        what("range"),
                        format!("[{lo}, {hi}] is too wide: hi - lo overflows"),
                    ));
                }
                if tiles == 0 {
                    return Err(Error::invalid(what("tiles"), "must be at least 1"));
                }
                // q = floor(f * N) must be exact in f64 and leave room for the offsets.
                let max_q = (tiles as u64)
                    .checked_mul(n)
                    .filter(|&m| m <= 1 << 52)
                    .ok_or_else(|| {
                        Error::invalid(
                            what("tiles"),
                            format!("{tiles} tiles x {tilings} tilings exceeds 2^52, too fine to quantise exactly"),
                        )
                    })?;
                let step = 2 * i as u64 + 1;
                let count = if wrap {
                    tiles as u64
                } else {
                    (max_q + (n - 1) * step) / n + 1
                };
                per_tiling = per_tiling.saturating_mul(count);
                inputs.push(InputPlan {
                    sensor,
                    lo,
                    hi,
                    width,
                    tiles: tiles as u64,
                    tiles_f: tiles as f64,
                    max_q,
                    step,
                    wrap,
                    count,
                    stride: 0,
                });
            }
            // Mixed radix, first input most significant.
            let mut stride: u64 = 1;
            for input in inputs[first..].iter_mut().rev() {
                input.stride = stride;
                stride = stride.saturating_mul(input.count);
            }
            plans.push(GroupPlan {
                inputs: first..inputs.len(),
                offset,
                per_tiling,
            });
            if layout == Layout::Dense {
                let block = per_tiling.checked_mul(n).filter(|&b| b <= u32::MAX as u64);
                offset = block
                    .and_then(|b| offset.checked_add(b))
                    .filter(|&o| o <= u32::MAX as u64)
                    .ok_or_else(|| too_many(format!("the dense blocks of tile groups 0..={g}")))?;
            }
        }

        let features = match layout {
            Layout::Dense => offset,
            Layout::Hashed { size, .. } => {
                if size == 0 {
                    return Err(Error::invalid("layout: hashed size", "must be at least 1"));
                }
                size as u64
            }
        };
        let len = features + bias as u64;
        if len > u32::MAX as u64 {
            return Err(too_many(format!("{len} features")));
        }
        if len == 0 {
            return Err(Error::invalid(
                "tile coder",
                "has no features: add a tile group or the bias feature",
            ));
        }
        let max_active = (groups.len() as u64)
            .checked_mul(n)
            .and_then(|a| a.checked_add(bias as u64))
            .filter(|&a| a <= u32::MAX as u64)
            .ok_or_else(|| {
                too_many(format!(
                    "{} groups x {tilings} tilings active features",
                    groups.len()
                ))
            })?;

        Ok(TileCoder {
            sensors,
            tilings,
            groups,
            layout,
            bias: bias.then_some(features as u32),
            len: len as usize,
            max_active: max_active as usize,
            plans,
            inputs,
        })
    }
}

/// A tile coder: a [`FeatureMap`] of `tilings` offset tilings over groups of sensors.
///
/// Build it with [`TileCoderBuilder`]. Calls to [`FeatureMap::active`] do not
/// allocate once the output's capacity reaches [`FeatureMap::max_active`].
#[derive(Clone, Debug, PartialEq)]
pub struct TileCoder {
    sensors: usize,
    tilings: usize,
    groups: Vec<TileGroup>,
    layout: Layout,
    bias: Option<u32>,
    len: usize,
    max_active: usize,
    plans: Vec<GroupPlan>,
    inputs: Vec<InputPlan>,
}

/// A group's precomputed place: its inputs in `TileCoder::inputs` and its dense block.
#[derive(Clone, Debug, PartialEq)]
struct GroupPlan {
    inputs: std::ops::Range<usize>,
    /// First index of the group's dense block.
    offset: u64,
    /// Indices per tiling in the dense layout (product of the inputs' counts).
    per_tiling: u64,
}

/// One input of a group, validated, with what quantisation and indexing need.
#[derive(Clone, Debug, PartialEq)]
struct InputPlan {
    sensor: usize,
    lo: f64,
    hi: f64,
    width: f64,
    tiles: u64,
    tiles_f: f64,
    /// tiles * N, the largest q.
    max_q: u64,
    /// 2i + 1: the offset of tiling t is t * step.
    step: u64,
    wrap: bool,
    /// Coordinates this input can take in a tiling (its dense radix).
    count: u64,
    /// Dense weight of this input's coordinate (product of later inputs' counts).
    stride: u64,
}

impl InputPlan {
    /// q = floor(f * N), f the reading in tile units after clamping or wrapping.
    #[inline]
    fn quantise(&self, x: f64, n: u64) -> u64 {
        let f = if self.wrap {
            (x - self.lo).rem_euclid(self.width) / self.width * self.tiles_f
        } else {
            (x.clamp(self.lo, self.hi) - self.lo) / self.width * self.tiles_f
        };
        // The cast saturates (and maps NaN to 0); min guards the block against rounding.
        ((f * n as f64).floor() as u64).min(self.max_q)
    }

    /// The coordinate of quantised reading `q` in tiling `t` of `n` (tiles3 / tileswrap).
    #[inline]
    fn coord(&self, q: u64, t: u64, n: u64) -> u64 {
        let b = t * self.step;
        if self.wrap {
            (q + b % n) / n % self.tiles
        } else {
            (q + b) / n
        }
    }
}

impl TileCoder {
    /// Number of tilings N.
    pub fn tilings(&self) -> usize {
        self.tilings
    }

    /// The groups, in layout order.
    pub fn groups(&self) -> &[TileGroup] {
        &self.groups
    }

    /// The layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Index of the always-on bias feature, if there is one (`len() - 1`).
    pub fn bias(&self) -> Option<u32> {
        self.bias
    }
}

impl FeatureMap for TileCoder {
    fn len(&self) -> usize {
        self.len
    }

    fn max_active(&self) -> usize {
        self.max_active
    }

    fn sensors(&self) -> usize {
        self.sensors
    }

    /// Dense layout: within each group, the tilings of one tile position side by
    /// side (position-major, tiling-minor), so the N features an observation
    /// activates in a group, one per tiling at nearly the same position, lie
    /// within about 2N columns. The hashed layout has no such order.
    fn column_order(&self) -> Option<Vec<u32>> {
        if self.layout != Layout::Dense {
            return None;
        }
        let n = self.tilings as u64;
        let mut order: Vec<u32> = (0..self.len as u32).collect();
        for plan in &self.plans {
            for t in 0..n {
                for cell in 0..plan.per_tiling {
                    let index = plan.offset + t * plan.per_tiling + cell;
                    order[index as usize] = (plan.offset + cell * n + t) as u32;
                }
            }
        }
        Some(order)
    }

    /// In the hashed layout tiles that collide merge, so fewer than `max_active` indices may come out.
    fn active(&self, observation: &[f64], out: &mut Vec<u32>) {
        debug_assert_eq!(observation.len(), self.sensors, "observation length");
        out.clear();
        out.reserve(self.max_active);
        let n = self.tilings as u64;
        for (g, plan) in self.plans.iter().enumerate() {
            let inputs = &self.inputs[plan.inputs.clone()];
            let mut qs = [0u64; TileGroup::MAX_INPUTS];
            for (q, input) in qs.iter_mut().zip(inputs) {
                *q = input.quantise(observation[input.sensor], n);
            }
            let qs = &qs[..inputs.len()];
            match self.layout {
                Layout::Dense => {
                    for t in 0..n {
                        let mut index = plan.offset + t * plan.per_tiling;
                        for (input, &q) in inputs.iter().zip(qs) {
                            index += input.coord(q, t, n) * input.stride;
                        }
                        out.push(index as u32);
                    }
                }
                Layout::Hashed { size, seed } => {
                    for t in 0..n {
                        let mut h = hash_start(seed);
                        h = hash_word(h, g as u64);
                        h = hash_word(h, t);
                        for (input, &q) in inputs.iter().zip(qs) {
                            h = hash_word(h, input.coord(q, t, n));
                        }
                        out.push((h % size as u64) as u32);
                    }
                }
            }
        }
        match self.layout {
            Layout::Dense => {
                debug_assert!(out.windows(2).all(|w| w[0] < w[1]), "dense output unsorted")
            }
            Layout::Hashed { .. } => {
                out.sort_unstable();
                out.dedup();
            }
        }
        if let Some(bias) = self.bias {
            out.push(bias);
        }
    }
}

/// Odd constant of splitmix64 (2^64 / golden ratio).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// splitmix64's finaliser: a fixed bijective mix of 64 bits.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline]
fn hash_start(seed: u64) -> u64 {
    mix64(seed.wrapping_add(GAMMA))
}

#[inline]
fn hash_word(h: u64, word: u64) -> u64 {
    mix64((h ^ word).wrapping_add(GAMMA))
}
