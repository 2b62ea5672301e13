//! The fake Qube's "hardware": a process of its own, started by the fake `libhil.so` at `hil_open`,
//! so that it outlives a bridge killed by SIGKILL, as a real Qube does. It simulates the hardware
//! twin (furuta-plant) in real time at the task's clock, starting with the pendulum hanging at rest,
//! runs its own watchdog (expired → 0 V, amplifier LOW, further writes ignored), and writes what
//! happens to the state file (`FAKE_HIL_STATE`), one event a line: `<ms> <event> key=value …`.
//!
//! Protocol on stdin (one command a line) / stdout (`ok`, `err N`, `v …` replies and `s …` samples);
//! see the library's `lib.rs`.
//!
//! What is taped to the pendulum: `FAKE_HIL_MASS_FILE` names a file holding a scenario of the plant
//! config (`mass_5g`, `mass_10g_long`; empty or absent: nothing). The device reads it every 100 ms
//! and, when it changes, goes on with the same state under the new mass, logging `mass scenario=…`:
//! the operator's hand in a test of the guided hardware experiment.

use std::f64::consts::PI;
use std::io::{BufRead, Write};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use furuta_plant::{Plant, PlantConfig};

struct Log {
    file: Option<std::fs::File>,
    start: Instant,
}

impl Log {
    fn event(&mut self, text: &str) {
        if let Some(f) = &mut self.file {
            let _ = writeln!(f, "{} {text}", self.start.elapsed().as_millis());
            let _ = f.flush();
        }
    }
}

struct Device {
    plant: Plant,
    rad_per_count: f64,
    offsets: [i64; 2],
    volts: f64,
    amp: bool,
    led: [f64; 3],
    wd_timeout: Option<f64>,
    wd_last: Instant,
    expired: bool,
    task_hz: Option<f64>,
    overflows: u64,
    amp_since: Option<Instant>,
    amp_fault_after: Option<f64>,
    missed_after: Option<f64>,
    missed_done: bool,
    task_started: Option<Instant>,
    max_volts_after_expiry: f64,
}

fn fault_value(name: &str) -> Option<f64> {
    let faults = std::env::var("FAKE_HIL_FAULT").unwrap_or_default();
    faults.split(',').find_map(|f| f.trim().strip_prefix(&format!("{name}=")).and_then(|v| v.parse().ok()))
}

impl Device {
    fn counts(&mut self) -> [i64; 2] {
        let m = self.plant.measure();
        [
            (m.alpha / self.rad_per_count).round() as i64 - self.offsets[0],
            ((m.beta - PI) / self.rad_per_count).round() as i64 - self.offsets[1],
        ]
    }

    fn inputs(&mut self) -> String {
        let c = self.counts();
        let x = self.plant.state();
        let fault = matches!((self.amp_since, self.amp_fault_after), (Some(t), Some(after)) if t.elapsed().as_secs_f64() >= after);
        format!("{} {} {:.3} {:.4} {} 0 0", c[0], c[1], x[2] / self.rad_per_count, self.volts / 8.4, u8::from(fault))
    }
}

