//! A live view of the graph without ROS 2: the viewer node serves every topic of the graph to
//! Foxglove (or any client of its WebSocket protocol, under the subprotocol names
//! `foxglove.websocket.v1`, `foxglove.sdk.v1` and `foxglove.sdk.v1.1`) through the `foxglove`
//! crate's server, behind a small front on the viewer's port that lets clients in under the old
//! name too ([`front`]).
//!
//! # What a client sees
//! Every topic the graph declares ([`furuta_runtime::topics::graph`], passed in by the launcher) is
//! advertised as soon as the server runs, with `encoding: cdr`, `schemaEncoding: ros2msg`, the
//! type name (`furuta_msgs/msg/QubeState`) and the same schema text the bags carry
//! ([`furuta_msgs::definition::schema_text`]); Foxglove decodes CDR and ros2msg itself. A topic that
//! is not in that list is advertised when its first message arrives. Log times are the graph's
//! clock (sim time in a composed run). Latched topics (transient local, as `/optimizer/pareto_front`
//! and `/robot_description`) keep their last message, sent to each client when it subscribes.
//!
//! # Never in the graph's way
//! The node runs on the executor's thread and does little there: for a topic no client
//! subscribes (and that is not latched) it only looks the topic up and reads that topic's
//! subscription count (kept by the server's listener); when the server thread's queue is full it
//! drops before encoding; otherwise it appends the CDR
//! payload to a batch, handed every [`BATCH_MESSAGES`] messages or [`BATCH_AGE`] to the server's
//! thread over a bounded queue ([`ViewerConfig::queue`] batches). When that queue is full the batch is
//! dropped and counted ([`ViewerStats::dropped`]), never waited for. The server thread (one tokio
//! current-thread runtime) hands each message to the foxglove server, which keeps a bounded
//! backlog per client and drops the oldest for a client that does not keep up. A client
//! connecting, lagging or vanishing changes nothing for the graph.
//!
//! # Network
//! The server binds 127.0.0.1 by default; `address: 0.0.0.0` serves a lab network (there is no
//! authentication: anyone who reaches the port sees the graph).

pub mod client;
pub mod front;

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context as FoxContext, PartialMetadata, RawChannel, Schema, WebSocketServer};
use furuta_msgs::{Message, definition};
use furuta_runtime::{ALL_TOPICS, Context, Durability, Interface, Node, NodeError, TopicSpec, topics};
use serde::Deserialize;
use tokio::sync::mpsc;
use tracing::{info, warn};

/// A batch goes to the server thread once it holds this many messages…
pub const BATCH_MESSAGES: usize = 64;
/// …or its first message is this old (checked when the next message arrives, and at shutdown).
pub const BATCH_AGE: Duration = Duration::from_millis(10);

/// The viewer's settings: the `viewer` section of the parameter files (`-p port:=8765`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewerConfig {
    /// TCP port of the WebSocket server (Foxglove's default is 8765; 0: any free port).
    pub port: u16,
    /// Address to bind: 127.0.0.1 (this machine only, the default) or 0.0.0.0 (every interface, for
    /// a lab network; no authentication).
    pub address: String,
    /// Batches queued to the server thread before new ones are dropped.
    pub queue: usize,
    /// Messages the foxglove server keeps per client before it drops the oldest.
    pub client_backlog: usize,
}

impl Default for ViewerConfig {
    fn default() -> Self {
        Self { port: 8765, address: "127.0.0.1".into(), queue: 64, client_backlog: 1024 }
    }
}

