//! The bridge as the graph's plant node: the same name, topics and messages as the simulated plant.
//!
//! The rig's clock (the HIL card's hardware clock, or the simulated twin's deadline clock) paces an
//! I/O thread that owns the rig: each sample it reads, reloads the watchdog, runs the [`Bridge`]
//! core with the newest command, writes the outputs, and queues the messages; then it wakes the
//! executor, whose `on_tick` publishes them. So the loop's timing and safety never wait for the
//! executor or the network; commands and requests reach the thread through a mutex.
//!
//! Every way out goes through the rig's `shut_down` (0 V, amplifier off, LED red, task stopped and
//! deleted, card closed): the node's `on_shutdown` (end of run, SIGINT/SIGTERM), its drop (errors,
//! a panic unwinding the executor), the thread's own exit on a safety stop or HIL error, and a
//! panic in the thread itself (the rig is dropped while unwinding). SIGKILL leaves it to the card's
//! watchdog.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use furuta_msgs::{EpisodeRequest, Header, JointState, Message, QubeCommand, StringMsg};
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

#[derive(Default)]
struct Shared {
    /// Set once the executor runs (`start_own_clock`); until then the thread samples, reloads the
    /// watchdog and keeps the motor off without waking anyone.
    wake: Option<TickWaker>,
    requests: Vec<EpisodeRequest>,
    commands: Vec<QubeCommand>,
    outbox: Vec<(&'static str, Message)>,
    /// The thread has ended (stop or error); the node asks the executor to shut down.
    ended: bool,
}

struct Running {
    quit: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

/// The plant node over a rig.
pub struct QubePlantNode {
    name: String,
    /// Publish `/qube/joint_states` and `/tf` (from the episode's states) every this many samples
    /// (0: never).
    joint_state_every: u32,
    /// The robot model of `/robot_description` and `/tf`, the simulated plant's.
    robot: RobotModel,
    shared: Arc<Mutex<Shared>>,
    running: Option<Running>,
}

impl std::fmt::Debug for QubePlantNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QubePlantNode").field("name", &self.name).field("running", &self.running.is_some()).finish()
    }
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

fn lock(shared: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

impl QubePlantNode {
    /// Starts the I/O thread at once: an armed watchdog must be reloaded from the first sample on,
    /// long before the executor has discovered its peers. `robot` is what viewers are shown
    /// (`/robot_description`, `/tf`).
    pub fn new(name: &str, rig: Box<dyn Rig>, bridge: Bridge, robot: RobotModel) -> Self {
        let shared: Arc<Mutex<Shared>> = Arc::default();
        let quit = Arc::new(AtomicBool::new(false));
        let (s, q) = (shared.clone(), quit.clone());
        let thread = std::thread::Builder::new()
            .name("qube-io".into())
            .spawn(move || {
                let shared = s.clone();
                // A panic in the loop drops the rig while unwinding (its shut_down: 0 V, amplifier
                // off, card closed); then the run stops, naming it, instead of waiting for samples.
                if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| io_loop(rig, bridge, s, q))).is_err() {
                    let _ = FATAL.set("the bridge's I/O thread panicked; the card was made safe and closed".into());
                    let mut st = lock(&shared);
                    st.ended = true;
                    if let Some(w) = &st.wake {
                        w();
                    }
                }
            })
            .expect("cannot start the bridge's I/O thread");
        Self { name: name.to_string(), joint_state_every: 0, robot, shared, running: Some(Running { quit, thread }) }
    }

    /// Also publish `/qube/joint_states` and `/tf` every `n` samples of an episode, for viewers.
    pub fn with_joint_states(mut self, n: u32) -> Self {
        self.joint_state_every = n;
        self
    }

    fn stop_thread(&mut self) {
        if let Some(running) = self.running.take() {
            running.quit.store(true, Ordering::SeqCst);
            if running.thread.join().is_err() {
                error!(node = %self.name, "the bridge's I/O thread panicked; the rig was shut down while unwinding");
            }
        }
    }
}

/// The I/O loop: runs until `quit`, a safety stop or a rig error; the rig is shut down on every way
/// out. Requests that arrive before the executor runs cannot exist (they come through it).
fn io_loop(mut rig: Box<dyn Rig>, mut bridge: Bridge, shared: Arc<Mutex<Shared>>, quit: Arc<AtomicBool>) {
    let wake = |s: &Shared| {
        if let Some(w) = &s.wake {
            w();
        }
    };
    furuta_runtime::ticker::raise_priority();
    let mut out = Vec::new();
    let failure: Option<String> = loop {
        if quit.load(Ordering::SeqCst) {
            break None;
        }
        let inputs = match rig.read() {
            Ok(i) => i,
            Err(e) => break Some(format!("reading the card: {e}")),
        };
        if let Err(e) = rig.reload() {
            break Some(e.to_string());
        }
        {
            let mut s = lock(&shared);
            for r in s.requests.drain(..) {
                bridge.request(r);
            }
            for c in s.commands.drain(..) {
                bridge.command(&c);
            }
        }
        let outputs = bridge.sample(&inputs, now_ns(), &mut out);
        if let Err(e) = rig.write(&outputs) {
            break Some(format!("writing the card: {e}"));
        }
        for (_, m) in &out {
            if let Message::DiagnosticArray(d) = m {
                for status in &d.status {
                    if status.level >= furuta_msgs::DiagnosticStatus::WARN {
                        warn!("{}: {}", status.name, status.message);
                    } else {
                        let values: Vec<String> = status.values.iter().map(|kv| format!("{}={}", kv.key, kv.value)).collect();
                        info!("{}: {} ({})", status.name, status.message, values.join(", "));
                    }
                }
            }
        }
        if !out.is_empty() {
            let mut s = lock(&shared);
            s.outbox.append(&mut out);
            wake(&s);
        }
        if let Some(reason) = bridge.stop_reason() {
            break Some(reason.to_string());
        }
    };
    let _ = rig.write(&Outputs::SAFE);
    rig.shut_down();
    if let Some(reason) = failure {
        error!("qube bridge stopped: {reason}");
        let mut tail = Vec::new();
        bridge.stop(reason.clone(), now_ns(), &mut tail);
        let _ = FATAL.set(reason);
        let mut s = lock(&shared);
        s.outbox.append(&mut tail);
        s.ended = true;
        wake(&s);
    } else {
        info!("qube bridge: stopped on request; 0 V, amplifier off, card closed");
    }
}

