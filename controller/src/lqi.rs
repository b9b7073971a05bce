//! LQR with integral action (beyond the paper): the hover linearization augmented with the
//! integrals of the x, y, z and ψ errors, designed by the same CARE solver,
//! U = Ū − K_χ·(χ − χ_ref) − K_ξ·ξ, ξ = ∫(p − p_ref, ψ − ψ_ref) dt.
//!
//! ```text
//! d/dt [e; ξ] = [A 0; C 0]·[e; ξ] + [B; 0]·(U − Ū),   C picks x, y, z, ψ
//! ```
//!
//! A constant error the LQRs turn into a constant position error (a wrong mass, a steady wind)
//! is integrated until U makes up for it: the offset goes to zero. With the paper's weights
//! extended to the integrals (Q = 0.1·I16, R = diag(0.1, 10, 100, 10)) the slowest closed-loop
//! poles are −0.707 ± 0.707i (z and its integral).
//!
//! The integral is kept from one control update to the next: ξ += (t − t_prev)·e(t) at each
//! update (backward Euler over the time between the States answered, so a controller that
//! skips a State integrates over the time it really held), and starts again from 0 when the
//! time goes back (a restarted plant). It has no anti-windup: a flight that holds the rotors at
//! their limits for long winds it up.
//!
//! ```
//! use hil_controller::lqi::{LqiLaw, design};
//! use hil_controller::config::LqiConfig;
//! use hil_plant::Params;
//!
//! let params = Params::default();
//! let mut law = LqiLaw::new(&params, &design(&params, &LqiConfig::default()).unwrap());
//! let mut e = [0.0; 12];
//! e[2] = -0.1; // 10 cm low
//! let first = law.inputs(0.0, &e)[0];
//! let later = law.inputs(1.0, &e)[0];
//! // The longer it stays low, the more thrust.
//! assert!(later > first && first > params.m * params.g);
//! ```

use hil_plant::state::{PSI, X, Y, Z};
use hil_plant::{Inputs, Params, State};
use nalgebra::{DMatrix, DVector};

use crate::config::LqiConfig;
use crate::error::DesignError;
use crate::linearize::{hover_a, hover_b, hover_inputs};
use crate::riccati::{CareSolution, solve_care};

/// The states whose errors are integrated, in the order of ξ.
pub const INTEGRATED: [usize; 4] = [X, Y, Z, PSI];
/// The names of the 16 columns of K: the 12 states, then the 4 integrals.
pub const COLUMNS: [&str; 16] = [
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi", "int_x",
    "int_y", "int_z", "int_psi",
];

/// The designed gains of the integral law.
#[derive(Debug, Clone)]
pub struct LqiDesign {
    /// 4 × 16: the state gains, then the integral gains.
    pub k: [[f64; 16]; 4],
    pub q: [f64; 16],
    pub r: [f64; 4],
    pub care: CareSolution,
}

/// A (16×16) and B (16×4) of the hover linearization augmented with the four integrals.
pub fn augmented(params: &Params) -> (DMatrix<f64>, DMatrix<f64>) {
    let (a, b) = (hover_a(params), hover_b(params));
    let mut aa = DMatrix::zeros(16, 16);
    aa.view_mut((0, 0), (12, 12)).copy_from(&a);
    for (i, &s) in INTEGRATED.iter().enumerate() {
        aa[(12 + i, s)] = 1.0;
    }
    let mut ba = DMatrix::zeros(16, 4);
    ba.view_mut((0, 0), (12, 4)).copy_from(&b);
    (aa, ba)
}

pub fn design(params: &Params, cfg: &LqiConfig) -> Result<LqiDesign, DesignError> {
    let (q, r) = (cfg.q(), cfg.r());
    let (a, b) = augmented(params);
    let care = solve_care(
        &a,
        &b,
        &DMatrix::from_diagonal(&DVector::from_row_slice(&q)),
        &DMatrix::from_diagonal(&DVector::from_row_slice(&r)),
    )
    .map_err(|source| DesignError::Care {
        what: "lqi",
        source,
    })?;
    let mut k = [[0.0; 16]; 4];
    for (i, row) in k.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = care.k[(i, j)];
        }
    }
    Ok(LqiDesign { k, q, r, care })
}

/// The integral law: its gains and the integral so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqiLaw {
    k: [[f64; 16]; 4],
    u_bar: Inputs,
    /// ∫ of the x, y, z, ψ errors.
    xi: [f64; 4],
    /// Time of the last update.
    last_t: Option<f64>,
}

impl LqiLaw {
    pub fn new(params: &Params, design: &LqiDesign) -> Self {
        Self {
            k: design.k,
            u_bar: hover_inputs(params),
            xi: [0.0; 4],
            last_t: None,
        }
    }

    /// U = Ū − K·[e; ξ] for the tracking error `e` (see [`crate::tracking::tracking_error`]) at
    /// time `t`, after adding e over the time since the last update to ξ.
    #[inline]
    pub fn inputs(&mut self, t: f64, e: &State) -> Inputs {
        match self.last_t {
            Some(prev) if t >= prev => {
                let dt = t - prev;
                for (xi, &s) in self.xi.iter_mut().zip(&INTEGRATED) {
                    *xi += dt * e[s];
                }
            }
            // The first update, or the time went back (a new flight): from 0.
            _ => self.xi = [0.0; 4],
        }
        self.last_t = Some(t);
        let mut u = self.u_bar;
        for (ui, row) in u.iter_mut().zip(&self.k) {
            let mut acc = 0.0;
            for j in 0..12 {
                acc += row[j] * e[j];
            }
            for j in 0..4 {
                acc += row[12 + j] * self.xi[j];
            }
            *ui -= acc;
        }
        u
    }

    /// ξ, the integrals of the x, y, z and ψ errors so far.
    pub fn integrals(&self) -> [f64; 4] {
        self.xi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_weights_extended_give_a_stable_loop_with_the_integrals_controllable() {
        let p = Params::default();
        let d = design(&p, &LqiConfig::default()).unwrap();
        assert!(d.care.residual < 1e-10, "{}", d.care.residual);
        let slowest = d
            .care
            .closed_loop_eigenvalues
            .iter()
            .map(|e| e.re)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(slowest < -0.5 && slowest > -1.0, "{slowest}");
        // Every integral acts on its own input: z on U1, x on U3 (pitch), y on U2, ψ on U4.
        for (i, input) in [(12, 2), (13, 1), (14, 0), (15, 3)] {
            assert!(
                d.k[input][i].abs() > 1e-3,
                "K[{input}][{i}] = {}",
                d.k[input][i]
            );
        }
    }

    #[test]
    fn the_integral_restarts_when_the_time_goes_back_and_holds_when_it_stands_still() {
        let p = Params::default();
        let mut law = LqiLaw::new(&p, &design(&p, &LqiConfig::default()).unwrap());
        let mut e = [0.0; 12];
        e[X] = 0.5;
        law.inputs(0.0, &e);
        law.inputs(2.0, &e);
        assert_eq!(law.integrals(), [1.0, 0.0, 0.0, 0.0]);
        law.inputs(2.0, &e);
        assert_eq!(law.integrals(), [1.0, 0.0, 0.0, 0.0]);
        law.inputs(0.0, &e);
        assert_eq!(law.integrals(), [0.0; 4]);
    }
}
