//! `furuta node <name>[+<name>…] [--ros-args …]`: one or more nodes of the graph in this process
//! over DDS. Everything is checked before any DDS entity exists, so a bad argument or config exits
//! with code 2 and one line, having started nothing.
//!
//! # Configuration
//! The typed configs are the shipped defaults (`config/*.yaml`), then each `--params-file` in order,
//! then the `-p` overrides, merged by [`furuta_graph::Configs::from_params`]. Sections are named by
//! the node kind (`plant`, `controller`, `evaluator`, …) or `/**`, and for a renamed node (`-r __node:=NAME`) also `NAME`, which wins.
//! `-p name:=value` applies to every node of the process; `-p plant:name:=value` to one.
//!
//! # Node options
//! The typed configs reject unknown keys, so options of a node *process* that are not part of a
//! config are separate `-p` parameters, taken from the command line only (never from files):
//! - `profile:=nominal|twin|qube` — the plant's model (default nominal), or `qube`: the Qube Servo 2
//!   through the Quanser HIL SDK (realtime, paced by the card's clock, reset before every episode;
//!   settings in the `qube` section of the parameter files), with `card:=qube_servo2_usb`,
//!   `card_id:=0` and `hil_library:=PATH` (else QUANSER_HIL_LIBRARY, else the SDK's locations);
//! - `reset:=none|swing_up` — with `timing:=realtime` on the simulation: the simulated twin starts
//!   hanging and the bridge's reset brings it upright before every episode, as on the Qube;
//! - `time_scale:=S` — with `timing:=realtime` on the simulation (local loop): the twin runs S ≥ 1
//!   times faster than real, its loop at S × 500 Hz of wall time; rig time, lateness and the
//!   limits in seconds are the twin's. Refused for a Qube;
//! - `joint_state_every:=N` — the plant publishes `/qube/joint_states` and `/tf` every N samples
//!   (default 0, off); `/robot_description` is published once at start either way;
//! - `scenario:=NAME` — the perturbation scenario of the evaluator's episodes (default standard);
//! - `use_sim_time:=true|false` — `now_ns` from `/clock` (default false);
//! - `timing:=lockstep|realtime` — the plant's clock (default lockstep). Realtime: the plant's own
//!   loop thread at 500 Hz (absolute deadlines; on the Qube, the card's clock);
//! - `loop:=local|dds` — where time is real, the controller's law runs in the plant's loop thread
//!   and the plant publishes `/qube/command` as telemetry (local, the default: no controller node);
//!   or a controller node answers over DDS (dds, for middleware experiments), and `hold_limit:=N`
//!   samples without a fresh command are a comm fault (0 V, episode re-run; default 5). The
//!   evaluator belongs in the plant's process (`furuta node plant+evaluator`, the rig); one run
//!   elsewhere takes `-p timing:=realtime` too, so that it waits for the plant alone to hear its
//!   requests (no controller node);
//! - `out:=DIR`, `method:=mobo-gm|mobo-dm|mobo-ugm|scalar-bo`, `resume:=true`, `iterations:=N` —
//!   the optimizer's run directory (checkpoint after every evaluation) and budget;
//! - `listeners:=N` — the optimizer waits for N subscribers of `/optimizer/candidate` before its first
//!   suggestion (default 1, the evaluator; 2 with a recorder that must not miss it);
//! - `bag:=DIR` — the recorder's bag directory (must not exist);
//! - `telemetry_listeners:=N` — with a local loop, the evaluator starts no episode before N
//!   subscribers in other processes (a recorder) hear the loop's streams, so a bag misses none of
//!   an episode's samples (default 0).
//!
//! The viewer (a live view for Foxglove over its WebSocket protocol, crate furuta-viewer) is
//! configured by its `viewer` section: `-p port:=8765` (`-p viewer:port:=8765` in a process of
//! several nodes), `-p address:=0.0.0.0` to serve beyond this machine (default 127.0.0.1); a port in
//! use is a usage error (exit 2) naming the port.
//!
//! The evaluator's robustness kind is its config's `robustness_kind` (`-p robustness_kind:=delay`).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use furuta_controller::node::ControllerNode;
use furuta_evaluator::node::EvaluatorNode;
use std::path::PathBuf;

use furuta_graph::train::Training;
use furuta_graph::{Configs, GraphError, TrainMethod, TrainOptions};
use furuta_plant::node::PlantNode;
use furuta_recorder::WriterOptions;
use furuta_recorder::node::RecorderNode;
use furuta_runtime::Node;
use furuta_runtime::params::ParamSet;
use furuta_runtime::topics;
use furuta_viewer::{ViewerConfig, ViewerNode};

use crate::keystore::{Access, Grant};
use crate::params::{Check, NodeParameters};
use crate::rosargs::RosArgs;
use crate::{DdsError, DdsExecutor, DdsOptions, DdsStats, Ready};

/// What went wrong, and the exit code it means.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// Bad arguments or environment (exit 2).
    #[error("{0}")]
    Usage(String),
    /// Bad parameters (exit 2).
    #[error(transparent)]
    Config(#[from] GraphError),
    /// A failure while running (exit 1).
    #[error(transparent)]
    Run(DdsError),
    /// The Qube bridge could not start or stopped the run (exit 1).
    #[error("{0}")]
    Hardware(String),
}

fn qube_error(e: furuta_qube::QubeError) -> LaunchError {
    if e.is_input() { LaunchError::Usage(e.to_string()) } else { LaunchError::Hardware(e.to_string()) }
}

impl From<DdsError> for LaunchError {
    fn from(e: DdsError) -> Self {
        match e {
            DdsError::Usage(m) => LaunchError::Usage(m),
            other => LaunchError::Run(other),
        }
    }
}

impl LaunchError {
    /// The user's input is at fault (exit 2), not the run (exit 1).
    pub fn is_input(&self) -> bool {
        match self {
            LaunchError::Usage(_) => true,
            LaunchError::Config(e) => !matches!(e, GraphError::Run(_)),
            LaunchError::Run(_) | LaunchError::Hardware(_) => false,
        }
    }

    pub fn exit_code(&self) -> u8 {
        if self.is_input() { 2 } else { 1 }
    }

