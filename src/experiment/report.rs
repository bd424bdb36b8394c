//! A finished run's outputs: `exp1_episodes.csv`, `exp2_episodes.csv`,
//! `hallway_episodes.csv`, `summary.json`, `report.md` and five figures,
//! computed from its units alone (so a merge of shards writes the same).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::Calibration;
use super::figures::{self, Series};
use super::record::{EpisodeRow, ScheduleSummary, summarise};
use super::unit::{Experiment, Manifest, Recheck, Unit, UnitId, write_atomic};
use crate::env::{EndReason, RewardReading};
use crate::error::{Error, Result};
use crate::schedule::Schedule;
use crate::stats::{median, quantile};

/// The protocol as `summary.json` names it.
#[derive(Clone, Debug, Serialize)]
pub struct ProtocolSummary {
    /// `quick`, `paper` or `full`.
    pub name: String,
    /// Experiment 1 trials per load and schedule.
    pub trials: usize,
    /// Episodes per trial.
    pub episodes: usize,
    /// The trial's last episodes scored.
    pub scored_last: usize,
    /// Experiment 2's participants.
    pub participants: usize,
    /// Experiment 2's test episodes per condition and participant.
    pub test_episodes: usize,
    /// Hallway World trials per load and schedule.
    pub hallway_trials: usize,
    /// Hallway World episodes per trial.
    pub hallway_episodes: usize,
}

/// A load's target beside what the run measured.
#[derive(Clone, Debug, Serialize)]
pub struct CalibrationPoint {
    /// The target step, ms.
    pub target_ms: f64,
    /// Median demons of its Experiment 1 episodes (the count is held at the
    /// target between rounds, so it moves with the machine).
    pub demons: usize,
    /// The fewest demons an episode at this load ran with.
    pub demons_min: usize,
    /// The most.
    pub demons_max: usize,
    /// Median learning step of the run's Experiment 1 episodes at this load
    /// (the sequential schedules'; concurrent's horde runs beside acting).
    pub measured_ms: f64,
    /// The 10th and 90th percentiles of the same episodes' steps: how far
    /// the machine moved the step at one count during the run.
    pub p10_ms: f64,
    /// See [`p10_ms`](Self::p10_ms).
    pub p90_ms: f64,
}

/// One load of Experiment 1 and its results.
#[derive(Clone, Debug, Serialize)]
pub struct LoadResult {
    /// Target step, ms.
    pub target_ms: f64,
    /// Demons.
    pub demons: usize,
    /// The largest relative difference between two sequential schedules'
    /// median steps (standard, reactive, interruptible: the same step in
    /// another order).
    pub step_spread: f64,
    /// Concurrent's median step over the sequential schedules' median (its
    /// horde runs beside the acting thread, sharing the memory system).
    pub concurrent_step_ratio: f64,
    /// One summary per schedule.
    pub schedules: Vec<ScheduleSummary>,
}

/// Hallway World at one load in one schedule, over the scored episodes.
#[derive(Clone, Debug, Serialize)]
pub struct HallwayResult {
    /// The loop order.
    pub schedule: String,
    /// The load's target step, ms.
    pub target_ms: f64,
    /// Demons.
    pub demons: usize,
    /// Median learning step, ms.
    pub step_ms: f64,
    /// Fraction of the scored episodes that took the opening.
    pub opening_rate: f64,
    /// Mean reward per scored episode.
    pub mean_reward: f64,
    /// Median reaction (reaching the opening to turning), ms, censored counted.
    pub reaction_median_ms: f64,
    /// Scored episodes that never turned.
    pub censored: usize,
    /// Scored episodes.
    pub episodes: usize,
}

