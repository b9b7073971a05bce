//! `hil sweep`: many `hil sim` flights over a grid of configuration values, on every core, and
//! the margins of a key found by bisection.
//!
//! A grid is the product of `--vary KEY=V1,V2,…` (or `KEY=A:B:N`, N values from A to B) lists
//! over dotted configuration keys (`disturbance.mass_scale`, `disturbance.force[0]`, an array
//! key without an index sets every element), for every law. Each point is the base
//! configuration (the `--config` file, or the defaults) with those keys set, parsed and checked
//! as a `--config` file is, then flown by [`crate::sim::run`] exactly as `hil sim` flies it.
//! Every point is checked before the first flight, so a bad value is refused at once with its
//! key named. The flights are deterministic (the gusts and the noise are seeded), so the
//! results do not depend on how many threads fly them or in which order.
//!
//! ```
//! use hil::sweep::{Axis, Base, Sweep};
//! use hil_controller::{LawKind, Reference};
//! use hil::sim::Timing;
//!
//! let sweep = Sweep {
//!     laws: vec![LawKind::Lqr, LawKind::Lqi],
//!     axes: vec![Axis::parse("disturbance.mass_scale=1.2").unwrap()],
//!     reference: Reference::paper(),
//!     timing: Timing::new(1000.0, 1000.0, 60.0).unwrap(),
//!     seed: None,
//!     base: Base::defaults(),
//! };
//! let runs = sweep.run(2, &|| {}).unwrap();
//! // lqr sags by 0.2·m·g / K_z = 1.962 m; lqi integrates the sag away.
//! assert!((runs[0].final_position_error_m - 1.962).abs() < 1e-3);
//! assert!(runs[1].final_position_error_m < 1e-6);
//! ```

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use hil_controller::{LawKind, Reference};
use serde::Serialize;
use thiserror::Error;
use toml::{Table, Value};

use crate::config::{Config, ConfigLoadError};
use crate::sim::{self, Flight, Timing};

/// The example configuration: every key with its default, the nominal values of the keys a
/// file leaves out (an indexed key needs its whole array).
const EXAMPLE: &str = include_str!("../configs/example.toml");
/// Most values of one `--vary` range.
pub const MAX_RANGE_VALUES: u64 = 10_000;
/// Most flights of one sweep.
pub const MAX_RUNS: usize = 1_000_000;

#[derive(Debug, Error)]
pub enum SweepError {
    #[error("{arg}: {why}")]
    Bad { arg: String, why: String },
    #[error(transparent)]
    Config(#[from] ConfigLoadError),
}

fn bad(arg: &str, why: impl Into<String>) -> SweepError {
    SweepError::Bad {
        arg: arg.to_owned(),
        why: why.into(),
    }
}

/// One `--vary KEY=…`: a dotted key and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<Value>,
}

impl Axis {
    /// `KEY=V1,V2,…` or `KEY=A:B:N`. Numbers that are whole are written as TOML integers (a
    /// float key takes them as well), others as floats, and anything else as a string
    /// (`fl.design=table,lqr`); the configuration then says what the key takes.
    pub fn parse(s: &str) -> Result<Self, SweepError> {
        let arg = format!("--vary {s}");
        let (key, spec) = s
            .split_once('=')
            .ok_or_else(|| bad(&arg, "expected KEY=V1,V2,… or KEY=A:B:N"))?;
        check_key(&arg, key)?;
        let values = if spec.contains(':') {
            range(&arg, spec)?
        } else {
            spec.split(',')
                .map(|v| {
                    let v = v.trim();
                    if v.is_empty() {
                        Err(bad(&arg, "an empty value in the list"))
                    } else {
                        Ok(value_of(v))
                    }
                })
                .collect::<Result<Vec<_>, _>>()?
        };
        Ok(Self {
            key: key.to_owned(),
            values,
        })
    }
}

/// A dotted key of plain names, the last one optionally indexed: `disturbance.force[0]`.
fn check_key(arg: &str, key: &str) -> Result<(), SweepError> {
    let ok_name =
        |n: &str| !n.is_empty() && n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
    let (body, index) = split_index(key).map_err(|why| bad(arg, why))?;
    if body.split('.').all(ok_name) && index.is_none_or(|_| body.contains('.')) {
        Ok(())
    } else {
        Err(bad(
            arg,
            format!(
                "`{key}` is not a dotted configuration key (e.g. disturbance.mass_scale, disturbance.force[0])"
            ),
        ))
    }
}

