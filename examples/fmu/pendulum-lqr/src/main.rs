//! A user's controller of a model of their own, in Rust: the damped pendulum of
//! `examples/fmu/pendulum.py` (an FMU built by PythonFMU) balanced upright by an LQR,
//! reading `theta` and `omega` and writing `u` by name, as [`hil::model_controller_main`] gives
//! them from the run (`HIL_MODEL_OUTPUTS`, `HIL_MODEL_INPUTS`).
//!
//! ```sh
//! cargo build --release -p hil-pendulum-lqr
//! hil run --fmu Pendulum.fmu --fmu-preload "$LIBPYTHON" --sync lockstep \
//!     --param theta0=2.84 --controller-cmd target/release/pendulum-lqr --out pendulum.csv
//! ```
//!
//! The law: u = m g l sin θr − K [θ − θr, ω], K the continuous LQR gain of the pendulum
//! linearized at θr (Q = diag(100, 1), R = 1), solved at start by the rig's Riccati solver.
//! The model's parameters are the FMU's defaults (examples/fmu/pendulum.py); the examples'
//! Python controller (`pendulum_lqr.py`) is the same law.

use anyhow::{Context, anyhow};
use hil_controller::ModelController;
use hil_controller::riccati::solve_care;
use nalgebra::DMatrix;

#[global_allocator]
static ALLOC: hil_loop::alloc_count::CountingAllocator = hil_loop::alloc_count::CountingAllocator;

/// The pendulum FMU's default parameters.
const M: f64 = 1.0;
const L: f64 = 0.5;
const G: f64 = 9.81;
const B: f64 = 0.1;
/// Where the pendulum is held: upright (π from hanging down), its unstable equilibrium.
const THETA_REF: f64 = std::f64::consts::PI;

struct PendulumLqr {
    k: [f64; 2],
    u_ref: f64,
    theta: usize,
    omega: usize,
    u: usize,
}

impl ModelController for PendulumLqr {
    fn name(&self) -> &str {
        "pendulum-lqr"
    }
    fn step(&mut self, _t: f64, y: &[f64], u: &mut [f64]) -> bool {
        let e = [y[self.theta] - THETA_REF, y[self.omega]];
        u[self.u] = self.u_ref - self.k[0] * e[0] - self.k[1] * e[1];
        false
    }
}

fn design() -> anyhow::Result<([f64; 2], f64)> {
    let j = M * L * L;
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -(G / L) * THETA_REF.cos(), -B / j]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0 / j]);
    let q = DMatrix::from_row_slice(2, 2, &[100.0, 0.0, 0.0, 1.0]);
    let r = DMatrix::from_element(1, 1, 1.0);
    let s = solve_care(&a, &b, &q, &r).context("the pendulum's LQR")?;
    Ok(([s.k[(0, 0)], s.k[(0, 1)]], M * G * L * THETA_REF.sin()))
}

fn main() -> std::process::ExitCode {
    hil::model_controller_main("pendulum-lqr", |_course, names| {
        let find = |n: &str, i: Option<usize>| {
            i.ok_or_else(|| {
                anyhow!(
                    "the model has no signal `{n}` (outputs {:?}, inputs {:?})",
                    names.outputs(),
                    names.inputs()
                )
            })
        };
        let (k, u_ref) = design()?;
        Ok(PendulumLqr {
            k,
            u_ref,
            theta: find("theta", names.output("theta"))?,
            omega: find("omega", names.output("omega"))?,
            u: find("u", names.input("u"))?,
        })
    })
}
