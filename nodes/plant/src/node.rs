//! The plant node shell: the simulated Qube on the graph. It owns the sample clock, in one of two
//! timing modes:
//! - **lockstep** (default): it publishes state k (and `/clock`, sim time) once it has the command
//!   answering state k−1; nothing depends on wall time.
//! - **realtime**: the executor calls `on_tick` every Ts on absolute deadlines. At tick k the plant
//!   has run [k−1, k] under the held voltage; it publishes state k (stamped with the system clock)
//!   and then holds the newest command it has received — the answer to state k−1 — until tick k+1
//!   (zero-order hold; so a distributed loop has one sample of transport delay, which the evaluator
//!   measures). When the newest command is `hold_limit` samples old (a controller that died, a
//!   network that stalled), the plant applies 0 V and ends the episode with STATUS_COMM_FAULT.
//!
//! Either way an episode ends after `duration`, or at the first measured |β| beyond the request's
//! failure angle, when the motor is switched off (0 V) as the hardware bridge does.
//!
//! For viewers it publishes the robot model on `/robot_description` once at start (latched), and,
//! when `joint_state_every` > 0, `/qube/joint_states` and `/tf` (the same measured angles, the
//! same stamp) every that many samples.

use furuta_msgs::{
    Clock, DiagnosticArray, DiagnosticStatus, EpisodeRequest, Header, JointState, KeyValue, Message, QubeState, StringMsg, Time,
};
use furuta_runtime::{Context, Interface, Node, NodeError, Tick, TopicSpec, ticker::percentile, topics};
use tracing::warn;

use crate::robot::{self, RobotModel};
use crate::{Plant, PlantConfig};

/// The status of sample `step` of an episode of `samples` samples (steps 0 … samples−1 are answered
/// by the controller; sample `samples` closes the episode). The plant node and the direct runner
/// share this rule so that both end episodes alike.
pub fn sample_status(step: u32, samples: u32, beta_measured: f64, failure_angle: f64, faulted: bool) -> u8 {
    if faulted {
        QubeState::STATUS_FAULT
    } else if step >= samples {
        QubeState::STATUS_DONE
    } else if failure_angle > 0.0 && beta_measured.abs() > failure_angle {
        QubeState::STATUS_FAILED
    } else {
        QubeState::STATUS_RUNNING
    }
}

/// Samples in an episode of `duration` s at `rate_hz`.
pub fn episode_samples(duration: f64, rate_hz: f64) -> u32 {
    (duration * rate_hz).round().max(0.0) as u32
}

/// How the plant's clock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    Lockstep,
    /// Ticks from the executor; a command older than `hold_limit` samples is a communication fault.
    Realtime {
        hold_limit: u32,
    },
}

struct Running {
    request: EpisodeRequest,
    plant: Plant,
    step: u32,
    samples: u32,
    /// Realtime: the newest command of this episode (step answered, voltage).
    latest: Option<(u32, f64)>,
    /// Realtime: the voltage held until the next tick.
    held: f64,
    /// Realtime: how late each sample was taken, and how late the clock fired (µs), for `/diagnostics`.
    lateness_us: Vec<f64>,
    clock_lateness_us: Vec<f64>,
    started: bool,
}

/// The simulated plant as a node.
pub struct PlantNode {
    name: String,
    cfg: PlantConfig,
    /// A config set while running, taken at the next episode request.
    next_cfg: Option<PlantConfig>,
    profile: String,
    timing: Timing,
    /// Publish `/qube/joint_states` and `/tf` every this many samples (0: never), for viewers.
    joint_state_every: u32,
    robot: RobotModel,
    episode: Option<Running>,
    /// Sim time in samples since the node started: it runs on across episodes (lockstep).
    clock_steps: u64,
}

impl std::fmt::Debug for PlantNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantNode").field("name", &self.name).field("profile", &self.profile).field("timing", &self.timing).finish()
    }
}

impl PlantNode {
    pub fn new(name: &str, cfg: PlantConfig, profile: &str, joint_state_every: u32) -> Result<Self, crate::PlantError> {
        cfg.validate()?;
        // Fail at start, not at the first episode, on an unknown profile.
        if !matches!(profile, "nominal" | "twin") {
            return Err(crate::PlantError::UnknownProfile { name: profile.to_string() });
        }
        let robot = RobotModel::of(&cfg.model);
        Ok(Self {
            name: name.to_string(),
            cfg,
            next_cfg: None,
            profile: profile.to_string(),
            timing: Timing::Lockstep,
            joint_state_every,
            robot,
            episode: None,
            clock_steps: 0,
        })
    }

