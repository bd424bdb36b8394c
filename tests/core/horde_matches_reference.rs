//! The batched horde computes what the plain per-demon reference computes:
//! a random mix of learners, continuations and trace decays (constant and
//! state-dependent), step sizes, cumulants, terminal values and episode ends,
//! 1,000 steps, every prediction compared at every step.

use std::sync::Arc;

use horde::features::{FeatureMap, TileCoder, TileCoderBuilder, TileGroup};
use horde::horde::TraceMethod;
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Horde, ReferenceHorde};

use crate::common::Lcg;

pub(crate) const SENSORS: usize = 3;

pub(crate) fn coder() -> TileCoder {
    TileCoderBuilder::new(SENSORS, 4)
        .group(TileGroup::single(0, 0.0, 1.0, 6))
        .group(TileGroup::single(1, 0.0, 1.0, 5))
        .group(TileGroup::joint(&[(0, 0.0, 1.0, 3), (2, 0.0, 1.0, 3)]))
        .bias(true)
        .build()
        .unwrap()
}

/// One of the first `kinds` of: a sensor, a sensor above a threshold,
/// `custom`, the constant 1.
fn random_cumulant(rng: &mut Lcg, custom: &Cumulant, kinds: usize) -> Cumulant {
    match (rng.next() * kinds as f64) as usize {
        0 => Cumulant::Sensor(rng.pick(&[0, 1, 2])),
        1 => Cumulant::Above {
            sensor: rng.pick(&[0, 1, 2]),
            threshold: rng.next(),
        },
        2 => custom.clone(),
        _ => Cumulant::Constant(1.0),
    }
}

