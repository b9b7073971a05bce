//! Physical parameters (Table I of the paper) and their TOML form.

use serde::Deserialize;
use thiserror::Error;

/// Physical parameters of the quadrotor. `Default` is Table I, with g = 9.81 m/s² (the value that
/// gives the paper's Ω̄ = 212.718 rad/s) and J_TP = 0 (ERRATA 34).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Mass (kg).
    pub m: f64,
    /// Moments of inertia about the body axes (kg·m²).
    pub ix: f64,
    pub iy: f64,
    pub iz: f64,
    /// Lift coefficient: thrust of one rotor = b·Ω² (N·s²).
    pub b: f64,
    /// Drag coefficient: reaction torque of one rotor = d·Ω² (N·m·s²).
    pub d: f64,
    /// Distance from the centre of mass to each rotor (m).
    pub l: f64,
    /// Gravity (m/s²).
    pub g: f64,
    /// Rotor inertia for the gyroscopic term (kg·m²).
    pub j_tp: f64,
    /// Rotor speed limit (rad/s); rotors run in [0, omega_max].
    pub omega_max: f64,
    /// Time constant of the motors' first-order lag (s): a rotor reaches a new command as
    /// 1 − e^(−t/τ). 0: the rotors take each command at once (the paper's model).
    pub motor_tau: f64,
}

impl Default for Params {
    fn default() -> Self {
        let (m, b, g) = (1.0, 54.2e-6, 9.81);
        Self {
            m,
            ix: 8.1e-3,
            iy: 8.1e-3,
            iz: 14.2e-3,
            b,
            d: 4.1e-6,
            l: 0.24,
            g,
            j_tp: 0.0,
            omega_max: default_omega_max(m, g, b),
            motor_tau: 0.0,
        }
    }
}

/// ERRATA 35: 4·b·Ω_max² = 2·m·g, the rotors can lift twice the weight.
pub fn default_omega_max(m: f64, g: f64, b: f64) -> f64 {
    (2.0 * m * g / (4.0 * b)).sqrt()
}

impl Params {
    /// The rotor speed of hover, Ω̄ = ½·√(m g / b) (eq. 13, ERRATA 14).
    pub fn hover_rotor_speed(&self) -> f64 {
        0.5 * (self.m * self.g / self.b).sqrt()
    }

    /// Checks that every value is physical; the error names the key (`plant.<name>`).
    pub fn validate(&self) -> Result<(), ParamError> {
        let positive = [
            ("m", self.m),
            ("ix", self.ix),
            ("iy", self.iy),
            ("iz", self.iz),
            ("b", self.b),
            ("d", self.d),
            ("l", self.l),
            ("g", self.g),
            ("omega_max", self.omega_max),
        ];
        for (key, value) in positive {
            check_positive(&format!("plant.{key}"), value)?;
        }
        check_non_negative("plant.j_tp", self.j_tp)?;
        check_non_negative("plant.motor_tau", self.motor_tau)?;
        Ok(())
    }
}

/// A parameter that is not physical.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    #[error("`{key}` must be a finite number, got {value}")]
    NotFinite { key: String, value: f64 },
    #[error("`{key}` must be > 0, got {value}")]
    NotPositive { key: String, value: f64 },
    #[error("`{key}` must be >= 0, got {value}")]
    Negative { key: String, value: f64 },
    #[error("`{key}` must be at most {max}, got {value}")]
    TooLarge { key: String, value: f64, max: f64 },
    /// A value derived from keys that are each physical, but not together (or not in f64):
    /// `keys` are those the user gave, `key = value` joined by `, `.
    #[error("{keys}: {what} = {value}, not a finite speed > 0")]
    Derived {
        keys: String,
        what: &'static str,
        value: f64,
    },
}

pub(crate) fn check_finite(key: &str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ParamError::NotFinite {
            key: key.to_owned(),
            value,
        })
    }
}