    /// Switch to realtime timing (the executor must deliver ticks).
    pub fn realtime(mut self, hold_limit: u32) -> Self {
        self.timing = Timing::Realtime { hold_limit: hold_limit.max(1) };
        self
    }

    fn stamp(&self, ctx: &dyn Context) -> Time {
        match self.timing {
            Timing::Lockstep => Time::from_nanos((self.clock_steps as f64 * self.cfg.sample_time() * 1e9).round() as u64),
            Timing::Realtime { .. } => Time::from_nanos(ctx.now_ns()),
        }
    }

    /// Measure, classify and publish the current sample of the running episode; `forced` overrides
    /// the status (a communication fault).
    fn publish_sample(&mut self, forced: Option<u8>, ctx: &mut dyn Context) {
        let stamp = self.stamp(ctx);
        let Some(run) = &mut self.episode else { return };
        let m = run.plant.measure();
        let status =
            forced.unwrap_or_else(|| sample_status(run.step, run.samples, m.beta, run.request.failure_angle, run.plant.fault().is_some()));
        let state = QubeState {
            stamp,
            episode_id: run.request.episode_id,
            step: run.step,
            alpha: m.alpha,
            beta: m.beta,
            voltage: run.plant.applied_voltage(),
            status,
        };
        if self.timing == Timing::Lockstep {
            ctx.publish(topics::CLOCK, Clock { clock: stamp }.into());
        }
        ctx.publish(topics::STATE, state.into());
        if self.joint_state_every > 0 && run.step % self.joint_state_every == 0 {
            let x = run.plant.state();
            let joints = JointState {
                header: Header { stamp, frame_id: String::new() },
                name: vec![robot::ARM_JOINT.into(), robot::PENDULUM_JOINT.into()],
                position: vec![m.alpha, m.beta],
                velocity: vec![x[2], x[3]],
                effort: vec![run.plant.applied_voltage()],
            };
            ctx.publish(topics::JOINT_STATES, joints.into());
            ctx.publish(topics::TF, self.robot.transforms(stamp, m.alpha, m.beta).into());
        }
        if status != QubeState::STATUS_RUNNING {
            // Motor off: nothing more is applied.
            if let Some(run) = self.episode.take()
                && !run.lateness_us.is_empty()
            {
                ctx.publish(topics::DIAGNOSTICS, diagnostics(&self.name, &run, status, stamp).into());
            }
        }
    }

    /// Realtime: one tick of the plant's clock.
    fn tick(&mut self, tick: Tick, hold_limit: u32, ctx: &mut dyn Context) {
        let Some(run) = &mut self.episode else { return };
        run.lateness_us.push(tick.lateness_ns as f64 * 1e-3);
        run.clock_lateness_us.push(tick.clock_lateness_ns as f64 * 1e-3);
        if !run.started {
            run.started = true;
            run.held = 0.0;
            return self.publish_sample(None, ctx);
        }
        if let Err(error) = run.plant.step(run.held) {
            warn!(node = %self.name, episode = run.request.episode_id, %error, "plant fault");
        }
        run.step += 1;
        // The newest command should answer the previous sample; one that old or older by
        // `hold_limit` samples means the loop is broken.
        let age = match run.latest {
            Some((answered, _)) => (run.step - 1).saturating_sub(answered),
            None => run.step,
        };
        if age >= hold_limit {
            warn!(node = %self.name, episode = run.request.episode_id, step = run.step, age, "no fresh command: 0 V, episode aborted");
            run.held = 0.0;
            return self.publish_sample(Some(QubeState::STATUS_COMM_FAULT), ctx);
        }
        run.held = run.latest.map_or(0.0, |(_, v)| v);
        self.publish_sample(None, ctx);
    }
}

fn diagnostics(node: &str, run: &Running, status: u8, stamp: Time) -> DiagnosticArray {
    let mut lateness = run.lateness_us.clone();
    let (p50, p99, max) = (percentile(&mut lateness, 50.0), percentile(&mut lateness, 99.0), percentile(&mut lateness, 100.0));
    let mut clock = run.clock_lateness_us.clone();
    let (c50, c99, cmax) = (percentile(&mut clock, 50.0), percentile(&mut clock, 99.0), percentile(&mut clock, 100.0));
    let level = if status == QubeState::STATUS_COMM_FAULT { DiagnosticStatus::ERROR } else { DiagnosticStatus::OK };
    let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
    DiagnosticArray {
        header: Header { stamp, frame_id: String::new() },
        status: vec![DiagnosticStatus {
            level,
            name: format!("{node}: loop timing"),
            message: if status == QubeState::STATUS_COMM_FAULT {
                "stale commands: episode aborted at 0 V".into()
            } else {
                "episode ended".into()
            },
            hardware_id: "sim".into(),
            values: vec![
                kv("episode_id", run.request.episode_id.to_string()),
                kv("ticks", run.lateness_us.len().to_string()),
                kv("tick_lateness_p50_us", format!("{p50:.1}")),
                kv("tick_lateness_p99_us", format!("{p99:.1}")),
                kv("tick_lateness_max_us", format!("{max:.1}")),
                kv("clock_jitter_p50_us", format!("{c50:.1}")),
                kv("clock_jitter_p99_us", format!("{c99:.1}")),
                kv("clock_jitter_max_us", format!("{cmax:.1}")),
                kv("status", status.to_string()),
            ],
        }],
    }
}

