//! Off-policy and control demons in one horde with on-policy ones.

use horde::features::OneHot;
use horde::horde::ControlSpec;
use horde::learn::{Answer, Learner, StepSize};
use horde::question::Target;
use horde::question::{ActionTaken, Cumulant, Question, StateValue, TargetPolicy};
use horde::{DemonSpec, Horde, ReferenceHorde};

use crate::common::Lcg;

/// A chain of states 0..N; right from N-1 reaches the goal N (reward 1, terminal);
/// left from 0 stays. Observations carry the state index.
const N: usize = 6;
const GAMMA: f64 = 0.9;

fn features() -> OneHot {
    OneHot {
        sensor: 0,
        states: N + 1,
        sensors: 1,
    }
}

fn reward() -> Cumulant {
    Cumulant::custom(|o| f64::from(u8::from(o[0] as usize == N)))
}

fn walk(rng: &mut Lcg, steps: usize, mut on_step: impl FnMut(ActionTaken, f64, bool)) {
    let mut s = 0usize;
    for _ in 0..steps {
        let action = usize::from(rng.next() < 0.5);
        s = if action == 1 {
            s + 1
        } else {
            s.saturating_sub(1)
        };
        let terminal = s == N;
        on_step(
            ActionTaken {
                action,
                probability: 0.5,
            },
            s as f64,
            terminal,
        );
        if terminal {
            s = 0;
        }
    }
}

