//! The simulated Qube: model + profile + scenario, RK4 with a zero-order hold, sensors, noise, safety.

use std::collections::VecDeque;

use crate::sensors::{Encoder, ScenarioNoise};
use crate::{Coefficients, Fault, PlantConfig, PlantError};

/// Angles as the encoders report them (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub alpha: f64,
    pub beta: f64,
}

/// The simulated plant. Pure: no clock, no transport; the caller calls `measure` then `step` each sample.
#[derive(Debug, Clone)]
pub struct Plant {
    coeffs: Coefficients,
    state: [f64; 4],
    ts: f64,
    substeps: u32,
    voltage_limit: f64,
    max_arm_angle: f64,
    max_arm_speed: f64,
    max_pendulum_speed: f64,
    encoders: [Encoder; 2],
    /// Commands not yet applied (the whole samples of the I/O latency); empty without latency.
    pending: VecDeque<f64>,
    /// The rest of the latency (0 ≤ f < 1 samples): over the first f·Ts of a sample the motor still
    /// sees the previous sample's voltage.
    latency_fraction: f64,
    applied: f64,
    noise: ScenarioNoise,
    steps: u64,
    non_finite_commands: u64,
    fault: Option<(u64, Fault)>,
    last_measurement: Option<Measurement>,
}

impl Plant {
    /// profile: "nominal" (drawn from `cfg.spread` when one is selected, by `seed`) | "twin";
    /// scenario: a key of `cfg.scenarios`, or keys joined by `+`.
    pub fn new(cfg: &PlantConfig, profile: &str, scenario: &str, seed: u64, initial_state: [f64; 4]) -> Result<Plant, PlantError> {
        cfg.validate()?;
        let sc = &cfg.scenario(scenario)?;
        let (mut coeffs, latency, offsets, lp) = match (profile, cfg.selected_spread()?) {
            ("nominal", None) => (cfg.model.coefficients(), 0.0, [0, 0], cfg.model.lp),
            ("nominal", Some(spread)) => {
                let drawn = spread.draw(&cfg.model, seed);
                let mut coeffs = drawn.model.coefficients();
                coeffs.j0 += drawn.extra_arm_inertia;
                coeffs.coulomb_torque = drawn.coulomb_friction;
                coeffs.coulomb_width = cfg.twin.coulomb_width;
                (coeffs, drawn.latency_samples, drawn.encoder_offset_counts, drawn.model.lp)
            }
            ("twin", _) => {
                let t = &cfg.twin;
                let mut coeffs = cfg.model.coefficients();
                coeffs.dr = t.dr;
                coeffs.dp = t.dp;
                coeffs.j0 += t.extra_arm_inertia;
                coeffs.coulomb_torque = t.coulomb_friction;
                coeffs.coulomb_width = t.coulomb_width;
                (coeffs, f64::from(t.latency_samples), t.encoder_offset_counts, cfg.model.lp)
            }
            (other, _) => {
                return Err(PlantError::UnknownProfile { name: other.to_string() });
            }
        };
        if sc.added_mass > 0.0 {
            coeffs = coeffs.with_point_mass(sc.added_mass, lp + sc.added_mass_beyond_tip);
        }
        let (whole_latency, latency_fraction) = (latency.floor() as usize, latency.fract());
        let plant = Plant {
            coeffs,
            state: initial_state,
            ts: cfg.sample_time(),
            substeps: cfg.substeps,
            voltage_limit: cfg.voltage_limit,
            max_arm_angle: cfg.max_arm_angle,
            max_arm_speed: cfg.max_arm_speed,
            max_pendulum_speed: cfg.max_pendulum_speed,
            encoders: [
                Encoder::new(cfg.encoder_counts_per_rev, i64::from(offsets[0])),
                Encoder::new(cfg.encoder_counts_per_rev, i64::from(offsets[1])),
            ],
            // Capacity latency: `step` pops before it pushes, so it never reallocates.
            pending: std::iter::repeat_n(0.0, whole_latency).collect(),
            latency_fraction,
            applied: 0.0,
            noise: ScenarioNoise::new(sc, seed),
            steps: 0,
            non_finite_commands: 0,
            fault: None,
            last_measurement: None,
        };
        if let Some(fault) = plant.check(&initial_state) {
            return Err(PlantError::InvalidInitialState { state: initial_state, fault });
        }
        Ok(plant)
    }

