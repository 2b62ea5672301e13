//! The bridge's core: one call per sample of the hardware clock, from the raw inputs (encoder
//! counts, amplifier-fault and stall lines, samples lost) and the newest command to the outputs
//! (motor volts, amplifier enable, LED) and the messages to publish. Pure: no card, no clock, no
//! transport — the rig and the node shell around it do the I/O.
//!
//! An episode runs as the realtime simulated plant's (`furuta_plant::node`): state k is published at
//! sample k with the voltage applied over [k−1, k]; then the newest command (the answer to state
//! k−1) is held until sample k+1. A command `hold_limit` samples old, or samples lost by the card
//! (a realtime fault), end the episode at 0 V with STATUS_COMM_FAULT, which the evaluator re-runs.
//! Between episodes the reset brings the pendulum upright into the initial-state box; episodes
//! start at step 0 from there.

use furuta_msgs::{DiagnosticArray, DiagnosticStatus, EpisodeRequest, Header, KeyValue, Message, QubeCommand, QubeState, Time};
use furuta_plant::node::{episode_samples, sample_status};
use furuta_runtime::topics;

use furuta_controller::VelocityEstimator;

use crate::config::BridgeConfig;
use crate::convert::{Conversion, VelocityWindow};
use crate::reset::{Phase, Reset, ResetInput, wrap};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// The LED colours (RGB, 0 … 1) on other outputs 11000–11002.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Led {
    /// Green: an episode runs.
    Running,
    /// Blue: resetting (or holding upright, ready).
    Resetting,
    /// Yellow: motor off, waiting for an episode.
    Stopped,
    /// Red: faulted, or the bridge is shut down.
    Faulted,
}

impl Led {
    pub fn rgb(self) -> [f64; 3] {
        match self {
            Led::Running => [0.0, 1.0, 0.0],
            Led::Resetting => [0.0, 0.0, 1.0],
            Led::Stopped => [1.0, 1.0, 0.0],
            Led::Faulted => [1.0, 0.0, 0.0],
        }
    }
}

/// One sample's inputs from the card.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Inputs {
    /// Encoder counts [arm, pendulum].
    pub counts: [i32; 2],
    /// Digital inputs 0, 1, 2: amplifier fault, stall detected, stall error.
    pub amplifier_fault: bool,
    pub stall_detected: bool,
    pub stall_error: bool,
    /// Samples the card's buffer lost before this one.
    pub missed: u32,
}

/// What to write this sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    pub volts: f64,
    pub enable: bool,
    pub led: Led,
}

impl Outputs {
    pub const SAFE: Outputs = Outputs { volts: 0.0, enable: false, led: Led::Faulted };
}

struct Episode {
    request: EpisodeRequest,
    step: u32,
    samples: u32,
    latest: Option<(u32, f64)>,
    held: f64,
    missed: u32,
    arm_limit: bool,
}

enum Mode {
    /// Motor off, nothing asked.
    Idle,
    Resetting(Reset),
    Episode(Episode),
    /// Stopped for good (safety trip, failed resets): 0 V, amplifier off.
    Stopped,
}

/// The bridge.
pub struct Bridge {
    name: String,
    cfg: BridgeConfig,
    ts: f64,
    voltage_limit: f64,
    coefficients: furuta_plant::Coefficients,
    ready_box: [f64; 4],
    hold_limit: u32,
    /// Run the reset before each episode (else episodes start at once, from wherever the rig is).
    reset_enabled: bool,
    hardware_id: String,
    conv: Conversion,
    filter: VelocityEstimator,
    window: VelocityWindow,
    mode: Mode,
    pending: Option<EpisodeRequest>,
    /// The voltage applied over the previous sample (reported with the next state).
    applied: f64,
    failed_resets: u32,
    /// Samples since the reset reached the box with no episode asked for.
    idle_ready: u64,
    /// Why the bridge stopped, once it has.
    stop_reason: Option<String>,
    /// Whole arm turns subtracted from α: set when a reset begins, so that an arm that spun during a
    /// failed episode is recentred to the nearest whole turn, not unwound.
    arm_turns: i32,
    /// Samples lost over the whole run.
    pub missed_total: u64,
    pub samples: u64,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge").field("name", &self.name).field("stop_reason", &self.stop_reason).finish()
    }
}

