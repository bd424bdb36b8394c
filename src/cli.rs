//! The command line's arguments: their definitions, parsing and validation,
//! callable in-process so that they can be tested without the binary.
//!
//! [`parse`] turns an argument vector into a [`Parsed`] command (or the text
//! of `--help` / `--version`) and checks every value with [`validate`]. Every
//! refusal is an [`Error::Argument`] naming the argument (`--steps`, an
//! unknown `--flag`, or `<COMMAND>` when the subcommand is missing or
//! unknown) and saying what is wrong with it. No value reachable from the
//! command line panics. This module runs nothing; `main.rs` does.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use clap::error::{ContextKind, ContextValue, ErrorKind};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::data::DemonSelection;
use crate::error::{Error, Result};
use crate::features::FeatureMap;
use crate::horde::WeightStore;
use crate::preset::Preset;
use crate::schedule::Schedule;

/// The `horde` command line.
#[derive(Debug, Parser)]
#[command(
    name = "horde",
    version,
    about = "A Horde of demons learning online, and what its learning step costs an agent",
    color = clap::ColorChoice::Never
)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Time the horde step on the `nexting` workload against the memory floor and the per-demon reference.
    Bench(BenchArgs),
    /// Experiment 1: the emergency stop, per schedule, with a horde as the learning step's load.
    Stop(TaskArgs),
    /// Experiment 2: impact prevention with simulated participants, hard-wired control and each schedule.
    Impact(TaskArgs),
    /// Regenerate the paper's experiments and figures on this machine (the main job).
    Reproduce(ReproduceArgs),
    /// Build one reproduction's outputs from the run directories of its shards.
    Merge(MergeArgs),
    /// Measure this machine's learning-step time against demon count and pick loads.
    Calibrate(CalibrateArgs),
    /// Learn a preset's demons on a recorded sensor log (--data) or a seeded drifting stream, with checkpoints.
    Learn(LearnArgs),
    /// Score recorded predictions against the ideal returns computed from the log.
    Evaluate(EvaluateArgs),
    /// A long run of the nexting horde with periodic checkpoint round trips.
    Soak(SoakArgs),
}

/// `horde soak`.
#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// Steps to run.
    #[arg(long, default_value_t = 100_000, allow_negative_numbers = true)]
    pub steps: u64,
    /// Demons.
    #[arg(long, default_value_t = crate::workload::DEMONS, allow_negative_numbers = true)]
    pub demons: usize,
    /// Steps between checkpoint round trips.
    #[arg(long, default_value_t = 50_000, allow_negative_numbers = true)]
    pub every: u64,
    /// Where the checkpoints go (default: the system's temporary directory).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Threads of the horde's step (default: all cores).
    #[arg(long, allow_negative_numbers = true)]
    pub threads: Option<usize>,
    /// Soak a mix of every kind of demon (off-policy TD and GTD, control,
    /// Autostep, RUPEE monitors, episode ends) instead of the nexting horde.
    #[arg(long)]
    pub mix: bool,
    /// One JSON line instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `horde learn`.
#[derive(Debug, clap::Args)]
pub struct LearnArgs {
    /// The demon preset: a file, or a built-in one (nexting, arm, weather).
    #[arg(long, default_value = "demons/nexting.toml")]
    pub demons_file: PathBuf,
    /// Demons (default: the preset's own expansion).
    #[arg(long, visible_alias = "scale", allow_negative_numbers = true)]
    pub demons: Option<usize>,
    /// Steps to learn after those a loaded checkpoint holds (default 1000);
    /// with --data, rows of the log to read (default: all that are left).
    #[arg(long, allow_negative_numbers = true)]
    pub steps: Option<u64>,
    /// A recorded sensor log (CSV, a header row naming the sensors) as the horde's input.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Write chosen demons' predictions here (CSV; needs --data).
    #[arg(long)]
    pub predictions: Option<PathBuf>,
    /// The demons whose predictions to write: ids, id ranges a..b and name patterns (`*`, `?`), comma-separated (default: all).
    #[arg(long)]
    pub predict: Option<String>,
    /// Write predictions on every K-th row of the log.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub every: u64,
    /// Continue from this checkpoint.
    #[arg(long)]
    pub load: Option<PathBuf>,
    /// Save a checkpoint here at the end.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Seed of the drifting sensor stream (without --data).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Threads of the horde's step.
    #[arg(long, allow_negative_numbers = true)]
    pub threads: Option<usize>,
}

