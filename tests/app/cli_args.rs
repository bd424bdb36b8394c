//! No panic is reachable from the command line: thousands of random and
//! mutated argument vectors go through the binary's own parsing and
//! validation, in-process, and each is either accepted or refused with an
//! `Error::Argument` naming an argument the vector holds.

use std::ffi::OsString;
use std::panic::{AssertUnwindSafe, catch_unwind};

use horde::Error;
use horde::cli::{Parsed, parse};

use proptest::prelude::*;

use crate::common::{Draw, Lcg, Tape};

const COMMANDS: [&str; 9] = [
    "bench",
    "stop",
    "impact",
    "reproduce",
    "merge",
    "calibrate",
    "learn",
    "evaluate",
    "soak",
];

/// The options a command cannot run without.
fn required(command: &str) -> &'static [&'static str] {
    match command {
        "evaluate" => &["--data", "--demons-file", "--predictions"],
        _ => &[],
    }
}

fn flags(command: &str) -> &'static [&'static str] {
    match command {
        "bench" => &[
            "--demons",
            "--steps",
            "--warmup",
            "--threads",
            "--seed",
            "--baseline-steps",
            "--method",
            "--threshold",
            "--json",
            "--sweep",
        ],
        "stop" | "impact" => &[
            "--schedule",
            "--demons",
            "--scale",
            "--demons-file",
            "--trials",
            "--episodes",
            "--seed",
            "--threads",
            "--json",
        ],
        "reproduce" => &[
            "--out",
            "--paper",
            "--full",
            "--reward-from",
            "--seed",
            "--resume",
            "--shard",
            "--calibrate-only",
            "--quiet",
        ],
        "merge" => &["--out"],
        "calibrate" => &["--targets", "--threads", "--demons-file", "--json"],
        "learn" => &[
            "--demons-file",
            "--demons",
            "--scale",
            "--steps",
            "--load",
            "--save",
            "--seed",
            "--threads",
            "--data",
            "--predictions",
            "--predict",
            "--every",
        ],
        "evaluate" => &[
            "--data",
            "--demons-file",
            "--demons",
            "--predictions",
            "--figures",
            "--show",
            "--window",
            "--json",
        ],
        _ => &[
            "--steps",
            "--demons",
            "--every",
            "--checkpoint",
            "--threads",
            "--json",
        ],
    }
}

const JUNK_FLAGS: [&str; 12] = [
    "--demon",
    "--Demons",
    "-d",
    "--",
    "-",
    "---steps",
    "--=",
    "--help",
    "-h",
    "--version",
    "-x",
    "--steps=",
];

const NUMBERS: [&str; 26] = [
    "0",
    "1",
    "2",
    "7",
    "-1",
    "-0",
    "007",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999",
    "99999999999",
    "1e3",
    "3.5",
    "-2.5",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "infinity",
    "1e309",
    "0x10",
    "1,2",
    "5,NaN",
    "0,5,10",
    "",
    " ",
];

const WORDS: [&str; 32] = [
    "1/2",
    "2/2",
    "0/3",
    "onset",
    "observation",
    "demons/nexting.toml",
    "demons/arm.toml",
    "demons/missing.toml",
    "demons/weather.toml",
    "data/ewr_weather_2013.csv",
    "temp*",
    "0..5",
    "3600..4100",
    "/nonexistent/dir/x.ckpt",
    "Cargo.toml",
    "src",
    "/",
    "all",
    "standard",
    "reactive,standard",
    "sometimes",
    ",",
    "standard,,reactive",
    "deferred",
    "direct",
    "magic",
    "abc",
    "\u{e9}",
    "--steps",
    "target/cli-args-test.ckpt",
    "-",
    "   ",
];

fn value(rng: &mut impl Draw, flag: &str) -> String {
    let numeric = !matches!(
        flag,
        "--demons-file"
            | "--data"
            | "--predictions"
            | "--predict"
            | "--figures"
            | "--show"
            | "--window"
            | "--load"
            | "--save"
            | "--checkpoint"
            | "--out"
            | "--schedule"
            | "--method"
            | "--shard"
            | "--reward-from"
    );
    let pool: &[&str] = if numeric == (rng.unit() < 0.7) {
        &NUMBERS
    } else {
        &WORDS
    };
    let mut v = rng.choose(pool).to_string();
    if rng.unit() < 0.05 {
        v = "9".repeat(1 + rng.index(400));
    }
    v
}