/// `value` must be finite and > 0.
pub fn check_positive(key: &str, value: f64) -> Result<(), ParamError> {
    check_finite(key, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::NotPositive {
            key: key.to_owned(),
            value,
        })
    }
}

/// `value` must be finite and >= 0.
pub fn check_non_negative(key: &str, value: f64) -> Result<(), ParamError> {
    check_finite(key, value)?;
    if value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::Negative {
            key: key.to_owned(),
            value,
        })
    }
}

/// `#[serde(default, deserialize_with = "exact_array")]` on an `Option<[f64; N]>` key: exactly N
/// numbers. serde's own `[f64; N]` takes the first N of a longer TOML array and drops the rest
/// without a word.
pub fn exact_array<'de, D, const N: usize>(d: D) -> Result<Option<[f64; N]>, D::Error>
where
    D: serde::Deserializer<'de>,
{
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    <[f64; N]>::try_from(v).map(Some).map_err(|_| {
        serde::de::Error::invalid_length(n, &format!("an array of length {N}").as_str())
    })
}

/// The `[plant]` table of a configuration file. Every key is optional and defaults to Table I;
/// `omega_max` defaults to the ERRATA 35 value for the configured m, g and b.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    pub m: Option<f64>,
    pub ix: Option<f64>,
    pub iy: Option<f64>,
    pub iz: Option<f64>,
    pub b: Option<f64>,
    pub d: Option<f64>,
    pub l: Option<f64>,
    pub g: Option<f64>,
    pub j_tp: Option<f64>,
    pub omega_max: Option<f64>,
    /// A floor at z = 0 ([`crate::plant::PlantOptions::ground`]). Unset: each command's
    /// default (off in `hil sim` and lockstep, the paper's free space; on in the real-time
    /// rigs, free and triggered).
    pub ground: Option<bool>,
    pub motor_tau: Option<f64>,
}

