//! What the bridge drives: the Qube through the HIL card ([`HilRig`]), or the simulated twin in real
//! time ([`SimRig`], for `-p reset:=swing_up` on the simulation). Both are paced by their clock:
//! `read` blocks until the next sample.

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use furuta_plant::{Plant, PlantConfig};
use tracing::{error, info, warn};

use crate::bridge::{Inputs, Led, Outputs};
use crate::config::BridgeConfig;
use crate::convert::Conversion;
use crate::ffi::{Card, Channels, Hil, HilError, QERR_BOARD_ALREADY_OPEN, TaskSample};

/// Analog output 0: motor voltage. Digital output 0: amplifier enable.
pub const MOTOR_CHANNEL: u32 = 0;
pub const ENABLE_LINE: u32 = 0;
/// Other outputs 11000–11002: the LED's red, green, blue.
pub const LED_CHANNELS: [u32; 3] = [11000, 11001, 11002];
/// Other input 14000: the arm's tachometer (counts/s).
pub const TACHOMETER: u32 = 14000;

/// The task's channels: motor current (analog 0), encoders 0 (arm) and 1 (pendulum), amplifier
/// fault / stall detected / stall error (digital 0–2), tachometer.
pub fn task_channels() -> Channels {
    Channels { analog: vec![0], encoders: vec![0, 1], digital: vec![0, 1, 2], other: vec![TACHOMETER] }
}

#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error(transparent)]
    Hil(#[from] HilError),
    #[error("the card's watchdog expired (no reload within {0} s): the card set 0 V and the amplifier LOW")]
    WatchdogExpired(f64),
    #[error("the simulated twin failed: {0}")]
    Twin(String),
}

/// A rig the bridge can drive.
pub trait Rig: Send {
    /// Block until the next sample of the rig's clock; its inputs.
    fn read(&mut self) -> Result<Inputs, RigError>;
    /// Reload the watchdog (every sample, before writing).
    fn reload(&mut self) -> Result<(), RigError>;
    fn write(&mut self, out: &Outputs) -> Result<(), RigError>;
    /// 0 V, amplifier off, LED red, task stopped and deleted, card closed. Idempotent; also on drop.
    fn shut_down(&mut self);
    /// For /diagnostics.
    fn hardware_id(&self) -> String;
    /// An episode has been asked for: a simulated rig with a reset tapes the request's scenario mass
    /// on, as the operator would have on hardware (the bridge injects the scenario's noise). Hardware
    /// does nothing.
    fn prepare(&mut self, _request: &furuta_msgs::EpisodeRequest) {}
    /// A simulated rig without a reset starts an episode where its request says (state, scenario,
    /// seed) and returns the sample measured there; hardware cannot, and returns None.
    fn place(&mut self, _request: &furuta_msgs::EpisodeRequest) -> Option<Inputs> {
        None
    }
    /// Rig seconds per wall second: 1 on hardware; S ≥ 1 for a simulated rig run faster than real
    /// (`-p time_scale:=S`), whose sample period on the wall clock is then Ts / S.
    fn time_scale(&self) -> f64 {
        1.0
    }
}

/// How to explain a failed open, in one line.
pub fn open_error_line(card: &str, id: &str, e: &HilError) -> String {
    if e.code() == Some(QERR_BOARD_ALREADY_OPEN) {
        format!(
            "cannot open {card} #{id}: {e}. Another process holds the card, or one that was killed left it open: stop the other \
             process (`pgrep -a furuta`); if none runs, the SDK's stale lock remains: unplug and replug the Qube's USB cable (or \
             reboot) and try again"
        )
    } else {
        format!("cannot open {card} #{id}: {e}")
    }
}

/// Times the safe state is written before giving up on writes and waiting for the watchdog.
const SAFE_WRITE_ATTEMPTS: u32 = 3;
/// How much longer than its timeout the watchdog is given to report its expiry.
const WATCHDOG_MARGIN_S: f64 = 1.0;

fn write_safe_state(card: &mut Card) -> Result<(), HilError> {
    let red = Led::Faulted.rgb();
    card.write(
        &[(MOTOR_CHANNEL, 0.0)],
        &[(ENABLE_LINE, false)],
        &[(LED_CHANNELS[0], red[0]), (LED_CHANNELS[1], red[1]), (LED_CHANNELS[2], red[2])],
    )
}

