//! The distributed executor against the composed one, across processes, over loopback DDS.
//! Each test has its own domain id (110…119; 115: sim time), so they run in parallel without hearing each other.

use super::support;

use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

use furuta_controller::node::ControllerNode;
use furuta_dds::{DdsExecutor, DdsOptions, Ready, run_nodes};
use furuta_evaluator::node::EvaluatorNode;
use furuta_graph::{CandidateSource, evaluate_composed};
use furuta_msgs::{EpisodeRequest, Message, QubeCommand, QubeState, RosMessage};
use furuta_plant::node::PlantNode;
use furuta_runtime::{Context, Interface, Node, NodeError, TopicSpec, topics};
use support::*;

/// Plant + controller in a child process, evaluator + candidate source here: the evaluation equals
/// the composed executor's for the same config and seed, bit for bit. Then SIGTERM stops the child
/// through `on_shutdown`, exit code 0.
#[test]
fn split_graph_equals_composed_bit_for_bit_and_sigterm_exits_0() {
    init_logs();
    let domain = 110;
    let dir = scratch("split");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    let kind = configs.evaluator.robustness_kind;
    let composed_tap = Rc::new(RefCell::new(Tap::default()));
    let expected = evaluate_composed(&configs, "nominal", &[LQR], kind, "standard", vec![Shared::boxed(&composed_tap)]).unwrap();

    let mut loop_process = NodeProcess::start(&dir, "plant+controller", &["--ros-args", "--params-file", params.to_str().unwrap()], domain);
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    let t0 = Instant::now();
    let tap = Rc::new(RefCell::new(Tap::default()));
    let stats = run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&tap)], &opts).unwrap();
    let elapsed = t0.elapsed();
    let (ca, cb) = (&tap.borrow().commands, &composed_tap.borrow().commands);
    let strip = |c: &furuta_msgs::QubeCommand| (c.episode_id, c.step, c.voltage);
    if let Some(i) = (0..ca.len().min(cb.len())).find(|&i| strip(&ca[i]) != strip(&cb[i])) {
        panic!("command {i} differs: distributed {:?} composed {:?}; {} vs {} commands; {stats:?}", ca[i], cb[i], ca.len(), cb.len());
    }
    let (a, b) = (&tap.borrow().states, &composed_tap.borrow().states);
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        panic!("state {i} differs: distributed {:?} composed {:?}; previous {:?}", a[i], b[i], &b[i.saturating_sub(2)..i]);
    }
    assert_eq!(a.len(), b.len(), "states seen; {:?} vs {:?}; {stats:?}", source.borrow().evaluations, expected.evaluations);
    let got = source.borrow().evaluations.clone();
    assert_eq!(got, expected.evaluations, "distributed ≠ composed; child log:\n{}", loop_process.log_text());
    assert!(got[0].episodes > 2, "the margin search ran: {:?}", got[0]);
    assert_eq!((stats.decode_errors, stats.node_errors), (0, 0), "{stats:?}");
    eprintln!("split evaluation: {} episodes in {elapsed:?}; {stats:?}", got[0].episodes);

    let status = loop_process.terminate().expect("the node process stops on SIGTERM");
    let log = loop_process.log_text();
    assert!(status.success(), "exit {status:?}; log:\n{log}");
    assert!(log.contains("stopped by signal after on_shutdown"), "log:\n{log}");
}

/// Every node in one process: messages between local nodes are routed in-process (and their
/// DDS loop-back is dropped), so the result again equals the composed one.
#[test]
fn all_nodes_in_one_process_equal_composed() {
    init_logs();
    let dir = scratch("local");
    let configs = fast_configs(&fast_params(&dir));
    let kind = configs.evaluator.robustness_kind;
    let expected = evaluate_composed(&configs, "nominal", &[LQR], kind, "standard", vec![]).unwrap();
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let nodes: Vec<Box<dyn Node>> = vec![
        Shared::boxed(&source),
        Box::new(EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap()),
        Box::new(ControllerNode::new("controller", configs.controller.clone()).unwrap()),
        Box::new(PlantNode::new("plant", configs.plant.clone(), "nominal", 0).unwrap()),
    ];
    let mut opts = DdsOptions::localhost(111);
    opts.ready = Ready::evaluator(); // met by the local nodes alone
    opts.max_duration = Some(Duration::from_secs(60));
    let stats = run_nodes(nodes, &opts).unwrap();
    assert_eq!(source.borrow().evaluations, expected.evaluations);
    assert_eq!(stats.received, 0, "own samples are not delivered twice: {stats:?}");
}

