//! Algebraic Riccati equations and LQR gains, for any sizes (the Qube is 4 states, 1 input).
//!
//! Continuous: AᵀX + XA − XBR⁻¹BᵀX + Q = 0, K = R⁻¹BᵀX (matrix sign function of the Hamiltonian, then
//! Newton–Kleinman steps to polish). Discrete: X = AᵀXA − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q,
//! K = (R + BᵀXB)⁻¹BᵀXA (structure-preserving doubling). Both return K for u = −K x.

use nalgebra::DMatrix;

use crate::AnalysisError;

const MAX_ITER: usize = 100;

fn check_dims(what: &'static str, a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<(), AnalysisError> {
    let n = a.nrows();
    let m = b.ncols();
    let ok = a.is_square() && b.nrows() == n && q.shape() == (n, n) && r.shape() == (m, m);
    if ok {
        Ok(())
    } else {
        let detail = format!("A {:?}, B {:?}, Q {:?}, R {:?}", a.shape(), b.shape(), q.shape(), r.shape());
        Err(AnalysisError::Dimensions { what, detail })
    }
}

fn inverse(m: &DMatrix<f64>, what: &'static str) -> Result<DMatrix<f64>, AnalysisError> {
    m.clone().try_inverse().ok_or(AnalysisError::Singular { what })
}

fn symmetric(x: DMatrix<f64>) -> DMatrix<f64> {
    (&x + x.transpose()) * 0.5
}

/// Solves AᵀX + XA + W = 0 by the Kronecker form (I⊗Aᵀ + Aᵀ⊗I) vec X = −vec W; fine for small n.
fn lyapunov(a: &DMatrix<f64>, w: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let n = a.nrows();
    let i = DMatrix::<f64>::identity(n, n);
    let at = a.transpose();
    let l = i.kronecker(&at) + at.kronecker(&i);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-w).as_slice());
    let v = l.lu().solve(&rhs).ok_or(AnalysisError::Singular { what: "Lyapunov equation" })?;
    Ok(symmetric(DMatrix::from_column_slice(n, n, v.as_slice())))
}

/// Residual of the continuous ARE, max-abs.
pub fn care_residual(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let rinv = r.clone().try_inverse().unwrap_or_else(|| DMatrix::from_element(r.nrows(), r.ncols(), f64::NAN));
    (a.transpose() * x + x * a - x * b * rinv * b.transpose() * x + q).abs().max()
}

/// Residual of the discrete ARE, max-abs.
pub fn dare_residual(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let s = r + b.transpose() * x * b;
    let sinv = s.try_inverse().unwrap_or_else(|| DMatrix::from_element(r.nrows(), r.ncols(), f64::NAN));
    let atxb = a.transpose() * x * b;
    (a.transpose() * x * a - &atxb * sinv * atxb.transpose() + q - x).abs().max()
}

/// Stabilising solution X of the continuous ARE.
pub fn care(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    check_dims("CARE", a, b, q, r)?;
    let n = a.nrows();
    let g = b * inverse(r, "CARE: R")? * b.transpose();
    // Hamiltonian H = [[A, −G], [−Q, −Aᵀ]]; sign(H) by the scaled Newton iteration Z ← (cZ + (cZ)⁻¹)/2.
    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut converged = false;
    for _ in 0..MAX_ITER {
        let det = z.clone().lu().determinant().abs();
        let zinv = inverse(&z, "CARE: Hamiltonian").map_err(|_| AnalysisError::NoStabilisingSolution { what: "CARE" })?;
        // Determinant scaling speeds up the first iterations; plain Newton near convergence.
        let c = if det.is_finite() && det > 0.0 { det.powf(-1.0 / (2 * n) as f64) } else { 1.0 };
        let next = (&z * c + zinv / c) * 0.5;
        let change = (&next - &z).abs().max();
        z = next;
        if change <= 1e-12 * z.abs().max() {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(AnalysisError::NotConverged { what: "CARE sign iteration", iterations: MAX_ITER });
    }
    // The stable invariant subspace gives [W12; W22 + I] X = −[W11 + I; W21] (least squares).
    let i = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n)).copy_from(&(z.view((n, n), (n, n)) + &i));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(z.view((0, 0), (n, n)) + &i)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-z.view((n, 0), (n, n))));
    let x = lhs.svd(true, true).solve(&rhs, 1e-14).map_err(|_| AnalysisError::Singular { what: "CARE: invariant subspace" })?;
    let mut x = symmetric(x);
    // Newton–Kleinman polish: a stabilising X gives a stabilising K, and each step is a Lyapunov solve.
    let rinv = inverse(r, "CARE: R")?;
    for _ in 0..3 {
        let k = &rinv * b.transpose() * &x;
        let ac = a - b * &k;
        let w = q + k.transpose() * r * &k;
        let next = lyapunov(&ac, &w)?;
        if care_residual(a, b, q, r, &next) < care_residual(a, b, q, r, &x) {
            x = next;
        } else {
            break;
        }
    }
    let k = &rinv * b.transpose() * &x;
    if (a - b * k).complex_eigenvalues().iter().any(|e| e.re >= 0.0) {
        return Err(AnalysisError::NotStabilising { what: "CARE" });
    }
    Ok(x)
}