    /// Angles as the encoders report them: quantised, offset, with count noise in the encoder scenario.
    /// A faulted plant keeps reporting its last measurement.
    pub fn measure(&mut self) -> Measurement {
        if let (Some(_), Some(m)) = (self.fault, self.last_measurement) {
            return m;
        }
        let mut read = |i: usize, angle: f64| {
            let counts = self.encoders[i].counts(angle) + self.noise.encoder_counts();
            self.encoders[i].angle(counts)
        };
        let m = Measurement { alpha: read(0, self.state[0]), beta: read(1, self.state[1]) };
        self.last_measurement = Some(m);
        m
    }

    /// Advances one sample Ts holding the voltage. The applied voltage is the command after latency,
    /// plus motor noise, clipped to ±voltage_limit. A non-finite command counts as 0 V and is counted
    /// (`non_finite_commands`). On a non-finite or diverging state the plant keeps its last finite
    /// state, faults, and returns `Diverged`; every later step returns `Faulted`.
    pub fn step(&mut self, command_voltage: f64) -> Result<(), PlantError> {
        if let Some((step, fault)) = self.fault {
            return Err(PlantError::Faulted { step, fault });
        }
        let command = if command_voltage.is_finite() {
            command_voltage
        } else {
            self.non_finite_commands += 1;
            0.0
        };
        let delayed = match self.pending.pop_front() {
            Some(old) => {
                self.pending.push_back(command);
                old
            }
            None => command,
        };
        let v = self.noise.voltage(delayed).clamp(-self.voltage_limit, self.voltage_limit);
        let previous = self.applied;
        self.applied = v;

        let mut x = self.state;
        if self.latency_fraction == 0.0 {
            let dt = self.ts / f64::from(self.substeps);
            for _ in 0..self.substeps {
                x = self.coeffs.rk4_step(&x, v, dt);
            }
        } else {
            // Two zero-order holds: the previous voltage for f·Ts, then this one; each part in
            // steps no longer than Ts / substeps.
            for (voltage, span) in [(previous, self.latency_fraction), (v, 1.0 - self.latency_fraction)] {
                let n = (span * f64::from(self.substeps)).ceil().max(1.0);
                let dt = span * self.ts / n;
                for _ in 0..n as u32 {
                    x = self.coeffs.rk4_step(&x, voltage, dt);
                }
            }
        }
        self.steps += 1;
        if let Some(fault) = self.check(&x) {
            self.fault = Some((self.steps, fault));
            return Err(PlantError::Diverged { step: self.steps, fault });
        }
        self.state = x;
        Ok(())
    }

    /// The true state [α, β, α̇, β̇] (always finite).
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Takes the arm's whole turns off α, leaving it in [−π, π], and returns how many: the
    /// dynamics do not depend on α (only on its rate), so nothing else changes. For an arm that
    /// turns freely over many episodes: the caller counts the turns on, as an encoder does, and
    /// `max_arm_angle` then bounds one excursion rather than the winding.
    pub fn take_arm_turns(&mut self) -> i64 {
        let turns = (self.state[0] / std::f64::consts::TAU).round();
        self.state[0] -= turns * std::f64::consts::TAU;
        if let Some(m) = &mut self.last_measurement {
            m.alpha -= turns * std::f64::consts::TAU;
        }
        turns as i64
    }

    /// The voltage applied over the last step (after latency, noise and saturation).
    pub fn applied_voltage(&self) -> f64 {
        self.applied
    }

    /// Ts (s).
    pub fn sample_time(&self) -> f64 {
        self.ts
    }

    /// Steps taken so far (including a faulting one).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// How many non-finite commands were replaced by 0 V.
    pub fn non_finite_commands(&self) -> u64 {
        self.non_finite_commands
    }

    /// The fault and the step it happened at, if the plant has faulted.
    pub fn fault(&self) -> Option<(u64, Fault)> {
        self.fault
    }

    /// The coefficients in use (profile and scenario applied), e.g. for linearising this very plant.
    pub fn coefficients(&self) -> &Coefficients {
        &self.coeffs
    }

