//! Every API parameter is checked where it enters: a value out of range is
//! a typed error that names the parameter (and the demon) and says what is
//! wrong, and nothing is built from it.

use horde::agent::{Agent, AgentParams};
use horde::control::{ControlParams, Policy, SarsaLambda};
use horde::features::{FeatureMap, OneHot, TileCoderBuilder, TileGroup};
use horde::horde::{ControlSpec, RupeeParams, TraceMethod};
use horde::learn::{Answer, Learner, StepSize};
use horde::question::Target;
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Error, Horde, HordeBuilder};

fn coder() -> horde::features::TileCoder {
    TileCoderBuilder::new(2, 4)
        .group(TileGroup::single(0, 0.0, 1.0, 4))
        .group(TileGroup::single(1, 0.0, 1.0, 4))
        .bias(true)
        .build()
        .unwrap()
}

fn td(name: &str, cumulant: Cumulant, gamma: f64, lambda: f64, alpha: f64) -> DemonSpec {
    DemonSpec::new(
        name,
        Question::new(cumulant, gamma),
        Answer::td(lambda, StepSize::PerActive(alpha)),
    )
}

/// The error's parameter (`what`) and reason, for an `Error::Invalid`.
fn invalid(e: Error) -> (String, String) {
    match e {
        Error::Invalid { what, why } => (what, why),
        other => panic!("not an Error::Invalid: {other}"),
    }
}

#[test]
fn a_demon_with_gamma_or_lambda_outside_the_unit_interval_or_a_bad_step_size_is_refused_by_name() {
    let cases = [
        (
            td("g", Cumulant::Sensor(0), 1.5, 0.9, 0.1),
            "'g'): gamma",
            "1.5",
        ),
        (
            td("g-", Cumulant::Sensor(0), -0.1, 0.9, 0.1),
            "'g-'): gamma",
            "-0.1",
        ),
        (
            td("gn", Cumulant::Sensor(0), f64::NAN, 0.9, 0.1),
            "'gn'): gamma",
            "NaN",
        ),
        (
            td("l", Cumulant::Sensor(0), 0.9, 1.01, 0.1),
            "'l'): lambda",
            "1.01",
        ),
        (
            td("ln", Cumulant::Sensor(0), 0.9, f64::NAN, 0.1),
            "'ln'): lambda",
            "NaN",
        ),
        (
            td("a0", Cumulant::Sensor(0), 0.9, 0.9, 0.0),
            "'a0'): step size",
            "0",
        ),
        (
            td("a-", Cumulant::Sensor(0), 0.9, 0.9, -1.0),
            "'a-'): step size",
            "-1",
        ),
        (
            td("ai", Cumulant::Sensor(0), 0.9, 0.9, f64::INFINITY),
            "'ai'): step size",
            "inf",
        ),
        (
            td("an", Cumulant::Sensor(0), 0.9, 0.9, f64::NAN),
            "'an'): step size",
            "NaN",
        ),
        (
            td("s", Cumulant::Sensor(2), 0.9, 0.9, 0.1),
            "'s'): cumulant",
            "sensor 2",
        ),
        (
            td(
                "t",
                Cumulant::Above {
                    sensor: 0,
                    threshold: f64::NAN,
                },
                0.9,
                0.9,
                0.1,
            ),
            "'t'): cumulant",
            "threshold NaN",
        ),
        (
            td("c", Cumulant::Constant(f64::INFINITY), 0.9, 0.9, 0.1),
            "'c'): cumulant",
            "inf",
        ),
        (
            DemonSpec::new(
                "z",
                Question::new(Cumulant::Sensor(0), 0.9).with_terminal(Cumulant::Sensor(5)),
                Answer::td(0.9, StepSize::Fixed(0.1)),
            ),
            "'z'): terminal value",
            "sensor 5",
        ),
        (
            DemonSpec::new(
                "beta",
                Question::new(Cumulant::Sensor(0), 0.9).with_policy(TargetPolicy::Fixed(0)),
                Answer::gtd(0.9, StepSize::Fixed(0.1), StepSize::Fixed(-0.01)),
            ),
            "'beta'): secondary: step size",
            "-0.01",
        ),
        (
            DemonSpec::new(
                "auto",
                Question::new(Cumulant::Sensor(0), 0.9).with_policy(TargetPolicy::Fixed(0)),
                Answer::td(0.9, StepSize::Fixed(0.1)).with_learner(Learner::Autostep),
            ),
            "'auto'): learner",
            "on-policy only",
        ),
    ];
    for (spec, what, why) in cases {
        let mut b = Horde::builder(coder());
        let (w, y) = invalid(b.add(spec).unwrap_err());
        assert!(w.contains(what) && y.contains(why), "{what}: got {w}: {y}");
    }
}

