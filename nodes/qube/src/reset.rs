//! The automatic reset between episodes, as a lab does it by hand: motor off until the pendulum hangs
//! still, energy swing-up, catch with a balance controller, bring the arm back to α ≈ 0 and hold the
//! state inside the evaluator's initial-state box for a settle time. Pure: one call per sample.
//!
//! The model (energy, motor, the LQR of the catch and the balance laws) includes the mass the
//! request's scenario tapes on the pendulum ([`ResetModel`]): a reset made for the bare pendulum
//! lost a pendulum with 5 g or more at its tip on every attempt (README "The automatic reset with
//! a mass").
//!
//! Conventions are the simulated model's: β = 0 upright, V > 0 drives α̈ > 0. The pendulum's energy
//! relative to upright is E = ½ J2 β̇² + gS (cos β − 1) (0 upright at rest, −2 gS hanging). From the
//! model's second equation J2 β̈ = h cos β α̈ + gS sin β + …, so dE/dt = h cos β β̇ α̈: an arm
//! acceleration of the sign of β̇ cos β pumps energy in. With h > 0 and α̈ ∝ V the workbook law
//! u = sat(μ (E_r − E) sign(β̇ cos β)) keeps its sign in our convention (a test swings the
//! simulated twin up with it).

use crate::config::ResetConfig;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Where a reset attempt is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Motor off until the pendulum hangs still.
    Drop,
    /// Energy pumping toward upright.
    SwingUp,
    /// Balancing, arm recentring; not yet in the box for the settle time.
    Balance,
    /// In the box for the settle time: ready to hand over (still balancing).
    Ready,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Drop => "drop",
            Phase::SwingUp => "swing-up",
            Phase::Balance => "balance",
            Phase::Ready => "ready",
        }
    }
}

/// One sample as the reset sees it: angles (β wrapped to (−π, π]), filtered velocities for the
/// control laws and windowed velocities for the box and stillness checks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ResetInput {
    pub alpha: f64,
    pub beta: f64,
    pub alpha_dot: f64,
    pub beta_dot: f64,
    pub alpha_dot_window: f64,
    pub beta_dot_window: f64,
}

/// What the reset knows of the rig: the model's coefficients with the mass the request's scenario
/// tapes on the pendulum, and the catch and balance laws designed for that model (LQR, discrete).
#[derive(Debug, Clone, PartialEq)]
pub struct ResetModel {
    pub k: furuta_plant::Coefficients,
    /// The taped mass (kg) and how far beyond the pendulum's tip it sits (m).
    pub mass: (f64, f64),
    pub catch_gains: [f64; 4],
    pub balance_gains: [f64; 4],
}

impl ResetModel {
    /// `bare`: the rig's coefficients without a mass; `lp`: the pendulum's length.
    pub fn new(cfg: &ResetConfig, bare: &furuta_plant::Coefficients, lp: f64, mass: (f64, f64), ts: f64) -> Result<Self, String> {
        let k = if mass.0 > 0.0 { bare.with_point_mass(mass.0, lp + mass.1) } else { *bare };
        let lqr = |q, r, what: &str| {
            furuta_analysis::lqr_gains_of(&k, q, r, Some(ts))
                .map_err(|e| format!("the reset's {what} law for {} g taped on: {e}", mass.0 * 1e3))
        };
        Ok(Self {
            catch_gains: lqr(cfg.catch_q, cfg.catch_r, "catch")?,
            balance_gains: lqr(cfg.balance_q, cfg.balance_r, "balance")?,
            k,
            mass,
        })
    }
}

/// A reset attempt. `step` is called every sample; `None` from [`Reset::failed`] while it goes on.
#[derive(Debug, Clone)]
pub struct Reset {
    cfg: ResetConfig,
    ts: f64,
    catch_gains: [f64; 4],
    balance_gains: [f64; 4],
    /// The balance law holds the catch's gains until the pendulum is near upright and slow.
    catching: bool,
    j2: f64,
    gs: f64,
    /// J0 and the motor's kt/Rm and kt·km/Rm: the swing-up commands an arm acceleration and
    /// inverts the motor model for the voltage.
    j0: f64,
    torque_per_volt: f64,
    back_emf_damping: f64,
    /// The evaluator's initial-state box (rad, rad, rad/s, rad/s).
    ready_box: [f64; 4],
    phase: Phase,
    samples: u64,
    /// Samples the current condition (still, in box) has held.
    held: u64,
    integral: f64,
    /// Why the attempt failed, once it has.
    failed: Option<String>,
    /// Samples spent per phase, for the diagnostics.
    pub phase_samples: [u64; 4],
}

