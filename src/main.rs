//! The `horde` command line: parse, call the library, print.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use horde::bench::{self, BenchOptions};
use horde::experiment::{self, ImpactOptions, ScheduleSummary, StopOptions};
use horde::horde::TraceMethod;
use horde::preset::Preset;
use horde::schedule::Schedule;

#[derive(Parser)]
#[command(
    name = "horde",
    version,
    about = "A Horde of demons learning online, and what its learning step costs an agent"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time the horde step on the `nexting` workload against the memory floor and the per-demon reference.
    Bench(BenchArgs),
    /// Experiment 1: the emergency stop, per schedule, with a horde as the learning step's load.
    Stop(TaskArgs),
    /// Experiment 2: impact prevention with simulated participants, hard-wired control and each schedule.
    Impact(TaskArgs),
    /// Regenerate the paper's experiments and figures on this machine (the main job).
    Reproduce(ReproduceArgs),
    /// Measure this machine's learning-step time against demon count and pick loads.
    Calibrate(CalibrateArgs),
    /// Learn a preset's demons on a seeded drifting sensor stream, with checkpoints.
    Learn(LearnArgs),
    /// A long run of the nexting horde with periodic checkpoint round trips.
    Soak(SoakArgs),
}

#[derive(clap::Args)]
struct SoakArgs {
    /// Steps to run.
    #[arg(long, default_value_t = 100_000)]
    steps: u64,
    /// Demons.
    #[arg(long, default_value_t = horde::workload::DEMONS)]
    demons: usize,
    /// Steps between checkpoint round trips.
    #[arg(long, default_value_t = 50_000)]
    every: u64,
    /// Where the checkpoints go (default: the system's temporary directory).
    #[arg(long)]
    checkpoint: Option<std::path::PathBuf>,
    /// Threads of the horde's step (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// One JSON line instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct LearnArgs {
    /// The demon preset.
    #[arg(long, default_value = "demons/nexting.toml")]
    demons_file: std::path::PathBuf,
    /// Demons (default: the preset's own expansion).
    #[arg(long, visible_alias = "scale")]
    demons: Option<usize>,
    /// Steps to learn (after those a loaded checkpoint already holds).
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    /// Continue from this checkpoint.
    #[arg(long)]
    load: Option<std::path::PathBuf>,
    /// Save a checkpoint here at the end.
    #[arg(long)]
    save: Option<std::path::PathBuf>,
    /// Seed of the sensor stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads of the horde's step.
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(clap::Args)]
struct ReproduceArgs {
    /// Directory for the CSVs, summary.json, report.md and the figures.
    #[arg(long, default_value = "results")]
    out: std::path::PathBuf,
    /// The paper's loads (50 to 500 ms) and full protocol; takes hours.
    #[arg(long)]
    full: bool,
    /// Seed of tasks and learners.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// Target learning-step durations, milliseconds.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 5.0, 10.0, 25.0, 50.0])]
    targets: Vec<f64>,
    /// Threads of the horde's step.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// The demon preset (default: the built-in demons/arm.toml).
    #[arg(long)]
    demons_file: Option<std::path::PathBuf>,
    /// One JSON line instead of a table.
    #[arg(long)]
    json: bool,
}

/// Progress bars on stderr, drawn only when stderr is a terminal.
struct Bars {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
}

impl experiment::Progress for Bars {
    fn phase(&mut self, name: &str, total: u64) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        if self.quiet || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            return;
        }
        let bar = indicatif::ProgressBar::new(total);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{msg:30} [{bar:40}] {pos}/{len} episodes, {elapsed} (eta {eta})",
        ) {
            bar.set_style(style);
        }
        bar.set_message(name.to_string());
        self.bar = Some(bar);
    }

    fn tick(&mut self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }
}

#[derive(clap::Args)]
struct TaskArgs {
    /// standard, reactive, concurrent, interruptible, or all.
    #[arg(long, default_value = "all")]
    schedule: String,
    /// Demons in the learning step's load.
    #[arg(long, visible_alias = "scale", default_value_t = 0)]
    demons: usize,
    /// The load's demon preset (default: the built-in demons/arm.toml).
    #[arg(long)]
    demons_file: Option<std::path::PathBuf>,
    /// Trials per schedule (stop) or simulated participants (impact).
    #[arg(long)]
    trials: Option<usize>,
    /// Episodes per trial (stop) or test episodes per condition and participant (impact).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of tasks and learners.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads of the horde's step (1: the paper's single-threaded agent).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// One JSON line per schedule instead of a table.
    #[arg(long)]
    json: bool,
}

