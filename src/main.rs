//! The `horde` command line: parse, call the library, print.

use std::process::ExitCode;

use horde::bench::{self, BenchOptions};
use horde::cli::{Command, EvaluateArgs, LearnArgs, Parsed};
use horde::data::{EvaluationOptions, LogColumns, PredictionReader, PredictionWriter, SensorLog};
use horde::experiment::{self, ImpactOptions, ScheduleSummary, StopOptions};
use horde::horde::{DemonId, TraceMethod};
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

    fn unit_done(&mut self, id: &experiment::UnitId) -> std::ops::ControlFlow<()> {
        // Without a terminal (a batch job's log) a line per unit shows progress.
        if self.bar.is_none() && !self.quiet {
            eprintln!("unit {id} done");
        }
        std::ops::ControlFlow::Continue(())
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
        "scored reward",
        "failed"
    );
    for r in rows {
        println!(
            "{:<14} {:>7} {:>8} {:>12.3} {:>12.3} {:>12.3} {:>12.3} {:>12.3} {:>14.0} {:>7}",
            r.schedule,
            r.demons,
            r.episodes,
            r.step_ms,
            r.reaction_median_ms,
            r.reaction_p90_ms,
            r.onset_to_observe_ms,
            r.observe_to_act_ms,
            r.scored_reward_mean,
            r.failed_stops
        );
    }
}

