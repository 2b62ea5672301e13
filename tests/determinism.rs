//! Determinism of the composed simulation, after copper-rs: run A = run B (every message, byte for
//! byte), and A = a re-simulation of A's recorded episode requests by the direct runner.

use std::cell::RefCell;
use std::rc::Rc;

use furuta_e2e::{configs, lqr, scale};
use furuta_evaluator::RobustnessKind;
use furuta_evaluator::node::spec_of_request;
use furuta_graph::{DirectRunner, evaluate_composed};
use furuta_msgs::Message;
use furuta_runtime::{ALL_TOPICS, Context, Interface, Node, NodeError, TopicSpec, topics};

type Stream = Rc<RefCell<Vec<(String, Vec<u8>, Message)>>>;

/// Records every message of the graph as (topic, CDR bytes, message).
struct Tap(Stream);

impl Node for Tap {
    fn name(&self) -> &str {
        "tap"
    }
    fn interface(&self) -> Interface {
        Interface { publishes: vec![], subscribes: vec![TopicSpec::new(ALL_TOPICS, "*", topics::DEFAULT)] }
    }
    fn on_message(&mut self, topic: &str, message: &Message, _: &mut dyn Context) -> Result<(), NodeError> {
        self.0.borrow_mut().push((topic.to_string(), message.to_cdr().unwrap(), message.clone()));
        Ok(())
    }
}

fn run(seed: u64, scenario: &str) -> Vec<(String, Vec<u8>, Message)> {
    let mut cfg = configs();
    cfg.evaluator.seed = seed;
    let stream: Stream = Rc::default();
    let gains = [lqr(&cfg), scale(lqr(&cfg), 0.2)];
    evaluate_composed(&cfg, "nominal", &gains, RobustnessKind::Gain, scenario, vec![Box::new(Tap(stream.clone()))]).unwrap();
    stream.take()
}

#[test]
fn two_runs_publish_the_same_bytes_and_another_seed_does_not() {
    // The noisy scenarios exercise every random draw (initial states, voltage and encoder noise).
    for scenario in ["motor_noise", "encoder_noise"] {
        let a = run(7, scenario);
        let b = run(7, scenario);
        assert!(a.len() > 10_000, "{scenario}: only {} messages", a.len());
        assert_eq!(a.len(), b.len(), "{scenario}: message counts differ");
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(x.0 == y.0 && x.1 == y.1, "{scenario}: message {i} differs: {} vs {}", x.0, y.0);
        }
        let c = run(8, scenario);
        assert!(a.len() != c.len() || a.iter().zip(&c).any(|(x, y)| x.1 != y.1), "{scenario}: the seed changed nothing");
    }
}

#[test]
fn recorded_requests_resimulate_to_the_recorded_results() {
    let cfg = configs();
    let recorded = run(3, "motor_noise");
    let runner = DirectRunner::new(cfg, "nominal").unwrap();
    let mut checked = 0;
    let requests: Vec<_> =
        recorded.iter().filter_map(|(_, _, m)| if let Message::EpisodeRequest(r) = m { Some(r.clone()) } else { None }).collect();
    let results: Vec<_> =
        recorded.iter().filter_map(|(_, _, m)| if let Message::EpisodeResult(r) = m { Some(r.clone()) } else { None }).collect();
    assert_eq!(requests.len(), results.len());
    for (request, result) in requests.iter().zip(&results) {
        assert_eq!(request.episode_id, result.episode_id);
        let spec = spec_of_request(request);
        let outcome = runner.run_episode(&spec, None).unwrap();
        assert_eq!(outcome.mean_reward.to_bits(), result.mean_reward.to_bits(), "episode {}", request.episode_id);
        assert_eq!(
            (outcome.steps, outcome.stable, outcome.failed, outcome.fault),
            (result.steps, result.stable, result.failed, result.fault)
        );
        checked += 1;
    }
    assert!(checked > 40, "only {checked} episodes");
}

#[test]
fn direct_runner_reports_equal_the_composed_graph() {
    let cfg = configs();
    let gains = [lqr(&cfg), scale(lqr(&cfg), 2.0), [0.0, 0.0, 0.0, 0.0]];
    for kind in [RobustnessKind::Gain, RobustnessKind::Delay] {
        let composed = evaluate_composed(&cfg, "nominal", &gains, kind, "encoder_noise", Vec::new()).unwrap();
        let runner = DirectRunner::new(cfg.clone(), "nominal").unwrap();
        for (i, g) in gains.iter().enumerate() {
            let direct = runner.evaluate(i as u32, *g, kind, "encoder_noise").unwrap();
            let graph = &composed.reports[i];
            assert_eq!(direct.without_records(), graph.without_records(), "candidate {i}, {kind:?}");
            let outcomes = |r: &furuta_evaluator::EvaluationReport| r.records.iter().map(|e| e.outcome.clone()).collect::<Vec<_>>();
            assert_eq!(outcomes(&direct), outcomes(graph));
        }
        assert!(!composed.reports[2].stable_nominal, "zero gains cannot balance the pendulum");
    }
}