    /// The error as one line.
    pub fn one_line(&self) -> String {
        self.to_string().split_whitespace().collect::<Vec<_>>().join(" ")
    }
}

/// Options of a node process that are not part of a typed config (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeOptions {
    pub profile: String,
    pub joint_state_every: u32,
    pub scenario: String,
    pub use_sim_time: bool,
    pub realtime: bool,
    pub hold_limit: u32,
    pub out: Option<PathBuf>,
    pub method: String,
    pub resume: bool,
    pub iterations: Option<usize>,
    pub bag: Option<PathBuf>,
    pub listeners: usize,
    /// Remote subscribers of the loop's streams the rig waits for (`telemetry_listeners:=N`).
    pub telemetry_listeners: usize,
    pub card: furuta_qube::CardOptions,
    pub reset_swing_up: bool,
    /// Where the realtime plant's commands come from (`loop:=local|dds`).
    pub inner_loop: InnerLoopOption,
    /// Rig seconds per wall second of a simulated realtime plant (`time_scale:=S`, S ≥ 1).
    pub time_scale: f64,
    /// The process's namespace (`-r __ns:=/rig2`), "" for the root: a rig's evaluations carry it.
    pub namespace: String,
    /// The optimizer's rigs (`rigs:=[/rig1, /rig2]`); empty: one rig at the root.
    pub rigs: Vec<String>,
    /// With several rigs: a rig with a candidate that is silent this long is taken for lost, and
    /// its candidate goes to another rig (`rig_stall_timeout:=SECONDS`).
    pub rig_stall_timeout: std::time::Duration,
}

/// `-p loop:=local|dds`: where time is real, the controller's law runs in the plant's own loop
/// thread (local, the default), or in a controller node over DDS (dds: for middleware experiments;
/// a stalled peer then aborts episodes, README "Faults").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InnerLoopOption {
    #[default]
    Local,
    Dds,
}

impl Default for NodeOptions {
    fn default() -> Self {
        Self {
            profile: "nominal".into(),
            joint_state_every: 0,
            scenario: "standard".into(),
            use_sim_time: false,
            realtime: false,
            hold_limit: 5,
            out: None,
            method: "mobo-gm".into(),
            resume: false,
            iterations: None,
            bag: None,
            listeners: 1,
            telemetry_listeners: 0,
            card: furuta_qube::CardOptions::default(),
            reset_swing_up: false,
            inner_loop: InnerLoopOption::Local,
            time_scale: 1.0,
            namespace: String::new(),
            rigs: Vec::new(),
            // As `furuta train --rig-stall-timeout`: past a reset's worst case plus an episode.
            rig_stall_timeout: std::time::Duration::from_secs(300),
        }
    }
}

impl NodeOptions {
    /// Time is real and the law runs in the plant's loop (no controller node).
    pub fn local_loop(&self) -> bool {
        (self.realtime || self.profile == "qube") && self.inner_loop == InnerLoopOption::Local
    }

    /// Take `name:=value` if it is a node option; `Ok(false)` if it is not one.
    fn take(&mut self, name: &str, value: &str) -> Result<bool, LaunchError> {
        let bad = |what: &str| LaunchError::Usage(format!("-p {name}:={value}: {what}"));
        let value = value.trim().trim_matches(|c| c == '"' || c == '\'');
        match name {
            "profile" => match value {
                "nominal" | "twin" | "qube" => self.profile = value.into(),
                _ => return Err(bad("profile is nominal, twin or qube")),
            },
            "card" => self.card.card = value.into(),
            "card_id" => self.card.card_id = value.into(),
            "hil_library" => self.card.hil_library = Some(PathBuf::from(value)),
            "reset" => match value {
                "none" => self.reset_swing_up = false,
                "swing_up" => self.reset_swing_up = true,
                _ => return Err(bad("reset is none or swing_up")),
            },
            "loop" => match value {
                "local" => self.inner_loop = InnerLoopOption::Local,
                "dds" => self.inner_loop = InnerLoopOption::Dds,
                _ => return Err(bad("loop is local (the law in the plant's loop thread) or dds (a controller node over DDS)")),
            },
            "joint_state_every" => self.joint_state_every = value.parse().map_err(|_| bad("expected a sample count"))?,
            "scenario" => self.scenario = value.into(),
            "use_sim_time" => self.use_sim_time = parse_bool(value).ok_or_else(|| bad("expected true or false"))?,
            "resume" => self.resume = parse_bool(value).ok_or_else(|| bad("expected true or false"))?,
            "timing" => match value {
                "lockstep" => self.realtime = false,
                "realtime" => self.realtime = true,
                _ => return Err(bad("timing is lockstep or realtime")),
            },
            "hold_limit" => self.hold_limit = value.parse().ok().filter(|n| *n > 0).ok_or_else(|| bad("expected a sample count > 0"))?,
            "out" => self.out = Some(PathBuf::from(value)),
            "bag" => self.bag = Some(PathBuf::from(value)),
            "listeners" => self.listeners = value.parse().ok().filter(|n| *n > 0).ok_or_else(|| bad("expected a count > 0"))?,
            "telemetry_listeners" => self.telemetry_listeners = value.parse().map_err(|_| bad("expected a count"))?,
            "method" => {
                value.parse::<TrainMethod>().map_err(|e| bad(&e))?;
                self.method = value.into();
            }
            "iterations" => self.iterations = Some(value.parse().map_err(|_| bad("expected a count"))?),
            "rigs" => {
                // A ROS string array (`[/rig1, /rig2]`, quoted or not) or a comma-separated list.
                let list = value.trim_start_matches('[').trim_end_matches(']');
                self.rigs = list
                    .split(',')
                    .map(|r| r.trim().trim_matches(|c| c == '"' || c == '\'').to_string())
                    .filter(|r| !r.is_empty())
                    .collect();
                for rig in &self.rigs {
                    furuta_optimizer::node::check_rig_namespace(rig).map_err(|e| bad(&e))?;
                }
            }
            "rig_stall_timeout" => {
                self.rig_stall_timeout = value
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0)
                    .map(std::time::Duration::from_secs_f64)
                    .ok_or_else(|| bad("expected a number of seconds > 0"))?
            }
            "time_scale" => {
                self.time_scale =
                    value.parse().ok().filter(|s: &f64| s.is_finite() && *s >= 1.0).ok_or_else(|| bad("expected a number ≥ 1"))?
            }
            _ => return Ok(false),
        }
        Ok(true)
    }
}

