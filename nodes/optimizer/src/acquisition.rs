//! Acquisition functions (maximisation form) and their optimisation over [0, 1]^d.
//!
//! - EHVI, two objectives: Emmerich's closed form, the O(n log n) stripe sum over the
//!   sorted front (DESIGN §3, written here for maximisation).
//! - EHVI, three or more: exact, the same sum over the box decomposition of the
//!   non-dominated region, Π_j [G_j(l_j) − G_j(u_j)] per box, G(c) = E[(Y − c)⁺].
//! - Correlated EHVI: the closed forms use the marginals; ICM outputs are correlated at a
//!   point, so this one averages the exact improvement over y = μ + L z with fixed
//!   scrambled-Sobol normal draws z (a deterministic, differentiable QMC estimate).
//! - EI for the scalar baseline.

use crate::gp::{Prediction, PredictionGrad};
use crate::lbfgs::{LbfgsOptions, minimize_box};
use crate::model::Surrogate;
use crate::pareto::{BoxDecomposition, front_above};
use crate::sobol::Sobol;
use crate::special::{ei_h, norm_cdf, norm_inv_cdf, norm_pdf};
use nalgebra::DMatrix;

/// G(c) = E[(Y − c)⁺] for Y ~ N(μ, σ²), with ∂G/∂μ = Φ(z) and ∂G/∂σ = φ(z), z = (μ − c)/σ.
#[inline]
pub fn expected_excess(c: f64, mu: f64, sigma: f64) -> (f64, f64, f64) {
    if c == f64::INFINITY {
        return (0.0, 0.0, 0.0);
    }
    if c == f64::NEG_INFINITY {
        return (f64::INFINITY, 1.0, 0.0);
    }
    if sigma < 1e-300 {
        return if mu > c { (mu - c, 1.0, 0.0) } else { (0.0, 0.0, 0.0) };
    }
    let z = (mu - c) / sigma;
    (sigma * ei_h(z), norm_cdf(z), norm_pdf(z))
}

/// Two-objective EHVI in closed form, with its derivatives in (μ1, μ2) and (σ1, σ2).
/// `front` must be the non-dominated points above `r`, sorted by f1 descending.
pub fn ehvi_2d(front: &[Vec<f64>], r: &[f64], mu: [f64; 2], sigma: [f64; 2]) -> (f64, [f64; 2], [f64; 2]) {
    let n = front.len();
    let a = |i: usize| {
        if i == 0 {
            f64::INFINITY
        } else if i <= n {
            front[i - 1][0]
        } else {
            r[0]
        }
    };
    let b = |i: usize| if i == 0 { r[1] } else { front[i - 1][1] };
    let (mut v, mut dmu, mut ds) = (0.0, [0.0; 2], [0.0; 2]);
    for i in 0..=n {
        let (g_lo, gm_lo, gs_lo) = expected_excess(a(i + 1), mu[0], sigma[0]);
        let (g_hi, gm_hi, gs_hi) = expected_excess(a(i), mu[0], sigma[0]);
        let (g2, gm2, gs2) = expected_excess(b(i), mu[1], sigma[1]);
        let w = g_lo - g_hi;
        v += w * g2;
        dmu[0] += (gm_lo - gm_hi) * g2;
        ds[0] += (gs_lo - gs_hi) * g2;
        dmu[1] += w * gm2;
        ds[1] += w * gs2;
    }
    (v, dmu, ds)
}

/// EHVI with independent marginals over any box decomposition, and its derivatives.
pub fn ehvi_boxes(boxes: &BoxDecomposition, mu: &[f64], sigma: &[f64]) -> (f64, Vec<f64>, Vec<f64>) {
    let m = mu.len();
    let (mut v, mut dmu, mut ds) = (0.0, vec![0.0; m], vec![0.0; m]);
    let mut f = vec![0.0; m];
    let mut fm = vec![0.0; m];
    let mut fs = vec![0.0; m];
    for (l, u) in boxes.lower.iter().zip(&boxes.upper) {
        for j in 0..m {
            let (gl, gml, gsl) = expected_excess(l[j], mu[j], sigma[j]);
            let (gu, gmu, gsu) = expected_excess(u[j], mu[j], sigma[j]);
            f[j] = gl - gu;
            fm[j] = gml - gmu;
            fs[j] = gsl - gsu;
        }
        v += f.iter().product::<f64>();
        for j in 0..m {
            let rest: f64 = (0..m).filter(|&k| k != j).map(|k| f[k]).product();
            dmu[j] += fm[j] * rest;
            ds[j] += fs[j] * rest;
        }
    }
    (v, dmu, ds)
}

