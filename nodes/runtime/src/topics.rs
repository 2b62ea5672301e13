//! The graph's topic names and QoS (DESIGN §2). Nodes use these names; remapping changes what they
//! become on the wire.

use furuta_msgs::{
    Candidate, Clock, DiagnosticArray, EpisodeRequest, EpisodeResult, Evaluation, JointState, Log, ParetoFront, QubeCommand, QubeState,
    RosMessage, StringMsg, TFMessage,
};

use crate::{Durability, Qos, Reliability, TopicSpec};

pub const STATE: &str = "/qube/state";
pub const COMMAND: &str = "/qube/command";
pub const JOINT_STATES: &str = "/qube/joint_states";
pub const CLOCK: &str = "/clock";
/// The URDF of the Qube (`std_msgs/msg/String`), once per run, latched, as robot_state_publisher.
pub const ROBOT_DESCRIPTION: &str = "/robot_description";
/// The joints' transforms from the angles, at the joint-state rate.
pub const TF: &str = "/tf";
pub const EPISODE_REQUEST: &str = "/episode/request";
pub const EPISODE_RESULT: &str = "/episode/result";
pub const CANDIDATE: &str = "/optimizer/candidate";
pub const EVALUATION: &str = "/evaluator/evaluation";
pub const PARETO_FRONT: &str = "/optimizer/pareto_front";
pub const DIAGNOSTICS: &str = "/diagnostics";
/// The topics that several nodes publish by convention, in several processes
/// ([`crate::TopicSpec::many_publishers`]): `/diagnostics`. (`/rosout` has many writers too, but
/// they are the DDS nodes' loggers, never a node of the graph.)
pub const MANY_PUBLISHERS: &[&str] = &[DIAGNOSTICS];
/// The nodes' logs (`rcl_interfaces/msg/Log`), written by each DDS node's ROS 2 logger rather
/// than by a node of the graph; in the list so that a recorder keeps those of other processes.
pub const ROSOUT: &str = "/rosout";

/// The 500 Hz loop topics. Reliable, since a lost sample stalls lockstep; depth 1000 (2 s at 500 Hz)
/// so that where time is real a subscriber in another process (the recorder) that stalls for a
/// while still gets every sample of the telemetry (at depth 10 a 20 ms stall lost samples from bags).
pub const LOOP: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 1000 };
/// Viewer-only streams: best effort, a dropped sample costs nothing.
pub const SENSOR: Qos = Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 10 };
/// `/tf`: what tf2's broadcasters offer and its listeners (RViz) ask for, reliable, depth 100; a
/// best-effort writer would not match them.
pub const TF_QOS: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 100 };
/// `/clock`: only the newest value matters.
pub const CLOCK_QOS: Qos = Qos { reliability: Reliability::BestEffort, durability: Durability::Volatile, depth: 1 };
/// Episode requests and results: every one counts.
pub const EPISODE: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };
/// Candidates and evaluations: reliable with a deep history, so a slow peer loses none.
pub const OPTIMIZATION: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 100 };
/// The Pareto front: late joiners get the latest one.
pub const LATCHED: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1 };
/// `/rosout`, as rcl's logger offers it (reliable, transient local) with rcl's depth.
pub const ROSOUT_QOS: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::TransientLocal, depth: 1000 };
/// `/diagnostics`, as ROS 2 defaults.
pub const DEFAULT: Qos = Qos { reliability: Reliability::Reliable, durability: Durability::Volatile, depth: 10 };

/// The topics a rig shares with the whole graph, never put under its namespace: every node's status
/// and log (ROS 2's own convention for `/diagnostics` and `/rosout`).
pub const GLOBAL: &[&str] = &[DIAGNOSTICS, ROSOUT];

/// A graph topic as a rig in `namespace` (`/rig2`, or "" for the graph's root) has it:
/// `/rig2/qube/state`; the [`GLOBAL`] ones unchanged.
pub fn in_namespace(namespace: &str, topic: &str) -> String {
    if GLOBAL.contains(&topic) { topic.to_string() } else { format!("{namespace}{topic}") }
}

/// The remap that puts a node's topics under a rig's `namespace` (the composed executor's `-r`).
pub fn namespace_remap(namespace: &str, interface: &crate::Interface) -> std::collections::HashMap<String, String> {
    interface.publishes.iter().chain(&interface.subscribes).map(|t| (t.name.clone(), in_namespace(namespace, &t.name))).collect()
}

/// A ROS base name (one part of a node name or namespace): a letter or `_`, then letters, digits
/// and `_`.
pub fn valid_base_name(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_') && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The namespace of rig `k` (1-based) of a training with several: `/rig1`, `/rig2`, …
pub fn rig_namespace(k: usize) -> String {
    format!("/rig{k}")
}

/// [`graph`] for a training with these rigs: each rig's topics under its namespace, the global
/// ones once (none, or "" alone, is the one rig at the root: [`graph`]'s topics).
pub fn graph_of_rigs(namespaces: &[String]) -> Vec<TopicSpec> {
    let root = [String::new()];
    let namespaces = if namespaces.is_empty() { &root[..] } else { namespaces };
    let mut out: Vec<TopicSpec> = graph().into_iter().filter(|t| GLOBAL.contains(&t.name.as_str())).collect();
    for ns in namespaces {
        out.extend(
            graph()
                .into_iter()
                .filter(|t| !GLOBAL.contains(&t.name.as_str()))
                .map(|t| TopicSpec::new(&in_namespace(ns, &t.name), t.type_name, t.qos)),
        );
    }
    out
}

/// Every topic of the training graph with its type and QoS, as the nodes declare them (a test in
/// furuta-graph keeps the two in step). A recorder that runs apart from the nodes subscribes these:
/// DDS has no wildcard subscription.
pub fn graph() -> Vec<TopicSpec> {
    [
        (STATE, QubeState::TYPE_NAME, LOOP),
        (COMMAND, QubeCommand::TYPE_NAME, LOOP),
        (JOINT_STATES, JointState::TYPE_NAME, SENSOR),
        (TF, TFMessage::TYPE_NAME, TF_QOS),
        (ROBOT_DESCRIPTION, StringMsg::TYPE_NAME, LATCHED),
        (CLOCK, Clock::TYPE_NAME, CLOCK_QOS),
        (EPISODE_REQUEST, EpisodeRequest::TYPE_NAME, EPISODE),
        (EPISODE_RESULT, EpisodeResult::TYPE_NAME, EPISODE),
        (CANDIDATE, Candidate::TYPE_NAME, OPTIMIZATION),
        (EVALUATION, Evaluation::TYPE_NAME, OPTIMIZATION),
        (PARETO_FRONT, ParetoFront::TYPE_NAME, LATCHED),
        (DIAGNOSTICS, DiagnosticArray::TYPE_NAME, DEFAULT),
        (ROSOUT, Log::TYPE_NAME, ROSOUT_QOS),
    ]
    .into_iter()
    .map(|(name, type_name, qos)| TopicSpec::new(name, type_name, qos))
    .collect()
}
