use serde::{Deserialize, Serialize};

use crate::{AngleUnit, EvaluatorError, Reward, RobustnessKind};

/// An evenly spaced grid `start, start + step, …, stop`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    pub start: f64,
    pub stop: f64,
    pub step: f64,
}

impl GridSpec {
    /// The levels, each rounded to 12 decimals so that e.g. level 36 of 0.01…1.00 is the double
    /// nearest 0.37 (what a config or a test writes), not 0.01 + 36·0.01 with its rounding error.
    pub fn levels(&self, field: &'static str) -> Result<Vec<f64>, EvaluatorError> {
        let bad = |reason: String| Err(EvaluatorError::InvalidConfig { field, reason });
        if !(self.start.is_finite() && self.stop.is_finite() && self.step.is_finite()) {
            return bad(format!("has a non-finite bound or step: {self:?}"));
        }
        if !(self.step > 0.0 && self.stop > self.start) {
            return bad(format!("needs step > 0 and stop > start: {self:?}"));
        }
        let intervals = (self.stop - self.start) / self.step;
        let n = intervals.round();
        if (intervals - n).abs() > 1e-6 || n > 100_000.0 {
            return bad(format!("(stop − start) / step = {intervals} is not a whole number ≤ 100000"));
        }
        Ok((0..=n as usize).map(|i| ((self.start + i as f64 * self.step) * 1e12).round() / 1e12).collect())
    }
}

/// When and how long candidates with good margins are re-checked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecheckConfig {
    pub enabled: bool,
    /// Re-check when the normalised robustness is at least this.
    pub threshold: f64,
    /// Duration of a re-check episode (s).
    pub duration: f64,
    /// Episodes at the found margin; any unstable one flags the candidate as an outlier.
    pub runs: u32,
}

impl Default for RecheckConfig {
    fn default() -> Self {
        Self { enabled: true, threshold: 0.5, duration: 10.0, runs: 5 }
    }
}

/// The evaluator's parameters (`evaluator.ros__parameters` in `config/evaluator.yaml`).
/// Missing keys take the defaults below; unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluatorConfig {
    pub sample_rate_hz: f64,
    /// Performance and search episodes (s).
    pub episode_duration: f64,
    pub performance_episodes: u32,
    pub runs_per_level: u32,
    /// The first `runs_per_level` performance episodes, which run the margin search's nominal level
    /// (κ = 1, d = 0), count as that level's runs (with fewer, it runs the rest), instead of it
    /// running all of its own. A recorded config without this key predates it and is read as false
    /// (what it did then).
    #[serde(default)]
    pub nominal_level_from_performance: bool,
    /// Where the margin search tests the next level between the farthest level known stable and the
    /// nearest known unstable, as a fraction of the way from the stable one, in (0, 1); 0.5 is
    /// bisection ([`crate::MarginSearch::splitting_at`]). A recorded config without this key
    /// predates it and is read as 0.5 (what it did then).
    #[serde(default = "bisection")]
    pub search_split: f64,
    pub failure_angle_deg: f64,
    pub stability_alpha_deg: f64,
    pub stability_beta_deg: f64,
    /// The stability box must hold over the last this many seconds of every episode, whatever its length.
    pub stability_window: f64,
    /// diag(Q) on [α, β, α̇, β̇]; velocity terms use finite differences of the measured angles.
    pub reward_q: [f64; 4],
    pub reward_r: f64,
    pub angle_unit: AngleUnit,
    pub performance_floor: f64,
    pub performance_knee: f64,
    pub robustness_kind: RobustnessKind,
    pub lower_gain_grid: GridSpec,
    pub upper_gain_grid: GridSpec,
    /// Delay levels in samples.
    pub delay_grid: GridSpec,
    /// Initial state uniform in ± this: [deg, deg, deg/s, deg/s].
    pub initial_state_range_deg: [f64; 4],
    pub recheck: RecheckConfig,
    pub max_fault_retries: u32,
    pub seed: u64,
}

/// The margin search's split before `search_split` existed: bisection.
fn bisection() -> f64 {
    0.5
}

impl Default for EvaluatorConfig {
    fn default() -> Self {
        Self {
            sample_rate_hz: 500.0,
            episode_duration: 5.0,
            performance_episodes: 10,
            runs_per_level: 5,
            nominal_level_from_performance: true,
            search_split: 0.75,
            failure_angle_deg: 20.0,
            stability_alpha_deg: 8.0,
            stability_beta_deg: 4.0,
            stability_window: 1.0,
            reward_q: [1.0, 10.0, 0.0, 0.0],
            reward_r: 8.0,
            angle_unit: AngleUnit::Deg,
            performance_floor: -500.0,
            performance_knee: -20.0,
            robustness_kind: RobustnessKind::Gain,
            lower_gain_grid: GridSpec { start: 0.01, stop: 1.0, step: 0.01 },
            upper_gain_grid: GridSpec { start: 1.0, stop: 5.0, step: 0.05 },
            delay_grid: GridSpec { start: 0.0, stop: 60.0, step: 1.0 },
            initial_state_range_deg: [2.0, 2.0, 5.0, 5.0],
            recheck: RecheckConfig::default(),
            max_fault_retries: 3,
            seed: 0,
        }
    }
}

