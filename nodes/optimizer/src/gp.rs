//! Zero-mean GP with a Matérn 5/2 ARD kernel on inputs in [0, 1]^d, and its intrinsic
//! coregionalisation (ICM) multi-output form K = B ⊗ k, B = W Wᵀ + diag(κ), with a noise
//! variance per output. For one output B = [1] and it is the plain GP.
//!
//! Hyperpriors (DESIGN §3, GPy conventions): log ℓ ~ N(1, 3²), log σ_f ~ N(0.35, 1),
//! W_ij ~ N(0, 1), κ_i ~ N(0, 1) restricted to κ > 0 (GPy puts the prior on the value).
//! Noise has a flat prior in log space within a box (its floor is configurable).
//! The MAP fit works in u = log θ and adds the Jacobian (for κ: + u), as GPy does.

use crate::error::{OptError, Result};
use crate::lbfgs::{LbfgsOptions, minimize_box};
use crate::linalg::cholesky_jitter;
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

pub const LENGTHSCALE_PRIOR: (f64, f64) = (1.0, 3.0);
pub const SIGNAL_STD_PRIOR: (f64, f64) = (0.35, 1.0);
const LN_2PI: f64 = 1.837_877_066_409_345_3;
const SQRT5: f64 = 2.236_067_977_499_79;

/// Matérn 5/2 correlation as a function of r² (scaled distance), and dM/d(r²).
/// dM/d(r²) = −(5/6)(1 + √5 r) e^{−√5 r} has no singularity at r = 0.
#[inline]
pub fn matern52(r2: f64) -> (f64, f64) {
    let r = r2.max(0.0).sqrt();
    let e = (-SQRT5 * r).exp();
    let m = (1.0 + SQRT5 * r + 5.0 / 3.0 * r2) * e;
    let dm = -5.0 / 6.0 * (1.0 + SQRT5 * r) * e;
    (m, dm)
}

/// Shape of the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpSpec {
    pub dim: usize,
    pub outputs: usize,
    /// Rank of W (ignored for one output).
    pub rank: usize,
    /// Floor of every noise variance, in standardised units.
    pub min_noise_var: f64,
    /// Standardise each output to mean 0, std 1 before fitting (predictions are mapped back).
    pub standardize: bool,
}

impl GpSpec {
    pub fn new(dim: usize, outputs: usize, rank: usize) -> Self {
        Self { dim, outputs, rank: rank.max(1), min_noise_var: 1e-6, standardize: true }
    }
    fn icm(&self) -> bool {
        self.outputs > 1
    }
    pub fn n_params(&self) -> usize {
        let m = self.outputs;
        self.dim + 1 + if self.icm() { m * self.rank + m } else { 0 } + m
    }

    /// Box for the log-space parameter vector; keeps the fit away from degenerate corners.
    pub fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        let mut push = |a: f64, b: f64, k: usize| {
            for _ in 0..k {
                lo.push(a);
                hi.push(b);
            }
        };
        push(1e-2f64.ln(), 1e2f64.ln(), self.dim);
        push(1e-2f64.ln(), 1e2f64.ln(), 1);
        if self.icm() {
            push(-10.0, 10.0, self.outputs * self.rank);
            push(1e-6f64.ln(), 1e2f64.ln(), self.outputs);
        }
        push(self.min_noise_var.ln(), 10f64.ln(), self.outputs);
        (lo, hi)
    }

    /// A neutral start: ℓ = 0.5, σ_f = 1, small W, κ = 0.5, noise 1e-3 (W = 0 would be a
    /// saddle: the likelihood gradient in W vanishes there).
    pub fn default_params(&self) -> GpParams {
        let m = self.outputs;
        let mut p = GpParams {
            log_lengthscales: vec![0.5f64.ln(); self.dim],
            log_signal_std: 0.0,
            w: if self.icm() { vec![0.3; m * self.rank] } else { vec![] },
            log_kappa: if self.icm() { vec![0.5f64.ln(); m] } else { vec![] },
            log_noise_var: vec![1e-3f64.max(self.min_noise_var).ln(); m],
        };
        p.clamp(self);
        p
    }

    /// One draw from the hyperprior (noise: log-uniform over its box), clamped to the box.
    pub fn sample_prior<R: Rng>(&self, rng: &mut R) -> GpParams {
        let m = self.outputs;
        let mut n = || rng.sample::<f64, _>(StandardNormal);
        let log_lengthscales = (0..self.dim).map(|_| LENGTHSCALE_PRIOR.0 + LENGTHSCALE_PRIOR.1 * n()).collect();
        let log_signal_std = SIGNAL_STD_PRIOR.0 + SIGNAL_STD_PRIOR.1 * n();
        let w = if self.icm() { (0..m * self.rank).map(|_| n()).collect() } else { vec![] };
        let log_kappa = if self.icm() { (0..m).map(|_| n().abs().max(1e-6).ln()).collect() } else { vec![] };
        let (lo, hi) = self.bounds();
        let k = lo.len() - m;
        let log_noise_var = (0..m).map(|j| lo[k + j] + (hi[k + j] - lo[k + j]) * rng.random::<f64>() * 0.5).collect();
        let mut p = GpParams { log_lengthscales, log_signal_std, w, log_kappa, log_noise_var };
        p.clamp(self);
        p
    }

    /// Log prior density of the log-space vector u (Jacobians included) and its gradient.
    pub fn log_prior(&self, u: &[f64]) -> (f64, Vec<f64>) {
        let mut g = vec![0.0; u.len()];
        let mut lp = 0.0;
        let gauss = |x: f64, mu: f64, s: f64| (-0.5 * ((x - mu) / s).powi(2) - s.ln() - 0.5 * LN_2PI, -(x - mu) / (s * s));
        let mut i = 0;
        for _ in 0..self.dim {
            let (v, d) = gauss(u[i], LENGTHSCALE_PRIOR.0, LENGTHSCALE_PRIOR.1);
            lp += v;
            g[i] = d;
            i += 1;
        }
        let (v, d) = gauss(u[i], SIGNAL_STD_PRIOR.0, SIGNAL_STD_PRIOR.1);
        lp += v;
        g[i] = d;
        i += 1;
        if self.icm() {
            for _ in 0..self.outputs * self.rank {
                let (v, d) = gauss(u[i], 0.0, 1.0);
                lp += v;
                g[i] = d;
                i += 1;
            }
            for _ in 0..self.outputs {
                // κ = e^u, prior N(κ; 0, 1) on κ > 0, Jacobian e^u ⇒ −κ²/2 + u.
                let k = u[i].exp();
                lp += -0.5 * k * k + u[i] - 0.5 * LN_2PI + std::f64::consts::LN_2;
                g[i] = -k * k + 1.0;
                i += 1;
            }
        }
        (lp, g)
    }
}

