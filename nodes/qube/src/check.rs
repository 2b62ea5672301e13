//! `furuta qube check`: the first test of a Qube on the lab PC. Opens the card, reads both encoders
//! while the operator moves the arm and the pendulum, cycles the LED, writes 0 V, closes; with
//! `motion`, also a gentle motion test (±1 V for 0.2 s each way, amplifier on only then, the watchdog
//! armed). Each step is said in words on `say`. Every way out, an error's included, writes 0 V and
//! the amplifier off before the card is closed ([`CheckedCard`]).

use std::time::{Duration, Instant};

use crate::config::BridgeConfig;
use crate::convert::Conversion;
use crate::ffi::{Card, Channels};
use crate::rig::{ENABLE_LINE, LED_CHANNELS, MOTOR_CHANNEL, close_safely, open_error_line, task_channels};
use crate::{CardOptions, QubeError};

/// The card during the check: dropping it (an error returned through `?`, a panic) writes 0 V and
/// the amplifier off, waits for the watchdog if that write fails, and closes the card.
struct CheckedCard {
    card: Option<Card>,
    /// The armed watchdog's timeout (during the motion test).
    watchdog: Option<f64>,
    id: String,
}

impl CheckedCard {
    fn card(&mut self) -> &mut Card {
        self.card.as_mut().expect("open until closed")
    }
}

impl Drop for CheckedCard {
    fn drop(&mut self) {
        if let Some(card) = self.card.take() {
            close_safely(card, self.watchdog, &self.id);
        }
    }
}

const DEG: f64 = std::f64::consts::PI / 180.0;

/// What the check found, for its caller's exit code and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub arm_range_deg: f64,
    pub pendulum_range_deg: f64,
    /// With the motion test: how far +1 V moved the arm (deg; positive means the sign convention holds).
    pub motion_deg: Option<f64>,
}

