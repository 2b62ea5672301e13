//! Linearisation of the Qube about the upright equilibrium, and zero-order-hold discretisation.

use furuta_plant::Coefficients;
use nalgebra::DMatrix;

/// ẋ = A x + B V about x = 0 (upright, at rest), V = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization {
    /// 4×4.
    pub a: DMatrix<f64>,
    /// 4×1, input = motor voltage.
    pub b: DMatrix<f64>,
}

/// Analytic Jacobian of the workbook model about upright.
///
/// At β = 0 the mass matrix is M0 = [[J0, −h], [−h, J2]], the Coriolis terms are quadratic (no linear
/// part), sinβ ≈ β, and the smooth Coulomb friction F tanh(α̇/w) has slope F/w. So
/// M0 [α̈, β̈]ᵀ = [b V − d α̇, −Dp β̇ + gS β]ᵀ with b = kt/Rm, d = Dr + kt km/Rm + F/w, and
/// M0⁻¹ = [[J2, h], [h, J0]] / (J0 J2 − h²).
pub fn linearize(c: &Coefficients) -> Linearization {
    let det = c.j0 * c.j2 - c.h * c.h;
    let d_arm = c.dr + c.back_emf_damping + c.coulomb_torque / c.coulomb_width;
    let b_v = c.torque_per_volt;
    #[rustfmt::skip]
    let a = DMatrix::from_row_slice(4, 4, &[
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
        0.0, c.h * c.gs / det, -c.j2 * d_arm / det, -c.h * c.dp / det,
        0.0, c.j0 * c.gs / det, -c.h * d_arm / det, -c.j0 * c.dp / det,
    ]);
    let b = DMatrix::from_column_slice(4, 1, &[0.0, 0.0, c.j2 * b_v / det, c.h * b_v / det]);
    Linearization { a, b }
}

/// Matrix exponential by scaling and squaring with a Taylor series (‖M/2ˢ‖₁ ≤ 1/2, 20 terms: the
/// truncation error is below 0.5²¹/21! ≈ 1e-26 relative).
pub fn expm(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let norm1 = (0..m.ncols()).map(|j| m.column(j).abs().sum()).fold(0.0, f64::max);
    let squarings = if norm1 > 0.5 { (norm1 / 0.5).log2().ceil() as i32 } else { 0 };
    let x = m / 2f64.powi(squarings);
    let mut term = DMatrix::<f64>::identity(n, n);
    let mut sum = term.clone();
    for k in 1..=20 {
        term = &term * &x / k as f64;
        sum += &term;
    }
    for _ in 0..squarings {
        sum = &sum * &sum;
    }
    sum
}

/// Zero-order-hold discretisation at `ts`: [[Ad, Bd], [0, I]] = exp([[A, B], [0, 0]] ts).
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, ts: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * ts));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * ts));
    let e = expm(&aug);
    (e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, m)).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_plant::{Plant, PlantConfig, QubeModel};

    /// Central-difference Jacobian of the plant's own derivative function.
    fn numerical_jacobian(c: &Coefficients) -> (DMatrix<f64>, DMatrix<f64>) {
        let eps = 1e-6;
        let mut a = DMatrix::zeros(4, 4);
        for j in 0..4 {
            let (mut xp, mut xm) = ([0.0; 4], [0.0; 4]);
            xp[j] = eps;
            xm[j] = -eps;
            let (fp, fm) = (c.derivative(&xp, 0.0), c.derivative(&xm, 0.0));
            for i in 0..4 {
                a[(i, j)] = (fp[i] - fm[i]) / (2.0 * eps);
            }
        }
        let (fp, fm) = (c.derivative(&[0.0; 4], eps), c.derivative(&[0.0; 4], -eps));
        let b = DMatrix::from_fn(4, 1, |i, _| (fp[i] - fm[i]) / (2.0 * eps));
        (a, b)
    }

    #[test]
    fn analytic_jacobian_matches_central_differences() {
        let cfg = PlantConfig::default();
        let nominal = QubeModel::default().coefficients();
        let long = *Plant::new(&cfg, "nominal", "mass_10g_long", 0, [0.0; 4]).unwrap().coefficients();
        let twin = *Plant::new(&cfg, "twin", "mass_5g", 0, [0.0; 4]).unwrap().coefficients();
        for c in [nominal, long, twin] {
            let lin = linearize(&c);
            let (a, b) = numerical_jacobian(&c);
            let scale = a.abs().max();
            assert!((&lin.a - &a).abs().max() < 1e-6 * scale, "A {} vs {}", lin.a, a);
            assert!((&lin.b - &b).abs().max() < 1e-6 * b.abs().max(), "B {} vs {}", lin.b, b);
        }
        // And through the free function the brief names.
        let m = QubeModel::default();
        let f = furuta_plant::derivative(&m, &[0.0, 1e-7, 0.0, 0.0], 0.0);
        let lin = linearize(&m.coefficients());
        assert!((f[3] / 1e-7 - lin.a[(3, 1)]).abs() < 1e-5 * lin.a[(3, 1)]);
    }

    #[test]
    fn zoh_of_a_double_integrator_is_exact() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let t = 0.3;
        let (ad, bd) = zoh(&a, &b, t);
        let ad_exact = DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0]);
        let bd_exact = DMatrix::from_row_slice(2, 1, &[t * t / 2.0, t]);
        assert!((ad - ad_exact).abs().max() < 1e-14);
        assert!((bd - bd_exact).abs().max() < 1e-14);
    }

    #[test]
    fn zoh_of_a_diagonal_system_and_exp_of_a_rotation() {
        // ẋ = λ x + u: Ad = e^{λT}, Bd = (e^{λT} − 1)/λ; a large λT exercises the squaring.
        let t = 0.5;
        for lambda in [-30.0, -1.0, 10.55, 40.0] {
            let (ad, bd) = zoh(&DMatrix::from_element(1, 1, lambda), &DMatrix::from_element(1, 1, 1.0), t);
            let e = (lambda * t).exp();
            assert!((ad[(0, 0)] - e).abs() < 1e-12 * e.max(1.0), "λ = {lambda}");
            assert!((bd[(0, 0)] - (e - 1.0) / lambda).abs() < 1e-12 * e.max(1.0), "λ = {lambda}");
        }
        // exp([[0, ω], [−ω, 0]]) = [[cos ω, sin ω], [−sin ω, cos ω]].
        let w = 7.3;
        let r = expm(&DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]));
        let exact = DMatrix::from_row_slice(2, 2, &[w.cos(), w.sin(), -w.sin(), w.cos()]);
        assert!((r - exact).abs().max() < 1e-12);
    }
}