impl Node for PlantNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![
                TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
                TopicSpec::new(topics::CLOCK, "rosgraph_msgs/msg/Clock", topics::CLOCK_QOS),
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

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::EpisodeRequest(request) => {
                if let Some(cfg) = self.next_cfg.take() {
                    // New dimensions: viewers get the model that the episode will move.
                    if cfg.model != self.cfg.model {
                        self.robot = RobotModel::of(&cfg.model);
                        ctx.publish(topics::ROBOT_DESCRIPTION, StringMsg { data: self.robot.urdf() }.into());
                    }
                    self.cfg = cfg;
                }
                let plant = Plant::new(&self.cfg, &self.profile, &request.scenario, request.seed, request.initial_state)
                    .map_err(|e| NodeError::new(&self.name, format!("episode {}: {e}", request.episode_id)))?;
                let samples = episode_samples(request.duration, self.cfg.sample_rate_hz);
                self.episode = Some(Running {
                    request: request.clone(),
                    plant,
                    step: 0,
                    samples,
                    latest: None,
                    held: 0.0,
                    lateness_us: Vec::new(),
                    clock_lateness_us: Vec::new(),
                    started: false,
                });
                if self.timing == Timing::Lockstep {
                    self.publish_sample(None, ctx);
                }
                Ok(())
            }
            Message::QubeCommand(command) => {
                let Some(run) = &mut self.episode else {
                    return Ok(()); // a late command for a finished episode: the motor stays off
                };
                if command.episode_id != run.request.episode_id {
                    return Ok(());
                }
                if let Timing::Realtime { .. } = self.timing {
                    if run.latest.is_none_or(|(answered, _)| command.step > answered) {
                        run.latest = Some((command.step, command.voltage));
                    }
                    return Ok(());
                }
                if command.step != run.step {
                    warn!(node = %self.name, episode = command.episode_id, step = command.step, expected = run.step, "command out of step: ignored");
                    return Ok(());
                }
                if let Err(error) = run.plant.step(command.voltage) {
                    warn!(node = %self.name, episode = command.episode_id, %error, "plant fault");
                }
                run.step += 1;
                self.clock_steps += 1;
                self.publish_sample(None, ctx);
                Ok(())
            }
            other => Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        self.episode = None; // motor off
    }

    fn reconfigure(&mut self, params: &furuta_runtime::params::ParamSet) -> Result<(), NodeError> {
        let cfg: PlantConfig = params.node("plant").map_err(|e| NodeError::new(&self.name, e.to_string()))?;
        cfg.validate().map_err(|e| NodeError::new(&self.name, e.to_string()))?;
        // The clock (realtime ticks, episode lengths in samples) runs at the rate it started with.
        if cfg.sample_rate_hz != self.cfg.sample_rate_hz {
            return Err(NodeError::new(&self.name, "sample_rate_hz is fixed while running"));
        }
        self.next_cfg = Some(cfg);
        Ok(())
    }

    fn tick_period(&self) -> Option<std::time::Duration> {
        match self.timing {
            Timing::Lockstep => None,
            Timing::Realtime { .. } => Some(std::time::Duration::from_secs_f64(self.cfg.sample_time())),
        }
    }

    fn on_tick(&mut self, tick: Tick, ctx: &mut dyn Context) {
        if let Timing::Realtime { hold_limit } = self.timing {
            self.tick(tick, hold_limit, ctx);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_msgs::QubeCommand;
    use furuta_runtime::Probe;

    fn request() -> Message {
        EpisodeRequest {
            episode_id: 4,
            duration: 1.0,
            failure_angle: 0.35,
            scenario: "standard".into(),
            initial_state: [0.0, 0.01, 0.0, 0.0],
            kappa: 1.0,
            ..Default::default()
        }
        .into()
    }

    fn states(p: &Probe) -> Vec<QubeState> {
        p.out.iter().filter_map(|(_, m)| if let Message::QubeState(s) = m { Some(*s) } else { None }).collect()
    }

    #[test]
    fn realtime_holds_the_newest_command_and_aborts_on_stale_ones() {
        let mut node = PlantNode::new("plant", PlantConfig::default(), "nominal", 0).unwrap().realtime(5);
        assert_eq!(node.tick_period(), Some(std::time::Duration::from_millis(2)));
        let mut probe = Probe::default();
        node.on_message("", &request(), &mut probe).unwrap();
        assert!(states(&probe).is_empty(), "realtime publishes on ticks only");
        node.on_tick(Tick::default(), &mut probe); // state 0
        for k in 0..3u32 {
            node.on_message("", &QubeCommand { episode_id: 4, step: k, voltage: 2.0, ..Default::default() }.into(), &mut probe).unwrap();
            node.on_tick(Tick::default(), &mut probe);
        }
        let s = states(&probe);
        assert_eq!(s.iter().map(|s| s.step).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
        // The voltage reported with state k is the one held over [k−1, k]: 0 V until the first
        // command has been held for a whole sample.
        assert_eq!(s.iter().map(|s| s.voltage).collect::<Vec<_>>(), vec![0.0, 0.0, 2.0, 2.0]);
        // The controller dies: no command for steps 3, 4, … The 5th tick after the last answered
        // state (2) sees a command 5 samples old: 0 V, comm fault, episode over.
        for _ in 0..10 {
            node.on_tick(Tick::default(), &mut probe);
        }
        let s = states(&probe);
        let last = s.last().unwrap();
        assert_eq!((last.step, last.status), (2 + 5 + 1, QubeState::STATUS_COMM_FAULT));
        assert!(s[..s.len() - 1].iter().all(|s| s.status == QubeState::STATUS_RUNNING));
        let diag = probe
            .out
            .iter()
            .find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None })
            .expect("diagnostics at the episode's end");
        assert_eq!(diag.status[0].level, DiagnosticStatus::ERROR);
        // After the fault nothing is stepped or published any more.
        let count = states(&probe).len();
        node.on_tick(Tick::default(), &mut probe);
        assert_eq!(states(&probe).len(), count);
    }

    #[test]
    fn lockstep_ignores_ticks_and_out_of_step_commands() {
        let mut node = PlantNode::new("plant", PlantConfig::default(), "nominal", 0).unwrap();
        assert_eq!(node.tick_period(), None);
        let mut probe = Probe::default();
        node.on_message("", &request(), &mut probe).unwrap();
        node.on_tick(Tick::default(), &mut probe);
        node.on_message("", &QubeCommand { episode_id: 4, step: 7, voltage: 1.0, ..Default::default() }.into(), &mut probe).unwrap();
        node.on_message("", &QubeCommand { episode_id: 9, step: 0, voltage: 1.0, ..Default::default() }.into(), &mut probe).unwrap();
        assert_eq!(states(&probe).len(), 1, "only the episode's first state");
        node.on_message("", &QubeCommand { episode_id: 4, step: 0, voltage: 1.0, ..Default::default() }.into(), &mut probe).unwrap();
        assert_eq!(states(&probe).iter().map(|s| s.step).collect::<Vec<_>>(), vec![0, 1]);
        assert!(PlantNode::new("plant", PlantConfig::default(), "hardware", 0).is_err());
    }

    #[test]
    fn viewers_get_the_robot_once_and_a_tf_with_every_joint_state() {
        let mut node = PlantNode::new("plant", PlantConfig::default(), "nominal", 5).unwrap();
        let mut probe = Probe::default();
        node.on_start(&mut probe).unwrap();
        node.on_message("", &request(), &mut probe).unwrap();
        for k in 0..20u32 {
            node.on_message("", &QubeCommand { episode_id: 4, step: k, voltage: 1.0, ..Default::default() }.into(), &mut probe).unwrap();
        }
        let on = |topic: &str| probe.out.iter().filter(|(t, _)| t == topic).map(|(_, m)| m.clone()).collect::<Vec<_>>();
        let description = on(topics::ROBOT_DESCRIPTION);
        assert_eq!(description.len(), 1);
        assert!(matches!(&description[0], Message::StringMsg(s) if s.data.contains("<robot name=\"qube_servo2\">")));
        let (joints, tfs) = (on(topics::JOINT_STATES), on(topics::TF));
        assert_eq!(joints.len(), 5, "steps 0, 5, 10, 15, 20");
        assert_eq!(joints.len(), tfs.len());
        let robot = RobotModel::of(&PlantConfig::default().model);
        for (j, tf) in joints.iter().zip(&tfs) {
            let (Message::JointState(j), Message::TFMessage(tf)) = (j, tf) else { panic!("{j:?} {tf:?}") };
            assert_eq!(*tf, robot.transforms(j.header.stamp, j.position[0], j.position[1]));
        }
    }
}
