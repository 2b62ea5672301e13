//! The bridge's core: one call per sample of the hardware clock, from the raw inputs (encoder
//! counts, amplifier-fault and stall lines, samples lost) and the newest command to the outputs
//! (motor volts, amplifier enable, LED) and the messages to publish. Pure: no card, no clock, no
//! transport — the rig and the node shell around it do the I/O.
//!
//! An episode's loop has one of two shapes ([`InnerLoop`]):
//! - **local** (wherever time is real, the default): the controller's law runs inside the bridge, in
//!   the loop's own thread. At sample k the bridge measures state k, computes its command from the
//!   law the episode request configured (θ, κ, injected delay), and writes it at once: it is applied
//!   over [k, k+1], as in the lockstep simulation. State and command are published as telemetry;
//!   nothing waits for them. No transport, so no communication fault: only samples lost by the card
//!   (its buffer overflowed: a realtime fault) abort an episode.
//! - **remote** (middleware experiments): commands come from a controller node over DDS. State k is
//!   published at sample k with the voltage applied over [k−1, k]; then the newest command (the
//!   answer to state k−1) is held until sample k+1. A command `hold_limit` samples old ends the
//!   episode at 0 V with STATUS_COMM_FAULT, which the evaluator re-runs.
//!
//! Between episodes the reset brings the pendulum upright into the initial-state box; episodes
//! start at step 0 from there.
//!
//! The reset moves the motor on behalf of an episode request. When an episode ends, the reset
//! begins at once (it catches a pendulum that ended upright, and the next request usually follows);
//! but with no request pending it may drive the motor for at most `reset.idle_timeout` s, in any of
//! its phases. Then (a lost controller or evaluator, requests gone silent) it is aborted: 0 V, the
//! amplifier off, LED yellow, named on /diagnostics; and no reset motion starts again until a new
//! episode request arrives. A failed attempt with no request pending is not retried either.
//!
//! On the hardware ([`Bridge::with_scenario_noise`]) the bridge injects what a request's scenario
//! asks of the software, as the paper does on its Qube: N(0, σ) added to the voltage written, and
//! the encoder-noise counts added to what the encoders read, drawn from the request's seed as the
//! simulated plant draws them. A scenario's added mass is the operator's to tape on.

use furuta_msgs::rig_time::RigTime;
use furuta_msgs::{DiagnosticArray, DiagnosticStatus, EpisodeRequest, Header, KeyValue, Message, QubeCommand, QubeState, Time};
use furuta_plant::node::{episode_samples, sample_status};
use furuta_runtime::topics;

use furuta_controller::{Controller, ControllerConfig, VelocityEstimator};

use furuta_plant::sensors::ScenarioNoise;

use crate::config::BridgeConfig;
use crate::convert::{Conversion, VelocityWindow};
use crate::reset::{Phase, Reset, ResetInput, ResetModel, wrap};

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
    /// How late the loop got this sample (ns past its nominal time on the rig's clock): the card
    /// buffers samples, so a stalled loop gets them late, not lost, until its buffer overflows.
    pub late_ns: u64,
}

/// Where an episode's commands come from (module docs).
#[derive(Debug, Clone)]
pub enum InnerLoop {
    /// The law runs in the bridge, on the loop's thread; this config bounds it (voltage limit,
    /// velocity filter, longest injected delay).
    Local(ControllerConfig),
    /// A controller node answers over DDS; a command `hold_limit` samples old is a comm fault.
    Remote,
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
    /// How late each sample was handled (µs); reserved for the whole episode at its start, so the
    /// loop does not allocate per sample.
    lateness_us: Vec<f32>,
    /// The scenario's software perturbations, on the hardware.
    noise: Option<ScenarioNoise>,
}

// One Mode lives in the bridge; boxing the reset would allocate in the loop thread at every reset.
#[allow(clippy::large_enum_variant)]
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
    /// The plant config: the bare model and the scenarios' masses, for the reset's model.
    plant: furuta_plant::PlantConfig,
    /// The reset's model for the mass of the latest request's scenario (the mass on the pendulum:
    /// the operator tapes it on before the scenario's first request, the simulated rig too).
    reset_model: Result<ResetModel, String>,
    ready_box: [f64; 4],
    hold_limit: u32,
    /// The law, when the loop is local (its config and the episode's law).
    local: Option<(ControllerConfig, Controller)>,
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
    /// Samples the reset has driven the motor with no episode request pending (module docs).
    unrequested: u64,
    /// Why the bridge stopped, once it has.
    stop_reason: Option<String>,
    /// Whole arm turns subtracted from α: set when a reset begins, so that an arm that spun during a
    /// failed episode is recentred to the nearest whole turn, not unwound.
    arm_turns: i32,
    /// Samples lost over the whole run.
    pub missed_total: u64,
    pub samples: u64,
    /// Rig time in samples, by what the sample was spent on (the `rig time` diagnostic).
    rig_samples: RigSamples,
    /// On the hardware: the scenarios whose software perturbations the bridge injects.
    scenarios: Option<furuta_plant::PlantConfig>,
}

