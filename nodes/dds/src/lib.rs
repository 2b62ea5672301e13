//! The distributed executor of furuta-mobo: any set of [`Node`](furuta_runtime::Node)s in one
//! process, talking DDS to the rest of the graph through ros2-client 0.12 / RustDDS 0.15, so the
//! graph can be split across processes (or machines) and other ROS 2 tools (Cyclone DDS,
//! `rmw_cyclonedds`) can join.
//!
//! # Names and types
//! A topic `/qube/state` is the DDS topic `rt/qube/state`; a type `furuta_msgs/msg/QubeState` is
//! `furuta_msgs::msg::dds_::QubeState_`. Payloads are the serde/CDR (XCDR1, final, no key) form of
//! `furuta-msgs`, one typed `Publisher<T>` / `Subscription<T>` per topic per process.
//! Remapping (`DdsOptions::remap`) renames a node's topics before they reach DDS. The namespace
//! only changes node names: the graph's topic names are absolute.
//!
//! # Routing
//! Each process has one participant with, per topic, one writer if a local node publishes it,
//! and one reader per subscribing local node (as ROS 2 has a subscription per node) if no local
//! node publishes it. A publication is written to DDS **and** queued for the local subscribers,
//! which the executor routes in-process in publication order, like the composed executor. A topic
//! published in the process is therefore not read from DDS: in the graph each topic has one
//! publishing node (a second publisher of it elsewhere would not be heard by this process).
//! Samples of the participant itself (RustDDS loops them back) are dropped by GUID prefix, so
//! nothing is delivered twice. The readers of one topic are read together, so the nodes that
//! subscribe it all get a sample in the same round.
//!
//! # Ordering
//! DDS orders samples per writer, not across topics, and RustDDS sends the samples of two writers
//! in batches (its event loop serves each ready writer's whole backlog in turn), so a process
//! that hears `/qube/state` and `/qube/command` from a lockstep loop elsewhere typically receives
//! states k…k+n before commands k…k+n. For a node that subscribes **both** loop topics (the
//! evaluator, a tap) the executor restores the composed order exactly, from the messages
//! themselves: within an episode, state k is delivered only after command k−1, and command k only
//! after state k (arrival order otherwise; messages of other episodes and other topics are not
//! held). A loop message still waiting after 1 s (a sample lost in realtime mode) is delivered
//! anyway, with a warning and [`DdsStats::pairing_timeouts`]. No other cross-topic order is
//! promised — as in ROS 2. In particular the controller hears `/episode/request` and
//! `/qube/state` from different processes when the evaluator runs apart from the plant: DDS cannot
//! order those, so put the plant and controller in one process (as `furuta node
//! plant+controller`) or accept that, rarely, state 0 may beat its request (answered with 0 V).
//!
//! # QoS
//! See [`qos`]: the declared reliability, durability and depth map one to one, except that
//! reliable readers keep at least 8192 samples so that a subscriber that is descheduled never
//! loses a sample (RustDDS trims unread samples to the reader's depth).
//!
//! # Readiness
//! Discovery takes 0.1–0.4 s and a volatile sample written before a peer matched is lost to it,
//! so a node that starts a conversation must not speak first. The executor calls no node's
//! `on_start` (so nothing is published) until every condition of [`DdsOptions::ready`] holds —
//! at least N remote endpoints in the participant's discovery database, plus the local nodes that
//! declare the other side, on a topic — and then waits [`DdsOptions::settle`] (100 ms) more for the other direction of
//! discovery (the peer's writers matching our readers), which a participant cannot observe.
//! After [`DdsOptions::ready_timeout`] it fails with [`DdsError::NotReady`], naming what is
//! missing. [`Ready::evaluator`] is the evaluator's rule: `/episode/request` heard by two
//! subscriptions (plant and controller) and a publisher each for `/qube/state` and
//! `/qube/command`. The plant and the controller only react, so they need none. Samples that
//! arrive meanwhile are kept and delivered once the nodes have started.
//!
//! # Time
//! [`furuta_runtime::Context::now_ns`] is the system clock, or with `use_sim_time` the newest
//! `rosgraph_msgs/msg/Clock` on `/clock` seen by the process (ros2-client's own `/clock` reader,
//! typed `builtin_interfaces/Time`, is not used for it).
//!
//! # Errors and shutdown
//! A sample that does not decode as its topic's type is logged and dropped (RustDDS moves past
//! it); a node error is logged and the message dropped; the run goes on. The run stops when a node
//! calls `request_shutdown` (once the queue is empty), on SIGINT/SIGTERM (with
//! `handle_signals`), on [`StopHandle::stop`] or after `max_duration`. Whatever stops it, even a
//! readiness failure, every node's `on_shutdown` is called (the plant and controller switch the
//! motor off); what they publish then is routed and written, and the participant is kept for
//! [`DdsOptions::linger`] so the last samples leave the process. Signals are handled as a mio
//! event on the executor thread, so `on_shutdown` never runs concurrently with a node.
//!
//! # Spinner, parameters
//! Every node has a ros2-client Spinner, all of them on one thread of their own, serving the
//! node's parameter services ([`params`]): `ros2 param` lists, describes, gets and sets the config
//! keys. A set accepted there reaches the executor thread through a channel and its waker, and the
//! node takes it in `reconfigure`, between messages. The Spinners take the participant's status
//! events (the channel has one receiver side), which is why readiness reads the discovery
//! database.
//!
//! # Network
//! [`DiscoveryRange::Localhost`] (the default, and what every test uses) restricts the participant
//! to 127.0.0.1 (`with_only_networks`); [`DdsOptions::from_env`] reads `ROS_DOMAIN_ID`,
//! `ROS_AUTOMATIC_DISCOVERY_RANGE` and `ROS_LOCALHOST_ONLY`, and the `ROS_SECURITY_*` variables
//! that secure the participant with a keystore's enclave ([`security`], [`keystore`]).

pub mod bench;
mod executor;
pub mod keystore;
pub mod launch;
mod options;
pub mod params;
pub mod player;
pub mod qos;
pub mod rosargs;
pub mod rosout;
pub mod security;
mod transport;

pub use executor::{DdsExecutor, DdsStats, StopHandle, run_nodes};
pub use options::{DdsOptions, DiscoveryRange, Ready};

/// What went wrong in a distributed run.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    /// Bad input: arguments, environment, names.
    #[error("{0}")]
    Usage(String),
    /// Two nodes disagree on a topic.
    #[error("graph: {0}")]
    Graph(#[from] furuta_runtime::NodeError),
    /// DDS entities could not be created.
    #[error("DDS: {0}")]
    Setup(String),
    /// The readiness conditions did not hold in time.
    #[error("peers not found after {waited:?}: {missing} (are the other nodes running, on the same ROS_DOMAIN_ID?)")]
    NotReady { waited: std::time::Duration, missing: String },
}