/// A payload that is not a QubeState on `/qube/state` (a peer with the right type name and the
/// wrong struct) is logged and dropped; the controller goes on answering valid states.
#[test]
fn undecodable_samples_are_dropped_and_the_node_keeps_running() {
    use ros2_client::{Context as RosContext, MessageTypeName, NodeName, NodeOptions, ros2::Name};
    init_logs();
    let domain = 112;
    let (tx, rx) = std::sync::mpsc::channel();
    let runner = std::thread::spawn(move || {
        let mut exec = DdsExecutor::new(DdsOptions::localhost(domain)).unwrap();
        exec.add(Box::new(ControllerNode::new("controller", Default::default()).unwrap())).unwrap();
        tx.send(exec.stop_handle()).unwrap();
        exec.run().unwrap()
    });
    let stop = rx.recv().unwrap();

    #[derive(Debug, serde::Serialize)]
    struct Garbage {
        x: u16,
    }
    let dp = rustdds::DomainParticipantBuilder::new(domain).with_only_networks([std::net::Ipv4Addr::LOCALHOST]).build().unwrap();
    let ctx = RosContext::from_domain_participant(dp).unwrap();
    let mut node = ctx.new_node(NodeName::new("/", "peer").unwrap(), NodeOptions::new().start_parameter_services(false)).unwrap();
    let qos = furuta_dds::qos::writer_qos(&topics::LOOP);
    let ty = |t: &str| MessageTypeName::new("furuta_msgs", t);
    let state_topic = node.create_topic(&Name::parse(topics::STATE).unwrap(), ty("QubeState"), &qos).unwrap();
    let request_topic = node.create_topic(&Name::parse(topics::EPISODE_REQUEST).unwrap(), ty("EpisodeRequest"), &qos).unwrap();
    let command_topic = node.create_topic(&Name::parse(topics::COMMAND).unwrap(), ty("QubeCommand"), &qos).unwrap();
    let garbage = node.create_publisher::<Garbage>(&state_topic, Some(qos.clone())).unwrap();
    let states = node.create_publisher::<QubeState>(&state_topic, Some(qos.clone())).unwrap();
    let requests = node.create_publisher::<EpisodeRequest>(&request_topic, Some(qos.clone())).unwrap();
    let commands = node.create_subscription::<QubeCommand>(&command_topic, Some(furuta_dds::qos::reader_qos(&topics::LOOP))).unwrap();

    // No readiness handshake here: repeat until the controller answers (early samples are lost
    // while discovery runs), with a garbage sample before every valid state.
    let request =
        EpisodeRequest { episode_id: 7, gains: LQR, kappa: 1.0, duration: 1.0, scenario: "standard".into(), ..Default::default() };
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut answered = None;
    let mut step = 0;
    // The two writers are matched apart: the answer can come before any garbage was delivered, so
    // the rounds go on for 5 s after it (the garbage writer is announced with the state writer).
    let mut until = deadline;
    while Instant::now() < until {
        if answered.is_some() && until == deadline {
            until = Instant::now() + Duration::from_secs(5);
        }
        requests.publish(request.clone()).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        garbage.publish(Garbage { x: 0xBEEF }).unwrap();
        states.publish(QubeState { episode_id: 7, step, alpha: 0.01, ..Default::default() }).unwrap();
        std::thread::sleep(Duration::from_millis(30));
        while let Ok(Some((c, _))) = commands.take() {
            answered = Some(c);
        }
        step += 1;
    }
    std::thread::sleep(Duration::from_millis(100));
    stop.stop();
    let stats = runner.join().unwrap();
    let command = answered.expect("the controller answered a valid state");
    assert_eq!(command.episode_id, 7);
    assert!(stats.decode_errors >= 1, "{stats:?}");
    let _ = (Message::TYPE_NAMES, QubeState::TYPE_NAME);
}

