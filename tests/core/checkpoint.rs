//! Checkpoints: resuming continues bit-identically, and a damaged, foreign or
//! unreadable file is refused by name while the running horde stays as it was.

use std::path::PathBuf;

use horde::workload::{self, Sensors};
use horde::{DemonSpec, Horde};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("horde-checkpoint-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn nexting(demons: usize) -> Horde {
    let mut b = Horde::builder(workload::tile_coder()).threads(1);
    for s in workload::demons(demons, 2) {
        b.add(s).unwrap();
    }
    b.build().unwrap()
}

fn bits(h: &Horde) -> Vec<u64> {
    let mut v: Vec<u64> = h.predictions().iter().map(|p| p.to_bits()).collect();
    for i in (0..h.len()).step_by(17) {
        v.extend(
            h.weights(h.id(i).unwrap())
                .unwrap()
                .iter()
                .map(|w| w.to_bits()),
        );
    }
    v
}

/// 900 nexting demons: six blocks of 150, their columns padded to 160 lanes.
/// The horde that resumes has learned on another stream first: loading
/// replaces all it held.
#[test]
fn resuming_from_a_checkpoint_continues_bit_identically() {
    let path = dir("resume").join("horde.ckpt");
    let mut sensors = Sensors::new(3);
    let obs: Vec<Vec<f64>> = (0..400).map(|_| sensors.step().to_vec()).collect();
    let mut straight = nexting(900);
    straight.start(&obs[0]).unwrap();
    for (t, o) in obs.iter().enumerate().skip(1) {
        straight.step(o, t % 150 == 149).unwrap();
        if t == 200 {
            straight.save_checkpoint(&path).unwrap();
        }
    }
    let mut resumed = nexting(900);
    let mut other = Sensors::new(4);
    resumed.start(other.step()).unwrap();
    for _ in 0..60 {
        resumed.step(other.step(), false).unwrap();
    }
    resumed.load_checkpoint(&path).unwrap();
    assert_eq!(resumed.steps(), 200);
    for (t, o) in obs.iter().enumerate().skip(201) {
        resumed.step(o, t % 150 == 149).unwrap();
    }
    assert!(
        bits(&straight) == bits(&resumed),
        "the resumed run diverged"
    );
}

/// As above, in the f16 store (blocks of 150 demons, padded to 160 lanes).
#[test]
fn an_f16_horde_resumes_bit_identically_and_its_rounding_does_not_restart() {
    use horde::horde::WeightStore;
    let half = || {
        let mut b = Horde::builder(workload::tile_coder())
            .threads(2)
            .weight_store(WeightStore::F16);
        for s in workload::demons(900, 2) {
            b.add(s).unwrap();
        }
        b.build().unwrap()
    };
    let path = dir("resume-f16").join("horde.ckpt");
    let mut sensors = Sensors::new(4);
    let obs: Vec<Vec<f64>> = (0..400).map(|_| sensors.step().to_vec()).collect();
    let mut straight = half();
    straight.start(&obs[0]).unwrap();
    for (t, o) in obs.iter().enumerate().skip(1) {
        straight.step(o, t % 150 == 149).unwrap();
        if t == 200 {
            straight.save_checkpoint(&path).unwrap();
        }
    }
    let mut resumed = half();
    resumed.load_checkpoint(&path).unwrap();
    for (t, o) in obs.iter().enumerate().skip(201) {
        resumed.step(o, t % 150 == 149).unwrap();
    }
    assert!(
        bits(&straight) == bits(&resumed),
        "the resumed f16 run diverged"
    );
    // The f16 run is not the f32 run: the store rounds.
    let mut exact = nexting(900);
    exact.start(&obs[0]).unwrap();
    for (t, o) in obs.iter().enumerate().skip(1) {
        exact.step(o, t % 150 == 149).unwrap();
    }
    assert!(bits(&exact) != bits(&straight));
}

