//! The configuration file (`--config FILE.toml`): every table and key is optional.
//!
//! ```toml
//! [plant]            # Table I; any of m, ix, iy, iz, b, d, l, g, j_tp, omega_max
//! m = 1.0
//!
//! [disturbance]      # what the controller does not know
//! force = [0.5, 0.0, 0.0]   # N, world frame
//! force_t0 = 12.0           # s
//! mass_scale = 1.1
//! inertia_scale = [1.0, 1.0, 1.2]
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
//! ```

use std::path::{Path, PathBuf};

use hil_controller::ControllerConfig;
use hil_controller::config::{ConfigError, DlqrConfig, FlConfig, LqrConfig};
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
}

/// A configuration, parsed and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub params: Params,
    pub disturbance: Disturbance,
    pub controller: ControllerConfig,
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
        };
        controller.validate()?;
        Ok(Self {
            params,
            disturbance,
            controller,
        })
    }

    /// Parses TOML text; `path` names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigLoadError> {
        let file: ConfigFile = toml::from_str(text).map_err(|e| ConfigLoadError::Parse {
            path: path.to_owned(),
            key: e.span().and_then(|span| key_at(text, span.start)),
            message: e.to_string().trim_end().to_owned(),
        })?;
        Self::from_file(file).map_err(|source| ConfigLoadError::Invalid {
            path: path.to_owned(),
            source,
        })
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
    fn an_empty_file_is_the_paper() {
        let c = parse("").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.params, Params::default());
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