/// `key[i]` → (`key`, Some(i)).
fn split_index(key: &str) -> Result<(&str, Option<usize>), String> {
    match key.strip_suffix(']').and_then(|k| k.split_once('[')) {
        Some((body, i)) => i
            .parse()
            .map(|i| (body, Some(i)))
            .map_err(|_| format!("`{key}`: the index `{i}` is not a whole number")),
        None if key.contains(['[', ']']) => Err(format!("`{key}`: expected KEY[INDEX]")),
        None => Ok((key, None)),
    }
}

fn value_of(v: &str) -> Value {
    match v.parse::<f64>() {
        Ok(x) => number(x),
        Err(_) => Value::String(v.to_owned()),
    }
}

/// Whole numbers as integers (so that an integer key takes them), others as floats.
fn number(x: f64) -> Value {
    if x.is_finite() && x.fract() == 0.0 && x.abs() < 9.007_199_254_740_992e15 {
        Value::Integer(x as i64)
    } else {
        Value::Float(x)
    }
}

/// `A:B:N`: N values evenly from A to B, both included.
fn range(arg: &str, spec: &str) -> Result<Vec<Value>, SweepError> {
    let parts: Vec<&str> = spec.split(':').collect();
    let [a, b, n] = parts[..] else {
        return Err(bad(arg, "a range is A:B:N (N values from A to B)"));
    };
    let end = |s: &str, what: &str| -> Result<f64, SweepError> {
        match s.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(bad(
                arg,
                format!("the range's {what} `{s}` is not a finite number"),
            )),
        }
    };
    let (a, b) = (end(a, "start")?, end(b, "end")?);
    let n: u64 = n.trim().parse().map_err(|_| {
        bad(
            arg,
            format!("the range's count `{n}` is not a whole number >= 1"),
        )
    })?;
    if !(1..=MAX_RANGE_VALUES).contains(&n) {
        return Err(bad(
            arg,
            format!("the range's count must be 1 to {MAX_RANGE_VALUES}, got {n}"),
        ));
    }
    Ok((0..n)
        .map(|i| {
            if n == 1 {
                return number(a);
            }
            let f = i as f64 / (n - 1) as f64;
            // Exactly A and B at the ends, and the decimal the range means in between
            // (0.6:1.4:9 gives 0.7, not 0.7000000000000001): 12 significant digits.
            let x = a * (1.0 - f) + b * f;
            number(format!("{x:.11e}").parse().unwrap_or(x))
        })
        .collect())
}

/// The configuration every point starts from: a `--config` file, or the defaults.
#[derive(Debug, Clone)]
pub struct Base {
    doc: Table,
    /// Names the source in errors: `--config FILE` or `the defaults`.
    source: String,
    example: Table,
}

impl Base {
    pub fn defaults() -> Self {
        Self {
            doc: Table::new(),
            source: "the defaults".into(),
            example: toml::from_str(EXAMPLE).expect("configs/example.toml is valid TOML"),
        }
    }

