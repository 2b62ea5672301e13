use serde::{Deserialize, Serialize};

use crate::ControllerError;

/// The controller's parameters (`controller.ros__parameters` in `config/controller.yaml`).
/// Missing keys take the defaults below; unknown keys are rejected so a typo cannot pass silently.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Loop rate (Hz); the plant owns the clock, this only sets Ts for the finite differences.
    pub sample_rate_hz: f64,
    /// Cut-off of the first-order velocity filter (rad/s): a = exp(−cutoff · Ts).
    pub velocity_filter_cutoff: f64,
    /// Symmetric voltage saturation (V).
    pub voltage_limit: f64,
    /// Largest injectable measurement delay (samples); bounds the delay line's memory.
    pub max_delay_steps: u32,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self { sample_rate_hz: 500.0, velocity_filter_cutoff: 50.0, voltage_limit: 10.0, max_delay_steps: 200 }
    }
}

impl ControllerConfig {
    /// Sample period Ts (s).
    pub fn sample_period(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }

    /// Pole of the discrete velocity filter, a = exp(−cutoff · Ts).
    pub fn filter_coefficient(&self) -> f64 {
        (-self.velocity_filter_cutoff * self.sample_period()).exp()
    }

    /// Checks every field, naming the first one that is out of range.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let bad = |field, value, reason| Err(ControllerError::InvalidConfig { field, value, reason });
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return bad("sample_rate_hz", self.sample_rate_hz, "must be finite and > 0");
        }
        if !(self.velocity_filter_cutoff.is_finite() && self.velocity_filter_cutoff >= 0.0) {
            return bad("velocity_filter_cutoff", self.velocity_filter_cutoff, "must be finite and ≥ 0");
        }
        if !(self.voltage_limit.is_finite() && self.voltage_limit > 0.0) {
            return bad("voltage_limit", self.voltage_limit, "must be finite and > 0");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// The ROS 2 parameter-file form: `node_name: { ros__parameters: { ... } }`.
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct RosNode<T> {
        #[serde(rename = "ros__parameters")]
        parameters: T,
    }

    fn parse(text: &str) -> Result<ControllerConfig, serde_yaml_ng::Error> {
        let mut nodes: BTreeMap<String, RosNode<ControllerConfig>> = serde_yaml_ng::from_str(text)?;
        Ok(nodes.remove("controller").expect("a `controller` node").parameters)
    }

    const FILE: &str = include_str!("../../../config/controller.yaml");

    #[test]
    fn config_file_parses_to_the_documented_defaults() {
        let cfg = parse(FILE).unwrap();
        // The values DESIGN.md §3 states, written out here rather than taken from Default.
        assert_eq!(cfg.sample_rate_hz, 500.0);
        assert_eq!(cfg.velocity_filter_cutoff, 50.0);
        assert_eq!(cfg.voltage_limit, 10.0);
        assert_eq!(cfg.max_delay_steps, 200);
        assert_eq!(cfg, ControllerConfig::default());
        cfg.validate().unwrap();
        // a = exp(−50 · 0.002) = exp(−0.1)
        assert!((cfg.filter_coefficient() - 0.904_837_418_035_959_6).abs() < 1e-15);
    }

    #[test]
    fn unknown_key_is_rejected() {
        let text = FILE.replace("voltage_limit:", "voltage_limt:");
        let err = parse(&text).unwrap_err().to_string();
        assert!(err.contains("voltage_limt"), "{err}");
    }

    #[test]
    fn missing_keys_take_defaults() {
        let cfg = parse("controller:\n  ros__parameters:\n    voltage_limit: 6.0\n").unwrap();
        assert_eq!(cfg.voltage_limit, 6.0);
        assert_eq!(cfg.sample_rate_hz, 500.0);
    }

    #[test]
    fn validate_names_the_bad_field() {
        let cfg = ControllerConfig { sample_rate_hz: 0.0, ..Default::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("sample_rate_hz"));
        let cfg = ControllerConfig { voltage_limit: f64::NAN, ..Default::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("voltage_limit"));
        let cfg = ControllerConfig { velocity_filter_cutoff: -1.0, ..Default::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("velocity_filter_cutoff"));
    }
}
