//! Off-policy hordes whose targets differ from the behaviour, so that rho
//! takes values 0 (a cut), below 1 and above 1, with episode ends, against
//! the plain per-demon reference: every off-policy learner, both trace rules,
//! every trace method, on 1 and 2 threads.

use horde::horde::TraceMethod;
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Horde, ReferenceHorde};

use crate::common::Lcg;
use crate::common::kinds::coder;

const STEPS: usize = 1_500;

/// pi(0 | o): a target that prefers action 0 where o[2] > 0.5.
fn soft(o: &[f64], a: usize) -> f64 {
    let p0 = if o[2] > 0.5 { 0.8 } else { 0.3 };
    if a == 0 { p0 } else { 1.0 - p0 }
}

/// Demons of one learner under three targets, four continuations (one
/// state-dependent) and two trace decays, with terminal values.
fn demons(learner: Learner) -> Vec<DemonSpec> {
    let policies = [
        TargetPolicy::Fixed(0),
        TargetPolicy::Fixed(1),
        TargetPolicy::custom(soft),
    ];
    let gammas = [
        StateValue::Constant(0.0),
        StateValue::Constant(0.6),
        StateValue::Constant(0.9),
        StateValue::custom(|o| if o[0] > 0.9 { 0.0 } else { 0.8 }),
    ];
    let mut specs = Vec::new();
    for (p, policy) in policies.iter().enumerate() {
        for (g, gamma) in gammas.iter().enumerate() {
            for (l, lambda) in [0.0, 0.5].into_iter().enumerate() {
                let k = specs.len();
                let question = Question::new(Cumulant::Sensor(k % 3), gamma.clone())
                    .with_terminal(Cumulant::Constant(0.5 * l as f64))
                    .with_policy(policy.clone());
                let alpha = StepSize::PerActive(0.02 + 0.01 * (p + g) as f64);
                let answer = match learner {
                    Learner::Gtd => Answer::gtd(lambda, alpha, StepSize::PerActive(0.005)),
                    _ => Answer::td(lambda, alpha).with_learner(learner),
                };
                specs.push(DemonSpec::new(format!("{learner:?} {k}"), question, answer));
            }
        }
    }
    specs
}

/// One step of experience: the observation, the action taken with mu, an episode end.
struct Step {
    observation: Vec<f64>,
    taken: ActionTaken,
    terminal: bool,
}

fn stream(seed: u64) -> Vec<Step> {
    let mut rng = Lcg(seed);
    (0..STEPS)
        .map(|_| {
            let mu0 = rng.range(0.3, 0.7);
            let action = usize::from(rng.next() >= mu0);
            Step {
                observation: vec![rng.next(), rng.next(), rng.next()],
                taken: ActionTaken {
                    action,
                    probability: if action == 0 { mu0 } else { 1.0 - mu0 },
                },
                terminal: rng.next() < 0.04,
            }
        })
        .collect()
}

/// The worst error of the batched horde against the reference over the
/// stream, relative to max(1, |reference|): predictions at every step,
/// weights at the end.
fn against_reference(learner: Learner, method: TraceMethod) -> f64 {
    let specs = demons(learner);
    let mut b = Horde::builder(coder()).threads(1).trace_method(method);
    for s in specs.clone() {
        b.add(s).unwrap();
    }
    let mut horde = b.build().unwrap();
    let mut reference = ReferenceHorde::new(coder(), specs).unwrap();
    let steps = stream(7);
    let start = [0.5, 0.5, 0.5];
    horde.start(&start).unwrap();
    reference.start(&start).unwrap();
    let mut worst = 0.0f64;
    let mut compare = |a: &[f64], b: &[f64]| {
        for (x, y) in a.iter().zip(b) {
            assert!(
                x.is_finite(),
                "{learner:?} {method:?}: a non-finite prediction"
            );
            worst = worst.max((x - y).abs() / y.abs().max(1.0));
        }
    };
    for s in &steps {
        horde
            .step_after(s.taken, &s.observation, s.terminal)
            .unwrap();
        reference
            .step_after(s.taken, &s.observation, s.terminal)
            .unwrap();
        compare(horde.predictions(), reference.predictions());
    }
    for (i, d) in reference.demons().iter().enumerate() {
        let w = horde.weights(horde.id(i).unwrap()).unwrap();
        compare(&w, d.weights());
    }
    worst
}

