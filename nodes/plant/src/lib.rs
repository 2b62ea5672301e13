//! furuta-plant: the simulated Quanser Qube Servo 2. The core modules are pure (no clock, no
//! transport, no I/O); `node` is the thin node shell around them.
//!
//! - [`QubeModel`] / [`Coefficients`]: the workbook rigid-body model and its hot-path derivative.
//! - [`PlantConfig`]: rates, limits, model, hardware-twin profile and named scenarios
//!   (`config/plant.yaml`).
//! - [`Spread`]: the nominal profile's uncertain parameters, drawn anew for every episode.
//! - [`Plant`]: RK4 with a zero-order hold on the voltage, encoders, noise, latency, divergence faults.
//! - [`robot`]: the URDF of the Qube and the `/tf` of its joints, for viewers (plant and bridge alike).

mod config;
mod error;
mod model;
pub mod node;
mod plant;
pub mod robot;
pub mod sensors;
mod spread;

pub use config::{PlantConfig, Scenario, TwinProfile};
pub use error::{Fault, PlantError};
pub use model::{Coefficients, QubeModel, derivative};
pub use plant::{Measurement, Plant};
pub use spread::{Draw, DrawnPlant, Range, Spread};
