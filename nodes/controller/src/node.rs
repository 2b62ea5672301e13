//! The controller node shell: configures the law from each episode request and answers every
//! running `/qube/state` sample with a `/qube/command`. Without a valid configuration it answers
//! 0 V, so a bad request can never leave a previous law driving the motor.

use furuta_msgs::{Message, QubeCommand, QubeState, Time};
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};

use crate::{Controller, ControllerConfig};

pub struct ControllerNode {
    name: String,
    cfg: ControllerConfig,
    /// A config set while running, taken at the next episode request.
    next_cfg: Option<ControllerConfig>,
    law: Controller,
    episode_id: Option<u32>,
    /// The newest state of an episode whose request has not arrived yet: over DDS the request (from
    /// the evaluator) and the first state (from the plant) come from two processes, in either order.
    early: Option<QubeState>,
}

impl std::fmt::Debug for ControllerNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerNode").field("name", &self.name).field("running", &self.law.is_running()).finish()
    }
}

impl ControllerNode {
    pub fn new(name: &str, cfg: ControllerConfig) -> Result<Self, crate::ControllerError> {
        cfg.validate()?;
        Ok(Self { name: name.to_string(), cfg, next_cfg: None, law: Controller::Idle, episode_id: None, early: None })
    }
}

impl ControllerNode {
    fn answer(&mut self, state: &QubeState, ctx: &mut dyn Context) {
        let voltage = self.law.command(state.alpha, state.beta);
        let stamp = Time::from_nanos(ctx.now_ns());
        ctx.publish(topics::COMMAND, QubeCommand { stamp, episode_id: state.episode_id, step: state.step, voltage }.into());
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
                if let Some(cfg) = self.next_cfg.take() {
                    self.cfg = cfg;
                }
                self.episode_id = Some(request.episode_id);
                let configured = self
                    .law
                    .configure(&self.cfg, request.gains, request.kappa, request.delay_steps)
                    .map_err(|e| NodeError::new(&self.name, format!("episode {}: {e}; commanding 0 V", request.episode_id)));
                // Answer the state that came before its request (even with 0 V after a rejected one).
                if let Some(state) = self.early.take_if(|s| s.episode_id == request.episode_id) {
                    self.answer(&state, ctx);
                }
                configured
            }
            Message::QubeState(state) => {
                if state.status != QubeState::STATUS_RUNNING {
                    // Only the running episode's own final sample stops the law: over DDS the final
                    // sample of episode e (from the plant) may arrive after the request of e + 1
                    // (from the evaluator), and must not stop the law just configured for e + 1.
                    if self.episode_id == Some(state.episode_id) {
                        self.law.stop();
                    }
                    return Ok(());
                }
                if self.episode_id.is_some_and(|current| state.episode_id < current) {
                    return Ok(()); // a late sample of an earlier episode: its plant has moved on
                }
                if self.episode_id != Some(state.episode_id) {
                    // Its request is still on its way: the plant waits (lockstep) or holds 0 V
                    // until its watchdog trips (realtime); either way nothing unsafe is driven.
                    self.early = Some(*state);
                    return Ok(());
                }
                self.answer(state, ctx);
                Ok(())
            }
            other => Err(NodeError::new(&self.name, format!("unexpected {}", other.type_name()))),
        }
    }

    fn on_shutdown(&mut self, _ctx: &mut dyn Context) {
        self.law.stop();
    }

    fn reconfigure(&mut self, params: &furuta_runtime::params::ParamSet) -> Result<(), NodeError> {
        let cfg: ControllerConfig = params.node("controller").map_err(|e| NodeError::new(&self.name, e.to_string()))?;
        cfg.validate().map_err(|e| NodeError::new(&self.name, e.to_string()))?;
        if cfg.sample_rate_hz != self.cfg.sample_rate_hz {
            return Err(NodeError::new(&self.name, "sample_rate_hz is fixed while running"));
        }
        self.next_cfg = Some(cfg);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_msgs::EpisodeRequest;
    use furuta_runtime::Probe;

    fn commands(p: &Probe) -> Vec<QubeCommand> {
        p.messages().filter_map(|m| if let Message::QubeCommand(c) = m { Some(*c) } else { None }).collect()
    }

    fn request(id: u32, gains: [f64; 4]) -> Message {
        EpisodeRequest { episode_id: id, gains, kappa: 1.0, ..Default::default() }.into()
    }

    fn state(id: u32, step: u32, beta: f64) -> Message {
        QubeState { episode_id: id, step, beta, ..Default::default() }.into()
    }

    #[test]
    fn a_state_before_its_request_is_answered_once_the_request_arrives() {
        let mut node = ControllerNode::new("controller", ControllerConfig::default()).unwrap();
        let mut probe = Probe::default();
        node.on_message("", &state(1, 0, 0.1), &mut probe).unwrap();
        assert!(commands(&probe).is_empty(), "no command without the episode's gains");
        node.on_message("", &request(1, [0.0, -10.0, 0.0, 0.0]), &mut probe).unwrap();
        let c = commands(&probe);
        assert_eq!(c.len(), 1);
        assert_eq!((c[0].episode_id, c[0].step), (1, 0));
        assert!((c[0].voltage - -1.0).abs() < 1e-12, "u = θ·x = −10 · 0.1");
    }

    #[test]
    fn a_rejected_request_commands_zero_volts_and_a_final_state_none() {
        let mut node = ControllerNode::new("controller", ControllerConfig::default()).unwrap();
        let mut probe = Probe::default();
        assert!(node.on_message("", &request(2, [0.0, f64::NAN, 0.0, 0.0]), &mut probe).is_err());
        node.on_message("", &state(2, 0, 0.1), &mut probe).unwrap();
        assert_eq!(commands(&probe)[0].voltage, 0.0);
        node.on_message(
            "",
            &QubeState { episode_id: 2, step: 1, status: QubeState::STATUS_FAILED, ..Default::default() }.into(),
            &mut probe,
        )
        .unwrap();
        assert_eq!(commands(&probe).len(), 1, "no answer to a final sample");
    }

    #[test]
    fn new_parameters_take_effect_at_the_next_episode_never_inside_one() {
        let mut node = ControllerNode::new("controller", ControllerConfig::default()).unwrap();
        let mut probe = Probe::default();
        node.on_message("", &request(5, [0.0, -100.0, 0.0, 0.0]), &mut probe).unwrap();
        node.on_message("", &state(5, 0, 0.05), &mut probe).unwrap();
        let mut params = furuta_runtime::params::ParamSet::new();
        params.add_yaml("controller:\n  ros__parameters: {sample_rate_hz: 500.0, velocity_filter_cutoff: 50.0, voltage_limit: 2.0, max_delay_steps: 200}\n", "t").unwrap();
        node.reconfigure(&params).unwrap();
        node.on_message("", &state(5, 1, 0.05), &mut probe).unwrap();
        node.on_message("", &request(6, [0.0, -100.0, 0.0, 0.0]), &mut probe).unwrap();
        node.on_message("", &state(6, 0, 0.05), &mut probe).unwrap();
        let volts: Vec<f64> = commands(&probe).iter().map(|c| c.voltage).collect();
        // u = −100 · 0.05 = −5 V: within the old 10 V limit for all of episode 5, clipped to 2 V from episode 6.
        assert_eq!(volts, [-5.0, -5.0, -2.0]);
        params.set("controller", "sample_rate_hz:=1000.0").unwrap();
        assert!(node.reconfigure(&params).unwrap_err().to_string().contains("sample_rate_hz"));
    }

    #[test]
    fn the_final_sample_of_an_episode_arriving_after_the_next_request_does_not_stop_its_law() {
        // Over DDS the request of episode 4 (evaluator) can beat the final sample of episode 3
        // (plant) to the controller. Episode 4 must still be driven by its own gains.
        let mut node = ControllerNode::new("controller", ControllerConfig::default()).unwrap();
        let mut probe = Probe::default();
        node.on_message("", &request(3, [0.0, -10.0, 0.0, 0.0]), &mut probe).unwrap();
        node.on_message("", &state(3, 0, 0.1), &mut probe).unwrap();
        node.on_message("", &request(4, [0.0, -20.0, 0.0, 0.0]), &mut probe).unwrap();
        let done = QubeState { episode_id: 3, step: 1, status: QubeState::STATUS_DONE, ..Default::default() };
        node.on_message("", &done.into(), &mut probe).unwrap();
        node.on_message("", &state(3, 1, 0.1), &mut probe).unwrap();
        node.on_message("", &state(4, 0, 0.1), &mut probe).unwrap();
        let c = commands(&probe);
        assert_eq!(c.len(), 2, "episode 3's late samples get no answer: {c:?}");
        assert_eq!((c[1].episode_id, c[1].step), (4, 0));
        assert!((c[1].voltage - -2.0).abs() < 1e-12, "u = θ·x = −20 · 0.1, got {}", c[1].voltage);
    }
}