/// Hyperparameters in log space (W unconstrained).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GpParams {
    pub log_lengthscales: Vec<f64>,
    pub log_signal_std: f64,
    /// outputs × rank, row-major.
    pub w: Vec<f64>,
    pub log_kappa: Vec<f64>,
    pub log_noise_var: Vec<f64>,
}

impl GpParams {
    pub fn to_vec(&self) -> Vec<f64> {
        let mut u = self.log_lengthscales.clone();
        u.push(self.log_signal_std);
        u.extend(&self.w);
        u.extend(&self.log_kappa);
        u.extend(&self.log_noise_var);
        u
    }
    pub fn from_vec(spec: &GpSpec, u: &[f64]) -> Self {
        let d = spec.dim;
        let m = spec.outputs;
        let nw = if spec.icm() { m * spec.rank } else { 0 };
        let nk = if spec.icm() { m } else { 0 };
        Self {
            log_lengthscales: u[..d].to_vec(),
            log_signal_std: u[d],
            w: u[d + 1..d + 1 + nw].to_vec(),
            log_kappa: u[d + 1 + nw..d + 1 + nw + nk].to_vec(),
            log_noise_var: u[d + 1 + nw + nk..].to_vec(),
        }
    }
    fn clamp(&mut self, spec: &GpSpec) {
        let (lo, hi) = spec.bounds();
        let u: Vec<f64> = self.to_vec().iter().zip(lo.iter().zip(&hi)).map(|(v, (a, b))| v.clamp(*a, *b)).collect();
        *self = Self::from_vec(spec, &u);
    }
    fn check(&self, spec: &GpSpec) -> Result<()> {
        let got = self.to_vec().len();
        if got != spec.n_params() {
            return Err(OptError::Dimension { what: "GP hyperparameter vector", expected: spec.n_params(), got });
        }
        Ok(())
    }
    /// B = W Wᵀ + diag(κ) (or [1] for one output).
    pub fn coregionalisation(&self, spec: &GpSpec) -> DMatrix<f64> {
        let m = spec.outputs;
        if !spec.icm() {
            return DMatrix::from_element(1, 1, 1.0);
        }
        let r = spec.rank;
        DMatrix::from_fn(m, m, |a, b| {
            let mut s: f64 = (0..r).map(|q| self.w[a * r + q] * self.w[b * r + q]).sum();
            if a == b {
                s += self.log_kappa[a].exp();
            }
            s
        })
    }
}

/// Latent (noise-free) joint posterior of all outputs at one point, original units.
#[derive(Clone, Debug)]
pub struct Prediction {
    pub mean: Vec<f64>,
    /// m × m, row-major.
    pub cov: Vec<f64>,
}

/// Prediction and its gradient with respect to the input (unit-box coordinates).
#[derive(Clone, Debug)]
pub struct PredictionGrad {
    pub mean: Vec<f64>,
    pub cov: Vec<f64>,
    /// dmean[j * d + k] = ∂μ_j/∂x_k.
    pub dmean: Vec<f64>,
    /// dcov[(j * m + l) * d + k] = ∂Σ_jl/∂x_k.
    pub dcov: Vec<f64>,
}

/// Options of the multi-start MAP fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Prior draws screened by their log posterior each fit.
    pub restarts: usize,
    /// L-BFGS runs: from the previous optimum and from the best (refine − 1) draws.
    pub refine: usize,
    pub max_iters: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self { restarts: 8, refine: 2, max_iters: 60 }
    }
}

#[derive(Clone, Debug)]
pub struct FitReport {
    pub start_log_posterior: f64,
    pub log_posterior: f64,
    pub evals: usize,
}

/// Training inputs and the quantities that depend only on them.
#[derive(Clone, Debug)]
struct Train {
    x: Vec<Vec<f64>>,
    /// Stacked standardised outputs, output-major: index a·n + i.
    ys: DVector<f64>,
    /// Squared differences per input dimension, n × n each.
    dist2: Vec<DMatrix<f64>>,
}

/// What prediction needs: α = K⁻¹y and P = K⁻¹.
#[derive(Clone, Debug)]
struct Conditioned {
    alpha: DVector<f64>,
    p: DMatrix<f64>,
    b: DMatrix<f64>,
    sf2: f64,
    ls2inv: Vec<f64>,
    jitter: f64,
}

#[derive(Clone, Debug)]
pub struct Gp {
    spec: GpSpec,
    params: GpParams,
    y_mean: Vec<f64>,
    y_scale: Vec<f64>,
    train: Train,
    cond: Conditioned,
}