#[test]
fn builder_parameters_out_of_range_are_refused_by_name() {
    let one = || {
        let mut b = Horde::builder(coder());
        b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap();
        b
    };
    // The id of demon k of another builder: ids cannot be made up.
    let id_of = |k: usize| {
        let mut b = Horde::builder(coder());
        let ids: Vec<_> = (0..=k)
            .map(|_| b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap())
            .collect();
        ids[k]
    };
    let cases: Vec<(HordeBuilder, &str)> = vec![
        (one().threads(0), "threads"),
        (one().block_demons(0), "block_demons"),
        (one().ude_rate(0.0), "ude_rate"),
        (one().ude_rate(1.5), "ude_rate"),
        (one().ude_rate(f64::NAN), "ude_rate"),
        (
            one().trace_method(TraceMethod::Direct {
                threshold: f64::NAN,
            }),
            "threshold",
        ),
        (
            one().trace_method(TraceMethod::Direct { threshold: -1.0 }),
            "threshold",
        ),
        (
            one().trace_method(TraceMethod::Deferred { rebase_below: 1.0 }),
            "rebase_below",
        ),
        (
            one().trace_method(TraceMethod::Deferred { rebase_below: 0.0 }),
            "rebase_below",
        ),
        (
            one().monitor_rupee(
                id_of(0),
                RupeeParams {
                    alpha_scale: f64::NAN,
                    beta0: 0.01,
                },
            ),
            "alpha_scale",
        ),
        (
            one().monitor_rupee(
                id_of(0),
                RupeeParams {
                    alpha_scale: 1.0,
                    beta0: 2.0,
                },
            ),
            "beta0",
        ),
        (
            one().monitor_rupee(id_of(7), RupeeParams::default()),
            "rupee for demon 7",
        ),
    ];
    for (b, what) in cases {
        let (w, y) = invalid(b.build().err().expect("refused"));
        assert!(w.contains(what), "{what}: got {w}: {y}");
        assert!(!y.is_empty());
    }
}

#[test]
fn control_demon_and_target_policy_parameters_are_refused_by_name() {
    let spec = || ControlSpec {
        name: "ctl".into(),
        cumulant: Cumulant::Sensor(0),
        continuation: StateValue::Constant(0.9),
        lambda: StateValue::Constant(0.5),
        target: Target::Greedy,
        alpha: StepSize::PerActive(0.1),
        beta: StepSize::PerActive(0.01),
        actions: 2,
    };
    let cases = [
        (
            ControlSpec {
                continuation: StateValue::Constant(1.2),
                ..spec()
            },
            "'ctl': gamma",
        ),
        (
            ControlSpec {
                lambda: StateValue::Constant(f64::NAN),
                ..spec()
            },
            "'ctl': lambda",
        ),
        (
            ControlSpec {
                alpha: StepSize::Fixed(0.0),
                ..spec()
            },
            "'ctl': step size",
        ),
        (
            ControlSpec {
                beta: StepSize::Fixed(f64::INFINITY),
                ..spec()
            },
            "'ctl': secondary: step size",
        ),
        (
            ControlSpec {
                cumulant: Cumulant::Sensor(9),
                ..spec()
            },
            "'ctl': cumulant",
        ),
        (
            ControlSpec {
                target: Target::EpsilonGreedy(1.5),
                ..spec()
            },
            "epsilon",
        ),
        (
            ControlSpec {
                actions: 0,
                ..spec()
            },
            "target policy",
        ),
    ];
    for (s, what) in cases {
        let mut b = Horde::builder(coder());
        let (w, y) = invalid(b.add_control(s).unwrap_err());
        assert!(w.contains(what), "{what}: got {w}: {y}");
    }
    // A fixed target action the control demons do not have.
    let mut b = Horde::builder(coder());
    b.add_control(spec()).unwrap();
    b.add(DemonSpec::new(
        "always 3",
        Question::new(Cumulant::Sensor(0), 0.9).with_policy(TargetPolicy::Fixed(3)),
        Answer::gtd(0.5, StepSize::Fixed(0.1), StepSize::Fixed(0.01)),
    ))
    .unwrap();
    let (w, y) = invalid(b.build().err().unwrap());
    assert!(w == "target policy" && y.contains("action 3"), "{w}: {y}");
    // Greedy in something that is not a control demon.
    let mut b = Horde::builder(coder());
    let plain = b
        .add(td("plain", Cumulant::Sensor(0), 0.9, 0.9, 0.1))
        .unwrap();
    b.add(DemonSpec::new(
        "greedy in a prediction",
        Question::new(Cumulant::Sensor(0), 0.9).with_policy(TargetPolicy::Control {
            demon: plain.index(),
            target: Target::Greedy,
        }),
        Answer::gtd(0.5, StepSize::Fixed(0.1), StepSize::Fixed(0.01)),
    ))
    .unwrap();
    let (_, y) = invalid(b.build().err().unwrap());
    assert!(y.contains("not a control demon"), "{y}");
}

