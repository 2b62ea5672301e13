//! The ask/tell core: `suggest()` → θ, `observe(θ, y)`. All state is plain data
//! (serde), so a run can be checkpointed and resumed bit for bit: the random numbers of
//! each step are derived from (seed, number of observations), never carried as a stream.

use crate::acquisition::{AcqOptOptions, Acquisition, cov_cholesky, optimize_acquisition};
use crate::config::{Method, OptimizerConfig, PendingStrategy, Scalarization};
use crate::error::{OptError, Result};
use crate::gp::{FitOptions, Gp, GpParams, GpSpec};
use crate::model::{ModelKind, Surrogate, SurrogateSpec};
use crate::pareto::ParetoFront;
use crate::sobol::Sobol;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::time::Instant;

const STATE_VERSION: u32 = 1;

/// Everything needed to resume a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimizerState {
    pub version: u32,
    pub config: OptimizerConfig,
    /// Observed inputs in the unit box (θ mapped by the configured bounds).
    pub x: Vec<Vec<f64>>,
    /// Observed objective values (maximised).
    pub y: Vec<Vec<f64>>,
    /// Last MAP hyperparameters (one set per GP) and the data count they were fitted on.
    pub hyperparameters: Option<Vec<GpParams>>,
    pub fitted_on: usize,
}

/// Wall time of the last suggestion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterTiming {
    pub fit_s: f64,
    pub acq_s: f64,
}

#[derive(Debug)]
pub struct Optimizer {
    state: OptimizerState,
    sobol: Sobol,
    /// Cache of the conditioned model (rebuilt from the state when absent).
    model: Option<(usize, Surrogate)>,
    timing: IterTiming,
}

