//! The feature stream a horde learns from: checks each observation, then codes it.

use crate::error::{Error, Result};
use crate::features::FeatureMap;

/// The current and next feature vectors of a stream of observations.
pub(crate) struct FeatureStream {
    pub map: Box<dyn FeatureMap>,
    /// x_t.
    pub x: Vec<u32>,
    /// x_{t+1}, valid between [`next`](Self::next) and [`advance`](Self::advance).
    pub x_next: Vec<u32>,
    /// The observation S_t behind x_t.
    pub observation: Vec<f64>,
    pub started: bool,
    /// The weights' column of each feature (`FeatureMap::column_order`); None: its index.
    pub order: Option<Vec<u32>>,
    /// x_t and x_{t+1} as sorted weight columns: what the groups read and write.
    pub cols: Vec<u32>,
    pub cols_next: Vec<u32>,
    /// How `cols_next` differs from `cols`.
    changes: Changes,
}

impl FeatureStream {
    pub fn new(map: Box<dyn FeatureMap>) -> Self {
        let cap = map.max_active();
        let order = map.column_order();
        FeatureStream {
            map,
            x: Vec::with_capacity(cap),
            x_next: Vec::with_capacity(cap),
            observation: Vec::new(),
            started: false,
            order,
            cols: Vec::with_capacity(cap),
            cols_next: Vec::with_capacity(cap),
            changes: Changes::default(),
        }
    }

    /// Why the feature map's column order is not a permutation of its features, if it is not.
    pub fn order_problem(&self) -> Option<String> {
        let order = self.order.as_ref()?;
        let n = self.map.len();
        if order.len() != n {
            return Some(format!("{} columns for {n} features", order.len()));
        }
        let mut seen = vec![false; n];
        for &c in order {
            match seen.get_mut(c as usize) {
                Some(s) if !*s => *s = true,
                _ => return Some(format!("column {c} is out of range or given twice")),
            }
        }
        None
    }

    /// Writes the sorted columns of the features `x`.
    fn columns(order: Option<&[u32]>, x: &[u32], out: &mut Vec<u32>) {
        out.clear();
        match order {
            None => out.extend_from_slice(x),
            Some(order) => {
                out.extend(x.iter().map(|&j| order[j as usize]));
                out.sort_unstable();
            }
        }
    }

    /// Recomputes the columns of x_t (after x_t was restored from a checkpoint).
    pub fn recode_columns(&mut self) {
        Self::columns(self.order.as_deref(), &self.x, &mut self.cols);
    }

    /// A weight vector in column order, by feature index.
    pub fn by_feature(&self, w: Vec<f64>) -> Vec<f64> {
        match &self.order {
            None => w,
            Some(order) => order.iter().map(|&c| w[c as usize]).collect(),
        }
    }

    /// Checks the observation has one reading per sensor.
    pub fn check_length(&self, observation: &[f64]) -> Result<()> {
        let expected = self.map.sensors();
        if observation.len() == expected {
            Ok(())
        } else {
            Err(Error::ObservationLength {
                got: observation.len(),
                expected,
            })
        }
    }

    /// Checks `observation` (length, finiteness), codes it into `x_next` and
    /// checks what the feature map wrote (sorted, no repeats, in range).
    pub fn next(&mut self, observation: &[f64]) -> Result<()> {
        self.check_length(observation)?;
        if let Some((sensor, value)) = first_nonfinite(observation) {
            return Err(Error::NonFiniteSensor { sensor, value });
        }
        self.map.active(observation, &mut self.x_next);
        let n = self.map.len();
        let sorted = self.x_next.windows(2).all(|w| w[0] < w[1]);
        if !sorted || self.x_next.last().is_some_and(|&j| j as usize >= n) {
            return Err(Error::invalid(
                "feature map",
                format!(
                    "wrote active indices that are not sorted, distinct and below its length {n}"
                ),
            ));
        }
        Self::columns(self.order.as_deref(), &self.x_next, &mut self.cols_next);
        Ok(())
    }

    /// Finds the columns that leave and enter between x_t and x_{t+1}
    /// (after [`next`](Self::next)): [`change`](Self::change) holds them.
    pub fn find_changes(&mut self) {
        self.changes.find(&self.cols, &self.cols_next);
    }