impl EvaluatorConfig {
    pub fn sample_period(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }

    pub fn reward(&self) -> Reward {
        Reward { q: self.reward_q, r: self.reward_r, unit: self.angle_unit }
    }

    /// The return → [0, 1] map with this config's breakpoints.
    pub fn normalise_performance(&self, ret: f64) -> f64 {
        crate::normalise_performance(ret, self.performance_floor, self.performance_knee)
    }

    /// The search grid of a kind (delay levels in samples); checks that it contains the nominal level
    /// at the right end. `None` for kinds without a single search (`none`; `gain+delay` has one
    /// grid per search).
    pub fn grid(&self, kind: RobustnessKind) -> Result<Option<Vec<f64>>, EvaluatorError> {
        let bad = |field, reason: &str| Err(EvaluatorError::InvalidConfig { field, reason: reason.into() });
        Ok(Some(match kind {
            RobustnessKind::None | RobustnessKind::GainDelay => return Ok(None),
            RobustnessKind::Gain => {
                let g = self.lower_gain_grid.levels("lower_gain_grid")?;
                if g[0] < 0.0 || *g.last().unwrap() != 1.0 {
                    return bad("lower_gain_grid", "must lie in [0, 1] and end at the nominal 1.0");
                }
                g
            }
            RobustnessKind::UpperGain => {
                let g = self.upper_gain_grid.levels("upper_gain_grid")?;
                if g[0] != 1.0 {
                    return bad("upper_gain_grid", "must start at the nominal 1.0");
                }
                g
            }
            RobustnessKind::Delay => {
                let g = self.delay_grid.levels("delay_grid")?;
                if g[0] != 0.0 || g.iter().any(|d| d.fract() != 0.0) {
                    return bad("delay_grid", "must start at the nominal 0 and hold whole samples");
                }
                g
            }
        }))
    }

