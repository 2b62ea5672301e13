//! Plant configuration: rates, limits, the model, the hardware-twin profile and the named scenarios.
//! Parsed from the ROS 2 parameter file `config/plant.yaml`; `Default` holds the same numbers.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::{PlantError, QubeModel, Spread};

/// Everything the simulated plant is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Control and sensor rate (Hz); Ts = 1 / rate.
    pub sample_rate_hz: f64,
    /// RK4 substeps per sample (≥ 2).
    pub substeps: u32,
    /// The applied voltage is clipped to ±this (V).
    pub voltage_limit: f64,
    /// Encoder resolution of both encoders (counts per revolution).
    pub encoder_counts_per_rev: u32,
    /// Divergence bound on |α| (rad): beyond it the plant faults.
    pub max_arm_angle: f64,
    /// Divergence bound on |α̇| (rad/s).
    pub max_arm_speed: f64,
    /// Divergence bound on |β̇| (rad/s).
    pub max_pendulum_speed: f64,
    /// The nominal model.
    pub model: QubeModel,
    /// The hardware-twin profile (sim-to-real tests, never training).
    pub twin: TwinProfile,
    /// Perturbation scenarios by name.
    pub scenarios: BTreeMap<String, Scenario>,
    /// The spread the nominal profile draws every episode's plant from: a key of `spreads`, or
    /// empty for the nominal model itself. The twin never takes a spread: it is held-out hardware.
    /// (Absent in files written before spreads existed, as in older bags: none.)
    #[serde(default)]
    pub spread: String,
    /// Parameter spreads by name.
    #[serde(default)]
    pub spreads: BTreeMap<String, Spread>,
}

/// Differences of the hardware twin from the nominal model (DESIGN §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwinProfile {
    /// Identified arm damping, replaces model.dr (N·m·s/rad).
    pub dr: f64,
    /// Identified pendulum damping, replaces model.dp (N·m·s/rad).
    pub dp: f64,
    /// Rotor and hub inertia added to J0 (kg·m²).
    pub extra_arm_inertia: f64,
    /// Coulomb friction level F on the arm (N·m); 0.3e-3 … 1e-3 seen on hardware.
    pub coulomb_friction: f64,
    /// Width w of the smooth sign tanh(α̇/w) (rad/s).
    pub coulomb_width: f64,
    /// I/O latency (samples): the voltage applied over step k is the command of step k − latency.
    pub latency_samples: u32,
    /// Encoder zero offsets [arm, pendulum] (counts), added to what the encoders report.
    pub encoder_offset_counts: [i32; 2],
}

impl Default for TwinProfile {
    fn default() -> Self {
        TwinProfile {
            dr: 5e-6,
            dp: 1e-6,
            extra_arm_inertia: 4.6e-6,
            coulomb_friction: 0.5e-3,
            coulomb_width: 0.01,
            latency_samples: 1,
            encoder_offset_counts: [1, 1],
        }
    }
}

/// A perturbation of the plant, applied on top of the profile. Unset fields mean "no perturbation".
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Std of the Gaussian noise added to the applied voltage (V).
    pub motor_noise_std: f64,
    /// Encoder noise: k ∈ {−4 … 4} counts added to each reading, p(0) = 0.6, 0.05 each else.
    pub encoder_noise: bool,
    /// Point mass added on the pendulum (kg); 0 = none.
    pub added_mass: f64,
    /// Where that mass sits, beyond the pendulum tip (m): distance from the pivot L = Lp + this.
    pub added_mass_beyond_tip: f64,
}

impl Scenario {
    fn noise(motor_noise_std: f64, encoder_noise: bool) -> Self {
        Scenario { motor_noise_std, encoder_noise, ..Scenario::default() }
    }

    fn mass(added_mass: f64, added_mass_beyond_tip: f64) -> Self {
        Scenario { added_mass, added_mass_beyond_tip, ..Scenario::default() }
    }
}

impl Default for PlantConfig {
    /// The defaults of DESIGN §3–4; `config/plant.yaml` holds the same values (a test checks).
    fn default() -> Self {
        let scenarios = [
            ("standard", Scenario::default()),
            ("motor_noise", Scenario::noise(0.5, false)),
            ("encoder_noise", Scenario::noise(0.0, true)),
            ("mass_2g", Scenario::mass(0.002, 0.0)),
            ("mass_5g", Scenario::mass(0.005, 0.0)),
            ("mass_9g", Scenario::mass(0.009, 0.0)),
            ("mass_10g_long", Scenario::mass(0.010, 0.08)),
        ];
        PlantConfig {
            sample_rate_hz: 500.0,
            substeps: 2,
            voltage_limit: 10.0,
            encoder_counts_per_rev: 2048,
            max_arm_angle: 60.0,
            max_arm_speed: 200.0,
            max_pendulum_speed: 200.0,
            model: QubeModel::default(),
            twin: TwinProfile::default(),
            scenarios: scenarios.into_iter().map(|(n, s)| (n.to_string(), s)).collect(),
            spread: String::new(),
            spreads: [("public".to_string(), Spread::public())].into(),
        }
    }
}

