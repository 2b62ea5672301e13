use serde::{Deserialize, Serialize};

use crate::EvaluatorError;

/// Which margin the robustness objective is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobustnessKind {
    /// Lower gain margin κ_min over a grid ending at 1.
    Gain,
    /// Upper gain margin κ_max over a grid starting at 1.
    UpperGain,
    /// Delay margin d* (samples) over a grid starting at 0.
    Delay,
    /// Both the lower gain margin and the delay margin, searched in that order (MOBO over three
    /// objectives).
    #[serde(rename = "gain+delay")]
    GainDelay,
    /// No robustness search.
    None,
}

impl RobustnessKind {
    /// The name used in messages and config ("gain", "upper-gain", "delay", "none").
    pub fn as_str(self) -> &'static str {
        match self {
            RobustnessKind::Gain => "gain",
            RobustnessKind::UpperGain => "upper-gain",
            RobustnessKind::Delay => "delay",
            RobustnessKind::GainDelay => "gain+delay",
            RobustnessKind::None => "none",
        }
    }

    /// The single-margin searches this kind runs, in order.
    pub fn searches(self) -> &'static [RobustnessKind] {
        match self {
            RobustnessKind::Gain => &[RobustnessKind::Gain],
            RobustnessKind::UpperGain => &[RobustnessKind::UpperGain],
            RobustnessKind::Delay => &[RobustnessKind::Delay],
            RobustnessKind::GainDelay => &[RobustnessKind::Gain, RobustnessKind::Delay],
            RobustnessKind::None => &[],
        }
    }
}

/// What the search wants next.
#[derive(Debug, Clone, PartialEq)]
pub enum MarginStep {
    /// Run one episode at this level (κ, or a delay in samples) and `tell` whether it was stable.
    Run {
        level: f64,
    },
    Done(MarginResult),
}

/// The margin found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarginResult {
    pub kind: RobustnessKind,
    /// All runs at the nominal level (κ = 1, d = 0) were stable.
    pub stable_nominal: bool,
    /// The boundary level: κ_min, κ_max, or d* in samples; None when not nominally stable.
    pub level: Option<f64>,
    /// κ_min, κ_max, or d*·Ts (s); 0 when not nominally stable.
    pub raw: f64,
    /// 1 − κ_min, (κ_max − 1)/(κ_grid_max − 1), or d*/d_max; 0 when not nominally stable.
    pub normalised: f64,
    /// Episodes run, counting each level's runs up to its first unstable one.
    pub episodes: u32,
    /// Levels tested, the nominal one included.
    pub levels_tested: u32,
}

/// Ask/tell search for the margin, assuming stability is monotone in the distance from the nominal
/// level. The grid is ordered from the nominal level outwards (for the lower gain margin 1.00, 0.99,
/// …), so every kind is "find the farthest stable index j, given index 0 is stable": first index 0
/// is established (else robustness 0), then the interval (last stable, first unstable), with a
/// virtual unstable index past the grid's end, is split until it is closed. A level is stable only
/// if all `runs_per_level` runs are; it stops at its first unstable run.
///
/// Where the interval is split: [`MarginSearch::splitting_at`]. At its middle (the default of
/// [`MarginSearch::new`]) that is bisection, ⌈log₂ m⌉ levels after the nominal. But a stable level
/// costs `runs_per_level` runs and an unstable one often a single run, so splitting nearer the
/// unstable end gives the cheap outcome the larger remainder: fewer runs in all, with the same
/// answer wherever stability is monotone (any split finds the same boundary).
#[derive(Debug, Clone)]
pub struct MarginSearch {
    kind: RobustnessKind,
    ordered: Vec<f64>,
    runs_per_level: u32,
    ts: f64,
    /// Farthest index known stable (None until the nominal level is established).
    stable: Option<usize>,
    /// Nearest index known unstable (ordered.len() = virtual).
    unstable: usize,
    testing: usize,
    /// Where the next level sits in (stable, unstable), as a fraction from the stable end.
    split: f64,
    runs_ok: u32,
    episodes: u32,
    levels_tested: u32,
    result: Option<MarginResult>,
}

