use crate::{ControllerConfig, ControllerError, DelayLine, VelocityEstimator};

/// One episode's control law: `u_k = clip(κ · θ · x̂_k, ±limit)`.
#[derive(Debug, Clone)]
pub struct StateFeedback {
    gains: [f64; 4],
    kappa: f64,
    limit: f64,
    delay: DelayLine,
    velocity: VelocityEstimator,
    estimate: [f64; 4],
    faulted: bool,
}

impl StateFeedback {
    /// Checks the request against `cfg` and builds the law with empty filter and delay line.
    pub fn new(cfg: &ControllerConfig, gains: [f64; 4], kappa: f64, delay_steps: u32) -> Result<Self, ControllerError> {
        cfg.validate()?;
        if let Some((index, &value)) = gains.iter().enumerate().find(|(_, g)| !g.is_finite()) {
            return Err(ControllerError::NonFiniteGain { index, value });
        }
        if !(kappa.is_finite() && kappa >= 0.0) {
            return Err(ControllerError::InvalidKappa(kappa));
        }
        if delay_steps > cfg.max_delay_steps {
            return Err(ControllerError::DelayTooLong { requested: delay_steps, max: cfg.max_delay_steps });
        }
        Ok(Self {
            gains,
            kappa,
            limit: cfg.voltage_limit,
            delay: DelayLine::new(delay_steps),
            velocity: VelocityEstimator::new(cfg.filter_coefficient(), cfg.sample_period()),
            estimate: [0.0; 4],
            faulted: false,
        })
    }

    /// The voltage for this step's measured angles (rad). A non-finite measurement (or product) latches
    /// a fault: 0 V from then on until `reset`, because the filter state can no longer be trusted and
    /// the episode is unjudgeable anyway.
    pub fn command(&mut self, alpha_measured: f64, beta_measured: f64) -> f64 {
        if self.faulted || !(alpha_measured.is_finite() && beta_measured.is_finite()) {
            self.faulted = true;
            return 0.0;
        }
        let [alpha, beta] = self.delay.push([alpha_measured, beta_measured]);
        let [alpha_dot, beta_dot] = self.velocity.update([alpha, beta]);
        self.estimate = [alpha, beta, alpha_dot, beta_dot];
        let u: f64 = self.kappa * self.gains.iter().zip(&self.estimate).map(|(g, x)| g * x).sum::<f64>();
        if !u.is_finite() {
            // Finite inputs can still overflow (inf − inf): never let NaN reach the motor.
            self.faulted = true;
            return 0.0;
        }
        u.clamp(-self.limit, self.limit)
    }

    /// The state estimate `[α_{k−d}, β_{k−d}, v_α, v_β]` used by the last command.
    pub fn estimate(&self) -> [f64; 4] {
        self.estimate
    }

    /// Whether a non-finite value was seen since the last reset.
    pub fn faulted(&self) -> bool {
        self.faulted
    }

    pub fn gains(&self) -> [f64; 4] {
        self.gains
    }

    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    pub fn delay_steps(&self) -> u32 {
        self.delay.delay_steps()
    }

    /// Clears filter, delay line and fault for a new episode with the same law.
    pub fn reset(&mut self) {
        self.delay.reset();
        self.velocity.reset();
        self.estimate = [0.0; 4];
        self.faulted = false;
    }
}

/// The controller node's state: without a valid episode configuration it commands 0 V.
#[derive(Debug, Clone, Default)]
pub enum Controller {
    #[default]
    Idle,
    Running(StateFeedback),
}

impl Controller {
    /// Starts a new episode's law. On a rejected request the controller goes Idle (0 V) rather than
    /// keeping the previous episode's gains running.
    pub fn configure(&mut self, cfg: &ControllerConfig, gains: [f64; 4], kappa: f64, delay_steps: u32) -> Result<(), ControllerError> {
        *self = Controller::Idle;
        *self = Controller::Running(StateFeedback::new(cfg, gains, kappa, delay_steps)?);
        Ok(())
    }

    /// Ends the episode: 0 V from now on.
    pub fn stop(&mut self) {
        *self = Controller::Idle;
    }

    /// The voltage to command: the law's output when running, 0 V when idle.
    pub fn command(&mut self, alpha_measured: f64, beta_measured: f64) -> f64 {
        match self {
            Controller::Idle => 0.0,
            Controller::Running(law) => law.command(alpha_measured, beta_measured),
        }
    }

    pub fn is_running(&self) -> bool {
        matches!(self, Controller::Running(_))
    }

