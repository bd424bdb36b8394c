//! Declarative demon sets: one TOML file a preset (`demons/*.toml`), read with serde.
//!
//! A preset names its sensors, the tile coding they share, and families of
//! demons. In a family, `gamma`, `lambda` and `sensor` may be lists: the
//! family expands into one demon per combination, `gamma` varying fastest,
//! then `lambda`, then `sensor`, and the whole repeated `repeat` times.
//! Scalar parameters may be drawn (`{ uniform = [lo, hi] }`) from the
//! preset's seeded generator, one draw per demon in expansion order.
//! [`Preset::demons`] with a count larger than the expansion keeps cycling
//! through it with fresh draws (that is what `--scale N` does).
//!
//! ```toml
//! name = "example"
//! seed = 1
//! sensors = ["angle", "velocity"]
//! sensor_policy = "skip"      # NaN readings skip the step (default "reject")
//!
//! [features]
//! tilings = 8
//! bias = true
//! groups = [{ sensors = "all", lo = 0.0, hi = 1.0, tiles = 12 }]
//!
//! [[demons]]
//! name = "angle at gamma {gamma}"
//! cumulant = "sensor"
//! sensor = "angle"
//! gamma = [0.0, 0.9, 0.99]
//! lambda = 0.9
//! step_size = { per_active = 0.1 }
//! ```
//!
//! Errors name the file, the line and the field. This module knows nothing
//! of learning; it only builds [`DemonSpec`]s and a [`TileCoder`].

use std::fmt::Write as _;
use std::ops::Range;
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Deserialize;
use toml::Spanned;

use crate::error::{Error, Result};
use crate::features::{Layout, TileCoder, TileCoderBuilder, TileGroup};
use crate::horde::{DemonSpec, SensorPolicy};
use crate::learn::{Answer, Learner, StepSize, Trace};
use crate::question::{Cumulant, Question};

/// The most sensors a preset may declare.
pub const MAX_SENSORS: usize = 1 << 20;
/// The most demons a preset's own expansion may have (`--demons` cycles it further).
pub const MAX_EXPANSION: usize = 1 << 20;

/// A parsed demon preset.
#[derive(Clone, Debug)]
pub struct Preset {
    /// The preset's name.
    pub name: String,
    /// Sensor names (`sensor 0`, `sensor 1`, ... when the file gives a count).
    pub sensors: Vec<String>,
    /// Whether the file names its sensors (rather than giving a count).
    pub sensors_named: bool,
    /// What the horde does with a NaN or infinite reading (`sensor_policy`,
    /// `"reject"` by default or `"skip"`).
    pub sensor_policy: SensorPolicy,
    coder: TileCoder,
    templates: Vec<Template>,
    seed: u64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default = "default_seed")]
    seed: u64,
    sensors: Spanned<Sensors>,
    #[serde(default)]
    sensor_policy: SensorPolicy,
    features: Spanned<Features>,
    demons: Vec<Spanned<Family>>,
}

