//! The units a reproduction is made of, and the run directory that keeps them.
//!
//! A unit is one experiment's trial at one load, every schedule's episodes
//! interleaved in it (Experiment 2: one simulated participant). Every unit is
//! seeded by its own identity, never by what ran before it, so a run split
//! into shards deals the same onsets as one run. A finished unit is written
//! at once to `units/<id>.json` (a temporary file renamed into place), so an
//! interrupted run loses at most the unit in progress; `run.json` holds what
//! every unit of a run shares: the protocol, the seed and the calibration.
//!
//! ```text
//! DIR/run.json          the manifest
//! DIR/units/*.json      one file per finished unit
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::record::EpisodeRow;
use super::{Calibration, Protocol};
use crate::error::{Error, Result};

/// The experiments of a reproduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Experiment {
    /// Experiment 1: the emergency stop.
    Exp1,
    /// Experiment 2: impact prevention with simulated participants.
    Exp2,
    /// Hallway World: turning into the opening.
    Hallway,
}

impl Experiment {
    /// `exp1`, `exp2` or `hallway`.
    pub fn name(self) -> &'static str {
        match self {
            Experiment::Exp1 => "exp1",
            Experiment::Exp2 => "exp2",
            Experiment::Hallway => "hallway",
        }
    }
}

/// The seed of trial `trial` of `experiment` in a run seeded `seed`: the
/// same for every schedule and load, so that the orders are compared on the
/// same onsets (common random numbers), and independent of any other unit.
pub fn trial_seed(seed: u64, experiment: Experiment, trial: usize) -> u64 {
    let tag = match experiment {
        Experiment::Exp1 => 1u64,
        Experiment::Exp2 => 2,
        Experiment::Hallway => 3,
    };
    splitmix(splitmix(splitmix(seed) ^ tag) ^ trial as u64)
}

fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One unit's identity.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct UnitId {
    /// The experiment.
    pub experiment: Experiment,
    /// Index of the load in the protocol's targets.
    pub load: usize,
    /// The trial (Experiment 2: the participant).
    pub trial: usize,
}

impl fmt::Display for UnitId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}-load{}-trial{:03}",
            self.experiment.name(),
            self.load,
            self.trial
        )
    }
}

/// Every unit of `protocol`, in the order a run takes them: Experiment 1
/// load by load, trial by trial; Experiment 2's participants; Hallway World
/// load by load likewise.
pub fn units(protocol: &Protocol) -> Vec<UnitId> {
    let trials = |experiment, loads: &[usize], trials: usize| {
        loads
            .iter()
            .flat_map(move |&load| {
                (0..trials).map(move |trial| UnitId {
                    experiment,
                    load,
                    trial,
                })
            })
            .collect::<Vec<_>>()
    };
    let every: Vec<usize> = (0..protocol.targets_ms.len()).collect();
    let mut out = trials(Experiment::Exp1, &every, protocol.trials);
    out.extend(trials(
        Experiment::Exp2,
        &[protocol.impact_load],
        protocol.participants,
    ));
    out.extend(trials(
        Experiment::Hallway,
        &protocol.hallway_loads,
        protocol.hallway_trials,
    ));
    out
}

/// Shard `index` of `count` (1-based, as `--shard K/N` writes it): the units
/// whose position in [`units`] is `index - 1` modulo `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, from 1.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// The whole run.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Whether the unit at `position` of the run's order is this shard's.
    pub fn holds(&self, position: usize) -> bool {
        position % self.count == self.index - 1
    }
}

