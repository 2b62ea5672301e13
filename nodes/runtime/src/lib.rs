//! The node machinery shared by every node of the graph: the `Node` trait (a node is a plain
//! struct fed one message at a time), topic specs with their QoS, the composed (in-process,
//! lockstep) executor, and ROS 2 parameter files.
//!
//! A node never sees the transport: it gets `on_start` once and `on_message` per delivered
//! message, and publishes through its `Context`. The composed executor and the DDS executor drive
//! the same node code.

mod composed;
pub mod params;
pub mod ticker;
pub mod topics;

pub use composed::{ALL_TOPICS, ComposedExecutor, RunStats};
use furuta_msgs::Message;

/// Reliability of a topic, as in ROS 2 QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

/// Durability of a topic, as in ROS 2 QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

/// The QoS a topic is offered and requested with (history is always keep-last).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliability: Reliability,
    pub durability: Durability,
    pub depth: usize,
}

/// One topic a node publishes or subscribes, under the name the node uses for it.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSpec {
    pub name: String,
    pub type_name: &'static str,
    pub qos: Qos,
    /// Several nodes publish it by convention, in this process and others (`/diagnostics`: every
    /// node reports its status there). In the graph every other topic has one publishing node, so
    /// an executor routes it in-process when that node is local and reads it from DDS only when
    /// it is not; a topic with many publishers is read from DDS as well, so the remote ones reach
    /// local subscribers. Set by [`TopicSpec::new`] from [`topics::MANY_PUBLISHERS`].
    pub many_publishers: bool,
}

impl TopicSpec {
    pub fn new(name: &str, type_name: &'static str, qos: Qos) -> Self {
        Self { name: name.to_string(), type_name, qos, many_publishers: topics::MANY_PUBLISHERS.contains(&name) }
    }

    /// The same topic with [`Self::many_publishers`] set as given (a topic of a node's own that
    /// others publish too).
    pub fn with_many_publishers(self, many_publishers: bool) -> Self {
        Self { many_publishers, ..self }
    }
}

/// What a node publishes and subscribes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Interface {
    pub publishes: Vec<TopicSpec>,
    pub subscribes: Vec<TopicSpec>,
}

/// An error a node reports for one message; the executor logs it, drops the message and goes on.
#[derive(Debug, thiserror::Error)]
#[error("{node}: {message}")]
pub struct NodeError {
    pub node: String,
    pub message: String,
}

impl NodeError {
    pub fn new(node: &str, message: impl Into<String>) -> Self {
        Self { node: node.to_string(), message: message.into() }
    }
}

/// How late a tick was: when the clock thread fired after its deadline, and when the node was called
/// (the executor's wake-up on top).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tick {
    pub clock_lateness_ns: u64,
    pub lateness_ns: u64,
}

/// Asks the executor to call the node's `on_tick` soon; callable from any thread (a node's own clock).
pub type TickWaker = Box<dyn Fn() + Send + Sync>;

/// What a node can do while it handles a message: publish, read the clock, ask to stop.
pub trait Context {
    /// Publish on one of the node's declared topics (by the node's own name for it).
    fn publish(&mut self, topic: &str, message: Message);
    /// The time of the graph in ns: sim time under lockstep, the system clock otherwise.
    fn now_ns(&self) -> u64;
    /// Ask the executor to stop once the messages already published are delivered.
    fn request_shutdown(&mut self);
}

/// A `Context` that only keeps what a node publishes, for feeding a node canned messages in a test
/// and comparing its outputs; its clock is whatever the test sets.
#[derive(Debug, Default)]
pub struct Probe {
    /// (topic, message) in publication order.
    pub out: Vec<(String, Message)>,
    pub now: u64,
}

impl Probe {
    /// The messages published, in order, without their topics.
    pub fn messages(&self) -> impl DoubleEndedIterator<Item = &Message> {
        self.out.iter().map(|(_, m)| m)
    }
}

impl Context for Probe {
    fn publish(&mut self, topic: &str, message: Message) {
        self.out.push((topic.to_string(), message));
    }
    fn now_ns(&self) -> u64 {
        self.now
    }
    fn request_shutdown(&mut self) {}
}

/// A node of the graph: a plain struct with no transport in it.
pub trait Node {
    /// The node's name (`__node`), e.g. `plant`.
    fn name(&self) -> &str;
    /// Topics published and subscribed, by the node's own names.
    fn interface(&self) -> Interface;
    /// Called once before any message is delivered.
    fn on_start(&mut self, _ctx: &mut dyn Context) -> Result<(), NodeError> {
        Ok(())
    }
    /// One message on one of the subscribed topics.
    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError>;
    /// Called once when the executor stops (also after a failure elsewhere): make outputs safe.
    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {}
    /// A node that owns a clock (the realtime plant) asks for `on_tick` every this period, on
    /// absolute deadlines. Lockstep nodes return None (the default).
    fn tick_period(&self) -> Option<std::time::Duration> {
        None
    }
    /// One tick of the node's clock.
    fn on_tick(&mut self, _tick: Tick, _ctx: &mut dyn Context) {}
    /// New parameters while running (ROS `set_parameters`), already checked as parameter files
    /// are. The node takes them where that is safe (the plant and the controller: at the next
    /// episode request, never inside an episode). The default refuses: the node's keys are
    /// declared read-only.
    fn reconfigure(&mut self, _params: &params::ParamSet) -> Result<(), NodeError> {
        Err(NodeError::new(self.name(), "takes no parameter changes while running"))
    }
    /// A node that brings its own clock (the Qube bridge: the HIL card's hardware clock paces it)
    /// starts it here, once the executor runs, and calls `wake` whenever `on_tick` should run.
    /// Returns false if it has none (the default).
    fn start_own_clock(&mut self, _wake: TickWaker) -> bool {
        false
    }
}
