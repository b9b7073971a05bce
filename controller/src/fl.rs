//! Exact feedback linearization (Sec. IV), eqs. (19)–(24) as corrected by ERRATA 20–27.
//!
//! Position loop: ν = p̈_ref − k1·(p − p_ref) − k2·(ṗ − ṗ_ref) (ERRATA 23). Attitude inverse
//! (ERRATA 24): with the desired thrust direction a = (νx, νy, νz + g) rotated by −ψ,
//! θ_d = atan2(cψ νx + sψ νy, νz + g), φ_d = atan2(sψ νx − cψ νy, √((cψ νx + sψ νy)² + (νz + g)²)),
//! and U1 = m(νz + g)/(cφ cθ) (ERRATA 25). Attitude loop: ν_η = −k1·(η − η_d) − k2·(η̇ − η̇_d),
//! then U2..U4 cancel the model's couplings (ERRATA 26–27).
//!
//! `fl` feeds the desired roll and pitch rates η̇_d forward, the analytic derivatives of φ_d and θ_d
//! along the flight: this keeps the cascade stable (ERRATA 31). `fl-paper` uses η̇_d = 0 as printed
//! (eq. 22 with φ̄₂ = θ̄₂ = 0): with the Table II gains its x and y loops are unstable.

use hil_plant::state::*;
use hil_plant::{Inputs, Params, RotorSpeeds, State, model::gyro_speed};
use nalgebra::{Complex, DMatrix};

use crate::config::{
    FlConfig, FlDesign, TABLE_II_ATTITUDE, TABLE_II_ATTITUDE_WEIGHTS, TABLE_II_POSITION,
    TABLE_II_POSITION_WEIGHTS,
};
use crate::eigen::eigenvalues;
use crate::error::DesignError;
use crate::reference::RefSample;
use crate::riccati::solve_care;
use crate::tracking::wrap_angle;

/// The gains (k1, k2) of the attitude loops (φ, θ, ψ) and of the position loops (x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlGains {
    pub attitude: [f64; 2],
    pub position: [f64; 2],
    pub design: FlDesign,
}

/// The gains of the `[fl]` table: Table II as printed by default, or designed by LQR.
pub fn design_gains(cfg: &FlConfig) -> Result<FlGains, DesignError> {
    match cfg.design {
        FlDesign::Table => Ok(FlGains {
            attitude: cfg.attitude_gains.unwrap_or(TABLE_II_ATTITUDE),
            position: cfg.position_gains.unwrap_or(TABLE_II_POSITION),
            design: FlDesign::Table,
        }),
        FlDesign::Lqr => {
            let att = double_integrator_lqr(
                cfg.attitude_q.unwrap_or(TABLE_II_ATTITUDE_WEIGHTS.0),
                cfg.attitude_r.unwrap_or(TABLE_II_ATTITUDE_WEIGHTS.1),
                "fl attitude loop",
            )?;
            let pos = double_integrator_lqr(
                cfg.position_q.unwrap_or(TABLE_II_POSITION_WEIGHTS.0),
                cfg.position_r.unwrap_or(TABLE_II_POSITION_WEIGHTS.1),
                "fl position loop",
            )?;
            Ok(FlGains {
                attitude: att,
                position: pos,
                design: FlDesign::Lqr,
            })
        }
    }
}

fn double_integrator_lqr(q: [f64; 2], r: f64, what: &'static str) -> Result<[f64; 2], DesignError> {
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let sol = solve_care(
        &a,
        &b,
        &DMatrix::from_diagonal(&nalgebra::dvector![q[0], q[1]]),
        &DMatrix::from_element(1, 1, r),
    )
    .map_err(|source| DesignError::Care { what, source })?;
    Ok([sol.k[(0, 0)], sol.k[(0, 1)]])
}

/// The feedback-linearizing law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlLaw {
    m: f64,
    ix: f64,
    iy: f64,
    iz: f64,
    g: f64,
    j_tp: f64,
    ka: [f64; 2],
    kp: [f64; 2],
    rate_feedforward: bool,
}

impl FlLaw {
    /// `rate_feedforward`: true for `fl`, false for `fl-paper`.
    pub fn new(params: &Params, gains: &FlGains, rate_feedforward: bool) -> Self {
        Self {
            m: params.m,
            ix: params.ix,
            iy: params.iy,
            iz: params.iz,
            g: params.g,
            j_tp: params.j_tp,
            ka: gains.attitude,
            kp: gains.position,
            rate_feedforward,
        }
    }

