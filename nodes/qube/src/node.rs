//! The bridge as the graph's plant node: the same name, topics and messages as the simulated plant.
//!
//! The rig's clock (the HIL card's hardware clock, or the simulated twin's deadline clock) paces a
//! loop thread that owns the rig. Each sample it reads, reloads the watchdog, runs the [`Bridge`]
//! core — with the controller's law inside it when the loop is local (the default wherever time is
//! real) — writes the outputs, and hands the sample's messages to the executor as telemetry. The
//! hot path takes no lock, allocates nothing and logs nothing: requests and commands arrive through
//! channels polled without blocking, telemetry leaves through a bounded channel whose slots exist
//! from the start, and the executor is woken by a flag and an eventfd. So the loop never waits for
//! the executor or the network: a stalled executor gets the samples late, never fewer of them.
//!
//! Every way out goes through the rig's `shut_down` (0 V, amplifier off, LED red, task stopped and
//! deleted, card closed): the node's `on_shutdown` (end of run, SIGINT/SIGTERM), its drop (errors,
//! a panic unwinding the executor), the thread's own exit on a safety stop or HIL error, and a
//! panic in the thread itself (the rig is dropped while unwinding). SIGKILL leaves it to the card's
//! watchdog.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, SyncSender, TrySendError};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use furuta_msgs::{DiagnosticStatus, EpisodeRequest, Header, JointState, Message, QubeCommand, StringMsg, Time};
use furuta_plant::robot::{self, RobotModel};
use furuta_runtime::{Context, Interface, Node, NodeError, TickWaker, TopicSpec, topics};
use tracing::{error, info, warn};

use crate::bridge::{Bridge, Outputs};
use crate::rig::Rig;

/// Why the bridge stopped the run, if it did (the process's exit reports it).
static FATAL: OnceLock<String> = OnceLock::new();

/// The reason the bridge stopped the run (a safety trip, a HIL error, failed resets), if any.
pub fn fatal_error() -> Option<&'static str> {
    FATAL.get().map(String::as_str)
}

/// Messages the loop can hand over before the executor must have taken some: 2^15 (about 30 s of
/// states and commands at 500 Hz). An executor that far behind stops the run, named.
const TELEMETRY_CAPACITY: usize = 1 << 15;

/// What the loop thread and the node share besides the channels.
#[derive(Default)]
struct Signals {
    /// Set once the executor runs (`start_own_clock`); until then the thread samples, reloads the
    /// watchdog and keeps the motor off without waking anyone.
    wake: OnceLock<TickWaker>,
    /// The thread has ended (stop or error); the node asks the executor to shut down.
    ended: AtomicBool,
    quit: AtomicBool,
    /// Why this node's loop stopped the run (also the process's [`fatal_error`]).
    fatal: OnceLock<String>,
}

impl Signals {
    fn wake(&self) {
        if let Some(w) = self.wake.get() {
            w();
        }
    }
}

/// The loop thread's ends of the channels.
struct LoopEnds {
    requests: Receiver<EpisodeRequest>,
    commands: Receiver<QubeCommand>,
    telemetry: SyncSender<(&'static str, Message)>,
    capacity: usize,
    signals: Arc<Signals>,
}

/// The plant node over a rig.
pub struct QubePlantNode {
    name: String,
    /// Publish `/qube/joint_states` and `/tf` (from the episode's states) every this many samples
    /// (0: never).
    joint_state_every: u32,
    /// The robot model of `/robot_description` and `/tf`, the simulated plant's.
    robot: RobotModel,
    /// The law runs in the loop: the node publishes `/qube/command` instead of hearing it.
    local: bool,
    requests: Sender<EpisodeRequest>,
    commands: Sender<QubeCommand>,
    telemetry: Receiver<(&'static str, Message)>,
    signals: Arc<Signals>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for QubePlantNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QubePlantNode").field("name", &self.name).field("running", &self.thread.is_some()).finish()
    }
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

impl QubePlantNode {
    /// Starts the loop thread at once: an armed watchdog must be reloaded from the first sample on,
    /// long before the executor has discovered its peers. `robot` is what viewers are shown
    /// (`/robot_description`, `/tf`).
    pub fn new(name: &str, rig: Box<dyn Rig>, bridge: Bridge, robot: RobotModel) -> Self {
        Self::with_capacity(name, rig, bridge, robot, TELEMETRY_CAPACITY)
    }

