//! Demon presets: `demons/nexting.toml` is the standard workload, and a
//! malformed preset is refused with the file, the line and the field.

use horde::features::FeatureMap;
use horde::preset::Preset;
use horde::question::Cumulant;
use horde::workload;

#[test]
fn nexting_preset_is_the_standard_workload() {
    let preset = Preset::load("demons/nexting.toml").unwrap();
    assert_eq!(preset.len(), workload::DEMONS);
    let coder = preset.tile_coder();
    assert_eq!(coder, workload::tile_coder());
    assert_eq!((coder.len(), coder.max_active()), (5_929, 457));
    // Scaled past its own expansion, it keeps following the workload's formula.
    let count = workload::DEMONS + 500;
    let from_file = preset.demons(count);
    let from_code = workload::demons(count, 1);
    for (i, (a, b)) in from_file.iter().zip(&from_code).enumerate() {
        let (
            Cumulant::Above {
                sensor: sa,
                threshold: ta,
            },
            Cumulant::Above {
                sensor: sb,
                threshold: tb,
            },
        ) = (&a.question.cumulant, &b.question.cumulant)
        else {
            panic!("demon {i}: both cumulants are thresholds");
        };
        assert_eq!((sa, ta.to_bits()), (sb, tb.to_bits()), "demon {i}");
        assert_eq!(
            a.question.continuation.constant(),
            b.question.continuation.constant(),
            "demon {i}"
        );
        assert_eq!(
            a.answer.lambda.constant(),
            b.answer.lambda.constant(),
            "demon {i}"
        );
        assert_eq!(a.answer.step_size, b.answer.step_size, "demon {i}");
    }
}

const GOOD: &str = r#"
name = "tiny"
sensors = ["angle", "velocity"]

[features]
tilings = 4
groups = [{ sensors = "all", lo = 0.0, hi = 1.0, tiles = 4 }]

[[demons]]
name = "angle at {gamma}"
cumulant = "sensor"
sensor = "angle"
gamma = [0.0, 0.9]
lambda = 0.9
step_size = { per_active = 0.1 }
"#;

