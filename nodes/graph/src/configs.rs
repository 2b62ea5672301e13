//! The typed configs of the nodes: the defaults in `config/*.yaml` (compiled in, so the binary runs
//! from anywhere), then the user's parameter files and `-p` overrides, merged key by key.

use std::path::Path;

use furuta_controller::ControllerConfig;
use furuta_evaluator::EvaluatorConfig;
use furuta_plant::PlantConfig;
use furuta_runtime::params::{KeyDoc, ParamSet, flatten, key_docs};

use crate::GraphError;

/// The default parameter files, as shipped in `config/`.
pub const DEFAULT_FILES: &[(&str, &str)] = &[
    ("config/plant.yaml", include_str!("../../../config/plant.yaml")),
    ("config/controller.yaml", include_str!("../../../config/controller.yaml")),
    ("config/evaluator.yaml", include_str!("../../../config/evaluator.yaml")),
    ("config/optimizer.yaml", include_str!("../../../config/optimizer.yaml")),
    ("config/qube.yaml", include_str!("../../../config/qube.yaml")),
    ("config/viewer.yaml", include_str!("../../../config/viewer.yaml")),
];

/// What the checks hold a key to beyond the `range [lo, hi]` of its comment, in words: `ros2 param
/// describe` shows it as the descriptor's `additional_constraints`. (node, dotted key, `*` for any
/// one level, text.) Each is enforced by the node's own `validate` or by [`Configs::from_params`],
/// on load and on set; the tests set a value that breaks each one.
pub const CONSTRAINTS: &[(&str, &str, &str)] = &[
    ("plant", "sample_rate_hz", "finite, > 0; equal to controller.sample_rate_hz and evaluator.sample_rate_hz (one clock)"),
    ("controller", "sample_rate_hz", "finite, > 0; equal to plant.sample_rate_hz and evaluator.sample_rate_hz (one clock)"),
    ("evaluator", "sample_rate_hz", "equal to plant.sample_rate_hz and controller.sample_rate_hz (one clock)"),
    ("plant", "voltage_limit", "finite, > 0; at least controller.voltage_limit"),
    ("controller", "voltage_limit", "finite, > 0; at most plant.voltage_limit"),
    ("controller", "velocity_filter_cutoff", "finite, >= 0"),
    ("controller", "max_delay_steps", ">= 0 (a count of samples)"),
    ("plant", "twin.latency_samples", ">= 0 (a count of samples)"),
    ("plant", "max_arm_angle", "finite, > 0"),
    ("plant", "max_arm_speed", "finite, > 0"),
    ("plant", "max_pendulum_speed", "finite, > 0"),
    ("plant", "encoder_counts_per_rev", "> 0"),
    ("plant", "model.rm", "finite, > 0"),
    ("plant", "model.kt", "finite, > 0"),
    ("plant", "model.km", "finite, > 0"),
    ("plant", "model.mr", "finite, > 0"),
    ("plant", "model.lr", "finite, > 0"),
    ("plant", "model.mp", "finite, > 0"),
    ("plant", "model.lp", "finite, > 0"),
    ("plant", "model.g", "finite, > 0"),
    ("plant", "model.dr", "finite, >= 0"),
    ("plant", "model.dp", "finite, >= 0"),
    ("plant", "twin.dr", "finite, >= 0"),
    ("plant", "twin.dp", "finite, >= 0"),
    ("plant", "twin.extra_arm_inertia", "finite, >= 0"),
    ("plant", "twin.coulomb_friction", "finite, >= 0"),
    ("plant", "twin.coulomb_width", "finite, > 0"),
    ("plant", "scenarios.*.motor_noise_std", "finite, >= 0"),
    ("plant", "scenarios.*.added_mass", "finite, >= 0"),
    ("plant", "scenarios.*.added_mass_beyond_tip", "finite"),
];

/// The [`CONSTRAINTS`] text of `node`'s key `name`, if any.
pub fn constraint(node: &str, name: &str) -> Option<&'static str> {
    let matches = |pattern: &str| {
        let (p, n): (Vec<&str>, Vec<&str>) = (pattern.split('.').collect(), name.split('.').collect());
        p.len() == n.len() && p.iter().zip(&n).all(|(p, n)| *p == "*" || p == n)
    };
    CONSTRAINTS.iter().find(|(n, pattern, _)| *n == node && matches(pattern)).map(|(_, _, text)| *text)
}

/// The configs of the simulated experiment's nodes.
#[derive(Debug, Clone)]
pub struct Configs {
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub evaluator: EvaluatorConfig,
    /// Everything merged, for nodes configured elsewhere (optimizer, recorder).
    pub params: ParamSet,
}

impl Configs {
    /// The shipped defaults.
    pub fn default_params() -> ParamSet {
        let mut params = ParamSet::new();
        for (name, text) in DEFAULT_FILES {
            params.add_yaml(text, name).expect("shipped default parameter files are valid");
        }
        params
    }