/// Expected improvement over `best` (maximisation).
pub fn expected_improvement(best: f64, mu: f64, sigma: f64) -> (f64, f64, f64) {
    expected_excess(best, mu, sigma)
}

#[derive(Clone, Debug)]
pub enum Acquisition {
    /// Closed-form / exact EHVI with marginals.
    Ehvi { front: Vec<Vec<f64>>, reference: Vec<f64>, boxes: BoxDecomposition },
    /// QMC EHVI on the joint (correlated) posterior.
    EhviCorrelated { boxes: BoxDecomposition, z: Vec<Vec<f64>> },
    /// EI on output 0 over `best`.
    Ei { best: f64 },
}

fn sd(v: f64) -> f64 {
    v.max(0.0).sqrt()
}

impl Acquisition {
    /// `observed`: objective values so far (maximised), `reference`: the reference point.
    pub fn ehvi(observed: &[Vec<f64>], reference: &[f64]) -> Self {
        let mut front = front_above(observed, reference);
        front.sort_by(|a, b| b[0].total_cmp(&a[0]));
        let boxes = BoxDecomposition::new(&front, reference);
        Acquisition::Ehvi { front, reference: reference.to_vec(), boxes }
    }

    pub fn ehvi_correlated(observed: &[Vec<f64>], reference: &[f64], samples: usize, seed: u64) -> Self {
        let m = reference.len();
        let boxes = BoxDecomposition::new(observed, reference);
        let sob = Sobol::scrambled(m, seed).expect("objective count within Sobol dimensions");
        let z = (0..samples as u64).map(|i| sob.point(i).into_iter().map(norm_inv_cdf).collect()).collect();
        Acquisition::EhviCorrelated { boxes, z }
    }

    pub fn ei(best: f64) -> Self {
        Acquisition::Ei { best }
    }

    pub fn value(&self, p: &Prediction) -> f64 {
        let m = p.mean.len();
        match self {
            Acquisition::Ehvi { front, reference, boxes } => {
                let s: Vec<f64> = (0..m).map(|j| sd(p.cov[j * m + j])).collect();
                if m == 2 { ehvi_2d(front, reference, [p.mean[0], p.mean[1]], [s[0], s[1]]).0 } else { ehvi_boxes(boxes, &p.mean, &s).0 }
            }
            Acquisition::EhviCorrelated { boxes, z } => {
                let l = cov_cholesky(&p.cov, m);
                let mut y = vec![0.0; m];
                z.iter()
                    .map(|zs| {
                        for j in 0..m {
                            y[j] = p.mean[j] + (0..=j).map(|k| l[(j, k)] * zs[k]).sum::<f64>();
                        }
                        boxes.improvement(&y)
                    })
                    .sum::<f64>()
                    / z.len() as f64
            }
            Acquisition::Ei { best } => expected_improvement(*best, p.mean[0], sd(p.cov[0])).0,
        }
    }

    /// Value and gradient with respect to the (unit-box) input.
    pub fn value_grad(&self, p: &PredictionGrad) -> (f64, Vec<f64>) {
        let m = p.mean.len();
        let d = p.dmean.len() / m;
        match self {
            Acquisition::Ehvi { front, reference, boxes } => {
                let s: Vec<f64> = (0..m).map(|j| sd(p.cov[j * m + j])).collect();
                let (v, dmu, ds) = if m == 2 {
                    let (v, a, b) = ehvi_2d(front, reference, [p.mean[0], p.mean[1]], [s[0], s[1]]);
                    (v, a.to_vec(), b.to_vec())
                } else {
                    ehvi_boxes(boxes, &p.mean, &s)
                };
                (v, chain_marginal(p, &dmu, &ds, &s, d))
            }
            Acquisition::Ei { best } => {
                let s = sd(p.cov[0]);
                let (v, dm, dsg) = expected_improvement(*best, p.mean[0], s);
                (v, chain_marginal(p, &[dm], &[dsg], &[s], d))
            }
            Acquisition::EhviCorrelated { boxes, z } => {
                let l = cov_cholesky(&p.cov, m);
                // Forward-mode Cholesky derivative per input direction: dL = L Φ(L⁻¹ dΣ L⁻ᵀ).
                let linv = l.clone().try_inverse().unwrap_or_else(|| DMatrix::zeros(m, m));
                let dl: Vec<DMatrix<f64>> = (0..d)
                    .map(|k| {
                        let ds = DMatrix::from_fn(m, m, |a, b| p.dcov[(a * m + b) * d + k]);
                        let mut x = &linv * ds * linv.transpose();
                        for a in 0..m {
                            x[(a, a)] *= 0.5;
                            for b in a + 1..m {
                                x[(a, b)] = 0.0;
                            }
                        }
                        &l * x
                    })
                    .collect();
                let mut y = vec![0.0; m];
                let mut v = 0.0;
                let mut g = vec![0.0; d];
                for zs in z {
                    for j in 0..m {
                        y[j] = p.mean[j] + (0..=j).map(|k| l[(j, k)] * zs[k]).sum::<f64>();
                    }
                    let (hv, gy) = boxes.improvement_grad(&y);
                    if hv == 0.0 {
                        continue;
                    }
                    v += hv;
                    for k in 0..d {
                        for j in 0..m {
                            let dy = p.dmean[j * d + k] + (0..=j).map(|q| dl[k][(j, q)] * zs[q]).sum::<f64>();
                            g[k] += gy[j] * dy;
                        }
                    }
                }
                let n = z.len() as f64;
                (v / n, g.into_iter().map(|x| x / n).collect())
            }
        }
    }
}

