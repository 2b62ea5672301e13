//! The Qube bridge through the real `furuta` binary against the fake HIL library (furuta-fake-hil:
//! `libhil.so` + the `fake-qube-device` process simulating the hardware twin), over DDS on loopback
//! (domains 189–197). The device writes what the "hardware" does to a state file, one event a line
//! (`<ms> <event> key=value …`), which these tests read.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The fake library and its device, built once (tests/run.sh builds them first; a bare
/// `cargo test` builds them here).
fn fake_library() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let dir = Path::new(env!("CARGO_BIN_EXE_furuta")).parent().unwrap().to_path_buf();
        let (lib, device) = (dir.join("libhil.so"), dir.join("fake-qube-device"));
        if !lib.exists() || !device.exists() {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let status = Command::new(cargo)
                .args(["build", "--release", "--locked", "-p", "furuta-fake-hil"])
                .current_dir(env!("CARGO_MANIFEST_DIR"))
                .status()
                .expect("run cargo build for the fake HIL library");
            assert!(status.success(), "building furuta-fake-hil failed");
        }
        assert!(lib.exists() && device.exists(), "{} and {} after the build", lib.display(), device.display());
        lib
    })
}

/// Under a plain `cargo test` (this binary's tests in one process) the rig tests run one at a time:
/// several 500 Hz rigs on two cores beside the numerics turn scheduling delays into realtime faults
/// (re-run, but slow). The README's test command runs each test in a process of its own, where
/// nextest's `fake-card` group allows two at a time (.config/nextest.toml).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A scratch directory with the state and lock files of one fake card.
struct Rig {
    dir: PathBuf,
}

