//! The safety paths of the bridge, of `qube check` and of the card's shut-down against the fake card
//! (furuta-fake-hil), in process and without DDS. The fake is one card per process and reads its
//! faults (`FAKE_HIL_FAULT`) and state file (`FAKE_HIL_STATE`) from the environment, so each test
//! runs its body in a child process of this test binary ([`on_fake_card`]) and then reads what the
//! "hardware" did from the state file, one event a line (`<ms> <event> key=value …`).

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use furuta_msgs::{EpisodeRequest, Message};
use furuta_qube::bridge::{Led, Outputs};
use furuta_qube::config::BridgeConfig;
use furuta_qube::ffi::Hil;
use furuta_qube::rig::{HilRig, Rig};
use furuta_qube::{CardOptions, InnerLoop, QubePlantNode};
use furuta_runtime::{Node, Probe, Tick, topics};

/// Set in the child process that runs a test's body.
const CHILD: &str = "FURUTA_QUBE_FAKE_CARD_CHILD";

/// A scratch directory for one test's state file, removed afterwards.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Run `body` in a child process of this binary (`fake_card::<test>` alone) with the fake card's
/// `faults`. In the parent: the state file once the child passed; in the child: None after `body`.
fn on_fake_card(test: &str, faults: &str, body: impl FnOnce()) -> Option<String> {
    if std::env::var_os(CHILD).is_some() {
        body();
        return None;
    }
    // One fake card at a time: each is a 500 Hz device process and a 500 Hz loop, on two cores.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let scratch = Scratch(std::env::temp_dir().join(format!("furuta-qube-fake-card-{}-{test}", std::process::id())));
    std::fs::create_dir_all(&scratch.0).unwrap();
    let state = scratch.0.join("state.log");
    let o = Command::new(std::env::current_exe().unwrap())
        .args([&format!("fake_card::{test}"), "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD, "1")
        .env("FAKE_HIL_FAULT", faults)
        .env("FAKE_HIL_STATE", &state)
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let log = std::fs::read_to_string(&state).unwrap_or_default();
    assert!(o.status.success() && text.contains("1 passed"), "{test} with {faults:?} in its own process:\n{text}\nstate file:\n{log}");
    Some(log)
}

/// In the child: the state file so far.
fn state() -> String {
    std::fs::read_to_string(std::env::var_os("FAKE_HIL_STATE").expect("run by on_fake_card")).unwrap_or_default()
}

/// Index of the first line containing `what`.
fn position(log: &str, what: &str) -> Option<usize> {
    log.lines().position(|l| l.contains(what))
}

/// After the amplifier was first enabled, the next change of the outputs made them safe: the
/// amplifier disabled with 0 V written, or (a machine so loaded that the safe write came more than
/// the watchdog's timeout after the last reload) the watchdog's 0 V and LOW.
fn assert_made_safe_after_enabled(log: &str) {
    let enabled = position(log, "amplifier enabled").unwrap_or_else(|| {
        panic!(
            "the motor never ran:
{log}"
        )
    });
    let safe = log.lines().skip(enabled + 1).find(|l| l.contains("amplifier disabled") || l.contains("watchdog_expired"));
    assert!(
        safe.is_some_and(|l| l.contains("volts=0.000")),
        "{safe:?}
{log}"
    );
}

/// The card's last word: it was closed at 0 V with the amplifier off.
fn assert_closed_safe(log: &str) {
    let closed = log.lines().find(|l| l.contains(" closed ")).unwrap_or_else(|| panic!("the card was not closed:\n{log}"));
    assert!(closed.contains("closed volts=0.000 amp=0"), "{closed}\n{log}");
}

fn options() -> CardOptions {
    CardOptions { hil_library: Some(crate::fake_library()), ..CardOptions::default() }
}

/// The bridge as the plant node on the fake card, the law in its loop, the reset on.
fn bridge_node(cfg: BridgeConfig) -> QubePlantNode {
    let plant = furuta_plant::PlantConfig::default();
    let inner = InnerLoop::Local(furuta_controller::ControllerConfig::default());
    furuta_qube::qube_node(&plant, cfg, [2.0, 2.0, 5.0, 5.0], 5, &options(), inner).unwrap()
}

fn request(node: &mut QubePlantNode, probe: &mut Probe, episode_id: u32, duration: f64) {
    let r = EpisodeRequest { episode_id, duration, failure_angle: 0.35, scenario: "standard".into(), ..Default::default() };
    node.on_message(topics::EPISODE_REQUEST, &r.into(), probe).unwrap();
}

/// Hand the loop's telemetry over (as the executor does) until `done`; false after `guard`.
fn run_until(node: &mut QubePlantNode, probe: &mut Probe, guard: Duration, mut done: impl FnMut(&Probe) -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < guard {
        node.on_tick(Tick::default(), probe);
        if done(probe) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

fn diagnostics(probe: &Probe) -> Vec<String> {
    probe.messages().filter_map(|m| if let Message::DiagnosticArray(d) = m { Some(d.status[0].message.clone()) } else { None }).collect()
}

#[test]
fn a_task_read_of_zero_samples_stops_the_bridge_at_zero_volts_by_name() {
    // 1500 samples (3 s) in: the reset asked for by the request drives the motor by then.
    let Some(log) = on_fake_card("a_task_read_of_zero_samples_stops_the_bridge_at_zero_volts_by_name", "task_read_zero_after=1500", || {
        let mut node = bridge_node(BridgeConfig::default());
        let mut probe = Probe::default();
        request(&mut node, &mut probe, 1, 5.0);
        let stopped = run_until(&mut node, &mut probe, Duration::from_secs(120), |_| furuta_qube::fatal_error().is_some());
        let reason = furuta_qube::fatal_error().unwrap_or_default();
        assert!(stopped, "the bridge did not stop:\n{}", state());
        assert!(reason.contains("hil_task_read") && reason.contains("returned 0 samples, not 1"), "{reason}");
        run_until(&mut node, &mut probe, Duration::from_secs(60), |p| diagnostics(p).iter().any(|d| d.contains("hil_task_read")));
        assert!(diagnostics(&probe).iter().any(|d| d.contains("returned 0 samples")), "on /diagnostics: {:?}", diagnostics(&probe));
        node.on_shutdown(&mut probe);
    }) else {
        return;
    };
    assert_made_safe_after_enabled(&log);
    assert_closed_safe(&log);
}

#[test]
fn a_write_failing_mid_motion_ends_the_check_at_zero_volts_with_the_amplifier_off() {
    // Writes: 0 V (1), the LED thrice (2–4), the amplifier on at 0 V (5), +1 V (6); the 7th, mid-motion
    // with the amplifier on at ±1 V, fails once.
    let Some(log) = on_fake_card(
        "a_write_failing_mid_motion_ends_the_check_at_zero_volts_with_the_amplifier_off",
        "write_failure_after=6,write_failures=1",
        || {
            let e = furuta_qube::check::run(&options(), &BridgeConfig::default(), 0.0, true, &mut |_| {}).unwrap_err().to_string();
            assert!(e.contains("hil_write") && e.contains("injected"), "{e}");
        },
    ) else {
        return;
    };
    assert_made_safe_after_enabled(&log);
    assert_closed_safe(&log);
}

#[test]
fn a_watchdog_reload_that_reports_expiry_stops_the_check_by_name() {
    // The second reload (the first of −1 V at the latest) finds the watchdog expired.
    let Some(log) = on_fake_card("a_watchdog_reload_that_reports_expiry_stops_the_check_by_name", "reload_expired_after=1", || {
        let e = furuta_qube::check::run(&options(), &BridgeConfig::default(), 0.0, true, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("hil_watchdog_reload") && e.contains("watchdog had already expired"), "{e}");
    }) else {
        return;
    };
    let expired = position(&log, "watchdog_expired").unwrap_or_else(|| panic!("{log}"));
    // The expired watchdog blocks writes: it was cleared, then 0 V and the amplifier off written.
    let cleared = position(&log, "watchdog_cleared").unwrap_or_else(|| panic!("the watchdog was not cleared:\n{log}"));
    assert!(expired < cleared && cleared < position(&log, " closed ").unwrap(), "{log}");
    assert_closed_safe(&log);
}

/// Drive the rig at 2 V until a write fails, then shut it down.
fn drive_until_a_write_fails() {
    let hil = Hil::load(Some(&crate::fake_library())).unwrap();
    let mut rig = HilRig::open(&hil, "qube_servo2_usb", "0", &BridgeConfig::default(), 500.0).unwrap();
    let out = Outputs { volts: 2.0, enable: true, led: Led::Running };
    let mut failed = None;
    for _ in 0..10_000 {
        rig.read().unwrap();
        rig.reload().unwrap();
        if let Err(e) = rig.write(&out) {
            failed = Some(e.to_string());
            break;
        }
    }
    assert!(failed.as_deref().is_some_and(|e| e.contains("hil_write")), "{failed:?}");
    rig.shut_down();
}

#[test]
fn a_shut_down_whose_safe_writes_fail_closes_the_card_only_after_the_watchdog_expired() {
    // Open's write, then 50 at 2 V with the amplifier on; every write after fails.
    let Some(log) = on_fake_card(
        "a_shut_down_whose_safe_writes_fail_closes_the_card_only_after_the_watchdog_expired",
        "write_failure_after=51",
        drive_until_a_write_fails,
    ) else {
        return;
    };
    let expired = position(&log, "watchdog_expired").unwrap_or_else(|| panic!("the card was closed before the watchdog expired:\n{log}"));
    assert!(expired < position(&log, " closed ").unwrap(), "{log}");
    assert_closed_safe(&log);
}

#[test]
fn a_shut_down_retries_a_failed_safe_write() {
    // The loop's write and the first safe write fail; the retry gets through.
    let Some(log) =
        on_fake_card("a_shut_down_retries_a_failed_safe_write", "write_failure_after=51,write_failures=2", drive_until_a_write_fails)
    else {
        return;
    };
    assert_made_safe_after_enabled(&log);
    assert_closed_safe(&log);
}

#[test]
fn with_requests_gone_silent_the_reset_stops_the_motor_and_waits_for_a_request() {
    let Some(log) = on_fake_card("with_requests_gone_silent_the_reset_stops_the_motor_and_waits_for_a_request", "", || {
        let mut cfg = BridgeConfig::default();
        cfg.reset.idle_timeout = 1.0;
        cfg.reset.still_timeout = 1.0;
        let mut node = bridge_node(cfg);
        let mut probe = Probe::default();
        // One episode (reset, then 0.5 s of the zero law: the pendulum falls), then no request. The
        // reset that follows ends at idle_timeout, or sooner if its attempt fails (e.g. at the arm
        // limit), and is not retried.
        request(&mut node, &mut probe, 1, 0.5);
        let ended = |p: &Probe| {
            let d = diagnostics(p);
            let after = d.iter().position(|m| m.contains("episode ended") || m.contains("episode aborted")).map_or(d.len(), |i| i + 1);
            d[after..].iter().any(|m| m.contains("no episode requested for 1.0 s") || m.contains("reset attempt failed"))
        };
        assert!(run_until(&mut node, &mut probe, Duration::from_secs(120), ended), "no idle stop: {:?}\n{}", diagnostics(&probe), state());
        println!("the reset without a request: {:?}", diagnostics(&probe).last());
        let ended = position(&state(), "led 0,1,0").expect("the episode ran");
        // The motor off, and it stays off: no reset motion for three idle timeouts without a request.
        let off = |log: &str| log.lines().skip(ended).filter(|l| l.contains("amplifier ")).last().map(str::to_string);
        run_until(&mut node, &mut probe, Duration::from_secs(3), |_| false);
        let last = off(&state()).unwrap_or_default();
        assert!(last.contains("amplifier disabled") && last.contains("volts=0.000"), "{last}\n{}", state());
        assert!(furuta_qube::fatal_error().is_none(), "{:?}", furuta_qube::fatal_error());
        // A request: the reset drives again.
        request(&mut node, &mut probe, 2, 0.5);
        let again = |_: &Probe| off(&state()).is_some_and(|l| l.contains("amplifier enabled"));
        assert!(run_until(&mut node, &mut probe, Duration::from_secs(120), again), "{}", state());
        node.on_shutdown(&mut probe);
    }) else {
        return;
    };
    assert_closed_safe(&log);
}