impl MarginSearch {
    /// `grid` ascending as the config gives it (see [`crate::EvaluatorConfig::grid`]); delay levels in
    /// samples; `ts` the sample period to turn d* into seconds.
    pub fn new(kind: RobustnessKind, grid: &[f64], runs_per_level: u32, ts: f64) -> Result<Self, EvaluatorError> {
        let bad = |reason: &str| Err(EvaluatorError::InvalidConfig { field: "margin grid", reason: reason.into() });
        if kind.searches() != [kind] {
            return Err(EvaluatorError::NoSearch);
        }
        if grid.len() < 2 || grid.iter().any(|g| !g.is_finite()) || grid.windows(2).any(|w| w[0] >= w[1]) {
            return bad("needs at least 2 finite, strictly ascending levels");
        }
        if runs_per_level == 0 {
            return bad("needs runs_per_level ≥ 1");
        }
        let nominal_ok = match kind {
            RobustnessKind::Gain => *grid.last().unwrap() == 1.0 && grid[0] >= 0.0,
            RobustnessKind::UpperGain => grid[0] == 1.0,
            _ => grid[0] == 0.0,
        };
        if !nominal_ok {
            return bad("must contain the nominal level (κ = 1 at the top of a lower-gain grid, κ = 1 or d = 0 at the bottom otherwise)");
        }
        let mut ordered = grid.to_vec();
        if kind == RobustnessKind::Gain {
            ordered.reverse();
        }
        let unstable = ordered.len();
        Ok(Self {
            kind,
            ordered,
            runs_per_level,
            ts,
            stable: None,
            unstable,
            testing: 0,
            split: 0.5,
            runs_ok: 0,
            episodes: 0,
            levels_tested: 0,
            result: None,
        })
    }

    /// Split each interval at this fraction of the way from its stable end to its unstable one, in
    /// (0, 1): 0.5 is bisection. The level is the grid index at or just before the split point,
    /// kept strictly inside the interval.
    pub fn splitting_at(mut self, split: f64) -> Self {
        assert!(split > 0.0 && split < 1.0, "the split is validated with the config: {split}");
        self.split = split;
        self
    }

    /// The next level to run, or the result. Repeats the same level until told.
    pub fn next(&self) -> MarginStep {
        match &self.result {
            Some(result) => MarginStep::Done(result.clone()),
            None => MarginStep::Run { level: self.ordered[self.testing] },
        }
    }

    /// Whether the run at the level `next` gave was stable. Ignored once the search is done.
    pub fn tell(&mut self, stable: bool) {
        self.take_run(stable, true);
    }

    /// A run at the nominal level (κ = 1, d = 0) made elsewhere: the evaluation's performance
    /// episodes run that level. Taken as `tell` takes a run, but not counted among the search's
    /// episodes. Only while the nominal level is being decided.
    pub fn tell_nominal_run_made_elsewhere(&mut self, stable: bool) {
        assert!(self.stable.is_none() && self.testing == 0, "only the nominal level's runs are made elsewhere");
        self.take_run(stable, false);
    }

    fn take_run(&mut self, stable: bool, counted: bool) {
        if self.result.is_some() {
            return;
        }
        self.episodes += u32::from(counted);
        if stable {
            self.runs_ok += 1;
            if self.runs_ok < self.runs_per_level {
                return; // more runs at this level
            }
            self.stable = Some(self.testing);
        } else if self.testing == 0 {
            self.levels_tested += 1;
            self.result = Some(self.finish(None));
            return;
        } else {
            self.unstable = self.testing;
        }
        self.levels_tested += 1;
        let stable = self.stable.expect("index 0 is decided first");
        let width = self.unstable - stable;
        if width > 1 {
            // At 0.5: (stable + unstable) / 2, bisection as it always was.
            let step = (width as f64 * self.split).floor() as usize;
            self.testing = stable + step.clamp(1, width - 1);
            self.runs_ok = 0;
        } else {
            self.result = Some(self.finish(Some(self.ordered[stable])));
        }
    }