impl LearnArgs {
    /// The demons `--predict` selects among the preset's `count` demons (all without it).
    pub fn predicted(&self, preset: &Preset, count: usize) -> Result<Vec<usize>> {
        selected("--predict", self.predict.as_deref(), preset, count)
    }
}

/// `horde evaluate`.
#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// The sensor log the predictions were made on.
    #[arg(long)]
    pub data: PathBuf,
    /// The demon preset the predictions were made with.
    #[arg(long)]
    pub demons_file: PathBuf,
    /// Demons, as `horde learn --demons` had them (default: the preset's own expansion).
    #[arg(long, visible_alias = "scale", allow_negative_numbers = true)]
    pub demons: Option<usize>,
    /// The predictions, as `horde learn --predictions` wrote them.
    #[arg(long)]
    pub predictions: PathBuf,
    /// Write the two figures (SVG) into this directory (made if missing).
    #[arg(long)]
    pub figures: Option<PathBuf>,
    /// The demons to trace in the predictions figure (at most 6): ids, ranges a..b, name patterns.
    #[arg(long)]
    pub show: Option<String>,
    /// The log rows a..b (b excluded) of the predictions figure (default: the last 500 with returns).
    #[arg(long)]
    pub window: Option<String>,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

impl EvaluateArgs {
    /// `--window` as a range of rows.
    pub fn window(&self) -> Result<Option<std::ops::Range<u64>>> {
        let Some(w) = &self.window else {
            return Ok(None);
        };
        let parsed = w.split_once("..").and_then(|(a, b)| {
            Some((a.trim().parse::<u64>().ok()?, b.trim().parse::<u64>().ok()?))
        });
        match parsed {
            Some((a, b)) if a < b => Ok(Some(a..b)),
            _ => Err(argument(
                "--window",
                format!("'{w}' is not a range of rows a..b with a < b"),
            )),
        }
    }

    /// `--show` as a selection.
    pub fn show(&self) -> Result<Option<DemonSelection>> {
        self.show
            .as_deref()
            .map(|s| {
                s.parse()
                    .map_err(|e: Error| argument("--show", e.to_string()))
            })
            .transpose()
    }
}

/// The ids `selection` (all when `None`) picks among the preset's `count` demons.
fn selected(
    flag: &str,
    selection: Option<&str>,
    preset: &Preset,
    count: usize,
) -> Result<Vec<usize>> {
    let Some(text) = selection else {
        return Ok((0..count).collect());
    };
    let names: Vec<String> = preset.demons(count).into_iter().map(|d| d.name).collect();
    text.parse::<DemonSelection>()
        .and_then(|s| s.select(&names))
        .map_err(|e| argument(flag, e.to_string()))
}

/// `horde reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// The run directory: its units, then the CSVs, summary.json, report.md and the figures.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// The paper's trial and episode counts for both experiments, at the quick loads (0 to 50 ms); about an hour.
    #[arg(long, conflicts_with = "full")]
    pub paper: bool,
    /// The paper's counts at the paper's loads (50 to 500 ms); takes many hours.
    #[arg(long)]
    pub full: bool,
    /// From when the Emergency state's time costs: its onset (the time spent in it) or its first observation.
    #[arg(long, default_value = "onset")]
    pub reward_from: String,
    /// Seed of tasks and learners.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Continue the run in --out (with the flags it was started with).
    #[arg(long)]
    pub resume: bool,
    /// Run only shard K of N of the run in --out (calibrated first with --calibrate-only).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Calibrate the loads and write --out/run.json, run no unit.
    #[arg(long, conflicts_with_all = ["resume", "shard"])]
    pub calibrate_only: bool,
    /// Keep each load's calibrated count for the whole run, rather than
    /// rebuilding its horde between rounds to hold its step at the target.
    #[arg(long)]
    pub fixed_counts: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl ReproduceArgs {
    /// The protocol the flags name.
    pub fn protocol(&self) -> Result<crate::experiment::Protocol> {
        let level = if self.full {
            "full"
        } else if self.paper {
            "paper"
        } else {
            "quick"
        };
        let reading = match self.reward_from.as_str() {
            "onset" => crate::env::RewardReading::Onset,
            "observation" => crate::env::RewardReading::Observation,
            other => {
                return Err(argument(
                    "--reward-from",
                    format!("'{other}' is neither onset nor observation"),
                ));
            }
        };
        Ok(crate::experiment::Protocol::level(level)?.with_reading(reading))
    }

    /// The shard the flags name (the whole run if none).
    pub fn shard(&self) -> Result<crate::experiment::Shard> {
        match &self.shard {
            None => Ok(crate::experiment::Shard::ALL),
            Some(s) => s
                .parse()
                .map_err(|e: Error| argument("--shard", e.to_string())),
        }
    }
}