impl ViewerConfig {
    /// The address and port, checked.
    pub fn socket_addr(&self) -> Result<SocketAddr, ViewerError> {
        let ip: IpAddr = self.address.trim().parse().map_err(|_| {
            ViewerError::Config(format!(
                "viewer address `{}` is not an IP address (127.0.0.1, or 0.0.0.0 for every interface)",
                self.address
            ))
        })?;
        if self.queue == 0 || self.client_backlog == 0 {
            return Err(ViewerError::Config("viewer queue and client_backlog must be > 0".into()));
        }
        Ok(SocketAddr::new(ip, self.port))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// Bad settings.
    #[error("{0}")]
    Config(String),
    /// The port could not be bound (in use, or not allowed).
    #[error("viewer: cannot serve on {addr} (port {port}): {reason}")]
    Bind { addr: SocketAddr, port: u16, reason: String },
    /// The server thread could not start.
    #[error("viewer: {0}")]
    Start(String),
}

impl ViewerError {
    /// The user's input is at fault (a bad setting, a port in use), not the run.
    pub fn is_input(&self) -> bool {
        matches!(self, ViewerError::Config(_) | ViewerError::Bind { .. })
    }
}

/// Counters shared by the node and its server thread.
#[derive(Debug, Default)]
struct Counters {
    queued: AtomicU64,
    dropped: AtomicU64,
    handled: AtomicU64,
    sent: AtomicU64,
}

/// What the viewer did, so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ViewerStats {
    /// Messages of topics no client subscribed (and not latched): looked up, nothing more.
    pub skipped: u64,
    /// Messages handed to the server thread.
    pub queued: u64,
    /// Messages dropped because the server thread's queue was full.
    pub dropped: u64,
    /// Messages the server thread has taken from the queue.
    pub handled: u64,
    /// Messages the server thread gave the foxglove server (for at least one subscribed client).
    pub sent: u64,
}

/// One topic as the node knows it.
struct Topic {
    name: String,
    /// None: no schema for its type (not served).
    channel: Option<Arc<RawChannel>>,
    latched: bool,
    /// Client subscriptions of the channel (kept by the server's listener).
    wanted: Arc<AtomicU32>,
}

#[derive(Default)]
struct Batch {
    payloads: Vec<u8>,
    /// (channel, latched, log time, end of the payload in `payloads`)
    entries: Vec<(Arc<RawChannel>, bool, u64, usize)>,
    started: Option<Instant>,
}

/// Last message of each latched channel (channel id → log time, payload), for late subscribers.
type LatchedStore = Arc<Mutex<HashMap<u64, (u64, Vec<u8>)>>>;

/// The viewer node: subscribes every topic and serves it over the Foxglove WebSocket protocol.
pub struct ViewerNode {
    name: String,
    context: Arc<FoxContext>,
    topics: Vec<Topic>,
    batch: Batch,
    queue: Option<mpsc::Sender<Batch>>,
    thread: Option<JoinHandle<()>>,
    counters: Arc<Counters>,
    subscribers: Subscribers,
    skipped: u64,
    addr: SocketAddr,
}

impl std::fmt::Debug for ViewerNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewerNode").field("name", &self.name).field("addr", &self.addr).field("stats", &self.stats()).finish()
    }
}

/// Subscriptions per channel id, counted by the listener, read by the node with one relaxed load.
type Subscribers = Arc<Mutex<HashMap<u64, Arc<AtomicU32>>>>;

/// Counts the subscriptions of each channel, and sends each latched topic's last message to a
/// client that subscribes it.
struct Latch {
    store: LatchedStore,
    subscribers: Subscribers,
    context: std::sync::Weak<FoxContext>,
}

impl ServerListener for Latch {
    fn on_unsubscribe(&self, _client: Client, channel: ChannelView) {
        let subscribers = self.subscribers.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(count) = subscribers.get(&u64::from(channel.id())) {
            let _ = count.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1));
        }
    }

    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let id = u64::from(channel.id());
        if let Some(count) = self.subscribers.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).get(&id) {
            count.fetch_add(1, Ordering::Relaxed);
        }
        let store = self.store.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some((time, payload)) = store.get(&id)
            && let Some(context) = self.context.upgrade()
            && let Some(raw) = context.get_channel_by_topic(channel.topic())
        {
            // Under the lock, so a newer message the server thread logs cannot be overtaken.
            raw.log_with_meta_to_sink(payload, PartialMetadata::with_log_time(*time), client.sink_id());
        }
    }
}

