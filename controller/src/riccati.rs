//! A solver of the continuous-time algebraic Riccati equation (CARE)
//!
//! ```text
//! AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0
//! ```
//!
//! by the matrix sign function of the Hamiltonian (Roberts 1971, with determinant scaling),
//! refined by Newton–Kleinman steps in residual-correction form until the residual stops falling.
//! Before it starts it checks that (A, B) is stabilizable, by an orthogonal (staircase) basis of
//! the controllable subspace and the eigenvalues of A on its complement.
//!
//! ```
//! use hil_controller::riccati::solve_care;
//! use nalgebra::DMatrix;
//!
//! // A double integrator with Q = I, R = 1: K = (1, √3).
//! let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
//! let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
//! let sol = solve_care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
//! assert!((sol.k[(0, 0)] - 1.0).abs() < 1e-12);
//! assert!((sol.k[(0, 1)] - 3f64.sqrt()).abs() < 1e-12);
//! assert!(sol.residual < 1e-12);
//! ```

use nalgebra::{Complex, DMatrix};
use thiserror::Error;

use crate::eigen::{eigenvalues, spectral_abscissa};

/// The stabilizing solution of a CARE.
#[derive(Debug, Clone)]
pub struct CareSolution {
    /// P, symmetric positive semidefinite.
    pub p: DMatrix<f64>,
    /// K = R⁻¹BᵀP: the optimal feedback u = −K x.
    pub k: DMatrix<f64>,
    /// ‖AᵀP + PA − PBR⁻¹BᵀP + Q‖_F, absolute.
    pub residual: f64,
    /// Eigenvalues of A − BK, all in the open left half-plane.
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
    pub sign_iterations: usize,
    pub newton_steps: usize,
}

/// Why a CARE has no stabilizing solution here.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CareError {
    #[error("matrix dimensions do not agree: {0}")]
    Dimensions(String),
    #[error("{0} has a non-finite entry")]
    NonFinite(&'static str),
    #[error("R must be symmetric positive definite")]
    RNotPositiveDefinite,
    #[error("Q must be symmetric positive semidefinite (its smallest eigenvalue is {0:e})")]
    QNotPositiveSemidefinite(f64),
    #[error(
        "the pair (A, B) is not stabilizable: {count} uncontrollable mode(s) outside the open left \
         half-plane, e.g. λ = {re:.6} {im:+.6}i; no feedback can move it"
    )]
    NotStabilizable { count: usize, re: f64, im: f64 },
    #[error(
        "no stabilizing solution: the Hamiltonian has eigenvalues on or near the imaginary axis \
         (is (Q, A) detectable? a state with zero weight that A does not damp has no cost)"
    )]
    NoStabilizingSolution,
    #[error(
        "the eigenvalues cannot be computed: a matrix entry is not finite, or the iteration did not converge"
    )]
    EigenvaluesDidNotConverge,
}

/// Solves AᵀP + PA − PBR⁻¹BᵀP + Q = 0 for the stabilizing P.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<CareSolution, CareError> {
    let n = a.nrows();
    check_dims(a, b, q, r)?;
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if mat.iter().any(|v| !v.is_finite()) {
            return Err(CareError::NonFinite(name));
        }
    }
    if !is_symmetric(r) {
        return Err(CareError::RNotPositiveDefinite);
    }
    let r_chol = r
        .clone()
        .cholesky()
        .ok_or(CareError::RNotPositiveDefinite)?;
    if !is_symmetric(q) {
        return Err(CareError::QNotPositiveSemidefinite(f64::NAN));
    }
    let q_min = q.clone().symmetric_eigenvalues().min();
    if q_min < -1e-12 * q.norm().max(1.0) {
        return Err(CareError::QNotPositiveSemidefinite(q_min));
    }
    check_stabilizable(a, b)?;

    let r_inv = r_chol.inverse();
    let g = b * &r_inv * b.transpose();

    // H = [[A, −G], [−Q, −Aᵀ]]; its stable invariant subspace is range([I; P]).
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    let (w, sign_iterations) = matrix_sign(h)?;

    // (W + I)·[I; P] = 0  ⇒  [W12; W22 + I]·P = −[W11 + I; W21], solved in least squares.
    let ident = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &ident));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &ident)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let p = lhs
        .svd(true, true)
        .solve(&rhs, f64::EPSILON)
        .map_err(|_| CareError::NoStabilizingSolution)?;
    let mut p = symmetrize(&p);
    if p.iter().any(|v| !v.is_finite()) {
        return Err(CareError::NoStabilizingSolution);
    }

    // Newton–Kleinman in residual-correction form: (A − GP)ᵀΔ + Δ(A − GP) = −Res(P).
    let mut res = care_residual(a, &g, q, &p);
    let mut newton_steps = 0;
    for _ in 0..20 {
        let acl = a - &g * &p;
        let Some(delta) = solve_lyapunov(&acl, &(-&res)) else {
            break;
        };
        let candidate = symmetrize(&(&p + delta));
        let cand_res = care_residual(a, &g, q, &candidate);
        let (new, old) = (cand_res.norm(), res.norm());
        if new.is_nan() || new >= old {
            break;
        }
        p = candidate;
        res = cand_res;
        newton_steps += 1;
    }

    let k = &r_inv * b.transpose() * &p;
    let closed = a - b * &k;
    let closed_loop_eigenvalues =
        eigenvalues(&closed).ok_or(CareError::EigenvaluesDidNotConverge)?;
    let abscissa = spectral_abscissa(&closed_loop_eigenvalues);
    if abscissa.is_nan() || abscissa >= 0.0 {
        return Err(CareError::NoStabilizingSolution);
    }
    Ok(CareSolution {
        residual: res.norm(),
        p,
        k,
        closed_loop_eigenvalues,
        sign_iterations,
        newton_steps,
    })
}