    /// The file at `path`, read and checked as `--config` reads it.
    pub fn load(path: Option<&Path>) -> Result<Self, SweepError> {
        let Some(path) = path else {
            return Ok(Self::defaults());
        };
        Config::load(Some(path))?;
        // Read and checked just above: valid TOML of our keys.
        let text = std::fs::read_to_string(path).map_err(|source| ConfigLoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        let doc = toml::from_str(&text).map_err(|e| ConfigLoadError::Parse {
            path: path.to_owned(),
            key: None,
            message: e.to_string(),
        })?;
        Ok(Self {
            doc,
            source: format!("--config {}", path.display()),
            ..Self::defaults()
        })
    }

    /// The value of `key` in the base, or its default (the example's); `None` when neither has
    /// it.
    fn get(&self, key: &str) -> Option<Value> {
        let (body, index) = split_index(key).ok()?;
        let find = |doc: &Table| -> Option<Value> {
            let mut t = doc;
            let mut parts = body.split('.').peekable();
            while let Some(p) = parts.next() {
                let v = t.get(p)?;
                if parts.peek().is_none() {
                    return match index {
                        Some(i) => v.as_array()?.get(i).cloned(),
                        None => Some(v.clone()),
                    };
                }
                t = v.as_table()?;
            }
            None
        };
        find(&self.doc).or_else(|| find(&self.example))
    }

    /// The base with each `(key, value)` set, parsed and checked; `what` names the setting in
    /// errors (`--vary disturbance.mass_scale=1.2`).
    pub fn with(&self, sets: &[(&str, &Value)], what: &str) -> Result<Config, SweepError> {
        let mut doc = self.doc.clone();
        for (key, value) in sets {
            self.set(&mut doc, key, value)
                .map_err(|why| bad(what, why))?;
        }
        let text = toml::to_string(&doc).map_err(|e| bad(what, e.to_string()))?;
        let source = PathBuf::from(format!("{what} (on {})", self.source));
        Ok(Config::parse(&text, &source)?)
    }

    fn set(&self, doc: &mut Table, key: &str, value: &Value) -> Result<(), String> {
        let (body, index) = split_index(key)?;
        let (tables, leaf) = body.rsplit_once('.').unwrap_or(("", body));
        let mut t = doc;
        for part in tables.split('.').filter(|p| !p.is_empty()) {
            let entry = t
                .entry(part.to_owned())
                .or_insert_with(|| Value::Table(Table::new()));
            t = entry
                .as_table_mut()
                .ok_or_else(|| format!("`{key}`: `{part}` is not a table"))?;
        }
        let current = self.get(body);
        let new = match (index, current) {
            (Some(i), Some(Value::Array(mut items))) => {
                let n = items.len();
                *items
                    .get_mut(i)
                    .ok_or_else(|| format!("`{key}`: `{body}` has {n} elements"))? = value.clone();
                Value::Array(items)
            }
            (Some(_), Some(_)) => return Err(format!("`{body}` is not an array")),
            (Some(_), None) => {
                return Err(format!(
                    "`{key}`: `{body}` has no default to take the other elements from; give the \
                     whole array in the --config file"
                ));
            }
            // An array key set whole from one number: every element.
            (None, Some(Value::Array(items))) if !matches!(value, Value::Array(_)) => {
                Value::Array(vec![value.clone(); items.len()])
            }
            (None, _) => value.clone(),
        };
        t.insert(leaf.to_owned(), new);
        Ok(())
    }

    /// The nominal value of `key` as a number: the base's or the default; an array key without
    /// an index if all its elements are equal. Also whether it is a whole number.
    fn nominal(&self, key: &str) -> Result<(f64, bool), String> {
        let v = self.get(key).ok_or_else(|| {
            format!("`{key}` has no value in the base or the defaults: give it in the --config file or as KEY=LO:HI")
        })?;
        let scalar = |v: &Value| match v {
            Value::Integer(i) => Some((*i as f64, true)),
            Value::Float(f) => Some((*f, false)),
            _ => None,
        };
        match &v {
            Value::Array(items) => {
                let first = items.first().and_then(scalar);
                match first {
                    Some(f) if items.iter().all(|x| scalar(x) == Some(f)) => Ok(f),
                    _ => Err(format!(
                        "`{key}`: its elements differ; name one (`{key}[0]`)"
                    )),
                }
            }
            other => scalar(other).ok_or_else(|| format!("`{key}` is not a number")),
        }
    }
}

/// Everything a sweep flies.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub laws: Vec<LawKind>,
    pub axes: Vec<Axis>,
    pub reference: Reference,
    pub timing: Timing,
    /// Replaces `disturbance.seed` in every flight.
    pub seed: Option<u64>,
    pub base: Base,
}

/// One flight of a sweep.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub law: String,
    /// The value of each varied key.
    pub values: serde_json::Map<String, serde_json::Value>,
    pub stable: bool,
    pub rms_position_error_m: f64,
    pub max_position_error_m: f64,
    pub final_position_error_m: f64,
    pub final_position: [f64; 3],
    /// The larger of max |φ| and max |θ| over the flight.
    pub max_tilt_deg: f64,
    pub saturated_updates: u64,
    /// Why the law could not be flown (its design failed for these values).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip)]
    pub steps: u64,
}

fn json_value(v: &Value) -> serde_json::Value {
    match v {
        Value::Integer(i) => (*i).into(),
        Value::Float(f) => (*f).into(),
        Value::String(s) => s.clone().into(),
        other => other.to_string().into(),
    }
}

