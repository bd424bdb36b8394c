//! `horde learn --data` and `horde evaluate` on the recorded weather log:
//! a run resumed from a checkpoint continues bit for bit, the predictions
//! file and the evaluation are what the commands say, and bad files or
//! arguments end with a message naming them, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const LOG: &str = "data/ewr_weather_2013.csv";
const PRESET: &str = "demons/weather.toml";

fn horde(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_horde"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("horde-data-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(out: Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    // Piped: no progress bar, nothing on stderr.
    assert!(err.is_empty(), "stderr: {err}");
    String::from_utf8(out.stdout).unwrap()
}

fn refused(out: &Output, code: i32, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

fn learn(extra: &[&str]) -> Output {
    let mut args = vec!["learn", "--demons-file", PRESET, "--data", LOG];
    args.extend_from_slice(extra);
    horde(&args)
}

/// The lines of a predictions file after the header, from row `from` on.
fn lines_from(path: &Path, from: u64) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.split(',').next().unwrap().parse::<u64>().unwrap() >= from)
        .map(String::from)
        .collect()
}

#[test]
fn learning_a_log_resumed_from_a_checkpoint_continues_bit_for_bit() {
    let d = dir("resume");
    let (whole, whole_ckpt) = (d.join("whole.csv"), d.join("whole.ckpt"));
    let out = ok(learn(&[
        "--predictions",
        s(&whole),
        "--save",
        s(&whole_ckpt),
    ]));
    assert!(out.contains(&format!("8703 rows of {LOG}")), "{out}");
    assert!(out.contains("937 observations skipped"), "{out}");

    let (first, half) = (d.join("first.csv"), d.join("half.ckpt"));
    let out = ok(learn(&[
        "--steps",
        "4000",
        "--predictions",
        s(&first),
        "--save",
        s(&half),
    ]));
    assert!(out.contains(&format!("4000 rows of {LOG}")), "{out}");
    let (second, end) = (d.join("second.csv"), d.join("end.ckpt"));
    let out = ok(learn(&[
        "--load",
        s(&half),
        "--predictions",
        s(&second),
        "--save",
        s(&end),
    ]));
    assert!(out.contains(&format!("4703 rows of {LOG}")), "{out}");

    assert_eq!(
        std::fs::read(&whole_ckpt).unwrap(),
        std::fs::read(&end).unwrap(),
        "the resumed horde's checkpoint differs from the uninterrupted one's"
    );
    let resumed = lines_from(&second, 0);
    assert_eq!(resumed, lines_from(&whole, 4000));
    assert!(resumed.len() > 4000, "{} rows", resumed.len());
    let mut both = lines_from(&first, 0);
    both.extend(resumed);
    assert_eq!(both, lines_from(&whole, 0));
}

#[test]
fn chosen_demons_every_k_rows_and_the_evaluation_of_them() {
    let d = dir("evaluate");
    let p = d.join("p.csv");
    let out = ok(learn(&[
        "--predictions",
        s(&p),
        "--predict",
        "temp at*,rain*,0",
        "--every",
        "5",
    ]));
    assert!(out.contains("predictions of 14 demons"), "{out}");
    let text = std::fs::read_to_string(&p).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("row,0: temp at gamma 0,1: temp at gamma 0.5,"),
        "{header}"
    );
    assert!(header.contains(",42: rain at gamma 0,"), "{header}");
    assert!(text.lines().skip(1).all(|l| {
        let row: u64 = l.split(',').next().unwrap().parse().unwrap();
        row.is_multiple_of(5) && l.split(',').count() == 15
    }));

    let figures = d.join("figures");
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "evaluate",
            "--demons-file",
            PRESET,
            "--data",
            LOG,
            "--predictions",
            s(&p),
        ];
        args.extend_from_slice(extra);
        horde(&args)
    };
    let table = ok(eval(&["--figures", s(&figures), "--window", "3600..4100"]));
    let rows: Vec<&str> = table.lines().collect();
    assert!(rows[0].starts_with("gamma"), "{table}");
    assert!(
        rows[1].starts_with("0 ") && rows[7].starts_with("0.9875 "),
        "{table}"
    );
    assert!(table.contains("of 14 demons over 8703 log rows"), "{table}");
    for f in ["predictions.svg", "error.svg"] {
        let svg = std::fs::read_to_string(figures.join(f)).unwrap();
        assert!(
            svg.contains("<svg") && svg.trim_end().ends_with("</svg>"),
            "{f}"
        );
    }
    let svg = std::fs::read_to_string(figures.join("predictions.svg")).unwrap();
    assert!(
        svg.contains("temp at gamma 0.9875"),
        "the longest timescale is traced"
    );

    let json: serde_json::Value = serde_json::from_str(&ok(eval(&["--json"]))).unwrap();
    assert_eq!(json["rows"], 8703);
    assert_eq!(json["timescales"].as_array().unwrap().len(), 7);
    assert_eq!(json["demons"].as_array().unwrap().len(), 14);
    for t in json["timescales"].as_array().unwrap() {
        for field in ["first_tenth", "last_tenth", "whole"] {
            assert!(t[field].as_f64().is_some_and(f64::is_finite), "{t}");
        }
    }
    // The next hour's temperature, to about a quarter of its spread.
    let next_hour = &json["demons"][0];
    assert_eq!(next_hour["name"], "temp at gamma 0");
    assert!(next_hour["nrmse"].as_f64().unwrap() < 0.3, "{next_hour}");
}

