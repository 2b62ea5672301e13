//! Errors of the optimiser, each naming what is wrong.

use thiserror::Error;

/// Everything that can go wrong in the optimiser library.
#[derive(Debug, Error)]
pub enum OptError {
    #[error("Cholesky of the {size}x{size} {what} failed even with jitter {jitter:e} on the diagonal")]
    Cholesky { what: &'static str, size: usize, jitter: f64 },
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    Dimension { what: &'static str, expected: usize, got: usize },
    #[error("Sobol generator supports at most {max} dimensions, asked for {asked}")]
    SobolDimension { max: usize, asked: usize },
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("no data yet: {0}")]
    NoData(&'static str),
    #[error("hyperparameter fit failed from every start: {0}")]
    Fit(String),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
}

pub type Result<T> = std::result::Result<T, OptError>;
