//! Feature construction: observations in, sorted active indices of a sparse binary vector out.
//!
//! Every demon of a horde sees the same feature vector phi(observation). A
//! [`FeatureMap`] writes the indices of phi's active (value 1) entries, sorted
//! and without repeats, into a buffer the caller owns, so that a step never
//! allocates. This module is not about learning: it knows nothing of demons.

mod tiles;

pub use tiles::{Layout, TileCoder, TileCoderBuilder, TileGroup};

/// A map from an observation (sensor readings) to a sparse binary feature vector.
pub trait FeatureMap: Send + Sync {
    /// Length n of the feature vector.
    fn len(&self) -> usize;

    /// Whether the feature vector is empty (never true for a usable map).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The most indices [`active`](Self::active) can write for one observation.
    fn max_active(&self) -> usize;

    /// Number of sensor readings an observation must have.
    fn sensors(&self) -> usize;

    /// Clears `out` and writes the active indices for `observation`, sorted ascending, no repeats.
    ///
    /// `observation` has [`sensors`](Self::sensors) finite readings; callers check that.
    fn active(&self, observation: &[f64], out: &mut Vec<u32>);

    /// Where a horde keeps each feature's weights: `order[j]` is feature j's
    /// column, a permutation of `0..len()`. Features often active together
    /// should get nearby columns, so that a step reads long runs of memory
    /// rather than scattered ones. `None` (the default) keeps index order.
    /// Only the storage changes: weights are always reported by feature index.
    fn column_order(&self) -> Option<Vec<u32>> {
        None
    }

    /// Checks the map can code observations (for example that the sensors
    /// it reads exist); hordes and agents call it before using the map.
    /// The default accepts every map.
    fn validate(&self) -> crate::Result<()> {
        Ok(())
    }
}

/// One-hot coding of a discrete state carried in one sensor (tabular learning).
///
/// The reading is rounded to the nearest integer and clamped into `0..states`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OneHot {
    /// Which sensor carries the state index.
    pub sensor: usize,
    /// Number of states.
    pub states: usize,
    /// Number of sensors an observation has.
    pub sensors: usize,
}

impl FeatureMap for OneHot {
    fn len(&self) -> usize {
        self.states
    }
    fn max_active(&self) -> usize {
        1
    }
    fn sensors(&self) -> usize {
        self.sensors
    }
    /// At least one state, and a sensor index below the number of sensors.
    fn validate(&self) -> crate::Result<()> {
        if self.states == 0 {
            return Err(crate::Error::invalid(
                "one-hot features: states",
                "must be at least 1",
            ));
        }
        if self.states > u32::MAX as usize {
            return Err(crate::Error::invalid(
                "one-hot features: states",
                format!("{} do not fit u32 indices", self.states),
            ));
        }
        if self.sensor >= self.sensors {
            return Err(crate::Error::invalid(
                "one-hot features: sensor",
                format!(
                    "{} does not exist (observations have {} sensors)",
                    self.sensor, self.sensors
                ),
            ));
        }
        Ok(())
    }

    fn active(&self, observation: &[f64], out: &mut Vec<u32>) {
        out.clear();
        let s = observation[self.sensor]
            .round()
            .clamp(0.0, (self.states - 1) as f64);
        out.push(s as u32);
    }
}
