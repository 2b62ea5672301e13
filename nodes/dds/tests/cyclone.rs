//! Interop with Cyclone DDS (Python `cyclonedds`, the middleware of `rmw_cyclonedds`), loopback
//! only (`tests/python/cyclone_loopback.xml`). The scripts run with the interpreter in
//! `FURUTA_PYTHON`, which the README's test command (`tests/run.sh`) sets to the project venv; the
//! tests fail, never skip, without it. Domains 120…129 (122: /rosout, 123: parameters, 124:
//! /robot_description) and 200 (parameter listing).

use super::support;

use std::cell::RefCell;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::rc::Rc;
use std::time::Duration;

use furuta_dds::{DdsOptions, Ready, run_nodes};
use furuta_evaluator::node::EvaluatorNode;
use furuta_graph::{CandidateSource, evaluate_composed};
use furuta_msgs::{Evaluation, QubeState, Time};
use furuta_runtime::topics;
use serde_json::Value;
use support::*;

fn python() -> String {
    std::env::var("FURUTA_PYTHON").unwrap_or_else(|_| {
        panic!("FURUTA_PYTHON is not set: run the tests with the README's test command (tests/run.sh), which installs cyclonedds into the project venv and sets FURUTA_PYTHON")
    })
}

fn python_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/python").canonicalize().unwrap()
}

/// A Cyclone script, loopback only; stdout piped.
fn script(name: &str, args: &[String]) -> Child {
    let dir = python_dir();
    Command::new(python())
        .arg(dir.join(name))
        .args(args)
        .current_dir(&dir)
        .env("CYCLONEDDS_URI", format!("file://{}", dir.join("cyclone_loopback.xml").display()))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {} (FURUTA_PYTHON): {e}", python()))
}

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}
fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"))
}

fn evaluation_from_json(v: &Value) -> Evaluation {
    let g = v["gains"].as_array().unwrap();
    Evaluation {
        candidate_id: u(v, "candidate_id") as u32,
        gains: [0, 1, 2, 3].map(|i| g[i].as_f64().unwrap()),
        performance_raw: f(v, "performance_raw"),
        performance: f(v, "performance"),
        robustness_raw: f(v, "robustness_raw"),
        robustness: f(v, "robustness"),
        robustness_kind: v["robustness_kind"].as_str().unwrap().to_string(),
        episodes: u(v, "episodes") as u32,
        stable_nominal: v["stable_nominal"].as_bool().unwrap(),
        outlier: v["outlier"].as_bool().unwrap(),
        margins_raw: floats(v, "margins_raw"),
        margins: floats(v, "margins"),
        episode_time: f(v, "episode_time"),
        reset_time: f(v, "reset_time"),
        rig: v["rig"].as_str().unwrap().to_string(),
    }
}

fn floats(v: &Value, k: &str) -> Vec<f64> {
    v[k].as_array().unwrap_or_else(|| panic!("{k} in {v}")).iter().map(|x| x.as_f64().unwrap()).collect()
}

fn state_from_json(v: &Value) -> QubeState {
    QubeState {
        stamp: Time { sec: v["stamp"]["sec"].as_i64().unwrap() as i32, nanosec: v["stamp"]["nanosec"].as_u64().unwrap() as u32 },
        episode_id: u(v, "episode_id") as u32,
        step: u(v, "step") as u32,
        alpha: f(v, "alpha"),
        beta: f(v, "beta"),
        voltage: f(v, "voltage"),
        status: u(v, "status") as u8,
    }
}

