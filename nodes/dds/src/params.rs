//! The nodes' ROS 2 parameters: every key of a node's config section is a declared parameter
//! (`ros2 param list / get / describe / set / dump`), served by ros2-client's parameter services.
//!
//! - **Declared** from the merged config (defaults, parameter files, `-p`), as dotted names
//!   (`model.rm`), typed by their YAML value; `describe` gives the shipped file's comment for the
//!   key and the `range [lo, hi]` it declares.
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
                additional_constraints: if read_only { read_only_why.to_string() } else { "takes effect at the next episode".to_string() },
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
        assert!(d.read_only && d.additional_constraints == "fixed");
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
        assert!(err.contains("voltage_limit") && err.contains("finite"), "{err}");
        // Cross-node: the controller may not exceed the plant's limit.
        let err = p.try_set("voltage_limit", &ParameterValue::Double(12.0)).unwrap_err();
        assert!(err.contains("exceeds plant.voltage_limit"), "{err}");
        let e = NodeParameters::declare("evaluator", shared(), |_| true, "fixed", check());
        let err = e.try_set("recheck.threshold", &ParameterValue::Double(2.0)).unwrap_err();
        assert!(err.contains("outside its range [0, 1]"), "{err}");
        // Nothing was committed: the old values stand.
        assert_eq!(p.shared.lock().unwrap().node::<furuta_controller::ControllerConfig>("controller").unwrap().voltage_limit, 10.0);
        p.commit(next);
        assert_eq!(p.shared.lock().unwrap().node::<furuta_controller::ControllerConfig>("controller").unwrap().voltage_limit, 5.0);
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