impl std::fmt::Debug for Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bridge").field("name", &self.name).field("stop_reason", &self.stop_reason).finish()
    }
}

/// The pieces of the plant config the bridge needs.
#[derive(Debug, Clone)]
pub struct RigSpec {
    pub ts: f64,
    pub voltage_limit: f64,
    pub counts_per_rev: u32,
    /// The model and the scenarios (their masses) the reset works with.
    pub plant: furuta_plant::PlantConfig,
}

impl RigSpec {
    pub fn of(plant: &furuta_plant::PlantConfig) -> Self {
        RigSpec {
            ts: plant.sample_time(),
            voltage_limit: plant.voltage_limit,
            counts_per_rev: plant.encoder_counts_per_rev,
            plant: plant.clone(),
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
        let reset_model = ResetModel::new(&cfg.reset, &spec.plant.model.coefficients(), spec.plant.model.lp, (0.0, 0.0), spec.ts);
        Self {
            name: name.to_string(),
            ts: spec.ts,
            voltage_limit: spec.voltage_limit,
            plant: spec.plant,
            reset_model,
            ready_box: ready_box_deg.map(|v| v * DEG),
            hold_limit: hold_limit.max(1),
            local: None,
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
            unrequested: 0,
            stop_reason: None,
            arm_turns: 0,
            missed_total: 0,
            samples: 0,
            rig_samples: RigSamples::default(),
            scenarios: None,
        }
    }

    /// On the hardware: inject each request's scenario noise (module docs), from `plant`'s
    /// scenarios. A simulated rig's plant draws it itself.
    pub fn with_scenario_noise(mut self, plant: &furuta_plant::PlantConfig) -> Self {
        self.scenarios = Some(plant.clone());
        self
    }

    /// Run the controller's law inside the bridge (module docs); the default is a remote loop.
    pub fn with_inner_loop(mut self, inner: InnerLoop) -> Self {
        self.local = match inner {
            InnerLoop::Local(cfg) => Some((cfg, Controller::Idle)),
            InnerLoop::Remote => None,
        };
        self
    }

    /// The rig's sample period (s).
    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// Whether the law runs here (the node then publishes the commands instead of hearing them).
    pub fn is_local(&self) -> bool {
        self.local.is_some()
    }

    pub fn stop_reason(&self) -> Option<&str> {
        self.stop_reason.as_deref()
    }

    /// The request whose episode starts at the next sample without a reset (a simulated rig then
    /// places its state where the request says, before that sample is read).
    pub fn starting_without_reset(&self) -> Option<&EpisodeRequest> {
        match self.mode {
            Mode::Idle if !self.reset_enabled => self.pending.as_ref(),
            _ => None,
        }
    }

    /// A new episode is asked for: it starts once the reset is done (at once without reset).
    pub fn request(&mut self, request: EpisodeRequest) {
        // The scenario's mass is on the pendulum from now on: the reset's model follows it (an
        // unknown scenario keeps the model; on the hardware the episode's start stops on it). Its
        // LQR allocates, in the loop thread, only when the mass changes: between episodes.
        if let Ok(scenario) = self.plant.scenario(&request.scenario) {
            let mass = (scenario.added_mass, scenario.added_mass_beyond_tip);
            if !self.reset_model.as_ref().is_ok_and(|m| m.mass == mass) {
                let bare = self.plant.model.coefficients();
                self.reset_model = ResetModel::new(&self.cfg.reset, &bare, self.plant.model.lp, mass, self.ts);
            }
        }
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

    /// A reset attempt; α is taken relative to the arm's nearest whole turn from now on. Without a
    /// reset model (its LQR failed) the bridge stops, named, before the motor moves.
    fn begin_reset(&mut self, alpha_raw: f64, now_ns: u64, out: &mut Vec<(&'static str, Message)>) -> bool {
        let reset = match &self.reset_model {
            Ok(model) => Reset::new(&self.cfg.reset, self.ts, model, self.ready_box),
            Err(e) => {
                self.stop(e.clone(), now_ns, out);
                return false;
            }
        };
        self.arm_turns = (alpha_raw / (2.0 * std::f64::consts::PI)).round() as i32;
        self.unrequested = 0;
        self.filter.reset();
        self.window.clear();
        self.mode = Mode::Resetting(reset);
        true
    }

    /// One sample: the outputs to write now, and messages (topic, message) appended to `out`.
    pub fn sample(&mut self, inputs: &Inputs, now_ns: u64, out: &mut Vec<(&'static str, Message)>) -> Outputs {
        let outputs = self.sample_inner(inputs, now_ns, out);
        self.rig_samples.count(outputs.led);
        outputs
    }

    fn sample_inner(&mut self, inputs: &Inputs, now_ns: u64, out: &mut Vec<(&'static str, Message)>) -> Outputs {
        self.samples += 1;
        let counts = match &mut self.mode {
            Mode::Episode(Episode { noise: Some(noise), .. }) => inputs.counts.map(|c| c + noise.encoder_counts() as i32),
            _ => inputs.counts,
        };
        let (alpha_raw, beta_cont) = self.conv.angles(counts);
        // Whole turns of the arm taken off when a reset begins (see `arm_turns`).
        let alpha = alpha_raw - 2.0 * std::f64::consts::PI * f64::from(self.arm_turns);
        let beta = wrap(beta_cont);
        let arm_over = alpha.abs() > self.cfg.arm_limit_deg * DEG;
        let limit_deg = self.cfg.arm_limit_deg;
        let arm_reason =
            |alpha: f64| format!("arm angle limit: |alpha| = {:.1} deg > arm_limit_deg {limit_deg:.1}: motor off", alpha.abs() / DEG);
        // Velocities from the raw angle: the same whatever whole turns are taken off α.
        let v = self.filter.update([alpha_raw, beta_cont]);
        let w = self.window.update([alpha_raw, beta_cont]);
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
                        if !self.begin_reset(alpha_raw, now_ns, out) {
                            self.applied = 0.0;
                            return Outputs::SAFE;
                        }
                        self.pending = Some(request);
                        led = Led::Resetting;
                    } else {
                        return self.start_episode(request, now_ns, (alpha, beta), out);
                    }
                }
            }
            Mode::Resetting(mut reset) => {
                self.unrequested = if self.pending.is_some() { 0 } else { self.unrequested + 1 };
                if self.unrequested as f64 * self.ts > self.cfg.reset.idle_timeout {
                    // Nobody asks for an episode: the motor goes off until someone does.
                    let message = format!(
                        "no episode requested for {:.1} s (idle_timeout): reset aborted in phase {}, 0 V, amplifier off until the next request",
                        self.cfg.reset.idle_timeout,
                        reset.phase().name()
                    );
                    out.push((
                        topics::DIAGNOSTICS,
                        self.diagnostic(DiagnosticStatus::WARN, "reset", &message, vec![("outcome", "idle".into())], now_ns).into(),
                    ));
                    self.applied = 0.0;
                    return Outputs { volts: 0.0, enable: false, led: Led::Stopped };
                }
                let braking = reset.phase() == Phase::Drop;
                volts = reset.step(&x);
                let mut alpha = alpha;
                if braking && reset.phase() != Phase::Drop {
                    // The drop braked the arm to rest near a whole turn: α is taken from that turn,
                    // from this sample on (the arm may have come to rest a turn away from where the
                    // reset began: judged from the old turn it would be ~360° out).
                    self.arm_turns = (alpha_raw / (2.0 * std::f64::consts::PI)).round() as i32;
                    alpha = alpha_raw - 2.0 * std::f64::consts::PI * f64::from(self.arm_turns);
                }
                led = Led::Resetting;
                if alpha.abs() > limit_deg * DEG && reset.phase() != Phase::Drop {
                    reset.fail(format!("{} (reset phase {})", arm_reason(alpha), reset.phase().name()));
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
                    if self.pending.is_none() {
                        // No request to reset for: motor off until one comes (module docs).
                        self.applied = 0.0;
                        return Outputs { volts: 0.0, enable: false, led: Led::Stopped };
                    }
                    if !self.begin_reset(alpha_raw, now_ns, out) {
                        self.applied = 0.0;
                        return Outputs::SAFE;
                    }
                    volts = 0.0;
                } else if reset.phase() == Phase::Ready
                    && let Some(request) = self.pending.take()
                {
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
                    return self.start_episode(request, now_ns, (alpha, beta), out);
                }
                if !matches!(self.mode, Mode::Resetting(_)) {
                    self.mode = Mode::Resetting(reset);
                }
            }
            Mode::Episode(mut ep) => {
                ep.step += 1;
                ep.missed += inputs.missed;
                if ep.lateness_us.len() < ep.lateness_us.capacity() {
                    ep.lateness_us.push(inputs.late_ns as f32 * 1e-3);
                }
                let age = match ep.latest {
                    Some((answered, _)) => (ep.step - 1).saturating_sub(answered),
                    None => ep.step,
                };
                // Lost samples or one too late (a realtime fault), or a stale command: each aborts
                // like a comm fault, and the evaluator re-runs the episode.
                let too_late = inputs.late_ns as f64 * 1e-9 > self.cfg.late_limit;
                let forced = (ep.missed > 0 || too_late || age >= self.hold_limit).then_some(QubeState::STATUS_COMM_FAULT);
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
                    // Applied over [k−1, k], after saturation (and the scenario's motor noise).
                    voltage: self.applied,
                    status,
                };
                out.push((topics::STATE, state.into()));
                if status == QubeState::STATUS_RUNNING {
                    let command = self.local_command(&ep, alpha, beta, now_ns, out);
                    if let Some(v) = command {
                        ep.latest = Some((ep.step, v));
                    }
                    ep.held = ep.latest.map_or(0.0, |(_, v)| v).clamp(-self.voltage_limit, self.voltage_limit);
                    if !ep.held.is_finite() {
                        ep.held = 0.0;
                    }
                    volts = ep.noise.as_mut().map_or(ep.held, |n| n.voltage(ep.held));
                    led = Led::Running;
                    self.mode = Mode::Episode(ep);
                } else {
                    let why = if ep.missed > 0 {
                        format!("{} samples missed by the card's task: realtime fault, episode aborted at 0 V", ep.missed)
                    } else if too_late {
                        format!(
                            "sample {} handled {:.1} ms late (late_limit {:.1} ms): the loop stalled, realtime fault, episode aborted at 0 V",
                            ep.step,
                            inputs.late_ns as f64 * 1e-6,
                            self.cfg.late_limit * 1e3
                        )
                    } else if forced.is_some() {
                        format!("no fresh command for {age} samples (hold_limit {}): episode aborted at 0 V", self.hold_limit)
                    } else if ep.arm_limit {
                        arm_reason(alpha)
                    } else {
                        "episode ended".to_string()
                    };
                    if let Some((_, law)) = &mut self.local {
                        law.stop();
                    }
                    let level = if forced.is_some() { DiagnosticStatus::ERROR } else { DiagnosticStatus::OK };
                    let mut lateness = std::mem::take(&mut ep.lateness_us);
                    let (p50, p99, max) = lateness_percentiles(&mut lateness);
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
                                ("inner_loop", if self.local.is_some() { "local" } else { "remote" }.into()),
                                ("sample_lateness_p50_us", format!("{p50:.1}")),
                                ("sample_lateness_p99_us", format!("{p99:.1}")),
                                ("sample_lateness_max_us", format!("{max:.1}")),
                            ],
                            now_ns,
                        )
                        .into(),
                    ));
                    // Motor off for this sample; the reset takes over from the next one.
                    if self.reset_enabled && !self.begin_reset(alpha_raw, now_ns, out) {
                        self.applied = 0.0;
                        return Outputs::SAFE;
                    }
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
        // The scenario's noise on the hardware (step 0 is read before it starts). An unknown
        // scenario stops the bridge with its name: every request of the run would carry it.
        let noise = match self.scenarios.as_ref().map(|p| p.scenario(&request.scenario)) {
            None => None,
            Some(Ok(scenario)) => Some(ScenarioNoise::new(&scenario, request.seed)).filter(|n| !n.is_silent()),
            Some(Err(e)) => {
                self.stop(format!("episode {}: {e}", request.episode_id), now_ns, out);
                self.applied = 0.0;
                return Outputs::SAFE;
            }
        };
        if let Some((cfg, law)) = &mut self.local {
            // A request the law refuses (a NaN gain, a delay past max_delay_steps) drives 0 V for
            // the whole episode, named on /diagnostics: nothing unchecked reaches the motor.
            if let Err(e) = law.configure(cfg, request.gains, request.kappa, request.delay_steps) {
                law.stop();
                let message = format!("episode {}: {e}; commanding 0 V", request.episode_id);
                out.push((topics::DIAGNOSTICS, self.diagnostic(DiagnosticStatus::ERROR, "controller", &message, vec![], now_ns).into()));
            }
        }
        let rig_time = self.rig_samples.episode_starts(&request, self.ts);
        let status = rig_time.status(&self.name, &self.hardware_id);
        out.push((
            topics::DIAGNOSTICS,
            DiagnosticArray { header: Header { stamp: Time::from_nanos(now_ns), frame_id: String::new() }, status: vec![status] }.into(),
        ));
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
        let mut ep = Episode {
            request,
            step: 0,
            samples,
            latest: None,
            held: 0.0,
            missed: 0,
            arm_limit: false,
            lateness_us: Vec::with_capacity(samples as usize + 1),
            noise,
        };
        // Local: state 0 is answered now. Remote: 0 V until the first command has arrived, as the
        // simulated plant holds.
        if let Some(v) = self.local_command(&ep, alpha, beta, now_ns, out) {
            ep.latest = Some((0, v));
            ep.held = if v.is_finite() { v.clamp(-self.voltage_limit, self.voltage_limit) } else { 0.0 };
        }
        let volts = ep.noise.as_mut().map_or(ep.held, |n| n.voltage(ep.held)).clamp(-self.voltage_limit, self.voltage_limit);
        self.mode = Mode::Episode(ep);
        self.applied = volts;
        Outputs { volts, enable: true, led: Led::Running }
    }

    /// Local loop: the law's command for this sample's state, published as telemetry (stamped
    /// with the sample's time; the node shell restamps it when it is written). None when remote.
    fn local_command(&mut self, ep: &Episode, alpha: f64, beta: f64, now_ns: u64, out: &mut Vec<(&'static str, Message)>) -> Option<f64> {
        let (_, law) = self.local.as_mut()?;
        let voltage = law.command(alpha, beta);
        let command = QubeCommand { stamp: Time::from_nanos(now_ns), episode_id: ep.request.episode_id, step: ep.step, voltage };
        out.push((topics::COMMAND, command.into()));
        Some(voltage)
    }
}

