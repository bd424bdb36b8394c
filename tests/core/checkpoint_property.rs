//! Saving and loading at random steps of random hordes (every demon kind,
//! random continuations, trace decays, targets, behaviour probabilities,
//! episode ends, trace methods and thread counts) always succeeds, and the
//! reloaded horde continues bit for bit.

use proptest::prelude::*;

use horde::horde::{ControlSpec, RupeeParams, TraceMethod};
use horde::learn::{Answer, Learner, StepSize, Trace};
use horde::question::Target;
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Horde};

use crate::common::{Lcg, kinds};

/// A demon of the recipe: its kind, gamma, lambda and target.
#[derive(Clone, Debug)]
enum Kind {
    Td {
        replacing: bool,
        target: Target_,
    },
    TrueOnline,
    Gtd {
        target: Target_,
    },
    Autostep,
    /// A greedy-GQ control demon and a GTD demon about its greedy policy.
    Control,
}

/// A target policy of the recipe.
#[derive(Clone, Copy, Debug)]
enum Target_ {
    OnPolicy,
    Fixed(usize),
    Soft,
}

#[derive(Clone, Debug)]
struct Recipe {
    demons: Vec<(Kind, f64, f64)>,
    method: TraceMethod,
    threads: usize,
    rupee: bool,
}

fn target() -> impl Strategy<Value = Target_> {
    prop_oneof![
        Just(Target_::OnPolicy),
        (0..2usize).prop_map(Target_::Fixed),
        Just(Target_::Soft)
    ]
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        4 => (any::<bool>(), target()).prop_map(|(replacing, target)| Kind::Td { replacing, target }),
        1 => Just(Kind::TrueOnline),
        2 => target().prop_map(|target| Kind::Gtd { target }),
        1 => Just(Kind::Autostep),
        1 => Just(Kind::Control),
    ]
}

fn unit() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1.0), 0.0..1.0f64, Just(0.9)]
}

fn recipe() -> impl Strategy<Value = Recipe> {
    (
        prop::collection::vec((kind(), unit(), unit()), 1..8),
        prop_oneof![
            Just(TraceMethod::Auto),
            Just(TraceMethod::DIRECT),
            Just(TraceMethod::DEFERRED)
        ],
        1..=2usize,
        any::<bool>(),
    )
        .prop_map(|(demons, method, threads, rupee)| Recipe {
            demons,
            method,
            threads,
            rupee,
        })
}

fn policy(t: Target_) -> TargetPolicy {
    match t {
        Target_::OnPolicy => TargetPolicy::OnPolicy,
        Target_::Fixed(a) => TargetPolicy::Fixed(a),
        Target_::Soft => {
            TargetPolicy::custom(|o, a| if (a == 0) == (o[2] > 0.5) { 0.8 } else { 0.2 })
        }
    }
}

