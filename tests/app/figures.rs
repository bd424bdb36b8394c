//! The figures open as SVG documents with labelled axes and a legend, cope
//! with empty and NaN data, and report an unwritable path as an error.

use std::path::PathBuf;

use horde::data::Trace;
use horde::error::Error;
use horde::experiment::figures::{
    BoxStats, Series, error_over_time, event_times, failed_stops, prediction_traces,
    reaction_vs_load, reward_boxplots,
};

/// A fresh directory under the system's temporary directory.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("horde-figures-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Reads an SVG back and checks it is a whole, non-empty SVG document.
fn read_svg(path: &std::path::Path) -> String {
    let svg = std::fs::read_to_string(path).unwrap();
    assert!(!svg.is_empty(), "{} is empty", path.display());
    assert!(svg.contains("<svg"), "{} is not an SVG", path.display());
    assert!(
        svg.trim_end().ends_with("</svg>"),
        "{} is cut short",
        path.display()
    );
    svg
}

/// The contents of the `<text>` elements of `svg`, trimmed.
fn texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

/// Checks that `svg` shows each of `wanted` as a text element.
fn assert_texts(svg: &str, wanted: &[&str]) {
    let shown = texts(svg);
    for t in wanted {
        assert!(
            shown.iter().any(|s| s == t),
            "missing text {t:?} in {shown:?}"
        );
    }
}

/// A deterministic spread of `n` values around `centre`.
fn spread(centre: f64, width: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| centre + width * (((i * 7919) % 97) as f64 / 96.0 - 0.5))
        .collect()
}

fn sample_series() -> (Vec<String>, Vec<Series>) {
    let loads = vec![
        "0 demons\n0.1 ms".to_string(),
        "12,345 demons\n48.7 ms".to_string(),
        "24,690 demons\n97.2 ms".to_string(),
    ];
    let series = vec![
        Series {
            label: "reactive".to_string(),
            groups: (0..3)
                .map(|g| spread(-20.0 - 5.0 * g as f64, 6.0, 30))
                .collect(),
        },
        Series {
            label: "standard".to_string(),
            groups: (0..3)
                .map(|g| spread(-25.0 - 15.0 * g as f64, 12.0, 30))
                .collect(),
        },
    ];
    (loads, series)
}

#[test]
fn reward_boxplots_have_axes_legend_and_loads() {
    let dir = temp_dir("reward");
    let path = dir.join("reward.svg");
    let (loads, mut series) = sample_series();
    series[1].groups[2].push(-200.0); // an outlier
    reward_boxplots(&path, &loads, &series).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "summed reward, last 10 episodes",
            "learning-step load (demons, measured step)",
            "reactive",
            "standard",
            "12,345 demons",
            "48.7 ms",
        ],
    );
}

#[test]
fn reward_boxplots_cope_with_empty_and_nan() {
    let dir = temp_dir("reward-empty");
    let (loads, mut series) = sample_series();
    series[0].groups[1] = vec![];
    series[1].groups[0] = vec![f64::NAN, 3.0, f64::NAN, f64::INFINITY];
    series[1].groups[2] = vec![f64::NAN; 5];
    series.push(Series {
        label: "empty".to_string(),
        groups: vec![],
    });
    let path = dir.join("partial.svg");
    reward_boxplots(&path, &loads, &series).unwrap();
    let svg = read_svg(&path);
    assert_texts(&svg, &["n = 0", "empty", "reactive"]);

    let path = dir.join("nothing.svg");
    reward_boxplots(&path, &[], &[]).unwrap();
    assert_texts(
        &read_svg(&path),
        &["no data", "summed reward, last 10 episodes"],
    );

    let path = dir.join("all-nan.svg");
    let nan = vec![Series {
        label: "nan".to_string(),
        groups: vec![vec![f64::NAN]; 3],
    }];
    reward_boxplots(&path, &loads, &nan).unwrap();
    assert_texts(&read_svg(&path), &["no data", "nan"]);
}

#[test]
fn reward_boxplots_refuse_more_groups_than_loads() {
    let dir = temp_dir("reward-groups");
    let (loads, series) = sample_series();
    let err = reward_boxplots(&dir.join("x.svg"), &loads[..2], &series).unwrap_err();
    assert!(matches!(err, Error::Invalid { .. }), "{err}");
}