    fn check(&self, x: &[f64; 4]) -> Option<Fault> {
        if x.iter().any(|v| !v.is_finite()) {
            return Some(Fault::NonFiniteState);
        }
        if x[0].abs() > self.max_arm_angle {
            return Some(Fault::ArmAngle { value: x[0].abs(), limit: self.max_arm_angle });
        }
        if x[2].abs() > self.max_arm_speed {
            return Some(Fault::ArmSpeed { value: x[2].abs(), limit: self.max_arm_speed });
        }
        if x[3].abs() > self.max_pendulum_speed {
            return Some(Fault::PendulumSpeed { value: x[3].abs(), limit: self.max_pendulum_speed });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(profile: &str, scenario: &str, x0: [f64; 4]) -> Plant {
        Plant::new(&PlantConfig::default(), profile, scenario, 42, x0).unwrap()
    }

    #[test]
    fn step_matches_a_fine_integration_of_the_held_voltage() {
        // The default 2 substeps of 1 ms against 400 of 5 µs: the zero-order hold over 2 ms is the same
        // input, and RK4's global error (∝ h⁴) stays below 1e-7 over 0.1 s (it is ~1e-8 here).
        let x0 = [0.1, 0.05, 0.5, -1.0];
        let mut p = plant("nominal", "standard", x0);
        let c = *p.coefficients();
        let mut fine = x0;
        for k in 0..50 {
            let v = 3.0 * (k as f64 * 0.1).sin();
            p.step(v).unwrap();
            for _ in 0..400 {
                fine = c.rk4_step(&fine, v, 0.002 / 400.0);
            }
        }
        for i in 0..4 {
            assert!((p.state()[i] - fine[i]).abs() < 1e-7, "state {:?} vs {fine:?}", p.state());
        }
    }

    /// A spread whose every range is one point: the twin's values, or the nominal model without
    /// damping or friction, with the given latency, so that a spread plant can be compared with a
    /// fixed one or with an analytic value.
    fn point_spread(cfg: &PlantConfig, twin_like: bool, latency: f64) -> crate::Spread {
        let mut s = crate::Spread::public();
        let t = &cfg.twin;
        let (dr, dp, friction, inertia, offset) =
            if twin_like { (t.dr, t.dp, t.coulomb_friction, t.extra_arm_inertia, 1.0) } else { (1e-300, 1e-300, 1e-300, 0.0, 0.0) };
        for (r, v) in [(&mut s.dr, dr), (&mut s.dp, dp), (&mut s.coulomb_friction, friction), (&mut s.extra_arm_inertia, inertia)] {
            r.range = [v, v];
        }
        for r in [&mut s.rm, &mut s.km, &mut s.mr, &mut s.lr, &mut s.mp, &mut s.lp] {
            r.range = [1.0, 1.0];
        }
        s.latency_samples.range = [latency, latency];
        s.encoder_offset_counts.range = [offset, offset];
        s
    }

    fn with_spread(spread: crate::Spread) -> PlantConfig {
        let mut cfg = PlantConfig::default();
        cfg.spreads.insert("point".into(), spread);
        cfg.spread = "point".into();
        cfg
    }

    #[test]
    fn a_point_spread_at_the_twins_values_runs_as_the_twin() {
        // Two code paths, one plant: the spread's draws (log-uniform of a point, a whole latency of
        // 1.0, offsets of 1 count) against the twin profile. exp(ln x) may differ from x by an ulp.
        let cfg = PlantConfig::default();
        let spread_cfg = with_spread(point_spread(&cfg, true, 1.0));
        let x0 = [0.05, 0.1, 0.0, 0.0];
        let mut a = Plant::new(&spread_cfg, "nominal", "motor_noise", 9, x0).unwrap();
        let mut b = Plant::new(&cfg, "twin", "motor_noise", 9, x0).unwrap();
        for k in 0..300 {
            let (ma, mb) = (a.measure(), b.measure());
            assert_eq!(ma, mb, "measurements at step {k}");
            let u = -2.0 * ma.alpha + 30.0 * ma.beta;
            a.step(u).unwrap();
            b.step(u).unwrap();
            for i in 0..4 {
                assert!((a.state()[i] - b.state()[i]).abs() < 1e-9, "step {k}: {:?} vs {:?}", a.state(), b.state());
            }
        }
    }

    #[test]
    fn the_twin_takes_no_spread_and_the_nominal_model_draws_per_seed() {
        let cfg = with_spread(crate::Spread::public());
        let twin = |seed| *Plant::new(&cfg, "twin", "standard", seed, [0.0; 4]).unwrap().coefficients();
        assert_eq!(twin(1), *plant("twin", "standard", [0.0; 4]).coefficients());
        assert_eq!(twin(1), twin(2));
        let nominal = |seed| *Plant::new(&cfg, "nominal", "standard", seed, [0.0; 4]).unwrap().coefficients();
        assert_eq!(nominal(1), nominal(1));
        assert_ne!(nominal(1), nominal(2));
        let drawn = crate::Spread::public().draw(&cfg.model, 1);
        assert_eq!(nominal(1).dr, drawn.model.dr);
        assert_eq!(nominal(1).coulomb_torque, drawn.coulomb_friction);
    }

    #[test]
    fn a_fraction_of_a_sample_of_latency_delays_the_step_by_that_fraction() {
        // From rest upright, a step of V at sample 0 reaches the motor (1 − f)·Ts into the sample
        // with latency f. Over one 2 ms sample the arm's speed is, to first order in Ts,
        // α̇ = (J2 / det M)·(kt/Rm)·V·(1 − f)·Ts (the accelerations are constant while the state
        // has barely moved); the back-EMF (0.1 % over a sample) and the pendulum's motion enter at
        // second order.
        let cfg = PlantConfig::default();
        let c = cfg.model.coefficients();
        let accel = c.j2 / (c.j0 * c.j2 - c.h * c.h) * c.torque_per_volt * 5.0;
        for f in [0.0, 0.25, 0.5, 0.9] {
            let mut p = Plant::new(&with_spread(point_spread(&cfg, false, f)), "nominal", "standard", 0, [0.0; 4]).unwrap();
            p.step(5.0).unwrap();
            let expected = accel * (1.0 - f) * 0.002;
            let got = p.state()[2];
            assert!((got - expected).abs() < 0.005 * expected, "f = {f}: alpha_dot {got}, first-order {expected}");
            // A sample later the whole step is in: the speed gained over the second sample is the full
            // one (within 2 %: by now the back-EMF and the pendulum act).
            p.step(5.0).unwrap();
            assert!((p.state()[2] - got - accel * 0.002).abs() < 0.02 * accel * 0.002, "f = {f}: second sample");
        }
        // The fraction's two holds sum to the one of a sample without latency when both voltages agree.
        let mut a = Plant::new(&with_spread(point_spread(&cfg, false, 0.4)), "nominal", "standard", 0, [0.0, 0.3, 0.0, 0.0]).unwrap();
        let mut b = Plant::new(&with_spread(point_spread(&cfg, false, 0.0)), "nominal", "standard", 0, [0.0, 0.3, 0.0, 0.0]).unwrap();
        a.step(0.0).unwrap();
        b.step(0.0).unwrap();
        for i in 0..4 {
            assert!((a.state()[i] - b.state()[i]).abs() < 1e-9, "{:?} vs {:?}", a.state(), b.state());
        }
    }

    #[test]
    fn an_unknown_spread_is_named() {
        let cfg = PlantConfig { spread: "pubilc".into(), ..PlantConfig::default() };
        let err = Plant::new(&cfg, "nominal", "standard", 0, [0.0; 4]).unwrap_err().to_string();
        assert!(err.contains("pubilc") && err.contains("public"), "{err}");
    }

    #[test]
    fn voltage_is_saturated() {
        let mut p = plant("nominal", "standard", [0.0, std::f64::consts::PI, 0.0, 0.0]);
        p.step(50.0).unwrap();
        assert_eq!(p.applied_voltage(), 10.0);
        p.step(-50.0).unwrap();
        assert_eq!(p.applied_voltage(), -10.0);
    }

    #[test]
    fn twin_applies_the_previous_command() {
        let mut p = plant("twin", "standard", [0.0, std::f64::consts::PI, 0.0, 0.0]);
        let commands = [1.0, -2.0, 3.0, 0.5];
        let mut applied = vec![];
        for c in commands {
            p.step(c).unwrap();
            applied.push(p.applied_voltage());
        }
        assert_eq!(applied, vec![0.0, 1.0, -2.0, 3.0]);
    }

    #[test]
    fn twin_coefficients_and_friction() {
        let cfg = PlantConfig::default();
        let nominal = cfg.model.coefficients();
        let twin = *plant("twin", "standard", [0.0; 4]).coefficients();
        assert_eq!(twin.dr, 5e-6);
        assert_eq!(twin.dp, 1e-6);
        assert!((twin.j0 - nominal.j0 - 4.6e-6).abs() < 1e-18);
        // Friction at α̇ = 1 rad/s (tanh(100) = 1): the generalised force drops by F on the arm, so the
        // accelerations drop by M⁻¹ [F, 0] = [J2, h]·F / det M at β = 0.
        let mut no_friction = twin;
        no_friction.coulomb_torque = 0.0;
        let x = [0.0, 0.0, 1.0, 0.0];
        let (a, b) = (twin.derivative(&x, 0.0), no_friction.derivative(&x, 0.0));
        let det = twin.j0 * twin.j2 - twin.h * twin.h;
        let f = cfg.twin.coulomb_friction;
        assert!((b[2] - a[2] - f * twin.j2 / det).abs() < 1e-9);
        assert!((b[3] - a[3] - f * twin.h / det).abs() < 1e-9);
    }

    #[test]
    fn encoders_report_quantised_angles_with_the_twin_offset() {
        let res = std::f64::consts::TAU / 2048.0;
        let mut p = plant("nominal", "standard", [10.4 * res, -3.6 * res, 0.0, 0.0]);
        assert_eq!(p.measure(), Measurement { alpha: 10.0 * res, beta: -4.0 * res });
        let mut t = plant("twin", "standard", [10.4 * res, -3.6 * res, 0.0, 0.0]);
        assert_eq!(t.measure(), Measurement { alpha: 11.0 * res, beta: -3.0 * res });
    }

    #[test]
    fn motor_noise_has_the_configured_std() {
        // Hanging pendulum, 0 V commanded: the applied voltage is the noise itself.
        let mut p = plant("nominal", "motor_noise", [0.0, std::f64::consts::PI, 0.0, 0.0]);
        let n = 20_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            p.step(0.0).unwrap();
            s1 += p.applied_voltage();
            s2 += p.applied_voltage().powi(2);
        }
        let mean = s1 / n as f64;
        let std = (s2 / n as f64 - mean * mean).sqrt();
        // Std of the sample std ≈ σ/√(2n) = 0.0025; of the mean σ/√n = 0.0035.
        assert!((std - 0.5).abs() < 0.0125, "std {std}");
        assert!(mean.abs() < 0.0175, "mean {mean}");
    }

    #[test]
    fn encoder_noise_scenario_moves_readings_by_whole_counts() {
        let res = std::f64::consts::TAU / 2048.0;
        let mut p = plant("nominal", "encoder_noise", [0.0, 0.0, 0.0, 0.0]);
        let mut zeros = 0;
        for _ in 0..2000 {
            let m = p.measure();
            for a in [m.alpha, m.beta] {
                let k = a / res;
                assert!((k - k.round()).abs() < 1e-9 && k.abs() <= 4.0 + 1e-9, "{k}");
                zeros += usize::from(k.round() == 0.0);
            }
        }
        // p(0) = 0.6 over 4000 readings: 2400 ± 31.
        assert!((2250..2550).contains(&zeros), "{zeros}");
    }

    #[test]
    fn same_seed_same_run_other_seed_other_noise() {
        let cfg = PlantConfig::default();
        let run = |seed| {
            let mut p = Plant::new(&cfg, "nominal", "motor_noise", seed, [0.0, 0.02, 0.0, 0.0]).unwrap();
            for _ in 0..100 {
                p.step(0.0).unwrap();
            }
            p.state()
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    #[test]
    fn unknown_scenario_and_profile_are_named() {
        let cfg = PlantConfig::default();
        let err = Plant::new(&cfg, "nominal", "mass_3g", 0, [0.0; 4]).unwrap_err().to_string();
        assert!(err.contains("mass_3g") && err.contains("mass_10g_long") && err.contains("standard"), "{err}");
        let err = Plant::new(&cfg, "real", "standard", 0, [0.0; 4]).unwrap_err().to_string();
        assert!(err.contains("real") && err.contains("twin"), "{err}");
    }

    #[test]
    fn added_mass_scenario_changes_the_dynamics() {
        let cfg = PlantConfig::default();
        let p = plant("nominal", "mass_10g_long", [0.0; 4]);
        let expected = cfg.model.coefficients().with_point_mass(0.010, cfg.model.lp + 0.08);
        assert_eq!(*p.coefficients(), expected);
    }

    #[test]
    fn non_finite_command_is_zero_volts_and_counted() {
        let x0 = [0.0, 0.1, 0.0, 0.0];
        let mut a = plant("nominal", "standard", x0);
        let mut b = plant("nominal", "standard", x0);
        a.step(f64::NAN).unwrap();
        a.step(f64::INFINITY).unwrap();
        b.step(0.0).unwrap();
        b.step(0.0).unwrap();
        assert_eq!(a.applied_voltage(), 0.0);
        assert_eq!(a.non_finite_commands(), 2);
        assert_eq!(a.state(), b.state());
    }

    #[test]
    fn divergence_faults_and_freezes_the_plant() {
        let cfg = PlantConfig { max_arm_speed: 5.0, ..PlantConfig::default() };
        let mut p = Plant::new(&cfg, "nominal", "standard", 0, [0.0, std::f64::consts::PI, 0.0, 0.0]).unwrap();
        let mut result = Ok(());
        for _ in 0..1000 {
            result = p.step(10.0);
            if result.is_err() {
                break;
            }
        }
        let Err(PlantError::Diverged { step, fault: Fault::ArmSpeed { value, limit } }) = result else {
            panic!("expected an arm-speed divergence, got {result:?}");
        };
        assert!(value > 5.0 && limit == 5.0);
        assert_eq!(p.fault().map(|f| f.0), Some(step));
        let frozen = p.state();
        assert!(frozen[2].abs() <= 5.0, "kept the last state within the bounds");
        let m = p.measure();
        assert!(matches!(p.step(0.0), Err(PlantError::Faulted { .. })));
        assert_eq!(p.state(), frozen);
        assert_eq!(p.measure(), m);
    }

    #[test]
    fn non_finite_state_is_caught_and_no_nan_leaves() {
        let mut cfg = PlantConfig::default();
        cfg.model.kt = 1e306; // τ/J0 overflows to inf within one step
        let mut p = Plant::new(&cfg, "nominal", "standard", 0, [0.0; 4]).unwrap();
        let before = p.measure();
        let err = p.step(10.0).unwrap_err();
        assert!(matches!(err, PlantError::Diverged { fault: Fault::NonFiniteState, .. }), "{err}");
        assert!(p.state().iter().all(|v| v.is_finite()));
        assert_eq!(p.measure(), before);
    }

    #[test]
    fn bad_initial_state_is_rejected() {
        let cfg = PlantConfig::default();
        let err = Plant::new(&cfg, "nominal", "standard", 0, [0.0, f64::NAN, 0.0, 0.0]).unwrap_err();
        assert!(matches!(err, PlantError::InvalidInitialState { fault: Fault::NonFiniteState, .. }));
        let err = Plant::new(&cfg, "nominal", "standard", 0, [0.0, 0.0, 0.0, 500.0]).unwrap_err();
        assert!(matches!(err, PlantError::InvalidInitialState { fault: Fault::PendulumSpeed { .. }, .. }));
    }

    #[test]
    #[ignore = "timing, run by hand: cargo test --release -p furuta-plant -- --ignored --nocapture"]
    fn step_timing() {
        // Best of 5 runs of 2500 steps (one 5 s episode), to see past other load on the machine.
        for (profile, scenario) in [("nominal", "standard"), ("twin", "standard"), ("twin", "motor_noise")] {
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let mut p = plant(profile, scenario, [0.0, std::f64::consts::PI, 0.0, 0.0]);
                let t0 = std::time::Instant::now();
                for k in 0..2500 {
                    let m = p.measure();
                    let u = 2.0 * (0.01 * k as f64).sin() - 0.1 * m.alpha;
                    p.step(u).unwrap();
                }
                best = best.min(t0.elapsed().as_secs_f64() / 2500.0);
            }
            println!("{profile}/{scenario}: {:.3} µs per measure + step", best * 1e6);
        }
    }
}
