//! The composed executor: every node in one process, messages routed in-process in publication
//! order (one FIFO queue, subscribers in the order they were added). Nothing depends on wall time,
//! so the same nodes with the same inputs produce the same messages, bit for bit.

use std::collections::{HashMap, VecDeque};

use furuta_msgs::{Clock, Message};
use tracing::warn;

use crate::{Context, Interface, Node, NodeError, Qos, TopicSpec, topics};

/// Subscribing to this name delivers every topic of the graph (the recorder does).
pub const ALL_TOPICS: &str = "*";

struct Slot {
    node: Box<dyn Node>,
    name: String,
    /// The node's name for a topic → the graph's topic index.
    publishes: HashMap<String, usize>,
}

struct Topic {
    name: String,
    type_name: &'static str,
    /// The QoS of the first declaration (the recorder writes it as `offered_qos_profiles`).
    qos: Qos,
    /// (node index, the node's own name for the topic).
    subscribers: Vec<(usize, String)>,
}

/// Counters of one run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunStats {
    pub published: u64,
    pub delivered: u64,
    pub node_errors: u64,
    pub dropped_undeclared: u64,
}

/// The executor's mutable state apart from the nodes, so a node can be called while topics are read.
#[derive(Default)]
struct Bus {
    queue: VecDeque<(usize, Message)>,
    sim_time_ns: u64,
    stats: RunStats,
    shutdown: bool,
}

/// One process, all nodes, lockstep with sim time.
pub struct ComposedExecutor {
    slots: Vec<Slot>,
    topics: Vec<Topic>,
    topic_index: HashMap<String, usize>,
    wildcard: Vec<usize>,
    bus: Bus,
    started: bool,
}

impl std::fmt::Debug for ComposedExecutor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.slots.iter().map(|s| s.name.as_str()).collect();
        f.debug_struct("ComposedExecutor").field("nodes", &names).field("stats", &self.bus.stats).finish()
    }
}

/// The context a node sees while the composed executor calls it.
struct Outbox<'a> {
    node: &'a str,
    publishes: &'a HashMap<String, usize>,
    topics: &'a [Topic],
    bus: &'a mut Bus,
}

impl Context for Outbox<'_> {
    fn publish(&mut self, topic: &str, message: Message) {
        match self.publishes.get(topic) {
            Some(&index) if self.topics[index].type_name == message.type_name() => {
                self.bus.stats.published += 1;
                self.bus.queue.push_back((index, message));
            }
            Some(&index) => {
                self.bus.stats.dropped_undeclared += 1;
                warn!(node = self.node, topic, "published {} on a {} topic: dropped", message.type_name(), self.topics[index].type_name);
            }
            None => {
                self.bus.stats.dropped_undeclared += 1;
                warn!(node = self.node, topic, "published on an undeclared topic: dropped");
            }
        }
    }

    fn now_ns(&self) -> u64 {
        self.bus.sim_time_ns
    }

    fn request_shutdown(&mut self) {
        self.bus.shutdown = true;
    }
}

impl Default for ComposedExecutor {
    fn default() -> Self {
        Self::new()
    }
}

/// What the executor calls a node for.
enum Call<'a> {
    Start,
    Message(&'a str, &'a Message),
    Shutdown,
}

fn call(slot: &mut Slot, topics: &[Topic], bus: &mut Bus, what: Call<'_>) {
    let Slot { node, publishes, name } = slot;
    let mut outbox = Outbox { node: name, publishes, topics, bus };
    let result = match what {
        Call::Start => node.on_start(&mut outbox),
        Call::Message(topic, message) => {
            outbox.bus.stats.delivered += 1;
            node.on_message(topic, message, &mut outbox)
        }
        Call::Shutdown => {
            node.on_shutdown(&mut outbox);
            Ok(())
        }
    };
    if let Err(error) = result {
        bus.stats.node_errors += 1;
        warn!(%error, "message dropped");
    }
}