#[test]
fn damaged_or_foreign_checkpoints_are_refused_and_leave_the_horde_untouched() {
    let d = dir("damaged");
    let good = d.join("good.ckpt");
    let mut h = nexting(120);
    let mut sensors = Sensors::new(4);
    h.start(sensors.values()).unwrap();
    for _ in 0..50 {
        h.step(sensors.step(), false).unwrap();
    }
    h.save_checkpoint(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    for _ in 0..20 {
        h.step(sensors.step(), false).unwrap();
    }
    let before = bits(&h);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated", bytes[..bytes.len() - 1].to_vec(), "truncated"),
        (
            "flipped",
            {
                let mut b = bytes.clone();
                let k = b.len() / 2;
                b[k] ^= 0x10;
                b
            },
            "checksum",
        ),
        (
            "version",
            {
                let mut b = bytes.clone();
                b[8] = 99;
                b
            },
            "version 99",
        ),
        (
            "magic",
            b"not a checkpoint at all, just text".to_vec(),
            "magic",
        ),
        ("empty", Vec::new(), "too short"),
    ];
    for (name, content, expect) in cases {
        let p = d.join(format!("{name}.ckpt"));
        std::fs::write(&p, content).unwrap();
        let e = h.load_checkpoint(&p).unwrap_err().to_string();
        assert!(
            e.contains(&p.display().to_string()) && e.contains(expect),
            "{name}: {e}"
        );
        assert!(
            bits(&h) == before,
            "{name}: a refused load changed the horde"
        );
    }
    // A checkpoint of another horde is refused too.
    let mut other = nexting(60);
    let e = other.load_checkpoint(&good).unwrap_err().to_string();
    assert!(e.contains("another horde"), "{e}");
    // The good checkpoint still loads, and puts the horde back where it was saved.
    h.load_checkpoint(&good).unwrap();
    assert_eq!(h.steps(), 50);
}

#[test]
fn a_failed_write_keeps_the_previous_checkpoint() {
    let d = dir("atomic");
    let path = d.join("h.ckpt");
    let mut h = nexting(60);
    let mut sensors = Sensors::new(5);
    h.start(sensors.values()).unwrap();
    h.step(sensors.step(), false).unwrap();
    h.save_checkpoint(&path).unwrap();
    let first = std::fs::read(&path).unwrap();
    // Saving again replaces it whole and leaves no temporary file behind.
    h.step(sensors.step(), false).unwrap();
    h.save_checkpoint(&path).unwrap();
    assert_ne!(std::fs::read(&path).unwrap(), first);
    assert!(!d.join("h.ckpt.tmp").exists());
    // A write that cannot happen (the directory is gone) fails by name and touches nothing.
    let missing = d.join("no such directory").join("h.ckpt");
    let e = h.save_checkpoint(&missing).unwrap_err().to_string();
    assert!(e.contains("no such directory"), "{e}");
    let mut fresh = nexting(60);
    fresh.load_checkpoint(&path).unwrap();
    assert_eq!(fresh.steps(), 2);
}

#[test]
fn a_horde_with_every_kind_of_demon_resumes_bit_identically() {
    use crate::common::kinds::*;
    let d = dir("every-kind");
    let (mid, end) = (d.join("mid.ckpt"), d.join("end.ckpt"));
    let s = stream(11, 400);
    let mut straight = every_kind(average("user"));
    straight.start(&s[0].0).unwrap();
    let mut seen = Vec::new();
    for (t, (o, taken, terminal)) in s.iter().enumerate().skip(1) {
        straight.step_after(*taken, o, *terminal).unwrap();
        if t == 200 {
            straight.save_checkpoint(&mid).unwrap();
        }
        if t > 200 {
            seen.push(bits(&straight));
        }
    }
    let mut resumed = every_kind(average("user"));
    resumed.load_checkpoint(&mid).unwrap();
    assert_eq!(resumed.steps(), 200);
    for (k, (o, taken, terminal)) in s.iter().skip(201).enumerate() {
        resumed.step_after(*taken, o, *terminal).unwrap();
        assert!(
            bits(&resumed) == seen[k],
            "diverged {} steps after the resume",
            k + 1
        );
    }
    // The whole state, every demon's traces and step sizes included, is the same:
    // both write the same checkpoint, byte for byte.
    straight.save_checkpoint(&end).unwrap();
    let straight_end = std::fs::read(&end).unwrap();
    resumed.save_checkpoint(&end).unwrap();
    assert!(
        std::fs::read(&end).unwrap() == straight_end,
        "the final states differ"
    );
    // And the check can fail: a horde that did not load starts elsewhere.
    let mut fresh = every_kind(average("user"));
    fresh.start(&s[200].0).unwrap();
    fresh.step_after(s[201].1, &s[201].0, s[201].2).unwrap();
    assert!(bits(&fresh) != seen[0]);
}