/// Make the card safe and close it: 0 V, amplifier off, LED red (tried up to
/// [`SAFE_WRITE_ATTEMPTS`] times), task stopped and deleted, the watchdog stopped and cleared and the
/// safe state written again (an expired watchdog blocks writes until cleared), card closed.
/// `watchdog`: the armed watchdog's timeout. If no safe write gets through, the card is closed only
/// once the watchdog has taken over (0 V, amplifier LOW): closing at once could leave the motor
/// driven at its last voltage.
pub(crate) fn close_safely(mut card: Card, watchdog: Option<f64>, id: &str) {
    let mut safe = write_safe_state(&mut card);
    for attempt in 2..=SAFE_WRITE_ATTEMPTS {
        let Err(e) = &safe else { break };
        warn!("{id}: writing the safe state (0 V, amplifier off) failed: {e}; attempt {attempt} of {SAFE_WRITE_ATTEMPTS}");
        std::thread::sleep(Duration::from_millis(5));
        safe = write_safe_state(&mut card);
    }
    match (&safe, watchdog) {
        (Ok(()), _) => {}
        (Err(e), Some(timeout)) => {
            error!(
                "{id}: the safe state (0 V, amplifier off) could not be written in {SAFE_WRITE_ATTEMPTS} attempts ({e}): the motor may \
                 still be driven. Not reloading the watchdog and waiting for it ({timeout} s) to set 0 V and the amplifier LOW before \
                 closing the card"
            );
            if wait_for_watchdog(&mut card, timeout) {
                error!("{id}: the watchdog expired: the card set 0 V and the amplifier LOW");
            } else {
                error!("{id}: the watchdog did not report its expiry within {:.1} s; closing the card anyway", timeout + WATCHDOG_MARGIN_S);
            }
        }
        (Err(e), None) => error!("{id}: the safe state (0 V, amplifier off) could not be written ({e}) and no watchdog is armed"),
    }
    if let Err(e) = card.stop_task() {
        warn!("{id}: stopping the task: {e}");
    }
    if watchdog.is_some() {
        // If that fails too, the card keeps the watchdog's 0 V / LOW.
        let expired = card.watchdog_is_expired().unwrap_or(true);
        if safe.is_ok() || expired {
            match card.watchdog_stop() {
                Ok(()) => {
                    if let Err(e) = write_safe_state(&mut card) {
                        warn!("{id}: writing the safe state after the watchdog: {e}");
                    }
                }
                Err(e) => warn!("{id}: stopping the watchdog: {e}"),
            }
        }
    }
    match card.close() {
        Ok(()) => info!(id, "card closed: 0 V, amplifier off, LED red"),
        Err(e) => warn!("{id}: closing the card: {e}"),
    }
}

