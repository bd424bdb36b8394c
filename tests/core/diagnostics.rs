//! Per-demon diagnostics: RUPEE and UDE rise when the world changes under a
//! converged demon and fall as it relearns; a demon whose TD error turns
//! non-finite is flagged at that step and leaves every other demon's numbers alone.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use horde::features::OneHot;
use horde::horde::RupeeParams;
use horde::learn::{Answer, StepSize};
use horde::question::{Cumulant, Question};
use horde::{DemonId, DemonSpec, Horde};

use crate::common::Lcg;

const STATES: usize = 5;

fn features() -> OneHot {
    OneHot {
        sensor: 0,
        states: STATES,
        sensors: 2,
    }
}

/// A random walk on a ring of 5 states; sensor 1 carries the reward of entering
/// a state, which `flip` negates.
fn run(h: &mut Horde, rng: &mut Lcg, steps: usize, flip: bool, mut each: impl FnMut(&Horde)) {
    let mut s = 0usize;
    for _ in 0..steps {
        s = if rng.next() < 0.5 {
            (s + 1) % STATES
        } else {
            (s + STATES - 1) % STATES
        };
        let r = if s == 0 { 1.0 } else { 0.0 };
        h.step(&[s as f64, if flip { -r } else { r }], false)
            .unwrap();
        each(h);
    }
}

#[test]
fn rupee_and_ude_rise_when_the_world_changes_and_fall_as_the_demon_relearns() {
    let b = Horde::builder(features());
    let mut b = b;
    let id = b
        .add(DemonSpec::new(
            "reward at gamma 0.8",
            Question::new(Cumulant::Sensor(1), 0.8),
            Answer::td(0.5, StepSize::Fixed(0.02)),
        ))
        .unwrap();
    let mut h = b.monitor_rupee(id, RupeeParams::default()).build().unwrap();
    h.start(&[0.0, 0.0]).unwrap();
    let mut rng = Lcg(1);
    let mut early = 0.0;
    let mut n = 0;
    run(&mut h, &mut rng, 200, false, |h| {
        n += 1;
        if n == 200 {
            early = h.rupee(id).unwrap();
        }
    });
    run(&mut h, &mut rng, 30_000, false, |_| {});
    let converged = h.rupee(id).unwrap();
    let ude_converged = h.diagnostics(id).unwrap().ude;
    let (mut peak, mut ude_peak) = (0.0f64, 0.0f64);
    run(&mut h, &mut rng, 300, true, |h| {
        peak = peak.max(h.rupee(id).unwrap());
        ude_peak = ude_peak.max(h.diagnostics(id).unwrap().ude);
    });
    run(&mut h, &mut rng, 30_000, true, |_| {});
    let relearned = h.rupee(id).unwrap();
    eprintln!(
        "RUPEE: early {early:.4}, converged {converged:.4}, after the change {peak:.4}, relearned {relearned:.4}"
    );
    eprintln!("UDE: converged {ude_converged:.3}, after the change {ude_peak:.3}");
    assert!(converged < early / 3.0, "RUPEE falls as the demon learns");
    assert!(peak > 3.0 * converged, "RUPEE rises when the reward flips");
    assert!(
        relearned < peak / 3.0,
        "and falls again as the demon relearns"
    );
    assert!(
        ude_peak > 3.0 * ude_converged.max(0.1),
        "UDE flags the surprise"
    );
}

#[test]
fn a_non_finite_demon_is_flagged_and_leaves_the_others_untouched() {
    let poison = Arc::new(AtomicBool::new(false));
    let build = |with_bad: bool| {
        let mut b = Horde::builder(features());
        let mut ids = Vec::new();
        for (k, gamma) in [0.0, 0.5, 0.9].into_iter().enumerate() {
            ids.push(
                b.add(DemonSpec::new(
                    format!("good {k}"),
                    Question::new(Cumulant::Sensor(1), gamma),
                    Answer::td(0.5, StepSize::Fixed(0.05)),
                ))
                .unwrap(),
            );
        }
        let bad = with_bad.then(|| {
            let p = poison.clone();
            b.add(DemonSpec::new(
                "bad",
                Question::new(
                    Cumulant::custom(move |o| {
                        if p.load(Ordering::Relaxed) {
                            f64::NAN
                        } else {
                            o[1]
                        }
                    }),
                    0.9,
                ),
                Answer::td(0.5, StepSize::Fixed(0.05)),
            ))
            .unwrap()
        });
        (b.block_demons(2).build().unwrap(), ids, bad)
    };
    let (mut with, ids, bad) = build(true);
    let (mut without, _, _) = build(false);
    let bad: DemonId = bad.unwrap();
    with.start(&[0.0, 0.0]).unwrap();
    without.start(&[0.0, 0.0]).unwrap();
    let (mut r1, mut r2) = (Lcg(9), Lcg(9));
    run(&mut with, &mut r1, 500, false, |_| {});
    run(&mut without, &mut r2, 500, false, |_| {});
    poison.store(true, Ordering::Relaxed);
    let mut at_freeze = None;
    run(&mut with, &mut r1, 10, false, |h| {
        at_freeze.get_or_insert_with(|| h.weights(bad).unwrap());
    });
    let at_freeze = at_freeze.unwrap();
    poison.store(false, Ordering::Relaxed);
    run(&mut with, &mut r1, 500, false, |_| {});
    run(&mut without, &mut r2, 10, false, |_| {});
    run(&mut without, &mut r2, 500, false, |_| {});
    assert_eq!(with.nonfinite(), vec![(bad, 500)]);
    assert_eq!(with.diagnostics(bad).unwrap().nonfinite_since, Some(500));
    // Contained: frozen at its last finite weights, not poisoned.
    let w = with.weights(bad).unwrap();
    assert!(w.iter().all(|x| x.is_finite()) && w.iter().any(|&x| x != 0.0));
    assert!(
        w.iter()
            .zip(&at_freeze)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "the frozen demon's weights stay exactly as they were"
    );
    assert!(with.prediction(bad).unwrap().is_finite());
    with.reset(bad).unwrap();
    assert!(with.nonfinite().is_empty());
    assert!(with.weights(bad).unwrap().iter().all(|&x| x == 0.0));
    for &id in &ids {
        assert_eq!(
            with.prediction(id).unwrap().to_bits(),
            without.prediction(id).unwrap().to_bits()
        );
        assert!(with.diagnostics(id).unwrap().nonfinite_since.is_none());
    }
}