#[test]
fn bad_logs_files_and_arguments_are_named_not_panicked_on() {
    let d = dir("bad");
    let missing = d.join("missing.csv");
    std::fs::write(&missing, "hour,temp\n1,40\n").unwrap();
    refused(
        &horde(&["learn", "--demons-file", PRESET, "--data", s(&missing)]),
        1,
        &[&format!("{}:1:", s(&missing)), "no column 'dewp'"],
    );
    let ragged = d.join("ragged.csv");
    let mut text = std::fs::read_to_string(LOG).unwrap()[..2000].to_string();
    text.truncate(text.rfind('\n').unwrap() + 1);
    text += "99,1,2\n";
    std::fs::write(&ragged, &text).unwrap();
    let line = text.lines().count();
    refused(
        &horde(&["learn", "--demons-file", PRESET, "--data", s(&ragged)]),
        1,
        &[&format!("{}:{line}:", s(&ragged)), "3 cells"],
    );
    let strict = d.join("strict.toml");
    let preset = std::fs::read_to_string(PRESET).unwrap();
    std::fs::write(&strict, preset.replace("sensor_policy = \"skip\"\n", "")).unwrap();
    refused(
        &horde(&["learn", "--demons-file", s(&strict), "--data", LOG]),
        1,
        &[
            &format!("{LOG}:13:"),
            "sensor 'pressure' reads NaN",
            "sensor_policy",
        ],
    );

    let usage: &[(&[&str], &[&str])] = &[
        (
            &["learn", "--predictions", "p.csv"],
            &["--predictions", "needs --data"],
        ),
        (
            &["learn", "--demons-file", PRESET, "--data", "no/such.csv"],
            &["--data", "no/such.csv"],
        ),
        (
            &[
                "learn",
                "--demons-file",
                PRESET,
                "--data",
                LOG,
                "--predictions",
                "/tmp/p.csv",
                "--predict",
                "tmp*",
            ],
            &["--predict", "'tmp*' selects none"],
        ),
        (
            &[
                "learn",
                "--demons-file",
                PRESET,
                "--data",
                LOG,
                "--predictions",
                "/tmp/p.csv",
                "--every",
                "0",
            ],
            &["--every", "at least 1"],
        ),
        (
            &[
                "learn",
                "--demons-file",
                PRESET,
                "--data",
                LOG,
                "--every",
                "3",
            ],
            &["--every", "with --predictions only"],
        ),
        (
            &[
                "evaluate",
                "--demons-file",
                PRESET,
                "--data",
                LOG,
                "--predictions",
                LOG,
                "--window",
                "9..3",
            ],
            &["--window", "'9..3'"],
        ),
        (
            &["evaluate", "--demons-file", PRESET, "--data", LOG],
            &["--predictions"],
        ),
    ];
    for (args, needles) in usage {
        let out = horde(args);
        refused(&out, 2, needles);
        assert!(out.stdout.is_empty(), "{args:?}: nothing ran");
    }

    // A predictions file of another preset is refused by column.
    let p = d.join("p.csv");
    std::fs::write(&p, "row,0: angle at gamma 0\n0,1\n").unwrap();
    refused(
        &horde(&[
            "evaluate",
            "--demons-file",
            PRESET,
            "--data",
            LOG,
            "--predictions",
            s(&p),
        ]),
        1,
        &[
            &format!("{}:1:", s(&p)),
            "'angle at gamma 0' there but 'temp at gamma 0' here",
        ],
    );
    // The log is not a predictions file.
    refused(
        &horde(&[
            "evaluate",
            "--demons-file",
            PRESET,
            "--data",
            LOG,
            "--predictions",
            LOG,
        ]),
        1,
        &[&format!("{LOG}:1:"), "not a predictions file"],
    );
}