fn parse_bool(value: &str) -> Option<bool> {
    match value {
        "true" | "True" => Some(true),
        "false" | "False" => Some(false),
        _ => None,
    }
}

/// Which ROS parameters may change while a node runs, and why the others may not; `None`: it
/// declares none.
type ParameterRule = Option<(fn(&str) -> bool, &'static str)>;

/// A node kind: everything the launcher knows of it, in one row of [`KINDS`]. **Adding a node kind
/// is one row there** (and its functions).
struct NodeKind {
    name: &'static str,
    /// The node and its readiness rules.
    build: fn(&Configs, &NodeOptions) -> Built,
    /// What [`check`] does for it: everything `build` checks, without creating anything on disk or
    /// binding a port (the kinds whose building creates nothing are built and dropped).
    check: fn(&Configs, &NodeOptions) -> Result<(), LaunchError>,
    /// Its ROS parameters: which may change while it runs and why the others may not; `None`: it
    /// declares none (module [`crate::params`]).
    parameters: fn(&NodeOptions) -> ParameterRule,
    /// The topics it may publish and subscribe in a secured graph: what `furuta security
    /// create-enclave` grants it (a superset of its interface in every mode, checked by a test).
    access: Access,
}

/// The nodes `furuta node` can start, in the order usage messages name them.
const KINDS: &[NodeKind] = &[
    NodeKind {
        name: "plant",
        build: build_plant,
        check: check_plant,
        parameters: plant_parameters,
        // With the law in its own loop (`loop:=local`) it publishes the command it applies, for
        // the record; with `loop:=dds` it takes the controller's.
        access: Access {
            publishes: &[topics::STATE, topics::COMMAND, topics::JOINT_STATES, topics::TF, topics::ROBOT_DESCRIPTION, topics::CLOCK],
            subscribes: &[topics::EPISODE_REQUEST, topics::COMMAND],
        },
    },
    NodeKind {
        name: "controller",
        build: build_controller,
        check: |c, o| build_controller(c, o).map(drop),
        parameters: controller_parameters,
        access: Access { publishes: &[topics::COMMAND], subscribes: &[topics::EPISODE_REQUEST, topics::STATE] },
    },
    NodeKind {
        name: "evaluator",
        build: build_evaluator,
        check: |c, o| build_evaluator(c, o).map(drop),
        parameters: run_fixed_parameters,
        access: Access {
            publishes: &[topics::EPISODE_REQUEST, topics::EPISODE_RESULT, topics::EVALUATION],
            subscribes: &[topics::STATE, topics::COMMAND, topics::CANDIDATE],
        },
    },
    NodeKind {
        name: "optimizer",
        build: build_optimizer,
        check: check_optimizer,
        parameters: run_fixed_parameters,
        // Every rig's candidates and evaluations, and what the rig watch hears of them.
        access: Access {
            publishes: &["*/optimizer/candidate", topics::PARETO_FRONT],
            subscribes: &["*/optimizer/candidate", "*/evaluator/evaluation", "*/episode/request", "*/episode/result"],
        },
    },
    NodeKind {
        name: "recorder",
        build: build_recorder,
        check: check_recorder,
        parameters: |_| None,
        access: Access { publishes: &[], subscribes: &["*"] },
    },
    NodeKind {
        name: "viewer",
        build: build_viewer,
        check: check_viewer,
        parameters: viewer_parameters,
        access: Access { publishes: &[], subscribes: &["*"] },
    },
];

/// What an enclave named after node kinds may do: its last part is one kind or several joined by
/// `_` (`/rig1/plant_evaluator`, as [`crate::security::default_enclave`] names a process).
pub fn grant_of_enclave(enclave: &str) -> Result<Grant, LaunchError> {
    let last = enclave.rsplit('/').next().unwrap_or_default();
    let kinds = last.split('_').map(|k| kind_of(k).map(|kind| (kind.name, kind.access))).collect::<Result<Vec<_>, _>>().map_err(|_| {
        LaunchError::Usage(format!(
            "enclave {enclave}: `{last}` names no node kind ({}) nor several joined by _ (e.g. plant_evaluator); \
                 --allow-all grants every topic instead, as sros2's default policy",
            node_kinds().join(", ")
        ))
    })?;
    Ok(Grant::Nodes(kinds))
}

/// The names of the node kinds, as usage messages list them.
pub fn node_kinds() -> Vec<&'static str> {
    KINDS.iter().map(|k| k.name).collect()
}

fn kind_of(kind: &str) -> Result<&'static NodeKind, LaunchError> {
    KINDS
        .iter()
        .find(|k| k.name == kind)
        .ok_or_else(|| LaunchError::Usage(format!("unknown node `{kind}` (nodes: {})", node_kinds().join(", "))))
}

/// One node of a kind, with its readiness rule (the kind's row of [`KINDS`]).
pub fn build_node(kind: &str, configs: &Configs, options: &NodeOptions) -> Built {
    (kind_of(kind)?.build)(configs, options)
}

/// A built node and its readiness rules.
pub type Built = Result<(Box<dyn Node>, Vec<Ready>), LaunchError>;

/// `-p time_scale` other than 1 is for the simulated realtime plant with its local loop only.
fn check_time_scale(options: &NodeOptions) -> Result<(), LaunchError> {
    if options.time_scale == 1.0 {
        return Ok(());
    }
    let why = if options.profile == "qube" {
        "simulation only; a Qube runs in real time (its card's clock)"
    } else if !options.realtime || options.inner_loop == InnerLoopOption::Dds {
        "needs -p timing:=realtime with the local loop (a lockstep plant runs as fast as it can already)"
    } else {
        return Ok(());
    };
    Err(LaunchError::Usage(format!("-p time_scale: {why}")))
}

