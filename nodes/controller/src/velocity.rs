/// Velocities of α and β from sampled angles: a first-order low-pass on the backward difference,
/// `v_k = a·v_{k−1} + (1−a)·(y_k − y_{k−1})/Ts`. The first sample has no predecessor: v = 0.
#[derive(Debug, Clone)]
pub struct VelocityEstimator {
    a: f64,
    ts: f64,
    previous: Option<[f64; 2]>,
    velocity: [f64; 2],
}

impl VelocityEstimator {
    /// `a` is the filter pole (e.g. exp(−cutoff·Ts)), `ts` the sample period (s).
    pub fn new(a: f64, ts: f64) -> Self {
        Self { a, ts, previous: None, velocity: [0.0; 2] }
    }

    /// Feeds the angles `[α, β]` of the next sample; returns `[v_α, v_β]`.
    pub fn update(&mut self, angles: [f64; 2]) -> [f64; 2] {
        if let Some(previous) = self.previous {
            for i in 0..2 {
                let difference = (angles[i] - previous[i]) / self.ts;
                self.velocity[i] = self.a * self.velocity[i] + (1.0 - self.a) * difference;
            }
        }
        self.previous = Some(angles);
        self.velocity
    }

    /// The last estimate `[v_α, v_β]`.
    pub fn velocity(&self) -> [f64; 2] {
        self.velocity
    }

    /// Forgets the history (new episode): the next sample gives v = 0 again.
    pub fn reset(&mut self) {
        self.previous = None;
        self.velocity = [0.0; 2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 0.002;
    fn pole() -> f64 {
        (-50.0 * TS).exp()
    }

    #[test]
    fn first_sample_gives_zero_velocity() {
        let mut f = VelocityEstimator::new(pole(), TS);
        assert_eq!(f.update([0.3, -0.2]), [0.0, 0.0]);
    }

    #[test]
    fn ramp_response_is_the_first_order_step() {
        // y_k = c·k·Ts: every difference is c, so v_k = c(1 − a^k) in closed form.
        let (a, c) = (pole(), [1.5, -0.4]);
        let mut f = VelocityEstimator::new(a, TS);
        for k in 0..400 {
            let t = k as f64 * TS;
            let v = f.update([c[0] * t, c[1] * t]);
            for i in 0..2 {
                let expected = c[i] * (1.0 - a.powi(k));
                assert!((v[i] - expected).abs() < 1e-12, "k={k} i={i}: {} vs {expected}", v[i]);
            }
        }
        // Settled: no steady-state error on a constant velocity.
        assert!((f.velocity()[0] - c[0]).abs() < 1e-12);
    }

    #[test]
    fn velocity_ramp_has_the_analytic_steady_state_lag() {
        // y = A t²/2 (true velocity A t). The backward difference alone lags by Ts/2 and the filter by
        // a/(1−a) samples (its impulse response's mean delay), so in steady state
        // v_k = A (t_k − Ts (1/2 + a/(1−a))).
        let (a, acc) = (pole(), 3.0);
        let lag = TS * (0.5 + a / (1.0 - a));
        let mut f = VelocityEstimator::new(a, TS);
        let mut v = [0.0; 2];
        let n = 2000; // a^2000 = e^−200: transients are gone
        for k in 0..=n {
            let t = k as f64 * TS;
            v = f.update([0.5 * acc * t * t, 0.0]);
        }
        let t = n as f64 * TS;
        let expected = acc * (t - lag);
        assert!((v[0] - expected).abs() < 1e-9, "{} vs {expected}", v[0]);
        assert_eq!(v[1], 0.0);
    }

    #[test]
    fn sinusoid_has_the_discrete_frequency_response() {
        // H(z) = (1−a)(1 − z⁻¹) / (Ts (1 − a z⁻¹)) at z = e^{jωTs}, evaluated with plain complex arithmetic;
        // after the transient, v_k = |H| sin(ω t_k + ∠H).
        let a = pole();
        for omega in [2.0, 20.0, 50.0, 150.0] {
            let (c, s) = ((omega * TS).cos(), (omega * TS).sin()); // z⁻¹ = c − j s
            let num = ((1.0 - a) * (1.0 - c) / TS, (1.0 - a) * s / TS);
            let den = (1.0 - a * c, a * s);
            let gain = (num.0.hypot(num.1)) / den.0.hypot(den.1);
            let phase = num.1.atan2(num.0) - den.1.atan2(den.0);
            // Low frequencies: the filter is nearly a differentiator (gain ≈ ω, phase ≈ +90°).
            if omega == 2.0 {
                assert!((gain / omega - 1.0).abs() < 0.01 && (phase - std::f64::consts::FRAC_PI_2).abs() < 0.1);
            }
            let mut f = VelocityEstimator::new(a, TS);
            for k in 0..3000 {
                let t = k as f64 * TS;
                let v = f.update([(omega * t).sin(), 0.0]);
                if k > 1000 {
                    let expected = gain * (omega * t + phase).sin();
                    assert!((v[0] - expected).abs() < 1e-9 * gain.max(1.0), "ω={omega} k={k}");
                }
            }
        }
    }

    #[test]
    fn reset_forgets_the_history() {
        let mut f = VelocityEstimator::new(pole(), TS);
        f.update([0.0, 0.0]);
        assert!(f.update([1.0, 1.0])[0] > 0.0);
        f.reset();
        assert_eq!(f.velocity(), [0.0, 0.0]);
        assert_eq!(f.update([5.0, 5.0]), [0.0, 0.0]);
    }
}