#[test]
fn a_step_with_a_bad_action_or_behaviour_probability_is_refused_and_learns_nothing() {
    let mut b = Horde::builder(coder());
    b.add_control(ControlSpec {
        name: "ctl".into(),
        cumulant: Cumulant::Sensor(0),
        continuation: StateValue::Constant(0.9),
        lambda: StateValue::Constant(0.5),
        target: Target::Greedy,
        alpha: StepSize::PerActive(0.1),
        beta: StepSize::PerActive(0.01),
        actions: 2,
    })
    .unwrap();
    let mut h = b.build().unwrap();
    h.start(&[0.2, 0.3]).unwrap();
    for (action, probability, what) in [
        (0, 0.0, "behaviour probability"),
        (0, 1.5, "behaviour probability"),
        (0, f64::NAN, "behaviour probability"),
        (2, 0.5, "action taken"),
    ] {
        let (w, y) = invalid(
            h.step_after(
                ActionTaken {
                    action,
                    probability,
                },
                &[0.3, 0.3],
                false,
            )
            .unwrap_err(),
        );
        assert!(w == what, "{what}: got {w}: {y}");
        assert_eq!(h.steps(), 0);
    }
    let (w, _) = invalid(h.step(&[0.3, 0.3], false).unwrap_err());
    assert_eq!(w, "step");
}

#[test]
fn a_one_hot_map_without_states_or_with_a_missing_sensor_is_refused_by_horde_and_agent() {
    for (map, what) in [
        (
            OneHot {
                sensor: 0,
                states: 0,
                sensors: 1,
            },
            "one-hot features: states",
        ),
        (
            OneHot {
                sensor: 3,
                states: 2,
                sensors: 2,
            },
            "one-hot features: sensor",
        ),
    ] {
        let mut b = Horde::builder(map.clone());
        b.add(td("d", Cumulant::Constant(1.0), 0.9, 0.9, 0.1))
            .unwrap();
        let (w, _) = invalid(b.build().err().unwrap());
        assert_eq!(w, what);
        let horde = Horde::builder(coder()).build().unwrap();
        let controller = SarsaLambda::new(2, map.len().max(1), ControlParams::default()).unwrap();
        let e = Agent::new(
            Box::new(controller),
            Box::new(map),
            horde,
            AgentParams::default(),
        )
        .err()
        .unwrap();
        assert_eq!(invalid(e).0, what);
    }
}

#[test]
fn agent_and_control_learner_parameters_are_refused_by_name() {
    for (params, what) in [
        (
            AgentParams {
                control_period: 0.0,
                ..AgentParams::default()
            },
            "control_period",
        ),
        (
            AgentParams {
                episode_limit: f64::NAN,
                ..AgentParams::default()
            },
            "episode_limit",
        ),
        (
            AgentParams {
                queue: 0,
                ..AgentParams::default()
            },
            "queue",
        ),
    ] {
        let e = Agent::new(
            Box::new(SarsaLambda::new(2, 2, ControlParams::default()).unwrap()),
            Box::new(OneHot {
                sensor: 0,
                states: 2,
                sensors: 2,
            }),
            Horde::builder(coder()).build().unwrap(),
            params,
        )
        .err()
        .unwrap();
        assert_eq!(invalid(e).0, what);
    }
    for (params, what) in [
        (
            ControlParams {
                gamma: f64::NAN,
                ..ControlParams::default()
            },
            "gamma",
        ),
        (
            ControlParams {
                lambda: 2.0,
                ..ControlParams::default()
            },
            "lambda",
        ),
        (
            ControlParams::default().with_policy(Policy::EpsilonGreedy(-0.1)),
            "epsilon",
        ),
        (
            ControlParams {
                step_size: StepSize::Fixed(f64::NAN),
                ..ControlParams::default()
            },
            "step size",
        ),
    ] {
        let (w, _) = invalid(SarsaLambda::new(2, 2, params).unwrap_err());
        assert!(w.contains(what), "{what}: {w}");
    }
}

