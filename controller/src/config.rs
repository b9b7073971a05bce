//! The controller's tables of a configuration file: `[lqr]`, `[dlqr.*]`, `[fl]` and `[lqi]`.
//! Every key is optional; the defaults are the paper's.

use serde::Deserialize;
use thiserror::Error;

/// The paper's Q = 0.1·I12 (diagonal).
pub const PAPER_Q: [f64; 12] = [0.1; 12];
/// The paper's R = diag(0.1, 10, 100, 10).
pub const PAPER_R: [f64; 4] = [0.1, 10.0, 100.0, 10.0];
/// Table II as printed (ERRATA 30): attitude (φ, θ, ψ) and position (x, y, z) gains (k1, k2).
pub const TABLE_II_ATTITUDE: [f64; 2] = [10.0, 10.95];
pub const TABLE_II_POSITION: [f64; 2] = [3.16, 4.04];
/// ERRATA 30: the double-integrator LQR weights that reproduce Table II.
pub const TABLE_II_ATTITUDE_WEIGHTS: ([f64; 2], f64) = ([100.0, 100.0], 1.0);
pub const TABLE_II_POSITION_WEIGHTS: ([f64; 2], f64) = ([10.0, 10.0], 1.0);

/// A weight or gain that cannot be used; names the key.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    #[error("`{key}` must be a finite number >= 0, got {value}")]
    NotNonNegative { key: String, value: f64 },
    #[error("`{key}` must be a finite number > 0, got {value}")]
    NotPositive { key: String, value: f64 },
    #[error(
        "`{key}` cannot be set with fl.design = \"lqr\": the gains are designed from the weights"
    )]
    GainsWithLqrDesign { key: &'static str },
    #[error("`{key}` only applies with fl.design = \"lqr\"")]
    WeightsWithTableDesign { key: &'static str },
}

fn non_negative(key: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::NotNonNegative { key, value: v })
    }
}

fn positive(key: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::NotPositive { key, value: v })
    }
}

/// `[lqr]`: the diagonals of Q (12, state order) and R (4, input order).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrConfig {
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub q: Option<[f64; 12]>,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub r: Option<[f64; 4]>,
}

impl LqrConfig {
    pub fn q(&self) -> [f64; 12] {
        self.q.unwrap_or(PAPER_Q)
    }
    pub fn r(&self) -> [f64; 4] {
        self.r.unwrap_or(PAPER_R)
    }
    fn validate(&self) -> Result<(), ConfigError> {
        for (i, v) in self.q().iter().enumerate() {
            non_negative(format!("lqr.q[{i}]"), *v)?;
        }
        for (i, v) in self.r().iter().enumerate() {
            positive(format!("lqr.r[{i}]"), *v)?;
        }
        Ok(())
    }
}

/// The paper's Q extended to the four integrals of `lqi`: 0.1 on every state.
pub const LQI_Q: [f64; 16] = [0.1; 16];

/// `[lqi]`: the diagonals of Q (16: the 12 states, then the integrals of the x, y, z and ψ
/// errors) and R (4).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqiConfig {
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub q: Option<[f64; 16]>,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub r: Option<[f64; 4]>,
}

impl LqiConfig {
    pub fn q(&self) -> [f64; 16] {
        self.q.unwrap_or(LQI_Q)
    }
    pub fn r(&self) -> [f64; 4] {
        self.r.unwrap_or(PAPER_R)
    }
    fn validate(&self) -> Result<(), ConfigError> {
        for (i, v) in self.q().iter().enumerate() {
            non_negative(format!("lqi.q[{i}]"), *v)?;
        }
        for (i, v) in self.r().iter().enumerate() {
            positive(format!("lqi.r[{i}]"), *v)?;
        }
        Ok(())
    }
}

macro_rules! subsystem_weights {
    ($name:ident, $n:literal) => {
        /// One subsystem's weights: the diagonal of its Q (in its state order) and its scalar R.
        #[derive(Debug, Clone, Default, PartialEq, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
            pub q: Option<[f64; $n]>,
            pub r: Option<f64>,
        }

        impl $name {
            pub fn q(&self) -> Option<&[f64]> {
                self.q.as_ref().map(|q| &q[..])
            }
        }
    };
}

subsystem_weights!(SubsystemWeights4, 4);
subsystem_weights!(SubsystemWeights2, 2);

/// `[dlqr.x_theta]` (x, vx, θ, dθ; U3), `[dlqr.y_phi]` (y, vy, φ, dφ; U2), `[dlqr.z]` (z, vz; U1),
/// `[dlqr.psi]` (ψ, dψ; U4). Unset weights are the sub-blocks of `[lqr]`'s Q and R.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DlqrConfig {
    #[serde(default)]
    pub x_theta: SubsystemWeights4,
    #[serde(default)]
    pub y_phi: SubsystemWeights4,
    #[serde(default)]
    pub z: SubsystemWeights2,
    #[serde(default)]
    pub psi: SubsystemWeights2,
}

