//! `horde reproduce`: the paper's experiments regenerated on this machine,
//! with real demon loads, into a directory of CSVs, a summary, a report and
//! four figures.
//!
//! 1. calibrate: demon counts for the target learning-step durations;
//! 2. Experiment 1 (emergency stop) at every load, every schedule;
//! 3. Experiment 2 (impact prevention) at the largest load up to 50 ms;
//! 4. Hallway World at a middle load, every schedule;
//! 5. `exp1_episodes.csv`, `exp2_episodes.csv`, `hallway_episodes.csv`,
//!    `summary.json`, `report.md` and the SVG figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::figures::{self, Series};
use super::{
    Calibration, ImpactOptions, Padded, ScheduleSummary, StopOptions, arm_preset, build_load,
    calibrate, run_impact, run_stop, summarise,
};
use crate::agent::{Agent, AgentParams, EpisodeRecord};
use crate::clock::Clock;
use crate::control::{ControlParams, SarsaLambda};
use crate::env::{EmergencyStopParams, HallwayParams, HallwayWorld};
use crate::error::{Error, Result};
use crate::features::OneHot;
use crate::schedule::Schedule;
use crate::stats::{median, quantile};

/// What `horde reproduce` runs.
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// Where the results go.
    pub out: PathBuf,
    /// The paper's loads (50 to 500 ms) and protocol (30 trials of 20 episodes; 20 test episodes per condition).
    pub full: bool,
    /// Seed.
    pub seed: u64,
}

/// One load of Experiment 1 and its results.
#[derive(Clone, Debug, Serialize)]
pub struct LoadResult {
    /// Target step, ms.
    pub target_ms: f64,
    /// Demons.
    pub demons: usize,
    /// One summary per schedule.
    pub schedules: Vec<ScheduleSummary>,
}

/// Whether this machine's run points the way the paper's did.
#[derive(Clone, Debug, Serialize)]
pub struct PaperDirection {
    /// At every nonzero load, reactive's median reaction time is below standard's.
    pub reactive_reacts_faster_at_every_load: bool,
    /// At every nonzero load, reactive's last-10 reward is at least standard's.
    pub reactive_reward_at_least_standard_at_every_load: bool,
    /// In Experiment 2, standard has more failed stops than reactive.
    pub standard_breaks_more_eggs: bool,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The calibration behind the loads.
    pub calibration: Calibration,
    /// Experiment 1 per load.
    pub experiment1: Vec<LoadResult>,
    /// Experiment 2 per condition (hard-wired first).
    pub experiment2: Vec<ScheduleSummary>,
    /// The load of Experiment 2, demons.
    pub experiment2_demons: usize,
    /// Hallway World per schedule.
    pub hallway: Vec<ScheduleSummary>,
    /// The load of Hallway World, demons.
    pub hallway_demons: usize,
    /// The paper's findings, checked.
    pub direction: PaperDirection,
    /// Seconds the whole run took.
    pub seconds: f64,
}

/// Progress of a long run, for a progress bar.
pub trait Progress {
    /// A phase begins with `total` episodes.
    fn phase(&mut self, name: &str, total: u64);
    /// One episode finished.
    fn tick(&mut self);
}

/// No progress shown.
pub struct Quiet;

