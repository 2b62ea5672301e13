//! `furuta train --distributed`: plant, controller and evaluator as separate processes over DDS
//! (loopback, domains 141–142, 205 and 206), the optimiser and recorder in the `furuta train` process.
//! The result equals the composed run's bit for bit; a SIGKILLed run leaves no node process behind
//! and `--resume` completes it to the same result; with two rigs, one killed mid-evaluation hands
//! its candidate to the other, and so does one that stalls.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SMALL: &str = include_str!("../../../tests/fixtures/small.yaml");

thread_local! {
    /// This test's scratch root (libtest runs each test on its own thread): removed with the thread,
    /// pass or fail, so the tests leave nothing in the temp directory.
    static ROOT: tempfile::TempDir = tempfile::Builder::new().prefix("furuta-test-").tempdir().unwrap();
}

fn dir(name: &str) -> PathBuf {
    let d = ROOT.with(|r| r.path().join(name));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config() -> PathBuf {
    let path = dir("cfg").with_extension("yaml");
    std::fs::write(&path, SMALL).unwrap();
    path
}

fn furuta() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_furuta"));
    c.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").stdout(Stdio::null());
    c
}

/// The observations in a run's checkpoint (none while it has none).
pub(super) fn observations(run: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.join("checkpoint.json")).unwrap_or_default();
    serde_json::from_str::<serde_json::Value>(&text).ok().and_then(|v| v["observations"].as_array().cloned()).unwrap_or_default()
}