/// `horde merge`.
#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shards' run directories (each with the same run.json).
    pub dirs: Vec<PathBuf>,
    /// Where the merged outputs go (default: the first directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `horde calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Target learning-step durations, milliseconds.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 5.0, 10.0, 25.0, 50.0], allow_negative_numbers = true)]
    pub targets: Vec<f64>,
    /// Threads of the horde's step.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub threads: usize,
    /// The demon preset (default: the built-in demons/arm.toml).
    #[arg(long)]
    pub demons_file: Option<PathBuf>,
    /// One JSON line instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `horde stop` and `horde impact`.
#[derive(Debug, clap::Args)]
pub struct TaskArgs {
    /// standard, reactive, concurrent, interruptible, or all.
    #[arg(long, default_value = "all")]
    pub schedule: String,
    /// Demons in the learning step's load.
    #[arg(
        long,
        visible_alias = "scale",
        default_value_t = 0,
        allow_negative_numbers = true
    )]
    pub demons: usize,
    /// The load's demon preset (default: the built-in demons/arm.toml).
    #[arg(long)]
    pub demons_file: Option<PathBuf>,
    /// Trials, every schedule's episodes interleaved in each (stop), or simulated participants (impact).
    #[arg(long, allow_negative_numbers = true)]
    pub trials: Option<usize>,
    /// Episodes per trial (stop) or test episodes per condition and participant (impact).
    #[arg(long, allow_negative_numbers = true)]
    pub episodes: Option<usize>,
    /// Seed of tasks and learners.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Threads of the horde's step (1: the paper's single-threaded agent).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub threads: usize,
    /// One JSON line per schedule instead of a table.
    #[arg(long)]
    pub json: bool,
}

impl TaskArgs {
    /// The schedules `--schedule` names.
    pub fn schedules(&self) -> Result<Vec<Schedule>> {
        if self.schedule == "all" {
            Ok(Schedule::ALL.to_vec())
        } else {
            self.schedule
                .split(',')
                .map(str::parse)
                .collect::<Result<Vec<_>>>()
                .map_err(|e| argument("--schedule", e.to_string()))
        }
    }

    /// The load's preset: `--demons-file`, or the built-in arm preset.
    pub fn preset(&self) -> Result<Preset> {
        match &self.demons_file {
            Some(path) => Preset::find(path),
            None => Ok(crate::experiment::arm_preset()),
        }
    }
}