/// Whether this machine's run points the way the paper's did.
#[derive(Clone, Debug, Serialize)]
pub struct PaperDirection {
    /// At every nonzero load, reactive's median reaction is below standard's.
    pub reactive_reacts_faster_at_every_load: bool,
    /// At every nonzero load, reactive's scored reward is at least standard's.
    pub reactive_reward_at_least_standard_at_every_load: bool,
    /// In Experiment 2, standard has more failed stops than reactive.
    pub standard_breaks_more_eggs: bool,
    /// At every Hallway World load, reactive takes the opening at least as often as standard.
    pub reactive_takes_the_opening_at_least_as_often: bool,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The protocol.
    pub protocol: ProtocolSummary,
    /// From when the stimulus state's time was charged to the learners.
    pub reward_reading: RewardReading,
    /// The run's seed.
    pub seed: u64,
    /// Each load's target and measured step.
    pub calibration: Vec<CalibrationPoint>,
    /// The calibration's measurements.
    pub calibration_fit: Calibration,
    /// Each load's step measured again when the run first built it.
    pub rechecks: Vec<Recheck>,
    /// Experiment 1 per load.
    pub experiment1: Vec<LoadResult>,
    /// Experiment 2 per condition (hard-wired first).
    pub experiment2: Vec<ScheduleSummary>,
    /// The load of Experiment 2, demons.
    pub experiment2_demons: usize,
    /// Hallway World per load and schedule.
    pub hallway: Vec<HallwayResult>,
    /// Milliseconds Hallway World's opening takes to pass at full speed.
    pub hallway_opening_ms: f64,
    /// The paper's findings, checked.
    pub direction: PaperDirection,
    /// Units in the run.
    pub units: usize,
    /// Seconds of computing: the calibration and every unit.
    pub seconds: f64,
}

/// Writes the outputs of a complete run into `out`.
pub fn write(out: &Path, manifest: &Manifest, units: &BTreeMap<UnitId, Unit>) -> Result<Summary> {
    let rows = |experiment: Experiment| -> Vec<&EpisodeRow> {
        units
            .values()
            .filter(|u| u.id.experiment == experiment)
            .flat_map(|u| &u.episodes)
            .collect()
    };
    let (exp1, exp2, hallway) = (
        rows(Experiment::Exp1),
        rows(Experiment::Exp2),
        rows(Experiment::Hallway),
    );
    write_csv(&out.join("exp1_episodes.csv"), &exp1)?;
    write_csv(&out.join("exp2_episodes.csv"), &exp2)?;
    write_csv(&out.join("hallway_episodes.csv"), &hallway)?;
    let summary = summary(manifest, units, &exp1, &exp2, &hallway);
    draw(out, &summary, &exp1, &exp2)?;
    write_atomic(
        &out.join("summary.json"),
        &serde_json::to_string_pretty(&summary).expect("a summary serialises"),
    )?;
    write_atomic(&out.join("report.md"), &report(&summary))?;
    Ok(summary)
}

/// Writes `rows` as a CSV file with a header of their field names, through a
/// temporary file renamed into place (two shards finishing at once may both
/// write the outputs).
fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let fail = |e: String| Error::invalid(path.display().to_string(), e);
    let mut w = csv::Writer::from_writer(Vec::new());
    for row in rows {
        w.serialize(row).map_err(|e| fail(e.to_string()))?;
    }
    let bytes = w.into_inner().map_err(|e| fail(e.to_string()))?;
    let text = String::from_utf8(bytes).map_err(|e| fail(e.to_string()))?;
    write_atomic(path, &text)
}

/// The median count of the hordes of `rows` (0 for no rows).
fn median_demons<'a>(rows: impl IntoIterator<Item = &'a EpisodeRow>) -> usize {
    let m = median(rows.into_iter().map(|r| r.demons as f64));
    if m.is_finite() { m.round() as usize } else { 0 }
}

fn of<'a>(rows: &[&'a EpisodeRow], target_ms: f64, condition: &str) -> Vec<&'a EpisodeRow> {
    rows.iter()
        .copied()
        .filter(|r| r.target_ms == Some(target_ms) && r.condition == condition)
        .collect()
}

