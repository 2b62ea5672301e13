//! furuta-optimizer: multi-objective Bayesian optimisation as in Turchetta, Krause and
//! Trimpe (ICRA 2020): an ICM multi-output GP with hyperpriors, MAP-refitted every
//! `fit.refit_every` points (conditioned on each new one), and expected hypervolume improvement; scalar GP + EI as the baseline; Sobol
//! search. The core is ask/tell (`Optimizer::suggest` / `Optimizer::observe`), with
//! problem, model, acquisition and inner optimiser in separate modules.
//!
//! Conventions: objectives are MAXIMISED; inputs live in [0, 1]^d inside the library
//! and are mapped to the configured box at the boundary.

pub mod acquisition;
pub mod bench;
pub mod config;
pub mod error;
pub mod gp;
pub mod lbfgs;
pub mod linalg;
pub mod model;
pub mod node;
pub mod optimizer;
pub mod pareto;
pub mod problems;
pub mod sobol;
pub mod special;

pub use config::{AbandonedConfig, AcquisitionConfig, FitConfig, Method, OptimizerConfig, PendingStrategy, Scalarization};
pub use error::{OptError, Result};
pub use model::ModelKind;
pub use optimizer::{IterTiming, Optimizer, OptimizerState};
pub use pareto::{ParetoFront, hypervolume, knee_index, pareto_indices};