fn build_plant(configs: &Configs, options: &NodeOptions) -> Built {
    check_time_scale(options)?;
    if options.profile == "qube" || options.realtime {
        let cfg = bridge_config(configs)?;
        let ready_box = configs.evaluator.initial_state_range_deg;
        let inner = match options.inner_loop {
            InnerLoopOption::Local => furuta_qube::InnerLoop::Local(configs.controller.clone()),
            InnerLoopOption::Dds => furuta_qube::InnerLoop::Remote,
        };
        let node = if options.profile == "qube" {
            furuta_qube::qube_node(&configs.plant, cfg, ready_box, options.hold_limit, &options.card, inner)
        } else if options.inner_loop == InnerLoopOption::Dds && !options.reset_swing_up {
            // The middleware experiment without a reset: the simulated plant ticked by the
            // executor, its commands from a controller node over DDS.
            let plant = PlantNode::new("plant", configs.plant.clone(), &options.profile, options.joint_state_every)
                .map_err(GraphError::from)?
                .realtime(options.hold_limit);
            return Ok((Box::new(plant), vec![]));
        } else {
            furuta_qube::simulated_node(
                &configs.plant,
                &options.profile,
                cfg,
                ready_box,
                options.hold_limit,
                configs.evaluator.seed,
                options.reset_swing_up,
                inner,
                options.time_scale,
            )
        };
        return Ok((Box::new(node.map_err(qube_error)?.with_joint_states(options.joint_state_every)), vec![]));
    }
    if options.reset_swing_up {
        return Err(LaunchError::Usage("-p reset:=swing_up: needs -p timing:=realtime (the reset runs in real time)".into()));
    }
    let plant = PlantNode::new("plant", configs.plant.clone(), &options.profile, options.joint_state_every).map_err(GraphError::from)?;
    Ok((Box::new(plant), vec![]))
}

fn build_optimizer(configs: &Configs, options: &NodeOptions) -> Built {
    let out = options.out.clone().ok_or_else(|| LaunchError::Usage("the optimizer needs its run directory: -p out:=DIR".into()))?;
    let method: TrainMethod = options.method.parse().map_err(LaunchError::Usage)?;
    let training = Training::prepare(
        configs,
        TrainOptions {
            iterations: options.iterations,
            resume: options.resume,
            profile: options.profile.clone(),
            scenario: options.scenario.clone(),
            rigs: options.rigs.clone(),
            ..TrainOptions::new(method, out)
        },
    )?;
    // It speaks first: wait for every rig's evaluator to hear candidates and answer them.
    let rigs = if options.rigs.is_empty() { vec![String::new()] } else { options.rigs.clone() };
    let ready = rigs
        .iter()
        .flat_map(|ns| {
            [
                Ready::Subscribers { topic: topics::in_namespace(ns, topics::CANDIDATE), count: options.listeners },
                Ready::Publishers { topic: topics::in_namespace(ns, topics::EVALUATION), count: 1 },
            ]
        })
        .collect();
    Ok((training.optimizer_node(), ready))
}

fn build_recorder(_configs: &Configs, options: &NodeOptions) -> Built {
    let bag = options.bag.clone().ok_or_else(|| LaunchError::Usage("the recorder needs its bag directory: -p bag:=DIR".into()))?;
    if bag.exists() {
        return Err(LaunchError::Usage(format!("-p bag:={}: already exists; a bag is never overwritten", bag.display())));
    }
    // Every rig's topics (`rigs:=[/rig1, /rig2]`), or the one rig's at the root.
    let recorder = RecorderNode::create("recorder", &bag, "bag", WriterOptions::default(), &topics::graph_of_rigs(&options.rigs), &[])
        .map_err(|e| LaunchError::Usage(format!("recorder: {e}")))?;
    Ok((Box::new(recorder), vec![]))
}

fn build_viewer(configs: &Configs, _options: &NodeOptions) -> Built {
    let cfg = viewer_config(configs)?;
    let viewer = ViewerNode::start("viewer", &cfg, &topics::graph()).map_err(viewer_error)?;
    Ok((Box::new(viewer), vec![]))
}

fn build_controller(configs: &Configs, _options: &NodeOptions) -> Built {
    Ok((Box::new(ControllerNode::new("controller", configs.controller.clone()).map_err(GraphError::from)?), vec![]))
}

fn build_evaluator(configs: &Configs, options: &NodeOptions) -> Built {
    if let Err(e) = configs.plant.scenario(&options.scenario) {
        return Err(LaunchError::Usage(format!("-p scenario:={}: {e}", options.scenario)));
    }
    let node = EvaluatorNode::new("evaluator", configs.evaluator.clone(), configs.evaluator.robustness_kind, &options.scenario)
        .map_err(GraphError::from)?;
    let node = if options.namespace.is_empty() { node } else { node.with_rig(&format!("{}/evaluator", options.namespace)) };
    let ready = if options.local_loop() { Ready::evaluator_of_local_loop(options.telemetry_listeners) } else { Ready::evaluator() };
    Ok((Box::new(node), ready))
}

/// The viewer's settings: the `viewer` section of the parameter files (`-p port:=8765`), checked.
fn viewer_config(configs: &Configs) -> Result<ViewerConfig, LaunchError> {
    let cfg: ViewerConfig = configs.params.node("viewer").map_err(GraphError::from)?;
    cfg.socket_addr().map_err(viewer_error)?;
    Ok(cfg)
}

fn viewer_error(e: furuta_viewer::ViewerError) -> LaunchError {
    if e.is_input() { LaunchError::Usage(e.to_string()) } else { LaunchError::Run(DdsError::Setup(e.to_string())) }
}

/// The bridge's settings: the `qube` section of the parameter files.
fn bridge_config(configs: &Configs) -> Result<furuta_qube::BridgeConfig, LaunchError> {
    let cfg: furuta_qube::BridgeConfig = configs.params.node("qube").map_err(GraphError::from)?;
    cfg.validate().map_err(qube_error)?;
    Ok(cfg)
}

/// Nodes and options ready to run, nothing started yet.
pub struct Prepared {
    pub nodes: Vec<Box<dyn Node>>,
    /// Each node's declared ROS parameters, in the order of `nodes`.
    pub parameters: Vec<Option<NodeParameters>>,
    pub kinds: Vec<String>,
    pub options: DdsOptions,
    pub node_options: NodeOptions,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared").field("kinds", &self.kinds).field("options", &self.options).finish()
    }
}

