//! The `horde` command line: parse, call the library, print.

use std::process::ExitCode;

use horde::bench::{self, BenchOptions};
use horde::cli::{Command, LearnArgs, Parsed};
use horde::experiment::{self, ImpactOptions, ScheduleSummary, StopOptions};
use horde::horde::TraceMethod;
use horde::preset::Preset;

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

fn main() -> ExitCode {
    let command = match horde::cli::parse(std::env::args_os()) {
        Ok(Parsed::Run(command)) => command,
        Ok(Parsed::Print(text)) => {
            print!("{text}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("horde: {e}\n(see horde --help)");
            return ExitCode::from(2);
        }
    };
    match run(command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("horde: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> horde::Result<()> {
    match command {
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
            opts.mix = a.mix;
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