pub(super) fn train_args(config: &Path, out: &Path, iterations: u32) -> Vec<String> {
    [
        "train",
        "--method",
        "mobo-gm",
        "--seed",
        "3",
        "--quiet",
        "--iterations",
        &iterations.to_string(),
        "--config",
        &config.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .map(String::from)
    .to_vec()
}

/// Wait until `run` has `count` observations, the training still running (a guard of 120 s
/// against no progress at all).
fn wait_for_observations(run: &Path, count: usize, child: &mut std::process::Child) {
    let started = Instant::now();
    while observations(run).len() < count {
        assert!(started.elapsed() < Duration::from_secs(120), "no progress");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its process could be signalled");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Processes whose environment carries `tag` (ours and the node processes they started).
fn tagged(tag: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        if let Ok(env) = std::fs::read(entry.path().join("environ"))
            && env.split(|b| *b == 0).any(|kv| kv == tag.as_bytes())
        {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn distributed_training_equals_composed() {
    let config = config();
    let composed = dir("composed");
    assert!(furuta().args(train_args(&config, &composed, 3)).status().unwrap().success());
    let distributed = dir("distributed");
    let out = furuta()
        .args(train_args(&config, &distributed, 3))
        .args(["--distributed", "--domain-id", "141"])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let expected = observations(&composed);
    assert_eq!(expected.len(), 6);
    assert_eq!(observations(&distributed), expected);
    // Both bags hold the same number of loop samples.
    let count = |run: &Path| {
        let info = furuta().args(["bag", "info", &run.join("bag").display().to_string()]).stdout(Stdio::piped()).output().unwrap();
        let text = String::from_utf8_lossy(&info.stdout).into_owned();
        text.lines().find(|l| l.contains("/qube/state")).map(str::to_string).unwrap_or_default()
    };
    assert_eq!(count(&distributed), count(&composed));
    assert!(!count(&composed).is_empty());
    // The distributed bag keeps the logs from /rosout: of the other processes' nodes (a late reader
    // still gets each logger's newest record: transient local) and of the recorder's own process
    // (handed over in-process).
    let reader = furuta_recorder::BagReader::open(distributed.join("bag")).unwrap();
    let logs: Vec<furuta_msgs::Log> = reader
        .read(&furuta_recorder::ReadFilter::topics(["/rosout"]))
        .unwrap()
        .map(|m| <furuta_msgs::Log as furuta_msgs::RosMessage>::from_cdr(&m.unwrap().data).unwrap())
        .collect();
    let names: Vec<(&str, &str)> = logs.iter().map(|l| (l.name.as_str(), l.msg.as_str())).collect();
    for node in ["plant", "controller", "evaluator"] {
        assert!(names.iter().any(|(n, _)| *n == node), "no record of {node} in {names:?}");
    }
    assert!(
        names.iter().any(|(n, m)| *n == "optimizer" && m.contains("nodes started")),
        "no record of the recorder's process in {names:?}"
    );
    assert!(logs.iter().all(|l| [furuta_msgs::Log::INFO, furuta_msgs::Log::WARN, furuta_msgs::Log::ERROR].contains(&l.level)), "{names:?}");
}

#[test]
fn a_killed_distributed_run_leaves_no_node_behind_and_resumes() {
    let config = config();
    let straight = dir("straight");
    assert!(furuta().args(train_args(&config, &straight, 6)).status().unwrap().success());
    let expected = observations(&straight);

    let run = dir("killed");
    let tag = format!("FURUTA_TEST_TAG=kill-{}", std::process::id());
    let (key, value) = tag.split_once('=').unwrap();
    let mut child = furuta()
        .args(train_args(&config, &run, 6))
        .args(["--distributed", "--domain-id", "142"])
        .env(key, value)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_observations(&run, 4, &mut child);
    assert!(tagged(&tag).len() >= 4, "the train process and its three node processes are running");
    child.kill().unwrap(); // SIGKILL: the optimiser and recorder die with it
    child.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    while !tagged(&tag).is_empty() {
        assert!(Instant::now() < deadline, "node processes outlived their launcher: {:?}", tagged(&tag));
        std::thread::sleep(Duration::from_millis(50));
    }
    let resumed = furuta()
        .args([
            "train",
            "--method",
            "mobo-gm",
            "--quiet",
            "--iterations",
            "6",
            "--distributed",
            "--domain-id",
            "142",
            "--resume",
            &run.display().to_string(),
        ])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert_eq!(observations(&run), expected, "no evaluation lost or repeated");
}

/// The command line of a process, its arguments joined by spaces.
fn command_line(pid: u32) -> String {
    std::fs::read(format!("/proc/{pid}/cmdline")).map(|c| String::from_utf8_lossy(&c).replace('\0', " ")).unwrap_or_default()
}

/// Two rigs over DDS (a plant, a controller and an evaluator process each, domain 205), one of
/// them killed mid-evaluation: the optimizer hands its candidate to the other rig, every candidate
/// is observed once, and the killed rig's last candidate is evaluated by the rig that is left.
#[test]
fn two_distributed_rigs_go_on_without_one_that_is_killed() {
    two_rigs_without_one("KILL", "205", "rig /rig2 lost");
}

/// The same with rig 2's plant stopped (SIGSTOP) instead: after the stall timeout the rig is
/// taken for lost, stalled, and its candidate goes to rig 1. The timeout is 60 s: rig 1, never
/// silent for more than a fraction of a second here, must not be taken for stalled on a loaded
/// machine either.
#[test]
fn two_distributed_rigs_go_on_without_one_that_stalls() {
    two_rigs_without_one("STOP", "206", "stalled: no episode request or result");
}

fn two_rigs_without_one(signal: &str, domain: &str, says: &str) {
    let config = config();
    let run = dir("rigs");
    let log = dir("rigs.log");
    let tag = format!("FURUTA_TEST_TAG=rigs-{}", std::process::id());
    let (key, value) = tag.split_once('=').unwrap();
    let mut child = furuta()
        .args(train_args(&config, &run, 8))
        .args(["--distributed", "--rigs", "2", "--rig-stall-timeout", "60", "--domain-id", domain])
        .env(key, value)
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let status = signal_rig_2_and_wait(&run, &tag, signal, &mut child);
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains(says), "{stderr}");
    rig_1_took_over(&run, &tag);
}

/// Once `run` has 2 observations, signal rig 2's plant process (`kill -SIGNAL`) and wait for the
/// training to end (a guard of 300 s).
fn signal_rig_2_and_wait(run: &Path, tag: &str, signal: &str, child: &mut std::process::Child) -> std::process::ExitStatus {
    wait_for_observations(run, 2, child);
    let plant = tagged(tag).into_iter().find(|pid| {
        let line = command_line(*pid);
        line.contains("__ns:=/rig2") && line.contains("node plant ")
    });
    let plant = plant.expect("rig 2's plant process");
    assert!(Command::new("kill").args([&format!("-{signal}"), &plant.to_string()]).status().unwrap().success());
    let deadline = Instant::now() + Duration::from_secs(300);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(Instant::now() < deadline, "the training did not finish without rig 2");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every one of the 11 candidates observed once; the candidate rig 2 had when it was lost (the
/// last one sent to it) evaluated by rig 1; no node process left.
fn rig_1_took_over(run: &Path, tag: &str) {
    let observed = observations(run);
    let mut ids: Vec<u64> = observed.iter().map(|o| o["candidate_id"].as_u64().unwrap()).collect();
    ids.sort();
    assert_eq!(ids, (0..11).collect::<Vec<u64>>(), "every candidate observed once");
    let reader = furuta_recorder::BagReader::open(run.join("bag")).unwrap();
    let last_sent = reader
        .read(&furuta_recorder::ReadFilter::topics(["/rig2/optimizer/candidate"]))
        .unwrap()
        .map(|m| <furuta_msgs::Candidate as furuta_msgs::RosMessage>::from_cdr(&m.unwrap().data).unwrap())
        .last()
        .expect("rig 2 was sent candidates");
    let by = observed.iter().find(|o| o["candidate_id"].as_u64() == Some(last_sent.candidate_id as u64)).unwrap();
    assert_eq!(by["evaluation"]["rig"], "/rig1/evaluator", "candidate {} after rig 2 was lost", last_sent.candidate_id);
    let deadline = Instant::now() + Duration::from_secs(15);
    while !tagged(tag).is_empty() {
        assert!(Instant::now() < deadline, "node processes outlived the training: {:?}", tagged(tag));
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A lab's launch file of two rigs (here each a lockstep plant, controller and evaluator process,
/// without `on_exit`; domain 136), rig 2's plant killed mid-evaluation: the launch goes on, as ROS
/// 2's does; the optimizer's process, which knows nothing of rig 2's processes, takes the rig for
/// lost by its silence (the stall timeout), and rig 1 evaluates its candidate. Every candidate is
/// observed once.
#[test]
fn a_launched_lab_goes_on_without_a_rig_that_dies() {
    let config = config();
    let run = dir("lab");
    let log = dir("lab.log");
    let file = dir("lab").with_extension("launch.xml");
    let rig = |ns: &str| {
        ["plant", "controller", "evaluator"]
            .map(|kind| {
                format!(
                    r#"  <node pkg="furuta_mobo" exec="furuta" name="{kind}" namespace="{ns}" args="node {kind}"><param from="{}"/></node>"#,
                    config.display()
                )
            })
            .join("\n")
    };
    let text = format!(
        r#"<launch>
{}
{}
  <node pkg="furuta_mobo" exec="furuta" name="recorder" args="node recorder" on_exit="shutdown">
    <param name="bag" value="{run}/bag"/>
    <param name="rigs" value="[/rig1, /rig2]"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="optimizer" args="node optimizer" on_exit="shutdown">
    <param from="{config}"/>
    <param name="out" value="{run}"/>
    <param name="seed" value="3"/>
    <param name="iterations" value="8"/>
    <param name="rigs" value="[/rig1, /rig2]"/>
    <param name="rig_stall_timeout" value="60"/>
    <param name="listeners" value="2"/>
  </node>
</launch>
"#,
        rig("/rig1"),
        rig("/rig2"),
        run = run.display(),
        config = config.display(),
    );
    std::fs::write(&file, text).unwrap();
    let tag = format!("FURUTA_TEST_TAG=lab-{}", std::process::id());
    let (key, value) = tag.split_once('=').unwrap();
    let mut child = furuta()
        .arg("launch")
        .arg(&file)
        .env("ROS_DOMAIN_ID", "136")
        .env(key, value)
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let status = signal_rig_2_and_wait(&run, &tag, "KILL", &mut child);
    let stderr = std::fs::read_to_string(&log).unwrap();
    // The launch's code is the killed plant's (a node failed), and it went on past it.
    assert!(!status.success(), "{stderr}");
    assert!(stderr.contains("stalled: no episode request or result"), "{stderr}");
    assert!(stderr.contains("[optimizer] furuta node optimizer: stopped"), "the optimizer finished its budget:\n{stderr}");
    rig_1_took_over(&run, &tag);
}