/// A node process's arguments, parsed and checked, before any node is built.
struct Parsed {
    kinds: Vec<String>,
    configs: Configs,
    node_options: NodeOptions,
    options: DdsOptions,
}

/// Parse `spec` (`plant`, `plant+controller`, …) and the ROS arguments, load and check the configs
/// and build the nodes on top of `base` (domain and network, e.g. [`DdsOptions::from_env`]).
pub fn prepare<S: AsRef<str>>(spec: &str, args: &[S], base: DdsOptions) -> Result<Prepared, LaunchError> {
    let Parsed { kinds, configs, node_options, mut options } = parse(spec, args, base)?;
    let mut nodes = Vec::new();
    let mut ready = Vec::new();
    let shared = Arc::new(Mutex::new(configs.params.clone()));
    let mut parameters = Vec::new();
    for kind in &kinds {
        let (node, rules) = build_node(kind, &configs, &node_options)?;
        nodes.push(node);
        ready.extend(rules);
        parameters.push(declare_parameters(kind, &node_options, &shared));
    }
    if kinds.iter().any(|k| k == "optimizer") && node_options.rigs.len() > 1 {
        // A rig that dies or stalls is seen here by its silence, wherever it runs: its candidate
        // goes to another rig (no launcher need know the rig's process).
        let (watch, _) = furuta_graph::rig_watch::RigWatch::new();
        nodes.push(Box::new(watch.watching(&node_options.rigs, node_options.rig_stall_timeout)));
        parameters.push(None);
    }
    // Secured, each pair of participants authenticates on its own, so the evaluator's readiness
    // (its own view of plant and controller) no longer implies that the plant and the controller
    // know each other. A plant that takes its commands from DDS answers no request until it has
    // discovered its controller's command writer: its state 0 is then matched to the controller
    // (a volatile sample written before that was lost to it, and the lockstep loop stalled).
    let commands_over_dds = !node_options.realtime || node_options.inner_loop == InnerLoopOption::Dds;
    if options.security.enabled && commands_over_dds && kinds.iter().any(|k| k == "plant") {
        // The node's own name: the executor applies the namespace's remapping.
        ready.push(Ready::Publishers { topic: topics::COMMAND.into(), count: 1 });
    }
    options.ready = ready;
    if !node_options.rigs.is_empty() {
        // A recorder or a viewer of several rigs reads every rig's topics.
        options.wildcard_topics = Some(topics::graph_of_rigs(&node_options.rigs));
    }
    Ok(Prepared { nodes, parameters, kinds, options, node_options })
}

/// A node kind's ROS parameters: its config section, with what may change while it runs (module
/// [`crate::params`]; the kind's row of [`KINDS`] says which). The simulated plant and the
/// controller take new values at the next episode; the sample rate, the Qube bridge, the
/// evaluator's protocol and the optimizer are fixed for a run.
fn declare_parameters(kind: &str, options: &NodeOptions, shared: &Arc<Mutex<ParamSet>>) -> Option<NodeParameters> {
    let check: Check = Arc::new(|p: &ParamSet| Configs::from_params(p.clone()).map(|_| ()).map_err(|e| e.to_string()));
    let (live, why) = (kind_of(kind).ok()?.parameters)(options)?;
    Some(NodeParameters::declare(kind, shared.clone(), live, why, check))
}

const FIXED_RATE: &str = "one clock drives plant, controller and evaluator: set it at start (-p or a parameter file)";

fn plant_parameters(options: &NodeOptions) -> ParameterRule {
    if options.profile == "qube" || options.realtime {
        Some((|_| false, "the Qube bridge takes its settings at start: restart it with -p or a parameter file"))
    } else {
        controller_parameters(options)
    }
}

fn controller_parameters(_options: &NodeOptions) -> ParameterRule {
    Some((|name| name != "sample_rate_hz", FIXED_RATE))
}

fn viewer_parameters(_options: &NodeOptions) -> ParameterRule {
    Some((|_| false, "the viewer serves the address and port it started on: restart it with -p"))
}

/// The evaluator's and the optimizer's.
fn run_fixed_parameters(_options: &NodeOptions) -> ParameterRule {
    Some((|_| false, "fixed for a training run (its checkpoint and bag record it): set it at start (-p or a parameter file)"))
}

/// Everything `prepare` checks, without building a node: nothing is created on disk (the
/// optimizer's run directory, the recorder's bag), so a launcher can check every node first.
pub fn check<S: AsRef<str>>(spec: &str, args: &[S]) -> Result<(), LaunchError> {
    let Parsed { kinds, configs, node_options, .. } = parse(spec, args, DdsOptions::localhost(0))?;
    for kind in &kinds {
        (kind_of(kind)?.check)(&configs, &node_options)?;
    }
    Ok(())
}

fn check_optimizer(configs: &Configs, node_options: &NodeOptions) -> Result<(), LaunchError> {
    let out = node_options.out.clone().ok_or_else(|| LaunchError::Usage("the optimizer needs its run directory: -p out:=DIR".into()))?;
    furuta_graph::train::optimizer_config(configs)?;
    let has_run = out.join(furuta_graph::train::CHECKPOINT_FILE).exists();
    if node_options.resume && !has_run {
        return Err(LaunchError::Usage(format!("-p resume:=true: {} holds no run", out.display())));
    }
    if !node_options.resume && has_run {
        return Err(LaunchError::Usage(format!("{} already holds a run: -p resume:=true to continue it", out.display())));
    }
    Ok(())
}

fn check_recorder(_configs: &Configs, node_options: &NodeOptions) -> Result<(), LaunchError> {
    let bag = node_options.bag.clone().ok_or_else(|| LaunchError::Usage("the recorder needs its bag directory: -p bag:=DIR".into()))?;
    if bag.exists() {
        return Err(LaunchError::Usage(format!("-p bag:={}: already exists; a bag is never overwritten", bag.display())));
    }
    Ok(())
}

/// The viewer: its settings, without binding the port.
fn check_viewer(configs: &Configs, _options: &NodeOptions) -> Result<(), LaunchError> {
    viewer_config(configs)?;
    Ok(())
}

