//! Ideal returns computed backwards from a log, and the error of recorded
//! predictions against them, per demon and per timescale.
//!
//! The horde at row t (after observation t) predicts
//! G_t = sum_k gamma^k r_{t+k+1}, where r_{t+1} = c(S_{t+1}) + (1 - gamma) z(S_{t+1})
//! is the cumulant plus the weighted terminal value on the next row, exactly
//! the reward term of the horde's TD error. Only demons with a constant
//! gamma below 1 and the on-policy target have such a return in a log;
//! the others are listed as skipped.
//!
//! A return is cut where the log ends and where the reward is missing (a
//! reading it depends on is NaN); a row is scored only if at most
//! [`MAX_MISSING_WEIGHT`] of its return's weight lies past the cut, that is
//! if gamma^n <= 0.01 for the n rewards it has. Scoring holds one f64 per
//! row per evaluated demon (its rewards, then its returns, in place) and
//! streams the predictions file.
//!
//! The error of a timescale over a span of rows is the normalised RMSE
//! sqrt(mean((V_t - G_t)^2 / sd_i^2)), pooled over the rows and the
//! timescale's demons i, where sd_i is the standard deviation of demon i's
//! scored returns over the whole log: 1 is what predicting each demon's mean
//! return would score. A demon whose return never varies is left out of it.

use std::ops::Range;

use serde::Serialize;

use super::{DemonSelection, PredictionReader, SensorLog, data_error};
use crate::error::{Error, Result};
use crate::horde::DemonSpec;
use crate::question::{Cumulant, Question};

/// The largest fraction of a return's weight that may lie past the end of
/// the log or a missing reading for its row to be scored.
pub const MAX_MISSING_WEIGHT: f64 = 0.01;
/// Spans of equal rows the log is cut into for the error over time.
pub const BINS: usize = 50;
/// Rows in the predictions-against-returns window unless one is given.
pub const DEFAULT_WINDOW: u64 = 500;
/// The most demons whose predictions are traced for the figure.
pub const MAX_TRACES: usize = 6;

/// Overwrites per-row rewards with the ideal returns, computed backwards.
///
/// On entry `values[t]` is r_t, the reward on row t (NaN where it is
/// missing); on exit it is G_t = sum_{k >= 0} gamma^k r_{t+k+1}, summed up
/// to the end of `values` or the first missing reward after t, or NaN where
/// more than `max_missing` of the return's weight (gamma^n, for the n rewards
/// summed) lies past that cut. G_t never includes r_t itself.
pub fn ideal_returns(values: &mut [f64], gamma: f64, max_missing: f64) {
    let (mut g, mut missing, mut next) = (0.0, 1.0, f64::NAN);
    for v in values.iter_mut().rev() {
        let reward = *v;
        if next.is_finite() {
            g = next + gamma * g;
            missing *= gamma;
        } else {
            g = 0.0;
            missing = 1.0;
        }
        *v = if missing <= max_missing { g } else { f64::NAN };
        next = reward;
    }
}

/// What [`evaluate`] scores and traces.
#[derive(Clone, Debug)]
pub struct EvaluationOptions {
    /// Demons whose predictions and returns to trace (at most
    /// [`MAX_TRACES`]); by default the first demon of each of up to four
    /// timescales spread from the shortest to the longest.
    pub show: Option<DemonSelection>,
    /// The rows to trace; by default the [`DEFAULT_WINDOW`] rows ending at
    /// the last row where every traced demon's return is scored.
    pub window: Option<Range<u64>>,
    /// See [`MAX_MISSING_WEIGHT`].
    pub max_missing: f64,
}

impl Default for EvaluationOptions {
    fn default() -> Self {
        EvaluationOptions {
            show: None,
            window: None,
            max_missing: MAX_MISSING_WEIGHT,
        }
    }
}

/// The scores of one evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct Evaluation {
    /// Rows of the log.
    pub rows: u64,
    /// Rows of the predictions file.
    pub predicted_rows: u64,
    /// See [`MAX_MISSING_WEIGHT`].
    pub max_missing_weight: f64,
    /// Spans of equal rows in [`TimescaleError::over_time`].
    pub bins: usize,
    /// Per constant gamma, ascending.
    pub timescales: Vec<TimescaleError>,
    /// Per evaluated demon, in the predictions file's order.
    pub demons: Vec<DemonError>,
    /// Demons of the predictions file that have no return in a log.
    pub skipped: Vec<SkippedDemon>,
    /// Traced predictions and returns (not serialised).
    #[serde(skip)]
    pub traces: Vec<Trace>,
}