pub fn run(
    options: &CardOptions,
    cfg: &BridgeConfig,
    read_seconds: f64,
    motion: bool,
    say: &mut dyn FnMut(&str),
) -> Result<CheckReport, QubeError> {
    let hil = crate::check_library(options)?;
    say(&format!("1. loaded the HIL SDK from {}", hil.path().display()));
    let card =
        hil.open(&options.card, &options.card_id).map_err(|e| QubeError::Open(open_error_line(&options.card, &options.card_id, &e)))?;
    let mut checked = CheckedCard { card: Some(card), watchdog: None, id: format!("{} #{}", options.card, options.card_id) };
    let card = checked.card();
    let open = |e: crate::ffi::HilError| QubeError::Open(e.to_string());
    say(&format!("2. opened {} #{}; motor 0 V, amplifier off", options.card, options.card_id));
    card.write(&[(MOTOR_CHANNEL, 0.0)], &[(ENABLE_LINE, false)], &[]).map_err(open)?;
    card.set_encoder_counts(&[0, 1], &[0, 0]).map_err(open)?;
    let conv = Conversion::new(cfg, 2048);
    let channels: Channels = task_channels();
    say(&format!(
        "3. encoders zeroed; move the arm and the pendulum by hand for {read_seconds:.1} s (angles below: alpha arm, beta pendulum, beta = 180 hanging)"
    ));
    let start = Instant::now();
    let (mut amin, mut amax, mut bmin, mut bmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut last_print = Instant::now() - Duration::from_secs(1);
    while start.elapsed().as_secs_f64() < read_seconds {
        let s = card.read(&channels).map_err(open)?;
        let (a, b) = conv.measured([s.encoders[0], s.encoders[1]]);
        let b = if b < 0.0 { b + 2.0 * std::f64::consts::PI } else { b };
        (amin, amax, bmin, bmax) = (amin.min(a), amax.max(a), bmin.min(b), bmax.max(b));
        if last_print.elapsed() >= Duration::from_millis(500) {
            last_print = Instant::now();
            say(&format!(
                "   alpha {:7.1} deg  beta {:7.1} deg  tachometer {:8.0} counts/s  amplifier fault {}  stall {}/{}",
                a / DEG,
                b / DEG,
                s.other[0],
                s.digital[0],
                s.digital[1],
                s.digital[2]
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let (arm_range, pendulum_range) = ((amax - amin).max(0.0) / DEG, (bmax - bmin).max(0.0) / DEG);
    say(&format!("   seen: arm over {arm_range:.1} deg, pendulum over {pendulum_range:.1} deg (0 means that encoder did not count)"));
    say("4. cycling the LED: red, green, blue");
    for rgb in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
        card.write(&[], &[], &[(LED_CHANNELS[0], rgb[0]), (LED_CHANNELS[1], rgb[1]), (LED_CHANNELS[2], rgb[2])]).map_err(open)?;
        std::thread::sleep(Duration::from_millis(400));
    }
    let mut motion_deg = None;
    if motion {
        say("5. gentle motion test: watchdog armed (0 V, amplifier LOW on expiry), amplifier on, +1 V for 0.2 s, then -1 V for 0.2 s");
        card.watchdog_set_expiration(&[(MOTOR_CHANNEL, 0.0)], &[ENABLE_LINE]).map_err(open)?;
        card.watchdog_start(cfg.watchdog_timeout).map_err(open)?;
        checked.watchdog = Some(cfg.watchdog_timeout);
        let card = checked.card();
        let read_alpha = |card: &mut crate::ffi::Card| -> Result<f64, QubeError> {
            let s = card.read(&channels).map_err(open)?;
            Ok(conv.measured([s.encoders[0], s.encoders[1]]).0)
        };
        let before = read_alpha(card)?;
        card.write(&[(MOTOR_CHANNEL, 0.0)], &[(ENABLE_LINE, true)], &[]).map_err(open)?;
        let mut moved = 0.0;
        for volts in [1.0, -1.0] {
            let t = Instant::now();
            while t.elapsed() < Duration::from_millis(200) {
                if !card.watchdog_reload().map_err(open)? {
                    return Err(QubeError::Open(format!(
                        "motion test at {volts:+.0} V: hil_watchdog_reload says the watchdog had already expired (no reload within {} s): \
                         the card set 0 V and the amplifier LOW; stopped",
                        cfg.watchdog_timeout
                    )));
                }
                card.write(&[(MOTOR_CHANNEL, volts)], &[(ENABLE_LINE, true)], &[]).map_err(open)?;
                std::thread::sleep(Duration::from_millis(2));
            }
            if volts > 0.0 {
                moved = read_alpha(card)? - before;
            }
        }
        card.write(&[(MOTOR_CHANNEL, 0.0)], &[(ENABLE_LINE, false)], &[]).map_err(open)?;
        card.watchdog_stop().map_err(open)?;
        checked.watchdog = None;
        say(&format!(
            "   +1 V moved the arm by {:+.1} deg: {}",
            moved / DEG,
            if moved.abs() < 0.5 * DEG {
                "the arm did not move: is the amplifier powered, the arm free?"
            } else if moved > 0.0 {
                "alpha rises with V, the model's convention"
            } else {
                "alpha FELL with V: set qube.arm_encoder_sign to -1 (or check the wiring)"
            }
        ));
        motion_deg = Some(moved / DEG);
    }
    say("6. motor 0 V, amplifier off, LED red; closing the card");
    checked.card().write(&[(MOTOR_CHANNEL, 0.0)], &[(ENABLE_LINE, false)], &[(11000, 1.0), (11001, 0.0), (11002, 0.0)]).map_err(open)?;
    checked.card.take().expect("open until closed").close().map_err(open)?;
    say("   closed. The Qube is ready for `furuta train --plant qube`.");
    Ok(CheckReport { arm_range_deg: arm_range, pendulum_range_deg: pendulum_range, motion_deg })
}
