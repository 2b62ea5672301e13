//! Typed optimiser configuration, read from a ROS 2 parameter file
//! (`optimizer: {ros__parameters: {...}}`, or `/**`).

use crate::acquisition::AcqOptOptions;
use crate::error::{OptError, Result};
use crate::gp::FitOptions;
use crate::model::ModelKind;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// ICM (or independent) GP + EHVI over all objectives.
    Mobo,
    /// GP + EI on one scalarised objective (the paper's baseline).
    ScalarBo,
    /// Scrambled Sobol search (no model).
    Sobol,
}

/// What scalar BO optimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scalarization {
    /// Objective `scalar_objective` (the paper's scalar baseline: performance, index 0).
    Objective,
    /// ParEGO: augmented Chebyshev of the objectives scaled to their observed range, with
    /// new random weights each iteration (a multi-objective use of EI).
    Chebyshev,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// Prior draws screened by log posterior at each fit.
    pub restarts: usize,
    /// L-BFGS runs per fit (the previous optimum + best draws).
    pub refine: usize,
    pub max_iters: usize,
    /// Floor of the noise variance (standardised units).
    pub min_noise_var: f64,
    /// Refit the hyperparameters every this many model-based iterations; in between the GP is
    /// conditioned on the new data with the last fit's hyperparameters (one new point moves the
    /// MAP little, and the fit is most of a training's time).
    pub refit_every: usize,
    /// Below this many observations every suggestion refits (the fit is cheap while n is small;
    /// 0: `refit_every` from the first model-based iteration). 50 is the shipped default: on
    /// 10 seeds of DTLZ2 refitting only every 5th point left 2 runs stuck (README "The optimiser
    /// against BoTorch").
    pub refit_every_point_below: usize,
}

impl Default for FitConfig {
    fn default() -> Self {
        let f = FitOptions::default();
        Self {
            restarts: f.restarts,
            refine: f.refine,
            max_iters: f.max_iters,
            min_noise_var: 1e-6,
            refit_every: 5,
            refit_every_point_below: 50,
        }
    }
}

/// How a suggestion takes the candidates still out on other rigs into account.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PendingStrategy {
    /// The Kriging believer (Ginsbourger et al. 2010): each pending point scores the posterior
    /// mean; one conditioned model.
    Believer,
    /// Fantasised outcomes (the X_pending of BoTorch's qEHVI): the acquisition is averaged over
    /// `fantasies` joint posterior draws at the pending points, each conditioned on.
    Fantasies,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcquisitionConfig {
    /// Use the joint (correlated) posterior via QMC instead of the marginal closed form.
    pub correlated: bool,
    /// QMC normal draws for the correlated EHVI.
    pub qmc_samples: usize,
    pub raw_samples: usize,
    pub num_restarts: usize,
    pub max_iters: usize,
    /// Candidates pending on other rigs (several rigs at once).
    pub pending: PendingStrategy,
    /// Posterior draws at the pending points, for `pending: fantasies`.
    pub fantasies: usize,
}

impl Default for AcquisitionConfig {
    fn default() -> Self {
        let a = AcqOptOptions::default();
        Self {
            correlated: false,
            qmc_samples: 128,
            raw_samples: a.raw_samples,
            num_restarts: a.num_restarts,
            max_iters: a.max_iters,
            pending: PendingStrategy::Believer,
            fantasies: 16,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerConfig {
    pub method: Method,
    /// Sobol points before the first model-based suggestion.
    pub n_init: usize,
    /// Model-based iterations after the initial design (the node stops after these).
    pub iterations: usize,
    pub seed: u64,
    /// Box of the inputs (controller gains), one [lo, hi] per input.
    pub bounds: Vec<[f64; 2]>,
    pub objectives: usize,
    /// Reference point for the hypervolume, in objective units (maximisation).
    pub reference_point: Vec<f64>,
    pub model: ModelKind,
    pub icm_rank: usize,
    pub fit: FitConfig,
    pub acquisition: AcquisitionConfig,
    pub scalarization: Scalarization,
    pub scalar_objective: usize,
    /// When evaluations that could not be completed stop the run (they are never data).
    pub abandoned: AbandonedConfig,
}

/// An evaluation the evaluator abandoned (its episodes kept faulting) is not an observation: its
/// candidate is tried again. These bound how often that may happen before the training stops with
/// the cause (on hardware, a broken rig must stop the run, not fill it with retries).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AbandonedConfig {
    /// Abandoned evaluations in a row that stop the run.
    pub max_in_a_row: usize,
    /// Share of abandoned evaluation attempts that stops the run, once `min_attempts` were made.
    pub max_fraction: f64,
    pub min_attempts: usize,
}

impl Default for AbandonedConfig {
    fn default() -> Self {
        Self { max_in_a_row: 3, max_fraction: 0.1, min_attempts: 20 }
    }
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            method: Method::Mobo,
            n_init: 10,
            iterations: 200,
            seed: 0,
            // The gain box of config/optimizer.yaml (why it is this box is said there).
            bounds: vec![[-2.0, 6.0], [-120.0, 0.0], [-2.0, 6.0], [-12.0, 0.0]],
            objectives: 2,
            reference_point: vec![0.0, 0.0],
            model: ModelKind::Icm,
            icm_rank: 1,
            fit: FitConfig::default(),
            acquisition: AcquisitionConfig::default(),
            scalarization: Scalarization::Objective,
            scalar_objective: 0,
            abandoned: AbandonedConfig::default(),
        }
    }
}