impl Rig {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("furuta-qube-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("fast.yaml"), FAST).unwrap();
        Self { dir }
    }
    fn state(&self) -> String {
        std::fs::read_to_string(self.dir.join("state.log")).unwrap_or_default()
    }
    fn lines(&self) -> Vec<String> {
        self.state().lines().map(str::to_string).collect()
    }
    fn furuta(&self, faults: &str) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_furuta"));
        c.env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .env("QUANSER_HIL_LIBRARY", fake_library())
            .env("FAKE_HIL_STATE", self.dir.join("state.log"))
            .env("FAKE_HIL_LOCK", self.dir.join("qube.lock"))
            .env("FAKE_HIL_FAULT", faults)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null());
        c
    }
    /// `furuta train --plant qube` on `domain`, few short episodes, a gain box around the LQR.
    fn train(&self, faults: &str, domain: u16, iterations: u32) -> Command {
        let mut c = self.furuta(faults);
        c.args(["train", "--plant", "qube", "--method", "scalar-bo", "--quiet", "--joint-states-every", "0"])
            .args(["--iterations", &iterations.to_string(), "--domain-id", &domain.to_string()])
            .arg("--config")
            .arg(self.dir.join("fast.yaml"))
            .arg("--out")
            .arg(self.dir.join("run"));
        c
    }
    /// `command` with `args`, `--config <dir>/<config> --out <dir>/run`, run to its end.
    fn run_in_dir(&self, command: &mut Command, args: &[&str], config: &str) -> Output {
        command.args(args).arg("--config").arg(self.dir.join(config)).arg("--out").arg(self.dir.join("run")).output().unwrap()
    }
    /// Wait until the state file has a line containing `what`.
    fn wait_for(&self, what: &str, timeout: Duration) -> bool {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if self.state().contains(what) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
    /// The bridge process: the fake device's parent (the device's pid is in the lock file).
    fn bridge_pid(&self) -> Option<u32> {
        let device: u32 = std::fs::read_to_string(self.dir.join("qube.lock")).ok()?.trim().parse().ok()?;
        let stat = std::fs::read_to_string(format!("/proc/{device}/stat")).ok()?;
        stat.rsplit(')').next()?.split_whitespace().nth(1)?.parse().ok()
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Short episodes, one per candidate, gains near the LQR (stable, so the reset catches the
/// pendulum upright), a pendulum that falls is swung up after 1 s.
const FAST: &str = "evaluator:
  ros__parameters:
    episode_duration: 0.5
    performance_episodes: 1
    stability_window: 0.2
    recheck: {enabled: false}
optimizer:
  ros__parameters:
    n_init: 2
    bounds: [[0.3, 0.4], [-20.0, -19.0], [0.7, 0.8], [-1.3, -1.2]]
qube:
  ros__parameters:
    reset:
      still_timeout: 1.0
";

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Kill a child still running (a test that failed half-way) and reap it.
struct Reaper(Option<Child>);
impl Drop for Reaper {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn wait(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    while t.elapsed() < timeout {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn signal(pid: u32, sig: &str) {
    assert!(Command::new("kill").args([sig, &pid.to_string()]).status().unwrap().success());
}

/// Index of the first line containing `what`.
fn position(lines: &[String], what: &str) -> Option<usize> {
    lines.iter().position(|l| l.contains(what))
}

/// The bridge itself made the rig safe: after the last time it enabled the amplifier, it disabled
/// it at 0 V. (Whether the 0.1 s watchdog also expired during the shutdown is the machine's load.)
fn made_safe_by_the_bridge(lines: &[String]) -> bool {
    let last_enabled = lines.iter().rposition(|l| l.contains("amplifier enabled")).unwrap_or(0);
    lines[last_enabled..].iter().any(|l| l.contains("amplifier disabled") && l.contains("volts=0.000"))
}

#[test]
fn the_binary_links_no_quanser_library_and_bad_installs_are_one_line_exit_2() {
    let ldd = Command::new("ldd").arg(env!("CARGO_BIN_EXE_furuta")).output().expect("ldd");
    assert!(ldd.status.success());
    let libs = String::from_utf8_lossy(&ldd.stdout).to_lowercase();
    assert!(libs.contains("libc.so"), "ldd lists the binary's libraries: {libs}");
    assert!(!libs.contains("hil") && !libs.contains("quanser"), "the binary links a Quanser library:\n{libs}");

    let rig = Rig::new("install");
    for (args, words) in [
        (vec!["node", "plant", "--ros-args", "-p", "profile:=qube", "-p", "hil_library:=/nonexistent/libhil.so"], "/nonexistent/libhil.so"),
        (
            vec!["node", "plant", "--ros-args", "-p", "profile:=qube", "-p", "hil_library:=/lib/x86_64-linux-gnu/libm.so.6"],
            "no symbol `hil_open`",
        ),
        (vec!["qube", "check", "--hil-library", "/nonexistent/libhil.so"], "cannot load the Quanser HIL library"),
        (vec!["evaluate", "--gains", "lqr", "--plant", "qube", "--hil-library", "/nonexistent/libhil.so"], "/nonexistent/libhil.so"),
        (vec!["scenarios", "--gains", "lqr", "--plant", "qube", "--spread", "public"], "--plant qube"),
        (vec!["episode", "--gains", "lqr", "--plant", "qube", "--scenario", "mass_3g", "--csv", "/dev/null"], "mass_3g"),
        (vec!["node", "plant", "--ros-args", "-p", "profile:=twin", "-p", "reset:=swing_up"], "timing:=realtime"),
    ] {
        let o = rig.furuta("").args(&args).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: one line: {err}");
        assert!(err.contains(words), "{args:?}: {err}");
    }
    assert!(rig.state().is_empty(), "nothing opened the card");
}

#[test]
fn the_qube_launch_file_checks_without_opening_the_card() {
    let rig = Rig::new("launch");
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_scripts/qube.launch.xml");
    let out = rig.dir.join("run");
    let o = rig.furuta("").arg("launch").arg(&file).arg(format!("out:={}", out.display())).arg("--check").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(rig.state().is_empty() && !out.exists(), "--check opened the card or made the run directory");
    let o = rig
        .furuta("")
        .env("QUANSER_HIL_LIBRARY", "/nonexistent/libhil.so")
        .arg("launch")
        .arg(&file)
        .arg(format!("out:={}", out.display()))
        .arg("--check")
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("/nonexistent/libhil.so") && err.trim().lines().count() == 1, "{err}");
    // The two-Qube lab launch checks too.
    let rigs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch_scripts/rigs.launch.xml");
    let o = rig.furuta("").arg("launch").arg(&rigs).arg(format!("out:={}", out.display())).arg("--check").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(rig.state().is_empty() && !out.exists(), "--check opened a card or made the run directory");
}

#[test]
fn open_failures_show_the_sdk_text_and_a_stale_card_says_how_to_clear_it() {
    let rig = Rig::new("open");
    let o = rig.furuta("open_failure").args(["node", "plant", "--ros-args", "-p", "profile:=qube"]).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("hil_open: The board could not be found") && err.contains("-108"), "{err}");
    let o = rig.furuta("board_already_open").args(["node", "plant", "--ros-args", "-p", "profile:=qube"]).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("-1073") && err.contains("unplug and replug"), "{err}");
}

#[test]
fn qube_check_reads_the_encoders_cycles_the_led_and_closes_at_zero_volts() {
    let rig = Rig::new("check");
    let o = rig.furuta("").args(["qube", "check", "--seconds", "0.3", "--motion"]).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}{out}", stderr(&o));
    for step in [
        "1. loaded the HIL SDK",
        "2. opened qube_servo2_usb #0",
        "3. encoders zeroed",
        "4. cycling the LED",
        "5. gentle motion test",
        "6. motor 0 V",
    ] {
        assert!(out.contains(step), "missing {step:?} in\n{out}");
    }
    // The twin behind the fake: +1 V drives the arm positive, the model's convention.
    assert!(out.contains("alpha rises with V"), "{out}");
    let lines = rig.lines();
    let armed = position(&lines, "watchdog_started").expect("watchdog armed");
    let enabled = position(&lines, "amplifier enabled").expect("amplifier enabled");
    assert!(armed < enabled, "the watchdog is armed before the amplifier is enabled:\n{}", rig.state());
    for colour in ["led 1,0,0", "led 0,1,0", "led 0,0,1"] {
        assert!(position(&lines, colour).is_some(), "LED {colour} in\n{}", rig.state());
    }
    assert!(lines.last().unwrap().contains("closed volts=0.000 amp=0 led=1,0,0"), "{}", rig.state());
}

#[test]
fn a_training_over_the_bridge_resets_the_pendulum_before_every_episode() {
    let _serial = one_at_a_time();
    let rig = Rig::new("train");
    let started = Instant::now();
    let o = rig.train("", 190, 1).output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let seconds = started.elapsed().as_secs_f64();
    let csv = std::fs::read_to_string(rig.dir.join("run/observations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "2 Sobol + 1 model-based evaluations:\n{csv}");
    let lines = rig.lines();
    // Safety order: armed watchdog, then the amplifier.
    let armed = position(&lines, "watchdog_started").expect("armed");
    let enabled = position(&lines, "amplifier enabled watchdog_running=true").expect("enabled");
    assert!(armed < enabled);
    // Every episode (LED green) follows a reset (LED blue); the first one swung the hanging
    // pendulum up, which takes seconds.
    let colours: Vec<&str> = lines.iter().filter_map(|l| l.split_whitespace().nth(2).filter(|_| l.contains(" led "))).collect();
    let episodes = colours.iter().filter(|c| **c == "0,1,0").count();
    // One per candidate, plus any re-run of a faulted one (the evaluator counts those too).
    assert_eq!(episodes as u32, episodes_run(&rig), "{colours:?}");
    assert!(episodes >= 3, "{colours:?}");
    for (i, c) in colours.iter().enumerate() {
        if *c == "0,1,0" {
            assert_eq!(colours[i - 1], "0,0,1", "a reset before episode at {i}: {colours:?}");
        }
    }
    let ms = |what: &str| -> u64 { lines[position(&lines, what).unwrap()].split_whitespace().next().unwrap().parse().unwrap() };
    let first_reset_ms = ms("led 0,1,0") - ms("led 0,0,1");
    assert!(first_reset_ms > 1000, "the swing-up from hanging took {first_reset_ms} ms");
    assert!(lines.last().unwrap().contains("closed volts=0.000 amp=0 led=1,0,0 task_running=false"), "{}", rig.state());
    assert!(made_safe_by_the_bridge(&lines), "{}", rig.state());
    // The report names the card, and says how to evaluate its controller there again.
    let summary = std::fs::read_to_string(rig.dir.join("run/summary.md")).unwrap();
    assert!(summary.contains("| plant, scenario | qube_servo2_usb card 0 (Quanser HIL SDK)"), "{summary}");
    assert!(summary.contains(" --plant qube`"), "{summary}");
    let front: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(rig.dir.join("run/pareto_front.json")).unwrap()).unwrap();
    assert_eq!(front["plant"], "qube_servo2_usb card 0 (Quanser HIL SDK)");
    println!("training over the fake Qube: 3 evaluations in {seconds:.1} s; first reset {first_reset_ms} ms");
}

#[test]
fn the_same_reset_runs_on_the_simulated_twin_in_realtime() {
    let _serial = one_at_a_time();
    let rig = Rig::new("twin");
    let o = rig.run_in_dir(
        rig.furuta("").env("RUST_LOG", "warn,furuta_qube=info"),
        &["train", "--distributed", "--realtime", "--swing-up-reset", "--plant", "twin", "--method", "scalar-bo", "--quiet"]
            .into_iter()
            .chain(["--iterations", "0", "--domain-id", "196", "--joint-states-every", "0"])
            .collect::<Vec<_>>(),
        "fast.yaml",
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let resets: Vec<&str> = err.lines().filter(|l| l.contains("plant: reset: reset done: handing over at step 0")).collect();
    assert_eq!(
        resets.len() as u32,
        episodes_run(&rig),
        "a reset before every episode:
{err}"
    );
    // The first from hanging: a swing-up of a second or more; the pendulum never came from a card.
    let swing: f64 = resets[0].split("swing_up_s=").nth(1).unwrap().split([',', ')']).next().unwrap().parse().unwrap();
    assert!(swing > 0.5, "{}", resets[0]);
    for r in &resets {
        println!("twin reset: {}", r.split("(outcome").nth(1).unwrap_or(r));
    }
    assert!(rig.state().is_empty(), "no HIL library involved");
}

/// Start a training, wait for the first episode, signal the bridge; the state file afterwards, and
/// the training's exit status (None: still running after a minute) and its stderr.
fn signal_the_bridge(name: &str, domain: u16, sig: &str) -> (Rig, Option<std::process::ExitStatus>, String) {
    let _serial = one_at_a_time();
    let rig = Rig::new(name);
    let err_file = std::fs::File::create(rig.dir.join("train.err")).unwrap();
    let child = rig.train("", domain, 5).stdout(Stdio::null()).stderr(err_file).spawn().unwrap();
    let mut reaper = Reaper(Some(child));
    assert!(rig.wait_for("led 0,1,0", Duration::from_secs(120)), "no episode began:\n{}", rig.state());
    std::thread::sleep(Duration::from_millis(200));
    let bridge = rig.bridge_pid().expect("the bridge process");
    signal(bridge, sig);
    // The bridge's own exit status is not ours to wait for (it is the training's child); wait for
    // the card's last word instead.
    let done = if sig == "-KILL" { "device_exit" } else { "closed" };
    assert!(rig.wait_for(done, Duration::from_secs(60)), "{sig}: no {done:?}:\n{}", rig.state());
    let train = reaper.0.as_mut().unwrap();
    let status = wait(train, Duration::from_secs(60));
    let err = std::fs::read_to_string(rig.dir.join("train.err")).unwrap();
    (rig, status, err)
}

#[test]
fn sigint_and_sigterm_of_the_bridge_leave_zero_volts_the_amplifier_off_and_the_card_closed() {
    for (name, domain, signal) in [("sigint", 191, "-INT"), ("sigterm", 197, "-TERM")] {
        let (rig, train, err) = signal_the_bridge(name, domain, signal);
        // The training cannot go on without its rig: it stops at once, with the cause, and can be
        // resumed (it does not wait for an evaluation that will never come).
        assert!(train.is_some_and(|s| s.code() == Some(1)), "{name}: the training {train:?}\n{err}");
        assert!(err.contains("a node process ended before the training: plant"), "{name}:\n{err}");
        assert!(err.contains("--resume"), "{name}:\n{err}");
        let lines = rig.lines();
        let closed = lines.iter().find(|l| l.contains(" closed ")).unwrap_or_else(|| panic!("{name}: not closed:\n{}", rig.state()));
        assert!(closed.contains("volts=0.000 amp=0 led=1,0,0 task_running=false"), "{name}: {closed}");
        let (stopped, deleted) = (position(&lines, "task_stopped").unwrap(), position(&lines, "task_deleted").unwrap());
        assert!(stopped < deleted && deleted < position(&lines, " closed ").unwrap(), "{name}");
        assert!(made_safe_by_the_bridge(&lines), "{name}: a clean stop needs no watchdog:\n{}", rig.state());
        assert!(!rig.dir.join("qube.lock").exists(), "{name}: the card was released");
    }
}

#[test]
fn sigkill_of_the_bridge_is_caught_by_the_watchdog_within_its_timeout() {
    let (rig, train, err) = signal_the_bridge("sigkill", 192, "-KILL");
    assert!(train.is_some_and(|s| s.code() == Some(1)), "the training {train:?}\n{err}");
    assert!(err.contains("a node process ended before the training: plant") && err.contains("SIGKILL"), "{err}");
    let lines = rig.lines();
    let expired = lines.iter().find(|l| l.contains("watchdog_expired")).unwrap_or_else(|| panic!("no expiry:\n{}", rig.state()));
    assert!(expired.contains("volts=0.000 amp=0"), "{expired}");
    let since: f64 = expired.split("since_reload_ms=").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap();
    // Timeout 100 ms: never before it (how soon after it is the device process's scheduling; the
    // README gives the figure measured).
    assert!(since >= 100.0, "0 V {since} ms after the last reload, before the timeout");
    println!("SIGKILL: the watchdog set 0 V {since} ms after the last reload");
    assert!(position(&lines, "client_gone").unwrap() < position(&lines, "device_exit").unwrap());
    assert!(!rig.state().contains(" closed "), "a killed process cannot close the card");
    // The card was left open: the next bridge says how to clear it.
    let o = rig.furuta("").args(["node", "plant", "--ros-args", "-p", "profile:=qube"]).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("-1073") && err.contains("left it open"), "{err}");
}

#[test]
fn an_amplifier_fault_and_a_process_that_stops_reloading_stop_the_bridge_by_name() {
    for (faults, domain, words) in [
        ("amplifier_fault_after=1.0", 193, "amplifier fault input (digital input 0) is set"),
        ("stop_reloading_after=2.0", 194, "the card's watchdog expired"),
    ] {
        let _serial = one_at_a_time();
        let rig = Rig::new(&format!("fault{domain}"));
        let mut child = rig.train(faults, domain, 0).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        let status = wait(&mut child, Duration::from_secs(120));
        let _ = child.kill();
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert!(status.is_some_and(|s| s.code() == Some(1)), "{faults}: {status:?}\n{err}");
        assert!(err.contains(&format!("the Qube bridge stopped the run: {words}")), "{faults}:\n{err}");
        assert!(err.contains("a node process ended before the training: plant"), "{faults}:\n{err}");
        let lines = rig.lines();
        let closed = lines.iter().find(|l| l.contains(" closed ")).unwrap_or_else(|| panic!("{faults}: not closed:\n{}", rig.state()));
        assert!(closed.contains("volts=0.000 amp=0 led=1,0,0 task_running=false"), "{faults}: {closed}");
        if faults.starts_with("stop_reloading") {
            assert!(rig.state().contains("watchdog_expired"), "{}", rig.state());
        }
    }
}

#[test]
fn missed_samples_make_a_realtime_fault_that_is_re_run() {
    let _serial = one_at_a_time();
    let rig = Rig::new("missed");
    let o = rig.train("missed_samples_after=0", 195, 0).output().unwrap();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("3 samples missed by the card's task: realtime fault, episode aborted at 0 V"), "{err}");
    assert!(rig.state().contains("fault missed_samples=3"));
    // 2 candidates, 1 episode each, plus at least the re-run of the faulted one; every episode the
    // evaluator counts ran on the rig.
    let episodes = episodes_run(&rig);
    assert!(episodes >= 3, "{episodes}");
    let green = rig.lines().iter().filter(|l| l.contains("led 0,1,0")).count();
    assert_eq!(green as u32, episodes, "{}", rig.state());
}

/// Episodes the evaluator ran (re-runs included), summed over the run's observations.
fn episodes_run(rig: &Rig) -> u32 {
    let csv = std::fs::read_to_string(rig.dir.join("run/observations.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "episodes").unwrap();
    csv.lines().skip(1).map(|l| l.split(',').nth(col).unwrap().parse::<u32>().unwrap()).sum()
}

/// The paper's protocol, not a shortened one: 10 performance episodes of 5 s (then the gain-margin
/// search if the candidate is nominally stable on the twin behind the card), one candidate near
/// the LQR, the automatic reset before every episode.
const PROTOCOL: &str = "optimizer:
  ros__parameters:
    n_init: 1
    bounds: [[0.3, 0.4], [-20.0, -19.0], [0.7, 0.8], [-1.3, -1.2]]
";

#[test]
fn a_default_protocol_evaluation_on_the_card_completes_and_is_used_as_data() {
    let _serial = one_at_a_time();
    let rig = Rig::new("protocol");
    std::fs::write(rig.dir.join("protocol.yaml"), PROTOCOL).unwrap();
    let args = ["train", "--plant", "qube", "--method", "mobo-gm", "--quiet", "--iterations", "0", "--domain-id", "189"];
    let o = rig.run_in_dir(&mut rig.furuta(""), &args, "protocol.yaml");
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let csv = std::fs::read_to_string(rig.dir.join("run/observations.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "one evaluation, used:\n{csv}");
    let col = |name: &str| rows[0].iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let row = &rows[1];
    assert_eq!(row[col("used")], "true", "{csv}");
    assert_eq!(row[col("robustness_kind")], "gain", "judged, not abandoned: {csv}");
    let episodes: u32 = row[col("episodes")].parse().unwrap();
    assert!(episodes >= 10, "the 10 performance episodes at least: {csv}");
    // Every episode it counts ran on the card, each after a reset, each the protocol's 5 s unless
    // the pendulum fell (the device logs the LED: green while an episode runs).
    let lines = rig.lines();
    let green: Vec<u64> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains("led 0,1,0"))
        .map(|(i, l)| {
            let start: u64 = l.split_whitespace().next().unwrap().parse().unwrap();
            let end: u64 = lines[i + 1..]
                .iter()
                .find(|n| n.contains(" led "))
                .map_or(start, |n| n.split_whitespace().next().unwrap().parse().unwrap());
            end - start
        })
        .collect();
    assert_eq!(green.len() as u32, episodes, "{}", rig.state());
    assert!(green.iter().filter(|ms| **ms >= 4_900).count() >= 10, "at least 10 full 5 s episodes: {green:?} ms");
    // The run's rig time in episodes is the samples the bridge ran them for, as the recorder (in
    // another process) heard them: every RUNNING state, and the failing sample of a failed
    // episode. Counted in samples, so no machine load moves it. Its resets took time.
    let (mut running, mut failed) = (0u64, 0u64);
    for m in furuta_recorder::BagReader::open(rig.dir.join("run/bag")).unwrap().messages().unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/qube/state" {
            let state = <furuta_msgs::QubeState as furuta_msgs::RosMessage>::from_cdr(&m.data).unwrap();
            running += u64::from(state.status == furuta_msgs::QubeState::STATUS_RUNNING);
            failed += u64::from(state.status == furuta_msgs::QubeState::STATUS_FAILED);
        }
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(rig.dir.join("run/summary.json")).unwrap()).unwrap();
    let episode_s = summary["episode_s"].as_f64().unwrap();
    let heard_s = (running + failed) as f64 / 500.0;
    assert!((episode_s - heard_s).abs() < 1e-6, "{episode_s} rig-s in episodes; the bag holds {heard_s} s of episode samples");
    assert!(summary["reset_s"].as_f64().unwrap() > 1.0, "the first reset swings the pendulum up: {summary}");
    // The bag, recorded in another process over DDS, holds every sample: the judge run again on it
    // reproduces every recorded episode result and the evaluation exactly.
    let rejudge = rig.furuta("").args(["bag", "rejudge"]).arg(rig.dir.join("run/bag")).output().unwrap();
    let out = String::from_utf8_lossy(&rejudge.stdout);
    assert!(rejudge.status.success(), "{out}{}", stderr(&rejudge));
    assert!(out.contains("reproduced exactly"), "{out}");
    assert!(lines.last().unwrap().contains("closed volts=0.000 amp=0 led=1,0,0 task_running=false"), "{}", rig.state());
}

/// `furuta scenarios --plant qube` at the protocol's length (5 s episodes): each scenario's episode
/// on the card after a reset, the card closed between scenarios (the motor off while the operator
/// would change the rig), the bridge injecting the noise scenarios' noise, the paper's table at the
/// end. (Masses: the next test.)
#[test]
fn scenarios_on_the_card_run_each_scenario_after_a_reset_and_give_the_table() {
    let _serial = one_at_a_time();
    let rig = Rig::new("scenarios");
    let o = rig
        .furuta("")
        .args(["scenarios", "--plant", "qube", "--gains", "lqr", "--runs", "1", "--json", "--domain-id", "202"])
        .args(["--scenarios", "standard,motor_noise,encoder_noise"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}\n{}", stderr(&o), rig.state());
    let table: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(table["plant"], "qube_servo2_usb card 0");
    let rows = table["scenarios"].as_array().unwrap();
    assert_eq!(rows.iter().map(|r| r["scenario"].as_str().unwrap()).collect::<Vec<_>>(), ["standard", "motor_noise", "encoder_noise"]);
    assert!(rows.iter().all(|r| r["runs"] == 1 && r["failure_rate"] == 0.0), "the LQR holds the fake twin: {rows:?}");
    // Motor noise and encoder noise each cost reward the standard run does not pay.
    let er = |i: usize| rows[i]["expected_return"].as_f64().unwrap();
    assert!(er(1) < er(0) && er(2) < er(0), "E[R] standard {} motor noise {} encoder noise {}", er(0), er(1), er(2));
    // One card session per scenario, each closed at 0 V, each with one full 5 s episode (LED green
    // for 5 s). A loaded machine can fault an episode (a late sample): it runs again, reported, and
    // is not counted.
    let lines = rig.lines();
    let sessions: Vec<&[String]> = lines.split(|l| l.contains(" open")).filter(|s| !s.is_empty()).collect();
    assert_eq!(sessions.len(), 3, "{}", rig.state());
    let mut greens = 0;
    for session in &sessions {
        assert!(session.last().unwrap().contains("closed volts=0.000 amp=0"), "{}", rig.state());
        let green_ms: Vec<u64> = session
            .iter()
            .enumerate()
            .filter(|(_, l)| l.contains("led 0,1,0"))
            .map(|(i, l)| {
                let ms = |l: &str| -> u64 { l.split_whitespace().next().unwrap().parse().unwrap() };
                session[i + 1..].iter().find(|n| n.contains(" led ")).map_or(0, |n| ms(n) - ms(l))
            })
            .collect();
        // (An episode that faulted late, past 4.9 s, is a long green too.)
        assert!(green_ms.iter().any(|ms| *ms >= 4_900), "a full episode in every scenario: {green_ms:?} ms");
        greens += green_ms.len();
    }
    assert_eq!(greens as u64, 3 + table["faulted_reruns"].as_u64().unwrap(), "{}", rig.state());
}

/// A mass scenario on the card at the protocol's length: the operator is asked to tape the mass
/// on (answered from a file), the fake card's twin carries it, and the automatic reset, whose model
/// carries the scenario's mass, brings the pendulum up before a full 5 s episode; the card is
/// closed at 0 V.
#[test]
fn a_mass_scenario_on_the_card_is_reset_with_the_mass_taped_on() {
    let _serial = one_at_a_time();
    let rig = Rig::new("mass-reset");
    let (taped, answers) = (rig.dir.join("taped"), rig.dir.join("answers"));
    std::fs::write(&taped, "mass_9g").unwrap();
    std::fs::write(&answers, "\n\n").unwrap(); // tape it on; take it off at the end
    let o = rig
        .furuta("")
        .env("FAKE_HIL_MASS_FILE", &taped)
        .args(["scenarios", "--plant", "qube", "--gains", "lqr", "--runs", "1", "--json", "--domain-id", "208"])
        .args(["--scenarios", "mass_9g", "--answers"])
        .arg(&answers)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}\n{}", stderr(&o), rig.state());
    assert!(stderr(&o).contains("tape 9 g"), "the operator was asked: {}", stderr(&o));
    let table: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(table["scenarios"][0]["runs"], 1, "{table}");
    let state = rig.state();
    assert!(state.contains("mass scenario=mass_9g"), "{state}");
    let lines = rig.lines();
    let ms = |l: &str| -> u64 { l.split_whitespace().next().unwrap().parse().unwrap() };
    let greens: Vec<u64> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains("led 0,1,0"))
        .map(|(i, l)| lines[i + 1..].iter().find(|n| n.contains(" led ")).map_or(0, |n| ms(n) - ms(l)))
        .collect();
    assert!(greens.iter().any(|ms| *ms >= 4_900), "a full episode after the reset: {greens:?} ms\n{state}");
    assert!(lines.last().unwrap().contains("closed volts=0.000 amp=0"), "{state}");
}

/// `furuta experiment hardware --plant qube`, guided, on the card: one short scalar-BO training
/// with the automatic reset (5 s episodes, one per candidate), then Table II's four scenarios at
/// the protocol's length, the operator's prompts answered on stdin by this test, which tapes each
/// scenario's mass onto the fake card as it is asked to; the same tables as the twin's, the test
/// naming the card. A resume then finds every run finished and opens no card.
#[test]
fn the_guided_hardware_experiment_trains_and_tests_on_the_card() {
    use std::io::{BufRead, Write};
    let _serial = one_at_a_time();
    let rig = Rig::new("experiment");
    let config = rig.dir.join("protocol-length.yaml");
    std::fs::write(&config, FAST.replace("    episode_duration: 0.5\n", "")).unwrap();
    let taped = rig.dir.join("taped");
    std::fs::write(&taped, "").unwrap();
    let out = rig.dir.join("exp");
    let args = ["experiment", "hardware", "--plant", "qube", "--methods", "scalar-bo", "--seeds", "1", "--iterations", "1"];
    let mut child = rig
        .furuta("")
        .env("FAKE_HIL_MASS_FILE", &taped)
        .args(args)
        .args(["--test-runs", "1", "--domain-id", "209", "--answers", "-", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The operator: tape what the prompt names (its mass only; the bridge injects the noise), then Enter.
    let mut answers = child.stdin.take().unwrap();
    let stderr_lines = std::io::BufReader::new(child.stderr.take().unwrap());
    let operator_taped = taped.clone();
    let operator = std::thread::spawn(move || {
        let mut lines = Vec::new();
        for line in stderr_lines.lines().map_while(Result::ok) {
            if let Some(prompt) = line.strip_prefix(">>> ") {
                let scenario = prompt.strip_prefix("Scenario ").and_then(|p| p.split(':').next()).unwrap_or("");
                let mass = if prompt.contains("take every added mass off") || prompt.starts_with("Done") { "" } else { scenario };
                std::fs::write(&operator_taped, mass.split('+').next().unwrap()).unwrap();
                // The device reads the file every 100 ms; the card is closed until the answer.
                std::thread::sleep(Duration::from_millis(300));
                let _ = answers.write_all(b"\n");
            }
            lines.push(line);
        }
        lines
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(600), "the experiment made no progress\n{}", rig.state());
        std::thread::sleep(Duration::from_millis(50));
    };
    let log = operator.join().unwrap().join("\n");
    assert!(status.success(), "{log}\n{}", rig.state());
    let prompts: Vec<&str> = log.lines().filter(|l| l.starts_with(">>> ")).collect();
    assert_eq!(prompts.len(), 5, "four scenarios and the end: {prompts:?}");
    assert!(prompts[2].contains("lengthen the pendulum by 8 cm"), "{prompts:?}");
    let state = rig.state();
    for mass in ["mass_5g", "mass_9g", "mass_10g_long"] {
        assert!(state.contains(&format!("mass scenario={mass}")), "{mass} taped on\n{state}");
    }
    let test: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs/scalar-bo-seed0/test.json")).unwrap()).unwrap();
    assert_eq!(test["test_profile"], "qube_servo2_usb card 0");
    let rows = test["scenarios"].as_array().unwrap();
    assert_eq!(
        rows.iter().map(|r| r["scenario"].as_str().unwrap()).collect::<Vec<_>>(),
        ["mass_5g", "mass_9g", "mass_10g_long", "mass_5g+motor_noise+encoder_noise"]
    );
    assert!(rows.iter().all(|r| r["runs"] == 1), "{rows:?}");
    assert!(std::fs::metadata(out.join("table.md")).unwrap().len() > 100);
    // Every card session ended at 0 V with the amplifier off; each test episode ran its 5 s, or
    // until it failed (the judge stops an episode at the failure angle: a trained controller may
    // fail the heavy scenarios, and which one the realtime training picks varies run to run).
    let failed_tests: usize =
        rows.iter().map(|r| (r["failure_rate"].as_f64().unwrap() * r["runs"].as_f64().unwrap()).round() as usize).sum();
    for r in rows.iter().filter(|r| r["failure_rate"].as_f64().unwrap() > 0.0) {
        assert!(r["mean_failure_time"].as_f64().is_some_and(|t| t < 5.0), "{r}");
    }
    let lines = rig.lines();
    assert!(lines.last().unwrap().contains("closed volts=0.000 amp=0"), "{state}");
    let ms = |l: &str| -> u64 { l.split_whitespace().next().unwrap().parse().unwrap() };
    let full = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.contains("led 0,1,0"))
        .filter(|(i, l)| lines[i + 1..].iter().find(|n| n.contains(" led ")).is_some_and(|n| ms(n) - ms(l) >= 4_900))
        .count();
    assert!(
        full + failed_tests >= 4 + 3,
        "three training episodes and four tests of 5 s or to their failure: {full} + {failed_tests}\n{state}"
    );

    // Resumed: nothing is left to do, and no card is opened.
    let before = rig.lines().len();
    let again = rig.furuta("").args(["experiment", "hardware", "--resume"]).arg(&out).args(["--domain-id", "209"]).output().unwrap();
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(stderr(&again).contains("finished earlier"), "{}", stderr(&again));
    assert_eq!(rig.lines().len(), before, "a resume of a finished experiment touched the card");
}

/// The fake card's "taped mass": the device reads the scenario in FAKE_HIL_MASS_FILE when opened.
#[test]
fn the_fake_card_takes_the_taped_mass_from_its_file() {
    let rig = Rig::new("mass");
    let file = rig.dir.join("taped");
    std::fs::write(&file, "mass_5g").unwrap();
    let o = rig.furuta("").env("FAKE_HIL_MASS_FILE", &file).args(["qube", "check", "--seconds", "0.3"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(rig.state().contains("mass scenario=mass_5g"), "{}", rig.state());
}

/// `furuta evaluate --plant qube --json` gives the simulation's JSON, judged on the card, and
/// `furuta episode --plant qube` the measured trajectory of one 5 s episode.
#[test]
fn evaluate_and_episode_run_on_the_card_with_the_simulations_outputs() {
    let _serial = one_at_a_time();
    let rig = Rig::new("evaluate");
    let fast = rig.dir.join("fast.yaml");
    let sim = Command::new(env!("CARGO_BIN_EXE_furuta"))
        .args(["evaluate", "--gains", "lqr", "--robustness", "none", "--json", "--config"])
        .arg(&fast)
        .output()
        .unwrap();
    // Performance only: a margin search on a rig is many episodes, each with its reset (the
    // default protocol on the card: `a_default_protocol_evaluation_on_the_card_…`).
    let o = rig
        .furuta("")
        .args(["evaluate", "--gains", "lqr", "--robustness", "none", "--plant", "qube", "--json", "--domain-id", "203", "--config"])
        .arg(&fast)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}\n{}", stderr(&o), rig.state());
    let (hw, sim): (serde_json::Value, serde_json::Value) =
        (serde_json::from_slice(&o.stdout).unwrap(), serde_json::from_slice(&sim.stdout).unwrap());
    let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(keys(&hw), keys(&sim), "the same JSON as in simulation");
    assert_eq!(hw["plant"], "qube_servo2_usb card 0");
    // One episode, plus any faulted one run again (a loaded machine can fault one: a late sample).
    let faults = hw["faults"].as_u64().unwrap();
    assert_eq!((hw["robustness_kind"].as_str(), hw["episodes"].as_u64()), (Some("none"), Some(1 + faults)), "{hw}");
    assert!(hw["performance_raw"].as_f64().unwrap() < 0.0, "{hw}");
    assert!(rig.lines().last().unwrap().contains("closed volts=0.000 amp=0"), "{}", rig.state());

    let csv = rig.dir.join("episode.csv");
    let o =
        rig.furuta("").args(["episode", "--gains", "lqr", "--plant", "qube", "--domain-id", "203", "--csv"]).arg(&csv).output().unwrap();
    assert!(o.status.success(), "{}\n{}", stderr(&o), rig.state());
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(text.lines().next(), Some("t,alpha_measured,beta_measured,u"));
    assert_eq!(rows.len(), 2501, "states 0 … 2500 of a 5 s episode");
    assert!(rows[..2500].iter().all(|r| r[3].parse::<f64>().is_ok()), "every judged state has its command");
    assert_eq!(rows[2500][3], "", "the closing sample is not answered");
    let beta_max = rows.iter().map(|r| r[2].parse::<f64>().unwrap().abs()).fold(0.0, f64::max);
    assert!(beta_max < 20f64.to_radians(), "the LQR holds the fake twin: |beta| max {beta_max}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("failed false"), "{}", String::from_utf8_lossy(&o.stdout));
}