/// A point of the grid, checked: its law, the varied values and the configuration.
struct Point {
    law: LawKind,
    values: Vec<Value>,
    config: Config,
}

impl Sweep {
    /// The grid of varied values, the first key slowest.
    fn grid(&self) -> Vec<Vec<Value>> {
        self.axes.iter().fold(vec![vec![]], |acc, axis| {
            acc.iter()
                .flat_map(|head| {
                    axis.values.iter().map(move |v| {
                        let mut p = head.clone();
                        p.push(v.clone());
                        p
                    })
                })
                .collect()
        })
    }

    /// How many flights the sweep makes.
    pub fn len(&self) -> usize {
        self.laws.len() * self.axes.iter().map(|a| a.values.len()).product::<usize>()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every point, each configuration parsed and checked (a bad value is refused here, before
    /// any flight).
    fn points(&self) -> Result<Vec<Point>, SweepError> {
        if self.len() > MAX_RUNS {
            return Err(bad(
                "--vary",
                format!("{} flights is more than {MAX_RUNS}", self.len()),
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for a in &self.axes {
            if !seen.insert(a.key.as_str()) {
                return Err(bad(&format!("--vary {}", a.key), "the key is varied twice"));
            }
        }
        let configs: Vec<(Vec<Value>, Config)> = self
            .grid()
            .into_iter()
            .map(|values| {
                let sets: Vec<(&str, &Value)> = self
                    .axes
                    .iter()
                    .map(|a| a.key.as_str())
                    .zip(&values)
                    .collect();
                let what = sets
                    .iter()
                    .map(|(k, v)| format!("--vary {k}={}", shown(v)))
                    .collect::<Vec<_>>()
                    .join(" ");
                let mut config = self.base.with(&sets, &what)?;
                if let Some(seed) = self.seed {
                    config.disturbance.seed = seed;
                }
                Ok((values, config))
            })
            .collect::<Result<_, SweepError>>()?;
        Ok(self
            .laws
            .iter()
            .flat_map(|&law| {
                configs.iter().map(move |(values, config)| Point {
                    law,
                    values: values.clone(),
                    config: config.clone(),
                })
            })
            .collect())
    }

    fn fly(&self, law: LawKind, config: Config) -> RunResult {
        let flight = Flight {
            law,
            reference: self.reference.clone(),
            timing: self.timing,
            config,
        };
        let deg = 180.0 / std::f64::consts::PI;
        match sim::run(&flight, None) {
            Ok(out) => {
                let f = out.summary.figures;
                let p = out.final_state;
                RunResult {
                    law: law.to_string(),
                    values: Default::default(),
                    stable: f.stable,
                    rms_position_error_m: f.rms_position_error_m,
                    max_position_error_m: f.max_position_error_m,
                    final_position_error_m: f.final_position_error_m,
                    final_position: [p[0], p[1], p[2]],
                    max_tilt_deg: f.max_abs_phi_rad.max(f.max_abs_theta_rad) * deg,
                    saturated_updates: f.saturated_control_updates,
                    error: None,
                    steps: out.summary.steps,
                }
            }
            Err(e) => RunResult {
                law: law.to_string(),
                values: Default::default(),
                stable: false,
                rms_position_error_m: f64::NAN,
                max_position_error_m: f64::NAN,
                final_position_error_m: f64::NAN,
                final_position: [f64::NAN; 3],
                max_tilt_deg: f64::NAN,
                saturated_updates: 0,
                error: Some(e.to_string()),
                steps: 0,
            },
        }
    }

    /// Flies every point on `jobs` threads, calling `done` after each flight; the results are
    /// in grid order (law, then the keys, the first slowest) whatever the threads did.
    pub fn run(&self, jobs: usize, done: &(dyn Fn() + Sync)) -> Result<Vec<RunResult>, SweepError> {
        let points = self.points()?;
        let keys: Vec<&str> = self.axes.iter().map(|a| a.key.as_str()).collect();
        Ok(parallel(points, jobs, |p| {
            let mut r = self.fly(p.law, p.config);
            r.values = keys
                .iter()
                .zip(&p.values)
                .map(|(k, v)| ((*k).to_owned(), json_value(v)))
                .collect();
            done();
            r
        }))
    }
}

/// `f` of every item on `jobs` threads, results in the items' order.
fn parallel<T: Send, R: Send>(items: Vec<T>, jobs: usize, f: impl Fn(T) -> R + Sync) -> Vec<R> {
    let n = items.len();
    let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|i| Mutex::new(Some(i))).collect();
    let results: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, n.max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let item = slots[i].lock().unwrap().take().expect("each item once");
                    let r = f(item);
                    *results[i].lock().unwrap() = Some(r);
                }
            });
        }
    });
    results
        .into_iter()
        .map(|r| r.into_inner().unwrap().expect("every item flown"))
        .collect()
}