fn mix(seed: u64, n: usize, salt: u64) -> u64 {
    // SplitMix64 finaliser: decorrelates per-step seeds.
    let mut z = seed ^ (n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ salt.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Optimizer {
    pub fn new(config: OptimizerConfig) -> Result<Self> {
        config.validate()?;
        let state = OptimizerState { version: STATE_VERSION, config, x: vec![], y: vec![], hyperparameters: None, fitted_on: 0 };
        Self::from_state(state)
    }

    pub fn from_state(state: OptimizerState) -> Result<Self> {
        if state.version != STATE_VERSION {
            return Err(OptError::Checkpoint(format!("state version {} (this build reads {STATE_VERSION})", state.version)));
        }
        state.config.validate()?;
        if state.x.len() != state.y.len() {
            return Err(OptError::Checkpoint(format!("{} inputs but {} outputs", state.x.len(), state.y.len())));
        }
        let sobol = Sobol::scrambled(state.config.bounds.len(), state.config.seed)?;
        Ok(Self { state, sobol, model: None, timing: IterTiming::default() })
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(&self.state).expect("state is plain data")
    }

    pub fn from_json(text: &str) -> Result<Self> {
        let state: OptimizerState = serde_json::from_str(text).map_err(|e| OptError::Checkpoint(e.to_string()))?;
        Self::from_state(state)
    }

    pub fn state(&self) -> &OptimizerState {
        &self.state
    }
    pub fn config(&self) -> &OptimizerConfig {
        &self.state.config
    }
    pub fn n_observations(&self) -> usize {
        self.state.x.len()
    }
    pub fn last_timing(&self) -> IterTiming {
        self.timing
    }
    /// True once the initial design and the configured iterations are all observed.
    pub fn finished(&self) -> bool {
        self.n_observations() >= self.state.config.n_init + self.state.config.iterations
    }

    fn to_box(&self, u: &[f64]) -> Vec<f64> {
        u.iter().zip(&self.state.config.bounds).map(|(v, b)| b[0] + v * (b[1] - b[0])).collect()
    }
    fn to_unit(&self, theta: &[f64]) -> Vec<f64> {
        theta.iter().zip(&self.state.config.bounds).map(|(v, b)| (v - b[0]) / (b[1] - b[0])).collect()
    }

    /// Record an evaluation: θ in the configured box, y the objective values (maximised).
    pub fn observe(&mut self, theta: &[f64], y: &[f64]) -> Result<()> {
        let c = &self.state.config;
        if theta.len() != c.bounds.len() {
            return Err(OptError::Dimension { what: "observed θ", expected: c.bounds.len(), got: theta.len() });
        }
        if y.len() != c.objectives {
            return Err(OptError::Dimension { what: "observed objectives", expected: c.objectives, got: y.len() });
        }
        if theta.iter().chain(y).any(|v| !v.is_finite()) {
            return Err(OptError::NonFinite { what: "observation" });
        }
        let u = self.to_unit(theta);
        self.state.x.push(u);
        self.state.y.push(y.to_vec());
        Ok(())
    }

    /// The next θ to evaluate (in the configured box). Deterministic given the state.
    pub fn suggest(&mut self) -> Result<Vec<f64>> {
        self.suggest_with_pending(&[])
    }

    /// The next θ while `pending` (θ in the box) are still being evaluated on other rigs
    /// (asynchronous batch BO by the Kriging believer, Ginsbourger et al. 2010): each pending point
    /// is believed to score the model's posterior mean there, the model is conditioned on those
    /// beliefs with the hyperparameters and the output scaling of the real data, and the
    /// acquisition (its Pareto front or incumbent included) is optimised over data and beliefs.
    /// The beliefs shrink the posterior variance and the expected improvement at and around the
    /// pending points, so the next rig is sent elsewhere. With `acquisition.pending: fantasies` the
    /// acquisition is instead averaged over joint posterior draws of the pending outcomes, each
    /// conditioned on ([`fantasy`]). Sobol points are taken in dispatch order
    /// (the observed plus the pending); past the design, the model takes over once half of the
    /// design is back. Deterministic given the state and `pending`; with none it is
    /// [`Self::suggest`]. The choices were measured on the benchmarks (README "Several rigs").
    pub fn suggest_with_pending(&mut self, pending: &[Vec<f64>]) -> Result<Vec<f64>> {
        let n = self.n_observations();
        let c = self.state.config.clone();
        if let Some(p) = pending.iter().find(|p| p.len() != c.bounds.len()) {
            return Err(OptError::Dimension { what: "pending θ", expected: c.bounds.len(), got: p.len() });
        }
        if pending.iter().flatten().any(|v| !v.is_finite()) {
            return Err(OptError::NonFinite { what: "pending θ" });
        }
        // Which suggestion this is, in dispatch order: seeds the acquisition's random draws.
        let step = n + pending.len();
        self.timing = IterTiming::default();
        if c.method == Method::Sobol || step < c.n_init {
            return Ok(self.to_box(&self.sobol.point(step as u64)));
        }
        if n < (c.n_init / 2).max(2) {
            // Too little data for a model while the design's points are out (less than half of
            // them back): Sobol goes on. Measured on the benchmarks (README "Several rigs").
            return Ok(self.to_box(&self.sobol.point(step as u64)));
        }
        let dim = c.bounds.len();
        let mut rng = Pcg64::seed_from_u64(mix(c.seed, n, 1));
        // Targets of the surrogate: all objectives (MOBO) or one scalar (scalar BO).
        let targets: Vec<Vec<f64>> = match (&c.method, &c.scalarization) {
            (Method::Mobo, _) => self.state.y.clone(),
            (_, Scalarization::Objective) => self.state.y.iter().map(|r| vec![r[c.scalar_objective]]).collect(),
            (_, Scalarization::Chebyshev) => chebyshev(&self.state.y, &mut rng),
        };
        let spec = SurrogateSpec {
            kind: if c.method == Method::Mobo { c.model } else { ModelKind::Icm },
            dim,
            outputs: targets[0].len(),
            rank: c.icm_rank,
            min_noise_var: c.fit.min_noise_var,
        };
        let t0 = Instant::now();
        let model = match self.model.take() {
            Some((k, m)) if k == n && c.scalarization != Scalarization::Chebyshev => m,
            _ if self.state.hyperparameters.is_some()
                && (self.state.fitted_on == n
                    || (n >= c.n_init.max(c.fit.refit_every_point_below) && !(n - c.n_init).is_multiple_of(c.fit.refit_every))) =>
            {
                // Resumed after a fit at this n, or between refits: condition on the stored
                // optimum. Decided by n alone, so a resumed run takes the same path. Before the
                // design is all back (several rigs), every suggestion refits: few points, cheap.
                condition(&spec, &self.state.x, &targets, self.state.hyperparameters.as_deref().unwrap())?
            }
            _ => {
                let opts = FitOptions { restarts: c.fit.restarts, refine: c.fit.refine, max_iters: c.fit.max_iters };
                let (m, _, _) = Surrogate::fit(&spec, &self.state.x, &targets, self.state.hyperparameters.as_deref(), &mut rng, &opts)?;
                self.state.hyperparameters = Some(m.params());
                self.state.fitted_on = n;
                m
            }
        };
        // The candidates out on other rigs: models conditioned on outcomes there, each with the
        // objective values its acquisition's front is made of (data and those outcomes).
        let xp: Vec<Vec<f64>> = pending.iter().map(|t| self.to_unit(t)).collect();
        let conditioned: Vec<(Surrogate, Vec<Vec<f64>>)> = if xp.is_empty() {
            vec![]
        } else if c.acquisition.pending == PendingStrategy::Believer {
            // The Kriging believer: the posterior mean as their outcome.
            let beliefs: Vec<Vec<f64>> = model.predict_batch(&xp).into_iter().map(|p| p.mean).collect();
            vec![(model.with_data(&xp, &beliefs)?, targets.iter().chain(&beliefs).cloned().collect())]
        } else {
            let mut rng = Pcg64::seed_from_u64(mix(c.seed, step, 4));
            (0..c.acquisition.fantasies).map(|_| fantasy(&model, &xp, &targets, &mut rng)).collect::<Result<_>>()?
        };
        let fit_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let acquisition = |y: &[Vec<f64>]| match c.method {
            Method::Mobo if c.acquisition.correlated => {
                Acquisition::ehvi_correlated(y, &c.reference_point, c.acquisition.qmc_samples, mix(c.seed, step, 2))
            }
            Method::Mobo => Acquisition::ehvi(y, &c.reference_point),
            _ => Acquisition::ei(y.iter().map(|r| r[0]).fold(f64::NEG_INFINITY, f64::max)),
        };
        let acqs: Vec<(&Surrogate, Acquisition)> = if conditioned.is_empty() {
            vec![(&model, acquisition(&targets))]
        } else {
            conditioned.iter().map(|(m, y)| (m, acquisition(y))).collect()
        };
        let parts: Vec<(&Surrogate, &Acquisition)> = acqs.iter().map(|(m, a)| (*m, a)).collect();
        let aopts = AcqOptOptions {
            raw_samples: c.acquisition.raw_samples,
            num_restarts: c.acquisition.num_restarts,
            max_iters: c.acquisition.max_iters,
        };
        let (u, _) = optimize_acquisition(&parts, dim, &aopts, mix(c.seed, step, 3));
        self.timing = IterTiming { fit_s, acq_s: t1.elapsed().as_secs_f64() };
        self.model = Some((n, model));
        Ok(self.to_box(&u))
    }

    /// Current Pareto front and set (θ in box units), its hypervolume and knee.
    pub fn front(&self) -> ParetoFront {
        let thetas: Vec<Vec<f64>> = self.state.x.iter().map(|u| self.to_box(u)).collect();
        ParetoFront::from_observations(&thetas, &self.state.y, &self.state.config.reference_point)
    }

    /// The knee controller: (θ, objective values).
    pub fn knee(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let f = self.front();
        f.knee.map(|k| (f.inputs[k].clone(), f.values[k].clone()))
    }
}

/// One fantasy of the pending points' outcomes: a joint posterior draw, taken point by point
/// (each drawn from the model conditioned on the draws before it, which is the joint), and the
/// model conditioned on all of them. Latent draws: the noise is the model's floor.
fn fantasy<R: Rng>(model: &Surrogate, xp: &[Vec<f64>], targets: &[Vec<f64>], rng: &mut R) -> Result<(Surrogate, Vec<Vec<f64>>)> {
    let mut m = model.clone();
    let mut y = targets.to_vec();
    for x in xp {
        let p = m.predict(x);
        let l = cov_cholesky(&p.cov, p.mean.len());
        let z: Vec<f64> = (0..p.mean.len()).map(|_| rng.sample(StandardNormal)).collect();
        let draw: Vec<f64> = (0..p.mean.len()).map(|j| p.mean[j] + (0..=j).map(|k| l[(j, k)] * z[k]).sum::<f64>()).collect();
        m = m.with_data(std::slice::from_ref(x), std::slice::from_ref(&draw))?;
        y.push(draw);
    }
    Ok((m, y))
}

fn condition(spec: &SurrogateSpec, x: &[Vec<f64>], y: &[Vec<f64>], params: &[GpParams]) -> Result<Surrogate> {
    let mk = |m: usize| {
        let mut s = GpSpec::new(spec.dim, m, spec.rank);
        s.min_noise_var = spec.min_noise_var;
        s
    };
    Ok(match spec.kind {
        ModelKind::Icm => Surrogate::Icm(Gp::new(mk(spec.outputs), x.to_vec(), y, params[0].clone())?),
        ModelKind::Independent => Surrogate::Independent(
            (0..spec.outputs)
                .map(|j| {
                    let yj: Vec<Vec<f64>> = y.iter().map(|r| vec![r[j]]).collect();
                    Gp::new(mk(1), x.to_vec(), &yj, params[j].clone())
                })
                .collect::<Result<_>>()?,
        ),
    })
}

/// ParEGO's augmented Chebyshev scalarisation (maximisation) with fresh simplex weights.
fn chebyshev<R: Rng>(y: &[Vec<f64>], rng: &mut R) -> Vec<Vec<f64>> {
    let m = y[0].len();
    let e: Vec<f64> = (0..m).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
    let s: f64 = e.iter().sum();
    let w: Vec<f64> = e.iter().map(|v| v / s).collect();
    let lo: Vec<f64> = (0..m).map(|j| y.iter().map(|r| r[j]).fold(f64::INFINITY, f64::min)).collect();
    let hi: Vec<f64> = (0..m).map(|j| y.iter().map(|r| r[j]).fold(f64::NEG_INFINITY, f64::max)).collect();
    y.iter()
        .map(|r| {
            let z: Vec<f64> = (0..m).map(|j| if hi[j] > lo[j] { (r[j] - lo[j]) / (hi[j] - lo[j]) } else { 0.5 }).collect();
            let min = (0..m).map(|j| w[j] * z[j]).fold(f64::INFINITY, f64::min);
            vec![min + 0.05 * (0..m).map(|j| w[j] * z[j]).sum::<f64>()]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problems::Problem;

    fn small_config(method: Method) -> OptimizerConfig {
        let mut c = OptimizerConfig {
            method,
            n_init: 5,
            iterations: 3,
            seed: 3,
            bounds: vec![[-1.0, 1.0], [0.0, 2.0]],
            reference_point: vec![-18.0, -6.0],
            ..OptimizerConfig::default()
        };
        c.fit.restarts = 2;
        c.acquisition.raw_samples = 128;
        c.acquisition.num_restarts = 2;
        c
    }

    fn objective(theta: &[f64]) -> Vec<f64> {
        // Branin-Currin on the mapped box, negated (maximised).
        let u = [(theta[0] + 1.0) / 2.0, theta[1] / 2.0];
        Problem::BraninCurrin.evaluate(&u).iter().map(|v| -v).collect()
    }

    /// Four suggestions, each with the ones before it pending, checked to be at least `min_distance`
    /// apart in the unit box (the test box is [-1, 1] × [0, 2]).
    fn batch_of_four(o: &mut Optimizer, min_distance: f64) -> Vec<Vec<f64>> {
        let mut batch = vec![o.suggest().unwrap()];
        for _ in 0..3 {
            let next = o.suggest_with_pending(&batch).unwrap();
            batch.push(next);
        }
        for i in 0..4 {
            for j in 0..i {
                let d = ((batch[i][0] - batch[j][0]) / 2.0).hypot((batch[i][1] - batch[j][1]) / 2.0);
                assert!(d > min_distance, "points {j} and {i} of the batch coincide: {batch:?}");
            }
        }
        batch
    }

    #[test]
    fn checkpoint_resume_reproduces_the_run() {
        for method in [Method::Mobo, Method::ScalarBo] {
            let mut a = Optimizer::new(small_config(method)).unwrap();
            let mut seq = vec![];
            let mut resumed = None;
            for k in 0..8 {
                let t = a.suggest().unwrap();
                assert!(t.iter().zip(&a.config().bounds).all(|(v, b)| *v >= b[0] && *v <= b[1]), "θ out of the box");
                a.observe(&t, &objective(&t)).unwrap();
                seq.push(t);
                if k == 5 {
                    resumed = Some(a.to_json());
                }
            }
            let mut b = Optimizer::from_json(&resumed.unwrap()).unwrap();
            assert_eq!(b.n_observations(), 6);
            for k in 6..8 {
                let t = b.suggest().unwrap();
                assert_eq!(t, seq[k], "{method:?} step {k} differs after resume");
                b.observe(&t, &objective(&t)).unwrap();
            }
            assert_eq!(a.state(), b.state());
            assert!(a.finished());
        }
    }

    #[test]
    fn hyperparameters_are_refitted_every_refit_every_iterations_and_kept_in_between() {
        let mut c = small_config(Method::Mobo);
        c.iterations = 7;
        c.fit.refit_every = 3;
        c.fit.refit_every_point_below = 0;
        let mut o = Optimizer::new(c).unwrap();
        let mut fits = vec![];
        for k in 0..12 {
            let before = o.state().hyperparameters.clone();
            let t = o.suggest().unwrap();
            o.observe(&t, &objective(&t)).unwrap();
            if k >= 5 {
                fits.push((k - 5, o.state().hyperparameters != before, o.state().fitted_on));
            }
        }
        // Model-based iterations 0, 3 and 6 refit (new MAP, fitted_on = n); the others condition
        // on the last fit's hyperparameters.
        let want: Vec<(usize, bool, usize)> = (0..7).map(|i| (i, i % 3 == 0, 5 + 3 * (i / 3))).collect();
        assert_eq!(fits, want);
    }

    /// Below `refit_every_point_below` observations every iteration refits; from there on every
    /// `refit_every`th, counted from the end of the design as before.
    #[test]
    fn hyperparameters_are_refitted_at_every_point_below_the_threshold() {
        let mut c = small_config(Method::Mobo);
        c.iterations = 9;
        c.fit.refit_every = 3;
        c.fit.refit_every_point_below = 9;
        let mut o = Optimizer::new(c).unwrap();
        let mut refits = vec![];
        for _ in 0..14 {
            let n = o.n_observations();
            let t = o.suggest().unwrap();
            if n >= 5 {
                refits.push((n, o.state().fitted_on == n));
            }
            o.observe(&t, &objective(&t)).unwrap();
        }
        // n = 5 … 8 refit (below 9); from 9 on only where (n − 5) is a multiple of 3: 11.
        let want: Vec<(usize, bool)> = (5..14).map(|n| (n, n < 9 || (n - 5) % 3 == 0)).collect();
        assert_eq!(refits, want);
    }

    /// Asynchronous batch BO: in the design, Sobol points in dispatch order; past it, a point
    /// that is still out pushes the next suggestion away from it, and the same state and pending
    /// points give the same suggestion.
    #[test]
    fn a_suggestion_with_points_pending_takes_them_into_account() {
        let c = small_config(Method::Mobo);
        let s = Sobol::scrambled(2, c.seed).unwrap();
        let mut o = Optimizer::new(c.clone()).unwrap();
        let first = o.suggest().unwrap();
        let pending = vec![first.clone(), o.suggest_with_pending(std::slice::from_ref(&first)).unwrap()];
        let third = o.suggest_with_pending(&pending).unwrap();
        let u = s.point(2);
        assert!((third[0] - (-1.0 + 2.0 * u[0])).abs() < 1e-15 && (third[1] - 2.0 * u[1]).abs() < 1e-15, "Sobol point 2");
        for t in [first, pending[1].clone(), third] {
            o.observe(&t, &objective(&t)).unwrap();
        }
        // Past the design with less than half of it back (1 of 5 observed, 4 out): Sobol point 5.
        let mut o1 = Optimizer::new(c.clone()).unwrap();
        let t0 = o1.suggest().unwrap();
        o1.observe(&t0, &objective(&t0)).unwrap();
        let out = vec![vec![0.0, 1.0]; 4];
        let fifth = o1.suggest_with_pending(&out).unwrap();
        let u = s.point(5);
        assert!((fifth[0] - (-1.0 + 2.0 * u[0])).abs() < 1e-15 && (fifth[1] - 2.0 * u[1]).abs() < 1e-15, "Sobol point 5");
        for k in 3..5 {
            let u = s.point(k);
            let t = vec![-1.0 + 2.0 * u[0], 2.0 * u[1]];
            o.observe(&t, &objective(&t)).unwrap();
        }
        // Without the believer every free rig would get the sequential point again; with it, a batch
        // of four is four distinct points (a unit-box distance of 0.01 is 40 resolution steps of
        // the acquisition's optimiser away from a duplicate).
        let sequential = o.suggest().unwrap();
        assert_eq!(o.suggest().unwrap(), sequential);
        let batch = batch_of_four(&mut o, 0.01);
        assert_eq!(batch[0], sequential);
        assert_eq!(o.suggest_with_pending(&batch[..2]).unwrap(), batch[2], "deterministic");
        assert!(matches!(o.suggest_with_pending(&[vec![0.0]]), Err(OptError::Dimension { .. })));
        assert!(matches!(o.suggest_with_pending(&[vec![f64::NAN, 0.0]]), Err(OptError::NonFinite { .. })));
    }

    /// The fantasies are joint posterior draws at the pending points. Over 4,000 of them, the draws
    /// at one point have the model's posterior mean and variance there (Monte Carlo against the
    /// closed form: means within 4 standard errors, variances within 10 %, 4.5 of theirs), and a
    /// second pending point at the same place, drawn given the first, follows it (correlation
    /// above 0.99: the two differ by no more than the model's noise).
    #[test]
    fn fantasies_are_draws_of_the_joint_posterior_at_the_pending_points() {
        let mut o = Optimizer::new(small_config(Method::Mobo)).unwrap();
        for _ in 0..8 {
            let t = o.suggest().unwrap();
            o.observe(&t, &objective(&t)).unwrap();
        }
        let spec = SurrogateSpec { kind: ModelKind::Icm, dim: 2, outputs: 2, rank: 1, min_noise_var: 1e-6 };
        let mut rng = Pcg64::seed_from_u64(7);
        let (model, _, _) = Surrogate::fit(&spec, &o.state.x, &o.state.y, None, &mut rng, &FitOptions::default()).unwrap();
        let at = vec![0.35, 0.8];
        let p = model.predict(&at);
        let n = 4000;
        let draws: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
            .map(|_| {
                let (_, y) = fantasy(&model, &[at.clone(), at.clone()], &o.state.y, &mut rng).unwrap();
                assert_eq!(y.len(), 10, "the data and the two fantasised outcomes");
                (y[8].clone(), y[9].clone())
            })
            .collect();
        for j in 0..2 {
            let first: Vec<f64> = draws.iter().map(|d| d.0[j]).collect();
            let second: Vec<f64> = draws.iter().map(|d| d.1[j]).collect();
            let mean = first.iter().sum::<f64>() / n as f64;
            let var = first.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let (mu, v) = (p.mean[j], p.cov[j * 2 + j]);
            assert!(v > 0.0);
            assert!((mean - mu).abs() < 4.0 * (v / n as f64).sqrt(), "output {j}: mean {mean} against the posterior's {mu}");
            assert!((var / v - 1.0).abs() < 0.1, "output {j}: variance {var} against the posterior's {v}");
            let m2 = second.iter().sum::<f64>() / n as f64;
            let cov = first.iter().zip(&second).map(|(a, b)| (a - mean) * (b - m2)).sum::<f64>() / (n - 1) as f64;
            let var2 = second.iter().map(|b| (b - m2).powi(2)).sum::<f64>() / (n - 1) as f64;
            let corr = cov / (var * var2).sqrt();
            assert!(corr > 0.99, "output {j}: the second draw at the same point has correlation {corr} with the first");
        }
    }

    /// With `pending: fantasies` a batch of four is four distinct points (without the pending points
    /// each would be the sequential suggestion again; a fantasy where the pending point scored
    /// badly can still send the next one close by, so the bound is a tenth of the believer's), and
    /// the same state and pending points give the same suggestion (the draws are seeded by the step).
    #[test]
    fn fantasies_spread_a_batch_and_are_deterministic() {
        let mut c = small_config(Method::Mobo);
        c.acquisition.pending = PendingStrategy::Fantasies;
        c.acquisition.fantasies = 8;
        let mut o = Optimizer::new(c).unwrap();
        for _ in 0..6 {
            let t = o.suggest().unwrap();
            o.observe(&t, &objective(&t)).unwrap();
        }
        let batch = batch_of_four(&mut o, 0.001);
        assert_eq!(o.suggest_with_pending(&batch[..3]).unwrap(), batch[3], "deterministic");
    }

    #[test]
    fn initial_design_is_the_scrambled_sobol_sequence_in_the_box() {
        let c = small_config(Method::Mobo);
        let s = Sobol::scrambled(2, c.seed).unwrap();
        let mut o = Optimizer::new(c).unwrap();
        for i in 0..5 {
            let t = o.suggest().unwrap();
            let u = s.point(i);
            assert!((t[0] - (-1.0 + 2.0 * u[0])).abs() < 1e-15 && (t[1] - 2.0 * u[1]).abs() < 1e-15);
            o.observe(&t, &objective(&t)).unwrap();
        }
    }

    #[test]
    fn rejects_malformed_observations() {
        let mut o = Optimizer::new(small_config(Method::Mobo)).unwrap();
        assert!(matches!(o.observe(&[0.0], &[0.0, 0.0]), Err(OptError::Dimension { .. })));
        assert!(matches!(o.observe(&[0.0, 1.0], &[f64::NAN, 0.0]), Err(OptError::NonFinite { .. })));
    }

    #[test]
    fn front_and_knee_come_from_the_observations() {
        let mut o = Optimizer::new(small_config(Method::Sobol)).unwrap();
        let ys = [[0.2, 0.9], [0.5, 0.5], [0.9, 0.1], [0.3, 0.3], [0.85, 0.8]];
        for (i, y) in ys.iter().enumerate() {
            o.observe(&[0.1 * i as f64, 1.0], y).unwrap();
        }
        let mut c = o.config().clone();
        c.reference_point = vec![0.0, 0.0];
        let mut state = o.state().clone();
        state.config = c;
        let o = Optimizer::from_state(state).unwrap();
        let f = o.front();
        assert_eq!(f.indices, vec![0, 2, 4]);
        // HV by hand: stripes of (0.9,0.1), (0.85,0.8), (0.2,0.9) above (0,0).
        let want = 0.9 * 0.1 + 0.85 * 0.7 + 0.2 * 0.1;
        assert!((f.hypervolume - want).abs() < 1e-12);
        assert_eq!(o.knee().unwrap().1, vec![0.85, 0.8]);
        assert!((o.knee().unwrap().0[0] - 0.4).abs() < 1e-12);
    }
}