fn vector(rng: &mut impl Draw) -> Vec<OsString> {
    let mut v: Vec<OsString> = vec!["horde".into()];
    let roll = rng.unit();
    let command = if roll < 0.04 {
        None
    } else if roll < 0.08 {
        Some(rng.choose(&["sail", "", "Bench", "--soak", "help"]))
    } else {
        Some(rng.choose(&COMMANDS))
    };
    if let Some(c) = command {
        v.push(c.into());
    }
    let known = flags(command.unwrap_or("soak"));
    for _ in 0..rng.index(6) {
        let flag = if rng.unit() < 0.85 {
            rng.choose(known)
        } else {
            rng.choose(&JUNK_FLAGS)
        };
        if rng.unit() < 0.85 {
            let val = value(rng, flag);
            if rng.unit() < 0.2 {
                v.push(format!("{flag}={val}").into());
            } else {
                v.push(flag.into());
                v.push(val.into());
            }
        } else {
            v.push(flag.into());
        }
    }
    // Mutations of the vector itself.
    if v.len() > 1 && rng.unit() < 0.3 {
        for _ in 0..1 + rng.index(2) {
            let k = 1 + rng.index(v.len() - 1);
            match rng.index(4) {
                0 => {
                    v.remove(k);
                }
                1 => {
                    let t = v[k].clone();
                    v.insert(k, t);
                }
                2 => {
                    let j = 1 + rng.index(v.len() - 1);
                    v.swap(k, j);
                }
                _ => {
                    let s = v[k].to_string_lossy().into_owned();
                    let cut = rng.index(s.len() + 1);
                    v[k] = s.get(..cut).unwrap_or("").to_string().into();
                }
            }
            if v.len() < 2 {
                break;
            }
        }
    }
    #[cfg(unix)]
    if rng.unit() < 0.03 {
        use std::os::unix::ffi::OsStringExt;
        let k = 1 + rng.index(v.len());
        v.insert(k, OsString::from_vec(vec![b'-', 0xff, 0xfe]));
    }
    v
}

/// Whether `arg` names something in the vector: a token, the flag of a
/// `--flag=value` token, the option `--scale` is an alias of, the missing
/// or unknown subcommand, or an option the command requires that is missing.
fn names_an_argument(arg: &str, v: &[OsString]) -> bool {
    let tokens: Vec<String> = v.iter().map(|t| t.to_string_lossy().into_owned()).collect();
    let has = |a: &str| {
        tokens
            .iter()
            .skip(1)
            .any(|t| t == a || t.starts_with(&format!("{a}=")))
    };
    match arg {
        "<COMMAND>" => !tokens
            .get(1)
            .is_some_and(|c| COMMANDS.contains(&c.as_str())),
        "''" => has(""),
        "--demons" => has("--demons") || has("--scale"),
        a if tokens.get(1).is_some_and(|c| required(c).contains(&a)) => true,
        a => has(a),
    }
}

/// What `parse` made of a vector: run, printed (help or version) or refused.
enum Outcome {
    Run,
    Printed,
    Refused,
}

/// Parses `v`; a panic, an empty printout, a refusal that is not an
/// argument error or that names nothing in `v` is an Err saying so.
fn judge(v: &[OsString]) -> Result<Outcome, String> {
    match catch_unwind(AssertUnwindSafe(|| parse(v.to_vec()))) {
        Err(_) => Err(format!("panicked: {v:?}")),
        Ok(Ok(Parsed::Run(_))) => Ok(Outcome::Run),
        Ok(Ok(Parsed::Print(text))) if !text.is_empty() => Ok(Outcome::Printed),
        Ok(Ok(Parsed::Print(_))) => Err(format!("printed nothing: {v:?}")),
        Ok(Err(Error::Argument { arg, why })) if !why.is_empty() && names_an_argument(&arg, v) => {
            Ok(Outcome::Refused)
        }
        Ok(Err(Error::Argument { arg, why })) => Err(format!(
            "the refusal names '{arg}' ({why}), which is not in {v:?}"
        )),
        Ok(Err(other)) => Err(format!("not an argument error: {other} ({v:?})")),
    }
}

#[test]
fn random_argument_vectors_are_accepted_refused_and_printed() {
    let mut rng = Lcg(2026);
    let (mut accepted, mut refused, mut printed) = (0, 0, 0);
    for _ in 0..2_000 {
        match judge(&vector(&mut rng)) {
            Ok(Outcome::Run) => accepted += 1,
            Ok(Outcome::Refused) => refused += 1,
            Ok(Outcome::Printed) => printed += 1,
            Err(why) => panic!("{why}"),
        }
    }
    println!("{accepted} accepted, {refused} refused, {printed} printed help or version");
    assert!(
        accepted > 100 && refused > 500 && printed > 5,
        "{accepted} accepted, {refused} refused, {printed} printed help"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4_000, ..ProptestConfig::default() })]

    #[test]
    fn random_and_mutated_argument_vectors_never_panic_and_every_refusal_names_an_argument(
        draws in prop::collection::vec(any::<u16>(), 0..48),
    ) {
        let v = vector(&mut Tape::new(draws));
        if let Err(why) = judge(&v) {
            return Err(TestCaseError::fail(why));
        }
    }
}