fn summary(
    manifest: &Manifest,
    units: &BTreeMap<UnitId, Unit>,
    exp1: &[&EpisodeRow],
    exp2: &[&EpisodeRow],
    hallway: &[&EpisodeRow],
) -> Summary {
    let p = &manifest.protocol;
    let loads = &manifest.calibration.loads;
    let experiment1: Vec<LoadResult> = loads
        .iter()
        .map(|l| {
            let demons = median_demons(of_target(exp1, l.target_ms));
            let schedules: Vec<ScheduleSummary> = p
                .schedules
                .iter()
                .map(|s| {
                    let rows = of(exp1, l.target_ms, s.name());
                    summarise(s.name(), median_demons(rows.iter().copied()), &rows)
                })
                .collect();
            let concurrent = Schedule::Concurrent.name();
            let steps: Vec<f64> = schedules
                .iter()
                .filter(|s| s.schedule != concurrent)
                .map(|s| s.step_ms)
                .filter(|s| s.is_finite())
                .collect();
            let concurrent_step_ratio = schedules
                .iter()
                .find(|s| s.schedule == concurrent)
                .map_or(f64::NAN, |c| c.step_ms / median(steps.iter().copied()));
            let (lo, hi) = steps.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
                (lo.min(s), hi.max(s))
            });
            LoadResult {
                target_ms: l.target_ms,
                demons,
                step_spread: if demons > 0 && lo > 0.0 && lo.is_finite() {
                    hi / lo - 1.0
                } else {
                    0.0
                },
                concurrent_step_ratio: if demons > 0 {
                    concurrent_step_ratio
                } else {
                    f64::NAN
                },
                schedules,
            }
        })
        .collect();
    let calibration = loads
        .iter()
        .map(|l| {
            let steps: Vec<f64> = of_target(exp1, l.target_ms)
                .filter(|r| r.condition != Schedule::Concurrent.name())
                .filter_map(|r| r.step_ms)
                .collect();
            let counts: Vec<usize> = of_target(exp1, l.target_ms).map(|r| r.demons).collect();
            CalibrationPoint {
                target_ms: l.target_ms,
                demons: median_demons(of_target(exp1, l.target_ms)),
                demons_min: counts.iter().copied().min().unwrap_or(0),
                demons_max: counts.iter().copied().max().unwrap_or(0),
                measured_ms: median(steps.iter().copied()),
                p10_ms: quantile(steps.iter().copied(), 0.1),
                p90_ms: quantile(steps.iter().copied(), 0.9),
            }
        })
        .collect();
    let impact_target = p.targets_ms[p.impact_load];
    let experiment2: Vec<ScheduleSummary> = super::impact::condition_names(&p.schedules)
        .iter()
        .map(|n| {
            let rows = of(exp2, impact_target, n);
            summarise(n, median_demons(rows.iter().copied()), &rows)
        })
        .collect();
    let mut hallway_results = Vec::new();
    for &l in &p.hallway_loads {
        for s in &p.schedules {
            let rows = of(hallway, loads[l].target_ms, s.name());
            let scored: Vec<&&EpisodeRow> = rows.iter().filter(|r| r.scored).collect();
            let n = scored.len().max(1) as f64;
            hallway_results.push(HallwayResult {
                schedule: s.name().to_string(),
                target_ms: loads[l].target_ms,
                demons: median_demons(rows.iter().copied()),
                step_ms: median(rows.iter().filter_map(|r| r.step_ms)),
                opening_rate: scored
                    .iter()
                    .filter(|r| r.end == Some(EndReason::Terminal))
                    .count() as f64
                    / n,
                mean_reward: scored.iter().map(|r| r.reward).sum::<f64>() / n,
                reaction_median_ms: median(scored.iter().filter_map(|r| r.reaction_ms)),
                censored: scored.iter().filter(|r| r.censored).count(),
                episodes: scored.len(),
            });
        }
    }
    let direction = direction(&experiment1, &experiment2, &hallway_results);
    Summary {
        protocol: ProtocolSummary {
            name: p.name.clone(),
            trials: p.trials,
            episodes: p.episodes,
            scored_last: p.scored_last,
            participants: p.participants,
            test_episodes: p.test_episodes,
            hallway_trials: p.hallway_trials,
            hallway_episodes: p.hallway_episodes,
        },
        reward_reading: p.reward_reading(),
        seed: manifest.seed,
        calibration,
        calibration_fit: manifest.calibration.clone(),
        rechecks: manifest.rechecks.clone(),
        experiment1,
        experiment2,
        experiment2_demons: median_demons(exp2.iter().copied()),
        hallway: hallway_results,
        hallway_opening_ms: 1e3 * p.hallway.opening_size / p.hallway.speed,
        direction,
        units: units.len(),
        seconds: manifest.calibration_seconds + units.values().map(|u| u.seconds).sum::<f64>(),
    }
}

fn of_target<'a>(
    rows: &'a [&'a EpisodeRow],
    target_ms: f64,
) -> impl Iterator<Item = &'a EpisodeRow> {
    rows.iter()
        .copied()
        .filter(move |r| r.target_ms == Some(target_ms))
}

