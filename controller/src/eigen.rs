//! Eigenvalues of small real matrices, as the command line and the tests report them.

use nalgebra::{Complex, DMatrix, Schur};

/// The eigenvalues of `m`, sorted by real part then imaginary part, or `None` if the Schur
/// iteration did not converge.
pub fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    let schur = Schur::try_new(m.clone(), f64::EPSILON, 100_000)?;
    let mut eig: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    eig.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    Some(eig)
}

/// The largest real part among `eig` (−∞ for none).
pub fn spectral_abscissa(eig: &[Complex<f64>]) -> f64 {
    eig.iter().map(|e| e.re).fold(f64::NEG_INFINITY, f64::max)
}

/// `[[re, im], ...]`, the JSON form.
pub fn as_pairs(eig: &[Complex<f64>]) -> Vec<[f64; 2]> {
    eig.iter().map(|e| [e.re, e.im]).collect()
}