    /// The change [`find_changes`](Self::find_changes) found.
    pub fn change(&self) -> Change<'_> {
        self.changes.of(&self.cols)
    }

    /// Makes x_{t+1} (and its observation) the current features.
    pub fn advance(&mut self, observation: &[f64]) {
        std::mem::swap(&mut self.x, &mut self.x_next);
        std::mem::swap(&mut self.cols, &mut self.cols_next);
        self.observation.clear();
        self.observation.extend_from_slice(observation);
        self.started = true;
    }

    /// Refuses a step before the first `start`.
    pub fn check_started(&self) -> Result<()> {
        if self.started {
            Ok(())
        } else {
            Err(Error::Order(
                "step called before start: begin the stream with start(observation)",
            ))
        }
    }
}

/// How a sorted list of columns y differs from the list x before it: the
/// columns that leave (x minus y) and enter (y minus x), sorted, with their
/// places in x and y and where each of y's columns was in x.
#[derive(Clone, Debug, Default)]
pub(crate) struct Changes {
    left: Vec<u32>,
    entered: Vec<u32>,
    left_at: Vec<u32>,
    entered_at: Vec<u32>,
    from: Vec<u32>,
    /// False for every column between calls (a check's marks).
    marked: Vec<bool>,
}

/// A column of y that was not in x, in [`Change::from`].
pub(crate) const ENTERED: u32 = u32::MAX;

impl Changes {
    /// Finds how `y` differs from `x` (both sorted, without repeats).
    pub fn find(&mut self, x: &[u32], y: &[u32]) {
        self.left.clear();
        self.entered.clear();
        self.left_at.clear();
        self.entered_at.clear();
        self.from.clear();
        if x.len() == y.len() && self.find_by_place(x, y) {
            return;
        }
        let (mut a, mut b) = (0, 0);
        while a < x.len() && b < y.len() {
            match x[a].cmp(&y[b]) {
                std::cmp::Ordering::Less => {
                    self.left.push(x[a]);
                    self.left_at.push(a as u32);
                    a += 1;
                }
                std::cmp::Ordering::Greater => {
                    self.entered.push(y[b]);
                    self.entered_at.push(b as u32);
                    self.from.push(ENTERED);
                    b += 1;
                }
                std::cmp::Ordering::Equal => {
                    self.from.push(a as u32);
                    a += 1;
                    b += 1;
                }
            }
        }
        self.left.extend_from_slice(&x[a..]);
        self.left_at.extend(a as u32..x.len() as u32);
        self.entered.extend_from_slice(&y[b..]);
        self.entered_at.extend(b as u32..y.len() as u32);
        self.from.resize(y.len(), ENTERED);
    }

    /// The change of two lists as long as each other where every column of
    /// y that enters takes the place of one of x that leaves (as when each of
    /// a tile coder's tilings gives one feature in a range of its own): found
    /// by comparing them place by place, without the branches of a merge.
    /// That is the change unless a column leaving at one place enters at
    /// another; then nothing is written and this returns false.
    fn find_by_place(&mut self, x: &[u32], y: &[u32]) -> bool {
        let places = &mut self.left_at;
        places.resize(x.len(), 0);
        let mut n = 0;
        for (i, (&a, &b)) in x.iter().zip(y).enumerate() {
            places[n] = i as u32;
            n += usize::from(a != b);
        }
        places.truncate(n);
        let top = x.last().max(y.last()).map_or(0, |&j| j as usize + 1);
        if self.marked.len() < top {
            self.marked.resize(top, false);
        }
        for &i in places.iter() {
            self.marked[y[i as usize] as usize] = true;
        }
        let moved = places.iter().any(|&i| self.marked[x[i as usize] as usize]);
        for &i in places.iter() {
            self.marked[y[i as usize] as usize] = false;
        }
        if moved {
            places.clear();
            return false;
        }
        self.left.extend(places.iter().map(|&i| x[i as usize]));
        self.entered.extend(places.iter().map(|&i| y[i as usize]));
        self.entered_at.extend_from_slice(places);
        let same = x.iter().zip(y).enumerate();
        self.from
            .extend(same.map(|(i, (&a, &b))| if a == b { i as u32 } else { ENTERED }));
        true
    }

    /// The change found, from the list `x` it was found from.
    pub fn of<'a>(&'a self, x: &'a [u32]) -> Change<'a> {
        Change {
            x,
            left: &self.left,
            entered: &self.entered,
            left_at: &self.left_at,
            entered_at: &self.entered_at,
            from: &self.from,
        }
    }
}

/// The columns that leave and enter x at a step, sorted: `left` = x_t minus
/// x_{t+1} and `entered` = x_{t+1} minus x_t, for x_t = `x`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Change<'a> {
    pub x: &'a [u32],
    pub left: &'a [u32],
    pub entered: &'a [u32],
    /// The places of `left` in x_t and of `entered` in x_{t+1}.
    pub left_at: &'a [u32],
    pub entered_at: &'a [u32],
    /// Each column of x_{t+1}'s place in x_t ([`ENTERED`] if it entered).
    pub from: &'a [u32],
}