fn main() {
    // The device stands in for the card's hardware clock, which a busy PC does not stall.
    furuta_runtime::ticker::raise_priority();
    let start = Instant::now();
    let file = std::env::var_os("FAKE_HIL_STATE").and_then(|p| std::fs::OpenOptions::new().create(true).append(true).open(p).ok());
    let mut log = Log { file, start };
    let lock = std::env::var_os("FAKE_HIL_LOCK").map(std::path::PathBuf::from);
    let cfg = PlantConfig::default();
    let plant = Plant::new(&cfg, "twin", "standard", 0, [0.0, PI, 0.0, 0.0]).expect("the twin starts hanging");
    let mut dev = Device {
        plant,
        rad_per_count: 2.0 * PI / f64::from(cfg.encoder_counts_per_rev),
        offsets: [0, 0],
        volts: 0.0,
        amp: false,
        led: [0.0; 3],
        wd_timeout: None,
        wd_last: Instant::now(),
        expired: false,
        task_hz: None,
        overflows: 0,
        amp_since: None,
        amp_fault_after: fault_value("amplifier_fault_after"),
        missed_after: fault_value("missed_samples_after"),
        missed_done: false,
        task_started: None,
        max_volts_after_expiry: 0.0,
    };

    // stdin on its own thread; the main loop keeps the clock and the watchdog.
    let (tx, rx) = mpsc::channel::<Option<String>>();
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        for line in stdin.lock().lines() {
            match line {
                Ok(l) => {
                    if tx.send(Some(l)).is_err() {
                        return;
                    }
                }
                Err(_) => break,
            }
        }
        let _ = tx.send(None);
    });
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mass_file = std::env::var_os("FAKE_HIL_MASS_FILE").map(std::path::PathBuf::from);
    let mut taped = String::new();
    let mut mass_checked = Instant::now() - Duration::from_secs(1);
    let mut next_sample: Option<Instant> = None;
    let mut k: u64 = 0;
    let mut client_gone = false;
    loop {
        // Commands first.
        loop {
            let msg = match rx.try_recv() {
                Ok(m) => m,
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => None,
            };
            let Some(line) = msg else {
                if !client_gone {
                    client_gone = true;
                    log.event("client_gone (the process that opened the card ended without hil_close)");
                }
                break;
            };
            let words: Vec<&str> = line.split_whitespace().collect();
            match words.as_slice() {
                ["open"] => {
                    if let Some(lock) = &lock {
                        if lock.exists() {
                            log.event("open refused: board already open (lock file present)");
                            let _ = writeln!(out, "err 1073");
                            let _ = out.flush();
                            return;
                        }
                        let _ = std::fs::write(lock, std::process::id().to_string());
                    }
                    log.event("open");
                    let _ = writeln!(out, "ok");
                }
                ["enc", a, b] => {
                    let (a, b): (i64, i64) = (a.parse().unwrap_or(0), b.parse().unwrap_or(0));
                    let raw = {
                        dev.offsets = [0, 0];
                        dev.counts()
                    };
                    dev.offsets = [raw[0] - a, raw[1] - b];
                    log.event(&format!("encoders_set arm={a} pendulum={b}"));
                }
                ["w", v, en, r, g, b] => {
                    if dev.expired {
                        continue; // the watchdog blocks the outputs until cleared
                    }
                    let amp = *en == "1";
                    dev.volts = v.parse().unwrap_or(0.0);
                    let led = [r.parse().unwrap_or(0.0), g.parse().unwrap_or(0.0), b.parse().unwrap_or(0.0)];
                    if amp != dev.amp {
                        log.event(&format!(
                            "amplifier {} watchdog_running={} volts={:.3}",
                            if amp { "enabled" } else { "disabled" },
                            dev.wd_timeout.is_some(),
                            dev.volts
                        ));
                        dev.amp_since = if amp { Some(Instant::now()) } else { None };
                    }
                    if led != dev.led {
                        log.event(&format!("led {},{},{}", led[0], led[1], led[2]));
                    }
                    dev.amp = amp;
                    dev.led = led;
                }
                ["q"] => {
                    let inputs = dev.inputs();
                    let _ = writeln!(out, "v {inputs}");
                }
                ["wd_exp", v, d] => log.event(&format!("watchdog_expiration_states analog0={v} digital0={d}")),
                ["wd_start", t] => {
                    dev.wd_timeout = t.parse().ok();
                    dev.wd_last = Instant::now();
                    log.event(&format!("watchdog_started timeout_s={t}"));
                }
                ["r"] => dev.wd_last = Instant::now(),
                // The library's `reload_expired_after` fault: the watchdog expires now.
                ["wd_expire"] if !dev.expired => {
                    dev.expired = true;
                    dev.volts = 0.0;
                    dev.amp = false;
                    dev.amp_since = None;
                    log.event("watchdog_expired forced=1 volts=0.000 amp=0");
                    let _ = writeln!(out, "x");
                }
                ["wd_expire"] => {}
                ["wd_stop"] => {
                    dev.wd_timeout = None;
                    log.event("watchdog_stopped");
                }
                ["wd_clear"] => {
                    dev.expired = false;
                    log.event("watchdog_cleared");
                }
                ["start", hz] => {
                    dev.task_hz = hz.parse().ok();
                    dev.task_started = Some(Instant::now());
                    log.event(&format!("task_started hz={hz} clock=HARDWARE_CLOCK_0"));
                }
                ["stop"] => {
                    dev.task_hz = None;
                    log.event("task_stopped");
                }
                ["delete"] => log.event("task_deleted"),
                ["close"] => {
                    log.event(&format!(
                        "closed volts={:.3} amp={} led={},{},{} task_running={}",
                        dev.volts,
                        u8::from(dev.amp),
                        dev.led[0],
                        dev.led[1],
                        dev.led[2],
                        dev.task_hz.is_some()
                    ));
                    if let Some(lock) = &lock {
                        let _ = std::fs::remove_file(lock);
                    }
                    let _ = out.flush();
                    return;
                }
                _ => log.event(&format!("unknown command {line:?}")),
            }
            let _ = out.flush();
        }

        // The watchdog.
        if let Some(timeout) = dev.wd_timeout
            && !dev.expired
        {
            let since = dev.wd_last.elapsed().as_secs_f64();
            if since > timeout {
                dev.expired = true;
                dev.volts = 0.0;
                dev.amp = false;
                dev.amp_since = None;
                log.event(&format!("watchdog_expired since_reload_ms={:.1} volts=0.000 amp=0", since * 1e3));
                let _ = writeln!(out, "x");
                let _ = out.flush();
            }
        }
        if dev.expired {
            dev.max_volts_after_expiry = dev.max_volts_after_expiry.max(dev.volts.abs());
        }
        if client_gone && (dev.wd_timeout.is_none() || dev.expired) {
            log.event(&format!("device_exit volts={:.3} amp={}", dev.volts, u8::from(dev.amp)));
            return; // the lock file stays, as the SDK's stale lock does
        }

        if let Some(path) = mass_file.as_ref().filter(|_| mass_checked.elapsed() >= Duration::from_millis(100)) {
            mass_checked = Instant::now();
            let now = std::fs::read_to_string(path).unwrap_or_default().trim().to_string();
            if now != taped {
                let scenario = if now.is_empty() { "standard" } else { now.as_str() };
                match Plant::new(&cfg, "twin", scenario, 0, dev.plant.state()) {
                    Ok(plant) => {
                        dev.plant = plant;
                        log.event(&format!("mass scenario={scenario}"));
                    }
                    Err(e) => log.event(&format!("mass refused scenario={scenario}: {e}")),
                }
                taped = now;
            }
        }

        // The physics runs in real time whether or not a task samples it (500 Hz steps, the
        // twin under the applied voltage); a running task gets one sample per step.
        let t = *next_sample.get_or_insert_with(Instant::now);
        if Instant::now() < t {
            std::thread::sleep(t.saturating_duration_since(Instant::now()).min(Duration::from_millis(1)));
            continue;
        }
        let period = Duration::from_secs_f64(1.0 / dev.task_hz.unwrap_or(500.0));
        next_sample = Some(t + period);
        let applied = if dev.amp { dev.volts } else { 0.0 };
        if dev.task_hz.is_none() {
            let _ = dev.plant.step(applied);
            continue;
        }
        {
            {
                k += 1;
                let _ = dev.plant.step(applied);
                // During an episode (the bridge's LED green), so that the loss hits a judged run.
                if let (Some(after), Some(t0), false) = (dev.missed_after, dev.task_started, dev.missed_done)
                    && t0.elapsed().as_secs_f64() >= after
                    && dev.led == [0.0, 1.0, 0.0]
                {
                    dev.missed_done = true;
                    dev.overflows += 3; // three samples lost, as an overflowing buffer loses them
                    log.event("fault missed_samples=3");
                }
                let inputs = dev.inputs();
                let _ = writeln!(out, "s {k} {inputs} {} {}", dev.overflows, u8::from(dev.expired));
                let _ = out.flush();
            }
        }
    }
}