impl Progress for Quiet {
    fn phase(&mut self, _: &str, _: u64) {}
    fn tick(&mut self) {}
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A faster arm for the default run: the range takes 0.3 s, the onset comes
/// 50 to 150 ms after the reset, leaving at least three 50-ms steps to stop.
fn quick_arm() -> EmergencyStopParams {
    EmergencyStopParams {
        speed: 8.0,
        onset_min: 0.05,
        onset_max: 0.15,
        record_limit: RECORDS,
        ..EmergencyStopParams::default()
    }
}

/// Observation and action records kept per episode: an unloaded agent cycles
/// every microsecond, and the onset, the first observation of it and the
/// response are kept whatever the limit.
const RECORDS: usize = 1024;

/// An arm slow enough for 500-ms steps: the range takes 4.8 s, the onset
/// comes 0.5 to 1.5 s after the reset.
fn slow_arm() -> EmergencyStopParams {
    EmergencyStopParams {
        speed: 0.5,
        onset_min: 0.5,
        onset_max: 1.5,
        record_limit: RECORDS,
        ..EmergencyStopParams::default()
    }
}

/// Runs everything and writes the results into `opts.out`.
pub fn reproduce(opts: &ReproduceOptions, progress: &mut dyn Progress) -> Result<Summary> {
    let started = std::time::Instant::now();
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let preset = arm_preset();
    let targets: &[f64] = if opts.full {
        &[0.0, 50.0, 100.0, 250.0, 500.0]
    } else {
        &[0.0, 5.0, 10.0, 25.0, 50.0]
    };
    progress.phase("calibrating", 1);
    let calibration = calibrate(&preset, targets, 1)?;
    progress.tick();
    let (trials, episodes) = if opts.full { (30, 20) } else { (3, 11) };
    let task = if opts.full { slow_arm() } else { quick_arm() };

    // Experiment 1 at every load.
    let mut experiment1 = Vec::new();
    let mut exp1_runs = Vec::new();
    let mut exp1_csv = Vec::new();
    for load in &calibration.loads {
        let mut stop = StopOptions::new(load.demons, preset.clone());
        stop.trials = trials;
        stop.episodes = episodes;
        stop.seed = opts.seed;
        stop.task = task.clone();
        progress.phase(
            &format!(
                "exp. 1, {} demons ({:.2} GiB)",
                load.demons,
                load.weight_bytes as f64 / (1u64 << 30) as f64
            ),
            (trials * episodes * stop.schedules.len()) as u64,
        );
        let run = run_stop(&stop, |_, _| progress.tick())?;
        for (schedule, ts) in &run.trials {
            for (t, eps) in ts.iter().enumerate() {
                for (k, e) in eps.iter().enumerate() {
                    exp1_csv.push(Exp1Row {
                        target_ms: load.target_ms,
                        demons: load.demons,
                        schedule: *schedule,
                        trial: t,
                        episode: k,
                        reward: e.reward,
                        reaction_us: e.reaction.map(|r| r.total_us()),
                        onset_to_observe_us: e.reaction.and_then(|r| r.onset_to_observation_us()),
                        observe_to_act_us: e.reaction.and_then(|r| r.observation_to_action_us()),
                        failed_stop: e.failed_stop,
                        learning_step_us: e.learning_step_us_median(),
                    });
                }
            }
        }
        experiment1.push(LoadResult {
            target_ms: load.target_ms,
            demons: load.demons,
            schedules: run.summaries,
        });
        exp1_runs.push(run.trials);
    }
    write_csv(&opts.out.join("exp1_episodes.csv"), &exp1_csv)?;

    // Experiment 2 at the largest load up to 50 ms (the paper's 50 ms).
    let exp2_load = calibration
        .loads
        .iter()
        .filter(|l| l.target_ms <= 50.0)
        .max_by(|a, b| a.target_ms.total_cmp(&b.target_ms))
        .map_or(0, |l| l.demons);
    let mut impact = ImpactOptions::new(exp2_load, preset.clone());
    impact.schedules = Schedule::ALL.to_vec();
    impact.seed = opts.seed;
    impact.episodes = if opts.full { 20 } else { 5 };
    impact.task.record_limit = RECORDS;
    let conditions = impact.schedules.len() + 1;
    progress.phase(
        "experiment 2",
        (impact.participants * impact.episodes * conditions) as u64,
    );
    let exp2 = run_impact(&impact, |_, _| progress.tick())?;
    let mut exp2_csv = Vec::new();
    for (name, eps) in &exp2.episodes {
        for (k, e) in eps.iter().enumerate() {
            let since =
                |t: Option<crate::clock::Time>| t.map(|t| t.micros_since(e.log.start) / 1e3);
            exp2_csv.push(Exp2Row {
                condition: name,
                episode: k,
                press_ms: since(e.log.onset),
                stop_ms: since(e.log.response),
                contact_ms: since(e.log.deadline),
                failed_stop: e.failed_stop,
                reaction_us: e.reaction.map(|r| r.total_us()),
                learning_step_us: e.learning_step_us_median(),
            });
        }
    }
    write_csv(&opts.out.join("exp2_episodes.csv"), &exp2_csv)?;

    // Hallway World at a middle load.
    let hallway_load = calibration.loads.get(2).map_or(0, |l| l.demons);
    let hallway_episodes = if opts.full { 20 } else { 4 };
    progress.phase(
        "hallway world",
        (hallway_episodes * Schedule::ALL.len()) as u64,
    );
    let (hallway, hallway_runs) = run_hallway(hallway_load, hallway_episodes, opts.seed, progress)?;
    let mut hallway_csv = Vec::new();
    for (schedule, eps) in &hallway_runs {
        for (k, e) in eps.iter().enumerate() {
            hallway_csv.push(HallwayRow {
                schedule: *schedule,
                episode: k,
                reward: e.reward,
                duration_ms: e.log.duration().map(|d| d.as_secs_f64() * 1e3),
                end: e.log.end.map(|x| x.reason),
            });
        }
    }
    write_csv(&opts.out.join("hallway_episodes.csv"), &hallway_csv)?;

    let direction = direction(&experiment1, &exp2.summaries);
    let summary = Summary {
        calibration,
        experiment1,
        experiment2: exp2.summaries.clone(),
        experiment2_demons: exp2_load,
        hallway,
        hallway_demons: hallway_load,
        direction,
        seconds: started.elapsed().as_secs_f64(),
    };
    draw(&opts.out, &summary, &exp1_runs, &exp2)?;
    write(
        &opts.out.join("summary.json"),
        &serde_json::to_string_pretty(&summary).expect("a summary serialises"),
    )?;
    write(&opts.out.join("report.md"), &report(&summary))?;
    Ok(summary)
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(io(path))
}

/// One Experiment 1 episode, a row of `exp1_episodes.csv` (empty cells: no reaction).
#[derive(Serialize)]
struct Exp1Row {
    target_ms: f64,
    demons: usize,
    schedule: Schedule,
    trial: usize,
    episode: usize,
    reward: f64,
    reaction_us: Option<f64>,
    onset_to_observe_us: Option<f64>,
    observe_to_act_us: Option<f64>,
    failed_stop: bool,
    learning_step_us: f64,
}

/// One Experiment 2 episode, a row of `exp2_episodes.csv` (times since the episode's start).
#[derive(Serialize)]
struct Exp2Row<'a> {
    condition: &'a str,
    episode: usize,
    press_ms: Option<f64>,
    stop_ms: Option<f64>,
    contact_ms: Option<f64>,
    failed_stop: bool,
    reaction_us: Option<f64>,
    learning_step_us: f64,
}

