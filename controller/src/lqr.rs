//! Centralized LQR (Sec. III-A): one CARE on the 12-state hover linearization,
//! U = Ū − K(χ − χ_ref).

use hil_plant::{Inputs, Params, State};
use nalgebra::{DMatrix, DVector};

use crate::config::LqrConfig;
use crate::error::DesignError;
use crate::linearize::{hover_a, hover_b, hover_inputs};
use crate::riccati::{CareSolution, solve_care};

/// The designed gains of the centralized law.
#[derive(Debug, Clone)]
pub struct LqrDesign {
    pub k: [[f64; 12]; 4],
    pub q: [f64; 12],
    pub r: [f64; 4],
    pub care: CareSolution,
}

pub fn design(params: &Params, cfg: &LqrConfig) -> Result<LqrDesign, DesignError> {
    let (q, r) = (cfg.q(), cfg.r());
    let care = solve_care(
        &hover_a(params),
        &hover_b(params),
        &DMatrix::from_diagonal(&DVector::from_row_slice(&q)),
        &DMatrix::from_diagonal(&DVector::from_row_slice(&r)),
    )
    .map_err(|source| DesignError::Care {
        what: "lqr",
        source,
    })?;
    let mut k = [[0.0; 12]; 4];
    for (i, row) in k.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = care.k[(i, j)];
        }
    }
    Ok(LqrDesign { k, q, r, care })
}

/// The centralized law: a 4×12 gain on the tracking error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrLaw {
    k: [[f64; 12]; 4],
    u_bar: Inputs,
}

impl LqrLaw {
    pub fn new(params: &Params, design: &LqrDesign) -> Self {
        Self {
            k: design.k,
            u_bar: hover_inputs(params),
        }
    }

    /// U = Ū − K·e for the tracking error `e` (see [`crate::tracking::tracking_error`]).
    #[inline]
    pub fn inputs(&self, e: &State) -> Inputs {
        let mut u = self.u_bar;
        for (ui, row) in u.iter_mut().zip(&self.k) {
            let mut acc = 0.0;
            for j in 0..12 {
                acc += row[j] * e[j];
            }
            *ui -= acc;
        }
        u
    }
}
