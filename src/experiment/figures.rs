//! The reproduction's figures, written as SVG files: the key result (summed
//! reward per learning-step load, per schedule), reaction time against load,
//! and Experiment 2's failed stops and event times (the paper's Figure 6);
//! and the two figures of `horde evaluate`: predictions against ideal
//! returns, and the normalised error over time per timescale.
//!
//! Drawing uses `plotters` with its SVG backend only: text is written as SVG
//! `<text>` elements and laid out by the viewer, so no font files are read.
//! Box plots are computed here ([`BoxStats`]): the box spans the first to the
//! third quartile (linear interpolation between order statistics), the bar in
//! it is the median, the whiskers reach the most extreme values within 1.5
//! interquartile ranges of the box (Tukey), and values beyond are drawn as
//! hollow circles. Values that are NaN or infinite are left out; a box with
//! no values left is replaced by a note, and a figure with no data at all is
//! drawn with empty axes and a "no data" note.

use std::error::Error as StdError;
use std::path::Path;

use crate::stats::quantile_sorted;
use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::data::{Evaluation, Trace};
use crate::error::{Error, Result};

/// One schedule's values per load group (e.g. one summed reward per trial at each load).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// The legend label (e.g. the schedule's name).
    pub label: String,
    /// The values at each load, in the order of the load labels.
    pub groups: Vec<Vec<f64>>,
}

/// The numbers a box plot draws, from the finite values of a sample.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxStats {
    /// Finite values the statistics are computed from.
    pub n: usize,
    /// Lower whisker: the smallest value at or above `q1 - 1.5 IQR`.
    pub low: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Upper whisker: the largest value at or below `q3 + 1.5 IQR`.
    pub high: f64,
    /// Values beyond the whiskers, ascending.
    pub outliers: Vec<f64>,
}

impl BoxStats {
    /// The statistics of the finite values in `values` (NaN and infinities
    /// are skipped); `None` when none is finite.
    pub fn of(values: &[f64]) -> Option<BoxStats> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let q1 = quantile_sorted(&v, 0.25);
        let median = quantile_sorted(&v, 0.5);
        let q3 = quantile_sorted(&v, 0.75);
        let iqr = q3 - q1;
        let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
        let low = v
            .iter()
            .copied()
            .find(|&x| x >= lo_fence)
            .unwrap_or(q1)
            .min(q1);
        let high = v
            .iter()
            .rev()
            .copied()
            .find(|&x| x <= hi_fence)
            .unwrap_or(q3)
            .max(q3);
        let outliers = v.iter().copied().filter(|&x| x < low || x > high).collect();
        Some(BoxStats {
            n: v.len(),
            low,
            q1,
            median,
            q3,
            high,
            outliers,
        })
    }

    /// The smallest and largest values drawn (whiskers and outliers).
    fn extent(&self) -> (f64, f64) {
        let lo = self.outliers.first().map_or(self.low, |&o| o.min(self.low));
        let hi = self
            .outliers
            .last()
            .map_or(self.high, |&o| o.max(self.high));
        (lo, hi)
    }
}

