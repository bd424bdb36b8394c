//! Recorded logs: ideal returns against closed forms, a demon on a constant
//! cumulant converging to c / (1 - gamma), the evaluation against a
//! brute-force sum, the sensor policy on missing readings, and malformed
//! logs and predictions files refused with the file and the line.

use std::path::PathBuf;

use horde::Horde;
use horde::data::{
    EvaluationOptions, LogColumns, PredictionReader, PredictionWriter, SensorLog, evaluate,
    ideal_returns, learn_from_log,
};
use horde::horde::DemonId;
use horde::preset::Preset;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("horde-data-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn log_from(text: &str, columns: &LogColumns) -> horde::Result<SensorLog> {
    SensorLog::from_reader("test.csv", std::io::Cursor::new(text.to_string()), columns)
}

fn names(list: &[&str]) -> LogColumns {
    LogColumns::Named(list.iter().map(|s| s.to_string()).collect())
}

/// Every row of a log, or the first error.
fn read_all(log: &mut SensorLog) -> horde::Result<Vec<Vec<f64>>> {
    let mut rows = Vec::new();
    let mut row = Vec::new();
    while log.read(&mut row)? {
        rows.push(row.clone());
    }
    Ok(rows)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

#[test]
fn ideal_returns_match_the_closed_form_of_a_geometric_stream() {
    // r_t = a^t, so G_t = sum_{k<n} gamma^k a^{t+k+1} = a^{t+1} (1 - (gamma a)^n) / (1 - gamma a),
    // with n = T - 1 - t rewards after row t.
    let (a, gamma, rows) = (0.8f64, 0.9f64, 12usize);
    let rewards: Vec<f64> = (0..rows).map(|t| a.powi(t as i32)).collect();
    let closed = |t: usize, n: usize| {
        a.powi(t as i32 + 1) * (1.0 - (gamma * a).powi(n as i32)) / (1.0 - gamma * a)
    };

    let mut all = rewards.clone();
    ideal_returns(&mut all, gamma, 1.0);
    for (t, g) in all.iter().enumerate() {
        assert!(close(*g, closed(t, rows - 1 - t)), "row {t}: {g}");
    }

    // Scored only where at most 1% of the weight, gamma^n, is cut off.
    let mut scored = rewards.clone();
    ideal_returns(&mut scored, gamma, 0.01);
    let need = (0.01f64.ln() / gamma.ln()).ceil() as usize; // 44 rewards
    assert!(rows < need);
    assert!(scored.iter().all(|g| g.is_nan()), "{scored:?}");
    let mut long: Vec<f64> = (0..60).map(|t| a.powi(t)).collect();
    ideal_returns(&mut long, gamma, 0.01);
    for (t, g) in long.iter().enumerate() {
        let n = 59 - t;
        if n >= need {
            assert!(close(*g, closed(t, n)), "row {t}: {g}");
        } else {
            assert!(g.is_nan(), "row {t} has {n} rewards: {g}");
        }
    }
}

#[test]
fn a_missing_reward_cuts_the_returns_before_it_and_gamma_zero_is_the_next_reward() {
    let gamma = 0.5;
    let mut v = vec![1.0, 2.0, 3.0, f64::NAN, 5.0, 6.0, 7.0];
    ideal_returns(&mut v, gamma, 1.0);
    // Before the gap: G_0 = r_1 + gamma r_2, G_1 = r_2, G_2 = 0 (no reward known).
    assert_eq!(v[0], 2.0 + 0.5 * 3.0);
    assert_eq!(v[1], 3.0);
    assert_eq!(v[2], 0.0);
    // Row 3's return starts after the gap: r_4 + gamma r_5 + gamma^2 r_6.
    assert_eq!(v[3], 5.0 + 0.5 * 6.0 + 0.25 * 7.0);
    assert_eq!(v[6], 0.0);
    let mut strict = vec![1.0, 2.0, 3.0, f64::NAN, 5.0, 6.0, 7.0];
    ideal_returns(&mut strict, gamma, 0.25);
    // Scored with n >= 2 rewards (0.5^2 <= 0.25).
    let scored: Vec<bool> = strict.iter().map(|g| g.is_finite()).collect();
    assert_eq!(scored, [true, false, false, true, true, false, false]);

    let mut next = vec![4.0, 3.0, 2.0, 1.0];
    ideal_returns(&mut next, 0.0, 0.01);
    assert_eq!(next[..3], [3.0, 2.0, 1.0]);
    assert!(next[3].is_nan());
}

const CONSTANT: &str = r#"
name = "constant"
sensors = ["x"]

[features]
tilings = 4
bias = true
groups = [{ sensors = "x", lo = -1.0, hi = 1.0, tiles = 6 }]

[[demons]]
name = "two at gamma {gamma}"
cumulant = "constant"
value = 2.0
gamma = [0.0, 0.5, 0.9]
lambda = 0.9
step_size = { per_active = 0.5 }
"#;

/// A log of one sensor spread evenly over [-1, 1) (a golden-ratio sequence).
fn spread_log(rows: usize) -> String {
    let mut text = String::from("x\n");
    for t in 0..rows {
        text += &format!("{}\n", (t as f64 * 0.618_033_988_75).fract() * 2.0 - 1.0);
    }
    text
}

fn horde_of(preset: &Preset) -> Horde {
    let mut b = Horde::builder(preset.tile_coder()).sensor_policy(preset.sensor_policy);
    for spec in preset.demons(preset.len()) {
        b.add(spec).unwrap();
    }
    b.build().unwrap()
}

#[test]
fn a_demon_on_a_constant_cumulant_converges_to_c_over_one_minus_gamma() {
    let preset = Preset::parse("constant.toml", CONSTANT).unwrap();
    let mut h = horde_of(&preset);
    let rows = 20_000;
    let mut log = log_from(&spread_log(rows), &LogColumns::of(&preset)).unwrap();
    // The largest relative error over each tenth of the log, per demon.
    let mut worst = vec![[0.0f64; 10]; 3];
    let taken = learn_from_log(&mut h, &mut log, None, |v, row| {
        for (k, gamma) in [0.0, 0.5, 0.9].into_iter().enumerate() {
            let want = 2.0 / (1.0 - gamma);
            let e = &mut worst[k][row.row as usize * 10 / rows];
            *e = e.max((v[k] - want).abs() / want);
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(taken, rows as u64);
    assert_eq!(
        (h.observations(), h.steps()),
        (rows as u64, rows as u64 - 1)
    );
    for (k, w) in worst.iter().enumerate() {
        assert!(w[9] < 1e-4, "demon {k}: {w:?}");
        assert!(w[9] < w[0] * 1e-3, "demon {k}: {w:?}");
    }
}

const TWO_SENSORS: &str = r#"
name = "two"
sensors = ["a", "b"]

[features]
tilings = 4
bias = true
groups = [{ sensors = "all", lo = -1.0, hi = 1.0, tiles = 4 }]

[[demons]]
name = "{sensor} at gamma {gamma}"
cumulant = "sensor"
sensor = "all"
gamma = [0.0, 0.6, 0.8]
lambda = 0.9
step_size = { per_active = 0.2 }
"#;

#[test]
fn the_evaluation_matches_a_brute_force_sum_over_the_log() {
    let d = dir("brute");
    let preset = Preset::parse("two.toml", TWO_SENSORS).unwrap();
    // A log with a time column the horde does not read, and gaps in b.
    let mut text = String::from("time,b,a\n");
    for t in 0..400 {
        let a = (t as f64 * 0.21).sin();
        let b = if t % 97 == 13 {
            String::new()
        } else {
            format!("{}", (t as f64 * 0.05).cos())
        };
        text += &format!("{t},{b},{a}\n");
    }
    let log_path = d.join("log.csv");
    std::fs::write(&log_path, &text).unwrap();
    let columns = LogColumns::of(&preset);
    let rows = read_all(&mut SensorLog::open(&log_path, &columns).unwrap()).unwrap();

    // Under the reject policy the first gap is refused, naming line and sensor.
    let mut strict = horde_of(&preset);
    let mut log = SensorLog::open(&log_path, &columns).unwrap();
    let e = learn_from_log(&mut strict, &mut log, None, |_, _| Ok(()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("log.csv:15:") && e.contains("sensor 'b'"), "{e}");

    let preset = Preset::parse(
        "two.toml",
        &TWO_SENSORS.replace(
            "sensors = [\"a\", \"b\"]",
            "sensors = [\"a\", \"b\"]\nsensor_policy = \"skip\"",
        ),
    )
    .unwrap();
    let mut h = horde_of(&preset);
    let pred_path = d.join("predictions.csv");
    let ids: Vec<DemonId> = h.ids().collect();
    let mut w = PredictionWriter::create(&pred_path, &h, &ids, 3).unwrap();
    let mut log = SensorLog::open(&log_path, &columns).unwrap();
    learn_from_log(&mut h, &mut log, None, |v, row| w.record(row, v)).unwrap();
    w.finish().unwrap();
    assert_eq!(h.skipped_observations(), 4);

    let mut log = SensorLog::open(&log_path, &columns).unwrap();
    let mut reader = PredictionReader::open(&pred_path).unwrap();
    let specs = preset.demons(preset.len());
    let e = evaluate(&specs, &mut log, &mut reader, &EvaluationOptions::default()).unwrap();
    assert_eq!(e.rows, 400);
    assert!(e.skipped.is_empty());

    // Brute force: G_t = sum_k gamma^k c(row t+k+1), scored while gamma^n <= 0.01.
    let mut predicted = Vec::new();
    let mut reader = PredictionReader::open(&pred_path).unwrap();
    let mut values = Vec::new();
    while let Some(row) = reader.read(&mut values).unwrap() {
        assert!(row.is_multiple_of(3));
        assert!(
            rows[row as usize].iter().all(|v| v.is_finite()),
            "row {row} was skipped"
        );
        predicted.push((row as usize, values.clone()));
    }
    assert_eq!(e.predicted_rows as usize, predicted.len());
    for (column, spec) in specs.iter().enumerate() {
        let gamma = spec.question.continuation.constant().unwrap();
        let sensor = match spec.question.cumulant {
            horde::question::Cumulant::Sensor(k) => k,
            _ => unreachable!(),
        };
        let ret = |t: usize| {
            let (mut g, mut w) = (0.0, 1.0);
            for r in &rows[t + 1..] {
                if !r[sensor].is_finite() {
                    break;
                }
                g += w * r[sensor];
                w *= gamma;
            }
            (w <= 0.01).then_some(g)
        };
        let returns: Vec<f64> = (0..rows.len()).filter_map(ret).collect();
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        let sd =
            (returns.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / returns.len() as f64).sqrt();
        let errors: Vec<f64> = predicted
            .iter()
            .filter_map(|(t, v)| ret(*t).map(|g| v[column] - g))
            .collect();
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        let got = &e.demons[column];
        assert_eq!(got.scored as usize, errors.len(), "{}", spec.name);
        assert!((got.return_sd - sd).abs() < 1e-9 * sd, "{}", spec.name);
        assert!(
            (got.rmse.unwrap() - rmse).abs() < 1e-9 * rmse,
            "{}",
            spec.name
        );
        assert!(
            (got.nrmse.unwrap() - rmse / sd).abs() < 1e-9,
            "{}",
            spec.name
        );
    }
    let t = &e.timescales[0];
    assert_eq!((t.gamma, t.demons, t.constant_returns), (0.0, 2, 0));
    assert!(t.whole.unwrap() < t.first_tenth.unwrap(), "{t:?}");
    assert_eq!(e.traces.len(), 3);
}

#[test]
fn malformed_logs_are_refused_with_the_file_and_the_line() {
    let cols = names(&["a", "b"]);
    let error = |text: &str, cols: &LogColumns| -> String {
        match log_from(text, cols).and_then(|mut log| read_all(&mut log)) {
            Ok(rows) => panic!("accepted {text:?} as {rows:?}"),
            Err(e) => e.to_string(),
        }
    };
    let cases: &[(&str, &[&str])] = &[
        ("a,c\n1,2\n", &["test.csv:1:", "no column 'b'", "a, c"]),
        ("", &["test.csv:1:", "no header row"]),
        ("a,b,a\n1,2,3\n", &["test.csv:1:", "'a' appears twice"]),
        (
            "a,b\n1,2\n3,x2\n",
            &["test.csv:3:", "sensor 'b'", "'x2'", "not a number"],
        ),
        (
            "a,b\n1,2\n3\n",
            &["test.csv:3:", "has 1 cell,", "header 2 cells"],
        ),
        ("a,b\n1,2\n3,4,5\n", &["test.csv:3:", "3 cells"]),
        ("a,b\n1,2\n\"3,4\n", &["test.csv:3:"]),
    ];
    for (text, needles) in cases {
        let e = error(text, &cols);
        for n in *needles {
            assert!(e.contains(n), "{text:?}: '{n}' not in: {e}");
        }
    }
    let e = error("a,b\n1,2\n", &LogColumns::First(3));
    assert!(e.contains("first 3 columns") && e.contains("has 2"), "{e}");

    // Missing readings are NaN; numbers may be spaced; other columns may hold text.
    let mut log = log_from("when,a,b\nmonday, 1.5 ,\ntuesday,NA,-2e3\n", &cols).unwrap();
    let rows = read_all(&mut log).unwrap();
    assert_eq!(rows[0][0], 1.5);
    assert!(rows[0][1].is_nan() && rows[1][0].is_nan());
    assert_eq!(rows[1][1], -2000.0);
    assert_eq!(log.sensors(), ["a", "b"]);
}

#[test]
fn predictions_files_that_do_not_fit_are_refused_with_the_file_and_the_line() {
    let d = dir("predictions");
    let preset = Preset::parse("two.toml", TWO_SENSORS).unwrap();
    let specs = preset.demons(preset.len());
    let log_path = d.join("log.csv");
    std::fs::write(&log_path, "a,b\n0.1,0.2\n0.3,0.4\n0.5,0.6\n").unwrap();
    let run = |text: &str| -> String {
        let p = d.join("p.csv");
        std::fs::write(&p, text).unwrap();
        let result = PredictionReader::open(&p).and_then(|mut reader| {
            let mut log = SensorLog::open(&log_path, &LogColumns::of(&preset))?;
            evaluate(&specs, &mut log, &mut reader, &EvaluationOptions::default())
        });
        match result {
            Ok(e) => panic!("accepted {text:?}: {e:?}"),
            Err(e) => e.to_string(),
        }
    };
    let cases: &[(&str, &[&str])] = &[
        ("step,0: a at gamma 0\n", &["p.csv:1:", "not 'row'"]),
        ("row,a at gamma 0\n", &["p.csv:1:", "column 2", "ID: NAME"]),
        (
            "row,0: b at gamma 0\n",
            &["p.csv:1:", "'b at gamma 0' there but 'a at gamma 0' here"],
        ),
        (
            "row,9: a at gamma 0\n",
            &["p.csv:1:", "demon 9 is not among the 6"],
        ),
        (
            "row,0: a at gamma 0\n0,1\n7,1\n",
            &["p.csv:3:", "row 7 is past the log's 3 rows"],
        ),
        (
            "row,0: a at gamma 0\n1,1\n1,1\n",
            &["p.csv:3:", "row 1 does not come after row 1"],
        ),
        (
            "row,0: a at gamma 0\n0,one\n",
            &["p.csv:2:", "demon 0", "'one'"],
        ),
        (
            "row,0: a at gamma 0\n-1,1\n",
            &["p.csv:2:", "'-1' is not a row index"],
        ),
        ("row,0: a at gamma 0\n0,1,2\n", &["p.csv:2:", "3 cells"]),
    ];
    for (text, needles) in cases {
        let e = run(text);
        for n in *needles {
            assert!(e.contains(n), "{text:?}: '{n}' not in: {e}");
        }
    }
}

#[test]
fn a_resumed_pass_skips_the_rows_the_checkpoint_took_in_and_a_short_log_is_refused() {
    let d = dir("resume");
    let preset = Preset::parse("constant.toml", CONSTANT).unwrap();
    let cols = LogColumns::of(&preset);
    let mut whole = horde_of(&preset);
    let mut rows = Vec::new();
    learn_from_log(
        &mut whole,
        &mut log_from(&spread_log(50), &cols).unwrap(),
        None,
        |_, r| {
            rows.push(r.row);
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(rows, (0..50).collect::<Vec<u64>>());

    let mut first = horde_of(&preset);
    let n = learn_from_log(
        &mut first,
        &mut log_from(&spread_log(50), &cols).unwrap(),
        Some(20),
        |_, _| Ok(()),
    )
    .unwrap();
    assert_eq!(n, 20);
    let ckpt = d.join("a.ckpt");
    first.save_checkpoint(&ckpt).unwrap();
    let mut resumed = horde_of(&preset);
    resumed.load_checkpoint(&ckpt).unwrap();
    let mut rows = Vec::new();
    learn_from_log(
        &mut resumed,
        &mut log_from(&spread_log(50), &cols).unwrap(),
        None,
        |_, r| {
            rows.push(r.row);
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(rows, (20..50).collect::<Vec<u64>>());
    for k in 0..whole.len() {
        assert_eq!(
            whole.prediction(whole.id(k).unwrap()).unwrap().to_bits(),
            resumed
                .prediction(resumed.id(k).unwrap())
                .unwrap()
                .to_bits()
        );
    }

    let mut again = horde_of(&preset);
    again.load_checkpoint(&ckpt).unwrap();
    let e = learn_from_log(
        &mut again,
        &mut log_from(&spread_log(10), &cols).unwrap(),
        None,
        |_, _| Ok(()),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("test.csv:11:") && e.contains("only 10 rows"),
        "{e}"
    );
}
