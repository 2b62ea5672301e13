//! The plant node shell: the simulated Qube on the graph. It owns the sample clock: it publishes
//! state k (and `/clock`) once it has the command for step k−1 (lockstep), and ends each episode
//! after `duration` or at the first measured |β| beyond the request's failure angle, when the
//! motor is switched off (0 V) as the hardware bridge does.

use furuta_msgs::{Clock, EpisodeRequest, Header, JointState, Message, QubeState, Time};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use tracing::warn;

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

struct Running {
    request: EpisodeRequest,
    plant: Plant,
    step: u32,
    samples: u32,
}

/// The simulated plant as a node.
pub struct PlantNode {
    name: String,
    cfg: PlantConfig,
    profile: String,
    /// Publish `/qube/joint_states` every this many samples (0: never), for viewers.
    joint_state_every: u32,
    episode: Option<Running>,
    /// Sim time in samples since the node started: it runs on across episodes.
    clock_steps: u64,
}

impl std::fmt::Debug for PlantNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlantNode").field("name", &self.name).field("profile", &self.profile).finish()
    }
}

impl PlantNode {
    pub fn new(name: &str, cfg: PlantConfig, profile: &str, joint_state_every: u32) -> Result<Self, crate::PlantError> {
        cfg.validate()?;
        // Fail at start, not at the first episode, on an unknown profile.
        Plant::new(&cfg, profile, "standard", 0, [0.0; 4]).map(|_| ()).or_else(|e| match e {
            crate::PlantError::UnknownScenario { .. } => Ok(()),
            other => Err(other),
        })?;
        Ok(Self { name: name.to_string(), cfg, profile: profile.to_string(), joint_state_every, episode: None, clock_steps: 0 })
    }

    fn now(&self) -> Time {
        Time::from_nanos((self.clock_steps as f64 * self.cfg.sample_time() * 1e9).round() as u64)
    }

    /// Measure, classify and publish the current sample of the running episode.
    fn publish_sample(&mut self, ctx: &mut dyn Context) {
        let stamp = self.now();
        let Some(run) = &mut self.episode else { return };
        let m = run.plant.measure();
        let status = sample_status(run.step, run.samples, m.beta, run.request.failure_angle, run.plant.fault().is_some());
        let state = QubeState {
            stamp,
            episode_id: run.request.episode_id,
            step: run.step,
            alpha: m.alpha,
            beta: m.beta,
            voltage: run.plant.applied_voltage(),
            status,
        };
        ctx.publish(topics::CLOCK, Clock { clock: stamp }.into());
        ctx.publish(topics::STATE, state.into());
        if self.joint_state_every > 0 && run.step % self.joint_state_every == 0 {
            let x = run.plant.state();
            let joints = JointState {
                header: Header { stamp, frame_id: String::new() },
                name: vec!["arm".into(), "pendulum".into()],
                position: vec![m.alpha, m.beta],
                velocity: vec![x[2], x[3]],
                effort: vec![run.plant.applied_voltage()],
            };
            ctx.publish(topics::JOINT_STATES, joints.into());
        }
        if status != QubeState::STATUS_RUNNING {
            self.episode = None; // motor off: nothing more is applied
        }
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
            ],
            subscribes: vec![
                TopicSpec::new(topics::EPISODE_REQUEST, "furuta_msgs/msg/EpisodeRequest", topics::EPISODE),
                TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP),
            ],
        }
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::EpisodeRequest(request) => {
                let plant = Plant::new(&self.cfg, &self.profile, &request.scenario, request.seed, request.initial_state)
                    .map_err(|e| NodeError::new(&self.name, format!("episode {}: {e}", request.episode_id)))?;
                let samples = episode_samples(request.duration, self.cfg.sample_rate_hz);
                self.episode = Some(Running { request: request.clone(), plant, step: 0, samples });
                self.publish_sample(ctx);
                Ok(())
            }
            Message::QubeCommand(command) => {
                let Some(run) = &mut self.episode else {
                    return Ok(()); // a late command for a finished episode: the motor stays off
                };
                if command.episode_id != run.request.episode_id || command.step != run.step {
                    warn!(node = %self.name, episode = command.episode_id, step = command.step, "command out of step: ignored");
                    return Ok(());
                }
                if let Err(error) = run.plant.step(command.voltage) {
                    warn!(node = %self.name, episode = command.episode_id, %error, "plant fault");
                }
                run.step += 1;
                self.clock_steps += 1;
                self.publish_sample(ctx);
                Ok(())
            }
            other => Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        self.episode = None; // motor off
    }
}
