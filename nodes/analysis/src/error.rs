//! Errors of the analysis crate.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum AnalysisError {
    #[error("{what}: matrix dimensions do not fit ({detail})")]
    Dimensions { what: &'static str, detail: String },
    #[error("{what} did not converge in {iterations} iterations")]
    NotConverged { what: &'static str, iterations: usize },
    #[error("{what}: singular matrix")]
    Singular { what: &'static str },
    #[error("{what}: the Hamiltonian/symplectic pencil has eigenvalues on the stability boundary (not stabilisable or not detectable)")]
    NoStabilisingSolution { what: &'static str },
    #[error("{what}: the resulting closed loop is not stable")]
    NotStabilising { what: &'static str },
    #[error("invalid argument {name} = {value}: {reason}")]
    InvalidArgument { name: &'static str, value: String, reason: &'static str },
}