impl ViewerNode {
    /// Binds the server (an error names the port) and advertises `topics`; the server thread runs
    /// until the node shuts down.
    pub fn start(name: &str, config: &ViewerConfig, topics: &[TopicSpec]) -> Result<Self, ViewerError> {
        let addr = config.socket_addr()?;
        let context = FoxContext::new();
        let store: LatchedStore = Arc::default();
        let subscribers: Subscribers = Arc::default();
        let counters = Arc::new(Counters::default());
        let (queue, batches) = mpsc::channel::<Batch>(config.queue);
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<SocketAddr, ViewerError>>(1);
        let server = context
            .websocket_server()
            .name(format!("furuta-mobo {name}"))
            // Reached only through the front on the viewer's port (module `front`).
            .bind("127.0.0.1", 0)
            .message_backlog_size(config.client_backlog)
            .listener(Arc::new(Latch { store: store.clone(), subscribers: subscribers.clone(), context: Arc::downgrade(&context) }));
        let thread_counters = counters.clone();
        let thread = std::thread::Builder::new()
            .name("viewer".into())
            .spawn(move || serve(server, addr, batches, store, thread_counters, ready_tx))
            .map_err(|e| ViewerError::Start(format!("cannot start the server thread: {e}")))?;
        let bound = match ready_rx.recv() {
            Ok(Ok(bound)) => bound,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(ViewerError::Start("the server thread stopped before it bound its port".into()));
            }
        };
        let mut node = Self {
            name: name.to_string(),
            context,
            topics: Vec::new(),
            batch: Batch::default(),
            queue: Some(queue),
            thread: Some(thread),
            counters,
            subscribers,
            skipped: 0,
            addr: bound,
        };
        for spec in topics {
            if spec.name != ALL_TOPICS {
                node.add_topic(&spec.name, spec.type_name, spec.qos.durability == Durability::TransientLocal);
            }
        }
        info!(node = name, "Foxglove WebSocket on ws://{bound} ({} topics advertised)", node.topics.len());
        Ok(node)
    }

    /// The address the server listens on (the actual port when the config asked for 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stats(&self) -> ViewerStats {
        ViewerStats {
            skipped: self.skipped,
            queued: self.counters.queued.load(Ordering::Relaxed),
            dropped: self.counters.dropped.load(Ordering::Relaxed),
            handled: self.counters.handled.load(Ordering::Relaxed),
            sent: self.counters.sent.load(Ordering::Relaxed),
        }
    }

    fn add_topic(&mut self, topic: &str, type_name: &str, latched: bool) -> usize {
        // Held until the count is registered: a client that subscribes the moment the channel is
        // advertised waits for it, and is counted.
        let mut subscribers = self.subscribers.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let wanted = Arc::new(AtomicU32::new(0));
        let channel = match definition::schema_text(type_name) {
            Ok(schema) => ChannelBuilder::new(topic)
                .context(&self.context)
                .message_encoding("cdr")
                .schema(Schema::new(type_name, "ros2msg", schema.into_bytes()))
                .build_raw()
                .map_err(|e| warn!(node = %self.name, topic, "not served: {e}"))
                .ok(),
            Err(e) => {
                warn!(node = %self.name, topic, "not served: {e}");
                None
            }
        };
        if let Some(channel) = &channel {
            subscribers.insert(u64::from(channel.id()), wanted.clone());
        }
        drop(subscribers);
        self.topics.push(Topic { name: topic.to_string(), channel, latched, wanted });
        self.topics.len() - 1
    }

    /// Append one message to the batch, if anybody may want it.
    fn take(&mut self, topic: &str, message: &Message, now_ns: u64) -> Result<(), String> {
        let index = match self.topics.iter().position(|t| t.name == topic) {
            Some(i) => i,
            None => {
                // A rig's latched topics too (`/rig2/robot_description`).
                let latched = topics::graph().iter().any(|t| topic.ends_with(&t.name) && t.qos.durability == Durability::TransientLocal);
                self.add_topic(topic, message.type_name(), latched)
            }
        };
        let Topic { channel: Some(channel), latched, wanted, .. } = &self.topics[index] else { return Ok(()) };
        if !*latched && wanted.load(Ordering::Relaxed) == 0 {
            self.skipped += 1;
            return Ok(());
        }
        // The server thread is behind (its queue full): drop before encoding anything (but a
        // latched message, kept for the next batch).
        if !*latched && self.batch.entries.is_empty() && self.queue.as_ref().is_some_and(|q| q.capacity() == 0) {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        }
        let start = self.batch.payloads.len();
        if let Err(e) = message.append_cdr(&mut self.batch.payloads) {
            self.batch.payloads.truncate(start);
            return Err(e.to_string());
        }
        self.batch.entries.push((channel.clone(), *latched, now_ns, self.batch.payloads.len()));
        let started = *self.batch.started.get_or_insert_with(Instant::now);
        if self.batch.entries.len() >= BATCH_MESSAGES || *latched || started.elapsed() >= BATCH_AGE {
            self.send_batch();
        }
        Ok(())
    }

    /// Hand the batch to the server thread, or drop it if its queue is full.
    fn send_batch(&mut self) {
        if self.batch.entries.is_empty() {
            return;
        }
        let batch = std::mem::take(&mut self.batch);
        let count = batch.entries.len() as u64;
        let Some(queue) = &self.queue else { return };
        match queue.try_send(batch) {
            Ok(()) => {
                self.counters.queued.fetch_add(count, Ordering::Relaxed);
            }
            Err(mpsc::error::TrySendError::Full(batch) | mpsc::error::TrySendError::Closed(batch)) => {
                // A latched message (one per evaluation at most) is never dropped: it stays for the
                // next batch, so late subscribers get the newest one; the rest is dropped, counted.
                let mut start = 0;
                for (channel, latched, time, end) in batch.entries {
                    if latched {
                        self.batch.payloads.extend_from_slice(&batch.payloads[start..end]);
                        self.batch.entries.push((channel, true, time, self.batch.payloads.len()));
                        self.batch.started.get_or_insert(batch.started.unwrap_or_else(Instant::now));
                    } else {
                        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    start = end;
                }
            }
        }
    }

    /// Send what is batched, stop the server and its thread; idempotent.
    pub fn finish(&mut self) -> ViewerStats {
        self.send_batch();
        // Latched messages kept back by a full queue: wait for room (the server thread drains it).
        if let Some(queue) = self.queue.as_ref().filter(|_| !self.batch.entries.is_empty()) {
            let count = self.batch.entries.len() as u64;
            if queue.blocking_send(std::mem::take(&mut self.batch)).is_ok() {
                self.counters.queued.fetch_add(count, Ordering::Relaxed);
            }
        }
        self.queue = None; // the server thread stops when the queue closes
        if let Some(thread) = self.thread.take()
            && thread.join().is_err()
        {
            warn!(node = %self.name, "the viewer's server thread panicked");
        }
        self.stats()
    }
}