/// The normalised error of one timescale's demons.
#[derive(Clone, Debug, Serialize)]
pub struct TimescaleError {
    /// The constant gamma.
    pub gamma: f64,
    /// 1 / (1 - gamma), in rows.
    pub horizon: f64,
    /// Demons pooled (those whose return varies).
    pub demons: usize,
    /// Demons left out because their return never varies.
    pub constant_returns: usize,
    /// Normalised RMSE over the first tenth of the log's rows.
    pub first_tenth: Option<f64>,
    /// Over the last tenth.
    pub last_tenth: Option<f64>,
    /// Over the whole log.
    pub whole: Option<f64>,
    /// Per span of rows ([`Evaluation::bin_rows`]); `None` where no row was scored.
    pub over_time: Vec<Option<f64>>,
}

/// One demon's error over the whole log.
#[derive(Clone, Debug, Serialize)]
pub struct DemonError {
    /// Its id.
    pub id: usize,
    /// Its name.
    pub name: String,
    /// Its gamma.
    pub gamma: f64,
    /// The mean of its scored returns.
    pub return_mean: f64,
    /// Their standard deviation.
    pub return_sd: f64,
    /// Rows scored: predicted, with a return.
    pub scored: u64,
    /// RMSE of prediction against return.
    pub rmse: Option<f64>,
    /// RMSE / return_sd; `None` when the return never varies.
    pub nrmse: Option<f64>,
}

/// A demon [`evaluate`] cannot score, and why.
#[derive(Clone, Debug, Serialize)]
pub struct SkippedDemon {
    /// Its id.
    pub id: usize,
    /// Its name.
    pub name: String,
    /// Why it has no return in a log.
    pub why: String,
}

/// One demon's predictions and ideal returns over the traced rows.
#[derive(Clone, Debug)]
pub struct Trace {
    /// Its id.
    pub id: usize,
    /// Its name.
    pub name: String,
    /// Its gamma.
    pub gamma: f64,
    /// The rows it was predicted on, within the window.
    pub rows: Vec<u64>,
    /// Its prediction on each.
    pub predictions: Vec<f64>,
    /// The traced rows.
    pub window: Range<u64>,
    /// The ideal return on each row of the window; NaN where it is not scored.
    pub returns: Vec<f64>,
}

impl Evaluation {
    /// The rows of span `bin` of [`TimescaleError::over_time`].
    pub fn bin_rows(&self, bin: usize) -> Range<u64> {
        let edge = |b: usize| (b as u128 * self.rows as u128).div_ceil(self.bins as u128) as u64;
        edge(bin)..edge(bin + 1)
    }

    /// The timescales as a text table, and what was evaluated.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<8} {:>8} {:>7} {:>12} {:>12} {:>12}\n",
            "gamma", "horizon", "demons", "first tenth", "last tenth", "whole log"
        );
        let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        for t in &self.timescales {
            s += &format!(
                "{:<8} {:>8.1} {:>7} {:>12} {:>12} {:>12}\n",
                t.gamma,
                t.horizon,
                t.demons,
                cell(t.first_tenth),
                cell(t.last_tenth),
                cell(t.whole)
            );
        }
        let constant: usize = self.timescales.iter().map(|t| t.constant_returns).sum();
        s += &format!(
            "normalised RMSE (RMSE / sd of the ideal return; 1 = predicting the mean return) of {} demons \
             over {} log rows, {} predicted; {} with a constant return left out; {} skipped\n",
            self.demons.len(),
            self.rows,
            self.predicted_rows,
            constant,
            self.skipped.len()
        );
        s
    }
}

/// The reward a demon's TD error adds on observation `o`: the cumulant plus
/// (1 - gamma) times the terminal value; NaN when a reading it needs is not finite.
fn reward(q: &Question, gamma: f64, o: &[f64]) -> f64 {
    let finite = |c: &Cumulant| match c {
        Cumulant::Sensor(k) | Cumulant::Above { sensor: k, .. } => o[*k].is_finite(),
        Cumulant::Constant(_) => true,
        Cumulant::Custom(_) => o.iter().all(|v| v.is_finite()),
    };
    if !finite(&q.cumulant) || (gamma < 1.0 && !finite(&q.terminal)) {
        return f64::NAN;
    }
    let z = if gamma < 1.0 {
        (1.0 - gamma) * q.terminal.eval(o)
    } else {
        0.0
    };
    q.cumulant.eval(o) + z
}

/// A demon of the predictions file that is scored.
struct Scored {
    /// Its column among the predictions.
    column: usize,
    id: usize,
    gamma: f64,
    /// Its rewards, then its returns.
    returns: Vec<f64>,
    mean: f64,
    sd: f64,
    /// Per bin: summed squared error and rows scored.
    squares: Vec<f64>,
    counts: Vec<u64>,
}

impl Scored {
    /// Whether its return varies enough to normalise by.
    fn varies(&self) -> bool {
        self.sd > 1e-12 * (1.0 + self.mean.abs())
    }
}