/// One Hallway World episode, a row of `hallway_episodes.csv`.
#[derive(Serialize)]
struct HallwayRow {
    schedule: Schedule,
    episode: usize,
    reward: f64,
    duration_ms: Option<f64>,
    end: Option<crate::env::EndReason>,
}

/// Writes `rows` as a CSV file with a header of their field names.
fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let fail = |e: csv::Error| Error::invalid(path.display().to_string(), e.to_string());
    let mut w = csv::Writer::from_path(path).map_err(fail)?;
    for row in rows {
        w.serialize(row).map_err(fail)?;
    }
    w.flush().map_err(io(path))
}

/// Per schedule, its Hallway World episodes.
type HallwayRuns = Vec<(Schedule, Vec<EpisodeRecord>)>;

fn run_hallway(
    demons: usize,
    episodes: usize,
    seed: u64,
    progress: &mut dyn Progress,
) -> Result<(Vec<ScheduleSummary>, HallwayRuns)> {
    let preset = arm_preset();
    let sensors = preset.sensors.len();
    let horde = build_load(&preset, demons, 1)?;
    let features = OneHot {
        sensor: 0,
        states: 2,
        sensors,
    };
    let controller = SarsaLambda::new(2, 2, ControlParams::default())?;
    let mut agent = Agent::new(
        Box::new(controller),
        Box::new(features),
        horde,
        AgentParams::default(),
    )?;
    let mut summaries = Vec::new();
    let mut runs = Vec::new();
    for schedule in Schedule::ALL {
        agent.set_schedule(schedule);
        agent.set_controller(Box::new(SarsaLambda::new(
            2,
            2,
            ControlParams {
                seed,
                ..ControlParams::default()
            },
        )?))?;
        let params = HallwayParams {
            seed,
            ..HallwayParams::default()
        };
        let mut env = Padded::new(HallwayWorld::new(params, Clock::new())?, sensors);
        let mut eps = Vec::with_capacity(episodes);
        for _ in 0..episodes {
            eps.push(agent.run_episode(&mut env)?);
            progress.tick();
        }
        summaries.push(summarise(
            schedule.name(),
            demons,
            std::slice::from_ref(&eps),
        ));
        runs.push((schedule, eps));
    }
    Ok((summaries, runs))
}

