//! Errors of the plant crate.

use std::fmt::Display;

use thiserror::Error;

/// What made the simulated plant stop: a state that is not finite or beyond a divergence limit.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum Fault {
    /// The integration produced inf or NaN.
    #[error("the state became non-finite")]
    NonFiniteState,
    /// |α| beyond `max_arm_angle`.
    #[error("|alpha| = {value} rad exceeds max_arm_angle = {limit} rad")]
    ArmAngle { value: f64, limit: f64 },
    /// |α̇| beyond `max_arm_speed`.
    #[error("|alpha_dot| = {value} rad/s exceeds max_arm_speed = {limit} rad/s")]
    ArmSpeed { value: f64, limit: f64 },
    /// |β̇| beyond `max_pendulum_speed`.
    #[error("|beta_dot| = {value} rad/s exceeds max_pendulum_speed = {limit} rad/s")]
    PendulumSpeed { value: f64, limit: f64 },
}

/// Errors of building or stepping the plant.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlantError {
    #[error("unknown plant profile `{name}`; known profiles: nominal, twin")]
    UnknownProfile { name: String },
    #[error("unknown scenario `{name}`; known scenarios: {known} (join names with + to combine them)")]
    UnknownScenario { name: String, known: String },
    #[error("invalid plant config: {field} = {value}: {reason}")]
    InvalidConfig { field: &'static str, value: String, reason: &'static str },
    #[error("scenario `{name}`: `{first}` and `{second}` both set the {field}")]
    ConflictingScenarios { name: String, first: String, second: String, field: &'static str },
    #[error("invalid scenario `{name}`: noise std and added mass must be finite and >= 0")]
    InvalidScenario { name: String },
    #[error("initial state {state:?} rejected: {fault}")]
    InvalidInitialState { state: [f64; 4], fault: Fault },
    #[error("plant diverged at step {step}: {fault}")]
    Diverged { step: u64, fault: Fault },
    #[error("plant faulted at step {step} ({fault}) and cannot step any more; build a new one")]
    Faulted { step: u64, fault: Fault },
    #[error("spread `{spread}`: {param} = {range:?} {reason}")]
    InvalidSpread { spread: String, param: &'static str, range: [f64; 2], reason: &'static str },
    #[error("unknown spread `{name}`; known spreads: {known}")]
    UnknownSpread { name: String, known: String },
    #[error("plant config: {0}")]
    Yaml(String),
}

impl PlantError {
    pub(crate) fn invalid(field: &'static str, value: impl Display, reason: &'static str) -> Self {
        PlantError::InvalidConfig { field, value: value.to_string(), reason }
    }
}