impl TaskArgs {
    fn schedules(&self) -> horde::Result<Vec<Schedule>> {
        if self.schedule == "all" {
            Ok(Schedule::ALL.to_vec())
        } else {
            self.schedule.split(',').map(str::parse).collect()
        }
    }

    fn preset(&self) -> horde::Result<Preset> {
        match &self.demons_file {
            Some(path) => Preset::load(path),
            None => Ok(experiment::arm_preset()),
        }
    }
}

fn print_summaries(rows: &[ScheduleSummary], json: bool) {
    if json {
        for r in rows {
            println!(
                "{}",
                serde_json::to_string(r).expect("a summary serialises")
            );
        }
        return;
    }
    println!(
        "{:<14} {:>7} {:>8} {:>12} {:>12} {:>12} {:>12} {:>12} {:>14} {:>7}",
        "schedule",
        "demons",
        "episodes",
        "step ms",
        "react ms",
        "react p90",
        "onset->obs",
        "obs->act",
        "last10 reward",
        "failed"
    );
    for r in rows {
        println!(
            "{:<14} {:>7} {:>8} {:>12.3} {:>12.3} {:>12.3} {:>12.3} {:>12.3} {:>14.0} {:>7}",
            r.schedule,
            r.demons,
            r.episodes,
            r.learning_step_us_median / 1e3,
            r.reaction_us_median / 1e3,
            r.reaction_us_p90 / 1e3,
            r.onset_to_observe_us_median / 1e3,
            r.observe_to_act_us_median / 1e3,
            r.last10_reward_mean,
            r.failed_stops
        );
    }
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Number of demons.
    #[arg(long, default_value_t = horde::workload::DEMONS)]
    demons: usize,
    /// Steps timed after the warm-up.
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Steps run before timing.
    #[arg(long, default_value_t = 200)]
    warmup: usize,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Seed of the sensors and thresholds.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Steps timed through the per-demon reference (0 skips it).
    #[arg(long, default_value_t = 10)]
    baseline_steps: usize,
    /// Trace method: `auto` (per group, exact, default), `deferred` (exact) or `direct` (exact unless --threshold > 0).
    #[arg(long, default_value = "auto")]
    method: String,
    /// Drop trace entries of magnitude at most this (direct method only; truncates).
    #[arg(long, default_value_t = 0.0)]
    threshold: f64,
    /// One JSON line instead of a table.
    #[arg(long)]
    json: bool,
    /// A table over 1,000, 10,000, 100,000 and 400,000 demons (or the largest that fits).
    #[arg(long)]
    sweep: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("horde: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> horde::Result<()> {
    match cli.command {
        Command::Bench(a) => {
            let method = match a.method.as_str() {
                "auto" => TraceMethod::Auto,
                "deferred" => TraceMethod::DEFERRED,
                "direct" => TraceMethod::Direct {
                    threshold: a.threshold,
                },
                other => {
                    return Err(horde::Error::invalid(
                        "--method",
                        format!("'{other}' is not a trace method (auto, deferred, direct)"),
                    ));
                }
            };
            let opts = BenchOptions {
                demons: a.demons,
                steps: a.steps,
                warmup: a.warmup,
                threads: a.threads.unwrap_or(BenchOptions::default().threads),
                seed: a.seed,
                baseline_steps: a.baseline_steps,
                method,
            };
            if a.sweep {
                let rows = bench::sweep(&opts)?;
                if a.json {
                    for r in &rows {
                        println!("{}", serde_json::to_string(r).expect("a row serialises"));
                    }
                } else {
                    print!("{}", bench::sweep_table(&rows));
                }
                return Ok(());
            }
            let report = bench::run(&opts)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("a report serialises")
                );
            } else {
                print!("{}", report.table());
            }
            Ok(())
        }
        Command::Stop(a) => {
            let mut opts = StopOptions::new(a.demons, a.preset()?);
            opts.schedules = a.schedules()?;
            opts.trials = a.trials.unwrap_or(opts.trials);
            opts.episodes = a.episodes.unwrap_or(opts.episodes);
            opts.seed = a.seed;
            opts.threads = a.threads;
            let run = experiment::run_stop(&opts, |_, _| {})?;
            print_summaries(&run.summaries, a.json);
            Ok(())
        }
        Command::Reproduce(a) => {
            let opts = experiment::ReproduceOptions {
                out: a.out.clone(),
                full: a.full,
                seed: a.seed,
            };
            let mut bars = Bars {
                bar: None,
                quiet: a.quiet,
            };
            let summary = experiment::reproduce(&opts, &mut bars)?;
            experiment::Progress::phase(&mut bars, "", 0);
            let d = &summary.direction;
            println!(
                "wrote {}: exp1_episodes.csv, exp2_episodes.csv, hallway_episodes.csv, summary.json, report.md, 4 figures ({:.0} s)",
                a.out.display(),
                summary.seconds
            );
            println!(
                "reactive reacts faster at every load: {}; reactive's reward at least standard's: {}; standard breaks more eggs: {}",
                d.reactive_reacts_faster_at_every_load,
                d.reactive_reward_at_least_standard_at_every_load,
                d.standard_breaks_more_eggs
            );
            Ok(())
        }
        Command::Calibrate(a) => {
            let preset = match &a.demons_file {
                Some(p) => Preset::load(p)?,
                None => experiment::arm_preset(),
            };
            let c = experiment::calibrate(&preset, &a.targets, a.threads)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string(&c).expect("a calibration serialises")
                );
            } else {
                for m in &c.measured {
                    println!(
                        "measured {:>8} demons: {:8.3} ms a step",
                        m.demons, m.step_ms
                    );
                }
                println!(
                    "step = {:.3} ms + {:.4} us per demon ({} thread(s))",
                    c.intercept_ms, c.per_demon_us, c.threads
                );
                for l in &c.loads {
                    println!(
                        "target {:>6.1} ms: {:>9} demons, {:.2} GiB of weights",
                        l.target_ms,
                        l.demons,
                        l.weight_bytes as f64 / (1u64 << 30) as f64
                    );
                }
            }
            Ok(())
        }
        Command::Learn(a) => learn(&a),
        Command::Soak(a) => {
            let mut opts = horde::soak::SoakOptions::new(a.steps, a.every);
            opts.demons = a.demons;
            opts.threads = a.threads.unwrap_or(opts.threads);
            if let Some(p) = &a.checkpoint {
                opts.checkpoint = p.clone();
            }
            let report = horde::soak::soak(&opts)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string(&report).expect("a report serialises")
                );
            } else {
                println!("{}", report.line());
            }
            Ok(())
        }
        Command::Impact(a) => {
            let mut opts = ImpactOptions::new(a.demons, a.preset()?);
            if a.schedule != "all" {
                opts.schedules = a.schedules()?;
            }
            opts.participants = a.trials.unwrap_or(opts.participants);
            opts.episodes = a.episodes.unwrap_or(opts.episodes);
            opts.seed = a.seed;
            opts.threads = a.threads;
            let run = experiment::run_impact(&opts, |_, _| {})?;
            print_summaries(&run.summaries, a.json);
            Ok(())
        }
    }
}