    #[inline]
    pub fn inputs(&self, x: &State, r: &RefSample, omega: &RotorSpeeds) -> Inputs {
        let [kp1, kp2] = self.kp;
        let [ka1, ka2] = self.ka;
        let g = self.g;

        // Position loop: the desired acceleration (eqs. 20, 22 with ERRATA 23).
        let mut ep = [0.0; 3];
        let mut ev = [0.0; 3];
        let mut nu = [0.0; 3];
        for i in 0..3 {
            ep[i] = x[X + i] - r.p[i];
            ev[i] = x[VX + i] - r.v[i];
            nu[i] = r.a[i] - kp1 * ep[i] - kp2 * ev[i];
        }

        let (sphi, cphi) = x[PHI].sin_cos();
        let (sth, cth) = x[THETA].sin_cos();
        let (spsi, cpsi) = x[PSI].sin_cos();

        // Thrust (ERRATA 25) and the attitude that points it along ν (ERRATA 24).
        let h = nu[2] + g;
        let thrust_per_mass = h / (cphi * cth);
        let u1 = self.m * thrust_per_mass;
        let uu = cpsi * nu[0] + spsi * nu[1];
        let ww = spsi * nu[0] - cpsi * nu[1];
        let rr = (uu * uu + h * h).sqrt();
        let theta_d = uu.atan2(h);
        let phi_d = ww.atan2(rr);

        let (dphi_d, dtheta_d) = if self.rate_feedforward {
            // d/dt of φ_d, θ_d along the flight. ν̇ needs the body's acceleration, which this
            // very U1 sets: a = R·e3·U1/m − g·e3 (so a_z = νz).
            let acc = [
                (cphi * sth * cpsi + sphi * spsi) * thrust_per_mass,
                (cphi * sth * spsi - sphi * cpsi) * thrust_per_mass,
                nu[2],
            ];
            let mut dnu = [0.0; 3];
            for i in 0..3 {
                dnu[i] = r.j[i] - kp1 * ev[i] - kp2 * (acc[i] - r.a[i]);
            }
            let dpsi = x[DPSI];
            let du = cpsi * dnu[0] + spsi * dnu[1] - dpsi * ww;
            let dw = spsi * dnu[0] - cpsi * dnu[1] + dpsi * uu;
            let dh = dnu[2];
            let dtheta_d = (h * du - uu * dh) / (uu * uu + h * h);
            let drr = (uu * du + h * dh) / rr;
            let dphi_d = (rr * dw - ww * drr) / (ww * ww + rr * rr);
            (dphi_d, dtheta_d)
        } else {
            (0.0, 0.0)
        };

        // Attitude loop (eq. 22, ERRATA 22) and the inverse of eq. (19) (eq. 24, ERRATA 26–27).
        let (dphi, dth, dpsi) = (x[DPHI], x[DTHETA], x[DPSI]);
        let nu_phi = -ka1 * (x[PHI] - phi_d) - ka2 * (dphi - dphi_d);
        let nu_theta = -ka1 * (x[THETA] - theta_d) - ka2 * (dth - dtheta_d);
        let nu_psi = r.ddpsi - ka1 * wrap_angle(x[PSI] - r.psi) - ka2 * (dpsi - r.dpsi);
        let jo = self.j_tp * gyro_speed(omega);
        [
            u1,
            self.ix * nu_phi - (self.iy - self.iz) * dth * dpsi + jo * dth,
            self.iy * nu_theta - (self.iz - self.ix) * dphi * dpsi - jo * dphi,
            self.iz * nu_psi - (self.ix - self.iy) * dphi * dth,
        ]
    }
}

/// The state matrix of the linearized x-loop cascade, states (x, ẋ, θ, θ̇), at hover:
/// ẍ = g·θ, θ̈ = −ka1·(θ − θ_d) − ka2·(θ̇ − θ̇_d) with θ_d = νx/g and, with rate feedforward,
/// θ̇_d = ν̇x/g = (−kp1·ẋ − kp2·g·θ)/g. Its characteristic polynomial is ERRATA 31's.
pub fn x_loop_cascade(gains: &FlGains, g: f64, rate_feedforward: bool) -> DMatrix<f64> {
    let [kp1, kp2] = gains.position;
    let [ka1, ka2] = gains.attitude;
    let ff = if rate_feedforward { 1.0 } else { 0.0 };
    DMatrix::from_row_slice(
        4,
        4,
        &[
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            g,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            -ka1 * kp1 / g,
            -(ka1 * kp2 + ff * ka2 * kp1) / g,
            -ka1 - ff * ka2 * kp2,
            -ka2,
        ],
    )
}

/// The eigenvalues of [`x_loop_cascade`].
pub fn x_loop_eigenvalues(
    gains: &FlGains,
    g: f64,
    rate_feedforward: bool,
) -> Result<Vec<Complex<f64>>, DesignError> {
    eigenvalues(&x_loop_cascade(gains, g, rate_feedforward)).ok_or(DesignError::Eigenvalues)
}

/// The two poles of s² + k2·s + k1 (one double-integrator loop).
pub fn loop_poles(k: [f64; 2]) -> Result<Vec<Complex<f64>>, DesignError> {
    eigenvalues(&DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -k[0], -k[1]]))
        .ok_or(DesignError::Eigenvalues)
}