pub(crate) fn random_demons(rng: &mut Lcg, count: usize, off_policy: bool) -> Vec<DemonSpec> {
    let soft = TargetPolicy::custom(|o, a| if (a == 0) == (o[2] > 0.5) { 0.7 } else { 0.3 });
    let policies = [
        TargetPolicy::OnPolicy,
        TargetPolicy::Fixed(0),
        TargetPolicy::Fixed(1),
        soft,
    ];
    let gamma_fn = StateValue::custom(|o| if o[0] > 0.85 { 0.0 } else { 0.95 });
    let lambda_fn = StateValue::custom(|o| 0.5 + 0.5 * o[1]);
    let gammas = [
        StateValue::Constant(0.0),
        StateValue::Constant(0.5),
        StateValue::Constant(0.9),
        StateValue::Constant(0.99),
        gamma_fn,
    ];
    let lambdas = [
        StateValue::Constant(0.0),
        StateValue::Constant(0.7),
        StateValue::Constant(1.0),
        lambda_fn,
    ];
    let learners = [
        Learner::Td(Trace::Accumulating),
        Learner::Td(Trace::Replacing),
        Learner::TrueOnline,
        Learner::Gtd,
    ];
    let custom_cumulant = Cumulant::Custom(Arc::new(|o: &[f64]| o[0] * o[1] - 0.2));
    (0..count)
        .map(|i| {
            let cumulant = random_cumulant(rng, &custom_cumulant, 4);
            let terminal = rng.pick(&[
                Cumulant::Constant(0.0),
                Cumulant::Constant(2.5),
                Cumulant::Sensor(2),
            ]);
            let learner = rng.pick(&learners);
            let gamma = rng.pick(&gammas);
            let policy = if off_policy && learner != Learner::TrueOnline {
                rng.pick(&policies)
            } else {
                TargetPolicy::OnPolicy
            };
            // Importance ratios up to 2 make the trace's variance grow without
            // bound when 2 (gamma lambda)^2 > 1: keep off-policy lambdas small.
            let lambda = if policy.is_on_policy() {
                rng.pick(&lambdas)
            } else {
                rng.pick(&[StateValue::Constant(0.0), StateValue::Constant(0.5)])
            };
            // Keep every demon stable: an accumulating trace grows to about
            // |x| / (1 - gamma lambda), and alpha times that must stay below 1.
            let most = |v: &StateValue, at_most: f64| v.constant().unwrap_or(at_most);
            let mut stable = 1.0 - most(&gamma, 0.95) * most(&lambda, 1.0);
            if !policy.is_on_policy() {
                stable *= 0.25;
            }
            let step_size = if learner == Learner::TrueOnline {
                // True online groups are keyed by step size too: draw from a few.
                rng.pick(&[
                    StepSize::Fixed(0.01 * stable),
                    StepSize::PerActive(0.1 * stable),
                ])
            } else if rng.next() < 0.5 {
                StepSize::Fixed(stable * (0.01 + 0.03 * rng.next()))
            } else {
                StepSize::PerActive(stable * (0.1 + 0.4 * rng.next()))
            };
            let question = Question::new(cumulant, gamma)
                .with_terminal(terminal)
                .with_policy(policy);
            let answer = if learner == Learner::Gtd {
                let secondary = match step_size {
                    StepSize::Fixed(a) => StepSize::Fixed(a * (0.1 + 0.4 * rng.next())),
                    StepSize::PerActive(a) => StepSize::PerActive(a * (0.1 + 0.4 * rng.next())),
                };
                Answer::gtd(lambda, step_size, secondary)
            } else {
                Answer::td(lambda, step_size).with_learner(learner)
            };
            DemonSpec::new(format!("demon {i}"), question, answer)
        })
        .collect()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

fn run(method: TraceMethod, block: usize, threads: usize, off_policy: bool) {
    run_with(method, block, threads, off_policy, 0.03);
}

/// `end_p`: the chance of an episode end per step.
fn run_with(method: TraceMethod, block: usize, threads: usize, off_policy: bool, end_p: f64) {
    let mut rng = Lcg(7);
    let specs = random_demons(&mut rng, 300, off_policy);
    let fast = compare(specs, method, block, threads, off_policy, end_p, &mut rng);
    assert!(fast.groups().len() > 20, "the mix should make many groups");
}

/// Three groups of 150 demons (TD with accumulating and with replacing
/// traces, off-policy where asked, and true online), cumulants and step
/// sizes drawn as in [`random_demons`]: blocks of 150 demons, whose columns
/// are padded to 160 lanes.
fn large_groups(rng: &mut Lcg, off_policy: bool) -> Vec<DemonSpec> {
    let gamma_fn = StateValue::custom(|o| if o[0] > 0.85 { 0.0 } else { 0.95 });
    let lambda_fn = StateValue::custom(|o| 0.5 + 0.5 * o[1]);
    let custom_cumulant = Cumulant::Custom(Arc::new(|o: &[f64]| o[0] * o[1] - 0.2));
    (0..450)
        .map(|i| {
            let cumulant = random_cumulant(rng, &custom_cumulant, 3);
            let alpha = 0.002 + 0.005 * rng.next();
            let (question, answer) = match i % 3 {
                0 => (
                    Question::new(cumulant, StateValue::Constant(0.9)),
                    Answer::td(StateValue::Constant(0.7), StepSize::Fixed(alpha)),
                ),
                1 => {
                    let policy = if off_policy {
                        TargetPolicy::Fixed(1)
                    } else {
                        TargetPolicy::OnPolicy
                    };
                    let lambda = if off_policy {
                        StateValue::Constant(0.5)
                    } else {
                        lambda_fn.clone()
                    };
                    (
                        Question::new(cumulant, gamma_fn.clone()).with_policy(policy),
                        Answer::td(lambda, StepSize::PerActive(10.0 * alpha))
                            .with_learner(Learner::Td(Trace::Replacing)),
                    )
                }
                _ => (
                    Question::new(cumulant, StateValue::Constant(0.5))
                        .with_terminal(Cumulant::Sensor(2)),
                    Answer::td(StateValue::Constant(1.0), StepSize::Fixed(0.003))
                        .with_learner(Learner::TrueOnline),
                ),
            };
            DemonSpec::new(format!("demon {i}"), question, answer)
        })
        .collect()
}

/// Blocks of at least 128 demons have their columns padded to whole cache
/// lines: the padding must change no demon's numbers.
#[test]
fn padded_blocks_match_reference() {
    for (method, off_policy) in [
        (TraceMethod::DEFERRED, false),
        (TraceMethod::DEFERRED, true),
        (TraceMethod::DIRECT, false),
    ] {
        let mut rng = Lcg(11);
        let specs = large_groups(&mut rng, off_policy);
        let fast = compare(specs, method, 150, 2, off_policy, 0.03, &mut rng);
        assert_eq!(fast.groups().len(), 3);
    }
}

/// Steps `specs` as a horde (`method`, blocks of at most `block` demons,
/// `threads` threads) and as the per-demon reference over 1,000 steps with
/// episodes ending with chance `end_p`, checking every prediction on every
/// step and every weight at the end; returns the horde.
fn compare(
    specs: Vec<DemonSpec>,
    method: TraceMethod,
    block: usize,
    threads: usize,
    off_policy: bool,
    end_p: f64,
    rng: &mut Lcg,
) -> Horde {
    let mut b = Horde::builder(coder())
        .trace_method(method)
        .block_demons(block)
        .threads(threads);
    for s in &specs {
        b.add(s.clone()).unwrap();
    }
    let mut fast = b.build().unwrap();
    let mut slow = ReferenceHorde::new(coder(), specs).unwrap();

    let mut o = vec![0.5; SENSORS];
    fast.start(&o).unwrap();
    slow.start(&o).unwrap();
    let mut episodes = 0;
    let mut worst: f64 = 0.0;
    for t in 0..1000 {
        for x in &mut o {
            *x = (*x + 0.15 * (rng.next() - 0.5)).clamp(0.0, 1.0);
        }
        let terminal = rng.next() < end_p;
        if off_policy {
            // A uniform behaviour policy over two actions.
            let taken = ActionTaken {
                action: usize::from(rng.next() < 0.5),
                probability: 0.5,
            };
            fast.step_after(taken, &o, terminal).unwrap();
            slow.step_after(taken, &o, terminal).unwrap();
        } else {
            fast.step(&o, terminal).unwrap();
            slow.step(&o, terminal).unwrap();
        }
        if terminal {
            episodes += 1;
            if rng.next() < 0.5 {
                for x in &mut o {
                    *x = rng.next();
                }
                fast.start(&o).unwrap();
                slow.start(&o).unwrap();
            }
        }
        for (i, (&a, &b)) in fast
            .predictions()
            .iter()
            .zip(slow.predictions())
            .enumerate()
        {
            worst = worst.max((a - b).abs() / b.abs().max(1.0));
            assert!(
                close(a, b, 1e-5),
                "step {t}, demon {i}: batched {a} vs reference {b}: {:?}",
                slow.demons()[i].spec()
            );
        }
    }
    assert!(episodes > 10 || end_p == 0.0);
    for (i, d) in slow.demons().iter().enumerate() {
        let w = fast.weights(fast.id(i).unwrap()).unwrap();
        for (j, (&a, &b)) in w.iter().zip(d.weights()).enumerate() {
            assert!(
                close(a, b, 1e-5),
                "demon {i}, weight {j}: batched {a} vs reference {b}"
            );
        }
    }
    let biggest = slow
        .predictions()
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "{method:?}, block {block}: worst relative prediction error {worst:.2e}, largest |v| {biggest:.1}"
    );
    fast
}