/// `horde learn`: the stream is a pure function of the seed and the step, so
/// a run resumed from a checkpoint sees exactly what an uninterrupted run saw.
fn learn(a: &LearnArgs) -> horde::Result<()> {
    let preset = Preset::load(&a.demons_file)?;
    let count = a.demons.unwrap_or(preset.len());
    let mut b = horde::Horde::builder(preset.tile_coder());
    if let Some(t) = a.threads {
        b = b.threads(t);
    }
    for spec in preset.demons(count) {
        b.add(spec)?;
    }
    let mut h = b.build()?;
    let mut stream = horde::workload::Drift::new(h.feature_map().sensors(), a.seed);
    if let Some(path) = &a.load {
        h.load_checkpoint(path)?;
        stream.skip(h.steps());
    } else {
        h.start(stream.values())?;
    }
    let t = std::time::Instant::now();
    for _ in 0..a.steps {
        h.step(stream.step(), false)?;
    }
    let secs = t.elapsed().as_secs_f64();
    let p = h.predictions();
    let mean = p.iter().sum::<f64>() / p.len().max(1) as f64;
    println!(
        "{} demons, {} steps in all ({} now, {:.0} steps/s); mean prediction {mean:.4}; {} non-finite",
        h.len(),
        h.steps(),
        a.steps,
        a.steps as f64 / secs.max(1e-9),
        h.nonfinite().len()
    );
    if let Some(path) = &a.save {
        h.save_checkpoint(path)?;
        println!("saved {}", path.display());
    }
    Ok(())
}