fn default_seed() -> u64 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Sensors {
    Count(usize),
    Names(Vec<String>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Features {
    tilings: usize,
    #[serde(default)]
    bias: bool,
    #[serde(default)]
    layout: Layout,
    groups: Vec<Spanned<GroupSpec>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GroupSpec {
    sensors: SensorSel,
    lo: f64,
    hi: f64,
    tiles: usize,
    /// One joint group over the listed sensors instead of one group each.
    #[serde(default)]
    joint: bool,
    #[serde(default)]
    wrap: bool,
}

/// A sensor selection: an index, a name, a range "a..b", "all", or a list.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
enum SensorSel {
    Index(usize),
    Text(String),
    List(Vec<SensorSel>),
}

/// A scalar parameter: a value, a list (expands), or a draw.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
enum Param {
    Value(f64),
    List(Vec<f64>),
    Draw(Draw),
}

#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Draw {
    uniform: [f64; 2],
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
enum CumulantKind {
    Sensor,
    Above,
    Constant,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Family {
    name: String,
    cumulant: CumulantKind,
    #[serde(default)]
    sensor: Option<Spanned<SensorSel>>,
    #[serde(default)]
    threshold: Option<Spanned<Param>>,
    #[serde(default)]
    value: Option<Spanned<Param>>,
    gamma: Spanned<Param>,
    lambda: Spanned<Param>,
    step_size: Spanned<StepSizeSpec>,
    #[serde(default = "default_learner")]
    learner: Learner,
    #[serde(default = "default_repeat")]
    repeat: usize,
}

/// `{ fixed = a }` or `{ per_active = a }`, read field by field so that an
/// unknown key is named.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StepSizeSpec {
    #[serde(default)]
    fixed: Option<f64>,
    #[serde(default)]
    per_active: Option<f64>,
}

impl StepSizeSpec {
    fn step_size(self) -> std::result::Result<StepSize, &'static str> {
        match (self.fixed, self.per_active) {
            (Some(a), None) => Ok(StepSize::Fixed(a)),
            (None, Some(a)) => Ok(StepSize::PerActive(a)),
            _ => Err("give exactly one of fixed = alpha or per_active = alpha"),
        }
    }
}

fn default_learner() -> Learner {
    Learner::Td(Trace::Accumulating)
}

fn default_repeat() -> usize {
    1
}

/// A scalar resolved per demon: fixed, or drawn at instantiation.
#[derive(Clone, Copy, Debug)]
enum Scalar {
    Fixed(f64),
    Uniform(f64, f64),
}

/// One demon of the expansion, before draws.
#[derive(Clone, Debug)]
struct Template {
    name: String,
    cumulant: CumulantKind,
    sensor: usize,
    level: Scalar,
    gamma: Scalar,
    lambda: Scalar,
    step_size: StepSize,
    learner: Learner,
}

/// Where in which file: turns byte spans into "file:line".
struct Locator<'a> {
    file: &'a str,
    text: &'a str,
}

impl Locator<'_> {
    fn line(&self, span: Range<usize>) -> usize {
        self.text[..span.start.min(self.text.len())]
            .matches('\n')
            .count()
            + 1
    }

    fn error(&self, span: Range<usize>, field: &str, why: impl Into<String>) -> Error {
        Error::Preset {
            file: self.file.to_string(),
            line: self.line(span),
            field: field.to_string(),
            why: why.into(),
        }
    }
}

/// The presets built into the crate, by name, as `demons/NAME.toml` holds them:
/// `nexting` (the benchmark), `arm` (the arm's sensors, the experiments' load)
/// and `weather` (the recorded weather log in `data/`).
pub const BUILT_IN: [(&str, &str); 3] = [
    ("nexting", include_str!("../demons/nexting.toml")),
    ("arm", include_str!("../demons/arm.toml")),
    ("weather", include_str!("../demons/weather.toml")),
];

impl Preset {
    /// The built-in preset `name` (see [`BUILT_IN`]), if there is one.
    pub fn built_in(name: &str) -> Option<Preset> {
        let (_, text) = BUILT_IN.iter().find(|(n, _)| *n == name)?;
        let file = format!("demons/{name}.toml");
        Some(Preset::parse(&file, text).expect("the built-in presets are valid"))
    }

    /// The preset at `path`; where there is no file at `path` and it names a
    /// built-in preset (`nexting`, or `demons/nexting.toml` as the repository
    /// keeps it), the built-in one, so that the command line works from any
    /// directory. A file at `path` always wins.
    pub fn find(path: impl AsRef<Path>) -> Result<Preset> {
        let path = path.as_ref();
        if !path.exists() {
            let in_demons = path
                .parent()
                .is_none_or(|d| d.as_os_str().is_empty() || d == Path::new("demons"));
            let bare = path.extension().is_none_or(|e| e == "toml");
            let name = path.file_stem().and_then(|n| n.to_str());
            if let Some(preset) = name
                .filter(|_| in_demons && bare)
                .and_then(Preset::built_in)
            {
                return Ok(preset);
            }
        }
        Preset::load(path)
    }