/// Key result: per load (x groups labelled e.g. "12,345 demons\n48.7 ms";
/// `\n` breaks a label into lines), one box per series (schedule), side by
/// side, in distinct colours, with a legend; y axis "summed reward, last 10
/// episodes", x axis "learning-step load (demons, measured step)". A series
/// may have fewer groups than there are loads (the missing ones are empty),
/// not more. An empty box is marked "n = 0"; a figure with no box at all
/// says "no data".
pub fn reward_boxplots(path: &Path, load_labels: &[String], series: &[Series]) -> Result<()> {
    if let Some(s) = series.iter().find(|s| s.groups.len() > load_labels.len()) {
        return Err(Error::invalid(
            format!("reward figure: series {:?}", s.label),
            format!(
                "has {} load groups but there are {} load labels",
                s.groups.len(),
                load_labels.len()
            ),
        ));
    }
    let stats: Vec<Vec<Option<BoxStats>>> = series
        .iter()
        .map(|s| {
            (0..load_labels.len())
                .map(|g| s.groups.get(g).and_then(|v| BoxStats::of(v)))
                .collect()
        })
        .collect();
    let (lo, hi) = span(stats.iter().flatten().flatten().map(BoxStats::extent));
    let groups = load_labels.len();
    let k = series.len().max(1);
    let width = (160 + groups as u32 * (46 * k as u32).max(120)).clamp(720, 1600);
    let entries: Vec<(String, Mark)> = series
        .iter()
        .enumerate()
        .map(|(i, s)| (s.label.clone(), Mark::Box(colour(i))))
        .collect();
    let label_lines = load_labels
        .iter()
        .map(|l| l.split('\n').count())
        .max()
        .unwrap_or(1);

    write_svg(path, (width, 580), |root| {
        let top = header(
            root,
            "Summed reward over the last 10 episodes, per learning-step load",
            &entries,
        )?;
        let mut chart = frame(root, top, 24, 30 + 17 * label_lines as u32 + 12, 80)
            .build_cartesian_2d(-0.5..(groups.max(1) as f64 - 0.5), lo..hi)?;
        house_style(&mut chart.configure_mesh())
            .x_labels(0)
            .disable_x_mesh()
            .y_label_formatter(&tick)
            .x_desc("learning-step load (demons, measured step)")
            .y_desc("summed reward, last 10 episodes")
            .draw()?;
        let area = chart.plotting_area();
        for g in 1..groups {
            area.draw(&PathElement::new(
                vec![(g as f64 - 0.5, lo), (g as f64 - 0.5, hi)],
                GRID_BOLD.stroke_width(1),
            ))?;
        }
        let nothing = stats.iter().flatten().all(Option::is_none);
        let slot = 0.84 / k as f64;
        let half = slot * 0.36;
        for (i, per_group) in stats.iter().enumerate() {
            for (g, st) in per_group.iter().enumerate() {
                let x = g as f64 - 0.42 + slot * (i as f64 + 0.5);
                match st {
                    Some(st) => draw_box(area, x, half, st, colour(i), false)?,
                    None if !nothing => note(area, (x, (lo + hi) / 2.0), "n = 0", LABEL - 2.0)?,
                    None => {}
                }
            }
        }
        for (g, label) in load_labels.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(g as f64, lo));
            text_block(root, label, (px, py + 10), HPos::Center, false, LABEL)?;
        }
        if nothing {
            let middle = (groups.max(1) as f64 - 1.0) / 2.0;
            note(area, (middle, (lo + hi) / 2.0), "no data", DESC)?;
        }
        Ok(())
    })
}

/// One point of [`reaction_vs_load`]: (measured step, q1, median, q3 of the reaction time), in ms.
pub type ReactionPoint = (f64, f64, f64, f64);