/// (a) A Cyclone subscriber hears `/qube/state` (from the plant's process) and
/// `/evaluator/evaluation` (from this one) with the values the Rust nodes published.
#[test]
fn cyclone_subscriber_receives_states_and_the_evaluation() {
    init_logs();
    let domain = 120;
    let dir = scratch("cyclone-sub");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    // The plant first: the subscriber is ready once its states reader has matched the plant's
    // writer, and the plant publishes no state before the evaluator's first request.
    let _loop_process = NodeProcess::start(&dir, "plant+controller", &["--ros-args", "--params-file", params.to_str().unwrap()], domain);
    let mut sub = Killed(script("cyclone_subscriber.py", &[domain.to_string(), "1".into(), "90".into()]));
    let mut lines = BufReader::new(sub.0.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "READY");
    let source = Rc::new(RefCell::new(CandidateSource::new(&[LQR], "manual")));
    let tap = Rc::new(RefCell::new(Tap::default()));
    let kind = configs.evaluator.robustness_kind;
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    // The Cyclone reader as well as the local source, before the evaluation is published.
    opts.ready.push(Ready::Subscribers { topic: topics::EVALUATION.into(), count: 3 });
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&tap)], &opts).unwrap();

    let mut states = Vec::new();
    let mut evaluations = Vec::new();
    for line in lines {
        let v: Value = serde_json::from_str(&line.unwrap()).unwrap();
        match v["topic"].as_str() {
            Some("/qube/state") => states.push(state_from_json(&v)),
            Some("/evaluator/evaluation") => evaluations.push(evaluation_from_json(&v)),
            other => panic!("unexpected line topic {other:?}"),
        }
    }
    assert!(sub.0.wait().unwrap().success(), "the subscriber got the evaluation in time");
    let tap = tap.borrow();
    assert_eq!(evaluations, tap.evaluations, "Cyclone's evaluation = the one published");
    assert_eq!(evaluations, source.borrow().evaluations);
    // States: every one Cyclone got is one the plant published (same episode and step, same
    // values), in order; it matched before the first episode, so it got them all (a reliable
    // reader's queue can still drop under load: 90 %).
    let published: std::collections::HashMap<(u32, u32), QubeState> = tap.states.iter().map(|s| ((s.episode_id, s.step), *s)).collect();
    for s in &states {
        assert_eq!(Some(s), published.get(&(s.episode_id, s.step)), "state {s:?}");
    }
    assert!(states.windows(2).all(|w| (w[0].episode_id, w[0].step) < (w[1].episode_id, w[1].step)), "in order");
    eprintln!("Cyclone received {} of {} states and {} evaluation(s)", states.len(), tap.states.len(), evaluations.len());
    assert!(states.len() * 10 >= tap.states.len() * 9, "{} of {} states", states.len(), tap.states.len());
}

/// (b) An external optimiser on Cyclone sends a Candidate; the distributed evaluator evaluates it
/// and answers on `/evaluator/evaluation` — with the composed executor's result, bit for bit.
#[test]
fn cyclone_optimizer_gets_its_candidate_evaluated() {
    init_logs();
    let domain = 121;
    let dir = scratch("cyclone-opt");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    let kind = configs.evaluator.robustness_kind;
    let expected = evaluate_composed(&configs, "nominal", &[LQR], kind, "standard", vec![]).unwrap().evaluations;

    let _loop_process = NodeProcess::start(&dir, "plant+controller", &["--ros-args", "--params-file", params.to_str().unwrap()], domain);
    let mut args = vec![domain.to_string(), "90".into(), "0".into()];
    args.extend(LQR.iter().map(|g| format!("{g:?}")));
    let mut optimizer = Killed(script("cyclone_optimizer.py", &args));
    let stdout = optimizer.0.stdout.take().unwrap();

    let tap = Rc::new(RefCell::new(Tap { stop_after: 1, ..Default::default() }));
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    run_nodes(vec![Box::new(evaluator), Shared::boxed(&tap)], &opts).unwrap();

    let line = BufReader::new(stdout).lines().next().expect("the optimiser printed its evaluation").unwrap();
    assert!(optimizer.0.wait().unwrap().success());
    let got = evaluation_from_json(&serde_json::from_str(&line).unwrap());
    assert_eq!(tap.borrow().evaluations, vec![got.clone()], "what Cyclone got = what was published");
    assert_eq!(vec![got], expected, "= the composed executor's evaluation");
}