/// The pieces of the plant config the bridge needs.
#[derive(Debug, Clone, Copy)]
pub struct RigSpec {
    pub ts: f64,
    pub voltage_limit: f64,
    pub counts_per_rev: u32,
    pub coefficients: furuta_plant::Coefficients,
}

impl RigSpec {
    pub fn of(plant: &furuta_plant::PlantConfig) -> Self {
        RigSpec {
            ts: plant.sample_time(),
            voltage_limit: plant.voltage_limit,
            counts_per_rev: plant.encoder_counts_per_rev,
            coefficients: plant.model.coefficients(),
        }
    }
}

impl Bridge {
    /// `ready_box_deg`: the evaluator's initial-state box (deg, deg, deg/s, deg/s).
    pub fn new(
        name: &str,
        cfg: BridgeConfig,
        spec: RigSpec,
        ready_box_deg: [f64; 4],
        hold_limit: u32,
        reset_enabled: bool,
        hardware_id: &str,
    ) -> Self {
        let conv = Conversion::new(&cfg, spec.counts_per_rev);
        let window = VelocityWindow::new(cfg.reset.velocity_window as usize, spec.ts);
        Self {
            name: name.to_string(),
            ts: spec.ts,
            voltage_limit: spec.voltage_limit,
            coefficients: spec.coefficients,
            ready_box: ready_box_deg.map(|v| v * DEG),
            hold_limit: hold_limit.max(1),
            reset_enabled,
            hardware_id: hardware_id.to_string(),
            conv,
            filter: VelocityEstimator::new((-50.0 * spec.ts).exp(), spec.ts),
            window,
            cfg,
            mode: Mode::Idle,
            pending: None,
            applied: 0.0,
            failed_resets: 0,
            idle_ready: 0,
            stop_reason: None,
            arm_turns: 0,
            missed_total: 0,
            samples: 0,
        }
    }

    pub fn stop_reason(&self) -> Option<&str> {
        self.stop_reason.as_deref()
    }

    /// A new episode is asked for: it starts once the reset is done (at once without reset).
    pub fn request(&mut self, request: EpisodeRequest) {
        self.pending = Some(request);
    }

    /// A command from the controller (any episode; stale ones are ignored).
    pub fn command(&mut self, command: &QubeCommand) {
        if let Mode::Episode(ep) = &mut self.mode
            && command.episode_id == ep.request.episode_id
            && ep.latest.is_none_or(|(answered, _)| command.step > answered)
        {
            ep.latest = Some((command.step, command.voltage));
        }
    }

