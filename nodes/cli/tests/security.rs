//! DDS security end to end (loopback, domains 143, 145, 146 and 148): keystores made by `furuta security`, the
//! nodes secured by the `ROS_SECURITY_*` environment as SROS2 sets it.
//! - A secured distributed training gives the composed run's result, bit for bit.
//! - A Cyclone DDS participant without keys sees none of a secured graph's publications, and the
//!   commands it publishes never reach the plant's process; the same participant on the same graph
//!   unsecured sees them and is heard (the control that shows the test can fail).
//! - A valid identity without the permission to publish commands is refused.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::distributed::{observations, train_args};

const SMALL: &str = include_str!("../../../tests/fixtures/small.yaml");

thread_local! {
    /// This test's scratch root, removed with the test's thread.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

fn dir(name: &str) -> PathBuf {
    ROOT.with(|r| r.path().join(name))
}

fn furuta() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_furuta"));
    c.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").env_remove("ROS_SECURITY_ENCLAVE_OVERRIDE");
    c
}

/// The environment of a secured process on `keystore`.
fn secured(mut c: Command, keystore: &Path) -> Command {
    c.env("ROS_SECURITY_ENABLE", "true").env("ROS_SECURITY_STRATEGY", "Enforce").env("ROS_SECURITY_KEYSTORE", keystore);
    c
}

fn unsecured(mut c: Command) -> Command {
    c.env_remove("ROS_SECURITY_ENABLE").env_remove("ROS_SECURITY_STRATEGY").env_remove("ROS_SECURITY_KEYSTORE");
    c
}