/// A value as a `--vary` list writes it.
fn shown(v: &Value) -> String {
    match v {
        Value::Float(f) => format!("{f:?}"),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

// ---------------------------------------------------------------------------------------------
// Margins.

/// One `--margin KEY[=LO:HI]`.
#[derive(Debug, Clone, PartialEq)]
pub struct MarginSpec {
    pub key: String,
    /// Where to search; without it, outward from the nominal value by doubling steps.
    pub range: Option<(f64, f64)>,
}

impl MarginSpec {
    pub fn parse(s: &str) -> Result<Self, SweepError> {
        let arg = format!("--margin {s}");
        let (key, range) = match s.split_once('=') {
            None => (s, None),
            Some((key, spec)) => {
                let r = spec.split_once(':').and_then(|(a, b)| {
                    Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?))
                });
                match r {
                    Some((a, b)) if a.is_finite() && b.is_finite() && a < b => (key, Some((a, b))),
                    _ => {
                        return Err(bad(&arg, "expected KEY or KEY=LO:HI with finite LO < HI"));
                    }
                }
            }
        };
        check_key(&arg, key)?;
        Ok(Self {
            key: key.to_owned(),
            range,
        })
    }
}

/// Why a search stopped on one side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Limit {
    /// The flight is not stable beyond.
    Unstable,
    /// Stable, but the final error is beyond the tolerance.
    Tolerance,
    /// The configuration refuses the value (the key's own range ends there).
    Domain,
    /// The law cannot be designed there.
    Design,
    /// Still flying at the end of the range searched.
    Searched,
}

impl Limit {
    pub fn name(self) -> &'static str {
        match self {
            Limit::Unstable => "unstable",
            Limit::Tolerance => "tolerance",
            Limit::Domain => "domain",
            Limit::Design => "design",
            Limit::Searched => "searched",
        }
    }
}

/// One side of a margin: the last value that passed and what lies beyond it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Edge {
    /// The farthest value from the nominal at which the flight passed.
    pub value: f64,
    /// The nearest value beyond it that failed (none when `limit` is `searched`).
    pub failed_at: Option<f64>,
    pub limit: Limit,
}

/// The margins of one key for one law.
#[derive(Debug, Clone, Serialize)]
pub struct Margin {
    pub law: String,
    pub key: String,
    pub nominal: f64,
    /// Whether the flight passes at the nominal value at all (else no margin is searched).
    pub nominal_passes: bool,
    pub lowest: Option<Edge>,
    pub highest: Option<Edge>,
    /// Flights made for this margin.
    pub flights: u64,
}

/// What a margin search asks of a flight.
#[derive(Debug, Clone, Copy)]
pub struct Criterion {
    /// The final position error must be at most this (m).
    pub tolerance_m: f64,
}

/// One side of one margin search.
#[derive(Clone, Copy)]
struct Side<'a> {
    law: LawKind,
    spec: &'a MarginSpec,
    /// The nominal value, which passes.
    v0: f64,
    whole: bool,
    /// −1 down, +1 up.
    dir: f64,
}

/// What a search flew.
struct Tally {
    steps: u64,
    flights: u64,
}

/// Steps of bisection: the bracket ends below 2⁻¹⁴ of its first width.
const BISECTIONS: u32 = 14;
/// Doublings of the outward search before giving up.
const DOUBLINGS: u32 = 40;

