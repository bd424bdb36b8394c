//! Containment: a demon whose TD error turns NaN for one step, or whose
//! weights would overflow f32, is frozen at its last finite weights, for
//! every learner and trace method; no other demon's numbers change; UDE and
//! RUPEE stay finite after the freeze; `reset` thaws the demon and its
//! monitor, which then learn normally.

use horde::features::{FeatureMap, TileCoder, TileCoderBuilder, TileGroup};
use horde::horde::{ControlSpec, RupeeParams, TraceMethod};
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::Target;
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonId, DemonSpec, Horde};

use crate::common::Lcg;

/// Sensor 3 is no feature: it carries the test's signal to the cumulants.
fn coder() -> TileCoder {
    TileCoderBuilder::new(4, 4)
        .group(TileGroup::single(0, 0.0, 1.0, 6))
        .group(TileGroup::joint(&[(1, 0.0, 1.0, 4), (2, 0.0, 1.0, 4)]))
        .bias(true)
        .build()
        .unwrap()
}

const LEARNERS: [Learner; 5] = [
    Learner::Td(Trace::Accumulating),
    Learner::Td(Trace::Replacing),
    Learner::TrueOnline,
    Learner::Gtd,
    Learner::Autostep,
];
const METHODS: [TraceMethod; 3] = [
    TraceMethod::Auto,
    TraceMethod::DIRECT,
    TraceMethod::DEFERRED,
];

fn answer(learner: Learner, alpha: f64) -> Answer {
    let a = StepSize::PerActive(alpha);
    match learner {
        Learner::Gtd => Answer::gtd(0.8, a, StepSize::PerActive(alpha / 10.0)),
        _ => Answer::td(0.8, a).with_learner(learner),
    }
}

fn monitored(learner: Learner) -> bool {
    matches!(learner, Learner::Td(Trace::Accumulating) | Learner::Gtd)
}

/// A horde of a healthy demon and (if `bad` is given) a demon with that
/// cumulant and step size `alpha` / |x|, both of `learner` at gamma 0.9 (so
/// that they share a group but for true online at another step size), with
/// RUPEE on the bad demon where RUPEE applies.
fn horde(learner: Learner, method: TraceMethod, bad: Option<Cumulant>, alpha: f64) -> Horde {
    let mut b = Horde::builder(coder()).threads(1).trace_method(method);
    let good = Question::new(Cumulant::Sensor(0), 0.9);
    b.add(DemonSpec::new("good", good, answer(learner, 0.1)))
        .unwrap();
    let Some(cumulant) = bad else {
        return b.build().unwrap();
    };
    let bad = b
        .add(DemonSpec::new(
            "bad",
            Question::new(cumulant, 0.9),
            answer(learner, alpha),
        ))
        .unwrap();
    if monitored(learner) {
        b = b.monitor_rupee(bad, RupeeParams::default());
    }
    b.build().unwrap()
}

/// The healthy demon's index, and the bad one's.
const GOOD: usize = 0;
const BAD: usize = 1;

/// Demon `k` of `h`.
fn id(h: &Horde, k: usize) -> DemonId {
    h.id(k).unwrap()
}

/// Demon `k`'s prediction.
fn prediction(h: &Horde, k: usize) -> f64 {
    h.prediction(id(h, k)).unwrap()
}

/// Observation t of a seeded stream; sensor 3 holds `signal`.
fn observation(rng: &mut Lcg, signal: f64) -> [f64; 4] {
    [rng.next(), rng.next(), rng.next(), signal]
}

fn finite(w: &[f64]) -> bool {
    w.iter().all(|w| w.is_finite())
}

fn bits(w: &[f64]) -> Vec<u64> {
    w.iter().map(|w| w.to_bits()).collect()
}

/// The bad demon's weights where the horde shows them (batched demons).
fn weights(h: &Horde) -> Option<Vec<f64>> {
    h.weights(id(h, BAD))
}

