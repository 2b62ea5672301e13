//! `furuta bag play` heard over DDS by other processes:
//! - a Cyclone DDS subscriber (tests/python/cyclone_play_subscriber.py; the middleware of
//!   rmw_cyclonedds, an independent implementation) receives every message of the chosen topics,
//!   in order, with the recorded values, under the remapped name, and `/clock` following the bag;
//! - `furuta node recorder` (its own participant, its own bag) holds every message byte for byte;
//!   a paused playback publishes nothing until stepped, one message per step, the rest once
//!   resumed; a recorder run with `use_sim_time:=true` stamps what it hears with the player's `/clock`.
//!
//! Loopback only (the default discovery range; Cyclone through tests/python/cyclone_loopback.xml),
//! domains 181–184. Needs FURUTA_PYTHON (the README's test command sets it). When each message goes
//! out (the rate, pause and step, `/clock`'s ticks) is the player's unit test, on tokio's paused
//! clock; nothing here asserts when another process hears it, which a loaded machine decides.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use furuta_msgs::{DiagnosticArray, QubeCommand, QubeState, RosMessage, Time};
use furuta_recorder::{BagReader, BagWriter, WriterOptions};
use furuta_runtime::topics;
use serde_json::Value;

/// Steps recorded per topic, 2 ms apart (500 Hz): 0.598 s of bag time.
const STEPS: u32 = 300;
const PERIOD_NS: u64 = 2_000_000;
const START_NS: u64 = 1_000_000_000_000;

/// A recorded message: (topic, log time, CDR bytes).
type Recorded = Vec<(String, u64, Vec<u8>)>;

/// A bag of one episode's /qube/state and /qube/command (and a /diagnostics the player is told to
/// leave out); returns it and its messages of the two loop topics in order.
fn write_bag(dir: &Path) -> (PathBuf, Recorded) {
    let bag = dir.join("source");
    let mut w = BagWriter::create(&bag, "bag", WriterOptions::default()).unwrap();
    let spec = |name: &str| topics::graph().into_iter().find(|t| t.name == name).unwrap();
    let state = w.add_channel(topics::STATE, QubeState::TYPE_NAME, &QubeState::schema_text(), &spec(topics::STATE).qos).unwrap();
    let command = w.add_channel(topics::COMMAND, QubeCommand::TYPE_NAME, &QubeCommand::schema_text(), &spec(topics::COMMAND).qos).unwrap();
    let diag = w
        .add_channel(topics::DIAGNOSTICS, DiagnosticArray::TYPE_NAME, &DiagnosticArray::schema_text(), &spec(topics::DIAGNOSTICS).qos)
        .unwrap();
    let mut sent = Vec::new();
    for k in 0..STEPS {
        let t = START_NS + k as u64 * PERIOD_NS;
        let stamp = Time { sec: (t / 1_000_000_000) as i32, nanosec: (t % 1_000_000_000) as u32 };
        let s = QubeState { stamp, episode_id: 7, step: k, alpha: 0.001 * k as f64, beta: -0.002 * k as f64, voltage: 0.0, status: 1 };
        let bytes = s.to_cdr().unwrap();
        w.write(state, t, t, &bytes).unwrap();
        sent.push((topics::STATE.to_string(), t, bytes));
        let c = QubeCommand { stamp, episode_id: 7, step: k, voltage: 0.01 * k as f64 };
        let bytes = c.to_cdr().unwrap();
        w.write(command, t + 1000, t + 1000, &bytes).unwrap();
        sent.push((topics::COMMAND.to_string(), t + 1000, bytes));
        if k.is_multiple_of(100) {
            w.write(diag, t, t, &DiagnosticArray::default().to_cdr().unwrap()).unwrap();
        }
    }
    w.finish().unwrap();
    (bag, sent)
}

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn furuta(domain: u16, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_furuta"));
    c.args(args).env("ROS_DOMAIN_ID", domain.to_string()).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").stderr(Stdio::inherit());
    c
}

/// `furuta node recorder` into `bag` (the player waits for its subscriptions).
fn recorder(domain: u16, bag: &Path, extra: &[&str]) -> Killed {
    let bag_param = format!("bag:={}", bag.display());
    let mut args = vec!["node", "recorder", "--ros-args", "-p", &bag_param];
    for p in extra {
        args.extend(["-p", p]);
    }
    let child = furuta(domain, &args).stdin(Stdio::null()).stdout(Stdio::null()).spawn().unwrap();
    Killed(child)
}