/// Chain rule from (μ_j, σ_j) to x, with ∂σ/∂x = ∂Σ_jj/∂x / (2σ).
fn chain_marginal(p: &PredictionGrad, dmu: &[f64], ds: &[f64], s: &[f64], d: usize) -> Vec<f64> {
    let m = dmu.len();
    (0..d)
        .map(|k| {
            (0..m)
                .map(|j| {
                    let dsig = if s[j] > 1e-150 { p.dcov[(j * m + j) * d + k] / (2.0 * s[j]) } else { 0.0 };
                    dmu[j] * p.dmean[j * d + k] + ds[j] * dsig
                })
                .sum::<f64>()
        })
        .collect()
}

/// Cholesky of a small posterior covariance, with a jitter if it is not quite PD.
pub(crate) fn cov_cholesky(cov: &[f64], m: usize) -> DMatrix<f64> {
    let c = DMatrix::from_row_slice(m, m, cov);
    let scale = (0..m).map(|j| c[(j, j)].abs()).fold(0.0, f64::max).max(1e-300);
    for rel in [0.0, 1e-12, 1e-9, 1e-6] {
        let mut cj = c.clone();
        for j in 0..m {
            cj[(j, j)] += rel * scale;
        }
        if let Some(ch) = cj.cholesky() {
            return ch.l();
        }
    }
    // Degenerate: keep only the marginal scales.
    DMatrix::from_fn(m, m, |a, b| if a == b { sd(c[(a, a)]) } else { 0.0 })
}

/// Options of the acquisition optimiser.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AcqOptOptions {
    /// Scrambled Sobol candidates screened.
    pub raw_samples: usize,
    /// Best candidates refined by projected L-BFGS.
    pub num_restarts: usize,
    pub max_iters: usize,
}

impl Default for AcqOptOptions {
    fn default() -> Self {
        Self { raw_samples: 1024, num_restarts: 6, max_iters: 40 }
    }
}