/// AᵀP + PA − PGP + Q.
pub fn care_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    a.transpose() * p + p * a - p * g * p + q
}

fn check_dims(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(), CareError> {
    let (n, m) = (a.nrows(), b.ncols());
    let bad = |what: String| Err(CareError::Dimensions(what));
    if a.ncols() != n || n == 0 {
        return bad(format!("A is {}×{}, not square", a.nrows(), a.ncols()));
    }
    if b.nrows() != n || m == 0 {
        return bad(format!("B is {}×{}, A is {n}×{n}", b.nrows(), b.ncols()));
    }
    if q.shape() != (n, n) {
        return bad(format!(
            "Q is {}×{}, expected {n}×{n}",
            q.nrows(),
            q.ncols()
        ));
    }
    if r.shape() != (m, m) {
        return bad(format!(
            "R is {}×{}, expected {m}×{m}",
            r.nrows(),
            r.ncols()
        ));
    }
    Ok(())
}

fn is_symmetric(m: &DMatrix<f64>) -> bool {
    (m - m.transpose()).norm() <= 1e-12 * m.norm().max(1.0)
}

fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// sign(H) by the scaled Newton iteration Z ← (Z/c + c·Z⁻¹)/2, c = |det Z|^(1/N).
fn matrix_sign(h: DMatrix<f64>) -> Result<(DMatrix<f64>, usize), CareError> {
    let dim = h.nrows() as f64;
    let mut z = h;
    let mut scale = true;
    for it in 1..=100 {
        let lu = z.clone().lu();
        let log_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
        let z_inv = lu.try_inverse().ok_or(CareError::NoStabilizingSolution)?;
        let c = if scale { (log_det / dim).exp() } else { 1.0 };
        if !c.is_finite() || c == 0.0 {
            return Err(CareError::NoStabilizingSolution);
        }
        let next = (&z / c + z_inv * c) * 0.5;
        let change = (&next - &z).norm() / next.norm();
        z = next;
        if !change.is_finite() {
            return Err(CareError::NoStabilizingSolution);
        }
        // Scaling speeds up the start; near convergence it only adds rounding.
        if change < 1e-2 {
            scale = false;
        }
        if change < 1e-13 {
            return Ok((z, it));
        }
    }
    Err(CareError::NoStabilizingSolution)
}

/// Solves AᵀX + XA = C through the Kronecker form (n ≤ 12 here: a 144×144 LU).
fn solve_lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let ident = DMatrix::<f64>::identity(n, n);
    let at = a.transpose();
    // Column-major vec(): vec(AᵀX) = (I ⊗ Aᵀ)·vec(X), vec(XA) = (Aᵀ ⊗ I)·vec(X).
    let l = ident.kronecker(&at) + at.kronecker(&ident);
    let rhs = DMatrix::from_column_slice(n * n, 1, c.as_slice());
    let x = l.lu().solve(&rhs)?;
    Some(DMatrix::from_column_slice(n, n, x.as_slice()))
}

/// An orthonormal basis of the range of `m` (left singular vectors above `tol`).
fn orth(m: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    let svd = m.clone().svd(true, false);
    let u = svd.u.expect("requested U");
    let keep: Vec<usize> = svd
        .singular_values
        .iter()
        .enumerate()
        .filter(|(_, s)| **s > tol)
        .map(|(i, _)| i)
        .collect();
    DMatrix::from_fn(m.nrows(), keep.len(), |r, c| u[(r, keep[c])])
}