    /// A fault of the running law (an idle controller has none).
    pub fn faulted(&self) -> bool {
        matches!(self, Controller::Running(law) if law.faulted())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ControllerConfig {
        ControllerConfig::default()
    }
    const TS: f64 = 0.002;

    #[test]
    fn constant_measurement_gives_the_proportional_law() {
        // At rest the velocity estimate is 0: u = κ(θ₀α + θ₁β) computed by hand.
        let mut law = StateFeedback::new(&cfg(), [2.0, -30.0, 1.0, 3.0], 0.5, 0).unwrap();
        for _ in 0..10 {
            let u = law.command(0.1, 0.02);
            assert!((u - 0.5 * (2.0 * 0.1 - 30.0 * 0.02)).abs() < 1e-15, "{u}");
        }
        assert_eq!(law.estimate(), [0.1, 0.02, 0.0, 0.0]);
    }

    #[test]
    fn delayed_ramp_drives_angle_and_velocity_terms() {
        // α_k = c·k·Ts, delay d: the law sees α_{max(k−d,0)}, whose filtered velocity is
        // c(1 − a^{max(k−d,0)}) (constant first sample repeated, then the ramp).
        let (c, d, kappa) = (0.5, 7u32, 1.3);
        let a = (-50.0 * TS).exp();
        let gains = [2.0, 0.0, 0.4, 0.0];
        let mut law = StateFeedback::new(&cfg(), gains, kappa, d).unwrap();
        for k in 0..200i32 {
            let u = law.command(c * k as f64 * TS, 0.0);
            let j = (k - d as i32).max(0);
            let alpha = c * j as f64 * TS;
            let v = c * (1.0 - a.powi(j));
            let expected = kappa * (gains[0] * alpha + gains[2] * v);
            assert!((u - expected).abs() < 1e-12, "k={k}: {u} vs {expected}");
            assert!((law.estimate()[0] - alpha).abs() < 1e-15);
        }
    }

    #[test]
    fn output_is_clipped_to_the_voltage_limit() {
        let mut law = StateFeedback::new(&cfg(), [0.0, 1000.0, 0.0, 0.0], 1.0, 0).unwrap();
        assert_eq!(law.command(0.0, 0.5), 10.0);
        assert_eq!(law.command(0.0, -0.5), -10.0);
        assert_eq!(law.command(0.0, 0.001), 1.0);
    }

    #[test]
    fn non_finite_measurement_gives_zero_volts_and_latches_a_fault() {
        let mut law = StateFeedback::new(&cfg(), [1.0, 1.0, 0.0, 0.0], 1.0, 0).unwrap();
        assert_eq!(law.command(0.2, 0.3), 0.5);
        assert!(!law.faulted());
        assert_eq!(law.command(f64::NAN, 0.3), 0.0);
        assert!(law.faulted());
        assert_eq!(law.command(0.2, 0.3), 0.0, "the fault holds until reset");
        law.reset();
        assert!(!law.faulted());
        assert_eq!(law.command(0.2, 0.3), 0.5);
        assert_eq!(law.command(0.2, f64::INFINITY), 0.0);
        assert!(law.faulted());
    }

    #[test]
    fn overflowing_product_faults_instead_of_emitting_nan() {
        // θ·x = 1e308·1e10 − 1e308·1e10 = inf − inf = NaN with finite inputs.
        let mut law = StateFeedback::new(&cfg(), [1e308, -1e308, 0.0, 0.0], 1.0, 0).unwrap();
        assert_eq!(law.command(1e10, 1e10), 0.0);
        assert!(law.faulted());
    }

    #[test]
    fn reset_restarts_filter_and_delay() {
        let mut law = StateFeedback::new(&cfg(), [0.0, 0.0, 1.0, 0.0], 1.0, 2).unwrap();
        for k in 0..20 {
            law.command(k as f64, 0.0);
        }
        assert!(law.estimate()[2] > 0.0);
        law.reset();
        // First sample after reset: delayed angle = that sample, velocity 0.
        assert_eq!(law.command(3.0, 1.0), 0.0);
        assert_eq!(law.estimate(), [3.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn new_rejects_bad_requests_with_clear_errors() {
        let err = StateFeedback::new(&cfg(), [1.0, 2.0, f64::NAN, 0.0], 1.0, 0).unwrap_err();
        assert!(matches!(err, ControllerError::NonFiniteGain { index: 2, .. }));
        assert!(err.to_string().contains("θ[2]"), "{err}");
        let err = StateFeedback::new(&cfg(), [f64::INFINITY, 0.0, 0.0, 0.0], 1.0, 0).unwrap_err();
        assert!(matches!(err, ControllerError::NonFiniteGain { index: 0, .. }));
        for kappa in [-0.1, f64::NAN, f64::INFINITY] {
            let err = StateFeedback::new(&cfg(), [1.0; 4], kappa, 0).unwrap_err();
            assert!(matches!(err, ControllerError::InvalidKappa(_)), "{kappa}");
        }
        let err = StateFeedback::new(&cfg(), [1.0; 4], 1.0, 201).unwrap_err();
        assert_eq!(err, ControllerError::DelayTooLong { requested: 201, max: 200 });
        assert!(StateFeedback::new(&cfg(), [1.0; 4], 1.0, 200).is_ok());
        assert!(StateFeedback::new(&cfg(), [1.0; 4], 0.0, 0).is_ok(), "κ = 0 is a valid (open) loop");
        let bad = ControllerConfig { voltage_limit: 0.0, ..cfg() };
        assert!(matches!(StateFeedback::new(&bad, [1.0; 4], 1.0, 0), Err(ControllerError::InvalidConfig { field: "voltage_limit", .. })));
    }

    #[test]
    fn idle_controller_commands_zero_volts() {
        let mut controller = Controller::default();
        assert!(!controller.is_running());
        assert_eq!(controller.command(0.5, 0.5), 0.0);

        controller.configure(&cfg(), [1.0, 1.0, 0.0, 0.0], 1.0, 0).unwrap();
        assert!(controller.is_running());
        assert_eq!(controller.command(0.5, 0.5), 1.0);

        // A rejected request must not leave the previous gains running.
        assert!(controller.configure(&cfg(), [f64::NAN, 1.0, 0.0, 0.0], 1.0, 0).is_err());
        assert!(!controller.is_running());
        assert_eq!(controller.command(0.5, 0.5), 0.0);

        controller.configure(&cfg(), [1.0, 1.0, 0.0, 0.0], 1.0, 0).unwrap();
        controller.stop();
        assert_eq!(controller.command(0.5, 0.5), 0.0);
        assert!(!controller.faulted());
    }
}