    /// Checks every field, naming the first one that is out of range.
    pub fn validate(&self) -> Result<(), EvaluatorError> {
        fn check(ok: bool, field: &'static str, reason: &str) -> Result<(), EvaluatorError> {
            if ok { Ok(()) } else { Err(EvaluatorError::InvalidConfig { field, reason: reason.into() }) }
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        check(positive(self.sample_rate_hz), "sample_rate_hz", "must be finite and > 0")?;
        check(positive(self.episode_duration), "episode_duration", "must be finite and > 0")?;
        check(self.performance_episodes >= 1, "performance_episodes", "must be ≥ 1")?;
        check(self.runs_per_level >= 1, "runs_per_level", "must be ≥ 1")?;
        check(self.search_split > 0.0 && self.search_split < 1.0, "search_split", "must be in (0, 1): 0.5 is bisection")?;
        check(
            self.failure_angle_deg.is_finite() && self.failure_angle_deg >= 0.0,
            "failure_angle_deg",
            "must be finite and ≥ 0 (0 = never fail)",
        )?;
        check(positive(self.stability_alpha_deg), "stability_alpha_deg", "must be finite and > 0")?;
        check(positive(self.stability_beta_deg), "stability_beta_deg", "must be finite and > 0")?;
        check(positive(self.stability_window), "stability_window", "must be finite and > 0")?;
        check(
            self.reward_q.iter().chain([&self.reward_r]).all(|w| w.is_finite() && *w >= 0.0),
            "reward_q/reward_r",
            "weights must be finite and ≥ 0",
        )?;
        check(
            self.performance_floor.is_finite() && self.performance_floor < self.performance_knee && self.performance_knee < 0.0,
            "performance_floor/performance_knee",
            "need floor < knee < 0",
        )?;
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay] {
            self.grid(kind)?;
        }
        check(
            self.initial_state_range_deg.iter().all(|r| r.is_finite() && *r >= 0.0),
            "initial_state_range_deg",
            "must be finite and ≥ 0",
        )?;
        check(self.recheck.threshold.is_finite(), "recheck.threshold", "must be finite")?;
        check(positive(self.recheck.duration), "recheck.duration", "must be finite and > 0")?;
        check(!self.recheck.enabled || self.recheck.runs >= 1, "recheck.runs", "must be ≥ 1 when the re-check is enabled")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// The ROS 2 parameter-file form: `node_name: { ros__parameters: { ... } }`.
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct RosNode<T> {
        #[serde(rename = "ros__parameters")]
        parameters: T,
    }

    fn parse(text: &str) -> Result<EvaluatorConfig, serde_yaml_ng::Error> {
        let mut nodes: BTreeMap<String, RosNode<EvaluatorConfig>> = serde_yaml_ng::from_str(text)?;
        Ok(nodes.remove("evaluator").expect("an `evaluator` node").parameters)
    }

    const FILE: &str = include_str!("../../../config/evaluator.yaml");

    #[test]
    fn config_file_parses_to_the_documented_defaults() {
        let cfg = parse(FILE).unwrap();
        cfg.validate().unwrap();
        // Spot checks against DESIGN.md §3 written out, then the whole against Default.
        assert_eq!(cfg.reward_q, [1.0, 10.0, 0.0, 0.0]);
        assert_eq!(cfg.reward_r, 8.0);
        assert_eq!(cfg.angle_unit, AngleUnit::Deg);
        assert_eq!((cfg.performance_floor, cfg.performance_knee), (-500.0, -20.0));
        assert_eq!((cfg.stability_alpha_deg, cfg.stability_beta_deg, cfg.stability_window), (8.0, 4.0, 1.0));
        assert_eq!(cfg.robustness_kind, RobustnessKind::Gain);
        assert_eq!(cfg, EvaluatorConfig::default());
    }

    #[test]
    fn a_recorded_config_without_the_nominal_level_key_keeps_its_own_nominal_runs() {
        // Recordings made before the key existed ran the nominal level on runs of its own.
        let old = FILE.lines().filter(|l| !l.contains("nominal_level_from_performance")).collect::<Vec<_>>().join("\n");
        assert!(!parse(&old).unwrap().nominal_level_from_performance);
        assert!(parse(FILE).unwrap().nominal_level_from_performance);
    }

    #[test]
    fn a_recorded_config_without_the_split_key_bisects() {
        let old = FILE.lines().filter(|l| !l.contains("search_split")).collect::<Vec<_>>().join("\n");
        assert_eq!(parse(&old).unwrap().search_split, 0.5);
        assert_eq!(parse(FILE).unwrap().search_split, EvaluatorConfig::default().search_split);
    }

    #[test]
    fn unknown_keys_are_rejected_at_both_levels() {
        let err = parse(&FILE.replace("reward_r:", "reward_rr:")).unwrap_err().to_string();
        assert!(err.contains("reward_rr"), "{err}");
        let err = parse(&FILE.replace("threshold:", "treshold:")).unwrap_err().to_string();
        assert!(err.contains("treshold"), "{err}");
        let err = parse(&FILE.replace("angle_unit: deg", "angle_unit: grad")).unwrap_err().to_string();
        assert!(err.contains("grad"), "{err}");
    }

    #[test]
    fn grids_have_the_documented_levels() {
        let cfg = EvaluatorConfig::default();
        let lower = cfg.grid(RobustnessKind::Gain).unwrap().unwrap();
        assert_eq!(lower.len(), 100);
        assert_eq!((lower[0], lower[36], lower[99]), (0.01, 0.37, 1.0));
        let upper = cfg.grid(RobustnessKind::UpperGain).unwrap().unwrap();
        assert_eq!(upper.len(), 81);
        assert_eq!((upper[0], upper[1], upper[80]), (1.0, 1.05, 5.0));
        let delay = cfg.grid(RobustnessKind::Delay).unwrap().unwrap();
        assert_eq!(delay, (0..=60).map(f64::from).collect::<Vec<_>>());
        assert_eq!(cfg.grid(RobustnessKind::None).unwrap(), None);
    }

    #[test]
    fn bad_values_name_their_field() {
        let field_of = |cfg: EvaluatorConfig| match cfg.validate() {
            Err(EvaluatorError::InvalidConfig { field, .. }) => field,
            other => panic!("expected an invalid config, got {other:?}"),
        };
        let d = EvaluatorConfig::default;
        assert_eq!(field_of(EvaluatorConfig { sample_rate_hz: -1.0, ..d() }), "sample_rate_hz");
        assert_eq!(field_of(EvaluatorConfig { runs_per_level: 0, ..d() }), "runs_per_level");
        for split in [0.0, 1.0, f64::NAN, -0.5] {
            assert_eq!(field_of(EvaluatorConfig { search_split: split, ..d() }), "search_split");
        }
        assert_eq!(field_of(EvaluatorConfig { performance_knee: -600.0, ..d() }), "performance_floor/performance_knee");
        let grid = GridSpec { start: 0.01, stop: 0.9, step: 0.01 };
        assert_eq!(field_of(EvaluatorConfig { lower_gain_grid: grid, ..d() }), "lower_gain_grid");
        let grid = GridSpec { start: 1.0, stop: 5.0, step: 0.3 };
        assert_eq!(field_of(EvaluatorConfig { upper_gain_grid: grid, ..d() }), "upper_gain_grid");
        let grid = GridSpec { start: 0.0, stop: 3.0, step: 1.5 };
        assert_eq!(field_of(EvaluatorConfig { delay_grid: grid, ..d() }), "delay_grid");
        let recheck = RecheckConfig { runs: 0, ..RecheckConfig::default() };
        assert_eq!(field_of(EvaluatorConfig { recheck, ..d() }), "recheck.runs");
    }
}