/// `horde bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Number of demons.
    #[arg(long, default_value_t = crate::workload::DEMONS, allow_negative_numbers = true)]
    pub demons: usize,
    /// Steps timed after the warm-up.
    #[arg(long, default_value_t = 2000, allow_negative_numbers = true)]
    pub steps: usize,
    /// Steps run before timing.
    #[arg(long, default_value_t = 200, allow_negative_numbers = true)]
    pub warmup: usize,
    /// Worker threads (default: all cores).
    #[arg(long, allow_negative_numbers = true)]
    pub threads: Option<usize>,
    /// Seed of the sensors and thresholds.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Steps timed through the per-demon reference (0 skips it).
    #[arg(long, default_value_t = 10, allow_negative_numbers = true)]
    pub baseline_steps: usize,
    /// Trace method: `auto` (per group, exact, default), `deferred` (exact) or `direct` (exact unless --threshold > 0).
    #[arg(long, default_value = "auto")]
    pub method: String,
    /// Drop trace entries of magnitude at most this (direct method only; truncates).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub threshold: f64,
    /// The weights' store: `f32` (exact, default), `f16` (half the bytes, each
    /// write rounded stochastically), or `bf16` (emulated on f32); a 16-bit
    /// store's predictions are reported against an f32 twin's.
    #[arg(long, default_value = "f32")]
    pub store: String,
    /// One JSON line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// A table over 1,000 to 1,000,000 demons (those whose weights fit; with
    /// --store, held so, without the f32 twin).
    #[arg(long)]
    pub sweep: bool,
    /// Also time the same horde's step kept on one thread, alternating with
    /// the others in rounds of 20 ms (the speedup and one thread's bound ratio from one run).
    #[arg(long)]
    pub one_thread_too: bool,
    /// Also time the same stream learned as a recording (`Horde::step_recorded`:
    /// chunks of steps, each block taking a chunk's steps in a row), after the
    /// steps of each block of the others.
    #[arg(long)]
    pub recorded: bool,
}

/// What an argument vector asks for.
#[derive(Debug)]
pub enum Parsed {
    /// A command to run, its arguments checked.
    Run(Command),
    /// Text to print and exit successfully (`--help`, `--version`).
    Print(String),
}

/// Parses and validates `args` (the first item is the program's name).
pub fn parse<I, T>(args: I) -> Result<Parsed>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let args: Vec<OsString> = args.into_iter().map(Into::into).collect();
    let matches = match Cli::command().try_get_matches_from(&args) {
        Ok(m) => m,
        Err(e) => return from_clap(&e, &args),
    };
    let cli = Cli::from_arg_matches(&matches).map_err(|e| match from_clap(&e, &args) {
        Err(e) => e,
        Ok(_) => argument("<COMMAND>", "could not read the arguments"),
    })?;
    validate(&cli.command)?;
    Ok(Parsed::Run(cli.command))
}

fn argument(arg: impl Into<String>, why: impl Into<String>) -> Error {
    Error::Argument {
        arg: arg.into(),
        why: why.into(),
    }
}

/// clap's refusal as an [`Error::Argument`] naming the argument; help and version as text.
fn from_clap(e: &clap::Error, args: &[OsString]) -> Result<Parsed> {
    if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
        return Ok(Parsed::Print(e.render().to_string()));
    }
    let named = |kind| match e.get(kind) {
        Some(ContextValue::String(s)) => Some(s.clone()),
        Some(ContextValue::Strings(v)) => v.first().cloned(),
        _ => None,
    };
    // "--steps <STEPS>" names "--steps"; an unknown "--x=1" names "--x".
    let arg = named(ContextKind::InvalidArg)
        .map(|a| {
            let end = a.find([' ', '=']).filter(|&k| k > 0).unwrap_or(a.len());
            if a.is_empty() {
                "''".to_string()
            } else {
                a[..end].to_string()
            }
        })
        .or_else(|| named(ContextKind::InvalidSubcommand))
        .or_else(|| (e.kind() == ErrorKind::InvalidUtf8).then(|| not_utf8(args)))
        .unwrap_or_else(|| "<COMMAND>".to_string());
    let arg = whole_token(arg, args);
    let text = e.render().to_string();
    let why = match e.kind() {
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand | ErrorKind::MissingSubcommand => {
            "a command is required: bench, stop, impact, reproduce, merge, calibrate, learn, evaluate or soak (see --help)"
                .to_string()
        }
        ErrorKind::InvalidUtf8 => "is not valid UTF-8".to_string(),
        _ => text
            .lines()
            .next()
            .unwrap_or("")
            .trim_start_matches("error: ")
            .to_string(),
    };
    Err(argument(arg, why))
}

/// clap names one short flag of a cluster (`-2` of `-2.5`): name the token
/// the user wrote instead.
fn whole_token(arg: String, args: &[OsString]) -> String {
    let tokens = || args.iter().skip(1).filter_map(|t| t.to_str());
    // A positional argument (`[DIRS]...`): name the command it belongs to.
    if (arg.starts_with('[') || arg.starts_with('<'))
        && arg != "<COMMAND>"
        && let Some(command) = tokens().find(|t| !t.starts_with('-'))
    {
        return command.to_string();
    }
    if arg.starts_with('-')
        && !tokens().any(|t| t == arg || t.starts_with(&format!("{arg}=")))
        && let Some(t) = tokens().find(|t| t.starts_with(&arg))
    {
        return t.to_string();
    }
    arg
}