/// A config error: one line on stderr, exit code 2, no DDS traffic (it exits before a participant
/// exists).
#[test]
fn config_error_exits_2_with_one_line() {
    let out = std::process::Command::new(node_bin())
        .args(["plant", "--ros-args", "-p", "substepz:=3"])
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("ROS_DOMAIN_ID", "113")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: ") && stderr.contains("substepz"), "{stderr}");
    assert!(!stderr.contains("DDS executor up"));

    let out = std::process::Command::new(node_bin()).args(["optimiser"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// The evaluator does not start without its peers: a clear error after the readiness timeout,
/// and no node left running.
#[test]
fn evaluator_without_peers_fails_clearly() {
    let dir = scratch("alone");
    let configs = fast_configs(&fast_params(&dir));
    let mut opts = DdsOptions::localhost(114);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_millis(800);
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), configs.evaluator.robustness_kind, "standard").unwrap();
    let err = run_nodes(vec![Box::new(evaluator)], &opts).unwrap_err().to_string();
    assert!(err.contains("/episode/request: 0 of 2 subscriptions") && err.contains("ROS_DOMAIN_ID"), "{err}");
}

/// Records, for every state it hears, the state's stamp and the executor's `now` at that moment.
#[derive(Debug, Default)]
struct ClockProbe {
    seen: Vec<(u64, u64)>,
}

impl Node for ClockProbe {
    fn name(&self) -> &str {
        "clock_probe"
    }
    fn interface(&self) -> furuta_runtime::Interface {
        furuta_runtime::Interface {
            publishes: vec![],
            subscribes: vec![furuta_runtime::TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP)],
        }
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn furuta_runtime::Context) -> Result<(), furuta_runtime::NodeError> {
        if let Message::QubeState(s) = message {
            self.seen.push((s.stamp.as_nanos() as u64, ctx.now_ns()));
        }
        Ok(())
    }
}

/// `use_sim_time:=true` follows the graph's own `/clock`: the lockstep plant in another process
/// publishes its simulated time there, and a node here reads `now` from it — simulated seconds
/// since 0, never the wall clock, rising with the states' stamps and close behind them.
#[test]
fn use_sim_time_follows_the_graphs_clock() {
    init_logs();
    let domain = 115;
    let dir = scratch("sim-time");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    let _loop_process = NodeProcess::start(&dir, "plant+controller", &["--ros-args", "--params-file", params.to_str().unwrap()], domain);
    let kind = configs.evaluator.robustness_kind;
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let probe = Rc::new(RefCell::new(ClockProbe::default()));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.use_sim_time = true;
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&probe)], &opts).unwrap();
    let seen = &probe.borrow().seen;
    assert!(seen.len() > 1000, "{} states", seen.len());
    let day_ns = 86_400 * 1_000_000_000u64;
    assert!(seen.iter().all(|(_, now)| *now < day_ns), "now is simulated time, not the wall clock");
    assert!(seen.windows(2).all(|w| w[0].1 <= w[1].1), "sim time never goes back");
    // Simulated time, bounded by the protocol rather than the machine: the lockstep plant runs an
    // episode (2 s of its time) only when this process's evaluator requests it, so a starved poll
    // can take at most one episode's states with that episode's last /clock (a lag of 2 s and a
    // sample); the bound of 5 s still tells it from the wall clock's ~1.8e18 ns.
    let worst_lag = seen.iter().map(|(stamp, now)| stamp.abs_diff(*now)).max().unwrap();
    assert!(worst_lag <= 5_000_000_000, "now within 5 s of the state being handled: {worst_lag} ns");
    let (last_stamp, last_now) = *seen.last().unwrap();
    assert!(last_stamp > 10_000_000_000 && last_now >= last_stamp - 2_000_000_000, "{last_stamp} {last_now}");
}

/// Publishes one `/diagnostics` status named `local`, numbered, for every `peer` status it hears.
struct DiagnosticsEcho {
    sent: std::sync::Arc<std::sync::atomic::AtomicU32>,
}

/// Hears `/diagnostics`: the statuses' names and numbers, in order; stops the run once it has
/// heard a few of both.
struct DiagnosticsListener {
    heard: std::sync::Arc<std::sync::Mutex<Vec<(String, String)>>>,
}

fn diagnostics(name: &str, number: u32) -> furuta_msgs::DiagnosticArray {
    furuta_msgs::DiagnosticArray {
        header: Default::default(),
        status: vec![furuta_msgs::DiagnosticStatus { name: name.into(), message: number.to_string(), ..Default::default() }],
    }
}

fn diagnostics_spec() -> TopicSpec {
    TopicSpec::new(topics::DIAGNOSTICS, furuta_msgs::DiagnosticArray::TYPE_NAME, topics::DEFAULT)
}

impl Node for DiagnosticsEcho {
    fn name(&self) -> &str {
        "echo"
    }
    fn interface(&self) -> Interface {
        Interface { publishes: vec![diagnostics_spec()], subscribes: vec![diagnostics_spec()] }
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Message::DiagnosticArray(d) = message
            && d.status.iter().any(|s| s.name == "peer")
        {
            let n = self.sent.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            ctx.publish(topics::DIAGNOSTICS, diagnostics("local", n).into());
        }
        Ok(())
    }
}

