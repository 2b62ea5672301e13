//! Encoders: quantisation, zero offset, optional count noise; and a scenario's noise streams.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// A scenario's noise: N(0, σ) on the applied voltage and the encoder-noise counts on each reading,
/// from two streams of one seed (motor: the seed; encoders: the seed xor a constant), so that how
/// often the encoders are read does not change the motor noise. The simulated plant draws it, and
/// the Qube bridge injects the same draws on the hardware.
#[derive(Debug, Clone)]
pub struct ScenarioNoise {
    motor_std: f64,
    encoder: bool,
    motor_rng: Pcg64Mcg,
    encoder_rng: Pcg64Mcg,
}

impl ScenarioNoise {
    pub fn new(scenario: &crate::Scenario, seed: u64) -> Self {
        ScenarioNoise {
            motor_std: scenario.motor_noise_std,
            encoder: scenario.encoder_noise,
            motor_rng: Pcg64Mcg::seed_from_u64(seed),
            encoder_rng: Pcg64Mcg::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15),
        }
    }

    /// Neither noise is on.
    pub fn is_silent(&self) -> bool {
        self.motor_std == 0.0 && !self.encoder
    }

    /// The voltage with the motor noise added (no draw without it).
    pub fn voltage(&mut self, volts: f64) -> f64 {
        if self.motor_std == 0.0 {
            return volts;
        }
        let z: f64 = StandardNormal.sample(&mut self.motor_rng);
        volts + self.motor_std * z
    }

    /// The counts to add to one encoder reading (0, and no draw, without encoder noise).
    pub fn encoder_counts(&mut self) -> i64 {
        if self.encoder { encoder_noise_counts(&mut self.encoder_rng) } else { 0 }
    }
}

/// One incremental encoder as the plant reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    /// Angle per count (rad).
    pub resolution: f64,
    /// Zero offset added to every reading (counts).
    pub offset_counts: i64,
}

impl Encoder {
    pub fn new(counts_per_rev: u32, offset_counts: i64) -> Self {
        Encoder { resolution: std::f64::consts::TAU / f64::from(counts_per_rev), offset_counts }
    }

    /// The count the encoder reports for a true angle, before noise: round(angle / res) + offset.
    pub fn counts(&self, angle: f64) -> i64 {
        (angle / self.resolution).round() as i64 + self.offset_counts
    }

    /// The angle for a count (rad).
    pub fn angle(&self, counts: i64) -> f64 {
        counts as f64 * self.resolution
    }
}

/// Encoder count noise of the paper's test scenario: k ∈ {−4 … 4}, p(0) = 0.6, p(k) = 0.05 for k ≠ 0.
pub fn encoder_noise_counts(rng: &mut impl Rng) -> i64 {
    // 20 equally likely outcomes: 12 of them (0.6) mean 0, the other 8 one each of ±1 … ±4.
    const OUTCOMES: [i64; 8] = [-4, -3, -2, -1, 1, 2, 3, 4];
    let r = rng.random_range(0..20usize);
    if r < 12 { 0 } else { OUTCOMES[r - 12] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn quantisation_rounds_to_the_nearest_count_and_adds_the_offset() {
        let e = Encoder::new(2048, 0);
        let res = std::f64::consts::TAU / 2048.0;
        assert!((res - 0.0030680).abs() < 1e-7, "DESIGN §3 quotes 0.0030680 rad/count");
        assert_eq!(e.counts(10.4 * res), 10);
        assert_eq!(e.counts(10.6 * res), 11);
        assert_eq!(e.counts(-10.6 * res), -11);
        assert_eq!(e.counts(0.49 * res), 0);
        let off = Encoder::new(2048, 1);
        assert_eq!(off.counts(10.4 * res), 11);
        assert!((off.angle(off.counts(10.4 * res)) - 11.0 * res).abs() < 1e-15);
    }

    #[test]
    fn encoder_noise_follows_its_distribution() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let n = 200_000;
        let mut hist = [0usize; 9];
        for _ in 0..n {
            let k = encoder_noise_counts(&mut rng);
            assert!((-4..=4).contains(&k));
            hist[(k + 4) as usize] += 1;
        }
        let p = |k: usize| if k == 4 { 0.6 } else { 0.05 };
        let chi2: f64 = (0..9)
            .map(|k| {
                let expected = p(k) * n as f64;
                (hist[k] as f64 - expected).powi(2) / expected
            })
            .sum();
        // 8 degrees of freedom: P(χ² > 26.1) = 0.001.
        assert!(chi2 < 26.1, "chi² = {chi2}, histogram {hist:?}");
    }
}