#[test]
fn a_demon_that_cannot_save_makes_the_save_fail_by_name_and_writes_nothing() {
    use crate::common::kinds::*;
    let d = dir("forgetful");
    let path = d.join("h.ckpt");
    std::fs::write(&path, b"the previous checkpoint").unwrap();
    let h = every_kind(Box::new(Forgetful(Average {
        name: "my forgetful demon".into(),
        value: 0.0,
        seen: 0,
    })));
    let e = h.save_checkpoint(&path).unwrap_err().to_string();
    assert!(
        e.contains("my forgetful demon")
            && e.contains("save_state")
            && e.contains("nothing was written"),
        "{e}"
    );
    assert_eq!(std::fs::read(&path).unwrap(), b"the previous checkpoint");
    assert!(!d.join("h.ckpt.tmp").exists());
}

#[test]
fn checkpoints_of_another_shape_or_other_demon_kinds_are_refused_and_leave_the_horde_untouched() {
    use crate::common::kinds::*;
    use horde::horde::{Demon, Experience, PlainDemon};
    use horde::learn::{Answer, Learner, StepSize};
    use horde::question::{Cumulant, Question};

    let d = dir("kinds");
    let s = stream(5, 120);
    let run = |h: &mut Horde, steps: std::ops::Range<usize>| {
        for (o, taken, terminal) in &s[steps] {
            h.step_after(*taken, o, *terminal).unwrap();
        }
    };
    let saved = d.join("saved.ckpt");
    let mut source = every_kind(average("user"));
    source.start(&s[0].0).unwrap();
    run(&mut source, 1..60);
    source.save_checkpoint(&saved).unwrap();

    /// A demon named like `Average` whose saved state is something else.
    struct Impostor(PlainDemon);
    impl Demon for Impostor {
        fn name(&self) -> &str {
            "user"
        }
        fn start(&mut self, x: &[u32], o: &[f64]) {
            self.0.start(x, o)
        }
        fn update(&mut self, t: &Experience<'_>) {
            self.0.update(t)
        }
        fn prediction(&self) -> f64 {
            self.0.prediction()
        }
        fn save_state(&self) -> Option<Vec<u8>> {
            self.0.save_state()
        }
        fn load_state(&mut self, state: &[u8]) -> horde::Result<()> {
            self.0.load_state(state)
        }
    }
    let n = horde::features::FeatureMap::len(&coder());
    let impostor = || {
        Box::new(Impostor(
            PlainDemon::new(
                DemonSpec::new(
                    "user",
                    Question::new(Cumulant::Sensor(0), 0.9),
                    Answer::td(0.9, StepSize::Fixed(0.01)).with_learner(Learner::TrueOnline),
                ),
                n,
            )
            .unwrap(),
        ))
    };
    // Its demons all match but the last, whose state is refused after the
    // plain demon before it took its own: that one must be put back.
    let mut target = every_kind(impostor());
    target.start(&s[0].0).unwrap();
    run(&mut target, 1..30);
    let before = bits(&target);
    let own = d.join("own.ckpt");
    target.save_checkpoint(&own).unwrap();
    let own_bytes = std::fs::read(&own).unwrap();
    let e = target.load_checkpoint(&saved).unwrap_err().to_string();
    assert!(
        e.contains(&saved.display().to_string()) && e.contains("'user'"),
        "{e}"
    );
    assert!(bits(&target) == before, "a refused load changed the horde");
    target.save_checkpoint(&own).unwrap();
    assert!(
        std::fs::read(&own).unwrap() == own_bytes,
        "a refused load changed some state"
    );

    // Another learner for a batched demon, another number of actions, or a
    // horde without the user demon: refused by the shape check.
    let mut fewer = Horde::builder(coder()).threads(1);
    fewer
        .add(DemonSpec::new(
            "td",
            Question::new(Cumulant::Sensor(0), 0.9),
            Answer::td(0.8, StepSize::PerActive(0.1)),
        ))
        .unwrap();
    let mut fewer = fewer.build().unwrap();
    let e = fewer.load_checkpoint(&saved).unwrap_err().to_string();
    assert!(e.contains("another horde"), "{e}");

    let mut swapped = every_kind(Box::new(Average {
        name: "someone else".into(),
        value: 0.0,
        seen: 0,
    }));
    let e = swapped.load_checkpoint(&saved).unwrap_err().to_string();
    assert!(
        e.contains("other user-written or control demons") && e.contains("someone else"),
        "{e}"
    );
    assert_eq!(swapped.steps(), 0);
}