impl OptimizerConfig {
    /// Parse a ROS 2 parameter file; takes the `optimizer` node's entry, else `/**`.
    pub fn from_ros_params_yaml(text: &str) -> Result<Self> {
        let doc: serde_yaml_ng::Value = serde_yaml_ng::from_str(text).map_err(|e| OptError::Config(format!("YAML: {e}")))?;
        let node = doc
            .get("optimizer")
            .or_else(|| doc.get("/optimizer"))
            .or_else(|| doc.get("/**"))
            .ok_or_else(|| OptError::Config("no `optimizer:` (or `/**`) entry in the parameter file".into()))?;
        let params = node.get("ros__parameters").ok_or_else(|| OptError::Config("the optimizer entry has no `ros__parameters`".into()))?;
        let cfg: Self = serde_yaml_ng::from_value(params.clone()).map_err(|e| OptError::Config(format!("optimizer parameters: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |s: String| Err(OptError::Config(s));
        if self.bounds.is_empty() {
            return bad("bounds must list at least one [lo, hi]".into());
        }
        if self.abandoned.max_in_a_row == 0 {
            return bad("abandoned.max_in_a_row must be ≥ 1".into());
        }
        if !(self.abandoned.max_fraction.is_finite() && (0.0..=1.0).contains(&self.abandoned.max_fraction)) {
            return bad(format!("abandoned.max_fraction = {} must be in [0, 1]", self.abandoned.max_fraction));
        }
        for (i, b) in self.bounds.iter().enumerate() {
            if !b[0].is_finite() || !b[1].is_finite() || b[0] >= b[1] {
                return bad(format!("bounds[{i}] = {b:?} is not a finite interval with lo < hi"));
            }
        }
        if self.objectives == 0 {
            return bad("objectives must be at least 1".into());
        }
        if self.reference_point.len() != self.objectives {
            return bad(format!("reference_point has {} entries for {} objectives", self.reference_point.len(), self.objectives));
        }
        if self.icm_rank == 0 {
            return bad("icm_rank must be at least 1".into());
        }
        if self.method != Method::Sobol && self.n_init == 0 {
            return bad("n_init must be at least 1 for a model-based method".into());
        }
        if self.scalar_objective >= self.objectives {
            return bad(format!("scalar_objective {} out of range for {} objectives", self.scalar_objective, self.objectives));
        }
        if self.method == Method::Mobo && self.objectives < 2 {
            return bad("method mobo needs at least two objectives".into());
        }
        if self.fit.refine == 0 || self.fit.refit_every == 0 || self.acquisition.raw_samples == 0 || self.acquisition.fantasies == 0 {
            return bad("fit.refine, fit.refit_every, acquisition.raw_samples and acquisition.fantasies must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = include_str!("../../../config/optimizer.yaml");

    #[test]
    fn parses_the_shipped_parameter_file() {
        let c = OptimizerConfig::from_ros_params_yaml(FILE).unwrap();
        assert_eq!(c.method, Method::Mobo);
        assert_eq!(c.bounds.len(), 4);
        assert_eq!(c.objectives, 2);
        assert_eq!(c.reference_point, vec![0.0, 0.0]);
        assert_eq!(c.n_init, 10);
        assert_eq!(c.model, ModelKind::Icm);
        // The file is the source of the defaults; `Default` (used for keys a file leaves out) agrees.
        assert_eq!(c, OptimizerConfig::default());
    }

    #[test]
    fn rejects_an_unknown_key() {
        let bad = FILE.replace("icm_rank:", "icm_rnak:");
        let e = OptimizerConfig::from_ros_params_yaml(&bad).unwrap_err().to_string();
        assert!(e.contains("icm_rnak"), "{e}");
        let nested = FILE.replace("correlated:", "corelated:");
        assert!(OptimizerConfig::from_ros_params_yaml(&nested).is_err());
    }

    #[test]
    fn rejects_inconsistent_values() {
        let e = OptimizerConfig::from_ros_params_yaml(&FILE.replace("reference_point: [0.0, 0.0]", "reference_point: [0.0]"));
        assert!(e.unwrap_err().to_string().contains("reference_point"));
        let wild = "/**:\n  ros__parameters:\n    method: scalar-bo\n    scalarization: objective\n    scalar_objective: 0\n    objectives: 1\n    reference_point: [0.0]\n";
        let c = OptimizerConfig::from_ros_params_yaml(wild).unwrap();
        assert_eq!(c.method, Method::ScalarBo);
        let none = OptimizerConfig::from_ros_params_yaml(&FILE.replace("fantasies: 16", "fantasies: 0"));
        assert!(none.unwrap_err().to_string().contains("acquisition.fantasies"));
        let unknown = OptimizerConfig::from_ros_params_yaml(&FILE.replace("pending: believer", "pending: liar"));
        assert!(unknown.unwrap_err().to_string().contains("liar"));
        let fantasies = OptimizerConfig::from_ros_params_yaml(&FILE.replace("pending: believer", "pending: fantasies")).unwrap();
        assert_eq!(fantasies.acquisition.pending, PendingStrategy::Fantasies);
    }
}
