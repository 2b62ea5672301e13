//! The nodes' ROS 2 parameters: every key of a node's config section is a declared parameter
//! (`ros2 param list / get / describe / set / dump`), served by ros2-client's parameter services.
//!
//! - **Declared** from the merged config (defaults, parameter files, `-p`), as dotted names
//!   (`model.rm`), typed by their YAML value; `describe` gives the shipped file's comment for the
//!   key, the `range [lo, hi]` it declares and, as `additional_constraints`, what else the checks
//!   hold it to ([`furuta_graph::configs::CONSTRAINTS`]: `> 0`, `at most plant.voltage_limit`, …).
//! - **Set** is checked exactly as the parameter files are: the new value goes into a copy of the
//!   process's merged parameters, which must pass the same typed parse and validation
//!   ([`furuta_graph::Configs::from_params`]); a refused value keeps the old one and the reply says
//!   why.
//! - **Applied** where that is safe: the simulated plant and the controller take a new config at
//!   their next episode request, never inside an episode (`Node::reconfigure`). Keys of the other
//!   nodes, and the sample rate (one clock drives the loop), are read-only while running: the
//!   descriptor says so and a set is refused with the reason.

use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};

use furuta_graph::Configs;
use furuta_runtime::params::{ParamSet, flatten};
use ros2_client::parameters::{NumericRange, ParameterDescriptor, ParameterType, ParameterValue};
use ros2_client::{NodeOptions, ServiceMapping, Spinner};
use serde_yaml_ng::Value;

use crate::DdsError;

const USE_SIM_TIME: &str = "use_sim_time";

/// Checks a whole parameter set as the parameter files are checked.
pub type Check = Arc<dyn Fn(&ParamSet) -> Result<(), String> + Send + Sync>;

/// One node's declared parameters and how a change is checked.
#[derive(Clone)]
pub struct NodeParameters {
    /// The config section (the node kind) the keys belong to.
    pub section: String,
    /// (descriptor, initial value) per key.
    pub declared: Vec<(ParameterDescriptor, ParameterValue)>,
    /// The process's merged parameters, shared by its nodes (cross-node checks see every change).
    pub shared: Arc<Mutex<ParamSet>>,
    pub check: Check,
}

impl std::fmt::Debug for NodeParameters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NodeParameters").field("section", &self.section).field("declared", &self.declared.len()).finish()
    }
}

impl NodeParameters {
    /// The parameters of a node of `kind`: the keys `live` accepts may change while it runs, the
    /// others are read-only for the reason `read_only_why`.
    pub fn declare(kind: &str, shared: Arc<Mutex<ParamSet>>, live: impl Fn(&str) -> bool, read_only_why: &str, check: Check) -> Self {
        let docs = Configs::key_docs();
        let section = shared.lock().unwrap_or_else(|p| p.into_inner()).section(kind);
        let mut declared = Vec::new();
        for (name, value) in flatten(&section) {
            let doc = docs.iter().find(|d| d.node == kind && d.name == name);
            let (value, representable) = match to_parameter(&value) {
                Some(v) => (v, true),
                // Nested lists (the optimizer's bounds): shown as their YAML text, read-only.
                None => (ParameterValue::String(serde_yaml_ng::to_string(&value).unwrap_or_default().trim().to_string()), false),
            };
            let read_only = !(representable && live(&name));
            let range = match (doc.and_then(|d| d.range), &value) {
                (Some((lo, hi)), ParameterValue::Integer(_)) => {
                    NumericRange::IntegerRange { from_value: lo as i64, to_value: hi as i64, step: 1 }
                }
                (Some((lo, hi)), ParameterValue::Double(_)) => NumericRange::FloatingPointRange { from_value: lo, to_value: hi, step: 0.0 },
                _ => NumericRange::NotSpecified,
            };
            let descriptor = ParameterDescriptor {
                name: name.clone(),
                param_type: value.to_parameter_type(),
                description: doc.map(|d| d.description.clone()).unwrap_or_default(),
                // What the checks enforce beyond the range, then when a change applies.
                additional_constraints: furuta_graph::configs::constraint(kind, &name)
                    .into_iter()
                    .chain([if read_only { read_only_why } else { "takes effect at the next episode" }])
                    .collect::<Vec<_>>()
                    .join("; "),
                read_only,
                dynamic_typing: false,
                range,
            };
            declared.push((descriptor, value));
        }
        Self { section: kind.to_string(), declared, shared, check }
    }