/// Stabilising solution X of the discrete ARE (structure-preserving doubling: A_k, G_k → 0, H_k → X).
pub fn dare(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    check_dims("DARE", a, b, q, r)?;
    let n = a.nrows();
    let i = DMatrix::<f64>::identity(n, n);
    let mut ak = a.clone();
    let mut gk = b * inverse(r, "DARE: R")? * b.transpose();
    let mut hk = q.clone();
    let mut converged = false;
    for _ in 0..MAX_ITER {
        let w = (&i + &gk * &hk).lu();
        let w_a = w.solve(&ak).ok_or(AnalysisError::NoStabilisingSolution { what: "DARE" })?;
        let w_gat = w.solve(&(&gk * ak.transpose())).ok_or(AnalysisError::NoStabilisingSolution { what: "DARE" })?;
        let h_next = &hk + ak.transpose() * &hk * &w_a;
        let g_next = &gk + &ak * w_gat;
        let a_next = &ak * &w_a;
        let change = (&h_next - &hk).abs().max();
        hk = symmetric(h_next);
        gk = symmetric(g_next);
        ak = a_next;
        if !hk.iter().all(|v| v.is_finite()) {
            return Err(AnalysisError::NoStabilisingSolution { what: "DARE" });
        }
        if change <= 1e-13 * hk.abs().max() {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(AnalysisError::NotConverged { what: "DARE doubling", iterations: MAX_ITER });
    }
    let k = discrete_gain(a, b, r, &hk)?;
    if (a - b * k).complex_eigenvalues().iter().any(|e| e.norm() >= 1.0) {
        return Err(AnalysisError::NotStabilising { what: "DARE" });
    }
    Ok(hk)
}

fn discrete_gain(a: &DMatrix<f64>, b: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let s = r + b.transpose() * x * b;
    Ok(inverse(&s, "DARE: R + BᵀXB")? * b.transpose() * x * a)
}

/// Continuous LQR: K (u = −K x) minimising ∫ xᵀQx + uᵀRu.
pub fn lqr_continuous(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let x = care(a, b, q, r)?;
    Ok(inverse(r, "CARE: R")? * b.transpose() * x)
}

/// Discrete LQR: K (u_k = −K x_k) minimising Σ x_kᵀQx_k + u_kᵀRu_k for x_{k+1} = A x_k + B u_k.
pub fn lqr_discrete(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let x = dare(a, b, q, r)?;
    discrete_gain(a, b, r, &x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn scalar_care_matches_its_closed_form() {
        // 2aX − X²b²/r + q = 0 ⇒ X = r(a + √(a² + b²q/r))/b².
        for (a, b, q, r) in [(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 3.0, 0.1), (10.0, 2.0, 0.5, 8.0)] {
            let x = care(&m(1, 1, &[a]), &m(1, 1, &[b]), &m(1, 1, &[q]), &m(1, 1, &[r])).unwrap()[(0, 0)];
            let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert!((x - exact).abs() < 1e-10 * exact, "{x} vs {exact}");
        }
    }

    #[test]
    fn double_integrator_care_matches_its_closed_form() {
        // A = [[0,1],[0,0]], B = [0,1]ᵀ, Q = I, R = 1: X = [[√3, 1], [1, √3]], K = [1, √3].
        let k = lqr_continuous(&m(2, 2, &[0.0, 1.0, 0.0, 0.0]), &m(2, 1, &[0.0, 1.0]), &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).unwrap();
        assert!((k[(0, 0)] - 1.0).abs() < 1e-10 && (k[(0, 1)] - 3f64.sqrt()).abs() < 1e-10, "{k}");
    }

    #[test]
    fn scalar_dare_matches_its_closed_form() {
        // b = r = 1: X = a²X/(1 + X) + q ⇒ X² + (1 − a² − q)X − q = 0, positive root.
        for (a, q) in [(0.5, 1.0), (1.0, 2.0), (1.3, 0.1), (-3.0, 5.0)] {
            let x = dare(&m(1, 1, &[a]), &m(1, 1, &[1.0]), &m(1, 1, &[q]), &m(1, 1, &[1.0])).unwrap()[(0, 0)];
            let p = 1.0 - a * a - q;
            let exact = (-p + (p * p + 4.0 * q).sqrt()) / 2.0;
            assert!((x - exact).abs() < 1e-10 * exact, "a = {a}: {x} vs {exact}");
        }
    }

    #[test]
    fn wrong_dimensions_are_named() {
        let err = care(&DMatrix::identity(2, 2), &m(3, 1, &[0.0; 3]), &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).unwrap_err();
        assert!(err.to_string().contains("B (3, 1)"), "{err}");
    }

    #[test]
    fn uncontrollable_unstable_mode_is_an_error() {
        // ẋ1 = x1 cannot be reached by u: no stabilising solution.
        let a = m(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        assert!(care(&a, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).is_err());
        let ad = m(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        assert!(dare(&ad, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).is_err());
    }
}
