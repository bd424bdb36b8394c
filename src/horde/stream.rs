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
    pub changes: Changes,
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