/// Poll the watchdog's state (nothing reloads it now) until it reports its expiry, for at most its
/// timeout plus a margin; whether it did. A card that cannot say is given the whole time.
fn wait_for_watchdog(card: &mut Card, timeout: f64) -> bool {
    let deadline = Instant::now() + Duration::from_secs_f64(timeout + WATCHDOG_MARGIN_S);
    loop {
        match card.watchdog_is_expired() {
            Ok(true) => return true,
            Ok(false) => {}
            Err(e) => {
                warn!("hil_watchdog_is_expired: {e}; waiting the watchdog's timeout out");
                std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                return false;
            }
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The Qube Servo 2 through the HIL SDK.
pub struct HilRig {
    card: Option<Card>,
    channels: Channels,
    sample: TaskSample,
    watchdog_timeout: f64,
    overflows: u32,
    enabled: bool,
    id: String,
}

impl std::fmt::Debug for HilRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HilRig").field("id", &self.id).finish()
    }
}

impl HilRig {
    /// Open the card and make it safe: 0 V, amplifier LOW, encoders zeroed, the watchdog's expiration
    /// states set (0 V, amplifier LOW) and the watchdog started; then the reader task at `rate_hz` on
    /// HARDWARE_CLOCK_0. The amplifier is enabled only by the first `write` that asks for it, after all
    /// of this.
    pub fn open(hil: &Arc<Hil>, card_type: &str, card_id: &str, cfg: &BridgeConfig, rate_hz: f64) -> Result<Self, String> {
        let mut card = hil.open(card_type, card_id).map_err(|e| open_error_line(card_type, card_id, &e))?;
        let step = |r: Result<(), HilError>| r.map_err(|e| format!("{card_type} #{card_id}: {e}"));
        let yellow = Led::Stopped.rgb();
        step(card.write(&[(MOTOR_CHANNEL, 0.0)], &[(ENABLE_LINE, false)], &[(11000, yellow[0]), (11001, yellow[1]), (11002, yellow[2])]))?;
        step(card.set_encoder_counts(&[0, 1], &[0, 0]))?;
        step(card.watchdog_set_expiration(&[(MOTOR_CHANNEL, 0.0)], &[ENABLE_LINE]))?;
        step(card.watchdog_start(cfg.watchdog_timeout))?;
        let channels = task_channels();
        step(card.start_reader(cfg.task_buffer_samples, &channels, rate_hz))?;
        info!(card = card_type, id = card_id, library = %hil.path().display(), "card open: 0 V, amplifier off, watchdog armed, task started");
        Ok(Self {
            card: Some(card),
            channels,
            sample: TaskSample::default(),
            watchdog_timeout: cfg.watchdog_timeout,
            overflows: 0,
            enabled: false,
            id: format!("{card_type} #{card_id}"),
        })
    }

    fn card(&mut self) -> &mut Card {
        self.card.as_mut().expect("card open until shut_down")
    }
}

impl Rig for HilRig {
    fn read(&mut self) -> Result<Inputs, RigError> {
        // Split borrows: no copy of the channel lists per sample (the loop allocates nothing).
        let Self { card, channels, sample, .. } = self;
        let card = card.as_mut().expect("card open until shut_down");
        let r = card.task_read(channels, sample);
        let overflows = card.task_overflows();
        r?;
        let total = overflows?;
        let missed = total.saturating_sub(self.overflows);
        self.overflows = total;
        let s = &self.sample;
        Ok(Inputs {
            counts: [s.encoders[0], s.encoders[1]],
            amplifier_fault: s.digital[0],
            stall_detected: s.digital[1],
            stall_error: s.digital[2],
            missed,
            late_ns: 0, // the loop measures it
        })
    }

    fn reload(&mut self) -> Result<(), RigError> {
        let timeout = self.watchdog_timeout;
        if !self.card().watchdog_reload()? {
            return Err(RigError::WatchdogExpired(timeout));
        }
        Ok(())
    }

    fn write(&mut self, out: &Outputs) -> Result<(), RigError> {
        let rgb = out.led.rgb();
        let volts = if out.volts.is_finite() { out.volts.clamp(-10.0, 10.0) } else { 0.0 };
        // The amplifier is enabled with 0 V first, then the voltage follows.
        let volts = if out.enable && !self.enabled { 0.0 } else { volts };
        self.enabled = out.enable;
        let led = [(LED_CHANNELS[0], rgb[0]), (LED_CHANNELS[1], rgb[1]), (LED_CHANNELS[2], rgb[2])];
        self.card().write(&[(MOTOR_CHANNEL, volts)], &[(ENABLE_LINE, out.enable)], &led)?;
        Ok(())
    }

    fn shut_down(&mut self) {
        if let Some(card) = self.card.take() {
            close_safely(card, Some(self.watchdog_timeout), &self.id);
        }
    }

    fn hardware_id(&self) -> String {
        self.id.clone()
    }
}

impl Drop for HilRig {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The simulated hardware twin in real time: starts hanging at rest, steps one sample per tick of
/// an absolute-deadline clock, reports counts as a card would.
pub struct SimRig {
    plant: Plant,
    /// To build an episode's plant where its request says (`place`).
    plant_cfg: PlantConfig,
    profile: String,
    conv: Conversion,
    volts: f64,
    start: Instant,
    period: Duration,
    k: u64,
    /// Samples late before a card's buffer would lose them.
    buffer: u32,
    /// The scenario mass on the pendulum (kg, m beyond the tip), with a reset (`prepare`).
    taped: (f64, f64),
    /// Rig seconds per wall second (`Rig::time_scale`).
    time_scale: f64,
    /// Whole turns taken off the twin's arm angle, counted on in the arm's encoder (`read`).
    arm_turns: i64,
}

/// The plant config's name for the mass `SimRig::prepare` tapes on.
const TAPED: &str = "taped mass";

/// Past this |α| (4 turns) the twin's arm angle loses its whole turns, which the encoder counts on:
/// the Qube's arm turns freely, so an arm that winds over many episodes and resets (each reset
/// rests it at its nearest turn) is not a fault. The plant's `max_arm_angle` (60 rad) stays the
/// guard of one runaway excursion. Below it nothing changes, bit for bit.
const ARM_TURNS_KEPT: f64 = 4.0 * std::f64::consts::TAU;

impl std::fmt::Debug for SimRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimRig").field("k", &self.k).finish()
    }
}