    /// As `new`, with room for `capacity` messages between the loop and the executor.
    fn with_capacity(name: &str, rig: Box<dyn Rig>, bridge: Bridge, robot: RobotModel, capacity: usize) -> Self {
        let (requests, requests_rx) = std::sync::mpsc::channel();
        let (commands, commands_rx) = std::sync::mpsc::channel();
        let (telemetry_tx, telemetry) = std::sync::mpsc::sync_channel(capacity);
        let signals = Arc::new(Signals::default());
        let local = bridge.is_local();
        let ends = LoopEnds { requests: requests_rx, commands: commands_rx, telemetry: telemetry_tx, capacity, signals: signals.clone() };
        let thread = std::thread::Builder::new()
            .name("qube-loop".into())
            .spawn(move || {
                let signals = ends.signals.clone();
                // A panic in the loop drops the rig while unwinding (its shut_down: 0 V, amplifier
                // off, card closed); then the run stops, naming it, instead of waiting for samples.
                if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| io_loop(rig, bridge, ends))).is_err() {
                    let why = "the bridge's loop thread panicked; the card was made safe and closed";
                    let _ = signals.fatal.set(why.into());
                    let _ = FATAL.set(why.into());
                    signals.ended.store(true, Ordering::SeqCst);
                    signals.wake();
                }
            })
            .expect("cannot start the bridge's loop thread");
        Self { name: name.to_string(), joint_state_every: 0, robot, local, requests, commands, telemetry, signals, thread: Some(thread) }
    }

    /// Also publish `/qube/joint_states` and `/tf` every `n` samples of an episode, for viewers.
    pub fn with_joint_states(mut self, n: u32) -> Self {
        self.joint_state_every = n;
        self
    }

    fn stop_thread(&mut self) {
        if let Some(thread) = self.thread.take() {
            self.signals.quit.store(true, Ordering::SeqCst);
            if thread.join().is_err() {
                error!(node = %self.name, "the bridge's loop thread panicked; the rig was shut down while unwinding");
            }
        }
    }
}

/// How late each sample reaches the loop, on the rig's clock as the CPU's clock sees it. Sample k
/// is due at origin + k·Ts (samples the card lost count too). A sample never arrives before its
/// time, so the origin is the lower envelope of `arrival − k·Ts`; the envelope may rise by 100 ppm
/// of a period per sample, so that a card's crystal running slower than the CPU's clock (tens of
/// ppm) is never taken for a loop falling behind.
#[derive(Debug)]
struct Lateness {
    period_ns: f64,
    k: u64,
    origin_ns: Option<f64>,
    start: Instant,
}

impl Lateness {
    const DRIFT_PER_SAMPLE: f64 = 1e-4;

    fn new(period: Duration) -> Self {
        Self { period_ns: period.as_nanos() as f64, k: 0, origin_ns: None, start: Instant::now() }
    }

    /// This sample's lateness in ns, given when it arrived and how many the card lost before it.
    fn sample(&mut self, arrived: Instant, missed: u32) -> u64 {
        self.k += 1 + u64::from(missed);
        let implied = arrived.saturating_duration_since(self.start).as_nanos() as f64 - self.k as f64 * self.period_ns;
        let origin = match self.origin_ns {
            Some(o) => (o + Self::DRIFT_PER_SAMPLE * self.period_ns).min(implied),
            None => implied,
        };
        self.origin_ns = Some(origin);
        (implied - origin).max(0.0) as u64
    }
}