/// Reaction time against load: x = measured learning step (ms), y = reaction
/// time (ms); per series the median as a line with markers and the
/// interquartile range as a band with error bars; plus two dashed guide lines
/// y = 0.5 x ("half a step") and y = 1.5 x ("one and a half steps") labelled
/// in the legend. `points[i]` for series k are (step_ms, q1, median, q3);
/// points with a non-finite field are skipped, the rest are drawn in order of
/// step.
pub fn reaction_vs_load(path: &Path, series: &[(String, Vec<ReactionPoint>)]) -> Result<()> {
    let clean: Vec<Vec<ReactionPoint>> = series
        .iter()
        .map(|(_, pts)| {
            let mut p: Vec<_> = pts
                .iter()
                .copied()
                .filter(|&(x, a, m, b)| [x, a, m, b].iter().all(|v| v.is_finite()))
                .collect();
            p.sort_by(|a, b| a.0.total_cmp(&b.0));
            p
        })
        .collect();
    let all = || clean.iter().flatten();
    let x_max = all().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let x_min = all().map(|p| p.0).fold(0.0, f64::min);
    let x_max = if x_max.is_finite() && x_max > x_min {
        x_max * 1.06
    } else {
        x_min + 1.0
    };
    let y_hi = all()
        .map(|p| p.1.max(p.2).max(p.3))
        .fold(x_max.max(0.0), f64::max);
    let y_lo = all().map(|p| p.1.min(p.2).min(p.3)).fold(0.0, f64::min);
    let (y_lo, y_hi) = (y_lo - 0.04 * (y_hi - y_lo), y_hi + 0.08 * (y_hi - y_lo));

    let half = "half a step (y = 0.5 x)";
    let one_half = "one and a half steps (y = 1.5 x)";
    let mut entries: Vec<(String, Mark)> = series
        .iter()
        .enumerate()
        .map(|(i, (label, _))| (label.clone(), Mark::LineMarker(colour(i))))
        .collect();
    entries.push((half.to_string(), Mark::Dashed(GUIDE, 9)));
    entries.push((one_half.to_string(), Mark::Dashed(GUIDE, 3)));

    write_svg(path, (860, 580), |root| {
        let top = header(
            root,
            "Reaction time against learning-step load (median, interquartile range)",
            &entries,
        )?;
        let mut chart =
            frame(root, top, 28, 58, 80).build_cartesian_2d(x_min..x_max, y_lo..y_hi)?;
        house_style(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("measured learning step (ms)")
            .y_desc("reaction time (ms)")
            .draw()?;
        let area = chart.plotting_area();
        for (slope, dash) in [(0.5, 9), (1.5, 3)] {
            // Clip the guide to the plotted range so it does not run off the chart.
            let end = x_max.min(y_hi / slope);
            let start = x_min.max(y_lo / slope);
            if end > start {
                area.draw(&DashedPathElement::new(
                    vec![(start, slope * start), (end, slope * end)],
                    dash,
                    5,
                    GUIDE.stroke_width(2),
                ))?;
            }
        }
        let cap = 0.006 * (x_max - x_min);
        for (i, pts) in clean.iter().enumerate() {
            let c = colour(i);
            if pts.len() > 1 {
                let band: Vec<(f64, f64)> = pts
                    .iter()
                    .map(|p| (p.0, p.1))
                    .chain(pts.iter().rev().map(|p| (p.0, p.3)))
                    .collect();
                area.draw(&Polygon::new(band, c.mix(0.14).filled()))?;
            }
            for &(x, q1, _, q3) in pts {
                let bar = c.stroke_width(1);
                area.draw(&PathElement::new(vec![(x, q1), (x, q3)], bar))?;
                area.draw(&PathElement::new(vec![(x - cap, q1), (x + cap, q1)], bar))?;
                area.draw(&PathElement::new(vec![(x - cap, q3), (x + cap, q3)], bar))?;
            }
            area.draw(&PathElement::new(
                pts.iter().map(|p| (p.0, p.2)).collect::<Vec<_>>(),
                c.stroke_width(2),
            ))?;
            for &(x, _, m, _) in pts {
                area.draw(&Circle::new((x, m), 4, c.filled()))?;
            }
        }
        if clean.iter().all(Vec::is_empty) {
            note(
                area,
                ((x_min + x_max) / 2.0, (y_lo + y_hi) / 2.0),
                "no data",
                DESC,
            )?;
        }
        Ok(())
    })
}

/// Experiment 2: failed stops per condition as bars, in the order given (the
/// hard-wired control first), each bar's count written on it; y axis "failed
/// stops (broken eggs)". Colours follow the order, as in the other figures.
pub fn failed_stops(path: &Path, conditions: &[(String, usize)]) -> Result<()> {
    let n = conditions.len();
    let max = conditions.iter().map(|c| c.1).max().unwrap_or(0);
    let y_top = ((max as f64 * 1.15).ceil() as usize).max(max + 1);
    let label_lines = conditions
        .iter()
        .map(|c| c.0.split('\n').count())
        .max()
        .unwrap_or(1);
    let width = (220 + 150 * n as u32).clamp(600, 1400);

    write_svg(path, (width, 500), |root| {
        let top = header(root, "Failed stops per condition (Experiment 2)", &[])?;
        let mut chart = frame(root, top, 24, 30 + 17 * label_lines as u32 + 12, 80)
            .build_cartesian_2d(-0.5..(n.max(1) as f64 - 0.5), 0.0..y_top as f64)?;
        let integers = |v: &f64| {
            if v.fract().abs() < 1e-9 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        };
        house_style(&mut chart.configure_mesh())
            .x_labels(0)
            .disable_x_mesh()
            .y_labels((y_top + 1).min(11))
            .y_label_formatter(&integers)
            .x_desc("condition")
            .y_desc("failed stops (broken eggs)")
            .draw()?;
        let area = chart.plotting_area();
        for (i, (label, count)) in conditions.iter().enumerate() {
            let (x, c) = (i as f64, colour(i));
            let bar = [(x - 0.32, 0.0), (x + 0.32, *count as f64)];
            area.draw(&Rectangle::new(bar, c.mix(0.85).filled()))?;
            area.draw(&Rectangle::new(bar, darken(c).stroke_width(1)))?;
            let (px, py) = chart.backend_coord(&(x, *count as f64));
            root.draw(&Text::new(
                count.to_string(),
                (px, py - 6),
                font(DESC).pos(Pos::new(HPos::Center, VPos::Bottom)),
            ))?;
            let (px, py) = chart.backend_coord(&(x, 0.0));
            text_block(root, label, (px, py + 10), HPos::Center, false, LABEL)?;
        }
        if conditions.is_empty() {
            note(area, (0.0, y_top as f64 / 2.0), "no data", DESC)?;
        }
        Ok(())
    })
}

/// Experiment 2 event times (the paper's Figure 6): for each condition
/// `(label, press times, stop times)`, two horizontal boxplots of times in
/// ms since the arm began moving, the button press (light) above the
/// stopping action's arrival (dark); the legend tells press from stop; x
/// axis "time since the arm began moving (ms)". Conditions run top to bottom
/// in the order given; a dashed line marks time zero.
pub fn event_times(path: &Path, conditions: &[(String, Vec<f64>, Vec<f64>)]) -> Result<()> {
    let stats: Vec<[Option<BoxStats>; 2]> = conditions
        .iter()
        .map(|(_, press, stop)| [BoxStats::of(press), BoxStats::of(stop)])
        .collect();
    let (lo, hi) = span(
        stats
            .iter()
            .flatten()
            .flatten()
            .map(BoxStats::extent)
            .chain(std::iter::once((0.0, 0.0))),
    );
    let n = conditions.len();
    let label_width = conditions
        .iter()
        .flat_map(|c| c.0.split('\n'))
        .map(|l| text_width(l, LABEL))
        .max()
        .unwrap_or(0);
    let entries = [
        ("button press".to_string(), Mark::Box(LEGEND_GREY)),
        (
            "stopping action (arrival)".to_string(),
            Mark::Solid(LEGEND_GREY),
        ),
    ];
    let height = (200 + 120 * n as u32).clamp(380, 1400);

    write_svg(path, (900, height), |root| {
        let top = header(root, "Event times per condition (Experiment 2)", &entries)?;
        let mut chart = frame(root, top, 28, 58, (label_width + 24).clamp(60, 320) as u32)
            .build_cartesian_2d(lo..hi, -0.5..(n.max(1) as f64 - 0.5))?;
        house_style(&mut chart.configure_mesh())
            .y_labels(0)
            .disable_y_mesh()
            .x_label_formatter(&tick)
            .x_desc("time since the arm began moving (ms)")
            .draw()?;
        let area = chart.plotting_area();
        let y_top = n.max(1) as f64 - 0.5;
        area.draw(&DashedPathElement::new(
            vec![(0.0, -0.5), (0.0, y_top)],
            6,
            4,
            GUIDE.stroke_width(1),
        ))?;
        for (i, ((label, _, _), pair)) in conditions.iter().zip(&stats).enumerate() {
            let y = (n - 1 - i) as f64;
            if i > 0 {
                area.draw(&PathElement::new(
                    vec![(lo, y + 0.5), (hi, y + 0.5)],
                    GRID_BOLD.stroke_width(1),
                ))?;
            }
            let c = colour(i);
            let slots = [(y + 0.19, "no button presses"), (y - 0.19, "no stops")];
            for (k, (st, (key, empty))) in pair.iter().zip(slots).enumerate() {
                let style = if k == 0 {
                    BoxStyle::light(c)
                } else {
                    BoxStyle::dark(c)
                };
                match st {
                    Some(st) => draw_styled_box(area, key, 0.14, st, style, true)?,
                    None => note(area, ((lo + hi) / 2.0, key), empty, LABEL - 2.0)?,
                }
            }
            let (px, py) = chart.backend_coord(&(lo, y));
            text_block(root, label, (px - 10, py), HPos::Right, true, LABEL)?;
        }
        if conditions.is_empty() {
            note(area, ((lo + hi) / 2.0, 0.0), "no data", DESC)?;
        }
        Ok(())
    })
}

/// Writes [`prediction_traces`] and [`error_over_time`] of `evaluation` into
/// `dir` as `predictions.svg` and `error.svg`; returns their paths.
pub fn evaluation_figures(dir: &Path, evaluation: &Evaluation) -> Result<[std::path::PathBuf; 2]> {
    let traces = dir.join("predictions.svg");
    let error = dir.join("error.svg");
    prediction_traces(&traces, &evaluation.traces)?;
    let series: Vec<(String, Vec<(f64, f64)>)> = evaluation
        .timescales
        .iter()
        .map(|t| {
            let points = t
                .over_time
                .iter()
                .enumerate()
                .filter_map(|(b, v)| {
                    let rows = evaluation.bin_rows(b);
                    let middle = (rows.start + rows.end) as f64 / 2.0;
                    v.map(|v| (middle, v))
                })
                .collect();
            let rows = if t.horizon < 1.5 { "row" } else { "rows" };
            (
                format!("gamma {}, {:.0} {rows}", t.gamma, t.horizon),
                points,
            )
        })
        .collect();
    error_over_time(&error, &series, evaluation.rows)?;
    Ok([traces, error])
}

/// Each demon's prediction (coloured) and ideal return (grey) against the
/// log's row over the trace's window, one panel per trace, stacked, titled
/// with the demon's name; rows not predicted on and returns not scored
/// (NaN) leave gaps. No trace: "no data".
pub fn prediction_traces(path: &Path, traces: &[Trace]) -> Result<()> {
    let entries = [
        ("prediction".to_string(), Mark::Line(colour(0))),
        (
            "ideal return, computed from the log".to_string(),
            Mark::Line(GUIDE),
        ),
    ];
    let panels = traces.len().max(1);
    let height = 110 + 210 * panels as u32;
    write_svg(path, (960, height), |root| {
        let top = header(root, "Predictions against the ideal returns", &entries)?;
        let (_, body) = root.split_vertically(top);
        if traces.is_empty() {
            let mut chart = frame(&body, 8, 28, 58, 80).build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
            house_style(&mut chart.configure_mesh()).draw()?;
            note(chart.plotting_area(), (0.5, 0.5), "no data", DESC)?;
            return Ok(());
        }
        for (trace, area) in traces.iter().zip(body.split_evenly((panels, 1))) {
            let (x_lo, x_hi) = (trace.window.start as f64, trace.window.end as f64 - 1.0);
            let (x_lo, x_hi) = if x_lo < x_hi {
                (x_lo, x_hi)
            } else {
                (x_lo, x_lo + 1.0)
            };
            let values = trace.predictions.iter().chain(&trace.returns);
            let (lo, hi) = span(values.filter(|v| v.is_finite()).map(|&v| (v, v)));
            let mut chart = frame(&area, 30, 28, 44, 80).build_cartesian_2d(x_lo..x_hi, lo..hi)?;
            house_style(&mut chart.configure_mesh())
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .x_desc("log row")
                .draw()?;
            let (px, py) = chart.backend_coord(&(x_lo, hi));
            root.draw(&Text::new(
                trace.name.clone(),
                (px, py - 8),
                font(LABEL).pos(Pos::new(HPos::Left, VPos::Bottom)),
            ))?;
            let plot = chart.plotting_area();
            let window: Vec<u64> = trace.window.clone().collect();
            let lines = [
                (&window, &trace.returns, GUIDE),
                (&trace.rows, &trace.predictions, colour(0)),
            ];
            for (rows, values, c) in lines {
                for run in finite_runs(rows, values) {
                    plot.draw(&PathElement::new(run, c.stroke_width(2)))?;
                }
            }
        }
        Ok(())
    })
}

/// The points `(row, value)` of `values`, split where a value is not finite
/// and where rows are further apart than the closest two (rows not predicted on).
fn finite_runs(rows: &[u64], values: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let step = rows.windows(2).map(|w| w[1] - w[0]).min().unwrap_or(1);
    let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    let mut previous: Option<u64> = None;
    for (&r, &v) in rows.iter().zip(values) {
        let gap = previous.is_some_and(|p| r - p > step);
        previous = Some(r);
        if (gap || !v.is_finite()) && runs.last().is_some_and(|run| !run.is_empty()) {
            runs.push(Vec::new());
        }
        if v.is_finite()
            && let Some(run) = runs.last_mut()
        {
            run.push((r as f64, v));
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// Hallway World: the fraction of episodes that took the opening against
/// the measured learning step, one line per schedule `(label, [(step ms, rate)])`.
pub fn opening_rate(path: &Path, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let x_hi = series
        .iter()
        .flat_map(|(_, pts)| pts.iter().filter(finite))
        .map(|p| p.0)
        .fold(1.0, f64::max)
        * 1.06;
    let entries: Vec<(String, Mark)> = series
        .iter()
        .enumerate()
        .map(|(i, (label, _))| (label.clone(), Mark::LineMarker(colour(i))))
        .collect();
    write_svg(path, (860, 560), |root| {
        let top = header(
            root,
            "Hallway World: episodes that took the opening against learning-step load",
            &entries,
        )?;
        let mut chart = frame(root, top, 28, 58, 80).build_cartesian_2d(0.0..x_hi, 0.0..1.05)?;
        house_style(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("measured learning step (ms)")
            .y_desc("fraction that took the opening")
            .draw()?;
        let area = chart.plotting_area();
        for (i, (_, pts)) in series.iter().enumerate() {
            let mut pts: Vec<(f64, f64)> = pts.iter().filter(finite).copied().collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            area.draw(&PathElement::new(pts.clone(), colour(i).stroke_width(2)))?;
            for p in pts {
                area.draw(&Circle::new(p, 4, colour(i).filled()))?;
            }
        }
        if series
            .iter()
            .all(|(_, pts)| pts.iter().filter(finite).count() == 0)
        {
            note(area, (x_hi / 2.0, 0.5), "no data", DESC)?;
        }
        Ok(())
    })
}

/// The normalised RMSE of each timescale against the log's row, one line
/// per series `(label, [(row, error)])`, over rows 0 to `rows`, with a
/// dashed guide at 1 (predicting each demon's mean return).
pub fn error_over_time(path: &Path, series: &[(String, Vec<(f64, f64)>)], rows: u64) -> Result<()> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let y_hi = series
        .iter()
        .flat_map(|(_, pts)| pts.iter().filter(finite))
        .map(|p| p.1)
        .fold(1.0, f64::max)
        * 1.05;
    let x_hi = (rows as f64).max(1.0);
    let guide = "1: predicting the mean return";
    let mut entries: Vec<(String, Mark)> = series
        .iter()
        .enumerate()
        .map(|(i, (label, _))| (label.clone(), Mark::Line(colour(i))))
        .collect();
    entries.push((guide.to_string(), Mark::Dashed(GUIDE, 6)));
    write_svg(path, (960, 600), |root| {
        let top = header(
            root,
            "Normalised RMSE of each timescale over the log",
            &entries,
        )?;
        let mut chart = frame(root, top, 28, 58, 80).build_cartesian_2d(0.0..x_hi, 0.0..y_hi)?;
        house_style(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("log row")
            .y_desc("RMSE / sd of the ideal return")
            .draw()?;
        let area = chart.plotting_area();
        area.draw(&DashedPathElement::new(
            vec![(0.0, 1.0), (x_hi, 1.0)],
            6,
            4,
            GUIDE.stroke_width(1),
        ))?;
        for (i, (_, pts)) in series.iter().enumerate() {
            let pts: Vec<(f64, f64)> = pts.iter().filter(finite).copied().collect();
            area.draw(&PathElement::new(pts, colour(i).stroke_width(2)))?;
        }
        if series
            .iter()
            .all(|(_, pts)| pts.iter().filter(finite).count() == 0)
        {
            note(area, (x_hi / 2.0, y_hi / 2.0), "no data", DESC)?;
        }
        Ok(())
    })
}

// ---- drawing helpers ------------------------------------------------------

type DrawResult = std::result::Result<(), Box<dyn StdError>>;
type Root<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type PlotArea<'a> = DrawingArea<SVGBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Font sizes as plotters counts them (the SVG gets size / 1.24 px).
const TITLE: f64 = 22.0;
const DESC: f64 = 18.0;
const LABEL: f64 = 16.0;

const GRID_BOLD: RGBColor = RGBColor(212, 212, 212);
const GRID_LIGHT: RGBColor = RGBColor(238, 238, 238);
const GUIDE: RGBColor = RGBColor(90, 90, 90);
const LEGEND_GREY: RGBColor = RGBColor(110, 110, 110);

/// Okabe–Ito colours, distinguishable with the common colour-vision deficiencies.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn lighten(c: RGBColor, t: f64) -> RGBColor {
    let mix = |v: u8| (v as f64 + (255.0 - v as f64) * t).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

fn darken(c: RGBColor) -> RGBColor {
    let mix = |v: u8| (v as f64 * 0.55).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// A chart's frame: margins (`top` above, `right`, and the fixed left and
/// bottom ones) and the label areas under and beside the plot.
fn frame<'a, 'b, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    top: u32,
    right: u32,
    x_labels: u32,
    y_labels: u32,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(root);
    b.margin_top(top)
        .margin_right(right)
        .margin_left(12)
        .margin_bottom(8)
        .x_label_area_size(x_labels)
        .y_label_area_size(y_labels);
    b
}

/// The mesh style every figure shares: fonts, grid lines.
fn house_style<'m, 'a, 'b, X: Ranged, Y: Ranged, DB: DrawingBackend>(
    m: &'m mut MeshStyle<'a, 'b, X, Y, DB>,
) -> &'m mut MeshStyle<'a, 'b, X, Y, DB> {
    m.label_style(font(LABEL))
        .axis_desc_style(font(DESC))
        .bold_line_style(GRID_BOLD.stroke_width(1))
        .light_line_style(GRID_LIGHT.stroke_width(1))
        .max_light_lines(3)
}

fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", size).into_font())
}

/// Rough width in pixels of `text` at plotters size `size` (SVG viewers lay out the text).
fn text_width(text: &str, size: f64) -> i32 {
    (text.chars().count() as f64 * size / 1.24 * 0.56).ceil() as i32
}

/// A tick label: the value without trailing zeros (`20`, `0.25`, `-1.5`).
fn tick(v: &f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// The padded range covering `extents`, (0, 1) when there are none.
fn span(extents: impl Iterator<Item = (f64, f64)>) -> (f64, f64) {
    let (lo, hi) = extents.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
        (lo.min(a), hi.max(b))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.06 * (hi - lo)
    } else {
        (0.1 * lo.abs()).max(1.0)
    };
    (lo - pad, hi + pad)
}

/// Renders into a string, then writes it to `path`.
fn write_svg(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Root<'_>) -> DrawResult,
) -> Result<()> {
    let failed = |e: Box<dyn StdError>| {
        Error::invalid(
            format!("figure {}", path.display()),
            format!("drawing failed: {e}"),
        )
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| failed(e.into()))?;
        draw(&root).map_err(failed)?;
        root.present().map_err(|e| failed(e.into()))?;
    }
    super::unit::write_atomic(path, &svg)
}

/// A legend swatch.
#[derive(Clone, Copy)]
enum Mark {
    /// A box plot's box: light fill, coloured outline.
    Box(RGBColor),
    /// A solid box.
    Solid(RGBColor),
    /// A line with a marker.
    LineMarker(RGBColor),
    /// A plain line.
    Line(RGBColor),
    /// A dashed line with the given dash length.
    Dashed(RGBColor, u32),
}

const SWATCH: i32 = 28;
const ROW: i32 = 24;

/// Draws the title and, under it, the legend in centred rows; returns the height used.
fn header(
    root: &Root<'_>,
    title: &str,
    entries: &[(String, Mark)],
) -> std::result::Result<u32, Box<dyn StdError>> {
    let (width, _) = root.dim_in_pixel();
    root.draw(&Text::new(
        title.to_string(),
        (width as i32 / 2, 12),
        font(TITLE).pos(Pos::new(HPos::Center, VPos::Top)),
    ))?;
    let avail = width as i32 - 40;
    let widths: Vec<i32> = entries
        .iter()
        .map(|(l, _)| SWATCH + 8 + text_width(l, LABEL) + 26)
        .collect();
    let mut rows: Vec<Vec<usize>> = Vec::new();
    let mut used = 0;
    for (i, &w) in widths.iter().enumerate() {
        match rows.last_mut() {
            Some(row) if used + w <= avail => {
                row.push(i);
                used += w;
            }
            _ => {
                rows.push(vec![i]);
                used = w;
            }
        }
    }
    let first = 12 + 30 + ROW / 2;
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|&i| widths[i]).sum::<i32>() - 26;
        let mut x = (width as i32 - total) / 2;
        let y = first + r as i32 * ROW;
        for &i in row {
            let (label, mark) = &entries[i];
            draw_mark(root, *mark, x, y)?;
            root.draw(&Text::new(
                label.clone(),
                (x + SWATCH + 8, y),
                font(LABEL).pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
            x += widths[i];
        }
    }
    Ok((12 + 30 + rows.len() as i32 * ROW + 10) as u32)
}

fn draw_mark(root: &Root<'_>, mark: Mark, x: i32, y: i32) -> DrawResult {
    let r = x + SWATCH;
    match mark {
        Mark::Box(c) => {
            root.draw(&Rectangle::new(
                [(x, y - 7), (r, y + 7)],
                lighten(c, 0.55).filled(),
            ))?;
            root.draw(&Rectangle::new([(x, y - 7), (r, y + 7)], c.stroke_width(2)))?;
            root.draw(&PathElement::new(
                vec![(x + SWATCH / 2, y - 7), (x + SWATCH / 2, y + 7)],
                darken(c).stroke_width(2),
            ))?;
        }
        Mark::Solid(c) => {
            root.draw(&Rectangle::new([(x, y - 7), (r, y + 7)], c.filled()))?;
            root.draw(&Rectangle::new(
                [(x, y - 7), (r, y + 7)],
                darken(c).stroke_width(2),
            ))?;
        }
        Mark::LineMarker(c) => {
            root.draw(&PathElement::new(vec![(x, y), (r, y)], c.stroke_width(2)))?;
            root.draw(&Circle::new((x + SWATCH / 2, y), 4, c.filled()))?;
        }
        Mark::Line(c) => {
            root.draw(&PathElement::new(vec![(x, y), (r, y)], c.stroke_width(2)))?;
        }
        Mark::Dashed(c, dash) => {
            root.draw(&DashedPathElement::new(
                vec![(x, y), (r, y)],
                dash as i32,
                5,
                c.stroke_width(2),
            ))?;
        }
    }
    Ok(())
}

/// Lines of `text` (split at `\n`) at `at`: hanging from it, or centred on it vertically.
fn text_block(
    root: &Root<'_>,
    text: &str,
    at: (i32, i32),
    h: HPos,
    centred: bool,
    size: f64,
) -> DrawResult {
    let lines: Vec<&str> = text.split('\n').collect();
    let step = (size / 1.24 * 1.3).round() as i32;
    let y0 = if centred {
        at.1 - step * (lines.len() as i32 - 1) / 2
    } else {
        at.1
    };
    let v = if centred { VPos::Center } else { VPos::Top };
    for (i, line) in lines.iter().enumerate() {
        root.draw(&Text::new(
            line.to_string(),
            (at.0, y0 + step * i as i32),
            font(size).pos(Pos::new(h, v)),
        ))?;
    }
    Ok(())
}

/// A grey note centred on a data point.
fn note(area: &PlotArea<'_>, at: (f64, f64), text: &str, size: f64) -> DrawResult {
    area.draw(&Text::new(
        text.to_string(),
        at,
        font(size)
            .color(&LEGEND_GREY)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(())
}

/// How a box is coloured.
#[derive(Clone, Copy)]
struct BoxStyle {
    fill: RGBColor,
    outline: RGBColor,
    median: RGBColor,
}

impl BoxStyle {
    fn light(c: RGBColor) -> Self {
        BoxStyle {
            fill: lighten(c, 0.55),
            outline: c,
            median: darken(c),
        }
    }

    fn dark(c: RGBColor) -> Self {
        BoxStyle {
            fill: darken(c),
            outline: darken(darken(c)),
            median: WHITE,
        }
    }
}

fn draw_box(
    area: &PlotArea<'_>,
    key: f64,
    half: f64,
    st: &BoxStats,
    c: RGBColor,
    horizontal: bool,
) -> DrawResult {
    draw_styled_box(area, key, half, st, BoxStyle::light(c), horizontal)
}

/// One box plot at `key` on the category axis, `half` wide on either side.
fn draw_styled_box(
    area: &PlotArea<'_>,
    key: f64,
    half: f64,
    st: &BoxStats,
    style: BoxStyle,
    horizontal: bool,
) -> DrawResult {
    let at = |k: f64, v: f64| if horizontal { (v, k) } else { (k, v) };
    let line = style.outline.stroke_width(2);
    let cap = half * 0.5;
    for (from, to) in [(st.q3, st.high), (st.q1, st.low)] {
        area.draw(&PathElement::new(vec![at(key, from), at(key, to)], line))?;
        area.draw(&PathElement::new(
            vec![at(key - cap, to), at(key + cap, to)],
            line,
        ))?;
    }
    let corners = [at(key - half, st.q1), at(key + half, st.q3)];
    area.draw(&Rectangle::new(corners, style.fill.filled()))?;
    area.draw(&Rectangle::new(corners, line))?;
    // A box too thin to show its fill takes the outline's colour for the median.
    let value_range = if horizontal {
        area.get_x_range()
    } else {
        area.get_y_range()
    };
    let thin = st.q3 - st.q1 < 0.02 * (value_range.end - value_range.start);
    let median = if thin { style.outline } else { style.median };
    area.draw(&PathElement::new(
        vec![at(key - half, st.median), at(key + half, st.median)],
        median.stroke_width(3),
    ))?;
    for &o in &st.outliers {
        area.draw(&Circle::new(at(key, o), 3, style.outline.stroke_width(1)))?;
    }
    Ok(())
}
