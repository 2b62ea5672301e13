//! `furuta bench realtime`: the realtime loop over DDS on loopback — the plant on its own 500 Hz
//! clock and the controller in two processes, the evaluator here — measured from the stamps of
//! every state and the command that answers it (one system clock), and from the plant's tick
//! lateness reported on /diagnostics. Prints figures; asserts nothing.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use clap::Args;
use furuta_dds::{DdsOptions, Ready, run_nodes};
use furuta_evaluator::RobustnessKind;
use furuta_evaluator::node::EvaluatorNode;
use furuta_graph::{CandidateSource, Shared};
use furuta_launch::{LaunchPlan, NodeProcess, Supervisor};
use furuta_msgs::{DiagnosticArray, Message, QubeCommand, QubeState, RosMessage};
use furuta_runtime::ticker::percentile;
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};

use crate::common::{SimArgs, default_lqr};

#[derive(Debug, Args)]
pub struct BenchRealtimeArgs {
    /// Episodes of 5 s.
    #[arg(long, default_value_t = 4)]
    episodes: u32,
    /// DDS domain (loopback only).
    #[arg(long, default_value_t = 155)]
    domain: u16,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Default)]
struct Stamps {
    states: std::collections::HashMap<(u32, u32), i64>,
    latencies_us: Vec<f64>,
    tick_p99_us: Vec<f64>,
    tick_max_us: Vec<f64>,
    clock_p99_us: Vec<f64>,
    clock_max_us: Vec<f64>,
    faults: u32,
}

impl Node for Stamps {
    fn name(&self) -> &str {
        "stamps"
    }
    fn interface(&self) -> Interface {
        Interface {
            publishes: vec![],
            subscribes: vec![
                TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::COMMAND, QubeCommand::TYPE_NAME, topics::LOOP),
                TopicSpec::new(topics::DIAGNOSTICS, DiagnosticArray::TYPE_NAME, topics::DEFAULT),
            ],
        }
    }
    fn on_message(&mut self, _: &str, message: &Message, _: &mut dyn Context) -> Result<(), NodeError> {
        match message {
            Message::QubeState(s) => {
                self.states.insert((s.episode_id, s.step), s.stamp.as_nanos());
                self.faults += u32::from(s.status == QubeState::STATUS_COMM_FAULT);
            }
            Message::QubeCommand(c) => {
                if let Some(sent) = self.states.remove(&(c.episode_id, c.step)) {
                    self.latencies_us.push((c.stamp.as_nanos() - sent) as f64 * 1e-3);
                }
            }
            Message::DiagnosticArray(d) => {
                for status in d.status.iter().filter(|s| s.name.ends_with("loop timing")) {
                    let value = |key: &str| status.values.iter().find(|kv| kv.key == key).and_then(|kv| kv.value.parse::<f64>().ok());
                    if let (Some(p99), Some(max), Some(c99), Some(cmax)) = (
                        value("tick_lateness_p99_us"),
                        value("tick_lateness_max_us"),
                        value("clock_jitter_p99_us"),
                        value("clock_jitter_max_us"),
                    ) {
                        self.tick_p99_us.push(p99);
                        self.tick_max_us.push(max);
                        self.clock_p99_us.push(c99);
                        self.clock_max_us.push(cmax);
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }
}

pub fn run(args: &BenchRealtimeArgs) -> anyhow::Result<()> {
    let mut configs = args.sim.configs()?;
    configs.evaluator.performance_episodes = args.episodes;
    let gains = default_lqr(&configs)?;
    let exe = std::env::current_exe()?;
    let process =
        |kind: &str, extra: &[&str]| NodeProcess::furuta_node(kind, extra.iter().flat_map(|p| ["-p".to_string(), p.to_string()]).collect());
    let plan = LaunchPlan {
        file: "furuta bench realtime".into(),
        args: Default::default(),
        nodes: vec![process("plant", &["timing:=realtime"]), process("controller", &[])],
        env: vec![("ROS_DOMAIN_ID".into(), args.domain.to_string()), ("ROS_AUTOMATIC_DISCOVERY_RANGE".into(), "LOCALHOST".into())],
    };
    let supervisor = Supervisor::start(&plan, |_| exe.clone())?;
    let stamps = Rc::new(RefCell::new(Stamps::default()));
    let source = Rc::new(RefCell::new(CandidateSource::new(&[gains], "bench")));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), RobustnessKind::None, "standard")?;
    let mut opts = DdsOptions::localhost(args.domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(30);
    let run = run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&stamps)], &opts);
    supervisor.stop();
    run?;
    let mut s = stamps.borrow_mut();
    let n = s.latencies_us.len();
    let (p50, p99, max) =
        (percentile(&mut s.latencies_us, 50.0), percentile(&mut s.latencies_us, 99.0), percentile(&mut s.latencies_us, 100.0));
    let tick_p99 = s.tick_p99_us.iter().copied().fold(0.0, f64::max);
    let tick_max = s.tick_max_us.iter().copied().fold(0.0, f64::max);
    let clock_p99 = s.clock_p99_us.iter().copied().fold(0.0, f64::max);
    let clock_max = s.clock_max_us.iter().copied().fold(0.0, f64::max);
    println!("realtime loop over DDS (plant and controller in two processes, loopback), {} episodes of 5 s:", args.episodes);
    println!("  state -> command latency over {n} steps: p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us");
    println!("  plant clock jitter (500 Hz clock thread, absolute deadlines): worst episode p99 {clock_p99:.0} us, max {clock_max:.0} us");
    println!(
        "  plant sample lateness (deadline -> sample taken on the executor thread): worst episode p99 {tick_p99:.0} us, max {tick_max:.0} us"
    );
    println!("  communication faults: {}", s.faults);
    if let Some(e) = source.borrow().evaluations.first() {
        println!("  LQR performance under realtime timing: return {:.4} (normalised {:.4})", e.performance_raw, e.performance);
    }
    Ok(())
}
