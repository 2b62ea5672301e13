//! Standard normal functions used by EI / EHVI and QMC sampling.

/// 1/sqrt(2π).
pub const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

pub fn norm_pdf(z: f64) -> f64 {
    INV_SQRT_2PI * (-0.5 * z * z).exp()
}

/// Φ(z) via erfc, accurate in the lower tail (no 1 − x cancellation).
pub fn norm_cdf(z: f64) -> f64 {
    0.5 * libm::erfc(-z * std::f64::consts::FRAC_1_SQRT_2)
}

/// h(z) = φ(z) + zΦ(z) = E[(Z + z)⁺]. The two terms cancel for z ≪ 0, but both are
/// relatively accurate, so the loss is only ~z² ulps: fine until φ underflows (|z| ≈ 38).
pub fn ei_h(z: f64) -> f64 {
    (norm_pdf(z) + z * norm_cdf(z)).max(0.0)
}

/// Inverse of Φ: Acklam's rational approximation, polished by one Halley step on erfc.
pub fn norm_inv_cdf(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] =
        [-5.447_609_879_822_406e1, 1.615_858_368_580_409e2, -1.556_989_798_598_866e2, 6.680_131_188_771_972e1, -1.328_068_155_288_572e1];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const P_LOW: f64 = 0.02425;
    let x = if p < P_LOW {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let e = norm_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_matches_trapezoid_integral_of_pdf() {
        // Independent: integrate φ numerically from −12.
        for &z in &[-3.0, -1.0, 0.0, 0.7, 2.5] {
            let n = 200_000;
            let a = -12.0;
            let h = (z - a) / n as f64;
            let mut s = 0.5 * (norm_pdf(a) + norm_pdf(z));
            for i in 1..n {
                s += norm_pdf(a + i as f64 * h);
            }
            assert!((s * h - norm_cdf(z)).abs() < 1e-9, "z={z}");
        }
    }

    #[test]
    fn inverse_cdf_inverts_cdf() {
        for &p in &[1e-300, 1e-12, 0.001, 0.02425, 0.3, 0.5, 0.9, 0.999_999] {
            let x = norm_inv_cdf(p);
            assert!(((norm_cdf(x) - p) / p).abs() < 1e-12, "p={p}");
        }
    }

    #[test]
    fn ei_h_matches_quadrature() {
        // h(z) = ∫ (t + z)⁺ φ(t) dt, by the trapezoid rule on [−z, 12].
        for &z in &[-8.0, -2.0, 0.0, 1.5] {
            let n = 400_000;
            let a: f64 = -z;
            let b = 12.0;
            let h = (b - a) / n as f64;
            let f = |t: f64| (t + z).max(0.0) * norm_pdf(t);
            let mut s = 0.5 * (f(a) + f(b));
            for i in 1..n {
                s += f(a + i as f64 * h);
            }
            let q = s * h;
            assert!(((q - ei_h(z)) / ei_h(z)).abs() < 1e-6, "z={z}: {q} vs {}", ei_h(z));
        }
    }
}
