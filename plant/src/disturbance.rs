//! Disturbances the controller does not know about: a constant external force switched on at a
//! time t0, and errors in the plant's mass and inertia.

use serde::Deserialize;

use crate::params::{ParamError, check_finite, check_non_negative, check_positive};

/// What acts on the plant beyond the nominal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// External force in the world frame (N), e.g. wind, applied for t ≥ `force_t0`.
    pub force: [f64; 3],
    /// Time from which `force` acts (s).
    pub force_t0: f64,
    /// The plant's true mass is `mass_scale · m` (the controller still designs with m).
    pub mass_scale: f64,
    /// The plant's true inertia is `inertia_scale[i] · I_i`.
    pub inertia_scale: [f64; 3],
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            force: [0.0; 3],
            force_t0: 0.0,
            mass_scale: 1.0,
            inertia_scale: [1.0; 3],
        }
    }
}

impl Disturbance {
    /// The external force acting at time `t`.
    #[inline]
    pub fn force_at(&self, t: f64) -> [f64; 3] {
        if t >= self.force_t0 {
            self.force
        } else {
            [0.0; 3]
        }
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        for (i, f) in self.force.iter().enumerate() {
            check_finite(&format!("disturbance.force[{i}]"), *f)?;
        }
        check_non_negative("disturbance.force_t0", self.force_t0)?;
        check_positive("disturbance.mass_scale", self.mass_scale)?;
        for (i, s) in self.inertia_scale.iter().enumerate() {
            check_positive(&format!("disturbance.inertia_scale[{i}]"), *s)?;
        }
        Ok(())
    }
}

/// The `[disturbance]` table of a configuration file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    #[serde(default, deserialize_with = "crate::params::exact_array")]
    pub force: Option<[f64; 3]>,
    pub force_t0: Option<f64>,
    pub mass_scale: Option<f64>,
    #[serde(default, deserialize_with = "crate::params::exact_array")]
    pub inertia_scale: Option<[f64; 3]>,
}

impl DisturbanceConfig {
    pub fn disturbance(&self) -> Result<Disturbance, ParamError> {
        let d = Disturbance::default();
        let dist = Disturbance {
            force: self.force.unwrap_or(d.force),
            force_t0: self.force_t0.unwrap_or(d.force_t0),
            mass_scale: self.mass_scale.unwrap_or(d.mass_scale),
            inertia_scale: self.inertia_scale.unwrap_or(d.inertia_scale),
        };
        dist.validate()?;
        Ok(dist)
    }
}