/// SIGINT: the recorder finishes its bag and exits 0. The player ended once the recorder had
/// acknowledged every message, and a signalled recorder takes what it has before it closes.
fn stop(mut recorder: Killed) {
    assert!(Command::new("kill").args(["-INT", &recorder.0.id().to_string()]).status().unwrap().success());
    assert!(recorder.0.wait().unwrap().success(), "the recorder finished its bag");
}

fn recorded(bag: &Path) -> Recorded {
    let reader = BagReader::open(bag).unwrap();
    let mut out: Recorded = Vec::new();
    for m in reader.messages().unwrap() {
        let m = m.unwrap();
        if m.channel.topic == topics::STATE || m.channel.topic == topics::COMMAND {
            out.push((m.channel.topic.clone(), m.log_time, m.data));
        }
    }
    out
}

fn per_topic(messages: &Recorded, topic: &str) -> Vec<Vec<u8>> {
    messages.iter().filter(|(t, _, _)| t == topic).map(|(_, _, d)| d.clone()).collect()
}

/// A source bag in a temporary directory and `furuta node recorder` listening on `domain`.
struct Scene {
    _tmp: tempfile::TempDir,
    /// The bag to play, as an argument.
    source: String,
    /// Its /qube/state and /qube/command messages.
    sent: Recorded,
    /// The recorder's bag.
    heard_dir: PathBuf,
    recorder: Option<Killed>,
}

impl Scene {
    fn new(domain: u16, recorder_params: &[&str]) -> Self {
        let tmp = tempfile::Builder::new().prefix("furuta-bag-play-").tempdir().unwrap();
        let (source, sent) = write_bag(tmp.path());
        let heard_dir = tmp.path().join("heard");
        let recorder = Some(recorder(domain, &heard_dir, recorder_params));
        Self { source: source.display().to_string(), sent, heard_dir, recorder, _tmp: tmp }
    }

    /// Stops the recorder and reads what it heard.
    fn heard(&mut self) -> Recorded {
        stop(self.recorder.take().expect("heard once"));
        recorded(&self.heard_dir)
    }
}

fn unix_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64
}

#[test]
fn another_process_hears_every_chosen_message_in_order() {
    let domain = 181;
    let mut scene = Scene::new(domain, &[]);
    let source_arg = scene.source.clone();
    let out = furuta(
        domain,
        &[
            "bag",
            "play",
            &source_arg,
            "--rate",
            "0.5",
            "--topics",
            "/qube/state,/qube/command",
            "--delay",
            "0",
            "--wait-for-subscribers",
            "1",
        ],
    )
    .stdin(Stdio::null())
    .output()
    .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("/diagnostics: not played (not selected)") && text.contains("played 600 messages"), "{text}");
    let got = scene.heard();
    for topic in [topics::STATE, topics::COMMAND] {
        assert_eq!(per_topic(&got, topic), per_topic(&scene.sent, topic), "{topic}: every message, in order, byte for byte");
    }
    assert!(BagReader::open(&scene.heard_dir).unwrap().channels().all(|c| c.topic != topics::DIAGNOSTICS), "/diagnostics was not played");
    // When each message goes out at rate 0.5 is the pacing's unit test (furuta-dds player, on a
    // paused clock): when another process hears it depends on the machine's load.
}

#[test]
fn a_paused_playback_waits_steps_one_message_and_resumes() {
    let domain = 182;
    let mut scene = Scene::new(domain, &[]);
    let source_arg = scene.source.clone();
    let mut play = Killed(
        furuta(
            domain,
            &["bag", "play", &source_arg, "--start-paused", "--topics", "/qube/state", "--delay", "0", "--wait-for-subscribers", "1"],
        )
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap(),
    );
    use std::io::Write;
    std::thread::sleep(Duration::from_secs(3));
    let stdin = play.0.stdin.as_mut().unwrap();
    let stepped = unix_ns();
    stdin.write_all(b"s").unwrap();
    stdin.flush().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let resumed = unix_ns();
    stdin.write_all(b" ").unwrap();
    stdin.flush().unwrap();
    assert!(play.0.wait().unwrap().success());
    let got = scene.heard();
    assert_eq!(per_topic(&got, topics::STATE), per_topic(&scene.sent, topics::STATE), "every state, in order");
    // What holds however late a message is heard: nothing before the step, and one message for it
    // (the second only after the resume). That the step's goes out at once is the pacing's unit test.
    assert!(got[0].1 >= stepped, "nothing before the step (first at {}, step at {stepped})", got[0].1);
    assert!(got[1].1 >= resumed, "one message per step (second at {}, resumed at {resumed})", got[1].1);
}

