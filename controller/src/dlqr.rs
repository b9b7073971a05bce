//! Decentralized LQR (Sec. III-B): the four subsystems of eqs. (15)–(18) with the pairing of
//! ERRATA 17–18, each designed by its own CARE and evaluated as its own small loop.
//!
//! | subsystem | states              | input | A                         | B          |
//! |-----------|---------------------|-------|---------------------------|------------|
//! | x–θ       | x, vx, θ, dθ        | U3    | chain with A[1,2] = +g    | 1/Iy       |
//! | y–φ       | y, vy, φ, dφ        | U2    | chain with A[1,2] = −g    | 1/Ix       |
//! | z         | z, vz               | U1    | double integrator         | 1/m        |
//! | ψ         | ψ, dψ               | U4    | double integrator         | 1/Iz       |

use hil_plant::state::*;
use hil_plant::{Inputs, Params};
use nalgebra::{DMatrix, DVector};

use crate::config::ControllerConfig;
use crate::error::DesignError;
use crate::linearize::{hover_a, hover_b, hover_inputs};
use crate::riccati::{CareSolution, solve_care};

/// One designed subsystem.
#[derive(Debug, Clone)]
pub struct SubsystemDesign {
    pub name: &'static str,
    /// Index of its input in U (0 = U1).
    pub input: usize,
    /// Indices of its states in χ.
    pub states: Vec<usize>,
    pub q: Vec<f64>,
    pub r: f64,
    pub care: CareSolution,
}

impl SubsystemDesign {
    pub fn gains(&self) -> Vec<f64> {
        self.care.k.row(0).iter().copied().collect()
    }
}

#[derive(Debug, Clone)]
pub struct DlqrDesign {
    pub subsystems: Vec<SubsystemDesign>,
    /// The four gain rows placed into a 4×12 matrix (zeros off the subsystems).
    pub k: [[f64; 12]; 4],
}

/// The subsystems in a fixed order: name, input, states.
pub const SUBSYSTEMS: [(&str, usize, &[usize]); 4] = [
    ("x_theta", 2, &[X, VX, THETA, DTHETA]),
    ("y_phi", 1, &[Y, VY, PHI, DPHI]),
    ("z", 0, &[Z, VZ]),
    ("psi", 3, &[PSI, DPSI]),
];

pub fn design(params: &Params, cfg: &ControllerConfig) -> Result<DlqrDesign, DesignError> {
    let (a, b) = (hover_a(params), hover_b(params));
    let (q_full, r_full) = (cfg.lqr.q(), cfg.lqr.r());
    let mut subsystems = Vec::with_capacity(4);
    let mut k = [[0.0; 12]; 4];
    for ((name, input, states), (_, q_over, r_over)) in SUBSYSTEMS.iter().zip(cfg.dlqr.subsystems())
    {
        let n = states.len();
        // The sub-blocks of the 12-state model (ERRATA 17–19).
        let a_s = DMatrix::from_fn(n, n, |i, j| a[(states[i], states[j])]);
        let b_s = DMatrix::from_fn(n, 1, |i, _| b[(states[i], *input)]);
        let q = q_over.map_or_else(
            || states.iter().map(|&s| q_full[s]).collect(),
            <[f64]>::to_vec,
        );
        let r = r_over.unwrap_or(r_full[*input]);
        let care = solve_care(
            &a_s,
            &b_s,
            &DMatrix::from_diagonal(&DVector::from_row_slice(&q)),
            &DMatrix::from_element(1, 1, r),
        )
        .map_err(|source| DesignError::Care { what: name, source })?;
        for (j, &s) in states.iter().enumerate() {
            k[*input][s] = care.k[(0, j)];
        }
        subsystems.push(SubsystemDesign {
            name,
            input: *input,
            states: states.to_vec(),
            q,
            r,
            care,
        });
    }
    Ok(DlqrDesign { subsystems, k })
}

/// One subsystem's loop: `U[input] −= k · e[states]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Loop<const N: usize> {
    input: usize,
    states: [usize; N],
    k: [f64; N],
}

impl<const N: usize> Loop<N> {
    fn new(d: &SubsystemDesign) -> Self {
        let mut states = [0; N];
        let mut k = [0.0; N];
        for j in 0..N {
            states[j] = d.states[j];
            k[j] = d.care.k[(0, j)];
        }
        Self {
            input: d.input,
            states,
            k,
        }
    }

    #[inline]
    fn apply(&self, e: &State, u: &mut Inputs) {
        let mut acc = 0.0;
        for j in 0..N {
            acc += self.k[j] * e[self.states[j]];
        }
        u[self.input] -= acc;
    }
}

/// The decentralized law: four independent loops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DlqrLaw {
    x_theta: Loop<4>,
    y_phi: Loop<4>,
    z: Loop<2>,
    psi: Loop<2>,
    u_bar: Inputs,
}

impl DlqrLaw {
    pub fn new(params: &Params, design: &DlqrDesign) -> Self {
        let s = &design.subsystems;
        Self {
            x_theta: Loop::new(&s[0]),
            y_phi: Loop::new(&s[1]),
            z: Loop::new(&s[2]),
            psi: Loop::new(&s[3]),
            u_bar: hover_inputs(params),
        }
    }

    #[inline]
    pub fn inputs(&self, e: &State) -> Inputs {
        let mut u = self.u_bar;
        self.x_theta.apply(e, &mut u);
        self.y_phi.apply(e, &mut u);
        self.z.apply(e, &mut u);
        self.psi.apply(e, &mut u);
        u
    }
}