impl Sweep {
    /// Passes, or why not, and the plant steps flown.
    fn judge(
        &self,
        law: LawKind,
        key: &str,
        v: f64,
        whole: bool,
        c: Criterion,
    ) -> (Result<(), Limit>, u64) {
        let value = if whole {
            number(v.round())
        } else {
            Value::Float(v)
        };
        let what = format!("--margin {key}={}", shown(&value));
        let Ok(mut config) = self.base.with(&[(key, &value)], &what) else {
            return (Err(Limit::Domain), 0);
        };
        if let Some(seed) = self.seed {
            config.disturbance.seed = seed;
        }
        let r = self.fly(law, config);
        let verdict = if r.error.is_some() {
            Err(Limit::Design)
        } else if !r.stable {
            Err(Limit::Unstable)
        } else if r.final_position_error_m.is_nan() || r.final_position_error_m > c.tolerance_m {
            Err(Limit::Tolerance)
        } else {
            Ok(())
        };
        (verdict, r.steps)
    }

    /// One side of a margin, from the nominal value (which passes) outward.
    fn edge(&self, side: &Side<'_>, c: Criterion, tally: &mut Tally) -> Edge {
        let Side {
            law,
            spec,
            v0,
            whole,
            dir,
        } = *side;
        let mut judge = |v: f64| {
            let (verdict, s) = self.judge(law, &spec.key, v, whole, c);
            tally.steps += s;
            tally.flights += 1;
            verdict
        };
        // A bracket [pass, fail].
        let (mut pass, mut fail, mut why) = match spec.range {
            Some((lo, hi)) => {
                let end = if dir > 0.0 { hi } else { lo };
                if (end - v0) * dir <= 0.0 {
                    return Edge {
                        value: v0,
                        failed_at: None,
                        limit: Limit::Searched,
                    };
                }
                match judge(end) {
                    Ok(()) => {
                        return Edge {
                            value: end,
                            failed_at: None,
                            limit: Limit::Searched,
                        };
                    }
                    Err(l) => (v0, end, l),
                }
            }
            None => {
                let unit = if whole { 1.0 } else { v0.abs().max(1.0) * 0.25 };
                let mut pass = v0;
                let mut found = None;
                for k in 0..DOUBLINGS {
                    let v = v0 + dir * unit * 2f64.powi(k as i32);
                    match judge(v) {
                        Ok(()) => pass = v,
                        Err(l) => {
                            found = Some((v, l));
                            break;
                        }
                    }
                }
                match found {
                    Some((v, l)) => (pass, v, l),
                    None => {
                        return Edge {
                            value: pass,
                            failed_at: None,
                            limit: Limit::Searched,
                        };
                    }
                }
            }
        };
        let width = (fail - pass).abs();
        let done = |pass: f64, fail: f64| {
            if whole {
                (fail - pass).abs() <= 1.0
            } else {
                (fail - pass).abs() <= width * 2f64.powi(-(BISECTIONS as i32))
            }
        };
        while !done(pass, fail) {
            let mid = if whole {
                ((pass + fail) / 2.0).trunc()
            } else {
                0.5 * (pass + fail)
            };
            if mid == pass || mid == fail {
                break;
            }
            match judge(mid) {
                Ok(()) => pass = mid,
                Err(l) => {
                    fail = mid;
                    why = l;
                }
            }
        }
        Edge {
            value: pass,
            failed_at: Some(fail),
            limit: why,
        }
    }

