//! furuta-qube: the Quanser Qube Servo 2 bridge — the plant node on real hardware through the
//! Quanser HIL SDK, with a safety layer, automatic resets between episodes, and the same reset on
//! the simulated twin.
//!
//! - [`ffi`]: `libhil.so` loaded at run time (the only `unsafe` code of the workspace).
//! - [`rig`]: the card as the bridge drives it (channels, watchdog, timed task), and the simulated
//!   twin in real time.
//! - [`bridge`]: the pure per-sample core: episodes, hold limit, missed samples, safety trips.
//! - [`reset`]: the pure reset: drop, energy swing-up, balance, settle in the box.
//! - [`convert`]: encoder counts ↔ the model's angles (zero and sign conventions).
//! - [`node`]: the plant node shell around an I/O thread paced by the rig's clock.
//! - [`check`]: `furuta qube check`, the lab PC's first test of a Qube.

pub mod bridge;
pub mod check;
pub mod config;
pub mod convert;
pub mod ffi;
pub mod node;
pub mod reset;
pub mod rig;
pub mod unpaced;

use std::path::PathBuf;

pub use bridge::{Bridge, InnerLoop, RigSpec};
pub use config::BridgeConfig;
pub use node::{QubePlantNode, fatal_error};

#[derive(Debug, thiserror::Error)]
pub enum QubeError {
    /// A bad setting (exit 2).
    #[error("{0}")]
    Config(String),
    /// The SDK or one of its symbols is missing (exit 2).
    #[error(transparent)]
    Library(#[from] ffi::HilError),
    /// The card could not be opened or set up (exit 1).
    #[error("{0}")]
    Open(String),
}

impl QubeError {
    /// The user's input or installation is at fault (exit 2), not the run (exit 1).
    pub fn is_input(&self) -> bool {
        !matches!(self, QubeError::Open(_))
    }
}

/// The bridge's node options (`-p card:=… -p card_id:=… -p hil_library:=…`).
#[derive(Debug, Clone, PartialEq)]
pub struct CardOptions {
    pub card: String,
    pub card_id: String,
    pub hil_library: Option<PathBuf>,
}

impl Default for CardOptions {
    fn default() -> Self {
        Self { card: "qube_servo2_usb".into(), card_id: "0".into(), hil_library: None }
    }
}

/// Load the SDK and check every symbol, opening nothing (for launch checks).
pub fn check_library(options: &CardOptions) -> Result<std::sync::Arc<ffi::Hil>, QubeError> {
    Ok(ffi::Hil::load(options.hil_library.as_deref())?)
}

/// The plant node on the Qube: loads the SDK, opens and arms the card (nothing moves yet). It
/// resets the pendulum before every episode.
pub fn qube_node(
    plant: &furuta_plant::PlantConfig,
    cfg: BridgeConfig,
    ready_box_deg: [f64; 4],
    hold_limit: u32,
    options: &CardOptions,
    inner: InnerLoop,
) -> Result<QubePlantNode, QubeError> {
    cfg.validate()?;
    let hil = check_library(options)?;
    let rig = rig::HilRig::open(&hil, &options.card, &options.card_id, &cfg, plant.sample_rate_hz).map_err(QubeError::Open)?;
    let id = rig::Rig::hardware_id(&rig);
    let bridge = Bridge::new("plant", cfg, RigSpec::of(plant), ready_box_deg, hold_limit, true, &id)
        .with_inner_loop(inner)
        .with_scenario_noise(plant);
    Ok(QubePlantNode::new("plant", Box::new(rig), bridge, furuta_plant::robot::RobotModel::of(&plant.model)))
}

/// The plant node on the simulated plant in real time, through the bridge's loop: with `reset`,
/// the twin starts hanging and is swung up before every episode (`-p reset:=swing_up`), as on the
/// Qube; without, each episode starts where its request says, as in the lockstep simulation.
/// `time_scale` S ≥ 1 runs the twin S times faster than real (rig time is counted in its seconds).
#[allow(clippy::too_many_arguments)]
pub fn simulated_node(
    plant: &furuta_plant::PlantConfig,
    profile: &str,
    cfg: BridgeConfig,
    ready_box_deg: [f64; 4],
    hold_limit: u32,
    seed: u64,
    reset: bool,
    inner: InnerLoop,
    time_scale: f64,
) -> Result<QubePlantNode, QubeError> {
    cfg.validate()?;
    if !(time_scale.is_finite() && time_scale >= 1.0) {
        return Err(QubeError::Config(format!("time_scale {time_scale}: must be a finite number ≥ 1 (rig seconds per wall second)")));
    }
    let rig = rig::SimRig::new(plant, profile, &cfg, seed, time_scale).map_err(|e| QubeError::Config(e.to_string()))?;
    let id = format!("simulated {profile} plant");
    let mut bridge = Bridge::new("plant", cfg, RigSpec::of(plant), ready_box_deg, hold_limit, reset, &id).with_inner_loop(inner);
    // With a reset the twin runs one plant across episodes, as hardware does: the rig tapes each
    // scenario's mass on and the bridge injects its noise. Without, each episode's plant is built
    // with its scenario (`Rig::place`).
    if reset {
        bridge = bridge.with_scenario_noise(plant);
    }
    Ok(QubePlantNode::new("plant", Box::new(rig), bridge, furuta_plant::robot::RobotModel::of(&plant.model)))
}
