//! Stability of the sampled closed loop the simulator really runs, and its analytic margins.
//!
//! Loop at sample k: the controller measures the positions y_k = C x_k (the first m plant states),
//! uses the delayed z_k = y_{k−d}, estimates velocities v_k = a v_{k−1} + (1 − a)(z_k − z_{k−1})/Ts,
//! and applies u_k = κ θ [z_k; v_k] over [k, k+1) through the ZOH plant x_{k+1} = Ad x_k + Bd u_k.
//! Quantisation and saturation are ignored. The loop is linear in
//! ξ_k = [x_k; y_{k−1} … y_{k−d}; z_{k−1}; v_{k−1}] (n + m d + 2m states): ξ_{k+1} = Φ ξ_k, stable iff
//! the spectral radius ρ(Φ) < 1.

use furuta_plant::Coefficients;
use nalgebra::{DMatrix, Schur};

use crate::{AnalysisError, linearize, zoh};

/// Resolution of the κ scan of `lower_gain_margin` (absolute).
pub const LOWER_SCAN_STEP: f64 = 0.005;
/// Resolution of the κ scan of `upper_gain_margin` (ratio between grid points).
pub const UPPER_SCAN_RATIO: f64 = 1.01;
/// Bisection steps refining a crossing found by a scan.
const BISECTIONS: usize = 30;

/// A sampled plant with the controller structure above.
#[derive(Debug, Clone)]
pub struct SampledLoop {
    ad: DMatrix<f64>,
    bd: DMatrix<f64>,
    measured: usize,
    ts: f64,
    filter_a: f64,
}

impl SampledLoop {
    /// `ad` (n×n), `bd` (n×1); the first `measured` plant states are the measured positions.
    pub fn new(ad: DMatrix<f64>, bd: DMatrix<f64>, measured: usize, ts: f64, filter_a: f64) -> Result<Self, AnalysisError> {
        let n = ad.nrows();
        if !ad.is_square() || bd.shape() != (n, 1) || measured == 0 || measured > n {
            let detail = format!("Ad {:?}, Bd {:?}, measured {measured}", ad.shape(), bd.shape());
            return Err(AnalysisError::Dimensions { what: "SampledLoop", detail });
        }
        if !(ts.is_finite() && ts > 0.0) {
            return Err(AnalysisError::InvalidArgument { name: "ts", value: ts.to_string(), reason: "must be > 0" });
        }
        Ok(SampledLoop { ad, bd, measured, ts, filter_a })
    }

    /// The Qube linearised about upright, ZOH at `ts`, measuring [α, β].
    pub fn qube(c: &Coefficients, ts: f64, filter_a: f64) -> Result<Self, AnalysisError> {
        let lin = linearize(c);
        let (ad, bd) = zoh(&lin.a, &lin.b, ts);
        SampledLoop::new(ad, bd, 2, ts, filter_a)
    }

    /// Φ of the augmented loop for gains θ = [position gains (m); velocity gains (m)], factor κ, delay d.
    pub fn closed_loop_matrix(&self, theta: &[f64], kappa: f64, d: usize) -> Result<DMatrix<f64>, AnalysisError> {
        let (n, m) = (self.ad.nrows(), self.measured);
        if theta.len() != 2 * m {
            let detail = format!("theta has {} gains, the loop needs {}", theta.len(), 2 * m);
            return Err(AnalysisError::Dimensions { what: "closed_loop_matrix", detail });
        }
        let big_n = n + m * d + 2 * m;
        let line = |j: usize| n + (j - 1) * m; // first index of y_{k−j}, j = 1 … d
        let zprev = n + m * d;
        let vprev = zprev + m;
        // Rows mapping ξ_k to z_k, v_k, u_k.
        let mut z = DMatrix::<f64>::zeros(m, big_n);
        for i in 0..m {
            let col = if d == 0 { i } else { line(d) + i };
            z[(i, col)] = 1.0;
        }
        let c = (1.0 - self.filter_a) / self.ts;
        let mut v = &z * c;
        for i in 0..m {
            v[(i, zprev + i)] -= c;
            v[(i, vprev + i)] += self.filter_a;
        }
        let (tp, tv) = theta.split_at(m);
        let mut u = DMatrix::<f64>::zeros(1, big_n);
        for i in 0..m {
            u += z.row(i) * (kappa * tp[i]) + v.row(i) * (kappa * tv[i]);
        }
        // ξ_{k+1}.
        let mut phi = DMatrix::<f64>::zeros(big_n, big_n);
        phi.view_mut((0, 0), (n, n)).copy_from(&self.ad);
        let mut plant_rows = phi.view_mut((0, 0), (n, big_n));
        plant_rows += &self.bd * &u;
        if d >= 1 {
            for i in 0..m {
                phi[(line(1) + i, i)] = 1.0; // y_k becomes y_{(k+1)−1}
            }
            for j in 2..=d {
                for i in 0..m {
                    phi[(line(j) + i, line(j - 1) + i)] = 1.0;
                }
            }
        }
        phi.view_mut((zprev, 0), (m, big_n)).copy_from(&z);
        phi.view_mut((vprev, 0), (m, big_n)).copy_from(&v);
        Ok(phi)
    }