/// Names the first argument that is not UTF-8: the option it is the value
/// of, or the argument itself (lossily) if it is not an option's value.
fn not_utf8(args: &[OsString]) -> String {
    let k = args.iter().position(|a| a.to_str().is_none()).unwrap_or(0);
    match k.checked_sub(1).and_then(|j| args[j].to_str()) {
        Some(prev) if prev.starts_with('-') && k > 1 => prev.to_string(),
        _ => args[k].to_string_lossy().into_owned(),
    }
}

/// Checks every value of `command` that its type does not: counts at least
/// 1 where 0 means nothing, finite numbers, known names, files that exist,
/// and demon counts whose weights fit in this machine's memory.
pub fn validate(command: &Command) -> Result<()> {
    match command {
        Command::Bench(a) => {
            at_least_one("--demons", a.demons as u64)?;
            at_least_one("--steps", a.steps as u64)?;
            threads(a.threads)?;
            match a.method.as_str() {
                "auto" | "deferred" if a.threshold != 0.0 => {
                    return Err(argument(
                        "--threshold",
                        "applies to --method direct only (the other methods never truncate)",
                    ));
                }
                "auto" | "deferred" | "direct" => {}
                other => {
                    return Err(argument(
                        "--method",
                        format!("'{other}' is not a trace method (auto, deferred, direct)"),
                    ));
                }
            }
            if !(a.threshold.is_finite() && a.threshold >= 0.0) {
                return Err(argument(
                    "--threshold",
                    format!("{} must be a finite number of at least 0", a.threshold),
                ));
            }
            let store = WeightStore::parse(&a.store).map_err(|_| {
                argument(
                    "--store",
                    format!("'{}' is not a weight store (f32, bf16 or f16)", a.store),
                )
            })?;
            // A 16-bit store's weights, and an approximate horde's f32 twin
            // (the sweep sizes its own points).
            let approximate = store != WeightStore::F32 || a.threshold > 0.0;
            let twin = if approximate { 4 } else { 0 };
            fits(
                "--demons",
                nexting_features(),
                a.demons,
                store.bytes() as u64 + twin,
            )
        }
        Command::Stop(a) | Command::Impact(a) => {
            a.schedules()?;
            let preset = preset_arg("--demons-file", a.demons_file.as_deref())?;
            for (flag, n) in [("--trials", a.trials), ("--episodes", a.episodes)] {
                if let Some(n) = n {
                    at_least_one(flag, n as u64)?;
                }
            }
            at_least_one("--threads", a.threads as u64)?;
            fits("--demons", preset.tile_coder().len(), a.demons, 4)
        }
        Command::Reproduce(a) => {
            if a.out.as_os_str().is_empty() {
                return Err(argument("--out", "is empty: name a directory"));
            }
            a.protocol()?;
            a.shard()?;
            Ok(())
        }
        Command::Merge(a) => {
            if a.dirs.is_empty() {
                return Err(argument("merge", "needs the run directories to merge"));
            }
            if a.dirs
                .iter()
                .chain(&a.out)
                .any(|d| d.as_os_str().is_empty())
            {
                return Err(argument("merge", "an empty directory name"));
            }
            Ok(())
        }
        Command::Calibrate(a) => {
            if a.targets.is_empty() {
                return Err(argument("--targets", "needs at least one duration"));
            }
            if let Some(t) = a.targets.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
                return Err(argument(
                    "--targets",
                    format!("{t} is not a finite number of milliseconds of at least 0"),
                ));
            }
            at_least_one("--threads", a.threads as u64)?;
            preset_arg("--demons-file", a.demons_file.as_deref()).map(|_| ())
        }
        Command::Learn(a) => {
            let preset = preset_arg("--demons-file", Some(&a.demons_file))?;
            if let Some(n) = a.demons {
                at_least_one("--demons", n as u64)?;
            }
            threads(a.threads)?;
            if let Some(p) = &a.load {
                existing_file("--load", p)?;
            }
            if let Some(p) = &a.save {
                writable_place("--save", p)?;
            }
            match (&a.data, &a.predictions) {
                (Some(d), _) => existing_file("--data", d)?,
                (None, Some(_)) => {
                    return Err(argument(
                        "--predictions",
                        "needs --data: predictions are written on a recorded log",
                    ));
                }
                (None, None) => {}
            }
            let demons = a.demons.unwrap_or(preset.len());
            match &a.predictions {
                Some(p) => {
                    writable_place("--predictions", p)?;
                    at_least_one("--every", a.every)?;
                    a.predicted(&preset, demons)?;
                }
                None if a.predict.is_some() => {
                    return Err(argument("--predict", "applies with --predictions only"));
                }
                None if a.every != 1 => {
                    return Err(argument("--every", "applies with --predictions only"));
                }
                None => {}
            }
            fits("--demons", preset.tile_coder().len(), demons, 4)
        }
        Command::Evaluate(a) => {
            let preset = preset_arg("--demons-file", Some(&a.demons_file))?;
            if let Some(n) = a.demons {
                at_least_one("--demons", n as u64)?;
            }
            existing_file("--data", &a.data)?;
            existing_file("--predictions", &a.predictions)?;
            if let Some(d) = &a.figures
                && d.exists()
                && !d.is_dir()
            {
                return Err(argument(
                    "--figures",
                    format!("{} is not a directory", d.display()),
                ));
            }
            a.window()?;
            if a.show.is_some() {
                let count = a.demons.unwrap_or(preset.len());
                selected("--show", a.show.as_deref(), &preset, count)?;
            }
            Ok(())
        }
        Command::Soak(a) => {
            at_least_one("--steps", a.steps)?;
            at_least_one("--demons", a.demons as u64)?;
            at_least_one("--every", a.every)?;
            threads(a.threads)?;
            if let Some(p) = &a.checkpoint {
                writable_place("--checkpoint", p)?;
            }
            // The running horde and its twin.
            fits("--demons", nexting_features(), a.demons, 8)
        }
    }
}

