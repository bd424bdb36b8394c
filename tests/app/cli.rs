//! The command line: a damaged checkpoint or bad input ends with an error that
//! names the problem and a non-zero exit, never a panic, and what was saved
//! before still loads.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn horde(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_horde"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the binary runs")
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("horde-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "exit status {:?}", out.status);
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

fn learn(extra: &[&str]) -> Output {
    let mut args = vec!["learn", "--demons", "240", "--steps", "20"];
    args.extend_from_slice(extra);
    horde(&args)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_truncated_or_flipped_checkpoint_is_refused_by_name_and_the_previous_one_still_loads() {
    let d = dir();
    let good = d.join("good.ckpt");
    assert!(learn(&["--save", s(&good)]).status.success());
    let bytes = std::fs::read(&good).unwrap();

    let truncated = d.join("truncated.ckpt");
    std::fs::write(&truncated, &bytes[..bytes.len() - 1]).unwrap();
    refused(
        &learn(&["--load", s(&truncated)]),
        &[s(&truncated), "truncated"],
    );

    let flipped = d.join("flipped.ckpt");
    let mut b = bytes.clone();
    let k = b.len() - 7;
    b[k] ^= 0x01;
    std::fs::write(&flipped, b).unwrap();
    refused(&learn(&["--load", s(&flipped)]), &[s(&flipped), "checksum"]);

    let out = learn(&["--load", s(&good)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("40 steps in all"));
}

#[test]
fn bad_input_is_named_not_panicked_on() {
    refused(
        &horde(&["stop", "--schedule", "sometimes"]),
        &["schedule", "sometimes"],
    );
    refused(
        &horde(&["learn", "--demons-file", "demons/missing.toml"]),
        &["--demons-file", "demons/missing.toml"],
    );
    refused(
        &horde(&["bench", "--method", "magic"]),
        &["--method", "magic"],
    );
    let d = dir();
    let bad = d.join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"x\"\nsensors = 2\n[features]\ntilings = 0\ngroups = []\n[[demons]]\n",
    )
    .unwrap();
    refused(&horde(&["learn", "--demons-file", s(&bad)]), &[s(&bad)]);
}

#[test]
fn out_of_range_values_are_refused_by_the_binary_with_the_argument_named_and_a_usage_exit() {
    let cases: &[(&[&str], &[&str])] = &[
        (&["bench", "--demons", "0"], &["--demons", "at least 1"]),
        (&["soak", "--steps", "-1"], &["--steps", "'-1'"]),
        (&["learn", "--steps", "-1"], &["--steps", "'-1'"]),
        (&["soak", "--threads", "0"], &["--threads", "at least 1"]),
        (&["learn", "--threads", "0"], &["--threads", "at least 1"]),
        (&["stop", "--trials", "0"], &["--trials", "at least 1"]),
        (
            &["bench", "--method", "direct", "--threshold", "NaN"],
            &["--threshold", "NaN"],
        ),
        (&["calibrate", "--targets", "5,NaN"], &["--targets", "NaN"]),
        (&["calibrate", "--targets", "inf"], &["--targets", "inf"]),
        (
            &["learn", "--demons-file", "no/such/demons.toml"],
            &["--demons-file", "no/such/demons.toml"],
        ),
        (
            &["learn", "--load", "no/such.ckpt"],
            &["--load", "no/such.ckpt"],
        ),
        (
            &["soak", "--demons", "99999999999999"],
            &["--demons", "GiB"],
        ),
        (&["soak", "--bogus"], &["--bogus"]),
        (&["sail"], &["sail"]),
        (&[], &["<COMMAND>"]),
    ];
    for (args, needles) in cases {
        let out = horde(args);
        refused(&out, needles);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: a usage error exits with 2"
        );
        assert!(out.stdout.is_empty(), "{args:?}: nothing ran");
    }
}

#[test]
fn learn_finds_the_built_in_presets_from_any_directory() {
    let elsewhere = dir().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    for args in [
        &["learn", "--demons", "120", "--steps", "5"][..],
        &[
            "learn",
            "--demons-file",
            "weather",
            "--demons",
            "20",
            "--steps",
            "5",
        ][..],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_horde"))
            .args(args)
            .current_dir(&elsewhere)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
    }
    // A path that is neither a file nor a built-in preset is named.
    let out = horde(&["learn", "--demons-file", "demons/nope.toml", "--steps", "5"]);
    refused(&out, &["demons/nope.toml"]);
}