/// (c) A node's logs reach a Cyclone reader of `/rosout` (what rqt_console and `ros2 topic echo
/// /rosout` read): an INFO record at start and another on SIGTERM, with the node's name and
/// rcl_interfaces' INFO level (20), although the process logs only warnings to stderr.
#[test]
fn a_nodes_logs_reach_a_cyclone_reader_of_rosout() {
    let domain = 122;
    let dir = scratch("cyclone-rosout");
    let mut sub = Killed(script("cyclone_rosout.py", &[domain.to_string(), "60".into(), "nodes started".into(), "signal received".into()]));
    let mut lines = BufReader::new(sub.0.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "READY");
    let mut plant = NodeProcess::start(&dir, "plant", &[], domain);
    // The signal only once the start record is in: a node signalled before it is on the graph
    // would have nothing to say (the reader's own 60 s timeout bounds the wait).
    let mut records: Vec<Value> = Vec::new();
    for line in lines.by_ref() {
        records.push(serde_json::from_str(&line.unwrap()).unwrap());
        if records.last().unwrap()["msg"].as_str().unwrap_or("").contains("nodes started") {
            break;
        }
    }
    plant.terminate();
    records.extend(lines.map(|l| serde_json::from_str::<Value>(&l.unwrap()).unwrap()));
    assert!(sub.0.wait().unwrap().success(), "both records reached /rosout: {records:?}");
    for needle in ["nodes started", "signal received"] {
        let r = records.iter().find(|r| r["msg"].as_str().unwrap().contains(needle)).unwrap();
        assert_eq!((r["name"].as_str(), r["level"].as_u64()), (Some("plant"), Some(20)), "{r}");
        assert_eq!(r["function"].as_str(), Some("furuta_dds::executor"), "{r}");
    }
}