fn print_reproduction(out: &std::path::Path, summary: &experiment::Summary) {
    let d = &summary.direction;
    println!(
        "wrote {}: exp1_episodes.csv, exp2_episodes.csv, hallway_episodes.csv, summary.json, report.md, 5 figures (protocol {}, {} units, {:.0} s of computing)",
        out.display(),
        summary.protocol.name,
        summary.units,
        summary.seconds
    );
    println!(
        "reactive reacts faster at every load: {}; reactive's reward at least standard's: {}; standard breaks more eggs: {}; reactive takes the opening at least as often: {}",
        d.reactive_reacts_faster_at_every_load,
        d.reactive_reward_at_least_standard_at_every_load,
        d.standard_breaks_more_eggs,
        d.reactive_takes_the_opening_at_least_as_often
    );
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
                store: horde::horde::WeightStore::parse(&a.store)?,
                one_thread_too: a.one_thread_too,
                recorded: a.recorded,
                twin: true,
            };
            if a.sweep {
                let sweep = bench::sweep(&opts)?;
                if a.json {
                    println!(
                        "{}",
                        serde_json::to_string(&sweep).expect("a sweep serialises")
                    );
                } else {
                    print!("{}", bench::sweep_table(&sweep));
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
            let mut opts = experiment::ReproduceOptions::new(&a.out, a.protocol()?);
            opts.seed = a.seed;
            opts.resume = a.resume;
            opts.shard = a.shard()?;
            opts.calibrate_only = a.calibrate_only;
            opts.hold = !a.fixed_counts;
            let mut bars = Bars {
                bar: None,
                quiet: a.quiet,
            };
            let outcome = experiment::reproduce(&opts, &mut bars)?;
            experiment::Progress::phase(&mut bars, "", 0);
            match outcome {
                experiment::Outcome::Complete(summary) => print_reproduction(&a.out, &summary),
                experiment::Outcome::Partial { done, total } => println!(
                    "{}: {done} of {total} units done; run the other shards (or --resume), then `horde merge`",
                    a.out.display()
                ),
                experiment::Outcome::Calibrated => println!(
                    "wrote {}: the run's loads; now run its shards with --resume --shard K/N",
                    a.out.join("run.json").display()
                ),
            }
            Ok(())
        }
        Command::Merge(a) => {
            let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
            let summary = experiment::merge(&a.dirs, &out)?;
            print_reproduction(&out, &summary);
            Ok(())
        }
        Command::Calibrate(a) => {
            let preset = match &a.demons_file {
                Some(p) => Preset::find(p)?,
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
        Command::Evaluate(a) => evaluate(&a),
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

/// `horde learn`: on a recorded log (`--data`), or on the drifting stream,
/// a pure function of the seed and the step, so that a run resumed from a
/// checkpoint sees exactly what an uninterrupted run saw.
fn learn(a: &LearnArgs) -> horde::Result<()> {
    let preset = Preset::find(&a.demons_file)?;
    let count = a.demons.unwrap_or(preset.len());
    let mut b = horde::Horde::builder(preset.tile_coder()).sensor_policy(preset.sensor_policy);
    if let Some(t) = a.threads {
        b = b.threads(t);
    }
    for spec in preset.demons(count) {
        b.add(spec)?;
    }
    let mut h = b.build()?;
    if let Some(path) = &a.load {
        h.load_checkpoint(path)?;
    }
    let before = h.steps();
    let t = std::time::Instant::now();
    let done = match &a.data {
        Some(path) => format!(
            "{} rows of {}",
            learn_log(a, &preset, count, &mut h, path)?,
            path.display()
        ),
        None => {
            let steps = a.steps.unwrap_or(1000);
            let mut stream = horde::workload::Drift::new(h.feature_map().sensors(), a.seed);
            if a.load.is_some() {
                stream.skip(h.steps());
            } else {
                h.start(stream.values())?;
            }
            for _ in 0..steps {
                h.step(stream.step(), false)?;
            }
            format!("{steps} now")
        }
    };
    let secs = t.elapsed().as_secs_f64();
    let p = h.predictions();
    let mean = p.iter().sum::<f64>() / p.len().max(1) as f64;
    println!(
        "{} demons, {} steps in all ({done}, {:.0} steps/s); {} observations skipped; mean prediction {mean:.4}; {} non-finite",
        h.len(),
        h.steps(),
        (h.steps() - before) as f64 / secs.max(1e-9),
        h.skipped_observations(),
        h.nonfinite().len()
    );
    if let Some(path) = &a.save {
        h.save_checkpoint(path)?;
        println!("saved {}", path.display());
    }
    Ok(())
}

/// Feeds the log at `path` to `h`, writing predictions if asked, with a
/// progress bar when stderr is a terminal; returns the rows taken in.
fn learn_log(
    a: &LearnArgs,
    preset: &Preset,
    count: usize,
    h: &mut horde::Horde,
    path: &std::path::Path,
) -> horde::Result<u64> {
    let mut log = SensorLog::open(path, &LogColumns::of(preset))?;
    let mut writer = match &a.predictions {
        Some(out) => {
            let ids = a
                .predicted(preset, count)?
                .into_iter()
                .map(|k| {
                    h.id(k).ok_or_else(|| {
                        horde::Error::invalid("--predict", format!("demon {k} does not exist"))
                    })
                })
                .collect::<horde::Result<Vec<DemonId>>>()?;
            Some((
                out,
                PredictionWriter::create(out, h, &ids, a.every)?,
                ids.len(),
            ))
        }
        None => None,
    };
    let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
        let bar = indicatif::ProgressBar::new(log.len_bytes().unwrap_or(0));
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{msg} [{wide_bar}] {bytes}/{total_bytes} (eta {eta})",
        ) {
            bar.set_style(style);
        }
        bar.set_message(path.display().to_string());
        bar
    });
    let taken = horde::data::learn_from_log(h, &mut log, a.steps, |v, row| {
        if let Some((_, w, _)) = &mut writer {
            w.record(row, v)?;
        }
        if let Some(bar) = &bar {
            bar.set_position(row.bytes_read);
        }
        Ok(())
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    let taken = taken?;
    if let Some((out, w, demons)) = writer {
        let written = w.rows();
        w.finish()?;
        println!(
            "wrote the predictions of {demons} demons on {written} rows to {}",
            out.display()
        );
    }
    Ok(taken)
}

/// `horde evaluate`: streams the log and the predictions, prints the scores, draws the figures.
fn evaluate(a: &EvaluateArgs) -> horde::Result<()> {
    let preset = Preset::find(&a.demons_file)?;
    let specs = preset.demons(a.demons.unwrap_or(preset.len()));
    let mut log = SensorLog::open(&a.data, &LogColumns::of(&preset))?;
    let mut predictions = PredictionReader::open(&a.predictions)?;
    let options = EvaluationOptions {
        show: a.show()?,
        window: a.window()?,
        ..EvaluationOptions::default()
    };
    let e = horde::data::evaluate(&specs, &mut log, &mut predictions, &options)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&e).expect("an evaluation serialises")
        );
    } else {
        print!("{}", e.table());
    }
    if let Some(dir) = &a.figures {
        std::fs::create_dir_all(dir).map_err(|source| horde::Error::Io {
            path: dir.clone(),
            source,
        })?;
        let [traces, error] = horde::experiment::figures::evaluation_figures(dir, &e)?;
        if !a.json {
            println!("wrote {} and {}", traces.display(), error.display());
        }
    }
    Ok(())
}