impl Node for DiagnosticsListener {
    fn name(&self) -> &str {
        "listener"
    }
    fn interface(&self) -> Interface {
        Interface { publishes: vec![], subscribes: vec![diagnostics_spec()] }
    }
    fn on_message(&mut self, _: &str, message: &Message, ctx: &mut dyn Context) -> Result<(), NodeError> {
        if let Message::DiagnosticArray(d) = message {
            let mut heard = self.heard.lock().unwrap();
            heard.extend(d.status.iter().map(|s| (s.name.clone(), s.message.clone())));
            let count = |who: &str| heard.iter().filter(|(n, _)| n == who).count();
            if count("peer") >= 3 && count("local") >= 3 {
                ctx.request_shutdown();
            }
        }
        Ok(())
    }
}

/// A topic several nodes publish by convention (`/diagnostics`, `TopicSpec::many_publishers`)
/// reaches a local subscriber from a local publisher (in-process, once) and from a remote one
/// (read from DDS although a local node publishes it). The graph's other topics have one
/// publisher each and are not marked (`all_nodes_in_one_process_equal_composed`: nothing read
/// from DDS when every publisher is local).
#[test]
fn a_topic_with_many_publishers_is_heard_from_local_and_remote_ones_once_each() {
    use ros2_client::{Context as RosContext, MessageTypeName, NodeName, NodeOptions, ros2::Name};
    use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
    use std::sync::{Arc, Mutex};
    init_logs();
    assert!(diagnostics_spec().many_publishers, "/diagnostics has many publishers by convention");
    assert!(!TopicSpec::new(topics::STATE, QubeState::TYPE_NAME, topics::LOOP).many_publishers);
    let domain = 201;
    let sent = Arc::new(AtomicU32::new(0));
    let heard = Arc::new(Mutex::new(Vec::new()));
    let done = Arc::new(AtomicBool::new(false));
    let runner = {
        let (sent, heard, done) = (sent.clone(), heard.clone(), done.clone());
        std::thread::spawn(move || {
            let mut opts = DdsOptions::localhost(domain);
            opts.max_duration = Some(Duration::from_secs(120)); // a guard: no progress in 120 s
            let mut exec = DdsExecutor::new(opts).unwrap();
            exec.add(Box::new(DiagnosticsEcho { sent })).unwrap();
            exec.add(Box::new(DiagnosticsListener { heard })).unwrap();
            let stats = exec.run();
            done.store(true, Ordering::SeqCst);
            stats.unwrap()
        })
    };
    // The remote publisher: a plain ROS 2 node on the same domain, publishing until the run ends.
    let dp = rustdds::DomainParticipantBuilder::new(domain).with_only_networks([std::net::Ipv4Addr::LOCALHOST]).build().unwrap();
    let ctx = RosContext::from_domain_participant(dp).unwrap();
    let mut node = ctx.new_node(NodeName::new("/", "peer").unwrap(), NodeOptions::new().start_parameter_services(false)).unwrap();
    let qos = furuta_dds::qos::writer_qos(&topics::DEFAULT);
    let topic = node
        .create_topic(&Name::parse(topics::DIAGNOSTICS).unwrap(), MessageTypeName::new("diagnostic_msgs", "DiagnosticArray"), &qos)
        .unwrap();
    let publisher = node.create_publisher::<furuta_msgs::DiagnosticArray>(&topic, Some(qos.clone())).unwrap();
    let mut n = 0;
    while !done.load(Ordering::SeqCst) {
        publisher.publish(diagnostics("peer", n)).unwrap();
        n += 1;
        std::thread::sleep(Duration::from_millis(50));
    }
    let stats = runner.join().unwrap();
    let heard = heard.lock().unwrap().clone();
    let numbers = |who: &str| heard.iter().filter(|(n, _)| n == who).map(|(_, m)| m.parse::<u32>().unwrap()).collect::<Vec<_>>();
    let (peer, local) = (numbers("peer"), numbers("local"));
    assert!(peer.len() >= 3 && local.len() >= 3, "heard {heard:?}");
    // Each local status once and in order (its DDS loop-back is dropped), none that was not sent.
    assert!(local.windows(2).all(|w| w[0] < w[1]), "local statuses repeated or out of order: {local:?}");
    assert!(local.iter().all(|&k| k < sent.load(Ordering::SeqCst)), "{local:?}");
    assert!(peer.windows(2).all(|w| w[0] < w[1]), "peer statuses repeated or out of order: {peer:?}");
    assert!(stats.received >= peer.len() as u64, "the peer's statuses came through DDS: {stats:?}");
}