#[test]
fn auto_matches_reference() {
    run(TraceMethod::Auto, 7, 1, false);
}

#[test]
fn deferred_matches_reference() {
    run(TraceMethod::DEFERRED, 7, 1, false);
}

#[test]
fn deferred_with_frequent_rebases_matches_reference() {
    run(TraceMethod::Deferred { rebase_below: 0.5 }, 16, 2, false);
}

/// No episode ends and an epoch every step or two: the ring of epochs fills
/// again and again, so columns idle for many epochs are folded on their own,
/// and weights that waited many epochs are compared too.
#[test]
fn deferred_with_a_full_ring_of_epochs_matches_reference() {
    run_with(
        TraceMethod::Deferred { rebase_below: 0.5 },
        16,
        2,
        false,
        0.0,
    );
    run_with(
        TraceMethod::Deferred { rebase_below: 0.5 },
        11,
        1,
        true,
        0.0,
    );
}

#[test]
fn direct_exact_matches_reference() {
    run(TraceMethod::Direct { threshold: 0.0 }, 5, 1, false);
}

#[test]
fn off_policy_td_and_gtd_deferred_matches_reference() {
    run(TraceMethod::DEFERRED, 9, 2, true);
}

#[test]
fn off_policy_td_and_gtd_direct_matches_reference() {
    run(TraceMethod::Direct { threshold: 0.0 }, 9, 1, true);
}

