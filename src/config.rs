//! The configuration file (`--config FILE.toml`): every table and key is optional.
//!
//! ```toml
//! [plant]            # Table I; any of m, ix, iy, iz, b, d, l, g, j_tp, omega_max, ground,
//!                    # motor_tau
//! m = 1.0
//! motor_tau = 0.02          # s, first-order motor lag
//!
//! [disturbance]      # what the controller does not know
//! force = [0.5, 0.0, 0.0]   # N, world frame
//! force_t0 = 12.0           # s
//! gust = [0.2, 0.2, 0.0]    # N, standard deviation of the gusts
//! gust_tau = 1.0            # s, their correlation time
//! mass_scale = 1.1
//! inertia_scale = [1.0, 1.0, 1.2]
//! noise = [0.005, 0.005, 0.005, 0.01, 0.01, 0.01, 0.002, 0.002, 0.002, 0.005, 0.005, 0.005]
//! delay_steps = 5           # the controller sees the state of 5 plant steps ago
//! seed = 7                  # of the gusts and the noise
//!
//! [lqr]              # diagonals of Q (12) and R (4)
//! q = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
//! r = [0.1, 10.0, 100.0, 10.0]
//!
//! [dlqr.x_theta]     # also y_phi, z, psi; default: the sub-blocks of [lqr]
//! q = [1.0, 0.1, 0.1, 0.1]
//! r = 100.0
//!
//! [fl]               # design = "table" (Table II) or "lqr" (ERRATA 30 weights)
//! design = "table"
//! attitude_gains = [10.0, 10.95]
//! position_gains = [3.16, 4.04]
//!
//! [lqi]              # diagonals of Q (12 states, then the integrals of x, y, z, psi) and R
//! q = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
//! r = [0.1, 10.0, 100.0, 10.0]
//! ```

use std::path::{Path, PathBuf};

use hil_controller::ControllerConfig;
use hil_controller::config::{ConfigError, DlqrConfig, FlConfig, LqiConfig, LqrConfig};
use hil_plant::disturbance::DisturbanceConfig;
use hil_plant::{Disturbance, ParamError, Params, PlantConfig};
use serde::Deserialize;
use thiserror::Error;

/// Largest configuration file read, so that a file cannot make us allocate without bound.
const MAX_CONFIG_BYTES: u64 = 1 << 20;

#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    #[serde(default)]
    pub plant: PlantConfig,
    #[serde(default)]
    pub disturbance: DisturbanceConfig,
    #[serde(default)]
    pub lqr: LqrConfig,
    #[serde(default)]
    pub dlqr: DlqrConfig,
    #[serde(default)]
    pub fl: FlConfig,
    #[serde(default)]
    pub lqi: LqiConfig,
}

/// A configuration, parsed and checked.
#[derive(Debug, Clone)]
pub struct Config {
    pub params: Params,
    /// `plant.ground`, if the file sets it; else the command decides.
    pub ground: Option<bool>,
    pub disturbance: Disturbance,
    pub controller: ControllerConfig,
    /// The file it was read from, to name the keys a later failure is due to.
    source: Option<Source>,
}

/// The same configuration, wherever it was read from.
impl PartialEq for Config {
    fn eq(&self, other: &Self) -> bool {
        (self.params, self.ground, self.disturbance, &self.controller)
            == (
                other.params,
                other.ground,
                other.disturbance,
                &other.controller,
            )
    }
}

#[derive(Debug, Clone)]
struct Source {
    path: PathBuf,
    text: String,
}

/// The keys of a configuration file that a failure is due to: each of those the user wrote
/// that, left out alone (its default in its place), lets the failing step succeed; or, when
/// none does alone, every key written.
#[derive(Debug, Clone, PartialEq)]
pub struct Culprits {
    pub path: PathBuf,
    /// `(dotted key, value as written)`.
    pub keys: Vec<(String, String)>,
    /// Whether each key alone is to blame (else it is some of them together).
    pub alone: bool,
}