/// The first reading of `observation` that is NaN or infinite, with its sensor.
pub(crate) fn first_nonfinite(observation: &[f64]) -> Option<(usize, f64)> {
    observation
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .map(|(k, &v)| (k, v))
}

/// What a horde does with an observation holding a NaN or infinite reading.
///
/// Either way such a reading is never learned from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorPolicy {
    /// Refuse the step (or the start) with [`Error::NonFiniteSensor`]; the
    /// horde is left exactly as it was. The default.
    #[default]
    Reject,
    /// Skip it: the step returns `Ok` without learning anything, neither the
    /// transition into the bad observation nor the one out of it. The next
    /// finite observation begins a new episode, as
    /// [`Horde::start`](super::Horde::start) would (traces cleared, nothing
    /// learned on arrival); until then predictions stay those of the last
    /// finite observation. Skipped observations are counted
    /// ([`Horde::skipped_observations`](super::Horde::skipped_observations)).
    Skip,
}

/// Checks a gamma or lambda a user function returned; `owner` names it in the error.
pub(crate) fn check_signal(what: &str, owner: impl FnOnce() -> String, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(Error::invalid(
            format!("{}: {what}", owner()),
            format!(
                "the state-dependent function returned {value}, outside [0, 1]; the step was refused"
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    use std::collections::BTreeSet;

    /// The change as sets: x minus y and y minus x with their places, and
    /// each of y's columns' place in x.
    fn expected(x: &[u32], y: &[u32]) -> [Vec<u32>; 5] {
        let (xs, ys): (BTreeSet<u32>, BTreeSet<u32>) =
            (x.iter().copied().collect(), y.iter().copied().collect());
        let place =
            |v: &[u32], j: u32| v.iter().position(|&c| c == j).map_or(ENTERED, |p| p as u32);
        let left: Vec<u32> = xs.difference(&ys).copied().collect();
        let entered: Vec<u32> = ys.difference(&xs).copied().collect();
        let left_at = left.iter().map(|&j| place(x, j)).collect();
        let entered_at = entered.iter().map(|&j| place(y, j)).collect();
        let from = y.iter().map(|&j| place(x, j)).collect();
        [left, entered, left_at, entered_at, from]
    }

    fn found(c: &Changes, x: &[u32]) -> [Vec<u32>; 5] {
        let c = c.of(x);
        [c.left, c.entered, c.left_at, c.entered_at, c.from].map(<[u32]>::to_vec)
    }

    /// Lists as a tile coder gives them (one column in each tiling's range,
    /// each moving at random), lists of the same length whose columns move
    /// between places, and lists of other lengths.
    #[test]
    fn the_change_is_the_sets_difference_by_place_or_by_merge() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut changes = Changes::default();
        let mut by_place = 0;
        let tilings = |rng: &mut Xoshiro256PlusPlus| -> Vec<u32> {
            (0..12).map(|k| k * 10 + rng.random_range(0..10)).collect()
        };
        let mut x = tilings(&mut rng);
        for case in 0..3000 {
            let y: Vec<u32> = match case % 3 {
                0 => x
                    .iter()
                    .enumerate()
                    .map(|(k, &j)| {
                        if rng.random_range(0..4) == 0 {
                            k as u32 * 10 + rng.random_range(0..10)
                        } else {
                            j
                        }
                    })
                    .collect(),
                1 => {
                    // As long as x, some columns shifted to the neighbour's place.
                    let mut y: BTreeSet<u32> = x.iter().copied().collect();
                    while y.len() > x.len() - 2 {
                        let j = x[rng.random_range(0..x.len())];
                        y.remove(&j);
                    }
                    while y.len() < x.len() {
                        y.insert(rng.random_range(0..130));
                    }
                    y.into_iter().collect()
                }
                _ => {
                    let n = rng.random_range(0..20);
                    let y: BTreeSet<u32> = (0..n).map(|_| rng.random_range(0..130)).collect();
                    y.into_iter().collect()
                }
            };
            changes.find(&x, &y);
            assert_eq!(found(&changes, &x), expected(&x, &y), "x {x:?}, y {y:?}");
            by_place +=
                usize::from(x.len() == y.len() && x.iter().zip(&y).all(|(a, b)| a / 10 == b / 10));
            assert!(changes.marked.iter().all(|&m| !m));
            x = if case % 3 == 2 { tilings(&mut rng) } else { y };
        }
        assert!(by_place > 900, "{by_place} lists changed in place");
    }
}