impl SimRig {
    /// `time_scale` S ≥ 1 (checked by the caller): one sample every Ts / S of wall time; infinite:
    /// no clock at all, each `read` at once (the unpaced rig, `unpaced.rs`).
    pub fn new(
        plant_cfg: &PlantConfig,
        profile: &str,
        cfg: &BridgeConfig,
        seed: u64,
        time_scale: f64,
    ) -> Result<Self, furuta_plant::PlantError> {
        let plant = Plant::new(plant_cfg, profile, "standard", seed, [0.0, std::f64::consts::PI, 0.0, 0.0])?;
        Ok(Self {
            plant,
            plant_cfg: plant_cfg.clone(),
            profile: profile.to_string(),
            conv: Conversion::new(cfg, plant_cfg.encoder_counts_per_rev),
            volts: 0.0,
            start: Instant::now(),
            period: Duration::from_secs_f64(plant_cfg.sample_time() / time_scale),
            k: 0,
            buffer: cfg.task_buffer_samples,
            taped: (0.0, 0.0),
            time_scale,
            arm_turns: 0,
        })
    }

    /// The encoders' counts of the twin's measured angles, the arm's turns taken off counted on.
    fn counts(&mut self) -> [i32; 2] {
        let m = self.plant.measure();
        let alpha = m.alpha + self.arm_turns as f64 * std::f64::consts::TAU;
        self.conv.counts_of(alpha, m.beta)
    }
}