/// Scores the predictions in `predictions` against the ideal returns of
/// `log`; `specs` are the demons of the horde that made them, by id (the
/// predictions file names each demon, and a name that differs is an error).
pub fn evaluate(
    specs: &[DemonSpec],
    log: &mut SensorLog,
    predictions: &mut PredictionReader,
    options: &EvaluationOptions,
) -> Result<Evaluation> {
    let sensors = log.sensors().len();
    let mut scored = Vec::new();
    let mut skipped = Vec::new();
    for (column, (id, name)) in predictions.demons().iter().enumerate() {
        let refuse = |why: String| data_error(predictions.path(), 1, why);
        let Some(spec) = specs.get(*id) else {
            return Err(refuse(format!(
                "column {}: demon {id} is not among the {} demons",
                column + 2,
                specs.len()
            )));
        };
        if spec.name != *name {
            return Err(refuse(format!(
                "column {}: demon {id} is '{name}' there but '{}' here (predictions of another preset or --demons count?)",
                column + 2,
                spec.name
            )));
        }
        spec.validate(*id, sensors)?;
        let gamma = spec.question.continuation.constant();
        let why = match gamma {
            _ if !spec.question.policy.is_on_policy() => {
                Some("off-policy: the log's returns follow the behaviour")
            }
            None => Some("its gamma depends on the state"),
            Some(g) if g >= 1.0 => Some("gamma 1: the return has no finite horizon"),
            Some(_) => None,
        };
        match (why, gamma) {
            (None, Some(gamma)) => scored.push(Scored {
                column,
                id: *id,
                gamma,
                returns: Vec::new(),
                mean: 0.0,
                sd: 0.0,
                squares: vec![0.0; BINS],
                counts: vec![0; BINS],
            }),
            (why, _) => skipped.push(SkippedDemon {
                id: *id,
                name: name.clone(),
                why: why.unwrap_or_default().to_string(),
            }),
        }
    }

    let mut observation = Vec::with_capacity(sensors);
    while log.read(&mut observation)? {
        for s in &mut scored {
            let q = &specs[s.id].question;
            s.returns.push(reward(q, s.gamma, &observation));
        }
    }
    let rows = log.rows();
    if rows == 0 {
        return Err(data_error(log.path(), 2, "the log has no rows"));
    }
    for s in &mut scored {
        ideal_returns(&mut s.returns, s.gamma, options.max_missing);
        let finite = || s.returns.iter().copied().filter(|g| g.is_finite());
        let n = finite().count().max(1) as f64;
        s.mean = finite().sum::<f64>() / n;
        s.sd = (finite().map(|g| (g - s.mean).powi(2)).sum::<f64>() / n).sqrt();
    }
    let (scored, unscored): (Vec<Scored>, Vec<Scored>) = scored
        .into_iter()
        .partition(|s| s.returns.iter().any(|g| g.is_finite()));
    skipped.extend(unscored.into_iter().map(|s| {
        SkippedDemon {
            id: s.id,
            name: specs[s.id].name.clone(),
            why: "no row has a whole enough return: the log is too short for its horizon, \
              or a reading it needs is missing too often"
                .to_string(),
        }
    }));
    let mut scored = scored;

    let mut traces = traced(specs, &scored, options)?;
    let window = match &options.window {
        Some(w) if w.start < w.end && w.end <= rows => w.clone(),
        Some(w) => {
            return Err(Error::invalid(
                "window",
                format!(
                    "rows {}..{} are empty or past the log's {rows} rows",
                    w.start, w.end
                ),
            ));
        }
        None => {
            let end = traces
                .iter()
                .map(|(k, _)| {
                    let r = &scored[*k].returns;
                    r.iter()
                        .rposition(|g| g.is_finite())
                        .map_or(0, |t| t as u64 + 1)
                })
                .min()
                .unwrap_or(rows);
            end.saturating_sub(DEFAULT_WINDOW)..end.max(1)
        }
    };

    let bin = |row: u64| (row as u128 * BINS as u128 / rows as u128) as usize;
    let mut values = Vec::with_capacity(predictions.demons().len());
    let mut predicted_rows = 0;
    while let Some(row) = predictions.read(&mut values)? {
        if row >= rows {
            return Err(data_error(
                predictions.path(),
                predictions.line(),
                format!("row {row} is past the log's {rows} rows (predictions of another log?)"),
            ));
        }
        predicted_rows += 1;
        let b = bin(row);
        for s in &mut scored {
            let (v, g) = (values[s.column], s.returns[row as usize]);
            if v.is_finite() && g.is_finite() {
                s.squares[b] += (v - g) * (v - g);
                s.counts[b] += 1;
            }
        }
        if window.contains(&row) {
            for (k, t) in &mut traces {
                t.rows.push(row);
                t.predictions.push(values[scored[*k].column]);
            }
        }
    }
    for (k, t) in &mut traces {
        t.returns = scored[*k].returns[window.start as usize..window.end as usize].to_vec();
        t.window = window.clone();
    }

    let demons = scored
        .iter()
        .map(|s| {
            let n: u64 = s.counts.iter().sum();
            let rmse = (n > 0).then(|| (s.squares.iter().sum::<f64>() / n as f64).sqrt());
            DemonError {
                id: s.id,
                name: specs[s.id].name.clone(),
                gamma: s.gamma,
                return_mean: s.mean,
                return_sd: s.sd,
                scored: n,
                rmse,
                nrmse: rmse.filter(|_| s.varies()).map(|e| e / s.sd),
            }
        })
        .collect();
    Ok(Evaluation {
        rows,
        predicted_rows,
        max_missing_weight: options.max_missing,
        bins: BINS,
        timescales: timescales(&scored),
        demons,
        skipped,
        traces: traces.into_iter().map(|(_, t)| t).collect(),
    })
}

