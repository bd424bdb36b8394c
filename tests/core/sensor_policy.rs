//! NaN and infinite sensor readings: refused by default, or skipped on
//! request, and never learned from either way.

use horde::horde::SensorPolicy;
use horde::question::ActionTaken;
use horde::{Error, Horde};

use crate::common::Lcg;
use crate::common::kinds::bits;

/// Every kind of demon (`crate::common::kinds`), with `policy`.
fn horde(policy: SensorPolicy) -> Horde {
    crate::common::kinds::every_kind_with(crate::common::kinds::average("average"), policy)
}

/// A stream with NaN and infinite readings: alone, in runs, and right
/// after an episode's end.
fn stream() -> Vec<(Vec<f64>, ActionTaken, bool)> {
    let mut rng = Lcg(21);
    let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    (0..600)
        .map(|t| {
            let mut o = vec![rng.next(), rng.next(), rng.next()];
            if [40, 41, 42, 150, 299, 300, 301, 450].contains(&t) || t % 131 == 0 {
                o[t % 3] = bad[t % 3];
            }
            let taken = ActionTaken {
                action: rng.below(2),
                probability: 0.5,
            };
            (o, taken, t % 149 == 148)
        })
        .collect()
}

fn finite(o: &[f64]) -> bool {
    o.iter().all(|v| v.is_finite())
}

#[test]
fn with_the_skip_policy_nan_observations_leave_weights_finite_and_equal_to_those_of_a_horde_restarted_at_the_same_points()
 {
    let s = stream();
    let bad = s[1..].iter().filter(|(o, _, _)| !finite(o)).count();
    assert!(bad >= 10, "the stream has non-finite readings");
    let mut skipping = horde(SensorPolicy::Skip);
    let mut restarted = horde(SensorPolicy::Reject);
    let (mut broken, mut compared) = (false, 0);
    skipping.start(&s[1].0).unwrap();
    restarted.start(&s[1].0).unwrap();
    for (o, taken, terminal) in &s[2..] {
        skipping.step_after(*taken, o, *terminal).unwrap();
        if !finite(o) {
            broken = true;
        } else if broken {
            restarted.start(o).unwrap();
            broken = false;
        } else {
            restarted.step_after(*taken, o, *terminal).unwrap();
        }
        if !broken {
            assert!(
                bits(&skipping) == bits(&restarted),
                "diverged at step {}",
                skipping.steps()
            );
            compared += 1;
        }
    }
    assert!(compared > 500);
    assert_eq!(
        skipping.steps(),
        restarted.steps(),
        "a skip is not a learning step"
    );
    assert_eq!(skipping.skipped_observations(), bad as u64);
    assert_eq!(restarted.skipped_observations(), 0);
    assert!(skipping.nonfinite().is_empty());
    assert!(skipping.predictions().iter().all(|p| p.is_finite()));
    for i in 0..skipping.len() {
        if let Some(w) = skipping.weights(skipping.id(i).unwrap()) {
            assert!(w.iter().all(|w| w.is_finite()), "demon {i}");
        }
    }
    // The check can fail: learning straight through the skipped points (with
    // the bad readings replaced) ends elsewhere.
    let mut through = horde(SensorPolicy::Reject);
    through.start(&s[1].0).unwrap();
    for (o, taken, terminal) in &s[2..] {
        let o: Vec<f64> = o
            .iter()
            .map(|v| if v.is_finite() { *v } else { 0.5 })
            .collect();
        through.step_after(*taken, &o, *terminal).unwrap();
    }
    assert!(bits(&through) != bits(&skipping));
}

#[test]
fn with_the_reject_policy_a_nan_observation_is_an_error_naming_the_sensor_and_changes_nothing() {
    let s = stream();
    let mut h = horde(SensorPolicy::default());
    assert_eq!(h.sensor_policy(), SensorPolicy::Reject);
    let e = h.start(&[0.5, f64::NAN, 0.5]).unwrap_err();
    assert!(matches!(e, Error::NonFiniteSensor { sensor: 1, .. }), "{e}");
    h.start(&s[1].0).unwrap();
    let mut twin = horde(SensorPolicy::Reject);
    twin.start(&s[1].0).unwrap();
    let mut refused = 0;
    for (o, taken, terminal) in &s[2..] {
        if finite(o) {
            h.step_after(*taken, o, *terminal).unwrap();
            twin.step_after(*taken, o, *terminal).unwrap();
            continue;
        }
        let before = bits(&h);
        let e = h.step_after(*taken, o, *terminal).unwrap_err();
        let sensor = o.iter().position(|v| !v.is_finite()).unwrap();
        match &e {
            Error::NonFiniteSensor { sensor: k, .. } => assert_eq!(*k, sensor),
            other => panic!("{other}"),
        }
        assert!(e.to_string().contains(&format!("sensor {sensor}")), "{e}");
        assert!(bits(&h) == before, "a refused step changed the horde");
        refused += 1;
    }
    assert!(refused >= 10);
    // Refused steps left no trace: the horde is the twin that never saw them.
    assert!(bits(&h) == bits(&twin));
    assert_eq!(h.steps(), twin.steps());
    assert_eq!(h.skipped_observations(), 0);
}

