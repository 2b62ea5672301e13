//! The bridge's settings: the `qube` section of the parameter files (`config/qube.yaml`).

use serde::{Deserialize, Serialize};

use crate::QubeError;

/// The shipped defaults, compiled in.
pub const DEFAULT_YAML: &str = include_str!("../../../config/qube.yaml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// The reader task's buffer (samples); older samples are overwritten and counted as missed.
    pub task_buffer_samples: u32,
    /// Seconds without a watchdog reload before the card sets its expiration states.
    pub watchdog_timeout: f64,
    /// Seconds past its time at which a sample is too late to be data: a loop that stalled this
    /// long aborts the episode as a realtime fault (re-run). The buffer rides through shorter stalls.
    pub late_limit: f64,
    /// ±1: how encoder counts map to α and β.
    pub arm_encoder_sign: i32,
    pub pendulum_encoder_sign: i32,
    /// |α| beyond this (deg) stops the motor and the bridge.
    pub arm_limit_deg: f64,
    pub reset: ResetConfig,
}

/// The automatic reset between episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetConfig {
    pub still_angle_deg: f64,
    pub still_speed_deg_s: f64,
    pub still_time: f64,
    pub still_timeout: f64,
    /// μ_d of the drop's brake on the pendulum's energy (rad/s² per J); 0 with `drop_arm_gains`
    /// 0: motor off in the drop.
    pub drop_damping_gain: f64,
    /// PD of the drop's brake on the arm, toward its nearest whole turn [1/s², 1/s].
    pub drop_arm_gains: [f64; 2],
    /// Cap of the arm acceleration the drop's energy brake asks for (rad/s²): kept at 50 when the
    /// swing-up's cap went to 65, with which the drop wound the arm (README "The automatic reset
    /// with a mass").
    pub drop_acceleration: f64,
    pub swing_up_gain: f64,
    pub swing_up_energy: f64,
    pub swing_up_acceleration: f64,
    pub swing_up_voltage: f64,
    pub swing_up_arm_gains: [f64; 2],
    pub catch_angle_deg: f64,
    /// A pendulum the episode left upright is caught at once only with |α| below this (deg);
    /// further out it is let fall and the arm braked home first.
    pub catch_at_once_arm_deg: f64,
    pub lose_angle_deg: f64,
    /// The catch: LQR weights Q (diagonal) and R of the first balance law after the swing-up, soft
    /// on the arm, so that a pendulum arriving fast is held before the arm is brought back (it
    /// widened the range of swing-up accelerations that work: README "The automatic reset with a
    /// mass"). Computed, as the balance's, from the model with the scenario's mass on.
    pub catch_q: [f64; 4],
    pub catch_r: f64,
    /// The catch hands over to the balance law once |β| and |β̇| are below these (deg, deg/s).
    pub catch_hand_over_deg: f64,
    pub catch_hand_over_speed_deg_s: f64,
    /// The balance law's LQR weights: the law that brings the arm back and holds the state in the
    /// box (stiffer on the arm than the training LQR, which Coulomb friction leaves off centre).
    pub balance_q: [f64; 4],
    pub balance_r: f64,
    pub balance_arm_integral: f64,
    /// The balance law's arm error is capped at this (deg): recentring from far out goes at its pace.
    pub balance_arm_error_limit_deg: f64,
    pub balance_voltage: f64,
    pub settle_time: f64,
    pub velocity_window: u32,
    pub attempt_timeout: f64,
    pub max_failed_attempts: u32,
    /// Seconds the reset may drive the motor with no episode request pending; then 0 V, amplifier
    /// off, and no reset until the next request (bridge.rs's module docs).
    pub idle_timeout: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            task_buffer_samples: 50,
            watchdog_timeout: 0.1,
            late_limit: 0.02,
            arm_encoder_sign: 1,
            pendulum_encoder_sign: 1,
            arm_limit_deg: 120.0,
            reset: ResetConfig {
                still_angle_deg: 3.0,
                still_speed_deg_s: 15.0,
                still_time: 0.5,
                still_timeout: 30.0,
                drop_damping_gain: 3000.0,
                drop_arm_gains: [15.0, 3.0],
                drop_acceleration: 50.0,
                swing_up_gain: 3000.0,
                swing_up_energy: 2.0,
                swing_up_acceleration: 65.0,
                swing_up_voltage: 6.0,
                swing_up_arm_gains: [15.0, 3.0],
                catch_angle_deg: 20.0,
                catch_at_once_arm_deg: 60.0,
                lose_angle_deg: 35.0,
                catch_q: [2.0, 50.0, 0.0, 0.0],
                catch_r: 1.0,
                catch_hand_over_deg: 3.0,
                catch_hand_over_speed_deg_s: 30.0,
                balance_q: [50.0, 50.0, 0.0, 0.0],
                balance_r: 1.0,
                balance_arm_integral: 3.0,
                balance_arm_error_limit_deg: 20.0,
                balance_voltage: 10.0,
                settle_time: 0.25,
                velocity_window: 25,
                attempt_timeout: 40.0,
                max_failed_attempts: 3,
                idle_timeout: 30.0,
            },
        }
    }
}