fn error_of(text: &str) -> String {
    Preset::parse("demons/test.toml", text)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_good_preset_expands_by_name_and_list() {
    let p = Preset::parse("demons/test.toml", GOOD).unwrap();
    let d = p.demons(2);
    assert_eq!(d[0].name, "angle at 0");
    assert_eq!(d[1].name, "angle at 0.9");
    assert!(matches!(d[1].question.cumulant, Cumulant::Sensor(0)));
}

#[test]
fn gamma_out_of_range_names_file_line_and_field() {
    let e = error_of(&GOOD.replace("gamma = [0.0, 0.9]", "gamma = [0.0, 1.5]"));
    assert!(
        e.starts_with("demons/test.toml:13: demons[0].gamma: 1.5 is outside [0, 1]"),
        "{e}"
    );
}

#[test]
fn unknown_key_is_refused_with_its_line() {
    let e = error_of(&GOOD.replace("lambda = 0.9", "lambda = 0.9\nlamda = 0.8"));
    assert!(
        e.starts_with("demons/test.toml:15:") && e.contains("lamda"),
        "{e}"
    );
}

#[test]
fn unknown_sensor_name_is_refused() {
    let e = error_of(&GOOD.replace("sensor = \"angle\"", "sensor = \"torque\""));
    assert!(
        e.contains("demons/test.toml:12: demons[0].sensor") && e.contains("torque"),
        "{e}"
    );
}

#[test]
fn bad_step_size_and_syntax_are_refused() {
    let e = error_of(&GOOD.replace("per_active = 0.1", "per_active = -0.1"));
    assert!(
        e.contains(":15: demons[0].step_size") && e.contains("-0.1"),
        "{e}"
    );
    let e = error_of("name = \"x\"\nsensors = [");
    assert!(e.starts_with("demons/test.toml:2:"), "{e}");
    let e = error_of(&GOOD.replace("tiles = 4", "tiles = 0"));
    assert!(e.contains("features"), "{e}");
}

#[test]
fn unknown_keys_are_refused_in_every_table_of_a_preset() {
    let cases = [
        (
            "name = \"tiny\"",
            "name = \"tiny\"\ncolour = \"blue\"",
            "colour",
        ),
        ("tilings = 4", "tilings = 4\ntiling = 8", "tiling"),
        ("tiles = 4 }", "tiles = 4, tile = 2 }", "tile"),
        ("lambda = 0.9", "lambda = 0.9\nalpha = 0.1", "alpha"),
        (
            "step_size = { per_active = 0.1 }",
            "step_size = { per_active = 0.1, beta = 0.01 }",
            "beta",
        ),
    ];
    for (from, to, key) in cases {
        assert!(GOOD.contains(from), "{from}");
        let e = error_of(&GOOD.replace(from, to));
        assert!(
            e.starts_with("demons/test.toml:") && e.contains(key),
            "{key}: {e}"
        );
    }
}

#[test]
fn lambda_nan_infinite_and_out_of_range_values_are_refused_by_field() {
    let cases = [
        ("lambda = 0.9", "lambda = 1.01", "demons[0].lambda"),
        ("lambda = 0.9", "lambda = nan", "demons[0].lambda"),
        (
            "gamma = [0.0, 0.9]",
            "gamma = [0.0, inf]",
            "demons[0].gamma",
        ),
        (
            "per_active = 0.1",
            "per_active = nan",
            "demons[0].step_size",
        ),
        (
            "per_active = 0.1",
            "per_active = inf",
            "demons[0].step_size",
        ),
        (
            "per_active = 0.1",
            "per_active = 0.0",
            "demons[0].step_size",
        ),
        (
            "per_active = 0.1",
            "per_active = 0.1, fixed = 0.1",
            "demons[0].step_size",
        ),
        ("lo = 0.0", "lo = nan", "features"),
        ("sensor = \"angle\"", "sensor = 7", "demons[0].sensor"),
        (
            "sensors = \"all\"",
            "sensors = \"0..5\"",
            "features.groups[0].sensors",
        ),
    ];
    for (from, to, field) in cases {
        let e = error_of(&GOOD.replace(from, to));
        assert!(e.contains(field), "{to}: {e}");
    }
}

#[test]
fn a_preset_too_large_to_expand_is_refused_instead_of_exhausting_memory() {
    let e = error_of(&GOOD.replace(
        "step_size = { per_active = 0.1 }",
        "step_size = { per_active = 0.1 }\nrepeat = 1000000000000",
    ));
    assert!(
        e.contains("demons[0].repeat") && e.contains("--demons"),
        "{e}"
    );
    let e = error_of(&GOOD.replace(
        "sensors = [\"angle\", \"velocity\"]",
        "sensors = 1000000000000",
    ));
    assert!(e.contains("sensors") && e.contains("more than"), "{e}");
}

#[test]
fn the_weather_preset_reads_its_log_by_name_and_skips_missing_readings() {
    let p = Preset::load("demons/weather.toml").unwrap();
    assert!(p.sensors_named);
    assert_eq!(p.sensor_policy, horde::horde::SensorPolicy::Skip);
    assert_eq!(p.len(), 91);
    let header = std::fs::read_to_string("data/ewr_weather_2013.csv").unwrap();
    let header: Vec<&str> = header.lines().next().unwrap().split(',').collect();
    assert!(p.sensors.iter().all(|s| header.contains(&s.as_str())));
    // Counted sensors are read by position, and the policy defaults to reject.
    let counted = Preset::load("demons/nexting.toml").unwrap();
    assert!(!counted.sensors_named);
    assert_eq!(counted.sensor_policy, horde::horde::SensorPolicy::Reject);
}

#[test]
fn an_unknown_sensor_policy_is_refused_with_its_line() {
    let text = GOOD.replace(
        "sensors = [\"angle\", \"velocity\"]",
        "sensors = [\"angle\", \"velocity\"]\nsensor_policy = \"impute\"",
    );
    let e = error_of(&text);
    assert!(
        e.contains("demons/test.toml:4") && e.contains("impute"),
        "{e}"
    );
}

#[test]
fn built_in_presets_are_found_by_name_and_a_file_wins() {
    use horde::preset::{BUILT_IN, Preset};
    for (name, text) in BUILT_IN {
        let by_name = Preset::built_in(name).unwrap();
        assert_eq!(by_name.len(), Preset::parse(name, text).unwrap().len());
        // `demons/NAME.toml` exists in the repository (the tests run there) and is read.
        let file = Preset::find(format!("demons/{name}.toml")).unwrap();
        assert_eq!(file.len(), by_name.len());
        assert_eq!(Preset::find(name).unwrap().len(), by_name.len());
    }
    assert!(Preset::built_in("nope").is_none());
    let e = Preset::find("elsewhere/nexting.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("elsewhere/nexting.toml"), "{e}");
}
