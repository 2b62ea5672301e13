//! The surrogate: one ICM GP over all outputs, or independent GPs per output.

use crate::error::Result;
use crate::gp::{FitOptions, Gp, GpParams, GpSpec, Prediction, PredictionGrad};
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// K = B ⊗ k (the paper's model).
    Icm,
    /// One GP per output with its own hyperparameters (BoTorch's default for MOBO).
    Independent,
}

#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // one value per suggestion; boxing buys nothing
pub enum Surrogate {
    Icm(Gp),
    Independent(Vec<Gp>),
}

/// Settings that define the surrogate (shared by the ask/tell core and the tests).
#[derive(Clone, Debug, PartialEq)]
pub struct SurrogateSpec {
    pub kind: ModelKind,
    pub dim: usize,
    pub outputs: usize,
    pub rank: usize,
    pub min_noise_var: f64,
}

impl SurrogateSpec {
    fn gp_specs(&self) -> Vec<GpSpec> {
        let mk = |m: usize| {
            let mut s = GpSpec::new(self.dim, m, self.rank);
            s.min_noise_var = self.min_noise_var;
            s
        };
        match self.kind {
            ModelKind::Icm => vec![mk(self.outputs)],
            ModelKind::Independent => (0..self.outputs).map(|_| mk(1)).collect(),
        }
    }
}

impl Surrogate {
    /// Condition on the data with `previous` hyperparameters (or defaults) and MAP-refit.
    /// Returns the model and the summed log posterior before/after the fit.
    pub fn fit<R: Rng>(
        spec: &SurrogateSpec,
        x: &[Vec<f64>],
        y: &[Vec<f64>],
        previous: Option<&[GpParams]>,
        rng: &mut R,
        opts: &FitOptions,
    ) -> Result<(Self, f64, f64)> {
        let specs = spec.gp_specs();
        let mut gps = Vec::with_capacity(specs.len());
        let (mut before, mut after) = (0.0, 0.0);
        for (k, s) in specs.into_iter().enumerate() {
            let start = previous.and_then(|p| p.get(k)).filter(|p| p.to_vec().len() == s.n_params()).cloned();
            let start = start.unwrap_or_else(|| s.default_params());
            let yk: Vec<Vec<f64>> = match spec.kind {
                ModelKind::Icm => y.to_vec(),
                ModelKind::Independent => y.iter().map(|r| vec![r[k]]).collect(),
            };
            let mut gp = Gp::new(s, x.to_vec(), &yk, start)?;
            let rep = gp.fit_map(rng, opts)?;
            before += rep.start_log_posterior;
            after += rep.log_posterior;
            gps.push(gp);
        }
        Ok((
            match spec.kind {
                ModelKind::Icm => Surrogate::Icm(gps.pop().expect("one ICM GP")),
                ModelKind::Independent => Surrogate::Independent(gps),
            },
            before,
            after,
        ))
    }

    /// The same model conditioned on more data, hyperparameters and standardisation kept
    /// ([`Gp::with_data`]).
    pub fn with_data(&self, x: &[Vec<f64>], y: &[Vec<f64>]) -> Result<Self> {
        Ok(match self {
            Surrogate::Icm(g) => Surrogate::Icm(g.with_data(x, y)?),
            Surrogate::Independent(v) => Surrogate::Independent(
                v.iter()
                    .enumerate()
                    .map(|(j, g)| g.with_data(x, &y.iter().map(|r| vec![r[j]]).collect::<Vec<_>>()))
                    .collect::<Result<_>>()?,
            ),
        })
    }

    pub fn params(&self) -> Vec<GpParams> {
        match self {
            Surrogate::Icm(g) => vec![g.params().clone()],
            Surrogate::Independent(v) => v.iter().map(|g| g.params().clone()).collect(),
        }
    }

    pub fn outputs(&self) -> usize {
        match self {
            Surrogate::Icm(g) => g.spec().outputs,
            Surrogate::Independent(v) => v.len(),
        }
    }

    pub fn predict(&self, x: &[f64]) -> Prediction {
        match self {
            Surrogate::Icm(g) => g.predict(x),
            Surrogate::Independent(v) => {
                let m = v.len();
                let mut p = Prediction { mean: vec![0.0; m], cov: vec![0.0; m * m] };
                for (j, g) in v.iter().enumerate() {
                    let q = g.predict(x);
                    p.mean[j] = q.mean[0];
                    p.cov[j * m + j] = q.cov[0];
                }
                p
            }
        }
    }

    pub fn predict_batch(&self, xs: &[Vec<f64>]) -> Vec<Prediction> {
        match self {
            Surrogate::Icm(g) => g.predict_batch(xs),
            Surrogate::Independent(v) => {
                let m = v.len();
                let per: Vec<Vec<Prediction>> = v.iter().map(|g| g.predict_batch(xs)).collect();
                (0..xs.len())
                    .map(|c| {
                        let mut p = Prediction { mean: vec![0.0; m], cov: vec![0.0; m * m] };
                        for j in 0..m {
                            p.mean[j] = per[j][c].mean[0];
                            p.cov[j * m + j] = per[j][c].cov[0];
                        }
                        p
                    })
                    .collect()
            }
        }
    }

    pub fn predict_grad(&self, x: &[f64]) -> PredictionGrad {
        match self {
            Surrogate::Icm(g) => g.predict_grad(x),
            Surrogate::Independent(v) => {
                let m = v.len();
                let d = x.len();
                let mut p =
                    PredictionGrad { mean: vec![0.0; m], cov: vec![0.0; m * m], dmean: vec![0.0; m * d], dcov: vec![0.0; m * m * d] };
                for (j, g) in v.iter().enumerate() {
                    let q = g.predict_grad(x);
                    p.mean[j] = q.mean[0];
                    p.cov[j * m + j] = q.cov[0];
                    for k in 0..d {
                        p.dmean[j * d + k] = q.dmean[k];
                        p.dcov[(j * m + j) * d + k] = q.dcov[k];
                    }
                }
                p
            }
        }
    }
}