fn direction(
    exp1: &[LoadResult],
    exp2: &[ScheduleSummary],
    hallway: &[HallwayResult],
) -> PaperDirection {
    fn pair(l: &LoadResult) -> Option<(&ScheduleSummary, &ScheduleSummary)> {
        let get = |n: &str| l.schedules.iter().find(|s| s.schedule == n);
        get("standard").zip(get("reactive"))
    }
    let loaded = || exp1.iter().filter(|l| l.demons > 0).filter_map(pair);
    let failed = |n: &str| {
        exp2.iter()
            .find(|s| s.schedule == n)
            .map_or(0, |s| s.failed_stops)
    };
    let rate = |target: f64, n: &str| {
        hallway
            .iter()
            .find(|h| h.target_ms == target && h.schedule == n)
            .map(|h| h.opening_rate)
    };
    PaperDirection {
        reactive_reacts_faster_at_every_load: loaded()
            .all(|(s, r)| r.reaction_median_ms < s.reaction_median_ms),
        reactive_reward_at_least_standard_at_every_load: loaded()
            .all(|(s, r)| r.scored_reward_mean >= s.scored_reward_mean),
        standard_breaks_more_eggs: failed("standard") > failed("reactive"),
        reactive_takes_the_opening_at_least_as_often: hallway.iter().all(|h| {
            match (rate(h.target_ms, "reactive"), rate(h.target_ms, "standard")) {
                (Some(r), Some(s)) => r >= s,
                _ => true,
            }
        }),
    }
}

fn load_label(l: &LoadResult) -> String {
    if l.demons == 0 {
        "no demons".to_string()
    } else {
        let step = median(l.schedules.iter().map(|s| s.step_ms));
        format!("{} demons\n{step:.1} ms", l.demons)
    }
}

fn draw(out: &Path, s: &Summary, exp1: &[&EpisodeRow], exp2: &[&EpisodeRow]) -> Result<()> {
    let labels: Vec<String> = s.experiment1.iter().map(load_label).collect();
    let schedules: Vec<&str> = s
        .experiment1
        .first()
        .map(|l| l.schedules.iter().map(|x| x.schedule.as_str()).collect())
        .unwrap_or_default();
    let series: Vec<Series> = schedules
        .iter()
        .map(|&name| Series {
            label: name.to_string(),
            groups: s
                .experiment1
                .iter()
                .map(|l| {
                    let mut sums = BTreeMap::<usize, f64>::new();
                    for r in of(exp1, l.target_ms, name).into_iter().filter(|r| r.scored) {
                        *sums.entry(r.trial).or_default() += r.reward;
                    }
                    sums.into_values().collect()
                })
                .collect(),
        })
        .collect();
    figures::reward_boxplots(&out.join("fig_reward.svg"), &labels, &series)?;

    let reaction: Vec<(String, Vec<figures::ReactionPoint>)> = schedules
        .iter()
        .map(|&name| {
            let points = s
                .experiment1
                .iter()
                .filter(|l| l.demons > 0)
                .map(|l| {
                    let step = l
                        .schedules
                        .iter()
                        .find(|x| x.schedule == name)
                        .map_or(f64::NAN, |x| x.step_ms);
                    let values: Vec<f64> = of(exp1, l.target_ms, name)
                        .into_iter()
                        .filter(|r| r.scored)
                        .filter_map(|r| r.reaction_ms)
                        .collect();
                    (
                        step,
                        quantile(values.iter().copied(), 0.25),
                        median(values.iter().copied()),
                        quantile(values.iter().copied(), 0.75),
                    )
                })
                .collect();
            (name.to_string(), points)
        })
        .collect();
    figures::reaction_vs_load(&out.join("fig_reaction.svg"), &reaction)?;

    let failed: Vec<(String, usize)> = s
        .experiment2
        .iter()
        .map(|x| (x.schedule.clone(), x.failed_stops))
        .collect();
    figures::failed_stops(&out.join("fig_failed_stops.svg"), &failed)?;

    let events: Vec<(String, Vec<f64>, Vec<f64>)> = s
        .experiment2
        .iter()
        .map(|x| {
            let rows: Vec<&&EpisodeRow> =
                exp2.iter().filter(|r| r.condition == x.schedule).collect();
            (
                x.schedule.clone(),
                rows.iter().filter_map(|r| r.onset_ms).collect(),
                rows.iter().filter_map(|r| r.response_ms).collect(),
            )
        })
        .collect();
    figures::event_times(&out.join("fig_event_times.svg"), &events)?;

    let opening: Vec<(String, Vec<(f64, f64)>)> = schedules
        .iter()
        .map(|&name| {
            let pts = s
                .hallway
                .iter()
                .filter(|h| h.schedule == name)
                .map(|h| (h.step_ms, h.opening_rate))
                .collect();
            (name.to_string(), pts)
        })
        .collect();
    figures::opening_rate(&out.join("fig_hallway.svg"), &opening)
}