    /// Check `name := value` for this node; `Ok` with the new parameter set if it is accepted.
    pub fn try_set(&self, name: &str, value: &ParameterValue) -> Result<ParamSet, String> {
        let yaml =
            to_yaml(value).ok_or_else(|| format!("{name}: a value of type {:?} is not a config value", value.to_parameter_type()))?;
        let mut params = self.shared.lock().unwrap_or_else(|p| p.into_inner()).clone();
        params.set_value(&self.section, name, yaml, &format!("set_parameters {}.{name}", self.section));
        (self.check)(&params)?;
        Ok(params)
    }

    /// Whether `value` is what `name` holds now (ros2-client runs the checks on the declared values too).
    fn is_current(&self, name: &str, value: &ParameterValue) -> bool {
        let section = self.shared.lock().unwrap_or_else(|p| p.into_inner()).section(&self.section);
        let current = flatten(&section).into_iter().find(|(n, _)| n == name).and_then(|(_, v)| to_parameter(&v));
        current.as_ref() == Some(value) || self.declared.iter().any(|(d, v)| d.name == name && d.read_only && v == value)
    }

    /// Make an accepted change the process's parameters.
    pub fn commit(&self, params: ParamSet) {
        *self.shared.lock().unwrap_or_else(|p| p.into_inner()) = params;
    }
}

/// The ros2-client options of one node: its declared parameters with their descriptors, the
/// check of a set (the validator) and, once a set is accepted, the hand-over of the new parameters
/// to the executor thread (`changes`, then `waker`), which calls the node's `reconfigure`.
pub(crate) fn ros_options(
    parameters: Option<NodeParameters>,
    use_sim_time: bool,
    mapping: ServiceMapping,
    changes: Sender<(usize, ParamSet)>,
    node_index: usize,
    waker: Arc<mio::Waker>,
) -> NodeOptions {
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true)
        .parameter_service_mapping(mapping)
        .declare_parameter(USE_SIM_TIME, ParameterValue::Boolean(use_sim_time))
        .describe_parameter(ParameterDescriptor {
            name: USE_SIM_TIME.into(),
            param_type: ParameterType::Bool,
            description: "now is the newest /clock instead of the system clock".into(),
            additional_constraints: "set at start: -p use_sim_time:=true".into(),
            read_only: true,
            dynamic_typing: false,
            range: NumericRange::NotSpecified,
        });
    let Some(parameters) = parameters else { return options };
    for (descriptor, value) in &parameters.declared {
        options = options.declare_parameter(&descriptor.name, value.clone()).describe_parameter(descriptor.clone());
    }
    let validating = parameters.clone();
    options = options.parameter_validator(Box::new(move |name, value| {
        if validating.is_current(name, value) {
            return Ok(()); // the declared value, checked when the node was built
        }
        validating.try_set(name, value).map(|_| ())
    }));
    let changes = Mutex::new(changes);
    options.parameter_set_action(Box::new(move |name, value| {
        if parameters.is_current(name, value) {
            return Ok(());
        }
        let next = parameters.try_set(name, value)?;
        parameters.commit(next.clone());
        changes.lock().unwrap_or_else(|p| p.into_inner()).send((node_index, next)).map_err(|_| "the node has stopped".to_string())?;
        let _ = waker.wake();
        Ok(())
    }))
}

