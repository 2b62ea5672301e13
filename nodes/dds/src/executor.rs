//! The distributed executor: nodes of one process on a DDS participant (see the crate docs).

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use furuta_msgs::{Clock, Message, RosMessage};
use furuta_runtime::params::ParamSet;
use furuta_runtime::ticker::Ticker;
use furuta_runtime::{ALL_TOPICS, Context, Interface, Node, NodeError, Qos, topics};
use mio::{Events, Interest, Poll, Token, Waker};
use ros2_client::{Context as RosContext, Gid, NodeName};
use rustdds::{DomainParticipant, GUID, RTPSEntity};
use tracing::{debug, info, warn};

use crate::options::{DdsOptions, Ready};
use crate::params::NodeParameters;
use crate::transport::{Reader, Writer};
use crate::{DdsError, qos};

/// The settle after readiness in a secured graph: the key exchange of the endpoint pairs, which
/// follows their discovery, has this long to finish before the first sample (a mitigation of a
/// rare first-evaluation stall, README "Who can reach the graph").
const SECURED_SETTLE: Duration = Duration::from_secs(1);

const WAKER: Token = Token(0);
const SIGNALS: Token = Token(2);
const FIRST_READER: usize = 16;

/// Counters of one distributed run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DdsStats {
    /// Messages the nodes published.
    pub published: u64,
    /// Deliveries to nodes (one message to two nodes counts twice).
    pub delivered: u64,
    /// Samples taken from DDS that came from other participants.
    pub received: u64,
    /// Samples that did not decode as the topic's type: logged and dropped.
    pub decode_errors: u64,
    /// `on_message` errors: logged, the message dropped.
    pub node_errors: u64,
    /// Publications on undeclared topics or with the wrong type: logged and dropped.
    pub dropped_undeclared: u64,
    /// DDS writes that failed (e.g. a reliable peer stopped acknowledging): logged.
    pub write_errors: u64,
    /// Loop messages delivered after a later one, to restore the state/command order (crate docs).
    pub reordered: u64,
    /// Loop messages delivered without their partner after the pairing timeout.
    pub pairing_timeouts: u64,
    /// Whether a signal stopped the run.
    pub signalled: bool,
}

/// Stops a running [`DdsExecutor`] from another thread (then every node's `on_shutdown`).
#[derive(Clone)]
pub struct StopHandle {
    flag: Arc<AtomicBool>,
    waker: Arc<Waker>,
}

impl std::fmt::Debug for StopHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StopHandle").field("stopped", &self.flag.load(Ordering::Relaxed)).finish()
    }
}

impl StopHandle {
    pub fn stop(&self) {
        self.flag.store(true, Ordering::SeqCst);
        let _ = self.waker.wake();
    }
}

struct Slot {
    node: Box<dyn Node>,
    /// The name the node runs under (after `__node`).
    name: String,
    /// The node's name for a topic → topic index.
    publishes: HashMap<String, usize>,
    /// Set for nodes that subscribe both loop topics.
    pairing: Option<Pairing>,
    /// The node's declared ROS parameters (none: only `use_sim_time`).
    parameters: Option<NodeParameters>,
}

/// State/command pairing for one node (crate docs, "Ordering"): the loop topics are delivered in
/// the order the composed executor has, state k, command k, state k+1 …, within each episode.
struct Pairing {
    state: usize,
    command: usize,
    /// (episode, step) of the newest state and command delivered.
    last_state: Option<(u32, u32)>,
    last_command: Option<(u32, u32)>,
    /// Loop messages not yet due, in arrival order, with the node's name for the topic.
    held: VecDeque<(Instant, String, Message)>,
}

impl Pairing {
    fn due(&self, message: &Message) -> bool {
        match message {
            // A state waits for the command of the step before, within an episode.
            Message::QubeState(s) => {
                s.step == 0
                    || self.last_state.is_none_or(|(e, _)| e != s.episode_id)
                    || self.last_command.is_some_and(|(e, k)| e == s.episode_id && k + 1 >= s.step)
            }
            // A command waits for its state (commands of earlier episodes are late: due).
            Message::QubeCommand(c) => self.last_state.is_some_and(|(e, k)| e > c.episode_id || (e == c.episode_id && k >= c.step)),
            _ => true,
        }
    }