    /// ρ(Φ): the loop is stable iff < 1.
    pub fn spectral_radius(&self, theta: &[f64], kappa: f64, d: usize) -> Result<f64, AnalysisError> {
        let phi = self.closed_loop_matrix(theta, kappa, d)?;
        spectral_radius_of(phi)
    }

    fn stable(&self, theta: &[f64], kappa: f64, d: usize) -> Result<bool, AnalysisError> {
        Ok(self.spectral_radius(theta, kappa, d)? < 1.0)
    }

    /// Smallest κ* ∈ [0, 1] with the loop stable for every κ in [κ*, 1] (up to the scan resolution
    /// `LOWER_SCAN_STEP`: an unstable island narrower than that can be missed); None if κ = 1 is unstable.
    pub fn lower_gain_margin(&self, theta: &[f64], d: usize) -> Result<Option<f64>, AnalysisError> {
        if !self.stable(theta, 1.0, d)? {
            return Ok(None);
        }
        let steps = (1.0 / LOWER_SCAN_STEP).round() as usize;
        let mut last_stable = 1.0;
        for i in 1..=steps {
            let kappa = (1.0 - i as f64 * LOWER_SCAN_STEP).max(0.0);
            if !self.stable(theta, kappa, d)? {
                return self.bisect(theta, d, kappa, last_stable).map(Some);
            }
            last_stable = kappa;
        }
        Ok(Some(0.0))
    }

    /// Largest κ* ∈ [1, kappa_max] with the loop stable for every κ in [1, κ*] (scan ratio
    /// `UPPER_SCAN_RATIO`); None if κ = 1 is unstable; kappa_max if stable up to there.
    pub fn upper_gain_margin(&self, theta: &[f64], d: usize, kappa_max: f64) -> Result<Option<f64>, AnalysisError> {
        if !self.stable(theta, 1.0, d)? {
            return Ok(None);
        }
        let mut last_stable = 1.0;
        while last_stable < kappa_max {
            let kappa = (last_stable * UPPER_SCAN_RATIO).min(kappa_max);
            if !self.stable(theta, kappa, d)? {
                return self.bisect(theta, d, kappa, last_stable).map(Some);
            }
            last_stable = kappa;
        }
        Ok(Some(kappa_max))
    }

    /// Largest d ≤ d_max (samples) with the loop stable for every delay 0 … d at gain factor κ;
    /// None if d = 0 is unstable.
    pub fn delay_margin(&self, theta: &[f64], kappa: f64, d_max: usize) -> Result<Option<usize>, AnalysisError> {
        let mut margin = None;
        for d in 0..=d_max {
            if !self.stable(theta, kappa, d)? {
                break;
            }
            margin = Some(d);
        }
        Ok(margin)
    }

    /// Between an unstable and a stable κ, the stable end of the boundary.
    fn bisect(&self, theta: &[f64], d: usize, mut unstable: f64, mut stable: f64) -> Result<f64, AnalysisError> {
        for _ in 0..BISECTIONS {
            let mid = 0.5 * (unstable + stable);
            if self.stable(theta, mid, d)? {
                stable = mid;
            } else {
                unstable = mid;
            }
        }
        Ok(stable)
    }
}

/// Largest eigenvalue modulus, via the real Schur form.
pub fn spectral_radius_of(m: DMatrix<f64>) -> Result<f64, AnalysisError> {
    let n = m.nrows();
    let schur = Schur::try_new(m, f64::EPSILON, 1000 * n.max(1))
        .ok_or(AnalysisError::NotConverged { what: "Schur decomposition", iterations: 1000 * n.max(1) })?;
    Ok(schur.complex_eigenvalues().iter().map(|e| e.norm()).fold(0.0, f64::max))
}
