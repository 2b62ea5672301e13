//! Zero and sign conventions: encoder counts ↔ the model's angles.
//!
//! The card's encoders count from where they were when it was opened (the bridge also sets both to
//! 0 right after opening). The procedure is therefore: before starting the bridge, let the
//! pendulum hang still and turn the arm to its centre (the position α = 0 should mean); then
//!
//! - α = s_α · counts₀ · 2π / N (N = 2048 counts/rev), with s_α = `arm_encoder_sign` chosen so that
//!   V > 0 drives α positive (the simulated model's convention; `furuta qube check --motion` shows it);
//! - β = s_β · counts₁ · 2π / N + π: the pendulum hangs at β = π and its upright is the hanging
//!   position + π (β = 0), as in the model. The bridge reports β wrapped to (−π, π]; velocities are
//!   taken on the continuous angle, so a full turn during the swing-up is no jump.

use std::collections::VecDeque;
use std::f64::consts::PI;

use crate::config::BridgeConfig;
use crate::reset::wrap;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversion {
    arm_sign: f64,
    pendulum_sign: f64,
    rad_per_count: f64,
}

impl Conversion {
    pub fn new(cfg: &BridgeConfig, counts_per_rev: u32) -> Self {
        Self {
            arm_sign: f64::from(cfg.arm_encoder_sign),
            pendulum_sign: f64::from(cfg.pendulum_encoder_sign),
            rad_per_count: 2.0 * PI / f64::from(counts_per_rev),
        }
    }

    /// (α, continuous β) of the counts [arm, pendulum].
    pub fn angles(&self, counts: [i32; 2]) -> (f64, f64) {
        (self.arm_sign * f64::from(counts[0]) * self.rad_per_count, self.pendulum_sign * f64::from(counts[1]) * self.rad_per_count + PI)
    }

    /// (α, β wrapped to (−π, π]).
    pub fn measured(&self, counts: [i32; 2]) -> (f64, f64) {
        let (a, b) = self.angles(counts);
        (a, wrap(b))
    }

    /// The counts a card reports at (α, β): the inverse, for simulated rigs.
    pub fn counts_of(&self, alpha: f64, beta: f64) -> [i32; 2] {
        [
            (alpha / self.rad_per_count * self.arm_sign).round() as i32,
            ((beta - PI) / self.rad_per_count * self.pendulum_sign).round() as i32,
        ]
    }
}

/// Velocities as differences over a window of samples: coarse in time but with a resolution of
/// one count per window (3.5 °/s over 50 ms), fine enough to judge "still" and "inside the box"
/// where the 50 rad/s filter jumps by 8 °/s per count.
#[derive(Debug, Clone)]
pub struct VelocityWindow {
    len: usize,
    ts: f64,
    history: VecDeque<[f64; 2]>,
}

impl VelocityWindow {
    pub fn new(len: usize, ts: f64) -> Self {
        Self { len: len.max(1), ts, history: VecDeque::with_capacity(len + 1) }
    }

    pub fn update(&mut self, angles: [f64; 2]) -> [f64; 2] {
        self.history.push_back(angles);
        if self.history.len() > self.len + 1 {
            self.history.pop_front();
        }
        let first = self.history.front().expect("just pushed");
        let span = (self.history.len() - 1) as f64 * self.ts;
        if span == 0.0 { [0.0; 2] } else { [(angles[0] - first[0]) / span, (angles[1] - first[1]) / span] }
    }

    pub fn clear(&mut self) {
        self.history.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hanging_at_open_is_pi_and_upright_is_half_a_turn_away() {
        let c = Conversion::new(&BridgeConfig::default(), 2048);
        assert_eq!(c.measured([0, 0]), (0.0, PI));
        let (_, up) = c.measured([0, 1024]);
        assert!(up.abs() < 1e-12, "{up}");
        let (_, up) = c.measured([0, -1024]);
        assert!(up.abs() < 1e-12, "{up}");
        // 10 counts past upright, counting up: β = +10 counts.
        let (a, b) = c.measured([512, 1034]);
        assert!((a - PI / 2.0).abs() < 1e-12 && (b - 10.0 * 2.0 * PI / 2048.0).abs() < 1e-12);
        for (alpha, beta) in [(0.3, 0.1), (-1.0, -0.05), (0.0, PI - 0.01)] {
            let counts = c.counts_of(alpha, beta);
            let (a, b) = c.measured(counts);
            assert!((a - alpha).abs() <= PI / 2048.0 && wrap(b - beta).abs() <= PI / 2048.0);
        }
    }

    #[test]
    fn flipped_signs_flip_the_angles() {
        let cfg = BridgeConfig { arm_encoder_sign: -1, pendulum_encoder_sign: -1, ..BridgeConfig::default() };
        let c = Conversion::new(&cfg, 2048);
        let (a, b) = c.measured([100, 1034]);
        assert!(a < 0.0 && b < 0.0);
        assert_eq!(c.counts_of(a, b), [100, 1034]);
    }

    #[test]
    fn window_velocity_is_the_difference_over_the_window() {
        let mut w = VelocityWindow::new(5, 0.01);
        let mut v = [0.0; 2];
        for k in 0..10 {
            v = w.update([0.1 * k as f64, -0.2 * k as f64]);
        }
        assert!((v[0] - 10.0).abs() < 1e-9 && (v[1] + 20.0).abs() < 1e-9, "{v:?}");
    }
}
