//! The equations of motion: eq. (9) of the paper as corrected by ERRATA 4–10.
//!
//! ```text
//! ẍ = (cφ sθ cψ + sφ sψ)·U1/m + Fx/m
//! ÿ = (cφ sθ sψ − sφ cψ)·U1/m + Fy/m
//! z̈ = cφ cθ·U1/m − g + Fz/m
//! φ̈ = ((Iy − Iz)·θ̇ψ̇ − J_TP·θ̇·Ω + U2) / Ix
//! θ̈ = ((Iz − Ix)·φ̇ψ̇ + J_TP·φ̇·Ω + U3) / Iy
//! ψ̈ = ((Ix − Iy)·φ̇θ̇ + U4) / Iz
//! ```
//! with Ω = Ω1 − Ω2 + Ω3 − Ω4 and F the external force in the world frame.

use crate::disturbance::Disturbance;
use crate::params::Params;
use crate::state::{self, Inputs, RotorSpeeds, State};

/// The model with its reciprocals precomputed, so that a derivative costs no division.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    m: f64,
    inv_m: f64,
    ix: f64,
    iy: f64,
    iz: f64,
    inv_ix: f64,
    inv_iy: f64,
    inv_iz: f64,
    g: f64,
    j_tp: f64,
}

impl Model {
    /// The nominal model of `params`.
    pub fn new(params: &Params) -> Self {
        Self::scaled(params, 1.0, [1.0; 3])
    }

    /// The plant's true model: `params` with the mass and inertia errors of `dist`.
    pub fn with_errors(params: &Params, dist: &Disturbance) -> Self {
        Self::scaled(params, dist.mass_scale, dist.inertia_scale)
    }

    fn scaled(p: &Params, mass_scale: f64, inertia_scale: [f64; 3]) -> Self {
        let m = p.m * mass_scale;
        let (ix, iy, iz) = (
            p.ix * inertia_scale[0],
            p.iy * inertia_scale[1],
            p.iz * inertia_scale[2],
        );
        Self {
            m,
            inv_m: 1.0 / m,
            ix,
            iy,
            iz,
            inv_ix: 1.0 / ix,
            inv_iy: 1.0 / iy,
            inv_iz: 1.0 / iz,
            g: p.g,
            j_tp: p.j_tp,
        }
    }

    pub fn mass(&self) -> f64 {
        self.m
    }

    pub fn gravity(&self) -> f64 {
        self.g
    }

    /// χ̇ = f(χ, U) for the inputs `u`, the rotor speed sum `omega_gyro` of the gyroscopic term
    /// and the external world-frame force `f_ext`.
    #[inline]
    pub fn derivative(&self, x: &State, u: &Inputs, omega_gyro: f64, f_ext: &[f64; 3]) -> State {
        use state::*;
        let (sphi, cphi) = x[PHI].sin_cos();
        let (sth, cth) = x[THETA].sin_cos();
        let (spsi, cpsi) = x[PSI].sin_cos();
        let thrust = u[0] * self.inv_m;
        let (dphi, dth, dpsi) = (x[DPHI], x[DTHETA], x[DPSI]);
        let jo = self.j_tp * omega_gyro;
        [
            x[VX],
            x[VY],
            x[VZ],
            (cphi * sth * cpsi + sphi * spsi) * thrust + f_ext[0] * self.inv_m,
            (cphi * sth * spsi - sphi * cpsi) * thrust + f_ext[1] * self.inv_m,
            cphi * cth * thrust - self.g + f_ext[2] * self.inv_m,
            dphi,
            dth,
            dpsi,
            ((self.iy - self.iz) * dth * dpsi - jo * dth + u[1]) * self.inv_ix,
            ((self.iz - self.ix) * dphi * dpsi + jo * dphi + u[2]) * self.inv_iy,
            ((self.ix - self.iy) * dphi * dth + u[3]) * self.inv_iz,
        ]
    }
}

/// Ω = Ω1 − Ω2 + Ω3 − Ω4: the net rotor speed about +z_body (rotors 1 and 3 spin about +z_body).
#[inline]
pub fn gyro_speed(omega: &RotorSpeeds) -> f64 {
    omega[0] - omega[1] + omega[2] - omega[3]
}