impl Drop for ViewerNode {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The server thread: bind, report, then log every batch until the queue closes.
fn serve(
    server: WebSocketServer,
    addr: SocketAddr,
    mut batches: mpsc::Receiver<Batch>,
    store: LatchedStore,
    counters: Arc<Counters>,
    ready: std::sync::mpsc::SyncSender<Result<SocketAddr, ViewerError>>,
) {
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            let _ = ready.send(Err(ViewerError::Start(format!("tokio runtime: {e}"))));
            return;
        }
    };
    runtime.block_on(async move {
        let (listener, bound) = match tokio::net::TcpListener::bind(addr).await.and_then(|l| Ok((l.local_addr()?, l))) {
            Ok((bound, listener)) => (listener, bound),
            Err(e) => {
                let _ = ready.send(Err(ViewerError::Bind { addr, port: addr.port(), reason: e.to_string() }));
                return;
            }
        };
        let handle = match server.start().await {
            Ok(handle) => handle,
            Err(e) => {
                let _ = ready.send(Err(ViewerError::Start(format!("the foxglove server on a loopback port: {e}"))));
                return;
            }
        };
        let (stop_front, stop) = tokio::sync::oneshot::channel();
        let front = tokio::spawn(front::serve(listener, SocketAddr::from(([127, 0, 0, 1], handle.port())), stop));
        let _ = ready.send(Ok(bound));
        while let Some(batch) = batches.recv().await {
            let mut start = 0;
            for (channel, latched, time, end) in &batch.entries {
                let payload = &batch.payloads[start..*end];
                start = *end;
                let meta = PartialMetadata::with_log_time(*time);
                if *latched {
                    let mut store = store.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                    store.insert(u64::from(channel.id()), (*time, payload.to_vec()));
                    channel.log_with_meta(payload, meta);
                } else {
                    channel.log_with_meta(payload, meta);
                }
                counters.handled.fetch_add(1, Ordering::Relaxed);
                if channel.has_sinks() {
                    counters.sent.fetch_add(1, Ordering::Relaxed);
                }
            }
            // Let the server's tasks write to the clients between batches.
            tokio::task::yield_now().await;
        }
        handle.stop().wait().await;
        // The server has sent its close to every relay: let them pass it on.
        let _ = stop_front.send(());
        let _ = front.await;
    });
}