    /// Reads and checks a preset file.
    pub fn load(path: impl AsRef<Path>) -> Result<Preset> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Preset::parse(&path.display().to_string(), &text)
    }

    /// Parses preset text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Preset> {
        let at = Locator { file, text };
        let parsed: File = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| at.line(s));
            Error::Preset {
                file: file.to_string(),
                line,
                field: String::new(),
                why: e.message().to_string(),
            }
        })?;
        let _ = &parsed.description;
        if let Sensors::Count(n) = parsed.sensors.get_ref()
            && *n > MAX_SENSORS
        {
            return Err(at.error(
                parsed.sensors.span(),
                "sensors",
                format!("{n} sensors is more than the {MAX_SENSORS} a preset may have"),
            ));
        }
        let sensors: Vec<String> = match parsed.sensors.get_ref() {
            Sensors::Count(n) => (0..*n).map(|k| format!("sensor {k}")).collect(),
            Sensors::Names(names) => names.clone(),
        };
        if sensors.is_empty() {
            return Err(at.error(
                parsed.sensors.span(),
                "sensors",
                "a preset needs at least one sensor",
            ));
        }
        let coder = build_coder(&at, &parsed.features, &sensors)?;
        let mut templates = Vec::new();
        for (k, family) in parsed.demons.iter().enumerate() {
            expand(&at, k, family, &sensors, &mut templates)?;
        }
        if templates.is_empty() {
            return Err(at.error(0..0, "demons", "a preset needs at least one demon"));
        }
        Ok(Preset {
            name: parsed.name,
            sensors_named: matches!(parsed.sensors.get_ref(), Sensors::Names(_)),
            sensor_policy: parsed.sensor_policy,
            sensors,
            coder,
            templates,
            seed: parsed.seed,
        })
    }

    /// The shared tile coder.
    pub fn tile_coder(&self) -> TileCoder {
        self.coder.clone()
    }

    /// Demons in the preset's own expansion.
    pub fn len(&self) -> usize {
        self.templates.len()
    }

    /// Whether the preset expands to no demon (never, once parsed).
    pub fn is_empty(&self) -> bool {
        self.templates.is_empty()
    }

    /// `count` demons: the expansion, cycled with fresh draws past its end.
    pub fn demons(&self, count: usize) -> Vec<DemonSpec> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(self.seed);
        let mut draw = |s: Scalar| match s {
            Scalar::Fixed(v) => v,
            Scalar::Uniform(lo, hi) => rng.random_range(lo..hi),
        };
        (0..count)
            .map(|i| {
                let t = &self.templates[i % self.templates.len()];
                let level = draw(t.level);
                let gamma = draw(t.gamma);
                let lambda = draw(t.lambda);
                let cumulant = match t.cumulant {
                    CumulantKind::Sensor => Cumulant::Sensor(t.sensor),
                    CumulantKind::Above => Cumulant::Above {
                        sensor: t.sensor,
                        threshold: level,
                    },
                    CumulantKind::Constant => Cumulant::Constant(level),
                };
                let name = fill(&t.name, |key, out| match key {
                    "sensor" => out.push_str(&self.sensors[t.sensor]),
                    "threshold" => write!(out, "{level:.3}").expect("a String takes it"),
                    "value" => write!(out, "{level}").expect("a String takes it"),
                    "gamma" => write!(out, "{gamma}").expect("a String takes it"),
                    "lambda" => write!(out, "{lambda}").expect("a String takes it"),
                    _ => write!(out, "{{{key}}}").expect("a String takes it"),
                });
                DemonSpec::new(
                    name,
                    Question::new(cumulant, gamma),
                    Answer::td(lambda, t.step_size).with_learner(t.learner),
                )
            })
            .collect()
    }
}

