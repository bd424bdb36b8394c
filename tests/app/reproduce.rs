//! A tiny reproduction run whole, in two shards merged, and stopped part way
//! then resumed: the same units, onsets and episode counts every way.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use horde::experiment::{
    Calibration, Experiment, Load, Manifest, Outcome, Progress, Protocol, Quiet, ReproduceOptions,
    RunDir, Shard, Unit, UnitId, merge, reproduce, units,
};
use horde::schedule::Schedule;

/// Two loads (none, and 300 demons), two schedules, a few short episodes.
fn tiny() -> Protocol {
    let mut p = Protocol::quick();
    p.name = "tiny".into();
    p.targets_ms = vec![0.0, 0.05];
    p.schedules = vec![Schedule::Standard, Schedule::Reactive];
    p.trials = 2;
    p.episodes = 3;
    p.scored_last = 2;
    p.participants = 1;
    p.test_episodes = 2;
    p.impact.training_episodes = 1;
    p.impact_load = 1;
    p.hallway_loads = vec![1];
    p.hallway_episodes = 2;
    p.hallway.time_limit = 0.3;
    p
}

/// A run directory with the tiny protocol's manifest (fixed loads, no calibration).
fn calibrated(dir: &Path) -> Manifest {
    calibrated_to(dir, 300)
}

/// The same with `demons` at the 0.05 ms load.
fn calibrated_to(dir: &Path, demons: usize) -> Manifest {
    let protocol = tiny();
    let manifest = Manifest {
        calibration: Calibration {
            threads: 1,
            measured: vec![],
            intercept_ms: 0.0,
            per_demon_us: 0.0,
            loads: [(0.0, 0), (0.05, demons)]
                .into_iter()
                .map(|(target_ms, demons)| Load {
                    target_ms,
                    demons,
                    weight_bytes: 0,
                })
                .collect(),
        },
        protocol,
        seed: 5,
        calibration_seconds: 0.0,
        rechecks: vec![],
    };
    RunDir::new(dir).create(&manifest).unwrap();
    manifest
}

fn options(dir: &Path, shard: Shard) -> ReproduceOptions {
    let mut o = ReproduceOptions::new(dir, tiny());
    o.seed = 5;
    o.resume = true;
    o.shard = shard;
    // Fixed counts: the whole run and the shards must use the same.
    o.recheck = false;
    o.hold = false;
    o
}

/// Per unit: its episode count and its episodes' onsets (Experiment 1's come
/// from the seed alone; the others' depend on the agent's timing).
fn fingerprint(units: &BTreeMap<UnitId, Unit>) -> BTreeMap<UnitId, (usize, Vec<Option<f64>>)> {
    units
        .iter()
        .map(|(id, u)| {
            let onsets = if id.experiment == Experiment::Exp1 {
                u.episodes.iter().map(|e| e.onset_ms).collect()
            } else {
                vec![]
            };
            (id.clone(), (u.episodes.len(), onsets))
        })
        .collect()
}