impl ComposedExecutor {
    pub fn new() -> Self {
        Self {
            slots: Vec::new(),
            topics: Vec::new(),
            topic_index: HashMap::new(),
            wildcard: Vec::new(),
            bus: Bus::default(),
            started: false,
        }
    }

    /// Add a node; `remap` maps the node's topic names to the graph's (`-r from:=to`).
    /// Fails when two nodes disagree on a topic's type.
    pub fn add(&mut self, node: Box<dyn Node>, remap: &HashMap<String, String>) -> Result<(), NodeError> {
        let node_index = self.slots.len();
        let name = node.name().to_string();
        let Interface { publishes, subscribes } = node.interface();
        let mut published = HashMap::new();
        for spec in publishes {
            let actual = remap.get(&spec.name).cloned().unwrap_or_else(|| spec.name.clone());
            let index = self.topic(&name, &actual, spec.type_name, spec.qos)?;
            published.insert(spec.name, index);
        }
        for spec in subscribes {
            if spec.name == ALL_TOPICS {
                self.wildcard.push(node_index);
                continue;
            }
            let actual = remap.get(&spec.name).cloned().unwrap_or_else(|| spec.name.clone());
            let index = self.topic(&name, &actual, spec.type_name, spec.qos)?;
            self.topics[index].subscribers.push((node_index, spec.name));
        }
        self.slots.push(Slot { node, publishes: published, name });
        Ok(())
    }

    fn topic(&mut self, node: &str, name: &str, type_name: &'static str, qos: Qos) -> Result<usize, NodeError> {
        if let Some(&index) = self.topic_index.get(name) {
            let known = self.topics[index].type_name;
            if known != type_name {
                return Err(NodeError::new(node, format!("topic {name} has type {known}, node declares {type_name}")));
            }
            return Ok(index);
        }
        self.topics.push(Topic { name: name.to_string(), type_name, qos, subscribers: Vec::new() });
        self.topic_index.insert(name.to_string(), self.topics.len() - 1);
        Ok(self.topics.len() - 1)
    }

    /// The graph's topics with their types and QoS, in the order they were declared.
    pub fn topics(&self) -> Vec<TopicSpec> {
        self.topics.iter().map(|t| TopicSpec::new(&t.name, t.type_name, t.qos)).collect()
    }

    /// Sim time: the furthest `/clock` (of any rig) routed so far.
    pub fn sim_time_ns(&self) -> u64 {
        self.bus.sim_time_ns
    }

    pub fn stats(&self) -> RunStats {
        self.bus.stats
    }

    /// Start every node (once), then route until no message is left or a node asks to stop.
    /// `max_messages` bounds a run that would not end by itself.
    pub fn run(&mut self, max_messages: Option<u64>) -> RunStats {
        if !self.started {
            self.started = true;
            for slot in &mut self.slots {
                call(slot, &self.topics, &mut self.bus, Call::Start);
            }
        }
        let limit = max_messages.map(|m| self.bus.stats.published + m);
        while let Some((topic_index, message)) = self.bus.queue.pop_front() {
            let topic = &self.topics[topic_index];
            // Each rig's plant has its own clock (`/clock`, `/rig2/clock`): the graph's time is the
            // furthest of them, so it never goes back.
            if let Message::Clock(Clock { clock }) = &message
                && topic.name.ends_with(topics::CLOCK)
            {
                self.bus.sim_time_ns = self.bus.sim_time_ns.max(clock.as_nanos().max(0) as u64);
            }
            for (node_index, local) in &topic.subscribers {
                call(&mut self.slots[*node_index], &self.topics, &mut self.bus, Call::Message(local, &message));
            }
            for &node_index in &self.wildcard {
                call(&mut self.slots[node_index], &self.topics, &mut self.bus, Call::Message(&topic.name, &message));
            }
            if self.bus.shutdown && self.bus.queue.is_empty() {
                break;
            }
            if limit.is_some_and(|l| self.bus.stats.published >= l) {
                break;
            }
        }
        self.bus.stats
    }