#[test]
fn reaction_vs_load_has_axes_series_and_guides() {
    let dir = temp_dir("reaction");
    let path = dir.join("reaction.svg");
    let steps = [0.2, 12.0, 25.0, 49.0, 98.0];
    let series = vec![
        (
            "reactive".to_string(),
            steps
                .iter()
                .map(|&s| (s, 0.25 * s, 0.5 * s, 0.75 * s + 0.1))
                .collect(),
        ),
        (
            "standard".to_string(),
            steps
                .iter()
                .map(|&s| (s, 1.2 * s, 1.5 * s, 1.8 * s + 0.1))
                .collect(),
        ),
    ];
    reaction_vs_load(&path, &series).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "measured learning step (ms)",
            "reaction time (ms)",
            "reactive",
            "standard",
            "half a step (y = 0.5 x)",
            "one and a half steps (y = 1.5 x)",
        ],
    );

    let path = dir.join("sparse.svg");
    let sparse = vec![
        ("empty".to_string(), vec![]),
        (
            "nan".to_string(),
            vec![(f64::NAN, 1.0, 2.0, 3.0), (5.0, 1.0, f64::NAN, 3.0)],
        ),
        ("single".to_string(), vec![(10.0, 4.0, 5.0, 6.0)]),
    ];
    reaction_vs_load(&path, &sparse).unwrap();
    assert_texts(&read_svg(&path), &["empty", "nan", "single"]);

    let path = dir.join("nothing.svg");
    reaction_vs_load(&path, &[]).unwrap();
    assert_texts(&read_svg(&path), &["no data", "reaction time (ms)"]);
}

#[test]
fn failed_stops_have_axis_counts_and_conditions() {
    let dir = temp_dir("stops");
    let path = dir.join("stops.svg");
    let conditions = vec![
        ("hard-wired control".to_string(), 3),
        ("reactive".to_string(), 4),
        ("standard".to_string(), 17),
    ];
    failed_stops(&path, &conditions).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "failed stops (broken eggs)",
            "hard-wired control",
            "reactive",
            "standard",
            "17",
        ],
    );

    let path = dir.join("zero.svg");
    failed_stops(&path, &[("control".to_string(), 0)]).unwrap();
    assert_texts(&read_svg(&path), &["control", "0"]);

    let path = dir.join("nothing.svg");
    failed_stops(&path, &[]).unwrap();
    assert_texts(&read_svg(&path), &["no data", "failed stops (broken eggs)"]);
}

#[test]
fn event_times_have_axis_legend_and_conditions() {
    let dir = temp_dir("events");
    let path = dir.join("events.svg");
    let conditions = vec![
        (
            "reactive".to_string(),
            spread(400.0, 200.0, 40),
            spread(410.0, 200.0, 40),
        ),
        (
            "standard".to_string(),
            spread(400.0, 200.0, 40),
            spread(520.0, 220.0, 40),
        ),
    ];
    event_times(&path, &conditions).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "time since the arm began moving (ms)",
            "button press",
            "stopping action (arrival)",
            "reactive",
            "standard",
        ],
    );

    let path = dir.join("sparse.svg");
    let sparse = vec![
        ("no stops".to_string(), spread(300.0, 50.0, 5), vec![]),
        ("nan".to_string(), vec![f64::NAN], vec![f64::NAN, 250.0]),
    ];
    event_times(&path, &sparse).unwrap();
    assert_texts(&read_svg(&path), &["no button presses", "nan"]);

    let path = dir.join("nothing.svg");
    event_times(&path, &[]).unwrap();
    assert_texts(
        &read_svg(&path),
        &["no data", "time since the arm began moving (ms)"],
    );
}

#[test]
fn unwritable_paths_are_errors() {
    let missing = temp_dir("unwritable")
        .join("no-such-dir")
        .join("figure.svg");
    let (loads, series) = sample_series();
    let io = |r: horde::error::Result<()>| match r {
        Err(Error::Io { path, .. }) => assert_eq!(path, missing),
        other => panic!("expected an I/O error, got {other:?}"),
    };
    io(reward_boxplots(&missing, &loads, &series));
    io(reaction_vs_load(&missing, &[]));
    io(failed_stops(&missing, &[("control".to_string(), 1)]));
    io(event_times(&missing, &[]));
    io(prediction_traces(&missing, &[]));
    io(error_over_time(&missing, &[], 10));
    assert!(!missing.exists());
}