    fn finish(&self, level: Option<f64>) -> MarginResult {
        let grid_far = *self.ordered.last().unwrap();
        let (raw, normalised) = match level {
            None => (0.0, 0.0),
            Some(level) => match self.kind {
                RobustnessKind::Gain => (level, 1.0 - level),
                RobustnessKind::UpperGain => (level, (level - 1.0) / (grid_far - 1.0)),
                _ => (level * self.ts, level / grid_far),
            },
        };
        MarginResult {
            kind: self.kind,
            stable_nominal: level.is_some(),
            level,
            raw,
            normalised,
            episodes: self.episodes,
            levels_tested: self.levels_tested,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EvaluatorConfig, SplitMix64};

    /// Drives a search with a deterministic oracle of (level, run index at that level) → stable.
    fn drive(search: &mut MarginSearch, mut oracle: impl FnMut(f64, u32) -> bool) -> (MarginResult, Vec<f64>) {
        let mut tested = Vec::new();
        let mut run = 0;
        loop {
            match search.next() {
                MarginStep::Done(result) => return (result, tested),
                MarginStep::Run { level } => {
                    if tested.last() != Some(&level) {
                        tested.push(level);
                        run = 0;
                    }
                    search.tell(oracle(level, run));
                    run += 1;
                }
            }
        }
    }

    fn grid(kind: RobustnessKind) -> Vec<f64> {
        EvaluatorConfig::default().grid(kind).unwrap().unwrap()
    }

    /// Brute force: scan from the nominal level outwards, keep the last level before the first unstable.
    fn scan(kind: RobustnessKind, grid: &[f64], stable: impl Fn(f64) -> bool) -> Option<f64> {
        let mut outward: Vec<f64> = grid.to_vec();
        if kind == RobustnessKind::Gain {
            outward.reverse();
        }
        let mut last = None;
        for level in outward {
            if !stable(level) {
                break;
            }
            last = Some(level);
        }
        last
    }

    #[test]
    fn agrees_with_a_brute_force_scan_for_every_boundary() {
        const TS: f64 = 0.002;
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay] {
            let g = grid(kind);
            let m = g.len();
            let bound = (m as f64).log2().ceil() as u32 + 1; // + the nominal level
            // Boundaries at every grid position, plus "nothing stable" and "all stable".
            let mut thresholds: Vec<f64> = g.clone();
            thresholds.extend([g[0] - 1.0, g[m - 1] + 1.0]);
            for &t in &thresholds {
                // Stable up to / down to the threshold, monotone in the distance from nominal.
                let stable = |level: f64| match kind {
                    RobustnessKind::Gain => level >= t,
                    _ => level <= t,
                };
                let mut search = MarginSearch::new(kind, &g, 5, TS).unwrap();
                let (result, tested) = drive(&mut search, |level, _| stable(level));
                let expected = scan(kind, &g, stable);
                assert_eq!(result.level, expected, "{kind:?} threshold {t}");
                assert_eq!(result.stable_nominal, expected.is_some());
                assert!(result.levels_tested <= bound, "{kind:?} {t}: {} levels", result.levels_tested);
                assert_eq!(result.levels_tested as usize, tested.len());
                // Episodes: 5 per stable level, 1 per unstable one (it stops at its first failure).
                let stable_levels = tested.iter().filter(|&&l| stable(l)).count() as u32;
                let unstable_levels = tested.len() as u32 - stable_levels;
                assert_eq!(result.episodes, 5 * stable_levels + unstable_levels);
                let (raw, normalised) = match (kind, expected) {
                    (_, None) => (0.0, 0.0),
                    (RobustnessKind::Gain, Some(k)) => (k, 1.0 - k),
                    (RobustnessKind::UpperGain, Some(k)) => (k, (k - 1.0) / (5.0 - 1.0)),
                    (_, Some(d)) => (d * TS, d / 60.0),
                };
                assert!((result.raw - raw).abs() < 1e-12 && (result.normalised - normalised).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn grid_ends_give_the_extreme_margins() {
        let all_stable = |_: f64, _: u32| true;
        let (r, _) = drive(&mut MarginSearch::new(RobustnessKind::Gain, &grid(RobustnessKind::Gain), 5, 0.002).unwrap(), all_stable);
        assert_eq!((r.level, r.raw), (Some(0.01), 0.01));
        assert!((r.normalised - 0.99).abs() < 1e-12);
        let (r, _) =
            drive(&mut MarginSearch::new(RobustnessKind::UpperGain, &grid(RobustnessKind::UpperGain), 5, 0.002).unwrap(), all_stable);
        assert_eq!((r.level, r.normalised), (Some(5.0), 1.0));
        let (r, _) = drive(&mut MarginSearch::new(RobustnessKind::Delay, &grid(RobustnessKind::Delay), 5, 0.002).unwrap(), all_stable);
        assert_eq!((r.level, r.normalised), (Some(60.0), 1.0));
        assert!((r.raw - 0.12).abs() < 1e-15);
        // Only the nominal level stable: margins at the nominal end.
        let only_nominal = |level: f64, _: u32| level == 1.0;
        let (r, _) = drive(&mut MarginSearch::new(RobustnessKind::Gain, &grid(RobustnessKind::Gain), 5, 0.002).unwrap(), only_nominal);
        assert_eq!((r.level, r.normalised, r.stable_nominal), (Some(1.0), 0.0, true));
    }

    #[test]
    fn unstable_nominal_gives_zero_after_one_run() {
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay] {
            let mut search = MarginSearch::new(kind, &grid(kind), 5, 0.002).unwrap();
            // Nominal fails on its 3rd run.
            let (r, tested) = drive(&mut search, |_, run| run < 2);
            assert_eq!(tested.len(), 1);
            assert_eq!((r.stable_nominal, r.level, r.raw, r.normalised), (false, None, 0.0, 0.0));
            assert_eq!((r.episodes, r.levels_tested), (3, 1));
            assert_eq!(r.kind, kind, "the kind is reported even without a margin");
        }
    }

    #[test]
    fn a_level_needs_all_its_runs() {
        // Delay: every level is stable except that level 30 fails its 5th run: d* must be < 30.
        let g = grid(RobustnessKind::Delay);
        let mut search = MarginSearch::new(RobustnessKind::Delay, &g, 5, 0.002).unwrap();
        let (r, tested) = drive(&mut search, |level, run| !(level >= 30.0 && run == 4));
        assert_eq!(r.level, Some(29.0));
        // Levels tested: 0 (5) then 30 (5, fails last), 15, 22, 26, 28, 29 (5 each).
        assert_eq!(tested, vec![0.0, 30.0, 15.0, 22.0, 26.0, 28.0, 29.0]);
        assert_eq!(r.episodes, 35);
    }

    #[test]
    fn random_monotone_oracles_on_random_grids() {
        // Random grid lengths and thresholds, checked against the brute-force scan.
        let mut rng = SplitMix64::new(7);
        for _ in 0..300 {
            let m = 2 + (rng.next_u64() % 150) as usize;
            let g: Vec<f64> = (0..m).map(|i| i as f64).collect();
            let t = (rng.next_f64() * (m as f64 + 2.0)) - 1.0;
            let runs = 1 + (rng.next_u64() % 5) as u32;
            let mut search = MarginSearch::new(RobustnessKind::Delay, &g, runs, 0.002).unwrap();
            let (r, _) = drive(&mut search, |level, _| level <= t);
            assert_eq!(r.level, scan(RobustnessKind::Delay, &g, |l| l <= t), "m={m} t={t}");
            assert!(r.levels_tested <= (m as f64).log2().ceil() as u32 + 1);
        }
    }

    /// Any split finds the boundary the brute-force scan finds, for every boundary on every grid.
    #[test]
    fn every_split_agrees_with_a_brute_force_scan() {
        for kind in [RobustnessKind::Gain, RobustnessKind::UpperGain, RobustnessKind::Delay] {
            let g = grid(kind);
            let mut thresholds: Vec<f64> = g.clone();
            thresholds.extend([g[0] - 1.0, g[g.len() - 1] + 1.0]);
            for split in [0.1, 0.25, 0.5, 0.6, 0.75, 0.9, 0.99] {
                for &t in &thresholds {
                    let stable = |level: f64| if kind == RobustnessKind::Gain { level >= t } else { level <= t };
                    let mut search = MarginSearch::new(kind, &g, 5, 0.002).unwrap().splitting_at(split);
                    let (result, tested) = drive(&mut search, |level, _| stable(level));
                    assert_eq!(result.level, scan(kind, &g, stable), "{kind:?} split {split} threshold {t}");
                    let mut distinct = tested.clone();
                    distinct.sort_by(f64::total_cmp);
                    distinct.dedup();
                    assert_eq!(distinct.len(), tested.len(), "no level tested twice: {tested:?}");
                }
            }
        }
    }

    /// The split's levels, traced by hand on the delay grid (0 … 60, stable up to 30): each next
    /// level is the stable end plus ⌊0.75 × the interval's width⌋.
    #[test]
    fn a_split_at_three_quarters_tests_the_levels_traced_by_hand() {
        let g = grid(RobustnessKind::Delay);
        let mut search = MarginSearch::new(RobustnessKind::Delay, &g, 5, 0.002).unwrap().splitting_at(0.75);
        let (r, tested) = drive(&mut search, |level, _| level <= 30.0);
        // (0, 61): 0 + ⌊45.75⌋ = 45 ✗; (0, 45): 33 ✗; (0, 33): 24 ✓; (24, 33): 30 ✓; (30, 33): 32 ✗;
        // (30, 32): 31 ✗; closed at 30.
        assert_eq!(tested, vec![0.0, 45.0, 33.0, 24.0, 30.0, 32.0, 31.0]);
        assert_eq!(r.level, Some(30.0));
        assert_eq!(r.episodes, 3 * 5 + 4, "3 stable levels of 5 runs, 4 unstable ones of 1");
    }

    /// With a stable level at 5 runs and an unstable one at 1, the split at 0.75 costs fewer runs
    /// than bisection over the boundaries of the gain grid, on average and at worst. The optimum
    /// is checked by a dynamic programme over the interval widths (the cheapest worst case).
    #[test]
    fn splitting_toward_the_unstable_end_saves_runs_when_stable_levels_cost_more() {
        let g = grid(RobustnessKind::Gain);
        let runs = |split: f64| -> Vec<u32> {
            g.iter()
                .map(|&t| {
                    drive(&mut MarginSearch::new(RobustnessKind::Gain, &g, 5, 0.002).unwrap().splitting_at(split), |l, _| l >= t).0.episodes
                })
                .collect()
        };
        let (half, three_quarters) = (runs(0.5), runs(0.75));
        let mean = |v: &[u32]| f64::from(v.iter().sum::<u32>()) / v.len() as f64;
        assert!(mean(&three_quarters) < 0.9 * mean(&half), "{} against {}", mean(&three_quarters), mean(&half));
        let worst = |v: &[u32]| *v.iter().max().unwrap();
        assert!(worst(&three_quarters) < worst(&half), "{} against {}", worst(&three_quarters), worst(&half));
        // cost[w]: the least worst-case runs to close an interval (stable, stable + w), over every
        // choice of the next level; the nominal level's 5 runs come first.
        let w_max = g.len();
        let mut cost = vec![0u32; w_max + 1];
        for w in 2..=w_max {
            cost[w] = (1..w).map(|k| (5 + cost[w - k]).max(1 + cost[k])).min().unwrap();
        }
        let optimum = 5 + cost[w_max];
        assert!(worst(&three_quarters) <= optimum + 2, "{} against the optimum {optimum}", worst(&three_quarters));
    }

    #[test]
    fn rejects_grids_without_the_nominal_level() {
        assert!(MarginSearch::new(RobustnessKind::Gain, &[0.1, 0.5, 0.9], 5, 0.002).is_err());
        assert!(MarginSearch::new(RobustnessKind::UpperGain, &[1.1, 2.0], 5, 0.002).is_err());
        assert!(MarginSearch::new(RobustnessKind::Delay, &[1.0, 2.0], 5, 0.002).is_err());
        assert!(MarginSearch::new(RobustnessKind::Delay, &[0.0, 2.0, 1.0], 5, 0.002).is_err());
        assert!(MarginSearch::new(RobustnessKind::Delay, &[0.0], 5, 0.002).is_err());
        assert_eq!(MarginSearch::new(RobustnessKind::None, &[0.0, 1.0], 5, 0.002).unwrap_err(), EvaluatorError::NoSearch);
    }
}