#[test]
fn every_out_of_range_value_is_refused_with_the_option_named() {
    let cases: &[(&[&str], &str)] = &[
        (&["bench", "--demons", "0"], "--demons"),
        (&["bench", "--steps", "0"], "--steps"),
        (&["bench", "--threads", "0"], "--threads"),
        (&["bench", "--threshold", "0.5"], "--threshold"),
        (
            &["bench", "--method", "direct", "--threshold", "-1"],
            "--threshold",
        ),
        (
            &["bench", "--method", "direct", "--threshold", "inf"],
            "--threshold",
        ),
        (&["bench", "--method", "fast"], "--method"),
        (&["stop", "--schedule", "standard,,reactive"], "--schedule"),
        (&["stop", "--episodes", "0"], "--episodes"),
        (&["impact", "--trials", "0"], "--trials"),
        (&["impact", "--threads", "0"], "--threads"),
        (&["stop", "--demons-file", "Cargo.toml"], "--demons-file"),
        (&["calibrate", "--targets", "-5"], "--targets"),
        (&["calibrate", "--threads", "0"], "--threads"),
        (&["learn", "--demons", "0"], "--demons"),
        (&["learn", "--scale", "-3"], "--demons"),
        (&["learn", "--save", "/nonexistent/dir/x.ckpt"], "--save"),
        (&["learn", "--save", "src"], "--save"),
        (&["learn", "--load", "src"], "--load"),
        (&["learn", "--seed", "-1"], "--seed"),
        (&["soak", "--every", "0"], "--every"),
        (&["soak", "--steps", "18446744073709551616"], "--steps"),
        (&["soak", "--demons", "18446744073709551615"], "--demons"),
        (
            &["soak", "--checkpoint", "/nonexistent/dir/x.ckpt"],
            "--checkpoint",
        ),
        (&["reproduce", "--out", ""], "--out"),
        (&["learn", "--predictions", "x.csv"], "--predictions"),
        (&["learn", "--predict", "0"], "--predict"),
        (&["learn", "--data", "src"], "--data"),
        (
            &["learn", "--data", "Cargo.toml", "--predictions", "src"],
            "--predictions",
        ),
        (
            &[
                "learn",
                "--data",
                "Cargo.toml",
                "--predictions",
                "x.csv",
                "--predict",
                "9999",
            ],
            "--predict",
        ),
        (
            &[
                "evaluate",
                "--data",
                "Cargo.toml",
                "--demons-file",
                "demons/weather.toml",
                "--predictions",
                "src",
            ],
            "--predictions",
        ),
        (
            &[
                "evaluate",
                "--data",
                "Cargo.toml",
                "--demons-file",
                "demons/weather.toml",
                "--predictions",
                "Cargo.toml",
                "--figures",
                "Cargo.toml",
            ],
            "--figures",
        ),
        (
            &[
                "evaluate",
                "--data",
                "Cargo.toml",
                "--demons-file",
                "demons/weather.toml",
                "--predictions",
                "Cargo.toml",
                "--show",
                "x,,y",
            ],
            "--show",
        ),
    ];
    for (args, flag) in cases {
        let mut v = vec!["horde"];
        v.extend_from_slice(args);
        match parse(&v) {
            Err(Error::Argument { arg, why }) => {
                assert_eq!(arg, *flag, "{args:?}: {why}")
            }
            Err(other) => panic!("{args:?}: {other}"),
            Ok(p) => panic!("{args:?} was accepted: {p:?}"),
        }
    }
    // And the defaults, or sensible values, are accepted.
    for args in [
        &["bench"][..],
        &["bench", "--method", "direct", "--threshold", "1e-6"],
        &["stop", "--schedule", "reactive,standard", "--demons", "100"],
        &["learn", "--demons", "50", "--steps", "0"],
        &["soak", "--steps", "10", "--every", "5", "--threads", "1"],
        &["calibrate", "--targets", "0,5"],
        &[
            "learn",
            "--demons-file",
            "demons/weather.toml",
            "--data",
            "data/ewr_weather_2013.csv",
            "--predictions",
            "target/cli-args-test.csv",
            "--predict",
            "temp*,0..5",
            "--every",
            "3",
        ],
        &[
            "evaluate",
            "--demons-file",
            "demons/weather.toml",
            "--data",
            "data/ewr_weather_2013.csv",
            "--predictions",
            "data/ewr_weather_2013.csv",
            "--show",
            "0",
            "--window",
            "0..10",
        ],
    ] {
        let mut v = vec!["horde"];
        v.extend_from_slice(args);
        assert!(matches!(parse(&v), Ok(Parsed::Run(_))), "{args:?}");
    }
}