fn at_least_one(flag: &str, n: u64) -> Result<()> {
    if n == 0 {
        Err(argument(flag, "0: must be at least 1"))
    } else {
        Ok(())
    }
}

fn threads(n: Option<usize>) -> Result<()> {
    n.map_or(Ok(()), |n| at_least_one("--threads", n as u64))
}

fn nexting_features() -> usize {
    crate::workload::tile_coder().len()
}

/// Reads and checks a preset named by `flag` (the built-in arm preset when absent).
fn preset_arg(flag: &str, path: Option<&Path>) -> Result<Preset> {
    match path {
        None => Ok(crate::experiment::arm_preset()),
        Some(p) => Preset::find(p).map_err(|e| argument(flag, e.to_string())),
    }
}

fn existing_file(flag: &str, path: &Path) -> Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(argument(flag, format!("{} is not a file", path.display()))),
        Err(e) => Err(argument(flag, format!("{}: {e}", path.display()))),
    }
}

/// A file can be written at `path`: its directory exists and it is not a directory itself.
fn writable_place(flag: &str, path: &Path) -> Result<()> {
    if path.as_os_str().is_empty() || path.is_dir() {
        return Err(argument(
            flag,
            format!("'{}' is not a file name", path.display()),
        ));
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    match dir {
        Some(d) if !d.is_dir() => Err(argument(
            flag,
            format!(
                "{}: the directory {} does not exist",
                path.display(),
                d.display()
            ),
        )),
        _ => Ok(()),
    }
}

/// Checks weights of `per_weight` bytes for each of `demons` demons and
/// `features` features fit in 80% of the memory this machine has available.
fn fits(flag: &str, features: usize, demons: usize, per_weight: u64) -> Result<()> {
    let need = (features as u64)
        .checked_mul(demons as u64)
        .and_then(|w| w.checked_mul(per_weight));
    crate::system::weights_fit(need)
        .map_err(|why| argument(flag, format!("{demons} demons need {why}")))
}
