//! furuta-controller: the 500 Hz state-feedback law of the Furuta pendulum, as a pure core.
//!
//! `u_k = clip(κ · θ · x̂_k, ±limit)` with `x̂_k = [α_{k−d}, β_{k−d}, v_α, v_β]`: the measured angles are
//! delayed by `d` samples first, and the velocities are low-pass-filtered finite differences of the
//! *delayed* angles (so an injected delay delays the whole state estimate, as a slow sensor would).
//! No transport and no I/O here: the node shell feeds measurements in and publishes what comes out.

mod config;
mod delay;
mod feedback;
pub mod node;
mod velocity;

pub use config::ControllerConfig;
pub use delay::DelayLine;
pub use feedback::{Controller, StateFeedback};
pub use velocity::VelocityEstimator;

/// What is wrong with a controller configuration or request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("controller config: {field} = {value} is invalid ({reason})")]
    InvalidConfig { field: &'static str, value: f64, reason: &'static str },
    #[error("controller request: gain θ[{index}] = {value} is not finite")]
    NonFiniteGain { index: usize, value: f64 },
    #[error("controller request: gain factor κ = {0} must be finite and ≥ 0")]
    InvalidKappa(f64),
    #[error("controller request: delay of {requested} samples exceeds max_delay_steps = {max}")]
    DelayTooLong { requested: u32, max: u32 },
}
