//! The viewer node end to end: `furuta node plant+controller+viewer` in a child process serves the
//! graph over Foxglove's WebSocket protocol on a loopback port; Foxglove's own client library
//! (`@foxglove/ws-protocol`'s `FoxgloveClient`, the CDR decoded by
//! `@foxglove/rosmsg2-serialization` from the advertised ros2msg schema alone) subscribes to
//! `/qube/state` twice at once, offering the old subprotocol name `foxglove.websocket.v1` alone and
//! the SDK's `foxglove.sdk.v1`, while this process evaluates a candidate over DDS; every state each
//! decodes equals, field for field, a state this process heard from the plant over DDS.
//! Domains 198–199, ports 18761–18762. Needs Node.js and tests/js/node_modules (the README's test
//! command installs them).

use super::support;

use std::cell::RefCell;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::rc::Rc;
use std::sync::mpsc;
use std::time::Duration;

use furuta_dds::{DdsOptions, Ready, run_nodes};
use furuta_evaluator::node::EvaluatorNode;
use furuta_graph::CandidateSource;
use furuta_msgs::{RosMessage, definition};
use furuta_runtime::topics;
use support::*;

fn client_script() -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/js/foxglove_client.mjs");
    let installed = script.parent().unwrap().join("node_modules/@foxglove/ws-protocol");
    assert!(
        installed.is_dir(),
        "{} missing: run the README's test command (tests/run.sh runs npm ci --prefix tests/js)",
        installed.display()
    );
    script
}

/// Foxglove's client, offering `subprotocols`; killed if the test ends first. Its output is read
/// as it comes (a thread per client), so a full pipe never holds it back while this process runs
/// the evaluation.
struct JsClient {
    child: Child,
    lines: mpsc::Receiver<String>,
    name: &'static str,
}