fn direction(exp1: &[LoadResult], exp2: &[ScheduleSummary]) -> PaperDirection {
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
    PaperDirection {
        reactive_reacts_faster_at_every_load: loaded()
            .all(|(s, r)| r.reaction_us_median < s.reaction_us_median),
        reactive_reward_at_least_standard_at_every_load: loaded()
            .all(|(s, r)| r.last10_reward_mean >= s.last10_reward_mean),
        standard_breaks_more_eggs: failed("standard") > failed("reactive"),
    }
}

fn load_label(l: &LoadResult) -> String {
    let step = l
        .schedules
        .iter()
        .find(|s| s.schedule == "standard")
        .map_or(f64::NAN, |s| s.learning_step_us_median / 1e3);
    if l.demons == 0 {
        "no demons".to_string()
    } else {
        format!("{} demons\n{step:.1} ms", l.demons)
    }
}

/// Per load, per schedule, the trials' episodes.
type Runs = [Vec<(Schedule, Vec<Vec<EpisodeRecord>>)>];

fn draw(out: &Path, s: &Summary, runs: &Runs, exp2: &super::ImpactRun) -> Result<()> {
    let labels: Vec<String> = s.experiment1.iter().map(load_label).collect();
    let trials_of = |load: usize, schedule: Schedule| {
        runs[load]
            .iter()
            .find(|(k, _)| *k == schedule)
            .map_or(&[][..], |(_, t)| t.as_slice())
    };
    let series: Vec<Series> = Schedule::ALL
        .into_iter()
        .map(|schedule| Series {
            label: schedule.name().to_string(),
            groups: (0..runs.len())
                .map(|l| {
                    trials_of(l, schedule)
                        .iter()
                        .map(|t| t.iter().rev().take(10).map(|e| e.reward).sum())
                        .collect()
                })
                .collect(),
        })
        .collect();
    figures::reward_boxplots(&out.join("fig_reward.svg"), &labels, &series)?;

    let mut reaction = Vec::new();
    for schedule in Schedule::ALL {
        let mut points = Vec::new();
        for (l, result) in s.experiment1.iter().enumerate() {
            if result.demons == 0 {
                continue;
            }
            let step = result
                .schedules
                .iter()
                .find(|x| x.schedule == schedule.name())
                .map_or(f64::NAN, |x| x.learning_step_us_median / 1e3);
            let values: Vec<f64> = trials_of(l, schedule)
                .iter()
                .flatten()
                .filter_map(|e| e.reaction.map(|r| r.total_us() / 1e3))
                .collect();
            points.push((
                step,
                quantile(values.iter().copied(), 0.25),
                median(values.iter().copied()),
                quantile(values.iter().copied(), 0.75),
            ));
        }
        reaction.push((schedule.name().to_string(), points));
    }
    figures::reaction_vs_load(&out.join("fig_reaction.svg"), &reaction)?;

    let failed: Vec<(String, usize)> = s
        .experiment2
        .iter()
        .map(|x| (x.schedule.clone(), x.failed_stops))
        .collect();
    figures::failed_stops(&out.join("fig_failed_stops.svg"), &failed)?;

    let events: Vec<(String, Vec<f64>, Vec<f64>)> = exp2
        .episodes
        .iter()
        .map(|(name, eps)| {
            let since =
                |t: crate::clock::Time, e: &EpisodeRecord| t.micros_since(e.log.start) / 1e3;
            let press = eps
                .iter()
                .filter_map(|e| e.log.onset.map(|t| since(t, e)))
                .collect();
            let stop = eps
                .iter()
                .filter_map(|e| e.log.response.map(|t| since(t, e)))
                .collect();
            (name.clone(), press, stop)
        })
        .collect();
    figures::event_times(&out.join("fig_event_times.svg"), &events)
}