    /// Call `on_shutdown` on every node and route what they publish then (e.g. a final 0 V).
    pub fn shutdown(&mut self) -> RunStats {
        for slot in &mut self.slots {
            call(slot, &self.topics, &mut self.bus, Call::Shutdown);
        }
        self.bus.shutdown = false;
        self.run(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics;
    use furuta_msgs::{QubeCommand, QubeState, Time};

    /// Answers every state with a command, like a controller.
    struct Echo;
    impl Node for Echo {
        fn name(&self) -> &str {
            "echo"
        }
        fn interface(&self) -> Interface {
            Interface {
                publishes: vec![TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP)],
                subscribes: vec![TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP)],
            }
        }
        fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
            let Message::QubeState(s) = message else { return Err(NodeError::new("echo", "wrong type")) };
            ctx.publish(topics::COMMAND, QubeCommand { stamp: s.stamp, episode_id: s.episode_id, step: s.step, voltage: s.alpha }.into());
            Ok(())
        }
    }

    /// Sends N states, one per command received (lockstep), then stops.
    struct Source {
        left: u32,
        seen: Vec<u32>,
    }
    impl Node for Source {
        fn name(&self) -> &str {
            "source"
        }
        fn interface(&self) -> Interface {
            Interface {
                publishes: vec![
                    TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
                    TopicSpec::new(topics::CLOCK, "rosgraph_msgs/msg/Clock", topics::CLOCK_QOS),
                ],
                subscribes: vec![TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP)],
            }
        }
        fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
            ctx.publish(topics::STATE, QubeState { step: 0, alpha: 0.0, ..Default::default() }.into());
            Ok(())
        }
        fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
            let Message::QubeCommand(c) = message else { return Ok(()) };
            self.seen.push(c.step);
            self.left -= 1;
            if self.left == 0 {
                ctx.request_shutdown();
                return Ok(());
            }
            let step = c.step + 1;
            ctx.publish(topics::CLOCK, Clock { clock: Time::from_nanos(step as u64 * 2_000_000) }.into());
            ctx.publish(topics::STATE, QubeState { step, alpha: step as f64, ..Default::default() }.into());
            // A wrong-typed publication is dropped, not routed.
            ctx.publish(topics::STATE, Clock::default().into());
            Ok(())
        }
    }

    #[test]
    fn lockstep_round_trips_in_order() {
        let mut exec = ComposedExecutor::new();
        exec.add(Box::new(Source { left: 5, seen: vec![] }), &HashMap::new()).unwrap();
        exec.add(Box::new(Echo), &HashMap::new()).unwrap();
        let stats = exec.run(None);
        // 5 states, 5 commands, 4 clocks.
        assert_eq!(stats.published, 14);
        assert_eq!(stats.dropped_undeclared, 4);
        assert_eq!(exec.sim_time_ns(), 8_000_000);
    }

    #[test]
    fn remapping_disconnects_and_type_clash_is_refused() {
        let mut exec = ComposedExecutor::new();
        exec.add(Box::new(Source { left: 5, seen: vec![] }), &HashMap::new()).unwrap();
        let remap = HashMap::from([(topics::STATE.to_string(), "/other".to_string())]);
        exec.add(Box::new(Echo), &remap).unwrap();
        assert_eq!(exec.run(None).published, 1, "nobody answers the first state");

        let mut exec = ComposedExecutor::new();
        exec.add(Box::new(Echo), &HashMap::new()).unwrap();
        let clash = HashMap::from([(topics::CLOCK.to_string(), topics::STATE.to_string())]);
        let err = exec.add(Box::new(Source { left: 1, seen: vec![] }), &clash).unwrap_err();
        assert!(err.to_string().contains("/qube/state has type furuta_msgs/msg/QubeState"), "{err}");
    }
}