/// The Qube: the settings and the SDK's symbols, without opening the card; any other plant is built.
fn check_plant(configs: &Configs, node_options: &NodeOptions) -> Result<(), LaunchError> {
    if node_options.profile == "qube" {
        check_time_scale(node_options)?;
        bridge_config(configs)?;
        furuta_qube::check_library(&node_options.card).map_err(qube_error)?;
        return Ok(());
    }
    build_plant(configs, node_options).map(drop)
}

fn parse<S: AsRef<str>>(spec: &str, args: &[S], base: DdsOptions) -> Result<Parsed, LaunchError> {
    let kinds: Vec<String> = spec.split('+').map(|k| k.trim().to_string()).collect();
    for kind in &kinds {
        kind_of(kind)?;
    }
    if (1..kinds.len()).any(|i| kinds[..i].contains(&kinds[i])) {
        return Err(LaunchError::Usage(format!("`{spec}` names a node twice")));
    }
    let ros = RosArgs::parse(args)?;
    if ros.node_name.is_some() && kinds.len() > 1 {
        return Err(LaunchError::Usage("-r __node:=… renames one node; this process runs several".into()));
    }

    let mut params = Configs::default_params();
    for file in &ros.params_files {
        params.add_file(file).map_err(GraphError::from)?;
    }
    // A renamed node (`-r __node:=plant2`) reads its own section of the files too, as in ROS 2.
    if let Some(name) = &ros.node_name {
        params.alias(name, &kinds[0]);
    }
    let mut node_options = NodeOptions::default();
    for assignment in &ros.params {
        let (name, value) = assignment.split_once(":=").expect("checked by RosArgs");
        // `node:name:=value` targets one node, as in ROS 2.
        let (targets, name): (Vec<&str>, &str) = match name.split_once(':') {
            Some((node, name)) => {
                if !kinds.iter().any(|k| k == node) {
                    return Err(LaunchError::Usage(format!("-p {assignment}: no node `{node}` in this process")));
                }
                (vec![node], name)
            }
            None => (kinds.iter().map(String::as_str).collect(), name),
        };
        if node_options.take(name, value)? {
            continue;
        }
        for node in targets {
            params.set(node, &format!("{name}:={value}")).map_err(GraphError::from)?;
        }
    }
    let configs = Configs::from_params(params)?;

    let mut options = base;
    if ["recorder", "viewer"].iter().all(|k| kinds.iter().any(|n| n == k)) {
        options.security.refuse_two_loop_readers("recorder+viewer")?;
    }
    options.remap = ros.remap.iter().cloned().collect();
    if let Some(ns) = ros.namespace.as_deref().filter(|ns| *ns != "/") {
        options.namespace = ns.to_string();
        node_options.namespace = ns.to_string();
        // A rig in a namespace has the graph's topics under it (`/rig2/qube/state`), as ROS 2
        // puts a node's relative names; `/diagnostics` and `/rosout` stay global. A remap of the
        // graph's name (or of the namespaced one) still wins.
        for topic in topics::graph() {
            let namespaced = topics::in_namespace(ns, &topic.name);
            if namespaced == topic.name || options.remap.contains_key(&topic.name) {
                continue;
            }
            let target = options.remap.get(&namespaced).cloned().unwrap_or(namespaced);
            options.remap.insert(topic.name.clone(), target);
        }
    } else if let Some(ns) = &ros.namespace {
        options.namespace = ns.clone();
    }
    if let Some(name) = &ros.node_name {
        options.node_names = HashMap::from([(kinds[0].clone(), name.clone())]);
    }
    // Secured, the process is its own enclave unless told another: the permissions of what it runs.
    let kind_names: Vec<&str> = kinds.iter().map(String::as_str).collect();
    options.enclave = Some(ros.enclave.clone().unwrap_or_else(|| crate::security::default_enclave(&node_options.namespace, &kind_names)));
    options.use_sim_time = node_options.use_sim_time;
    Ok(Parsed { kinds, configs, node_options, options })
}

/// Set by a launcher for the node processes it starts (see `furuta_launch`).
pub const STOP_WITH_PARENT: &str = "FURUTA_STOP_WITH_PARENT";

/// A node started by a launcher stops (SIGTERM: `on_shutdown`, 0 V) when the launcher dies, even by
/// SIGKILL, instead of running on as an orphan holding the motor.
pub fn stop_with_launcher() {
    if std::env::var_os(STOP_WITH_PARENT).is_none() {
        return;
    }
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM) {
        tracing::warn!("cannot follow the launcher's lifetime: {e}");
    }
    // The launcher may have died before the line above: then we are already an orphan.
    if nix::unistd::getppid() == nix::unistd::Pid::from_raw(1) {
        let _ = nix::sys::signal::raise(nix::sys::signal::Signal::SIGTERM);
    }
}