/// The rig's samples by what they were spent on, as the LED shows it (green: episode, blue: reset,
/// red: motor off): rig time on the rig's own clock (samples × Ts), so a simulated rig counts
/// simulated seconds at any time scale.
#[derive(Debug, Clone, Copy, Default)]
struct RigSamples {
    episode: u64,
    reset: u64,
    idle: u64,
    /// Reset samples since the last episode ended: the next episode's reset.
    reset_since_episode: u64,
}

impl RigSamples {
    /// One sample, by the LED it set.
    fn count(&mut self, led: Led) {
        match led {
            Led::Running => self.episode += 1,
            Led::Resetting => {
                self.reset += 1;
                self.reset_since_episode += 1;
            }
            Led::Stopped | Led::Faulted => self.idle += 1,
        }
    }

    /// The record of an episode starting now; its reset is counted to it and starts over.
    fn episode_starts(&mut self, request: &EpisodeRequest, ts: f64) -> RigTime {
        let reset = std::mem::take(&mut self.reset_since_episode);
        RigTime {
            candidate_id: request.candidate_id,
            episode_id: request.episode_id,
            reset_s: reset as f64 * ts,
            episode_s_total: self.episode as f64 * ts,
            reset_s_total: self.reset as f64 * ts,
            idle_s_total: self.idle as f64 * ts,
        }
    }
}

