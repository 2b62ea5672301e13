//! Dense Cholesky with a jitter ladder, returning L and L⁻¹ together.
//!
//! Recursive blocked form: the off-diagonal work is matrix products, which nalgebra hands
//! to `matrixmultiply` (runtime-dispatched SIMD), so the GP fit at a few hundred points
//! stays fast without BLAS.

use crate::error::{OptError, Result};
use nalgebra::DMatrix;

/// Lower factor L (A + jitter·I = L Lᵀ) and its inverse.
#[derive(Clone, Debug)]
pub struct CholFactor {
    pub l: DMatrix<f64>,
    pub linv: DMatrix<f64>,
    /// Jitter that was added to the diagonal (0 if none was needed).
    pub jitter: f64,
}

impl CholFactor {
    pub fn log_det(&self) -> f64 {
        2.0 * (0..self.l.nrows()).map(|i| self.l[(i, i)].ln()).sum::<f64>()
    }

    /// A⁻¹ = L⁻ᵀ L⁻¹.
    pub fn inverse(&self) -> DMatrix<f64> {
        self.linv.tr_mul(&self.linv)
    }

    /// A⁻¹ b.
    pub fn solve(&self, b: &nalgebra::DVector<f64>) -> nalgebra::DVector<f64> {
        self.linv.tr_mul(&(&self.linv * b))
    }
}

/// Relative jitter ladder (times the mean diagonal), tried in order after a plain attempt.
const LADDER: [f64; 6] = [1e-10, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4];

/// Cholesky of a symmetric matrix, adding growing jitter until it succeeds; the error names
/// `what` was being factored and the last jitter tried.
pub fn cholesky_jitter(a: &DMatrix<f64>, what: &'static str) -> Result<CholFactor> {
    let n = a.nrows();
    if n != a.ncols() {
        return Err(OptError::Dimension { what, expected: n, got: a.ncols() });
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(OptError::NonFinite { what });
    }
    if let Some((l, linv)) = chol_inv(a.clone()) {
        return Ok(CholFactor { l, linv, jitter: 0.0 });
    }
    let scale = (0..n).map(|i| a[(i, i)].abs()).sum::<f64>() / n.max(1) as f64;
    let scale = if scale > 0.0 { scale } else { 1.0 };
    let mut last = 0.0;
    for &rel in &LADDER {
        let jitter = rel * scale;
        let mut b = a.clone();
        for i in 0..n {
            b[(i, i)] += jitter;
        }
        if let Some((l, linv)) = chol_inv(b) {
            return Ok(CholFactor { l, linv, jitter });
        }
        last = jitter;
    }
    Err(OptError::Cholesky { what, size: n, jitter: last })
}

const BLOCK: usize = 48;

/// Recursive Cholesky + triangular inverse; None if a pivot is not positive.
fn chol_inv(a: DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    if n <= BLOCK {
        return chol_inv_small(a);
    }
    let n1 = n / 2;
    let n2 = n - n1;
    let a11 = a.view((0, 0), (n1, n1)).into_owned();
    let a21 = a.view((n1, 0), (n2, n1)).into_owned();
    let (l11, i11) = chol_inv(a11)?;
    let l21 = &a21 * i11.transpose();
    let mut s = a.view((n1, n1), (n2, n2)).into_owned();
    s.gemm(-1.0, &l21, &l21.transpose(), 1.0);
    let (l22, i22) = chol_inv(s)?;
    let i21 = -(&i22 * (&l21 * &i11));
    let mut l = DMatrix::zeros(n, n);
    let mut li = DMatrix::zeros(n, n);
    l.view_mut((0, 0), (n1, n1)).copy_from(&l11);
    l.view_mut((n1, 0), (n2, n1)).copy_from(&l21);
    l.view_mut((n1, n1), (n2, n2)).copy_from(&l22);
    li.view_mut((0, 0), (n1, n1)).copy_from(&i11);
    li.view_mut((n1, 0), (n2, n1)).copy_from(&i21);
    li.view_mut((n1, n1), (n2, n2)).copy_from(&i22);
    Some((l, li))
}

fn chol_inv_small(mut a: DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    // Column-oriented (column-major storage): L[j..,j] from the columns to its left.
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    // Forward substitution on the identity, column by column.
    let mut inv = DMatrix::zeros(n, n);
    for c in 0..n {
        inv[(c, c)] = 1.0 / a[(c, c)];
        for i in c + 1..n {
            let mut s = 0.0;
            for k in c..i {
                s -= a[(i, k)] * inv[(k, c)];
            }
            inv[(i, c)] = s / a[(i, i)];
        }
    }
    Some((a, inv))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn random_spd(n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let g = DMatrix::from_fn(n, n, |_, _| rng.random::<f64>() - 0.5);
        &g * g.transpose() + DMatrix::identity(n, n) * 0.1
    }

    #[test]
    fn factor_and_inverse_match_dense_reference() {
        for &n in &[5, 48, 49, 131] {
            let a = random_spd(n, n as u64);
            let f = cholesky_jitter(&a, "test matrix").unwrap();
            assert_eq!(f.jitter, 0.0);
            // Against nalgebra's own (unblocked) Cholesky and LU inverse.
            let reference = a.clone().cholesky().unwrap().l();
            assert!((&f.l - &reference).amax() < 1e-10, "L differs at n={n}");
            let inv = a.clone().try_inverse().unwrap();
            assert!((f.inverse() - &inv).amax() / inv.amax() < 1e-9, "inverse at n={n}");
            let det = a.determinant();
            assert!((f.log_det() - det.ln()).abs() < 1e-8 * det.ln().abs().max(1.0));
        }
    }

    #[test]
    fn jitter_rescues_a_singular_psd_matrix() {
        // Rank-1 PSD matrix: exact Cholesky fails, a tiny jitter succeeds.
        let v = DMatrix::from_fn(6, 1, |i, _| (i + 1) as f64);
        let a = &v * v.transpose();
        let f = cholesky_jitter(&a, "rank-one matrix").unwrap();
        assert!(f.jitter > 0.0);
        let mut aj = a.clone();
        for i in 0..6 {
            aj[(i, i)] += f.jitter;
        }
        assert!((&f.l * f.l.transpose() - aj).amax() < 1e-8);
    }

    #[test]
    fn negative_definite_fails_with_a_named_error() {
        let a = -DMatrix::<f64>::identity(3, 3);
        let e = cholesky_jitter(&a, "ICM covariance").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("ICM covariance") && msg.contains("3x3"), "{msg}");
    }
}