/// A keystore for `domain` with these enclaves, made by `furuta security`.
fn keystore(name: &str, domain: u16, enclaves: &[&str]) -> PathBuf {
    let ks = dir(name);
    let run = |args: Vec<String>| {
        let o = unsecured(furuta()).args(&args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    };
    let d = domain.to_string();
    run(["security", "create-keystore", ks.to_str().unwrap(), "--domain-id", &d].map(String::from).to_vec());
    let mut args: Vec<String> = ["security", "create-enclave", ks.to_str().unwrap(), "--domain-id", &d].map(String::from).to_vec();
    args.extend(enclaves.iter().map(|e| e.to_string()));
    run(args);
    ks
}

#[test]
fn a_secured_distributed_training_equals_the_composed_one() {
    let config = dir("cfg.yaml");
    std::fs::write(&config, SMALL).unwrap();
    let composed = dir("composed");
    assert!(unsecured(furuta()).args(train_args(&config, &composed, 3)).stdout(Stdio::null()).status().unwrap().success());
    // The enclaves a one-rig lockstep training's processes use by default.
    let ks = keystore("ks", 143, &["/optimizer_recorder", "/plant", "/controller", "/evaluator"]);
    let run = dir("secured");
    let out = secured(furuta(), &ks).args(train_args(&config, &run, 3)).args(["--distributed", "--domain-id", "143"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let expected = observations(&composed);
    assert_eq!(expected.len(), 6);
    assert_eq!(observations(&run), expected);
    // The bag has every loop sample of the composed run's.
    let states = |run: &Path| {
        let info = unsecured(furuta()).args(["bag", "info", run.join("bag").to_str().unwrap()]).output().unwrap();
        String::from_utf8_lossy(&info.stdout).lines().find(|l| l.contains("/qube/state")).map(str::to_string).unwrap_or_default()
    };
    assert!(!states(&composed).is_empty());
    assert_eq!(states(&run), states(&composed));
}

fn python() -> String {
    std::env::var("FURUTA_PYTHON").expect("FURUTA_PYTHON (the README's test command, tests/run.sh, sets it)")
}

/// The Cyclone participant without keys, for `seconds`: its JSON report.
fn intruder(domain: u16, seconds: f64) -> serde_json::Value {
    let scripts = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/python").canonicalize().unwrap();
    let out = Command::new(python())
        .arg(scripts.join("cyclone_intruder.py"))
        .args([domain.to_string(), seconds.to_string()])
        .current_dir(&scripts)
        .env("CYCLONEDDS_URI", format!("file://{}", scripts.join("cyclone_loopback.xml").display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "cyclone_intruder.py: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn sigint(child: &Child) {
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
}

struct Stopped(Child);
impl Drop for Stopped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `furuta node plant+recorder`: the plant's process, recording what reaches it from DDS; it
/// waits for the graph's publications to be announced, then the intruder runs beside it, then
/// SIGINT ends it (the bag is finished) and the bag's `/qube/command` count is returned with the
/// intruder's report.
fn plant_beside_an_intruder(command: Command, bag: &Path, domain: u16) -> (serde_json::Value, u64) {
    let mut command = command;
    command
        .args(["node", "plant+recorder", "--ros-args", "-p", &format!("bag:={}", bag.display())])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut plant = Stopped(command.spawn().unwrap());
    // Drained as it comes: a plant that logs more than a pipe holds (64 KiB, one line per command
    // it is sent) would otherwise block in its write and never reach its SIGINT handler's exit.
    let mut pipe = plant.0.stderr.take().unwrap();
    let drain = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = pipe.read_to_string(&mut text);
        text
    });
    std::thread::sleep(Duration::from_secs(1));
    assert!(plant.0.try_wait().unwrap().is_none(), "the plant's process ended early");
    let report = intruder(domain, 4.0);
    sigint(&plant.0);
    let started = Instant::now();
    while plant.0.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < Duration::from_secs(120), "no progress: the plant's process did not stop on SIGINT");
        std::thread::sleep(Duration::from_millis(20));
    }
    let stderr = drain.join().unwrap();
    assert!(plant.0.wait().unwrap().success(), "{stderr}");
    let info = unsecured(furuta()).args(["bag", "info", bag.to_str().unwrap()]).output().unwrap();
    let text = String::from_utf8_lossy(&info.stdout).into_owned();
    let commands = text
        .lines()
        .find(|l| l.contains("/qube/command"))
        .and_then(|l| l.split_whitespace().find_map(|w| w.parse::<u64>().ok()))
        .unwrap_or(0);
    (report, commands)
}

#[test]
fn a_participant_without_keys_sees_nothing_of_a_secured_graph_and_is_not_heard() {
    // The control: unsecured, the intruder sees the plant's publications and its commands arrive.
    let (open, heard) = plant_beside_an_intruder(unsecured(furuta()), &dir("bag_open"), 148);
    let topics: Vec<&str> = open["topics"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    assert!(topics.contains(&"rt/qube/state"), "{open}");
    assert!(open["matched"].as_bool().unwrap() && heard > 0, "{open}, {heard} commands recorded");

    let ks = keystore("ks", 145, &["/plant_recorder"]);
    let (shut, heard) = plant_beside_an_intruder(secured(furuta(), &ks), &dir("bag_secured"), 145);
    assert!(shut["participants"].as_u64().unwrap() >= 1, "the secured participant's announcement is seen: {shut}");
    assert_eq!(shut["topics"].as_array().unwrap().len(), 0, "{shut}");
    assert!(!shut["matched"].as_bool().unwrap() && shut["sent"].as_u64().unwrap() > 100, "{shut}");
    assert_eq!(heard, 0, "commands from a participant without keys reached the plant's process");
}

#[test]
fn an_identity_without_the_permission_to_command_is_refused() {
    let ks = keystore("ks", 146, &["/viewer", "/controller"]);
    let run = |enclave: &str| {
        secured(furuta(), &ks)
            .args(["node", "controller", "--ros-args", "--enclave", enclave])
            .env("ROS_DOMAIN_ID", "146")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // The viewer's identity is valid (its participant is created) but it may not write commands.
    let o = run("/viewer").wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("not allowed by security") && err.contains("qube/command"), "{err}");
    // The controller's own enclave starts it (stopped here by SIGINT after a second).
    let mut controller = Stopped(run("/controller"));
    std::thread::sleep(Duration::from_secs(2));
    assert!(controller.0.try_wait().unwrap().is_none(), "the controller with its own enclave did not run");
    sigint(&controller.0);
    assert!(controller.0.wait().unwrap().success());
}
