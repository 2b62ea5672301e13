//! The controller node shell: configures the law from each episode request and answers every
//! running `/qube/state` sample with a `/qube/command`. Without a valid configuration it answers
//! 0 V, so a bad request can never leave a previous law driving the motor.

use furuta_msgs::{Message, QubeCommand, QubeState, Time};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};

use crate::{Controller, ControllerConfig};

pub struct ControllerNode {
    name: String,
    cfg: ControllerConfig,
    law: Controller,
    episode_id: Option<u32>,
}

impl std::fmt::Debug for ControllerNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerNode").field("name", &self.name).field("running", &self.law.is_running()).finish()
    }
}

impl ControllerNode {
    pub fn new(name: &str, cfg: ControllerConfig) -> Result<Self, crate::ControllerError> {
        cfg.validate()?;
        Ok(Self { name: name.to_string(), cfg, law: Controller::Idle, episode_id: None })
    }
}

impl Node for ControllerNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![TopicSpec::new(topics::COMMAND, "furuta_msgs/msg/QubeCommand", topics::LOOP)],
            subscribes: vec![
                TopicSpec::new(topics::EPISODE_REQUEST, "furuta_msgs/msg/EpisodeRequest", topics::EPISODE),
                TopicSpec::new(topics::STATE, "furuta_msgs/msg/QubeState", topics::LOOP),
            ],
        }
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::EpisodeRequest(request) => {
                self.episode_id = Some(request.episode_id);
                self.law
                    .configure(&self.cfg, request.gains, request.kappa, request.delay_steps)
                    .map_err(|e| NodeError::new(&self.name, format!("episode {}: {e}; commanding 0 V", request.episode_id)))
            }
            Message::QubeState(state) => {
                if state.status != QubeState::STATUS_RUNNING {
                    self.law.stop();
                    return Ok(());
                }
                let voltage = if self.episode_id == Some(state.episode_id) { self.law.command(state.alpha, state.beta) } else { 0.0 };
                let stamp = Time::from_nanos(ctx.now_ns());
                ctx.publish(topics::COMMAND, QubeCommand { stamp, episode_id: state.episode_id, step: state.step, voltage }.into());
                Ok(())
            }
            other => Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        self.law.stop();
    }
}