impl FromStr for Shard {
    type Err = Error;
    fn from_str(s: &str) -> Result<Shard> {
        let bad = || {
            Error::invalid(
                "shard",
                format!("'{s}' is not K/N with 1 <= K <= N (for example 2/8)"),
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = k.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What every unit of a run shares, `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The protocol.
    pub protocol: Protocol,
    /// The run's seed.
    pub seed: u64,
    /// The loads, calibrated once for every shard.
    pub calibration: Calibration,
    /// Seconds the calibration took.
    pub calibration_seconds: f64,
    /// Each load's step measured again when an unsharded run first built it,
    /// and the count it was re-picked to if that was off its target.
    #[serde(default)]
    pub rechecks: Vec<Recheck>,
}

/// A load's step measured at the start of its first unit in an unsharded run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recheck {
    /// The load's target, ms.
    pub target_ms: f64,
    /// Its calibrated count.
    pub demons: usize,
    /// That count's step measured then, ms.
    pub measured_ms: f64,
    /// The count the run used (the same if the measure was within tolerance).
    pub picked: usize,
}

/// One finished unit, `units/<id>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// Which unit.
    pub id: UnitId,
    /// Demons of its load when it began (its rows say each episode's).
    pub demons: usize,
    /// Wall-clock seconds it took.
    pub seconds: f64,
    /// Its episodes, in order.
    pub episodes: Vec<EpisodeRow>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `text` to `path` through a temporary file renamed into place, so
/// that a reader never sees half a file and a failed write leaves the old one.
pub(crate) fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).map_err(io(path))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(path)(e)
    })
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::invalid(path.display().to_string(), format!("unreadable: {e}")))
}

/// A run directory.
#[derive(Clone, Debug)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run directory at `root` (nothing is read or made yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    fn manifest_path(&self) -> PathBuf {
        self.root.join("run.json")
    }

    fn units_dir(&self) -> PathBuf {
        self.root.join("units")
    }

    /// Starts a run afresh: the manifest written, any earlier units removed.
    pub fn create(&self, manifest: &Manifest) -> Result<()> {
        let units = self.units_dir();
        if units.is_dir() {
            std::fs::remove_dir_all(&units).map_err(io(&units))?;
        }
        std::fs::create_dir_all(&units).map_err(io(&units))?;
        self.update(manifest)
    }

    /// Writes the manifest of a run in progress over the one there.
    pub fn update(&self, manifest: &Manifest) -> Result<()> {
        let text = serde_json::to_string_pretty(manifest).expect("a manifest serialises");
        write_atomic(&self.manifest_path(), &text)
    }

    /// The manifest.
    pub fn manifest(&self) -> Result<Manifest> {
        let path = self.manifest_path();
        if !path.is_file() {
            return Err(Error::invalid(
                self.root.display().to_string(),
                "holds no run (no run.json): start one without --resume, or calibrate it with --calibrate-only",
            ));
        }
        read_json(&path)
    }

    /// Writes a finished unit.
    pub fn save(&self, unit: &Unit) -> Result<()> {
        let dir = self.units_dir();
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let text = serde_json::to_string(unit).expect("a unit serialises");
        write_atomic(&dir.join(format!("{}.json", unit.id)), &text)
    }

    /// Every finished unit, by identity.
    pub fn units(&self) -> Result<BTreeMap<UnitId, Unit>> {
        let dir = self.units_dir();
        let mut out = BTreeMap::new();
        if !dir.is_dir() {
            return Ok(out);
        }
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(io(&dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        paths.sort();
        for path in paths {
            let unit: Unit = read_json(&path)?;
            out.insert(unit.id.clone(), unit);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_partition_the_units() {
        assert_eq!(
            "2/8".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 8 }
        );
        for bad in ["0/2", "3/2", "1", "a/b", "1/0", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (1..=3).map(|k| Shard { index: k, count: 3 }).collect();
        for position in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.holds(position)).count(), 1);
        }
    }

    #[test]
    fn trial_seeds_differ_by_trial_and_experiment_and_not_by_anything_else() {
        let a = trial_seed(1, Experiment::Exp1, 0);
        assert_eq!(a, trial_seed(1, Experiment::Exp1, 0));
        assert_ne!(a, trial_seed(1, Experiment::Exp1, 1));
        assert_ne!(a, trial_seed(1, Experiment::Hallway, 0));
        assert_ne!(a, trial_seed(2, Experiment::Exp1, 0));
    }
}