#[test]
fn a_plain_demon_of_every_learner_takes_back_its_own_state_and_refuses_any_other() {
    use horde::horde::{Demon, Experience, PlainDemon};
    use horde::learn::{Answer, Learner, StepSize, Trace};
    use horde::question::{Cumulant, Question};

    let learners = [
        Learner::Td(Trace::Accumulating),
        Learner::Td(Trace::Replacing),
        Learner::TrueOnline,
        Learner::Gtd,
        Learner::Autostep,
    ];
    let demon = |learner: Learner, features: usize| {
        let answer =
            Answer::gtd(0.8, StepSize::Fixed(0.05), StepSize::Fixed(0.01)).with_learner(learner);
        let spec = DemonSpec::new("d", Question::new(Cumulant::Sensor(0), 0.9), answer);
        PlainDemon::new(spec, features).unwrap()
    };
    let (xs, obs): (Vec<Vec<u32>>, Vec<Vec<f64>>) = (0..40)
        .map(|t| (vec![t % 7, 7 + t % 3], vec![(t as f64 * 0.3).sin()]))
        .unzip();
    let run = |d: &mut PlainDemon, from: usize, to: usize| {
        for t in from..to {
            d.update(&Experience {
                x_t: &xs[t - 1],
                x_tp1: &xs[t],
                observation_t: &obs[t - 1],
                observation: &obs[t],
                terminal: false,
                taken: None,
            });
        }
    };
    let trained: Vec<PlainDemon> = learners
        .iter()
        .map(|&l| {
            let mut d = demon(l, 10);
            d.start(&xs[0], &obs[0]);
            run(&mut d, 1, 20);
            d
        })
        .collect();
    for (i, source) in trained.iter().enumerate() {
        let state = source.save_state().expect("a plain demon saves");
        // Its own learner and shape: the same demon, learning on identically.
        let mut back = demon(learners[i], 10);
        back.load_state(&state).unwrap();
        let mut original = source.clone();
        run(&mut original, 20, 40);
        run(&mut back, 20, 40);
        assert_eq!(original.weights(), back.weights(), "{:?}", learners[i]);
        assert_eq!(original.prediction().to_bits(), back.prediction().to_bits());
        // Another learner, another feature count, damaged bytes: refused, unchanged.
        for (j, other) in learners.iter().enumerate().filter(|&(j, _)| j != i) {
            let mut d = trained[j].clone();
            let e = d.load_state(&state).unwrap_err().to_string();
            assert!(e.contains("'d'"), "{e}");
            assert_eq!(
                d.weights(),
                trained[j].weights(),
                "{other:?} changed by a refused load"
            );
        }
        let mut wider = demon(learners[i], 11);
        let e = wider.load_state(&state).unwrap_err().to_string();
        assert!(e.contains("another feature count"), "{e}");
        assert!(wider.weights().iter().all(|&w| w == 0.0));
        let mut d = trained[i].clone();
        assert!(d.load_state(&state[..state.len() / 2]).is_err());
        assert_eq!(d.weights(), trained[i].weights());
    }
}

#[test]
fn a_checkpoint_of_other_blocks_is_refused_by_name_and_one_of_the_same_blocks_loads() {
    let path = dir("blocks").join("horde.ckpt");
    let build = |most: usize| {
        let mut b = Horde::builder(workload::tile_coder())
            .threads(1)
            .block_demons(most);
        for s in workload::demons(240, 2) {
            b.add(s).unwrap();
        }
        b.build().unwrap()
    };
    let mut sensors = Sensors::new(4);
    let mut saved = build(16);
    saved.start(sensors.values()).unwrap();
    for _ in 0..30 {
        saved.step(sensors.step(), false).unwrap();
    }
    saved.save_checkpoint(&path).unwrap();
    // 40 demons a group: at most 16 a block is three blocks, at most 32 two.
    let mut other = build(32);
    let before = bits(&other);
    let err = other.load_checkpoint(&path).unwrap_err().to_string();
    assert!(
        err.contains("3 blocks") && err.contains("block_demons"),
        "{err}"
    );
    assert!(bits(&other) == before, "a refused load changed the horde");
    // At most 14 is also three blocks of 14, 13 and 13: the same layout.
    let mut same = build(14);
    same.load_checkpoint(&path).unwrap();
    assert!(bits(&same) == bits(&saved));
}