fn build(r: &Recipe) -> Horde {
    let mut b = Horde::builder(kinds::coder())
        .threads(r.threads)
        .trace_method(r.method);
    let a = StepSize::PerActive(0.05);
    let beta = StepSize::PerActive(0.01);
    let mut monitor = None;
    // One control demon at most: every control demon of a horde must agree on the actions.
    let mut control = None;
    for (k, (kind, gamma, lambda)) in r.demons.iter().enumerate() {
        let (gamma, lambda) = (*gamma, *lambda);
        let q = Question::new(Cumulant::Sensor(k % 3), gamma);
        let spec = |q: Question, answer| DemonSpec::new(format!("demon {k}"), q, answer);
        match kind {
            Kind::Td { replacing, target } => {
                let trace = if *replacing {
                    Trace::Replacing
                } else {
                    Trace::Accumulating
                };
                let id = b
                    .add(spec(
                        q.with_policy(policy(*target)),
                        Answer::td(lambda, a).with_learner(Learner::Td(trace)),
                    ))
                    .unwrap();
                if !replacing && monitor.is_none() {
                    monitor = Some(id);
                }
            }
            Kind::TrueOnline => {
                b.add(spec(
                    q,
                    Answer::td(lambda, a).with_learner(Learner::TrueOnline),
                ))
                .unwrap();
            }
            Kind::Gtd { target } => {
                b.add(spec(
                    q.with_policy(policy(*target)),
                    Answer::gtd(lambda, a, beta),
                ))
                .unwrap();
            }
            Kind::Autostep => {
                b.add(spec(
                    q,
                    Answer::td(lambda, a).with_learner(Learner::Autostep),
                ))
                .unwrap();
            }
            Kind::Control => {
                let id = *control.get_or_insert_with(|| {
                    b.add_control(ControlSpec {
                        name: format!("control {k}"),
                        cumulant: Cumulant::Sensor(k % 3),
                        continuation: StateValue::Constant(gamma),
                        lambda: StateValue::Constant(lambda),
                        target: Target::Greedy,
                        alpha: a,
                        beta,
                        actions: 2,
                    })
                    .unwrap()
                });
                let greedy = TargetPolicy::Control {
                    demon: id.index(),
                    target: Target::Greedy,
                };
                b.add(spec(
                    Question::new(Cumulant::Constant(1.0), gamma).with_policy(greedy),
                    Answer::gtd(lambda, a, beta),
                ))
                .unwrap();
            }
        }
    }
    if let (true, Some(id)) = (r.rupee, monitor) {
        b = b.monitor_rupee(id, RupeeParams::default());
    }
    b.build().unwrap()
}

/// Everything a horde shows, as bits.
fn bits(h: &Horde) -> Vec<u64> {
    let mut v: Vec<u64> = h.predictions().iter().map(|p| p.to_bits()).collect();
    for id in h.ids() {
        v.extend(h.weights(id).into_iter().flatten().map(f64::to_bits));
        v.extend(
            h.action_values(id)
                .into_iter()
                .flatten()
                .map(|q| q.to_bits()),
        );
        v.extend(h.rupee(id).map(f64::to_bits));
        if let Some(d) = h.diagnostics(id) {
            v.extend([
                d.ude.to_bits(),
                d.delta_mean.to_bits(),
                d.delta_sd.to_bits(),
            ]);
        }
    }
    v.push(h.steps());
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_hordes_reload_at_random_steps_and_continue_bit_for_bit(
        r in recipe(),
        seed in any::<u64>(),
        steps in 50..400usize,
        end in 0.0..0.3f64,
        reload in 0.05..0.6f64,
    ) {
        let dir = std::env::temp_dir().join(format!("horde-prop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{seed}.ckpt"));
        let mut rng = Lcg(seed);
        let mut obs = || vec![rng.next(), rng.next(), rng.next()];
        let (mut a, mut b) = (build(&r), build(&r));
        let start = obs();
        a.start(&start).unwrap();
        b.start(&start).unwrap();
        let mut rng = Lcg(seed ^ 0x9e37_79b9_7f4a_7c15);
        let mut reloads = 0;
        for t in 0..steps {
            let o = vec![rng.next(), rng.next(), rng.next()];
            let mu0 = rng.range(0.2, 0.8);
            let action = usize::from(rng.next() >= mu0);
            let taken = ActionTaken { action, probability: if action == 0 { mu0 } else { 1.0 - mu0 } };
            let terminal = rng.next() < end;
            a.step_after(taken, &o, terminal).unwrap();
            b.step_after(taken, &o, terminal).unwrap();
            if rng.next() < reload {
                a.save_checkpoint(&path).unwrap();
                let mut fresh = build(&r);
                if let Err(e) = fresh.load_checkpoint(&path) {
                    panic!("step {t}: a horde refused its own checkpoint: {e}");
                }
                b = fresh;
                reloads += 1;
            }
            prop_assert_eq!(bits(&a), bits(&b), "step {} after {} reloads", t, reloads);
        }
        let _ = std::fs::remove_file(&path);
    }
}