#[cfg(target_os = "linux")]
#[test]
fn a_horde_whose_weights_cannot_fit_in_memory_is_refused_before_allocating() {
    // 2^31 hashed features: 8 GiB a demon.
    let huge = TileCoderBuilder::new(1, 4)
        .group(TileGroup::single(0, 0.0, 1.0, 8))
        .hashed(1 << 31, 1)
        .build()
        .unwrap();
    let mut b = Horde::builder(huge);
    for i in 0..10_000 {
        b.add(td(&format!("d{i}"), Cumulant::Sensor(0), 0.9, 0.9, 0.1))
            .unwrap();
    }
    let (w, y) = invalid(b.build().err().unwrap());
    assert!(w == "horde" && y.contains("GiB"), "{w}: {y}");
}

/// A feature map that breaks its contract: indices out of order or out of
/// range, or a column order that is not a permutation.
struct Broken(Vec<u32>, Option<Vec<u32>>);

impl FeatureMap for Broken {
    fn len(&self) -> usize {
        8
    }
    fn max_active(&self) -> usize {
        4
    }
    fn sensors(&self) -> usize {
        1
    }
    fn active(&self, _observation: &[f64], out: &mut Vec<u32>) {
        out.clear();
        out.extend_from_slice(&self.0);
    }
    fn column_order(&self) -> Option<Vec<u32>> {
        self.1.clone()
    }
}

#[test]
fn a_feature_map_that_writes_unsorted_repeated_or_out_of_range_indices_is_refused_at_the_step() {
    for bad in [vec![3, 1], vec![2, 2], vec![1, 8]] {
        let mut b = Horde::builder(Broken(bad.clone(), None));
        b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap();
        let mut h = b.build().unwrap();
        let (w, y) = invalid(h.start(&[0.5]).unwrap_err());
        assert!(
            w == "feature map" && y.contains("sorted"),
            "{bad:?}: {w}: {y}"
        );
    }
}

#[test]
fn a_column_order_that_is_not_a_permutation_is_refused_when_the_horde_is_built() {
    for bad in [
        (0..7).collect(),
        vec![0, 1, 1, 3, 4, 5, 6, 7],
        vec![0, 1, 2, 3, 4, 5, 6, 8],
    ] {
        let mut b = Horde::builder(Broken(vec![0], Some(bad.clone())));
        b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap();
        let (w, y) = invalid(b.build().err().unwrap());
        assert_eq!(w, "feature map: column_order", "{bad:?}: {y}");
    }
    let mut b = Horde::builder(Broken(vec![0], Some(vec![3, 1, 0, 2, 7, 6, 5, 4])));
    b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap();
    assert!(b.build().is_ok(), "a permutation is taken");
}

#[test]
fn an_id_of_another_larger_horde_is_refused_not_a_panic() {
    let build = |n: usize| {
        let mut b = Horde::builder(coder());
        for _ in 0..n {
            b.add(td("d", Cumulant::Sensor(0), 0.9, 0.9, 0.1)).unwrap();
        }
        b.build().unwrap()
    };
    let (mut small, large) = (build(1), build(3));
    let foreign = large.id(2).unwrap();
    assert!(small.id(1).is_none());
    assert_eq!(small.ids().count(), 1);
    assert!(small.prediction(foreign).is_none());
    assert!(small.name(foreign).is_none());
    assert!(small.weights(foreign).is_none());
    assert!(small.diagnostics(foreign).is_none());
    assert!(small.action_values(foreign).is_none());
    assert!(small.rupee(foreign).is_none());
    let e = small.reset(foreign).unwrap_err().to_string();
    assert!(e.contains("demon 2"), "{e}");
}