#[test]
fn nexting_coder_shape() {
    let c = horde::workload::tile_coder();
    assert_eq!(c.len(), 5929);
    assert_eq!(c.max_active(), 457);
}

/// Importance ratios of 2 with gamma lambda near 0.8 make the trace grow
/// along runs of the target's action: its scale P passes 16 and the epoch
/// closes upwards too (and a ratio of 0 cuts it), still matching the
/// per-demon reference.
#[test]
fn a_growing_off_policy_trace_closes_epochs_upwards_and_matches_reference() {
    let spec = |i: usize, gamma: f64| {
        DemonSpec::new(
            format!("off {i}"),
            Question::new(Cumulant::Sensor(i % SENSORS), gamma).with_policy(TargetPolicy::Fixed(0)),
            Answer::td(0.9, StepSize::PerActive(0.002)),
        )
    };
    let specs: Vec<DemonSpec> = (0..8).map(|i| spec(i, [0.9, 0.95][i % 2])).collect();
    let mut b = Horde::builder(coder())
        .trace_method(TraceMethod::DEFERRED)
        .threads(1);
    for s in &specs {
        b.add(s.clone()).unwrap();
    }
    let mut fast = b.build().unwrap();
    let mut slow = ReferenceHorde::new(coder(), specs).unwrap();
    let mut rng = Lcg(21);
    let mut o = vec![0.5; SENSORS];
    fast.start(&o).unwrap();
    slow.start(&o).unwrap();
    let (mut run, mut longest) = (0, 0);
    for t in 0..3000 {
        for x in &mut o {
            *x = (*x + 0.1 * (rng.next() - 0.5)).clamp(0.0, 1.0);
        }
        // mu(0) = 0.5: the target's action has ratio 2, the other 0.
        let action = usize::from(rng.next() >= 0.5);
        let probability = 0.5;
        run = if action == 0 { run + 1 } else { 0 };
        longest = longest.max(run);
        let taken = ActionTaken {
            action,
            probability,
        };
        fast.step_after(taken, &o, false).unwrap();
        slow.step_after(taken, &o, false).unwrap();
        for (i, (&a, &b)) in fast
            .predictions()
            .iter()
            .zip(slow.predictions())
            .enumerate()
        {
            assert!(
                close(a, b, 1e-5),
                "step {t}, demon {i}: batched {a} vs reference {b}"
            );
        }
    }
    assert!(longest >= 8, "some runs of ratio 2 grow the trace past 16");
    for (i, d) in slow.demons().iter().enumerate() {
        let w = fast.weights(fast.id(i).unwrap()).unwrap();
        for (j, (&a, &b)) in w.iter().zip(d.weights()).enumerate() {
            assert!(
                close(a, b, 1e-5),
                "demon {i}, weight {j}: batched {a} vs reference {b}"
            );
        }
    }
}