#[test]
fn a_nan_cumulant_for_one_step_freezes_only_its_demon_for_every_learner_and_method() {
    const NAN_AT: u64 = 200;
    let nan_once = Cumulant::custom(|o| if o[3] > 0.5 { f64::NAN } else { o[1] });
    for learner in LEARNERS {
        for method in METHODS {
            let what = format!("{learner:?} {method:?}");
            let mut h = horde(learner, method, Some(nan_once.clone()), 0.1);
            let mut twin = horde(learner, method, None, 0.1);
            let mut rng = Lcg(3);
            let start = observation(&mut rng, 0.0);
            h.start(&start).unwrap();
            twin.start(&start).unwrap();
            let (mut before, mut frozen) = (None, None);
            for t in 0..NAN_AT + 300 {
                if t == NAN_AT {
                    before = weights(&h);
                }
                if t == NAN_AT + 1 {
                    frozen = weights(&h);
                }
                let o = observation(&mut rng, if t == NAN_AT { 1.0 } else { 0.0 });
                let end = t % 50 == 49;
                h.step(&o, end).unwrap();
                twin.step(&o, end).unwrap();
                // The healthy demon never notices.
                assert_eq!(
                    prediction(&h, GOOD).to_bits(),
                    prediction(&twin, GOOD).to_bits(),
                    "{what}: step {t}"
                );
            }
            assert_eq!(h.nonfinite(), vec![(id(&h, BAD), NAN_AT)], "{what}");
            assert!(prediction(&h, BAD).is_finite(), "{what}");
            if let (Some(before), Some(frozen)) = (before, frozen) {
                let after = weights(&h).unwrap();
                assert!(finite(&after), "{what}: non-finite weights");
                assert_eq!(
                    bits(&frozen),
                    bits(&after),
                    "{what}: the frozen weights moved"
                );
                // The last finite weights; a deferred group held them as
                // U + ê S in f64 and stores them in f32 once it freezes (U can
                // be up to 16 times W, so the rounding is up to 16 f32 ulps).
                for (b, f) in before.iter().zip(&frozen) {
                    assert!(
                        (b - f).abs() <= 1e-6 * f.abs().max(1.0),
                        "{what}: {b} -> {f}"
                    );
                }
                let d = h.diagnostics(id(&h, BAD)).unwrap();
                assert!(
                    d.ude.is_finite() && d.nonfinite_since == Some(NAN_AT),
                    "{what}"
                );
            }
            if monitored(learner) {
                assert!(h.rupee(id(&h, BAD)).unwrap().is_finite(), "{what}: RUPEE");
            }
            if learner == Learner::Autostep {
                continue; // user-written and Autostep demons cannot be reset
            }
            h.reset(id(&h, BAD)).unwrap();
            assert!(h.nonfinite().is_empty(), "{what}");
            assert!(weights(&h).unwrap().iter().all(|&w| w == 0.0), "{what}");
            for _ in 0..300 {
                h.step(&observation(&mut rng, 0.0), false).unwrap();
            }
            let w = weights(&h).unwrap();
            assert!(
                finite(&w) && w.iter().any(|&w| w != 0.0),
                "{what}: no learning"
            );
            assert!(
                prediction(&h, BAD).is_finite() && h.nonfinite().is_empty(),
                "{what}"
            );
            let d = h.diagnostics(id(&h, BAD)).unwrap();
            assert!(d.ude.is_finite() && d.delta_sd > 0.0, "{what}: UDE {d:?}");
            if monitored(learner) {
                let r = h.rupee(id(&h, BAD)).unwrap();
                assert!(r.is_finite() && r > 0.0, "{what}: RUPEE {r} after reset");
            }
        }
    }
}

/// Runs `h` until its bad demon freezes (at most `steps`), then 100 more
/// steps; the bad demon's weights must be finite and unchanged from the
/// step it froze, and the healthy demon's prediction after every step that
/// of `alone`, a horde of the healthy demon only, to the bit. Returns the
/// step it froze at.
fn freezes_at_finite_weights(
    h: &mut Horde,
    mut alone: Horde,
    what: &str,
    steps: u64,
    signal: impl Fn(u64) -> f64,
) -> u64 {
    let mut rng = Lcg(5);
    let first = observation(&mut rng, signal(0));
    h.start(&first).unwrap();
    alone.start(&first).unwrap();
    let mut step = |h: &mut Horde, t: u64| {
        let o = observation(&mut rng, signal(t));
        h.step(&o, false).unwrap();
        alone.step(&o, false).unwrap();
        assert_eq!(
            prediction(h, GOOD).to_bits(),
            prediction(&alone, GOOD).to_bits(),
            "{what}: the healthy demon's prediction at step {t}"
        );
    };
    let mut frozen = None;
    let mut t = 0;
    while t < steps && frozen.is_none() {
        step(h, t);
        frozen = h.nonfinite().first().map(|&(id, at)| {
            assert_eq!(id.index(), BAD, "{what}: the healthy demon froze");
            at
        });
        t += 1;
    }
    let at = frozen.unwrap_or_else(|| panic!("{what}: never froze in {steps} steps"));
    let then = weights(h);
    for k in 0..100 {
        step(h, t + k);
    }
    assert!(prediction(h, BAD).is_finite(), "{what}: prediction");
    assert!(prediction(h, GOOD).is_finite(), "{what}: the healthy demon");
    if let Some(then) = then {
        let now = weights(h).unwrap();
        assert!(finite(&now), "{what}: a stored weight is not finite");
        assert_eq!(bits(&then), bits(&now), "{what}: the frozen weights moved");
    }
    at
}

