//! Eigenvalues of small real matrices, as the command line and the tests report them.

use nalgebra::{Complex, DMatrix, Schur};

/// The eigenvalues of `m`, sorted by real part then imaginary part, or `None` if an entry is not
/// finite or the Schur iteration did not converge.
pub fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    // A non-finite entry never converges: no answer at once rather than after every iteration.
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // The iteration on m / 2^k, its largest entry near 1, and the eigenvalues scaled back: the
    // same numbers (a power of two scales exactly), but entries near f64::MAX (an extreme gain
    // of a config file) no longer overflow into a NaN that never converges.
    let max = m.amax();
    let k = if max > 0.0 {
        (max.log2().round() as i32).clamp(-1000, 1000)
    } else {
        0
    };
    let scale = 2f64.powi(k);
    let schur = Schur::try_new(m / scale, f64::EPSILON, 100_000)?;
    let mut eig: Vec<Complex<f64>> = schur
        .complex_eigenvalues()
        .iter()
        .map(|e| e * scale)
        .collect();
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