/// `furuta node`: prepare with the ROS environment, then run until the nodes stop or a signal.
/// Prints one summary line on stderr when done.
pub fn run<S: AsRef<str>>(spec: &str, args: &[S]) -> Result<DdsStats, LaunchError> {
    if spec == crate::bench::RAW_PONG {
        crate::bench::raw_pong(&DdsOptions::from_env()?).map_err(LaunchError::from)?;
        return Ok(DdsStats::default());
    }
    let mut prepared = prepare(spec, args, DdsOptions::from_env()?)?;
    prepared.options.handle_signals = true;
    stop_with_launcher();
    let mut executor = DdsExecutor::new(prepared.options.clone())?;
    for (node, parameters) in prepared.nodes.into_iter().zip(prepared.parameters) {
        executor.add_with_parameters(node, parameters)?;
    }
    let stats = executor.run()?;
    if let Some(reason) = furuta_qube::fatal_error() {
        return Err(LaunchError::Hardware(format!("the Qube bridge stopped the run: {reason}")));
    }
    if let Some(reason) = furuta_optimizer::node::stopped_run() {
        return Err(LaunchError::Hardware(format!("the optimizer stopped the run: {reason}")));
    }
    eprintln!(
        "furuta node {}: stopped{} after on_shutdown; published {}, received {}, decode errors {}, node errors {}",
        prepared.kinds.join("+"),
        if stats.signalled { " by signal" } else { "" },
        stats.published,
        stats.received,
        stats.decode_errors,
        stats.node_errors
    );
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prep(spec: &str, args: &[&str]) -> Result<Prepared, LaunchError> {
        prepare(spec, args, DdsOptions::localhost(0))
    }

    /// The table names each kind once, in the order usage messages list them, and an unknown
    /// kind is named with that list.
    #[test]
    fn one_table_of_node_kinds() {
        assert_eq!(node_kinds(), ["plant", "controller", "evaluator", "optimizer", "recorder", "viewer"]);
        let err = prep("plant+pump", &[]).err().unwrap().to_string();
        assert_eq!(err, "unknown node `pump` (nodes: plant, controller, evaluator, optimizer, recorder, viewer)");
        assert!(build_node("pump", &Configs::load(&[]).unwrap(), &NodeOptions::default()).is_err());
        // Parameters: the recorder declares none; the simulated plant and the controller take
        // all but the sample rate while running; the others none.
        let opts = NodeOptions::default();
        let live = |kind: &str, key: &str| (kind_of(kind).unwrap().parameters)(&opts).map(|(live, _)| live(key));
        assert_eq!(live("recorder", "x"), None);
        assert_eq!(live("plant", "mass"), Some(true));
        assert_eq!(live("controller", "sample_rate_hz"), Some(false));
        assert_eq!(live("evaluator", "seed"), Some(false));
        assert_eq!(live("viewer", "port"), Some(false));
    }

    #[test]
    fn builds_nodes_with_overrides_options_and_remaps() {
        let p = prep(
            "plant+controller",
            &[
                "--ros-args",
                "-p",
                "profile:=twin",
                "-p",
                "plant:substeps:=3",
                "-r",
                "__ns:=/lab",
                "-r",
                "/qube/state:=/s",
                "-p",
                "use_sim_time:=true",
            ],
        )
        .unwrap();
        assert_eq!(p.kinds, ["plant", "controller"]);
        assert_eq!(p.node_options.profile, "twin");
        assert!(p.options.use_sim_time);
        assert_eq!(p.options.namespace, "/lab");
        assert_eq!(p.options.resolve("/qube/state"), "/s");
        assert!(p.options.ready.is_empty());
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("eval2.yaml");
        std::fs::write(&file, "eval2:\n  ros__parameters:\n    runs_per_level: 3\n").unwrap();
        let p = prep("evaluator", &["--ros-args", "--params-file", file.to_str().unwrap(), "-r", "__node:=eval2"]).unwrap();
        assert_eq!(p.options.node_names.get("evaluator").map(String::as_str), Some("eval2"));
        let parsed =
            parse("evaluator", &["--ros-args", "--params-file", file.to_str().unwrap(), "-r", "__node:=eval2"], DdsOptions::localhost(0))
                .unwrap();
        assert_eq!(parsed.configs.evaluator.runs_per_level, 3, "the renamed node's own section is read");
        let p = prep("evaluator", &["--ros-args", "-p", "performance_episodes:=2", "-r", "__node:=eval2"]).unwrap();
        assert_eq!(p.options.ready, Ready::evaluator());
        assert_eq!(p.options.node_names.get("evaluator").map(String::as_str), Some("eval2"));
    }

    /// A rig's process in a namespace has the graph's topics under it, the global ones and a
    /// user's remap excepted; its evaluations name the rig; the optimizer waits for every rig.
    #[test]
    fn a_namespace_puts_a_rigs_topics_under_it() {
        let p = prep(
            "plant+evaluator",
            &["--ros-args", "-r", "__ns:=/rig2", "-r", "/qube/joint_states:=/viewer/joints", "-p", "timing:=realtime"],
        )
        .unwrap();
        assert_eq!(p.options.resolve(topics::STATE), "/rig2/qube/state");
        assert_eq!(p.options.resolve(topics::CANDIDATE), "/rig2/optimizer/candidate");
        assert_eq!(p.options.resolve(topics::EVALUATION), "/rig2/evaluator/evaluation");
        assert_eq!(p.options.resolve(topics::CLOCK), "/rig2/clock");
        assert_eq!(p.options.resolve(topics::DIAGNOSTICS), "/diagnostics");
        assert_eq!(p.options.resolve(topics::ROSOUT), "/rosout");
        assert_eq!(p.options.resolve(topics::JOINT_STATES), "/viewer/joints");
        assert_eq!(p.node_options.namespace, "/rig2");
        let unprefixed = prep("plant", &["--ros-args", "-r", "__ns:=/"]).unwrap();
        assert_eq!(unprefixed.options.resolve(topics::STATE), topics::STATE);

        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let p = prep("optimizer", &["--ros-args", "-p", &format!("out:={}", out.display()), "-p", "rigs:=['/rig1', '/rig2']"]).unwrap();
        let ready: Vec<String> = p.options.ready.iter().map(|r| r.topic().to_string()).collect();
        assert_eq!(
            ready,
            ["/rig1/optimizer/candidate", "/rig1/evaluator/evaluation", "/rig2/optimizer/candidate", "/rig2/evaluator/evaluation"]
        );
        let topics: Vec<String> = p.nodes[0].interface().publishes.iter().map(|t| t.name.clone()).collect();
        assert!(topics.contains(&"/rig2/optimizer/candidate".to_string()), "{topics:?}");
        // Beside it, the rig watch that hears every rig (a rig's death is its silence here).
        assert_eq!(p.nodes.len(), 2);
        assert_eq!(p.nodes[1].name(), "rig_watch");
        let heard: Vec<String> = p.nodes[1].interface().subscribes.iter().map(|t| t.name.clone()).collect();
        for topic in ["/rig1/episode/request", "/rig2/evaluator/evaluation", "/rig2/optimizer/candidate"] {
            assert!(heard.iter().any(|t| t == topic), "{topic} in {heard:?}");
        }
        let one = prep("optimizer", &["--ros-args", "-p", &format!("out:={}", dir.path().join("one").display())]).unwrap();
        assert_eq!(one.nodes.len(), 1, "one rig: no watch");
        let err = prep("optimizer", &["--ros-args", "-p", &format!("out:={}", out.display()), "-p", "rigs:=[rig1]"]).err().unwrap();
        assert!(err.to_string().contains("rig namespace `rig1`"), "{err}");
        assert_eq!(err.exit_code(), 2);
    }

    #[test]
    fn bad_input_is_one_line_and_exit_2() {
        let cases: &[(&str, &[&str], &str)] = &[
            ("plant", &["--ros-args", "-p", "substepz:=3"], "substepz"),
            ("plant", &["--ros-args", "-p", "profile:=real"], "profile"),
            ("evaluator", &["--ros-args", "-p", "scenario:=moon"], "moon"),
            ("optimiser", &[], "unknown node"),
            ("optimizer", &[], "-p out:=DIR"),
            ("optimizer", &["--ros-args", "-p", "out:=/tmp/x", "-p", "method:=mobo-xx"], "unknown method"),
            (
                "optimizer",
                &["--ros-args", "-p", "out:=/tmp/x", "-p", "rig_stall_timeout:=0"],
                "rig_stall_timeout:=0: expected a number of seconds > 0",
            ),
            ("recorder", &[], "-p bag:=DIR"),
            ("recorder", &["--ros-args", "-p", "bag:=/tmp"], "already exists"),
            ("plant", &["--ros-args", "-p", "timing:=fast"], "lockstep or realtime"),
            ("plant", &["--ros-args", "--params-file", "/nonexistent.yaml"], "nonexistent"),
            ("plant+plant", &[], "twice"),
            ("controller", &["--ros-args", "-p", "sample_rate_hz:=1000.0"], "sample_rate_hz"),
            ("viewer", &["--ros-args", "-p", "port:=70000"], "port"),
            ("viewer", &["--ros-args", "-p", "address:=localhost:1"], "not an IP address"),
            ("viewer", &["--ros-args", "-p", "portt:=1"], "portt"),
            ("plant", &["--ros-args", "-p", "time_scale:=0.5"], "number ≥ 1"),
            ("plant", &["--ros-args", "-p", "time_scale:=inf"], "number ≥ 1"),
            ("plant", &["--ros-args", "-p", "time_scale:=10"], "needs -p timing:=realtime"),
            ("plant", &["--ros-args", "-p", "time_scale:=10", "-p", "timing:=realtime", "-p", "loop:=dds"], "local loop"),
            ("plant", &["--ros-args", "-p", "time_scale:=10", "-p", "profile:=qube"], "a Qube runs in real time"),
        ];
        for (spec, args, needle) in cases {
            let err = prep(spec, args).unwrap_err();
            assert_eq!(err.exit_code(), 2, "{spec} {args:?}: {err}");
            let line = err.one_line();
            assert!(line.contains(needle) && !line.contains('\n'), "{spec} {args:?}: {line}");
        }
    }

    /// fnmatch with `*` only, as DDS Security matches permission topics (an independent matcher).
    fn matches(pattern: &str, name: &str) -> bool {
        match pattern.split_once('*') {
            None => pattern == name,
            Some((head, tail)) => {
                name.starts_with(head) && (head.len()..=name.len()).any(|i| name.is_char_boundary(i) && matches(tail, &name[i..]))
            }
        }
    }

    /// Every topic a node publishes or subscribes, in every mode the graph runs it in, is one its
    /// kind's grant allows (in the process's namespace): a secured node is never refused its own.
    #[test]
    fn each_kind_is_granted_every_topic_of_its_interface_in_each_mode() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run").display().to_string();
        let bag = |n: &str| format!("bag:={}", tmp.path().join(n).display());
        let cases: Vec<(&str, Vec<String>)> = vec![
            ("plant", vec![]),
            ("plant", vec!["-p".into(), "timing:=realtime".into()]),
            ("plant", vec!["-p".into(), "timing:=realtime".into(), "-p".into(), "loop:=dds".into()]),
            ("plant+evaluator", vec!["-r".into(), "__ns:=/rig2".into(), "-p".into(), "timing:=realtime".into()]),
            ("controller", vec!["-r".into(), "__ns:=/rig1".into()]),
            ("evaluator", vec![]),
            ("optimizer", vec!["-p".into(), format!("out:={out}"), "-p".into(), "rigs:=[/rig1, /rig2]".into()]),
            ("optimizer+recorder", vec!["-p".into(), format!("out:={out}2"), "-p".into(), bag("bag")]),
        ];
        for (spec, extra) in cases {
            let mut args = vec!["--ros-args".to_string()];
            args.extend(extra);
            let p = prep(spec, &args.iter().map(String::as_str).collect::<Vec<_>>()).unwrap_or_else(|e| panic!("{spec}: {e}"));
            let enclave = p.options.enclave.clone().unwrap();
            let namespace = enclave.rsplit_once('/').map_or("", |(ns, _)| ns);
            let (publishes, subscribes) = grant_of_enclave(&enclave).unwrap().topics(namespace);
            for node in &p.nodes {
                let interface = node.interface();
                for (specs, granted, what) in
                    [(&interface.publishes, &publishes, "publish"), (&interface.subscribes, &subscribes, "subscribe")]
                {
                    for t in specs.iter().filter(|t| t.name != furuta_runtime::ALL_TOPICS) {
                        let dds = format!("rt{}", p.options.resolve(&t.name));
                        assert!(granted.iter().any(|g| matches(g, &dds)), "{spec} {args:?} ({enclave}) may not {what} {dds}: {granted:?}");
                    }
                }
            }
        }
        assert!(
            matches("rt/*/optimizer/candidate", "rt/rig1/optimizer/candidate")
                && !matches("rt/*/optimizer/candidate", "rt/optimizer/candidate")
        );
        assert_eq!(
            prep("plant+evaluator", &["--ros-args", "-r", "__ns:=/rig2"]).unwrap().options.enclave.as_deref(),
            Some("/rig2/plant_evaluator")
        );
        assert_eq!(prep("plant", &["--ros-args", "--enclave", "/lab/qube"]).unwrap().options.enclave.as_deref(), Some("/lab/qube"));
        let err = grant_of_enclave("/rig1/qube_bridge").unwrap_err().to_string();
        assert!(err.contains("`qube_bridge` names no node kind") && err.contains("--allow-all"), "{err}");
    }
}