impl Node for ViewerNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface { publishes: vec![], subscribes: vec![TopicSpec::new(ALL_TOPICS, "*", topics::DEFAULT)] }
    }

    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.take(topic, message, ctx.now_ns()).map_err(|e| NodeError::new(&self.name, format!("{topic}: {e}")))
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        let stats = self.finish();
        info!(node = %self.name, skipped = stats.skipped, queued = stats.queued, sent = stats.sent, dropped = stats.dropped, "viewer stopped");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_msgs::{ParetoFront, ParetoPoint, QubeState, RosMessage};
    use furuta_runtime::Probe;

    fn loopback() -> ViewerConfig {
        ViewerConfig { port: 0, ..ViewerConfig::default() }
    }

    fn front(n: u32) -> ParetoFront {
        ParetoFront {
            iteration: n,
            hypervolume: 0.25 * n as f64,
            objective_names: vec!["performance".into(), "gain_margin".into()],
            points: vec![ParetoPoint {
                candidate_id: n,
                gains: [1.0, 2.0, 3.0, 4.0],
                objectives: vec![0.5, -(n as f64)],
                on_front: true,
                outlier: false,
            }],
            elbow_candidate_id: n,
        }
    }

    fn state(step: u32) -> Message {
        QubeState { episode_id: 7, step, alpha: step as f64 * 0.25, beta: -0.5, ..Default::default() }.into()
    }

    #[test]
    fn shipped_config_is_the_default() {
        let mut params = furuta_runtime::params::ParamSet::new();
        params.add_yaml(include_str!("../../../config/viewer.yaml"), "config/viewer.yaml").unwrap();
        let cfg: ViewerConfig = params.node("viewer").unwrap();
        assert_eq!(cfg, ViewerConfig::default());
        assert_eq!(cfg.socket_addr().unwrap().to_string(), "127.0.0.1:8765");
        let bad = ViewerConfig { address: "lab".into(), ..ViewerConfig::default() };
        assert!(bad.socket_addr().unwrap_err().is_input());
    }

    /// Every graph topic is advertised before any message; a latched topic's last message reaches a
    /// client that subscribes later; a topic nobody subscribes costs no queued message.
    #[test]
    fn latched_topic_reaches_a_late_subscriber_and_unsubscribed_topics_queue_nothing() {
        let mut viewer = ViewerNode::start("viewer", &loopback(), &topics::graph()).unwrap();
        let mut probe = Probe { now: 42, ..Default::default() };
        for step in 0..100 {
            viewer.on_message(topics::STATE, &state(step), &mut probe).unwrap();
        }
        viewer.on_message(topics::PARETO_FRONT, &front(1).into(), &mut probe).unwrap();
        probe.now = 43;
        viewer.on_message(topics::PARETO_FRONT, &front(2).into(), &mut probe).unwrap();
        assert_eq!(viewer.stats().queued, 2, "only the latched topic is queued without subscribers");

        let mut client = client::Client::connect(viewer.local_addr(), Duration::from_secs(60)).unwrap();
        let pareto = client.wait_for_channel(topics::PARETO_FRONT, Duration::from_secs(60)).unwrap();
        let advertised: Vec<String> = client.channels().iter().map(|c| c.topic.clone()).collect();
        for spec in topics::graph() {
            assert!(advertised.contains(&spec.name), "{} not in {advertised:?}", spec.name);
        }
        assert_eq!((pareto.schema_name.as_str(), pareto.encoding.as_str()), (ParetoFront::TYPE_NAME, "cdr"));
        assert_eq!(pareto.schema, ParetoFront::schema_text());
        // Wait until the server thread has taken in the queued fronts, then subscribe.
        let t0 = Instant::now();
        while viewer.stats().handled < 2 {
            assert!(t0.elapsed() < Duration::from_secs(120), "{:?}", viewer.stats());
            std::thread::sleep(Duration::from_millis(5));
        }
        client.subscribe(&[(9, pareto.id)]).unwrap();
        let frame = client.next_frame(Duration::from_secs(60)).unwrap().expect("the latched front");
        assert_eq!(frame.subscription, 9);
        assert_eq!(frame.log_time, 43);
        assert_eq!(ParetoFront::from_cdr(&frame.payload).unwrap(), front(2), "the last one");
        assert!(client.next_frame(Duration::from_millis(200)).unwrap().is_none(), "only the last one");

        // Now subscribed to the state too: states are queued and arrive, decoded, in order.
        let state_channel = client.wait_for_channel(topics::STATE, Duration::from_secs(1)).unwrap();
        client.subscribe(&[(10, state_channel.id)]).unwrap();
        let t0 = Instant::now();
        while !viewer.topics.iter().any(|t| t.name == topics::STATE && t.wanted.load(Ordering::Relaxed) > 0) {
            assert!(t0.elapsed() < Duration::from_secs(120), "subscription never reached the channel");
            std::thread::sleep(Duration::from_millis(5));
        }
        for step in 0..200 {
            viewer.on_message(topics::STATE, &state(step), &mut probe).unwrap();
        }
        viewer.send_batch();
        for step in 0..200 {
            let frame = client.next_frame(Duration::from_secs(60)).unwrap().expect("a state");
            assert_eq!(frame.subscription, 10);
            assert_eq!(Message::from_cdr(QubeState::TYPE_NAME, &frame.payload).unwrap(), state(step));
        }
        let stats = viewer.finish();
        assert_eq!((stats.skipped, stats.queued, stats.dropped), (100, 202, 0), "{stats:?}");
    }

    /// Each name Foxglove clients offer is answered with the one offered (the old
    /// `foxglove.websocket.v1` through the front, the SDK's by the crate itself), and a client that
    /// offered the old name alone gets the same advertisements and messages; an unknown name is
    /// refused with the crate's 400.
    #[test]
    fn every_foxglove_subprotocol_name_is_answered_as_offered() {
        let mut viewer = ViewerNode::start("viewer", &loopback(), &topics::graph()).unwrap();
        let mut probe = Probe { now: 7, ..Default::default() };
        viewer.on_message(topics::PARETO_FRONT, &front(3).into(), &mut probe).unwrap();
        let addr = viewer.local_addr();
        for (offered, chosen) in [
            (&["foxglove.websocket.v1"][..], "foxglove.websocket.v1"),
            (&["foxglove.sdk.v1"], "foxglove.sdk.v1"),
            (&["foxglove.sdk.v1.1"], "foxglove.sdk.v1.1"),
            (&["foxglove.sdk.v1", "foxglove.sdk.v1.1"], "foxglove.sdk.v1.1"),
            (&["foxglove.websocket.v1", "foxglove.sdk.v1"], "foxglove.sdk.v1"),
        ] {
            let (_, got) = client::Client::connect_offering(addr, Duration::from_secs(60), offered).unwrap();
            assert_eq!(got, chosen, "offered {offered:?}");
        }
        let err = client::Client::connect_offering(addr, Duration::from_secs(60), &["foxglove.websocket.v2"]).unwrap_err();
        assert!(err.to_string().contains("400"), "{err}");

        let (mut old, _) = client::Client::connect_offering(addr, Duration::from_secs(60), &["foxglove.websocket.v1"]).unwrap();
        let pareto = old.wait_for_channel(topics::PARETO_FRONT, Duration::from_secs(60)).unwrap();
        assert_eq!(pareto.schema, ParetoFront::schema_text());
        let t0 = Instant::now();
        while viewer.stats().handled < 1 {
            assert!(t0.elapsed() < Duration::from_secs(120), "{:?}", viewer.stats());
            std::thread::sleep(Duration::from_millis(5));
        }
        old.subscribe(&[(4, pareto.id)]).unwrap();
        let frame = old.next_frame(Duration::from_secs(60)).unwrap().expect("the latched front");
        assert_eq!((frame.subscription, frame.log_time), (4, 7));
        assert_eq!(ParetoFront::from_cdr(&frame.payload).unwrap(), front(3));
        viewer.finish();
        assert!(std::net::TcpStream::connect(addr).is_err(), "the port is closed with the node");
    }

    /// A viewer with a client subscribed to `/qube/state`, once the subscription has reached it.
    fn subscribed_to_states(cfg: &ViewerConfig) -> (ViewerNode, client::Client) {
        let viewer = ViewerNode::start("viewer", cfg, &topics::graph()).unwrap();
        let mut client = client::Client::connect(viewer.local_addr(), Duration::from_secs(60)).unwrap();
        let channel = client.wait_for_channel(topics::STATE, Duration::from_secs(60)).unwrap();
        client.subscribe(&[(1, channel.id)]).unwrap();
        let t0 = Instant::now();
        while !viewer.topics.iter().any(|t| t.name == topics::STATE && t.wanted.load(Ordering::Relaxed) > 0) {
            assert!(t0.elapsed() < Duration::from_secs(120), "subscription never reached the channel");
            std::thread::sleep(Duration::from_millis(5));
        }
        (viewer, client)
    }

    /// A client that vanishes, and a queue too short for a burst, change nothing for the graph: every
    /// message is either queued or counted as dropped, none waits, and the node stops cleanly.
    #[test]
    fn a_vanishing_client_and_a_full_queue_never_hold_the_graph_back() {
        let cfg = ViewerConfig { queue: 1, client_backlog: 4, ..loopback() };
        let (mut viewer, mut client) = subscribed_to_states(&cfg);
        let mut probe = Probe::default();
        let n = 200_000u32;
        let t0 = Instant::now();
        for step in 0..n {
            viewer.on_message(topics::STATE, &state(step), &mut probe).unwrap();
            if step == n / 2 {
                drop(std::mem::replace(&mut client, client::Client::connect(viewer.local_addr(), Duration::from_secs(60)).unwrap()));
            }
        }
        let elapsed = t0.elapsed();
        drop(client);
        let stats = viewer.finish();
        assert_eq!(stats.skipped + stats.queued + stats.dropped, n as u64, "{stats:?}");
        assert!(stats.queued > 0, "{stats:?}");
        // Its speed is measured by `furuta bench viewer`, not asserted here.
        eprintln!("{n} states in {elapsed:?}: {stats:?}");
    }

    /// A latched message is never dropped, even when the queue is full and every other message is:
    /// a client that subscribes after the burst gets the newest front.
    #[test]
    fn a_full_queue_never_drops_a_latched_message() {
        let cfg = ViewerConfig { queue: 1, ..loopback() };
        let (mut viewer, _client) = subscribed_to_states(&cfg); // the client stays subscribed to the end
        let mut probe = Probe::default();
        for step in 0..100_000u32 {
            viewer.on_message(topics::STATE, &state(step), &mut probe).unwrap();
            if step % 10_000 == 9_999 {
                probe.now = step as u64;
                viewer.on_message(topics::PARETO_FRONT, &front(step / 10_000).into(), &mut probe).unwrap();
            }
        }
        viewer.send_batch();
        let t0 = Instant::now();
        while viewer.stats().handled < viewer.stats().queued || !viewer.batch.entries.is_empty() {
            assert!(t0.elapsed() < Duration::from_secs(120), "{:?}", viewer.stats());
            viewer.send_batch();
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut late = client::Client::connect(viewer.local_addr(), Duration::from_secs(60)).unwrap();
        let pareto = late.wait_for_channel(topics::PARETO_FRONT, Duration::from_secs(60)).unwrap();
        late.subscribe(&[(2, pareto.id)]).unwrap();
        let frame = late.next_frame(Duration::from_secs(60)).unwrap().expect("the latched front");
        assert_eq!(ParetoFront::from_cdr(&frame.payload).unwrap(), front(9), "the newest front");
        let stats = viewer.finish();
        assert!(stats.dropped > 0, "the burst overflowed the queue: {stats:?}");
        assert_eq!(stats.skipped + stats.queued + stats.dropped, 100_010, "{stats:?}");
    }
}