impl JsClient {
    fn start(port: u16, subprotocols: &[&str], name: &'static str) -> Self {
        let mut command = Command::new("node");
        command.arg(client_script()).args(["--url", &format!("ws://127.0.0.1:{port}")]);
        for p in subprotocols {
            command.args(["--subprotocol", p]);
        }
        let mut child = command
            .args(["--subscribe", topics::STATE, "--subscribe", topics::EPISODE_REQUEST])
            .args(["--until-topic", topics::STATE, "--count", "400", "--timeout", "90"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run Node.js (`node` on PATH) with Foxglove's client");
        let (tx, lines) = mpsc::channel();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        std::thread::spawn(move || stdout.lines().map_while(Result::ok).try_for_each(|line| tx.send(line)));
        Self { child, lines, name }
    }

    fn next(&mut self, what: &str, graph: &NodeProcess) -> serde_json::Value {
        let line = self.lines.recv().unwrap_or_else(|_| {
            let mut err = String::new();
            let _ = std::io::Read::read_to_string(self.child.stderr.as_mut().unwrap(), &mut err);
            panic!("{} client ended before {what}: {err}; graph log:\n{}", self.name, graph.log_text())
        });
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"))
    }
}

impl Drop for JsClient {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn foxglove_clients_under_either_protocol_name_see_the_graph_and_decode_the_states_the_plant_sent() {
    init_logs();
    let (domain, port) = (198, 18761);
    let dir = scratch("viewer");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    let port_arg = format!("viewer:port:={port}");
    let mut graph = NodeProcess::start(
        &dir,
        "plant+controller+viewer",
        &["--ros-args", "--params-file", params.to_str().unwrap(), "-p", &port_arg],
        domain,
    );

    // The old name alone (ws-protocol's own FoxgloveClient.SUPPORTED_SUBPROTOCOL, older Foxglove,
    // Lichtblick), then the SDK's name (foxglove.sdk.v1.1 carries schema tables, which this
    // client, 0.8.0, does not read; the viewer's own tests check that it is negotiated).
    let offers: [(&[&str], &str, &'static str); 2] =
        [(&["foxglove.websocket.v1"], "foxglove.websocket.v1", "old-name"), (&["foxglove.sdk.v1"], "foxglove.sdk.v1", "sdk-name")];
    let mut clients: Vec<JsClient> = offers.iter().map(|(offer, _, name)| JsClient::start(port, offer, name)).collect();
    for (client, (_, chosen, _)) in clients.iter_mut().zip(&offers) {
        assert_eq!(client.next("the connection", &graph)["connected"], *chosen, "{}", client.name);
        // What is advertised: every topic of the graph, with the bags' schema text and the CDR encoding.
        let advertised = client.next("the advertisement", &graph);
        let channels: HashMap<String, serde_json::Value> = advertised["advertised"]
            .as_array()
            .expect("advertised list")
            .iter()
            .map(|c| (c["topic"].as_str().unwrap().to_string(), c.clone()))
            .collect();
        for spec in topics::graph() {
            let c = channels.get(&spec.name).unwrap_or_else(|| panic!("{} not advertised: {:?}", spec.name, channels.keys()));
            assert_eq!(c["encoding"], "cdr", "{}", spec.name);
            assert_eq!(c["schemaEncoding"], "ros2msg", "{}", spec.name);
            assert_eq!(c["schemaName"], spec.type_name, "{}", spec.name);
            assert_eq!(c["schema"].as_str().unwrap(), definition::schema_text(spec.type_name).unwrap(), "{}", spec.name);
        }
        assert_eq!(client.next("subscribed", &graph)["subscribed"], true);
    }

    // Drive the graph: one candidate evaluated from this process; a tap hears the plant over DDS.
    let kind = configs.evaluator.robustness_kind;
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let tap = Rc::new(RefCell::new(Tap::default()));
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    let stats = run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&tap)], &opts).unwrap();
    assert_eq!(source.borrow().evaluations.len(), 1, "{stats:?}");
    let sent: HashMap<(u32, u32), furuta_msgs::QubeState> = tap.borrow().states.iter().map(|s| ((s.episode_id, s.step), *s)).collect();

    for client in &mut clients {
        let mut states = Vec::new();
        let mut requests = Vec::new();
        let done = loop {
            let v = client.next("the messages", &graph);
            if v.get("done").is_some() {
                break v;
            }
            match v["topic"].as_str().unwrap() {
                topics::STATE => states.push(v),
                topics::EPISODE_REQUEST => requests.push(v),
                other => panic!("not subscribed: {other}"),
            }
        };
        let status = client.child.wait().unwrap();
        let mut err = String::new();
        std::io::Read::read_to_string(&mut client.child.stderr.take().unwrap(), &mut err).unwrap();
        assert!(status.success(), "{} client failed: {err}", client.name);
        assert_eq!(done["done"][topics::STATE], 400, "{}: {done}; {err}", client.name);

        // Every decoded state is one the plant sent, exactly (the tap heard them all over DDS).
        let mut last: Option<(u32, u32)> = None;
        for v in &states {
            let m = &v["message"];
            let key = (m["episode_id"].as_u64().unwrap() as u32, m["step"].as_u64().unwrap() as u32);
            let s = sent.get(&key).unwrap_or_else(|| panic!("{}: state {key:?} was never sent: {m}", client.name));
            assert_eq!(m["alpha"].as_f64().unwrap(), s.alpha, "{key:?}");
            assert_eq!(m["beta"].as_f64().unwrap(), s.beta, "{key:?}");
            assert_eq!(m["voltage"].as_f64().unwrap(), s.voltage, "{key:?}");
            assert_eq!(m["status"].as_u64().unwrap(), s.status as u64, "{key:?}");
            assert_eq!(m["stamp"]["sec"].as_i64().unwrap(), s.stamp.sec as i64, "{key:?}");
            assert_eq!(m["stamp"]["nanosec"].as_u64().unwrap(), s.stamp.nanosec as u64, "{key:?}");
            // In order: steps rise within an episode, episodes rise.
            if let Some(prev) = last {
                assert!(key > prev, "{key:?} after {prev:?}");
            }
            last = Some(key);
            // Log times are the graph's clock (the system clock over DDS), nanoseconds since the epoch.
            let log_time = v["log_time"].as_u64().unwrap();
            assert!(log_time > 1_600_000_000_000_000_000, "{log_time}");
        }
        // The client subscribed before the evaluation began: it saw the first episode from step 0,
        // and (the queue being far from full at this rate) every sample of it.
        let first = states[0]["message"]["episode_id"].as_u64().unwrap();
        let steps: Vec<u64> =
            states.iter().filter(|v| v["message"]["episode_id"] == first).map(|v| v["message"]["step"].as_u64().unwrap()).collect();
        assert_eq!(steps, (0..steps.len() as u64).collect::<Vec<_>>(), "{}: no sample lost in the first episode", client.name);
        assert!(
            requests.iter().any(|r| r["message"]["episode_id"].as_u64() == Some(first)),
            "{}: the episode's request was seen: {requests:?}",
            client.name
        );
        eprintln!("viewer, {} client: {} states decoded, all among the {} the plant sent; {done}", client.name, states.len(), sent.len());
    }

    let status = graph.terminate().expect("the graph stops on SIGTERM");
    assert!(status.success(), "{status:?}\n{}", graph.log_text());
    let log = graph.log_text();
    assert!(log.contains(&format!("ws://127.0.0.1:{port}")), "{log}");
    assert!(log.contains("viewer stopped") && log.contains("dropped=0"), "{log}");
}

/// A port in use is a usage error (exit 2) that names the port; nothing else is started.
#[test]
fn a_port_in_use_is_exit_2_naming_the_port() {
    let port = 18762;
    let _taken = std::net::TcpListener::bind(("127.0.0.1", port)).unwrap();
    let out = Command::new(node_bin())
        .args(["viewer", "--ros-args", "-p", &format!("port:={port}")])
        .env("ROS_DOMAIN_ID", "199")
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("port {port}")) && err.contains("127.0.0.1"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    // A bad address is one too.
    let out = Command::new(node_bin()).args(["viewer", "--ros-args", "-p", "address:=lab-pc"]).stdin(Stdio::null()).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    // `QubeState` is what the test above decodes; keep the name in step with the messages crate.
    assert_eq!(furuta_msgs::QubeState::TYPE_NAME, "furuta_msgs/msg/QubeState");
}
