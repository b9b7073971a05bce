//! The flight summary: tracking error, attitude, rotor speeds and whether the flight settled,
//! accumulated step by step without allocating (the plant process keeps the same figures).

use hil_link::state::*;
use hil_reference::RefSample;
use serde::{Deserialize, Serialize};

/// The last window over which a flight must have settled to count as stable (s).
pub const SETTLE_WINDOW_S: f64 = 5.0;
/// Over that window, max ‖v‖ must stay below this (m/s) ...
pub const SETTLE_MAX_SPEED: f64 = 0.02;
/// ... and every Euler-angle rate below this (rad/s).
pub const SETTLE_MAX_RATE: f64 = 0.02;

/// Running figures of one flight.
#[derive(Debug, Clone)]
pub struct FlightStats {
    settle_from: f64,
    samples: u64,
    sum_sq_error: f64,
    max_error: f64,
    last_error: f64,
    max_abs_phi: f64,
    max_abs_theta: f64,
    w_min: f64,
    w_max: f64,
    control_updates: u64,
    saturated_updates: u64,
    settle_max_speed: f64,
    settle_max_rate: f64,
    diverged_at: Option<f64>,
}

impl FlightStats {
    /// For a flight that ends at `duration` s.
    pub fn new(duration: f64) -> Self {
        Self {
            settle_from: (duration - SETTLE_WINDOW_S).max(0.0),
            samples: 0,
            sum_sq_error: 0.0,
            max_error: 0.0,
            last_error: f64::NAN,
            max_abs_phi: 0.0,
            max_abs_theta: 0.0,
            w_min: f64::INFINITY,
            w_max: f64::NEG_INFINITY,
            control_updates: 0,
            saturated_updates: 0,
            settle_max_speed: 0.0,
            settle_max_rate: 0.0,
            diverged_at: None,
        }
    }

    /// One plant step: the state at `t`, the reference at `t`, the applied rotor speeds.
    #[inline]
    pub fn record(&mut self, t: f64, x: &State, r: &RefSample, w: &[f64; 4]) {
        let e =
            ((x[X] - r.p[0]).powi(2) + (x[Y] - r.p[1]).powi(2) + (x[Z] - r.p[2]).powi(2)).sqrt();
        self.samples += 1;
        self.sum_sq_error += e * e;
        // `max` ignores NaN; a NaN state is caught as a divergence by the caller.
        self.max_error = self.max_error.max(e);
        self.last_error = e;
        self.max_abs_phi = self.max_abs_phi.max(x[PHI].abs());
        self.max_abs_theta = self.max_abs_theta.max(x[THETA].abs());
        for &wi in w {
            self.w_min = self.w_min.min(wi);
            self.w_max = self.w_max.max(wi);
        }
        if t >= self.settle_from {
            let speed = (x[VX] * x[VX] + x[VY] * x[VY] + x[VZ] * x[VZ]).sqrt();
            let rate = x[DPHI].abs().max(x[DTHETA].abs()).max(x[DPSI].abs());
            self.settle_max_speed = self.settle_max_speed.max(speed);
            self.settle_max_rate = self.settle_max_rate.max(rate);
        }
    }

    /// One controller update, and whether it hit the rotor limits.
    #[inline]
    pub fn control_update(&mut self, saturated: bool) {
        self.control_updates += 1;
        self.saturated_updates += u64::from(saturated);
    }

    /// The flight blew up at `t` and was stopped.
    pub fn diverged(&mut self, t: f64) {
        self.diverged_at.get_or_insert(t);
    }

    /// ‖p − p_ref‖ at the last step recorded (NaN before the first).
    pub fn last_error(&self) -> f64 {
        self.last_error
    }

    pub fn has_diverged(&self) -> bool {
        self.diverged_at.is_some()
    }

    pub fn figures(&self) -> FlightFigures {
        let stable = self.diverged_at.is_none()
            && self.samples > 0
            && self.settle_max_speed < SETTLE_MAX_SPEED
            && self.settle_max_rate < SETTLE_MAX_RATE;
        FlightFigures {
            rms_position_error_m: (self.sum_sq_error / self.samples.max(1) as f64).sqrt(),
            max_position_error_m: self.max_error,
            final_position_error_m: self.last_error,
            max_abs_phi_rad: self.max_abs_phi,
            max_abs_theta_rad: self.max_abs_theta,
            rotor_speed_min_rad_s: self.w_min,
            rotor_speed_max_rad_s: self.w_max,
            control_updates: self.control_updates,
            saturated_control_updates: self.saturated_updates,
            settle_max_speed_m_s: self.settle_max_speed,
            settle_max_angle_rate_rad_s: self.settle_max_rate,
            diverged_at_s: self.diverged_at,
            stable,
        }
    }
}

/// The summary figures, as they appear in `hil sim --json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightFigures {
    /// RMS over every plant step of ‖p − p_ref(t)‖.
    pub rms_position_error_m: f64,
    pub max_position_error_m: f64,
    /// ‖p − p_ref‖ at the last step.
    pub final_position_error_m: f64,
    pub max_abs_phi_rad: f64,
    pub max_abs_theta_rad: f64,
    pub rotor_speed_min_rad_s: f64,
    pub rotor_speed_max_rad_s: f64,
    pub control_updates: u64,
    pub saturated_control_updates: u64,
    /// Over the last 5 s: max ‖v‖ and max |φ̇|, |θ̇|, |ψ̇|.
    pub settle_max_speed_m_s: f64,
    pub settle_max_angle_rate_rad_s: f64,
    /// When the flight left any physical range and was stopped.
    pub diverged_at_s: Option<f64>,
    /// No blow-up, and over the last 5 s max ‖v‖ < 0.02 m/s and max |angle rate| < 0.02 rad/s.
    pub stable: bool,
}