/// Refuses (A, B) when a mode of A outside the open left half-plane is uncontrollable.
pub fn check_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), CareError> {
    let n = a.nrows();
    let tol = 1e-10 * a.norm().max(b.norm()).max(1.0);
    // Block Krylov: span{B, AB, A²B, …}, orthonormalised at every step.
    let mut basis = orth(b, tol);
    let mut block = basis.clone();
    while block.ncols() > 0 && basis.ncols() < n {
        let mut w = a * &block;
        for _ in 0..2 {
            w -= &basis * (basis.transpose() * &w);
        }
        block = orth(&w, tol);
        if block.ncols() > 0 {
            let mut grown = DMatrix::zeros(n, basis.ncols() + block.ncols());
            grown.view_mut((0, 0), basis.shape()).copy_from(&basis);
            grown
                .view_mut((0, basis.ncols()), block.shape())
                .copy_from(&block);
            basis = orth(&grown, 0.5);
        }
    }
    if basis.ncols() >= n {
        return Ok(());
    }
    // The controllable subspace is A-invariant, so on its orthogonal complement U⊥ the
    // uncontrollable modes are the eigenvalues of U⊥ᵀ A U⊥.
    let projector = DMatrix::<f64>::identity(n, n) - &basis * basis.transpose();
    let comp = orth(&projector, 0.5);
    let au = comp.transpose() * a * &comp;
    let eig = eigenvalues(&au).ok_or(CareError::EigenvaluesDidNotConverge)?;
    let bad: Vec<&Complex<f64>> = eig.iter().filter(|e| e.re >= -tol).collect();
    match bad.first() {
        None => Ok(()),
        Some(e) => Err(CareError::NotStabilizable {
            count: bad.len(),
            re: e.re,
            im: e.im,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn double_integrator() -> (DMatrix<f64>, DMatrix<f64>) {
        (
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
        )
    }

    #[test]
    fn double_integrator_gains_are_the_closed_form_of_errata_30() {
        let (a, b) = double_integrator();
        let sol = solve_care(
            &a,
            &b,
            &DMatrix::from_diagonal(&nalgebra::dvector![100.0, 100.0]),
            &DMatrix::identity(1, 1),
        )
        .unwrap();
        assert!((sol.k[(0, 0)] - 10.0).abs() < 1e-12);
        assert!((sol.k[(0, 1)] - 10.954451150103322).abs() < 1e-12);
        let sol = solve_care(
            &a,
            &b,
            &DMatrix::from_diagonal(&nalgebra::dvector![10.0, 10.0]),
            &DMatrix::identity(1, 1),
        )
        .unwrap();
        assert!((sol.k[(0, 0)] - 3.1622776601683795).abs() < 1e-12);
        assert!((sol.k[(0, 1)] - 4.040365740912171).abs() < 1e-12);
        assert!(sol.residual < 1e-12);
    }

    #[test]
    fn an_unstable_system_is_stabilised() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -3.0, 4.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let sol = solve_care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
        assert!(spectral_abscissa(&sol.closed_loop_eigenvalues) < 0.0);
        assert!(sol.residual < 1e-10, "residual {}", sol.residual);
    }

    #[test]
    fn a_non_stabilizable_pair_is_refused_with_its_mode() {
        // Two double integrators, only the first actuated: the second's λ = 0 cannot move.
        let mut a = DMatrix::zeros(4, 4);
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        let mut b = DMatrix::zeros(4, 1);
        b[(1, 0)] = 1.0;
        let err =
            solve_care(&a, &b, &DMatrix::identity(4, 4), &DMatrix::identity(1, 1)).unwrap_err();
        match err {
            CareError::NotStabilizable { count, re, im } => {
                assert_eq!(count, 2);
                assert!(re.abs() < 1e-9 && im.abs() < 1e-9);
            }
            other => panic!("expected NotStabilizable, got {other}"),
        }
        assert!(err.to_string().contains("not stabilizable"));
    }

    #[test]
    fn an_uncontrollable_but_stable_mode_is_accepted() {
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let sol = solve_care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
        assert!(sol.residual < 1e-12);
    }

    #[test]
    fn an_undetectable_weight_is_refused() {
        // Q = 0 on an integrator that A does not damp: the Hamiltonian has λ = 0.
        let (a, b) = double_integrator();
        let err = solve_care(&a, &b, &DMatrix::zeros(2, 2), &DMatrix::identity(1, 1)).unwrap_err();
        assert_eq!(err, CareError::NoStabilizingSolution);
    }

    #[test]
    fn bad_weights_are_refused() {
        let (a, b) = double_integrator();
        let q = DMatrix::identity(2, 2);
        assert_eq!(
            solve_care(&a, &b, &q, &DMatrix::from_element(1, 1, 0.0)).unwrap_err(),
            CareError::RNotPositiveDefinite
        );
        let neg = DMatrix::from_diagonal(&nalgebra::dvector![1.0, -1.0]);
        assert!(matches!(
            solve_care(&a, &b, &neg, &DMatrix::identity(1, 1)).unwrap_err(),
            CareError::QNotPositiveSemidefinite(_)
        ));
        assert!(matches!(
            solve_care(&a, &b, &DMatrix::identity(3, 3), &DMatrix::identity(1, 1)).unwrap_err(),
            CareError::Dimensions(_)
        ));
    }
}
