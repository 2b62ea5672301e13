//! The composed graph: plant, controller and evaluator nodes (and whatever else the caller adds)
//! in one process, routed in lockstep by the composed executor.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

use furuta_controller::node::ControllerNode;
use furuta_evaluator::RobustnessKind;
use furuta_evaluator::node::EvaluatorNode;
use furuta_msgs::{Candidate, Evaluation, Message};
use furuta_plant::node::PlantNode;
use furuta_runtime::{ComposedExecutor, Context, Interface, Node, NodeError, RunStats, TopicSpec, topics};

use crate::{Configs, GraphError};

/// Publishes a fixed list of candidates at start and stops the graph once all are evaluated:
/// the optimiser's place in `furuta evaluate`.
#[derive(Debug)]
pub struct CandidateSource {
    candidates: Vec<Candidate>,
    pub evaluations: Vec<Evaluation>,
}

impl CandidateSource {
    pub fn new(gains: &[[f64; 4]], method: &str) -> Self {
        let candidates =
            gains.iter().enumerate().map(|(i, g)| Candidate { candidate_id: i as u32, gains: *g, method: method.to_string() }).collect();
        Self { candidates, evaluations: Vec::new() }
    }

    /// The same candidates numbered from `first` (a candidate's id seeds its episodes, so a
    /// training's evaluation is reproduced under its own id).
    pub fn numbered_from(mut self, first: u32) -> Self {
        for (i, c) in self.candidates.iter_mut().enumerate() {
            c.candidate_id = first + i as u32;
        }
        self
    }
}

impl Node for CandidateSource {
    fn name(&self) -> &str {
        "candidates"
    }

    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![TopicSpec::new(topics::CANDIDATE, "furuta_msgs/msg/Candidate", topics::OPTIMIZATION)],
            subscribes: vec![TopicSpec::new(topics::EVALUATION, "furuta_msgs/msg/Evaluation", topics::OPTIMIZATION)],
        }
    }

    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        for candidate in &self.candidates {
            ctx.publish(topics::CANDIDATE, candidate.clone().into());
        }
        if self.candidates.is_empty() {
            ctx.request_shutdown();
        }
        Ok(())
    }

    fn on_message(&mut self, _topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Message::Evaluation(evaluation) = message {
            self.evaluations.push(evaluation.clone());
            if self.evaluations.len() == self.candidates.len() {
                ctx.request_shutdown();
            }
        }
        Ok(())
    }
}

/// Shares a node with the caller after an executor has taken it (the caller keeps the `Rc` and
/// reads the node's results once the run is over).
pub struct Shared<N> {
    name: String,
    inner: Rc<RefCell<N>>,
}

impl<N> std::fmt::Debug for Shared<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared").field("name", &self.name).finish()
    }
}

impl<N: Node> Shared<N> {
    pub fn boxed(inner: &Rc<RefCell<N>>) -> Box<Self> {
        let name = inner.borrow().name().to_string();
        Box::new(Self { name, inner: inner.clone() })
    }
}

impl<N: Node> Node for Shared<N> {
    fn name(&self) -> &str {
        &self.name
    }
    fn interface(&self) -> Interface {
        self.inner.borrow().interface()
    }
    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.inner.borrow_mut().on_start(ctx)
    }
    fn on_message(&mut self, topic: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        self.inner.borrow_mut().on_message(topic, message, ctx)
    }
    fn on_shutdown(&mut self, ctx: &mut dyn Context) {
        self.inner.borrow_mut().on_shutdown(ctx)
    }
    fn tick_period(&self) -> Option<std::time::Duration> {
        self.inner.borrow().tick_period()
    }
    fn on_tick(&mut self, tick: furuta_runtime::Tick, ctx: &mut dyn Context) {
        self.inner.borrow_mut().on_tick(tick, ctx)
    }
}