impl Gp {
    /// Condition on data x (n points in [0,1]^d) and y (n rows of `outputs` values).
    pub fn new(spec: GpSpec, x: Vec<Vec<f64>>, y: &[Vec<f64>], params: GpParams) -> Result<Self> {
        let n = x.len();
        let m = spec.outputs;
        if n == 0 {
            return Err(OptError::NoData("a GP needs at least one observation"));
        }
        if y.len() != n {
            return Err(OptError::Dimension { what: "GP outputs (rows)", expected: n, got: y.len() });
        }
        for xi in &x {
            if xi.len() != spec.dim {
                return Err(OptError::Dimension { what: "GP input", expected: spec.dim, got: xi.len() });
            }
        }
        for yi in y {
            if yi.len() != m {
                return Err(OptError::Dimension { what: "GP output vector", expected: m, got: yi.len() });
            }
            if yi.iter().any(|v| !v.is_finite()) {
                return Err(OptError::NonFinite { what: "GP training output" });
            }
        }
        params.check(&spec)?;
        let (mut y_mean, mut y_scale) = (vec![0.0; m], vec![1.0; m]);
        if spec.standardize {
            for j in 0..m {
                let mu = y.iter().map(|r| r[j]).sum::<f64>() / n as f64;
                let var = y.iter().map(|r| (r[j] - mu).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
                y_mean[j] = mu;
                y_scale[j] = if var.sqrt() > 1e-12 { var.sqrt() } else { 1.0 };
            }
        }
        let ys = DVector::from_fn(m * n, |k, _| {
            let (a, i) = (k / n, k % n);
            (y[i][a] - y_mean[a]) / y_scale[a]
        });
        let dist2 = (0..spec.dim).map(|k| DMatrix::from_fn(n, n, |i, j| (x[i][k] - x[j][k]).powi(2))).collect();
        let train = Train { x, ys, dist2 };
        let cond = condition(&spec, &train, &params)?;
        Ok(Self { spec, params, y_mean, y_scale, train, cond })
    }

    /// The same GP, its hyperparameters and its standardisation kept, conditioned on `x`, `y` as
    /// well (the Kriging believer's beliefs: recomputing the standardisation over them would
    /// shrink the model's scale in original units, since beliefs sit at the posterior mean).
    pub fn with_data(&self, x: &[Vec<f64>], y: &[Vec<f64>]) -> Result<Self> {
        let (n, m) = (self.n(), self.spec.outputs);
        if y.len() != x.len() {
            return Err(OptError::Dimension { what: "GP outputs (rows)", expected: x.len(), got: y.len() });
        }
        if x.iter().any(|xi| xi.len() != self.spec.dim) || y.iter().any(|yi| yi.len() != m) {
            return Err(OptError::Dimension { what: "added GP data", expected: self.spec.dim, got: x.first().map_or(0, Vec::len) });
        }
        if x.iter().flatten().chain(y.iter().flatten()).any(|v| !v.is_finite()) {
            return Err(OptError::NonFinite { what: "added GP data" });
        }
        let all: Vec<Vec<f64>> = self.train.x.iter().chain(x).cloned().collect();
        let total = all.len();
        let ys = DVector::from_fn(m * total, |k, _| {
            let (a, i) = (k / total, k % total);
            if i < n { self.train.ys[a * n + i] } else { (y[i - n][a] - self.y_mean[a]) / self.y_scale[a] }
        });
        let dist2 = (0..self.spec.dim).map(|k| DMatrix::from_fn(total, total, |i, j| (all[i][k] - all[j][k]).powi(2))).collect();
        let train = Train { x: all, ys, dist2 };
        let cond = condition(&self.spec, &train, &self.params)?;
        Ok(Self {
            spec: self.spec.clone(),
            params: self.params.clone(),
            y_mean: self.y_mean.clone(),
            y_scale: self.y_scale.clone(),
            train,
            cond,
        })
    }

    pub fn spec(&self) -> &GpSpec {
        &self.spec
    }
    pub fn params(&self) -> &GpParams {
        &self.params
    }
    pub fn n(&self) -> usize {
        self.train.x.len()
    }
    /// Jitter the last Cholesky needed (0 when none).
    pub fn jitter(&self) -> f64 {
        self.cond.jitter
    }

    pub fn set_params(&mut self, params: GpParams) -> Result<()> {
        params.check(&self.spec)?;
        self.cond = condition(&self.spec, &self.train, &params)?;
        self.params = params;
        Ok(())
    }

    /// Log marginal likelihood of the standardised data.
    pub fn log_marginal_likelihood(&self, params: &GpParams) -> Result<f64> {
        Ok(lml_grad_kron(&self.spec, &self.train, params, false)?.0)
    }

    /// Log marginal likelihood + log prior (in log-space parameters) and its gradient.
    pub fn log_posterior_grad(&self, u: &[f64]) -> Result<(f64, Vec<f64>)> {
        let params = GpParams::from_vec(&self.spec, u);
        let (l, g) = lml_grad_kron(&self.spec, &self.train, &params, true)?;
        let (lp, gp) = self.spec.log_prior(u);
        Ok((l + lp, g.iter().zip(&gp).map(|(a, b)| a + b).collect()))
    }

    pub fn log_posterior(&self, params: &GpParams) -> Result<f64> {
        let u = params.to_vec();
        Ok(lml_grad_kron(&self.spec, &self.train, params, false)?.0 + self.spec.log_prior(&u).0)
    }

    /// MAP fit: L-BFGS from the current parameters and from the best of `restarts` prior
    /// draws; keeps the best optimum (never worse than the start).
    pub fn fit_map<R: Rng>(&mut self, rng: &mut R, opts: &FitOptions) -> Result<FitReport> {
        let (lo, hi) = self.spec.bounds();
        let start = self.params.to_vec();
        let start_lp = self.log_posterior(&self.params).unwrap_or(f64::NEG_INFINITY);
        let mut draws: Vec<(f64, Vec<f64>)> = (0..opts.restarts)
            .filter_map(|_| {
                let p = self.spec.sample_prior(rng);
                self.log_posterior(&p).ok().filter(|v| v.is_finite()).map(|v| (v, p.to_vec()))
            })
            .collect();
        draws.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut starts = vec![start.clone()];
        starts.extend(draws.into_iter().take(opts.refine.saturating_sub(1)).map(|d| d.1));
        let lopts = LbfgsOptions { max_iters: opts.max_iters, memory: 10, gtol: 1e-4, ftol: 1e-8 };
        let mut best: Option<(f64, Vec<f64>)> = None;
        let mut evals = 0;
        let mut last_err = String::from("no start evaluated");
        let mut run = |x0: &[f64], iters: usize, evals: &mut usize| {
            let o = LbfgsOptions { max_iters: iters, ..lopts.clone() };
            let r = minimize_box(
                |u| match self.log_posterior_grad(u) {
                    Ok((v, g)) => Some((-v, g.iter().map(|x| -x).collect())),
                    Err(e) => {
                        last_err = e.to_string();
                        None
                    }
                },
                x0,
                &lo,
                &hi,
                &o,
            );
            if let Some(r) = &r {
                *evals += r.evals;
            }
            r.map(|r| (-r.f, r.x))
        };
        // The previous optimum runs to convergence; a prior-draw start gets a short budget
        // first and is continued only if it is ahead by then (most end at the same mode,
        // and this halves the fit time at a few hundred points).
        const PROBE_ITERS: usize = 12;
        for (k, s) in starts.into_iter().enumerate() {
            let mut r = if k == 0 { run(&s, opts.max_iters, &mut evals) } else { run(&s, PROBE_ITERS.min(opts.max_iters), &mut evals) };
            if k > 0
                && opts.max_iters > PROBE_ITERS
                && let (Some((v, x)), Some(b)) = (&r, &best)
                && *v > b.0
            {
                r = run(x, opts.max_iters - PROBE_ITERS, &mut evals).or(r);
            }
            if let Some((v, x)) = r
                && best.as_ref().is_none_or(|b| v > b.0)
            {
                best = Some((v, x));
            }
        }
        let Some((lp, u)) = best else { return Err(OptError::Fit(last_err)) };
        if lp >= start_lp || !start_lp.is_finite() {
            self.set_params(GpParams::from_vec(&self.spec, &u))?;
            Ok(FitReport { start_log_posterior: start_lp, log_posterior: lp, evals })
        } else {
            Ok(FitReport { start_log_posterior: start_lp, log_posterior: start_lp, evals })
        }
    }

    fn kstar(&self, x: &[f64]) -> (DVector<f64>, Vec<DVector<f64>>) {
        let n = self.n();
        let d = self.spec.dim;
        let c = &self.cond;
        let mut k = DVector::zeros(n);
        let mut dk = vec![DVector::zeros(n); d];
        for i in 0..n {
            let xi = &self.train.x[i];
            let r2: f64 = (0..d).map(|q| (x[q] - xi[q]).powi(2) * c.ls2inv[q]).sum();
            let (mv, dm) = matern52(r2);
            k[i] = c.sf2 * mv;
            for q in 0..d {
                dk[q][i] = c.sf2 * dm * 2.0 * (x[q] - xi[q]) * c.ls2inv[q];
            }
        }
        (k, dk)
    }

    /// Joint latent posterior of all outputs at x.
    pub fn predict(&self, x: &[f64]) -> Prediction {
        let g = self.predict_grad_inner(x, false);
        Prediction { mean: g.mean, cov: g.cov }
    }

    pub fn predict_grad(&self, x: &[f64]) -> PredictionGrad {
        self.predict_grad_inner(x, true)
    }

    fn predict_grad_inner(&self, x: &[f64], grad: bool) -> PredictionGrad {
        let n = self.n();
        let m = self.spec.outputs;
        let d = self.spec.dim;
        let c = &self.cond;
        let (k, dk) = self.kstar(x);
        // t[a][b] = P_ab k*
        let t: Vec<Vec<DVector<f64>>> = (0..m).map(|a| (0..m).map(|b| c.p.view((a * n, b * n), (n, n)) * &k).collect()).collect();
        let q = DMatrix::from_fn(m, m, |a, b| k.dot(&t[a][b]));
        let ka: Vec<f64> = (0..m).map(|a| k.dot(&c.alpha.rows(a * n, n))).collect();
        let mut mean = vec![0.0; m];
        let mut cov = vec![0.0; m * m];
        let bq = &c.b * &q * &c.b; // Σ_ab B_ja Q_ab B_lb (B symmetric)
        for j in 0..m {
            mean[j] = (0..m).map(|a| c.b[(j, a)] * ka[a]).sum();
            for l in 0..m {
                cov[j * m + l] = c.sf2 * c.b[(j, l)] - bq[(j, l)];
            }
        }
        let (mut dmean, mut dcov) = (vec![], vec![]);
        if grad {
            dmean = vec![0.0; m * d];
            dcov = vec![0.0; m * m * d];
            for qd in 0..d {
                let dka: Vec<f64> = (0..m).map(|a| dk[qd].dot(&c.alpha.rows(a * n, n))).collect();
                let dq = DMatrix::from_fn(m, m, |a, b| dk[qd].dot(&t[a][b]) + dk[qd].dot(&t[b][a]));
                let bdq = &c.b * dq * &c.b;
                for j in 0..m {
                    dmean[j * d + qd] = (0..m).map(|a| c.b[(j, a)] * dka[a]).sum();
                    for l in 0..m {
                        dcov[(j * m + l) * d + qd] = -bdq[(j, l)];
                    }
                }
            }
        }
        // Back to original units.
        let s = &self.y_scale;
        for j in 0..m {
            mean[j] = self.y_mean[j] + s[j] * mean[j];
            for l in 0..m {
                cov[j * m + l] *= s[j] * s[l];
                if grad {
                    for qd in 0..d {
                        dcov[(j * m + l) * d + qd] *= s[j] * s[l];
                    }
                }
            }
            if grad {
                for qd in 0..d {
                    dmean[j * d + qd] *= s[j];
                }
            }
        }
        PredictionGrad { mean, cov, dmean, dcov }
    }

    /// Predictions at many points: the cross-covariances go through matrix products.
    pub fn predict_batch(&self, xs: &[Vec<f64>]) -> Vec<Prediction> {
        let n = self.n();
        let m = self.spec.outputs;
        let d = self.spec.dim;
        let c = &self.cond;
        let nc = xs.len();
        let ks = DMatrix::from_fn(n, nc, |i, col| {
            let xi = &self.train.x[i];
            let r2: f64 = (0..d).map(|q| (xs[col][q] - xi[q]).powi(2) * c.ls2inv[q]).sum();
            c.sf2 * matern52(r2).0
        });
        let mut qs = vec![vec![0.0; m * m]; nc];
        for a in 0..m {
            for b in a..m {
                let t = c.p.view((a * n, b * n), (n, n)) * &ks;
                for col in 0..nc {
                    let v = ks.column(col).dot(&t.column(col));
                    qs[col][a * m + b] = v;
                    qs[col][b * m + a] = v;
                }
            }
        }
        let ka: Vec<DVector<f64>> = (0..m).map(|a| ks.tr_mul(&c.alpha.rows(a * n, n))).collect();
        (0..nc)
            .map(|col| {
                let q = DMatrix::from_row_slice(m, m, &qs[col]);
                let bq = &c.b * q * &c.b;
                let mut mean = vec![0.0; m];
                let mut cov = vec![0.0; m * m];
                for j in 0..m {
                    let mu: f64 = (0..m).map(|a| c.b[(j, a)] * ka[a][col]).sum();
                    mean[j] = self.y_mean[j] + self.y_scale[j] * mu;
                    for l in 0..m {
                        cov[j * m + l] = (c.sf2 * c.b[(j, l)] - bq[(j, l)]) * self.y_scale[j] * self.y_scale[l];
                    }
                }
                Prediction { mean, cov }
            })
            .collect()
    }
}

/// Kernel matrix Kx and dM/d(r²) on the training inputs.
fn kernel_matrices(spec: &GpSpec, train: &Train, params: &GpParams) -> (DMatrix<f64>, DMatrix<f64>, f64, Vec<f64>) {
    let n = train.x.len();
    let sf2 = (2.0 * params.log_signal_std).exp();
    let ls2inv: Vec<f64> = params.log_lengthscales.iter().map(|u| (-2.0 * u).exp()).collect();
    let mut r2 = DMatrix::<f64>::zeros(n, n);
    for k in 0..spec.dim {
        for (a, b) in r2.iter_mut().zip(train.dist2[k].iter()) {
            *a += ls2inv[k] * b;
        }
    }
    let mut kx = DMatrix::zeros(n, n);
    let mut dm = DMatrix::zeros(n, n);
    for (idx, v) in r2.iter().enumerate() {
        let (a, b) = matern52(*v);
        kx[idx] = sf2 * a;
        dm[idx] = b;
    }
    (kx, dm, sf2, ls2inv)
}

fn full_covariance(spec: &GpSpec, n: usize, kx: &DMatrix<f64>, b: &DMatrix<f64>, params: &GpParams) -> DMatrix<f64> {
    let m = spec.outputs;
    let mut k = DMatrix::zeros(m * n, m * n);
    for a in 0..m {
        for c in 0..m {
            k.view_mut((a * n, c * n), (n, n)).copy_from(&(kx * b[(a, c)]));
        }
        let nv = params.log_noise_var[a].exp();
        for i in 0..n {
            k[(a * n + i, a * n + i)] += nv;
        }
    }
    k
}

fn condition(spec: &GpSpec, train: &Train, params: &GpParams) -> Result<Conditioned> {
    let n = train.x.len();
    let (kx, _, sf2, ls2inv) = kernel_matrices(spec, train, params);
    let b = params.coregionalisation(spec);
    let k = full_covariance(spec, n, &kx, &b, params);
    let f = cholesky_jitter(&k, "GP training covariance")?;
    let alpha = f.solve(&train.ys);
    let p = f.inverse();
    Ok(Conditioned { alpha, p, b, sf2, ls2inv, jitter: f.jitter })
}

/// The same as `lml_grad`, through eigendecompositions instead of an mn × mn Cholesky
/// (all outputs are observed at every input, so K = B ⊗ Kx + D ⊗ I):
/// K = (D^½ ⊗ I)(B̃ ⊗ Kx + I)(D^½ ⊗ I), B̃ = D^-½ B D^-½ = U Λ Uᵀ, Kx = V S Vᵀ, hence
/// K⁻¹ = (A ⊗ V) W (A ⊗ V)ᵀ with A = D^-½ U, W = diag(1 / (λ_a s_i + 1)). Every trace in
/// the gradient then reduces to sums over λ and s: one n × n eigendecomposition per
/// evaluation instead of factoring and inverting mn × mn (3–4× faster at m = 2).
fn lml_grad_kron(spec: &GpSpec, train: &Train, params: &GpParams, want_grad: bool) -> Result<(f64, Vec<f64>)> {
    let n = train.x.len();
    let m = spec.outputs;
    let d = spec.dim;
    let (kx, dm, sf2, ls2inv) = kernel_matrices(spec, train, params);
    let b = params.coregionalisation(spec);
    let noise: Vec<f64> = params.log_noise_var.iter().map(|u| u.exp()).collect();
    let bt = DMatrix::from_fn(m, m, |a, c| b[(a, c)] / (noise[a] * noise[c]).sqrt());
    let be = bt.symmetric_eigen();
    let lam: Vec<f64> = be.eigenvalues.iter().map(|v| v.max(0.0)).collect();
    let amat = DMatrix::from_fn(m, m, |a, c| be.eigenvectors[(a, c)] / noise[a].sqrt());
    let ke = kx.clone().symmetric_eigen();
    let sv: Vec<f64> = ke.eigenvalues.iter().map(|v| v.max(0.0)).collect();
    let v = &ke.eigenvectors;
    if sv.iter().chain(&lam).any(|x| !x.is_finite()) {
        return Err(OptError::NonFinite { what: "kernel eigenvalues" });
    }
    let w = DMatrix::from_fn(n, m, |i, a| 1.0 / (lam[a] * sv[i] + 1.0));
    // α = vec(V (W ∘ (Vᵀ Y A)) Aᵀ), Y the n × m matrix of standardised outputs.
    let y = DMatrix::from_column_slice(n, m, train.ys.as_slice());
    let z = (v.tr_mul(&y) * &amat).component_mul(&w);
    let alpha = v * z * amat.transpose();
    let logdet = n as f64 * noise.iter().map(|x| x.ln()).sum::<f64>() + w.iter().map(|x| -x.ln()).sum::<f64>();
    let lml = -0.5 * y.dot(&alpha) - 0.5 * logdet - 0.5 * (m * n) as f64 * LN_2PI;
    if !lml.is_finite() {
        return Err(OptError::NonFinite { what: "log marginal likelihood" });
    }
    if !want_grad {
        return Ok((lml, vec![]));
    }
    // Gx = Σ_ab B_ab α_a α_bᵀ − V diag(c) Vᵀ, c_i = Σ_a λ_a w_ai (the Ḡ of the dense form).
    let c: Vec<f64> = (0..n).map(|i| (0..m).map(|a| lam[a] * w[(i, a)]).sum()).collect();
    let vc = DMatrix::from_fn(n, n, |i, j| v[(i, j)] * c[j]);
    let mut gx = &alpha * &b * alpha.transpose();
    gx.gemm(-1.0, &vc, &v.transpose(), 1.0);
    // S = αᵀ Kx α − A diag(e) Aᵀ, e_a = Σ_i w_ai s_i.
    let e: Vec<f64> = (0..m).map(|a| (0..n).map(|i| w[(i, a)] * sv[i]).sum()).collect();
    let f: Vec<f64> = (0..m).map(|a| (0..n).map(|i| w[(i, a)]).sum()).collect();
    let s = alpha.tr_mul(&(&kx * &alpha)) - DMatrix::from_fn(m, m, |p, q| (0..m).map(|a| amat[(p, a)] * e[a] * amat[(q, a)]).sum());
    let mut grad = Vec::with_capacity(spec.n_params());
    let h = gx.component_mul(&dm);
    for q in 0..d {
        grad.push(-sf2 * ls2inv[q] * h.dot(&train.dist2[q]));
    }
    grad.push(gx.dot(&kx));
    if spec.icm() {
        let r = spec.rank;
        let wm = DMatrix::from_row_slice(m, r, &params.w);
        let sw = &s * &wm;
        for a in 0..m {
            for q in 0..r {
                grad.push(sw[(a, q)]);
            }
        }
        for a in 0..m {
            grad.push(0.5 * s[(a, a)] * params.log_kappa[a].exp());
        }
    }
    for p in 0..m {
        let tr = alpha.column(p).norm_squared() - (0..m).map(|a| amat[(p, a)].powi(2) * f[a]).sum::<f64>();
        grad.push(0.5 * noise[p] * tr);
    }
    Ok((lml, grad))
}

/// Log marginal likelihood and (optionally) its gradient in the log-space parameters:
/// ∂L/∂θ = ½ tr((ααᵀ − K⁻¹) ∂K/∂θ), with the Kronecker structure used block by block.
/// Dense reference for the Kronecker form (tests).
#[cfg(test)]
fn lml_grad(spec: &GpSpec, train: &Train, params: &GpParams, want_grad: bool) -> Result<(f64, Vec<f64>)> {
    let n = train.x.len();
    let m = spec.outputs;
    let d = spec.dim;
    let (kx, dm, sf2, ls2inv) = kernel_matrices(spec, train, params);
    let b = params.coregionalisation(spec);
    let k = full_covariance(spec, n, &kx, &b, params);
    let f = cholesky_jitter(&k, "GP training covariance")?;
    let alpha = f.solve(&train.ys);
    let lml = -0.5 * train.ys.dot(&alpha) - 0.5 * f.log_det() - 0.5 * (m * n) as f64 * LN_2PI;
    if !lml.is_finite() {
        return Err(OptError::NonFinite { what: "log marginal likelihood" });
    }
    if !want_grad {
        return Ok((lml, vec![]));
    }
    let p = f.inverse();
    // Ḡ = Σ_ab B_ab G_ab, S_ab = ⟨G_ab, Kx⟩, tr G_aa, with G = ααᵀ − P.
    let mut gbar = DMatrix::zeros(n, n);
    let mut s = DMatrix::zeros(m, m);
    let mut tr = vec![0.0; m];
    for a in 0..m {
        for c in 0..m {
            let mut sab = 0.0;
            let bac = b[(a, c)];
            for j in 0..n {
                let acj = alpha[c * n + j];
                for i in 0..n {
                    let g = alpha[a * n + i] * acj - p[(a * n + i, c * n + j)];
                    gbar[(i, j)] += bac * g;
                    sab += g * kx[(i, j)];
                }
            }
            s[(a, c)] = sab;
            if a == c {
                tr[a] = (0..n).map(|i| alpha[a * n + i].powi(2) - p[(a * n + i, a * n + i)]).sum();
            }
        }
    }
    let mut grad = Vec::with_capacity(spec.n_params());
    let h = gbar.component_mul(&dm);
    for q in 0..d {
        grad.push(-sf2 * ls2inv[q] * h.dot(&train.dist2[q]));
    }
    grad.push(gbar.dot(&kx));
    if spec.icm() {
        let r = spec.rank;
        let w = DMatrix::from_row_slice(m, r, &params.w);
        let sw = &s * &w;
        for a in 0..m {
            for q in 0..r {
                grad.push(sw[(a, q)]);
            }
        }
        for a in 0..m {
            grad.push(0.5 * s[(a, a)] * params.log_kappa[a].exp());
        }
    }
    for a in 0..m {
        grad.push(0.5 * params.log_noise_var[a].exp() * tr[a]);
    }
    Ok((lml, grad))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn data(n: usize, d: usize, m: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let x: Vec<Vec<f64>> = (0..n).map(|_| (0..d).map(|_| rng.random::<f64>()).collect()).collect();
        let y = x
            .iter()
            .map(|p| {
                (0..m)
                    .map(|j| (3.0 * p[0] + j as f64).sin() + p.iter().sum::<f64>() * (j as f64 + 0.5) + 0.01 * rng.random::<f64>())
                    .collect()
            })
            .collect();
        (x, y)
    }

    fn random_params(spec: &GpSpec, seed: u64) -> GpParams {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut p = spec.default_params();
        for v in p.log_lengthscales.iter_mut() {
            *v = (0.2 + 0.6 * rng.random::<f64>()).ln();
        }
        p.log_signal_std = 0.3;
        for v in p.w.iter_mut() {
            *v = rng.random::<f64>() - 0.3;
        }
        for v in p.log_kappa.iter_mut() {
            *v = (0.1 + rng.random::<f64>()).ln();
        }
        for v in p.log_noise_var.iter_mut() {
            *v = (0.01 + 0.05 * rng.random::<f64>()).ln();
        }
        p
    }

    /// Textbook Matérn 5/2 with r = |x − x'|_ℓ, written out independently.
    fn matern_direct(x: &[f64], y: &[f64], ls: &[f64], sf2: f64) -> f64 {
        let r = x.iter().zip(y).zip(ls).map(|((a, b), l)| ((a - b) / l).powi(2)).sum::<f64>().sqrt();
        sf2 * (1.0 + 5f64.sqrt() * r + 5.0 * r * r / 3.0) * (-(5f64.sqrt()) * r).exp()
    }

    /// Dense reference: full Σ over (output, point) pairs, LU solve, posterior at x*.
    fn dense_reference(spec: &GpSpec, p: &GpParams, x: &[Vec<f64>], y: &[Vec<f64>], xs: &[f64]) -> (Vec<f64>, DMatrix<f64>, f64) {
        let n = x.len();
        let m = spec.outputs;
        let ls: Vec<f64> = p.log_lengthscales.iter().map(|u| u.exp()).collect();
        let sf2 = (2.0 * p.log_signal_std).exp();
        let b = if m == 1 {
            DMatrix::from_element(1, 1, 1.0)
        } else {
            let w = DMatrix::from_row_slice(m, spec.rank, &p.w);
            &w * w.transpose() + DMatrix::from_diagonal(&DVector::from_iterator(m, p.log_kappa.iter().map(|u| u.exp())))
        };
        let kmat = DMatrix::from_fn(m * n, m * n, |r, c| {
            let (a, i, bb, j) = (r / n, r % n, c / n, c % n);
            b[(a, bb)] * matern_direct(&x[i], &x[j], &ls, sf2) + if r == c { p.log_noise_var[a].exp() } else { 0.0 }
        });
        let yv = DVector::from_fn(m * n, |r, _| y[r % n][r / n]);
        let lu = kmat.clone().lu();
        let alpha = lu.solve(&yv).unwrap();
        let kx = DMatrix::from_fn(m * n, m, |r, j| b[(r / n, j)] * matern_direct(&x[r % n], xs, &ls, sf2));
        let mean: Vec<f64> = (0..m).map(|j| kx.column(j).dot(&alpha)).collect();
        let cov = &b * sf2 - kx.transpose() * lu.solve(&kx).unwrap();
        let lml = -0.5 * yv.dot(&alpha) - 0.5 * kmat.determinant().ln() - 0.5 * (m * n) as f64 * LN_2PI;
        (mean, cov, lml)
    }

    #[test]
    fn posterior_matches_dense_solve() {
        for &(m, rank) in &[(1usize, 1usize), (2, 1), (3, 2)] {
            let mut spec = GpSpec::new(3, m, rank);
            spec.standardize = false;
            let (x, y) = data(12, 3, m, 4);
            let p = random_params(&spec, 9);
            let gp = Gp::new(spec.clone(), x.clone(), &y, p.clone()).unwrap();
            let xs = [0.3, 0.8, 0.1];
            let (mean, cov, lml) = dense_reference(&spec, &p, &x, &y, &xs);
            let pr = gp.predict(&xs);
            let pb = &gp.predict_batch(&[xs.to_vec()])[0];
            for j in 0..m {
                assert!((pr.mean[j] - mean[j]).abs() < 1e-9, "mean m={m}");
                assert!((pb.mean[j] - mean[j]).abs() < 1e-9, "batch mean m={m}");
                for l in 0..m {
                    assert!((pr.cov[j * m + l] - cov[(j, l)]).abs() < 1e-9, "cov m={m}");
                    assert!((pb.cov[j * m + l] - cov[(j, l)]).abs() < 1e-9, "batch cov m={m}");
                }
            }
            assert!((gp.log_marginal_likelihood(&p).unwrap() - lml).abs() < 1e-8, "lml m={m}");
        }
    }

    /// Added data is standardised with the first data's mean and scale: the dense posterior of
    /// all the data in those units, mapped back, is what the GP predicts.
    #[test]
    fn added_data_keeps_the_standardisation_of_the_first() {
        let spec = GpSpec::new(3, 2, 1);
        let (x, y) = data(14, 3, 2, 6);
        let (x1, y1, x2, y2) = (x[..10].to_vec(), y[..10].to_vec(), x[10..].to_vec(), y[10..].to_vec());
        let p = random_params(&spec, 4);
        let gp = Gp::new(spec.clone(), x1, &y1, p.clone()).unwrap().with_data(&x2, &y2).unwrap();
        let (mu, sd): (Vec<f64>, Vec<f64>) = (0..2)
            .map(|j| {
                let mean = y1.iter().map(|r| r[j]).sum::<f64>() / 10.0;
                let var = y1.iter().map(|r| (r[j] - mean).powi(2)).sum::<f64>() / 9.0;
                (mean, var.sqrt())
            })
            .unzip();
        let ys: Vec<Vec<f64>> = y.iter().map(|r| (0..2).map(|j| (r[j] - mu[j]) / sd[j]).collect()).collect();
        let mut raw = spec.clone();
        raw.standardize = false;
        let xs = [0.6, 0.2, 0.9];
        let (mean, cov, _) = dense_reference(&raw, &p, &x, &ys, &xs);
        let pr = gp.predict(&xs);
        for j in 0..2 {
            assert!((pr.mean[j] - (mu[j] + sd[j] * mean[j])).abs() < 1e-9, "mean {j}");
            for l in 0..2 {
                assert!((pr.cov[j * 2 + l] - sd[j] * sd[l] * cov[(j, l)]).abs() < 1e-9, "cov {j},{l}");
            }
        }
        assert!(matches!(gp.with_data(&[vec![0.0; 2]], &[vec![0.0; 2]]), Err(OptError::Dimension { .. })));
    }

    #[test]
    fn standardised_prediction_maps_back() {
        // Affine invariance: fitting y and 10·y + 3 with standardisation gives predictions
        // related by the same map (independent of how the code stores the scale).
        let spec = GpSpec::new(2, 2, 1);
        let (x, y) = data(10, 2, 2, 5);
        let y2: Vec<Vec<f64>> = y.iter().map(|r| r.iter().map(|v| 10.0 * v + 3.0).collect()).collect();
        let p = random_params(&spec, 2);
        let a = Gp::new(spec.clone(), x.clone(), &y, p.clone()).unwrap().predict(&[0.4, 0.6]);
        let b = Gp::new(spec, x, &y2, p).unwrap().predict(&[0.4, 0.6]);
        for j in 0..2 {
            assert!((b.mean[j] - (10.0 * a.mean[j] + 3.0)).abs() < 1e-9);
        }
        for k in 0..4 {
            assert!((b.cov[k] - 100.0 * a.cov[k]).abs() < 1e-8);
        }
    }

    #[test]
    fn log_posterior_gradient_matches_finite_differences() {
        for &(m, rank) in &[(1usize, 1usize), (2, 2)] {
            let spec = GpSpec::new(3, m, rank);
            let (x, y) = data(15, 3, m, 11);
            let p = random_params(&spec, 3);
            let gp = Gp::new(spec.clone(), x, &y, p.clone()).unwrap();
            let u = p.to_vec();
            let (_, g) = gp.log_posterior_grad(&u).unwrap();
            for i in 0..u.len() {
                let h = 1e-5;
                let (mut up, mut dn) = (u.clone(), u.clone());
                up[i] += h;
                dn[i] -= h;
                let fd = (gp.log_posterior_grad(&up).unwrap().0 - gp.log_posterior_grad(&dn).unwrap().0) / (2.0 * h);
                assert!((fd - g[i]).abs() < 1e-5 * (1.0 + fd.abs()), "param {i} (m={m}): fd {fd} vs {}", g[i]);
            }
        }
    }

    #[test]
    fn eigen_likelihood_matches_dense_cholesky_form() {
        for &(m, rank) in &[(1usize, 1usize), (2, 1), (3, 2)] {
            let spec = GpSpec::new(3, m, rank);
            let (x, y) = data(16, 3, m, 17);
            let p = random_params(&spec, 6);
            let gp = Gp::new(spec.clone(), x, &y, p.clone()).unwrap();
            let (a, ga) = lml_grad(&spec, &gp.train, &p, true).unwrap();
            let (b, gb) = lml_grad_kron(&spec, &gp.train, &p, true).unwrap();
            assert!((a - b).abs() < 1e-9 * a.abs().max(1.0), "m={m}: {a} vs {b}");
            for (u, v) in ga.iter().zip(&gb) {
                assert!((u - v).abs() < 1e-7 * u.abs().max(1.0), "m={m}: grad {u} vs {v}");
            }
        }
    }

    #[test]
    fn prediction_gradient_matches_finite_differences() {
        let spec = GpSpec::new(3, 2, 1);
        let (x, y) = data(14, 3, 2, 21);
        let gp = Gp::new(spec, x, &y, random_params(&GpSpec::new(3, 2, 1), 5)).unwrap();
        let x0 = [0.42, 0.17, 0.66];
        let pg = gp.predict_grad(&x0);
        for k in 0..3 {
            let h = 1e-6;
            let (mut a, mut b) = (x0, x0);
            a[k] += h;
            b[k] -= h;
            let (pa, pb) = (gp.predict(&a), gp.predict(&b));
            for j in 0..2 {
                let fd = (pa.mean[j] - pb.mean[j]) / (2.0 * h);
                assert!((fd - pg.dmean[j * 3 + k]).abs() < 1e-6 * (1.0 + fd.abs()), "dmean");
            }
            for jl in 0..4 {
                let fd = (pa.cov[jl] - pb.cov[jl]) / (2.0 * h);
                assert!((fd - pg.dcov[jl * 3 + k]).abs() < 1e-6 * (1.0 + fd.abs()), "dcov {jl},{k}: {fd} vs {}", pg.dcov[jl * 3 + k]);
            }
        }
    }

    #[test]
    fn icm_with_zero_w_equals_independent_gps() {
        let mut spec = GpSpec::new(2, 2, 1);
        spec.standardize = false;
        let (x, y) = data(11, 2, 2, 8);
        let mut p = random_params(&spec, 4);
        p.w = vec![0.0, 0.0];
        let icm = Gp::new(spec.clone(), x.clone(), &y, p.clone()).unwrap();
        let xs = [0.25, 0.75];
        let joint = icm.predict(&xs);
        assert!(joint.cov[1].abs() < 1e-12 && joint.cov[2].abs() < 1e-12);
        let mut total_lml = 0.0;
        for j in 0..2 {
            let mut s1 = GpSpec::new(2, 1, 1);
            s1.standardize = false;
            // Signal variance σ_f² κ_j of output j's own GP.
            let q = GpParams {
                log_lengthscales: p.log_lengthscales.clone(),
                log_signal_std: p.log_signal_std + 0.5 * p.log_kappa[j],
                w: vec![],
                log_kappa: vec![],
                log_noise_var: vec![p.log_noise_var[j]],
            };
            let yj: Vec<Vec<f64>> = y.iter().map(|r| vec![r[j]]).collect();
            let g = Gp::new(s1, x.clone(), &yj, q.clone()).unwrap();
            let pj = g.predict(&xs);
            assert!((pj.mean[0] - joint.mean[j]).abs() < 1e-10);
            assert!((pj.cov[0] - joint.cov[j * 2 + j]).abs() < 1e-10);
            total_lml += g.log_marginal_likelihood(&q).unwrap();
        }
        assert!((total_lml - icm.log_marginal_likelihood(&p).unwrap()).abs() < 1e-9);
    }

    #[test]
    fn map_fit_raises_log_posterior() {
        let spec = GpSpec::new(2, 2, 1);
        let (x, y) = data(20, 2, 2, 13);
        let start = spec.default_params();
        let mut gp = Gp::new(spec, x, &y, start.clone()).unwrap();
        let before = gp.log_posterior(&start).unwrap();
        let mut rng = Pcg64::seed_from_u64(1);
        let rep = gp.fit_map(&mut rng, &FitOptions::default()).unwrap();
        let after = gp.log_posterior(gp.params()).unwrap();
        assert!((rep.start_log_posterior - before).abs() < 1e-9);
        assert!(after > before + 1.0, "{before} -> {after}");
        assert!((after - rep.log_posterior).abs() < 1e-6);
    }

    #[test]
    fn log_prior_matches_gpy_lognormal_densities() {
        // log N(u; μ, σ²) for log θ equals log LogNormal(θ) + log θ (Jacobian); check against
        // the lognormal density written out in θ.
        let spec = GpSpec::new(1, 2, 1);
        let p = GpParams {
            log_lengthscales: vec![0.3],
            log_signal_std: -0.2,
            w: vec![0.4, -0.7],
            log_kappa: vec![-1.0, 0.5],
            log_noise_var: vec![-5.0, -4.0],
        };
        let lognormal =
            |t: f64, mu: f64, s: f64| -((t.ln() - mu).powi(2)) / (2.0 * s * s) - (t * s * (2.0 * std::f64::consts::PI).sqrt()).ln();
        let half_normal = |k: f64| (2.0 / (2.0 * std::f64::consts::PI).sqrt()).ln() - 0.5 * k * k;
        let normal = |w: f64| -0.5 * w * w - 0.5 * (2.0 * std::f64::consts::PI).ln();
        let want = lognormal(0.3f64.exp(), 1.0, 3.0) + 0.3 + lognormal((-0.2f64).exp(), 0.35, 1.0) - 0.2
            + normal(0.4)
            + normal(-0.7)
            + half_normal((-1.0f64).exp())
            - 1.0
            + half_normal(0.5f64.exp())
            + 0.5;
        let (lp, g) = spec.log_prior(&p.to_vec());
        assert!((lp - want).abs() < 1e-12, "{lp} vs {want}");
        let u = p.to_vec();
        for i in 0..u.len() {
            let h = 1e-6;
            let (mut a, mut b) = (u.clone(), u.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (spec.log_prior(&a).0 - spec.log_prior(&b).0) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-6);
        }
    }
}