impl Node for QubePlantNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![
                TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
                TopicSpec::new(topics::JOINT_STATES, "sensor_msgs/msg/JointState", topics::SENSOR),
                TopicSpec::new(topics::TF, "tf2_msgs/msg/TFMessage", topics::TF_QOS),
                TopicSpec::new(topics::ROBOT_DESCRIPTION, "std_msgs/msg/String", topics::LATCHED),
                TopicSpec::new(topics::DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", topics::DEFAULT),
            ],
            subscribes: vec![
                TopicSpec::new(topics::EPISODE_REQUEST, "furuta_msgs/msg/EpisodeRequest", topics::EPISODE),
                TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP),
            ],
        }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        ctx.publish(topics::ROBOT_DESCRIPTION, StringMsg { data: self.robot.urdf() }.into());
        Ok(())
    }

    fn on_message(&mut self, _topic: &str, message: &Message, _ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::EpisodeRequest(r) => lock(&self.shared).requests.push(r.clone()),
            Message::QubeCommand(c) => lock(&self.shared).commands.push(*c),
            other => return Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
        Ok(())
    }

    fn start_own_clock(&mut self, wake: TickWaker) -> bool {
        let mut s = lock(&self.shared);
        wake();
        s.wake = Some(wake);
        true
    }

    fn on_tick(&mut self, _tick: furuta_runtime::Tick, ctx: &mut dyn Context) {
        let (messages, ended) = {
            let mut s = lock(&self.shared);
            (std::mem::take(&mut s.outbox), s.ended)
        };
        for (topic, m) in messages {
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
                _ => None,
            };
            ctx.publish(topic, m);
            if let Some((j, tf)) = joints {
                ctx.publish(topics::JOINT_STATES, j.into());
                ctx.publish(topics::TF, tf.into());
            }
        }
        if ended {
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
        while fatal_error().is_none() && t.elapsed() < std::time::Duration::from_secs(5) {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(fatal_error().unwrap().contains("panicked"), "{:?}", fatal_error());
        assert!(shut.load(Ordering::SeqCst) >= 1, "the rig was shut down while unwinding");
        assert!(lock(&node.shared).ended, "the node asks the executor to stop");
        node.stop_thread();
    }

    /// A rig at rest: a sample every millisecond, nothing moves.
    struct AtRest;
    impl Rig for AtRest {
        fn read(&mut self) -> Result<Inputs, RigError> {
            std::thread::sleep(std::time::Duration::from_millis(1));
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
        let bridge = Bridge::new("plant", BridgeConfig::default(), RigSpec::of(&plant), [2.0, 2.0, 5.0, 5.0], 5, false, "at rest");
        let robot = RobotModel::of(&plant.model);
        let mut node = QubePlantNode::new("plant", Box::new(AtRest), bridge, robot).with_joint_states(2);
        let mut probe = furuta_runtime::Probe::default();
        node.on_start(&mut probe).unwrap();
        let Some((topic, Message::StringMsg(urdf))) = probe.out.first() else { panic!("{:?}", probe.out) };
        assert_eq!((topic.as_str(), urdf.data.as_str()), (topics::ROBOT_DESCRIPTION, robot.urdf().as_str()), "the plant's URDF");
        // Samples as the I/O thread queues them: steps 0, 2 and 4 get a joint state and a /tf.
        for step in 0..5u32 {
            let stamp = furuta_msgs::Time { sec: 1, nanosec: step * 2_000_000 };
            let state =
                furuta_msgs::QubeState { stamp, step, alpha: 0.1 * step as f64, beta: 3.0 - 0.2 * step as f64, ..Default::default() };
            lock(&node.shared).outbox.push((topics::STATE, state.into()));
        }
        node.on_tick(furuta_runtime::Tick::default(), &mut probe);
        let on = |t: &str| probe.out.iter().filter(|(topic, _)| topic == t).map(|(_, m)| m.clone()).collect::<Vec<_>>();
        let (joints, tfs) = (on(topics::JOINT_STATES), on(topics::TF));
        assert_eq!((on(topics::STATE).len(), joints.len(), tfs.len()), (5, 3, 3));
        for (j, tf) in joints.iter().zip(&tfs) {
            let (Message::JointState(j), Message::TFMessage(tf)) = (j, tf) else { panic!("{j:?} {tf:?}") };
            assert_eq!(j.name, [robot::ARM_JOINT, robot::PENDULUM_JOINT]);
            assert_eq!(*tf, robot.transforms(j.header.stamp, j.position[0], j.position[1]));
        }
        node.stop_thread();
    }
}