/// (d) `ros2 param` as a ROS 2 installation on rmw_cyclonedds calls it (Cyclone DDS, its
/// request/reply mapping): every config key is listed, typed, described from the shipped file's
/// comment with its range; a bad, read-only or inconsistent value is refused with the reason and
/// the old value stays; an accepted one is served back and taken at the next episode: every
/// command of the evaluation that follows stays within the new limit, and some reach it.
#[test]
fn ros2_param_over_cyclone_lists_describes_and_sets_between_episodes() {
    init_logs();
    let domain = 123;
    let dir = scratch("cyclone-params");
    let params = fast_params(&dir);
    let configs = fast_configs(&params);
    let args = ["--ros-args", "--params-file", params.to_str().unwrap()];
    let mut loop_process =
        NodeProcess::start_with_env(&dir, "plant+controller", &args, domain, &[("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")]);
    let calls = [
        serde_json::json!({"node": "controller", "call": "list"}),
        serde_json::json!({"node": "plant", "call": "list"}),
        serde_json::json!({"node": "controller", "call": "get", "names": ["voltage_limit", "max_delay_steps", "use_sim_time", "no_such_key"]}),
        serde_json::json!({"node": "controller", "call": "describe", "names": ["voltage_limit", "sample_rate_hz"]}),
        serde_json::json!({"node": "plant", "call": "describe", "names": ["substeps", "model.rm"]}),
        serde_json::json!({"node": "controller", "call": "set", "name": "voltage_limit", "double": "nan"}),
        serde_json::json!({"node": "controller", "call": "set", "name": "sample_rate_hz", "double": 250.0}),
        serde_json::json!({"node": "plant", "call": "set", "name": "voltage_limit", "double": 9.0}),
        serde_json::json!({"node": "controller", "call": "set", "name": "voltage_limit", "integer": 1}),
        serde_json::json!({"node": "plant", "call": "set", "name": "substeps", "integer": 100}),
        serde_json::json!({"node": "controller", "call": "set", "name": "voltage_limit", "double": 1.0}),
        serde_json::json!({"node": "controller", "call": "get", "names": ["voltage_limit"]}),
    ];
    let mut script_args = vec![domain.to_string(), "60".into()];
    script_args.extend(calls.iter().map(|c| c.to_string()));
    let mut client = Killed(script("cyclone_params.py", &script_args));
    let replies: Vec<Value> =
        BufReader::new(client.0.stdout.take().unwrap()).lines().map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
    assert!(client.0.wait().unwrap().success(), "every call answered: {replies:?}");
    assert_eq!(replies.len(), calls.len());

    let names = |r: &Value| -> Vec<String> { r["names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap().to_string()).collect() };
    let controller = names(&replies[0]);
    for key in ["sample_rate_hz", "velocity_filter_cutoff", "voltage_limit", "max_delay_steps", "use_sim_time"] {
        assert!(controller.contains(&key.to_string()), "{key} in {controller:?}");
    }
    assert_eq!(controller.len(), 5, "the four config keys and use_sim_time: {controller:?}");
    let plant = names(&replies[1]);
    for key in ["substeps", "model.rm", "model.lp", "twin.coulomb_friction", "scenarios.mass_5g.added_mass"] {
        assert!(plant.contains(&key.to_string()), "{key} in {plant:?}");
    }
    // Values as the files give them (types: 3 double, 2 integer, 1 bool, 0 not set).
    let values = replies[2]["values"].as_array().unwrap();
    assert_eq!(values[0], serde_json::json!({"type": 3, "value": 10.0}));
    assert_eq!(values[1], serde_json::json!({"type": 2, "value": configs.controller.max_delay_steps}));
    assert_eq!(values[2], serde_json::json!({"type": 1, "value": false}));
    assert_eq!(values[3], serde_json::json!({"type": 0}));
    // Descriptions are the shipped file's comments; ranges and read-only as declared there.
    let described = replies[3]["descriptors"].as_array().unwrap();
    assert_eq!(described[0]["description"], "V; the Qube Servo 2's recommended limit; range [0, 10]");
    assert_eq!(described[0]["floating_point_range"], serde_json::json!([[0.0, 10.0]]));
    assert!(described[0]["additional_constraints"].as_str().unwrap().contains("at most plant.voltage_limit"), "{}", described[0]);
    assert_eq!((described[0]["read_only"].as_bool(), described[0]["type"].as_u64()), (Some(false), Some(3)));
    assert_eq!(described[1]["read_only"], true, "{}", described[1]);
    assert!(described[1]["additional_constraints"].as_str().unwrap().contains("one clock"), "{}", described[1]);
    let described = replies[4]["descriptors"].as_array().unwrap();
    assert_eq!(described[0]["integer_range"], serde_json::json!([[2, 64]]));
    assert_eq!(described[1]["description"], "armature resistance (ohm)");
    // Refused, each with its reason.
    let result = |i: usize| {
        (replies[i]["results"][0]["successful"].as_bool().unwrap(), replies[i]["results"][0]["reason"].as_str().unwrap().to_string())
    };
    let (ok, why) = result(5);
    assert!(!ok && why.contains("voltage_limit") && why.contains("range [0, 10]"), "NaN: {why}");
    let (ok, why) = result(6);
    assert!(!ok && why.contains("read-only") && why.contains("one clock"), "rate: {why}");
    let (ok, why) = result(7);
    assert!(!ok && why.contains("exceeds plant.voltage_limit"), "the plant's limit below the controller's: {why}");
    let (ok, why) = result(8);
    assert!(!ok && why.contains("type"), "an integer for a double: {why}");
    let (ok, why) = result(9);
    assert!(!ok && why.contains("out of its range [2, 64]"), "substeps 100: {why}");
    assert!(result(10).0, "1.0 V accepted: {:?}", result(10));
    assert_eq!(replies[11]["values"][0], serde_json::json!({"type": 3, "value": 1.0}), "served back");

    // The next episodes run at the new limit: three times the LQR gains ask for more than 1 V.
    let gains = LQR.map(|g| 3.0 * g);
    let source = Rc::new(RefCell::new(CandidateSource::new(&[gains], "manual")));
    let tap = Rc::new(RefCell::new(Tap::default()));
    let kind = configs.evaluator.robustness_kind;
    let evaluator = EvaluatorNode::new("evaluator", configs.evaluator.clone(), kind, "standard").unwrap();
    let mut opts = DdsOptions::localhost(domain);
    opts.ready = Ready::evaluator();
    opts.ready_timeout = Duration::from_secs(60);
    opts.max_duration = Some(Duration::from_secs(120));
    run_nodes(vec![Shared::boxed(&source), Box::new(evaluator), Shared::boxed(&tap)], &opts).unwrap();
    let commands = &tap.borrow().commands;
    assert!(!commands.is_empty());
    let largest = commands.iter().map(|c| c.voltage.abs()).fold(0.0, f64::max);
    let at_limit = commands.iter().filter(|c| c.voltage.abs() == 1.0).count();
    assert!(largest <= 1.0, "a command of {largest} V after the limit was set to 1 V");
    assert!(at_limit > 0, "no command reached the new limit: the gains ask for more than 1 V");
    loop_process.terminate();
    assert!(loop_process.log_text().contains("new parameters"), "{}", loop_process.log_text());
}

/// (e) A viewer that joins after the plant started (RViz's RobotModel display: reliable, transient
/// local) still gets the plant's URDF on `/robot_description`, the one its model makes.
#[test]
fn a_late_cyclone_reader_gets_the_robot_description() {
    let domain = 124;
    let dir = scratch("cyclone-robot");
    let _plant = NodeProcess::start(&dir, "plant", &[], domain);
    std::thread::sleep(Duration::from_secs(2)); // the plant has started and published it, to no one
    let mut sub = Killed(script("cyclone_robot.py", &[domain.to_string(), "30".into()]));
    let mut lines = BufReader::new(sub.0.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "READY");
    let line = lines.next().expect("the reader printed the URDF").unwrap();
    assert!(sub.0.wait().unwrap().success());
    let got: Value = serde_json::from_str(&line).unwrap();
    let expected = furuta_plant::robot::RobotModel::of(&furuta_plant::PlantConfig::default().model).urdf();
    assert_eq!(got["data"].as_str(), Some(expected.as_str()));
}

/// rclcpp's `NodeParameters::list_parameters` (Jazzy and later, ros2/rclcpp#2300), transcribed
/// from rclcpp/src/rclcpp/node_interfaces/node_parameters.cpp: depth 0 is recursive; with no
/// prefix a name is listed when it has fewer than `depth` separators; a prefix lists itself and
/// the names under `prefix.` whose rest has fewer than `depth` separators. Names in std::map
/// (byte) order; the result's prefixes are the listed names' namespaces, first seen first.
fn rclcpp_list(all: &[String], prefixes: &[&str], depth: u64) -> (Vec<String>, Vec<String>) {
    let separators_less_than_depth = |s: &str| (s.matches('.').count() as u64) < depth;
    let recursive = prefixes.is_empty() && depth == 0;
    let mut sorted = all.to_vec();
    sorted.sort();
    let (mut names, mut namespaces) = (Vec::new(), Vec::<String>::new());
    for name in sorted {
        if !recursive {
            let get_all = prefixes.is_empty() && separators_less_than_depth(&name);
            let prefix_matches = prefixes.iter().any(|prefix| {
                if name == *prefix {
                    true
                } else if name.starts_with(&format!("{prefix}.")) {
                    depth == 0 || separators_less_than_depth(&name[prefix.len() + 1..])
                } else {
                    false
                }
            });
            if !get_all && !prefix_matches {
                continue;
            }
        }
        if let Some((namespace, _)) = name.rsplit_once('.')
            && !namespaces.iter().any(|n| n == namespace)
        {
            namespaces.push(namespace.to_string());
        }
        names.push(name);
    }
    (names, namespaces)
}

/// `ros2 param list` with prefixes and depths, as a Jazzy node answers it (the nodes announce
/// Jazzy): prefix `model` at depth 1 lists the ten `model.*` keys. Every answer equals rclcpp's
/// rule (above) applied to the full listing, and a few are spelled out from the shipped
/// config/plant.yaml.
#[test]
fn ros2_param_list_with_prefixes_and_depths_answers_as_jazzy_rclcpp() {
    init_logs();
    let domain = 200;
    let dir = scratch("cyclone-param-list");
    let mut plant = NodeProcess::start_with_env(&dir, "plant", &[], domain, &[("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")]);
    let cases: Vec<(Vec<&str>, u64)> =
        [vec![], vec!["model"], vec!["scenarios"], vec!["twin", "model"], vec!["scenarios.mass_5g"], vec!["mod"]]
            .into_iter()
            .flat_map(|prefixes| [0, 1, 2].map(|depth| (prefixes.clone(), depth)))
            .collect();
    let calls: Vec<Value> = cases
        .iter()
        .map(|(prefixes, depth)| serde_json::json!({"node": "plant", "call": "list", "prefixes": prefixes, "depth": depth}))
        .collect();
    let mut script_args = vec![domain.to_string(), "60".into()];
    script_args.extend(calls.iter().map(|c| c.to_string()));
    let mut client = Killed(script("cyclone_params.py", &script_args));
    let replies: Vec<Value> =
        BufReader::new(client.0.stdout.take().unwrap()).lines().map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
    assert!(client.0.wait().unwrap().success(), "every call answered: {replies:?}");
    assert_eq!(replies.len(), calls.len(), "{replies:?}");
    let strings = |v: &Value| -> Vec<String> { v.as_array().unwrap().iter().map(|n| n.as_str().unwrap().to_string()).collect() };
    let answer = |prefixes: &[&str], depth: u64| -> (Vec<String>, Vec<String>) {
        let i = cases.iter().position(|(p, d)| p == prefixes && *d == depth).unwrap();
        (strings(&replies[i]["names"]), strings(&replies[i]["prefixes"]))
    };

    // The full listing is every key of the plant's section and use_sim_time.
    let (all, _) = answer(&[], 0);
    let mut shipped: Vec<String> = furuta_runtime::params::flatten(&furuta_graph::Configs::default_params().section("plant"))
        .into_iter()
        .map(|(name, _)| name)
        .chain(["use_sim_time".to_string()])
        .collect();
    shipped.sort();
    assert_eq!(all, shipped);
    for (prefixes, depth) in &cases {
        assert_eq!(answer(prefixes, *depth), rclcpp_list(&all, prefixes, *depth), "prefixes {prefixes:?}, depth {depth}");
    }
    // Spelled out from config/plant.yaml.
    let model: Vec<String> = ["dp", "dr", "g", "km", "kt", "lp", "lr", "mp", "mr", "rm"].iter().map(|k| format!("model.{k}")).collect();
    assert_eq!(answer(&["model"], 1), (model.clone(), vec!["model".to_string()]), "Jazzy: depth 1 lists the prefix's keys");
    assert_eq!(answer(&["model"], 0).0, model);
    assert_eq!(answer(&["model"], 2).0, model);
    assert!(answer(&["scenarios"], 1).0.is_empty(), "every scenario key is two levels below `scenarios`");
    assert!(answer(&["scenarios"], 2).0.contains(&"scenarios.mass_5g.added_mass".to_string()));
    assert_eq!(answer(&["scenarios.mass_5g"], 1).0, ["scenarios.mass_5g.added_mass"]);
    assert!(answer(&["mod"], 0).0.is_empty(), "a prefix is a whole namespace");
    let top = answer(&[], 1).0;
    assert!(
        top.contains(&"substeps".to_string()) && top.contains(&"use_sim_time".to_string()) && top.iter().all(|n| !n.contains('.')),
        "{top:?}"
    );
    assert_eq!(answer(&["twin", "model"], 1).0.len(), 10 + 7, "both prefixes' keys");
    plant.terminate();
}