/// The paper's findings next to this machine's.
fn report(s: &Summary) -> String {
    let mut r = String::new();
    let p = &s.protocol;
    let other = match s.reward_reading {
        RewardReading::Onset => RewardReading::Observation,
        RewardReading::Observation => RewardReading::Onset,
    };
    let _ = writeln!(
        r,
        "# Reactive reinforcement learning, reproduced on this machine\n\n\
         Protocol `{}`: Experiment 1 runs {} trials of {} episodes per load and schedule and scores the last {} of each trial; \
         Experiment 2 runs {} participant(s) with {} test episodes per condition; Hallway World runs {} trial(s) of {} episodes, the last {} scored. \
         Seed {}; {} units; {:.0} s of computing.\n",
        p.name,
        p.trials,
        p.episodes,
        p.scored_last,
        p.participants,
        p.test_episodes,
        p.hallway_trials,
        p.hallway_episodes,
        p.scored_last,
        s.seed,
        s.units,
        s.seconds
    );
    let _ = writeln!(
        r,
        "Learning-step loads are real demon updates (`demons/arm.toml`, one thread), each load's horde built with its weights resident and warmed by the same {} steps before every unit; each trial runs its schedules' episodes interleaved, round by round in an order shuffled by its seed, each schedule with a learner and a task of its own. \
         Rewards were charged to the learners from the **{}** of the Emergency state; both readings of the same episodes are reported.\n",
        super::reproduce::WARM_STEPS,
        s.reward_reading.name()
    );
    let _ = writeln!(
        r,
        "## Calibration\n\nThe measured step is the median over the sequential orders' Experiment 1 episodes at the load; p10 and p90 are of the same episodes. {}\n\n| target ms | demons | range | measured ms | off by | p10 ms | p90 ms |\n|---|---|---|---|---|---|---|",
        if s.calibration.iter().any(|c| c.demons_min != c.demons_max) {
            format!(
                "Each load's step was held at its target: after each round of a trial but the first and the last, the step per demon was read as the median over the sequential orders' episodes of the latest {} rounds, and where that put the current count's step more than {:.0}% off the target the horde was rebuilt at the count in proportion, so the count follows this machine's speed from minute to minute; the demons column is the median of the episodes' counts, the range their least and most.",
                super::reproduce::HOLD_ROUNDS,
                100.0 * super::reproduce::HOLD_TOLERANCE
            )
        } else {
            "Each load kept one count for the whole run.".to_string()
        }
    );
    for c in &s.calibration {
        let off = if c.target_ms > 0.0 {
            format!("{:+.1}%", 100.0 * (c.measured_ms / c.target_ms - 1.0))
        } else {
            "-".into()
        };
        let _ = writeln!(
            r,
            "| {} | {} | {}-{} | {:.2} | {off} | {:.2} | {:.2} |",
            c.target_ms, c.demons, c.demons_min, c.demons_max, c.measured_ms, c.p10_ms, c.p90_ms
        );
    }
    if !s.rechecks.is_empty() {
        let _ = writeln!(
            r,
            "\nEach load's step was measured again when the run first built its horde, and its count picked again where that was more than 5% off the target:\n"
        );
        for c in &s.rechecks {
            let _ = writeln!(
                r,
                "- {} ms: {} demons measured {:.2} ms{}",
                c.target_ms,
                c.demons,
                c.measured_ms,
                if c.picked == c.demons {
                    String::from(", kept")
                } else {
                    format!(", {} demons used", c.picked)
                }
            );
        }
    }
    let _ = writeln!(r, "\n## Experiment 1: emergency stop\n");
    let _ = writeln!(
        r,
        "Reaction statistics are over the scored episodes; a failed stop counts as a censored reaction at the time from the onset to the episode's end (a lower bound), and the censored column says how many there were.\n"
    );
    let _ = writeln!(
        r,
        "| demons | schedule | step ms | reaction median ms | p90 ms | censored | onset->obs ms | obs->act ms | scored reward ({}) | scored reward ({}) | failed stops |\n|---|---|---|---|---|---|---|---|---|---|---|",
        s.reward_reading.name(),
        other.name()
    );
    for l in &s.experiment1 {
        for x in &l.schedules {
            let (a, b) = match s.reward_reading {
                RewardReading::Onset => {
                    (x.scored_reward_mean_onset, x.scored_reward_mean_observation)
                }
                RewardReading::Observation => {
                    (x.scored_reward_mean_observation, x.scored_reward_mean_onset)
                }
            };
            let _ = writeln!(
                r,
                "| {} | {} | {:.2} | {:.3} | {:.3} | {} | {:.3} | {:.3} | {:.0} | {:.0} | {} |",
                l.demons,
                x.schedule,
                x.step_ms,
                x.reaction_median_ms,
                x.reaction_p90_ms,
                x.censored,
                x.onset_to_observe_ms,
                x.observe_to_act_ms,
                a,
                b,
                x.failed_stops
            );
        }
    }
    let _ = writeln!(
        r,
        "\nThe sequential orders run the same step in another order; their median steps at each load differ by at most the first figure. \
         Concurrent's horde runs on a thread of its own beside the acting thread, sharing the memory system, so its step is longer by the second:\n"
    );
    for l in s.experiment1.iter().filter(|l| l.demons > 0) {
        let _ = writeln!(
            r,
            "- {} ms ({} demons): {:.1}% between the sequential orders; concurrent's step {:+.0}%",
            l.target_ms,
            l.demons,
            100.0 * l.step_spread,
            100.0 * (l.concurrent_step_ratio - 1.0)
        );
    }
    let _ = writeln!(
        r,
        "\nThe paper: reactive SARSA's median reaction time was about half the learning delay, standard SARSA waited a full step more; standard's reward fell further and varied more as the delay grew.\n\n\
         ![summed reward](fig_reward.svg)\n\n![reaction time](fig_reaction.svg)\n"
    );
    let _ = writeln!(
        r,
        "## Experiment 2: impact prevention ({} demons)\n\n| condition | failed stops | reaction median ms | censored |\n|---|---|---|---|",
        s.experiment2_demons
    );
    for x in &s.experiment2 {
        let _ = writeln!(
            r,
            "| {} | {} | {:.3} | {} |",
            x.schedule, x.failed_stops, x.reaction_median_ms, x.censored
        );
    }
    let _ = writeln!(
        r,
        "\nThe paper: reactive SARSA had about as many failed stops as the hard-wired control, standard SARSA more than four times as many.\n\n\
         ![failed stops](fig_failed_stops.svg)\n\n![event times](fig_event_times.svg)\n"
    );
    let _ = writeln!(
        r,
        "## Hallway World\n\nThe opening takes {:.0} ms to pass; an order whose answer comes later overshoots it and waits out the time limit. Over the scored episodes:\n\n\
         | demons | schedule | step ms | opening rate | mean reward | reaction median ms | censored |\n|---|---|---|---|---|---|---|",
        s.hallway_opening_ms
    );
    for h in &s.hallway {
        let _ = writeln!(
            r,
            "| {} | {} | {:.2} | {:.2} | {:.3} | {:.2} | {} |",
            h.demons,
            h.schedule,
            h.step_ms,
            h.opening_rate,
            h.mean_reward,
            h.reaction_median_ms,
            h.censored
        );
    }
    let _ = writeln!(
        r,
        "\nThe learner is SARSA(lambda) with gamma 0.99, epsilon-greedy 0.05 (the paper names none for this task). \
         Concurrent acts every millisecond while its horde learns on another thread, so it turns within a millisecond of seeing the opening at every load. \
         Every push into a wall is a hit (-1, the paper's rule): before a learner has learned, an order that acts a thousand times a second runs up a hit for each push, \
         which is why an earlier run of 4 episodes gave concurrent a mean reward near -1,500; with 20 episodes it learns within the first few and never rests against a wall.\n\n\
         ![opening rate](fig_hallway.svg)\n"
    );
    let d = &s.direction;
    let _ = writeln!(
        r,
        "## The paper's direction\n\n- reactive reacts faster than standard at every load: {}\n- reactive's reward is at least standard's at every load: {}\n- standard breaks more eggs than reactive: {}\n- reactive takes the opening at least as often as standard at every load: {}",
        d.reactive_reacts_faster_at_every_load,
        d.reactive_reward_at_least_standard_at_every_load,
        d.standard_breaks_more_eggs,
        d.reactive_takes_the_opening_at_least_as_often
    );
    r
}