/// `template` with each `{key}` written out by `value` (in one pass: a
/// preset names hundreds of thousands of demons).
fn fill(template: &str, mut value: impl FnMut(&str, &mut String)) -> String {
    let mut out = String::with_capacity(template.len() + 16);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        match rest[open..].find('}') {
            Some(close) => {
                value(&rest[open + 1..open + close], &mut out);
                rest = &rest[open + close + 1..];
            }
            None => {
                rest = &rest[open..];
                break;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Resolves a sensor selection to indices.
fn sensor_indices(
    at: &Locator<'_>,
    span: Range<usize>,
    field: &str,
    sel: &SensorSel,
    names: &[String],
) -> Result<Vec<usize>> {
    let n = names.len();
    let bad = |why: String| at.error(span.clone(), field, why);
    match sel {
        SensorSel::Index(k) if *k < n => Ok(vec![*k]),
        SensorSel::Index(k) => Err(bad(format!("sensor {k} does not exist ({n} sensors)"))),
        SensorSel::Text(t) if t == "all" => Ok((0..n).collect()),
        SensorSel::Text(t) => {
            if let Some(k) = names.iter().position(|s| s == t) {
                return Ok(vec![k]);
            }
            let Some((a, b)) = t.split_once("..") else {
                return Err(bad(format!(
                    "'{t}' is neither a sensor name nor a range a..b"
                )));
            };
            let (Ok(a), Ok(b)) = (a.trim().parse::<usize>(), b.trim().parse::<usize>()) else {
                return Err(bad(format!("'{t}' is not a range of sensor indices")));
            };
            if a >= b || b > n {
                return Err(bad(format!(
                    "range {a}..{b} is empty or past the {n} sensors"
                )));
            }
            Ok((a..b).collect())
        }
        SensorSel::List(items) => {
            let mut out = Vec::new();
            for item in items {
                out.extend(sensor_indices(at, span.clone(), field, item, names)?);
            }
            Ok(out)
        }
    }
}

fn build_coder(
    at: &Locator<'_>,
    features: &Spanned<Features>,
    names: &[String],
) -> Result<TileCoder> {
    let f = features.get_ref();
    let mut b = TileCoderBuilder::new(names.len(), f.tilings)
        .bias(f.bias)
        .layout(f.layout);
    for (k, g) in f.groups.iter().enumerate() {
        let field = format!("features.groups[{k}].sensors");
        let spec = g.get_ref();
        let sensors = sensor_indices(at, g.span(), &field, &spec.sensors, names)?;
        let mut groups = Vec::new();
        if spec.joint {
            let inputs: Vec<_> = sensors
                .iter()
                .map(|&s| (s, spec.lo, spec.hi, spec.tiles))
                .collect();
            groups.push(TileGroup::joint(&inputs));
        } else {
            groups.extend(
                sensors
                    .iter()
                    .map(|&s| TileGroup::single(s, spec.lo, spec.hi, spec.tiles)),
            );
        }
        for mut group in groups {
            if spec.wrap {
                for p in 0..group.len() {
                    group = group.wrapping(p);
                }
            }
            b = b.group(group);
        }
    }
    b.build()
        .map_err(|e| at.error(features.span(), "features", e.to_string()))
}

/// The values a list-valued parameter expands to.
fn scalars(at: &Locator<'_>, p: &Spanned<Param>, field: &str, unit: bool) -> Result<Vec<Scalar>> {
    let check = |v: f64| -> Result<f64> {
        if !v.is_finite() {
            return Err(at.error(p.span(), field, format!("{v} is not finite")));
        }
        if unit && !(0.0..=1.0).contains(&v) {
            return Err(at.error(p.span(), field, format!("{v} is outside [0, 1]")));
        }
        Ok(v)
    };
    match p.get_ref() {
        Param::Value(v) => Ok(vec![Scalar::Fixed(check(*v)?)]),
        Param::List(vs) if vs.is_empty() => Err(at.error(p.span(), field, "the list is empty")),
        Param::List(vs) => vs.iter().map(|&v| Ok(Scalar::Fixed(check(v)?))).collect(),
        Param::Draw(Draw { uniform: [lo, hi] }) => {
            check(*lo)?;
            check(*hi)?;
            if lo < hi {
                Ok(vec![Scalar::Uniform(*lo, *hi)])
            } else {
                Err(at.error(
                    p.span(),
                    field,
                    format!("uniform range [{lo}, {hi}] is empty"),
                ))
            }
        }
    }
}

fn expand(
    at: &Locator<'_>,
    k: usize,
    family: &Spanned<Family>,
    names: &[String],
    out: &mut Vec<Template>,
) -> Result<()> {
    let f = family.get_ref();
    let field = |name: &str| format!("demons[{k}].{name}");
    let gammas = scalars(at, &f.gamma, &field("gamma"), true)?;
    let lambdas = scalars(at, &f.lambda, &field("lambda"), true)?;
    let step_size = f
        .step_size
        .get_ref()
        .step_size()
        .map_err(|why| at.error(f.step_size.span(), &field("step_size"), why))?;
    step_size
        .validate(&field("step_size"))
        .map_err(|e| at.error(f.step_size.span(), &field("step_size"), e.to_string()))?;
    let sensors = match (&f.sensor, f.cumulant) {
        (Some(s), _) => sensor_indices(at, s.span(), &field("sensor"), s.get_ref(), names)?,
        (None, CumulantKind::Constant) => vec![0],
        (None, _) => {
            return Err(at.error(
                family.span(),
                &field("sensor"),
                "this cumulant needs a sensor",
            ));
        }
    };
    let level = match (f.cumulant, &f.threshold, &f.value) {
        (CumulantKind::Above, Some(t), None) => one_scalar(at, t, &field("threshold"))?,
        (CumulantKind::Constant, None, Some(v)) => one_scalar(at, v, &field("value"))?,
        (CumulantKind::Sensor, None, None) => Scalar::Fixed(0.0),
        (CumulantKind::Above, _, _) => {
            return Err(at.error(
                family.span(),
                &field("threshold"),
                "cumulant 'above' needs a threshold (and no value)",
            ));
        }
        (CumulantKind::Constant, _, _) => {
            return Err(at.error(
                family.span(),
                &field("value"),
                "cumulant 'constant' needs a value (and no threshold)",
            ));
        }
        (CumulantKind::Sensor, _, _) => {
            return Err(at.error(
                family.span(),
                &field("cumulant"),
                "cumulant 'sensor' takes neither threshold nor value",
            ));
        }
    };
    if f.repeat == 0 {
        return Err(at.error(family.span(), &field("repeat"), "must be at least 1"));
    }
    let size = f
        .repeat
        .checked_mul(sensors.len())
        .and_then(|n| n.checked_mul(lambdas.len()))
        .and_then(|n| n.checked_mul(gammas.len()))
        .and_then(|n| n.checked_add(out.len()));
    if size.is_none_or(|n| n > MAX_EXPANSION) {
        return Err(at.error(
            family.span(),
            &field("repeat"),
            format!(
                "the preset would expand to more than {MAX_EXPANSION} demons; use --demons to scale a smaller one"
            ),
        ));
    }
    for _ in 0..f.repeat {
        for &sensor in &sensors {
            for &lambda in &lambdas {
                for &gamma in &gammas {
                    out.push(Template {
                        name: f.name.clone(),
                        cumulant: f.cumulant,
                        sensor,
                        level,
                        gamma,
                        lambda,
                        step_size,
                        learner: f.learner,
                    });
                }
            }
        }
    }
    Ok(())
}

/// A parameter that must not be a list.
fn one_scalar(at: &Locator<'_>, p: &Spanned<Param>, field: &str) -> Result<Scalar> {
    let v = scalars(at, p, field, false)?;
    match v.as_slice() {
        [s] if !matches!(p.get_ref(), Param::List(_)) => Ok(*s),
        _ => Err(at.error(p.span(), field, "takes one value or a draw, not a list")),
    }
}

#[cfg(test)]
mod tests {
    use super::fill;

    #[test]
    fn a_name_template_fills_its_keys_and_keeps_what_it_cannot() {
        let value = |key: &str, out: &mut String| match key {
            "sensor" => out.push_str("angle"),
            "gamma" => out.push_str("0.9"),
            _ => {
                out.push('{');
                out.push_str(key);
                out.push('}');
            }
        };
        assert_eq!(
            fill("{sensor} at gamma {gamma}", value),
            "angle at gamma 0.9"
        );
        assert_eq!(fill("no keys", value), "no keys");
        assert_eq!(fill("{other} {sensor}", value), "{other} angle");
        assert_eq!(fill("{sensor} {gamma", value), "angle {gamma");
        assert_eq!(fill("{gamma}{gamma}", value), "0.90.9");
    }
}