/// p50, p99 and max of a sample (nearest rank), 0 for none; sorts in place.
fn lateness_percentiles(values: &mut [f32]) -> (f64, f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    values.sort_by(f32::total_cmp);
    let at = |p: f64| f64::from(values[(((p / 100.0) * values.len() as f64).ceil().max(1.0) as usize - 1).min(values.len() - 1)]);
    (at(50.0), at(99.0), at(100.0))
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
    const UP: Inputs =
        Inputs { counts: [0, 1024], amplifier_fault: false, stall_detected: false, stall_error: false, missed: 0, late_ns: 0 };

    /// A local-loop bridge that injects the scenarios' noise, with a law that commands 0 V: what it
    /// writes is the noise alone.
    fn noisy(scenario: &str, seed: u64, samples: u32) -> (Vec<f64>, Vec<QubeState>, Bridge) {
        let plant = furuta_plant::PlantConfig::default();
        let mut b = bridge(false).with_inner_loop(InnerLoop::Local(ControllerConfig::default())).with_scenario_noise(&plant);
        let duration = f64::from(samples) * 0.002;
        b.request(EpisodeRequest { gains: [0.0; 4], kappa: 1.0, seed, scenario: scenario.into(), duration, ..request(1) });
        let mut out = Vec::new();
        let volts = (0..=samples).map(|k| b.sample(&UP, u64::from(k), &mut out).volts).collect();
        (volts, states(&out), b)
    }

    #[test]
    fn on_the_hardware_a_scenarios_motor_noise_is_the_simulated_plants_for_the_same_seed() {
        // The simulated plant commanded 0 V applies its motor noise alone: the same draws.
        let cfg = furuta_plant::PlantConfig::default();
        let mut plant = furuta_plant::Plant::new(&cfg, "nominal", "motor_noise", 77, [0.0, std::f64::consts::PI, 0.0, 0.0]).unwrap();
        let expected: Vec<f64> = (0..200)
            .map(|_| {
                plant.step(0.0).unwrap();
                plant.applied_voltage()
            })
            .collect();
        let (volts, s, _) = noisy("motor_noise", 77, 200);
        assert_eq!(volts[..200], expected[..], "written voltages");
        // Monte Carlo: the configured 0.5 V std within 5 standard errors (n = 200: se ≈ 0.025).
        let std = (expected.iter().map(|v| v * v).sum::<f64>() / 200.0).sqrt();
        assert!((std - 0.5).abs() < 0.125, "std {std}");
        // The state reports the voltage applied, noise included.
        assert_eq!(s[5].voltage, volts[4]);
        // Without the scenario, or on a simulated rig (no injection): no noise.
        assert!(noisy("standard", 77, 50).0.iter().all(|&v| v == 0.0));
        let mut sim = bridge(false).with_inner_loop(InnerLoop::Local(ControllerConfig::default()));
        sim.request(EpisodeRequest { gains: [0.0; 4], kappa: 1.0, seed: 77, scenario: "motor_noise".into(), ..request(1) });
        let mut out = Vec::new();
        assert!((0..5).all(|k| sim.sample(&UP, k, &mut out).volts == 0.0));
    }

    #[test]
    fn on_the_hardware_a_scenarios_encoder_noise_moves_the_readings_by_whole_counts() {
        let (_, s, _) = noisy("encoder_noise", 5, 2000);
        let count = 2.0 * std::f64::consts::PI / 2048.0;
        let offsets: Vec<f64> = s[1..].iter().map(|s| s.beta / count).collect();
        assert!(offsets.iter().all(|k| (k - k.round()).abs() < 1e-9 && k.abs() <= 4.0 + 1e-9), "whole counts within ±4");
        // p(0) = 0.6: within 5 standard errors over 2000 samples (se ≈ 0.011).
        let zeros = offsets.iter().filter(|k| k.abs() < 0.5).count() as f64 / offsets.len() as f64;
        assert!((zeros - 0.6).abs() < 0.055, "share of unperturbed readings {zeros}");
    }

    #[test]
    fn on_the_hardware_an_unknown_scenario_stops_the_bridge_by_name() {
        let (volts, _, b) = noisy("mass_3g", 1, 10);
        assert!(volts.iter().all(|&v| v == 0.0));
        let reason = b.stop_reason().expect("stopped");
        assert!(reason.contains("mass_3g"), "{reason}");
    }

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
    fn a_local_loop_answers_each_state_in_its_own_sample_and_never_goes_stale() {
        let mut b = bridge(false).with_inner_loop(InnerLoop::Local(ControllerConfig::default()));
        assert!(b.is_local());
        let mut out = Vec::new();
        // u = θ·x̂ with θ = [0, −10, 0, 0]: the pendulum held still 10 counts past upright reads
        // β = 10·2π/2048 rad, its filtered velocity stays 0, so every command is −10·β.
        let tilted = Inputs { counts: [0, 1034], ..UP };
        let beta = 10.0 * 2.0 * std::f64::consts::PI / 2048.0;
        b.request(EpisodeRequest { gains: [0.0, -10.0, 0.0, 0.0], kappa: 1.0, ..request(5) });
        assert!(b.starting_without_reset().is_some(), "no reset: the episode starts at the next sample");
        let mut volts = Vec::new();
        // Far longer than the hold limit with no command from outside: never a comm fault.
        for k in 0..11u64 {
            volts.push(b.sample(&tilted, k, &mut out).volts);
        }
        assert!(b.starting_without_reset().is_none());
        let s = states(&out);
        let commands: Vec<QubeCommand> =
            out.iter().filter_map(|(_, m)| if let Message::QubeCommand(c) = m { Some(*c) } else { None }).collect();
        assert_eq!(s.iter().map(|s| s.status).collect::<Vec<_>>()[..10], [QubeState::STATUS_RUNNING; 10]);
        assert_eq!(s.last().unwrap().status, QubeState::STATUS_DONE, "10 samples of 0.02 s, then done");
        // State k is answered at sample k (the command's step is the state's), written at once.
        assert_eq!(commands.iter().map(|c| c.step).collect::<Vec<_>>(), (0..10).collect::<Vec<_>>());
        for (k, c) in commands.iter().enumerate() {
            assert!((c.voltage - -10.0 * beta).abs() < 1e-9, "step {k}: {} V", c.voltage);
            assert_eq!(volts[k], c.voltage, "written in the sample it answers");
        }
        // The voltage a state reports is the one applied over the sample before it.
        assert_eq!(s[0].voltage, 0.0);
        assert!((s[1].voltage - commands[0].voltage).abs() < 1e-12);
        assert_eq!(volts[10], 0.0, "motor off at the closing sample");
        // A request the law refuses drives 0 V, named.
        out.clear();
        b.request(EpisodeRequest { gains: [0.0, f64::NAN, 0.0, 0.0], kappa: 1.0, ..request(6) });
        b.sample(&tilted, 20, &mut out);
        assert_eq!(b.sample(&tilted, 21, &mut out).volts, 0.0);
        let diag = out.iter().find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None }).unwrap();
        assert!(diag.status[0].message.contains("not finite") && diag.status[0].message.contains("0 V"), "{:?}", diag.status[0]);
    }

    /// The rig-time records of two episodes with resets, against the LED the test saw each sample.
    #[test]
    fn the_rig_time_record_counts_samples_by_their_led_and_gives_each_episode_its_reset() {
        let mut b = bridge(true);
        let ts = b.sample_time();
        let mut out = Vec::new();
        let mut leds = Vec::new();
        let mut records = Vec::new();
        b.request(EpisodeRequest { duration: 0.1, ..request(1) });
        for _ in 0..5_000 {
            let led = b.sample(&UP, 0, &mut out).led;
            leds.push(led);
            for (_, m) in out.drain(..) {
                match m {
                    // A controller answering every state (the remote loop).
                    Message::QubeState(s) if s.status == QubeState::STATUS_RUNNING => {
                        b.command(&QubeCommand { episode_id: s.episode_id, step: s.step, voltage: 0.0, ..Default::default() })
                    }
                    Message::QubeState(s) if s.episode_id == 1 => b.request(EpisodeRequest { duration: 0.1, ..request(2) }),
                    Message::DiagnosticArray(d) => records.extend(d.status.iter().filter_map(RigTime::parse)),
                    _ => {}
                }
            }
            if records.len() == 2 {
                break;
            }
        }
        assert_eq!(records.iter().map(|r| r.episode_id).collect::<Vec<_>>(), [1, 2], "{records:?}");
        // Runs of one colour in the LED sequence, in order.
        let mut runs: Vec<(Led, usize)> = Vec::new();
        for led in &leds {
            match runs.last_mut() {
                Some((l, n)) if l == led => *n += 1,
                _ => runs.push((*led, 1)),
            }
        }
        // Blue (reset), green (episode 1), blue (reset), green: the step-0 sample of episode 2.
        assert_eq!(runs.iter().map(|r| r.0).collect::<Vec<_>>(), [Led::Resetting, Led::Running, Led::Resetting, Led::Running], "{runs:?}");
        assert_eq!(runs[1].1, 50, "a 0.1 s episode is 50 samples at 500 Hz");
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(records[0].reset_s, runs[0].1 as f64 * ts), "{records:?} {runs:?}");
        assert!(close(records[1].reset_s, runs[2].1 as f64 * ts), "{records:?} {runs:?}");
        assert!(close(records[1].episode_s_total, 50.0 * ts) && close(records[1].reset_s_total, (runs[0].1 + runs[2].1) as f64 * ts));
        assert!(records[0].reset_s >= BridgeConfig::default().reset.settle_time, "the reset held the box for its settle time first");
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
        let episode_end = out
            .iter()
            .find_map(|(_, m)| match m {
                Message::DiagnosticArray(d) if d.status[0].name.ends_with(": episode") => Some(d.status[0].clone()),
                _ => None,
            })
            .unwrap();
        assert!(episode_end.message.contains("2 samples missed"), "{:?}", episode_end.message);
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

    /// Run request `id`'s episode with no command (a lost controller) until it ends.
    fn run_an_episode_to_its_fault(b: &mut Bridge, id: u32, out: &mut Vec<(&'static str, Message)>) {
        b.request(request(id));
        for _ in 0..10_000 {
            b.sample(&UP, 0, out);
            if states(out).last().is_some_and(|s| s.episode_id == id && s.status != QubeState::STATUS_RUNNING) {
                assert_eq!(states(out).last().unwrap().status, QubeState::STATUS_COMM_FAULT);
                return;
            }
        }
        panic!("episode {id} never ended");
    }

    #[test]
    fn with_no_request_the_reset_drives_for_idle_timeout_at_most_then_waits_for_a_request() {
        let mut b = bridge(true);
        b.cfg.reset.idle_timeout = 0.1;
        let mut out = Vec::new();
        run_an_episode_to_its_fault(&mut b, 1, &mut out);
        // The reset catches the pendulum for idle_timeout (50 samples), then the motor goes off.
        let enabled: Vec<bool> = (0..2000).map(|_| b.sample(&UP, 0, &mut out).enable).collect();
        let on = enabled.iter().take_while(|e| **e).count();
        assert!((on as f64 * b.ts - 0.1).abs() <= b.ts, "the reset drove {on} samples with no request");
        assert!(enabled[on..].iter().all(|e| !e), "no reset motion again without a request");
        let diag = out.iter().rev().find_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.clone()) } else { None }).unwrap();
        assert!(diag.status[0].message.contains("no episode requested for 0.1 s"), "{:?}", diag.status[0].message);
        assert!(b.stop_reason().is_none(), "waiting, not stopped");
        // A request: the reset drives again, and its episode runs.
        run_an_episode_to_its_fault(&mut b, 2, &mut out);
    }

    #[test]
    fn a_failed_reset_attempt_with_no_request_is_not_retried() {
        let mut b = bridge(true);
        // An upright pendulum settles at once; a swinging one fails the attempt in 5 samples.
        (b.cfg.reset.attempt_timeout, b.cfg.reset.settle_time, b.cfg.reset.still_timeout) = (0.01, 0.0, 100.0);
        let mut out = Vec::new();
        run_an_episode_to_its_fault(&mut b, 1, &mut out);
        // Swinging, never still: the attempt times out, and the motor stays off after it.
        let enabled: Vec<bool> = (0..1000)
            .map(|k| b.sample(&Inputs { counts: [0, ((f64::from(k) * 0.05).sin() * 300.0) as i32], ..UP }, 0, &mut out).enable)
            .collect();
        let on = enabled.iter().take_while(|e| **e).count();
        assert!(on < 10 && enabled[on..].iter().all(|e| !e), "{on} samples on: {enabled:?}");
        assert!(b.stop_reason().is_none(), "one failed attempt, not retried: {:?}", b.stop_reason());
    }

    /// The drop may brake the arm to rest a whole turn away from where the reset began (it had
    /// coasted past half a turn): from the sample the drop ends, α is taken from that turn, and the
    /// arm limit is judged on it (judged from the old turn, that sample had |α| ≈ 356° and failed
    /// the attempt).
    #[test]
    fn an_arm_braked_to_rest_a_turn_away_is_judged_from_that_turn() {
        let mut b = bridge(true);
        let mut out = Vec::new();
        b.request(request(1));
        let counts_of_deg = |deg: f64| (deg / 360.0 * 2048.0).round() as i32;
        let hanging = |arm_deg: f64| Inputs { counts: [counts_of_deg(arm_deg), 0], ..UP };
        // The reset begins with the arm at 170° (turn 0), then the arm rests at 356°, hanging still.
        for _ in 0..10 {
            b.sample(&hanging(170.0), 0, &mut out);
        }
        let mut swing_up_at = None;
        for k in 0..1000 {
            b.sample(&hanging(356.0), 0, &mut out);
            if let Mode::Resetting(r) = &b.mode
                && r.phase() == Phase::SwingUp
            {
                swing_up_at = Some(k);
                break;
            }
        }
        let failed: Vec<String> = out
            .iter()
            .filter_map(|(_, m)| if let Message::DiagnosticArray(d) = m { Some(d.status[0].message.clone()) } else { None })
            .filter(|m| m.contains("reset attempt failed"))
            .collect();
        assert!(failed.is_empty(), "{failed:?}");
        assert!(swing_up_at.is_some(), "the drop ended and the swing-up began");
        assert_eq!(b.arm_turns, 1, "α is taken from the turn the arm rests at");
    }

    #[test]
    fn a_mass_the_reset_has_no_law_for_stops_the_bridge_before_the_motor_moves() {
        // A scenario (a lab's own, say) whose mass gives the reset's LQR no solution.
        let mut plant = furuta_plant::PlantConfig::default();
        let absurd = furuta_plant::Scenario { added_mass: f64::MAX, added_mass_beyond_tip: 0.0, ..Default::default() };
        plant.scenarios.insert("mass_absurd".into(), absurd);
        let spec = RigSpec::of(&plant);
        let cfg = BridgeConfig::default();
        let expected = ResetModel::new(&cfg.reset, &plant.model.coefficients(), plant.model.lp, (f64::MAX, 0.0), spec.ts).unwrap_err();
        let mut b = Bridge::new("plant", cfg, spec, [2.0, 2.0, 5.0, 5.0], 5, true, "test");
        let mut out = Vec::new();
        b.request(EpisodeRequest { scenario: "mass_absurd".into(), ..request(1) });
        // Hanging down: a reset would swing it up at once.
        let down = Inputs { counts: [0, 0], ..UP };
        let outputs: Vec<Outputs> = (0..50).map(|k| b.sample(&down, k, &mut out)).collect();
        assert_eq!(b.stop_reason(), Some(expected.as_str()), "stopped with the LQR's reason");
        assert!(expected.contains("law for") && expected.contains("g taped on"), "{expected}");
        assert!(outputs.iter().all(|o| o.volts == 0.0 && !o.enable), "the motor never moved: {outputs:?}");
        // The reason is on /diagnostics, and no episode started.
        let diagnostics = out.iter().filter(|(t, _)| *t == topics::DIAGNOSTICS).count();
        assert!(diagnostics >= 1 && states(&out).is_empty());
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