/// The thread that runs every node's ros2-client Spinner (the parameter services, `/clock` and
/// graph bookkeeping), apart from the executor thread, which never waits on it.
pub(crate) struct Spinning(Option<std::thread::JoinHandle<()>>);

pub(crate) fn spin(spinners: Vec<Spinner>) -> Result<Spinning, DdsError> {
    let runtime = tokio::runtime::Builder::new_current_thread().build().map_err(|e| DdsError::Setup(format!("spinner runtime: {e}")))?;
    let thread = std::thread::Builder::new()
        .name("ros-spinners".into())
        .spawn(move || {
            let local = tokio::task::LocalSet::new();
            local.block_on(&runtime, async {
                let tasks: Vec<_> = spinners.into_iter().map(|s| tokio::task::spawn_local(s.spin())).collect();
                for task in tasks {
                    if let Ok(Err(e)) = task.await {
                        tracing::warn!("a ROS parameter service stopped: {e:?}");
                    }
                }
            });
        })
        .map_err(|e| DdsError::Setup(format!("spinner thread: {e}")))?;
    Ok(Spinning(Some(thread)))
}

impl Spinning {
    /// Stop the spinners of `nodes` and wait for their thread.
    pub(crate) fn stop(mut self, nodes: &[ros2_client::Node]) {
        for node in nodes {
            node.stop_spinner();
        }
        if let Some(thread) = self.0.take() {
            let _ = thread.join();
        }
    }
}

/// A config value as a ROS parameter value; `None` for what ROS parameters cannot hold.
pub fn to_parameter(value: &Value) -> Option<ParameterValue> {
    Some(match value {
        Value::Bool(b) => ParameterValue::Boolean(*b),
        Value::Number(n) if n.is_i64() => ParameterValue::Integer(n.as_i64()?),
        Value::Number(n) => ParameterValue::Double(n.as_f64()?),
        Value::String(s) => ParameterValue::String(s.clone()),
        Value::Sequence(items) if items.iter().all(Value::is_bool) => {
            ParameterValue::BooleanArray(items.iter().filter_map(Value::as_bool).collect())
        }
        Value::Sequence(items) if items.iter().all(Value::is_i64) => {
            ParameterValue::IntegerArray(items.iter().filter_map(Value::as_i64).collect())
        }
        Value::Sequence(items) if items.iter().all(Value::is_number) => {
            ParameterValue::DoubleArray(items.iter().filter_map(Value::as_f64).collect())
        }
        Value::Sequence(items) if items.iter().all(Value::is_string) => {
            ParameterValue::StringArray(items.iter().filter_map(|v| v.as_str().map(str::to_string)).collect())
        }
        _ => return None,
    })
}

