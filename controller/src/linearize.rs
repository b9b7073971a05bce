//! Tangent linearization of the model at hover (ERRATA 15): A = ∂(F + GU)/∂χ and B = ∂(F + GU)/∂U
//! at χ̄ = 0 (ψ̄ = 0), Ū = (m·g, 0, 0, 0), Ω̄ on every rotor (so the gyroscopic Ω is 0).

use hil_plant::Params;
use hil_plant::state::*;
use nalgebra::DMatrix;

/// A (12×12) of the model at hover, from its closed form.
pub fn hover_a(p: &Params) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(12, 12);
    for (pos, vel) in [
        (X, VX),
        (Y, VY),
        (Z, VZ),
        (PHI, DPHI),
        (THETA, DTHETA),
        (PSI, DPSI),
    ] {
        a[(pos, vel)] = 1.0;
    }
    // ẍ = (cφ sθ cψ + sφ sψ)·U1/m → ∂/∂θ = g; ÿ = (cφ sθ sψ − sφ cψ)·U1/m → ∂/∂φ = −g.
    a[(VX, THETA)] = p.g;
    a[(VY, PHI)] = -p.g;
    a
}

/// B (12×4) of the model at hover.
pub fn hover_b(p: &Params) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(12, 4);
    b[(VZ, 0)] = 1.0 / p.m;
    b[(DPHI, 1)] = 1.0 / p.ix;
    b[(DTHETA, 2)] = 1.0 / p.iy;
    b[(DPSI, 3)] = 1.0 / p.iz;
    b
}

/// Ū = (m·g, 0, 0, 0).
pub fn hover_inputs(p: &Params) -> [f64; 4] {
    [p.m * p.g, 0.0, 0.0, 0.0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_plant::model::Model;

    /// Central differences of the plant's own model function at hover.
    fn finite_difference_jacobians(p: &Params) -> (DMatrix<f64>, DMatrix<f64>) {
        let model = Model::new(p);
        let u0 = hover_inputs(p);
        let x0 = [0.0; 12];
        let f = |x: &State, u: &[f64; 4]| model.derivative(x, u, 0.0, &[0.0; 3]);
        let mut a = DMatrix::zeros(12, 12);
        for j in 0..12 {
            let h = 1e-6;
            let (mut xp, mut xm) = (x0, x0);
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (f(&xp, &u0), f(&xm, &u0));
            for i in 0..12 {
                a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        let mut b = DMatrix::zeros(12, 4);
        for j in 0..4 {
            let h = 1e-6;
            let (mut up, mut um) = (u0, u0);
            up[j] += h;
            um[j] -= h;
            let (fp, fm) = (f(&x0, &up), f(&x0, &um));
            for i in 0..12 {
                b[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        (a, b)
    }

    #[test]
    fn analytic_jacobians_match_finite_differences_of_the_plant_model() {
        // Also with a non-zero J_TP and unequal inertias, where every coupling term is live.
        for p in [
            Params::default(),
            Params {
                j_tp: 6e-5,
                ix: 7e-3,
                iy: 9e-3,
                ..Params::default()
            },
        ] {
            let (fa, fb) = finite_difference_jacobians(&p);
            let (a, b) = (hover_a(&p), hover_b(&p));
            assert!(
                (&fa - &a).amax() < 1e-6,
                "A differs by {}",
                (&fa - &a).amax()
            );
            assert!(
                (&fb - &b).amax() < 1e-6,
                "B differs by {}",
                (&fb - &b).amax()
            );
        }
    }

    #[test]
    fn hover_inputs_make_the_model_stand_still() {
        let p = Params::default();
        let dx = Model::new(&p).derivative(&[0.0; 12], &hover_inputs(&p), 0.0, &[0.0; 3]);
        assert!(dx.iter().all(|v| v.abs() < 1e-15), "{dx:?}");
    }
}