/// (name, Q diagonal, R) of one subsystem, each `None` when not set.
pub type SubsystemOverride<'a> = (&'static str, Option<&'a [f64]>, Option<f64>);

impl DlqrConfig {
    /// The weights set for each subsystem, in the order of [`crate::dlqr::SUBSYSTEMS`].
    pub fn subsystems(&self) -> [SubsystemOverride<'_>; 4] {
        [
            ("x_theta", self.x_theta.q(), self.x_theta.r),
            ("y_phi", self.y_phi.q(), self.y_phi.r),
            ("z", self.z.q(), self.z.r),
            ("psi", self.psi.q(), self.psi.r),
        ]
    }
}

/// How the feedback-linearization gains are chosen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub enum FlDesign {
    /// Table II as printed (or `attitude_gains` / `position_gains`).
    #[default]
    Table,
    /// LQR of the double integrators with `attitude_q`, `attitude_r`, `position_q`, `position_r`
    /// (defaults: ERRATA 30's weights, which reproduce Table II unrounded).
    Lqr,
}

/// Read as a string, so that a number or a table is told "expected a string" rather than
/// serde's "wanted string or table" of an enum.
impl TryFrom<String> for FlDesign {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        match s.as_str() {
            "table" => Ok(FlDesign::Table),
            "lqr" => Ok(FlDesign::Lqr),
            _ => Err(format!(
                "unknown design {s:?}, expected \"table\" or \"lqr\""
            )),
        }
    }
}

/// `[fl]`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlConfig {
    #[serde(default)]
    pub design: FlDesign,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub attitude_gains: Option<[f64; 2]>,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub position_gains: Option<[f64; 2]>,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub attitude_q: Option<[f64; 2]>,
    pub attitude_r: Option<f64>,
    #[serde(default, deserialize_with = "hil_plant::params::exact_array")]
    pub position_q: Option<[f64; 2]>,
    pub position_r: Option<f64>,
}

impl FlConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        match self.design {
            FlDesign::Table => {
                for (key, set) in [
                    ("fl.attitude_q", self.attitude_q.is_some()),
                    ("fl.attitude_r", self.attitude_r.is_some()),
                    ("fl.position_q", self.position_q.is_some()),
                    ("fl.position_r", self.position_r.is_some()),
                ] {
                    if set {
                        return Err(ConfigError::WeightsWithTableDesign { key });
                    }
                }
                for (key, gains) in [
                    ("fl.attitude_gains", self.attitude_gains),
                    ("fl.position_gains", self.position_gains),
                ] {
                    for (i, v) in gains.unwrap_or([1.0; 2]).iter().enumerate() {
                        positive(format!("{key}[{i}]"), *v)?;
                    }
                }
            }
            FlDesign::Lqr => {
                if self.attitude_gains.is_some() {
                    return Err(ConfigError::GainsWithLqrDesign {
                        key: "fl.attitude_gains",
                    });
                }
                if self.position_gains.is_some() {
                    return Err(ConfigError::GainsWithLqrDesign {
                        key: "fl.position_gains",
                    });
                }
                for (key, q) in [
                    ("fl.attitude_q", self.attitude_q),
                    ("fl.position_q", self.position_q),
                ] {
                    for (i, v) in q.unwrap_or([1.0; 2]).iter().enumerate() {
                        non_negative(format!("{key}[{i}]"), *v)?;
                    }
                }
                for (key, r) in [
                    ("fl.attitude_r", self.attitude_r),
                    ("fl.position_r", self.position_r),
                ] {
                    positive(key.into(), r.unwrap_or(1.0))?;
                }
            }
        }
        Ok(())
    }
}

/// The controller's part of a configuration file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ControllerConfig {
    pub lqr: LqrConfig,
    pub dlqr: DlqrConfig,
    pub fl: FlConfig,
    pub lqi: LqiConfig,
}

impl ControllerConfig {
    /// Checks every weight and gain; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.lqr.validate()?;
        self.lqi.validate()?;
        self.fl.validate()?;
        let d = &self.dlqr;
        for (name, q, r) in d.subsystems() {
            for (i, v) in q.unwrap_or(&[]).iter().enumerate() {
                non_negative(format!("dlqr.{name}.q[{i}]"), *v)?;
            }
            if let Some(r) = r {
                positive(format!("dlqr.{name}.r"), r)?;
            }
        }
        Ok(())
    }
}