impl BridgeConfig {
    pub fn validate(&self) -> Result<(), QubeError> {
        let bad = |key: &str, why: &str| Err(QubeError::Config(format!("qube.{key}: {why}")));
        let r = &self.reset;
        if self.task_buffer_samples == 0 {
            return bad("task_buffer_samples", "must be > 0");
        }
        if !(self.late_limit > 0.0 && self.late_limit < self.watchdog_timeout) {
            return bad("late_limit", "must be > 0 s and below watchdog_timeout");
        }
        if !(self.watchdog_timeout > 0.0 && self.watchdog_timeout <= 1.0) {
            return bad("watchdog_timeout", "must be in (0, 1] s");
        }
        if self.arm_encoder_sign.abs() != 1 || self.pendulum_encoder_sign.abs() != 1 {
            return bad("arm_encoder_sign / pendulum_encoder_sign", "must be 1 or -1");
        }
        if self.arm_limit_deg.is_nan() || self.arm_limit_deg <= 0.0 {
            return bad("arm_limit_deg", "must be > 0");
        }
        let positive = [
            ("reset.still_angle_deg", r.still_angle_deg),
            ("reset.still_speed_deg_s", r.still_speed_deg_s),
            ("reset.still_timeout", r.still_timeout),
            ("reset.swing_up_voltage", r.swing_up_voltage),
            ("reset.drop_acceleration", r.drop_acceleration),
            ("reset.catch_angle_deg", r.catch_angle_deg),
            ("reset.catch_at_once_arm_deg", r.catch_at_once_arm_deg),
            ("reset.balance_voltage", r.balance_voltage),
            ("reset.catch_r", r.catch_r),
            ("reset.balance_r", r.balance_r),
            ("reset.catch_hand_over_deg", r.catch_hand_over_deg),
            ("reset.catch_hand_over_speed_deg_s", r.catch_hand_over_speed_deg_s),
            ("reset.attempt_timeout", r.attempt_timeout),
            ("reset.idle_timeout", r.idle_timeout),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, "must be a finite number > 0");
            }
        }
        if r.lose_angle_deg <= r.catch_angle_deg {
            return bad("reset.lose_angle_deg", "must exceed catch_angle_deg");
        }
        if r.swing_up_arm_gains.iter().any(|g| !g.is_finite()) || !r.swing_up_gain.is_finite() {
            return bad("reset gains", "must be finite");
        }
        if r.catch_q.iter().chain(&r.balance_q).any(|q| !(q.is_finite() && *q >= 0.0)) {
            return bad("reset.catch_q / reset.balance_q", "must be finite and >= 0");
        }
        if r.velocity_window == 0 || r.max_failed_attempts == 0 || r.still_time < 0.0 || r.settle_time < 0.0 {
            return bad("reset", "velocity_window and max_failed_attempts must be > 0, times >= 0");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_equals_the_defaults() {
        let v: serde_yaml_ng::Value = serde_yaml_ng::from_str(DEFAULT_YAML).unwrap();
        let cfg: BridgeConfig = serde_yaml_ng::from_value(v["qube"]["ros__parameters"].clone()).unwrap();
        assert_eq!(cfg, BridgeConfig::default());
        cfg.validate().unwrap();
    }

    #[test]
    fn bad_values_are_named() {
        let mut cfg = BridgeConfig::default();
        cfg.reset.lose_angle_deg = 10.0;
        assert!(cfg.validate().unwrap_err().to_string().contains("lose_angle_deg"));
        let mut cfg = BridgeConfig::default();
        cfg.reset.balance_r = 0.0;
        assert!(cfg.validate().unwrap_err().to_string().contains("balance_r"));
        cfg.reset.balance_r = 1.0;
        cfg.reset.balance_q[1] = f64::NAN;
        assert!(cfg.validate().unwrap_err().to_string().contains("balance_q"));
        let cfg = BridgeConfig { pendulum_encoder_sign: 2, ..BridgeConfig::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("pendulum_encoder_sign"));
    }
}