impl Rig for SimRig {
    fn read(&mut self) -> Result<Inputs, RigError> {
        if self.k == 0 {
            self.start = Instant::now();
            if !self.period.is_zero() {
                furuta_runtime::ticker::raise_priority();
            }
        } else {
            // A twin that diverged cannot step again: the rig has failed, as a card that errs.
            self.plant.step(self.volts).map_err(|e| RigError::Twin(e.to_string()))?;
            if self.plant.state()[0].abs() > ARM_TURNS_KEPT {
                self.arm_turns += self.plant.take_arm_turns();
            }
        }
        self.k += 1;
        if self.period.is_zero() {
            // Unpaced (an infinite time scale: `unpaced.rs`): no clock to wait for, nothing late.
            return Ok(Inputs { counts: self.counts(), ..Inputs::default() });
        }
        let deadline = self.start + self.period * self.k as u32;
        let mut missed = 0;
        let now = Instant::now();
        if now > deadline {
            // Later than the card's buffer holds: a card would have lost the oldest samples.
            let late = ((now - deadline).as_secs_f64() / self.period.as_secs_f64()) as u32;
            missed = late.saturating_sub(self.buffer);
        }
        if deadline > now + Duration::from_micros(50) {
            std::thread::sleep(deadline - now - Duration::from_micros(50));
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
        Ok(Inputs { counts: self.counts(), missed, ..Inputs::default() })
    }

    fn reload(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn write(&mut self, out: &Outputs) -> Result<(), RigError> {
        self.volts = if out.enable { out.volts } else { 0.0 };
        Ok(())
    }

    fn shut_down(&mut self) {
        self.volts = 0.0;
    }

    fn hardware_id(&self) -> String {
        "simulated twin".into()
    }

    fn time_scale(&self) -> f64 {
        self.time_scale
    }

    fn prepare(&mut self, request: &furuta_msgs::EpisodeRequest) {
        let Ok(scenario) = self.plant_cfg.scenario(&request.scenario) else { return };
        let mass = (scenario.added_mass, scenario.added_mass_beyond_tip);
        if mass == self.taped {
            return;
        }
        // The same plant, state and all, with only the scenario's mass: its noise is the bridge's.
        // (This allocates, in the loop thread, only when the mass changes: between episodes.)
        let mut cfg = self.plant_cfg.clone();
        let taped = furuta_plant::Scenario { added_mass: mass.0, added_mass_beyond_tip: mass.1, ..Default::default() };
        cfg.scenarios.insert(TAPED.into(), taped);
        match Plant::new(&cfg, &self.profile, TAPED, 0, self.plant.state()) {
            Ok(plant) => {
                self.plant = plant;
                self.taped = mass;
            }
            Err(e) => warn!("simulated twin: the mass of scenario {} not taped on: {e}", request.scenario),
        }
    }

    fn place(&mut self, request: &furuta_msgs::EpisodeRequest) -> Option<Inputs> {
        // The request was checked by the evaluator; one the model refuses keeps the old state (the
        // episode then runs from there, as on hardware) and says why.
        match Plant::new(&self.plant_cfg, &self.profile, &request.scenario, request.seed, request.initial_state) {
            Ok(plant) => {
                self.plant = plant;
                self.arm_turns = 0;
            }
            Err(e) => warn!("simulated twin: episode {} not placed: {e}", request.episode_id),
        }
        self.volts = 0.0;
        Some(Inputs { counts: self.counts(), ..Inputs::default() })
    }
}

/// Load the SDK as the node options say: `hil_library`, else QUANSER_HIL_LIBRARY, else the SDK's
/// install locations.
pub fn load_hil(explicit: Option<&Path>) -> Result<Arc<Hil>, HilError> {
    Hil::load(explicit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_simulated_rig_with_a_reset_tapes_on_the_requested_mass_and_keeps_its_state() {
        let plant_cfg = PlantConfig::default();
        let mut rig = SimRig::new(&plant_cfg, "twin", &BridgeConfig::default(), 3, 1.0).unwrap();
        let request = |scenario: &str| furuta_msgs::EpisodeRequest { scenario: scenario.into(), ..Default::default() };
        let hanging = rig.plant.state();
        rig.prepare(&request("mass_5g+motor_noise"));
        let expected = Plant::new(&plant_cfg, "twin", "mass_5g", 0, hanging).unwrap();
        assert_eq!(rig.plant.coefficients(), expected.coefficients(), "the 5 g are on");
        assert_eq!(rig.plant.state(), hanging);
        // The noise is not the plant's here (the bridge injects it): 0 V stays 0 V.
        rig.plant.step(0.0).unwrap();
        assert_eq!(rig.plant.applied_voltage(), 0.0);
        rig.prepare(&request("standard"));
        let bare = Plant::new(&plant_cfg, "twin", "standard", 0, hanging).unwrap();
        assert_eq!(rig.plant.coefficients(), bare.coefficients(), "taken off again");
    }

    /// A twin driven until it diverges (here its arm past a `max_arm_speed` of 5 rad/s) fails the
    /// rig with the plant's reason, as a card that errs; it does not go on reading a frozen plant.
    #[test]
    fn a_twin_that_diverges_is_a_rig_error_naming_why() {
        let plant_cfg = PlantConfig { max_arm_speed: 5.0, ..PlantConfig::default() };
        let mut rig = SimRig::new(&plant_cfg, "twin", &BridgeConfig::default(), 3, f64::INFINITY).unwrap();
        let full = Outputs { volts: 10.0, enable: true, led: Led::Running };
        let error = (0..10_000_000).find_map(|_| rig.write(&full).and_then(|()| rig.read()).err());
        let error = error.expect("10 V spins the arm past 5 rad/s").to_string();
        assert!(error.contains("simulated twin failed") && error.contains("max_arm_speed"), "{error}");
        assert!(rig.read().is_err(), "and stays failed");
    }

    /// An arm that winds far past `max_arm_angle` (60 rad) over time is no fault: the Qube's arm
    /// turns freely. The arm's counts are those of a twin without the angle guard, stepped with
    /// the same voltages, sample by sample, and its turns are counted on.
    #[test]
    fn an_arm_that_winds_many_turns_is_counted_on_not_a_fault() {
        let plant_cfg = PlantConfig::default();
        let mut rig = SimRig::new(&plant_cfg, "twin", &BridgeConfig::default(), 3, f64::INFINITY).unwrap();
        let free = PlantConfig { max_arm_angle: 1e9, ..PlantConfig::default() };
        let mut reference = Plant::new(&free, "twin", "standard", 3, [0.0, std::f64::consts::PI, 0.0, 0.0]).unwrap();
        let conv = Conversion::new(&BridgeConfig::default(), plant_cfg.encoder_counts_per_rev);
        // 3 V one way for 40 s, then −3 V: tens of turns each way.
        let mut far = 0.0f64;
        for k in 0..40_000 {
            let volts = if k < 20_000 { 3.0 } else { -3.0 };
            rig.write(&Outputs { volts, enable: true, led: Led::Running }).unwrap();
            let counts = rig.read().unwrap().counts;
            // The rig's first read is the state it starts in; each later one follows a step.
            if k > 0 {
                reference.step(volts).unwrap();
            }
            let m = reference.measure();
            assert_eq!(counts, conv.counts_of(m.alpha, m.beta), "sample {k}");
            far = far.max(reference.state()[0].abs());
        }
        assert!(far > 60.0, "the arm wound {far} rad");
        assert!(rig.plant.state()[0].abs() <= ARM_TURNS_KEPT, "the twin's own angle kept small");
    }
}