#[test]
fn a_cumulant_beyond_f32_freezes_its_demon_before_a_weight_overflows() {
    // The cumulant grows tenfold a step to 1e300: delta stays finite in f64
    // while alpha delta, and so the weights, leave f32's range near 1e38.
    let growing = Cumulant::custom(|o| o[3]);
    let signal = |t: u64| 10f64.powi((t as i32 - 20).clamp(0, 300));
    // Autostep demons hold f64 weights, whose range the cumulant never leaves.
    for learner in LEARNERS.into_iter().filter(|&l| l != Learner::Autostep) {
        for method in METHODS {
            let what = format!("{learner:?} {method:?}");
            let mut h = horde(learner, method, Some(growing.clone()), 0.1);
            let alone = horde(learner, method, None, 0.1);
            let at = freezes_at_finite_weights(&mut h, alone, &what, 400, signal);
            eprintln!("{what}: froze at step {at}");
        }
    }
}

#[test]
fn a_diverging_demon_freezes_at_finite_weights() {
    // alpha = 3 / |x| on a cumulant of 1: the step overshoots threefold and the
    // weights oscillate with growing amplitude until they would overflow.
    for learner in LEARNERS.into_iter().filter(|&l| l != Learner::Autostep) {
        for method in METHODS {
            let what = format!("{learner:?} {method:?}");
            let mut h = horde(learner, method, Some(Cumulant::Constant(1.0)), 3.0);
            let alone = horde(learner, method, None, 3.0);
            let at = freezes_at_finite_weights(&mut h, alone, &what, 20_000, |_| 0.0);
            eprintln!("{what}: diverged, froze at step {at}");
        }
    }
}

#[test]
fn a_control_demon_with_a_nan_reward_freezes_and_the_others_do_not() {
    let mut b = Horde::builder(coder()).threads(1);
    b.add(DemonSpec::new(
        "good",
        Question::new(Cumulant::Sensor(0), 0.9).with_policy(TargetPolicy::Fixed(0)),
        Answer::td(0.5, StepSize::PerActive(0.1)),
    ))
    .unwrap();
    let control = b
        .add_control(ControlSpec {
            name: "control".into(),
            cumulant: Cumulant::custom(|o| if o[3] > 0.5 { f64::NAN } else { o[0] }),
            continuation: StateValue::Constant(0.9),
            lambda: StateValue::Constant(0.5),
            target: Target::Greedy,
            alpha: StepSize::PerActive(0.1),
            beta: StepSize::PerActive(0.01),
            actions: 2,
        })
        .unwrap();
    let mut h = b.build().unwrap();
    let mut rng = Lcg(9);
    h.start(&observation(&mut rng, 0.0)).unwrap();
    let mut before = Vec::new();
    for t in 0..300u64 {
        if t == 100 {
            before = h.action_values(control).unwrap().to_vec();
        }
        let taken = ActionTaken {
            action: rng.below(2),
            probability: 0.5,
        };
        h.step_after(
            taken,
            &observation(&mut rng, if t == 100 { 1.0 } else { 0.0 }),
            false,
        )
        .unwrap();
    }
    assert_eq!(h.nonfinite(), vec![(control, 100)]);
    let q = h.action_values(control).unwrap();
    assert!(finite(q) && finite(&before));
    assert!(prediction(&h, GOOD).is_finite());
}

#[test]
fn the_test_coder_leaves_sensor_3_out_of_the_features() {
    let c = coder();
    let mut x = Vec::new();
    let mut y = Vec::new();
    c.active(&[0.2, 0.3, 0.4, 0.0], &mut x);
    c.active(&[0.2, 0.3, 0.4, 1.0], &mut y);
    assert_eq!(x, y);
}