    /// The margins of each key for each law, on `jobs` threads (one search per law, key and
    /// side), calling `done` after each search. Also the plant steps flown.
    pub fn margins(
        &self,
        specs: &[MarginSpec],
        c: Criterion,
        jobs: usize,
        done: &(dyn Fn() + Sync),
    ) -> Result<(Vec<Margin>, u64), SweepError> {
        let mut nominal = Vec::new();
        for spec in specs {
            let (v0, whole) = self
                .base
                .nominal(&spec.key)
                .map_err(|why| bad(&format!("--margin {}", spec.key), why))?;
            // The key must be one the configuration knows.
            let v = if whole { number(v0) } else { Value::Float(v0) };
            self.base
                .with(&[(&spec.key, &v)], &format!("--margin {}", spec.key))?;
            nominal.push((v0, whole));
        }
        // One task per law, key and side (−1, +1); the nominal flight once per law and key.
        let mut tasks = Vec::new();
        for &law in &self.laws {
            for (i, spec) in specs.iter().enumerate() {
                for dir in [-1.0, 1.0] {
                    tasks.push((law, i, spec, dir));
                }
            }
        }
        let results = parallel(tasks, jobs, |(law, i, spec, dir)| {
            let (v0, whole) = nominal[i];
            let (at_nominal, steps) = self.judge(law, &spec.key, v0, whole, c);
            let mut tally = Tally { steps, flights: 1 };
            let side = Side {
                law,
                spec,
                v0,
                whole,
                dir,
            };
            let edge = at_nominal.is_ok().then(|| self.edge(&side, c, &mut tally));
            done();
            (
                law,
                i,
                dir,
                at_nominal.is_ok(),
                edge,
                tally.steps,
                tally.flights,
            )
        });
        let mut margins: Vec<Margin> = Vec::new();
        let mut total = 0;
        for (law, i, dir, passes, edge, steps, flights) in results {
            total += steps;
            if dir < 0.0 {
                margins.push(Margin {
                    law: law.to_string(),
                    key: specs[i].key.clone(),
                    nominal: nominal[i].0,
                    nominal_passes: passes,
                    lowest: edge,
                    highest: None,
                    flights,
                });
            } else {
                let m = margins.last_mut().expect("the lower side first");
                m.highest = edge;
                m.flights += flights;
            }
        }
        Ok((margins, total))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vary_list_and_a_range_give_their_values_and_bad_ones_are_refused() {
        let a = Axis::parse("disturbance.mass_scale=0.8,1,1.2").unwrap();
        assert_eq!(
            a.values,
            [Value::Float(0.8), Value::Integer(1), Value::Float(1.2)]
        );
        let r = Axis::parse("plant.motor_tau=0:0.02:3").unwrap();
        assert_eq!(
            r.values,
            [Value::Integer(0), Value::Float(0.01), Value::Float(0.02)]
        );
        assert_eq!(
            Axis::parse("x.y=5:7:1").unwrap().values,
            [Value::Integer(5)]
        );
        let r = Axis::parse("x.y=0.6:1.4:9").unwrap();
        assert_eq!(r.values[1], Value::Float(0.7));
        assert_eq!(r.values[8], Value::Float(1.4));
        for bad in [
            "mass_scale",
            "=1",
            "a.b=",
            "a.b=1,,2",
            "a.b=1:2",
            "a.b=1:2:0",
            "a.b=1:nan:3",
            "a.b=1:2:x",
            "a b=1",
            "force[0]=1",
            "a.b[x]=1",
        ] {
            let e = Axis::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--vary {bad}")), "{e}");
        }
    }

    #[test]
    fn a_key_is_set_in_the_base_an_indexed_one_in_its_default_array() {
        let base = Base::defaults();
        let one = Value::Float(0.5);
        let c = base.with(&[("disturbance.force[0]", &one)], "t").unwrap();
        assert_eq!(c.disturbance.force, [0.5, 0.0, 0.0]);
        let c = base
            .with(&[("disturbance.inertia_scale", &Value::Float(1.2))], "t")
            .unwrap();
        assert_eq!(c.disturbance.inertia_scale, [1.2; 3]);
        let c = base
            .with(&[("disturbance.delay_steps", &Value::Integer(4))], "t")
            .unwrap();
        assert_eq!(c.disturbance.delay_steps, 4);
        for (key, v, named) in [
            ("plant.mass", Value::Float(1.0), "plant.mass"),
            ("plant.m", Value::Float(-1.0), "plant.m"),
            ("disturbance.force[3]", one.clone(), "has 3 elements"),
            (
                "disturbance.delay_steps",
                Value::Float(2.5),
                "disturbance.delay_steps",
            ),
            ("plant.m.x", one.clone(), "plant.m"),
        ] {
            let e = base.with(&[(key, &v)], "--vary X").unwrap_err().to_string();
            assert!(e.contains(named) && e.contains("--vary X"), "{key}: {e}");
        }
        assert_eq!(base.nominal("disturbance.mass_scale"), Ok((1.0, false)));
        assert_eq!(base.nominal("disturbance.delay_steps"), Ok((0.0, true)));
        assert_eq!(base.nominal("disturbance.inertia_scale"), Ok((1.0, false)));
        assert!(base.nominal("plant.omega_max").is_err());
    }

    #[test]
    fn parallel_keeps_the_order_of_the_items() {
        let out = parallel((0..100).collect(), 3, |i: u64| i * i);
        assert_eq!(out, (0..100).map(|i| i * i).collect::<Vec<_>>());
    }
}
