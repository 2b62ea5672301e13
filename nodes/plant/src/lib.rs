//! furuta-plant: the simulated Quanser Qube Servo 2 as a pure core (no clock, no transport, no I/O).
//!
//! - [`QubeModel`] / [`Coefficients`]: the workbook rigid-body model and its hot-path derivative.
//! - [`PlantConfig`]: rates, limits, model, hardware-twin profile and named scenarios
//!   (`config/plant.yaml`).
//! - [`Plant`]: RK4 with a zero-order hold on the voltage, encoders, noise, latency, divergence faults.

pub mod node;
mod config;
mod error;
mod model;
mod plant;
pub mod sensors;

pub use config::{PlantConfig, Scenario, TwinProfile};
pub use error::{Fault, PlantError};
pub use model::{Coefficients, QubeModel, derivative};
pub use plant::{Measurement, Plant};