#[test]
fn two_shards_merged_hold_the_units_onsets_and_episodes_of_one_run() {
    let root = tempfile_dir("shards");
    let whole = root.join("whole");
    let manifest = calibrated(&whole);
    let Outcome::Complete(one) = reproduce(&options(&whole, Shard::ALL), &mut Quiet).unwrap()
    else {
        panic!("the whole run completes");
    };
    let expected = units(&manifest.protocol);
    assert_eq!(one.units, expected.len());

    let shards: Vec<_> = (1..=2)
        .map(|k| {
            let dir = root.join(format!("shard{k}"));
            calibrated(&dir);
            let outcome =
                reproduce(&options(&dir, Shard { index: k, count: 2 }), &mut Quiet).unwrap();
            assert!(
                matches!(outcome, Outcome::Partial { .. }),
                "one shard is not the run"
            );
            dir
        })
        .collect();
    let a = RunDir::new(&shards[0]).units().unwrap();
    let b = RunDir::new(&shards[1]).units().unwrap();
    assert!(a.keys().all(|k| !b.contains_key(k)), "shards share no unit");
    let merged_dir = root.join("merged");
    let merged = merge(&shards, &merged_dir).unwrap();
    assert_eq!(merged.units, one.units);
    let whole_units = RunDir::new(&whole).units().unwrap();
    let merged_units = RunDir::new(&merged_dir).units().unwrap();
    assert_eq!(
        whole_units.keys().collect::<Vec<_>>(),
        expected
            .iter()
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect::<Vec<_>>()
    );
    assert_eq!(fingerprint(&whole_units), fingerprint(&merged_units));
    for file in [
        "summary.json",
        "report.md",
        "exp1_episodes.csv",
        "fig_hallway.svg",
    ] {
        assert!(merged_dir.join(file).is_file(), "{file}");
    }
    // Each load's measured step lies between the percentiles reported beside it.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged_dir.join("summary.json")).unwrap())
            .unwrap();
    for c in summary["calibration"].as_array().unwrap() {
        let at = |k: &str| c[k].as_f64().unwrap();
        if c["demons"].as_u64().unwrap() > 0 {
            assert!(
                0.0 < at("p10_ms") && at("p10_ms") <= at("measured_ms"),
                "{c}"
            );
            assert!(at("measured_ms") <= at("p90_ms"), "{c}");
        }
    }
    // A merge of one shard alone names what is missing.
    let e = merge(&shards[..1], &root.join("half"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
}

/// Stops the run after `after` units; counts the units it heard of.
struct StopAfter {
    after: usize,
    seen: Vec<UnitId>,
}

impl Progress for StopAfter {
    fn phase(&mut self, _: &str, _: u64) {}
    fn tick(&mut self) {}
    fn unit_done(&mut self, id: &UnitId) -> ControlFlow<()> {
        self.seen.push(id.clone());
        if self.seen.len() >= self.after {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

#[test]
fn a_run_stopped_part_way_and_resumed_ends_with_every_unit_exactly_once() {
    let root = tempfile_dir("resume");
    let manifest = calibrated(&root);
    let total = units(&manifest.protocol).len();
    let mut first = StopAfter {
        after: 3,
        seen: vec![],
    };
    let outcome = reproduce(&options(&root, Shard::ALL), &mut first).unwrap();
    assert!(matches!(outcome, Outcome::Partial { done: 3, total: t } if t == total));
    let before = RunDir::new(&root).units().unwrap();
    let mut rest = StopAfter {
        after: usize::MAX,
        seen: vec![],
    };
    let outcome = reproduce(&options(&root, Shard::ALL), &mut rest).unwrap();
    assert!(matches!(outcome, Outcome::Complete(_)));
    assert_eq!(
        rest.seen.len(),
        total - 3,
        "the resumed run ran only what was missing"
    );
    let mut all: Vec<UnitId> = first.seen.iter().chain(&rest.seen).cloned().collect();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), total, "every unit ran exactly once");
    let after = RunDir::new(&root).units().unwrap();
    assert_eq!(after.len(), total);
    for (id, unit) in &before {
        assert_eq!(&after[id], unit, "{id} was kept, not run again");
    }
    // Resuming with other settings is refused, naming the run.
    let mut other = options(&root, Shard::ALL);
    other.seed = 6;
    let e = reproduce(&other, &mut Quiet).unwrap_err().to_string();
    assert!(e.contains("tiny"), "{e}");
}

#[test]
fn a_whole_run_measures_each_load_again_and_picks_a_count_far_off_its_target_anew() {
    let root = tempfile_dir("recheck");
    // 20,000 demons step in a millisecond or more: far beyond 0.05 ms.
    calibrated_to(&root, 20_000);
    let mut opts = options(&root, Shard::ALL);
    opts.recheck = true;
    assert!(matches!(
        reproduce(&opts, &mut Quiet).unwrap(),
        Outcome::Complete(_)
    ));
    let m = RunDir::new(&root).manifest().unwrap();
    assert_eq!(
        m.rechecks.len(),
        1,
        "only the load with demons: {:?}",
        m.rechecks
    );
    let r = &m.rechecks[0];
    assert_eq!((r.target_ms, r.demons), (0.05, 20_000));
    assert!(r.measured_ms > 0.05 * 1.05, "{r:?}");
    assert!(r.picked < 20_000 / 5, "{r:?}");
    assert_eq!(m.calibration.loads[1].demons, r.picked);
    // Every unit of the load ran with the count picked anew.
    for (id, unit) in RunDir::new(&root).units().unwrap() {
        if id.load == 1 {
            assert_eq!(unit.demons, r.picked, "{id}");
        }
    }
    // A shard keeps the counts it shares with the other shards.
    let shard = root.join("shard");
    calibrated_to(&shard, 20_000);
    let mut opts = options(&shard, Shard { index: 1, count: 2 });
    opts.recheck = true;
    reproduce(&opts, &mut Quiet).unwrap();
    let m = RunDir::new(&shard).manifest().unwrap();
    assert!(m.rechecks.is_empty());
    assert_eq!(m.calibration.loads[1].demons, 20_000);
}

#[test]
fn a_run_holds_a_load_far_off_its_target_by_rebuilding_its_horde_between_rounds() {
    let root = tempfile_dir("hold");
    // 20,000 demons step 20 times or more slower than the 0.05 ms target.
    calibrated_to(&root, 20_000);
    let opts_at = |dir: &Path| {
        let mut o = options(dir, Shard::ALL);
        o.hold = true;
        o
    };
    let opts = opts_at(&root);
    let Outcome::Complete(summary) = reproduce(&opts, &mut Quiet).unwrap() else {
        panic!("the run completes");
    };
    let units = RunDir::new(&root).units().unwrap();
    // Experiment 1's rounds at the load, trial by trial: (unit's count, each round's counts).
    let mut rounds = Vec::new();
    for (id, unit) in &units {
        if id.experiment != Experiment::Exp1 || id.load != 1 {
            continue;
        }
        let mut per_round: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for r in &unit.episodes {
            per_round.entry(r.episode).or_default().push(r.demons);
        }
        for counts in per_round.values() {
            assert!(
                counts.iter().all(|&c| c == counts[0]),
                "{id}: every schedule of a round has the same horde: {counts:?}"
            );
        }
        assert_eq!(
            per_round[&0][0], unit.demons,
            "{id} starts with its unit's count"
        );
        rounds.extend(per_round.values().map(|c| c[0]));
    }
    assert_eq!(rounds.len(), 6, "two trials of three rounds: {rounds:?}");
    // A trial's first two rounds run as it began; then each round far too
    // slow halves the count (at most) but the last, and a trial begins where
    // the one before ended.
    assert_eq!(&rounds[..2], &[20_000, 20_000], "{rounds:?}");
    assert_eq!(rounds[2..5], [rounds[2]; 3], "{rounds:?}");
    for w in rounds.windows(2) {
        assert!(w[1] <= w[0] && 2 * w[1] + 1 >= w[0], "{rounds:?}");
    }
    assert!(rounds[5] <= 20_000 / 4, "{rounds:?}");
    let c = &summary.calibration[1];
    assert_eq!((c.demons_min, c.demons_max), (rounds[5], 20_000), "{c:?}");
    // A held run stopped part way resumes each load at the count it reached.
    let resumed = tempfile_dir("hold-resume");
    calibrated_to(&resumed, 20_000);
    let mut first = StopAfter {
        after: 3,
        seen: vec![],
    };
    reproduce(&opts_at(&resumed), &mut first).unwrap();
    let t0 = UnitId {
        experiment: Experiment::Exp1,
        load: 1,
        trial: 0,
    };
    let done = RunDir::new(&resumed).units().unwrap();
    let reached = done[&t0]
        .episodes
        .iter()
        .max_by_key(|r| r.episode)
        .unwrap()
        .demons;
    assert!(reached < 20_000, "{reached}");
    reproduce(&opts_at(&resumed), &mut Quiet).unwrap();
    let t1 = UnitId { trial: 1, ..t0 };
    assert_eq!(RunDir::new(&resumed).units().unwrap()[&t1].demons, reached);
    // Fixed counts keep the calibrated count in every episode.
    let fixed = tempfile_dir("fixed");
    calibrated_to(&fixed, 2_000);
    reproduce(&options(&fixed, Shard::ALL), &mut Quiet).unwrap();
    for (id, unit) in RunDir::new(&fixed).units().unwrap() {
        let expected = if id.load == 1 { 2_000 } else { 0 };
        assert!(unit.episodes.iter().all(|r| r.demons == expected), "{id}");
    }
}

fn tempfile_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("horde-reproduce-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One episode of the stop task on a manual clock: observe every `cycle_us`,
/// move until `stop_after` observations have shown the emergency, then stop.
fn scripted_episode(
    reading: horde::env::RewardReading,
    seed: u64,
    cycle_us: u64,
    stop_after: usize,
) -> horde::agent::EpisodeRecord {
    use horde::clock::ManualClock;
    use horde::env::{AsyncEnv, EmergencyStop, EmergencyStopParams, MOVE, STOP};
    let clock = ManualClock::new();
    let params = EmergencyStopParams {
        seed,
        reward_from: reading,
        ..Default::default()
    };
    let mut env = EmergencyStop::new(params, clock.clone()).unwrap();
    env.reset().unwrap();
    let mut seen = 0;
    loop {
        clock.advance(std::time::Duration::from_micros(cycle_us));
        let o = env.observe().unwrap();
        if o.terminated {
            break;
        }
        if o.sensors[0] == 1.0 {
            seen += 1;
        }
        env.act(if seen > stop_after { STOP } else { MOVE })
            .unwrap();
    }
    let log = env.log().clone();
    horde::agent::EpisodeRecord {
        schedule: Schedule::Standard,
        reward: log.reward,
        reaction: log.reaction(),
        failed_stop: log.failed_stop(),
        log,
        cycles: vec![],
        cycle_count: 0,
        horde_steps: 0,
        lag: Default::default(),
        demons: 1,
    }
}

#[test]
fn a_row_reads_its_reward_both_ways_as_the_task_charges_them_and_censors_failed_stops() {
    use horde::env::RewardReading::{Observation, Onset};
    use horde::experiment::{EpisodeRow, Place};
    let place = Place {
        experiment: Experiment::Exp1,
        target_ms: Some(5.0),
        trial: 0,
        condition: "standard",
        episode: 0,
        scored: true,
    };
    for seed in 0..20 {
        // The same actions at the same instants, the task charging either way;
        // a late enough stop (seed % 4 == 3) is a failed stop.
        let (cycle, after) = (
            7_000 + 1_000 * (seed % 5),
            [0, 1, 3, 200][seed as usize % 4],
        );
        let by_onset = scripted_episode(Onset, seed, cycle, after);
        let by_observation = scripted_episode(Observation, seed, cycle, after);
        for (record, reading) in [(&by_onset, Onset), (&by_observation, Observation)] {
            let row = EpisodeRow::new(&place, record, Some(reading));
            assert!(
                (row.reward_onset - by_onset.reward).abs() < 1e-6,
                "seed {seed}"
            );
            assert!(
                (row.reward_observation - by_observation.reward).abs() < 1e-6,
                "seed {seed}: {} against {}",
                row.reward_observation,
                by_observation.reward
            );
            assert_eq!(row.failed_stop, after == 200);
            assert_eq!(row.censored, after == 200, "a failed stop is censored");
            let reaction = row
                .reaction_ms
                .expect("every episode has a reaction or its bound");
            if row.censored {
                let bound = row.end_ms.unwrap() - row.onset_ms.unwrap();
                assert!(
                    (reaction - bound).abs() < 1e-9,
                    "censored at the onset-to-end time"
                );
            } else {
                assert!((reaction - record.reaction.unwrap().total_us() / 1e3).abs() < 1e-9);
            }
        }
    }
}
