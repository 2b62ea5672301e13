use serde::{Deserialize, Serialize};

/// The unit the angles (and angular velocities) are expressed in inside the reward.
/// Training uses degrees, which is what the paper's normalisation ranges fit (DESIGN.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AngleUnit {
    Deg,
    Rad,
}

impl AngleUnit {
    /// Factor from radians to this unit.
    pub fn from_rad(self) -> f64 {
        match self {
            AngleUnit::Deg => 180.0 / std::f64::consts::PI,
            AngleUnit::Rad => 1.0,
        }
    }
}

/// `r = −(xᵀ Q x + R u²)` with diagonal Q; x in `unit`, u the commanded voltage (V).
#[derive(Debug, Clone, PartialEq)]
pub struct Reward {
    pub q: [f64; 4],
    pub r: f64,
    pub unit: AngleUnit,
}

impl Reward {
    /// `x_rad` = [α, β, α̇, β̇] in rad and rad/s.
    pub fn of(&self, x_rad: [f64; 4], u: f64) -> f64 {
        let s = self.unit.from_rad();
        let state: f64 = self.q.iter().zip(x_rad).map(|(q, x)| q * (s * x).powi(2)).sum();
        -(state + self.r * u * u)
    }
}

/// Maps a return to [0, 1]: clipped to [floor, 0], [floor, knee] → [0, 0.5] and [knee, 0] → [0.5, 1]
/// linearly. A non-finite return counts as the worst (0), so a broken episode can never look good.
pub fn normalise_performance(ret: f64, floor: f64, knee: f64) -> f64 {
    if ret.is_nan() {
        return 0.0;
    }
    let ret = ret.clamp(floor, 0.0);
    if ret <= knee { 0.5 * (ret - floor) / (knee - floor) } else { 0.5 + 0.5 * (ret - knee) / (0.0 - knee) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_in_degrees_and_radians() {
        let deg = std::f64::consts::PI / 180.0;
        let reward = Reward { q: [1.0, 10.0, 0.0, 0.0], r: 8.0, unit: AngleUnit::Deg };
        // α = 1°, β = 0.5°, u = 0.1 V: −(1 + 10·0.25 + 8·0.01) = −3.58.
        let r = reward.of([1.0 * deg, 0.5 * deg, 3.0, -7.0], 0.1);
        assert!((r + 3.58).abs() < 1e-12, "{r}");
        let reward = Reward { unit: AngleUnit::Rad, ..reward };
        // α = 0.1, β = 0.2 rad, u = −1: −(0.01 + 0.4 + 8).
        let r = reward.of([0.1, 0.2, 3.0, -7.0], -1.0);
        assert!((r + 8.41).abs() < 1e-12, "{r}");
        let reward = Reward { q: [0.0, 0.0, 2.0, 0.5], r: 0.0, unit: AngleUnit::Rad };
        assert!((reward.of([9.0, 9.0, 3.0, -2.0], 5.0) + (18.0 + 2.0)).abs() < 1e-12);
    }

    #[test]
    fn normalisation_breakpoints() {
        let n = |r| normalise_performance(r, -500.0, -20.0);
        let cases = [
            (-1e9, 0.0),
            (-500.0, 0.0),
            (-260.0, 0.25), // middle of [−500, −20]
            (-20.0, 0.5),
            (-10.0, 0.75), // middle of [−20, 0]
            (-2.0, 0.95),
            (0.0, 1.0),
            (3.0, 1.0),
            (f64::NEG_INFINITY, 0.0),
            (f64::NAN, 0.0),
        ];
        for (ret, expected) in cases {
            assert!((n(ret) - expected).abs() < 1e-15, "{ret}: {} vs {expected}", n(ret));
        }
        // Other breakpoints: [−100, −50] → [0, 0.5].
        assert!((normalise_performance(-75.0, -100.0, -50.0) - 0.25).abs() < 1e-15);
        assert!((normalise_performance(-25.0, -100.0, -50.0) - 0.75).abs() < 1e-15);
    }
}