    fn delivered(&mut self, message: &Message) {
        match message {
            Message::QubeState(s) => self.last_state = Some((s.episode_id, s.step)),
            Message::QubeCommand(c) => self.last_command = Some((c.episode_id, c.step)),
            _ => {}
        }
    }
}

/// Loop messages held longer than this, or more than [`MAX_HELD`] of them, are delivered anyway
/// (a lost sample in realtime mode must not stop the node; under lockstep the partner arrives
/// within microseconds).
const PAIRING_TIMEOUT: Duration = Duration::from_secs(1);
const MAX_HELD: usize = 16_384;

struct Topic {
    name: String,
    type_name: &'static str,
    qos: Qos,
    publish: bool,
    subscribe: bool,
    /// Node that owns the writer (for ROS graph introspection).
    owner: usize,
    writer: Option<Writer>,
    /// One reader per subscribing node (as ROS 2 has one subscription per node), and who it feeds.
    readers: Vec<(Target, Reader)>,
    /// (node, the node's own name for the topic).
    subscribers: Vec<(usize, String)>,
    local_publishers: usize,
    /// Declared with [`furuta_runtime::TopicSpec::many_publishers`] by one of its nodes: read from DDS even when
    /// a local node publishes it.
    many_publishers: bool,
    /// Discovered endpoints of other participants on this topic (for readiness).
    remote_readers: BTreeSet<GUID>,
    remote_writers: BTreeSet<GUID>,
}

/// Who a queued message goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    /// Every local subscriber (a local publication).
    All,
    /// One node (a sample its own reader took).
    Node(usize),
    /// Nobody: a `/clock` sample read only for sim time.
    Nobody,
}

#[derive(Default)]
struct Bus {
    queue: VecDeque<(usize, Target, Message)>,
    sim_time_ns: u64,
    stats: DdsStats,
    shutdown: bool,
}

/// Ticks due, queued by the clock threads: (node index, deadline, clock lateness in ns).
type TickQueue = Arc<Mutex<Vec<(usize, Instant, u64)>>>;

/// Runs any set of nodes in one process over DDS.
pub struct DdsExecutor {
    opts: DdsOptions,
    slots: Vec<Slot>,
    topics: Vec<Topic>,
    topic_index: HashMap<String, usize>,
    wildcard: Vec<usize>,
    poll: Poll,
    stop: StopHandle,
}

impl std::fmt::Debug for DdsExecutor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.slots.iter().map(|s| s.name.as_str()).collect();
        f.debug_struct("DdsExecutor").field("nodes", &names).field("domain", &self.opts.domain_id).finish()
    }
}

/// What a node sees while the executor calls it.
struct Outbox<'a> {
    node: &'a str,
    publishes: &'a HashMap<String, usize>,
    topics: &'a [Topic],
    bus: &'a mut Bus,
    use_sim_time: bool,
}

impl Context for Outbox<'_> {
    fn publish(&mut self, topic: &str, message: Message) {
        let Some(&index) = self.publishes.get(topic) else {
            self.bus.stats.dropped_undeclared += 1;
            warn!(node = self.node, topic, "published on an undeclared topic: dropped");
            return;
        };
        let t = &self.topics[index];
        if t.type_name != message.type_name() {
            self.bus.stats.dropped_undeclared += 1;
            warn!(node = self.node, topic, "published {} on a {} topic: dropped", message.type_name(), t.type_name);
            return;
        }
        self.bus.stats.published += 1;
        if let Some(writer) = &t.writer
            && let Err(e) = writer.publish(&message)
        {
            self.bus.stats.write_errors += 1;
            warn!(node = self.node, topic = %t.name, "DDS write failed: {e}");
        }
        self.bus.queue.push_back((index, Target::All, message));
    }

    fn now_ns(&self) -> u64 {
        if self.use_sim_time { self.bus.sim_time_ns } else { system_ns() }
    }

    fn request_shutdown(&mut self) {
        self.bus.shutdown = true;
    }
}

fn system_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

enum Call<'a> {
    Start,
    Message(&'a str, &'a Message),
    /// A tick of the node's own clock.
    Tick(furuta_runtime::Tick),
    Shutdown,
}

