//! `furuta bench sim`: speed of the simulated experiment, printed (no timed assertions anywhere).
//! Wall time of a single thread on an otherwise idle core, best of several repetitions.

use std::collections::HashMap;
use std::time::Instant;

use clap::Args;
use furuta_evaluator::{EpisodeSpec, RobustnessKind};
use furuta_graph::{DirectRunner, evaluate_composed};
use furuta_msgs::{Message, QubeCommand, QubeState};
use furuta_runtime::{ComposedExecutor, Context, Interface, Node, NodeError, TopicSpec, topics};

use crate::common::{MeasureArgs, SimArgs, default_lqr};

#[derive(Debug, Args)]
pub struct BenchSimArgs {
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    measure: MeasureArgs,
}

/// Best wall time (s) of `reps` runs of `f`.
fn best<T>(reps: u32, mut f: impl FnMut() -> T) -> f64 {
    (0..reps.max(1))
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Two trivial nodes bouncing a state and a command, to time the executor alone.
struct Bouncer {
    name: &'static str,
    sends: (&'static str, &'static str),
    hears: (&'static str, &'static str),
    left: u32,
}

impl Node for Bouncer {
    fn name(&self) -> &str {
        self.name
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![TopicSpec::new(self.sends.0, self.sends.1, topics::LOOP)],
            subscribes: vec![TopicSpec::new(self.hears.0, self.hears.1, topics::LOOP)],
        }
    }
    fn on_start(&mut self, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if self.sends.0 == topics::STATE {
            ctx.publish(topics::STATE, QubeState::default().into());
        }
        Ok(())
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if self.left == 0 {
            return Ok(());
        }
        self.left -= 1;
        match message {
            Message::QubeState(s) => ctx.publish(topics::COMMAND, QubeCommand { step: s.step, ..Default::default() }.into()),
            Message::QubeCommand(c) => ctx.publish(topics::STATE, QubeState { step: c.step + 1, ..Default::default() }.into()),
            _ => {}
        }
        Ok(())
    }
}

fn routing_ns_per_message(messages: u32) -> f64 {
    let mut exec = ComposedExecutor::new();
    let none = HashMap::new();
    let state = (topics::STATE, "furuta_msgs/msg/QubeState");
    let command = (topics::COMMAND, "furuta_msgs/msg/QubeCommand");
    exec.add(Box::new(Bouncer { name: "plant", sends: state, hears: command, left: messages / 2 }), &none).expect("bench graph");
    exec.add(Box::new(Bouncer { name: "controller", sends: command, hears: state, left: messages / 2 }), &none).expect("bench graph");
    let start = Instant::now();
    let stats = exec.run(None);
    start.elapsed().as_secs_f64() * 1e9 / stats.published as f64
}

pub fn run(args: &BenchSimArgs) -> anyhow::Result<()> {
    let configs = args.sim.configs()?;
    let gains = default_lqr(&configs)?;
    let profile = args.sim.simulated()?;
    let runner = DirectRunner::new(configs.clone(), profile)?;
    let spec = EpisodeSpec {
        episode_id: 0,
        candidate_id: 0,
        gains,
        kappa: 1.0,
        delay_steps: 0,
        duration: configs.evaluator.episode_duration,
        failure_angle: configs.evaluator.failure_angle_deg.to_radians(),
        seed: 1,
        scenario: "standard".into(),
        initial_state: [0.02, 0.02, 0.05, -0.05],
    };
    let outcome = runner.run_episode(&spec, None)?;
    let episode_s = best(args.measure.reps * 20, || runner.run_episode(&spec, None));
    let report = runner.evaluate(0, gains, RobustnessKind::Gain, "standard")?;
    let direct_eval_s = best(args.measure.reps, || runner.evaluate(0, gains, RobustnessKind::Gain, "standard"));
    let composed_eval_s =
        best(args.measure.reps, || evaluate_composed(&configs, profile, &[gains], RobustnessKind::Gain, "standard", Vec::new()));
    let routing_ns = (0..args.measure.reps).map(|_| routing_ns_per_message(2_000_000)).fold(f64::INFINITY, f64::min);
    let steps = outcome.steps;
    if args.measure.json {
        println!(
            "{}",
            serde_json::json!({
                "episode_s": episode_s, "episode_steps": steps, "step_ns": episode_s * 1e9 / steps as f64,
                "evaluation_direct_s": direct_eval_s, "evaluation_composed_s": composed_eval_s,
                "evaluation_episodes": report.episodes, "routing_ns_per_message": routing_ns,
            })
        );
        return Ok(());
    }
    println!(
        "one {} s episode ({steps} steps, LQR, direct runner): {:.3} ms ({:.0} ns/step)",
        spec.duration,
        episode_s * 1e3,
        episode_s * 1e9 / steps as f64
    );
    println!(
        "one candidate evaluation ({} episodes: {} performance + gain-margin search + re-check):",
        report.episodes, configs.evaluator.performance_episodes
    );
    println!("    direct runner   {:.1} ms", direct_eval_s * 1e3);
    println!("    composed graph  {:.1} ms", composed_eval_s * 1e3);
    println!("composed executor routing: {routing_ns:.1} ns per message (two trivial nodes, 2e6 messages)");
    Ok(())
}