#[test]
fn box_stats_use_tukey_whiskers() {
    let st = BoxStats::of(&[1.0, 2.0, 3.0, 4.0, 5.0, f64::NAN, 100.0]).unwrap();
    assert_eq!(st.n, 6);
    assert_eq!(st.median, 3.5);
    assert_eq!((st.q1, st.q3), (2.25, 4.75));
    assert_eq!((st.low, st.high), (1.0, 5.0));
    assert_eq!(st.outliers, vec![100.0]);
    assert_eq!(BoxStats::of(&[]), None);
    assert_eq!(BoxStats::of(&[f64::NAN, f64::NEG_INFINITY]), None);
    let one = BoxStats::of(&[7.0]).unwrap();
    assert_eq!(
        (one.low, one.q1, one.median, one.q3, one.high),
        (7.0, 7.0, 7.0, 7.0, 7.0)
    );
}

/// Polylines drawn in `colour` (`#RRGGBB`), legend swatches included.
fn polylines(svg: &str, colour: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .filter(|p| p.contains(&format!("stroke=\"{colour}\"")))
        .count()
}

#[test]
fn prediction_traces_have_a_panel_per_demon_and_break_at_gaps() {
    let dir = temp_dir("traces");
    let window = 100..160u64;
    let returns = |shift: f64| -> Vec<f64> {
        window
            .clone()
            .map(|r| {
                if r >= 150 {
                    f64::NAN
                } else {
                    (r as f64 * 0.1 + shift).sin()
                }
            })
            .collect()
    };
    // Predicted on every row but 120..125 (skipped for a missing reading).
    let rows: Vec<u64> = window.clone().filter(|r| !(120..125).contains(r)).collect();
    let traces = vec![
        Trace {
            id: 0,
            name: "temp at gamma 0".to_string(),
            gamma: 0.0,
            predictions: rows.iter().map(|&r| (r as f64 * 0.1).cos()).collect(),
            rows: rows.clone(),
            window: window.clone(),
            returns: returns(0.0),
        },
        Trace {
            id: 5,
            name: "temp at gamma 0.9875".to_string(),
            gamma: 0.9875,
            predictions: rows.iter().map(|_| f64::NAN).collect(),
            rows,
            window: window.clone(),
            returns: returns(1.0),
        },
    ];
    let path = dir.join("predictions.svg");
    prediction_traces(&path, &traces).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "Predictions against the ideal returns",
            "prediction",
            "ideal return, computed from the log",
            "temp at gamma 0",
            "temp at gamma 0.9875",
            "log row",
        ],
    );
    // The legend, then the first demon's predictions in two runs around the
    // skipped rows; the second's are all NaN. Each return ends at row 150.
    assert_eq!(polylines(&svg, "#0072B2"), 1 + 2);
    assert_eq!(polylines(&svg, "#5A5A5A"), 1 + 2);

    let path = dir.join("none.svg");
    prediction_traces(&path, &[]).unwrap();
    assert_texts(&read_svg(&path), &["no data"]);
}

#[test]
fn error_over_time_has_a_line_per_timescale_and_the_mean_guide() {
    let dir = temp_dir("error");
    let series = vec![
        (
            "gamma 0, 1 row".to_string(),
            vec![(5.0, 0.8), (15.0, 0.5), (25.0, 0.4)],
        ),
        (
            "gamma 0.9, 10 rows".to_string(),
            vec![(5.0, 2.5), (15.0, f64::NAN), (25.0, 0.9)],
        ),
    ];
    let path = dir.join("error.svg");
    error_over_time(&path, &series, 30).unwrap();
    let svg = read_svg(&path);
    assert_texts(
        &svg,
        &[
            "Normalised RMSE of each timescale over the log",
            "gamma 0, 1 row",
            "gamma 0.9, 10 rows",
            "1: predicting the mean return",
            "RMSE / sd of the ideal return",
            "log row",
        ],
    );
    let path = dir.join("none.svg");
    error_over_time(&path, &[("gamma 0".to_string(), vec![(1.0, f64::NAN)])], 0).unwrap();
    assert_texts(&read_svg(&path), &["no data", "gamma 0"]);
}