    /// Defaults, then `files` in order.
    pub fn load(files: &[&Path]) -> Result<Self, GraphError> {
        let mut params = Self::default_params();
        for file in files {
            params.add_file(file)?;
        }
        Self::from_params(params)
    }

    /// What the shipped files' comments say about each key (descriptions and `range [lo, hi]`).
    pub fn key_docs() -> Vec<KeyDoc> {
        DEFAULT_FILES.iter().flat_map(|(_, text)| key_docs(text)).collect()
    }

    /// Typed configs from merged parameters, checked for consistency across nodes.
    pub fn from_params(params: ParamSet) -> Result<Self, GraphError> {
        check_ranges(&params)?;
        let plant: PlantConfig = params.node("plant")?;
        let controller: ControllerConfig = params.node("controller")?;
        let evaluator: EvaluatorConfig = params.node("evaluator")?;
        plant.validate()?;
        controller.validate()?;
        evaluator.validate()?;
        let rates = [plant.sample_rate_hz, controller.sample_rate_hz, evaluator.sample_rate_hz];
        if rates.iter().any(|r| *r != rates[0]) {
            return Err(GraphError::Inconsistent(format!(
                "sample_rate_hz differs: plant {}, controller {}, evaluator {} (one clock drives all three)",
                rates[0], rates[1], rates[2]
            )));
        }
        if controller.voltage_limit > plant.voltage_limit {
            return Err(GraphError::Inconsistent(format!(
                "controller.voltage_limit {} exceeds plant.voltage_limit {}",
                controller.voltage_limit, plant.voltage_limit
            )));
        }
        Ok(Self { plant, controller, evaluator, params })
    }
}

/// Every value within the range its key's comment declares (`range [lo, hi]`): the same limits
/// `ros2 param set` is held to.
fn check_ranges(params: &ParamSet) -> Result<(), GraphError> {
    for doc in Configs::key_docs() {
        let Some((lo, hi)) = doc.range else { continue };
        let value = flatten(&params.section(&doc.node)).into_iter().find(|(name, _)| *name == doc.name).and_then(|(_, v)| v.as_f64());
        if let Some(v) = value
            && !(lo..=hi).contains(&v)
        {
            return Err(GraphError::Inconsistent(format!("{}.{} = {v} is outside its range [{lo}, {hi}]", doc.node, doc.name)));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_parse_and_equal_the_documented_defaults() {
        let cfg = Configs::load(&[]).unwrap();
        assert_eq!(cfg.controller, ControllerConfig::default());
        assert_eq!(cfg.plant.sample_rate_hz, 500.0);
        assert_eq!(cfg.evaluator.performance_episodes, 10);
    }

    #[test]
    fn every_shipped_ablation_file_loads_over_the_defaults_and_changes_them() {
        // docs/experiments.md runs each of these with `--config`: a typo'd key would be refused only
        // then, after minutes of training; here it is refused at once.
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/ablations");
        let defaults = Configs::load(&[]).unwrap();
        let typed = |c: &Configs| {
            let optimizer = crate::train::optimizer_config(c).unwrap();
            // The bridge's section as merged (its typed config is furuta-qube's, which checks its keys).
            (c.plant.clone(), c.controller.clone(), c.evaluator.clone(), optimizer, c.params.section("qube"))
        };
        let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        assert!(files.len() >= 10, "{files:?}");
        for file in files {
            let cfg = Configs::load(&[&file]).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert!(typed(&cfg) != typed(&defaults), "{} changes nothing", file.display());
        }
    }

    #[test]
    fn every_shipped_key_is_documented_and_ranges_are_enforced() {
        let docs = Configs::key_docs();
        let params = Configs::default_params();
        for node in ["plant", "controller", "evaluator", "optimizer", "qube", "viewer"] {
            for (name, _) in flatten(&params.section(node)) {
                let doc = docs.iter().find(|d| d.node == node && d.name == name);
                assert!(doc.is_some_and(|d| !d.description.is_empty()), "{node}.{name} has no comment in config/{node}.yaml");
            }
        }
        let ranged: Vec<_> = docs.iter().filter(|d| d.range.is_some()).collect();
        assert!(ranged.len() >= 5, "{ranged:?}");
        let mut params = Configs::default_params();
        params.set("evaluator", "recheck.threshold:=1.5").unwrap();
        let err = Configs::from_params(params).unwrap_err().to_string();
        assert!(err.contains("evaluator.recheck.threshold = 1.5 is outside its range [0, 1]"), "{err}");
    }

    #[test]
    fn a_user_file_overrides_and_inconsistency_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("fast.yaml");
        std::fs::write(&file, "controller:\n  ros__parameters:\n    sample_rate_hz: 1000.0\n").unwrap();
        let err = Configs::load(&[&file]).unwrap_err().to_string();
        assert!(err.contains("sample_rate_hz differs"), "{err}");
        std::fs::write(&file, "evaluator:\n  ros__parameters:\n    performance_episodez: 3\n").unwrap();
        let err = Configs::load(&[&file]).unwrap_err().to_string();
        assert!(err.contains("performance_episodez") && err.contains("fast.yaml"), "{err}");
    }
}
