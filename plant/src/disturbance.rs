//! Disturbances the controller does not know about: a constant external force switched on at a
//! time t0 with random gusts on top, errors in the plant's mass and inertia, and the errors of
//! what the controller measures (noise on each state, a delay of whole plant steps).

use serde::Deserialize;

use crate::params::{ParamError, check_finite, check_non_negative, check_positive};

/// The largest measurement noise (standard deviation, in each state's unit): with the draws
/// bounded to ±[`crate::sensor::NOISE_BOUND`] σ, a measured state stays within the range every
/// process accepts in a State (1e4) as long as the true one has not diverged (1e3).
pub const MAX_NOISE: f64 = 100.0;
/// The longest measurement delay, in plant steps (the sensor keeps that many past states).
pub const MAX_DELAY_STEPS: u32 = 100_000;

/// What acts on the plant beyond the nominal model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// External force in the world frame (N), e.g. wind, applied for t ≥ `force_t0`.
    pub force: [f64; 3],
    /// Time from which `force` and the gusts act (s).
    pub force_t0: f64,
    /// Standard deviation of the random gust force on each world axis (N); see
    /// [`crate::gust`]. 0: no gusts.
    pub gust: [f64; 3],
    /// Correlation time of the gusts (s).
    pub gust_tau: f64,
    /// The plant's true mass is `mass_scale · m` (the controller still designs with m).
    pub mass_scale: f64,
    /// The plant's true inertia is `inertia_scale[i] · I_i`.
    pub inertia_scale: [f64; 3],
    /// Standard deviation of the white noise added to each state the controller sees, in the
    /// state's own unit (m, m/s, rad, rad/s; state order). 0: exact.
    pub noise: [f64; 12],
    /// The State the controller sees is this many plant steps old.
    pub delay_steps: u32,
    /// Seeds the gusts and the noise (two independent streams).
    pub seed: u64,
}

impl Default for Disturbance {
    fn default() -> Self {
        Self {
            force: [0.0; 3],
            force_t0: 0.0,
            gust: [0.0; 3],
            gust_tau: 1.0,
            mass_scale: 1.0,
            inertia_scale: [1.0; 3],
            noise: [0.0; 12],
            delay_steps: 0,
            seed: 0,
        }
    }
}

impl Disturbance {
    /// The constant external force acting at time `t`.
    #[inline]
    pub fn force_at(&self, t: f64) -> [f64; 3] {
        if t >= self.force_t0 {
            self.force
        } else {
            [0.0; 3]
        }
    }

    /// Whether the controller sees anything but the true state.
    pub fn measurement_errors(&self) -> bool {
        self.delay_steps > 0 || self.noise.iter().any(|s| *s > 0.0)
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        for (i, f) in self.force.iter().enumerate() {
            check_finite(&format!("disturbance.force[{i}]"), *f)?;
        }
        check_non_negative("disturbance.force_t0", self.force_t0)?;
        for (i, s) in self.gust.iter().enumerate() {
            check_non_negative(&format!("disturbance.gust[{i}]"), *s)?;
        }
        check_positive("disturbance.gust_tau", self.gust_tau)?;
        check_positive("disturbance.mass_scale", self.mass_scale)?;
        for (i, s) in self.inertia_scale.iter().enumerate() {
            check_positive(&format!("disturbance.inertia_scale[{i}]"), *s)?;
        }
        for (i, s) in self.noise.iter().enumerate() {
            let key = format!("disturbance.noise[{i}]");
            check_non_negative(&key, *s)?;
            if *s > MAX_NOISE {
                return Err(ParamError::TooLarge {
                    key,
                    value: *s,
                    max: MAX_NOISE,
                });
            }
        }
        if self.delay_steps > MAX_DELAY_STEPS {
            return Err(ParamError::TooLarge {
                key: "disturbance.delay_steps".into(),
                value: f64::from(self.delay_steps),
                max: f64::from(MAX_DELAY_STEPS),
            });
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
    #[serde(default, deserialize_with = "crate::params::exact_array")]
    pub gust: Option<[f64; 3]>,
    pub gust_tau: Option<f64>,
    pub mass_scale: Option<f64>,
    #[serde(default, deserialize_with = "crate::params::exact_array")]
    pub inertia_scale: Option<[f64; 3]>,
    #[serde(default, deserialize_with = "crate::params::exact_array")]
    pub noise: Option<[f64; 12]>,
    pub delay_steps: Option<u32>,
    pub seed: Option<u64>,
}

impl DisturbanceConfig {
    pub fn disturbance(&self) -> Result<Disturbance, ParamError> {
        let d = Disturbance::default();
        let dist = Disturbance {
            force: self.force.unwrap_or(d.force),
            force_t0: self.force_t0.unwrap_or(d.force_t0),
            gust: self.gust.unwrap_or(d.gust),
            gust_tau: self.gust_tau.unwrap_or(d.gust_tau),
            mass_scale: self.mass_scale.unwrap_or(d.mass_scale),
            inertia_scale: self.inertia_scale.unwrap_or(d.inertia_scale),
            noise: self.noise.unwrap_or(d.noise),
            delay_steps: self.delay_steps.unwrap_or(d.delay_steps),
            seed: self.seed.unwrap_or(d.seed),
        };
        dist.validate()?;
        Ok(dist)
    }
}