#[test]
fn a_use_sim_time_node_follows_the_players_clock() {
    let domain = 183;
    let mut scene = Scene::new(domain, &["use_sim_time:=true"]);
    let source_arg = scene.source.clone();
    let out = furuta(
        domain,
        &["bag", "play", &source_arg, "--clock", "200", "--topics", "/qube/state", "--delay", "0", "--wait-for-subscribers", "1"],
    )
    .stdin(Stdio::null())
    .output()
    .unwrap();
    assert!(out.status.success());
    let got = scene.heard();
    assert_eq!(per_topic(&got, topics::STATE), per_topic(&scene.sent, topics::STATE), "every state, in order");
    // The recorder's clock is the player's /clock (200 Hz of wall time at rate 1: 5 ms of bag
    // time), not the wall clock (which is ~1.8e18 ns, far outside the bag's 1,000 s).
    let end = START_NS + (STEPS as u64 - 1) * PERIOD_NS;
    // (How close a stamp comes to its message's bag time is the load's: a stalled player's clock
    // runs on from the wall clock, up to the stall past the end; the clock's pacing is the
    // player's unit test.)
    for (_, heard_at, _) in &got {
        assert!((START_NS..=end + 1_000_000_000).contains(heard_at), "stamped {heard_at}, outside the bag's time {START_NS}…{end}");
    }
    assert!(got.windows(2).all(|w| w[0].1 <= w[1].1), "sim time never goes back");
}

/// The Cyclone subscriber of `state_topic`, /qube/command and /clock, once its readers exist.
fn cyclone(domain: u16, state_topic: &str) -> (Killed, std::io::Lines<BufReader<std::process::ChildStdout>>) {
    let python = std::env::var("FURUTA_PYTHON").expect("FURUTA_PYTHON: run the README's test command (tests/run.sh)");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python");
    let mut child = Command::new(python)
        .arg(dir.join("cyclone_play_subscriber.py"))
        .args([domain.to_string(), state_topic.into(), topics::COMMAND.into(), "2.0".into(), "90".into()])
        .current_dir(&dir)
        .env("CYCLONEDDS_URI", format!("file://{}", dir.join("cyclone_loopback.xml").display()))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("run the Cyclone subscriber (FURUTA_PYTHON)");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let ready = lines.next().unwrap().unwrap();
    assert!(ready.starts_with("READY"), "{ready}");
    (Killed(child), lines)
}

#[test]
fn cyclone_hears_every_chosen_message_in_order_with_clock_and_remap() {
    let tmp = tempfile::Builder::new().prefix("furuta-bag-play-").tempdir().unwrap();
    let (source, _) = write_bag(tmp.path());
    let domain = 184;
    let (mut sub, lines) = cyclone(domain, "/replay/state");
    let source_arg = source.display().to_string();
    let args = ["bag", "play", &source_arg, "--rate", "0.5", "--topics", "/qube/state,/qube/command", "--clock", "100"];
    // Cyclone takes up to ~2 s to match a new RustDDS writer (volatile samples sent before are
    // lost): the player waits for its three subscriptions.
    let out = furuta(domain, &args)
        .args(["--remap", "/qube/state:=/replay/state", "--delay", "0", "--wait-for-subscribers", "1"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success());
    let got: Vec<Value> = lines.map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
    assert!(sub.0.wait().unwrap().success(), "the subscriber heard the playback and went quiet");

    let of = |kind: &str| got.iter().filter(|v| v["kind"] == kind).collect::<Vec<_>>();
    let all: Vec<u64> = (0..STEPS as u64).collect();
    let steps = |kind: &str| of(kind).iter().map(|v| v["step"].as_u64().unwrap()).collect::<Vec<_>>();
    assert_eq!(steps("state"), all, "every state, in order, under /replay/state");
    assert_eq!(steps("command"), all, "every command, in order");
    for v in of("state") {
        let k = v["step"].as_f64().unwrap();
        assert_eq!((v["episode_id"].as_u64(), v["alpha"].as_f64(), v["beta"].as_f64()), (Some(7), Some(0.001 * k), Some(-0.002 * k)));
    }
    // (When each message goes out at the rate is the pacing's unit test; the load decides when it
    // is heard.) /clock: the bag's time, never backwards, inside the bag's range.
    let clock: Vec<u64> =
        of("clock").iter().map(|v| v["clock"]["sec"].as_u64().unwrap() * 1_000_000_000 + v["clock"]["nanosec"].as_u64().unwrap()).collect();
    assert!(clock.len() >= 60, "{} /clock messages in about 1.2 s at 100 Hz", clock.len());
    assert!(clock.windows(2).all(|w| w[0] <= w[1]), "/clock never goes back");
    let end = START_NS + (STEPS as u64 - 1) * PERIOD_NS + 1000;
    assert!(clock.iter().all(|&t| (START_NS..=end).contains(&t)), "/clock within the bag's time");
}