impl PlantConfig {
    /// Table I overridden by the keys that are set, validated: each key on its own, then the
    /// rotor speeds derived from m, g and b (an extreme b gives Ω̄ = 0 or ∞), blamed on those
    /// of the three that are set.
    pub fn params(&self) -> Result<Params, ParamError> {
        let d = Params::default();
        let m = self.m.unwrap_or(d.m);
        let g = self.g.unwrap_or(d.g);
        let b = self.b.unwrap_or(d.b);
        let mut p = Params {
            m,
            ix: self.ix.unwrap_or(d.ix),
            iy: self.iy.unwrap_or(d.iy),
            iz: self.iz.unwrap_or(d.iz),
            b,
            d: self.d.unwrap_or(d.d),
            l: self.l.unwrap_or(d.l),
            g,
            j_tp: self.j_tp.unwrap_or(d.j_tp),
            // Table I's until m, g and b are known to be physical.
            omega_max: self.omega_max.unwrap_or(d.omega_max),
            motor_tau: self.motor_tau.unwrap_or(d.motor_tau),
        };
        p.validate()?;
        // Those of m, g and b the user gave that, back at Table I's, make `speed` usable: the
        // key at fault (all given, if none is alone).
        let usable = |v: f64| v.is_finite() && v > 0.0;
        let check = |what: &'static str, speed: fn(f64, f64, f64) -> f64| {
            let value = speed(m, g, b);
            if usable(value) {
                return Ok(value);
            }
            let given: Vec<(&str, f64)> = [("m", self.m), ("g", self.g), ("b", self.b)]
                .into_iter()
                .filter_map(|(k, v)| v.map(|v| (k, v)))
                .collect();
            let alone: Vec<(&str, f64)> = given
                .iter()
                .copied()
                .filter(|(k, _)| {
                    let at = |key, own, table_one| if *k == key { table_one } else { own };
                    usable(speed(at("m", m, d.m), at("g", g, d.g), at("b", b, d.b)))
                })
                .collect();
            let keys = if alone.is_empty() { given } else { alone };
            let keys: Vec<String> = keys
                .iter()
                .map(|(k, v)| format!("`plant.{k}` = {v:?}"))
                .collect();
            Err(ParamError::Derived {
                keys: keys.join(", "),
                what,
                value,
            })
        };
        check("the hover rotor speed Ω̄ = ½·√(m·g/b)", |m, g, b| {
            Params {
                m,
                g,
                b,
                ..Params::default()
            }
            .hover_rotor_speed()
        })?;
        if self.omega_max.is_none() {
            p.omega_max = check(
                "the rotor speed limit Ω_max = √(2·m·g/(4·b)) (plant.omega_max unset)",
                default_omega_max,
            )?;
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_one_gives_the_papers_hover_speed_and_errata_rotor_limit() {
        let p = Params::default();
        assert!((p.hover_rotor_speed() - 212.718).abs() < 1e-3);
        assert!((p.omega_max - 300.829).abs() < 1e-3);
        assert!((4.0 * p.b * p.omega_max.powi(2) - 2.0 * p.m * p.g).abs() < 1e-12);
    }

    #[test]
    fn non_physical_values_are_refused_with_the_key_named() {
        for (cfg, key) in [
            (
                PlantConfig {
                    m: Some(0.0),
                    ..Default::default()
                },
                "plant.m",
            ),
            (
                PlantConfig {
                    m: Some(-1.0),
                    ..Default::default()
                },
                "plant.m",
            ),
            (
                PlantConfig {
                    iy: Some(-8e-3),
                    ..Default::default()
                },
                "plant.iy",
            ),
            (
                PlantConfig {
                    iz: Some(f64::NAN),
                    ..Default::default()
                },
                "plant.iz",
            ),
            (
                PlantConfig {
                    b: Some(f64::INFINITY),
                    ..Default::default()
                },
                "plant.b",
            ),
            (
                PlantConfig {
                    j_tp: Some(-1e-5),
                    ..Default::default()
                },
                "plant.j_tp",
            ),
            (
                PlantConfig {
                    omega_max: Some(0.0),
                    ..Default::default()
                },
                "plant.omega_max",
            ),
            (
                PlantConfig {
                    motor_tau: Some(-0.01),
                    ..Default::default()
                },
                "plant.motor_tau",
            ),
        ] {
            let err = cfg.params().unwrap_err().to_string();
            assert!(err.contains(key), "{err} should name {key}");
        }
    }

    #[test]
    fn an_extreme_b_or_m_is_blamed_for_the_rotor_speed_it_derives() {
        for (cfg, key) in [
            (
                PlantConfig {
                    b: Some(f64::MAX),
                    ..Default::default()
                },
                "`plant.b` = 1.7976931348623157e308",
            ),
            (
                PlantConfig {
                    b: Some(5e-324),
                    ..Default::default()
                },
                "`plant.b` = 5e-324",
            ),
            (
                PlantConfig {
                    m: Some(f64::MAX),
                    omega_max: Some(300.0),
                    ..Default::default()
                },
                "`plant.m` = 1.7976931348623157e308",
            ),
        ] {
            let err = cfg.params().unwrap_err().to_string();
            assert!(err.contains(key) && err.contains("speed"), "{err}");
            assert!(!err.contains("plant.omega_max`"), "{err}");
        }
        // m and g written at their defaults are not to blame.
        let err = PlantConfig {
            m: Some(1.0),
            g: Some(9.81),
            b: Some(f64::MAX),
            ..Default::default()
        }
        .params()
        .unwrap_err()
        .to_string();
        assert!(
            err.starts_with("`plant.b` = 1.7976931348623157e308: "),
            "{err}"
        );
    }

    #[test]
    fn omega_max_follows_the_configured_mass() {
        let p = PlantConfig {
            m: Some(2.0),
            ..Default::default()
        }
        .params()
        .unwrap();
        assert!((4.0 * p.b * p.omega_max.powi(2) - 2.0 * 2.0 * p.g).abs() < 1e-12);
    }
}