/// The paper's findings next to this machine's.
fn report(s: &Summary) -> String {
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# Reactive reinforcement learning, reproduced on this machine\n"
    );
    let _ = writeln!(
        r,
        "Learning-step loads are real demon updates (`demons/arm.toml`, one thread): {:.3} ms + {:.4} us per demon. The run took {:.0} s.\n",
        s.calibration.intercept_ms, s.calibration.per_demon_us, s.seconds
    );
    let _ = writeln!(r, "## Experiment 1: emergency stop\n");
    let _ = writeln!(
        r,
        "| demons | schedule | step ms | reaction median ms | p90 ms | onset->obs ms | obs->act ms | last-10 reward | failed stops |\n|---|---|---|---|---|---|---|---|---|"
    );
    for l in &s.experiment1 {
        for x in &l.schedules {
            let _ = writeln!(
                r,
                "| {} | {} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0} | {} |",
                l.demons,
                x.schedule,
                x.learning_step_us_median / 1e3,
                x.reaction_us_median / 1e3,
                x.reaction_us_p90 / 1e3,
                x.onset_to_observe_us_median / 1e3,
                x.observe_to_act_us_median / 1e3,
                x.last10_reward_mean,
                x.failed_stops
            );
        }
    }
    let _ = writeln!(
        r,
        "\nThe paper: reactive SARSA's median reaction time was about half the learning delay, standard SARSA waited a full step more; standard's reward fell further and varied more as the delay grew.\n"
    );
    let _ = writeln!(
        r,
        "![summed reward](fig_reward.svg)\n\n![reaction time](fig_reaction.svg)\n"
    );
    let _ = writeln!(
        r,
        "## Experiment 2: impact prevention ({} demons)\n",
        s.experiment2_demons
    );
    let _ = writeln!(
        r,
        "| condition | failed stops | reaction median ms |\n|---|---|---|"
    );
    for x in &s.experiment2 {
        let _ = writeln!(
            r,
            "| {} | {} | {:.3} |",
            x.schedule,
            x.failed_stops,
            x.reaction_us_median / 1e3
        );
    }
    let _ = writeln!(
        r,
        "\nThe paper: reactive SARSA had about as many failed stops as the hard-wired control, standard SARSA more than four times as many.\n\n![failed stops](fig_failed_stops.svg)\n\n![event times](fig_event_times.svg)\n"
    );
    let _ = writeln!(r, "## Hallway World ({} demons)\n", s.hallway_demons);
    let _ = writeln!(
        r,
        "| schedule | mean reward | reaction median ms |\n|---|---|---|"
    );
    for x in &s.hallway {
        let _ = writeln!(
            r,
            "| {} | {:.3} | {:.3} |",
            x.schedule,
            x.last10_reward_mean / x.episodes.clamp(1, 10) as f64,
            x.reaction_us_median / 1e3
        );
    }
    let d = &s.direction;
    let _ = writeln!(
        r,
        "\n## The paper's direction\n\n- reactive reacts faster than standard at every load: {}\n- reactive's reward is at least standard's at every load: {}\n- standard breaks more eggs than reactive: {}",
        d.reactive_reacts_faster_at_every_load,
        d.reactive_reward_at_least_standard_at_every_load,
        d.standard_breaks_more_eggs
    );
    r
}