/// The result of evaluating candidates over the composed graph.
#[derive(Debug, Clone)]
pub struct ComposedEvaluation {
    pub evaluations: Vec<Evaluation>,
    pub reports: Vec<furuta_evaluator::EvaluationReport>,
    pub stats: RunStats,
}

/// Evaluate `gains` one after the other over the composed graph (candidate source → evaluator →
/// controller + plant). `extra` nodes (a recorder, a tap) see every topic they subscribe to.
pub fn evaluate_composed(
    configs: &Configs,
    profile: &str,
    gains: &[[f64; 4]],
    kind: RobustnessKind,
    scenario: &str,
    extra: Vec<Box<dyn Node>>,
) -> Result<ComposedEvaluation, GraphError> {
    evaluate_composed_from(0, configs, profile, gains, kind, scenario, extra)
}

/// [`evaluate_composed`] with the candidates numbered from `first_candidate`.
pub fn evaluate_composed_from(
    first_candidate: u32,
    configs: &Configs,
    profile: &str,
    gains: &[[f64; 4]],
    kind: RobustnessKind,
    scenario: &str,
    extra: Vec<Box<dyn Node>>,
) -> Result<ComposedEvaluation, GraphError> {
    // The plant would only find out at the first episode, inside the graph.
    configs.plant.scenario(scenario)?;
    let source = Rc::new(RefCell::new(CandidateSource::new(gains, "manual").numbered_from(first_candidate)));
    let evaluator = Rc::new(RefCell::new(EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, scenario)?));
    let mut exec = ComposedExecutor::new();
    let none = HashMap::new();
    exec.add(Shared::boxed(&source), &none)?;
    exec.add(Shared::boxed(&evaluator), &none)?;
    exec.add(Box::new(ControllerNode::new("controller", configs.controller.clone())?), &none)?;
    exec.add(Box::new(PlantNode::new("plant", configs.plant.clone(), profile, 0)?), &none)?;
    for node in extra {
        exec.add(node, &none)?;
    }
    exec.run(None);
    let stats = exec.shutdown();
    let evaluations = std::mem::take(&mut source.borrow_mut().evaluations);
    if evaluations.len() != gains.len() {
        return Err(GraphError::Run(format!(
            "graph stopped with {} of {} evaluations (node errors: {})",
            evaluations.len(),
            gains.len(),
            stats.node_errors
        )));
    }
    let reports = std::mem::take(&mut evaluator.borrow_mut().reports);
    Ok(ComposedEvaluation { evaluations, reports, stats })
}

#[cfg(test)]
mod tests {
    use super::*;
    use furuta_optimizer::node::OptimizerNode;

    #[test]
    fn the_graph_topic_table_is_what_the_nodes_declare() {
        let configs = Configs::load(&[]).unwrap();
        let optimizer = furuta_optimizer::Optimizer::new(crate::train::optimizer_config(&configs).unwrap()).unwrap();
        let mut exec = ComposedExecutor::new();
        let none = HashMap::new();
        exec.add(Box::new(OptimizerNode::new("optimizer", optimizer, "mobo-gm", vec![])), &none).unwrap();
        exec.add(Box::new(EvaluatorNode::new("evaluator", configs.evaluator.clone(), RobustnessKind::Gain, "standard").unwrap()), &none)
            .unwrap();
        exec.add(Box::new(ControllerNode::new("controller", configs.controller.clone()).unwrap()), &none).unwrap();
        exec.add(Box::new(PlantNode::new("plant", configs.plant.clone(), "nominal", 1).unwrap()), &none).unwrap();
        let key = |t: &TopicSpec| (t.name.clone(), t.type_name, format!("{:?}", t.qos));
        let mut declared: Vec<_> = exec.topics().iter().map(key).collect();
        // `/rosout` is written by each DDS node's ROS 2 logger, not declared by a node.
        let mut table: Vec<_> = topics::graph().iter().filter(|t| t.name != topics::ROSOUT).map(key).collect();
        declared.sort();
        table.sort();
        assert_eq!(declared, table);
    }
}