#[test]
fn the_skip_policy_still_refuses_wrong_lengths_and_steps_before_start_and_restarts_after_a_skipped_start()
 {
    let mut h = horde(SensorPolicy::Skip);
    let taken = ActionTaken {
        action: 0,
        probability: 0.5,
    };
    assert!(matches!(
        h.step_after(taken, &[f64::NAN, 0.5, 0.5], false),
        Err(Error::Order(_))
    ));
    assert!(matches!(
        h.start(&[0.5, 0.5]),
        Err(Error::ObservationLength {
            got: 2,
            expected: 3
        })
    ));
    assert!(matches!(
        h.step_after(taken, &[f64::NAN], false),
        Err(Error::Order(_))
    ));
    // A skipped start: the next finite observation begins the stream.
    h.start(&[f64::NAN, 0.5, 0.5]).unwrap();
    assert_eq!(h.skipped_observations(), 1);
    h.step_after(taken, &[0.2, 0.3, 0.4], false).unwrap();
    assert_eq!(
        h.steps(),
        0,
        "the first finite observation starts, it does not learn"
    );
    h.step_after(taken, &[0.25, 0.3, 0.4], false).unwrap();
    assert_eq!(h.steps(), 1);
    assert!(matches!(
        h.step_after(taken, &[0.5, f64::NAN], false),
        Err(Error::ObservationLength { .. })
    ));
}

#[test]
fn a_checkpoint_keeps_the_skip_count_and_a_pending_restart() {
    let path =
        std::env::temp_dir().join(format!("horde-sensor-policy-{}.ckpt", std::process::id()));
    let taken = ActionTaken {
        action: 1,
        probability: 0.5,
    };
    let mut h = horde(SensorPolicy::Skip);
    h.start(&[0.1, 0.2, 0.3]).unwrap();
    h.step_after(taken, &[0.2, 0.2, 0.3], false).unwrap();
    h.step_after(taken, &[0.3, f64::INFINITY, 0.3], false)
        .unwrap();
    h.save_checkpoint(&path).unwrap();
    let mut resumed = horde(SensorPolicy::Skip);
    resumed.load_checkpoint(&path).unwrap();
    assert_eq!(resumed.skipped_observations(), 1);
    for x in [&mut h, &mut resumed] {
        x.step_after(taken, &[0.4, 0.4, 0.4], false).unwrap();
        x.step_after(taken, &[0.5, 0.4, 0.4], false).unwrap();
    }
    assert_eq!(resumed.steps(), 2, "the restart after the skip was kept");
    assert!(bits(&h) == bits(&resumed));
}

#[test]
fn observations_count_what_the_horde_took_in_and_a_checkpoint_keeps_the_count() {
    let s = stream();
    let mut h = horde(SensorPolicy::Skip);
    assert_eq!(h.observations(), 0);
    h.start(&s[0].0).unwrap();
    let mut taken = 1;
    for (o, action, terminal) in &s[1..300] {
        h.step_after(*action, o, *terminal).unwrap();
        taken += 1;
        assert_eq!(h.observations(), taken);
    }
    assert!(h.skipped_observations() > 0 && h.steps() < taken - 1);
    // A refused step (the wrong number of readings) is not taken in.
    assert!(h.step_after(s[0].1, &[0.5], false).is_err());
    assert_eq!(h.observations(), taken);
    let path = std::env::temp_dir().join(format!("horde-observations-{}.ckpt", std::process::id()));
    h.save_checkpoint(&path).unwrap();
    let mut loaded = horde(SensorPolicy::Skip);
    loaded.load_checkpoint(&path).unwrap();
    assert_eq!(loaded.observations(), taken);
    let _ = std::fs::remove_file(&path);
}