/// A ROS parameter value as the YAML a parameter file would hold.
pub fn to_yaml(value: &ParameterValue) -> Option<Value> {
    Some(match value {
        ParameterValue::Boolean(b) => Value::Bool(*b),
        ParameterValue::Integer(i) => Value::from(*i),
        ParameterValue::Double(d) => Value::from(*d),
        ParameterValue::String(s) => Value::String(s.clone()),
        ParameterValue::BooleanArray(v) => Value::Sequence(v.iter().map(|b| Value::Bool(*b)).collect()),
        ParameterValue::IntegerArray(v) => Value::Sequence(v.iter().map(|i| Value::from(*i)).collect()),
        ParameterValue::DoubleArray(v) => Value::Sequence(v.iter().map(|d| Value::from(*d)).collect()),
        ParameterValue::StringArray(v) => Value::Sequence(v.iter().map(|s| Value::String(s.clone())).collect()),
        ParameterValue::NotSet | ParameterValue::ByteArray(_) => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Arc<Mutex<ParamSet>> {
        Arc::new(Mutex::new(Configs::default_params()))
    }

    fn check() -> Check {
        Arc::new(|p: &ParamSet| Configs::from_params(p.clone()).map(|_| ()).map_err(|e| e.to_string()))
    }

    #[test]
    fn every_config_key_is_declared_with_its_type_comment_and_range() {
        let p = NodeParameters::declare("plant", shared(), |n| n != "sample_rate_hz", "fixed", check());
        let get = |name: &str| p.declared.iter().find(|(d, _)| d.name == name).unwrap_or_else(|| panic!("{name}"));
        let (d, v) = get("model.rm");
        assert!(matches!(v, ParameterValue::Double(x) if *x == 8.4));
        assert_eq!(d.description, "armature resistance (ohm)");
        assert!(!d.read_only);
        let (d, v) = get("substeps");
        assert!(matches!(v, ParameterValue::Integer(2)));
        assert!(matches!(d.range, NumericRange::IntegerRange { from_value: 2, to_value: 64, .. }));
        let (d, _) = get("sample_rate_hz");
        assert!(d.read_only && d.additional_constraints.ends_with("; fixed"), "{}", d.additional_constraints);
        let (_, v) = get("twin.encoder_offset_counts");
        assert!(matches!(v, ParameterValue::IntegerArray(c) if c == &[1, 1]));
        assert!(p.declared.len() >= 25, "{}", p.declared.len());
        let optimizer = NodeParameters::declare("optimizer", shared(), |_| true, "fixed", check());
        let (d, v) = optimizer.declared.iter().find(|(d, _)| d.name == "bounds").unwrap();
        assert!(d.read_only && matches!(v, ParameterValue::String(s) if s.contains("-120")), "nested lists are read-only text");
    }

    #[test]
    fn a_set_is_checked_as_the_files_are() {
        let p = NodeParameters::declare("controller", shared(), |_| true, "fixed", check());
        let next = p.try_set("voltage_limit", &ParameterValue::Double(5.0)).unwrap();
        assert_eq!(flatten(&next.section("controller")).into_iter().find(|(n, _)| n == "voltage_limit").unwrap().1, Value::from(5.0));
        let err = p.try_set("voltage_limit", &ParameterValue::Double(f64::NAN)).unwrap_err();
        assert!(err.contains("voltage_limit = NaN is outside its range [0, 10]"), "{err}");
        // Beyond the motor's ±10 V (the cross-node rule: the test below).
        let err = p.try_set("voltage_limit", &ParameterValue::Double(12.0)).unwrap_err();
        assert!(err.contains("outside its range [0, 10]"), "{err}");
        let e = NodeParameters::declare("evaluator", shared(), |_| true, "fixed", check());
        let err = e.try_set("recheck.threshold", &ParameterValue::Double(2.0)).unwrap_err();
        assert!(err.contains("outside its range [0, 1]"), "{err}");
        // Nothing was committed: the old values stand.
        assert_eq!(p.shared.lock().unwrap().node::<furuta_controller::ControllerConfig>("controller").unwrap().voltage_limit, 10.0);
        p.commit(next);
        assert_eq!(p.shared.lock().unwrap().node::<furuta_controller::ControllerConfig>("controller").unwrap().voltage_limit, 5.0);
    }

    /// Every node kind with parameters, and every key it declares.
    fn every_declared() -> Vec<(String, ParameterDescriptor, ParameterValue)> {
        ["plant", "controller", "evaluator", "optimizer", "qube", "viewer"]
            .into_iter()
            .flat_map(|kind| {
                let live = |n: &str| n != "sample_rate_hz";
                NodeParameters::declare(kind, shared(), live, "fixed", check())
                    .declared
                    .into_iter()
                    .map(move |(d, v)| (kind.to_string(), d, v))
            })
            .collect()
    }

    /// `describe` gives each key its own comment: never a commented-out key's line (`# jr: …`
    /// above `model.dr`), a section's header (`# Nominal model …` for `model.g`) or a group's
    /// header, and never a text that names another key. The headers and commented-out lines are
    /// read from the shipped files here, line by line, not through `key_docs`.
    #[test]
    fn every_shipped_description_is_its_own_keys_comment() {
        let is_key = |k: &str| !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        let (mut headers, mut commented_out) = (Vec::<String>::new(), Vec::<String>::new());
        for (_, text) in furuta_graph::configs::DEFAULT_FILES {
            let lines: Vec<&str> = text.lines().map(str::trim).collect();
            for (i, line) in lines.iter().enumerate() {
                if let Some(comment) = line.strip_prefix('#') {
                    if let Some((key, _)) = comment.trim().split_once(':')
                        && is_key(key)
                    {
                        commented_out.push(key.to_string());
                    }
                    continue;
                }
                let (code, trailing) = line.split_once(" #").map_or((*line, None), |(c, t)| (c.trim(), Some(t.trim())));
                let section = code.ends_with(':');
                // A section's own comment is a header; so are the comment lines above a section,
                // or above a key that has a comment of its own (they head a group).
                if section && let Some(t) = trailing {
                    headers.push(t.to_string());
                }
                if section || trailing.is_some() {
                    headers.extend(lines[..i].iter().rev().map_while(|l| l.strip_prefix('#')).map(|c| c.trim().to_string()));
                }
            }
        }
        headers.retain(|h| !h.is_empty());
        assert!(commented_out.contains(&"jr".to_string()) && headers.iter().any(|h| h.starts_with("Nominal model")), "{headers:?}");

        let declared = every_declared();
        let names: Vec<(String, String)> = declared.iter().map(|(k, d, _)| (k.clone(), d.name.clone())).collect();
        for (kind, d, _) in &declared {
            let what = format!("{kind}.{}: `{}`", d.name, d.description);
            assert!(!d.description.is_empty(), "{what}: no comment of its own in config/{kind}.yaml");
            for header in &headers {
                assert!(!d.description.contains(header.as_str()), "{what} is a header: `{header}`");
            }
            let leaf = d.name.rsplit('.').next().unwrap();
            for key in &commented_out {
                assert!(!d.description.contains(&format!("{key}:")), "{what} holds the commented-out key `{key}`");
            }
            for (other_kind, other) in &names {
                if (other_kind, other) == (kind, &d.name) {
                    continue;
                }
                let other_leaf = other.rsplit('.').next().unwrap();
                let named = |n: &str| {
                    d.description.match_indices(n).any(|(i, _)| {
                        let before = d.description[..i].chars().next_back();
                        let after = d.description[i + n.len()..].chars().next();
                        let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '.');
                        !word(before) && !word(after)
                    })
                };
                let same_node = other_kind == kind;
                let dotted = other.contains('.') && same_node;
                assert!(!(dotted && named(other)), "{what} names {other}");
                assert!(!named(&format!("{other_kind}.{other}")), "{what} names {other_kind}.{other}");
                assert!(
                    !same_node || other_leaf == leaf || !d.description.contains(&format!("{other_leaf}: ")),
                    "{what} holds `{other_leaf}:`"
                );
            }
        }
        // The cases, spelled out.
        let description = |kind: &str, name: &str| {
            declared.iter().find(|(k, d, _)| k == kind && d.name == name).map(|(_, d, _)| d.description.clone()).unwrap()
        };
        assert_eq!(description("plant", "model.dr"), "arm damping (N m s / rad)");
        assert_eq!(description("plant", "model.g"), "gravitational acceleration (m / s^2)");
        assert_eq!(description("plant", "scenarios.mass_5g.added_mass"), "kg at the pendulum tip");
    }

    /// Whatever limit a set is refused for is declared: a value refused is outside the declared
    /// range or breaks the declared `additional_constraints`; and each declared constraint is
    /// enforced (a value breaking it is refused).
    #[test]
    fn every_limit_a_set_enforces_is_declared_and_every_declared_one_enforced() {
        for kind in ["plant", "controller"] {
            let p = NodeParameters::declare(kind, shared(), |n| n != "sample_rate_hz", "fixed", check());
            for (d, value) in p.declared.iter().filter(|(d, _)| !d.read_only) {
                let c = d.additional_constraints.as_str();
                let (lo, hi) = match &d.range {
                    NumericRange::IntegerRange { from_value, to_value, .. } => (*from_value as f64, *to_value as f64),
                    NumericRange::FloatingPointRange { from_value, to_value, .. } => (*from_value, *to_value),
                    NumericRange::NotSpecified => (f64::NEG_INFINITY, f64::INFINITY),
                };
                let probe = |x: f64| match value {
                    ParameterValue::Integer(_) => Some(ParameterValue::Integer(x as i64)),
                    ParameterValue::Double(_) => Some(ParameterValue::Double(x)),
                    _ => None,
                };
                let what = format!("{kind}.{} (range [{lo}, {hi}], constraints `{c}`)", d.name);
                for x in [-1.0, 0.0, 1.0e6, f64::NAN] {
                    let Some(v) = probe(x) else { continue };
                    if matches!(v, ParameterValue::Integer(_)) && x.is_nan() {
                        continue;
                    }
                    let refused = p.try_set(&d.name, &v).is_err();
                    let declared = !(lo..=hi).contains(&x)
                        || (x.is_nan() && c.contains("finite"))
                        || (x <= 0.0 && c.contains("> 0"))
                        || (x < 0.0 && c.contains(">= 0"));
                    assert_eq!(refused, declared, "{what}: {x} refused {refused}, declared as refused {declared}");
                }
            }
        }
        // The motor's ±10 V: both voltage limits say so, and the cross-node rule is declared.
        let plant = NodeParameters::declare("plant", shared(), |_| true, "fixed", check());
        let controller = NodeParameters::declare("controller", shared(), |_| true, "fixed", check());
        let get = |p: &NodeParameters, name: &str| p.declared.iter().find(|(d, _)| d.name == name).unwrap().0.clone();
        for p in [&plant, &controller] {
            let d = get(p, "voltage_limit");
            assert!(matches!(d.range, NumericRange::FloatingPointRange { from_value: 0.0, to_value: 10.0, .. }), "{d:?}");
            let err = p.try_set("voltage_limit", &ParameterValue::Double(20.0)).unwrap_err();
            assert!(err.contains("outside its range [0, 10]"), "{err}");
        }
        assert!(get(&plant, "voltage_limit").additional_constraints.contains("at least controller.voltage_limit"));
        assert!(get(&controller, "voltage_limit").additional_constraints.contains("at most plant.voltage_limit"));
        let err = plant.try_set("voltage_limit", &ParameterValue::Double(9.0)).unwrap_err();
        assert!(err.contains("exceeds plant.voltage_limit"), "{err}");
        // On load too: a parameter file beyond the motor's limit is refused.
        let mut params = Configs::default_params();
        params.set("plant", "voltage_limit:=20.0").unwrap();
        let err = Configs::from_params(params).unwrap_err().to_string();
        assert!(err.contains("plant.voltage_limit = 20 is outside its range [0, 10]"), "{err}");
    }

    #[test]
    fn values_round_trip_between_yaml_and_ros() {
        for text in ["true", "3", "-2.5", "deg", "[1, 2]", "[1.0, 10.0, 0.0]", "[true, false]", "[a, b]"] {
            let yaml: Value = serde_yaml_ng::from_str(text).unwrap();
            let ros = to_parameter(&yaml).unwrap_or_else(|| panic!("{text}"));
            assert_eq!(to_yaml(&ros).unwrap(), yaml, "{text}");
        }
        assert!(to_parameter(&serde_yaml_ng::from_str("[[1, 2]]").unwrap()).is_none());
    }
}