/// Every prediction's bits over 200 steps of a horde just large enough to
/// run in parallel (576 demons over the nexting features' 457 active, 263k
/// updates a step; 24 groups of 24 demons, one block each).
fn parallel_bits(learner: Learner, method: TraceMethod, threads: usize) -> Vec<u64> {
    use horde::workload::{Sensors, tile_coder};
    let mut b = Horde::builder(tile_coder())
        .threads(threads)
        .trace_method(method)
        .block_demons(64);
    for copy in 0..24 {
        for (k, mut s) in demons(learner).into_iter().enumerate() {
            s.question.cumulant = Cumulant::Sensor((copy * 24 + k) % 57);
            b.add(s).unwrap();
        }
    }
    let mut horde = b.build().unwrap();
    assert_eq!(
        horde.threads_in_step(),
        threads,
        "the horde must step on {threads} threads"
    );
    let mut sensors = Sensors::new(3);
    horde.start(sensors.values()).unwrap();
    let mut bits = Vec::new();
    for s in stream(11).iter().take(200) {
        horde
            .step_after(s.taken, sensors.step(), s.terminal)
            .unwrap();
        bits.extend(horde.predictions().iter().map(|p| p.to_bits()));
    }
    bits
}

#[test]
fn the_stream_has_cuts_and_ratios_on_both_sides_of_one() {
    let steps = stream(7);
    let fixed0: Vec<f64> = steps
        .iter()
        .map(|s| f64::from(u8::from(s.taken.action == 0)) / s.taken.probability)
        .collect();
    assert!(fixed0.contains(&0.0));
    assert!(fixed0.iter().any(|&r| r > 1.0 + 0.3));
    let soft_ratios: Vec<f64> = steps
        .iter()
        .map(|s| soft(&s.observation, s.taken.action) / s.taken.probability)
        .collect();
    assert!(soft_ratios.iter().any(|&r| r < 0.7) && soft_ratios.iter().any(|&r| r > 1.3));
    assert!(steps.iter().filter(|s| s.terminal).count() > 20);
}

#[test]
fn off_policy_hordes_match_the_reference_for_every_learner_trace_and_method() {
    let learners = [
        Learner::Td(Trace::Accumulating),
        Learner::Td(Trace::Replacing),
        Learner::Gtd,
    ];
    let methods = [
        TraceMethod::Auto,
        TraceMethod::DIRECT,
        TraceMethod::DEFERRED,
    ];
    for learner in learners {
        for method in methods {
            let worst = against_reference(learner, method);
            eprintln!("{learner:?} {method:?}: worst relative error {worst:.2e}");
            // f32 weights against f64: the direct and deferred paths reach
            // about 1e-6 here; a misplaced rho is off by far more than 1e-4.
            assert!(worst < 1e-4, "{learner:?} {method:?}: {worst:.2e}");
        }
    }
}

#[test]
fn off_policy_hordes_are_bit_identical_on_one_and_two_threads() {
    let learners = [
        Learner::Td(Trace::Accumulating),
        Learner::Td(Trace::Replacing),
        Learner::Gtd,
    ];
    for learner in learners {
        for method in [
            TraceMethod::Auto,
            TraceMethod::DIRECT,
            TraceMethod::DEFERRED,
        ] {
            let one = parallel_bits(learner, method, 1);
            assert!(
                one == parallel_bits(learner, method, 2),
                "{learner:?} {method:?}: 1 and 2 threads differ"
            );
        }
    }
}