impl PlantConfig {
    /// Parses a ROS 2 parameter file `node: {ros__parameters: {...}}` and validates it.
    pub fn from_ros_yaml(text: &str, node_name: &str) -> Result<PlantConfig, PlantError> {
        let yaml_err = |e: serde_yaml_ng::Error| PlantError::Yaml(e.to_string());
        let root: serde_yaml_ng::Value = serde_yaml_ng::from_str(text).map_err(yaml_err)?;
        let params = root
            .get(node_name)
            .and_then(|node| node.get("ros__parameters"))
            .ok_or_else(|| PlantError::Yaml(format!("no `{node_name}: ros__parameters:` section")))?;
        let cfg: PlantConfig = serde_yaml_ng::from_value(params.clone()).map_err(yaml_err)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Sample time Ts (s).
    pub fn sample_time(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }

    /// The scenario called `name`: a key of `scenarios`, or several joined by `+`
    /// (`mass_5g+motor_noise+encoder_noise`), which applies all of them at once. Two parts may not
    /// set the same perturbation (two noise levels or two masses have no single meaning).
    pub fn scenario(&self, name: &str) -> Result<Scenario, PlantError> {
        let mut composed = Scenario::default();
        let mut set_by: [Option<&str>; 3] = [None; 3];
        for part in name.split('+') {
            let s = self
                .scenarios
                .get(part)
                .ok_or_else(|| PlantError::UnknownScenario { name: name.to_string(), known: self.scenario_names() })?;
            let fields = [s.motor_noise_std != 0.0, s.encoder_noise, s.added_mass != 0.0 || s.added_mass_beyond_tip != 0.0];
            for (field, (&sets, owner)) in ["motor noise", "encoder noise", "added mass"].iter().zip(fields.iter().zip(set_by.iter_mut())) {
                if sets {
                    if let Some(first) = owner {
                        return Err(PlantError::ConflictingScenarios {
                            name: name.to_string(),
                            first: first.to_string(),
                            second: part.to_string(),
                            field,
                        });
                    }
                    *owner = Some(part);
                }
            }
            composed.motor_noise_std += s.motor_noise_std;
            composed.encoder_noise |= s.encoder_noise;
            composed.added_mass += s.added_mass;
            composed.added_mass_beyond_tip += s.added_mass_beyond_tip;
        }
        Ok(composed)
    }

    /// The spread the nominal profile draws from (`spread`), if one is selected.
    pub fn selected_spread(&self) -> Result<Option<&Spread>, PlantError> {
        if self.spread.is_empty() {
            return Ok(None);
        }
        self.spreads.get(&self.spread).map(Some).ok_or_else(|| PlantError::UnknownSpread {
            name: self.spread.clone(),
            known: self.spreads.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    }

    /// Names of the scenarios, comma separated (for error messages).
    pub fn scenario_names(&self) -> String {
        self.scenarios.keys().cloned().collect::<Vec<_>>().join(", ")
    }

    /// Checks every number the plant relies on.
    pub fn validate(&self) -> Result<(), PlantError> {
        let positive = [
            ("sample_rate_hz", self.sample_rate_hz),
            ("voltage_limit", self.voltage_limit),
            ("max_arm_angle", self.max_arm_angle),
            ("max_arm_speed", self.max_arm_speed),
            ("max_pendulum_speed", self.max_pendulum_speed),
            ("twin.coulomb_width", self.twin.coulomb_width),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlantError::invalid(field, value, "must be finite and > 0"));
            }
        }
        if self.substeps < 2 {
            return Err(PlantError::invalid("substeps", self.substeps, "must be >= 2"));
        }
        if self.encoder_counts_per_rev == 0 {
            return Err(PlantError::invalid("encoder_counts_per_rev", 0, "must be > 0"));
        }
        let non_negative = [
            ("twin.dr", self.twin.dr),
            ("twin.dp", self.twin.dp),
            ("twin.extra_arm_inertia", self.twin.extra_arm_inertia),
            ("twin.coulomb_friction", self.twin.coulomb_friction),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::invalid(field, value, "must be finite and >= 0"));
            }
        }
        self.model.validate()?;
        for (name, spread) in &self.spreads {
            spread.validate(name)?;
        }
        self.selected_spread()?;
        for (name, s) in &self.scenarios {
            let fields = [s.motor_noise_std, s.added_mass, s.added_mass_beyond_tip];
            if fields.iter().any(|v| !v.is_finite()) || s.motor_noise_std < 0.0 || s.added_mass < 0.0 {
                return Err(PlantError::InvalidScenario { name: name.clone() });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = include_str!("../../../config/plant.yaml");

    #[test]
    fn config_file_holds_exactly_the_defaults() {
        let cfg = PlantConfig::from_ros_yaml(YAML, "plant").expect("config/plant.yaml parses");
        assert_eq!(cfg, PlantConfig::default());
    }

    #[test]
    fn unknown_key_is_rejected_by_name() {
        let text = YAML.replace("substeps: 2", "substeps: 2\n    sub_steps: 4");
        let err = PlantConfig::from_ros_yaml(&text, "plant").unwrap_err().to_string();
        assert!(err.contains("sub_steps"), "{err}");
        // Also one level down, inside the model.
        let text = YAML.replace("rm: 8.4", "rm: 8.4\n      rn: 8.4");
        let err = PlantConfig::from_ros_yaml(&text, "plant").unwrap_err().to_string();
        assert!(err.contains("rn"), "{err}");
    }

    #[test]
    fn scenarios_compose_with_plus_and_conflicts_are_named() {
        let cfg = PlantConfig::default();
        let s = cfg.scenario("mass_5g+motor_noise+encoder_noise").unwrap();
        assert_eq!(s, Scenario { motor_noise_std: 0.5, encoder_noise: true, added_mass: 0.005, added_mass_beyond_tip: 0.0 });
        assert_eq!(cfg.scenario("standard+mass_10g_long").unwrap(), cfg.scenarios["mass_10g_long"]);
        let err = cfg.scenario("mass_2g+mass_5g").unwrap_err().to_string();
        assert!(err.contains("mass_2g") && err.contains("mass_5g") && err.contains("added mass"), "{err}");
        let err = cfg.scenario("mass_5g+motor_nois").unwrap_err().to_string();
        assert!(err.contains("mass_5g+motor_nois") && err.contains("motor_noise"), "{err}");
    }

    #[test]
    fn every_spread_range_has_its_source_and_the_docs_give_the_same_range() {
        // docs/experiments.md's spread table names each parameter's range and its public source; the
        // config's ranges must be those, each with a short source of its own.
        let docs = include_str!("../../../docs/experiments.md");
        let cfg = PlantConfig::from_ros_yaml(YAML, "plant").unwrap();
        let public = &cfg.spreads["public"];
        let row_of = |param: &str| match param {
            "dr" => "| dr (",
            "dp" => "| dp (",
            "coulomb_friction" => "| Coulomb friction",
            "rm" | "km" | "mr" | "lr" | "mp" | "lp" => "| rm, km (kt = km), mr, lr, mp, lp |",
            "extra_arm_inertia" => "| extra arm inertia",
            "latency_samples" => "| I/O latency",
            "encoder_offset_counts" => "| encoder zero offsets",
            other => panic!("no docs row for spread parameter {other}"),
        };
        for (param, range, _) in public.ranges() {
            assert!(range.source.len() > 20, "{param}: source {:?}", range.source);
            let row = docs.lines().find(|l| l.starts_with(row_of(param))).unwrap_or_else(|| panic!("{param}: no row in docs"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let numbers: Vec<f64> = cells[2].split([' ', '…', '×']).filter_map(|w| w.replace('−', "-").parse().ok()).collect();
            assert_eq!(numbers, range.range.to_vec(), "{param}: docs say {:?}", cells[2]);
            assert!(cells[4].len() > 40, "{param}: the docs' source is {:?}", cells[4]);
        }
    }

    #[test]
    fn missing_node_section_is_reported() {
        let err = PlantConfig::from_ros_yaml(YAML, "controller").unwrap_err().to_string();
        assert!(err.contains("controller"), "{err}");
    }

    #[test]
    fn too_few_substeps_are_rejected() {
        let cfg = PlantConfig { substeps: 1, ..PlantConfig::default() };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("substeps"), "{err}");
    }

    #[test]
    fn negative_model_parameter_is_rejected_by_name() {
        let mut cfg = PlantConfig::default();
        cfg.model.lp = -0.1;
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("model.lp"), "{err}");
    }
}