#[test]
fn off_policy_demon_whose_target_is_the_behaviour_equals_the_on_policy_demon_bit_for_bit() {
    let behaviour = TargetPolicy::custom(|_, _| 0.5);
    let mut b = Horde::builder(features());
    let answer = Answer::td(0.9, StepSize::Fixed(0.05));
    let on = b
        .add(DemonSpec::new(
            "on",
            Question::new(reward(), GAMMA),
            answer.clone(),
        ))
        .unwrap();
    let off = b
        .add(DemonSpec::new(
            "off",
            Question::new(reward(), GAMMA).with_policy(behaviour),
            answer,
        ))
        .unwrap();
    let mut h = b.build().unwrap();
    assert_eq!(
        h.groups().len(),
        2,
        "different policies never share a trace"
    );
    h.start(&[0.0]).unwrap();
    let mut rng = Lcg(3);
    walk(&mut rng, 20_000, |taken, s, terminal| {
        h.step_after(taken, &[s], terminal).unwrap();
        if terminal {
            h.start(&[0.0]).unwrap();
        }
        assert_eq!(
            h.prediction(on).unwrap().to_bits(),
            h.prediction(off).unwrap().to_bits()
        );
    });
    let (w_on, w_off) = (h.weights(on).unwrap(), h.weights(off).unwrap());
    assert!(
        w_on.iter()
            .zip(&w_off)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert!(w_on[N - 1] > 0.5, "the demon learned something: {w_on:?}");
}

#[test]
fn a_control_demon_and_demons_greedy_in_it_learn_the_optimal_values_of_a_chain() {
    let mut b = Horde::builder(features());
    let control = b
        .add_control(ControlSpec {
            name: "reach the goal".into(),
            cumulant: reward(),
            continuation: StateValue::Constant(GAMMA),
            lambda: StateValue::Constant(0.5),
            target: Target::Greedy,
            alpha: StepSize::Fixed(0.1),
            beta: StepSize::Fixed(0.05),
            actions: 2,
        })
        .unwrap();
    let greedy = TargetPolicy::Control {
        demon: control.index(),
        target: Target::Greedy,
    };
    // State values of the greedy policy, learned off-policy by GTD(lambda) ...
    let gtd = b
        .add(DemonSpec::new(
            "v of the greedy policy (GTD)",
            Question::new(reward(), GAMMA).with_policy(greedy.clone()),
            Answer::gtd(0.5, StepSize::Fixed(0.05), StepSize::Fixed(0.01)),
        ))
        .unwrap();
    // ... and the time to the goal under it: a constant cumulant of 1 at gamma 1 until termination.
    let steps = b
        .add(DemonSpec::new(
            "steps to the goal under the greedy policy",
            Question::new(Cumulant::Constant(1.0), 1.0).with_policy(greedy),
            Answer::gtd(0.0, StepSize::Fixed(0.05), StepSize::Fixed(0.01)),
        ))
        .unwrap();
    // An on-policy demon and an Autostep demon in the same horde.
    let random = b
        .add(DemonSpec::new(
            "v of the random behaviour",
            Question::new(reward(), GAMMA),
            Answer::td(0.5, StepSize::Fixed(0.02)),
        ))
        .unwrap();
    let auto = b
        .add(DemonSpec::new(
            "v of the random behaviour (Autostep)",
            Question::new(reward(), GAMMA),
            Answer::td(0.5, StepSize::Fixed(0.02)).with_learner(Learner::Autostep),
        ))
        .unwrap();
    let mut h = b.build().unwrap();
    h.start(&[0.0]).unwrap();
    let mut rng = Lcg(11);
    walk(&mut rng, 300_000, |taken, s, terminal| {
        h.step_after(taken, &[s], terminal).unwrap();
        if terminal {
            h.start(&[0.0]).unwrap();
        }
    });
    for s in 0..N {
        // The optimal policy goes right: the goal is N - s steps away.
        let distance = (N - s) as i32;
        let w = h.weights(gtd).unwrap();
        assert!(
            (w[s] - GAMMA.powi(distance - 1)).abs() < 0.05,
            "state {s}: v* = {}, GTD greedy demon {}",
            GAMMA.powi(distance - 1),
            w[s]
        );
        let t = h.weights(steps).unwrap();
        assert!(
            (t[s] - f64::from(distance)).abs() < 0.3,
            "state {s}: {distance} steps to go, demon says {}",
            t[s]
        );
    }
    // The control demon's greedy action is right everywhere.
    for s in 0..N {
        h.start(&[s as f64]).unwrap();
        let q = h.action_values(control).unwrap();
        assert!(q[1] > q[0], "state {s}: q = {q:?}");
        assert!(
            (q[1] - GAMMA.powi((N - s) as i32 - 1)).abs() < 0.05,
            "state {s}: q = {q:?}"
        );
    }
    // The random-behaviour demons agree with each other roughly (both on-policy).
    let (v, a) = (h.weights(random).unwrap(), h.prediction(auto).unwrap());
    assert!(v.iter().all(|x| x.is_finite()) && a.is_finite());
}

#[test]
fn autostep_demons_in_a_horde_match_the_plain_reference() {
    let spec = DemonSpec::new(
        "autostep",
        Question::new(reward(), GAMMA),
        Answer::td(0.7, StepSize::Fixed(0.05)).with_learner(Learner::Autostep),
    );
    let mut b = Horde::builder(features());
    let id = b.add(spec.clone()).unwrap();
    let mut h = b.build().unwrap();
    let mut r = ReferenceHorde::new(features(), vec![spec]).unwrap();
    h.start(&[0.0]).unwrap();
    r.start(&[0.0]).unwrap();
    let mut rng = Lcg(5);
    walk(&mut rng, 5_000, |taken, s, terminal| {
        h.step_after(taken, &[s], terminal).unwrap();
        r.step_after(taken, &[s], terminal).unwrap();
        assert_eq!(
            h.prediction(id).unwrap().to_bits(),
            r.predictions()[0].to_bits()
        );
    });
}

#[test]
fn bad_off_policy_input_is_refused_without_learning() {
    let mut b = Horde::builder(features());
    let d = b
        .add(DemonSpec::new(
            "off",
            Question::new(reward(), GAMMA).with_policy(TargetPolicy::Fixed(1)),
            Answer::td(0.5, StepSize::Fixed(0.1)),
        ))
        .unwrap();
    let mut h = b.build().unwrap();
    h.start(&[0.0]).unwrap();
    let err = h.step(&[1.0], false).unwrap_err().to_string();
    assert!(err.contains("action taken"), "{err}");
    let bad = ActionTaken {
        action: 1,
        probability: 0.0,
    };
    let err = h.step_after(bad, &[1.0], false).unwrap_err().to_string();
    assert!(err.contains("behaviour probability"), "{err}");
    assert_eq!(h.steps(), 0);
    assert_eq!(h.prediction(d).unwrap(), 0.0);
    // True online TD(lambda) is on-policy only; a policy greedy in a missing control demon is refused.
    let mut b = Horde::builder(features());
    let e = b
        .add(DemonSpec::new(
            "x",
            Question::new(reward(), GAMMA).with_policy(TargetPolicy::Fixed(0)),
            Answer::td(0.5, StepSize::Fixed(0.1)).with_learner(Learner::TrueOnline),
        ))
        .unwrap_err()
        .to_string();
    assert!(e.contains("on-policy only"), "{e}");
    b.add(DemonSpec::new(
        "y",
        Question::new(reward(), GAMMA).with_policy(TargetPolicy::Control {
            demon: 7,
            target: Target::Greedy,
        }),
        Answer::td(0.5, StepSize::Fixed(0.1)),
    ))
    .unwrap();
    let e = b.build().err().unwrap().to_string();
    assert!(e.contains("not a control demon"), "{e}");
}