impl std::fmt::Display for Culprits {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let keys: Vec<String> = self
            .keys
            .iter()
            .map(|(k, v)| format!("`{k}` = {v}"))
            .collect();
        let some = if self.alone { "" } else { "some of " };
        write!(f, "{}: {some}{}", self.path.display(), keys.join(", "))
    }
}

/// A failure of a step that uses the configuration (a design, the gains' report), with the
/// keys it is due to when the configuration came from a file.
#[derive(Debug, Error)]
#[error("{}{source}", culprits.as_ref().map(|c| format!("{c}: ")).unwrap_or_default())]
pub struct Blamed<E: std::error::Error + 'static> {
    pub culprits: Option<Culprits>,
    pub source: E,
}

impl Default for Config {
    fn default() -> Self {
        Self::from_file(ConfigFile::default()).expect("the defaults are valid")
    }
}

#[derive(Debug, Error)]
pub enum ConfigLoadError {
    #[error("--config {path}: cannot read the configuration file: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--config {path} is larger than {MAX_CONFIG_BYTES} bytes")]
    TooLarge { path: PathBuf },
    /// Not TOML, or not our keys; `key` is the dotted path of the key at fault (`dlqr.z.q[1]`)
    /// when there is one.
    #[error("{path}: {}{message}", key.as_ref().map(|k| format!("`{k}`: ")).unwrap_or_default())]
    Parse {
        path: PathBuf,
        key: Option<String>,
        message: String,
    },
    #[error("{path}: {source}")]
    Invalid { path: PathBuf, source: InvalidValue },
}

/// A value that parses but cannot be used.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InvalidValue {
    #[error(transparent)]
    Plant(#[from] ParamError),
    #[error(transparent)]
    Controller(#[from] ConfigError),
}

impl Config {
    pub fn from_file(file: ConfigFile) -> Result<Self, InvalidValue> {
        let params = file.plant.params()?;
        let disturbance = file.disturbance.disturbance()?;
        let controller = ControllerConfig {
            lqr: file.lqr,
            dlqr: file.dlqr,
            fl: file.fl,
            lqi: file.lqi,
        };
        controller.validate()?;
        Ok(Self {
            params,
            ground: file.plant.ground,
            disturbance,
            controller,
            source: None,
        })
    }

    /// `err`, a failure of `works` for this configuration, with the keys it is due to.
    pub fn blame<E: std::error::Error + 'static>(
        &self,
        err: E,
        works: impl Fn(&Config) -> bool,
    ) -> Blamed<E> {
        Blamed {
            culprits: self.culprits(works),
            source: err,
        }
    }

    /// The keys of the file this configuration was read from that `works` fails for (see
    /// [`Culprits`]). None for the defaults, or when `works` fails for the defaults too (the
    /// file is not to blame).
    pub fn culprits(&self, works: impl Fn(&Config) -> bool) -> Option<Culprits> {
        let source = self.source.as_ref()?;
        if !works(&Config::default()) {
            return None;
        }
        let doc: toml::Table = toml::from_str(&source.text).ok()?;
        let mut written = Vec::new();
        leaves(&doc, "", &mut written);
        // A key written at its default changes nothing: not tried (`works` can be slow when
        // it fails, as an eigenvalue iteration that does not converge).
        let without = |key: &str| {
            let mut d = doc.clone();
            remove(&mut d, key);
            toml::to_string(&d)
                .ok()
                .and_then(|text| Self::parse(&text, &source.path).ok())
                .is_some_and(|c| c != *self && works(&c))
        };
        let alone: Vec<(String, String)> = written
            .iter()
            .filter(|(k, _)| without(k))
            .cloned()
            .collect();
        Some(Culprits {
            path: source.path.clone(),
            alone: !alone.is_empty(),
            keys: if alone.is_empty() { written } else { alone },
        })
    }

    /// Parses TOML text; `path` names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigLoadError> {
        let file: ConfigFile = toml::from_str(text).map_err(|e| ConfigLoadError::Parse {
            path: path.to_owned(),
            key: e.span().and_then(|span| key_at(text, span.start)),
            message: e.to_string().trim_end().to_owned(),
        })?;
        let mut config = Self::from_file(file).map_err(|source| ConfigLoadError::Invalid {
            path: path.to_owned(),
            source,
        })?;
        config.source = Some(Source {
            path: path.to_owned(),
            text: text.to_owned(),
        });
        Ok(config)
    }

    /// Reads `path`, or the defaults when `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigLoadError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let io = |source| ConfigLoadError::Io {
            path: path.to_owned(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(io)?;
        if meta.len() > MAX_CONFIG_BYTES {
            return Err(ConfigLoadError::TooLarge {
                path: path.to_owned(),
            });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::parse(&text, path)
    }
}