pub fn wrap(angle: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut a = angle.rem_euclid(two_pi);
    if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

impl Reset {
    /// `model`: the coefficients (J2, gS for the energy; J0 and the motor for the voltage) and gains.
    pub fn new(cfg: &ResetConfig, ts: f64, model: &ResetModel, ready_box: [f64; 4]) -> Self {
        let k = &model.k;
        Self {
            cfg: cfg.clone(),
            ts,
            catch_gains: model.catch_gains,
            balance_gains: model.balance_gains,
            catching: false,
            j2: k.j2,
            gs: k.gs,
            j0: k.j0,
            torque_per_volt: k.torque_per_volt,
            back_emf_damping: k.back_emf_damping,
            ready_box,
            phase: Phase::Drop,
            samples: 0,
            held: 0,
            integral: 0.0,
            failed: None,
            phase_samples: [0; 4],
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn elapsed(&self) -> f64 {
        self.samples as f64 * self.ts
    }

    pub fn failed(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    /// Fail the attempt (a safety limit the caller checks, e.g. the arm angle).
    pub fn fail(&mut self, reason: String) {
        self.failed.get_or_insert(reason);
    }

    /// The pendulum's energy relative to upright (J).
    pub fn energy(&self, beta: f64, beta_dot: f64) -> f64 {
        0.5 * self.j2 * beta_dot * beta_dot + self.gs * (beta.cos() - 1.0)
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.held = 0;
        if phase == Phase::Balance {
            self.integral = 0.0;
            self.catching = true;
        }
    }

    fn in_box(&self, x: &ResetInput) -> bool {
        let b = &self.ready_box;
        x.alpha.abs() <= b[0] && x.beta.abs() <= b[1] && x.alpha_dot_window.abs() <= b[2] && x.beta_dot_window.abs() <= b[3]
    }

    /// The voltage for this sample.
    pub fn step(&mut self, x: &ResetInput) -> f64 {
        self.samples += 1;
        let index = match self.phase {
            Phase::Drop => 0,
            Phase::SwingUp => 1,
            Phase::Balance => 2,
            Phase::Ready => 3,
        };
        self.phase_samples[index] += 1;
        if self.failed.is_some() {
            return 0.0;
        }
        if self.phase != Phase::Ready && self.elapsed() > self.cfg.attempt_timeout {
            self.failed =
                Some(format!("not in the initial-state box after {:.0} s (phase {})", self.cfg.attempt_timeout, self.phase.name()));
            return 0.0;
        }
        let c = &self.cfg;
        let upright = x.beta.abs() < c.catch_angle_deg * DEG;
        match self.phase {
            Phase::Drop => {
                // A pendulum already near upright (the episode ended balanced) is caught at once,
                // unless the episode left the arm far out: balancing there would take it past the
                // arm limit (and the next attempt would catch it again, there), so it is let fall.
                if upright && x.beta_dot.abs() < 2.0 && x.alpha.abs() < c.catch_at_once_arm_deg * DEG {
                    self.enter(Phase::Balance);
                    return self.balance(x);
                }
                let still = (wrap(x.beta - std::f64::consts::PI)).abs() < c.still_angle_deg * DEG
                    && x.beta_dot_window.abs() < c.still_speed_deg_s * DEG
                    && x.alpha_dot_window.abs() < c.still_speed_deg_s * DEG;
                self.held = if still { self.held + 1 } else { 0 };
                if self.held as f64 * self.ts >= c.still_time || self.elapsed() >= c.still_timeout {
                    self.enter(Phase::SwingUp);
                    return 0.0;
                }
                self.brake(x)
            }
            Phase::SwingUp => {
                if upright {
                    self.enter(Phase::Balance);
                    return self.balance(x);
                }
                self.swing_up(x)
            }
            Phase::Balance | Phase::Ready => {
                if x.beta.abs() > c.lose_angle_deg * DEG {
                    // Lost it: motor off and start over (the attempt's clock runs on).
                    self.enter(Phase::Drop);
                    return 0.0;
                }
                let inside = self.in_box(x);
                self.held = if inside { self.held + 1 } else { 0 };
                if self.phase == Phase::Balance && self.held as f64 * self.ts >= c.settle_time {
                    self.phase = Phase::Ready;
                } else if self.phase == Phase::Ready && !inside {
                    self.phase = Phase::Balance;
                }
                self.balance(x)
            }
        }
    }

    /// The workbook's energy law on the arm's acceleration, a = sat(μ (E_r − E) sign(β̇ cos β)),
    /// with a PD keeping the arm near 0; the voltage that gives that acceleration (motor model
    /// inverted: back-EMF compensated), capped.
    fn swing_up(&self, x: &ResetInput) -> f64 {
        let c = &self.cfg;
        let e = self.energy(x.beta, x.beta_dot);
        let direction = (x.beta_dot * x.beta.cos()).signum();
        // From rest at the bottom β̇ = 0: a nudge starts the swing.
        let direction = if x.beta_dot.abs() < 1e-3 { 1.0 } else { direction };
        let pump =
            (c.swing_up_gain * (c.swing_up_energy * self.gs - e) * direction).clamp(-c.swing_up_acceleration, c.swing_up_acceleration);
        let a = pump - c.swing_up_arm_gains[0] * x.alpha - c.swing_up_arm_gains[1] * x.alpha_dot;
        let volts = (self.j0 * a + self.back_emf_damping * x.alpha_dot) / self.torque_per_volt;
        volts.clamp(-c.swing_up_voltage, c.swing_up_voltage)
    }

    /// The drop's brake: the energy law run backwards toward hanging at rest (E_b = −2 gS),
    /// a = −sat(μ_d (E − E_b) sign(β̇ cos β)), with a PD bringing the arm to rest at its nearest
    /// whole turn; the voltage from the motor model as in the swing-up. Gains of 0 leave the
    /// motor off, and the pendulum comes to rest by its own friction (`config/ablations/`).
    fn brake(&self, x: &ResetInput) -> f64 {
        let c = &self.cfg;
        if c.drop_damping_gain == 0.0 && c.drop_arm_gains == [0.0, 0.0] {
            return 0.0;
        }
        let arm = wrap(x.alpha);
        // The pendulum's energy is braked once the arm is near its turn and slow; until then the
        // arm alone (a spinning arm is stopped first, and never pushed on).
        let damp = if arm.abs() < 45.0 * DEG && x.alpha_dot.abs() < 2.0 {
            let excess = self.energy(x.beta, x.beta_dot) + 2.0 * self.gs;
            let direction = (x.beta_dot * x.beta.cos()).signum();
            (-c.drop_damping_gain * excess * direction).clamp(-c.drop_acceleration, c.drop_acceleration)
        } else {
            0.0
        };
        let a = damp - c.drop_arm_gains[0] * arm - c.drop_arm_gains[1] * x.alpha_dot;
        let volts = (self.j0 * a + self.back_emf_damping * x.alpha_dot) / self.torque_per_volt;
        volts.clamp(-c.swing_up_voltage, c.swing_up_voltage)
    }

    /// The balance controller u = θ·x plus integral action on α (Coulomb friction would otherwise
    /// leave the arm off centre); θ is the catch's law, soft on the arm, until the pendulum is near
    /// upright and slow, then the balance's.
    fn balance(&mut self, x: &ResetInput) -> f64 {
        let c = &self.cfg;
        // The arm's error is capped: a pendulum caught with the arm far out is walked back to the
        // centre at the cap's pace instead of being thrown there (and past the arm limit).
        let cap = c.balance_arm_error_limit_deg * DEG;
        let alpha = x.alpha.clamp(-cap, cap);
        self.integral = (self.integral + alpha * self.ts).clamp(-1.0, 1.0);
        if self.catching && x.beta.abs() < c.catch_hand_over_deg * DEG && x.beta_dot.abs() < c.catch_hand_over_speed_deg_s * DEG {
            self.catching = false;
        }
        let g = if self.catching { self.catch_gains } else { self.balance_gains };
        let u = g[0] * alpha + g[1] * x.beta + g[2] * x.alpha_dot + g[3] * x.beta_dot + c.balance_arm_integral * self.integral;
        u.clamp(-c.balance_voltage, c.balance_voltage)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BridgeConfig;
    use crate::convert::{Conversion, VelocityWindow};
    use furuta_controller::VelocityEstimator;
    use furuta_plant::{Plant, PlantConfig};

    /// The reset on the simulated twin (quantised encoders, friction, latency) from `state`: the
    /// attempt, its time, and the largest |α| where the bridge checks its arm limit (not in the drop).
    fn run_from(state: [f64; 4], profile: &str) -> (Reset, f64, f64) {
        run_with(state, profile, &BridgeConfig::default())
    }

    fn run_with(state: [f64; 4], profile: &str, bcfg: &BridgeConfig) -> (Reset, f64, f64) {
        run_in(state, profile, "standard", 1, bcfg)
    }

    /// As the bridge runs it: the reset's model carries the scenario's mass, the twin has it taped on.
    fn run_in(state: [f64; 4], profile: &str, scenario: &str, seed: u64, bcfg: &BridgeConfig) -> (Reset, f64, f64) {
        let pcfg = PlantConfig::default();
        let sc = pcfg.scenario(scenario).unwrap();
        let mass = (sc.added_mass, sc.added_mass_beyond_tip);
        let model = ResetModel::new(&bcfg.reset, &pcfg.model.coefficients(), pcfg.model.lp, mass, pcfg.sample_time()).unwrap();
        run_on(state, profile, scenario, seed, bcfg, &model)
    }

    /// The twin (with the scenario's mass) reset with a given model.
    fn run_model(state: [f64; 4], scenario: &str, bcfg: &BridgeConfig, model: &ResetModel) -> (Reset, f64, f64) {
        run_on(state, "twin", scenario, 1, bcfg, model)
    }

    fn run_on(state: [f64; 4], profile: &str, scenario: &str, seed: u64, bcfg: &BridgeConfig, model: &ResetModel) -> (Reset, f64, f64) {
        let pcfg = PlantConfig::default();
        let ts = pcfg.sample_time();
        let mut plant = Plant::new(&pcfg, profile, scenario, seed, state).unwrap();
        let boxed = [2.0 * DEG, 2.0 * DEG, 5.0 * DEG, 5.0 * DEG];
        let mut reset = Reset::new(&bcfg.reset, ts, model, boxed);
        let conv = Conversion::new(bcfg, pcfg.encoder_counts_per_rev);
        let mut filter = VelocityEstimator::new((-50.0 * ts).exp(), ts);
        let mut window = VelocityWindow::new(bcfg.reset.velocity_window as usize, ts);
        let mut max_arm: f64 = 0.0;
        for _ in 0..(45.0 / ts) as usize {
            let m = plant.measure();
            // As the bridge sees it: through counts and back.
            let counts = conv.counts_of(m.alpha, m.beta);
            let (alpha, beta_cont) = conv.angles(counts);
            let v = filter.update([alpha, beta_cont]);
            let w = window.update([alpha, beta_cont]);
            let x =
                ResetInput { alpha, beta: wrap(beta_cont), alpha_dot: v[0], beta_dot: v[1], alpha_dot_window: w[0], beta_dot_window: w[1] };
            // As the bridge checks its arm limit: in every phase but the drop.
            if reset.phase() != Phase::Drop {
                max_arm = max_arm.max(alpha.abs());
            }
            let u = reset.step(&x);
            if reset.phase() == Phase::Ready || reset.failed().is_some() {
                break;
            }
            plant.step(u).unwrap();
        }
        let t = reset.elapsed();
        (reset, t, max_arm)
    }

    #[test]
    fn swings_up_catches_and_settles_the_twin_from_hanging() {
        let (reset, t, max_arm) = run_from([0.0, std::f64::consts::PI, 0.0, 0.0], "twin");
        assert_eq!(reset.failed(), None);
        assert_eq!(reset.phase(), Phase::Ready, "after {t:.1} s");
        assert!(max_arm < 120.0 * DEG, "arm travelled {:.0} deg", max_arm / DEG);
        assert!(reset.phase_samples[1] > 0, "it swung up");
    }

    #[test]
    fn a_balanced_pendulum_is_caught_without_dropping_it() {
        let (reset, t, _) = run_from([0.05, 0.03, 0.0, 0.0], "nominal");
        assert_eq!(reset.phase(), Phase::Ready, "after {t:.1} s");
        assert_eq!(reset.phase_samples[1], 0, "no swing-up needed");
    }

    /// An episode that ends balanced with the arm far out and running outward (a candidate that
    /// holds the pendulum but lets the arm drift): caught there, the balance takes the arm past the
    /// bridge's 120° limit; let fall, the drop brakes the arm home and the reset gets there.
    #[test]
    fn a_pendulum_left_upright_with_the_arm_far_out_is_let_fall_not_caught_there() {
        let far_out = [100.0 * DEG, 0.03, 200.0 * DEG, 0.0];
        let (reset, t, max_arm) = run_from(far_out, "twin");
        assert_eq!((reset.phase(), reset.failed()), (Phase::Ready, None), "after {t:.1} s");
        assert!(reset.phase_samples[0] > 0 && reset.phase_samples[1] > 0, "dropped, then swung up: {:?}", reset.phase_samples);
        assert!(max_arm < 120.0 * DEG, "arm travelled {:.0} deg", max_arm / DEG);
        // Caught at once (no gate), the same start takes the arm past the limit.
        let mut ungated = BridgeConfig::default();
        ungated.reset.catch_at_once_arm_deg = 1000.0;
        let (_, _, max_arm) = run_with(far_out, "twin", &ungated);
        assert!(max_arm > 120.0 * DEG, "arm travelled {:.0} deg", max_arm / DEG);
    }

    /// With Table II's masses at the tip the reset still swings the twin up from hanging and holds
    /// it in the box, the arm inside the bridge's limit: its model (energy, catch and balance LQR)
    /// carries the mass. With the bare pendulum's model the 9 g twin is not brought there.
    #[test]
    fn the_twin_with_a_mass_taped_on_is_swung_up_and_settled_with_the_mass_in_the_model() {
        let hanging = [0.0, std::f64::consts::PI, 0.0, 0.0];
        for scenario in ["mass_2g", "mass_5g", "mass_9g", "mass_10g_long"] {
            let (reset, t, max_arm) = run_in(hanging, "twin", scenario, 1, &BridgeConfig::default());
            assert_eq!((reset.phase(), reset.failed()), (Phase::Ready, None), "{scenario}: after {t:.1} s");
            assert!(max_arm < 120.0 * DEG, "{scenario}: arm travelled {:.0} deg", max_arm / DEG);
        }
        let bcfg = BridgeConfig::default();
        let pcfg = PlantConfig::default();
        let bare = ResetModel::new(&bcfg.reset, &pcfg.model.coefficients(), pcfg.model.lp, (0.0, 0.0), pcfg.sample_time()).unwrap();
        let heavy = ResetModel::new(&bcfg.reset, &pcfg.model.coefficients(), pcfg.model.lp, (0.005, 0.0), pcfg.sample_time()).unwrap();
        // 5 g at the tip: J2 and gS grow by m·lp² and g·m·lp (the model's own point-mass formula is
        // tested in furuta-plant); the bare model's balance law is the shipped LQR.
        assert!((heavy.k.gs - bare.k.gs - 9.81 * 0.005 * pcfg.model.lp).abs() < 1e-3 * bare.k.gs);
        assert!((heavy.k.j2 - bare.k.j2 - 0.005 * pcfg.model.lp * pcfg.model.lp).abs() < 1e-9);
        for (got, want) in bare.balance_gains.iter().zip([6.8271, -46.9111, 2.5836, -3.3159]) {
            assert!((got - want).abs() < 1e-3, "{:?}", bare.balance_gains);
        }
        // With the bare model 9 g is not brought up inside the arm limit, and 5 g takes most of
        // the attempt's 40 s (simulated time: deterministic).
        let (reset, t, max_arm) = run_model(hanging, "mass_9g", &bcfg, &bare);
        assert!(reset.phase() != Phase::Ready || max_arm > 120.0 * DEG, "the bare model got 9 g there in {t:.1} s");
        let (_, bare_5g, _) = run_model(hanging, "mass_5g", &bcfg, &bare);
        let (_, with_5g, _) = run_model(hanging, "mass_5g", &bcfg, &heavy);
        assert!(with_5g < bare_5g / 2.0, "5 g: {with_5g:.1} s with the mass in the model, {bare_5g:.1} s without");
    }

    #[test]
    fn energy_is_zero_upright_and_minus_two_gs_hanging() {
        let k = furuta_plant::Coefficients { j2: 1e-4, gs: 0.015, ..PlantConfig::default().model.coefficients() };
        let model = ResetModel { k, mass: (0.0, 0.0), catch_gains: [0.0; 4], balance_gains: [0.0; 4] };
        let r = Reset::new(&BridgeConfig::default().reset, 0.002, &model, [0.0; 4]);
        assert_eq!(r.energy(0.0, 0.0), 0.0);
        assert!((r.energy(std::f64::consts::PI, 0.0) + 0.03).abs() < 1e-12);
        assert!((wrap(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-15);
    }

    #[test]
    fn an_attempt_that_never_gets_there_fails_with_a_reason() {
        let mut cfg = BridgeConfig::default().reset;
        cfg.attempt_timeout = 0.1;
        let model =
            ResetModel { k: PlantConfig::default().model.coefficients(), mass: (0.0, 0.0), catch_gains: [0.0; 4], balance_gains: [0.0; 4] };
        let mut r = Reset::new(&cfg, 0.002, &model, [0.0; 4]);
        let x = ResetInput { beta: 1.0, beta_dot: 3.0, ..Default::default() };
        for _ in 0..100 {
            r.step(&x);
        }
        assert!(r.failed().unwrap().contains("not in the initial-state box"), "{:?}", r.failed());
    }
}