fn call(slot: &mut Slot, topics: &[Topic], bus: &mut Bus, use_sim_time: bool, what: Call<'_>) {
    let Slot { node, name, publishes, .. } = slot;
    let mut outbox = Outbox { node: name, publishes, topics, bus, use_sim_time };
    let result = match what {
        Call::Start => node.on_start(&mut outbox),
        Call::Message(topic, message) => {
            outbox.bus.stats.delivered += 1;
            node.on_message(topic, message, &mut outbox)
        }
        Call::Tick(tick) => {
            node.on_tick(tick, &mut outbox);
            Ok(())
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

impl DdsExecutor {
    pub fn new(opts: DdsOptions) -> Result<Self, DdsError> {
        let poll = Poll::new().map_err(|e| DdsError::Setup(format!("mio poll: {e}")))?;
        let waker = Waker::new(poll.registry(), WAKER).map_err(|e| DdsError::Setup(format!("mio waker: {e}")))?;
        let stop = StopHandle { flag: Arc::new(AtomicBool::new(false)), waker: Arc::new(waker) };
        Ok(Self { opts, slots: Vec::new(), topics: Vec::new(), topic_index: HashMap::new(), wildcard: Vec::new(), poll, stop })
    }

    /// A handle that stops [`Self::run`] from another thread.
    pub fn stop_handle(&self) -> StopHandle {
        self.stop.clone()
    }

    /// Add a node; topics are remapped with the options' `remap`. Fails when two nodes disagree on
    /// a topic's type.
    pub fn add(&mut self, node: Box<dyn Node>) -> Result<(), DdsError> {
        self.add_with_parameters(node, None)
    }

    /// Add a node with its declared ROS parameters (served by the parameter services; see
    /// [`crate::params`]).
    pub fn add_with_parameters(&mut self, node: Box<dyn Node>, parameters: Option<NodeParameters>) -> Result<(), DdsError> {
        let index = self.slots.len();
        let own = node.name().to_string();
        let name = self.opts.node_names.get(&own).cloned().unwrap_or(own);
        let Interface { publishes, subscribes } = node.interface();
        let mut published = HashMap::new();
        for spec in publishes {
            let t = self.topic(&name, &self.opts.resolve(&spec.name), spec.type_name, spec.qos, index)?;
            self.topics[t].publish = true;
            self.topics[t].local_publishers += 1;
            self.topics[t].many_publishers |= spec.many_publishers;
            published.insert(spec.name, t);
        }
        for spec in subscribes {
            if spec.name == ALL_TOPICS {
                self.wildcard.push(index);
                continue;
            }
            let t = self.topic(&name, &self.opts.resolve(&spec.name), spec.type_name, spec.qos, index)?;
            self.topics[t].subscribe = true;
            self.topics[t].many_publishers |= spec.many_publishers;
            self.topics[t].subscribers.push((index, spec.name));
        }
        self.slots.push(Slot { node, name, publishes: published, pairing: None, parameters });
        Ok(())
    }

    fn topic(&mut self, node: &str, name: &str, type_name: &'static str, qos: Qos, owner: usize) -> Result<usize, DdsError> {
        if let Some(&index) = self.topic_index.get(name) {
            let known = self.topics[index].type_name;
            if known != type_name {
                return Err(DdsError::Graph(NodeError::new(node, format!("topic {name} has type {known}, node declares {type_name}"))));
            }
            return Ok(index);
        }
        if !crate::transport::MAPPED_TYPES.contains(&type_name) {
            return Err(DdsError::Setup(format!("{node}: topic {name} has type {type_name}, which has no DDS mapping")));
        }
        self.topics.push(Topic {
            name: name.to_string(),
            type_name,
            qos,
            publish: false,
            subscribe: false,
            owner,
            writer: None,
            readers: Vec::new(),
            subscribers: Vec::new(),
            local_publishers: 0,
            many_publishers: false,
            remote_readers: BTreeSet::new(),
            remote_writers: BTreeSet::new(),
        });
        self.topic_index.insert(name.to_string(), self.topics.len() - 1);
        Ok(self.topics.len() - 1)
    }

    /// Create the participant and the endpoints, wait for readiness, start the nodes and route
    /// until a node asks to stop, a signal arrives, [`StopHandle::stop`] is called or
    /// `max_duration` passes; then call every node's `on_shutdown` and deliver what they publish.
    pub fn run(mut self) -> Result<DdsStats, DdsError> {
        if self.slots.is_empty() {
            return Err(DdsError::Usage("no node to run".into()));
        }
        self.set_up_pairing();
        // Wildcard subscribers (and sim time) need readers on topics no local node declares.
        if !self.wildcard.is_empty() {
            let owner = self.wildcard[0];
            // DDS has no wildcard subscription: read every topic of the graph (of every rig).
            for spec in self.opts.wildcard_topics.clone().unwrap_or_else(topics::graph) {
                let t = self.topic("executor", &self.opts.resolve(&spec.name), spec.type_name, spec.qos, owner)?;
                self.topics[t].subscribe = true;
                self.topics[t].many_publishers |= spec.many_publishers;
            }
        }
        if self.opts.use_sim_time {
            let t = self.topic("executor", topics::CLOCK, Clock::TYPE_NAME, topics::CLOCK_QOS, 0)?;
            self.topics[t].subscribe = true;
        }

        let participant = self.opts.participant()?;
        let own_guid = participant.guid();
        let own_gid_prefix = prefix_of(Gid::from(participant.guid()));
        // The participant's status events go to ros2-client's Spinners (parameter services): the
        // channel has one receiver side, so readiness reads the discovered endpoints instead.
        let discovery = participant.clone();
        let context = RosContext::from_domain_participant(participant).map_err(|e| DdsError::Setup(format!("ROS context: {e:?}")))?;

        let mut signals = if self.opts.handle_signals {
            let mut s = signal_hook_mio::v1_0::Signals::new([signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM])
                .map_err(|e| DdsError::Setup(format!("signal handlers: {e}")))?;
            self.poll.registry().register(&mut s, SIGNALS, Interest::READABLE).map_err(|e| DdsError::Setup(format!("signals: {e}")))?;
            Some(s)
        } else {
            None
        };

        // One ROS node per furuta node (so `ros2 node list` shows them); each topic's endpoints
        // belong to the first node that declares it.
        let mut spinners = Vec::with_capacity(self.slots.len());
        let mut ros_nodes = Vec::with_capacity(self.slots.len());
        let mut logging = crate::rosout::Registration::default();
        let (changes_tx, changes) = std::sync::mpsc::channel::<(usize, ParamSet)>();
        for (index, slot) in self.slots.iter().enumerate() {
            let node_name = NodeName::new(&self.opts.namespace, &slot.name)
                .map_err(|e| DdsError::Usage(format!("node name {} in namespace {}: {e:?}", slot.name, self.opts.namespace)))?;
            let options = crate::params::ros_options(
                slot.parameters.clone(),
                self.opts.use_sim_time,
                self.opts.service_mapping,
                changes_tx.clone(),
                index,
                self.stop.waker.clone(),
            );
            let mut ros_node =
                context.new_node(node_name, options).map_err(|e| DdsError::Setup(format!("ROS node {}: {e:?}", slot.name)))?;
            logging.add(&slot.name, ros_node.logging_handle());
            spinners.push(ros_node.spinner().map_err(|e| DdsError::Setup(format!("ROS node {} spinner: {e:?}", slot.name)))?);
            ros_nodes.push(ros_node);
        }
        if !self.wildcard.is_empty() {
            logging.keep_local(); // a recorder here: our own records reach it in-process
        }
        let spinning = crate::params::spin(spinners)?;
        // Token → topic of the reader.
        let mut reader_topics = Vec::new();
        let wildcard = self.wildcard.clone();
        for (i, t) in self.topics.iter_mut().enumerate() {
            if t.publish {
                t.writer = Some(Writer::create(&mut ros_nodes[t.owner], &t.name, t.type_name, qos::writer_qos(&t.qos))?);
            }
            // A topic a local node publishes is not read from DDS: its samples are routed
            // in-process, and in the graph each topic has a single publishing node. (RustDDS would
            // also match the local reader and push every sample through it.)
            // A topic with many publishers by convention (`/diagnostics`, TopicSpec::many_publishers)
            // is read from DDS too, for the remote ones (own samples are dropped by GUID prefix,
            // like every topic's).
            if t.local_publishers > 0 && !t.many_publishers {
                continue;
            }
            let mut targets: Vec<Target> = t.subscribers.iter().map(|(n, _)| Target::Node(*n)).collect();
            targets.extend(wildcard.iter().map(|&n| Target::Node(n)));
            if targets.is_empty() && t.subscribe {
                targets.push(Target::Nobody);
            }
            for target in targets {
                let owner = if let Target::Node(n) = target { n } else { t.owner };
                let mut reader = Reader::create(&mut ros_nodes[owner], &t.name, t.type_name, qos::reader_qos(&t.qos))?;
                reader
                    .register(self.poll.registry(), Token(FIRST_READER + reader_topics.len()))
                    .map_err(|e| DdsError::Setup(format!("reader {}: {e}", t.name)))?;
                t.readers.push((target, reader));
                reader_topics.push(i);
            }
        }
        info!(
            nodes = ?self.slots.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
            domain = self.opts.domain_id,
            "DDS executor up"
        );

        let mut bus = Bus::default();
        let mut events = Events::with_capacity(64);
        let started_at = Instant::now();
        let ready_deadline = started_at + self.opts.ready_timeout;
        let mut ready_at: Option<Instant> = if self.opts.ready.is_empty() { Some(started_at) } else { None };
        let mut started = false;
        let mut stopping = false;
        let mut result = Ok(());
        // Nodes with their own clock (the realtime plant): a ticker thread per node queues each
        // deadline and wakes the poll; the tick runs here, on the executor thread, like a message.
        let ticks: Arc<Mutex<Vec<(usize, Instant, u64)>>> = Arc::default();
        let mut tickers: Vec<Ticker> = Vec::new();
        let mut own_clocks: Vec<(usize, Arc<AtomicBool>)> = Vec::new();

        let rosout = self.wildcard.first().and(self.topic_index.get(topics::ROSOUT).copied());
        loop {
            // Deliver everything queued (local publications, released DDS samples, our own logs).
            if started {
                self.queue_own_logs(rosout, &mut bus);
                self.route(&mut bus);
            }
            if bus.shutdown && bus.queue.is_empty() {
                break;
            }
            if stopping || self.stop.flag.load(Ordering::SeqCst) {
                break;
            }
            if let Some(max) = self.opts.max_duration
                && started_at.elapsed() >= max
            {
                info!("max_duration reached");
                break;
            }

            // Readiness: start the nodes once the conditions have held for `settle`.
            if !started {
                self.refresh_remote(&discovery, own_guid);
                let now = Instant::now();
                if ready_at.is_none() && self.ready_missing().is_empty() {
                    // Secured, each pair of endpoints also swaps its data keys after discovery; a
                    // sample sent before that is lost to the peer. Readiness cannot see it.
                    let settle = if self.opts.security.enabled { self.opts.settle.max(SECURED_SETTLE) } else { self.opts.settle };
                    ready_at = Some(now + settle);
                    debug!("readiness conditions met; settling");
                }
                if ready_at.is_some_and(|t| now >= t) {
                    started = true;
                    for slot in &mut self.slots {
                        call(slot, &self.topics, &mut bus, self.opts.use_sim_time, Call::Start);
                    }
                    tickers = self.start_tickers(&ticks, &mut own_clocks);
                    info!(after_ms = started_at.elapsed().as_millis() as u64, "nodes started");
                    continue;
                }
                if ready_at.is_none() && now >= ready_deadline {
                    result = Err(DdsError::NotReady { waited: self.opts.ready_timeout, missing: self.ready_missing().join("; ") });
                    break;
                }
            }

            let timeout = self.poll_timeout(started, ready_at, started_at);
            if let Err(e) = self.poll.poll(&mut events, timeout)
                && e.kind() != std::io::ErrorKind::Interrupted
            {
                result = Err(DdsError::Setup(format!("poll: {e}")));
                break;
            }
            // All readers of a topic are read together: they share RustDDS's topic cache, so the
            // nodes subscribing a topic all get a sample in the same round.
            let mut fired: Vec<usize> = Vec::new();
            for event in events.iter() {
                match event.token() {
                    WAKER => {}
                    SIGNALS => {
                        if let Some(s) = &mut signals {
                            for signal in s.pending() {
                                info!(signal, "signal received: shutting down");
                                bus.stats.signalled = true;
                                stopping = true;
                            }
                        }
                    }
                    Token(t) if t >= FIRST_READER => {
                        let topic = reader_topics[t - FIRST_READER];
                        if !fired.contains(&topic) {
                            fired.push(topic);
                        }
                    }
                    _ => {}
                }
            }
            for topic in fired {
                self.take(topic, &own_gid_prefix, &mut bus);
            }
            let due: Vec<(usize, Instant, u64)> = std::mem::take(&mut *ticks.lock().unwrap_or_else(|p| p.into_inner()));
            for (index, deadline, clock_lateness_ns) in due {
                let lateness_ns = Instant::now().saturating_duration_since(deadline).as_nanos() as u64;
                let tick = furuta_runtime::Tick { clock_lateness_ns, lateness_ns };
                call(&mut self.slots[index], &self.topics, &mut bus, self.opts.use_sim_time, Call::Tick(tick));
                self.route(&mut bus);
            }
            for (index, pending) in &own_clocks {
                if pending.swap(false, Ordering::AcqRel) {
                    call(&mut self.slots[*index], &self.topics, &mut bus, self.opts.use_sim_time, Call::Tick(Default::default()));
                    self.route(&mut bus);
                }
            }
            let sim = self.opts.use_sim_time;
            for slot in &mut self.slots {
                if slot.pairing.as_ref().is_some_and(|p| !p.held.is_empty()) {
                    pump(slot, &self.topics, &mut bus, sim);
                }
            }
            // Parameter changes accepted by the services (on the spinner thread).
            while let Ok((index, params)) = changes.try_recv() {
                let slot = &mut self.slots[index];
                match slot.node.reconfigure(&params) {
                    Ok(()) => info!(node = %slot.name, "new parameters: taken at the next episode"),
                    Err(error) => warn!(node = %slot.name, %error, "new parameters not taken"),
                }
                if started {
                    self.route(&mut bus);
                }
            }
        }

        // Stopped by a signal or a supervisor: what arrived since the last poll is still taken and
        // delivered, so a recorder stopped with Ctrl-C keeps every sample it was sent.
        if started && (stopping || self.stop.flag.load(Ordering::SeqCst)) {
            for topic in 0..self.topics.len() {
                self.take(topic, &own_gid_prefix, &mut bus);
            }
            self.route(&mut bus);
        }
        // The clocks stop first, so no tick runs after a node's on_shutdown.
        for mut ticker in tickers {
            ticker.stop();
        }
        // Shutdown: every node, whatever happened; what they publish now is delivered locally and
        // written to DDS, then the participant lingers so the last samples (0 V) go out.
        for slot in &mut self.slots {
            call(slot, &self.topics, &mut bus, self.opts.use_sim_time, Call::Shutdown);
        }
        if started {
            bus.shutdown = false;
            self.queue_own_logs(rosout, &mut bus);
            self.route(&mut bus);
            std::thread::sleep(self.opts.linger);
        }
        drop(logging);
        spinning.stop(&ros_nodes);
        drop(ros_nodes);
        drop(context);
        result.map(|()| bus.stats)
    }

    fn start_tickers(&mut self, ticks: &TickQueue, own_clocks: &mut Vec<(usize, Arc<AtomicBool>)>) -> Vec<Ticker> {
        let mut tickers = Vec::new();
        // The ticks run on this thread: it gets the clock thread's realtime priority too.
        if self.slots.iter().any(|s| s.node.tick_period().is_some()) {
            furuta_runtime::ticker::raise_priority();
        }
        for (index, slot) in self.slots.iter().enumerate() {
            if let Some(period) = slot.node.tick_period() {
                let (ticks, waker) = (ticks.clone(), self.stop.waker.clone());
                tickers.push(Ticker::start(period, move |_, lateness| {
                    let deadline = Instant::now() - lateness;
                    ticks.lock().unwrap_or_else(|p| p.into_inner()).push((index, deadline, lateness.as_nanos() as u64));
                    let _ = waker.wake();
                    true
                }));
            }
        }
        // Nodes with a clock of their own (the Qube bridge's loop) wake the poll themselves. Their
        // wake is a flag and, when the flag was clear, one eventfd write: no lock on the loop's
        // thread, and a busy executor is not woken once per sample.
        for (index, slot) in self.slots.iter_mut().enumerate() {
            if slot.node.tick_period().is_none() {
                let (pending, waker) = (Arc::new(AtomicBool::new(false)), self.stop.waker.clone());
                let flag = pending.clone();
                if slot.node.start_own_clock(Box::new(move || {
                    if !flag.swap(true, Ordering::AcqRel) {
                        let _ = waker.wake();
                    }
                })) {
                    own_clocks.push((index, pending));
                }
            }
        }
        tickers
    }

    fn poll_timeout(&self, started: bool, ready_at: Option<Instant>, started_at: Instant) -> Option<Duration> {
        let now = Instant::now();
        let mut deadline: Option<Instant> = None;
        let mut earliest = |t: Instant| deadline = Some(deadline.map_or(t, |d| d.min(t)));
        if !started {
            earliest(ready_at.unwrap_or(now + Duration::from_millis(20)));
        }
        if let Some(max) = self.opts.max_duration {
            earliest(started_at + max);
        }
        for p in self.slots.iter().filter_map(|s| s.pairing.as_ref()) {
            if let Some((t, _, _)) = p.held.front() {
                earliest(*t + PAIRING_TIMEOUT);
            }
        }
        deadline.map(|d| d.saturating_duration_since(now))
    }

    /// Conditions not yet met, as text.
    fn ready_missing(&self) -> Vec<String> {
        let mut missing = Vec::new();
        for rule in &self.opts.ready {
            let name = self.opts.resolve(rule.topic());
            let topic = self.topic_index.get(&name).map(|&i| &self.topics[i]);
            let (have, want, what) = match rule {
                Ready::Subscribers { count, .. } => {
                    (topic.map_or(0, |t| t.remote_readers.len() + t.subscribers.len()), *count, "subscriptions")
                }
                Ready::Publishers { count, .. } => (topic.map_or(0, |t| t.remote_writers.len() + t.local_publishers), *count, "publishers"),
            };
            if have < want {
                missing.push(format!("{name}: {have} of {want} {what}"));
            }
        }
        missing
    }

    /// The endpoints other participants have on our topics, from discovery (remote endpoints
    /// that leave drop out of it).
    fn refresh_remote(&mut self, participant: &DomainParticipant, own: GUID) {
        let readers = participant.discovered_readers();
        let writers = participant.discovered_writers();
        for t in &mut self.topics {
            let dds_name = format!("rt{}", t.name);
            t.remote_readers = remote_readers(&readers, &t.name, own).collect();
            t.remote_writers = writers
                .iter()
                .filter(|w| w.publication_topic_data.topic_name == dds_name && w.writer_proxy.remote_writer_guid.prefix != own.prefix)
                .map(|w| w.writer_proxy.remote_writer_guid)
                .collect();
        }
    }

    /// Take every sample of one reader; samples of this participant are skipped (they were
    /// routed in-process), samples that do not decode are logged and dropped.
    fn take(&self, topic: usize, own: &[u8; 12], bus: &mut Bus) {
        let t = &self.topics[topic];
        for (target, reader) in &t.readers {
            loop {
                match reader.take() {
                    Ok(None) => break,
                    Ok(Some((message, info))) => {
                        let sender = prefix_of(info.publisher_gid());
                        if sender == *own {
                            continue;
                        }
                        bus.stats.received += 1;
                        bus.queue.push_back((topic, *target, message));
                    }
                    Err(e) => {
                        bus.stats.decode_errors += 1;
                        warn!(topic = %t.name, "sample dropped: {e}");
                    }
                }
            }
        }
    }

    /// This process's records on `/rosout`, for its wildcard subscribers (a recorder): RustDDS does
    /// not deliver a participant's own samples to it, so they come in-process.
    fn queue_own_logs(&self, rosout: Option<usize>, bus: &mut Bus) {
        if let Some(topic) = rosout {
            for log in crate::rosout::take_local() {
                bus.queue.push_back((topic, Target::All, log.into()));
            }
        }
    }

    /// Deliver queued messages to the local subscribers, in order, until the queue is empty.
    fn route(&mut self, bus: &mut Bus) {
        while let Some((topic_index, target, message)) = bus.queue.pop_front() {
            let topic = &self.topics[topic_index];
            if let Message::Clock(Clock { clock }) = &message
                && topic.name == topics::CLOCK
            {
                bus.sim_time_ns = clock.as_nanos().max(0) as u64;
            }
            let sim = self.opts.use_sim_time;
            for (node_index, local) in &topic.subscribers {
                if target == Target::All || target == Target::Node(*node_index) {
                    deliver(&mut self.slots[*node_index], &self.topics, bus, sim, topic_index, local, &message);
                }
            }
            for &node_index in &self.wildcard {
                if target == Target::All || target == Target::Node(node_index) {
                    call(&mut self.slots[node_index], &self.topics, bus, sim, Call::Message(&topic.name, &message));
                }
            }
            if bus.shutdown && bus.queue.is_empty() {
                break;
            }
        }
    }

    /// Pair the loop topics for every node that subscribes both (crate docs, "Ordering").
    fn set_up_pairing(&mut self) {
        let state = self.topic_index.get(&self.opts.resolve(topics::STATE)).copied();
        let command = self.topic_index.get(&self.opts.resolve(topics::COMMAND)).copied();
        let (Some(state), Some(command)) = (state, command) else { return };
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let hears = |t: usize| self.topics[t].subscribers.iter().any(|(n, _)| *n == i);
            if hears(state) && hears(command) {
                slot.pairing = Some(Pairing { state, command, last_state: None, last_command: None, held: VecDeque::new() });
            }
        }
    }
}

/// One message to one subscriber, through its pairing if it has one.
fn deliver(slot: &mut Slot, topics: &[Topic], bus: &mut Bus, sim: bool, topic: usize, local: &str, message: &Message) {
    match &mut slot.pairing {
        Some(p) if topic == p.state || topic == p.command => {
            p.held.push_back((Instant::now(), local.to_string(), message.clone()));
            pump(slot, topics, bus, sim);
        }
        _ => call(slot, topics, bus, sim, Call::Message(local, message)),
    }
}

/// Deliver every held loop message that is due, in arrival order, until none is.
fn pump(slot: &mut Slot, topics: &[Topic], bus: &mut Bus, sim: bool) {
    let Some(mut p) = slot.pairing.take() else { return };
    let now = Instant::now();
    loop {
        let forced = p.held.len() > MAX_HELD || p.held.front().is_some_and(|(t, _, _)| now.duration_since(*t) >= PAIRING_TIMEOUT);
        let next = if forced { Some(0) } else { p.held.iter().position(|(_, _, m)| p.due(m)) };
        let Some(i) = next else { break };
        if forced {
            bus.stats.pairing_timeouts += 1;
            warn!(node = %slot.name, "a loop message waited too long for its partner: delivered anyway");
        } else if i > 0 {
            bus.stats.reordered += 1;
        }
        let (_, name, message) = p.held.remove(i).expect("index from position");
        call(slot, topics, bus, sim, Call::Message(&name, &message));
        p.delivered(&message);
    }
    slot.pairing = Some(p);
}

/// The readers of other participants (not `own`'s) on the ROS topic `topic`, among `discovered`
/// (the participant's discovered readers: remote endpoints that leave drop out of it).
pub(crate) fn remote_readers<'a>(
    discovered: &'a [rustdds::discovery::DiscoveredReaderData],
    topic: &str,
    own: GUID,
) -> impl Iterator<Item = GUID> + 'a {
    let dds_name = format!("rt{topic}");
    discovered
        .iter()
        .filter(move |r| r.subscription_topic_data.topic_name == dds_name && r.reader_proxy.remote_reader_guid.prefix != own.prefix)
        .map(|r| r.reader_proxy.remote_reader_guid)
}

fn prefix_of(gid: Gid) -> [u8; 12] {
    let mut p = [0u8; 12];
    p.copy_from_slice(&gid.as_bytes()[..12]);
    p
}

/// Run `nodes` in this process over DDS until they stop (a node's `request_shutdown`), a signal
/// (with `opts.handle_signals`) or `opts.max_duration`.
pub fn run_nodes(nodes: Vec<Box<dyn Node>>, opts: &DdsOptions) -> Result<DdsStats, DdsError> {
    let mut exec = DdsExecutor::new(opts.clone())?;
    for node in nodes {
        exec.add(node)?;
    }
    exec.run()
}