    /// Stop for good with a reason (0 V, amplifier off, LED red from now on).
    pub fn stop(&mut self, reason: String, now_ns: u64, out: &mut Vec<(&'static str, Message)>) {
        if self.stop_reason.is_some() {
            return;
        }
        if let Mode::Episode(ep) = &self.mode {
            // The evaluator must not wait for an episode that will never end.
            let state = QubeState {
                stamp: Time::from_nanos(now_ns),
                episode_id: ep.request.episode_id,
                step: ep.step,
                alpha: 0.0,
                beta: 0.0,
                voltage: 0.0,
                status: QubeState::STATUS_FAULT,
            };
            out.push((topics::STATE, state.into()));
        }
        self.mode = Mode::Stopped;
        out.push((topics::DIAGNOSTICS, self.diagnostic(DiagnosticStatus::ERROR, "stopped", &reason, vec![], now_ns).into()));
        self.stop_reason = Some(reason);
    }

    fn diagnostic(&self, level: u8, what: &str, message: &str, values: Vec<(&str, String)>, now_ns: u64) -> DiagnosticArray {
        DiagnosticArray {
            header: Header { stamp: Time::from_nanos(now_ns), frame_id: String::new() },
            status: vec![DiagnosticStatus {
                level,
                name: format!("{}: {what}", self.name),
                message: message.to_string(),
                hardware_id: self.hardware_id.clone(),
                values: values.into_iter().map(|(k, v)| KeyValue { key: k.into(), value: v }).collect(),
            }],
        }
    }

    /// A reset attempt; α is taken relative to the arm's nearest whole turn from now on.
    fn new_reset(&mut self, alpha_raw: f64) -> Reset {
        self.arm_turns = (alpha_raw / (2.0 * std::f64::consts::PI)).round() as i32;
        self.filter.reset();
        self.window.clear();
        Reset::new(&self.cfg.reset, self.ts, &self.coefficients, self.ready_box)
    }

    /// One sample: the outputs to write now, and messages (topic, message) appended to `out`.
    pub fn sample(&mut self, inputs: &Inputs, now_ns: u64, out: &mut Vec<(&'static str, Message)>) -> Outputs {
        self.samples += 1;
        let (alpha_raw, beta_cont) = self.conv.angles(inputs.counts);
        // Whole turns of the arm taken off when a reset begins (see `arm_turns`).
        let alpha = alpha_raw - 2.0 * std::f64::consts::PI * f64::from(self.arm_turns);
        let beta = wrap(beta_cont);
        let arm_over = alpha.abs() > self.cfg.arm_limit_deg * DEG;
        let arm_reason =
            || format!("arm angle limit: |alpha| = {:.1} deg > arm_limit_deg {:.1}: motor off", alpha.abs() / DEG, self.cfg.arm_limit_deg);
        let v = self.filter.update([alpha, beta_cont]);
        let w = self.window.update([alpha, beta_cont]);
        let x = ResetInput { alpha, beta, alpha_dot: v[0], beta_dot: v[1], alpha_dot_window: w[0], beta_dot_window: w[1] };
        self.missed_total += u64::from(inputs.missed);

        if self.stop_reason.is_some() {
            return Outputs::SAFE;
        }
        // Safety first: these stop the motor and the bridge, whatever runs.
        let trip = if inputs.amplifier_fault {
            Some("amplifier fault input (digital input 0) is set".to_string())
        } else if inputs.stall_error {
            Some("motor stall error input (digital input 2) is set".to_string())
        } else if inputs.stall_detected {
            Some("motor stall detected input (digital input 1) is set".to_string())
        } else {
            None
        };
        if let Some(reason) = trip {
            self.stop(reason, now_ns, out);
            self.applied = 0.0;
            return Outputs::SAFE;
        }

        let mut volts = 0.0;
        let mut led = Led::Stopped;
        let mut enable = true;
        match std::mem::replace(&mut self.mode, Mode::Idle) {
            Mode::Stopped => unreachable!("stop_reason is set"),
            Mode::Idle => {
                // Nothing asked: the amplifier stays off.
                enable = false;
                if let Some(request) = self.pending.take() {
                    enable = true;
                    if self.reset_enabled {
                        self.mode = Mode::Resetting(self.new_reset(alpha_raw));
                        self.pending = Some(request);
                        led = Led::Resetting;
                    } else {
                        return self.start_episode(request, now_ns, (alpha, beta), out);
                    }
                }
            }
            Mode::Resetting(mut reset) => {
                volts = reset.step(&x);
                led = Led::Resetting;
                if arm_over && reset.phase() != Phase::Drop {
                    reset.fail(arm_reason());
                    volts = 0.0;
                }
                if let Some(reason) = reset.failed().map(str::to_string) {
                    self.failed_resets += 1;
                    let attempt = self.failed_resets;
                    out.push((
                        topics::DIAGNOSTICS,
                        self.diagnostic(
                            DiagnosticStatus::WARN,
                            "reset",
                            &format!("reset attempt failed: {reason}"),
                            vec![
                                ("outcome", "failed".into()),
                                ("seconds", format!("{:.2}", reset.elapsed())),
                                ("failed_in_a_row", attempt.to_string()),
                            ],
                            now_ns,
                        )
                        .into(),
                    ));
                    if attempt >= self.cfg.reset.max_failed_attempts {
                        self.stop(format!("{attempt} reset attempts failed in a row (last: {reason})"), now_ns, out);
                        self.applied = 0.0;
                        return Outputs::SAFE;
                    }
                    self.mode = Mode::Resetting(self.new_reset(alpha_raw));
                    volts = 0.0;
                } else if reset.phase() == Phase::Ready {
                    if let Some(request) = self.pending.take() {
                        self.failed_resets = 0;
                        out.push((
                            topics::DIAGNOSTICS,
                            self.diagnostic(
                                DiagnosticStatus::OK,
                                "reset",
                                "reset done: handing over at step 0",
                                vec![
                                    ("outcome", "ready".into()),
                                    ("episode_id", request.episode_id.to_string()),
                                    ("seconds", format!("{:.2}", reset.elapsed())),
                                    ("drop_s", format!("{:.2}", reset.phase_samples[0] as f64 * self.ts)),
                                    ("swing_up_s", format!("{:.2}", reset.phase_samples[1] as f64 * self.ts)),
                                    ("balance_s", format!("{:.2}", (reset.phase_samples[2] + reset.phase_samples[3]) as f64 * self.ts)),
                                ],
                                now_ns,
                            )
                            .into(),
                        ));
                        self.idle_ready = 0;
                        return self.start_episode(request, now_ns, (alpha, beta), out);
                    }
                    self.idle_ready += 1;
                    if self.idle_ready as f64 * self.ts > self.cfg.reset.idle_timeout {
                        // Nobody asks for an episode: do not hold the pendulum up forever.
                        self.idle_ready = 0;
                        self.mode = Mode::Idle;
                        self.applied = 0.0;
                        return Outputs { volts: 0.0, enable: false, led: Led::Stopped };
                    }
                }
                if !matches!(self.mode, Mode::Resetting(_)) {
                    self.mode = Mode::Resetting(reset);
                }
            }
            Mode::Episode(mut ep) => {
                ep.step += 1;
                ep.missed += inputs.missed;
                let age = match ep.latest {
                    Some((answered, _)) => (ep.step - 1).saturating_sub(answered),
                    None => ep.step,
                };
                // Lost samples (a realtime fault) or a stale command: both abort like a comm fault.
                let forced = (ep.missed > 0 || age >= self.hold_limit).then_some(QubeState::STATUS_COMM_FAULT);
                let mut status = forced.unwrap_or_else(|| sample_status(ep.step, ep.samples, beta, ep.request.failure_angle, false));
                if status == QubeState::STATUS_RUNNING && arm_over {
                    // The motor goes off as at |β| > the failure angle: the candidate failed.
                    status = QubeState::STATUS_FAILED;
                    ep.arm_limit = true;
                }
                let state = QubeState {
                    stamp: Time::from_nanos(now_ns),
                    episode_id: ep.request.episode_id,
                    step: ep.step,
                    alpha,
                    beta,
                    voltage: ep.held,
                    status,
                };
                out.push((topics::STATE, state.into()));
                if status == QubeState::STATUS_RUNNING {
                    ep.held = ep.latest.map_or(0.0, |(_, v)| v).clamp(-self.voltage_limit, self.voltage_limit);
                    if !ep.held.is_finite() {
                        ep.held = 0.0;
                    }
                    volts = ep.held;
                    led = Led::Running;
                    self.mode = Mode::Episode(ep);
                } else {
                    let why = if ep.missed > 0 {
                        format!("{} samples missed by the card's task: realtime fault, episode aborted at 0 V", ep.missed)
                    } else if forced.is_some() {
                        format!("no fresh command for {age} samples (hold_limit {}): episode aborted at 0 V", self.hold_limit)
                    } else if ep.arm_limit {
                        arm_reason()
                    } else {
                        "episode ended".to_string()
                    };
                    let level = if forced.is_some() { DiagnosticStatus::ERROR } else { DiagnosticStatus::OK };
                    out.push((
                        topics::DIAGNOSTICS,
                        self.diagnostic(
                            level,
                            "episode",
                            &why,
                            vec![
                                ("episode_id", ep.request.episode_id.to_string()),
                                ("status", status.to_string()),
                                ("missed_samples", ep.missed.to_string()),
                                ("missed_samples_total", self.missed_total.to_string()),
                            ],
                            now_ns,
                        )
                        .into(),
                    ));
                    // Motor off for this sample; the reset takes over from the next one.
                    self.mode = if self.reset_enabled { Mode::Resetting(self.new_reset(alpha_raw)) } else { Mode::Idle };
                    led = Led::Resetting;
                }
            }
        }
        let volts = if enable { volts.clamp(-self.voltage_limit, self.voltage_limit) } else { 0.0 };
        self.applied = volts;
        Outputs { volts, enable, led }
    }

    fn start_episode(
        &mut self,
        request: EpisodeRequest,
        now_ns: u64,
        (alpha, beta): (f64, f64),
        out: &mut Vec<(&'static str, Message)>,
    ) -> Outputs {
        let samples = episode_samples(request.duration, 1.0 / self.ts);
        let state = QubeState {
            stamp: Time::from_nanos(now_ns),
            episode_id: request.episode_id,
            step: 0,
            alpha,
            beta,
            voltage: self.applied,
            status: QubeState::STATUS_RUNNING,
        };
        out.push((topics::STATE, state.into()));
        self.mode = Mode::Episode(Episode { request, step: 0, samples, latest: None, held: 0.0, missed: 0, arm_limit: false });
        // 0 V until the first command has arrived, as the simulated plant holds.
        self.applied = 0.0;
        Outputs { volts: 0.0, enable: true, led: Led::Running }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bridge(reset: bool) -> Bridge {
        let spec = RigSpec::of(&furuta_plant::PlantConfig::default());
        Bridge::new("plant", BridgeConfig::default(), spec, [2.0, 2.0, 5.0, 5.0], 5, reset, "test")
    }

    fn states(out: &[(&str, Message)]) -> Vec<QubeState> {
        out.iter().filter_map(|(_, m)| if let Message::QubeState(s) = m { Some(*s) } else { None }).collect()
    }

    fn request(id: u32) -> EpisodeRequest {
        EpisodeRequest { episode_id: id, duration: 0.02, failure_angle: 0.35, ..Default::default() }
    }

    /// Upright, still: counts of β = 0.
    const UP: Inputs = Inputs { counts: [0, 1024], amplifier_fault: false, stall_detected: false, stall_error: false, missed: 0 };

    #[test]
    fn an_episode_holds_commands_and_ends_done_like_the_simulated_plant() {
        let mut b = bridge(false);
        let mut out = Vec::new();
        assert_eq!(b.sample(&UP, 0, &mut out), Outputs { volts: 0.0, enable: false, led: Led::Stopped }, "idle: amplifier off");
        b.request(request(3));
        let o = b.sample(&UP, 1, &mut out);
        assert_eq!((o.volts, o.led), (0.0, Led::Running));
        for k in 0..10u32 {
            b.command(&QubeCommand { episode_id: 3, step: k, voltage: 1.5, ..Default::default() });
            b.command(&QubeCommand { episode_id: 9, step: k, voltage: 7.0, ..Default::default() }); // another episode: ignored
            let o = b.sample(&UP, 2 + u64::from(k), &mut out);
            if k < 9 {
                assert_eq!(o.volts, 1.5);
            }
        }
        let s = states(&out);
        assert_eq!(s.iter().map(|s| s.step).collect::<Vec<_>>(), (0..=10).collect::<Vec<_>>());
        assert_eq!(s[0].voltage, 0.0);
        assert_eq!(s[1].voltage, 0.0, "0 V over [0, 1]: no command had arrived");
        assert_eq!(s[2].voltage, 1.5);
        assert_eq!(s.last().unwrap().status, QubeState::STATUS_DONE);
        assert!(s[..10].iter().all(|s| s.status == QubeState::STATUS_RUNNING));
    }

    #[test]
    fn stale_commands_and_missed_samples_are_comm_faults() {
        let mut b = bridge(false);
        let mut out = Vec::new();
        b.request(EpisodeRequest { duration: 1.0, ..request(1) });
        b.sample(&UP, 0, &mut out);
        let mut outputs = Outputs::SAFE;
        for _ in 0..5 {
            outputs = b.sample(&UP, 0, &mut out);
        }
        let last = *states(&out).last().unwrap();
        assert_eq!((last.step, last.status), (5, QubeState::STATUS_COMM_FAULT));
        // A lost controller: 0 V at the faulted sample, then (no reset configured, no request) the
        // amplifier off.
        assert_eq!(outputs.volts, 0.0);
        assert_eq!(b.sample(&UP, 0, &mut out), Outputs { volts: 0.0, enable: false, led: Led::Stopped });
        // Missed samples: the next episode ends at its first lossy sample.
        out.clear();
        b.request(EpisodeRequest { duration: 1.0, ..request(2) });
        b.sample(&UP, 0, &mut out);
        b.command(&QubeCommand { episode_id: 2, step: 0, voltage: 1.0, ..Default::default() });
        b.sample(&Inputs { missed: 2, ..UP }, 0, &mut out);
        let last = *states(&out).last().unwrap();
        assert_eq!((last.step, last.status), (1, QubeState::STATUS_COMM_FAULT));
        assert_eq!(b.missed_total, 2);
        let diag = out.iter().find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None }).unwrap();
        assert!(diag.status[0].message.contains("2 samples missed"), "{:?}", diag.status[0].message);
    }

    #[test]
    fn safety_inputs_and_the_arm_limit_stop_with_a_named_reason() {
        for (inputs, words) in [
            (Inputs { amplifier_fault: true, ..UP }, "amplifier fault"),
            (Inputs { stall_error: true, ..UP }, "stall error"),
            (Inputs { stall_detected: true, ..UP }, "stall detected"),
        ] {
            let mut b = bridge(false);
            let mut out = Vec::new();
            b.request(EpisodeRequest { duration: 1.0, ..request(1) });
            b.sample(&UP, 0, &mut out);
            b.command(&QubeCommand { episode_id: 1, step: 0, voltage: 3.0, ..Default::default() });
            assert_eq!(b.sample(&UP, 0, &mut out).volts, 3.0);
            assert_eq!(b.sample(&inputs, 0, &mut out), Outputs::SAFE);
            assert!(b.stop_reason().unwrap().contains(words), "{:?}", b.stop_reason());
            assert_eq!(states(&out).last().unwrap().status, QubeState::STATUS_FAULT, "the evaluator hears the episode end");
            // Latched: nothing moves any more.
            b.request(request(2));
            assert_eq!(b.sample(&UP, 0, &mut out), Outputs::SAFE);
        }
    }

    #[test]
    fn the_arm_limit_fails_the_episode_with_the_motor_off() {
        let mut b = bridge(false);
        let mut out = Vec::new();
        b.request(EpisodeRequest { duration: 1.0, ..request(1) });
        b.sample(&UP, 0, &mut out);
        b.command(&QubeCommand { episode_id: 1, step: 0, voltage: 3.0, ..Default::default() });
        b.sample(&UP, 0, &mut out);
        // 130 deg of arm: beyond the 120 deg limit.
        let o = b.sample(&Inputs { counts: [740, 1024], ..UP }, 0, &mut out);
        assert_eq!(o.volts, 0.0);
        assert_eq!(states(&out).last().unwrap().status, QubeState::STATUS_FAILED);
        assert!(b.stop_reason().is_none(), "a failed candidate, not a stopped bridge");
        let diag = out.iter().rev().find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None }).unwrap();
        assert!(diag.status[0].message.contains("arm angle limit"), "{:?}", diag.status[0].message);
    }

    #[test]
    fn failed_resets_in_a_row_stop_the_bridge() {
        let mut b = bridge(true);
        b.cfg.reset.attempt_timeout = 0.01;
        b.cfg.reset.still_timeout = 100.0;
        let mut out = Vec::new();
        b.request(request(1));
        // Swinging, never still: every attempt times out.
        let mut k = 0i32;
        while b.stop_reason().is_none() && k < 1000 {
            let swing = (f64::from(k) * 0.05).sin() * 300.0;
            b.sample(&Inputs { counts: [0, swing as i32], ..UP }, 0, &mut out);
            k += 1;
        }
        assert!(b.stop_reason().unwrap().contains("3 reset attempts failed in a row"), "{:?}", b.stop_reason());
    }
}