/// The loop: runs until `quit`, a safety stop or a rig error; the rig is shut down on every way
/// out. Requests that arrive before the executor runs cannot exist (they come through it).
fn io_loop(mut rig: Box<dyn Rig>, mut bridge: Bridge, ends: LoopEnds) {
    let LoopEnds { requests, commands, telemetry, capacity, signals } = ends;
    furuta_runtime::ticker::prepare_loop_thread();
    // The loop's period on the wall clock; lateness is handed to the bridge in rig time (a simulated
    // rig run S times faster than real is late by S times what the wall clock shows).
    let scale = rig.time_scale();
    let period = Duration::from_secs_f64(bridge.sample_time() / scale);
    // Room for the most a sample publishes (state, command, a diagnostic or two), kept across samples.
    let mut out: Vec<(&'static str, Message)> = Vec::with_capacity(16);
    let mut lateness = Lateness::new(period);
    // Messages that found the channel full, in order: sent once the rig is safe.
    let mut backlog: Vec<(&'static str, Message)> = Vec::new();
    let failure: Option<String> = loop {
        if signals.quit.load(Ordering::SeqCst) {
            break None;
        }
        let mut inputs = match rig.read() {
            Ok(i) => i,
            Err(e) => break Some(format!("reading the card: {e}")),
        };
        inputs.late_ns = (lateness.sample(Instant::now(), inputs.missed) as f64 * scale) as u64;
        if let Err(e) = rig.reload() {
            break Some(e.to_string());
        }
        while let Ok(r) = requests.try_recv() {
            rig.prepare(&r);
            bridge.request(r);
        }
        while let Ok(c) = commands.try_recv() {
            bridge.command(&c);
        }
        // A simulated rig without a reset starts each episode where its request says.
        if let Some(placed) = bridge.starting_without_reset().and_then(|r| rig.place(r)) {
            inputs = crate::bridge::Inputs { late_ns: inputs.late_ns, ..placed };
        }
        let outputs = bridge.sample(&inputs, now_ns(), &mut out);
        // The command goes out now: its stamp says when (the evaluator measures the state → command latency).
        let written = now_ns();
        for (_, m) in &mut out {
            if let Message::QubeCommand(c) = m {
                c.stamp = Time::from_nanos(written);
            }
        }
        if let Err(e) = rig.write(&outputs) {
            break Some(format!("writing the card: {e}"));
        }
        let mut handed = false;
        for message in out.drain(..) {
            if !backlog.is_empty() {
                backlog.push(message); // behind one that found no room: keep the order
                continue;
            }
            match telemetry.try_send(message) {
                Ok(()) => handed = true,
                Err(TrySendError::Full(message)) => backlog.push(message),
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
        if handed {
            signals.wake();
        }
        if !backlog.is_empty() {
            let reason = format!("the executor fell {capacity} messages behind the loop: stopping rather than losing samples");
            bridge.stop(reason, now_ns(), &mut backlog);
        }
        if let Some(reason) = bridge.stop_reason() {
            break Some(reason.to_string());
        }
    };
    let _ = rig.write(&Outputs::SAFE);
    rig.shut_down();
    if let Some(reason) = failure {
        let mut tail = backlog;
        bridge.stop(reason.clone(), now_ns(), &mut tail);
        let _ = signals.fatal.set(reason.clone());
        let _ = FATAL.set(reason);
        // Off the hot path now (the rig is safe): wait for room rather than lose the last words.
        for message in tail {
            let _ = telemetry.send(message);
        }
    } else {
        info!("qube bridge: stopped on request; 0 V, amplifier off, card closed");
    }
    signals.ended.store(true, Ordering::SeqCst);
    signals.wake();
}

impl Node for QubePlantNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        let mut publishes = vec![
            TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
            TopicSpec::new(topics::JOINT_STATES, "sensor_msgs/msg/JointState", topics::SENSOR),
            TopicSpec::new(topics::TF, "tf2_msgs/msg/TFMessage", topics::TF_QOS),
            TopicSpec::new(topics::ROBOT_DESCRIPTION, "std_msgs/msg/String", topics::LATCHED),
            TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT),
        ];
        let mut subscribes = vec![TopicSpec::new(topics::EPISODE_REQUEST, "furuta_msgs/msg/EpisodeRequest", topics::EPISODE)];
        let command = TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP);
        if self.local {
            publishes.push(command);
        } else {
            subscribes.push(command);
        }
        Interface { publishes, subscribes }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        ctx.publish(topics::ROBOT_DESCRIPTION, StringMsg { data: self.robot.urdf() }.into());
        Ok(())
    }

    fn on_message(&mut self, _topic: &str, message: &Message, _ctx: &mut dyn Context) -> Result<(), NodeError> {
        // A send fails only once the loop has ended; the run is stopping then.
        match message {
            Message::EpisodeRequest(r) => {
                let _ = self.requests.send(r.clone());
            }
            Message::QubeCommand(c) if !self.local => {
                let _ = self.commands.send(*c);
            }
            other => return Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
        Ok(())
    }

    fn start_own_clock(&mut self, wake: TickWaker) -> bool {
        wake();
        let _ = self.signals.wake.set(wake);
        true
    }

    fn on_tick(&mut self, _tick: furuta_runtime::Tick, ctx: &mut dyn Context) {
        // `ended` first: everything the loop sent before it ended is then in the channel.
        let ended = self.signals.ended.load(Ordering::SeqCst);
        while let Ok((topic, m)) = self.telemetry.try_recv() {
            let joints = match &m {
                Message::QubeState(s) if self.joint_state_every > 0 && s.step % self.joint_state_every == 0 => Some((
                    JointState {
                        header: Header { stamp: s.stamp, frame_id: String::new() },
                        name: vec![robot::ARM_JOINT.into(), robot::PENDULUM_JOINT.into()],
                        position: vec![s.alpha, s.beta],
                        velocity: vec![],
                        effort: vec![s.voltage],
                    },
                    self.robot.transforms(s.stamp, s.alpha, s.beta),
                )),
                Message::DiagnosticArray(d) => {
                    // Logged here, on the executor's thread: the loop never waits on a log's write.
                    for status in &d.status {
                        if status.level >= DiagnosticStatus::WARN {
                            warn!("{}: {}", status.name, status.message);
                        } else {
                            let values: Vec<String> = status.values.iter().map(|kv| format!("{}={}", kv.key, kv.value)).collect();
                            info!("{}: {} ({})", status.name, status.message, values.join(", "));
                        }
                    }
                    None
                }
                _ => None,
            };
            ctx.publish(topic, m);
            if let Some((j, tf)) = joints {
                ctx.publish(topics::JOINT_STATES, j.into());
                ctx.publish(topics::TF, tf.into());
            }
        }
        if ended {
            if let Some(reason) = self.signals.fatal.get() {
                error!("qube bridge stopped: {reason}");
            }
            ctx.request_shutdown();
        }
    }

    fn on_shutdown(&mut self, ctx: &mut dyn Context) {
        self.stop_thread();
        self.on_tick(furuta_runtime::Tick::default(), ctx);
    }
}

impl Drop for QubePlantNode {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::{Inputs, RigSpec};
    use crate::config::BridgeConfig;
    use crate::rig::RigError;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn lateness_is_measured_against_the_rigs_clock_and_a_slow_crystal_is_not_a_stall() {
        let ms = Duration::from_millis(1);
        let mut l = Lateness::new(2 * ms);
        let t0 = l.start;
        // On time: samples 1, 2, 3 arrive at 2, 4, 6 ms.
        assert_eq!([l.sample(t0 + 2 * ms, 0), l.sample(t0 + 4 * ms, 0), l.sample(t0 + 6 * ms, 0)], [0, 0, 0]);
        // A 15 ms stall: samples 4 … 11 (due at 8 … 22 ms) all come at 23 ms, then the loop catches up.
        let late: Vec<u64> = (4..=11).map(|_| l.sample(t0 + 23 * ms, 0)).collect();
        // Each is late by 23 ms − its due time, less the envelope's allowed creep (200 ns a sample).
        assert_eq!(late, (4..=11).map(|k: u64| 23_000_000 - 2_000_000 * k - 200 * (k - 3)).collect::<Vec<_>>());
        assert_eq!(l.sample(t0 + 24 * ms, 0), 0, "sample 12 on time");
        // Lost samples are counted: sample 15 comes after two lost ones, on time at 30 ms.
        assert_eq!(l.sample(t0 + 30 * ms, 2), 0);
        // A card crystal 50 ppm slow (each period 100 ns longer on the CPU's clock) for 10^5
        // samples: the drift (10 ms in all) never shows as lateness.
        let mut slow = Lateness::new(2 * ms);
        let worst = (1..=100_000u64).map(|k| slow.sample(slow.start + Duration::from_nanos(2_000_100 * k), 0)).max().unwrap();
        assert_eq!(worst, 0, "{worst} ns");
    }

    /// A rig whose third read panics; counts its shut-downs.
    struct Panicky {
        reads: u32,
        shut: Arc<AtomicU32>,
    }
    impl Rig for Panicky {
        fn read(&mut self) -> Result<Inputs, RigError> {
            self.reads += 1;
            std::thread::sleep(std::time::Duration::from_millis(2));
            assert!(self.reads < 3, "injected panic in the I/O loop");
            Ok(Inputs { counts: [0, 0], ..Inputs::default() })
        }
        fn reload(&mut self) -> Result<(), RigError> {
            Ok(())
        }
        fn write(&mut self, _: &Outputs) -> Result<(), RigError> {
            Ok(())
        }
        fn shut_down(&mut self) {
            self.shut.fetch_add(1, Ordering::SeqCst);
        }
        fn hardware_id(&self) -> String {
            "panicky".into()
        }
    }
    impl Drop for Panicky {
        fn drop(&mut self) {
            self.shut_down();
        }
    }

    #[test]
    fn a_panic_in_the_io_loop_makes_the_rig_safe_and_stops_the_run_by_name() {
        let shut = Arc::new(AtomicU32::new(0));
        let spec = RigSpec::of(&furuta_plant::PlantConfig::default());
        let bridge = Bridge::new("plant", BridgeConfig::default(), spec, [2.0, 2.0, 5.0, 5.0], 5, true, "panicky");
        let robot = RobotModel::of(&furuta_plant::PlantConfig::default().model);
        let mut node = QubePlantNode::new("plant", Box::new(Panicky { reads: 0, shut: shut.clone() }), bridge, robot);
        let t = std::time::Instant::now();
        while node.signals.fatal.get().is_none() && t.elapsed() < std::time::Duration::from_secs(120) {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(node.signals.fatal.get().unwrap().contains("panicked"), "{:?}", node.signals.fatal.get());
        assert!(fatal_error().is_some(), "the process's exit reports it too");
        assert!(shut.load(Ordering::SeqCst) >= 1, "the rig was shut down while unwinding");
        assert!(node.signals.ended.load(Ordering::SeqCst), "the node asks the executor to stop");
        node.stop_thread();
    }

    #[test]
    fn an_executor_that_falls_behind_stops_the_loop_by_name_and_nothing_handed_over_is_lost() {
        let plant = furuta_plant::PlantConfig::default();
        let bridge = Bridge::new("plant", BridgeConfig::default(), RigSpec::of(&plant), [2.0, 2.0, 5.0, 5.0], 5, false, "at rest")
            .with_inner_loop(crate::InnerLoop::Local(furuta_controller::ControllerConfig::default()));
        let mut node =
            QubePlantNode::with_capacity("plant", Box::new(AtRest { pace: Duration::ZERO }), bridge, RobotModel::of(&plant.model), 64);
        let mut probe = furuta_runtime::Probe::default();
        // An episode far longer than the channel holds, and an executor that takes nothing.
        let request = furuta_msgs::EpisodeRequest { episode_id: 1, duration: 100.0, ..Default::default() };
        node.on_message(topics::EPISODE_REQUEST, &request.into(), &mut probe).unwrap();
        let t = std::time::Instant::now();
        while !node.signals.ended.load(Ordering::SeqCst) && t.elapsed() < Duration::from_secs(120) {
            std::thread::sleep(Duration::from_millis(5));
            if t.elapsed() > Duration::from_millis(200) {
                node.on_tick(furuta_runtime::Tick::default(), &mut probe); // now the executor catches up
            }
        }
        node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        let stop = probe
            .out
            .iter()
            .rev()
            .find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.status[0].message.clone()) } else { None });
        assert!(stop.as_deref().is_some_and(|m| m.contains("fell 64 messages behind")), "{stop:?}");
        // Every state handed over arrived, in order, the last one the fault the evaluator hears.
        let states: Vec<furuta_msgs::QubeState> =
            probe.out.iter().filter_map(|(_, m)| if let Message::QubeState(s) = m { Some(*s) } else { None }).collect();
        let (last, running) = states.split_last().unwrap();
        assert!(running.len() >= 32, "the channel's 64 slots held states and commands: {} states", running.len());
        assert!(running.iter().enumerate().all(|(k, s)| s.step == k as u32), "no state lost or reordered");
        assert!(running.iter().all(|s| s.status == furuta_msgs::QubeState::STATUS_RUNNING));
        assert_eq!(last.status, furuta_msgs::QubeState::STATUS_FAULT, "the evaluator hears the episode end");
        node.stop_thread();
    }

    /// A rig at rest (nothing moves) whose clock ticks every `pace`; zero: as fast as the loop
    /// takes samples.
    struct AtRest {
        pace: Duration,
    }
    impl Rig for AtRest {
        fn read(&mut self) -> Result<Inputs, RigError> {
            std::thread::sleep(self.pace);
            Ok(Inputs::default())
        }
        fn reload(&mut self) -> Result<(), RigError> {
            Ok(())
        }
        fn write(&mut self, _: &Outputs) -> Result<(), RigError> {
            Ok(())
        }
        fn shut_down(&mut self) {}
        fn hardware_id(&self) -> String {
            "at rest".into()
        }
    }

    #[test]
    fn viewers_get_the_simulated_plants_robot_and_a_tf_with_every_joint_state() {
        let plant = furuta_plant::PlantConfig::default();
        let bridge = Bridge::new("plant", BridgeConfig::default(), RigSpec::of(&plant), [2.0, 2.0, 5.0, 5.0], 5, false, "at rest")
            .with_inner_loop(crate::InnerLoop::Local(furuta_controller::ControllerConfig::default()));
        let robot = RobotModel::of(&plant.model);
        let mut node = QubePlantNode::new("plant", Box::new(AtRest { pace: Duration::from_millis(1) }), bridge, robot).with_joint_states(2);
        let interface = node.interface();
        assert!(interface.publishes.iter().any(|t| t.name == topics::COMMAND), "a local loop publishes its commands");
        assert!(!interface.subscribes.iter().any(|t| t.name == topics::COMMAND));
        let mut probe = furuta_runtime::Probe::default();
        node.on_start(&mut probe).unwrap();
        let Some((topic, Message::StringMsg(urdf))) = probe.out.first() else { panic!("{:?}", probe.out) };
        assert_eq!((topic.as_str(), urdf.data.as_str()), (topics::ROBOT_DESCRIPTION, robot.urdf().as_str()), "the plant's URDF");
        // One episode of 5 samples on the rig at rest (hanging, so β = π, 0 V): states 0 … 5 leave
        // the loop; steps 0, 2 and 4 get a joint state and a /tf.
        let request = furuta_msgs::EpisodeRequest { episode_id: 1, duration: 0.01, ..Default::default() };
        node.on_message(topics::EPISODE_REQUEST, &request.into(), &mut probe).unwrap();
        let done = |p: &furuta_runtime::Probe| {
            p.out.iter().any(|(_, m)| matches!(m, Message::QubeState(s) if s.status == furuta_msgs::QubeState::STATUS_DONE))
        };
        let t = std::time::Instant::now();
        while !done(&probe) && t.elapsed() < std::time::Duration::from_secs(120) {
            std::thread::sleep(std::time::Duration::from_millis(5));
            node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        }
        node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        assert!(done(&probe), "the episode ended DONE: {:?}", probe.out);
        let on = |t: &str| probe.out.iter().filter(|(topic, _)| topic == t).map(|(_, m)| m.clone()).collect::<Vec<_>>();
        let (joints, tfs) = (on(topics::JOINT_STATES), on(topics::TF));
        assert_eq!((on(topics::STATE).len(), joints.len(), tfs.len()), (6, 3, 3));
        assert_eq!(on(topics::COMMAND).len(), 5, "states 0 … 4 answered in the loop");
        for (j, tf) in joints.iter().zip(&tfs) {
            let (Message::JointState(j), Message::TFMessage(tf)) = (j, tf) else { panic!("{j:?} {tf:?}") };
            assert_eq!(j.name, [robot::ARM_JOINT, robot::PENDULUM_JOINT]);
            assert_eq!(*tf, robot.transforms(j.header.stamp, j.position[0], j.position[1]));
        }
        node.stop_thread();
    }
}