/// Maximise the acquisition over [0, 1]^d: Sobol screening, then L-BFGS-B on ln α from
/// the best few (log space evens out EHVI's range of magnitudes). Returns (x, α(x)).
///
/// α is the mean over `parts`, each a model with its acquisition: one part for the ordinary
/// suggestion, one per fantasy when points are pending (the fantasies share the posterior
/// variance and differ in their means and fronts).
pub fn optimize_acquisition(parts: &[(&Surrogate, &Acquisition)], dim: usize, opts: &AcqOptOptions, seed: u64) -> (Vec<f64>, f64) {
    assert!(!parts.is_empty(), "an acquisition needs a model");
    let weight = 1.0 / parts.len() as f64;
    let value = |x: &[f64]| parts.iter().map(|(m, a)| a.value(&m.predict(x))).sum::<f64>() * weight;
    let sob = Sobol::scrambled(dim, seed).expect("input dimension within Sobol dimensions");
    let cands = sob.points(0, opts.raw_samples.max(1));
    let mut vals: Vec<(f64, usize)> = Vec::with_capacity(cands.len());
    for (chunk_i, chunk) in cands.chunks(256).enumerate() {
        let mut sums = vec![0.0; chunk.len()];
        for (model, acq) in parts {
            for (s, p) in sums.iter_mut().zip(model.predict_batch(chunk)) {
                *s += acq.value(&p) * weight;
            }
        }
        for (k, v) in sums.into_iter().enumerate() {
            vals.push((if v.is_finite() { v } else { f64::NEG_INFINITY }, chunk_i * 256 + k));
        }
    }
    vals.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut best = (cands[vals[0].1].clone(), vals[0].0);
    let lo = vec![0.0; dim];
    let hi = vec![1.0; dim];
    let lopts = LbfgsOptions { max_iters: opts.max_iters, memory: 6, gtol: 1e-9, ftol: 1e-9 };
    for &(v0, i) in vals.iter().take(opts.num_restarts) {
        if v0.is_nan() || v0 <= 0.0 {
            continue;
        }
        let r = minimize_box(
            |x| {
                let (mut v, mut g) = (0.0, vec![0.0; dim]);
                for (model, acq) in parts {
                    let (vp, gp) = acq.value_grad(&model.predict_grad(x));
                    v += vp * weight;
                    g.iter_mut().zip(gp).for_each(|(gi, gpi)| *gi += gpi * weight);
                }
                if v > 1e-300 && v.is_finite() { Some((-v.ln(), g.iter().map(|gi| -gi / v).collect())) } else { None }
            },
            &cands[i],
            &lo,
            &hi,
            &lopts,
        );
        if let Some(r) = r {
            let v = value(&r.x);
            if v > best.1 {
                best = (r.x, v);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pareto::hypervolume;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;
    use rand_pcg::Pcg64;

    /// Plain Monte Carlo of E[HVI(Y)] with independent normals: (mean, standard error).
    fn mc_ehvi(front: &[Vec<f64>], r: &[f64], mu: &[f64], l: &DMatrix<f64>, n: usize, seed: u64) -> (f64, f64) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let boxes = BoxDecomposition::new(front, r);
        let m = mu.len();
        let (mut s, mut s2) = (0.0, 0.0);
        let mut z = vec![0.0; m];
        let mut y = vec![0.0; m];
        for _ in 0..n {
            for v in z.iter_mut() {
                *v = rng.sample(StandardNormal);
            }
            for j in 0..m {
                y[j] = mu[j] + (0..m).map(|k| l[(j, k)] * z[k]).sum::<f64>();
            }
            let h = boxes.improvement(&y);
            s += h;
            s2 += h * h;
        }
        let mean = s / n as f64;
        (mean, ((s2 / n as f64 - mean * mean) / n as f64).sqrt())
    }

    fn random_front(n: usize, seed: u64) -> Vec<Vec<f64>> {
        // Points on a concave curve (mutually non-dominated) plus dominated clutter.
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut pts: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                let t: f64 = rng.random::<f64>() * std::f64::consts::FRAC_PI_2;
                vec![t.cos(), t.sin()]
            })
            .collect();
        pts.push(vec![0.2, 0.3]);
        pts
    }

    #[test]
    fn ehvi_2d_matches_monte_carlo() {
        let r = [0.0, 0.0];
        for seed in 0..4u64 {
            let obs = random_front(2 + 3 * seed as usize, seed);
            let Acquisition::Ehvi { front, .. } = Acquisition::ehvi(&obs, &r) else { unreachable!() };
            let mut rng = Pcg64::seed_from_u64(100 + seed);
            let mu = [rng.random::<f64>() * 1.2, rng.random::<f64>() * 1.2];
            let s = [0.05 + 0.4 * rng.random::<f64>(), 0.05 + 0.4 * rng.random::<f64>()];
            let (v, _, _) = ehvi_2d(&front, &r, mu, s);
            let l = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(s.to_vec()));
            let (mc, se) = mc_ehvi(&obs, &r, &mu, &l, 1_000_000, seed);
            assert!((v - mc).abs() < 3.0 * se, "seed {seed}: closed {v} vs MC {mc} ± {se}");
            // The general box form agrees with the stripe sum.
            let boxes = BoxDecomposition::new(&obs, &r);
            assert!((ehvi_boxes(&boxes, &mu, &s).0 - v).abs() < 1e-12);
        }
    }

    #[test]
    fn ehvi_with_empty_front_is_product_of_excesses() {
        // No observation above r: EHVI = E[(Y1 − r1)⁺] E[(Y2 − r2)⁺]; check against MC.
        let r = [0.0, 0.0];
        let obs = vec![vec![-1.0, 0.5]];
        let acq = Acquisition::ehvi(&obs, &r);
        let p = Prediction { mean: vec![0.1, -0.2], cov: vec![0.09, 0.0, 0.0, 0.16] };
        let v = acq.value(&p);
        let l = DMatrix::from_row_slice(2, 2, &[0.3, 0.0, 0.0, 0.4]);
        let (mc, se) = mc_ehvi(&[], &r, &p.mean, &l, 1_000_000, 7);
        assert!((v - mc).abs() < 3.0 * se, "{v} vs {mc} ± {se}");
    }

    #[test]
    fn ehvi_tends_to_the_deterministic_improvement() {
        let r = [0.0, 0.0];
        let obs = random_front(6, 3);
        let Acquisition::Ehvi { front, .. } = Acquisition::ehvi(&obs, &r) else { unreachable!() };
        let y = [0.8, 0.75];
        let mut with = obs.clone();
        with.push(y.to_vec());
        let exact = hypervolume(&with, &r) - hypervolume(&obs, &r);
        for &s in &[1e-8, 0.0] {
            let (v, _, _) = ehvi_2d(&front, &r, y, [s, s]);
            assert!((v - exact).abs() < 1e-7, "σ={s}: {v} vs {exact}");
        }
    }

    #[test]
    fn ehvi_3d_matches_monte_carlo() {
        let mut rng = Pcg64::seed_from_u64(4);
        let obs: Vec<Vec<f64>> = (0..7)
            .map(|_| {
                let v: Vec<f64> = (0..3).map(|_| rng.random::<f64>()).collect();
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                v.iter().map(|x| x / n).collect()
            })
            .collect();
        let r = [0.0, 0.0, 0.0];
        let acq = Acquisition::ehvi(&obs, &r);
        let p = Prediction { mean: vec![0.6, 0.5, 0.55], cov: vec![0.04, 0.0, 0.0, 0.0, 0.09, 0.0, 0.0, 0.0, 0.02] };
        let v = acq.value(&p);
        let l = DMatrix::from_row_slice(3, 3, &[0.2, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.02f64.sqrt()]);
        let (mc, se) = mc_ehvi(&obs, &r, &p.mean, &l, 1_000_000, 9);
        assert!((v - mc).abs() < 3.0 * se, "{v} vs {mc} ± {se}");
    }

    #[test]
    fn correlated_qmc_ehvi_matches_correlated_monte_carlo() {
        let r = [0.0, 0.0];
        let obs = random_front(5, 11);
        let acq = Acquisition::ehvi_correlated(&obs, &r, 4096, 3);
        let cov = [0.09, -0.08, -0.08, 0.1];
        let p = Prediction { mean: vec![0.7, 0.6], cov: cov.to_vec() };
        let v = acq.value(&p);
        let l = DMatrix::from_row_slice(2, 2, &cov).cholesky().unwrap().l();
        let (mc, se) = mc_ehvi(&obs, &r, &p.mean, &l, 1_000_000, 12);
        // QMC error at 4096 points is far below the MC standard error.
        assert!((v - mc).abs() < 3.0 * se + 1e-4, "{v} vs {mc} ± {se}");
        // Strong negative correlation changes the answer: the marginal closed form differs.
        let marginal = Acquisition::ehvi(&obs, &r).value(&p);
        assert!((marginal - mc).abs() > 10.0 * se, "correlation should matter here");
    }

    #[test]
    fn ei_matches_monte_carlo() {
        let mut rng = Pcg64::seed_from_u64(2);
        let (best, mu, s) = (0.3, 0.1, 0.4);
        let n = 1_000_000;
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..n {
            let z: f64 = rng.sample(StandardNormal);
            let v = (mu + s * z - best).max(0.0);
            a += v;
            b += v * v;
        }
        let mean = a / n as f64;
        let se = ((b / n as f64 - mean * mean) / n as f64).sqrt();
        let (ei, _, _) = expected_improvement(best, mu, s);
        assert!((ei - mean).abs() < 3.0 * se, "{ei} vs {mean} ± {se}");
    }

    #[test]
    fn closed_form_derivatives_match_finite_differences() {
        let r = [0.0, 0.0];
        let obs = random_front(6, 8);
        let Acquisition::Ehvi { front, boxes, .. } = Acquisition::ehvi(&obs, &r) else { unreachable!() };
        let mu = [0.6, 0.7];
        let s = [0.2, 0.15];
        let (_, dmu, ds) = ehvi_2d(&front, &r, mu, s);
        let h = 1e-6;
        for j in 0..2 {
            let (mut a, mut b) = (mu, mu);
            a[j] += h;
            b[j] -= h;
            let fd = (ehvi_2d(&front, &r, a, s).0 - ehvi_2d(&front, &r, b, s).0) / (2.0 * h);
            assert!((fd - dmu[j]).abs() < 1e-7, "dmu{j}");
            let (mut a, mut b) = (s, s);
            a[j] += h;
            b[j] -= h;
            let fd = (ehvi_2d(&front, &r, mu, a).0 - ehvi_2d(&front, &r, mu, b).0) / (2.0 * h);
            assert!((fd - ds[j]).abs() < 1e-7, "ds{j}");
        }
        let m3 = [0.5, 0.4, 0.3];
        let s3 = [0.1, 0.2, 0.3];
        let obs3: Vec<Vec<f64>> = vec![vec![0.6, 0.2, 0.4], vec![0.3, 0.7, 0.1], vec![0.2, 0.3, 0.8]];
        let b3 = BoxDecomposition::new(&obs3, &[0.0; 3]);
        let (_, dm3, ds3) = ehvi_boxes(&b3, &m3, &s3);
        for j in 0..3 {
            let (mut a, mut b) = (m3, m3);
            a[j] += h;
            b[j] -= h;
            let fd = (ehvi_boxes(&b3, &a, &s3).0 - ehvi_boxes(&b3, &b, &s3).0) / (2.0 * h);
            assert!((fd - dm3[j]).abs() < 1e-7);
            let (mut a, mut b) = (s3, s3);
            a[j] += h;
            b[j] -= h;
            let fd = (ehvi_boxes(&b3, &m3, &a).0 - ehvi_boxes(&b3, &m3, &b).0) / (2.0 * h);
            assert!((fd - ds3[j]).abs() < 1e-7);
        }
        let _ = boxes;
        let (_, dm, dsg) = expected_improvement(0.2, 0.1, 0.3);
        let fd_m = (expected_improvement(0.2, 0.1 + h, 0.3).0 - expected_improvement(0.2, 0.1 - h, 0.3).0) / (2.0 * h);
        let fd_s = (expected_improvement(0.2, 0.1, 0.3 + h).0 - expected_improvement(0.2, 0.1, 0.3 - h).0) / (2.0 * h);
        assert!((fd_m - dm).abs() < 1e-8 && (fd_s - dsg).abs() < 1e-8);
    }

    #[test]
    fn acquisition_input_gradients_match_finite_differences() {
        use crate::gp::{Gp, GpSpec};
        let mut rng = Pcg64::seed_from_u64(31);
        let x: Vec<Vec<f64>> = (0..12).map(|_| (0..2).map(|_| rng.random::<f64>()).collect()).collect();
        let y: Vec<Vec<f64>> = x.iter().map(|p| vec![(3.0 * p[0]).sin() + p[1], (2.0 * p[1]).cos() - 0.5 * p[0]]).collect();
        let spec = GpSpec::new(2, 2, 1);
        let mut params = spec.default_params();
        params.w = vec![0.8, -0.5];
        let model = Surrogate::Icm(Gp::new(spec, x, &y, params).unwrap());
        let reference = [-1.0, -1.0];
        let best = y.iter().map(|r| r[0]).fold(f64::NEG_INFINITY, f64::max);
        let acqs = [Acquisition::ehvi(&y, &reference), Acquisition::ehvi_correlated(&y, &reference, 256, 1), Acquisition::ei(best)];
        let x0 = [0.37, 0.61];
        for (ai, acq) in acqs.iter().enumerate() {
            let (v, g) = acq.value_grad(&model.predict_grad(&x0));
            assert!((v - acq.value(&model.predict(&x0))).abs() < 1e-12 * (1.0 + v.abs()));
            for k in 0..2 {
                let h = 1e-6;
                let (mut a, mut b) = (x0, x0);
                a[k] += h;
                b[k] -= h;
                let fd = (acq.value(&model.predict(&a)) - acq.value(&model.predict(&b))) / (2.0 * h);
                assert!((fd - g[k]).abs() < 1e-5 * (1.0 + fd.abs()), "acq {ai} dim {k}: fd {fd} vs {}", g[k]);
            }
        }
    }
}