/// The scored demons to trace, as indices into `scored`, with empty traces.
fn traced(
    specs: &[DemonSpec],
    scored: &[Scored],
    options: &EvaluationOptions,
) -> Result<Vec<(usize, Trace)>> {
    let picked: Vec<usize> = match &options.show {
        Some(selection) => {
            let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
            let mut picked = Vec::new();
            for id in selection.select(&names)? {
                let Some(k) = scored.iter().position(|s| s.id == id) else {
                    return Err(Error::invalid(
                        "shown demons",
                        format!("demon {id} ('{}') has no scored predictions", names[id]),
                    ));
                };
                picked.push(k);
            }
            if picked.len() > MAX_TRACES {
                return Err(Error::invalid(
                    "shown demons",
                    format!("{} demons selected; at most {MAX_TRACES}", picked.len()),
                ));
            }
            picked
        }
        None => {
            let mut gammas: Vec<f64> = scored.iter().map(|s| s.gamma).collect();
            gammas.sort_by(f64::total_cmp);
            gammas.dedup();
            let m = gammas.len();
            let mut chosen: Vec<f64> = (0..m.min(4))
                .map(|k| gammas[if m > 4 { (k * (m - 1) + 1) / 3 } else { k }])
                .collect();
            chosen.dedup();
            chosen
                .iter()
                .filter_map(|g| scored.iter().position(|s| s.gamma == *g))
                .collect()
        }
    };
    Ok(picked
        .into_iter()
        .map(|k| {
            let s = &scored[k];
            let trace = Trace {
                id: s.id,
                name: specs[s.id].name.clone(),
                gamma: s.gamma,
                rows: Vec::new(),
                predictions: Vec::new(),
                window: 0..0,
                returns: Vec::new(),
            };
            (k, trace)
        })
        .collect())
}

/// The pooled normalised error of each timescale.
fn timescales(scored: &[Scored]) -> Vec<TimescaleError> {
    let mut gammas: Vec<f64> = scored.iter().map(|s| s.gamma).collect();
    gammas.sort_by(f64::total_cmp);
    gammas.dedup();
    gammas
        .into_iter()
        .map(|gamma| {
            let members = || scored.iter().filter(move |s| s.gamma == gamma);
            let pooled = |bins: Range<usize>| {
                let (mut sum, mut n) = (0.0, 0u64);
                for s in members().filter(|s| s.varies()) {
                    sum += s.squares[bins.clone()].iter().sum::<f64>() / (s.sd * s.sd);
                    n += s.counts[bins.clone()].iter().sum::<u64>();
                }
                (n > 0).then(|| (sum / n as f64).sqrt())
            };
            TimescaleError {
                gamma,
                horizon: 1.0 / (1.0 - gamma),
                demons: members().filter(|s| s.varies()).count(),
                constant_returns: members().filter(|s| !s.varies()).count(),
                first_tenth: pooled(0..BINS / 10),
                last_tenth: pooled(BINS - BINS / 10..BINS),
                whole: pooled(0..BINS),
                over_time: (0..BINS).map(|b| pooled(b..b + 1)).collect(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_cover_the_rows_exactly_once() {
        for rows in [1u64, 7, 100, 101, 8703] {
            let e = Evaluation {
                rows,
                predicted_rows: 0,
                max_missing_weight: MAX_MISSING_WEIGHT,
                bins: BINS,
                timescales: Vec::new(),
                demons: Vec::new(),
                skipped: Vec::new(),
                traces: Vec::new(),
            };
            let mut next = 0;
            for b in 0..BINS {
                let r = e.bin_rows(b);
                assert_eq!(r.start, next, "rows {rows}, bin {b}");
                for row in r.clone() {
                    assert_eq!((row as u128 * BINS as u128 / rows as u128) as usize, b);
                }
                next = r.end;
            }
            assert_eq!(next, rows);
        }
    }
}