/// Every key of `table` that holds a value (not a table), dotted (`dlqr.z.q`), with its value as
/// TOML writes it.
fn leaves(table: &toml::Table, prefix: &str, out: &mut Vec<(String, String)>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => leaves(t, &path, out),
            other => out.push((path, shown(other))),
        }
    }
}

/// A value as the user would write it: floats in Rust's shortest form (`1e300`, not the 301
/// digits TOML's writer spells out).
fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => format!("{f:?}"),
        toml::Value::Array(items) => {
            let items: Vec<String> = items.iter().map(shown).collect();
            format!("[{}]", items.join(", "))
        }
        other => other.to_string(),
    }
}

/// `table` less the key at the dotted `path`.
fn remove(table: &mut toml::Table, path: &str) {
    match path.split_once('.') {
        Some((head, rest)) => {
            if let Some(toml::Value::Table(t)) = table.get_mut(head) {
                remove(t, rest);
            }
        }
        None => {
            table.remove(path);
        }
    }
}

/// The dotted path (`dlqr.z.q[1]`) of the key, or of the innermost value, at byte `at` of a
/// document that is valid TOML: serde's errors carry only the span, and a key alone (`q`, `r`)
/// does not say which table it is in.
fn key_at(text: &str, at: usize) -> Option<String> {
    use toml::de::{DeTable, DeValue};

    fn find(value: &DeValue<'_>, at: usize, path: &mut String) -> bool {
        match value {
            DeValue::Table(table) => table.iter().any(|(key, v)| {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(key.get_ref());
                let found = key.span().contains(&at)
                    || find(v.get_ref(), at, path)
                    || v.span().contains(&at);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            DeValue::Array(items) => items.iter().enumerate().any(|(i, v)| {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                let found = find(v.get_ref(), at, path) || v.span().contains(&at);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            _ => false,
        }
    }

    let doc = DeTable::parse(text).ok()?;
    let mut path = String::new();
    let found = find(&DeValue::Table(doc.into_inner()), at, &mut path);
    (found && !path.is_empty()).then_some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, String> {
        Config::parse(text, Path::new("test.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn a_failed_design_is_blamed_on_the_key_written_not_on_those_at_their_defaults() {
        use hil_controller::{Design, LawKind};
        let works = |c: &Config| Design::new(LawKind::Lqr, &c.params, &c.controller).is_ok();
        let c = Config::parse(
            "[plant]\nm = 1.0\nix = 1e300\n[lqr]\nr = [0.1, 10.0, 100.0, 10.0]\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert!(!works(&c));
        let culprits = c.culprits(works).unwrap();
        assert_eq!(culprits.keys, [("plant.ix".to_owned(), "1e300".to_owned())]);
        assert!(culprits.alone);
        assert_eq!(culprits.to_string(), "x.toml: `plant.ix` = 1e300");
        // Two keys each enough for the failure: neither is alone to blame, both are named.
        let c = Config::parse("[plant]\nix = 1e300\niy = 1e300\n", Path::new("y.toml")).unwrap();
        let culprits = c.culprits(works).unwrap();
        assert!(!culprits.alone);
        assert_eq!(
            culprits.to_string(),
            "y.toml: some of `plant.ix` = 1e300, `plant.iy` = 1e300"
        );
        // The defaults are to blame for nothing.
        assert!(Config::default().culprits(works).is_none());
    }

    #[test]
    fn an_empty_file_is_the_paper() {
        let c = parse("").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.params, Params::default());
    }

    #[test]
    fn the_ground_is_left_to_each_command_unless_the_file_says() {
        assert_eq!(parse("").unwrap().ground, None);
        assert_eq!(
            parse("[plant]\nground = true\n").unwrap().ground,
            Some(true)
        );
        assert_eq!(
            parse("[plant]\nground = false\n").unwrap().ground,
            Some(false)
        );
    }

    #[test]
    fn keys_override_table_one() {
        let c = parse("[plant]\nm = 1.5\nj_tp = 6e-5\n[disturbance]\nmass_scale = 1.1\n").unwrap();
        assert_eq!(c.params.m, 1.5);
        assert_eq!(c.params.j_tp, 6e-5);
        assert_eq!(c.disturbance.mass_scale, 1.1);
    }

    #[test]
    fn a_parse_error_names_the_dotted_key() {
        for (text, key) in [
            ("[plant]\nm = \"heavy\"\n", "`plant.m`"),
            ("[plant]\nbogus = 1\n", "`plant.bogus`"),
            ("[dlqr.z]\nq = [1.0]\n", "`dlqr.z.q`"),
            ("[dlqr.psi]\nq = [1.0, \"a\"]\n", "`dlqr.psi.q[1]`"),
            ("[dlqr]\nx_theta = { r = \"a\" }\n", "`dlqr.x_theta.r`"),
            ("[bogus]\n", "`bogus`"),
            ("plant = 3\n", "`plant`"),
            ("[fl]\ndesign = 3\n", "`fl.design`"),
            ("[plant]\nground = 1\n", "`plant.ground`"),
            ("[plant]\nground = \"yes\"\n", "`plant.ground`"),
            (
                "[disturbance]\nforce = [1.0, 0, 0, 0]\n",
                "`disturbance.force`",
            ),
            ("[lqr]\nr = [1, 1, 1, 1, 1]\n", "`lqr.r`"),
        ] {
            let err = parse(text).unwrap_err();
            assert!(err.contains(key), "{text:?}: `{err}` does not name {key}");
        }
        // Not TOML: no key, the line.
        let err = parse("[plant\n").unwrap_err();
        assert!(err.contains("line 1"), "{err}");
    }

    #[test]
    fn unknown_keys_and_non_physical_values_are_refused_with_the_key_named() {
        for (text, expect) in [
            ("[plant]\nmass = 1.0\n", "mass"),
            ("[plnat]\n", "plnat"),
            ("[plant]\nm = 0.0\n", "plant.m"),
            ("[plant]\nm = -2.0\n", "plant.m"),
            ("[plant]\nix = -1e-3\n", "plant.ix"),
            ("[plant]\niz = nan\n", "plant.iz"),
            ("[plant]\nm = \"heavy\"\n", "m"),
            ("[disturbance]\nmass_scale = 0\n", "disturbance.mass_scale"),
            (
                "[disturbance]\nforce = [1.0, inf, 0.0]\n",
                "disturbance.force[1]",
            ),
            ("[disturbance]\nforce = [1.0, 0.0]\n", "force"),
            ("[lqr]\nr = [0.1, 10, 0, 10]\n", "lqr.r[2]"),
            ("[lqr]\nq = [0.1]\n", "q"),
            ("[dlqr.x_theta]\nr = -1\n", "dlqr.x_theta.r"),
            ("[dlqr.z]\nq = [1, nan]\n", "dlqr.z.q[1]"),
            ("[dlqr.x_theta]\nw = 1\n", "w"),
            ("[fl]\nattitude_gains = [10, 0]\n", "fl.attitude_gains[1]"),
            ("[fl]\ndesign = \"pid\"\n", "pid"),
            (
                "[fl]\ndesign = \"lqr\"\nattitude_gains = [1, 2]\n",
                "fl.attitude_gains",
            ),
            ("[fl]\nposition_r = 2\n", "fl.position_r"),
        ] {
            let err = parse(text).unwrap_err();
            assert!(
                err.contains(expect),
                "{text:?}: `{err}` does not name {expect}"
            );
            assert!(err.contains("test.toml"), "{err}");
        }
    }
}
